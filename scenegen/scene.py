"""One labelled scene as a straight pipeline: populate -> simulate -> render -> annotate -> write.

``make_scene(cfg)`` does everything in memory; ``build_scene(cfg, out)`` also writes the folder
(atomically: ``out`` holds the whole result or nothing new). Attempt ``k`` of a scene draws all its
randomness from ``numpy.random.default_rng([seed, k])``, so the seed alone fixes the scene.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path

import mujoco
import numpy as np

import assets
from assets.robots import GRIPPER_MODEL, check_menagerie
from graspkit.errors import UserError
from graspkit.files import write_encoded
from graspkit.formats.categories import category_ids
from graspkit.formats.grasp import METRE_DECIMALS, rounded
from graspkit.provenance import atomic_output_dir, provenance, versions, write_json
from scenegen.annotate import coco_for_scene, visible_pixels
from scenegen.compose import compose
from scenegen.config import SceneConfig
from scenegen.grasps import Grasp, sample_grasps
from scenegen.layout import Layout, bounding_sphere, drop_all, sample_layout
from scenegen.overlay import overlay
from scenegen.render import Frame, render
from scenegen.sensor import noisy_depth
from scenegen.settle import settle
from scenegen.trials import Trial, verify_grasps
from scenegen.write import (
    CORNELL_SIZE,
    rgb_png,
    tiff_bytes,
    write_cornell,
    write_depth,
    write_jacquard,
    write_mask,
    write_rgb,
    write_scene_xml,
)

#: Bump when a change alters the bytes a given config and seed produce.
# 7: uncompressed TIFFs; approach checked kinematically until first touch. 8: label floats rounded to fixed
# decimals (graspkit.formats.grasp): the vector code numpy and OpenBLAS pick per CPU does not change them.
# 9: grasps whose fingertips would reach into the table are raised off it (as executed), not dropped.
# 10: scene.xml leaves identity poses out of <body> tags (scenegen.write.identity_poses_dropped), the same on every CPU.
SCENE_FORMAT_VERSION = 10


class SceneFailedError(UserError):
    """No attempt gave a settled, valid scene."""


@dataclass(frozen=True)
class Scene:
    cfg: SceneConfig
    layout: Layout  # settled poses
    spec: mujoco.MjSpec  # the settled scene
    frame: Frame
    coco: dict
    grasps: list[Grasp]  # analytic candidates (quality order per instance), then the turned ones
    trials: list[Trial | None]  # one per grasp: its simulated trial, None where untried
    attempts: list[dict]  # one per rejected attempt: {"attempt": k, "reason": ...}
    sim_time: float
    noisy_depth: np.ndarray  # (H, W) float32 metres, the sensor model's depth (0 = dropout)
    timings: dict[str, float] = field(default_factory=dict, compare=False)  # wall seconds a stage, not written

    def positives(self) -> list[Grasp]:
        """Grasps that succeeded in simulation, and analytic ones that were not tried."""
        return [g for g, t in zip(self.grasps, self.trials, strict=True) if t is None or t.success]

    def negatives(self) -> list[Grasp]:
        """Grasps that failed in simulation (not those whose simulation diverged)."""
        return [
            g
            for g, t in zip(self.grasps, self.trials, strict=True)
            if t is not None and not t.success and t.outcome != "unstable"
        ]


def settle_layout(cfg: SceneConfig) -> tuple[Layout, list[dict], float]:
    """Populate and simulate, resampling rejected attempts. Returns (settled layout, rejections, sim time).

    Objects fall in batches of ``cfg.drop_batch``, each batch dropped just above what has already
    settled, as a person tipping a few things at a time onto a table would: dropping a tall pile at once
    made crowded scenes collapse and throw objects off the table.
    """
    rejected = []
    for attempt in range(cfg.max_attempts):
        rng = np.random.default_rng([cfg.seed, attempt])
        plans, appearance, camera = sample_layout(cfg, rng)
        settled: tuple = ()
        sim_time = 0.0
        for start in range(0, len(plans), cfg.drop_batch):
            batch = drop_all(cfg, plans[start : start + cfg.drop_batch], [bounding_sphere(i) for i in settled])
            layout = Layout(settled + batch, appearance, camera)
            result = settle(cfg, layout, compose(cfg, layout).compile())
            sim_time += result.sim_time
            if not result.ok:
                rejected.append({"attempt": attempt, "reason": result.reason, "sim_time": sim_time})
                break
            settled = layout.with_poses(result.poses).instances
        else:
            return Layout(settled, appearance, camera), rejected, sim_time
    reasons = ", ".join(sorted({r["reason"] for r in rejected}))
    raise SceneFailedError(
        f"no valid scene in {cfg.max_attempts} attempts ({reasons}); try fewer objects, a lower --clutter or another --seed"
    )


def make_scene(cfg: SceneConfig) -> Scene:
    """Everything of one scene in memory: settle, render, COCO, grasps, their trials, the sensor model; ``Scene.timings`` holds each stage's wall seconds."""
    clock = _Clock()
    layout, rejected, sim_time = settle_layout(cfg)
    clock.lap("settle")
    spec = compose(cfg, layout)  # fresh spec at the settled poses: what scene.xml holds
    model = spec.compile()
    frame = render(model, layout, cfg.width, cfg.height)
    clock.lap("render")
    coco = coco_for_scene(frame, layout, ids=category_ids(cfg.classes))
    clock.lap("coco")
    grasp_rng = np.random.default_rng([cfg.seed, len(rejected), 1])
    grasps = sample_grasps(cfg, layout, frame.depth, frame.instance_mask, grasp_rng)
    clock.lap("grasps")
    grasps, trials = verify_grasps(cfg, layout, spec, grasps, np.random.default_rng([cfg.seed, len(rejected), 3]))
    clock.lap("trials")
    sensed = noisy_depth(frame.depth, cfg, np.random.default_rng([cfg.seed, len(rejected), 2]))
    clock.lap("sensor")
    return Scene(cfg, layout, spec, frame, coco, grasps, trials, rejected, sim_time, sensed, clock.laps)


class _Clock:
    """Wall time between laps, by stage name."""

    def __init__(self) -> None:
        self.laps: dict[str, float] = {}
        self._t = time.perf_counter()

    def lap(self, name: str) -> None:
        now = time.perf_counter()
        self.laps[name] = self.laps.get(name, 0.0) + now - self._t
        self._t = now


def write_scene(
    scene: Scene, folder: Path, scene_id: str = "scene", index: int = 100, meshes: Path | None = None
) -> dict:
    """Write every file of ``scene`` into ``folder`` (which must exist). Returns the meta dict.

    ``scene_id`` names the Jacquard sub-folder, ``index`` the Cornell file number, ``meshes`` the folder
    scene.xml's meshes are copied to (default ``folder/meshes``)."""
    cfg, frame = scene.cfg, scene.frame
    write_scene_xml(scene.spec, folder, meshes)
    png, tiff = rgb_png(frame.rgb), tiff_bytes(frame.depth)  # the Cornell files are the same images
    write_encoded(folder / "rgb.png", png)
    write_depth(folder, frame.depth, tiff=tiff)
    write_depth(folder, scene.noisy_depth, stem="depth_noisy")
    write_mask(folder / "instance_mask.png", frame.instance_mask)
    write_json(folder / "coco.json", scene.coco)
    write_json(folder / "camera.json", scene.layout.camera.to_json())
    labels = [
        {**g.to_json(), "trial": None if t is None else t.to_json(), "label": _label(t)}
        for g, t in zip(scene.grasps, scene.trials, strict=True)
    ]
    write_json(folder / "grasps.json", {"grasps": labels, "conventions": _GRASP_NOTE})
    rects = [g.rect for g in scene.positives()]
    neg_rects = [g.rect for g in scene.negatives()]
    layouts = {}
    if (cfg.width, cfg.height) == CORNELL_SIZE:
        layouts["cornell"] = write_cornell(
            folder / "cornell", index, frame.rgb, frame.depth, rects, neg_rects, encoded=(png, tiff)
        )
    else:
        layouts["cornell"] = f"skipped: Cornell images are {CORNELL_SIZE[0]}x{CORNELL_SIZE[1]}"
    layouts["jacquard"] = write_jacquard(
        folder / "jacquard", scene_id, 0, frame.rgb, frame.depth, frame.instance_mask, rects
    )
    write_rgb(
        folder / "overlay.png",
        overlay(frame.rgb, frame.instance_mask, scene.layout, scene.coco, scene.positives(), cfg.overlay_grasps),
    )
    meta = _meta(scene, layouts)
    outside = assets.record(i.name for i in scene.layout.instances)
    if outside:  # objects from a user's catalogue root: which folder, and which version of it
        meta["assets"] = outside
    write_json(folder / "meta.json", meta)
    return meta


def _meta(scene: Scene, layouts: dict) -> dict:
    """``meta.json``: format, config, seed, versions, the instances (pose, visible pixels, positive grasps),
    the trial outcomes by object, the label layouts written and what each file holds."""
    cfg, frame = scene.cfg, scene.frame
    vis = visible_pixels(frame)
    per_instance = {
        i.instance_id: sum(g.instance_id == i.instance_id for g in scene.positives()) for i in scene.layout.instances
    }
    outcomes: dict[str, dict[str, int]] = {}
    names = {i.instance_id: i.name for i in scene.layout.instances}
    for g, t in zip(scene.grasps, scene.trials, strict=True):
        if t is not None:
            name = names[g.instance_id]
            outcomes.setdefault(name, {}).setdefault(t.outcome, 0)
            outcomes[name][t.outcome] += 1
    return {
        "format_version": SCENE_FORMAT_VERSION,
        "config": cfg,
        "seed": cfg.seed,
        "versions": versions(),
        "rejected_attempts": scene.attempts,
        "sim_time_s": scene.sim_time,
        "instances": [
            {
                "instance_id": i.instance_id,
                "name": i.name,
                "named": i.named,
                "pos": rounded(i.pos, METRE_DECIMALS),
                "quat_wxyz": rounded(i.quat, METRE_DECIMALS),
                "visible_pixels": vis.get(i.instance_id, 0),
                "grasps": per_instance[i.instance_id],
            }
            for i in scene.layout.instances
        ],
        "grasp_trials": outcomes,
        "grasp_layouts": layouts,
        "files": {
            "scene.xml": "the settled scene (MJCF), meshes/ beside it",
            "rgb.png": "RGB, 8-bit",
            "depth.tiff": "float32 depth, metres along the optical axis",
            "depth.png": "uint16 depth, millimetres",
            "depth_noisy.tiff": "float32 depth with the sensor model (scenegen/sensor.py), 0 = dropout",
            "depth_noisy.png": "the same in uint16 millimetres",
            "instance_mask.png": "uint16, 0 = background, else instance_id",
            "coco.json": "COCO instances: visible RLE masks; amodal masks in amodal_segmentation",
            "grasps.json": "grasp labels with 3-D contacts; label 1/0 (null: simulation diverged) and the trial (null: untried)",
            "camera.json": "intrinsics K and world_from_camera (OpenCV frame)",
            "overlay.png": "masks, boxes and grasps drawn on the RGB",
        },
    }


_GRASP_NOTE = (
    "rect: pixels (x right, y down); angle: closing direction, radians from +x towards +y, in [-pi/2, pi/2); "
    "opening: rectangle length along the closing direction; jaw: finger width in pixels. 3-D values: world frame, metres."
)


def _label(trial: Trial | None) -> int | None:
    """1: positive (succeeded, or untried analytic), 0: negative, None: its simulation diverged."""
    if trial is not None and trial.outcome == "unstable":
        return None
    return int(trial is None or trial.success)


def build_scene(cfg: SceneConfig, out: Path, overwrite: bool = False) -> Path:
    """Make one scene and write it to ``out`` atomically. Returns ``out``."""
    out = Path(out)
    if cfg.grasp_trials > 0:  # the trials' gripper, before the scene is settled and rendered
        check_menagerie(GRIPPER_MODEL)
    with atomic_output_dir(out, overwrite=overwrite) as tmp:  # checks --out before the work starts
        scene = make_scene(cfg)
        write_scene(scene, tmp)
        write_json(tmp / "provenance.json", provenance())  # apart from meta.json, whose bytes the seed fixes
    return out

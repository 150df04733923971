"""Seeded grasp trials: (scene, target) -> plan -> robot pose -> execution -> outcome, and their summary.

Trial ``(class c, clutter k, repeat t)`` of a run with seed ``S`` builds the scenegen scene of seed
``SeedSequence([S, index of c in the five classes, k, t])`` holding ``c`` (the named target) and ``k``
random distractors (which may include another ``c``: lifting any instance of the class counts). The
results file holds only what the seed determines; wall times go to ``timing.json``.
"""

from __future__ import annotations

import time
import zlib
from dataclasses import dataclass, field
from math import sqrt
from typing import ClassVar

import numpy as np

import assets
from grasp_eval.execute import ExecConfig, Executor
from grasp_eval.grasp_pose import NoDepthError, grasp_pose
from grasp_eval.planners import GRASP_CHOICES, Observation, Planner
from grasp_eval.robot import RobotConfig
from graspkit.formats.categories import CATEGORY_IDS
from perception.dgbcm import NO_GRASP_IN_BOX


@dataclass(frozen=True)
class RunConfig:
    RECORD_IF_SET: ClassVar[tuple[str, ...]] = ("distractors",)

    planner: str = "oracle"
    objects: tuple[str, ...] = tuple(CATEGORY_IDS)
    trials: int = 10  # per class and clutter level
    clutter: tuple[int, ...] = (0, 3, 6)
    seed: int = 0
    suite: str | None = None  # "nightly" for the fixed, versioned suite
    robot: RobotConfig = field(default_factory=RobotConfig)
    execution: ExecConfig = field(default_factory=ExecConfig)
    grasp_trials: int = 3  # scenegen's simulated label trials per object (the oracle's labels)
    hand_eye: str = "true"  # T_rc: "true" (the simulation's) or "calibrated" (grasp_eval.calibration, per scene camera)
    pictures: int = 6  # trials drawn in the report
    grasp_weights: str | None = None  # DG-BCM planners: grasp-network weights (default: the shipped ones)
    detector_weights: str | None = None  # DG-BCM planners: SOLOv2 weights (default: the shipped ones)
    distractors: tuple[str, ...] = ()  # catalogue objects the clutter is drawn from (default: the paper's five)
    grasp_choice: str = "footprint"  # DG-BCM planners: "footprint" (the open gripper must fit) or "best" (the paper's)

    def __post_init__(self) -> None:
        from graspkit.errors import UserError

        if not self.objects:
            raise UserError("--objects needs at least one name")
        if len(set(self.objects)) != len(self.objects):
            raise UserError("an object is named twice in --objects; name each once (--trials sets how many a class)")
        assets.check_names(self.objects, "--objects")
        assets.check_names(self.distractors, "--distractors")
        if self.trials < 1:
            raise UserError(f"--trials must be >= 1, got {self.trials}")
        if not self.clutter or any(not 0 <= k <= 12 for k in self.clutter):
            got = ",".join(map(str, self.clutter)) or "none"
            raise UserError(f"--clutter must be levels from 0 to 12 like 0,3,6, got {got}")
        if self.seed < 0:
            raise UserError(f"--seed must be >= 0, got {self.seed}")
        if self.grasp_choice not in GRASP_CHOICES:
            raise UserError(f"--grasp-choice must be one of {', '.join(GRASP_CHOICES)}, got {self.grasp_choice!r}")
        if self.hand_eye not in ("true", "calibrated"):
            raise UserError(f"--hand-eye must be true or calibrated, got {self.hand_eye!r}")

    def trial_keys(self) -> list[tuple[str, int, int]]:
        """Every trial as (target object, clutter level, repeat), in run order."""
        return [(c, k, t) for c in self.objects for k in self.clutter for t in range(self.trials)]

    def scene_seed(self, target: str, clutter: int, repeat: int) -> int:
        """The seed of a trial's scene: the five by their index (as always), any other class by a hash of
        its name; an object of one of the five's classes (``reconstructed/cola``) shares its class's scenes."""
        cls = assets.class_of(target)
        key = list(CATEGORY_IDS).index(cls) if cls in CATEGORY_IDS else zlib.crc32(cls.encode()) + len(CATEGORY_IDS)
        ss = np.random.SeedSequence([self.seed, key, clutter, repeat])
        return int(ss.generate_state(1)[0] & 0x7FFFFFFF)


@dataclass
class TrialResult:
    record: dict  # deterministic: what results.jsonl holds
    timing: dict  # seconds
    pictures: dict = field(default_factory=dict)  # name -> image


def _record(scene, planner: Planner, target: str, clutter: int, repeat: int, seed: int) -> dict:
    """A trial's record before the plan: what was asked and what the scene holds."""
    record = {
        "target": target,
        "clutter": clutter,
        "repeat": repeat,
        "scene_seed": seed,
        "planner": planner.name,
        "instances": [i.name for i in scene.layout.instances],
    }
    named = {i.instance_id for i in scene.layout.instances if i.name == target}
    if not any(g.instance_id in named for g in scene.grasps):  # recorded only then: other records keep their bytes
        record["no_grasp_label"] = True  # no grasp of the target passed the labeller's checks (scenegen.grasps)
    return record


def run_trial(
    cfg: RunConfig, planner: Planner, target: str, clutter: int, repeat: int, pictures: bool = False
) -> TrialResult:
    """One trial (class ``target``, ``clutter`` distractors, repeat ``repeat``): the seeded scene, the planner's grasp, the pose in the robot frame and its execution on the Gen3."""
    from scenegen.config import SceneConfig
    from scenegen.scene import make_scene

    t0 = time.perf_counter()
    seed = cfg.scene_seed(target, clutter, repeat)
    # Only the oracle reads the simulated grasp labels; the frames do not depend on them (same RGB and depth).
    trials = cfg.grasp_trials if getattr(planner, "needs_labels", False) else 0
    scene = make_scene(
        SceneConfig(objects=(target,), clutter=clutter, seed=seed, grasp_trials=trials, distractors=cfg.distractors)
    )
    t_scene = time.perf_counter() - t0
    record = _record(scene, planner, target, clutter, repeat, seed)
    # What the robot's sensor gives: RGB and the structured-light depth model (noise, dropout).
    obs = Observation(scene.frame.rgb, scene.noisy_depth, scene.layout.camera.K, truth=scene)
    t1 = time.perf_counter()
    plan = planner.plan(obs, target)
    t_plan = time.perf_counter() - t1
    timing = {"scene_s": t_scene, "plan_s": t_plan, "ik_s": 0.0, "sim_s": 0.0}
    timing.update({k: plan.info[k] for k in ("detect_s", "grasp_net_s") if k in plan.info})
    if "detections" in plan.info:  # DG-BCM: what the detector saw (label, score)
        record["detections"] = plan.info["detections"]
    if "footprint" in plan.info:  # DG-BCM: which candidate was taken, and whether the open gripper fits there
        record["footprint"] = plan.info["footprint"]
    out = TrialResult(record, timing)
    if pictures:
        out.pictures["camera"] = scene.frame.rgb
        out.pictures["plan"] = plan
    if plan.rect is None:
        record.update(outcome=plan.cause, grasp=None)
        timing["wall_s"] = time.perf_counter() - t0
        return out
    record["grasp"] = {**plan.rect.to_json(), "quality": round(plan.quality, 4)}
    classes = {i.instance_id: i.name for i in scene.layout.instances}
    ex = Executor(scene.spec, classes, cfg.robot, cfg.execution)
    # Camera to robot: the hand-eye transform T_rc, the simulation's own or estimated from board views.
    robot_from_camera = np.linalg.inv(ex.world_from_robot) @ scene.layout.camera.world_from_camera
    if cfg.hand_eye == "calibrated":
        from grasp_eval.calibration import calibrate

        t2 = time.perf_counter()
        cal = calibrate(scene.layout.camera, scene.cfg.width, scene.cfg.height, cfg.robot, np.random.default_rng(seed))
        timing["calibration_s"] = time.perf_counter() - t2
        robot_from_camera = cal.robot_from_camera
        record["hand_eye"] = {
            "views": cal.views,
            "translation_error_mm": round(cal.translation_error_mm, 3),
            "rotation_error_deg": round(cal.rotation_error_deg, 4),
        }
    table_z = scene.cfg.table_height - cfg.robot.base_pos[2]
    try:
        pose = grasp_pose(plan.rect, obs.depth, scene.layout.camera.K, robot_from_camera, table_z, plan.depth)
    except NoDepthError as e:
        record.update(outcome="no depth", detail=str(e))
        timing["wall_s"] = time.perf_counter() - t0
        return out
    result = ex.execute(pose.alternatives, target, np.random.default_rng(seed), frames=pictures)
    lifted = [classes[i] for i in result.lifted]
    record.update(
        outcome=result.outcome,
        detail=result.detail,
        lifted=lifted,
        target_rise_m=round(result.target_rise, 4),
        approach=result.approach,
        motion=result.motion,
        tool_pose_robot=np.round(pose.grasp if result.approach != "vertical" else pose.vertical[0], 5).tolist(),
    )
    timing.update(ik_s=result.ik_s, sim_s=result.sim_s, wall_s=time.perf_counter() - t0)
    out.pictures.update(result.frames)
    return out


def wilson(successes: int, n: int, z: float = 1.96) -> tuple[float, float]:
    """95% Wilson score interval of a success rate."""
    if n == 0:
        return (0.0, 1.0)
    p = successes / n
    den = 1 + z * z / n
    centre = (p + z * z / (2 * n)) / den
    half = z * sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / den
    return (max(0.0, centre - half), min(1.0, centre + half))


def _rate(records: list[dict]) -> dict:
    n = len(records)
    k = sum(r["outcome"] == "success" for r in records)
    lo, hi = wilson(k, n)
    return {
        "trials": n,
        "successes": k,
        "success_rate": round(k / n, 4) if n else None,
        "ci95": [round(lo, 4), round(hi, 4)],
    }


def summarise(cfg: RunConfig, records: list[dict], timings: list[dict]) -> dict:
    """``summary.json`` of a run: success rates overall, per class, per clutter level and both, with 95% Wilson intervals, failure causes and timing."""
    causes: dict[str, int] = {}
    for r in records:
        if r["outcome"] != "success":
            causes[r["outcome"]] = causes.get(r["outcome"], 0) + 1
    per_class = {c: _rate([r for r in records if r["target"] == c]) for c in cfg.objects}
    per_clutter = {str(k): _rate([r for r in records if r["clutter"] == k]) for k in cfg.clutter}
    per_class_clutter = {
        c: {str(k): _rate([r for r in records if r["target"] == c and r["clutter"] == k]) for k in cfg.clutter}
        for c in cfg.objects
    }
    overall = _rate(records)
    cal = [r["hand_eye"] for r in records if "hand_eye" in r]
    hand_eye = (
        {
            "calibrated_scenes": len(cal),
            "median_translation_error_mm": round(float(np.median([c["translation_error_mm"] for c in cal])), 3),
            "max_translation_error_mm": round(float(np.max([c["translation_error_mm"] for c in cal])), 3),
            "median_rotation_error_deg": round(float(np.median([c["rotation_error_deg"] for c in cal])), 4),
        }
        if cal
        else "true transform"
    )
    wall = [t["wall_s"] for t in timings]
    chose = [r["footprint"] for r in records if "footprint" in r]
    footprint = (
        {
            "not_the_best": sum(f["rank"] > 1 and f["clear"] for f in chose),  # a lower candidate fitted
            "turned": sum(bool(f["turned_deg"]) for f in chose),
            "none_fits": sum(not f["clear"] for f in chose),
        }
        if chose
        else None
    )
    out = {
        "planner": cfg.planner,
        "suite": cfg.suite,
        "seed": cfg.seed,
        "grasp_choice": cfg.grasp_choice if cfg.planner.startswith("dgbcm") else None,
        "footprint": footprint,
        "success_rate": overall["success_rate"],
        "overall": overall,
        "per_class": per_class,
        "per_clutter": per_clutter,
        "per_class_clutter": per_class_clutter,
        "failure_causes": dict(sorted(causes.items(), key=lambda kv: -kv[1])),
        "wrong_object_lifts": sum(r["outcome"] == "wrong object" for r in records),
        "hand_eye": hand_eye,
        "timing_s": {
            "median_wall_per_trial": round(float(np.median(wall)), 3) if wall else None,
            "total_wall": round(float(np.sum(wall)), 1),
            **{
                f"median_{k}": round(float(np.median([t[k] for t in timings])), 4)
                for k in ("scene_s", "plan_s", "detect_s", "grasp_net_s", "ik_s", "sim_s")
                if all(k in t for t in timings) and timings
            },
        },
    }
    # A class none of whose scenes had a grasp label (or, for the oracle, which plans from them, none that its
    # simulated trial kept) is beyond the gripper or the labelling: its 0% says so, not anything about a planner.
    unlabelled = [
        c
        for c in cfg.objects
        if per_class[c]["trials"]
        and all(
            r.get("no_grasp_label") or (cfg.planner == "oracle" and r["outcome"] == NO_GRASP_IN_BOX)
            for r in records
            if r["target"] == c
        )
    ]
    if unlabelled:  # recorded only when there is one: summaries without it keep their bytes
        from scenegen.grasps import no_grasp_reason

        out["warnings"] = [
            f"no scene had a labelled grasp of {c} ({no_grasp_reason(c)}): its 0% rates the object, not a planner"
            for c in unlabelled
        ]
    return out

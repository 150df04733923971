"""Dataset jobs: many labelled scenes, sharded, resumable and deterministic.

Scene ``i`` depends only on ``(seed, i)`` (and, if it has to be retried, the retry number), so any
subset can be made anywhere with the same result. Scenes are built in shards of ``shard_size``
consecutive ids; a shard is written to a temporary folder and renamed when complete, with a manifest
(scene ids, file checksums, config, versions). Running the same command again skips complete shards,
so an interrupted job (Ctrl-C, kill -9, a worker crash, a full disk) finishes only what is missing.
When every shard exists, the splits are merged from them deterministically.

Layout of ``DIR``::

    dataset.json              content config, split assignment, versions (what makes the bytes)
    shards/shard-NNNNN/       scene-IIIIII/ folders (as `scenegen build` writes), meshes/, manifest.json
    <split>/coco.json         COCO instances of the split; images/ holds rgb, depth, masks, grasps
    <split>/cornell/NN/...    the Cornell layout;  <split>/jacquard/<scene-id>/...  the Jacquard layout
    summary.json, contact_sheet.png
    logs/                     run logs (not part of the dataset's bytes)

Splits are by scene: a seeded permutation of the scene ids cut at the split fractions.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import time
from collections import Counter
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, ClassVar

import numpy as np

import assets
from graspkit.errors import EnvironmentFaultError, UserError
from graspkit.files import check_output_dir, imwrite, job_lock, read_json, staged_dir, write_text
from graspkit.formats.categories import CATEGORY_IDS, category_ids, coco_categories
from graspkit.formats.grasp import GraspRect, cornell_text
from graspkit.provenance import dumps, provenance, source, versions, write_json

if TYPE_CHECKING:
    from scenegen.config import SceneConfig

SPLITS = ("train", "val", "test")
MAX_RETRIES = 3  # derived seeds tried for a scene whose build fails (physics blow-up, render failure)
DATASET_FORMAT_VERSION = 2
CORNELL_ITEMS = ("per-image", "per-instance")
CORNELL_WINDOW = 224  # px: GR-ConvNet's Cornell crop


@dataclass(frozen=True)
class DatasetConfig:
    """What a dataset holds. Execution settings (workers, executor) are not part of it: they do not
    change a single byte of the result."""

    RECORD_IF_SET: ClassVar[tuple[str, ...]] = ("distractors", "cornell_items")

    objects: tuple[str, ...]
    scenes: int
    seed: int = 0
    clutter: tuple[int, int] = (0, 4)  # distractors per scene, drawn uniformly in this range
    split: tuple[float, float, float] = (0.8, 0.1, 0.1)
    shard_size: int = 100
    width: int = 640
    height: int = 480
    grasp_trials: int = 3  # analytic grasps per instance tried in simulation (SceneConfig.grasp_trials)
    grasp_turned_trials: int = 1
    distractors: tuple[str, ...] = ()  # catalogue objects the clutter is drawn from (default: the paper's five)
    # Cornell items of a split: "per-image" (one item a frame, every rectangle in it) or "per-instance"
    # (one item per object instance with grasps: the frame, and the rectangles inside a CORNELL_WINDOW px
    # window centred on the instance; for readers that crop around the mean rectangle, as GR-ConvNet's).
    cornell_items: str = "per-image"

    def __post_init__(self) -> None:
        if self.cornell_items not in CORNELL_ITEMS:
            raise UserError(f"--cornell-items must be one of {', '.join(CORNELL_ITEMS)}, got {self.cornell_items!r}")
        if not self.objects:
            raise UserError(f"no objects given; pass --objects with names from: {','.join(assets.all_names())}")
        assets.check_names(self.objects, "--objects")
        assets.check_names(self.distractors, "--distractors")
        if self.scenes < 1:
            raise UserError(f"--scenes must be >= 1, got {self.scenes}")
        if self.seed < 0:
            raise UserError(f"--seed must be >= 0, got {self.seed}")
        if len(self.split) != 3 or not all(f >= 0 for f in self.split) or not abs(sum(self.split) - 1.0) <= 1e-6:
            raise UserError(f"--split needs three fractions >= 0 that add up to 1 (train,val,test), got {self.split}")
        lo, hi = self.clutter
        if not 0 <= lo <= hi <= 12:
            raise UserError(f"--clutter must be K or LO-HI with 0 <= LO <= HI <= 12, got {lo}-{hi}")
        if self.shard_size < 1:
            raise UserError("--shard-size must be >= 1")

    @property
    def classes(self) -> tuple[str, ...]:
        """The classes its scenes may show: its objects' and its distractors' (COCO categories)."""
        names = (*self.objects, *(self.distractors or assets.names()))
        return tuple(dict.fromkeys(assets.class_of(n) for n in names))

    @property
    def n_shards(self) -> int:
        """Shards the scenes fill (the last may be short)."""
        return -(-self.scenes // self.shard_size)

    def shard_scenes(self, j: int) -> range:
        """Scene ids of shard ``j``."""
        return range(j * self.shard_size, min(self.scenes, (j + 1) * self.shard_size))


def scene_id(i: int) -> str:
    """Scene ``i``'s folder name, ``scene-NNNNNN``."""
    return f"scene-{i:06d}"


def scene_config(cfg: DatasetConfig, i: int, retry: int = 0) -> SceneConfig:
    """The SceneConfig of scene ``i`` (retry ``retry``): a function of (seed, i, retry) only."""
    from scenegen.config import SceneConfig

    rng = np.random.default_rng([cfg.seed, i, retry])
    k = int(rng.integers(1, len(cfg.objects) + 1))
    chosen = set(rng.choice(len(cfg.objects), size=k, replace=False).tolist())
    named = tuple(o for j, o in enumerate(cfg.objects) if j in chosen)
    clutter = int(rng.integers(cfg.clutter[0], cfg.clutter[1] + 1))
    seed = int(np.random.SeedSequence([cfg.seed, i, retry]).generate_state(1)[0] & 0x7FFFFFFF)
    return SceneConfig(
        objects=named,
        seed=seed,
        clutter=clutter,
        width=cfg.width,
        height=cfg.height,
        grasp_trials=cfg.grasp_trials,
        grasp_turned_trials=cfg.grasp_turned_trials,
        distractors=cfg.distractors,
    )


def split_assignment(cfg: DatasetConfig) -> dict[str, list[int]]:
    """Scene ids of each split: a permutation seeded by ``cfg.seed``, cut at the split fractions."""
    perm = np.random.default_rng([cfg.seed, 2**31 - 1]).permutation(cfg.scenes)
    n_train = round(cfg.split[0] * cfg.scenes)
    n_val = round(cfg.split[1] * cfg.scenes)
    if cfg.split[2] == 0:
        n_val = cfg.scenes - n_train
    cuts = {"train": perm[:n_train], "val": perm[n_train : n_train + n_val], "test": perm[n_train + n_val :]}
    return {k: sorted(int(i) for i in v) for k, v in cuts.items()}


def _sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def shard_dir(out: Path, j: int) -> Path:
    """Shard ``j``'s folder: ``out/shards/shard-NNNNN``."""
    return out / "shards" / f"shard-{j:05d}"


def scene_dir(cfg: DatasetConfig, out: Path, i: int) -> Path:
    """Folder of scene ``i`` inside its shard."""
    return shard_dir(out, i // cfg.shard_size) / scene_id(i)


def shard_complete(out: Path, j: int) -> bool:
    """Whether shard ``j`` is finished: its manifest exists (it is written last, then the folder renamed)."""
    return (shard_dir(out, j) / "manifest.json").is_file()


def build_shard(cfg: DatasetConfig, j: int, out: Path, progress: Any = None) -> Path:
    """Build shard ``j`` (scene ids ``j * shard_size`` ...) into ``out/shards``; skip if complete.

    A scene whose build raises (no settled drop in its attempts, a physics blow-up, a render failure) is
    retried with a derived seed, up to MAX_RETRIES times, and every retry is logged in the manifest.
    """
    from scenegen.scene import SCENE_FORMAT_VERSION, make_scene, write_scene

    final = shard_dir(out, j)
    if shard_complete(out, j):
        return final
    with staged_dir(final, marker=False) as tmp:
        scenes, retries = [], []
        for i in cfg.shard_scenes(j):
            for retry in range(MAX_RETRIES + 1):
                scfg = scene_config(cfg, i, retry)
                try:
                    scene = make_scene(scfg)
                    break
                except Exception as exc:  # any failure of one scene: retry it with a derived seed, logged
                    retries.append({"scene": i, "retry": retry, "error": f"{type(exc).__name__}: {exc}"})
            else:
                raise UserError(f"scene {i} failed {MAX_RETRIES + 1} times: {retries[-1]['error']}")
            sid = scene_id(i)
            (tmp / sid).mkdir()
            meta = write_scene(scene, tmp / sid, scene_id=sid, meshes=tmp / "meshes")
            scenes.append(
                {
                    "scene": i,
                    "id": sid,
                    "retry": retry,
                    "config": scfg,  # recorded as write_json records dataclasses
                    "instances": [(m["name"], m["named"], m["visible_pixels"], m["grasps"]) for m in meta["instances"]],
                    "rejected": [r["reason"] for r in meta["rejected_attempts"]],
                    "grasp_trials": meta["grasp_trials"],
                }
            )
            if progress is not None:
                progress.put(1)
        files = {str(p.relative_to(tmp)): _sha256(p) for p in sorted(tmp.rglob("*")) if p.is_file()}
        write_json(
            tmp / "manifest.json",
            {
                "shard": j,
                "scene_format_version": SCENE_FORMAT_VERSION,
                "scenes": scenes,
                "retries": retries,
                "files": files,
                "config": cfg,
                "versions": versions(),
            },
        )
    return final


def _record_builder(out: Path, todo: list[int]) -> None:
    """``out/provenance.json``: which commit (and tool versions) built which shards, kept apart from the
    manifests, whose bytes the seed fixes. Written before the shards run: this run claims ``todo`` (none
    of them is complete, so an earlier run that claimed one did not finish it). A run killed and resumed
    at one commit records what a run straight through does."""
    path = out / "provenance.json"
    runs = read_json(path, "dataset provenance record")["built_by"] if path.exists() else []
    me, claimed = provenance(), set(todo)
    for run in runs:
        run["shards"] = sorted(set(run["shards"]) - claimed)
    mine = next((r for r in runs if {k: r[k] for k in me} == me), None)
    if mine is None:
        mine = {**me, "shards": []}
        runs.append(mine)
    mine["shards"] = sorted({*mine["shards"], *claimed})
    write_text(path, dumps({"built_by": [r for r in runs if r["shards"]]}))  # a run that built nothing: none


def _link(src: Path, dst: Path) -> None:
    """Hard link (no extra disk) where the file system allows it, else a copy."""
    try:
        os.link(src, dst)
    except OSError:
        shutil.copyfile(src, dst)


def merge_split(cfg: DatasetConfig, out: Path, split: str, ids: list[int]) -> dict:
    """Write ``out/split`` from the shards (atomically). Returns the split's statistics."""
    with staged_dir(out / split, marker=False) as tmp:
        images = tmp / "images"
        images.mkdir()
        coco = {
            "info": {"description": f"graspkit scenegen dataset, split {split}"},
            "licenses": [],
            "images": [],
            "annotations": [],
            "categories": coco_categories(category_ids(cfg.classes)),
        }
        cornell_map: dict[str, str] = {}  # Cornell stem -> scene id
        cornell_instances: dict[str, int] = {}  # per-instance items: stem -> instance id
        ann_id = 0
        for i in ids:
            sid = scene_id(i)
            src = scene_dir(cfg, out, i)
            for name, new in (
                ("rgb.png", "rgb.png"),
                ("depth.tiff", "depth.tiff"),
                ("depth.png", "depth.png"),
                ("depth_noisy.tiff", "depth_noisy.tiff"),
                ("instance_mask.png", "mask.png"),
                ("grasps.json", "grasps.json"),
                ("camera.json", "camera.json"),
            ):
                _link(src / name, images / f"{sid}_{new}")
            scene_coco = json.loads((src / "coco.json").read_text())
            coco["images"].append(
                {
                    "id": i + 1,
                    "file_name": f"images/{sid}_rgb.png",
                    "width": cfg.width,
                    "height": cfg.height,
                    "depth_file": f"images/{sid}_depth.tiff",
                    "scene_id": sid,
                }
            )
            for ann in scene_coco["annotations"]:
                ann_id += 1
                coco["annotations"].append({**ann, "id": ann_id, "image_id": i + 1})
            for stem, iid in _cornell_items(cfg, src, tmp / "cornell", 100 + len(cornell_map)):
                cornell_map[stem] = sid
                if iid is not None:
                    cornell_instances[stem] = iid
            jq = tmp / "jacquard" / sid
            jq.mkdir(parents=True)
            for f in sorted((src / "jacquard" / sid).iterdir()):
                _link(f, jq / f.name)
        write_json(tmp / "coco.json", coco)
        record = {"split": split, "scene_ids": [scene_id(i) for i in ids], "cornell": cornell_map}
        if cfg.cornell_items != "per-image":
            record |= {"cornell_items": cfg.cornell_items, "cornell_instances": cornell_instances}
        write_json(tmp / "split.json", record)
    return {"scenes": len(ids), "annotations": ann_id}


def _cornell_items(cfg: DatasetConfig, src: Path, folder: Path, first: int) -> list[tuple[str, int | None]]:
    """Write the Cornell items of scene folder ``src`` into ``folder``, numbered from ``first``.
    Returns (stem, instance id or None for a whole-frame item) of each item written."""
    frame = src / "cornell" / "01"
    if cfg.cornell_items == "per-image":
        items: list[tuple[int | None, str, str]] = [
            (None, (frame / "pcd0100cpos.txt").read_text(), (frame / "pcd0100cneg.txt").read_text())
        ]
    else:
        items = _instance_items(cfg, src)
    out = []
    for n, (iid, pos, neg) in enumerate(items):
        index = first + n
        if index > 9999:
            raise UserError("the Cornell layout numbers at most 9900 items a split; use a smaller split")
        sub = folder / f"{index // 100:02d}"
        sub.mkdir(parents=True, exist_ok=True)
        stem = f"pcd{index:04d}"
        _link(frame / "pcd0100r.png", sub / f"{stem}r.png")
        _link(frame / "pcd0100d.tiff", sub / f"{stem}d.tiff")
        (sub / f"{stem}cpos.txt").write_text(pos)
        (sub / f"{stem}cneg.txt").write_text(neg)
        out.append((stem, iid))
    return out


def _instance_items(cfg: DatasetConfig, src: Path) -> list[tuple[int | None, str, str]]:
    """(instance id, cpos text, cneg text) for each instance of scene folder ``src`` that gets positives.

    An item starts from the CORNELL_WINDOW px window centred on the instance's visible box and keeps the
    rectangles wholly inside it; the window then moves to where a reader that crops around the mean
    corner of the positives (GR-ConvNet's Cornell loader) would put it, until the two agree, so that
    every rectangle of the item lies inside that reader's crop."""
    labels = read_json(src / "grasps.json", "grasp labels")["grasps"]
    boxes = {a["instance_id"]: a["bbox"] for a in read_json(src / "coco.json", "scene COCO file")["annotations"]}
    rects = [(GraspRect(**g["rect"]), g["label"]) for g in labels if g["label"] is not None]
    corners = np.array([r.corners() for r, _ in rects]).reshape(-1, 4, 2)
    positive = np.array([label == 1 for _, label in rects], bool)
    items = []
    for iid in sorted(boxes):
        x, y, w, h = boxes[iid]
        left, top = _window(x + w / 2, y + h / 2, cfg)
        chosen = None
        for _ in range(10):
            inside = _inside(corners, left, top)
            if not (inside & positive).any():
                break  # the window lost every positive: no item (rare)
            if chosen is not None and (inside == chosen).all():  # the reader's crop holds them all
                pos = [r for (r, _), c, p in zip(rects, chosen, positive, strict=True) if c and p]
                neg = [r for (r, _), c, p in zip(rects, chosen, positive, strict=True) if c and not p]
                items.append((iid, cornell_text(pos), cornell_text(neg)))
                break
            chosen = inside
            # GR-ConvNet: corners rounded to whole pixels as read, their mean truncated to an int.
            mean = np.round(np.round(corners[inside & positive], 2)).reshape(-1, 2).mean(axis=0)
            left, top = _window(mean[0], mean[1], cfg, centred=False)
    return items


def _window(cx: float, cy: float, cfg: DatasetConfig, centred: bool = True) -> tuple[int, int]:
    """(left, top) of the CORNELL_WINDOW window around (cx, cy), kept inside the frame, as GR-ConvNet
    computes its crop from an integer centre."""
    half = CORNELL_WINDOW // 2
    cx, cy = (round(cx), round(cy)) if centred else (int(cx), int(cy))
    return max(0, min(cx - half, cfg.width - CORNELL_WINDOW)), max(0, min(cy - half, cfg.height - CORNELL_WINDOW))


def _inside(corners: np.ndarray, left: int, top: int) -> np.ndarray:
    """(N,) whether each rectangle's corners (N, 4, 2) lie in the window, 1 px in from its edges."""
    x, y = corners[..., 0], corners[..., 1]
    lo_x, lo_y = left + 1, top + 1
    return ((x >= lo_x) & (x <= left + CORNELL_WINDOW - 2) & (y >= lo_y) & (y <= top + CORNELL_WINDOW - 2)).all(axis=1)


def summarise(cfg: DatasetConfig, out: Path, splits: dict[str, list[int]]) -> dict:
    """``summary.json``'s counts from the shard manifests: scenes, instances and grasps per class, simulated trial outcomes, rejected drops and retries."""
    instances, grasps, rejected, named = Counter(), Counter(), Counter(), Counter()
    retries = []
    trials: dict[str, Counter] = {}
    for j in range(cfg.n_shards):
        man = json.loads((shard_dir(out, j) / "manifest.json").read_text())
        retries += man["retries"]
        for s in man["scenes"]:
            rejected.update(s["rejected"])
            for name, is_named, _visible, n_grasps in s["instances"]:
                instances[name] += 1
                named[name] += is_named
                grasps[name] += n_grasps
            for name, outcomes in s["grasp_trials"].items():
                trials.setdefault(name, Counter()).update(outcomes)
    return {
        "scenes": cfg.scenes,
        "splits": {k: len(v) for k, v in splits.items()},
        "instances_per_class": dict(sorted(instances.items())),
        "named_instances_per_class": dict(sorted(named.items())),
        "grasps_per_class": dict(sorted(grasps.items())),
        "grasp_trials_per_class": {
            k: {
                "tried": sum(v.values()),
                "success_rate": round(v["success"] / max(sum(v.values()), 1), 4),
                **dict(sorted(v.items())),
            }
            for k, v in sorted(trials.items())
        },
        "rejected_drops": dict(sorted(rejected.items())),
        "retried_scenes": retries,
    }


def contact_sheet(out: Path, ids: list[int], cfg: DatasetConfig, cols: int = 4, rows: int = 3) -> None:
    """``contact_sheet.png``: the overlays of the first scenes, half size, labelled."""
    import cv2

    from graspkit.drawing import tile

    tiles = []
    for i in ids[: cols * rows]:
        img = cv2.imread(str(scene_dir(cfg, out, i) / "overlay.png"))
        img = cv2.resize(img, (img.shape[1] // 2, img.shape[0] // 2), interpolation=cv2.INTER_AREA)
        cv2.putText(img, scene_id(i), (6, 18), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (255, 255, 255), 1, cv2.LINE_AA)
        tiles.append(img)
    if not tiles:
        return
    imwrite(out / "contact_sheet.png", tile(tiles, cols))


def _check_shard_formats(out: Path) -> None:
    """Finished shards must have been made by this scene format: a resumed dataset is all of one kind."""
    from scenegen.scene import SCENE_FORMAT_VERSION

    for manifest in sorted((out / "shards").glob("shard-*/manifest.json")):
        made = read_json(manifest, "shard manifest").get("scene_format_version")
        if made != SCENE_FORMAT_VERSION:
            raise UserError(
                f"{manifest.parent} was made by scene format {made or 'before 7'} and this graspkit writes "
                f"{SCENE_FORMAT_VERSION}; finish {out} with the graspkit that began it, or choose another --out"
            )


def _check_same_assets(then: dict, now: dict, out: Path) -> None:
    """A resumed dataset's objects from outside the shipped catalogue must be the ones it began with (their
    ``asset.json`` hashes): an object re-imported under its name meanwhile would mix two objects in one dataset."""
    for name in sorted(set(then) | set(now)):
        old, new = then.get(name, {}), now.get(name, {})
        if old.get("asset_json_sha256") != new.get("asset_json_sha256"):
            where = new.get("folder") or old.get("folder") or "the shipped catalogue"
            raise UserError(
                f"{out} was begun with another {name!r} than the one in {where} now (its asset.json changed); "
                "finish it with the asset it began with, or choose another --out"
            )


def _check_existing(cfg: DatasetConfig, out: Path) -> None:
    if out.exists() and not out.is_dir():
        raise UserError(f"--out {out} is a file, not a folder; choose another --out (nothing was changed)")
    record = out / "dataset.json"
    if record.is_file():
        made = read_json(record, "dataset record")
        if made.get("config") != json.loads(dumps(cfg)):
            raise UserError(
                f"{out} holds a dataset made with other settings; rerun with those, or choose another --out"
            )
        _check_same_assets(made.get("assets", {}), assets.record((*cfg.objects, *cfg.distractors)), out)
        _check_shard_formats(out)
    elif out.exists() and any(p.name != "logs" for p in out.iterdir()):
        raise UserError(f"{out} exists and is not a scenegen dataset; choose another --out")
    else:
        check_output_dir(out)  # not the current folder, and writable


def _longest_first(cfg: DatasetConfig, shards: list[int]) -> list[int]:
    """``shards`` in the order a pool should start them: the most objects first (a scene's cost grows with
    its objects), so that the last shards to finish are short ones and no worker idles long at the end.
    The order changes no byte: each shard depends only on (seed, its scene ids)."""

    def objects(j: int) -> int:
        return sum(scene_config(cfg, i).n_instances for i in cfg.shard_scenes(j))

    return sorted(shards, key=lambda j: (-objects(j), j))


def run_shards(
    cfg: DatasetConfig, out: Path, todo: list[int], workers: int, executor: str, ray_address: str | None
) -> None:
    """Build the shards ``todo`` with a local process pool (default) or Ray, showing progress."""
    from tqdm import tqdm

    total = sum(len(cfg.shard_scenes(j)) for j in todo)
    bar = tqdm(total=total, unit="scene", desc="scenes", smoothing=0.1)
    try:
        if executor == "ray":
            _run_ray(cfg, out, todo, workers, ray_address, bar)
        elif workers == 1:
            for j in todo:
                build_shard(cfg, j, out, _BarProgress(bar))  # the bar moves scene by scene
        else:
            _run_pool(cfg, out, todo, workers, bar)
    finally:
        bar.close()


class _BarProgress:
    """What build_shard reports progress to, in this process: the bar itself."""

    def __init__(self, bar):
        self.bar = bar

    def put(self, n: int) -> None:
        self.bar.update(n)


def _worker_init(parent_pid: int, q, threads: int = 0) -> None:
    """A pool worker: dies with the job's process, leaves Ctrl-C to it, reports progress on ``q``. ``threads``
    (> 0): the thread pools of the libraries it draws and encodes with (Mesa's llvmpipe, OpenMP, OpenCV), so
    that N workers on N cores do not run N threads each; a variable the user set is left alone."""
    from graspkit.procs import die_with_parent

    die_with_parent(parent_pid)
    _WORKER["progress"] = q
    if threads > 0:
        for var in ("LP_NUM_THREADS", "OMP_NUM_THREADS", "OPENCV_FOR_THREADS_NUM"):
            os.environ.setdefault(var, str(threads))  # read when the GL context / pool is first made
        import cv2

        cv2.setNumThreads(int(os.environ["OPENCV_FOR_THREADS_NUM"]))


_WORKER: dict = {}  # a pool worker's progress queue


def _pool_shard(cfg: DatasetConfig, j: int, out: Path) -> Path:
    return build_shard(cfg, j, out, _WORKER.get("progress"))


def _run_pool(cfg, out, todo, workers, bar) -> None:
    """Shards in ``workers`` spawned processes. Each dies with this process (even on kill -9); on an
    error, Ctrl-C or SIGTERM here they are stopped at once, their unfinished shards left for a rerun."""
    import multiprocessing as mp
    from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait

    from graspkit.procs import stop_processes, usable_cpus

    ctx = mp.get_context("spawn")  # fresh interpreters: no OpenGL or thread state inherited by fork
    q = ctx.SimpleQueue()
    threads = max(1, usable_cpus() // workers)
    pool = ProcessPoolExecutor(
        max_workers=workers, mp_context=ctx, initializer=_worker_init, initargs=(os.getpid(), q, threads)
    )
    try:
        pending = {pool.submit(_pool_shard, cfg, j, out) for j in todo}
        while pending:
            done, pending = wait(pending, timeout=0.5, return_when=FIRST_COMPLETED)
            while not q.empty():
                bar.update(q.get())
            for f in done:
                f.result()  # re-raise a shard's error here
        while not q.empty():
            bar.update(q.get())
    except BaseException:
        processes = list((pool._processes or {}).values())  # the executor has no public terminate
        manager = pool._executor_manager_thread
        pool.shutdown(wait=False, cancel_futures=True)
        stop_processes(processes)
        # Let the pool's manager thread see its dead workers and close its wakeup pipe before we exit:
        # Python 3.11's exit hook writes to that pipe unlocked, racing the close (EBADF traceback).
        if manager is not None:
            manager.join(timeout=10.0)
        raise
    pool.shutdown(wait=True)


RAY_CONNECT_TIMEOUT_S = 10.0


def _check_ray_address(address: str) -> None:
    """Fail in seconds, with one line, where Ray itself would hang or raise: nothing listening at a
    host:port, or a ray:// address without Ray Client installed."""
    import socket

    if address == "auto":  # the cluster `ray start` recorded on this machine (Ray's own lookup)
        try:
            from ray._private.services import canonicalize_bootstrap_address_or_die
        except ImportError:
            return
        try:
            address = canonicalize_bootstrap_address_or_die("auto")
        except ConnectionError as exc:
            raise EnvironmentFaultError(
                f"--ray-address auto: {' '.join(str(exc).split())[:160]}; start one with `ray start --head`"
            ) from None
    if address.startswith("ray://"):
        from ray._private.utils import get_ray_client_dependency_error

        if get_ray_client_dependency_error() is not None:
            raise UserError(
                f"--ray-address {address} needs Ray Client: pip install 'ray[client]', or give the head's "
                "host:port (GCS, default port 6379) instead"
            ) from None
        address = address[len("ray://") :]
    host, _, port = address.rpartition(":")
    if not host or not port.isdigit():
        raise UserError(f"--ray-address must be auto, HOST:PORT or ray://HOST:PORT, got {address!r}")
    try:
        with socket.create_connection((host.strip("[]"), int(port)), timeout=5.0):
            pass
    except OSError as exc:
        raise EnvironmentFaultError(
            f"no Ray cluster answers at {address} ({exc.strerror or exc}); start one with `ray start --head` "
            "or leave out --ray-address to run a local one"
        ) from None


def _check_ray(address: str | None) -> None:
    """Before any work: Ray is installed, and a cluster answers at ``address`` (when given)."""
    try:
        import ray  # noqa: F401
    except ImportError:
        raise UserError("--executor ray needs Ray: pip install 'graspkit[ray]' (or pip install ray)") from None
    if address is not None:
        _check_ray_address(address)


def _ray_init(ray, address: str | None, workers: int, env: dict) -> None:
    """ray.init, its failures as one line; a connection is given RAY_CONNECT_TIMEOUT_S."""
    if address is None:
        ray.init(num_cpus=workers, include_dashboard=False, runtime_env=env)
        return
    import threading

    errors: list[BaseException] = []

    def connect() -> None:
        try:
            ray.init(address=address, runtime_env=env, logging_level="ERROR")
        except Exception as exc:
            errors.append(exc)

    t = threading.Thread(target=connect, daemon=True)
    t.start()
    t.join(RAY_CONNECT_TIMEOUT_S)
    if t.is_alive():
        raise EnvironmentFaultError(
            f"Ray did not connect to {address} within {RAY_CONNECT_TIMEOUT_S:.0f} s; is it a Ray head (GCS port)?"
        )
    if errors:
        text = " ".join(str(errors[0]).split())[:200]
        raise EnvironmentFaultError(f"Ray could not connect to {address} ({type(errors[0]).__name__}: {text})")


RAY_TASK_RETRIES = 3  # a shard whose worker or node dies is run again, from scratch, this many times


def _ray_shard(cfg: DatasetConfig, j: int, out: Path) -> Path:
    """A Ray task: one shard. Each attempt is logged to ``out/logs/ray_tasks.jsonl`` (shard, pid, node),
    so a retry after a worker died shows there; the shard's own files do not depend on which attempt
    made them."""
    import ray

    line = {"shard": j, "pid": os.getpid(), "node": ray.get_runtime_context().get_node_id(), "time": time.time()}
    logs = out / "logs"
    logs.mkdir(exist_ok=True)
    with (logs / "ray_tasks.jsonl").open("a") as f:  # one short appended line: atomic on local file systems
        f.write(json.dumps(line) + "\n")
    return build_shard(cfg, j, out)


def _run_ray(cfg, out, todo, workers, ray_address, bar) -> None:
    import ray

    started = not ray.is_initialized()
    if started:
        # Workers render offscreen too: hand them the OpenGL backend (EGL unless the user chose another).
        env = {
            "env_vars": {
                "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl"),
                "OMP_WAIT_POLICY": os.environ.get("OMP_WAIT_POLICY", "PASSIVE"),
                assets.ENV: os.environ.get(assets.ENV, ""),  # the catalogue roots (--assets)
            }
        }
        _ray_init(ray, ray_address, workers, env)
    try:
        task = ray.remote(num_cpus=1, max_retries=RAY_TASK_RETRIES)(_ray_shard)
        refs = {task.remote(cfg, j, Path(out).resolve()): j for j in todo}
        while refs:
            done, _ = ray.wait(list(refs), num_returns=1)
            for ref in done:
                ray.get(ref)
                j = refs.pop(ref)
                bar.update(len(cfg.shard_scenes(j)))
    finally:
        if started and ray.is_initialized():
            ray.shutdown()


def interrupted_note(out: Path) -> str:
    """What an interrupted dataset job kept, and how to go on."""
    out = Path(out)
    done = len(list((out / "shards").glob("shard-*/manifest.json"))) if (out / "shards").is_dir() else 0
    if not done:
        return f"no shard was finished; the same command starts {out} again"
    return f"{done} finished shard(s) are kept in {out}/shards; run the same command again to resume"


def _remove_stale(out: Path) -> None:
    """Remove the temporary folders of unfinished shards and splits (never renamed: never complete)."""
    for stale in list((out / "shards").glob(".shard-*.tmp-*")) + list(out.glob(".*.tmp-*")):
        shutil.rmtree(stale, ignore_errors=True)


def build_dataset(
    cfg: DatasetConfig, out: Path, workers: int = 1, executor: str = "local", ray_address: str | None = None
) -> dict:
    """Build (or finish) the dataset in ``out``; returns the summary. Same config, same bytes."""
    if executor not in ("local", "ray"):
        raise UserError(f"--executor must be local or ray, got {executor}")
    if workers < 1:
        raise UserError(f"--workers must be >= 1, got {workers}")
    out = Path(out)
    _check_existing(cfg, out)
    if cfg.grasp_trials > 0:  # the trials' gripper, before a folder or a worker: not once a scene, retried
        from assets.robots import GRIPPER_MODEL, check_menagerie

        check_menagerie(GRIPPER_MODEL)
    if executor == "ray":
        _check_ray(ray_address)
    out.mkdir(parents=True, exist_ok=True)
    logs = out / "logs"
    logs.mkdir(exist_ok=True)
    with job_lock(out, "scenegen dataset", "rerun this command to finish the dataset", lock=logs / "job.lock"):
        return _build(cfg, out, logs, workers, executor, ray_address)


def _build(cfg: DatasetConfig, out: Path, logs: Path, workers: int, executor: str, ray_address: str | None) -> dict:
    """:func:`build_dataset` once its checks passed and the folder is this job's."""
    _remove_stale(out)  # left by an interrupted run
    splits = split_assignment(cfg)
    record = {"format_version": DATASET_FORMAT_VERSION, "config": cfg, "splits": splits, "versions": versions()}
    ids = category_ids(cfg.classes)
    if ids != CATEGORY_IDS:  # recorded when a dataset holds other classes than the five (their bytes stay)
        record["categories"] = ids
    outside = assets.record((*cfg.objects, *cfg.distractors))
    if outside:
        record["assets"] = outside
    write_json(out / "dataset.json", record)
    todo = _longest_first(cfg, [j for j in range(cfg.n_shards) if not shard_complete(out, j)])
    t0 = time.perf_counter()
    _record_builder(out, todo)
    run_shards(cfg, out, todo, workers, executor, ray_address)
    _remove_stale(out)  # left by a worker that died mid-shard (its shard was rerun)
    elapsed = time.perf_counter() - t0
    stats = {split: merge_split(cfg, out, split, ids) for split, ids in splits.items() if ids}
    summary = summarise(cfg, out, splits)
    summary["annotations_per_split"] = {k: v["annotations"] for k, v in stats.items()}
    write_json(out / "summary.json", summary)
    contact_sheet(out, sorted(splits["train"] or splits["test"] or splits["val"]), cfg)
    with (logs / "runs.jsonl").open("a") as f:
        f.write(
            json.dumps(
                {
                    "shards_built": todo,
                    **source(),
                    "seconds": elapsed,
                    "workers": workers,
                    "executor": executor,
                    "scenes_per_s": sum(len(cfg.shard_scenes(j)) for j in todo) / elapsed if todo else None,
                }
            )
            + "\n"
        )
    return summary

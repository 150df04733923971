"""``scenegen``: thin command line over :func:`scenegen.scene.build_scene`.

scenegen build --objects cola,cup [--seed N] [--out DIR] [--clutter K] [--overwrite]
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

from graspkit.cli import OneLineParser, catalogue_args, debug_flag, names, numbers, parse, run, use_catalogue
from graspkit.errors import UserError, gl_error


def _parser() -> argparse.ArgumentParser:
    p = OneLineParser(prog="scenegen", description="Randomised, labelled tabletop scenes in MuJoCo.")
    debug_flag(p)
    sub = p.add_subparsers(dest="command", required=True, parser_class=OneLineParser)
    b = sub.add_parser("build", help="one settled, rendered and labelled scene")
    b.add_argument(
        "--objects", required=True, help="comma-separated catalogue names, e.g. cola,cup (see `assets list`)"
    )
    b.add_argument("--seed", type=int, default=0, help="drives all randomness (default 0)")
    b.add_argument("--clutter", type=int, default=0, help="extra random distractor objects (default 0)")
    b.add_argument("--out", type=Path, default=None, help="output folder (default out/scene-seed<N>)")
    b.add_argument("--width", type=int, default=640, help="image width in pixels (default 640)")
    b.add_argument("--height", type=int, default=480, help="image height in pixels (default 480)")
    b.add_argument("--overwrite", action="store_true", help="replace an existing output folder")
    catalogue_args(b)
    _trial_args(b)
    d = sub.add_parser("dataset", help="many scenes: sharded, resumable (rerun the same command), split by scene")
    d.add_argument("--objects", required=True, help="comma-separated names drawn into each scene")
    d.add_argument("--scenes", type=int, required=True, help="number of scenes")
    d.add_argument("--out", type=Path, required=True, help="dataset folder (rerun with it to resume)")
    d.add_argument("--seed", type=int, default=0, help="drives all randomness (default 0)")
    d.add_argument("--clutter", default="0-4", help="distractors per scene: K or LO-HI (default 0-4)")
    d.add_argument("--split", default="0.8,0.1,0.1", help="train,val,test fractions by scene (default 0.8,0.1,0.1)")
    d.add_argument("--shard-size", type=int, default=100, help="scenes per shard (default 100)")
    d.add_argument("--workers", type=int, default=1, help="parallel worker processes (default 1)")
    d.add_argument("--executor", choices=("local", "ray"), default="local", help="local process pool or Ray")
    d.add_argument("--ray-address", default=None, help="address of an existing Ray cluster (default: start one)")
    d.add_argument(
        "--cornell-items",
        choices=("per-image", "per-instance"),
        default="per-image",
        help="Cornell items: one a frame (default), or one per object instance with the rectangles in a 224 px "
        "window around it (for readers that crop around the rectangles' mean, as GR-ConvNet's)",
    )
    catalogue_args(d)
    _trial_args(d)
    return p


def _trial_args(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--grasp-trials",
        type=int,
        default=3,
        help="analytic grasps per object tried with a simulated 2F-85 (default 3; 0: none)",
    )
    p.add_argument(
        "--turned-trials",
        type=int,
        default=None,
        help="tried grasps turned 30-90 deg and tried again, per object (default 1)",
    )


def _turned_trials(args: argparse.Namespace) -> int:
    """--turned-trials, 1 when not given; a notice where it was given but nothing is tried to turn."""
    if args.turned_trials is None:
        return 1
    if args.turned_trials > 0 and args.grasp_trials == 0:
        print(
            f"scenegen: notice: --turned-trials {args.turned_trials} turns tried grasps, and --grasp-trials 0 tries "
            "none: no turned trials (labels are analytic)",
            file=sys.stderr,
        )
    return args.turned_trials


def _range(text: str, name: str) -> tuple[int, int]:
    try:
        parts = [int(v) for v in text.split("-")]
    except ValueError:
        raise UserError(f"{name} must be K or LO-HI with whole numbers, got {text!r}") from None
    if len(parts) == 1:
        return parts[0], parts[0]
    if len(parts) == 2:
        return parts[0], parts[1]
    raise UserError(f"{name} must be K or LO-HI, got {text!r}")


def _dataset(args: argparse.Namespace) -> int:
    from scenegen.dataset import DatasetConfig, build_dataset

    split = numbers(args.split, "--split", "three fractions", "0.8,0.1,0.1", count=3)
    distractors = use_catalogue(args)
    cfg = DatasetConfig(
        objects=names(args.objects, "--objects"),
        distractors=distractors,
        scenes=args.scenes,
        seed=args.seed,
        clutter=_range(args.clutter, "--clutter"),
        split=split,
        shard_size=args.shard_size,
        grasp_trials=args.grasp_trials,
        grasp_turned_trials=_turned_trials(args),
        cornell_items=args.cornell_items,
    )
    if args.workers > cfg.n_shards:  # a shard is one worker's task: the rest would wait, and say nothing
        each = -(-cfg.scenes // args.workers)
        print(
            f"scenegen: notice: {cfg.scenes} scenes make {cfg.n_shards} shard(s) of up to {cfg.shard_size} scenes, so only "
            f"{cfg.n_shards} of the {args.workers} workers will have work; --shard-size {each} gives each worker a shard",
            file=sys.stderr,
        )
    t0 = time.perf_counter()
    summary = build_dataset(cfg, args.out, workers=args.workers, executor=args.executor, ray_address=args.ray_address)
    print(f"scenegen: dataset in {args.out}/ ({time.perf_counter() - t0:.1f} s)")
    print(f"  splits (scenes): {summary['splits']}")
    print(f"  instances per class: {summary['instances_per_class']}")
    print(f"  grasps per class: {summary['grasps_per_class']}")
    print(f"  simulated grasp trials per class: {summary['grasp_trials_per_class']}")
    print(f"  rejected drops: {summary['rejected_drops'] or 'none'}; retried scenes: {len(summary['retried_scenes'])}")
    print(f"  look at {args.out / 'contact_sheet.png'}; COCO labels in <split>/coco.json")
    from scenegen.grasps import no_grasp_reason

    for name in cfg.objects:
        if not summary["grasps_per_class"].get(name):
            why = no_grasp_reason(name)
            print(f"scenegen: warning: no grasp of {name} in any of the {cfg.scenes} scenes: {why}", file=sys.stderr)
    return 0


def _build(args: argparse.Namespace) -> int:
    from scenegen.config import SceneConfig

    try:
        from scenegen.scene import build_scene  # imports mujoco, which sets up OpenGL on import
    except (ImportError, AttributeError, OSError) as exc:
        raise gl_error(exc) from None

    distractors = use_catalogue(args)
    objects = names(args.objects, "--objects")
    cfg = SceneConfig(
        objects=objects,
        distractors=distractors,
        seed=args.seed,
        clutter=args.clutter,
        width=args.width,
        height=args.height,
        grasp_trials=args.grasp_trials,
        grasp_turned_trials=_turned_trials(args),
    )
    out = args.out or Path("out") / f"scene-seed{args.seed}"
    from graspkit.files import check_output_dir

    check_output_dir(out, "--out", args.overwrite)  # before the work and its progress line
    if cfg.grasp_trials > 0:
        from assets.robots import GRIPPER_MODEL, check_menagerie

        check_menagerie(GRIPPER_MODEL)  # build_scene checks it too, but after this line said the work began
    t0 = time.perf_counter()
    print(f"scenegen: building {','.join(objects)} + {cfg.clutter} distractors, seed {cfg.seed} ...", file=sys.stderr)
    build_scene(cfg, out, overwrite=args.overwrite)
    from graspkit.files import read_json

    meta = read_json(out / "meta.json", "scene record")
    n_grasps = sum(i["grasps"] for i in meta["instances"])
    from scenegen.grasps import no_grasp_reason

    for i in meta["instances"]:
        if i["named"] and not i["grasps"]:
            why = no_grasp_reason(i["name"], cfg, i["quat_wxyz"])
            print(f"scenegen: notice: no grasp of {i['name']} in this scene: {why}", file=sys.stderr)
    tried = {k: sum(v.values()) for k, v in meta["grasp_trials"].items()}
    ok = {k: v.get("success", 0) for k, v in meta["grasp_trials"].items()}
    print(
        f"scenegen: wrote {out}/ in {time.perf_counter() - t0:.1f} s: {len(meta['instances'])} objects, "
        f"{n_grasps} positive grasps, {sum(ok.values())}/{sum(tried.values())} simulated trials succeeded, "
        f"{len(meta['rejected_attempts'])} rejected drops\n"
        f"  look at {out / 'overlay.png'} (masks, boxes, grasps); labels in coco.json, grasps.json; "
        f"Cornell/Jacquard layouts in cornell/, jacquard/"
    )
    return 0


def _main(args: argparse.Namespace) -> int:
    if args.command == "build":
        return _build(args)
    if args.command == "dataset":
        return _dataset(args)
    return 2


def _interrupted(args: argparse.Namespace) -> str:
    if args.command != "dataset":
        return "no output written"
    from scenegen.dataset import interrupted_note

    return interrupted_note(args.out)


def main(argv: list[str] | None = None) -> int:
    """The ``scenegen`` command (scene, dataset); returns the exit status (2: bad input)."""
    args, debug = parse(_parser(), argv)
    os.environ.setdefault("MUJOCO_GL", "egl")  # headless by default; must be set before mujoco is imported
    return run("scenegen", lambda: _main(args), debug, lambda: _interrupted(args))


if __name__ == "__main__":
    raise SystemExit(main())

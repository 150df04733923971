"""``grasp-eval``: the grasp-success benchmark on the simulated Kinova Gen3 (thin wrapper over grasp_eval.report)."""

from __future__ import annotations

import argparse
import dataclasses
import sys
import time
from pathlib import Path

from graspkit.cli import OneLineParser, catalogue_args, debug_flag, names, numbers, parse, run, use_catalogue
from graspkit.errors import UserError, gl_error


def _parser() -> argparse.ArgumentParser:
    p = OneLineParser(prog="grasp-eval", description=__doc__)
    debug_flag(p)
    sub = p.add_subparsers(dest="command", required=True, parser_class=OneLineParser)
    r = sub.add_parser("run", help="seeded grasp trials -> results.jsonl, summary.json, report.html")
    r.add_argument(
        "--planner",
        default=None,
        help="oracle (ground-truth grasps); dgbcm-box, dgbcm-mask (SOLOv2 + grasp network, matched by box or "
        "mask); dgbcm-box-gt, dgbcm-mask-gt (ground-truth detections + grasp network); several, comma-separated, "
        "run side by side (default: oracle; with --suite: oracle,dgbcm-box,dgbcm-mask)",
    )
    r.add_argument("--grasp-weights", default=None, help="DG-BCM: grasp-network weights (default: the shipped ones)")
    r.add_argument("--detector-weights", default=None, help="DG-BCM: SOLOv2 weights (default: the shipped ones)")
    r.add_argument(
        "--grasp-choice",
        choices=("footprint", "best"),
        default="footprint",
        help="DG-BCM: among the 10 best grasps in the target, the first where the open gripper fits in the depth "
        "image (footprint, the default), or the best one as the paper (best)",
    )
    r.add_argument("--objects", default="cola,cup,handset,apple,pear", help="target classes, comma-separated")
    r.add_argument("--trials", type=int, default=10, help="trials per class and clutter level (default 10)")
    r.add_argument("--clutter", default="0,3,6", help="distractor counts, comma-separated (default 0,3,6)")
    r.add_argument("--seed", type=int, default=0, help="drives every scene (default 0)")
    r.add_argument(
        "--hand-eye",
        choices=("true", "calibrated"),
        default="true",
        help="T_rc: the true one or estimated from board views",
    )
    r.add_argument(
        "--suite",
        choices=("nightly", "heldout"),
        default=None,
        help="a fixed, versioned suite: nightly (60 trials a planner) or heldout (300, a seed no tuning looked at)",
    )
    r.add_argument(
        "--history", type=Path, default=None, help="history file for --suite (default reports/history.jsonl)"
    )
    r.add_argument("--out", type=Path, required=True, help="report folder, e.g. reports/2026-12-13")
    r.add_argument("--overwrite", action="store_true", help="replace an existing report folder")
    catalogue_args(r)
    return p


# What a suite pins; a flag whose value is not the parser's default was given.
_PINNED = ("--objects", "--trials", "--clutter", "--seed", "--hand-eye", "--distractors")


def _given_pinned(args: argparse.Namespace) -> list[str]:
    """The flags of ``_PINNED`` that ``args`` sets to other than their defaults."""
    defaults = vars(_parser().parse_args(["run", "--out", "-"]))
    return [f for f in _PINNED if getattr(args, d := f.lstrip("-").replace("-", "_")) != defaults[d]]


def _config(args: argparse.Namespace, planner: str):
    from grasp_eval.benchmark import RunConfig
    from grasp_eval.report import suite_config

    distractors = use_catalogue(args)
    if args.suite:  # its objects and distractors are pinned with its version
        if pinned := _given_pinned(args):
            raise UserError(
                f"--suite {args.suite} fixes its objects, trials, clutter, seed, hand-eye and distractors; drop "
                f"{', '.join(pinned)}, or run without --suite"
            )
        cfg = suite_config(args.suite, planner)
        return dataclasses.replace(
            cfg,
            grasp_weights=args.grasp_weights,
            detector_weights=args.detector_weights,
            grasp_choice=args.grasp_choice,
        )
    clutter = numbers(args.clutter, "--clutter", "whole numbers", "0,3,6", int)
    return RunConfig(
        planner=planner,
        objects=names(args.objects, "--objects"),
        trials=args.trials,
        clutter=clutter,
        seed=args.seed,
        hand_eye=args.hand_eye,
        grasp_weights=args.grasp_weights,
        detector_weights=args.detector_weights,
        distractors=distractors,
        grasp_choice=args.grasp_choice,
    )


def _run(args: argparse.Namespace) -> int:
    try:
        from grasp_eval.report import write_comparison
    except (ImportError, AttributeError, OSError) as exc:
        if "pinocchio" in str(exc):
            raise UserError("Pinocchio is not installed; pip install 'graspkit[grasp]'") from None
        raise gl_error(exc) from None
    from grasp_eval.planners import make_planner
    from grasp_eval.report import SUITES, read_history
    from graspkit.files import check_creatable, check_output_dir
    from graspkit.provenance import atomic_output_dir

    default = ",".join(SUITES[args.suite]["planners"]) if args.suite else "oracle"
    planners = list(names(args.planner or default, "--planner"))
    if len(set(planners)) != len(planners):
        raise UserError("a planner is named twice in --planner")
    configs = [_config(args, p) for p in planners]
    from assets.robots import ARM_MODEL, GRIPPER_MODEL, check_menagerie

    check_menagerie(ARM_MODEL, GRIPPER_MODEL)  # before the folder and the first trial's progress bar
    check_output_dir(args.out, "--out", args.overwrite)
    history = args.history or (Path("reports/history.jsonl") if args.suite else None)
    if history is not None:
        read_history(history)
        check_creatable(history, "--history")
    for cfg in configs:  # a bad --planner, bad weights or a target the detector cannot name fail before any work
        make_planner(cfg.planner, cfg.grasp_weights, cfg.detector_weights).check_targets(cfg.objects)
    if len(configs) == 1:
        return _run_one(configs[0], args.out, history, args.overwrite, single=True)
    summaries = {}
    with atomic_output_dir(args.out, overwrite=args.overwrite) as tmp:  # all planners' reports or none
        for cfg in configs:
            summaries[cfg.planner] = _run_one(cfg, tmp / cfg.planner, history, False, single=False)
        write_comparison(tmp, summaries)
    print(f"  look at {args.out / 'index.html'} (planners side by side) and {args.out}/<planner>/report.html")
    return 0


def _run_one(cfg, out: Path, history: Path | None, overwrite: bool, single: bool):
    """One planner's report in ``out``; prints its figures. Returns 0 (``single``) or its summary."""
    from grasp_eval.report import run_benchmark

    t0 = time.perf_counter()
    s = run_benchmark(cfg, out, history=history, overwrite=overwrite)
    o = s["overall"]
    print(
        f"grasp-eval {cfg.planner}: {o['successes']}/{o['trials']} successes ({o['success_rate']:.3f}, "
        f"95% CI {o['ci95']}) in {time.perf_counter() - t0:.0f} s; failures: {s['failure_causes'] or 'none'}",
    )
    print("  per class: " + ", ".join(f"{k} {v['success_rate']:.2f}" for k, v in s["per_class"].items()))
    for warning in s.get("warnings", []):
        print(f"grasp-eval: warning: {warning}", file=sys.stderr)
    if single:
        print(f"  look at {out / 'report.html'}")
        return 0
    return s


def main(argv: list[str] | None = None) -> int:
    """The ``grasp-eval`` command; returns the exit status (2: bad input)."""
    args, debug = parse(_parser(), argv)
    return run("grasp-eval", lambda: _run(args), debug)


if __name__ == "__main__":
    sys.exit(main())

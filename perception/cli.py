"""``perception``: train and evaluate the detector (SOLOv2) and the grasp network (GR-ConvNet), improved or original;
run DG-BCM on one RGB-D frame."""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path

from graspkit.cli import OneLineParser, debug_flag, numbers, parse, run
from graspkit.errors import UserError
from graspkit.files import check_creatable, check_input_dir, check_output_file, write_text
from graspkit.provenance import provenance
from perception.inference import weights_or_shipped


def _parser() -> argparse.ArgumentParser:
    p = OneLineParser(prog="perception", description=__doc__)
    debug_flag(p)
    sub = p.add_subparsers(dest="command", required=True, parser_class=OneLineParser)
    t = sub.add_parser("train-grasp", help="train GR-ConvNet (improved by default); rerun to resume")
    t.add_argument("--data", required=True, help="scenegen dataset folder (train/, val/), or a Cornell / Jacquard root")
    t.add_argument("--source", default="generated", choices=("generated", "cornell", "jacquard"))
    t.add_argument("--out", type=Path, required=True, help="run folder, e.g. runs/grasp-improved")
    t.add_argument("--original", action="store_true", help="the original GR-ConvNet (no ASPP, no channel attention)")
    t.add_argument("--channels", type=int, default=32, help="channel size (GR-ConvNet: 32)")
    t.add_argument("--epochs", type=int, default=30)
    t.add_argument("--batch", type=int, default=8)
    t.add_argument("--lr", type=float, default=1e-3)
    t.add_argument(
        "--decay-epochs", type=int, default=0, help="cosine-decay the lr to 1%% over the last N epochs (0: constant)"
    )
    t.add_argument("--depth", default="noisy", choices=("noisy", "perfect"), help="generated data: which depth")
    t.add_argument("--split-by", default="image", choices=("image", "object"), help="Cornell / Jacquard split")
    t.add_argument("--seed", type=int, default=0)
    t.add_argument("--threads", type=int, default=2, help="torch CPU threads")
    d = sub.add_parser("train-detector", help="train SOLOv2 (CBAM by default); rerun to resume")
    d.add_argument("--data", required=True, help="scenegen dataset folder (train/, val/)")
    d.add_argument("--out", type=Path, required=True, help="run folder, e.g. runs/solov2-improved")
    d.add_argument("--original", action="store_true", help="the original SOLOv2 (no CBAM)")
    d.add_argument("--depth", type=int, default=18, choices=(18, 34, 50), help="ResNet depth (paper: 50)")
    d.add_argument("--head", default="compact", choices=("compact", "light", "standard"), help="paper: standard")
    d.add_argument("--width", type=int, default=32, help="ResNet width (torchvision and the paper: 64)")
    d.add_argument("--fpn-channels", type=int, default=128, help="FPN channels (paper: 256)")
    d.add_argument("--paper", action="store_true", help="the paper's model: ResNet-50, standard head, width 64")
    d.add_argument("--threads", type=int, default=2, help="torch CPU threads")
    d.add_argument("--epochs", type=int, default=24)
    d.add_argument("--batch", type=int, default=4)
    d.add_argument("--lr", type=float, default=0.01)
    d.add_argument(
        "--zoom", default="1,1", help="random zoom range LO,HI per image, e.g. 0.75,1.33 (default 1,1: none)"
    )
    d.add_argument(
        "--binary-mask-targets",
        action="store_true",
        help="SOLOv2's binary mask targets (default: each mask cell's pixel coverage, for sharper masks)",
    )
    d.add_argument("--seed", type=int, default=0)
    d.add_argument(
        "--init",
        type=Path,
        default=None,
        help="start from trained weights (e.g. the shipped ones): known classes keep their rows, new ones grow",
    )
    v = sub.add_parser("eval-detector", help="COCO mAP (pycocotools) of SOLOv2 on a split")
    v.add_argument("--data", required=True, type=Path, help="a split folder, e.g. data/v1/test")
    v.add_argument("--weights", type=Path, default=None, help="weights (default: the shipped improved model)")
    v.add_argument("--out", type=Path, default=None, help="write the metrics here as JSON (and a PNG beside it)")
    v.add_argument("--overwrite", action="store_true", help="replace an existing --out file")
    e = sub.add_parser("eval-grasp", help="grasp accuracy (IoU > 0.25, angle < 30 deg) on a split")
    e.add_argument("--data", required=True, type=Path, help="a split folder, e.g. data/v1/test")
    e.add_argument("--weights", type=Path, default=None, help="weights (default: the shipped improved model)")
    e.add_argument(
        "--source",
        default="generated",
        choices=("generated", "cornell", "jacquard"),
        help="a scenegen split (default), or a Cornell / Jacquard folder scored whole",
    )
    e.add_argument("--depth", default=None, choices=("noisy", "perfect"), help="scenegen splits: default noisy")
    e.add_argument("--out", type=Path, default=None, help="write the metrics here as JSON")
    e.add_argument("--overwrite", action="store_true", help="replace an existing --out file")
    _grasp_parser(sub)
    return p


def _grasp_parser(sub) -> None:
    """``perception grasp``'s arguments."""
    g = sub.add_parser("grasp", help="DG-BCM on one RGB-D frame: the grasp of a named class -> grasp.json, overlay.png")
    g.add_argument("--rgb", required=True, type=Path, help="the colour image (PNG or JPEG)")
    g.add_argument(
        "--depth", required=True, type=Path, help="its depth: float TIFF/.npy in metres or 16-bit PNG/TIFF in mm"
    )
    g.add_argument("--target", required=True, help="the class to grasp, as the detector names it (e.g. cola)")
    g.add_argument("--out", required=True, type=Path, help="result folder: grasp.json, overlay.png")
    g.add_argument("--rule", default="box", choices=("box", "mask"), help="match in the box (the paper's) or the mask")
    g.add_argument("--detector-weights", default=None, help="SOLOv2 weights (default: the shipped improved model)")
    g.add_argument("--grasp-weights", default=None, help="grasp-network weights (default: the shipped improved model)")
    g.add_argument(
        "--depth-scale",
        type=float,
        default=None,
        help="metres a depth unit (default: 1 for floats, 0.001 for integers)",
    )
    g.add_argument("--camera", type=Path, default=None, help="camera JSON (scenegen's camera.json, or fx, fy, cx, cy)")
    g.add_argument("--intrinsics", default=None, help="FX,FY,CX,CY in pixels, instead of --camera")
    g.add_argument("--min-score", type=float, default=0.3, help="detections below this score are left out")
    g.add_argument("--threads", type=int, default=2, help="torch CPU threads (2 or more: the networks side by side)")
    g.add_argument("--overwrite", action="store_true", help="replace an existing --out folder that graspkit wrote")


NOT_FOUND = 3  # `perception grasp`'s exit status when the frame has no grasp of the target (2: bad input)


def _grasp(args: argparse.Namespace) -> int:
    """``perception grasp``: exit 0 with a grasp, 3 when the target has none (no detection, or no grasp in it)."""
    from perception.frame import FrameGraspConfig, grasp_frame, read_intrinsics

    if args.camera is not None and args.intrinsics is not None:
        raise UserError("give the camera either as --camera FILE or as --intrinsics FX,FY,CX,CY, not both")
    intrinsics = None
    if args.intrinsics is not None:
        intrinsics = tuple(
            numbers(args.intrinsics, "--intrinsics", "four numbers FX,FY,CX,CY", "615,615,320,240", count=4)
        )
    elif args.camera is not None:
        intrinsics = read_intrinsics(args.camera)
    cfg = FrameGraspConfig(
        target=args.target,
        rule=args.rule,
        detector_weights=args.detector_weights,
        grasp_weights=args.grasp_weights,
        depth_scale=args.depth_scale,
        intrinsics=intrinsics,
        min_score=args.min_score,
        threads=args.threads,
    )
    r = grasp_frame(cfg, args.rgb, args.depth, args.out, args.overwrite)
    seen = ", ".join(f"{d['label']} {d['score']:.2f}" for d in r["detections"]) or "nothing"
    if not r["found"]:
        why = (
            f"no detection of {cfg.target} (detected: {seen})"
            if r["cause"] == "no detection"
            else f"{cfg.target} detected, but none of the {r['candidates']} grasp candidates has its centre in its {cfg.rule}"
        )
        print(f"perception: {why}; picture in {args.out / 'overlay.png'}")
        return NOT_FOUND
    g = r["grasp"]
    where = ""
    if g["camera_frame"] is not None:
        p = g["camera_frame"]["point_m"]
        where = (
            f"; camera frame ({p[0]:.3f}, {p[1]:.3f}, {p[2]:.3f}) m, {1000 * g['camera_frame']['width_m']:.0f} mm wide"
        )
    print(
        f"perception: {cfg.target}: grasp at pixel ({g['x']:.1f}, {g['y']:.1f}), {math.degrees(g['angle_rad']):.0f} deg, "
        f"{g['opening_px']:.0f} px open, quality {g['quality']:.2f}{where}"
    )
    print(f"  wrote {args.out / 'grasp.json'} and {args.out / 'overlay.png'}")
    return 0


def _report(metrics: dict, out: Path | None) -> int:
    """Print the metrics as JSON and write them to ``out`` (atomically) when given."""
    text = json.dumps(metrics, indent=2)
    if out:
        write_text(out, text + "\n")
    print(text)
    return 0


def _check_eval(args: argparse.Namespace) -> None:
    """Inputs and output of an evaluation, before any work."""
    check_input_dir(args.data, "--data", "split")
    if args.out is not None:
        check_output_file(args.out, "--out", args.overwrite)
        if args.command == "eval-detector":
            check_output_file(args.out.with_suffix(".png"), "--out (its picture)", args.overwrite)


def _check_train(args: argparse.Namespace) -> None:
    """A training run's data and run folder, before any work."""
    check_input_dir(Path(args.data), "--data", "dataset")
    if args.out.exists() and not args.out.is_dir():
        raise UserError(f"--out {args.out} is a file; give a run folder, e.g. runs/NAME")
    check_creatable(args.out, "--out")


def _train(args: argparse.Namespace) -> int:
    from perception.grasp_net import GraspNetConfig
    from perception.train_grasp import TrainGraspConfig, train_grasp

    cfg = TrainGraspConfig(
        data=str(args.data),
        source=args.source,
        depth=args.depth,
        net=GraspNetConfig(improved=not args.original, channels=args.channels),
        epochs=args.epochs,
        batch=args.batch,
        lr=args.lr,
        decay_epochs=args.decay_epochs,
        seed=args.seed,
        split_by=args.split_by,
        threads=args.threads,
    )
    _check_train(args)
    t0 = time.perf_counter()
    result = train_grasp(cfg, args.out)
    print(f"perception: trained in {time.perf_counter() - t0:.0f} s; last validation {json.dumps(result)}")
    print(f"  weights {args.out / 'best.safetensors'}; curves {args.out / 'curves.png'}")
    return 0


def _eval(args: argparse.Namespace) -> int:
    from perception.grasp_data import check_rectangles, cornell, generated_split, jacquard
    from perception.inference import load_grasp_net
    from perception.train_grasp import evaluate

    _check_eval(args)
    weights = weights_or_shipped(args.weights, "grasp", "--weights")
    if args.source == "generated":
        files = generated_split(args.data, args.depth or "noisy")
    elif args.depth is not None:
        raise UserError(f"--depth is for scenegen splits; a {args.source.title()} folder has one depth an image")
    else:
        files = cornell(args.data) if args.source == "cornell" else jacquard(args.data)
    check_rectangles(files, str(args.data), "score")
    model = load_grasp_net(weights)
    net = (
        json.loads(Path(weights).with_suffix(".json").read_text())
        if Path(weights).with_suffix(".json").exists()
        else {}
    )
    metrics = {
        "weights": str(weights),
        "split": str(args.data),
        "source": args.source,
        **evaluate(model, files, 224, 0.5),
    }
    metrics["net"] = net.get("net")
    metrics["provenance"] = provenance({"grasp": weights}, ("torch",))
    return _report(metrics, args.out)


def _pair(text: str, flag: str) -> tuple[float, float]:
    lo, hi = numbers(text, flag, "two numbers LO,HI", "0.75,1.33", count=2)
    return lo, hi


def _train_detector(args: argparse.Namespace) -> int:
    from perception.solov2 import SOLOv2Config
    from perception.train_detector import TrainDetectorConfig, train_detector

    if not args.paper and (args.width < 8 or args.width % 8 or args.fpn_channels < 32 or args.fpn_channels % 32):
        raise UserError(
            f"--width must be a multiple of 8 (the paper: 64) and --fpn-channels a multiple of 32 (GroupNorm; the "
            f"paper: 256), got {args.width} and {args.fpn_channels}"
        )
    cfg = TrainDetectorConfig(
        data=str(args.data),
        model=(
            SOLOv2Config.paper(cbam=not args.original, soft_mask_targets=not args.binary_mask_targets)
            if args.paper
            else SOLOv2Config(
                depth=args.depth,
                cbam=not args.original,
                head=args.head,
                width=args.width,
                fpn_channels=args.fpn_channels,
                soft_mask_targets=not args.binary_mask_targets,
            )
        ),
        threads=args.threads,
        epochs=args.epochs,
        batch=args.batch,
        lr=args.lr,
        zoom=_pair(args.zoom, "--zoom"),
        seed=args.seed,
        init=None if args.init is None else str(args.init),
    )
    _check_train(args)
    if args.init is not None:
        from perception.inference import check_weights

        check_weights(args.init, "detector", "--init")
    t0 = time.perf_counter()
    result = train_detector(cfg, args.out)
    print(f"perception: trained in {time.perf_counter() - t0:.0f} s; last validation {json.dumps(result)}")
    return 0


def _eval_detector(args: argparse.Namespace) -> int:
    from perception.inference import load_detector
    from perception.train_detector import CocoSplit, evaluate_detector

    _check_eval(args)
    weights = weights_or_shipped(args.weights, "detector", "--weights")
    CocoSplit(args.data)  # the labels and the images they list, before the model is loaded
    picture = args.out.with_suffix(".png") if args.out else None
    metrics = {
        "weights": str(weights),
        "split": str(args.data),
        **evaluate_detector(load_detector(weights), args.data, picture=picture),
        "provenance": provenance({"detector": weights}, ("torch",)),
    }
    if picture is not None:
        print(f"perception: detections on the first images drawn in {picture}", file=sys.stderr)
    if metrics["classes_the_model_lacks"]:  # in the JSON too, but a mAP over the others reads as the whole
        lacks = ", ".join(metrics["classes_the_model_lacks"])
        print(f"perception: warning: the detector was not trained on {lacks}: not scored", file=sys.stderr)
    return _report(metrics, args.out)


COMMANDS = {
    "train-grasp": _train,
    "eval-grasp": _eval,
    "train-detector": _train_detector,
    "eval-detector": _eval_detector,
    "grasp": _grasp,
}


def _interrupted(args: argparse.Namespace) -> str:
    if args.command == "grasp":
        return f"nothing written to {args.out}"
    if args.command.startswith("train"):
        return f"the run folder {args.out} keeps its last checkpoint; the same command resumes from it"
    return "no output written"


def main(argv: list[str] | None = None) -> int:
    """The ``perception`` command (train-grasp, eval-grasp, train-detector, eval-detector, grasp); returns the exit
    status."""
    args, debug = parse(_parser(), argv)
    return run("perception", lambda: COMMANDS[args.command](args), debug, lambda: _interrupted(args))


if __name__ == "__main__":
    sys.exit(main())

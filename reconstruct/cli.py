"""``reconstruct``: thin command line over the reconstruction stages.

reconstruct capture --mesh REF.obj --out PHOTOS_DIR [--texture T.png] [--views-per-ring 24] [--seed 0]
    [--turned-over [--yaw DEG] [--offset X,Y]]
reconstruct run PHOTOS_DIR --name cola --out assets/cola [--board charuco.json] [--turned-over PHOTOS_2]
    [--board-weight 10]
reconstruct evaluate ASSET_DIR --reference REF.obj [--out FILE.json]
reconstruct board --out board.pdf [--squares 9x7] [--square-mm MM] [--paper a4|letter|a3]
"""

from __future__ import annotations

import argparse
import os
import shlex
import sys
from pathlib import Path

from graspkit.cli import OneLineParser, debug_flag, numbers, parse, run
from graspkit.errors import gl_error


def _parser() -> argparse.ArgumentParser:
    p = OneLineParser(
        prog="reconstruct", description="Photos of an object -> a MuJoCo asset (capture: synthetic photos)."
    )
    debug_flag(p)
    sub = p.add_subparsers(dest="command", required=True, parser_class=OneLineParser)
    c = sub.add_parser("capture", help="render a photo set of a reference mesh on a ChArUco board, with true poses")
    c.add_argument("--mesh", type=Path, required=True, help="reference OBJ (metres, z up, origin at its footprint)")
    c.add_argument("--out", type=Path, required=True, help="photo folder to write")
    c.add_argument(
        "--texture", type=Path, default=None, help="UV texture (default: the MTL's map_Kd, else <mesh>.png beside it)"
    )
    c.add_argument("--views-per-ring", type=int, default=24, help="views on each of the 2 rings (default 24)")
    c.add_argument("--width", type=int, default=640)
    c.add_argument("--height", type=int, default=480)
    c.add_argument("--seed", type=int, default=0)
    c.add_argument("--turned-over", action="store_true", help="the object upside down: the photos of its underside")
    c.add_argument("--yaw", type=float, default=0.0, help="the object's turn about the vertical, degrees")
    c.add_argument("--offset", default="0,0", help="X,Y metres: where on the board the object stands")
    c.add_argument(
        "--realistic",
        action="store_true",
        help="closer to real photos: exposure and white balance per photo, lens distortion, JPEG, a textured table "
        "and things around the board",
    )
    c.add_argument("--overwrite", action="store_true", help="replace an existing output folder")
    r = sub.add_parser("run", help="photos of an object on a ChArUco board -> a MuJoCo asset folder")
    r.add_argument("photos", type=Path, help="folder of photos (or a capture folder holding images/)")
    r.add_argument("--name", required=True, help="asset name, e.g. cola")
    r.add_argument("--out", type=Path, required=True, help="asset folder to write, e.g. assets/cola")
    r.add_argument("--board", type=Path, default=None, help="board description JSON (default PHOTOS/board.json)")
    r.add_argument("--density", type=float, default=1000.0, help="kg/m^3 of the solid (default 1000)")
    r.add_argument("--reference", type=Path, default=None, help="reference mesh: adds quality figures")
    r.add_argument(
        "--surface",
        default="hull",
        choices=("hull", "poisson"),
        help="hull: silhouettes carved by the stereo free space (default); poisson: the stereo surface alone",
    )
    r.add_argument("--hull-voxel-mm", type=float, default=1.0, help="voxel of the hull grid, mm (default 1)")
    r.add_argument(
        "--plain-tops",
        choices=("flat", "roof"),
        default=None,
        help="a top no stereo holds: flat lowers it to the flattest surface the silhouettes allow (right for a box, "
        "too low for a plain ball), roof keeps the silhouettes' bound (a roof over a flat top); default: flat",
    )
    r.add_argument("--verbose", action="store_true", help="show COLMAP's own log (hundreds of lines) on stderr")
    r.add_argument(
        "--board-weight",
        type=int,
        default=10,
        help="weight of each board corner in the bundle adjustment with the board (default 10; 0: no adjustment)",
    )
    r.add_argument("--overwrite", action="store_true", help="replace an existing asset folder")
    r.add_argument(
        "--turned-over",
        type=Path,
        default=None,
        help="folder of photos of the object upside down on the same board: they carve the underside",
    )
    r.add_argument(
        "--poses",
        type=Path,
        default=None,
        help="cameras.json of known poses (a capture's): skip SfM, to test dense + clean",
    )
    b = sub.add_parser("board", help="the ChArUco board to print for real photos: a PDF at exact scale + board.json")
    b.add_argument(
        "--out", type=Path, required=True, help="the PDF to write (NAME.json, the board's description, beside it)"
    )
    b.add_argument("--squares", default="9x7", help="squares across x down (default 9x7)")
    b.add_argument("--square-mm", type=float, default=None, help="square side in mm (default: the largest that fits)")
    b.add_argument("--paper", default="a4", help="a4 (default), letter or a3")
    b.add_argument("--overwrite", action="store_true", help="replace an existing PDF and its .json")
    e = sub.add_parser("evaluate", help="Chamfer, F-score and volume error of an asset against a reference mesh")
    e.add_argument("asset_dir", type=Path, help="asset folder (holds meshes/<name>_watertight.obj)")
    e.add_argument("--reference", type=Path, required=True, help="reference mesh (same frame, metres)")
    e.add_argument("--out", type=Path, default=None, help="write the metrics as JSON here")
    e.add_argument("--overwrite", action="store_true", help="replace an existing --out file")
    return p


def _main(args: argparse.Namespace) -> int:
    commands = {"capture": _capture, "board": _board, "run": _run, "evaluate": _evaluate}
    return commands[args.command](args) if args.command in commands else 2


def _capture(args: argparse.Namespace) -> int:
    import numpy as np

    from graspkit.errors import UserError
    from reconstruct.capture import CaptureConfig, capture
    from reconstruct.pipeline import MIN_VIEWS

    try:
        import mujoco  # noqa: F401  (sets up OpenGL on import)
    except (ImportError, AttributeError, OSError) as exc:
        raise gl_error(exc) from None

    offset = numbers(args.offset, "--offset", "X,Y in metres", "0.02,-0.01", count=2)
    make = CaptureConfig.realistic if args.realistic else CaptureConfig
    cfg = make(
        seed=args.seed,
        width=args.width,
        height=args.height,
        views_per_ring=args.views_per_ring,
        turned_over=args.turned_over,
        yaw_deg=args.yaw,
        offset=offset,
    )
    half = np.array(cfg.board.size) / 2  # off the board is for tests (photos of the bare board), not for a set
    if np.any(np.abs(cfg.offset) >= half):
        raise UserError(
            f"--offset {cfg.offset[0]:g},{cfg.offset[1]:g} m lies off the board ({2 * half[0]:g} x {2 * half[1]:g} m, "
            "centred on 0,0): the object must stand on it"
        )
    if cfg.n_views < MIN_VIEWS:  # the set is made, as asked, but `run` will not take it
        print(
            f"reconstruct capture: notice: {cfg.n_views} photos ({args.views_per_ring} a ring) are fewer than the "
            f"{MIN_VIEWS} that `reconstruct run` takes; pass --views-per-ring {-(-MIN_VIEWS // len(cfg.elevations_deg))} or more "
            "(24, the default, for plain objects)",
            file=sys.stderr,
        )
    out = capture(cfg, args.mesh, args.out, texture=args.texture, overwrite=args.overwrite)
    print(f"reconstruct: wrote {cfg.n_views} photos and their true camera poses to {out}/")
    return 0


def _board(args: argparse.Namespace) -> int:
    from graspkit.errors import UserError
    from reconstruct.board import PrintConfig, write_board_pdf

    try:
        squares = tuple(int(v) for v in args.squares.lower().split("x"))
    except ValueError:
        squares = ()
    if len(squares) != 2:
        raise UserError(f"--squares must be XxY, e.g. 9x7; got {args.squares!r}")
    cfg = PrintConfig(squares=squares, square_mm=args.square_mm, paper=args.paper.lower())
    pdf, record = write_board_pdf(cfg, args.out, overwrite=args.overwrite)
    board = cfg.board()
    print(
        f"reconstruct: wrote {pdf} ({board.squares_x}x{board.squares_y} squares of "
        f"{board.square_length * 1000:g} mm on {cfg.paper}) and {record}; print it at 100% and check the "
        "ruler measures 100 mm"
    )
    return 0


def _run(args: argparse.Namespace) -> int:
    import json

    from graspkit.charuco import BoardConfig
    from reconstruct.hull import HullConfig
    from reconstruct.pipeline import ReconstructConfig, reconstruct_asset

    cfg = ReconstructConfig(
        name=args.name,
        density=args.density,
        surface=args.surface,
        hull=HullConfig(
            voxel=args.hull_voxel_mm / 1000,
            lower_tops=HullConfig.lower_tops if args.plain_tops is None else args.plain_tops == "flat",
        ),
        board_weight=args.board_weight,
    )
    from assets import check_not_shipped
    from graspkit.files import check_input_dir, check_input_file

    check_not_shipped(args.out)
    if args.board:
        check_input_file(args.board, "--board", "board description")
    if args.turned_over is not None:
        check_input_dir(args.turned_over, "--turned-over", "photo")
    board = BoardConfig.load(args.board) if args.board else None
    facts = reconstruct_asset(
        cfg,
        args.photos,
        args.out,
        board,
        args.reference,
        args.overwrite,
        args.poses,
        turned_over=args.turned_over,
        verbose=args.verbose,
        progress=lambda line: print(f"reconstruct: {line}", file=sys.stderr, flush=True),
    )
    print(f"reconstruct: wrote the asset {args.out}/ ({args.name}.xml, meshes/, README.md)")
    root, folder = Path(args.out).resolve().parent, Path(args.out).name
    print(f"  use it: scenegen build --assets {shlex.quote(str(root))} --objects {folder} --out out/{args.name}")
    for w in facts.get("warnings", []):
        print(f"reconstruct: WARNING: {w} (also in {args.out / 'README.md'})", file=sys.stderr)
    print("  " + json.dumps(facts["reconstruction"]))
    if "quality_vs_reference" in facts:
        q = facts["quality_vs_reference"]
        print(
            f"  vs reference: chamfer {q['chamfer_mm']:.2f} mm, F@2mm {q['fscore_2mm']:.3f}, volume error {q['volume_error']}"
        )
    return 0


def _evaluate(args: argparse.Namespace) -> int:
    from graspkit.files import check_input_dir, check_input_file, check_output_file
    from reconstruct.evaluate import evaluate, format_metrics

    check_input_dir(args.asset_dir, "ASSET_DIR", "asset")
    check_input_file(args.reference, "--reference", "reference mesh")
    if args.out is not None:
        check_output_file(args.out, "--out", args.overwrite)
    metrics = evaluate(args.asset_dir, args.reference, args.out)
    for warning in metrics.get("warnings", []):
        print(f"reconstruct evaluate: WARNING: {warning}", file=sys.stderr)
    print(format_metrics(metrics))
    return 0


def main(argv: list[str] | None = None) -> int:
    """The ``reconstruct`` command (board, capture, run, evaluate); returns the exit status (2: bad input)."""
    args, debug = parse(_parser(), argv)
    os.environ.setdefault("MUJOCO_GL", "egl")
    return run("reconstruct", lambda: _main(args), debug)


if __name__ == "__main__":
    raise SystemExit(main())

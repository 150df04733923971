"""``assets``: the object catalogue.

assets list [--assets DIR] [--json]
assets import MESH --name NAME --out DIR/NAME [--density KG_M3] [--scale auto|F] [--up z|y|x] [--license TEXT]
"""

from __future__ import annotations

import argparse
import json
import os
import shlex
import sys
from pathlib import Path

from graspkit.cli import OneLineParser, catalogue_args, debug_flag, parse, run


def _parser() -> argparse.ArgumentParser:
    p = OneLineParser(prog="assets", description="The object catalogue: list it, import your own meshes into it.")
    debug_flag(p)
    sub = p.add_subparsers(dest="command", required=True, parser_class=OneLineParser)
    ls = sub.add_parser("list", help="every object: name, root, class, mass, extents, hulls, source, licence")
    catalogue_args(ls, distractors=False)
    ls.add_argument("--json", action="store_true", help="print JSON instead of a table")
    im = sub.add_parser("import", help="a mesh (OBJ+MTL, STL, PLY, GLB/glTF) or an MJCF object -> an asset folder")
    im.add_argument("mesh", type=Path, help="the mesh or MJCF file")
    im.add_argument("--name", required=True, help="asset name: lower-case letters, digits, _")
    im.add_argument(
        "--out", type=Path, required=True, help="the asset folder DIR/NAME, or a catalogue root DIR (then --assets DIR)"
    )
    im.add_argument("--density", type=float, default=1000.0, help="kg/m^3 of the solid (default 1000)")
    im.add_argument("--scale", default="auto", help="auto (metres, or mm / cm where only those make sense) or F")
    im.add_argument("--up", default="z", choices=("z", "y", "x"), help="the mesh's up axis (glTF: y)")
    im.add_argument("--license", default="", help="the source mesh's licence (SPDX id or text), recorded")
    im.add_argument(
        "--thickness", type=float, default=0.0, help="an open surface (a bowl as one sheet) gets a wall this thick (mm)"
    )
    im.add_argument(
        "--hull-volume-ratio-max",
        type=float,
        default=1.3,
        help="the most the collision hulls may hold over the solid's volume (default 1.3)",
    )
    im.add_argument("--max-hulls", type=int, default=16, help="CoACD's most convex hulls (default 16)")
    im.add_argument("--overwrite", action="store_true", help="replace an asset folder graspkit wrote")
    return p


def _list(args: argparse.Namespace) -> int:
    import assets

    assets.add_roots(args.assets)
    rows = assets.listing()
    if args.json:
        print(json.dumps(rows, indent=2))
        return 0
    head = f"{'name':<22} {'class':<10} {'mass kg':>8} {'extents mm':<20} {'hulls':>5}  {'source':<26} {'licence':<12} root"
    print(head)
    for r in rows:
        ext = "x".join(f"{v:g}" for v in r["extents_mm"])
        print(
            f"{r['name']:<22} {r['class']:<10} {r['mass_kg']:>8.3f} {ext:<20} {r['hulls']:>5}  "
            f"{r['source'][:26]:<26} {r['license'][:12]:<12} {r['root']}"
        )
    return 0


def _import(args: argparse.Namespace) -> int:
    from assets.importer import ImportConfig, import_mesh

    cfg = ImportConfig(
        name=args.name,
        density=args.density,
        scale=args.scale,
        up=args.up,
        license=args.license,
        coacd_max_hulls=args.max_hulls,
        thickness_mm=args.thickness,
        hull_volume_ratio_max=args.hull_volume_ratio_max,
    )
    import assets

    assets.check_not_shipped(args.out)
    out = import_mesh(cfg, args.mesh, args.out, overwrite=args.overwrite)
    print(f"assets import: wrote {out}/ ({cfg.name}.xml, meshes/, asset.json, README.md)")
    name = cfg.name
    entries, _ = assets._scan((*assets.roots(), out.parent.resolve()))
    others = [e for e in entries if e.name == name and e.folder != out.resolve()]
    if others:  # a plain name that two roots hold is an error wherever it is used: say the one that works
        name = f"{out.parent.resolve().name}/{name}"
        print(
            f"assets import: notice: the catalogue already has an object {cfg.name!r} ({others[0].folder}): "
            f"call this one {name}, or import it under another --name",
            file=sys.stderr,
        )
    print(f"  use it: scenegen build --assets {shlex.quote(str(out.parent))} --objects {name} --out out/{cfg.name}")
    return 0


def main(argv: list[str] | None = None) -> int:
    """The ``assets`` command (list, import); returns the exit status (2: bad input)."""
    args, debug = parse(_parser(), argv)
    os.environ.setdefault("MUJOCO_GL", "egl")
    return run("assets", lambda: {"list": _list, "import": _import}[args.command](args), debug)


if __name__ == "__main__":
    sys.exit(main())

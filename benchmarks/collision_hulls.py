"""Collision hulls of reconstructed solids: CoACD's parts against the one convex hull of a nearly convex solid.

    python benchmarks/collision_hulls.py DIR [DIR ...] [--within 0.05]

Each DIR is a ``--work`` folder of ``benchmarks/reconstruct_accuracy.py`` (``NAME/asset/meshes/NAME_watertight.obj``)
or any folder holding ``*_watertight.obj`` files. For every solid within ``--within`` of its convex hull's
volume it times ``assets.mjcf.convex_hulls`` both ways (``single_within`` 0, CoACD's parts as before, and
``--within``), with the hull count and the hulls' volume over the solid's. Prints JSON.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path


def main(argv: list[str] | None = None) -> int:
    import trimesh

    from assets.mjcf import convex_hulls
    from graspkit.provenance import provenance

    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("folders", nargs="+", type=Path)
    p.add_argument("--within", type=float, default=0.05)
    p.add_argument("--threshold", type=float, default=0.05, help="CoACD's concavity threshold (the pipeline's)")
    p.add_argument("--max-hulls", type=int, default=16)
    args = p.parse_args(argv)
    out = {"provenance": provenance(), "within": args.within, "objects": {}}
    for folder in args.folders:
        for mesh_file in sorted(folder.rglob("*_watertight.obj")):
            name = mesh_file.name.removesuffix("_watertight.obj")
            mesh = trimesh.load(mesh_file, force="mesh")
            ratio = mesh.convex_hull.volume / mesh.volume
            row: dict = {"file": str(mesh_file), "convex_hull_ratio": round(ratio, 4)}
            if ratio > 1.0 + args.within:
                row["path"] = "CoACD's parts either way"
            else:
                for label, within in (("one_hull", args.within), ("coacd", 0.0)):
                    t = time.perf_counter()
                    hulls = convex_hulls(mesh, args.threshold, args.max_hulls, single_within=within)
                    row[label] = {
                        "hulls": len(hulls),
                        "s": round(time.perf_counter() - t, 1),
                        "hull_volume_ratio": round(sum(h.volume for h in hulls) / mesh.volume, 4),
                    }
            out["objects"][f"{folder.name}/{name}"] = row
            print(json.dumps({name: row}), file=sys.stderr, flush=True)
    print(json.dumps(out, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

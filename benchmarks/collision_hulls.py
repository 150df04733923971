"""Collision hulls of reconstructed solids: CoACD as it comes against the reconstruction's settings.

    python benchmarks/collision_hulls.py DIR [DIR ...] [--objects a,b]

Each DIR is a ``--work`` folder of ``benchmarks/reconstruct_accuracy.py`` (``NAME/asset/meshes/NAME_watertight.obj``)
or any folder holding ``*_watertight.obj`` files. Every solid's hulls are made twice by
``assets.mjcf.decompose``: with CoACD's own search (150 iterations) on the whole solid, and with the
reconstruction's ``ReconstructConfig`` (its iterations and decimated input); both with the one-hull rule
(``single_hull_within``). For each: seconds, hull count, how the hulls were chosen, their summed volume over the
solid's, and the share of 20,000 points drawn inside the solid that some hull holds (1.0: nothing of the
solid sticks out of its collision shape). Prints JSON; one line per object on stderr as it goes.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np


def coverage(mesh, hulls, n: int = 20_000, seed: int = 0) -> float:
    """Share of points drawn uniformly inside ``mesh`` that lie inside at least one convex hull."""
    from scipy.spatial import ConvexHull

    rng = np.random.default_rng(seed)
    lo, hi = mesh.bounds
    pts = np.empty((0, 3))
    while len(pts) < n:
        cand = rng.uniform(lo, hi, size=(4 * n, 3))
        pts = np.concatenate([pts, cand[mesh.contains(cand)]])
    pts = pts[:n]
    inside = np.zeros(len(pts), bool)
    for h in hulls:
        eq = ConvexHull(np.asarray(h.vertices)).equations  # a.x + b <= 0 inside
        inside |= np.all(pts @ eq[:, :3].T + eq[:, 3] <= 1e-7, axis=1)
    return float(inside.mean())


def main(argv: list[str] | None = None) -> int:
    import trimesh

    from assets.mjcf import COACD_ITERATIONS, decompose
    from graspkit.provenance import provenance
    from reconstruct.pipeline import ReconstructConfig

    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("folders", nargs="+", type=Path)
    p.add_argument("--objects", default="", help="only these solids (comma-separated names)")
    args = p.parse_args(argv)
    cfg = ReconstructConfig(name="probe")
    variants = {
        "coacd_default": {"iterations": COACD_ITERATIONS, "faces": 0},
        "reconstruct": {"iterations": cfg.coacd_iterations, "faces": cfg.coacd_faces},
    }
    only = {o for o in args.objects.split(",") if o}
    out = {"provenance": provenance(), "variants": variants, "objects": {}}
    for folder in args.folders:
        for mesh_file in sorted(folder.rglob("*_watertight.obj")):
            name = mesh_file.name.removesuffix("_watertight.obj")
            if only and name not in only:
                continue
            mesh = trimesh.load(mesh_file, force="mesh")
            row: dict = {
                "file": str(mesh_file),
                "faces": len(mesh.faces),
                "convex_hull_ratio": round(mesh.convex_hull.volume / mesh.volume, 4),
            }
            for label, kw in variants.items():
                t = time.perf_counter()
                hulls, how = decompose(
                    mesh, cfg.coacd_threshold, cfg.coacd_max_hulls, single_within=cfg.single_hull_within, **kw
                )
                row[label] = {
                    "s": round(time.perf_counter() - t, 1),
                    "hulls": len(hulls),
                    "how": how,
                    "hull_volume_ratio": round(sum(h.volume for h in hulls) / mesh.volume, 4),
                    "coverage": round(coverage(mesh, hulls), 4),
                }
            out["objects"][f"{folder.name}/{name}"] = row
            print(json.dumps({name: row}), file=sys.stderr, flush=True)
    print(json.dumps(out, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

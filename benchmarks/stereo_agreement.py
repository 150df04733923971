"""How far a capture's stereo points lie from the reference, with and without the multi-view agreement check
(``reconstruct.dense.agreeing``), using the capture's true camera poses.

    python benchmarks/stereo_agreement.py PHOTOS REF.obj [--maps 0,1,2,3]

PHOTOS: a folder `reconstruct capture` wrote (images/, cameras.json); REF: the watertight reference in the
capture's object frame (upright captures: the mesh's own frame). Prints one JSON line per setting: object
points, the fraction within 2 mm of the reference and the fraction more than 5 mm off (a 60,000-point sample).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import time
from pathlib import Path

import numpy as np
import trimesh

from reconstruct.dense import agreeing, object_region, stereo_depths
from reconstruct.pipeline import ReconstructConfig


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("photos", type=Path)
    ap.add_argument("reference", type=Path)
    ap.add_argument("--maps", default="0,1,2,3", help="agree_maps settings to compare (0: no check)")
    args = ap.parse_args()
    cams = json.loads((args.photos / "cameras.json").read_text())
    views = cams["views"]
    poses = {Path(v["image"]).name: np.array(v["world_from_camera"], float).reshape(4, 4) for v in views}
    K = np.array(views[0]["K"], float).reshape(3, 3)
    ref = trimesh.load(args.reference, force="mesh")
    ref.apply_transform(np.array(cams.get("world_from_object", np.eye(4)), float).reshape(4, 4))
    base = ReconstructConfig(name="x").dense  # the pipeline's stereo settings; agree_maps set per row below
    stereo = stereo_depths(args.photos / "images", K, float(views[0].get("radial_k1", 0.0)), poses, base)
    query = trimesh.proximity.ProximityQuery(ref)
    for m in (int(x) for x in args.maps.split(",")):
        t0 = time.perf_counter()
        maps = agreeing(stereo, dataclasses.replace(base, agree_maps=m)) if m > 0 else stereo
        seconds = time.perf_counter() - t0
        p = np.concatenate([pw[object_region(pw, base)] for pw in (s.world_points() for s in maps)])
        sample = p[np.random.default_rng(0).choice(len(p), min(len(p), 60_000), replace=False)]
        dist = query.on_surface(sample)[1]
        row = {
            "agree_maps": m,
            "depth_maps": len(maps),
            "object_points": len(p),
            "within_2mm": round(float((dist < 0.002).mean()), 3),
            "over_5mm": round(float((dist > 0.005).mean()), 3),
            "check_s": round(seconds, 1),
        }
        print(json.dumps(row), flush=True)


if __name__ == "__main__":
    main()

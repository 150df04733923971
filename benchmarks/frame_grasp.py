"""``perception grasp`` (DG-BCM on one frame, shipped weights) on generated frames, against their ground truth, as JSON.

    python benchmarks/frame_grasp.py [--scenes 20] [--first-seed 5000] [--clutter 3] [--objects cola,cup,handset,apple,pear]

For each seed one scene (the named objects + ``--clutter`` distractors, noisy depth as a camera gives it) and,
for each class in it, the command's function with ``--rule box`` and ``--rule mask``: whether it found a grasp,
and whether the grasp's centre lies on an instance of that class (the scene's instance mask) or on something
else (a neighbour inside the box, the table). Seeds from 5000 on are not used by any test or tuning.
"""

from __future__ import annotations

import argparse
import json
import os
import tempfile
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")


def main() -> None:
    import cv2
    import numpy as np

    from graspkit.provenance import provenance
    from perception.frame import FrameGraspConfig, grasp_frame
    from scenegen.config import SceneConfig
    from scenegen.scene import build_scene

    ap = argparse.ArgumentParser()
    ap.add_argument("--scenes", type=int, default=20)
    ap.add_argument("--first-seed", type=int, default=5000)
    ap.add_argument("--clutter", type=int, default=3)
    ap.add_argument("--objects", default="cola,cup,handset,apple,pear")
    args = ap.parse_args()
    objects = tuple(args.objects.split(","))
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for seed in range(args.first_seed, args.first_seed + args.scenes):
            cfg = SceneConfig(objects=objects, clutter=args.clutter, seed=seed, grasp_trials=0, grasp_turned_trials=0)
            scene = build_scene(cfg, Path(tmp) / f"s{seed}")
            meta = json.loads((scene / "meta.json").read_text())
            mask = cv2.imread(str(scene / "instance_mask.png"), cv2.IMREAD_UNCHANGED)
            for name in sorted({i["name"] for i in meta["instances"]}):
                ids = [i["instance_id"] for i in meta["instances"] if i["name"] == name]
                for rule in ("box", "mask"):
                    out = Path(tmp) / f"r{seed}_{name}_{rule}"
                    t0 = time.perf_counter()
                    r = grasp_frame(
                        FrameGraspConfig(target=name, rule=rule), scene / "rgb.png", scene / "depth_noisy.tiff", out
                    )
                    seconds = time.perf_counter() - t0
                    on = None
                    if r["found"]:
                        on = bool(np.isin(mask[round(r["grasp"]["y"]), round(r["grasp"]["x"])], ids))
                    rows.append(
                        {"seed": seed, "target": name, "rule": rule, "found": r["found"], "on_target": on, "s": seconds}
                    )
    summary = {}
    for rule in ("box", "mask"):
        rs = [r for r in rows if r["rule"] == rule]
        found = [r for r in rs if r["found"]]
        summary[rule] = {
            "targets": len(rs),
            "found": len(found),
            "on_target": sum(bool(r["on_target"]) for r in found),
            "on_target_rate": round(sum(bool(r["on_target"]) for r in found) / len(rs), 4),
            "median_s": round(float(np.median([r["s"] for r in rs])), 3),
            "by_class": {
                c: f"{sum(bool(r['on_target']) for r in rs if r['target'] == c)}/{sum(r['target'] == c for r in rs)}"
                for c in sorted({r["target"] for r in rs})
            },
        }
    print(
        json.dumps(
            {
                "benchmark": "frame_grasp",
                "command": f"python benchmarks/frame_grasp.py --scenes {args.scenes} --first-seed {args.first_seed} "
                f"--clutter {args.clutter} --objects {args.objects}",
                "summary": summary,
                "rows": rows,
                "provenance": provenance(None, ("torch",)),
            },
            indent=1,
        )
    )


if __name__ == "__main__":
    main()

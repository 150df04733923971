"""Throughput of ``scenegen build``'s core loop vs the bare cost of settling and rendering, as JSON.

    python benchmarks/scenegen_build.py [--scenes 10] [--objects cola,cup] [--clutter 3]

For each seed it times (a) the whole pipeline plus writing the files (``make_scene`` + ``write_scene``),
and (b) the same scene's bare physics and rendering: ``settle_layout`` (every attempt and drop batch:
compose, compile, simulate), then one RGB and one depth render. (a)/(b) is the labelling overhead.
"""

from __future__ import annotations

import argparse
import json
import os
import tempfile
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")


def main() -> None:
    import mujoco
    import numpy as np

    from scenegen.compose import CAMERA, compose
    from scenegen.config import SceneConfig
    from scenegen.scene import make_scene, settle_layout, write_scene

    ap = argparse.ArgumentParser()
    ap.add_argument("--scenes", type=int, default=10)
    ap.add_argument("--objects", default="cola,cup")
    ap.add_argument("--clutter", type=int, default=3)
    args = ap.parse_args()
    objects = tuple(args.objects.split(","))
    full, bare, stages = [], [], {"settle": 0.0, "render": 0.0}
    attempts = 0
    for seed in range(args.scenes):
        cfg = SceneConfig(objects=objects, seed=seed, clutter=args.clutter)
        t0 = time.perf_counter()
        scene = make_scene(cfg)
        with tempfile.TemporaryDirectory() as tmp:
            write_scene(scene, Path(tmp))
        full.append(time.perf_counter() - t0)
        n_attempts = len(scene.attempts) + 1
        attempts += n_attempts
        # Bare: the same scene's physics (all attempts and drop batches), then one RGB and one depth render.
        t0 = time.perf_counter()
        settle_layout(cfg)
        t1 = time.perf_counter()
        model = compose(cfg, scene.layout).compile()
        data = mujoco.MjData(model)
        mujoco.mj_forward(model, data)
        with mujoco.Renderer(model, cfg.height, cfg.width) as r:
            r.update_scene(data, camera=CAMERA)
            r.render()
            r.enable_depth_rendering()
            r.update_scene(data, camera=CAMERA)
            r.render()
        t2 = time.perf_counter()
        bare.append(t2 - t0)
        stages["settle"] += t1 - t0
        stages["render"] += t2 - t1
    result = {
        "benchmark": "scenegen_build",
        "scenes": args.scenes,
        "objects": list(objects),
        "clutter": args.clutter,
        "image": [640, 480],
        "attempts_per_scene": attempts / args.scenes,
        "scenes_per_s_full": args.scenes / sum(full),
        "scenes_per_s_settle_render_only": args.scenes / sum(bare),
        "full_over_bare": sum(full) / sum(bare),
        "median_s_full": float(np.median(full)),
        "median_s_bare": float(np.median(bare)),
        "bare_settle_s_per_scene": stages["settle"] / args.scenes,
        "bare_render_s_per_scene": stages["render"] / args.scenes,
        "cpu_count": os.cpu_count(),
    }
    print(json.dumps(result, indent=2))


if __name__ == "__main__":
    main()

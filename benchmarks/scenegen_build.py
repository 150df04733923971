"""Throughput of ``scenegen build``'s core loop vs the bare cost of settling and rendering, as JSON.

    python benchmarks/scenegen_build.py [--scenes 8] [--objects cola,cup] [--clutter 3]

For each seed, in one process, one after the other:
- ``full``: the whole pipeline with the default simulated trials, plus writing every file
  (``make_scene`` + ``write_scene``), with its stage breakdown;
- ``analytic``: the same with ``--grasp-trials 0 --turned-trials 0`` (analytic labels only);
- ``bare``: the same scene's physics and rendering alone: ``settle_layout`` (every attempt and drop batch:
  compose, compile, simulate), then one compile, one RGB and one depth render with a new renderer, as a
  script that only simulates and renders each scene would.
- ``bare_one_gl``: the same bare work drawn with ``graspkit.render.Renderer`` (one GL context for the
  process, as the pipeline now draws) instead of a new ``mujoco.Renderer`` a scene.
``full_over_bare`` and ``analytic_over_bare`` are the labelling overheads (issue 21's targets: 2x, 1.3x),
against the bare script as issue 21 defined it; ``*_over_bare_one_gl`` are the same against the faster bare
script, i.e. what the labels cost beyond the simulation and rendering done as cheaply as the pipeline does.
Run it on an idle machine: it times wall clock.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import tempfile
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")


def _bare(cfg, layout, one_gl: bool = False) -> tuple[float, float]:
    """(settle seconds, render seconds) of the scene's bare physics and rendering (``one_gl``: with
    graspkit.render.Renderer, else a new mujoco.Renderer)."""
    import mujoco

    from graspkit.render import Renderer
    from scenegen.compose import CAMERA, compose
    from scenegen.scene import settle_layout

    t0 = time.perf_counter()
    settle_layout(cfg)
    t1 = time.perf_counter()
    model = compose(cfg, layout).compile()
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    with (Renderer if one_gl else mujoco.Renderer)(model, cfg.height, cfg.width) as r:
        r.update_scene(data, camera=CAMERA)
        r.render()
        r.enable_depth_rendering()
        r.update_scene(data, camera=CAMERA)
        r.render()
    return t1 - t0, time.perf_counter() - t1


def _pipeline(cfg) -> tuple[float, dict[str, float], object]:
    """(seconds, stage seconds, scene) of make_scene + write_scene."""
    from scenegen.scene import make_scene, write_scene

    t0 = time.perf_counter()
    scene = make_scene(cfg)
    with tempfile.TemporaryDirectory() as tmp:
        t1 = time.perf_counter()
        write_scene(scene, Path(tmp))
        t2 = time.perf_counter()
    return t2 - t0, {**scene.timings, "write": t2 - t1}, scene


def main() -> None:
    import numpy as np

    from scenegen.config import SceneConfig
    from scenegen.scene import make_scene

    ap = argparse.ArgumentParser()
    ap.add_argument("--scenes", type=int, default=8)
    ap.add_argument("--objects", default="cola,cup")
    ap.add_argument("--clutter", type=int, default=3)
    ap.add_argument("--first-seed", type=int, default=0)
    args = ap.parse_args()
    from graspkit.provenance import provenance

    started = provenance()  # at the start: a commit made during the run is not the code it ran
    objects = tuple(args.objects.split(","))
    make_scene(SceneConfig(objects=objects, seed=10**6, clutter=args.clutter))  # warm-up: imports, mesh caches
    modes = ("full", "analytic", "bare", "bare_one_gl")
    times: dict[str, list[float]] = {m: [] for m in modes}
    stages: dict[str, dict[str, float]] = {m: {} for m in modes}
    trials = attempts = 0
    for seed in range(args.first_seed, args.first_seed + args.scenes):
        cfg = SceneConfig(objects=objects, seed=seed, clutter=args.clutter)
        for mode, c in (("full", cfg), ("analytic", dataclasses.replace(cfg, grasp_trials=0, grasp_turned_trials=0))):
            t, laps, scene = _pipeline(c)
            times[mode].append(t)
            for k, v in laps.items():
                stages[mode][k] = stages[mode].get(k, 0.0) + v
            if mode == "full":
                trials += sum(tr is not None for tr in scene.trials)
                attempts += len(scene.attempts) + 1
        for mode in ("bare", "bare_one_gl"):
            settle_s, render_s = _bare(cfg, scene.layout, one_gl=mode == "bare_one_gl")
            times[mode].append(settle_s + render_s)
            stages[mode]["settle"] = stages[mode].get("settle", 0.0) + settle_s
            stages[mode]["render"] = stages[mode].get("render", 0.0) + render_s
    n = args.scenes
    total = {k: sum(v) for k, v in times.items()}
    result = {
        "benchmark": "scenegen_build",
        "command": f"python benchmarks/scenegen_build.py --scenes {n} --objects {args.objects} --clutter {args.clutter}",
        "scenes": n,
        "objects": list(objects),
        "clutter": args.clutter,
        "image": [640, 480],
        "attempts_per_scene": attempts / n,
        "trials_per_scene": trials / n,
        "s_per_scene": {k: v / n for k, v in total.items()},
        "median_s": {k: float(np.median(v)) for k, v in times.items()},
        "scenes_per_s": {k: n / v for k, v in total.items()},
        "full_over_bare": total["full"] / total["bare"],
        "analytic_over_bare": total["analytic"] / total["bare"],
        "full_over_bare_one_gl": total["full"] / total["bare_one_gl"],
        "analytic_over_bare_one_gl": total["analytic"] / total["bare_one_gl"],
        "targets": {"full_over_bare": 2.0, "analytic_over_bare": 1.3},
        "stage_s_per_scene": {m: {k: round(v / n, 4) for k, v in s.items()} for m, s in stages.items()},
        "cpu_count": os.cpu_count(),
    }
    result["provenance"] = started  # the commit and tool versions this ran on
    print(json.dumps(result, indent=2))


if __name__ == "__main__":
    main()

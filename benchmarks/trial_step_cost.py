"""Where a simulated grasp trial's time goes, and what solver variants would save, as JSON.

    python benchmarks/trial_step_cost.py [--scenes 4] [--objects cola,cup] [--clutter 3]

For the scenes of ``benchmarks/scenegen_build.py`` (same objects, clutter and seeds), the analytic candidates that
``scenegen.trials.verify_grasps`` tries (``grasp_trials`` per instance, no turned ones), each tried with the floating
2F-85: seconds and MuJoCo steps a trial, and MuJoCo's own timers per step (``mjData.timer``). Then the same trials
with one setting changed at a time, with how many outcomes changed: the gripper's link meshes out of collisions
(pads only), pyramidal friction cones, the CG solver, 10 solver iterations. Issue 21's full / bare <= 2x leaves a
scene's trials (2 x bare - analytic) seconds (``benchmarks/scenegen_build.py``): divide by its ``trials_per_scene``
and by ``step_us`` for the steps a trial could have. Run it on an idle machine: it times wall clock.
"""

from __future__ import annotations

import argparse
import json
import os
import time

os.environ.setdefault("MUJOCO_GL", "egl")


def _scenes(objects, clutter, seeds):
    import numpy as np

    from scenegen.compose import compose
    from scenegen.config import SceneConfig
    from scenegen.grasps import sample_grasps
    from scenegen.render import render
    from scenegen.scene import settle_layout

    out = []
    for seed in seeds:
        cfg = SceneConfig(objects=objects, seed=seed, clutter=clutter)
        layout, rejected, _ = settle_layout(cfg)
        spec = compose(cfg, layout)
        frame = render(spec.compile(), layout, cfg.width, cfg.height)
        rng = np.random.default_rng([cfg.seed, len(rejected), 1])
        out.append((cfg, layout, spec, sample_grasps(cfg, layout, frame.depth, frame.instance_mask, rng)))
    return out


def _trials(scenes, tweak=None) -> tuple[list[str], float, int, dict[str, float]]:
    """(outcomes, seconds, steps, timer seconds by name) of every tried candidate; ``tweak(sim)`` changes the model."""
    import mujoco

    from scenegen.trials import GripperTrials, trial_indices

    timers = [n for n in dir(mujoco.mjtTimer) if n.startswith("mjTIMER_")]
    outcomes, seconds, steps, spent = [], 0.0, 0, dict.fromkeys(timers, 0.0)
    for cfg, layout, spec, grasps in scenes:
        sim = GripperTrials(cfg, layout, spec)
        if tweak is not None:
            tweak(sim)
        approach = layout.camera.world_from_camera[:3, 2]
        for inst in layout.instances:
            idx = [k for k, g in enumerate(grasps) if g.instance_id == inst.instance_id]
            for r in trial_indices(len(idx), cfg.grasp_trials):
                t0 = time.perf_counter()
                outcomes.append(sim.try_grasp(grasps[idx[r]], approach).outcome)
                seconds += time.perf_counter() - t0
                steps += sim.data.timer[int(mujoco.mjtTimer.mjTIMER_STEP)].number  # mj_resetData zeroes the timers
                for name in timers:
                    spent[name] += sim.data.timer[int(getattr(mujoco.mjtTimer, name))].duration
    return outcomes, seconds, steps, spent


def _links_out(sim) -> None:
    m = sim.model
    for g in range(m.ngeom):
        if sim._is_gripper[m.geom_bodyid[g]] and not sim._is_pad[g]:
            m.geom_contype[g] = m.geom_conaffinity[g] = 0


def main() -> None:
    import mujoco

    from graspkit.provenance import provenance

    ap = argparse.ArgumentParser()
    ap.add_argument("--scenes", type=int, default=4)
    ap.add_argument("--objects", default="cola,cup")
    ap.add_argument("--clutter", type=int, default=3)
    args = ap.parse_args()
    scenes = _scenes(tuple(args.objects.split(",")), args.clutter, range(args.scenes))
    base, seconds, steps, spent = _trials(scenes)
    n = len(base)
    variants = {
        "gripper links out of collisions (pads only)": _links_out,
        "pyramidal friction cones": lambda sim: setattr(sim.model.opt, "cone", int(mujoco.mjtCone.mjCONE_PYRAMIDAL)),
        "CG solver": lambda sim: setattr(sim.model.opt, "solver", int(mujoco.mjtSolver.mjSOL_CG)),
        "10 solver iterations": lambda sim: setattr(sim.model.opt, "iterations", 10),
    }
    rows = {}
    for name, tweak in variants.items():
        out, s, _, _ = _trials(scenes, tweak)
        rows[name] = {
            "ms_a_trial": round(1000 * s / n, 1),
            "outcomes_changed": sum(a != b for a, b in zip(out, base, strict=True)),
        }
    step_us = 1e6 * spent["mjTIMER_STEP"] / steps
    print(
        json.dumps(
            {
                "benchmark": "trial_step_cost",
                "command": f"python benchmarks/trial_step_cost.py --scenes {args.scenes} --objects {args.objects} --clutter {args.clutter}",
                "trials": n,
                "outcomes": {k: base.count(k) for k in sorted(set(base))},
                "ms_a_trial": round(1000 * seconds / n, 1),
                "steps_a_trial": round(steps / n),
                "us_a_step": {k[len("mjTIMER_") :].lower(): round(1e6 * v / steps, 1) for k, v in spent.items() if v},
                "variants": rows,
                "step_us": round(step_us, 1),
                "provenance": provenance(None),
            },
            indent=1,
        )
    )


if __name__ == "__main__":
    main()

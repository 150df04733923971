"""Kinematics and oracle grasp success on the simulated Gen3 + 2F-85, as JSON.

    python benchmarks/grasp_benchmark.py [--ik-poses 500] [--trials 20] [--clutter 0] [--objects ...]

- FK: largest tool-position difference between Pinocchio and MuJoCo over random joint configurations;
- IK: success rate and solve times (median, 95th percentile) on random reachable tool poses (FK of
  random configurations), from the ``home`` seed with random restarts;
- oracle: ``grasp-eval``'s oracle planner on ``--trials`` single-object scenes per class (clutter 0 by
  default): success rate per class with 95% intervals, failure causes, wall time per trial.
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

    from grasp_eval.benchmark import RunConfig
    from grasp_eval.kinematics import ArmKinematics
    from grasp_eval.report import run_benchmark
    from grasp_eval.robot import HOME, RobotConfig, RobotHandles, add_robot, gen3_xml, tcp_in_bracelet

    ap = argparse.ArgumentParser()
    ap.add_argument("--ik-poses", type=int, default=500)
    ap.add_argument("--trials", type=int, default=20)
    ap.add_argument("--clutter", default="0")
    ap.add_argument("--objects", default="cola,cup,handset,apple,pear")
    args = ap.parse_args()
    from graspkit.provenance import provenance

    started = provenance()  # at the start: a commit made during the run is not the code it ran

    robot = RobotConfig()
    spec = mujoco.MjSpec()
    add_robot(spec, robot)
    model = spec.compile()
    data = mujoco.MjData(model)
    h = RobotHandles(model)
    kin = ArmKinematics(gen3_xml(), tcp_in_bracelet(model, data))
    rng = np.random.default_rng(0)
    wr = robot.world_from_robot()
    fk_err = 0.0
    for _ in range(args.ik_poses):
        q = rng.uniform(kin.lower, kin.upper)
        data.qpos[h.qpos] = q
        mujoco.mj_kinematics(model, data)
        fk_err = max(fk_err, float(np.linalg.norm((wr @ kin.fk(q))[:3, 3] - data.site_xpos[h.tcp])))
    times, ok, seeds = [], 0, []
    for _ in range(args.ik_poses):
        r = kin.ik(kin.fk(rng.uniform(kin.lower, kin.upper)), np.array(HOME), rng)
        times.append(r.seconds)
        ok += r.ok
        seeds.append(r.seeds)
    out = {
        "fk_max_error_m": fk_err,
        "ik": {
            "poses": args.ik_poses,
            "success_rate": ok / args.ik_poses,
            "median_solve_ms": round(1000 * float(np.median(times)), 3),
            "p95_solve_ms": round(1000 * float(np.percentile(times, 95)), 3),
            "mean_seeds": round(float(np.mean(seeds)), 3),
        },
    }
    cfg = RunConfig(
        objects=tuple(args.objects.split(",")),
        trials=args.trials,
        clutter=tuple(int(v) for v in args.clutter.split(",")),
        pictures=0,
    )
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory() as tmp:
        s = run_benchmark(cfg, Path(tmp) / "report", progress=False)
    out["oracle"] = {
        "clutter": list(cfg.clutter),
        "trials_per_class": args.trials,
        "success_rate": s["success_rate"],
        "per_class": {k: {"success_rate": v["success_rate"], "ci95": v["ci95"]} for k, v in s["per_class"].items()},
        "per_clutter": {k: v["success_rate"] for k, v in s["per_clutter"].items()},
        "failure_causes": s["failure_causes"],
        "median_wall_per_trial_s": s["timing_s"]["median_wall_per_trial"],
        "total_s": round(time.perf_counter() - t0, 1),
    }
    out["provenance"] = started  # the commit and tool versions this ran on
    print(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()

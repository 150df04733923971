"""Cost and outcome of simulation-verified grasp labels, as JSON.

    python benchmarks/grasp_trials.py [--scenes 6] [--objects cola,cup,handset,apple,pear] [--clutter 2]
        [--trials 1,3,6]

Each scene is settled and labelled analytically once; then, for each trials-per-object setting, the
candidates ``scenegen.trials.verify_grasps`` picks (plus one turned grasp per object) are tried with the
floating 2F-85. Prints seconds per trial and per scene, the success rate per class and of analytic vs
turned grasps, the outcome counts, and the success rate by analytic-quality rank (best, middle, worst
third of the tried candidates): how far the analytic label alone can be trusted.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import time
from collections import Counter, defaultdict

os.environ.setdefault("MUJOCO_GL", "egl")


def main() -> None:
    import numpy as np

    from scenegen.config import SceneConfig
    from scenegen.scene import make_scene
    from scenegen.trials import verify_grasps

    ap = argparse.ArgumentParser()
    ap.add_argument("--scenes", type=int, default=6)
    ap.add_argument("--objects", default="cola,cup,handset,apple,pear")
    ap.add_argument("--clutter", type=int, default=2)
    ap.add_argument("--trials", default="1,3,6")
    args = ap.parse_args()
    from graspkit.provenance import provenance

    started = provenance()  # at the start: a commit made during the run is not the code it ran
    settings = [int(v) for v in args.trials.split(",")]
    scenes = []
    t0 = time.perf_counter()
    for seed in range(args.scenes):
        cfg = SceneConfig(objects=tuple(args.objects.split(",")), seed=seed, clutter=args.clutter, grasp_trials=0)
        scenes.append(make_scene(cfg))
    label_s = (time.perf_counter() - t0) / args.scenes
    out = {"scenes": args.scenes, "clutter": args.clutter, "scene_without_trials_s": round(label_s, 3), "settings": []}
    for n in settings:
        per_class, kinds, outcomes, by_rank = (
            defaultdict(Counter),
            defaultdict(Counter),
            Counter(),
            defaultdict(Counter),
        )
        tried, t_sum = 0, 0.0
        for sc in scenes:
            cfg = dataclasses.replace(sc.cfg, grasp_trials=n, grasp_turned_trials=1)
            names = {i.instance_id: i.name for i in sc.layout.instances}
            t = time.perf_counter()
            grasps, trials = verify_grasps(cfg, sc.layout, sc.spec, sc.grasps, np.random.default_rng(sc.cfg.seed))
            t_sum += time.perf_counter() - t
            rank: dict[int, list[int]] = defaultdict(list)
            for k, (g, tr) in enumerate(zip(grasps, trials, strict=True)):
                if tr is None:
                    continue
                tried += 1
                outcomes[tr.outcome] += 1
                per_class[names[g.instance_id]][tr.success] += 1
                kinds[g.kind][tr.success] += 1
                if g.kind == "analytic":
                    rank[g.instance_id].append(k)
            for ks in rank.values():
                for j, k in enumerate(ks):
                    third = ("best", "middle", "worst")[min(2, 3 * j // max(len(ks), 1))] if len(ks) > 1 else "best"
                    by_rank[third][trials[k].success] += 1

        def rate(c: Counter) -> dict:
            total = c[True] + c[False]
            return {"tried": total, "success_rate": round(c[True] / total, 3) if total else None}

        out["settings"].append(
            {
                "grasp_trials": n,
                "turned_trials": 1,
                "trials": tried,
                "s_per_trial": round(t_sum / max(tried, 1), 4),
                "trial_s_per_scene": round(t_sum / len(scenes), 3),
                "outcomes": dict(sorted(outcomes.items())),
                "per_class": {k: rate(v) for k, v in sorted(per_class.items())},
                "analytic_vs_turned": {k: rate(v) for k, v in sorted(kinds.items())},
                "analytic_by_quality_rank": {k: rate(by_rank[k]) for k in ("best", "middle", "worst") if k in by_rank},
            }
        )
    out["provenance"] = started  # the commit and tool versions this ran on
    print(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()

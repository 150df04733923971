"""Labelled scenes per second of ``scenegen dataset`` with 1 and 2 workers, as JSON.

    python benchmarks/dataset_throughput.py [--scenes 12] [--shard-size 3]

Each run builds a fresh dataset of the five objects (clutter 0-4) in a temporary folder; the time
includes merging the splits. Scenes carry the default labels: analytic grasps and their simulated 2F-85 trials.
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
    from scenegen.dataset import DatasetConfig, build_dataset

    ap = argparse.ArgumentParser()
    ap.add_argument("--scenes", type=int, default=12)
    ap.add_argument("--shard-size", type=int, default=3)
    args = ap.parse_args()
    from graspkit.provenance import provenance

    started = provenance()  # at the start: a commit made during the run is not the code it ran
    cfg = DatasetConfig(
        objects=("cola", "cup", "handset", "apple", "pear"), scenes=args.scenes, shard_size=args.shard_size
    )
    result = {
        "benchmark": "dataset_throughput",
        "command": f"python benchmarks/dataset_throughput.py --scenes {args.scenes} --shard-size {args.shard_size}",
        "scenes": args.scenes,
        "shard_size": args.shard_size,
        "clutter": list(cfg.clutter),
        "grasp_trials": cfg.grasp_trials,
        "turned_trials": cfg.grasp_turned_trials,
        "cpu_count": os.cpu_count(),
    }
    for workers in (1, 2):
        with tempfile.TemporaryDirectory() as tmp:
            t0 = time.perf_counter()
            build_dataset(cfg, Path(tmp) / "ds", workers=workers)
            result[f"scenes_per_s_{workers}_workers"] = args.scenes / (time.perf_counter() - t0)
    result["speedup_2_over_1"] = result["scenes_per_s_2_workers"] / result["scenes_per_s_1_workers"]
    result["provenance"] = started  # the commit and tool versions this ran on
    print(json.dumps(result, indent=2))


if __name__ == "__main__":
    main()

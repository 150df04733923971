"""Labelled scenes per second of ``scenegen dataset`` with 1 and 2 workers, as JSON.

    python benchmarks/dataset_throughput.py [--scenes 12] [--shard-size 3] [--repeats 1]

Each run builds a fresh dataset of the five objects (clutter 0-4) in a temporary folder; the time
includes merging the splits. Scenes carry the default labels: analytic grasps and their simulated 2F-85 trials.
With ``--repeats R`` the 1- and 2-worker runs alternate R times and the speed-up is the median of the R
adjacent pairs, so that a slow spell of the machine falls on both. Each run also records the CPU seconds a
scene took (this process and its workers) and the CPU time the hypervisor took away (``steal``, from
/proc/stat): 2-worker scaling is (1-worker CPU per scene / 2-worker CPU per scene) x (2-worker busy share).
Before each pair, ``machine_pairs``: what the machine itself gives two processes then, the speed-up of a pure-Python
loop run in 2 processes over 1 (no memory traffic, nothing shared); on a VM whose cores are shared with others
that ceiling moves from minute to minute, and ``speedup_2_over_1`` reads against it.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import statistics
import tempfile
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")


def _cpu_s() -> float:
    """CPU seconds (user + system) of this process and of its children that have ended (the workers)."""
    me, kids = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return me.ru_utime + me.ru_stime + kids.ru_utime + kids.ru_stime


def _steal_s() -> float | None:
    """Seconds of CPU time the hypervisor gave to others, all cores (/proc/stat), or None where not known."""
    try:
        fields = Path("/proc/stat").read_text().split("\n", 1)[0].split()
        return int(fields[8]) / os.sysconf("SC_CLK_TCK")
    except (OSError, IndexError, ValueError):
        return None


def _loop(n: int) -> int:
    s = 0
    for i in range(n):
        s += i * i % 7
    return s


def _machine_speedup(n: int = 20_000_000) -> float:
    """Jobs a second of a pure-Python loop in 2 processes over 1 (each runs two jobs of ``n`` steps a process)."""
    import multiprocessing as mp

    rates = []
    for procs in (1, 2):
        with mp.get_context("spawn").Pool(procs) as pool:
            pool.map(_loop, [1000] * procs)  # started
            t0 = time.perf_counter()
            pool.map(_loop, [n] * (2 * procs), chunksize=1)
            rates.append(2 * procs / (time.perf_counter() - t0))
    return rates[1] / rates[0]


def main() -> None:
    from scenegen.dataset import DatasetConfig, build_dataset

    ap = argparse.ArgumentParser()
    ap.add_argument("--scenes", type=int, default=12)
    ap.add_argument("--shard-size", type=int, default=3)
    ap.add_argument("--repeats", type=int, default=1, help="alternate the 1- and 2-worker runs this many times")
    args = ap.parse_args()
    from graspkit.provenance import provenance

    started = provenance()  # at the start: a commit made during the run is not the code it ran
    cfg = DatasetConfig(
        objects=("cola", "cup", "handset", "apple", "pear"), scenes=args.scenes, shard_size=args.shard_size
    )
    result = {
        "benchmark": "dataset_throughput",
        "command": f"python benchmarks/dataset_throughput.py --scenes {args.scenes} --shard-size {args.shard_size} "
        f"--repeats {args.repeats}",
        "scenes": args.scenes,
        "shard_size": args.shard_size,
        "clutter": list(cfg.clutter),
        "grasp_trials": cfg.grasp_trials,
        "turned_trials": cfg.grasp_turned_trials,
        "cpu_count": os.cpu_count(),
    }
    runs, machine = [], []
    for _ in range(args.repeats):
        machine.append(round(_machine_speedup(), 3))
        for workers in (1, 2):
            with tempfile.TemporaryDirectory() as tmp:
                steal0, cpu0, t0 = _steal_s(), _cpu_s(), time.perf_counter()
                build_dataset(cfg, Path(tmp) / "ds", workers=workers)
                wall = time.perf_counter() - t0
                cpu, steal1 = _cpu_s() - cpu0, _steal_s()
            steal = None if steal0 is None or steal1 is None else steal1 - steal0
            runs.append(
                {
                    "workers": workers,
                    "wall_s": round(wall, 2),
                    "scenes_per_s": round(args.scenes / wall, 4),
                    "cpu_s_per_scene": round(cpu / args.scenes, 3),
                    "busy_share": round(cpu / (wall * workers), 3),  # of the cores it had
                    "steal_s": None if steal is None else round(steal, 2),
                }
            )
    result["runs"] = runs
    one = [r["scenes_per_s"] for r in runs if r["workers"] == 1]
    two = [r["scenes_per_s"] for r in runs if r["workers"] == 2]
    result["scenes_per_s_1_workers"] = float(statistics.median(one))
    result["scenes_per_s_2_workers"] = float(statistics.median(two))
    result["speedup_pairs"] = [round(b / a, 3) for a, b in zip(one, two, strict=True)]
    result["speedup_2_over_1"] = float(statistics.median(result["speedup_pairs"]))
    result["machine_pairs"] = machine
    result["machine_speedup_2_over_1"] = float(statistics.median(machine))
    result["provenance"] = started  # the commit and tool versions this ran on
    print(json.dumps(result, indent=2))


if __name__ == "__main__":
    main()

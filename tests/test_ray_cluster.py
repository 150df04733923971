"""scenegen dataset on a real two-node Ray cluster (``ray start``), not Ray's local mode.

A head and a second node join on this machine, each with one CPU, its own ports and temp dir; the job
connects with ``--ray-address`` and must give the bytes ``--executor local`` gives. Then a Ray worker is
killed mid-shard: Ray reruns the task and the bytes stay the same.
"""

from __future__ import annotations

import contextlib
import json
import os
import random
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import pytest

pytest.importorskip("ray")

from scenegen.dataset import DatasetConfig, build_dataset

pytestmark = pytest.mark.slow

RAY = str(Path(sys.executable).with_name("ray"))
OBJECTS = ("cola", "apple")
ARGS = ["--objects", ",".join(OBJECTS), "--seed", "9", "--clutter", "0-1", "--split", "0.5,0.5,0"]
ARGS += ["--shard-size", "1", "--grasp-trials", "0", "--turned-trials", "0"]
CFG = {"objects": OBJECTS, "seed": 9, "clutter": (0, 1), "split": (0.5, 0.5, 0.0), "shard_size": 1}
CFG |= {"grasp_trials": 0, "grasp_turned_trials": 0}


def _free_ports(n: int) -> list[int]:
    socks = [socket.socket() for _ in range(n)]
    for s in socks:
        s.bind(("127.0.0.1", 0))
    ports = [s.getsockname()[1] for s in socks]
    for s in socks:
        s.close()
    return ports


def _local_port_range() -> tuple[int, int]:
    try:
        lo, hi = Path("/proc/sys/net/ipv4/ip_local_port_range").read_text().split()
        return int(lo), int(hi)
    except (OSError, ValueError):
        return 32768, 60999


def _free_block(n: int, taken: set[int]) -> int:
    """First port of ``n`` consecutive free ports below the kernel's ephemeral range (so no port the kernel
    hands out, ours included, falls in it) and clear of ``taken``."""
    lo, _ = _local_port_range()
    rng = random.Random()
    for _ in range(200):
        base = rng.randrange(10000, lo - n)
        block = range(base, base + n)
        if taken.intersection(block):
            continue
        try:
            with contextlib.ExitStack() as stack:
                for port in block:
                    s = stack.enter_context(socket.socket())
                    s.bind(("127.0.0.1", port))
        except OSError:
            continue
        return base
    raise AssertionError(f"no {n} consecutive free ports below {lo}")


_TAKEN: set[int] = set()  # worker port blocks handed out in this run, so two nodes never share one


def _node_args(temp: Path, p: list[int]) -> list[str]:
    """One CPU, the six ports ``p`` and 41 worker ports of its own (below the ephemeral range ``p`` comes
    from, so nothing clashes with another Ray on the machine nor with this cluster's other ports), its temp dir."""
    workers = _free_block(41, _TAKEN | set(p))
    _TAKEN.update(range(workers, workers + 41))
    return [
        "--num-cpus=1",
        f"--temp-dir={temp}",
        f"--node-manager-port={p[0]}",
        f"--object-manager-port={p[1]}",
        f"--min-worker-port={workers}",
        f"--max-worker-port={workers + 40}",
        f"--runtime-env-agent-port={p[2]}",
        f"--dashboard-agent-listen-port={p[3]}",
        f"--dashboard-agent-grpc-port={p[4]}",
        f"--metrics-export-port={p[5]}",
        "--disable-usage-stats",
    ]


@pytest.fixture(scope="module")
def cluster():
    """(head address, env): a head and a second node, stopped (with everything they started) at the end."""
    root = Path(tempfile.mkdtemp(prefix="gk-ray-", dir="/tmp"))  # short: Ray's unix sockets live under it
    env = {**os.environ, "RAY_USAGE_STATS_ENABLED": "0", "RAY_TMPDIR": str(root)}
    port, *ports = _free_ports(13)  # all at once, so no two are the same
    address = f"127.0.0.1:{port}"
    try:
        head = [RAY, "start", "--head", f"--port={port}", "--node-ip-address=127.0.0.1", "--include-dashboard=false"]
        head += _node_args(root / "head", ports[:6])
        _ray_start(head, env)
        node = [
            RAY,
            "start",
            f"--address={address}",
            "--node-ip-address=127.0.0.1",
            *_node_args(root / "node", ports[6:]),
        ]
        _ray_start(node, env)
        _wait_for_nodes(address, env, 2)
        yield address, env
    finally:
        _stop(root)
        shutil.rmtree(root, ignore_errors=True)


def _stop(root: Path) -> None:
    """Stop this cluster's processes (those started with ``root`` in their command line and all their
    descendants), not every Ray on the machine as ``ray stop`` would."""
    import psutil  # a dependency of Ray

    mine: dict[int, psutil.Process] = {}
    for p in psutil.process_iter(["cmdline"]):
        if str(root) in " ".join(p.info["cmdline"] or []):
            for q in [p, *p.children(recursive=True)]:
                mine[q.pid] = q
    for p in mine.values():
        with contextlib.suppress(psutil.Error):
            p.terminate()
    _, left = psutil.wait_procs(list(mine.values()), timeout=10)
    for p in left:
        with contextlib.suppress(psutil.Error):
            p.kill()


def _ray_start(cmd: list[str], env: dict) -> None:
    done = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=120, check=False)
    assert done.returncode == 0, done.stdout[-2000:] + done.stderr[-2000:]


def _wait_for_nodes(address: str, env: dict, n: int) -> None:
    code = (
        "import ray, sys; ray.init(address=sys.argv[1], logging_level='ERROR'); "
        "print(sum(x['Alive'] for x in ray.nodes()))"
    )
    deadline = time.time() + 60
    while time.time() < deadline:
        done = subprocess.run(
            [sys.executable, "-c", code, address], env=env, capture_output=True, text=True, check=False
        )
        if done.returncode == 0 and done.stdout.strip().splitlines()[-1:] == [str(n)]:
            return
        time.sleep(1.0)
    raise AssertionError(f"the Ray cluster at {address} did not show {n} nodes")


def _files(folder: Path) -> dict[str, bytes]:
    return {
        str(p.relative_to(folder)): p.read_bytes()
        for p in sorted(folder.rglob("*"))
        if p.is_file() and p.relative_to(folder).parts[0] != "logs"
    }


def _job(out: Path, scenes: int, address: str, env: dict) -> subprocess.Popen:
    cmd = [sys.executable, "-m", "scenegen.cli", "dataset", *ARGS, "--scenes", str(scenes), "--out", str(out)]
    cmd += ["--executor", "ray", "--ray-address", address]
    return subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _attempts(out: Path) -> list[dict]:
    f = out / "logs" / "ray_tasks.jsonl"
    return [json.loads(line) for line in f.read_text().splitlines()] if f.is_file() else []


def test_two_node_cluster_gives_the_local_bytes(cluster, tmp_path):
    address, env = cluster
    local = tmp_path / "local"
    build_dataset(DatasetConfig(scenes=4, **CFG), local)
    out = tmp_path / "cluster"
    job = _job(out, 4, address, env)
    _, err = job.communicate(timeout=300)
    assert job.returncode == 0, err
    assert _files(out) == _files(local)
    nodes = {a["node"] for a in _attempts(out)}
    assert len(nodes) == 2, _attempts(out)  # both nodes ran shards


def test_a_killed_worker_is_retried_and_the_bytes_do_not_change(cluster, tmp_path):
    address, env = cluster
    local = tmp_path / "local"
    build_dataset(DatasetConfig(scenes=6, **CFG), local)
    out = tmp_path / "cluster"
    job = _job(out, 6, address, env)
    victim = None
    deadline = time.time() + 120
    while victim is None and time.time() < deadline:  # a worker busy in a shard: its temp folder exists
        assert job.poll() is None, job.communicate()
        busy = {int(p.name.split(".")[1].split("-")[1]) for p in (out / "shards").glob(".shard-*.tmp-*")}
        started = [a for a in _attempts(out) if a["shard"] in busy]
        if started:
            victim = started[-1]
            os.kill(victim["pid"], signal.SIGKILL)
        time.sleep(0.05)
    assert victim is not None, "no shard was caught in progress"
    _, err = job.communicate(timeout=300)
    assert job.returncode == 0, err
    runs = [a for a in _attempts(out) if a["shard"] == victim["shard"]]
    assert len(runs) >= 2, runs  # Ray ran the killed shard again, in another worker process
    assert runs[-1]["pid"] != victim["pid"]
    assert _files(out) == _files(local)

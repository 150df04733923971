"""Child processes: results and errors come back, and a child never outlives its call or its parent."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from graspkit.errors import EnvironmentFaultError, UserError
from graspkit.procs import call_in_child

SCRIPT = """
import signal, sys, time
from graspkit.errors import Terminated
from graspkit.procs import call_in_child

def on_term(signum, frame):
    raise Terminated()

signal.signal(signal.SIGTERM, on_term)
try:
    call_in_child("a test", "time:sleep", 60)
except Terminated:
    print("terminated", flush=True)
    time.sleep(3.0)  # the clean-up after it: the child must be gone already
    sys.exit(143)
"""


def test_a_child_gives_its_result_and_its_errors():
    assert call_in_child("a test", "json:dumps", [1, 2], indent=None) == "[1, 2]"
    with pytest.raises(UserError, match="--seed must be a whole number"):
        call_in_child("a test", "graspkit.errors:check_seed", -1)
    with pytest.raises(RuntimeError, match="JSONDecodeError"):
        call_in_child("a test", "json:loads", "{")
    with pytest.raises(EnvironmentFaultError, match=r"a test was killed \(SIGKILL\), most often .* memory"):
        call_in_child("a test", "os:kill", 0, int(signal.SIGKILL))  # its own process group: itself alone


def _children(pid: int) -> list[int]:
    out = []
    for task in Path(f"/proc/{pid}/task").iterdir():
        out += [int(c) for c in (task / "children").read_text().split()]
    return out


def _start() -> tuple[subprocess.Popen, int]:
    root = Path(__file__).resolve().parents[1]
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(root), os.environ.get("PYTHONPATH", "")])}
    proc = subprocess.Popen([sys.executable, "-c", SCRIPT], stdout=subprocess.PIPE, text=True, env=env)
    deadline = time.monotonic() + 30
    while not (kids := _children(proc.pid)):
        assert proc.poll() is None
        assert time.monotonic() < deadline
        time.sleep(0.05)
    time.sleep(1.0)  # the child is in its call
    return proc, kids[0]


def _gone(pid: int, within: float) -> bool:
    deadline = time.monotonic() + within
    while time.monotonic() < deadline:
        try:
            state = Path(f"/proc/{pid}/stat").read_text().split(") ")[-1][0]
        except FileNotFoundError:
            return True
        if state == "Z":  # dead, not yet reaped by whoever inherited it
            return True
        time.sleep(0.05)
    return False


@pytest.mark.skipif(not Path("/proc/self/task").exists(), reason="reads children from Linux's /proc")
def test_sigterm_stops_the_child_at_once_and_a_killed_parent_takes_it_along():
    proc, child = _start()
    t0 = time.monotonic()
    proc.send_signal(signal.SIGTERM)
    assert proc.stdout.readline().strip() == "terminated"
    assert time.monotonic() - t0 < 3.0
    assert _gone(child, 1.0)
    assert proc.poll() is None  # still cleaning up
    assert proc.wait(10) == 143
    proc, child = _start()
    proc.kill()  # no clean-up runs: the child must die with it (PR_SET_PDEATHSIG)
    proc.wait(10)
    assert _gone(child, 3.0)

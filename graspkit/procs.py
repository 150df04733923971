"""Child processes that die with their parent (a pool worker must not outlive a killed job), and long C calls
that do not hold off Ctrl-C and SIGTERM."""

from __future__ import annotations

import contextlib
import ctypes
import ctypes.util
import os
import signal
import subprocess
import sys
import threading
from typing import TYPE_CHECKING, TypeVar

if TYPE_CHECKING:
    import multiprocessing.process
    from collections.abc import Callable, Iterable

T = TypeVar("T")

_CHILDREN: set[subprocess.Popen] = set()  # call_in_child's processes now running

_PR_SET_PDEATHSIG = 1


def die_with_parent(parent_pid: int) -> None:
    """In a child process: ask Linux to SIGKILL it when its parent dies (``prctl(PR_SET_PDEATHSIG)``),
    then exit at once if the parent is already gone; ignore Ctrl-C, which the parent handles for all.
    Elsewhere than Linux only the Ctrl-C part applies."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6", use_errno=True)
        libc.prctl(_PR_SET_PDEATHSIG, signal.SIGKILL, 0, 0, 0)
    except (OSError, AttributeError):
        return
    if os.getppid() != parent_pid:  # the parent died before the request took effect
        os._exit(1)


def stop_processes(processes: Iterable[multiprocessing.process.BaseProcess], timeout: float = 5.0) -> None:
    """Terminate ``processes`` (multiprocessing.Process), then kill those still alive after ``timeout``."""
    processes = [p for p in processes if p.is_alive()]
    for p in processes:
        p.terminate()
    for p in processes:
        p.join(timeout)
        if p.is_alive():
            p.kill()
            p.join(1.0)


def interruptible(fn: Callable[..., T], *args, **kwargs) -> T:
    """``fn(*args, **kwargs)``, a long call into C that releases the GIL (CoACD, COLMAP), run so that Ctrl-C and
    SIGTERM are not held off (see :func:`side_by_side`). Outside the main thread, a plain call."""
    if threading.current_thread() is not threading.main_thread():
        return fn(*args, **kwargs)
    return side_by_side(lambda: fn(*args, **kwargs))[0]


def side_by_side(*calls: Callable[[], T]) -> list[T]:
    """Each call in a daemon thread of its own, the main thread waiting in short steps; their results in order,
    or the first call's error. Python runs signal handlers only between bytecodes, so a long C call in the main
    thread held off Ctrl-C and SIGTERM until it returned (CoACD on a scan: over 10 minutes), and a thread pool's
    workers held off the exit. Here the KeyboardInterrupt (or Terminated) comes within 0.2 s, and the calls are
    left to run until the process exits."""
    boxes: list[dict] = [{} for _ in calls]

    def run(call: Callable[[], T], box: dict) -> None:
        try:
            box["result"] = call()
        except BaseException as exc:  # handed to the waiting thread
            box["error"] = exc

    workers = [
        threading.Thread(target=run, args=(c, b), name=f"graspkit call {k}", daemon=True)
        for k, (c, b) in enumerate(zip(calls, boxes, strict=True))
    ]
    for w in workers:
        w.start()
    try:
        for w in workers:
            while w.is_alive():
                w.join(0.2)  # a signal's handler runs here, and its exception leaves the wait
    except BaseException:
        for proc in list(_CHILDREN):  # the calls' children stop now, not at the exit
            _kill(proc)
        raise
    for b in boxes:
        if "error" in b:
            raise b["error"]
    return [b["result"] for b in boxes]


def call_in_child(what: str, target: str, *args, **kwargs):
    """``module:function(*args, **kwargs)`` in a fresh Python process; its arguments and its result are JSON,
    and its UserError is raised here as the same class; ``what`` names it in the errors ("COLMAP's SfM"). For C code that must stop at once: pycolmap, given
    SIGTERM in the middle of a step run in a thread, now and then ended the process with ``std::terminate``
    from its own threads (a C stack trace after the CLI's message, 3 of 48 tries; once exit -6). A child is
    killed (SIGKILL) the moment its call is given up (Ctrl-C, SIGTERM), in its own process group (a terminal's
    Ctrl-C reaches only the parent, which stops it), and dies with its parent."""
    import json
    import tempfile

    from graspkit import errors

    package_root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join(p for p in (package_root, env.get("PYTHONPATH", "")) if p)
    with tempfile.TemporaryDirectory(prefix="graspkit-child-") as tmp:
        result = os.path.join(tmp, "result.json")
        proc = subprocess.Popen(
            [sys.executable, "-m", "graspkit.child", str(os.getpid()), result],
            stdin=subprocess.PIPE,
            env=env,
            start_new_session=True,
        )
        _CHILDREN.add(proc)
        try:
            # The wait returns early with the exception of a signal's handler (Ctrl-C, SIGTERM).
            proc.communicate(json.dumps({"target": target, "args": args, "kwargs": kwargs}).encode())
        except BaseException:
            _kill(proc)
            raise
        finally:
            _CHILDREN.discard(proc)
        if not os.path.exists(result):
            if proc.returncode == -signal.SIGKILL:
                raise errors.EnvironmentFaultError(
                    f"{what} was killed (SIGKILL), most often by the kernel when memory runs out; "
                    "close other programs or give it fewer or smaller inputs"
                )
            raise RuntimeError(f"{what} ({target}) died in its child process (exit {proc.returncode})")
        with open(result) as f:
            out = json.load(f)
    if "error" not in out:
        return out["result"]
    if out["error"] == "internal":
        raise RuntimeError(f"{what} ({target}) in its child process: {out['message']}")
    raise getattr(errors, out["error"], errors.UserError)(out["message"])


def _kill(proc: subprocess.Popen) -> None:
    with contextlib.suppress(ProcessLookupError):
        proc.kill()
    with contextlib.suppress(Exception):
        proc.wait(5.0)


def usable_cpus() -> int:
    """The cores this process may run on (its affinity mask; a container's limit shows there), at least 1."""
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1

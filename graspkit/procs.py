"""Child processes that die with their parent: a pool worker must not outlive a killed job."""

from __future__ import annotations

import ctypes
import ctypes.util
import os
import signal
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    import multiprocessing.process
    from collections.abc import Iterable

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

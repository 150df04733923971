"""Test environment: headless EGL rendering, passive OpenMP waits, the offline Menagerie copy."""

import os
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")
_menagerie = Path(__file__).resolve().parents[1].parent / "shared" / "menagerie"
if _menagerie.is_dir():
    os.environ.setdefault("MENAGERIE_ROOT", str(_menagerie))


def pytest_collection_modifyitems(config, items):
    """The slow tests first (a stable sort): run with ``-n 2``, the long reconstructions start at once and
    the short tests fill the other worker, instead of a long test starting last."""
    items.sort(key=lambda item: item.get_closest_marker("slow") is None)

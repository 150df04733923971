"""Provenance and safe output: tool versions, deterministic JSON, write-to-temp-then-rename folders."""

from __future__ import annotations

import contextlib
import dataclasses
import functools
import hashlib
import json
import os
import platform
import subprocess
from collections.abc import Iterator
from importlib import metadata
from pathlib import Path
from typing import Any

#: Distributions whose versions are recorded in every output folder.
TRACKED_PACKAGES = ("graspkit", "mujoco", "numpy", "opencv-python-headless", "trimesh", "coacd", "pycocotools")


def versions(extra: tuple[str, ...] = ()) -> dict[str, str]:
    """Installed versions of the tracked packages (and ``extra``), plus Python's; 'missing' if absent."""
    return dict(_versions(tuple(extra)))


@functools.lru_cache(maxsize=16)
def _versions(extra: tuple[str, ...]) -> dict[str, str]:
    """Read once a process: the installed packages do not change under a running job."""
    out = {"python": platform.python_version()}
    for name in (*TRACKED_PACKAGES, *extra):
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            out[name] = "missing"
    return out


#: The checkout graspkit runs from (its packages sit at the top of the repository).
REPO = Path(__file__).resolve().parents[1]


def source() -> dict[str, Any]:
    """The git commit graspkit runs from and whether tracked files differ from it:
    ``{"commit": 40 hex digits, "dirty": bool}``; both None outside a git checkout (an installed wheel)."""
    return dict(_source())


@functools.lru_cache(maxsize=1)
def _source() -> dict[str, Any]:
    """Asked once a process. Untracked files (outputs written inside the checkout) do not make it dirty."""

    def git(*args: str) -> str | None:
        try:
            done = subprocess.run(
                ["git", "-C", str(REPO), *args], capture_output=True, text=True, timeout=30, check=False
            )
        except (OSError, subprocess.TimeoutExpired):
            return None
        return done.stdout.strip() if done.returncode == 0 else None

    if not (REPO / ".git").exists():
        return {"commit": None, "dirty": None}
    commit = git("rev-parse", "HEAD")
    status = git("status", "--porcelain", "--untracked-files=no")
    return {"commit": commit, "dirty": None if status is None else bool(status)}


def file_sha256(path: Path) -> str:
    """sha256 (hex) of a file's bytes; hashed again only when its size or modification time changes."""
    st = os.stat(path)
    return _file_sha256(str(Path(path).resolve()), st.st_size, st.st_mtime_ns)


@functools.lru_cache(maxsize=64)
def _file_sha256(path: str, _size: int, _mtime_ns: int) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def provenance(weights: dict[str, Path | None] | None = None, extra: tuple[str, ...] = ()) -> dict[str, Any]:
    """What made an output: ``commit`` and ``dirty`` (:func:`source`), ``versions`` (:func:`versions` with
    ``extra``) and, for each named weights file used, ``{"file": path, "sha256": hex}`` under ``weights``."""
    out: dict[str, Any] = {**source(), "versions": versions(extra)}
    if weights:
        out["weights"] = {
            k: {"file": str(v), "sha256": file_sha256(v)} for k, v in sorted(weights.items()) if v is not None
        }
    return out


_PLAIN = frozenset({str, int, float, bool, type(None)})


def to_jsonable(obj: Any) -> Any:
    """Dataclasses, tuples, paths and numpy scalars/arrays to plain JSON types."""
    if type(obj) in _PLAIN:  # most of a label file: answered before the slower checks
        return obj
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        return {f.name: to_jsonable(getattr(obj, f.name)) for f in dataclasses.fields(obj) if not _omitted(obj, f)}
    if isinstance(obj, dict):
        return {str(k): to_jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [to_jsonable(v) for v in obj]
    if isinstance(obj, Path):
        return str(obj)
    if hasattr(obj, "tolist"):  # numpy arrays and scalars
        return obj.tolist()
    return obj


def _omitted(obj: Any, f: dataclasses.Field) -> bool:
    """A field named in the class's ``RECORD_IF_SET`` (added after its file format froze) is left out of
    the record while at its default, so the outputs of configs that do not use it keep their bytes."""
    return f.name in getattr(obj, "RECORD_IF_SET", ()) and getattr(obj, f.name) == f.default


def dumps(obj: Any) -> str:
    """Deterministic JSON text (sorted keys, fixed indent, trailing newline)."""
    return json.dumps(to_jsonable(obj), indent=2, sort_keys=True) + "\n"


def write_json(path: Path, obj: Any) -> None:
    """``obj`` as :func:`dumps` text to ``path`` (not atomic; inside a temporary output folder)."""
    Path(path).write_text(dumps(obj), encoding="utf-8")


@contextlib.contextmanager
def atomic_output_dir(out: Path, overwrite: bool = False) -> Iterator[Path]:
    """Yield a temporary folder beside ``out``; on success rename it to ``out``, on error delete it.

    ``out`` never holds a half-written result: it is either absent, the old result, or the new one.
    It is checked first (:func:`graspkit.files.check_output_dir`): an existing non-empty ``out`` is
    replaced only with ``overwrite=True``, and only when graspkit wrote it.
    """
    from graspkit.files import check_output_dir, staged_dir

    out = check_output_dir(Path(out), overwrite=overwrite)
    with staged_dir(out, replace=overwrite) as tmp:  # a folder another job filled meanwhile stays, unless asked
        yield tmp

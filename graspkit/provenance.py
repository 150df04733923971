"""Provenance and safe output: tool versions, deterministic JSON, write-to-temp-then-rename folders."""

from __future__ import annotations

import contextlib
import dataclasses
import functools
import json
import platform
import shutil
import tempfile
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


def to_jsonable(obj: Any) -> Any:
    """Dataclasses, tuples, paths and numpy scalars/arrays to plain JSON types."""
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
    Path(path).write_text(dumps(obj), encoding="utf-8")


@contextlib.contextmanager
def atomic_output_dir(out: Path, overwrite: bool = False) -> Iterator[Path]:
    """Yield a temporary folder beside ``out``; on success rename it to ``out``, on error delete it.

    ``out`` never holds a half-written result: it is either absent, the old result, or the new one.
    It is checked first (:func:`graspkit.files.check_output_dir`): an existing non-empty ``out`` is
    replaced only with ``overwrite=True``, and only when graspkit wrote it.
    """
    from graspkit.files import check_output_dir, replace_dir

    out = check_output_dir(Path(out), overwrite=overwrite)
    out.absolute().parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.tmp-", dir=out.absolute().parent))
    try:
        yield tmp
        replace_dir(tmp, out)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise

"""Checked reads and writes: outputs validated before the work, every write checked, one-line errors.

A folder this toolkit writes carries the marker :data:`MARKER`; ``--overwrite`` replaces only such
folders, never a user's file or a foreign folder.
"""

from __future__ import annotations

import contextlib
import json
import os
import shutil
import tempfile
import threading
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np

from graspkit.errors import EnvironmentFaultError, UserError

#: Written into every output folder; ``--overwrite`` replaces only folders that hold it.
MARKER = ".graspkit-output"
#: Files that mark a folder written by a graspkit older than the marker.
_LEGACY_MARKS = ("asset.json", "meta.json", "summary.json", "cameras.json")


def _nearest_existing(path: Path) -> Path:
    p = path.absolute()
    while not p.exists() and p != p.parent:
        p = p.parent
    return p


def check_creatable(path: Path, flag: str) -> None:
    """Raise unless ``path`` (which need not exist) could be created: its nearest existing ancestor is a
    folder in which a file can be made (tried for real: root ignores permission bits)."""
    base = _nearest_existing(path.parent if path.exists() else path)
    if not base.is_dir():
        raise UserError(f"{flag} {path}: {base} is a file, not a folder; choose another {flag}")
    try:
        fd, probe = tempfile.mkstemp(prefix=".graspkit-probe-", dir=base)
        os.close(fd)
        os.unlink(probe)
    except OSError as exc:
        from graspkit.cli import describe

        code, _ = describe(exc)
        err = EnvironmentFaultError if code == 1 else UserError
        why = exc.strerror or type(exc).__name__
        raise err(f"{flag} {path} cannot be written ({why.lower()} in {base}); choose another {flag}") from None


def check_output_file(out: Path, flag: str = "--out", overwrite: bool = False) -> Path:
    """Validate a file to write before any work: not a folder, not an existing file (unless
    ``overwrite``), and creatable. Returns ``out``."""
    out = Path(out)
    if out.is_dir():
        raise UserError(f"{flag} {out} is a folder; give a file path, e.g. {out / 'metrics.json'}")
    if out.exists() and not overwrite:
        raise UserError(f"{flag} {out} already exists; pass --overwrite or choose another {flag}")
    check_creatable(out, flag)
    return out


def is_tool_output(folder: Path) -> bool:
    """True when ``folder`` was written by graspkit (the marker, or an older output's provenance file)."""
    return (folder / MARKER).is_file() or any((folder / f).is_file() for f in _LEGACY_MARKS)


def is_or_holds(folder: Path, path: Path) -> bool:
    """Whether ``folder`` is ``path`` or one of the folders above it (both resolved)."""
    folder, path = Path(folder).resolve(), Path(path).resolve()
    return folder == path or folder in path.parents


def check_output_dir(out: Path, flag: str = "--out", overwrite: bool = False) -> Path:
    """Validate a result folder before any work: not a file, not the current folder or one holding it,
    absent or empty or (with ``overwrite``) written by graspkit, and creatable. Returns ``out``."""
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise UserError(f"{flag} {out} is a file, not a folder; choose another {flag} (nothing was changed)")
    if is_or_holds(out, Path.cwd()):
        raise UserError(f"{flag} {out} is the current folder or holds it; choose a new folder for the result")
    if out.is_dir() and any(out.iterdir()):
        if not overwrite:
            raise UserError(f"{flag} {out} already exists and is not empty; pass --overwrite or choose another {flag}")
        if not is_tool_output(out):
            raise UserError(
                f"{flag} {out} was not written by graspkit (no {MARKER}); --overwrite replaces only graspkit's "
                f"output folders: remove it yourself or choose another {flag}"
            )
    check_creatable(out, flag)
    return out


def replace_dir(tmp: Path, out: Path, marker: bool = True, replace: bool = True) -> None:
    """Move the finished folder ``tmp`` to ``out``; an old ``out`` is removed only once the new one is
    in place, and comes back if the move fails. ``marker``: write :data:`MARKER` into it first (an
    asset folder goes without: its ``asset.json`` marks it). ``replace`` False: an ``out`` that holds files
    now (another job wrote it since the check before the work) stays, and this is a one-line error."""
    tmp, out = Path(tmp), Path(out)
    if not replace and out.is_dir() and any(out.iterdir()):
        raise UserError(
            f"{out} was written by another job while this one ran; it is left as it is and this result was not "
            "kept: rerun with another --out (or --overwrite to replace it)"
        )
    if marker:
        (tmp / MARKER).write_text("written by graspkit; --overwrite may replace this folder\n")
    os.chmod(tmp, 0o755)  # mkdtemp makes it 0700
    if not out.exists():
        os.replace(tmp, out)
        return
    trash = Path(tempfile.mkdtemp(prefix=f".{out.name}.old-", dir=out.resolve().parent))
    os.replace(out, trash / out.name)
    try:
        os.replace(tmp, out)
    except BaseException:
        os.replace(trash / out.name, out)
        shutil.rmtree(trash, ignore_errors=True)
        raise
    shutil.rmtree(trash, ignore_errors=True)


@contextlib.contextmanager
def job_lock(folder: Path, command: str, resumes: str, lock: Path | None = None) -> Iterator[None]:
    """Hold ``lock`` (default ``folder``/job.lock; an exclusive ``flock``, freed by the kernel when the process
    dies, even by kill -9) while a job writes into ``folder``; a second job on it gets a one-line error at once.
    Two `scenegen dataset` runs on one --out removed each other's half-made shards ("no such file or folder").
    ``resumes``: what the user reruns once the first job is done."""
    import fcntl

    path = Path(folder) / "job.lock" if lock is None else Path(lock)
    fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        holder = os.pread(fd, 64, 0).decode(errors="replace").strip()
        os.close(fd)
        who = f" (process {holder})" if holder.isdigit() else ""
        raise UserError(
            f"another {command} job{who} is writing {folder}; let it finish or stop it, then {resumes}"
        ) from None
    except OSError:  # a file system without locks (some NFS mounts): the job runs unguarded, as before
        pass
    try:
        os.ftruncate(fd, 0)
        os.pwrite(fd, f"{os.getpid()}\n".encode(), 0)
        yield
    finally:
        os.close(fd)  # closing frees the lock


@contextlib.contextmanager
def staged_dir(out: Path, marker: bool = True, replace: bool = True) -> Iterator[Path]:
    """Yield a new temporary folder beside ``out``; on success it becomes ``out`` (:func:`replace_dir`: an
    old ``out`` goes only once the new one is in place), on any error it is removed. No checks of ``out``
    (:func:`graspkit.provenance.atomic_output_dir` checks first)."""
    out = Path(out)
    out.absolute().parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.tmp-", dir=out.absolute().parent))
    try:
        yield tmp
        replace_dir(tmp, out, marker=marker, replace=replace)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise


def write_text(path: Path, text: str) -> None:
    """Write ``text`` (UTF-8) to ``path`` atomically (see :func:`write_bytes`)."""
    write_bytes(path, text.encode("utf-8"))


def write_bytes(path: Path, data: bytes) -> None:
    """Write ``data`` to ``path`` atomically (a temporary file beside it, then renamed)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    try:
        tmp.write_bytes(data)
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def imwrite(path: Path, image: np.ndarray, params: list[int] | tuple[int, ...] = ()) -> None:
    """cv2.imwrite, checked: OpenCV returns False (no exception) when it cannot write."""
    import cv2

    path = Path(path)
    with _quiet_stderr():  # OpenCV's own lines about the failure; ours below says it in one
        ok = cv2.imwrite(str(path), image, list(params))
    if not ok:
        raise _unwritten(path)


def imencode(ext: str, image: np.ndarray, params: list[int] | tuple[int, ...] = ()) -> bytes:
    """The bytes ``cv2.imwrite`` would write for a file ending ``ext`` (".png", ".tiff"): an image written
    to several files is encoded once."""
    import cv2

    ok, buf = cv2.imencode(ext, image, list(params))
    if not ok:
        raise ValueError(f"OpenCV could not encode a {image.dtype} {image.shape} image as {ext}")
    return buf.tobytes()


def write_encoded(path: Path, data: bytes) -> None:
    """Write encoded image bytes to ``path``, checked as :func:`imwrite` is."""
    path = Path(path)
    try:
        path.write_bytes(data)
    except OSError as exc:
        raise _unwritten(path, exc.strerror or str(exc)) from None


def _unwritten(path: Path, why: str = "") -> EnvironmentFaultError:
    """The one-line error for an image that could not be written: why, and the free space where it was to go."""
    try:
        where = f"{shutil.disk_usage(_nearest_existing(path)).free / 1e6:.1f} MB free there"
    except OSError:
        where = "its folder cannot be read"
    return EnvironmentFaultError(
        f"could not write the image {path} ({why + '; ' if why else ''}{where}); free some space or choose another --out"
    )


class _Quiet:
    """fd 2 silenced once for all threads reading at once; the last one out gives it back."""

    lock = threading.Lock()
    depth = 0
    saved: int | None = None


@contextlib.contextmanager
def _quiet_stderr() -> Iterator[None]:
    """Silence file descriptor 2 (libpng and libtiff print their own lines on a corrupt file).

    Counted under a lock: with each thread saving and restoring its own copy, threads reading at once
    (reconstruct's silhouettes) left fd 2 on /dev/null for the rest of a run, its warnings with it."""
    q = _Quiet
    with q.lock:
        if q.depth == 0:
            try:
                q.saved = os.dup(2)
                with open(os.devnull, "w") as null:
                    os.dup2(null.fileno(), 2)
            except OSError:
                q.saved = None
        q.depth += 1
    try:
        yield
    finally:
        with q.lock:
            q.depth -= 1
            if q.depth == 0 and q.saved is not None:
                os.dup2(q.saved, 2)
                os.close(q.saved)
                q.saved = None


def imread(
    path: Path,
    flags: int | None = None,
    what: str = "image",
    missing: str = "is missing; regenerate the dataset or fix its labels",
    broken: str = "is not a readable image (truncated or corrupt); regenerate it",
) -> np.ndarray:
    """cv2.imread, checked: a missing, truncated or non-image file is a one-line error naming it
    ("the {what} {path} {missing}" or "... {broken}")."""
    import cv2

    path = Path(path)
    if not path.is_file():
        raise UserError(f"the {what} {path} {missing}")
    with _quiet_stderr():
        img = cv2.imread(str(path), cv2.IMREAD_COLOR if flags is None else flags)
    if img is None or img.size == 0:
        raise UserError(f"the {what} {path} {broken}")
    return img


def read_json(path: Path, what: str = "file") -> Any:
    """Parsed JSON of ``path``; a missing or invalid file is a one-line error naming it."""
    path = Path(path)
    if not path.is_file():
        raise UserError(f"the {what} {path} is missing" + ("; it is a folder" if path.is_dir() else ""))
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except json.JSONDecodeError as exc:
        raise UserError(
            f"the {what} {path} is not valid JSON ({exc.msg} at line {exc.lineno}, column {exc.colno}); "
            "it is truncated or corrupt: regenerate it"
        ) from None
    except UnicodeDecodeError:
        raise UserError(f"the {what} {path} is not JSON text; is it the file you meant?") from None


def _check_input(path: Path, flag: str, what: str, folder: bool) -> Path:
    path = Path(path)
    kind, other = ("folder", "file") if folder else ("file", "folder")
    if path.exists() and path.is_dir() != folder:
        raise UserError(f"{flag} {path} is a {other}; give the {what} {kind}")
    if not path.exists():
        raise UserError(f"{flag} {path}: no such {what} {kind}")
    return path


def check_input_file(path: Path, flag: str, what: str) -> Path:
    """Raise a one-line error unless ``path`` is an existing file."""
    return _check_input(path, flag, what, folder=False)


def check_input_dir(path: Path, flag: str, what: str) -> Path:
    """Raise a one-line error unless ``path`` is an existing folder."""
    return _check_input(path, flag, what, folder=True)

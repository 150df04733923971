"""What every graspkit command line shares: one error boundary that turns any failure into one line.

Exit codes: 0 success; 2 bad input (a path, a file, an option); 1 a fault of the machine (full or
read-only disk, no cluster) or an internal error; 130 Ctrl-C; 143 SIGTERM. ``--debug`` (anywhere on the
command line) or ``GRASPKIT_DEBUG=1`` shows the traceback instead.
"""

from __future__ import annotations

import argparse
import errno
import json
import os
import signal
import sys
import threading
from collections.abc import Callable, Sequence

from graspkit.errors import Terminated, UserError

# errno -> (what it means, what to do, exit code): 1 where the machine is at fault, 2 where the path is.
_OS_ERRORS = {
    errno.ENOSPC: ("no space left on the device", "free some space or choose another --out", 1),
    errno.EDQUOT: ("disk quota exceeded", "free some space or choose another --out", 1),
    errno.EROFS: ("read-only file system", "choose a writable --out", 1),
    errno.EACCES: ("permission denied", "choose a path you may write, or fix its permissions", 1),
    errno.EPERM: ("operation not permitted", "choose a path you may write, or fix its permissions", 1),
    errno.EIO: ("input/output error", "check the disk", 1),
    errno.ENOMEM: ("out of memory", "close other programs or use a smaller job", 1),
    errno.ENOENT: ("no such file or folder", "check the path", 2),
    errno.ENOTDIR: ("a path component is not a folder", "check the path", 2),
    errno.EISDIR: ("is a folder, not a file", "give a file path", 2),
    errno.EEXIST: ("already exists", "choose another path", 2),
    errno.ENAMETOOLONG: ("file name too long", "choose a shorter path", 2),
    errno.EBUSY: ("device or resource busy", "choose another path", 2),
}


def describe(exc: BaseException) -> tuple[int, str]:
    """(exit code, one-line message) for any exception a command may raise."""
    if isinstance(exc, UserError):
        return exc.exit_code, str(exc)
    if isinstance(exc, OSError) and exc.errno in _OS_ERRORS:
        what, fix, code = _OS_ERRORS[exc.errno]
        where = " -> ".join(str(f) for f in (exc.filename, exc.filename2) if f is not None)
        return code, f"{what}{f': {where}' if where else ''}; {fix}"
    if isinstance(exc, json.JSONDecodeError):
        return 2, f"a JSON file is not valid ({exc.msg} at line {exc.lineno}, column {exc.colno}); regenerate it"
    if isinstance(exc, UnicodeDecodeError):
        return 2, f"a text file is not UTF-8 text ({exc.reason}); is it the file you meant?"
    name = type(exc).__name__
    if name == "error" and type(exc).__module__.startswith("cv2"):
        first = str(exc).strip().splitlines()[-1] if str(exc).strip() else "cv2.error"
        return 2, f"OpenCV could not process an image ({first}); an image is missing, truncated or not an image"
    if name == "SafetensorError":
        return 2, f"a weights file is not valid safetensors ({exc}); pass weights that training wrote"
    if isinstance(exc, (ConnectionError, TimeoutError)):
        return 1, f"connection failed ({exc}); check that the service runs and the address is right"
    if isinstance(exc, MemoryError):
        return 1, "out of memory; close other programs or use a smaller job"
    if isinstance(exc, OSError):
        return 1, f"{exc.strerror or exc}{f': {exc.filename}' if exc.filename else ''}"
    text = " ".join(str(exc).split()) or "(no message)"
    return 1, f"internal error ({name}: {text[:300]}); rerun with --debug for the traceback and report it"


class OneLineParser(argparse.ArgumentParser):
    """argparse, but errors are one line (no usage block) and exit with status 2."""

    def error(self, message: str) -> None:  # type: ignore[override]
        """A usage error: one line with the fix, exit status 2 (argparse prints the whole usage)."""
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def debug_flag(parser: argparse.ArgumentParser) -> None:
    """Document ``--debug`` on the top-level parser (:func:`parse` takes it from anywhere on the line)."""
    parser.add_argument("--debug", action="store_true", help="show the traceback of an error (also GRASPKIT_DEBUG=1)")


def parse(parser: argparse.ArgumentParser, argv: Sequence[str] | None) -> tuple[argparse.Namespace, bool]:
    """(arguments, debug): ``--debug`` may stand before or after the sub-command."""
    argv = list(sys.argv[1:] if argv is None else argv)
    debug = "--debug" in argv or os.environ.get("GRASPKIT_DEBUG", "") not in ("", "0")
    return parser.parse_args([a for a in argv if a != "--debug"]), debug


def _on_sigterm(signum, frame) -> None:
    raise Terminated()


def run(prog: str, command: Callable[[], int], debug: bool = False, interrupted: str | Callable[[], str] = "") -> int:
    """Run ``command`` inside the error boundary: any exception becomes ``prog: error: ...`` on one line
    with :func:`describe`'s exit code. Ctrl-C and SIGTERM print ``interrupted`` (or the text the
    KeyboardInterrupt carries): what was kept and how to go on."""
    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGTERM, _on_sigterm)
    try:
        return command()
    except KeyboardInterrupt as exc:
        note = exc.args[0] if exc.args and isinstance(exc.args[0], str) else None
        if note is None:
            note = interrupted() if callable(interrupted) else interrupted
        how = "terminated (SIGTERM)" if isinstance(exc, Terminated) else "interrupted"
        print(f"{prog}: {how}; {note or 'no output written'}", file=sys.stderr)
        return 143 if isinstance(exc, Terminated) else 130
    except Exception as exc:
        if debug:
            raise
        code, message = describe(exc)
        print(f"{prog}: error: {message}", file=sys.stderr)
        return code
    finally:
        if threading.current_thread() is threading.main_thread():
            signal.signal(signal.SIGTERM, signal.SIG_DFL)


def names(text: str, flag: str) -> tuple[str, ...]:
    """A comma-separated list of names, blanks dropped; a one-line error when it is empty."""
    out = tuple(n.strip() for n in text.split(",") if n.strip())
    if not out:
        raise UserError(f"{flag} needs at least one name, comma-separated; got {text!r}")
    return out


def numbers(text: str, flag: str, what: str, example: str, kind: type = float, count: int | None = None) -> tuple:
    """A comma-separated list of numbers of type ``kind`` (``count`` of them, when given); otherwise a
    one-line error: "``flag`` must be ``what`` like ``example``"."""
    try:
        out = tuple(kind(v) for v in text.split(","))
    except ValueError:
        out = ()
    if not out or (count is not None and len(out) != count):
        raise UserError(f"{flag} must be {what} like {example}, got {text!r}")
    return out


def catalogue_args(p: argparse.ArgumentParser, distractors: bool = True) -> None:
    """``--assets DIR`` (repeatable: more catalogue roots) and ``--distractors NAMES``."""
    p.add_argument(
        "--assets",
        action="append",
        type=str,
        default=[],
        metavar="DIR",
        help="a folder of your asset folders (repeatable; also the GRASPKIT_ASSETS path list)",
    )
    if distractors:
        p.add_argument(
            "--distractors",
            default=None,
            help="objects the clutter is drawn from, comma-separated (default: cola,cup,handset,apple,pear)",
        )


def use_catalogue(args: argparse.Namespace) -> tuple[str, ...]:
    """Add ``--assets`` roots to the catalogue; returns the ``--distractors`` names (empty: the default)."""
    import assets

    assets.add_roots(args.assets)
    if getattr(args, "distractors", None) is None:
        return ()
    return names(args.distractors, "--distractors")

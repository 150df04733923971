"""The exceptions that CLIs turn into a one-line message (no traceback), and their exit codes."""


class UserError(Exception):
    """Bad input from a user: the message says what is wrong and how to fix it, on one line. Exit 2."""

    exit_code = 2


class EnvironmentFaultError(UserError):
    """The machine, not the input: a full or read-only disk, a cluster that does not answer. Exit 1."""

    exit_code = 1


class Terminated(KeyboardInterrupt):
    """SIGTERM, raised in the main thread so that the clean-up of Ctrl-C runs for it too."""


def check_seed(seed: int, flag: str = "--seed") -> None:
    """A one-line error for a seed that torch and numpy's seed sequences cannot both take (0 to 2^64 - 1)."""
    if not 0 <= seed < 2**64:
        raise UserError(f"{flag} must be a whole number from 0 to 2^64 - 1, got {seed}")


GL_HELP = "use MUJOCO_GL=egl with Debian's libegl1 libegl-mesa0 libgl1-mesa-dri, or MUJOCO_GL=osmesa with libosmesa6"


def gl_error(exc: BaseException) -> UserError:
    """A UserError for a MuJoCo offscreen-rendering (OpenGL) failure, naming the backend and the fix."""
    import os

    backend = os.environ.get("MUJOCO_GL", "(unset)")
    return EnvironmentFaultError(
        f"offscreen rendering failed with MUJOCO_GL={backend} ({type(exc).__name__}: {exc}); {GL_HELP}"
    )

"""What every graspkit command line shares: one-line errors, never a traceback for bad input."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable

from graspkit.errors import UserError


class OneLineParser(argparse.ArgumentParser):
    """argparse, but errors are one line (no usage block) and exit with status 2."""

    def error(self, message: str) -> None:  # type: ignore[override]
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def run(prog: str, command: Callable[[], int]) -> int:
    """Run ``command``; a UserError becomes ``prog: error: ...`` and status 2, Ctrl-C status 130."""
    try:
        return command()
    except UserError as exc:
        print(f"{prog}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"{prog}: interrupted; no output written", file=sys.stderr)
        return 130

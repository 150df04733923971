"""The other end of :func:`graspkit.procs.call_in_child`: ``python -m graspkit.child PARENT_PID RESULT``
reads ``{"target": "module:function", "args": [...], "kwargs": {...}}`` (JSON) on stdin, calls it and writes
``{"result": ...}`` or the error (``{"error": class name, "message": text}``) to the file RESULT."""

from __future__ import annotations

import importlib
import json
import os
import sys

from graspkit import errors
from graspkit.procs import die_with_parent


def main(argv: list[str]) -> int:
    parent, result = int(argv[1]), argv[2]
    die_with_parent(parent)
    request = json.loads(sys.stdin.read())
    module, name = request["target"].split(":")
    try:
        out = {"result": getattr(importlib.import_module(module), name)(*request["args"], **request["kwargs"])}
    except errors.UserError as exc:
        out = {"error": type(exc).__name__ if hasattr(errors, type(exc).__name__) else "UserError", "message": str(exc)}
    except Exception as exc:  # handed to the parent, which raises it there
        out = {"error": "internal", "message": f"{type(exc).__name__}: {exc}"}
    with open(result + ".part", "w") as f:
        json.dump(out, f)
    os.replace(result + ".part", result)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))

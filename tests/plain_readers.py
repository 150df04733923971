"""Read every exported image with the plainest standard readers, as a peer's loader would.

``python tests/plain_readers.py FOLDER`` opens each ``*.tiff`` with ``tifffile.imread`` and
``imageio.v2.imread`` and each ``*.png`` with ``imageio.v2.imread``, in a process where ``imagecodecs``
cannot be imported (GR-ConvNet's pinned environment has none), and prints one JSON line:
``{"read": N, "failed": ["path: error", ...]}``.
"""

import json
import sys
from pathlib import Path

sys.modules["imagecodecs"] = None  # an import of it raises ImportError, as where it is not installed

import imageio.v2 as imageio  # noqa: E402
import tifffile  # noqa: E402


def main(folder: Path) -> None:
    read, failed = 0, []
    for p in sorted(folder.rglob("*")):
        if p.suffix not in (".tiff", ".tif", ".png"):
            continue
        try:
            a = imageio.imread(p)
            if p.suffix != ".png":
                b = tifffile.imread(p)
                if b.dtype.name != "float32" or b.ndim != 2 or not (a == b).all():
                    raise ValueError(f"tifffile gives {b.dtype} {b.shape}, imageio {a.dtype} {a.shape}")
            read += 1
        except Exception as exc:
            failed.append(f"{p.relative_to(folder)}: {type(exc).__name__}: {exc}")
    print(json.dumps({"read": read, "failed": failed}))


if __name__ == "__main__":
    main(Path(sys.argv[1]))

"""Held-out reconstruction objects (issue 19): made like `reconstruct_objects.py`'s, but no tuning choice looks at
them. Measure a change on them only once it is chosen, and report them beside the benchmark set.

    python benchmarks/reconstruct_heldout.py --out data/heldout
    python benchmarks/reconstruct_accuracy.py --library data/heldout

A jar with a checker print (a repeating pattern in two directions), a box with horizontal stripes (along the
stereo pairs' epipolar lines) and a speckled ball. Deterministic: the same command gives the same files.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import trimesh

sys.path.insert(0, str(Path(__file__).parent))
from reconstruct_objects import _box_uv, _cylinder_uv, _noise, _on_board, library_cli


def _checker(size=1024, cell=48, a=(30, 200, 230), b=(160, 60, 20)) -> np.ndarray:
    yy, xx = np.mgrid[:size, :size]
    odd = ((yy // cell + xx // cell) % 2).astype(bool)
    img = np.zeros((size, size, 3), np.uint8)
    img[odd], img[~odd] = a, b
    return img


def _hstripes(size=1024, period=56) -> np.ndarray:
    img = np.full((size, size, 3), 220, np.uint8)
    for y in range(0, size, period):
        img[y : y + period // 2] = (40, 120, 40)
    return img


def objects(rng: np.random.Generator) -> dict:
    """name -> (mesh, uv, texture BGR, Kd, Ks, Ns, density, what it stands for), as reconstruct_objects.objects."""
    jar = _on_board(trimesh.creation.cylinder(radius=0.040, height=0.100, sections=96))
    box = _on_board(trimesh.creation.box((0.07, 0.055, 0.09)))
    ball = _on_board(trimesh.creation.icosphere(subdivisions=4, radius=0.03))
    ball_uv = np.column_stack(
        [np.arctan2(ball.vertices[:, 1], ball.vertices[:, 0]) / (2 * np.pi) + 0.5, ball.vertices[:, 2] / 0.06]
    )
    white, ks, ns = (1, 1, 1), 0.1, 50
    return {
        "jar_checker": (jar, _cylinder_uv(jar.vertices, 0.1), _checker(), white, ks, ns, 600, "checker print, round"),
        "box_hstripes": (
            box,
            _box_uv(box.vertices, (0.07, 0.055, 0.09)),
            _hstripes(),
            white,
            ks,
            ns,
            500,
            "horizontal stripes",
        ),
        "ball_speckled": (ball, ball_uv, _noise(rng, cell=6), white, ks, ns, 300, "speckled ball"),
    }


def main() -> None:
    library_cli(objects, 77)


if __name__ == "__main__":
    main()

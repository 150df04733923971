"""Held-out reconstruction objects (issue 19): made like `reconstruct_objects.py`'s, but no tuning choice looks at
them. Measure a change on them only once it is chosen, and report them beside the benchmark set.

    python benchmarks/reconstruct_heldout.py --out data/heldout
    python benchmarks/reconstruct_accuracy.py --library data/heldout

A jar with a checker print (a repeating pattern in two directions), a box with horizontal stripes (along the
stereo pairs' epipolar lines), a speckled ball, since 2026-12-23 a tin with horizontal bands and a carton
printed in rows with plain margins, and since 2026-12-24 a plain ring, a donut with sprinkles (both with a hole
through them) and a lying capsule with a banded label. Deterministic: the same command gives the same files.
"""

from __future__ import annotations

import sys
from pathlib import Path

import cv2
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


def _bands(rng, size=1024) -> np.ndarray:
    """Horizontal bands of random heights (8-60 px) and colours: a label printed in rows."""
    img = np.empty((size, size, 3), np.uint8)
    y = 0
    while y < size:
        h = int(rng.integers(8, 61))
        img[y : y + h] = rng.integers(20, 236, 3)
        y += h
    return img


def _text_rows(rng, size=1024) -> np.ndarray:
    """Rows of dark dashes of random lengths on a light print, like lines of text, with plain margins."""
    img = np.full((size, size, 3), 225, np.uint8)
    for y in range(60, size - 60, 36):
        x = int(rng.integers(40, 120))
        while x < size - 60:
            w = int(rng.integers(10, 90))
            img[y : y + 16, x : x + w] = rng.integers(10, 90, 3)
            x += w + int(rng.integers(8, 30))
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
    out = {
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
    # Added 2026-12-23, drawn after the ball's noise so that the first three stay the same files.
    tin = _on_board(trimesh.creation.cylinder(radius=0.032, height=0.105, sections=96))
    out["tin_bands"] = (tin, _cylinder_uv(tin.vertices, 0.105), _bands(rng), white, ks, ns, 700, "horizontal bands")
    carton = _on_board(trimesh.creation.box((0.09, 0.04, 0.13)))
    out["carton_text"] = (
        carton,
        _box_uv(carton.vertices, (0.09, 0.04, 0.13)),
        _text_rows(rng),
        white,
        ks,
        ns,
        300,
        "rows of print, plain margins",
    )
    # Added 2026-12-24, drawn after the carton's print: a hole through the middle, round plain tops.
    ring = _on_board(
        trimesh.creation.torus(major_radius=0.045, minor_radius=0.018, major_sections=96, minor_sections=48)
    )
    out["ring_plain"] = (
        ring,
        _torus_uv(ring.vertices, 0.045, 0.018),
        _plain((30, 140, 150)),
        white,
        ks,
        ns,
        1100,
        "plain ring",
    )
    donut = _on_board(
        trimesh.creation.torus(major_radius=0.04, minor_radius=0.02, major_sections=96, minor_sections=48)
    )
    out["donut_sprinkles"] = (
        donut, _torus_uv(donut.vertices, 0.04, 0.02), _sprinkles(rng), white, ks, ns, 400, "sprinkles, a hole"
    )  # fmt: skip
    torch_ = trimesh.creation.capsule(height=0.114, radius=0.018, count=[48, 48])
    torch_ = _on_board(torch_.apply_transform(trimesh.transformations.rotation_matrix(np.pi / 2, [0, 1, 0])))
    v = torch_.vertices
    torch_uv = np.column_stack([v[:, 0] / 0.15 + 0.5, np.arctan2(v[:, 2] - 0.018, v[:, 1]) / (2 * np.pi) + 0.5])
    out["torch_lying"] = (torch_, torch_uv, _label_bands(rng), white, ks, ns, 900, "lying capsule, banded label")
    return out


def _torus_uv(v: np.ndarray, major: float, minor: float) -> np.ndarray:
    """Around the ring (u) and around its tube (v), for a torus resting on z = 0."""
    rho = np.hypot(v[:, 0], v[:, 1])
    u = np.arctan2(v[:, 1], v[:, 0]) / (2 * np.pi) + 0.5
    return np.column_stack([u, np.arctan2(v[:, 2] - minor, rho - major) / (2 * np.pi) + 0.5])


def _plain(bgr, size=64) -> np.ndarray:
    return np.full((size, size, 3), bgr, np.uint8)


def _sprinkles(rng, size=1024) -> np.ndarray:
    """Short strokes of random colours on a pink icing."""
    img = np.full((size // 2, size, 3), (150, 120, 235), np.uint8)
    for _ in range(1800):
        x, y = (int(c) for c in rng.integers(0, (size, size // 2)))
        dx, dy = (int(c) for c in rng.integers(-8, 9, 2))
        cv2.line(img, (x, y), (x + dx, y + dy), tuple(int(c) for c in rng.integers(0, 255, 3)), 3)
    return img


def _label_bands(rng, size=512) -> np.ndarray:
    """A dark body with light bands, a word and dots: a torch's grip and label."""
    img = np.full((size, size, 3), 40, np.uint8)
    for y in range(0, size, 32):
        img[y : y + 12] = (30, 180, 250)
    cv2.putText(img, "LED 900", (60, 260), cv2.FONT_HERSHEY_SIMPLEX, 2.5, (255, 255, 255), 6)
    for _ in range(400):
        x, y = (int(c) for c in rng.integers(0, size, 2))
        cv2.circle(img, (x, y), 3, tuple(int(c) for c in rng.integers(0, 255, 3)), -1)
    return img


def main() -> None:
    library_cli(objects, 77)


if __name__ == "__main__":
    main()

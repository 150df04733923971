"""Procedural textures (RGB uint8, (H, W, 3)) with label-like detail, so objects can be photographed,
recognised and reconstructed. Row 0 is the top of the image, i.e. texture coordinate v = 1.

Each texture is drawn from a fixed generator seed, so rebuilding the assets gives the same bytes.
"""

from __future__ import annotations

import cv2
import numpy as np


def _noise(rng: np.random.Generator, shape: tuple[int, int], blur: float) -> np.ndarray:
    """Smooth noise in [-1, 1] of ``shape`` (H, W), correlated over ``blur`` pixels."""
    n = rng.standard_normal(shape).astype(np.float32)
    n = cv2.GaussianBlur(n, (0, 0), blur, borderType=cv2.BORDER_REFLECT)
    return n / (np.abs(n).max() + 1e-9)


def _speckle(img: np.ndarray, rng: np.random.Generator, amount: float) -> np.ndarray:
    """Fine per-pixel grain (printing and surface texture) that gives feature matchers something to hold."""
    grain = rng.normal(0.0, amount, img.shape[:2])[..., None]
    return np.clip(img.astype(np.float32) + grain, 0, 255).astype(np.uint8)


def _rows_for_v(v0: float, v1: float, height: int) -> tuple[int, int]:
    """Image rows covering texture v in [v0, v1] (v = 0 at the bottom row)."""
    return round((1 - v1) * height), round((1 - v0) * height)


def cola(v_wall: tuple[float, float], size: tuple[int, int] = (512, 1024)) -> np.ndarray:
    """Red can with white ribbon and lettering on the wall band ``v_wall`` (v range), silver ends."""
    rng = np.random.default_rng(101)
    h, w = size
    img = np.full((h, w, 3), (200, 200, 205), np.uint8)  # brushed aluminium, RGB
    img = np.clip(img + 12 * _noise(rng, (h, w), 1.5)[..., None], 0, 255).astype(np.uint8)
    r0, r1 = _rows_for_v(*v_wall, h)
    img[r0:r1] = (190, 18, 28)
    x = np.arange(w)
    for k, (amp, phase, thick) in enumerate([(0.18, 0.0, 10), (0.14, 1.2, 5)]):
        yc = r0 + (r1 - r0) * (0.55 + amp * np.sin(2 * np.pi * x / w * 2 + phase) * (1 if k == 0 else -1))
        pts = np.stack([x, yc], axis=1).astype(np.int32)
        cv2.polylines(img, [pts], False, (250, 250, 250), thick, cv2.LINE_AA)
    for i, text in enumerate(("GRASPKIT", "COLA")):
        org = (40 + i * w // 2, r0 + int((r1 - r0) * 0.42))
        cv2.putText(img, text, org, cv2.FONT_HERSHEY_TRIPLEX, 2.2, (255, 255, 255), 5, cv2.LINE_AA)
    for i in range(6):  # nutrition panel and barcode
        y = r0 + int((r1 - r0) * (0.72 + 0.035 * i))
        cv2.line(img, (w // 2 - 180, y), (w // 2 - 40, y), (255, 255, 255), 2)
    for xb in range(w - 160, w - 60, 4):
        if rng.random() < 0.6:
            cv2.line(img, (xb, r1 - 90), (xb, r1 - 40), (20, 20, 20), int(rng.integers(1, 3)))
    return _speckle(img, rng, 6.0)


def cup(size: tuple[int, int] = (512, 1024)) -> np.ndarray:
    """White glazed mug with a blue band and a printed logo."""
    rng = np.random.default_rng(202)
    h, w = size
    img = np.full((h, w, 3), (236, 234, 228), np.uint8)
    img = np.clip(img + 6 * _noise(rng, (h, w), 3.0)[..., None], 0, 255).astype(np.uint8)
    # The outer wall occupies roughly v in [0.05, 0.5] of the meridian (then the rim and inside).
    a, b = _rows_for_v(0.40, 0.46, h)
    img[a:b] = (30, 70, 160)
    c, d = _rows_for_v(0.12, 0.36, h)
    cx = w // 4
    cv2.circle(img, (cx, (c + d) // 2), (d - c) // 2 - 4, (30, 70, 160), 6, cv2.LINE_AA)
    cv2.putText(img, "gk", (cx - 40, (c + d) // 2 + 20), cv2.FONT_HERSHEY_DUPLEX, 2.0, (30, 70, 160), 4, cv2.LINE_AA)
    cv2.putText(
        img, "MORNING", (w // 2 + 40, (c + d) // 2 + 15), cv2.FONT_HERSHEY_DUPLEX, 1.6, (60, 60, 60), 3, cv2.LINE_AA
    )
    return _speckle(img, rng, 5.0)


def handset(size: tuple[int, int] = (512, 512)) -> np.ndarray:
    """Tiling dark-grey moulded plastic with a fine grain, speaker-hole dots and seam lines."""
    rng = np.random.default_rng(303)
    h, w = size
    img = np.full((h, w, 3), (58, 60, 64), np.uint8)
    img = np.clip(img + 14 * _noise(rng, (h, w), 2.0)[..., None], 0, 255).astype(np.uint8)
    for _ in range(120):
        x, y = (int(t) for t in rng.integers(0, [w, h]))
        cv2.circle(img, (x, y), int(rng.integers(2, 5)), (25, 25, 28), -1, cv2.LINE_AA)
    for _ in range(12):
        x0, y0 = (int(t) for t in rng.integers(0, [w, h]))
        cv2.line(img, (x0, y0), (x0 + int(rng.integers(-80, 80)), y0 + int(rng.integers(-80, 80))), (95, 98, 104), 2)
    return _speckle(img, rng, 8.0)


def fruit(
    base: tuple[int, int, int], blush: tuple[int, int, int], seed: int, size: tuple[int, int] = (512, 1024)
) -> np.ndarray:
    """Fruit skin: base colour with smooth blush patches, vertical streaks and lenticel speckles."""
    rng = np.random.default_rng(seed)
    h, w = size
    t = (0.5 + 0.5 * _noise(rng, (h, w), 40.0))[..., None]
    img = (1 - t) * np.asarray(base, np.float32) + t * np.asarray(blush, np.float32)
    streak = _noise(rng, (h // 8, w), 2.0)
    img *= (1.0 + 0.10 * cv2.resize(streak, (w, h), interpolation=cv2.INTER_LINEAR))[..., None]
    img = np.clip(img, 0, 255).astype(np.uint8)
    for _ in range(900):
        x, y = (int(v) for v in rng.integers(0, [w, h]))
        cv2.circle(img, (x, y), int(rng.integers(1, 3)), (225, 205, 150), -1, cv2.LINE_AA)
    return _speckle(img, rng, 5.0)


def apple() -> np.ndarray:
    return fruit(base=(150, 20, 25), blush=(205, 170, 50), seed=404)


def pear() -> np.ndarray:
    return fruit(base=(180, 190, 60), blush=(140, 120, 40), seed=505)

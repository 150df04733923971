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


def _lid(radius: float, px_mm: float) -> np.ndarray:
    """A can's lid seen from above, (S, S, 3) RGB, ``px_mm`` pixels per mm, centre at the middle, x right,
    y up (row 0 at y = +radius): the stay-on tab over its rivet, the scored opening beside it, the
    countersink and a ring of embossed lettering, drawn as the grey shading and ink they show in a photo."""
    rng = np.random.default_rng(111)
    s = round(2 * radius * 1000 * px_mm)
    c = s // 2
    img = np.full((s, s, 3), (196, 197, 202), np.uint8)
    img = np.clip(img + 10 * _noise(rng, (s, s), 2.0)[..., None], 0, 255).astype(np.uint8)

    def p(x_mm: float, y_mm: float) -> tuple[int, int]:
        return round(c + x_mm * px_mm), round(c - y_mm * px_mm)

    def mm(v: float) -> int:
        return max(1, round(v * px_mm))

    for r_mm, grey, thick in ((0.79, 110, 1.0), (0.84, 150, 0.6), (0.60, 150, 0.7)):  # countersink, rim, ring
        cv2.circle(img, (c, c), mm(r_mm * radius * 1000), (grey,) * 3, mm(thick), cv2.LINE_AA)
    opening = np.array([p(-5, 4), p(5, 4), p(7, 11), p(4, 19), p(-4, 19), p(-7, 11)], np.int32)
    cv2.fillPoly(img, [opening], (178, 178, 184), cv2.LINE_AA)
    cv2.polylines(img, [opening], True, (105, 105, 112), mm(0.6), cv2.LINE_AA)  # score line
    tab = np.array([p(-6, 12), p(6, 12), p(7, -9), p(0, -14), p(-7, -9)], np.int32)
    cv2.fillPoly(img, [tab], (214, 214, 220), cv2.LINE_AA)
    cv2.polylines(img, [tab], True, (90, 90, 96), mm(0.7), cv2.LINE_AA)
    cv2.ellipse(img, p(0, -7), (mm(4), mm(2.6)), 0, 0, 360, (70, 70, 76), -1, cv2.LINE_AA)  # finger hole
    cv2.circle(img, p(0, 0), mm(1.6), (120, 120, 126), -1, cv2.LINE_AA)  # rivet
    for k, ch in enumerate("RECYCLE ALUMINIUM * GRASPKIT * 330 ML *"):  # embossed ring lettering
        a = np.pi / 2 - 2 * np.pi * k / 39
        org = p(0.69 * radius * 1000 * np.cos(a) - 1.2, 0.69 * radius * 1000 * np.sin(a) - 1.2)
        cv2.putText(img, ch, org, cv2.FONT_HERSHEY_SIMPLEX, 0.09 * px_mm, (110, 110, 116), mm(0.45), cv2.LINE_AA)
    return _speckle(img, rng, 6.0)


def _base(radius: float, px_mm: float) -> np.ndarray:
    """A can's base seen from below, (S, S, 3) RGB like ``_lid``: the stamped rings of the dome and stand
    ring and the inkjet date code printed on the dome."""
    rng = np.random.default_rng(121)
    s = round(2 * radius * 1000 * px_mm)
    c = s // 2
    img = np.full((s, s, 3), (192, 193, 198), np.uint8)
    img = np.clip(img + 10 * _noise(rng, (s, s), 2.0)[..., None], 0, 255).astype(np.uint8)
    for r_mm in (4.0, 9.0, 14.5, 18.5, 24.5, 30.0):  # stamped rings
        cv2.circle(img, (c, c), int(r_mm * px_mm), (140, 140, 146), max(1, int(0.7 * px_mm)), cv2.LINE_AA)
    for row, text in enumerate(("L26121 0347", "BB 12-2027", "GK-7 A04")):  # inkjet code, dot matrix
        for k, ch in enumerate(text):
            org = (int(c + (-14 + 2.6 * k) * px_mm), int(c + (-4 + 5.5 * row) * px_mm))
            cv2.putText(img, ch, org, cv2.FONT_HERSHEY_PLAIN, 0.22 * px_mm, (35, 35, 40), max(1, int(0.5 * px_mm)))
    return _speckle(img, rng, 6.0)


def _polar(
    end: np.ndarray, v_r: tuple[np.ndarray, np.ndarray], rows: tuple[int, int], size: tuple[int, int], flip: bool
) -> np.ndarray:
    """Texture rows ``rows`` of a surface of revolution whose radius at texture v is the table ``v_r``, filled
    from the planar picture ``end`` of radius ``v_r``'s largest (u = angle around z; ``flip``: seen from below)."""
    v_tab, r_tab = v_r
    r0, r1 = rows
    h_img = end.shape[0]
    h, w = size
    v = 1.0 - (np.arange(r0, r1) + 0.5) / h
    order = np.argsort(v_tab)
    rad = np.interp(v, np.asarray(v_tab)[order], np.asarray(r_tab)[order]) / max(r_tab)
    theta = 2 * np.pi * (np.arange(w) + 0.5) / w
    x = rad[:, None] * np.cos(theta)[None, :]
    y = rad[:, None] * np.sin(theta)[None, :] * (-1 if flip else 1)
    half = (h_img - 1) / 2
    map_x = (half + x * half).astype(np.float32)
    map_y = (half - y * half).astype(np.float32)
    return cv2.remap(end, map_x, map_y, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REFLECT)


def cola(
    v_wall: tuple[float, float],
    size: tuple[int, int] = (512, 1024),
    ends: tuple[tuple[np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray]] | None = None,
) -> np.ndarray:
    """Red can with white ribbon and lettering on the wall band ``v_wall`` (v range), aluminium ends.

    ``ends``: (v, radius in m) tables of the base and the lid (the profile below and above the wall); with
    them the base gets its stamped rings and date code and the lid its tab, opening and lettering, mapped
    from planar pictures onto the (u, v) texture, so they are where they would be on a real can."""
    rng = np.random.default_rng(101)
    h, w = size
    img = np.full((h, w, 3), (200, 200, 205), np.uint8)  # brushed aluminium, RGB
    img = np.clip(img + 12 * _noise(rng, (h, w), 1.5)[..., None], 0, 255).astype(np.uint8)
    if ends is not None:
        for (v_tab, r_tab), picture, flip in ((ends[0], _base, True), (ends[1], _lid, False)):
            a, b = _rows_for_v(float(min(v_tab)), float(max(v_tab)), h)
            end = picture(float(max(r_tab)), 16.0)
            img[a:b] = _polar(end, (v_tab, r_tab), (a, b), size, flip)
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
    """The apple's skin texture: (H, W, 3) uint8 RGB, red with a yellow blush (seeded)."""
    return fruit(base=(150, 20, 25), blush=(205, 170, 50), seed=404)


def pear() -> np.ndarray:
    """The pear's skin texture: (H, W, 3) uint8 RGB, green-yellow with a brown blush (seeded)."""
    return fruit(base=(180, 190, 60), blush=(140, 120, 40), seed=505)

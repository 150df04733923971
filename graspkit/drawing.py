"""Drawing on images, shared by the overlays of scenegen, perception and grasp_eval: a palette and grasp
rectangles. Images are (H, W, 3) uint8 RGB; points are pixel (x, y)."""

from __future__ import annotations

import cv2
import numpy as np

from graspkit.formats.grasp import GraspRect

PALETTE = np.array(
    [
        (230, 25, 75),
        (60, 180, 75),
        (255, 225, 25),
        (0, 130, 200),
        (245, 130, 48),
        (145, 30, 180),
        (70, 240, 240),
        (240, 50, 230),
        (210, 245, 60),
        (250, 190, 212),
        (0, 128, 128),
        (220, 190, 255),
        (170, 110, 40),
        (128, 0, 0),
    ],
    np.float32,
)  # RGB


def draw_rect(
    img: np.ndarray,
    rect: GraspRect,
    colour: tuple[int, int, int] = (0, 255, 0),
    jaw_colour: tuple[int, int, int] = (255, 0, 0),
    thickness: int = 2,
) -> None:
    """Grasp rectangle: jaws (p1-p2 and p3-p0) in ``jaw_colour``, the closing sides in ``colour``."""
    p = np.round(rect.corners()).astype(np.int32)
    for i, c in ((0, colour), (1, jaw_colour), (2, colour), (3, jaw_colour)):
        cv2.line(img, tuple(map(int, p[i])), tuple(map(int, p[(i + 1) % 4])), c, thickness, cv2.LINE_AA)


def put_label(img: np.ndarray, text: str, x: int, y: int, scale: float = 0.45) -> None:
    """White text with a black outline, its baseline at pixel (x, y) (kept inside the image)."""
    org = (int(x), int(max(y, 10)))
    cv2.putText(img, text, org, cv2.FONT_HERSHEY_SIMPLEX, scale, (0, 0, 0), 3, cv2.LINE_AA)
    cv2.putText(img, text, org, cv2.FONT_HERSHEY_SIMPLEX, scale, (255, 255, 255), 1, cv2.LINE_AA)


def tile(images: list[np.ndarray], cols: int) -> np.ndarray:
    """Images of one size in a grid, ``cols`` wide (missing cells black)."""
    h, w = images[0].shape[:2]
    rows = -(-len(images) // cols)
    out = np.zeros((rows * h, cols * w, 3), np.uint8)
    for k, im in enumerate(images):
        r, c = divmod(k, cols)
        out[r * h : (r + 1) * h, c * w : (c + 1) * w] = im
    return out

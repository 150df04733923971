"""Pictures of what the networks see: detections (masks, boxes, labels with scores) and grasp rectangles
drawn on the RGB frame. Images (H, W, 3) uint8 RGB; boxes (x0, y0, x1, y1) and rectangles in pixels."""

from __future__ import annotations

from typing import TYPE_CHECKING

import cv2
import numpy as np

from graspkit.drawing import PALETTE, draw_rect, put_label
from graspkit.formats.categories import CATEGORY_IDS

if TYPE_CHECKING:
    from collections.abc import Iterable

    from graspkit.formats.grasp import GraspRect
    from perception.dgbcm import Detection


def draw_detections(
    rgb: np.ndarray,
    detections: Iterable[Detection],
    grasps: Iterable[tuple[GraspRect, float]] = (),
    chosen: GraspRect | None = None,
) -> np.ndarray:
    """``detections``: (label, score, box, mask) tuples or ``perception.dgbcm.Detection``s, coloured by class;
    ``grasps``: rectangles drawn thin; ``chosen``: one rectangle drawn thick (DG-BCM's answer)."""
    img = rgb.astype(np.float32)
    rows = [(d.label, d.score, d.box, d.mask) if hasattr(d, "label") else tuple(d) for d in detections]
    for label, _score, _box, mask in rows:
        if mask is not None:
            colour = PALETTE[(CATEGORY_IDS.get(label, 1) - 1) % len(PALETTE)]
            img[mask] = 0.55 * img[mask] + 0.45 * colour
    img = img.astype(np.uint8)
    for label, score, box, mask in rows:
        colour = tuple(int(c) for c in PALETTE[(CATEGORY_IDS.get(label, 1) - 1) % len(PALETTE)])
        if mask is not None:
            contours, _ = cv2.findContours(mask.astype(np.uint8), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
            cv2.drawContours(img, contours, -1, colour, 1, cv2.LINE_AA)
        x0, y0, x1, y1 = (round(v) for v in box)
        cv2.rectangle(img, (x0, y0), (x1 - 1, y1 - 1), colour, 1)
        put_label(img, f"{label} {score:.2f}", x0, y0 - 4)
    for g in grasps:
        draw_rect(img, g, thickness=1)
    if chosen is not None:
        draw_rect(img, chosen, colour=(255, 255, 255), thickness=3)
    return img

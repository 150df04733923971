"""Overlay picture: instance masks, boxes, labels and grasp rectangles drawn on the RGB image."""

from __future__ import annotations

import cv2
import numpy as np

from graspkit.formats.grasp import GraspRect
from scenegen.grasps import Grasp
from scenegen.layout import Layout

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


def draw_rect(img: np.ndarray, rect: GraspRect, colour=(0, 255, 0), jaw_colour=(255, 0, 0), thickness: int = 2) -> None:
    """Grasp rectangle: jaws (p1-p2 and p3-p0) in ``jaw_colour``, the closing sides in ``colour``."""
    p = np.round(rect.corners()).astype(np.int32)
    for i, c in ((0, colour), (1, jaw_colour), (2, colour), (3, jaw_colour)):
        cv2.line(img, tuple(map(int, p[i])), tuple(map(int, p[(i + 1) % 4])), c, thickness, cv2.LINE_AA)


def overlay(
    rgb: np.ndarray, instance_mask: np.ndarray, layout: Layout, coco: dict, grasps: list[Grasp], per_instance: int
) -> np.ndarray:
    """(H, W, 3) uint8 RGB picture for people to check a scene at a glance."""
    img = rgb.astype(np.float32)
    for inst in layout.instances:
        m = instance_mask == inst.instance_id
        img[m] = 0.55 * img[m] + 0.45 * PALETTE[(inst.instance_id - 1) % len(PALETTE)]
    img = img.astype(np.uint8)
    names = {i.instance_id: i.name for i in layout.instances}
    for ann in coco["annotations"]:
        colour = tuple(int(c) for c in PALETTE[(ann["instance_id"] - 1) % len(PALETTE)])
        m = (instance_mask == ann["instance_id"]).astype(np.uint8)
        contours, _ = cv2.findContours(m, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
        cv2.drawContours(img, contours, -1, colour, 1, cv2.LINE_AA)
        x, y, w, h = (round(v) for v in ann["bbox"])
        cv2.rectangle(img, (x, y), (x + w - 1, y + h - 1), colour, 1)
        label = f"{names[ann['instance_id']]}#{ann['instance_id']}"
        cv2.putText(img, label, (x, max(y - 4, 10)), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (0, 0, 0), 3, cv2.LINE_AA)
        cv2.putText(img, label, (x, max(y - 4, 10)), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (255, 255, 255), 1, cv2.LINE_AA)
    shown: dict[int, int] = {}
    for g in grasps:  # sorted by quality within each instance
        if shown.get(g.instance_id, 0) < per_instance:
            draw_rect(img, g.rect)
            shown[g.instance_id] = shown.get(g.instance_id, 0) + 1
    return img

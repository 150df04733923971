"""Overlay picture: instance masks, boxes, labels and grasp rectangles drawn on the RGB image."""

from __future__ import annotations

import cv2
import numpy as np

from graspkit.drawing import PALETTE, draw_rect, put_label
from scenegen.grasps import Grasp
from scenegen.layout import Layout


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
        put_label(img, f"{names[ann['instance_id']]}#{ann['instance_id']}", x, y - 4)
    shown: dict[int, int] = {}
    for g in grasps:  # sorted by quality within each instance
        if shown.get(g.instance_id, 0) < per_instance:
            draw_rect(img, g.rect)
            shown[g.instance_id] = shown.get(g.instance_id, 0) + 1
    return img

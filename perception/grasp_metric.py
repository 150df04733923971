"""Grasp maps -> rectangles, and the rectangle metric, exactly as GR-ConvNet computes them.

- ``post_process``: quality and angle maps smoothed with a Gaussian (sigma 2), angle = atan2(sin, cos)/2,
  width map * WIDTH_SCALE (sigma 1);
- ``detect_grasps``: local maxima of the quality map (``min_distance`` 20 px, ``threshold`` 0.2),
  highest first; each gives a rectangle with the angle and opening read at the peak and a jaw of half
  the opening (GR-ConvNet's ``Grasp.as_gr``: width = length / 2);
- ``correct``: a predicted rectangle is correct when, for some ground-truth rectangle, the angles differ by
  less than 30 degrees (modulo 180) and the IoU of the two rectangles exceeds 0.25. IoU by shapely
  polygons (GR-ConvNet rasterises with skimage; the two agree to a pixel's area).

Pixels are (x, y); angles in radians, wrapped to [-pi/2, pi/2).
"""

from __future__ import annotations

import cv2
import numpy as np
from shapely.geometry import Polygon

from graspkit.formats.grasp import GraspRect, wrap_angle
from perception.grasp_net import WIDTH_SCALE

ANGLE_THRESHOLD = np.pi / 6
IOU_THRESHOLD = 0.25


def post_process(
    q: np.ndarray, cos: np.ndarray, sin: np.ndarray, width: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(H, W) raw maps -> (quality, angle in radians, opening in pixels)."""
    q = cv2.GaussianBlur(q.astype(np.float32), (0, 0), 2.0)
    ang = cv2.GaussianBlur((np.arctan2(sin, cos) / 2.0).astype(np.float32), (0, 0), 2.0)
    w = cv2.GaussianBlur((width * WIDTH_SCALE).astype(np.float32), (0, 0), 1.0)
    return q, ang, w


def peaks(q: np.ndarray, min_distance: int = 20, threshold: float = 0.2, n: int = 1) -> list[tuple[int, int]]:
    """(x, y) of the ``n`` highest local maxima of ``q`` at least ``min_distance`` apart (max filter)."""
    k = 2 * min_distance + 1
    dil = cv2.dilate(q, np.ones((k, k), np.uint8))
    ys, xs = np.nonzero((q >= dil) & (q > threshold))
    order = np.argsort(-q[ys, xs], kind="stable")
    out: list[tuple[int, int]] = []
    for i in order:
        x, y = int(xs[i]), int(ys[i])
        if all(max(abs(x - a), abs(y - b)) > min_distance for a, b in out):
            out.append((x, y))
        if len(out) >= n:
            break
    return out


def detect_grasps(
    q: np.ndarray, ang: np.ndarray, width: np.ndarray, n: int = 1, **kw: float
) -> list[tuple[GraspRect, float]]:
    """Post-processed maps -> up to ``n`` (rectangle, quality), highest quality first."""
    out = []
    for x, y in peaks(q, n=n, **kw):
        length = float(width[y, x])
        out.append((GraspRect(float(x), float(y), wrap_angle(float(ang[y, x])), length, length / 2), float(q[y, x])))
    return out


def iou(a: GraspRect, b: GraspRect) -> float:
    """Intersection over union of two grasp rectangles (shapely polygons; 0 for a degenerate one)."""
    pa, pb = Polygon(a.corners()), Polygon(b.corners())
    if not pa.is_valid or not pb.is_valid or pa.area == 0 or pb.area == 0:
        return 0.0
    inter = pa.intersection(pb).area
    return float(inter / (pa.area + pb.area - inter))


def angle_difference(a: float, b: float) -> float:
    """|a - b| for grasp angles (period pi), in [0, pi/2]."""
    return abs((a - b + np.pi / 2) % np.pi - np.pi / 2)


def correct(pred: GraspRect, truth: list[GraspRect]) -> bool:
    """GR-ConvNet's rule: some ground-truth rectangle within ANGLE_THRESHOLD and with IoU above IOU_THRESHOLD."""
    return any(angle_difference(pred.angle, g.angle) < ANGLE_THRESHOLD and iou(pred, g) > IOU_THRESHOLD for g in truth)

"""DG-BCM (sec. 3.3, eq. 11): detection-grasping for a named object by box coordinate matching.

Both networks run on the same RGB-D frame. Detections go into a dictionary label -> [detection]; the
grasp network's rectangles are sorted by quality; the answer is the highest-quality rectangle whose
centre lies inside a box of the named class (``rule="box"``, the paper's), or inside its instance mask
(``rule="mask"``, not in the paper: in clutter a box often holds a neighbour's grasp). Otherwise a clear
'not found': no detection of the class, or no grasp centre inside its boxes / masks.

Pixels are (x, y); boxes (x0, y0, x1, y1) in pixels, inclusive of x0, y0 and exclusive of x1, y1;
masks (H, W) bool.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from graspkit.formats.grasp import GraspRect

if TYPE_CHECKING:
    from perception.grasp_net import GraspNet
    from perception.solov2 import SOLOv2

NO_DETECTION = "no detection"
NO_GRASP_IN_BOX = "no grasp in box"


@dataclass(frozen=True)
class Detection:
    label: str
    score: float
    box: tuple[float, float, float, float]
    mask: np.ndarray | None = field(default=None, repr=False)

    def contains(self, x: float, y: float, rule: str) -> bool:
        """Whether the pixel (x, y) lies in the detection: its box (``rule`` 'box') or its mask ('mask')."""
        if rule == "mask":
            if self.mask is None:
                raise ValueError("mask matching needs detections with masks")
            xi, yi = round(x), round(y)
            h, w = self.mask.shape
            return 0 <= xi < w and 0 <= yi < h and bool(self.mask[yi, xi])
        x0, y0, x1, y1 = self.box
        return x0 <= x < x1 and y0 <= y < y1


@dataclass(frozen=True)
class Match:
    grasp: GraspRect | None
    quality: float = 0.0
    detection: Detection | None = None
    cause: str | None = None  # NO_DETECTION or NO_GRASP_IN_BOX when grasp is None
    checked: int = 0  # candidates in the target that ``accept`` looked at
    accepted: bool | None = None  # whether ``accept`` passed the grasp (None: no ``accept`` given)

    @property
    def found(self) -> bool:
        """Whether a grasp was matched (else ``cause`` says why not)."""
        return self.grasp is not None


def by_label(detections: list[Detection]) -> dict[str, list[Detection]]:
    """Eq. (11)'s dictionary: label -> its detections, highest score first."""
    out: dict[str, list[Detection]] = {}
    for d in sorted(detections, key=lambda d: -d.score):
        out.setdefault(d.label, []).append(d)
    return out


def match(
    detections: list[Detection],
    grasps: list[tuple[GraspRect, float]],
    target: str,
    rule: str = "box",
    accept: Callable[[GraspRect], bool] | None = None,
    top_k: int = 10,
) -> Match:
    """The highest-quality grasp whose centre lies in a detection of ``target`` (``rule`` box or mask).

    With ``accept`` (e.g. a check that the open gripper fits there), the first of the ``top_k`` best such
    grasps that ``accept`` passes; when none does, the best one, flagged ``accepted=False``."""
    if rule not in ("box", "mask"):
        raise ValueError(f"rule must be box or mask, got {rule!r}")
    boxes = by_label(detections).get(target, [])
    if not boxes:
        return Match(None, cause=NO_DETECTION)
    first, checked = None, 0
    for g, q in sorted(grasps, key=lambda gq: -gq[1]):
        d = next((d for d in boxes if d.contains(g.x, g.y, rule)), None)
        if d is None:
            continue
        if accept is None:
            return Match(g, q, d)
        first = first or (g, q, d)
        checked += 1
        if accept(g):
            return Match(g, q, d, checked=checked, accepted=True)
        if checked >= top_k:
            break
    if first is None:
        return Match(None, cause=NO_GRASP_IN_BOX)
    return Match(*first, checked=checked, accepted=False)


Detector = Callable[[np.ndarray], list[Detection]]


def solov2_detector(model: SOLOv2, min_score: float = 0.3, scale: float = 0.5) -> Detector:
    """A :data:`Detector` from a SOLOv2 model (``perception.train_detector.detect``): its instances of score
    >= ``min_score``, boxes from their masks, in full-resolution pixels."""

    def detector(rgb: np.ndarray) -> list[Detection]:
        from perception.inference import detect

        return [Detection(*d) for d in detect(model, rgb, scale=scale) if d[1] >= min_score]

    return detector


class DGBCM:
    """``plan(rgb, depth, target)``: the detector and the grasp network on one frame, then :func:`match`.

    ``detector(rgb) -> [Detection]`` (the SOLOv2 inference API); ``grasp_model`` a GraspNet; the grasp
    network sees the frame at ``scale`` (rectangles are mapped back to full-resolution pixels) and gives
    up to ``candidates`` quality peaks ``min_distance`` apart.

    ``threads`` >= 2: the two networks run side by side, each on ``threads // 2`` of torch's threads (this
    sets torch's thread count); on 2 cores that halves a frame's time, as these small networks gain little
    from a second thread each (docs/results-perception.md). ``threads`` 1: one after the other, on torch's
    threads as they are set."""

    def __init__(
        self,
        detector: Detector,
        grasp_model: GraspNet,
        rule: str = "box",
        scale: float = 0.5,
        candidates: int = 60,
        min_distance: int = 4,
        bf16: bool | None = None,
        threads: int = 2,
    ):
        if rule not in ("box", "mask"):
            from graspkit.errors import UserError

            raise UserError(f"rule must be 'box' (the paper's) or 'mask', got {rule!r}")
        self.detector, self.model, self.rule = detector, grasp_model, rule
        self.scale, self.candidates, self.min_distance = scale, candidates, min_distance
        from perception.inference import resolve_bf16

        self.bf16 = resolve_bf16(bf16)  # None: bf16 autocast only where the CPU computes it natively
        self._pool = None
        if threads >= 2:
            import torch

            each = threads // 2
            torch.set_num_threads(each)
            self._pool = ThreadPoolExecutor(
                1, thread_name_prefix="dgbcm-detector", initializer=torch.set_num_threads, initargs=(each,)
            )

    def grasps(self, rgb: np.ndarray, depth: np.ndarray) -> list[tuple[GraspRect, float]]:
        """Grasp candidates (rectangle in pixels, quality) of a frame: RGB (H, W, 3) uint8, depth (H, W) metres."""
        import cv2

        from perception.grasp_data import normalise_input
        from perception.grasp_metric import detect_grasps
        from perception.inference import check_depth, check_rgb, predict_maps

        check_rgb(rgb)
        check_depth(depth, rgb)
        h, w = depth.shape
        sh, sw = (round(h * self.scale) // 4) * 4, (round(w * self.scale) // 4) * 4
        rgb_s = cv2.resize(rgb, (sw, sh), interpolation=cv2.INTER_AREA)
        depth_s = cv2.resize(depth, (sw, sh), interpolation=cv2.INTER_NEAREST)
        q, ang, wid = predict_maps(self.model, normalise_input(rgb_s, depth_s), self.bf16)
        fx, fy = w / sw, h / sh
        out = []
        for r, quality in detect_grasps(q, ang, wid, n=self.candidates, min_distance=self.min_distance, threshold=0.1):
            out.append(
                (
                    GraspRect((r.x + 0.5) * fx - 0.5, (r.y + 0.5) * fy - 0.5, r.angle, r.opening * fx, r.jaw * fx),
                    quality,
                )
            )
        return out

    def plan(
        self,
        rgb: np.ndarray,
        depth: np.ndarray,
        target: str,
        detections: list[Detection] | None = None,
        info: dict | None = None,
        accept: Callable[[GraspRect], bool] | None = None,
    ) -> Match:
        """DG-BCM on one frame: the best grasp whose centre lies in a detection of the class ``target``.
        ``detections``: use these instead of the detector's (the ground truth); ``info``, when given,
        receives the detections, the grasp candidates (``grasp_objects``) and their number, and each stage's wall
        seconds;
        ``accept``: a check each candidate must pass (:func:`match`)."""
        timed = lambda fn, *a: (time.perf_counter(), fn(*a), time.perf_counter())  # noqa: E731
        beside = None
        if detections is not None:
            d0, found, d1 = 0.0, detections, 0.0
        elif self._pool is not None:  # the detector beside the grasp network
            beside = self._pool.submit(timed, self.detector, rgb)
        else:
            d0, found, d1 = timed(self.detector, rgb)
        g0, grasps, g1 = timed(self.grasps, rgb, depth)
        if beside is not None:
            d0, found, d1 = beside.result()
        if info is not None:
            info["detections"] = [(d.label, round(d.score, 3)) for d in found]
            info["detection_objects"] = found
            info["grasp_objects"] = grasps
            info["candidates"] = len(grasps)
            info["detect_s"], info["grasp_net_s"] = round(d1 - d0, 4), round(g1 - g0, 4)
        return match(found, grasps, target, self.rule, accept)

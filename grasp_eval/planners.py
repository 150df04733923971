"""Planners: one RGB-D frame and the name of the object to grasp -> one image grasp, or why not.

A planner sees what the robot's camera sees (``Observation``). The *oracle* planner also reads the
scene's ground truth (instance mask, class of each instance, simulation-verified grasp labels): it is
the upper bound that the perception planners (DG-BCM, issue 6) plug in beside.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from graspkit.formats.grasp import GraspRect

#: Failure causes a planner may give.
NO_DETECTION = "no detection"
NO_GRASP_IN_BOX = "no grasp in box"


@dataclass(frozen=True)
class Observation:
    """One camera frame. ``rgb`` (H, W, 3) uint8; ``depth`` (H, W) float32 metres along the optical
    axis (0 = no reading); ``K`` (3, 3) intrinsics in pixels, (x, y) = (column, row)."""

    rgb: np.ndarray
    depth: np.ndarray
    K: np.ndarray
    truth: object | None = field(default=None, repr=False)  # the scenegen Scene, for the oracle only


@dataclass(frozen=True)
class Plan:
    """``rect`` in pixels; ``depth``: metres along the optical axis of the grasp centre, or None for
    "from the depth image"; ``cause`` when ``rect`` is None."""

    rect: GraspRect | None
    quality: float = 0.0
    depth: float | None = None
    cause: str | None = None
    info: dict = field(default_factory=dict)


class Planner(Protocol):
    name: str

    def plan(self, obs: Observation, target: str) -> Plan: ...


class OraclePlanner:
    """The best simulation-verified grasp label of an instance of the target class (the most visible
    instance when there are several), with its labelled depth."""

    name = "oracle"

    def plan(self, obs: Observation, target: str) -> Plan:
        scene = obs.truth
        if scene is None:
            raise ValueError("the oracle planner needs the scene's ground truth (Observation.truth)")
        visible = {i: int((scene.frame.instance_mask == i).sum()) for i in np.unique(scene.frame.instance_mask) if i}
        ids = sorted(
            (
                inst.instance_id
                for inst in scene.layout.instances
                if inst.name == target and visible.get(inst.instance_id)
            ),
            key=lambda i: -visible[i],
        )
        if not ids:
            return Plan(None, cause=NO_DETECTION)
        for iid in ids:
            for g, t in zip(scene.grasps, scene.trials, strict=True):
                # Tried successes first: the labels are in quality order, tried ones flagged.
                if g.instance_id == iid and t is not None and t.success:
                    return Plan(g.rect, g.quality, g.depth, info={"instance_id": iid, "verified": True})
            for g, t in zip(scene.grasps, scene.trials, strict=True):
                if g.instance_id == iid and t is None and g.kind == "analytic":
                    return Plan(g.rect, g.quality, g.depth, info={"instance_id": iid, "verified": False})
        return Plan(None, cause=NO_GRASP_IN_BOX)


class FixedPlanner:
    """Always the given plan (tests: a grasp on the wrong object, in empty space)."""

    name = "fixed"

    def __init__(self, plan: Plan):
        self._plan = plan

    def plan(self, obs: Observation, target: str) -> Plan:
        return self._plan


def ground_truth_detections(scene) -> list:
    """The scene's visible instances as DG-BCM detections (label, score 1, box, mask): a perfect detector,
    standing in for SOLOv2 until its weights ship."""
    from perception.dgbcm import Detection

    mask = scene.frame.instance_mask
    out = []
    for inst in scene.layout.instances:
        m = mask == inst.instance_id
        if not m.any():
            continue
        ys, xs = np.nonzero(m)
        out.append(
            Detection(inst.name, 1.0, (float(xs.min()), float(ys.min()), float(xs.max() + 1), float(ys.max() + 1)), m)
        )
    return out


class DgbcmPlanner:
    """DG-BCM (perception.dgbcm): grasp network + detections, matched by box (the paper) or by mask.
    Detector: the scene's ground truth (``detector="truth"``) until the SOLOv2 issue ships its model."""

    def __init__(self, rule: str, grasp_weights: str | None = None, detector: str = "truth"):
        from graspkit.errors import UserError
        from perception.cli import SHIPPED_GRASP
        from perception.dgbcm import DGBCM
        from perception.train_grasp import load_weights

        weights = grasp_weights or SHIPPED_GRASP
        if grasp_weights is None and not SHIPPED_GRASP.exists():
            raise UserError("no shipped grasp weights yet; pass --grasp-weights runs/NAME/best.safetensors")
        if detector != "truth":
            raise UserError("only the ground-truth detector exists yet (SOLOv2 is issue 5)")
        self.name = f"dgbcm-{rule}"
        self.rule = rule
        self._dgbcm = DGBCM(lambda _rgb: [], load_weights(weights), rule=rule)

    def plan(self, obs: Observation, target: str) -> Plan:
        detections = ground_truth_detections(obs.truth)
        from perception.dgbcm import match

        grasps = self._dgbcm.grasps(obs.rgb, obs.depth)
        m = match(detections, grasps, target, self.rule)
        if not m.found:
            return Plan(None, cause=m.cause)
        return Plan(m.grasp, m.quality, None, info={"detection": m.detection.label, "candidates": len(grasps)})


PLANNERS = {"oracle": OraclePlanner, "dgbcm-box": "box", "dgbcm-mask": "mask"}


def make_planner(name: str, grasp_weights: str | None = None) -> Planner:
    from graspkit.errors import UserError

    if name not in PLANNERS:
        raise UserError(f"unknown planner {name!r}; known: {', '.join(sorted(PLANNERS))}")
    if name.startswith("dgbcm"):
        return DgbcmPlanner(PLANNERS[name], grasp_weights)
    return PLANNERS[name]()

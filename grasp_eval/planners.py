"""Planners: one RGB-D frame and the name of the object to grasp -> one image grasp, or why not.

A planner sees what the robot's camera sees (``Observation``). The *oracle* planner also reads the
scene's ground truth (instance mask, class of each instance, simulation-verified grasp labels): it is
the upper bound that the perception planners (DG-BCM, issue 6) plug in beside.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, ClassVar, Protocol

import numpy as np

import assets
from graspkit.formats.grasp import GraspRect
from perception.dgbcm import NO_DETECTION, NO_GRASP_IN_BOX  # failure causes a planner may give

if TYPE_CHECKING:
    from perception.dgbcm import Detection
    from scenegen.scene import Scene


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
    """``name``; ``weights`` (role -> the weights file it loaded, recorded in every report); ``plan``. A planner that reads the scene's grasp labels sets ``needs_labels = True``: the
    benchmark then runs scenegen's simulated label trials for its scenes (seconds a scene)."""

    name: str
    weights: dict[str, Path]

    def plan(self, obs: Observation, target: str) -> Plan:
        """One image grasp on an instance of the class ``target`` in ``obs``, or the cause why none."""
        ...

    def check_targets(self, targets) -> None:
        """Raise UserError, before any trial, for target objects this planner cannot plan for."""
        ...


class OraclePlanner:
    """The best simulation-verified grasp label of an instance of the target class (the most visible
    instance when there are several), with its labelled depth."""

    name = "oracle"
    needs_labels = True  # the scene's simulation-verified grasp labels
    weights: ClassVar[dict[str, Path]] = {}  # none: it reads the labels

    def check_targets(self, targets) -> None:
        """Any object: the oracle reads its labels."""

    def plan(self, obs: Observation, target: str) -> Plan:
        """The best tried-successful label of the most visible target instance, else its best untried analytic one."""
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
    weights: ClassVar[dict[str, Path]] = {}

    def __init__(self, plan: Plan):
        self._plan = plan

    def plan(self, obs: Observation, target: str) -> Plan:
        """The plan given at construction, whatever the frame."""
        return self._plan

    def check_targets(self, targets) -> None:
        """Any object: the plan is fixed."""


def ground_truth_detections(scene: Scene) -> list[Detection]:
    """The scene's visible instances as DG-BCM detections (label, score 1, box, mask): a perfect detector."""
    from perception.dgbcm import Detection

    mask = scene.frame.instance_mask
    out = []
    for inst in scene.layout.instances:
        m = mask == inst.instance_id
        if not m.any():
            continue
        ys, xs = np.nonzero(m)
        out.append(
            Detection(
                assets.class_of(inst.name),
                1.0,
                (float(xs.min()), float(ys.min()), float(xs.max() + 1), float(ys.max() + 1)),
                m,
            )
        )
    return out


class DgbcmPlanner:
    """DG-BCM (perception.dgbcm): grasp network + detections, matched by box (the paper) or by mask.

    ``detector="solov2"``: the SOLOv2 model (the shipped improved one, or ``detector_weights``);
    ``detector="truth"``: the scene's visible instances, a perfect detector that isolates the grasp
    network's share of the failures.

    ``choice="footprint"``: of the 10 best grasps in the target, the first where the open gripper fits
    (``grasp_eval.footprint``: no surface in the fingers' or palm's way in the depth image), else the best
    turned by up to 90 degrees where that fits, else the best as it is;
    ``choice="best"``: the best, as the paper does."""

    def __init__(
        self,
        rule: str,
        grasp_weights: str | None = None,
        detector: str = "solov2",
        detector_weights: str | None = None,
        min_score: float = 0.3,
        choice: str = "footprint",
    ):
        from perception.dgbcm import DGBCM, solov2_detector
        from perception.inference import load_detector, load_grasp_net, weights_or_shipped

        if choice not in GRASP_CHOICES:
            raise ValueError(f"choice must be one of {', '.join(GRASP_CHOICES)}, got {choice!r}")
        grasp = weights_or_shipped(grasp_weights, "grasp", "--grasp-weights")
        self.rule, self.detector, self.choice = rule, detector, choice
        self.name = f"dgbcm-{rule}" + ("-gt" if detector == "truth" else "")
        find = lambda _rgb: []  # noqa: E731 (the ground truth comes with the observation)
        self.weights = {"grasp": grasp}
        self.classes: tuple[str, ...] | None = None  # what the detector can name (None: the true instances)
        if detector == "solov2":
            detector_file = weights_or_shipped(detector_weights, "detector", "--detector-weights")
            self.weights["detector"] = detector_file
            model = load_detector(detector_file, "--detector-weights")
            self.classes = tuple(model.cfg.class_names)
            find = solov2_detector(model, min_score)
        elif detector != "truth":
            raise ValueError(f"detector must be solov2 or truth, got {detector!r}")
        # With the true instances there is no detector to run beside the grasp network: it keeps both threads.
        threads = 2 if detector == "solov2" else 1
        self._dgbcm = DGBCM(find, load_grasp_net(grasp, "--grasp-weights"), rule=rule, threads=threads)

    def check_targets(self, targets) -> None:
        """Refuse target objects whose class the detector was not trained on: every trial of them would end
        in 'no detection', a figure about the weights, not about grasping."""
        from graspkit.errors import UserError

        if self.classes is None:
            return
        unknown = sorted({assets.class_of(t) for t in targets} - set(self.classes))
        if unknown:
            raise UserError(
                f"the detector ({self.weights['detector']}) was trained on {', '.join(self.classes)}, not on "
                f"{', '.join(unknown)}: {self.name} could never find it; train a detector that knows it "
                f"(`perception train-detector --init {self.weights['detector']}` on a dataset with it) and give it "
                f"with --detector-weights, or use --planner oracle or {self.name}-gt (the true detections)"
            )

    def plan(self, obs: Observation, target: str) -> Plan:
        """Detections and grasp candidates of the frame, matched by DG-BCM; timings and detections in ``info``."""
        truth = ground_truth_detections(obs.truth) if self.detector == "truth" else None
        info: dict = {}  # "detection_objects" is for the report's pictures, not written to results.jsonl
        check = None
        if self.choice == "footprint":
            from grasp_eval.footprint import FootprintCheck

            check = FootprintCheck(obs.depth, obs.K)
        accept = check.clear if check is not None else None
        target_class = assets.class_of(target)  # the detector names classes
        m = self._dgbcm.plan(obs.rgb, obs.depth, target_class, truth, info, accept)
        if not m.found:
            return Plan(None, cause=m.cause, info=info)
        grasp = m.grasp
        if check is not None:
            turn = 0.0
            if not m.accepted:  # no candidate fits: the best one turned about its centre, if that fits
                turn, grasp = next(((t, g) for t, g in _turned(m.grasp) if check.clear(g)), (0.0, m.grasp))
            info["footprint"] = {
                "rank": m.checked,
                "clear": bool(m.accepted or turn),
                "turned_deg": round(float(np.degrees(turn))),
            }
        return Plan(grasp, m.quality, None, info={"detection": m.detection.label, **info})


def _turned(rect: GraspRect):
    """(turn, rect) for the rectangle turned about its centre by 30, 60 and 90 degrees either way."""
    import dataclasses

    from graspkit.formats.grasp import wrap_angle

    for deg in (30, -30, 60, -60, 90):
        t = float(np.radians(deg))
        yield t, dataclasses.replace(rect, angle=wrap_angle(rect.angle + t))


#: How DG-BCM picks among the grasps in the target: "footprint" (the open gripper must fit), "best" (the paper's).
GRASP_CHOICES = ("footprint", "best")

#: planner name -> (matching rule, detector); the oracle has neither.
PLANNERS = {
    "oracle": None,
    "dgbcm-box": ("box", "solov2"),
    "dgbcm-mask": ("mask", "solov2"),
    "dgbcm-box-gt": ("box", "truth"),
    "dgbcm-mask-gt": ("mask", "truth"),
}


def make_planner(
    name: str, grasp_weights: str | None = None, detector_weights: str | None = None, choice: str = "footprint"
) -> Planner:
    """The planner called ``name`` (oracle, dgbcm-box, dgbcm-mask and their -gt variants) with the given or
    shipped weights; DG-BCM's ``choice`` among its grasps (:data:`GRASP_CHOICES`)."""
    from graspkit.errors import UserError

    if name not in PLANNERS:
        raise UserError(f"unknown planner {name!r}; known: {', '.join(PLANNERS)}")
    if PLANNERS[name] is None:
        return OraclePlanner()
    rule, detector = PLANNERS[name]
    return DgbcmPlanner(rule, grasp_weights, detector, detector_weights, choice=choice)

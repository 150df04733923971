"""The scene configuration: every range that a scene is drawn from, validated and frozen.

Units: metres, degrees for the human-facing angle ranges (converted where used), pixels for images.
A range is a ``(low, high)`` tuple, sampled uniformly.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import assets
from graspkit.errors import UserError
from graspkit.formats.categories import CATEGORY_IDS

MAX_CLUTTER = 12


def _check_range(name: str, r: tuple[float, float], lo: float, hi: float) -> None:
    if len(r) != 2 or not (lo <= r[0] <= r[1] <= hi):
        raise UserError(f"{name} must be a range (low, high) with {lo} <= low <= high <= {hi}, got {r}")


@dataclass(frozen=True)
class SceneConfig:
    """One randomised tabletop scene.

    ``objects``: the named objects, each placed once; ``clutter``: extra distractor instances drawn
    uniformly from all five objects (repeats allowed). The camera looks down at the table centre from
    ``camera_distance`` metres at ``camera_elevation_deg`` above the table plane (90 = straight down),
    like a robot's head or wrist camera.
    """

    RECORD_IF_SET: ClassVar[tuple[str, ...]] = ("distractors",)

    objects: tuple[str, ...]
    seed: int = 0
    clutter: int = 0
    width: int = 640
    height: int = 480
    # Table: top at table_height, extents (x, y); drops keep drop_margin from its edges.
    table_size: tuple[float, float] = (0.70, 0.55)
    table_height: float = 0.75
    drop_region: tuple[float, float] = (0.36, 0.26)  # (x, y) extent of the drop area around the centre
    upright_probability: float = 0.6  # else a uniformly random orientation
    # Camera.
    camera_distance: tuple[float, float] = (0.55, 0.75)
    camera_elevation_deg: tuple[float, float] = (65.0, 90.0)
    camera_fovy_deg: tuple[float, float] = (45.0, 55.0)
    camera_target_jitter: float = 0.04  # metres, around the table centre, in x and y
    # Lighting.
    light_count: tuple[int, int] = (1, 3)
    light_intensity: tuple[float, float] = (0.35, 0.75)
    ambient: tuple[float, float] = (0.15, 0.35)
    object_tint: tuple[float, float] = (0.8, 1.0)  # per-channel multiplier of each object's colours
    # Depth sensor model (structured light, as a Kinect/RealSense-class camera): axial noise
    # sigma(z) = depth_noise_base + depth_noise_quad * (z - 0.4)^2 metres (Nguyen et al. 2012), dropout of
    # pixels at depth edges (jump > depth_edge_jump) with probability depth_edge_dropout, and random dropout.
    depth_noise_base: float = 0.0012
    depth_noise_quad: float = 0.0019
    depth_edge_jump: float = 0.02
    depth_edge_dropout: float = 0.5
    depth_random_dropout: float = 0.002
    # Physics settling.
    settle_time_max: float = 5.0  # seconds of simulated time before a scene counts as still moving
    rest_window: float = 0.3  # seconds over which an object must move < rest_tol_m and turn < rest_tol_deg
    rest_tol_m: float = 2e-4
    rest_tol_deg: float = 0.2
    penetration_tol: float = 0.003  # metres; deeper contacts reject the scene
    max_attempts: int = 25
    drop_batch: int = 4  # objects dropped together; each batch settles before the next falls
    # Grasp labels.
    grasp_candidates: int = 600  # antipodal candidates sampled per object instance
    grasps_max: int = 60  # kept per instance (highest quality first)
    friction_coef: float = 0.5  # friction cone used by the antipodal test (conservative vs the assets)
    gripper_max_opening: float = 0.085  # Robotiq 2F-85
    finger_width: float = 0.022  # jaw (pad) size along the rectangle's short side, metres
    finger_depth: float = 0.020  # how far the fingertips reach below the contact points, metres
    finger_thickness: float = 0.010  # finger thickness along the closing direction, metres
    finger_reach: float = 0.045  # space between the jaws that must be free above the contacts (2F-85 linkage), m
    overlay_grasps: int = 3  # grasp rectangles drawn per instance in overlay.png
    # Simulation-verified labels (scenegen.trials): candidates per instance tried with a floating 2F-85
    # (0: analytic labels only); ranks spread from the best to the worst candidate.
    grasp_trials: int = 3
    grasp_turned_trials: int = 1  # tried candidates turned 30-90 deg about the camera ray: mostly negatives
    trial_approach: float = 0.08  # metres of straight-line approach along the camera ray
    trial_time: float = 0.4  # seconds for the approach and for the close (the lift takes 1.5x)
    trial_lift: float = 0.10  # metres lifted; success needs half of it after the shake
    trial_shake: float = 0.02  # metres of sideways shake at 2 Hz
    distractors: tuple[str, ...] = ()  # catalogue objects the clutter is drawn from (default: the paper's five)

    @property
    def distractor_names(self) -> tuple[str, ...]:
        """The objects distractors are drawn from: those given, else the whole catalogue."""
        return self.distractors or assets.names()

    @property
    def classes(self) -> tuple[str, ...]:
        """The classes (COCO categories) this scene may show: its objects' and its distractors'."""
        return tuple(dict.fromkeys(assets.class_of(n) for n in (*self.objects, *self.distractor_names)))

    def __post_init__(self) -> None:
        if not self.objects:
            raise UserError("no objects given; pass --objects with names from: " + ",".join(CATEGORY_IDS))
        assets.check_names(self.objects, "--objects")
        assets.check_names(self.distractors, "--distractors")
        if len(set(self.objects)) != len(self.objects):
            raise UserError("an object is named twice in --objects; name each once (use --clutter for more)")
        if not isinstance(self.clutter, int) or not 0 <= self.clutter <= MAX_CLUTTER:
            raise UserError(f"--clutter must be a whole number from 0 to {MAX_CLUTTER}, got {self.clutter}")
        if not isinstance(self.seed, int) or self.seed < 0:
            raise UserError(f"--seed must be a whole number >= 0, got {self.seed}")
        if not (64 <= self.width <= 4096 and 64 <= self.height <= 4096):
            raise UserError(f"image size must be 64..4096 pixels a side, got {self.width}x{self.height}")
        _check_range("camera_distance", self.camera_distance, 0.2, 3.0)
        _check_range("camera_elevation_deg", self.camera_elevation_deg, 10.0, 90.0)
        _check_range("camera_fovy_deg", self.camera_fovy_deg, 10.0, 120.0)
        _check_range("light_count", self.light_count, 1, 8)
        _check_range("light_intensity", self.light_intensity, 0.0, 2.0)
        _check_range("ambient", self.ambient, 0.0, 1.0)
        _check_range("object_tint", self.object_tint, 0.0, 1.0)
        if not 0.0 <= self.upright_probability <= 1.0:
            raise UserError("upright_probability must lie in [0, 1]")
        if self.drop_region[0] > self.table_size[0] or self.drop_region[1] > self.table_size[1]:
            raise UserError("drop_region must fit on the table")
        for name, flag in (("grasp_trials", "--grasp-trials"), ("grasp_turned_trials", "--turned-trials")):
            v = getattr(self, name)
            if not isinstance(v, int) or v < 0:
                raise UserError(f"{flag} must be a whole number >= 0, got {v}")
        if self.max_attempts < 1 or self.grasp_candidates < 1 or self.drop_batch < 1:
            raise UserError("max_attempts, drop_batch and grasp_candidates must be >= 1")
        for name in dict.fromkeys((*self.objects, *self.distractors)):
            size = max(assets.info(name).extents)  # dropped in any pose: its longest side may lie on the table
            if size > min(self.table_size):  # it falls off (a 1.4 m crate: a scene of the bare table, exit 0)
                raise UserError(
                    f"{name} is {size * 1000:.0f} mm long, more than the {self.table_size[0] * 1000:.0f} x "
                    f"{self.table_size[1] * 1000:.0f} mm table the scenes are built on can hold; graspkit's scenes "
                    "are of tabletop objects"
                )

    @property
    def n_instances(self) -> int:
        """Objects in the scene: the named ones plus the distractors."""
        return len(self.objects) + self.clutter

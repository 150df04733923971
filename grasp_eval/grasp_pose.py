"""Image grasp + depth -> 3-D tool pose in the robot frame, as the paper's eq. (5): P_r = T_rc T_ci p.

The grasp comes **along the camera's optical axis** (the direction its labels were made and verified
in): tool +z = camera +z, tool +y = the closing direction of the rectangle, turned into the camera frame
(x right, y down in the image plane). The tool point is the back-projected rectangle centre at the grasp
depth: the plan's own depth, else the near surface under the rectangle (10th percentile of the depth
readings inside it) plus ``depth_offset`` (the pads go that far below the surface the camera sees). Finally it is moved back along the approach
where the closed fingertips would touch the table (the robot knows its table's height).

The Gen3 cannot take every tilted approach: near its base it cannot come in tilted away from itself,
far out not tilted towards itself. So a second, **vertical** (top-down) pose with the same tool point
and the closing axis turned horizontal is given as a fallback (``GraspPose.alternatives``); the executor
takes the first whose IK succeeds. The camera looks down within 25 degrees of vertical, so the two
differ by at most that.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from assets.robots import clear_of_table
from graspkit.formats.grasp import GraspRect


@dataclass(frozen=True)
class GraspPose:
    """Tool poses (4, 4) in the robot frame, metres."""

    grasp: np.ndarray
    pregrasp: np.ndarray  # ``pregrasp_distance`` back along the approach
    width: float  # metres between the jaws at the grasp depth (the rectangle's opening)
    depth: float  # metres along the optical axis used for the grasp point
    vertical: tuple[np.ndarray, np.ndarray] | None = None  # (grasp, pregrasp) coming straight down

    @property
    def alternatives(self) -> list[tuple[str, np.ndarray, np.ndarray]]:
        """(name, grasp, pregrasp) in the order to try: along the camera axis, then vertical."""
        out = [("camera axis", self.grasp, self.pregrasp)]
        if self.vertical is not None:
            out.append(("vertical", *self.vertical))
        return out


class NoDepthError(ValueError):
    """No valid depth reading around the grasp centre."""


def centre_depth(depth: np.ndarray, x: float, y: float, radius: int = 3) -> float:
    """Median of the valid (> 0) depth readings in a (2r+1)^2 window around pixel (x, y)."""
    h, w = depth.shape
    xi, yi = round(x), round(y)
    patch = depth[max(0, yi - radius) : min(h, yi + radius + 1), max(0, xi - radius) : min(w, xi + radius + 1)]
    valid = patch[patch > 0]
    if valid.size == 0:
        raise NoDepthError(f"no depth reading around pixel ({x:.0f}, {y:.0f})")
    return float(np.median(valid))


def rect_depth(depth: np.ndarray, rect: GraspRect, percentile: float = 10.0) -> float:
    """The near surface under a grasp rectangle: the ``percentile`` of the valid depth readings inside it.
    The centre pixel alone is wrong for open objects: at a cup's centre the camera sees its bottom."""
    import cv2

    mask = np.zeros(depth.shape, np.uint8)
    cv2.fillPoly(mask, [np.round(rect.corners()).astype(np.int32)], 1)
    values = depth[(mask > 0) & (depth > 0)]
    if values.size == 0:
        return centre_depth(depth, rect.x, rect.y)
    return float(np.percentile(values, percentile))


def grasp_pose(
    rect: GraspRect,
    depth_image: np.ndarray,
    K: np.ndarray,
    robot_from_camera: np.ndarray,
    table_z_robot: float,
    depth: float | None = None,
    depth_offset: float = 0.015,
    pregrasp_distance: float = 0.10,
) -> GraspPose:
    """``rect`` in pixels; ``K`` (3, 3); ``robot_from_camera`` (4, 4) (OpenCV camera frame); the table top
    at z = ``table_z_robot`` in the robot frame."""
    z_c = depth if depth is not None else rect_depth(depth_image, rect) + depth_offset
    p_c = z_c * np.linalg.solve(K, np.array([rect.x, rect.y, 1.0]))
    closing_c = np.array([np.cos(rect.angle), np.sin(rect.angle), 0.0])
    approach_c = np.array([0.0, 0.0, 1.0])
    rot_c = np.column_stack([np.cross(closing_c, approach_c), closing_c, approach_c])
    r_rc, t_rc = robot_from_camera[:3, :3], robot_from_camera[:3, 3]
    rot = r_rc @ rot_c
    width = rect.opening * z_c / K[0, 0]
    pinch = clear_of_table(r_rc @ p_c + t_rc, rot, min(width, 0.085), table_z_robot)
    grasp, pre = _poses(rot, pinch, pregrasp_distance)
    # Vertical fallback: tool z straight down (robot z is up), closing axis made horizontal.
    y = rot[:, 1] - rot[2, 1] * np.array([0.0, 0.0, 1.0])
    vertical = None
    if np.linalg.norm(y) > 1e-6:
        y /= np.linalg.norm(y)
        z = np.array([0.0, 0.0, -1.0])
        rot_v = np.column_stack([np.cross(y, z), y, z])
        pinch_v = clear_of_table(r_rc @ p_c + t_rc, rot_v, min(width, 0.085), table_z_robot)
        vertical = _poses(rot_v, pinch_v, pregrasp_distance)
    return GraspPose(grasp, pre, float(width), float(z_c), vertical)


def _poses(rot: np.ndarray, pinch: np.ndarray, back: float) -> tuple[np.ndarray, np.ndarray]:
    grasp = np.eye(4)
    grasp[:3, :3], grasp[:3, 3] = rot, pinch
    pre = grasp.copy()
    pre[:3, 3] = pinch - rot[:, 2] * back
    return grasp, pre

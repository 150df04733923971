"""A pinhole camera: intrinsics K and the world-from-camera pose, in OpenCV's camera frame.

Camera frame (OpenCV): x right, y down, z forward along the optical axis. MuJoCo's camera looks
along its -z with y up; :meth:`Camera.mujoco_xyaxes` converts. Pixels are (x, y) with the centre of
the top-left pixel at (0, 0), so the principal point of MuJoCo's symmetric frustum is
((W - 1) / 2, (H - 1) / 2).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from graspkit.formats.grasp import METRE_DECIMALS, PIXEL_DECIMALS, rounded


@dataclass(frozen=True)
class Camera:
    width: int
    height: int
    fovy_deg: float
    world_from_camera: np.ndarray  # (4, 4) float, OpenCV camera frame -> world, metres

    @staticmethod
    def look_at(
        eye: np.ndarray, target: np.ndarray, fovy_deg: float, width: int, height: int, roll: float = 0.0
    ) -> Camera:
        """Camera at ``eye`` looking at ``target`` (world, metres), image x axis horizontal unless rolled.

        Looking straight down, "horizontal" is ambiguous: ``roll`` (radians) then fixes the image x axis
        to (cos roll, sin roll, 0).
        """
        eye, target = np.asarray(eye, float), np.asarray(target, float)
        forward = target - eye
        forward /= np.linalg.norm(forward)
        right = np.cross(forward, [0.0, 0.0, 1.0])
        if np.linalg.norm(right) < 1e-6:
            right = np.array([np.cos(roll), np.sin(roll), 0.0])
        right /= np.linalg.norm(right)
        down = np.cross(forward, right)
        pose = np.eye(4)
        pose[:3, 0], pose[:3, 1], pose[:3, 2], pose[:3, 3] = right, down, forward, eye
        return Camera(width, height, float(fovy_deg), pose)

    @property
    def K(self) -> np.ndarray:
        """(3, 3) intrinsics: square pixels, principal point at the image centre."""
        f = 0.5 * self.height / np.tan(0.5 * np.deg2rad(self.fovy_deg))
        return np.array([[f, 0.0, (self.width - 1) / 2], [0.0, f, (self.height - 1) / 2], [0.0, 0.0, 1.0]])

    @property
    def eye(self) -> np.ndarray:
        """(3,) camera centre in the world, metres."""
        return self.world_from_camera[:3, 3]

    def mujoco_xyaxes(self) -> np.ndarray:
        """MuJoCo camera ``xyaxes``: its x (right) and y (up) axes in the world."""
        r = self.world_from_camera[:3, :3]
        return np.concatenate([r[:, 0], -r[:, 1]])

    def to_camera(self, points_world: np.ndarray) -> np.ndarray:
        """(N, 3) world points -> (N, 3) camera-frame points."""
        r, t = self.world_from_camera[:3, :3], self.world_from_camera[:3, 3]
        return (np.asarray(points_world, float) - t) @ r

    def project(self, points_world: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(N, 3) world points -> pixels (N, 2) as (x, y) and depth (N,) along the optical axis, metres."""
        pc = self.to_camera(points_world)
        uv = pc @ self.K.T
        return uv[:, :2] / uv[:, 2:3], pc[:, 2]

    def to_json(self) -> dict:
        """``K`` (3, 3), ``world_from_camera`` (4, 4, OpenCV frame), width and height as plain lists."""
        return {
            "width": self.width,
            "height": self.height,
            "fovy_deg": self.fovy_deg,
            "K": rounded(self.K, PIXEL_DECIMALS),
            "world_from_camera": rounded(self.world_from_camera, METRE_DECIMALS),
            "frame": "OpenCV: x right, y down, z forward; pixels (x, y), top-left pixel centre at (0, 0)",
            "depth": "metres along the optical axis (z in the camera frame)",
        }

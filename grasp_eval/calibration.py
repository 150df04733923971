"""Hand-eye calibration (eye-to-hand): estimate the camera-to-robot transform T_rc from a ChArUco board
held by the robot, as on a real cell, and compare it with the simulation's true transform.

The board (``BoardConfig`` below: 5 x 4 squares of 30 mm) is fixed to the gripper ``board_offset``
metres beyond the pinch site, facing along the tool's +z. The arm visits ``poses`` random tool poses that
point the board at the camera (tilted up to ``tilt_deg``), each solved by IK; at each the scene camera
renders an image, OpenCV finds the board (``cv2.aruco`` + ``solvePnP``: T_cb), and the robot's FK
gives T_rg. The board's pose on the gripper is unknown to the solver. With the camera fixed, OpenCV's
``calibrateHandEye`` fed base-from-gripper *inverted* (gripper-from-base) and T_cb returns T_rc directly
(Tsai-Lenz by default; Park, Horaud, Andreff and Daniilidis are available).
"""

from __future__ import annotations

import tempfile
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import mujoco
import numpy as np

from grasp_eval.kinematics import ArmKinematics
from grasp_eval.robot import GRIPPER, HOME, RobotConfig, RobotHandles, add_robot, gen3_xml, tcp_in_bracelet
from graspkit.camera import Camera
from graspkit.charuco import BoardConfig, detect, write_board_mesh
from graspkit.errors import UserError
from graspkit.files import imwrite

METHODS = {
    "tsai": cv2.CALIB_HAND_EYE_TSAI,
    "park": cv2.CALIB_HAND_EYE_PARK,
    "horaud": cv2.CALIB_HAND_EYE_HORAUD,
    "andreff": cv2.CALIB_HAND_EYE_ANDREFF,
    "daniilidis": cv2.CALIB_HAND_EYE_DANIILIDIS,
}


@dataclass(frozen=True)
class CalibConfig:
    board: BoardConfig = field(
        default_factory=lambda: BoardConfig(squares_x=5, squares_y=4, square_length=0.03, marker_length=0.022)
    )
    board_offset: float = 0.04  # metres beyond the pinch site along the tool's +z
    poses: int = 15
    distance: tuple[float, float] = (0.35, 0.55)  # board-to-camera distance, metres
    tilt_deg: float = 25.0
    method: str = "tsai"
    min_corners: int = 8


@dataclass(frozen=True)
class Calibration:
    robot_from_camera: np.ndarray  # (4, 4) estimated T_rc
    true_robot_from_camera: np.ndarray
    views: int  # poses where the board was found
    translation_error_mm: float
    rotation_error_deg: float
    reprojection_px: float  # mean solvePnP reprojection error over the views

    def to_json(self) -> dict:
        """The calibration's figures as plain JSON types (errors in mm and degrees)."""
        return {
            "robot_from_camera": np.round(self.robot_from_camera, 6).tolist(),
            "true_robot_from_camera": np.round(self.true_robot_from_camera, 6).tolist(),
            "views": self.views,
            "translation_error_mm": round(self.translation_error_mm, 3),
            "rotation_error_deg": round(self.rotation_error_deg, 4),
            "reprojection_px": round(self.reprojection_px, 3),
        }


def _look(direction: np.ndarray, rng: np.random.Generator, tilt: float) -> np.ndarray:
    """A rotation whose z is ``direction`` tilted by up to ``tilt`` radians, with a random roll."""
    z = direction / np.linalg.norm(direction)
    helper = np.array([0.0, 0.0, 1.0]) if abs(z[2]) < 0.9 else np.array([1.0, 0.0, 0.0])
    x = np.cross(helper, z)
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    a, phi = tilt * np.sqrt(rng.uniform()), rng.uniform(0, 2 * np.pi)
    z2 = np.cos(a) * z + np.sin(a) * (np.cos(phi) * x + np.sin(phi) * y)
    x2 = np.cross(helper, z2)
    x2 /= np.linalg.norm(x2)
    y2 = np.cross(z2, x2)
    roll = rng.uniform(-np.pi / 4, np.pi / 4)
    c, s = np.cos(roll), np.sin(roll)
    return np.column_stack([c * x2 + s * y2, -s * x2 + c * y2, z2])


def calibrate(  # noqa: PLR0915 (one calibration procedure, step by step (poses, detections, OpenCV, errors))
    camera: Camera,
    width: int,
    height: int,
    robot: RobotConfig,
    rng: np.random.Generator,
    cfg: CalibConfig = CalibConfig(),
) -> Calibration:
    """Estimate T_rc for ``camera`` (its true pose is used only to render and to score)."""
    if cfg.method not in METHODS:
        raise UserError(f"unknown hand-eye method {cfg.method!r}; known: {', '.join(METHODS)}")
    with tempfile.TemporaryDirectory() as tmp:
        png, obj = Path(tmp) / "board.png", Path(tmp) / "board.obj"
        imwrite(png, cfg.board.image())
        write_board_mesh(obj, cfg.board)
        spec = mujoco.MjSpec()
        spec.visual.global_.offwidth, spec.visual.global_.offheight = max(width, 640), max(height, 480)
        spec.visual.headlight.ambient = [0.6] * 3
        spec.visual.headlight.diffuse = [0.4] * 3
        spec.worldbody.add_light(pos=[0, 0, 3], dir=[0, 0, -1], diffuse=[0.5] * 3)
        add_robot(spec, robot)
        tex = spec.add_texture(name="board", type=mujoco.mjtTexture.mjTEXTURE_2D, file=str(png))
        mat = spec.add_material(name="board", specular=0.05)
        mat.textures[mujoco.mjtTextureRole.mjTEXROLE_RGB] = tex.name
        spec.add_mesh(name="board", file=str(obj))
        holder = spec.body(GRIPPER + "base")
        holder.add_geom(
            type=mujoco.mjtGeom.mjGEOM_MESH,
            meshname="board",
            material="board",
            pos=[0, 0, 0.145 + cfg.board_offset],
            contype=0,
            conaffinity=0,
        )
        c = spec.worldbody.add_camera(name="calib", pos=list(camera.eye), fovy=camera.fovy_deg)
        c.alt.type = mujoco.mjtOrientation.mjORIENTATION_XYAXES
        c.alt.xyaxes = list(camera.mujoco_xyaxes())
        model = spec.compile()
    data = mujoco.MjData(model)
    h = RobotHandles(model)
    kin = ArmKinematics(gen3_xml(), tcp_in_bracelet(model, data))
    world_from_robot = robot.world_from_robot()
    robot_from_world = np.linalg.inv(world_from_robot)
    true_rc = robot_from_world @ camera.world_from_camera
    cam_pos_r = true_rc[:3, 3]  # only to aim the board, as an operator would point it at the camera
    forward_r = true_rc[:3, 2]
    r_g2b, t_g2b, r_t2c, t_t2c, reproj = [], [], [], [], []
    obj_pts = cfg.board.board().getChessboardCorners()
    q = np.array(HOME)
    with mujoco.Renderer(model, height, width) as renderer:
        for _ in range(cfg.poses * 3):
            if len(r_g2b) >= cfg.poses:
                break
            dist = rng.uniform(*cfg.distance)
            centre = cam_pos_r + forward_r * dist + rng.uniform(-0.06, 0.06, 3)
            tool = np.eye(4)
            tool[:3, :3] = _look(cam_pos_r - centre, rng, np.deg2rad(cfg.tilt_deg))
            tool[:3, 3] = centre - tool[:3, 2] * cfg.board_offset
            r = kin.ik(tool, q, rng)
            if not r.ok:
                continue
            data.qpos[h.qpos] = r.q
            mujoco.mj_forward(model, data)
            renderer.update_scene(data, camera="calib")
            img = renderer.render()
            ids, px = detect(cfg.board, img)
            if len(ids) < cfg.min_corners:
                continue
            ok, rvec, tvec = cv2.solvePnP(obj_pts[ids].astype(np.float64), px, camera.K, None)
            if not ok:
                continue
            proj, _ = cv2.projectPoints(obj_pts[ids].astype(np.float64), rvec, tvec, camera.K, None)
            reproj.append(float(np.linalg.norm(proj.reshape(-1, 2) - px, axis=1).mean()))
            base_from_gripper = kin.fk(r.q)
            g = np.linalg.inv(base_from_gripper)  # eye-to-hand: feed gripper-from-base
            r_g2b.append(g[:3, :3])
            t_g2b.append(g[:3, 3:])
            r_t2c.append(cv2.Rodrigues(rvec)[0])
            t_t2c.append(tvec.reshape(3, 1))
            q = r.q
    if len(r_g2b) < 3:
        raise UserError(
            f"the board was found in only {len(r_g2b)} views; move the camera or the robot so both see the table"
        )
    rot, t = cv2.calibrateHandEye(r_g2b, t_g2b, r_t2c, t_t2c, method=METHODS[cfg.method])
    est = np.eye(4)
    est[:3, :3], est[:3, 3] = rot, t.ravel()
    d_rot = est[:3, :3].T @ true_rc[:3, :3]
    angle = float(np.degrees(np.arccos(np.clip((np.trace(d_rot) - 1) / 2, -1, 1))))
    return Calibration(
        est,
        true_rc,
        len(r_g2b),
        float(1000 * np.linalg.norm(est[:3, 3] - true_rc[:3, 3])),
        angle,
        float(np.mean(reproj)),
    )

"""The robot: Menagerie's Kinova Gen3 (7 DoF) with a Robotiq 2F-85, on a pedestal beside the scene's table.

Frames (metres, right-handed):

- world: the scene's (z up, table top at ``table_height``, table centred on the origin);
- robot ``r``: the Gen3 ``base_link``, at ``RobotConfig.base_pos`` in the world, yaw ``base_yaw`` (default
  facing +x, across the table);
- tool ``tcp``: the 2F-85's ``pinch`` site (between the pads), +z along the approach, +y the closing axis.

The gripper's ``base`` is mounted on ``bracelet_link`` as Menagerie's Gen3 README says (without the
``base_mount`` coupling, which the Gen3 has built in).
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from assets.robots import apply_grasp_options, kinova_gen3, menagerie_xml, robotiq_2f85

ARM = "arm_"  # name prefix of everything the Gen3 brings
GRIPPER = ARM + "gripper_"  # and of the 2F-85's parts (attached inside the arm)
N_ARM = 7
#: Gripper base pose in ``bracelet_link`` (Menagerie kinova_gen3/README.md, "Robotiq 2F-85").
MOUNT_POS = (0.0, 0.0, -0.06149039)
MOUNT_QUAT = (0.0, -0.7071067811865476, 0.7071067811865476, 0.0)
HOME = (0.0, 0.26179939, 3.14159265, -2.26892803, 0.0, 0.95993109, 1.57079633)  # Menagerie's "home" keyframe


@dataclass(frozen=True)
class RobotConfig:
    base_pos: tuple[float, float, float] = (-0.42, 0.0, 0.75)  # pedestal top at table height, 7 cm off its edge
    base_yaw: float = 0.0  # radians about world z
    pedestal_size: tuple[float, float] = (0.10, 0.10)  # half extents (x, y) of the pedestal column

    def world_from_robot(self) -> np.ndarray:
        """(4, 4) pose of the robot's base in the world (metres; yaw about z)."""
        c, s = np.cos(self.base_yaw), np.sin(self.base_yaw)
        t = np.eye(4)
        t[:3, :3] = [[c, -s, 0], [s, c, 0], [0, 0, 1]]
        t[:3, 3] = self.base_pos
        return t


def gen3_xml() -> str:
    """Path of Menagerie's gen3.xml (Pinocchio builds its model from the same file)."""
    return str(menagerie_xml("kinova_gen3", "gen3"))


def add_robot(spec: mujoco.MjSpec, cfg: RobotConfig) -> None:
    """Attach the Gen3 + 2F-85 and a pedestal to a scene spec, with what the models need to grasp."""
    world_from_robot = cfg.world_from_robot()
    quat = np.zeros(4)
    mujoco.mju_mat2Quat(quat, world_from_robot[:3, :3].reshape(-1))
    hx, hy = cfg.pedestal_size
    z = cfg.base_pos[2]
    spec.worldbody.add_geom(
        name="pedestal",
        type=mujoco.mjtGeom.mjGEOM_BOX,
        size=[hx, hy, z / 2],
        pos=[cfg.base_pos[0], cfg.base_pos[1], z / 2],
        rgba=[0.25, 0.25, 0.28, 1],
    )
    apply_grasp_options(spec)
    arm = kinova_gen3()
    apply_grasp_options(arm)  # as the 2F-85's own file has them (attach keeps the parent's options)
    arm.option.integrator = spec.option.integrator  # the scene's (implicitfast in scenegen) wins anyway
    gripper = robotiq_2f85()
    bracelet = arm.body("bracelet_link")
    mount = bracelet.add_frame(pos=list(MOUNT_POS), quat=list(MOUNT_QUAT))
    base = mount.attach_body(gripper.body("base"), GRIPPER[len(ARM) :], "")
    base.pos, base.quat = [0, 0, 0], [1, 0, 0, 0]  # the frame carries the mount pose
    # The Gen3's base_link and shoulder_link collision meshes overlap at the joint: never collide them.
    arm.add_exclude(bodyname1="base_link", bodyname2="shoulder_link")
    for body in arm.worldbody.find_all(mujoco.mjtObj.mjOBJ_BODY):
        # Kinova's controller compensates gravity: without it the wrist's position servos (kp 500)
        # sag by millimetres under the gripper and the held object.
        body.gravcomp = 1.0
    frame = spec.worldbody.add_frame(pos=list(cfg.base_pos), quat=list(quat))
    frame.attach_body(arm.body("base_link"), ARM, "")
    for key in list(spec.keys):
        spec.delete(key)  # the arm's keyframes no longer match the scene's qpos size
    spec.option.noslip_iterations = 3  # no creep of held objects in the hand during the lift and hold


def tcp_in_bracelet(model: mujoco.MjModel, data: mujoco.MjData) -> np.ndarray:
    """(4, 4) pose of the tool (pinch site) in ``bracelet_link``: a constant of the mount."""
    mujoco.mj_kinematics(model, data)
    b = model.body(ARM + "bracelet_link").id
    s = model.site(GRIPPER + "pinch").id
    wb, ws = np.eye(4), np.eye(4)
    wb[:3, :3], wb[:3, 3] = data.xmat[b].reshape(3, 3), data.xpos[b]
    ws[:3, :3], ws[:3, 3] = data.site_xmat[s].reshape(3, 3), data.site_xpos[s]
    return np.linalg.inv(wb) @ ws


class RobotHandles:
    """Indices of the robot's joints, actuators, bodies and geoms in a compiled scene."""

    def __init__(self, model: mujoco.MjModel):
        self.qpos = np.array([model.joint(f"{ARM}joint_{k}").qposadr[0] for k in range(1, N_ARM + 1)])
        self.dof = np.array([model.joint(f"{ARM}joint_{k}").dofadr[0] for k in range(1, N_ARM + 1)])
        self.arm_act = np.array([model.actuator(f"{ARM}joint_{k}").id for k in range(1, N_ARM + 1)])
        self.grip_act = model.actuator(GRIPPER + "fingers_actuator").id
        self.tcp = model.site(GRIPPER + "pinch").id
        names = [mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_BODY, b) or "" for b in range(model.nbody)]
        self.is_robot_body = np.array([n.startswith((ARM, GRIPPER)) for n in names])
        self.is_pad = np.zeros(model.ngeom, bool)
        for side in ("left", "right"):
            for k in (1, 2):
                self.is_pad[model.geom(f"{GRIPPER}{side}_pad{k}").id] = True
        self.pedestal = model.geom("pedestal").id

"""Execute a grasp with the simulated Gen3 + 2F-85 and say what happened.

Sequence (arm under its own position servos, following joint targets set every step):

1. from Menagerie's ``home`` pose, a joint-space move to the pre-grasp;
2. a straight-line approach in Cartesian space (the first candidate pose whose IK succeeds): ``approach_steps``
   waypoints solved by IK, each seeded by the previous one;
3. close the gripper; lift ``lift`` metres straight up (world z) through IK waypoints; hold.

Each move is a cubic spline through its joint waypoints, time-parametrised by toppra (time-optimal under
the Gen3's joint speed and acceleration limits, scaled by ``limit_fraction``; the approach and the lift by
``approach_fraction`` too), from rest to rest. Before the arm moves, the planned transit and approach are
checked in MuJoCo, configuration by configuration against the settled scene: a path that would touch the
table or another object is reported as a ``collision`` and not executed.

Outcome: ``success`` when an instance of the target class ends at least ``success_height`` above where
it lay, after the hold; otherwise the first cause seen: ``ik failure``, ``collision`` (the robot touched
the table, a non-target object, or the target with anything but the pads, before the gripper closed),
``wrong object`` (something else came up, no target instance did), ``slip`` (a target instance rose
and fell back), ``missed`` (nothing rose), ``unstable`` (MuJoCo reported a diverging simulation).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import mujoco
import numpy as np

from assets.robots import GRIPPER_CLOSED, GRIPPER_OPEN
from grasp_eval.kinematics import ArmKinematics, IKConfig
from grasp_eval.robot import HOME, RobotConfig, RobotHandles, add_robot, gen3_xml, tcp_in_bracelet
from graspkit.render import Renderer
from scenegen.compose import body_name

OUTCOMES = ("success", "ik failure", "collision", "wrong object", "slip", "missed", "unstable")
# Kinova Gen3 (7 DoF) joint limits, the lower of the published figures: speed 80 deg/s for the large
# actuators (joints 1-4) and 70 deg/s for the small ones (5-7), as Kortex's MoveIt configuration sets them;
# acceleration 5.2 rad/s^2 (large; 297.9 deg/s^2 in the user guide) and 8.6 rad/s^2 (small; Kortex's MoveIt).
GEN3_MAX_SPEED = np.array([1.3963] * 4 + [1.2218] * 3)  # rad/s
GEN3_MAX_ACCELERATION = np.array([5.2] * 4 + [8.6] * 3)  # rad/s^2
_BADQACC = int(mujoco.mjtWarning.mjWARN_BADQACC)


@dataclass(frozen=True)
class ExecConfig:
    limit_fraction: float = 0.9  # of the Gen3's joint speed and acceleration limits, for every move
    approach_fraction: float = 0.5  # the approach and the lift, near the objects, slower still
    approach_steps: int = 10
    settle_time: float = 0.2  # after the approach, before closing
    close_time: float = 0.6
    lift: float = 0.15  # metres
    lift_steps: int = 10
    check_path: bool = True  # the planned transit and approach checked for contacts before moving
    hold_time: float = 1.0
    success_height: float = 0.05  # metres the target must be above its start after the hold (a third of the lift)
    ik: IKConfig = field(default_factory=IKConfig)

    def __post_init__(self) -> None:
        if not (0 < self.limit_fraction <= 1 and 0 < self.approach_fraction <= 1):
            raise ValueError("limit_fraction and approach_fraction must be in (0, 1]")


@dataclass
class Execution:
    outcome: str
    lifted: list[int]  # instance ids above success_height at the end
    target_rise: float  # metres, best target instance, at the end
    detail: str = ""
    ik_s: float = 0.0
    sim_s: float = 0.0
    frames: dict = field(default_factory=dict)  # name -> (H, W, 3) uint8 renders, when asked
    approach: str = ""  # which candidate pose was executed
    motion: dict = field(default_factory=dict)  # peak joint speed and acceleration: commanded, simulated, limits


class Executor:
    """A scene (its settled MjSpec, not modified) with the robot added, compiled once per scene."""

    def __init__(
        self,
        spec: mujoco.MjSpec,
        instance_classes: dict[int, str],
        robot: RobotConfig | None = None,
        cfg: ExecConfig | None = None,
    ):
        robot = robot or RobotConfig()
        self.cfg = cfg or ExecConfig()
        spec = spec.copy()
        add_robot(spec, robot)
        cam = spec.worldbody.add_camera(name="side", pos=[0.25, -0.95, 1.25])
        cam.alt.type = mujoco.mjtOrientation.mjORIENTATION_XYAXES
        cam.alt.xyaxes = [1, 0.25, 0, -0.1, 0.35, 0.93]
        self.model = spec.compile()
        self.data = mujoco.MjData(self.model)
        self._probe = mujoco.MjData(self.model)  # kinematic poses of a planned path
        self.h = RobotHandles(self.model)
        self.robot = robot
        self.world_from_robot = robot.world_from_robot()
        self.kin = ArmKinematics(gen3_xml(), tcp_in_bracelet(self.model, self.data))
        m = self.model
        self.classes = instance_classes
        self.body_of = {
            iid: next(
                b
                for b in range(m.nbody)
                if (mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_BODY, b) or "") == body_name(iid, name)
            )
            for iid, name in instance_classes.items()
        }
        self.dt = m.opt.timestep

    # --- simulation helpers -------------------------------------------------------------------
    def reset(self) -> None:
        """Back to the keyframe: the arm at home, the gripper open, the objects where they settled."""
        m, d = self.model, self.data
        mujoco.mj_resetData(m, d)
        d.qpos[self.h.qpos] = HOME
        d.ctrl[self.h.arm_act] = HOME
        d.ctrl[self.h.grip_act] = GRIPPER_OPEN
        mujoco.mj_forward(m, d)
        self._last_q, self._last_v = np.array(HOME, float), np.zeros(len(HOME))
        self._peak_speed, self._peak_acc = np.zeros(len(HOME)), np.zeros(len(HOME))
        self._peak_sim_speed = np.zeros(len(HOME))

    def heights(self) -> dict[int, float]:
        """Instance id -> height (m, world z) of its body's centre of mass."""
        return {i: float(self.data.xipos[b][2]) for i, b in self.body_of.items()}

    def _bad_contact(self, targets: set[int], d: mujoco.MjData | None = None) -> str | None:
        """Before closing: a robot contact with the table, another object, or the target off the pads."""
        m, d = self.model, self.data if d is None else d
        if d.ncon == 0:
            return None
        geoms = d.contact.geom[: d.ncon]
        bodies = m.geom_bodyid[geoms]
        robot = self.h.is_robot_body[bodies]
        pair = robot[:, 0] != robot[:, 1]
        for (g1, g2), (b1, b2), r in zip(geoms[pair], bodies[pair], robot[pair], strict=True):
            own, other, other_body = (g1, g2, b2) if r[0] else (g2, g1, b1)
            if other == self.h.pedestal:
                continue
            if other_body in targets and self.h.is_pad[own]:
                continue
            what = mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_BODY, other_body) or "table"
            part = mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_BODY, m.geom_bodyid[own])
            return f"{part} touched {what}"
        return None

    def _hold(self, q: np.ndarray, seconds: float, grip: float, watch=None) -> str | None:
        """Hold the joint target ``q`` (7,) for ``seconds`` with the gripper command ``grip``."""
        return self._play(np.repeat(np.asarray(q, float)[None], max(1, round(seconds / self.dt)), 0), grip, watch)

    def _timed(self, qs: list[np.ndarray], fraction: float) -> np.ndarray:
        """Joint targets (n, 7), one a time step, along a cubic spline through the waypoints ``qs``, from
        rest to rest, time-optimal within ``fraction`` of the Gen3's speed and acceleration limits (toppra)."""
        return timed_path(np.asarray(qs, float), self.dt, fraction * GEN3_MAX_SPEED, fraction * GEN3_MAX_ACCELERATION)

    def _play(self, targets: np.ndarray, grip: float, watch=None) -> str | None:
        """Step the simulation once per joint target (n, 7) of :meth:`_timed`."""
        m, d = self.model, self.data
        for q in targets:
            self._track(q)
            d.ctrl[self.h.arm_act] = q
            d.ctrl[self.h.grip_act] = grip
            mujoco.mj_step(m, d)
            self._peak_sim_speed = np.maximum(self._peak_sim_speed, np.abs(d.qvel[self.h.dof]))
            if watch is not None and (hit := watch()) is not None:
                return hit
        return None

    def _path_contact(self, targets: np.ndarray, bodies: set[int], every: int = 10) -> str | None:
        """The first contact of the arm with the table or another object along the planned joint
        targets (every ``every``-th and the last), posed kinematically in the settled scene."""
        m, d = self.model, self._probe
        d.qpos[:], d.qvel[:] = self.data.qpos, 0.0
        for q in (*targets[::every], targets[-1]):
            d.qpos[self.h.qpos] = q
            mujoco.mj_forward(m, d)
            if (hit := self._bad_contact(bodies, d)) is not None:
                return hit
        return None

    def _track(self, q: np.ndarray) -> None:
        """The commanded motion's peak speed and acceleration per joint (finite differences of the targets)."""
        v = (q - self._last_q) / self.dt
        a = (v - self._last_v) / self.dt
        self._peak_speed = np.maximum(self._peak_speed, np.abs(v))
        self._peak_acc = np.maximum(self._peak_acc, np.abs(a))
        self._last_q, self._last_v = np.array(q, float), v

    def motion(self) -> dict:
        """Peak joint speed (rad/s) and acceleration (rad/s^2) of the motion so far, commanded and
        simulated, each as the largest fraction of the Gen3's limit over the joints."""
        return {
            "peak_speed_rad_s": round(float(self._peak_speed.max()), 4),
            "peak_acceleration_rad_s2": round(float(self._peak_acc.max()), 3),
            "speed_of_limit": round(float((self._peak_speed / GEN3_MAX_SPEED).max()), 4),
            "acceleration_of_limit": round(float((self._peak_acc / GEN3_MAX_ACCELERATION).max()), 4),
            "simulated_speed_of_limit": round(float((self._peak_sim_speed / GEN3_MAX_SPEED).max()), 4),
        }

    def render(self, camera: str, width: int = 480, height: int = 360) -> np.ndarray:
        """(height, width, 3) uint8 RGB from the named MuJoCo camera."""
        with Renderer(self.model, height, width) as r:  # the thread's GL context, kept between calls
            r.update_scene(self.data, camera=camera)
            return r.render().copy()

    # --- one grasp ----------------------------------------------------------------------------
    def _plan_joints(self, grasp_robot, pregrasp_robot, rng) -> tuple[np.ndarray, list, list]:
        """IK of the pre-grasp, the approach and the lift waypoints (raises UnreachableError)."""
        cfg = self.cfg
        up = self.world_from_robot[:3, :3].T @ np.array([0.0, 0.0, cfg.lift])
        q_pre = self.kin.ik_or_raise(pregrasp_robot, np.array(HOME), rng, cfg.ik)
        approach, q = [], q_pre
        for s in np.linspace(0, 1, cfg.approach_steps + 1)[1:]:
            pose = pregrasp_robot.copy()
            pose[:3, 3] = pregrasp_robot[:3, 3] + s * (grasp_robot[:3, 3] - pregrasp_robot[:3, 3])
            q = self.kin.ik_or_raise(pose, q, rng, cfg.ik)
            approach.append(q)
        lift = []
        for s in np.linspace(0, 1, cfg.lift_steps + 1)[1:]:
            pose = grasp_robot.copy()
            pose[:3, 3] = grasp_robot[:3, 3] + s * up
            q = self.kin.ik_or_raise(pose, q, rng, cfg.ik)
            lift.append(q)
        return q_pre, approach, lift

    def execute(
        self,
        candidates: list[tuple[str, np.ndarray, np.ndarray]],
        target: str,
        rng: np.random.Generator,
        frames: bool = False,
    ) -> Execution:
        """Execute the first of ``candidates`` ((name, grasp, pregrasp) tool poses in the robot frame)
        whose IK succeeds."""
        from grasp_eval.kinematics import UnreachableError

        cfg = self.cfg
        self.reset()
        targets = {self.body_of[i] for i, n in self.classes.items() if n == target}
        target_ids = [i for i, n in self.classes.items() if n == target]
        z0 = self.heights()
        t0 = time.perf_counter()
        errors = []
        for name, grasp_robot, pregrasp_robot in candidates:
            try:
                q_pre, approach, lift = self._plan_joints(grasp_robot, pregrasp_robot, rng)
                break
            except UnreachableError as e:
                errors.append(f"{name}: {e}")
        else:
            return Execution("ik failure", [], 0.0, "; ".join(errors), ik_s=time.perf_counter() - t0)
        used = name
        ik_s = time.perf_counter() - t0
        t1 = time.perf_counter()
        out = {}

        def result(outcome: str, detail: str = "") -> Execution:
            if self.data.warning.number[_BADQACC] > 0:
                outcome, detail = "unstable", "MuJoCo reported bad accelerations and reset the simulation"
            h = self.heights()
            lifted = [i for i in h if h[i] - z0[i] > cfg.success_height]
            rise = max((h[i] - z0[i] for i in target_ids), default=0.0)
            return Execution(
                outcome, lifted, float(rise), detail, ik_s, time.perf_counter() - t1, out, used, self.motion()
            )

        transit = self._timed([np.array(HOME), q_pre], cfg.limit_fraction)
        near = self._timed([q_pre, *approach], cfg.limit_fraction * cfg.approach_fraction)
        if cfg.check_path and (hit := self._path_contact(np.concatenate([transit, near]), targets)):
            return result("collision", f"planned path: {hit} (not executed)")
        watch = lambda: self._bad_contact(targets)  # noqa: E731
        hit = self._play(transit, GRIPPER_OPEN, watch) or self._play(near, GRIPPER_OPEN, watch)
        hit = hit or self._hold(approach[-1], cfg.settle_time, GRIPPER_OPEN, watch)
        if hit:
            return result("collision", hit)
        if frames:
            out["grasp"] = self.render("side")
        self._hold(approach[-1], cfg.close_time, GRIPPER_CLOSED)
        self._play(self._timed([approach[-1], *lift], cfg.limit_fraction * cfg.approach_fraction), GRIPPER_CLOSED)
        h_lift = self.heights()
        self._hold(lift[-1], cfg.hold_time, GRIPPER_CLOSED)
        if frames:
            out["lift"] = self.render("side")
        h = self.heights()
        if any(h[i] - z0[i] > cfg.success_height for i in target_ids):
            return result("success")
        if any(h_lift[i] - z0[i] > cfg.success_height / 2 for i in target_ids):
            return result("slip")
        if any(h[i] - z0[i] > cfg.success_height for i in h):
            return result("wrong object")
        return result("missed")


def timed_path(qs: np.ndarray, dt: float, max_speed: np.ndarray, max_acceleration: np.ndarray) -> np.ndarray:
    """Joint positions (n, J), one every ``dt`` seconds, along a cubic spline through the waypoints ``qs``
    (K, J) (clamped: at rest at both ends), time-optimal under per-joint speed and acceleration bounds
    (rad/s, rad/s^2) by toppra's reachability analysis. The last sample is the last waypoint."""
    import logging

    import toppra
    import toppra.algorithm
    import toppra.constraint

    logging.getLogger("toppra").setLevel(logging.WARNING)  # it logs every solve at INFO
    qs = np.asarray(qs, float)
    if len(qs) == 1 or np.abs(qs - qs[0]).max() < 1e-9:
        return qs[-1:].copy()
    keep = np.r_[True, np.abs(np.diff(qs, axis=0)).max(axis=1) > 1e-9]  # a repeated waypoint stalls the spline
    qs = qs[keep]
    ss = np.r_[0.0, np.cumsum(np.linalg.norm(np.diff(qs, axis=0), axis=1))]  # by joint-space arc length
    path = toppra.SplineInterpolator(ss / ss[-1], qs, bc_type="clamped")
    limits = [
        toppra.constraint.JointVelocityConstraint(np.stack([-max_speed, max_speed], axis=1)),
        toppra.constraint.JointAccelerationConstraint(np.stack([-max_acceleration, max_acceleration], axis=1)),
    ]
    grid = np.linspace(0.0, 1.0, max(101, 40 * len(qs)))
    traj = toppra.algorithm.TOPPRA(limits, path, gridpoints=grid, parametrizer="ParametrizeConstAccel")
    traj = traj.compute_trajectory(0.0, 0.0)
    if traj is None:  # infeasible only for a degenerate path; the bounds are positive
        raise RuntimeError("toppra found no time parametrisation of the path")
    t = np.arange(1, int(np.ceil(traj.duration / dt)) + 1) * dt
    out = traj(np.minimum(t, traj.duration))
    out[-1] = qs[-1]
    return out

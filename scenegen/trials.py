"""Simulation-verified grasp labels: try analytic grasps with a free-floating Robotiq 2F-85.

As the Jacquard dataset did, each tried grasp is executed in the settled scene and labelled by what
happened. One trial, all in the scene's world frame:

1. the gripper (Menagerie's 2F-85 on a free joint, its base driven kinematically along the path like
   the flange of a stiff position-controlled arm; its fingers are simulated) appears open at the pre-grasp pose, ``trial_approach`` metres back along the approach axis (the
   camera's optical axis: the grasp comes from the camera side, as the rectangle label implies);
2. it moves in a straight line to the grasp pose: pinch site at the contacts' midpoint, closing axis
   through both contacts, raised along the approach where the closed fingertips would dig into the table;
3. it closes, lifts ``trial_lift`` metres straight up, holds, and shakes sideways (``trial_shake``
   metres, one circle in 0.5 s);
4. outcome ``success`` when the target ends at least half the lift above its start and no other object
   rose with it; else the first failure seen: ``collision`` (the gripper touched the table or another
   object on the way in), ``blocked`` (the gripper ran into the target on the way in: a palm or fingertip contact with the target, or a pad pressed in deeper than 3 mm),
   ``missed`` (the object never left the table), ``slip`` (lifted, then lost in the hold or
   the shake), ``neighbour`` (another object came up too); ``unstable`` when MuJoCo reported a
   diverging simulation (a physics failure, not a grasp failure: such grasps get no label).

Trials are deterministic: MuJoCo's simulation is, and nothing here draws random numbers.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import mujoco
import numpy as np

from assets.robots import (
    GRIPPER_CLOSED,
    GRIPPER_OPEN,
    PINCH_OFFSET,
    apply_grasp_options,
    clear_of_table,
    robotiq_2f85,
)
from graspkit.camera import Camera
from graspkit.formats.grasp import GraspRect, wrap_angle
from scenegen.compose import body_name
from scenegen.config import SceneConfig
from scenegen.grasps import Grasp
from scenegen.layout import Layout

PREFIX = "gripper_"
OUTCOMES = ("success", "collision", "blocked", "missed", "slip", "neighbour", "unstable")
_BADQACC = int(mujoco.mjtWarning.mjWARN_BADQACC)


@dataclass(frozen=True)
class Trial:
    """What happened to one grasp. ``lift_m``: the target's rise at the end (metres)."""

    outcome: str
    lift_m: float

    @property
    def success(self) -> bool:
        """Whether the object was lifted and held."""
        return self.outcome == "success"

    def to_json(self) -> dict:
        """Outcome and lift (m) as plain JSON."""
        return {"outcome": self.outcome, "lift_m": round(self.lift_m, 4)}


def gripper_frame(grasp: Grasp, approach: np.ndarray, table_height: float) -> tuple[np.ndarray, np.ndarray]:
    """(pinch position (3,), rotation (3, 3) whose columns are the base's x, y (closing), z (approach)).

    ``approach``: unit vector from the gripper towards the object (world frame)."""
    z = approach / np.linalg.norm(approach)
    p1, p2 = (np.asarray(c) for c in grasp.contacts)
    y = (p2 - p1) - np.dot(p2 - p1, z) * z
    y /= np.linalg.norm(y)
    rot = np.column_stack([np.cross(y, z), y, z])
    pinch = clear_of_table(np.asarray(grasp.centre, float), rot, grasp.width, table_height)
    return pinch, rot


def _quat(rot: np.ndarray) -> np.ndarray:
    q = np.zeros(4)
    mujoco.mju_mat2Quat(q, rot.reshape(-1))
    return q


class GripperTrials:
    """A settled scene with a free-floating 2F-85, compiled once and reset for every trial."""

    def __init__(self, cfg: SceneConfig, layout: Layout, spec: mujoco.MjSpec):
        self.cfg, self.layout = cfg, layout
        spec = spec.copy()
        apply_grasp_options(spec)
        # Let resting objects away from the gripper sleep: 3.1x faster trials, and the same outcome
        # in 98 of 98 trials compared with everything awake (4 scenes of 7 objects).
        spec.option.enableflags |= int(mujoco.mjtEnableBit.mjENBL_SLEEP)
        far = [0.0, 0.0, cfg.table_height + 1.5]  # parked above everything between trials
        gripper = robotiq_2f85()
        base = spec.worldbody.add_frame(pos=far).attach_body(gripper.body("base"), PREFIX, "")
        base.pos, base.quat = [0, 0, 0], [1, 0, 0, 0]  # the base frame is the gripper frame
        base.add_freejoint(name=PREFIX + "free")
        for body in [base, *base.find_all(mujoco.mjtObj.mjOBJ_BODY)]:
            body.gravcomp = 1.0  # the arm carries the hand's weight
        self.model = spec.compile()
        self.data = mujoco.MjData(self.model)
        m = self.model
        self._free = m.joint(PREFIX + "free").qposadr[0]
        self._dof = m.joint(PREFIX + "free").dofadr[0]
        self._cmd_pos, self._cmd_quat = np.zeros(3), np.array([1.0, 0, 0, 0])
        self._pinch = m.site(PREFIX + "pinch").id
        self._gripper_bodies = {
            b for b in range(m.nbody) if mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_BODY, b).startswith(PREFIX)
        }
        self._bodies = {i.instance_id: m.body(body_name(i.instance_id, i.name)).id for i in layout.instances}
        self._dt = m.opt.timestep
        self._is_pad = np.zeros(m.ngeom, bool)
        self._is_pad[[m.geom(f"{PREFIX}{side}_pad{k}").id for side in ("left", "right") for k in (1, 2)]] = True
        self._is_gripper = np.zeros(m.nbody, bool)
        self._is_gripper[list(self._gripper_bodies)] = True

    def _set_pose(self, pinch: np.ndarray, rot: np.ndarray) -> None:
        """Command the pose the base reaches at the end of the next step."""
        self._cmd_pos, self._cmd_quat = pinch - rot[:, 2] * PINCH_OFFSET, _quat(rot)

    def _run(
        self, seconds: float, path=None, ctrl: float = GRIPPER_OPEN, watch=None, first: int = 0, start=None
    ) -> bool:
        """Step for ``seconds``; ``path`` (n, 1) -> (n, 3) maps the eased progress s in [0, 1] of every step to
        the base's position offset from its commanded position at the start, or None to hold the pose. ``watch()``
        is called after every step and stops the run when it returns True. ``first``, ``start``: resume
        a path at its step ``first``, ``start`` being the commanded position where the path began.

        Every step sets the free joint's velocity so that the base lands on the commanded pose in one step
        (a kinematic hand: contacts cannot push it off its path, as they cannot push a stiff arm)."""
        m, d = self.model, self.data
        n = max(1, round(seconds / self._dt))
        a, v, inv_dt = self._free, self._dof, 1.0 / self._dt
        start = self._cmd_pos.copy() if start is None else start
        # (n, 3): every step's commanded position at once
        poses = np.broadcast_to(start, (n, 3)) if path is None else start + path(_eased(n))
        quat = self._cmd_quat
        # Views into MjData (its arrays never move): the per-step work is three in-place numpy calls.
        lin_q, ang_q, lin_v, ang_v = d.qpos[a : a + 3], d.qpos[a + 3 : a + 7], d.qvel[v : v + 3], d.qvel[v + 3 : v + 6]
        d.ctrl[0] = ctrl
        for k in range(first, n):
            np.subtract(poses[k], lin_q, out=lin_v)
            lin_v *= inv_dt
            mujoco.mju_subQuat(ang_v, quat, ang_q)  # local frame, as free joints use
            ang_v *= inv_dt
            mujoco.mj_step(m, d)
            if watch is not None and watch():
                self._cmd_pos = poses[k].copy()
                return True
        self._cmd_pos = poses[n - 1].copy()
        return False

    def _approach(self, offset: np.ndarray, seconds: float, target: int) -> str | None:
        """The straight approach: the base moved by ``offset`` (3,) over ``seconds`` on the eased path.
        Returns the first contact's outcome (:meth:`_approach_contact`), or None.

        Until the hand first touches anything, nothing else moves (the scene is settled, the fingers are
        held open), so those steps only pose the hand and look for contacts, at a third of a step's cost;
        from the first touch on the dynamics run, as they must (a pad may nudge the target aside). Each
        pose is checked where ``mj_step`` would check it, so the outcomes are those of stepping throughout
        (56 of 56 on the label reference)."""
        m, d, a = self.model, self.data, self._free
        n = max(1, round(seconds / self._dt))
        start = self._cmd_pos.copy()
        eased = _eased(n)
        for k in range(n):
            mujoco.mj_kinematics(m, d)
            mujoco.mj_collision(m, d)
            if self._gripper_contacts() is not None:  # touching: from here on, the dynamics
                return self._dynamic_approach(offset, seconds, target, k, start)
            d.qpos[a : a + 3] = start + eased[k] * offset
        self._cmd_pos = start + offset
        mujoco.mj_forward(m, d)
        return None

    def _dynamic_approach(self, offset: np.ndarray, seconds: float, target: int, k: int, start) -> str | None:
        """The rest of the approach from its step ``k`` on, stepped as :meth:`_run` steps it."""
        hit: list[str] = []

        def watch() -> bool:
            if (c := self._approach_contact(target)) is not None:
                hit.append(c)
            return c is not None

        self._run(seconds, lambda s: s * offset, watch=watch, first=k, start=start)
        return hit[0] if hit else None

    def _gripper_contacts(self):
        """(pair, geoms, bodies, mine) of the current contacts, ``pair`` marking those between the gripper
        and anything else (``mine``: which side is the gripper's); None when the gripper touches nothing."""
        d = self.data
        if d.ncon == 0:
            return None
        geoms = d.contact.geom[: d.ncon]
        bodies = self.model.geom_bodyid[geoms]
        mine = self._is_gripper[bodies]
        pair = mine[:, 0] != mine[:, 1]
        return (pair, geoms, bodies, mine) if pair.any() else None

    def _approach_contact(self, target_body: int) -> str | None:
        """'collision' if the gripper touches anything but the target, 'blocked' if anything but a pad
        touches the target or a pad presses in deeper than 3 mm, else None."""
        found = self._gripper_contacts()
        if found is None:
            return None
        pair, geoms, bodies, mine = found
        d = self.data
        other = np.where(mine[:, 0], bodies[:, 1], bodies[:, 0])[pair]
        if np.any(other != target_body):
            return "collision"
        own = np.where(mine[:, 0], geoms[:, 0], geoms[:, 1])[pair]
        if np.any(~self._is_pad[own]) or np.any(d.contact.dist[: d.ncon][pair] < -0.003):
            return "blocked"
        return None

    def _heights(self) -> dict[int, float]:
        return {i: float(self.data.xipos[b][2]) for i, b in self._bodies.items()}

    def try_grasp(self, grasp: Grasp, approach: np.ndarray) -> Trial:
        """Execute ``grasp`` with the floating gripper along ``approach`` (3,) (world frame) from the settled state."""
        trial = self._try(grasp, approach)
        if self.data.warning.number[_BADQACC] > 0:
            return Trial("unstable", 0.0)
        return trial

    def _try(self, grasp: Grasp, approach: np.ndarray) -> Trial:
        cfg, m, d = self.cfg, self.model, self.data
        mujoco.mj_resetData(m, d)
        pinch, rot = gripper_frame(grasp, approach, cfg.table_height)
        start = pinch - rot[:, 2] * cfg.trial_approach
        base = start - rot[:, 2] * PINCH_OFFSET
        d.qpos[self._free : self._free + 3] = base
        d.qpos[self._free + 3 : self._free + 7] = _quat(rot)
        self._set_pose(start, rot)
        mujoco.mj_forward(m, d)
        target = self._bodies[grasp.instance_id]
        z0 = self._heights()
        if (first := self._approach_contact(target)) is not None:
            return Trial(first, 0.0)
        if (hit := self._approach(pinch - start, cfg.trial_time, target)) is not None:
            return Trial(hit, 0.0)
        self._run(cfg.trial_time, ctrl=GRIPPER_CLOSED)
        up = np.array([0.0, 0.0, cfg.trial_lift])
        self._run(cfg.trial_time * 1.5, lambda s: s * up, ctrl=GRIPPER_CLOSED)
        self._run(0.2, ctrl=GRIPPER_CLOSED)
        lifted = self._heights()[grasp.instance_id] - z0[grasp.instance_id]
        if lifted < cfg.trial_lift / 2:
            return Trial("missed" if lifted < 0.01 else "slip", lifted)
        amp, hz, t_shake = cfg.trial_shake, 2.0, 0.5

        def shake(s: np.ndarray) -> np.ndarray:  # a circle in the horizontal plane, eased in and out
            ph, env = 2 * np.pi * hz * t_shake * s, np.sin(np.pi * s) ** 2
            return amp * env * np.concatenate([np.sin(ph), 1.0 - np.cos(ph), np.zeros_like(ph)], axis=1)

        self._run(t_shake, shake, ctrl=GRIPPER_CLOSED)
        self._run(0.2, ctrl=GRIPPER_CLOSED)
        h = self._heights()
        lifted = h[grasp.instance_id] - z0[grasp.instance_id]
        if lifted < cfg.trial_lift / 2:
            return Trial("slip", lifted)
        if any(h[i] - z0[i] > 0.02 for i in h if i != grasp.instance_id):
            return Trial("neighbour", lifted)
        return Trial("success", lifted)


def _eased(n: int) -> np.ndarray:
    """(n, 1) progress of each of ``n`` steps along a path, eased in and out (smoothstep)."""
    s = (np.arange(n) + 1.0)[:, None] / n
    return s * s * (3 - 2 * s)


def rotated(grasp: Grasp, camera: Camera, angle: float) -> Grasp:
    """``grasp`` turned by ``angle`` radians about the camera ray through its centre: the same spot with
    the jaws across another direction, as Cornell's negative rectangles often are. Contacts and width
    are where the jaws would be (the opening is kept), not surface points; quality is 0 (untested)."""
    c = np.asarray(grasp.centre)
    axis = camera.world_from_camera[:3, 2]
    k = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    turn = np.eye(3) + np.sin(angle) * k + (1 - np.cos(angle)) * k @ k  # Rodrigues
    p1, p2 = (c + turn @ (np.asarray(p) - c) for p in grasp.contacts)
    ends, _ = camera.project(np.stack([p1, p2]))
    d = ends[1] - ends[0]
    r = grasp.rect
    rect = GraspRect(r.x, r.y, wrap_angle(float(np.arctan2(d[1], d[0]))), r.opening, r.jaw)
    return replace(
        grasp, rect=rect, quality=0.0, kind="turned", contacts=(tuple(map(float, p1)), tuple(map(float, p2)))
    )


def trial_indices(n_candidates: int, trials: int) -> list[int]:
    """Which of an instance's quality-sorted candidates to try: ``trials`` ranks spread evenly from the
    best to the worst, so the labels hold failures as well as successes."""
    if trials <= 0 or n_candidates == 0:
        return []
    if trials >= n_candidates:
        return list(range(n_candidates))
    return sorted({round(x) for x in np.linspace(0, n_candidates - 1, trials)})


def verify_grasps(
    cfg: SceneConfig, layout: Layout, spec: mujoco.MjSpec, grasps: list[Grasp], rng: np.random.Generator
) -> tuple[list[Grasp], list[Trial | None]]:
    """Try ``cfg.grasp_trials`` analytic candidates and ``cfg.grasp_turned_trials`` turned ones (turned
    by 30-90 degrees, either way, from a tried candidate) per instance.

    Returns (grasps, trials): the analytic grasps followed by the turned ones, and for each its Trial or
    None where it was not tried."""
    trials: list[Trial | None] = [None] * len(grasps)
    if cfg.grasp_trials == 0 or not grasps:
        return list(grasps), trials
    sim = GripperTrials(cfg, layout, spec)
    cam = layout.camera
    approach = cam.world_from_camera[:3, 2]
    turned: list[Grasp] = []
    for inst in layout.instances:
        idx = [k for k, g in enumerate(grasps) if g.instance_id == inst.instance_id]
        tried = trial_indices(len(idx), cfg.grasp_trials)
        for r in tried:
            trials[idx[r]] = sim.try_grasp(grasps[idx[r]], approach)
        for j in range(cfg.grasp_turned_trials if tried else 0):
            base = grasps[idx[tried[j % len(tried)]]]
            angle = float(rng.uniform(np.pi / 6, np.pi / 2) * rng.choice([-1.0, 1.0]))
            turned.append(rotated(base, cam, angle))
    return list(grasps) + turned, trials + [sim.try_grasp(g, approach) for g in turned]

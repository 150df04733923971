"""Forward and inverse kinematics of the Gen3's tool with Pinocchio, on the same MJCF MuJoCo simulates.

Poses are (4, 4) homogeneous matrices in the robot frame (``base_link``), metres. ``q`` is the 7 arm
joint angles (radians), in ``joint_1..joint_7`` order. Joints 1, 3, 5 and 7 turn without limit (as on
the real arm); 2, 4 and 6 have the MJCF's limits, which IK respects.

IK is damped least squares (Levenberg-Marquardt style) on the tool's 6-D error in its own frame,
``dq = J^T (J J^T + lambda^2 I)^-1 e``, with joint limits enforced by clamping after each step, and
restarts from random configurations when a seed does not converge.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from graspkit.errors import UserError


@dataclass(frozen=True)
class IKConfig:
    damping: float = 0.05  # lambda of the damped least squares
    max_step: float = 0.5  # radians: largest joint change in one iteration
    iterations: int = 150  # per seed
    restarts: int = 10  # random seeds tried after the given one
    tol_pos: float = 1e-4  # metres
    tol_rot: float = 1e-3  # radians


@dataclass(frozen=True)
class IKResult:
    q: np.ndarray  # (7,) radians; the best found when not ok
    ok: bool
    pos_err: float  # metres
    rot_err: float  # radians
    iterations: int  # over all seeds
    seeds: int
    seconds: float


class UnreachableError(UserError):
    """No joint configuration puts the tool at the pose."""


class ArmKinematics:
    """Pinocchio model of the Gen3 with a ``tcp`` frame at ``tcp_in_bracelet`` (4, 4) on its last link."""

    def __init__(self, gen3_xml: str, tcp_in_bracelet: np.ndarray):
        import pinocchio as pin

        self.pin = pin
        self.model = pin.buildModelFromMJCF(gen3_xml)
        bracelet = self.model.getFrameId("bracelet_link")
        parent = self.model.frames[bracelet]
        placement = parent.placement * pin.SE3(tcp_in_bracelet[:3, :3].copy(), tcp_in_bracelet[:3, 3].copy())
        self.tcp = self.model.addFrame(
            pin.Frame("tcp", parent.parentJoint, bracelet, placement, pin.FrameType.OP_FRAME)
        )
        self.data = self.model.createData()
        lo, hi = self.model.lowerPositionLimit.copy(), self.model.upperPositionLimit.copy()
        self.limited = np.isfinite(lo) & np.isfinite(hi)
        self.lower = np.where(self.limited, lo, -np.pi)  # sampling range of the unlimited joints
        self.upper = np.where(self.limited, hi, np.pi)

    def fk(self, q: np.ndarray) -> np.ndarray:
        """(4, 4) robot_from_tool of the joint angles ``q`` (7,), radians; metres."""
        pin = self.pin
        pin.framesForwardKinematics(self.model, self.data, np.asarray(q, float))
        return self.data.oMf[self.tcp].homogeneous.copy()

    def _clamp(self, q: np.ndarray) -> np.ndarray:
        return np.where(self.limited, np.clip(q, self.lower, self.upper), q)

    def _solve(self, target, q: np.ndarray, cfg: IKConfig) -> tuple[np.ndarray, float, float, int]:
        pin = self.pin
        goal = pin.SE3(target[:3, :3].copy(), target[:3, 3].copy())
        lam2 = cfg.damping**2
        for it in range(1, cfg.iterations + 1):
            pin.framesForwardKinematics(self.model, self.data, q)
            err = pin.log6(self.data.oMf[self.tcp].actInv(goal)).vector  # tool-frame error (v, w)
            pe, re = float(np.linalg.norm(err[:3])), float(np.linalg.norm(err[3:]))
            if pe < cfg.tol_pos and re < cfg.tol_rot:
                return q, pe, re, it
            jac = pin.computeFrameJacobian(self.model, self.data, q, self.tcp, pin.ReferenceFrame.LOCAL)
            dq = jac.T @ np.linalg.solve(jac @ jac.T + lam2 * np.eye(6), err)
            n = np.abs(dq).max()
            if n > cfg.max_step:
                dq *= cfg.max_step / n
            q = self._clamp(q + dq)
        pin.framesForwardKinematics(self.model, self.data, q)
        err = pin.log6(self.data.oMf[self.tcp].actInv(goal)).vector
        return q, float(np.linalg.norm(err[:3])), float(np.linalg.norm(err[3:])), cfg.iterations

    def ik(
        self, target: np.ndarray, seed: np.ndarray, rng: np.random.Generator, cfg: IKConfig = IKConfig()
    ) -> IKResult:
        """Joint angles that put the tool at ``target``, starting from ``seed`` (then random restarts).

        The unlimited joints of the answer are wrapped to within pi of the seed's, so that a joint-space
        move from the seed does not turn a joint a full circle for nothing."""
        t0 = time.perf_counter()
        seed = np.asarray(seed, float)
        best, best_err, total = seed, (np.inf, np.inf), 0
        for k in range(cfg.restarts + 1):
            q0 = seed if k == 0 else rng.uniform(self.lower, self.upper)
            q, pe, re, it = self._solve(target, self._clamp(q0.copy()), cfg)
            total += it
            if pe + 0.1 * re < best_err[0] + 0.1 * best_err[1]:
                best, best_err = q, (pe, re)
            if pe < cfg.tol_pos and re < cfg.tol_rot:
                break
        wrapped = np.where(self.limited, best, seed + (best - seed + np.pi) % (2 * np.pi) - np.pi)
        ok = best_err[0] < cfg.tol_pos and best_err[1] < cfg.tol_rot
        return IKResult(wrapped, ok, best_err[0], best_err[1], total, k + 1, time.perf_counter() - t0)

    def ik_or_raise(
        self, target: np.ndarray, seed: np.ndarray, rng: np.random.Generator, cfg: IKConfig = IKConfig()
    ) -> np.ndarray:
        """:meth:`ik`'s joint angles (7,), or :class:`UnreachableError` naming the pose and the best error."""
        r = self.ik(target, seed, rng, cfg)
        if not r.ok:
            p = np.round(target[:3, 3], 3).tolist()
            raise UnreachableError(
                f"the Gen3 cannot reach the tool pose at {p} m (robot frame): best error {r.pos_err * 1000:.1f} mm, "
                f"{np.degrees(r.rot_err):.1f} deg after {r.seeds} seeds; move the object or the robot base closer"
            )
        return r.q

"""Simulate: let the dropped objects settle under MuJoCo physics and check the result.

A scene is accepted when, over ``cfg.rest_window`` seconds, every object moved less than
``cfg.rest_tol_m`` and turned less than ``cfg.rest_tol_deg``; nothing penetrates deeper than
``cfg.penetration_tol``; and every object rests on the table top (not fallen off, not beyond its edge).
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from scenegen.compose import instance_bodies
from scenegen.config import SceneConfig
from scenegen.layout import Layout


@dataclass(frozen=True)
class SettleResult:
    ok: bool
    reason: str  # "" when ok, else one of: still moving, penetrating, off table, unstable
    sim_time: float  # seconds simulated
    poses: dict[int, tuple[np.ndarray, np.ndarray]]  # instance_id -> (pos (3,), quat (4,) wxyz)


def _turn_deg(q0: np.ndarray, q1: np.ndarray) -> float:
    return float(np.degrees(2 * np.arccos(np.clip(abs(np.dot(q0, q1)), -1.0, 1.0))))


def settle(cfg: SceneConfig, layout: Layout, model: mujoco.MjModel) -> SettleResult:
    """Step ``model`` (compiled from ``compose(cfg, layout)``) until rest or ``cfg.settle_time_max``."""
    data = mujoco.MjData(model)
    bodies = instance_bodies(model, layout)
    window = max(1, round(cfg.rest_window / model.opt.timestep))
    max_steps = round(cfg.settle_time_max / model.opt.timestep)

    def poses() -> dict[int, tuple[np.ndarray, np.ndarray]]:
        return {i: (data.xpos[b].copy(), data.xquat[b].copy()) for i, b in bodies.items()}

    mujoco.mj_forward(model, data)
    prev = poses()
    rested = False
    step = 0
    while step < max_steps:
        mujoco.mj_step(model, data, nstep=window)
        step += window
        if not np.all(np.isfinite(data.qpos)) or data.warning.number[int(mujoco.mjtWarning.mjWARN_BADQACC)] > 0:
            return SettleResult(False, "unstable", step * model.opt.timestep, poses())
        now = poses()
        if any(data.xipos[b, 2] < cfg.table_height - 0.02 for b in bodies.values()):
            return SettleResult(False, "off table", step * model.opt.timestep, now)  # fell: no need to wait
        rested = all(
            np.linalg.norm(now[i][0] - prev[i][0]) < cfg.rest_tol_m
            and _turn_deg(now[i][1], prev[i][1]) < cfg.rest_tol_deg
            for i in bodies
        )
        prev = now
        if rested:
            break
    t = step * model.opt.timestep
    if not rested:
        return SettleResult(False, "still moving", t, prev)
    ids = set(bodies.values())
    for k in range(data.ncon):
        con = data.contact[k]
        if con.dist < -cfg.penetration_tol and (
            model.geom_bodyid[con.geom1] in ids or model.geom_bodyid[con.geom2] in ids
        ):
            return SettleResult(False, "penetrating", t, prev)
    hx, hy = cfg.table_size[0] / 2, cfg.table_size[1] / 2
    for b in bodies.values():
        x, y, z = data.xipos[b]  # centre of mass
        if abs(x) > hx or abs(y) > hy or z < cfg.table_height:
            return SettleResult(False, "off table", t, prev)
    return SettleResult(True, "", t, prev)

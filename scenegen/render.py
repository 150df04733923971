"""Render: RGB, metric depth and instance masks (visible and amodal) from the scene camera.

Images are indexed ``[y, x]``. ``instance_mask``: (H, W) uint16, 0 = background, else the
instance id. Depth is metres along the optical axis (MuJoCo's linearised z-buffer).
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from graspkit.errors import gl_error
from scenegen.compose import CAMERA, instance_bodies
from scenegen.layout import Layout

AMODAL_GROUP = 5  # a geom group nothing else uses: the instance drawn alone for its amodal mask


@dataclass(frozen=True)
class Frame:
    rgb: np.ndarray  # (H, W, 3) uint8
    depth: np.ndarray  # (H, W) float32, metres
    instance_mask: np.ndarray  # (H, W) uint16, visible instances
    amodal_masks: dict[int, np.ndarray]  # instance_id -> (H, W) bool, whole silhouette ignoring occluders


def render(model: mujoco.MjModel, layout: Layout, width: int, height: int) -> Frame:
    """Render the scene at its initial state (qpos0: the settled poses)."""
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    geom_instance = np.zeros(model.ngeom, np.uint16)
    for iid, b in instance_bodies(model, layout).items():
        geom_instance[model.geom_bodyid == b] = iid
    with _renderer(model, width, height) as r:
        r.update_scene(data, camera=CAMERA)
        rgb = r.render().copy()
        r.enable_depth_rendering()
        r.update_scene(data, camera=CAMERA)
        depth = r.render().astype(np.float32)
        r.disable_depth_rendering()
        r.enable_segmentation_rendering()
        r.update_scene(data, camera=CAMERA)
        visible = _instances(r.render(), geom_instance)
        amodal = {}
        opt = mujoco.MjvOption()
        opt.geomgroup[:] = 0
        opt.geomgroup[AMODAL_GROUP] = 1
        saved = model.geom_group.copy()
        try:
            for inst in layout.instances:
                model.geom_group[:] = saved
                model.geom_group[(geom_instance == inst.instance_id) & (saved == 2)] = AMODAL_GROUP
                r.update_scene(data, camera=CAMERA, scene_option=opt)
                amodal[inst.instance_id] = _instances(r.render(), geom_instance) == inst.instance_id
        finally:
            model.geom_group[:] = saved
    return Frame(rgb, depth, visible, amodal)


def _renderer(model: mujoco.MjModel, width: int, height: int) -> mujoco.Renderer:
    try:
        return mujoco.Renderer(model, height, width)
    except Exception as exc:  # no usable OpenGL: say how to get one instead of a traceback
        raise gl_error(exc) from None


def _instances(seg: np.ndarray, geom_instance: np.ndarray) -> np.ndarray:
    """MuJoCo segmentation (H, W, 2) of (object id, object type) -> (H, W) uint16 instance ids."""
    ids, types = seg[..., 0], seg[..., 1]
    out = np.zeros(ids.shape, np.uint16)
    is_geom = (types == int(mujoco.mjtObj.mjOBJ_GEOM)) & (ids >= 0)  # int: comparing with the enum is slow
    out[is_geom] = geom_instance[ids[is_geom]]
    return out

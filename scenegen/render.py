"""Render: RGB, metric depth and instance masks (visible and amodal) from the scene camera.

Images are indexed ``[y, x]``. ``instance_mask``: (H, W) uint16, 0 = background, else the
instance id. Depth is metres along the optical axis (MuJoCo's linearised z-buffer).
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from graspkit.errors import gl_error
from graspkit.render import Renderer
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
        depth, seg = r.render_depth_and_segmentation()  # one draw: both are the segment-coloured scene
        visible = _instances(seg, geom_instance)
        r.enable_segmentation_rendering()
        amodal = {}
        opt = mujoco.MjvOption()
        opt.geomgroup[:] = 0
        opt.geomgroup[AMODAL_GROUP] = 1
        saved = model.geom_group.copy()
        try:
            # Instances whose image footprints cannot overlap are drawn alone together: one render gives
            # each its whole silhouette, as rendering it by itself would (2-3 renders instead of one each).
            for group in _apart(model, data, layout, geom_instance, saved):
                model.geom_group[:] = saved
                model.geom_group[np.isin(geom_instance, group) & (saved == 2)] = AMODAL_GROUP
                r.update_scene(data, camera=CAMERA, scene_option=opt)
                seg = _instances(r.render(), geom_instance)
                for iid in group:
                    amodal[iid] = seg == iid
        finally:
            model.geom_group[:] = saved
    return Frame(rgb, depth, visible, {i.instance_id: amodal[i.instance_id] for i in layout.instances})


def _apart(
    model: mujoco.MjModel, data: mujoco.MjData, layout: Layout, geom_instance: np.ndarray, group: np.ndarray
) -> list[list[int]]:
    """The instances in groups (in instance order) whose members' image footprints cannot overlap.

    An instance's footprint bound is the pixel rectangle around the projected corners of its visual
    geoms' bounding boxes, grown by 2 pixels; an instance with a corner behind the camera is alone."""
    cam = layout.camera
    boxes: dict[int, tuple[float, float, float, float] | None] = {}
    signs = np.array([[i, j, k] for i in (-1, 1) for j in (-1, 1) for k in (-1, 1)], float)
    for inst in layout.instances:
        geoms = np.flatnonzero((geom_instance == inst.instance_id) & (group == 2))
        if len(geoms) == 0:
            boxes[inst.instance_id] = None
            continue
        aabb = model.geom_aabb[geoms]  # (g, 6): centre and half sizes in the geom's frame
        local = aabb[:, None, :3] + signs[None] * aabb[:, None, 3:]  # (g, 8, 3)
        rot = data.geom_xmat[geoms].reshape(-1, 3, 3)
        world = np.einsum("gij,gkj->gki", rot, local) + data.geom_xpos[geoms][:, None]
        px, z = cam.project(world.reshape(-1, 3))
        if np.any(z <= 1e-3):
            boxes[inst.instance_id] = None
        else:
            (x0, y0), (x1, y1) = px.min(axis=0) - 2.0, px.max(axis=0) + 2.0
            boxes[inst.instance_id] = (x0, y0, x1, y1)
    groups: list[list[int]] = []
    for iid, b in boxes.items():
        for g in groups:
            if b is not None and all(_disjoint(b, boxes[j]) for j in g):
                g.append(iid)
                break
        else:
            groups.append([iid])
    return groups


def _disjoint(a, b) -> bool:
    """Whether pixel rectangles (x0, y0, x1, y1) ``a`` and ``b`` (None: unbounded) do not meet."""
    return b is not None and (a[2] < b[0] or b[2] < a[0] or a[3] < b[1] or b[3] < a[1])


def _renderer(model: mujoco.MjModel, width: int, height: int) -> Renderer:
    try:
        return Renderer(model, height, width)  # on the thread's GL context: ~90 ms a scene less than mujoco.Renderer
    except Exception as exc:  # no usable OpenGL: say how to get one instead of a traceback
        raise gl_error(exc) from None


def _instances(seg: np.ndarray, geom_instance: np.ndarray) -> np.ndarray:
    """MuJoCo segmentation (H, W, 2) of (object id, object type) -> (H, W) uint16 instance ids."""
    ids, types = seg[..., 0], seg[..., 1]
    out = np.zeros(ids.shape, np.uint16)
    is_geom = (types == int(mujoco.mjtObj.mjOBJ_GEOM)) & (ids >= 0)  # int: comparing with the enum is slow
    out[is_geom] = geom_instance[ids[is_geom]]
    return out

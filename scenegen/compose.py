"""Compose: a fresh MjSpec of the tabletop scene from a :class:`~scenegen.layout.Layout`.

World frame: z up, floor at z = 0, table top at ``cfg.table_height`` centred on the z axis. Object
instance ``k`` is the body ``obj{k}_<name>`` with a free joint, attached from its asset model; the
camera is ``camera``. Rendering is set up for speed on CPUs: no shadows, no multisampling.
"""

from __future__ import annotations

import functools
from pathlib import Path

import mujoco
import numpy as np

import assets
from scenegen.config import SceneConfig
from scenegen.layout import Layout

CAMERA = "camera"
TABLE_THICKNESS = 0.04


def body_name(instance_id: int, name: str) -> str:
    """The body of instance ``instance_id`` of catalogue object ``name`` in a composed scene."""
    return f"obj{instance_id}_{assets.entry(name).body}"


def _absolute_asset_files(spec: mujoco.MjSpec, folder: Path) -> None:
    """Point the asset's mesh and texture files at absolute paths, so they resolve after attaching."""
    meshdir = folder / (spec.meshdir or "")
    texdir = folder / (spec.texturedir or "")
    for mesh in spec.meshes:
        mesh.file = _resolved(meshdir / mesh.file)
    for tex in spec.textures:
        if tex.file:
            tex.file = _resolved(texdir / tex.file)


@functools.lru_cache(maxsize=4096)
def _resolved(path: Path) -> str:
    """``path`` made absolute, symbolic links resolved (a scene composes each asset 2-4 times)."""
    return str(path.resolve())


def compose(cfg: SceneConfig, layout: Layout) -> mujoco.MjSpec:
    """The scene as an uncompiled MjSpec (build a new one for every scene: no long-lived state)."""
    spec = mujoco.MjSpec()
    spec.modelname = "scenegen_scene"
    spec.option.timestep = 0.002
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    spec.option.cone = mujoco.mjtCone.mjCONE_ELLIPTIC
    vis = spec.visual
    vis.global_.offwidth = max(cfg.width, 640)
    vis.global_.offheight = max(cfg.height, 480)
    vis.quality.shadowsize = 0  # shadows and multisampling cost ~10x on a CPU renderer
    vis.quality.offsamples = 0
    app = layout.appearance
    vis.headlight.ambient = [app.ambient] * 3
    vis.headlight.diffuse = [0.25] * 3
    vis.headlight.specular = [0.0] * 3
    vis.map.znear = 0.01
    vis.map.zfar = 10.0

    tex = spec.add_texture(name="table", type=mujoco.mjtTexture.mjTEXTURE_2D, width=256, height=256)
    tex.builtin = {
        "checker": mujoco.mjtBuiltin.mjBUILTIN_CHECKER,
        "gradient": mujoco.mjtBuiltin.mjBUILTIN_GRADIENT,
        "flat": mujoco.mjtBuiltin.mjBUILTIN_FLAT,
    }[app.table_builtin]
    tex.rgb1, tex.rgb2 = list(app.table_rgb1), list(app.table_rgb2)
    if app.table_random_marks > 0:
        tex.mark = mujoco.mjtMark.mjMARK_RANDOM
        tex.random = app.table_random_marks
        tex.markrgb = list(np.clip(np.asarray(app.table_rgb1) * 0.6, 0, 1))
    mat = spec.add_material(name="table", texrepeat=list(app.table_texrepeat), specular=0.1, shininess=0.1)
    mat.textures[mujoco.mjtTextureRole.mjTEXROLE_RGB] = "table"

    world = spec.worldbody
    world.add_geom(name="floor", type=mujoco.mjtGeom.mjGEOM_PLANE, size=[3, 3, 0.1], rgba=[*app.floor_rgb, 1])
    hx, hy = cfg.table_size[0] / 2, cfg.table_size[1] / 2
    table = world.add_body(name="table", pos=[0, 0, cfg.table_height - TABLE_THICKNESS / 2])
    table.add_geom(
        name="table_top",
        type=mujoco.mjtGeom.mjGEOM_BOX,
        size=[hx, hy, TABLE_THICKNESS / 2],
        material="table",
        friction=[0.8, 0.01, 0.0001],
    )
    leg_h = (cfg.table_height - TABLE_THICKNESS) / 2
    for sx in (-1, 1):
        for sy in (-1, 1):
            table.add_geom(
                type=mujoco.mjtGeom.mjGEOM_BOX,
                size=[0.02, 0.02, leg_h],
                pos=[sx * (hx - 0.04), sy * (hy - 0.04), -TABLE_THICKNESS / 2 - leg_h],
                rgba=[0.3, 0.3, 0.3, 1],
            )
    for k, light in enumerate(app.lights):
        world.add_light(
            name=f"light{k}",
            pos=list(light.pos),
            dir=list(light.dir),
            diffuse=[light.diffuse] * 3,
            specular=[0.1] * 3,
            castshadow=False,
        )
    cam = layout.camera
    c = world.add_camera(name=CAMERA, pos=list(cam.eye), fovy=cam.fovy_deg)
    c.alt.type = mujoco.mjtOrientation.mjORIENTATION_XYAXES
    c.alt.xyaxes = list(cam.mujoco_xyaxes())

    for inst in layout.instances:
        child = assets.spec(inst.name)
        _absolute_asset_files(child, assets.info(inst.name).folder)
        frame = world.add_frame(pos=list(inst.pos), quat=list(inst.quat))
        k = inst.instance_id - 1
        if k < len(app.object_tints):  # colour jitter: MuJoCo multiplies the texture by the material rgba
            for mat in child.materials:
                mat.rgba = [*(np.asarray(mat.rgba[:3]) * app.object_tints[k]), mat.rgba[3]]
        frame.attach_body(child.worldbody.first_body(), f"obj{inst.instance_id}_", "")
    return spec


def instance_bodies(model: mujoco.MjModel, layout: Layout) -> dict[int, int]:
    """instance_id -> body id in the compiled model."""
    return {i.instance_id: model.body(body_name(i.instance_id, i.name)).id for i in layout.instances}

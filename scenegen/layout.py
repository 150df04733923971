"""Populate: draw a scene's random content (which objects, their drop poses, table, lights, camera).

A :class:`Layout` is plain data; :func:`scenegen.compose.compose` turns it into an MjSpec. All
randomness comes from the ``numpy.random.Generator`` passed in. Quaternions are (w, x, y, z).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

import assets
from graspkit.camera import Camera
from scenegen.config import SceneConfig


@dataclass(frozen=True)
class Instance:
    """One object in the scene. ``instance_id`` is 1-based (0 is background in mask images)."""

    instance_id: int
    name: str
    pos: tuple[float, float, float]  # body origin (centre of the object's footprint), world, metres
    quat: tuple[float, float, float, float]  # (w, x, y, z), world from object
    named: bool  # True for the objects the user named, False for clutter distractors


@dataclass(frozen=True)
class Light:
    pos: tuple[float, float, float]
    dir: tuple[float, float, float]
    diffuse: float


@dataclass(frozen=True)
class Appearance:
    table_builtin: str  # MuJoCo builtin texture: checker, gradient or flat (with random marks)
    table_rgb1: tuple[float, float, float]
    table_rgb2: tuple[float, float, float]
    table_texrepeat: tuple[float, float]
    table_random_marks: float
    floor_rgb: tuple[float, float, float]
    ambient: float
    lights: tuple[Light, ...]
    object_tints: tuple[tuple[float, float, float], ...] = ()  # RGB multiplier per instance (id order)


@dataclass(frozen=True)
class Layout:
    instances: tuple[Instance, ...]
    appearance: Appearance
    camera: Camera

    def with_poses(self, poses: dict[int, tuple[np.ndarray, np.ndarray]]) -> Layout:
        """A copy with instance poses replaced: ``poses[instance_id] = (pos (3,), quat (4,))``."""
        inst = tuple(
            dataclasses.replace(
                i, pos=tuple(map(float, poses[i.instance_id][0])), quat=tuple(map(float, poses[i.instance_id][1]))
            )
            for i in self.instances
        )
        return dataclasses.replace(self, instances=inst)


def quat_from_matrix(r: np.ndarray) -> np.ndarray:
    """(3, 3) rotation -> (4,) unit quaternion, MuJoCo's (w, x, y, z)."""
    import mujoco

    q = np.zeros(4)
    mujoco.mju_mat2Quat(q, np.ascontiguousarray(r, dtype=float).ravel())
    return q


def quat_to_matrix(q: np.ndarray | tuple[float, ...]) -> np.ndarray:
    """(4,) quaternion (w, x, y, z) -> (3, 3) rotation."""
    import mujoco

    r = np.zeros(9)
    mujoco.mju_quat2Mat(r, np.asarray(q, float))
    return r.reshape(3, 3)


def random_quat(rng: np.random.Generator, upright_probability: float) -> np.ndarray:
    """Upright with a random yaw (probability ``upright_probability``) or uniform over SO(3)."""
    if rng.random() < upright_probability:
        yaw = rng.uniform(-np.pi, np.pi)
        return np.array([np.cos(yaw / 2), 0.0, 0.0, np.sin(yaw / 2)])
    q = rng.standard_normal(4)
    return q / np.linalg.norm(q) * np.sign(q[0] or 1.0)


@dataclass(frozen=True)
class DropPlan:
    """What is drawn about one object before it is dropped: its orientation and candidate (x, y) spots."""

    instance_id: int
    name: str
    quat: tuple[float, float, float, float]
    spots: np.ndarray  # (8, 2) candidate (x, y), world metres
    named: bool


Sphere = tuple[np.ndarray, float]  # (centre (3,), radius): an object's bounding sphere, world


def _centre_radius(name: str) -> tuple[np.ndarray, float]:
    """Bounding sphere of an object in its own frame: centre of its bounds (x, y ~ 0) and radius."""
    ext = np.asarray(assets.info(name).extents)
    return np.array([0.0, 0.0, ext[2] / 2]), 0.5 * float(np.linalg.norm(ext))


def bounding_sphere(inst: Instance) -> Sphere:
    """(centre (3,) world metres, radius m) of the instance's mesh in its pose."""
    centre, radius = _centre_radius(inst.name)
    return quat_to_matrix(inst.quat) @ centre + np.asarray(inst.pos), radius


def sample_drops(cfg: SceneConfig, rng: np.random.Generator) -> list[DropPlan]:
    """Named objects then ``cfg.clutter`` distractors (uniform over ``cfg.distractor_names``), each with its draws."""
    names = list(cfg.objects) + [str(n) for n in rng.choice(cfg.distractor_names, size=cfg.clutter)]
    plans = []
    for k, name in enumerate(names):
        quat = random_quat(rng, cfg.upright_probability)
        spots = rng.uniform(-0.5, 0.5, (8, 2)) * np.asarray(cfg.drop_region)
        plans.append(DropPlan(k + 1, name, tuple(map(float, quat)), spots, k < len(cfg.objects)))
    return plans


def drop_instance(cfg: SceneConfig, plan: DropPlan, placed: list[Sphere]) -> Instance:
    """Drop pose of ``plan``: at the lowest of its spots, raised clear of every ``placed`` sphere."""
    centre_obj, radius = _centre_radius(plan.name)
    best = None
    for x, y in plan.spots:
        c = np.array([x, y, cfg.table_height + radius + 0.003])
        moved = True
        while moved:  # raise until clear of every placed sphere (z only grows, so this ends)
            moved = False
            for other, r_other in placed:
                gap = radius + r_other + 0.003
                if np.linalg.norm(c - other) < gap - 1e-9:
                    c[2] = other[2] + np.sqrt(max(gap**2 - np.sum((c[:2] - other[:2]) ** 2), 0.0)) + 1e-6
                    moved = True
        if best is None or c[2] < best[2]:
            best = c
    pos = best - quat_to_matrix(plan.quat) @ centre_obj
    return Instance(plan.instance_id, plan.name, tuple(map(float, pos)), plan.quat, plan.named)


def drop_all(cfg: SceneConfig, plans: list[DropPlan], placed: list[Sphere]) -> tuple[Instance, ...]:
    """Drop poses of ``plans`` in order, each clear of ``placed`` and of the ones before it."""
    spheres = list(placed)
    out = []
    for plan in plans:
        inst = drop_instance(cfg, plan, spheres)
        spheres.append(bounding_sphere(inst))
        out.append(inst)
    return tuple(out)


def sample_appearance(cfg: SceneConfig, rng: np.random.Generator) -> Appearance:
    """Table texture and colour, lights and object tints drawn from ``cfg``'s ranges."""
    builtin = str(rng.choice(["checker", "gradient", "flat"]))
    base = rng.uniform(0.15, 0.85, 3)
    lights = []
    for _ in range(int(rng.integers(cfg.light_count[0], cfg.light_count[1] + 1))):
        pos = np.array([rng.uniform(-0.8, 0.8), rng.uniform(-0.8, 0.8), cfg.table_height + rng.uniform(0.8, 1.6)])
        target = np.array([rng.uniform(-0.2, 0.2), rng.uniform(-0.2, 0.2), cfg.table_height])
        d = (target - pos) / np.linalg.norm(target - pos)
        lights.append(Light(tuple(map(float, pos)), tuple(map(float, d)), float(rng.uniform(*cfg.light_intensity))))
    return Appearance(
        table_builtin=builtin,
        table_rgb1=tuple(map(float, base)),
        table_rgb2=tuple(map(float, np.clip(base + rng.uniform(-0.25, 0.25, 3), 0, 1))),
        table_texrepeat=tuple(map(float, rng.uniform(2, 8, 2))),
        table_random_marks=float(rng.uniform(0.0, 0.05)),
        floor_rgb=tuple(map(float, rng.uniform(0.1, 0.5, 3))),
        ambient=float(rng.uniform(*cfg.ambient)),
        lights=tuple(lights),
    )


def sample_camera(cfg: SceneConfig, rng: np.random.Generator) -> Camera:
    """A camera looking at the table centre (jittered), from ``cfg``'s distance, elevation and field-of-view ranges."""
    dist = rng.uniform(*cfg.camera_distance)
    elev = np.deg2rad(rng.uniform(*cfg.camera_elevation_deg))
    azim = rng.uniform(-np.pi, np.pi)
    target = np.array([*rng.uniform(-1, 1, 2) * cfg.camera_target_jitter, cfg.table_height])
    eye = target + dist * np.array([np.cos(elev) * np.cos(azim), np.cos(elev) * np.sin(azim), np.sin(elev)])
    return Camera.look_at(eye, target, rng.uniform(*cfg.camera_fovy_deg), cfg.width, cfg.height, roll=azim + np.pi / 2)


def sample_layout(cfg: SceneConfig, rng: np.random.Generator) -> tuple[list[DropPlan], Appearance, Camera]:
    """Draw everything random about one scene attempt, in a fixed order (so a seed fixes the scene)."""
    plans = sample_drops(cfg, rng)
    appearance = sample_appearance(cfg, rng)
    camera = sample_camera(cfg, rng)
    tints = rng.uniform(cfg.object_tint[0], cfg.object_tint[1], (len(plans), 3))
    appearance = dataclasses.replace(appearance, object_tints=tuple(tuple(map(float, t)) for t in tints))
    return plans, appearance, camera


def drop_layout(cfg: SceneConfig, rng: np.random.Generator) -> Layout:
    """All objects at their drop poses at once (no settling between drops): for tests and tools."""
    plans, appearance, camera = sample_layout(cfg, rng)
    return Layout(drop_all(cfg, plans, []), appearance, camera)

"""Annotate grasps: analytic antipodal parallel-jaw grasps for a Robotiq 2F-85, seen from the camera.

For each object instance, on its watertight mesh in the settled pose:

1. sample surface points p1 (outward normal n1) and cast a ray into the object along a direction a
   inside p1's friction cone (half-angle atan(mu)); the ray's exit point is p2 (normal n2);
2. keep antipodal pairs: a also lies in p2's friction cone, and the opening (|p2 - p1| plus a clearance
   each side) fits the gripper;
3. keep planar ones: the closing axis is within 20 degrees of the image plane, the approach is along the
   camera's optical axis (a top-down grasp for a camera above the table);
4. keep collision-free ones: each finger's footprint (a box beside its contact) is free in the rendered
   depth image down to the fingertip depth, i.e. nothing (table, neighbour, the object itself) stands in
   the way of the fingers coming from the camera side; and between the jaws nothing stands more than
   ``finger_reach`` above the contacts (the 2F-85's linkage sits there: no mid-height grasps of a tall can);
5. keep visible ones: the grasp centre falls on the instance's visible mask;
6. project to an image rectangle, score by the friction-cone margin, drop near-duplicates.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import cv2
import numpy as np
import trimesh

import assets
from graspkit.camera import Camera
from graspkit.formats.grasp import GraspRect, wrap_angle
from scenegen.config import SceneConfig
from scenegen.layout import Layout, quat_to_matrix

CLEARANCE = 0.005  # metres between each finger and the surface before closing
MAX_TILT = np.deg2rad(20.0)  # closing axis vs the image plane


@dataclass(frozen=True)
class Grasp:
    """One labelled grasp. 3-D quantities are in the world frame, metres."""

    instance_id: int
    rect: GraspRect
    quality: float  # friction-cone margin in [0, 1] (1: closing axis along both normals)
    contacts: tuple[tuple[float, float, float], tuple[float, float, float]]
    centre: tuple[float, float, float]
    width: float  # distance between the contacts
    opening: float  # gripper opening before closing: width + 2 * CLEARANCE
    depth: float  # centre depth along the optical axis
    kind: str = "analytic"  # or "turned" (scenegen.trials.rotated: jaw positions, not surface contacts)

    def to_json(self) -> dict:
        return {
            "instance_id": self.instance_id,
            "rect": self.rect.to_json(),
            "quality": self.quality,
            "contacts_world": self.contacts,
            "centre_world": self.centre,
            "width_m": self.width,
            "opening_m": self.opening,
            "depth_m": self.depth,
            "kind": self.kind,
        }


@functools.lru_cache(maxsize=8)
def _object_mesh(name: str) -> trimesh.Trimesh:
    """The watertight mesh in its object frame, with its ray-casting tree built once per process."""
    return assets.watertight_mesh(name)


def _cone_directions(normals: np.ndarray, half_angle: float, rng: np.random.Generator) -> np.ndarray:
    """Unit directions within ``half_angle`` of -normals (into the object), (N, 3)."""
    inward = -normals
    helper = np.where(np.abs(inward[:, :1]) < 0.9, [[1.0, 0, 0]], [[0, 1.0, 0]])
    u = np.cross(inward, helper)
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    v = np.cross(inward, u)
    phi = rng.uniform(0, 2 * np.pi, len(normals))
    alpha = half_angle * np.sqrt(rng.uniform(0, 1, len(normals)))
    d = np.cos(alpha)[:, None] * inward + np.sin(alpha)[:, None] * (np.cos(phi)[:, None] * u + np.sin(phi)[:, None] * v)
    return d / np.linalg.norm(d, axis=1, keepdims=True)


def _rectangle(centre: np.ndarray, half_u: np.ndarray, half_v: np.ndarray) -> np.ndarray:
    """(4, 3) corners of the rectangle centre +- half_u +- half_v, in order around it."""
    return np.stack(
        [centre - half_u - half_v, centre + half_u - half_v, centre + half_u + half_v, centre - half_u + half_v]
    )


def _footprint_clear(camera: Camera, depth: np.ndarray, corners_world: np.ndarray, tip_depth: float) -> bool:
    """Is every pixel of the projected finger footprint at least ``tip_depth`` deep (nothing in the way)?"""
    px, _ = camera.project(corners_world)
    h, w = depth.shape
    if np.any(px < 0) or np.any(px[:, 0] > w - 1) or np.any(px[:, 1] > h - 1):
        return False
    x0, y0 = np.floor(px.min(axis=0)).astype(int)
    x1, y1 = np.ceil(px.max(axis=0)).astype(int)
    patch = np.zeros((y1 - y0 + 1, x1 - x0 + 1), np.uint8)
    cv2.fillConvexPoly(patch, np.round(px - [x0, y0]).astype(np.int32), 1)
    region = depth[y0 : y1 + 1, x0 : x1 + 1][patch.astype(bool)]
    return bool(region.size) and float(region.min()) >= tip_depth


def sample_grasps(
    cfg: SceneConfig, layout: Layout, depth: np.ndarray, instance_mask: np.ndarray, rng: np.random.Generator
) -> list[Grasp]:
    """All kept grasps of all instances, each instance's sorted by quality (highest first)."""
    cam = layout.camera
    forward = cam.world_from_camera[:3, 2]
    half = float(np.arctan(cfg.friction_coef))
    out: list[Grasp] = []
    for inst in layout.instances:
        mesh = _object_mesh(inst.name)
        rot, pos = quat_to_matrix(inst.quat), np.asarray(inst.pos)
        seed = int(rng.integers(2**31))
        pts, faces = trimesh.sample.sample_surface(mesh, cfg.grasp_candidates, seed=seed)
        normals = mesh.face_normals[faces]
        dirs = _cone_directions(normals, 0.8 * half, rng)
        hits, ray_idx, tri_idx = mesh.ray.intersects_location(pts + 1e-5 * dirs, dirs, multiple_hits=True)
        # Where the ray leaves the material: its 1st, 3rd, 5th... hit. Hollow objects (the cup) then get
        # grasps across the whole body (through the cavity), not only across their wall.
        dist = np.einsum("ij,ij->i", hits - pts[ray_idx], dirs[ray_idx])
        order = np.lexsort((dist, ray_idx))
        ray_idx, tri_idx, hits = ray_idx[order], tri_idx[order], hits[order]
        rank = np.arange(len(ray_idx)) - np.searchsorted(ray_idx, ray_idx)
        exits = rank % 2 == 0
        candidates = []
        for hit, k, tri in zip(hits[exits], ray_idx[exits], tri_idx[exits], strict=True):
            p1_o, a_o = pts[k], dirs[k]
            width = float(np.linalg.norm(hit - p1_o))
            opening = width + 2 * CLEARANCE
            if width < 0.004 or opening > cfg.gripper_max_opening:
                continue
            ang1 = np.arccos(np.clip(np.dot(-normals[k], a_o), -1, 1))
            ang2 = np.arccos(np.clip(np.dot(mesh.face_normals[tri], a_o), -1, 1))
            if ang2 > half:
                continue
            p1, p2 = rot @ p1_o + pos, rot @ hit + pos
            a = rot @ a_o
            tilt = np.arcsin(np.clip(abs(np.dot(a, forward)), 0, 1))
            if tilt > MAX_TILT:
                continue
            quality = float((1 - max(ang1, ang2) / half) * np.cos(tilt))
            candidates.append((quality, p1, p2, width, opening))
        candidates.sort(key=lambda c: -c[0])
        kept: list[Grasp] = []
        for quality, p1, p2, width, opening in candidates:
            g = _to_image_grasp(cfg, cam, depth, instance_mask, inst.instance_id, quality, p1, p2, width, opening)
            if g is None or any(_near(g.rect, k.rect) for k in kept):
                continue
            kept.append(g)
            if len(kept) >= cfg.grasps_max:
                break
        out += kept
    return out


def _near(a: GraspRect, b: GraspRect) -> bool:
    return np.hypot(a.x - b.x, a.y - b.y) < 4.0 and abs(wrap_angle(a.angle - b.angle)) < np.deg2rad(15)


def _to_image_grasp(cfg, cam: Camera, depth, instance_mask, iid, quality, p1, p2, width, opening) -> Grasp | None:
    forward = cam.world_from_camera[:3, 2]
    centre = (p1 + p2) / 2
    axis = p2 - p1
    axis -= np.dot(axis, forward) * forward  # closing axis in the plane facing the camera
    axis /= np.linalg.norm(axis)
    jaw_dir = np.cross(forward, axis)
    px, dep = cam.project(centre[None])
    (cx, cy), dc = px[0], float(dep[0])
    h, w = instance_mask.shape
    xi, yi = round(cx), round(cy)
    if not (0 <= xi < w and 0 <= yi < h) or instance_mask[yi, xi] != iid:
        return None
    tip = dc + cfg.finger_depth / 2
    for side in (-1, 1):
        fc = centre + side * axis * (opening / 2 + cfg.finger_thickness / 2)
        corners = _rectangle(fc, axis * cfg.finger_thickness / 2, jaw_dir * cfg.finger_width / 2)
        if not _footprint_clear(cam, depth, corners, tip):
            return None
    # The palm side: between the jaws nothing may stand higher than finger_reach above the contacts,
    # or the gripper's linkage hits it before the pads reach the contacts.
    palm = _rectangle(centre, axis * opening / 2, jaw_dir * cfg.finger_width / 2)
    if not _footprint_clear(cam, depth, palm, dc - cfg.finger_reach):
        return None
    ends, _ = cam.project(np.stack([centre - axis * opening / 2, centre + axis * opening / 2]))
    d = ends[1] - ends[0]
    f = cam.K[0, 0]
    rect = GraspRect(
        float(cx), float(cy), wrap_angle(np.arctan2(d[1], d[0])), float(np.hypot(*d)), float(f * cfg.finger_width / dc)
    )
    return Grasp(
        iid,
        rect,
        quality,
        (tuple(map(float, p1)), tuple(map(float, p2))),
        tuple(map(float, centre)),
        width,
        opening,
        float(dc),
    )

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
   ``finger_reach`` above the contacts (the 2F-85's linkage sits there: no mid-height grasps of a tall can).
   Where the fingertips would reach into the table (contacts less than ``finger_depth / 2`` above it: a
   ring or a phone lying flat), the grasp is raised along the approach until they stop
   ``TABLE_CLEARANCE`` above it, as every executor here raises it (``assets.robots.clear_of_table``),
   provided ``MIN_PAD_BELOW`` of the pads still reaches below the contacts;
5. keep visible ones: the grasp centre falls on the instance's visible mask;
6. project to an image rectangle, score by the friction-cone margin, drop near-duplicates.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import cv2
import numpy as np
import trimesh
from trimesh.ray.ray_pyembree import RayMeshIntersector  # Embree (embreex): 20x trimesh's own

import assets
from assets.robots import TABLE_CLEARANCE  # fingertips stop there, as clear_of_table has them
from graspkit.camera import Camera
from graspkit.formats.grasp import ANGLE_DECIMALS, METRE_DECIMALS, GraspRect, rounded, wrap_angle
from scenegen.config import SceneConfig
from scenegen.layout import Layout, quat_to_matrix

CLEARANCE = 0.005  # metres between each finger and the surface before closing
MIN_PAD_BELOW = 0.002  # a grasp raised off the table keeps at least this much pad below its contacts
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
        """The grasp as plain JSON: rectangle (pixels), quality, depth and 3-D contacts (world frame, metres)."""
        return {
            "instance_id": self.instance_id,
            "rect": self.rect.to_json(),
            "quality": round(self.quality, ANGLE_DECIMALS),
            "contacts_world": rounded(self.contacts, METRE_DECIMALS),
            "centre_world": rounded(self.centre, METRE_DECIMALS),
            "width_m": round(self.width, METRE_DECIMALS),
            "opening_m": round(self.opening, METRE_DECIMALS),
            "depth_m": round(self.depth, METRE_DECIMALS),
            "kind": self.kind,
        }


@functools.lru_cache(maxsize=8)
def _object_mesh(name: str) -> tuple[trimesh.Trimesh, RayMeshIntersector]:
    """The watertight mesh in its object frame and its Embree ray caster, built once per process."""
    mesh = assets.watertight_mesh(name)
    return mesh, RayMeshIntersector(mesh)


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


def _footprints_clear(depth: np.ndarray, px: np.ndarray, tip_depth: np.ndarray) -> np.ndarray:
    """Is every pixel of each footprint, with projected corners ``px`` (n, 4, 2), at least ``tip_depth`` (n,)
    deep? -> (n,) bool. A footprint reaching outside the image is not clear; one whose whole bounding box
    is clear needs no polygon."""
    h, w = depth.shape
    lo, hi = px.min(axis=1), px.max(axis=1)
    ok = (lo[:, 0] >= 0) & (lo[:, 1] >= 0) & (hi[:, 0] <= w - 1) & (hi[:, 1] <= h - 1)
    out = np.zeros(len(px), bool)
    k = np.flatnonzero(ok)
    x0, y0 = np.floor(lo[k]).astype(int).T
    x1, y1 = np.ceil(hi[k]).astype(int).T
    corners = np.round(px[k] - np.stack([x0, y0], axis=1)[:, None]).astype(np.int32)
    for j, i in enumerate(k):
        box = depth[y0[j] : y1[j] + 1, x0[j] : x1[j] + 1]
        if box.min() >= tip_depth[i]:  # the whole bounding box is clear, so the polygon inside it is
            out[i] = True
            continue
        patch = np.zeros(box.shape, np.uint8)
        cv2.fillConvexPoly(patch, corners[j], 1)
        region = box[patch.astype(bool)]
        out[i] = bool(region.size) and float(region.min()) >= tip_depth[i]
    return out


def _angle(u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Angles (radians) between rows of unit vectors: atan2(|u x v|, u.v), which arccos(u.v) is not, is
    well conditioned near 0, where a last-bit change of u.v would move arccos by 1e-8."""
    return np.arctan2(np.linalg.norm(np.cross(u, v), axis=1), np.einsum("ij,ij->i", u, v))


def _antipodal(cfg: SceneConfig, mesh: trimesh.Trimesh, caster, rng: np.random.Generator):
    """Antipodal pairs on ``mesh`` (object frame): (p1 (N, 3), p2 (N, 3), a (N, 3) closing direction,
    ang1 (N,), ang2 (N,)), the angles between a and each contact's friction-cone axis (radians)."""
    half = float(np.arctan(cfg.friction_coef))
    pts, faces = trimesh.sample.sample_surface(mesh, cfg.grasp_candidates, seed=int(rng.integers(2**31)))
    normals = mesh.face_normals[faces]
    dirs = _cone_directions(normals, 0.8 * half, rng)
    hits, ray_idx, tri_idx = caster.intersects_location(pts + 1e-5 * dirs, dirs, multiple_hits=True)
    # Where the ray leaves the material: its 1st, 3rd, 5th... hit. Hollow objects (the cup) then get
    # grasps across the whole body (through the cavity), not only across their wall.
    dist = np.einsum("ij,ij->i", hits - pts[ray_idx], dirs[ray_idx])
    order = np.lexsort((dist, ray_idx))
    ray_idx, tri_idx, hits = ray_idx[order], tri_idx[order], hits[order]
    rank = np.arange(len(ray_idx)) - np.searchsorted(ray_idx, ray_idx)
    keep = rank % 2 == 0
    k, hit, tri = ray_idx[keep], hits[keep], tri_idx[keep]
    p1, a = pts[k], dirs[k]
    width = np.linalg.norm(hit - p1, axis=1)
    ang1, ang2 = _angle(-normals[k], a), _angle(mesh.face_normals[tri], a)
    ok = (width >= 0.004) & (width + 2 * CLEARANCE <= cfg.gripper_max_opening) & (ang2 <= half)
    return p1[ok], hit[ok], a[ok], ang1[ok], ang2[ok]


def sample_grasps(
    cfg: SceneConfig, layout: Layout, depth: np.ndarray, instance_mask: np.ndarray, rng: np.random.Generator
) -> list[Grasp]:
    """All kept grasps of all instances, each instance's sorted by quality (highest first)."""
    cam = layout.camera
    forward = cam.world_from_camera[:3, 2]
    half = float(np.arctan(cfg.friction_coef))
    out: list[Grasp] = []
    for inst in layout.instances:
        mesh, caster = _object_mesh(inst.name)
        rot, pos = quat_to_matrix(inst.quat), np.asarray(inst.pos)
        p1_o, p2_o, a_o, ang1, ang2 = _antipodal(cfg, mesh, caster, rng)
        a = a_o @ rot.T
        tilt = np.arcsin(np.clip(np.abs(a @ forward), 0, 1))
        planar = tilt <= MAX_TILT
        quality = (1 - np.maximum(ang1, ang2)[planar] / half) * np.cos(tilt[planar])
        p1, p2 = p1_o[planar] @ rot.T + pos, p2_o[planar] @ rot.T + pos
        order = np.argsort(-quality, kind="stable")
        out += _image_grasps(cfg, cam, depth, instance_mask, inst.instance_id, quality[order], p1[order], p2[order])
    return out


def _image_grasps(cfg: SceneConfig, cam: Camera, depth, instance_mask, iid: int, quality, p1, p2) -> list[Grasp]:
    """The kept image grasps of one instance from its candidates (N,), (N, 3), (N, 3) in quality order:
    centre on the instance's visible mask, fingers and palm clear in the depth image, no near-duplicate."""
    n = len(quality)
    if n == 0:
        return []
    forward = cam.world_from_camera[:3, 2]
    width = np.linalg.norm(p2 - p1, axis=1)
    opening = width + 2 * CLEARANCE
    centre = (p1 + p2) / 2
    axis = p2 - p1
    axis -= (axis @ forward)[:, None] * forward  # closing axis in the plane facing the camera
    axis /= np.linalg.norm(axis, axis=1, keepdims=True)
    jaw = np.cross(forward, axis)
    # Every point projected at once: centre, the two jaw ends, and the corners of both fingers and the palm.
    t, fw = cfg.finger_thickness, cfg.finger_width
    half_o = (opening / 2)[:, None] * axis
    pts = [centre, centre - half_o, centre + half_o]
    for side in (-1, 1):
        pts += list(_rectangle(centre + side * (half_o + axis * t / 2), axis * t / 2, jaw * fw / 2))
    pts += list(_rectangle(centre, half_o, jaw * fw / 2))
    px, dep = cam.project(np.concatenate(pts))
    px, dep = px.reshape(len(pts), n, 2), dep.reshape(len(pts), n)
    h, w = instance_mask.shape
    xi, yi = np.round(px[0, :, 0]).astype(int), np.round(px[0, :, 1]).astype(int)
    inside = (xi >= 0) & (xi < w) & (yi >= 0) & (yi < h)
    visible = np.zeros(n, bool)
    visible[inside] = instance_mask[yi[inside], xi[inside]] == iid
    d = px[2] - px[1]
    angle = np.arctan2(d[:, 1], d[:, 0])
    length = np.hypot(d[:, 0], d[:, 1])
    f = cam.K[0, 0]
    kept: list[int] = []
    kx, ky, ka = np.empty(cfg.grasps_max), np.empty(cfg.grasps_max), np.empty(cfg.grasps_max)
    # The footprints of every visible candidate at once (what a candidate's own check would say):
    # both fingers free down to the fingertips, and between the jaws nothing higher than finger_reach
    # above the contacts, or the gripper's linkage hits it before the pads reach the contacts.
    # Fingertips that would reach into the table: the grasp raised along the approach (as executed) by
    # ``lift`` metres, which moves the tips and the linkage back by as much in depth.
    lift = _table_lift(cfg, forward, centre, axis, jaw, opening)
    visible &= lift <= cfg.finger_depth / 2 - MIN_PAD_BELOW
    cand = np.flatnonzero(visible)
    tip = dep[0, cand] + cfg.finger_depth / 2 - lift[cand]
    clear = _footprints_clear(depth, px[3:7, cand].transpose(1, 0, 2), tip)
    other = np.flatnonzero(clear)
    clear[other] = _footprints_clear(depth, px[7:11, cand[other]].transpose(1, 0, 2), tip[other])
    palm = np.flatnonzero(clear)
    clear[palm] = _footprints_clear(
        depth, px[11:15, cand[palm]].transpose(1, 0, 2), dep[0, cand[palm]] - cfg.finger_reach - lift[cand[palm]]
    )
    for k in cand[clear]:
        cx, cy, ang = px[0, k, 0], px[0, k, 1], wrap_angle(float(angle[k]))
        m = len(kept)
        if m and np.any((np.hypot(kx[:m] - cx, ky[:m] - cy) < 4.0) & (np.abs(_wrap(ka[:m] - ang)) < np.deg2rad(15))):
            continue  # a near-duplicate of a better grasp
        kx[m], ky[m], ka[m] = cx, cy, ang
        kept.append(k)
        if len(kept) >= cfg.grasps_max:
            break
    return [
        Grasp(
            iid,
            GraspRect(
                float(px[0, k, 0]), float(px[0, k, 1]), float(ka[j]), float(length[k]), float(f * fw / dep[0, k])
            ),
            float(quality[k]),
            (tuple(map(float, p1[k])), tuple(map(float, p2[k]))),
            tuple(map(float, centre[k])),
            float(width[k]),
            float(opening[k]),
            float(dep[0, k]),
        )
        for j, k in enumerate(kept)
    ]


def _table_lift(cfg: SceneConfig, forward, centre, axis, jaw, opening) -> np.ndarray:
    """(n,) metres each grasp must move back along the approach ``forward`` (3,) so that the lowest corner of
    its fingertips (``finger_depth / 2`` below the contacts, the fingers ``finger_thickness`` outside the
    opening and ``finger_width`` across) stays ``TABLE_CLEARANCE`` above the table; 0 where it already does."""
    if forward[2] >= 0:  # a camera looking up or level: moving back never raises the tips
        return np.zeros(len(centre))
    half_span = opening / 2 + cfg.finger_thickness
    lowest = (
        centre[:, 2]
        + forward[2] * cfg.finger_depth / 2
        - np.abs(axis[:, 2]) * half_span
        - np.abs(jaw[:, 2]) * cfg.finger_width / 2
    )
    return np.maximum(cfg.table_height + TABLE_CLEARANCE - lowest, 0.0) / -forward[2]


def _wrap(angle: np.ndarray) -> np.ndarray:
    """Angles (radians) wrapped to [-pi/2, pi/2), as wrap_angle does one: a rectangle's direction."""
    return (angle + np.pi / 2) % np.pi - np.pi / 2


def no_grasp_reason(name: str, cfg: SceneConfig | None = None, quat: tuple | None = None) -> str:
    """Why an object may have no grasp label, from its size and the gripper's (one clause): a scene whose
    target has none gives a planner nothing right to find, and a benchmark of it 0% for the object's sake,
    not the planner's. ``quat`` (w, x, y, z): its pose in a scene (sizes as it lies there); else any pose it
    may land in. ``cfg``: the scene's settings (default: SceneConfig's gripper)."""
    cfg = SceneConfig if cfg is None else cfg  # the class holds the defaults
    ext = 1000 * np.asarray(assets.info(name).extents, float)
    opening = 1000 * cfg.gripper_max_opening
    fits = opening - 2000 * CLEARANCE  # the widest span the fingers close on
    if quat is None:
        size = f"{name} is {ext[0]:.0f} x {ext[1]:.0f} x {ext[2]:.0f} mm"
        a, b, _ = np.sort(ext)
        if a > fits:
            return (
                f"{size} and the 2F-85 opens {opening:.0f} mm: too wide to grasp from above whichever side it lies on"
            )
        if b > fits:
            return (
                f"{size} and the 2F-85 opens {opening:.0f} mm: only its {a:.0f} mm side fits between the fingers, "
                "and only where that side lies level"
            )
    else:
        up = int(np.argmax(np.abs(quat_to_matrix(quat)[2])))  # the side of its box that stands upright
        (x, y), z = np.delete(ext, up), ext[up]
        size = f"{name} lies {x:.0f} x {y:.0f} mm wide and {z:.0f} mm tall"
        if min(x, y) > fits:
            return f"{size} and the 2F-85 opens {opening:.0f} mm: too wide to grasp from above as it lies"
    return (
        f"{size}; no sampled pair of contacts had both fingers clear down to {1000 * cfg.finger_depth / 2:.0f} mm "
        f"below them, or to {1000 * TABLE_CLEARANCE:.0f} mm above the table with "
        f"{1000 * MIN_PAD_BELOW:.0f} mm of pad below the contacts (other objects or the object itself in the way, "
        "or too flat to grasp from this side)"
    )

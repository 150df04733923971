"""A texture atlas for the reconstructed mesh, baked from the photos.

1. **UV atlas**: xatlas charts the mesh (vertices split along the seams).
2. **Texels -> surface**: each atlas triangle is rasterised (OpenCV) into a triangle-id image; a texel's
   barycentric coordinates give its surface point and the face normal its direction.
3. **Colour**: every photo that sees a texel's point (the point is in front of the camera, in the image,
   faces it, and is not hidden: its depth matches the mesh's depth along that pixel, ray-cast with Open3D)
   adds its colour (bilinear), weighted by the squared cosine between the normal and the viewing ray, so
   grazing views count little. Texels no photo sees (the capped bottom) take the colour of the nearest
   seen texel of the atlas, and the gutters between charts are filled the same way so that filtering
   does not bleed black.

Frames: world = board frame, metres; poses world_from_camera (4, 4), OpenCV camera frame; UV (u, v) in
[0, 1] with v up (OBJ); atlas pixels (x, y) with y down.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import cv2
import numpy as np

from reconstruct.dense import project_points
from reconstruct.photos import read_photo

if TYPE_CHECKING:
    import trimesh


@dataclass(frozen=True)
class TextureConfig:
    size: int = 1024  # atlas pixels a side
    depth_tolerance: float = 0.003  # metres between a point and the mesh surface seen along its pixel
    min_cosine: float = 0.2  # faces seen more obliquely than this (cos of the angle) do not count
    padding: int = 2  # atlas pixels between charts


@dataclass
class TexturedMesh:
    vertices: np.ndarray  # (V', 3) float, world metres (seam vertices duplicated)
    faces: np.ndarray  # (F, 3) int
    uv: np.ndarray  # (V', 2) float in [0, 1], v up
    texture: np.ndarray  # (size, size, 3) uint8 RGB
    seen_fraction: float  # of the atlas texels inside charts, those some photo saw


def bake_texture(  # noqa: PLR0915 (one bake: atlas, visibility, weights, fill; splitting it would pass the texel state around)
    mesh: trimesh.Trimesh,
    images: Path,
    K: np.ndarray,
    radial: float,
    poses: dict[str, np.ndarray],
    cfg: TextureConfig = TextureConfig(),
    more: list[tuple[Path, np.ndarray, float, dict[str, np.ndarray]]] = (),
) -> TexturedMesh:
    """Atlas and texture of the trimesh ``mesh`` from the photos in ``images`` (names as in ``poses``);
    ``more``: further photo sets as (images, K, radial, poses), poses in the mesh's frame."""
    import open3d as o3d
    import xatlas

    atlas = xatlas.Atlas()
    atlas.add_mesh(np.asarray(mesh.vertices, np.float32), np.asarray(mesh.faces, np.uint32))
    atlas.generate(pack_options=_pack_options(xatlas, cfg))
    vmap, faces, uv = atlas[0]
    verts = np.asarray(mesh.vertices, float)[vmap]
    faces = faces.astype(np.int64)
    n = cfg.size
    # Triangle ids in the atlas (y down: row = (1 - v) * n).
    tri_id = np.full((n, n), -1, np.int32)
    px = np.stack([uv[:, 0] * n - 0.5, (1.0 - uv[:, 1]) * n - 0.5], axis=-1)
    for k, f in enumerate(faces):
        cv2.fillConvexPoly(tri_id, np.round(px[f] * 16).astype(np.int32), int(k), lineType=cv2.LINE_8, shift=4)
    ys, xs = np.nonzero(tri_id >= 0)
    tid = tri_id[ys, xs]
    a, b, c = px[faces[tid, 0]], px[faces[tid, 1]], px[faces[tid, 2]]
    p = np.stack([xs, ys], axis=-1).astype(float)
    v0, v1, v2 = b - a, c - a, p - a
    den = v0[:, 0] * v1[:, 1] - v1[:, 0] * v0[:, 1]
    den = np.where(np.abs(den) < 1e-12, 1e-12, den)
    w1 = (v2[:, 0] * v1[:, 1] - v1[:, 0] * v2[:, 1]) / den
    w2 = (v0[:, 0] * v2[:, 1] - v2[:, 0] * v0[:, 1]) / den
    bary = np.clip(np.stack([1 - w1 - w2, w1, w2], axis=-1), 0.0, 1.0)
    bary /= bary.sum(axis=1, keepdims=True)
    points = np.einsum("nk,nkd->nd", bary, verts[faces[tid]])
    fn = np.cross(verts[faces[:, 1]] - verts[faces[:, 0]], verts[faces[:, 2]] - verts[faces[:, 0]])
    fn /= np.maximum(np.linalg.norm(fn, axis=1, keepdims=True), 1e-12)
    normals = fn[tid]

    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(o3d.t.geometry.TriangleMesh.from_legacy(_legacy(mesh)))
    acc = np.zeros((len(points), 3))
    weight = np.zeros(len(points))
    views = [
        (Path(folder), intrinsics, np.array([k, 0.0, 0.0, 0.0, 0.0]), name, pose)
        for folder, intrinsics, k, set_poses in [(images, K, radial, poses), *more]
        for name, pose in sorted(set_poses.items())
    ]
    for folder, cam_K, dist, name, world_from_cam in views:
        img = read_photo(folder / name)
        h, w = img.shape[:2]
        centre = world_from_cam[:3, 3]
        ray = points - centre
        depth = np.linalg.norm(ray, axis=1)
        ray /= depth[:, None]
        cos = -(ray * normals).sum(axis=1)
        cand = np.flatnonzero(cos > cfg.min_cosine)
        if len(cand) == 0:
            continue
        uvp = project_points(points[cand], cam_K, dist, world_from_cam)  # NaN behind the camera: not inside
        inside = (uvp[:, 0] >= 0) & (uvp[:, 0] <= w - 1) & (uvp[:, 1] >= 0) & (uvp[:, 1] <= h - 1)
        cand, uvp = cand[inside], uvp[inside]
        # Visible when the first surface along the ray from the camera is the point itself.
        rays = np.concatenate([np.repeat(centre[None], len(cand), 0), ray[cand]], axis=1).astype(np.float32)
        hit = scene.cast_rays(o3d.core.Tensor(rays))["t_hit"].numpy()
        vis = np.abs(hit - depth[cand]) < cfg.depth_tolerance
        cand, uvp = cand[vis], uvp[vis].astype(np.float32)
        col = _bilinear(img, uvp)[:, ::-1]
        wgt = cos[cand] ** 2
        acc[cand] += col * wgt[:, None]
        weight[cand] += wgt
    seen = weight > 0
    texture = np.zeros((n, n, 3), np.uint8)
    known = np.zeros((n, n), bool)
    texture[ys[seen], xs[seen]] = np.clip(acc[seen] / weight[seen, None], 0, 255).round().astype(np.uint8)
    known[ys[seen], xs[seen]] = True
    texture = _fill_from_nearest(texture, known)
    return TexturedMesh(verts, faces, uv.astype(float), texture, float(seen.mean()) if len(seen) else 0.0)


def _bilinear(img: np.ndarray, xy: np.ndarray) -> np.ndarray:
    """(N, C) float samples of (H, W, C) ``img`` at (N, 2) pixel coordinates (x, y) inside it."""
    h, w = img.shape[:2]
    x0 = np.clip(np.floor(xy[:, 0]).astype(int), 0, w - 2)
    y0 = np.clip(np.floor(xy[:, 1]).astype(int), 0, h - 2)
    fx, fy = (xy[:, 0] - x0)[:, None], (xy[:, 1] - y0)[:, None]
    im = img.astype(float)
    top = im[y0, x0] * (1 - fx) + im[y0, x0 + 1] * fx
    bottom = im[y0 + 1, x0] * (1 - fx) + im[y0 + 1, x0 + 1] * fx
    return top * (1 - fy) + bottom * fy


def _fill_from_nearest(texture: np.ndarray, known: np.ndarray) -> np.ndarray:
    """Every unknown pixel takes the colour of the nearest known one (OpenCV's distance transform labels)."""
    if not known.any():
        return texture
    _, labels = cv2.distanceTransformWithLabels(
        (~known).astype(np.uint8), cv2.DIST_L2, 5, labelType=cv2.DIST_LABEL_PIXEL
    )
    ky, kx = np.nonzero(known)
    # labels number the zero pixels (the known ones) in row-major scan order, from 1
    lut = np.zeros((labels.max() + 1, 3), np.uint8)
    order = np.argsort(labels[ky, kx])
    lut[labels[ky, kx][order]] = texture[ky[order], kx[order]]
    return lut[labels]


def _pack_options(xatlas, cfg: TextureConfig):
    opts = xatlas.PackOptions()
    opts.resolution = cfg.size
    opts.padding = cfg.padding
    opts.bilinear = True
    return opts


def _legacy(mesh):
    import open3d as o3d

    return o3d.geometry.TriangleMesh(
        o3d.utility.Vector3dVector(np.asarray(mesh.vertices, float)),
        o3d.utility.Vector3iVector(np.asarray(mesh.faces, np.int32)),
    )

"""Clean a fused surface into a watertight object mesh standing on the board plane.

Steps: keep the largest connected component; screened Poisson reconstruction (Open3D) from its
vertices and normals, which closes holes, including the bottom the board hid (optionally dropping
low-density Poisson vertices, surface invented far from any data: off by default, as it opens holes);
cut at the board plane z = 0 and cap the cut, so the object stands flat; decimate to ``target_faces``;
check watertightness with trimesh.

Frame: world, metres, board on z = 0 (the object frame of an asset: origin at the footprint centre).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from graspkit.errors import UserError

if TYPE_CHECKING:
    import trimesh


@dataclass(frozen=True)
class CleanConfig:
    poisson_depth: int = 8
    density_quantile: float = 0.0  # Poisson vertices below this density quantile are removed (0: none; >0 opens holes)
    target_faces: int = 8000
    min_faces: int = 200


def largest_part(fused: trimesh.Trimesh, cfg: CleanConfig = CleanConfig()) -> trimesh.Trimesh:
    """The largest connected component of the fused surface; refuses one of fewer than ``min_faces`` faces."""
    if len(fused.faces) < cfg.min_faces:
        raise UserError(f"the fused surface has only {len(fused.faces)} faces: too little of the object was seen")
    return max(fused.split(only_watertight=False), key=lambda m: len(m.faces))


def object_part(fused: trimesh.Trimesh, cfg: CleanConfig = CleanConfig(), join: float = 0.005) -> trimesh.Trimesh:
    """The largest connected component of the fused surface and every other of at least ``min_faces``
    faces that comes within ``join`` metres of those kept (trimesh.Trimesh). Stereo on a plain band
    splits one object into parts: on the cola capture the can's lid (7,300 faces) came apart from its body
    (13,400) one run in two, and the largest part alone then lacked the top 20 mm (hull F@2mm 0.91 -> 0.76)."""
    import trimesh
    from scipy.spatial import cKDTree

    parts = sorted(fused.split(only_watertight=False), key=lambda m: -len(m.faces))
    if not parts or len(parts[0].faces) < cfg.min_faces:
        raise UserError(f"the fused surface has only {len(fused.faces)} faces: too little of the object was seen")
    kept, rest = [parts[0]], [p for p in parts[1:] if len(p.faces) >= cfg.min_faces]
    grew = True
    while grew and rest:
        tree = cKDTree(np.concatenate([np.asarray(k.vertices) for k in kept]))
        near = [p for p in rest if np.isfinite(tree.query(np.asarray(p.vertices), distance_upper_bound=join)[0]).any()]
        grew = bool(near)
        kept += near
        rest = [p for p in rest if not any(p is n for n in near)]
    return trimesh.util.concatenate(kept) if len(kept) > 1 else kept[0]


def clean_mesh(fused: trimesh.Trimesh, cfg: CleanConfig = CleanConfig()) -> trimesh.Trimesh:
    """trimesh.Trimesh (fused, open) -> watertight trimesh.Trimesh standing on z = 0."""
    import open3d as o3d
    import trimesh

    big = largest_part(fused, cfg)
    o3m = o3d.geometry.TriangleMesh(o3d.utility.Vector3dVector(big.vertices), o3d.utility.Vector3iVector(big.faces))
    o3m.compute_vertex_normals()
    pcd = o3d.geometry.PointCloud(o3m.vertices)
    pcd.normals = o3m.vertex_normals
    # Poisson's grid is a cube of `scale` x the points' largest extent about their box centre; it must reach
    # below the board (z = 0) or the surface is clipped open above it and the cut cannot close it (seen on a
    # cola capture whose fused points started 8 mm up: the default 1.1 cube ended 2.5 mm up).
    lo, hi = big.bounds
    scale = max(1.1, 2.0 * ((lo[2] + hi[2]) / 2 + 0.003) / float((hi - lo).max()))
    # One thread: multi-threaded Poisson is not bit-stable, and a run-to-run difference decided whether the
    # surface closed on a test capture.
    poisson, density = o3d.geometry.TriangleMesh.create_from_point_cloud_poisson(
        pcd, depth=cfg.poisson_depth, scale=scale, n_threads=1
    )
    density = np.asarray(density)
    if cfg.density_quantile > 0:
        poisson.remove_vertices_by_mask(density < np.quantile(density, cfg.density_quantile))
    mesh = trimesh.Trimesh(np.asarray(poisson.vertices), np.asarray(poisson.triangles), process=True)
    mesh = max(mesh.split(only_watertight=False), key=lambda m: len(m.faces))
    mesh = mesh.slice_plane([0.0, 0.0, 0.0], [0.0, 0.0, 1.0], cap=True)  # stand on the board, bottom closed
    return finish(mesh, cfg)


def finish(mesh: trimesh.Trimesh, cfg: CleanConfig = CleanConfig()) -> trimesh.Trimesh:
    """Decimate to ``target_faces``, close small holes, orient the faces; refuse a mesh that is not watertight."""
    import open3d as o3d
    import trimesh

    if len(mesh.faces) > cfg.target_faces:
        o3m = o3d.geometry.TriangleMesh(
            o3d.utility.Vector3dVector(mesh.vertices), o3d.utility.Vector3iVector(mesh.faces)
        )
        o3m = o3m.simplify_quadric_decimation(cfg.target_faces)
        mesh = trimesh.Trimesh(np.asarray(o3m.vertices), np.asarray(o3m.triangles), process=True)
    trimesh.repair.fill_holes(mesh)
    trimesh.repair.fix_normals(mesh)
    if not mesh.is_watertight:
        raise UserError("the cleaned mesh is not watertight; capture more views around and above the object")
    return mesh

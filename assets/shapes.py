"""Procedural reference meshes of the paper's five objects, in metres, object frame z up.

Every object's frame has its origin at the centre of its footprint on the support plane (z = 0 is the
bottom), so a body placed at height h rests on a surface at height h.

Each builder returns a :class:`ObjectGeometry`: one watertight mesh (for mass, inertia, the convex
decomposition and as the reconstruction reference) and the visual parts, which carry UV coordinates
(seams duplicated, so they are not watertight) for the object's texture.
"""

from __future__ import annotations

from dataclasses import dataclass

import manifold3d
import numpy as np
import trimesh


@dataclass(frozen=True)
class VisualPart:
    """A textured visual mesh. ``uv``: (V, 2) in [0, 1], v = 0 at the bottom row of the texture."""

    name: str
    vertices: np.ndarray  # (V, 3) float, metres, object frame
    faces: np.ndarray  # (F, 3) int, counter-clockwise seen from outside
    uv: np.ndarray  # (V, 2) float


@dataclass(frozen=True)
class ObjectGeometry:
    watertight: trimesh.Trimesh
    parts: tuple[VisualPart, ...]


def revolve(profile: np.ndarray, segments: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Surface of revolution about z of a closed meridian ``profile``: (N, 2) of (r, z), metres.

    The profile must start and end on the axis (r = 0); rows with r = 0 become poles. Returns
    (vertices (V, 3), faces (F, 3), uv (V, 2)) with a duplicated seam column so u runs 0..1 and v is the
    normalised arc length along the profile. Faces wind outward when the profile runs bottom to top
    on the outside (counter-clockwise in the (r, z) half-plane).
    """
    profile = np.asarray(profile, dtype=float)
    if profile[0, 0] != 0 or profile[-1, 0] != 0:
        raise ValueError("profile must start and end on the axis (r = 0)")
    n = len(profile)
    theta = np.linspace(0.0, 2 * np.pi, segments + 1)
    r, z = profile[:, 0], profile[:, 1]
    verts = np.stack(
        [
            (r[:, None] * np.cos(theta)[None, :]).ravel(),
            (r[:, None] * np.sin(theta)[None, :]).ravel(),
            np.repeat(z, segments + 1),
        ],
        axis=1,
    )
    arc = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(profile, axis=0), axis=1))])
    u, v = np.meshgrid(theta / (2 * np.pi), arc / arc[-1])
    uv = np.stack([u.ravel(), v.ravel()], axis=1)
    faces = []
    cols = segments + 1
    for i in range(n - 1):
        for j in range(segments):
            a, b = i * cols + j, i * cols + j + 1
            c, d = (i + 1) * cols + j + 1, (i + 1) * cols + j
            if r[i] > 0:
                faces.append((a, b, c))
            if r[i + 1] > 0:
                faces.append((a, c, d))
    return verts, np.asarray(faces, dtype=np.int64), uv


def box_uv(mesh: trimesh.Trimesh, scale: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per-face planar projection UVs (each face projected along its dominant normal axis).

    Vertices are unmerged so each face gets its own UVs; ``scale`` metres of surface span the texture
    once (the texture must tile: UVs may exceed 1 and MuJoCo repeats textures). Returns (vertices, faces, uv).
    """
    tri = mesh.triangles  # (F, 3, 3)
    axis = np.abs(mesh.face_normals).argmax(axis=1)
    keep = np.array([[1, 2], [0, 2], [0, 1]])[axis]  # drop the dominant axis
    uv = np.take_along_axis(tri, keep[:, None, :].repeat(3, axis=1), axis=2) / scale  # (F, 3, 2)
    uv = uv - np.floor(uv.min(axis=1, keepdims=True))  # each face starts in the first tile; textures repeat
    verts = tri.reshape(-1, 3)
    faces = np.arange(len(verts)).reshape(-1, 3)
    return verts, faces, uv.reshape(-1, 2)


def _watertight(vertices: np.ndarray, faces: np.ndarray) -> trimesh.Trimesh:
    mesh = trimesh.Trimesh(vertices, faces, process=True)  # merges the seam and the pole vertices
    mesh.update_faces(mesh.nondegenerate_faces())
    mesh.remove_unreferenced_vertices()
    trimesh.repair.fix_normals(mesh)
    if not mesh.is_watertight or mesh.volume <= 0:
        raise RuntimeError("generated mesh is not watertight")
    return mesh


def _from_manifold(m: manifold3d.Manifold) -> trimesh.Trimesh:
    mesh = m.to_mesh()
    out = trimesh.Trimesh(np.asarray(mesh.vert_properties)[:, :3], np.asarray(mesh.tri_verts), process=True)
    trimesh.repair.fix_normals(out)
    return out


def _to_manifold(mesh: trimesh.Trimesh) -> manifold3d.Manifold:
    return manifold3d.Manifold(
        manifold3d.Mesh(
            vert_properties=np.asarray(mesh.vertices, np.float32), tri_verts=np.asarray(mesh.faces, np.uint32)
        )
    )


def _revolved_object(name: str, profile: np.ndarray, segments: int) -> ObjectGeometry:
    verts, faces, uv = revolve(profile, segments)
    return ObjectGeometry(_watertight(verts, faces), (VisualPart(name, verts, faces, uv),))


def cola_can(diameter: float = 0.066, height: float = 0.122, segments: int = 96) -> ObjectGeometry:
    """A 330 ml drinks can: straight wall, necked top with a recessed lid, domed-in base ring."""
    r = diameter / 2
    prof = [
        (0.0, 0.004),
        (r * 0.55, 0.004),
        (r * 0.75, 0.0),
        (r * 0.92, 0.0),
        (r, 0.008),
    ]
    prof += [(r, z) for z in np.linspace(0.012, height - 0.014, 24)]
    prof += [
        (r * 0.96, height - 0.009),
        (r * 0.85, height - 0.003),
        (r * 0.84, height),
        (r * 0.80, height),
        (r * 0.78, height - 0.004),
        (0.0, height - 0.004),
    ]
    return _revolved_object("cola", np.asarray(prof), segments)


def apple(diameter: float = 0.068, height: float = 0.076, segments: int = 64) -> ObjectGeometry:
    """An apple: a squashed sphere, wider above the middle, with dimples at the stem and calyx."""
    t = np.linspace(0.0, np.pi, 48)  # polar angle from the bottom
    r = 0.5 * diameter * np.sin(t) * (1.0 + 0.06 * np.sin(t - 0.4))
    z = 0.5 * height * (1.0 - np.cos(t))
    z = z + 0.008 * np.exp(-((t / 0.30) ** 2))  # calyx dimple
    z = z - 0.012 * np.exp(-(((np.pi - t) / 0.30) ** 2))  # stem dimple
    z = z - z.min()
    r[0] = r[-1] = 0.0
    return _revolved_object("apple", np.stack([r, z], axis=1), segments)


def pear(diameter: float = 0.068, height: float = 0.100, segments: int = 64) -> ObjectGeometry:
    """A pear: a wide bulb below and a narrow neck above, with a flattened base so it stands."""
    s = np.linspace(0.0, 1.0, 60)  # normalised height
    bulb = 0.5 * diameter * np.sqrt(np.clip(1 - ((s - 0.33) / 0.36) ** 2, 0, None))
    neck = 0.20 * diameter * np.sqrt(np.clip(1 - ((s - 0.72) / 0.30) ** 2, 0, None))
    r = np.maximum(bulb, neck)
    r = np.convolve(np.pad(r, 3, mode="edge"), np.ones(7) / 7, mode="valid")  # smooth the waist
    z = s * height
    base = 0.28 * diameter  # flat footprint
    prof = [(0.0, 0.0), (base, 0.0)]
    prof += [(ri, zi) for ri, zi in zip(r, z, strict=True) if zi > 0.004 and ri > 0.002]
    prof += [(0.0, prof[-1][1] + 0.002)]
    return _revolved_object("pear", np.asarray(prof), segments)


def cup(
    diameter: float = 0.072,
    height: float = 0.092,
    wall: float = 0.005,
    base: float = 0.007,
    segments: int = 96,
) -> ObjectGeometry:
    """A mug: tapered hollow cylinder (closed meridian outer wall -> rim -> inner wall) and a loop handle."""
    rt, rb = diameter / 2, diameter / 2 - 0.004  # top and bottom outer radius
    prof = [(0.0, 0.0), (rb - 0.004, 0.0), (rb, 0.003)]
    prof += [(rb + (rt - rb) * f, 0.003 + (height - 0.005) * f) for f in np.linspace(0, 1, 20)[1:]]
    prof += [(rt - 0.0015, height), (rt - wall + 0.0015, height)]  # rounded rim
    prof += [(rt - wall - (rt - rb) * f, height - 0.002 - (height - base - 0.006) * f) for f in np.linspace(0, 1, 16)]
    prof += [(rb - wall - 0.004, base), (0.0, base)]
    prof = np.asarray(prof)[::1]
    body_v, body_f, body_uv = revolve(prof, segments)
    body = _watertight(body_v, body_f)

    # Handle: half a torus in the xz plane, its cut ends buried in the wall.
    zc, major, minor = 0.52 * height, 0.030, 0.0065
    torus = trimesh.creation.torus(major_radius=major, minor_radius=minor, major_sections=64, minor_sections=24)
    torus.apply_transform(trimesh.transformations.rotation_matrix(np.pi / 2, [1, 0, 0]))
    torus.apply_scale([0.75, 1.0, 1.0])
    torus.apply_translation([rt + 0.001, 0.0, zc])
    cut = manifold3d.Manifold.cube([0.2, 0.2, 0.2]).translate([rt - 0.0025 - wall * 0.1, -0.1, -0.1 + zc])
    handle = _to_manifold(torus) ^ cut
    union = _to_manifold(body) + handle
    watertight = _from_manifold(union)
    handle_mesh = _from_manifold(handle)
    hv, hf, huv = box_uv(handle_mesh, scale=0.05)
    parts = (VisualPart("cup", body_v, body_f, body_uv), VisualPart("cup_handle", hv, hf, huv))
    return ObjectGeometry(watertight, parts)


def _rounded_box(size: tuple[float, float, float], radius: float, center=(0.0, 0.0, 0.0)) -> manifold3d.Manifold:
    """Hull of eight spheres: a box of outer ``size`` (x, y, z) with edges rounded by ``radius``."""
    hx, hy, hz = (s / 2 - radius for s in size)
    spheres = [
        manifold3d.Manifold.sphere(radius, 24).translate(
            [center[0] + sx * hx, center[1] + sy * hy, center[2] + sz * hz]
        )
        for sx in (-1, 1)
        for sy in (-1, 1)
        for sz in (-1, 1)
    ]
    return manifold3d.Manifold.batch_hull(spheres)


def _rounded_disc(radius: float, thickness: float, edge: float, center) -> manifold3d.Manifold:
    """A puck of outer ``radius`` and ``thickness`` (along z) with rounded edges of radius ``edge``."""
    n = 24
    pts = []
    for k in range(n):
        a = 2 * np.pi * k / n
        for sz in (-1, 1):
            pts.append(
                manifold3d.Manifold.sphere(edge, 16).translate(
                    [
                        center[0] + (radius - edge) * np.cos(a),
                        center[1] + (radius - edge) * np.sin(a),
                        center[2] + sz * (thickness / 2 - edge),
                    ]
                )
            )
    return manifold3d.Manifold.batch_hull(pts)


def handset(length: float = 0.205, segments: int = 0) -> ObjectGeometry:
    """A telephone handset lying on its ear and mouth pieces: a rounded bar raised above two pucks."""
    del segments
    ear_r, ear_t = 0.028, 0.026
    bar = _rounded_box((length - 2 * ear_r + 0.02, 0.046, 0.024), 0.010, center=(0.0, 0.0, ear_t + 0.004))
    ear = _rounded_disc(ear_r, ear_t, 0.008, center=(length / 2 - ear_r, 0.0, ear_t / 2))
    mouth = _rounded_disc(ear_r * 0.92, ear_t, 0.008, center=(-(length / 2 - ear_r), 0.0, ear_t / 2))
    # Necks join the bar to each puck.
    neck1 = _rounded_box((0.040, 0.044, 0.024), 0.008, center=(length / 2 - ear_r - 0.004, 0.0, ear_t - 0.002))
    neck2 = _rounded_box((0.040, 0.044, 0.024), 0.008, center=(-(length / 2 - ear_r - 0.004), 0.0, ear_t - 0.002))
    whole = manifold3d.Manifold.batch_boolean([bar, ear, mouth, neck1, neck2], manifold3d.OpType.Add)
    watertight = _from_manifold(whole)
    watertight.apply_translation([0.0, 0.0, -watertight.bounds[0, 2]])
    v, f, uv = box_uv(watertight, scale=0.06)
    return ObjectGeometry(watertight, (VisualPart("handset", v, f, uv),))


#: name -> builder of the reference geometry.
BUILDERS = {"cola": cola_can, "cup": cup, "handset": handset, "apple": apple, "pear": pear}

"""Import a user's mesh as a catalogue asset: ``assets import MESH --name NAME --out DIR``.

Reads OBJ (with its MTL and textures, wherever the MTL points), STL, PLY, GLB / glTF (trimesh), and an MJCF
object file with its meshes (MuJoCo). Writes the layout of ``assets/``: the textured visual meshes, a watertight
collision source, CoACD hulls, mass and inertia at the stated density, z up with the origin at the centre of the
footprint, in the resting pose that physics finds when the object is dropped on a plane, and a provenance
README. Every check comes before anything is written, and a failure leaves nothing at ``--out``.

Units: metres unless the extents make sense only in millimetres or centimetres (``scale="auto"``, said in a
notice and the README). Repair: trimesh's merge of duplicate vertices, removal of degenerate and duplicate
faces, consistent winding and hole filling; a surface still open after that is refused.
"""

from __future__ import annotations

import hashlib
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from assets import check_new_name
from graspkit.errors import UserError

if TYPE_CHECKING:
    import trimesh

FORMATS = (".obj", ".stl", ".ply", ".glb", ".gltf", ".xml")
#: Extents (the largest side, metres) of what a gripper on a table can handle: from 5 mm to 1.5 m.
SIZE_RANGE_M = (0.005, 1.5)
UP_AXES = ("z", "y", "x")
# Vertices a collision hull may keep. The volume check and the written hulls are the same hulls: at CoACD's
# usual 256 a 328k-triangle sphere's one hull held 96.1% of the solid, under the 98% the asset tests ask for.
HULL_VERTICES = 1024
#: --thickness (mm): the wall an open surface is given
THICKNESS_MM = (0.3, 30.0)


@dataclass(frozen=True)
class ImportConfig:
    """How a mesh becomes an asset. ``scale``: "auto" or the factor to metres; ``up``: the mesh's up axis."""

    name: str
    density: float = 1000.0  # kg/m^3 of the watertight solid
    scale: str = "auto"
    up: str = "z"
    friction: tuple[float, float, float] = (0.8, 0.01, 0.001)
    license: str = ""  # the licence of the source mesh (SPDX id or a line of text)
    description: str = ""
    coacd_threshold: float = 0.05
    coacd_max_hulls: int = 16
    hull_volume_ratio_max: float = 1.3
    settle_s: float = 3.0  # simulated seconds of the resting-pose drop
    thickness_mm: float = 0.0  # an open surface (a bowl modelled as one sheet) gets this wall, inward; 0: refuse it

    def __post_init__(self) -> None:
        check_new_name(self.name)
        if not 10.0 <= self.density <= 25000.0:
            raise UserError(f"--density must be 10 to 25000 kg/m^3 (water is 1000), got {self.density:g}")
        if not 1 <= self.coacd_max_hulls <= 256:
            raise UserError(f"--max-hulls must be 1 to 256 convex parts, got {self.coacd_max_hulls}")
        if self.thickness_mm != 0 and not THICKNESS_MM[0] <= self.thickness_mm <= THICKNESS_MM[1]:
            raise UserError(
                f"--thickness must be {THICKNESS_MM[0]:g} to {THICKNESS_MM[1]:g} mm of wall, got {self.thickness_mm:g}"
            )
        if not 1.0 <= self.hull_volume_ratio_max <= 10.0:
            raise UserError(f"--hull-volume-ratio-max must be 1 to 10, got {self.hull_volume_ratio_max:g}")
        if self.up not in UP_AXES:
            raise UserError(f"--up must be z, y or x, got {self.up!r}")
        if self.scale != "auto":
            try:
                factor = float(self.scale)
            except ValueError:
                raise UserError(
                    f"--scale must be auto or a number (e.g. 0.001 for millimetres), got {self.scale!r}"
                ) from None
            if not 0 < factor < 1e6:
                raise UserError(f"--scale must be a positive factor to metres, got {self.scale!r}")


@dataclass
class Part:
    """One visual part: vertices (V, 3), faces (F, 3), uv (V, 2) or None, texture (H, W, 3) RGB or None, rgba."""

    vertices: np.ndarray
    faces: np.ndarray
    uv: np.ndarray | None
    texture: np.ndarray | None
    rgba: tuple[float, float, float, float]


def _rgba(colour) -> tuple[float, float, float, float]:
    c = np.asarray(colour, float).ravel()
    if c.size == 0:
        return (0.7, 0.7, 0.7, 1.0)
    if c.max() > 1.0:
        c = c / 255.0
    c = np.concatenate([c[:3], [1.0]])[:4] if c.size < 4 else c[:4]
    return tuple(float(v) for v in np.clip(c, 0, 1))


def mtl_files(obj: Path) -> list[Path]:
    """The material files the OBJ's ``mtllib`` lines name, resolved against its folder (there or not)."""
    lines = obj.read_text(encoding="utf-8", errors="replace").splitlines()
    return [(obj.parent / line.split(None, 1)[1].strip()).resolve() for line in lines if line.startswith("mtllib ")]


def obj_materials(obj: Path) -> dict[str, dict]:
    """material name -> what the OBJ's MTL files say of it, in file order: ``Kd``, ``Ks`` (lists of floats),
    ``Ns`` (float) and ``map_Kd`` (the image, resolved against the MTL's own folder: trimesh does not follow
    a path that leaves the OBJ's folder, e.g. ``../textures/x.png``). Unreadable numbers are left out."""
    out: dict[str, dict] = {}
    for mtl in mtl_files(obj):
        if not mtl.is_file():
            continue
        name = None
        for row in mtl.read_text(encoding="utf-8", errors="replace").splitlines():
            words = row.strip().split()
            if words[:1] == ["newmtl"] and len(words) > 1:
                name = words[1]
                out.setdefault(name, {})
            elif name is None or len(words) < 2:
                continue
            elif words[0] == "map_Kd":
                out[name]["map_Kd"] = _map_file(row.strip(), mtl.parent)
            elif words[0] in ("Kd", "Ks", "Ns"):
                try:
                    values = [float(w) for w in words[1:4]]
                except ValueError:
                    continue
                out[name][words[0]] = values[0] if words[0] == "Ns" else values
    return out


def _map_file(row: str, folder: Path) -> Path:
    """The image a ``map_Kd`` line names, resolved against ``folder``. Options (-s, -o ...) come before the file
    name, and exporters (Blender) write a name with spaces as it is: the longest tail of the line that is a file,
    else its last word."""
    import re

    starts = [m.start() for m in re.finditer(r"\S+", row)][1:]
    for at in starts:
        tail = Path(row[at:])
        image = tail if tail.is_absolute() else folder / tail
        if image.is_file():
            return image.resolve()
    last = Path(row[starts[-1] :])
    return last if last.is_absolute() else (folder / last).resolve()


def check_obj_files(obj: Path) -> None:
    """One-line errors for the files an OBJ names that are not there: its MTLs (``mtllib``) and their
    textures (``map_Kd``). Without them trimesh gives a grey placeholder, and the asset would look wrong."""
    for mtl in mtl_files(obj):
        if not mtl.is_file():
            raise UserError(
                f"{obj} names the material file {mtl.name!r} (mtllib), which is not in {mtl.parent}: put it "
                "there, or delete the mtllib line to import the mesh untextured"
            )
    for name, image in obj_textures(obj).items():
        if not image.is_file():
            raise UserError(
                f"the texture {image} that material {name!r} names (map_Kd) is missing: put it there, or fix "
                "map_Kd in the MTL"
            )


def obj_textures(obj: Path) -> dict[str, Path]:
    """material name -> the image its MTL's ``map_Kd`` names (see :func:`obj_materials`)."""
    return {name: m["map_Kd"] for name, m in obj_materials(obj).items() if "map_Kd" in m}


def _part_of(mesh, textures: dict[str, Path] | None = None) -> Part:
    """A trimesh.Trimesh (already in the scene's frame) as a Part: its UV texture or its colour."""
    import trimesh

    from graspkit.files import imread

    v, f = np.asarray(mesh.vertices, float), np.asarray(mesh.faces, np.int64)
    vis = mesh.visual
    if isinstance(vis, trimesh.visual.texture.TextureVisuals) and vis.uv is not None and len(vis.uv) == len(v):
        mat = vis.material
        image = getattr(mat, "image", None) or getattr(mat, "baseColorTexture", None)
        colour = getattr(mat, "main_color", None)
        if image is not None:
            tex = np.asarray(image.convert("RGB"))
            return Part(v, f, np.asarray(vis.uv, float), tex, (1.0, 1.0, 1.0, 1.0))
        named = (textures or {}).get(getattr(mat, "name", None) or "")
        if named is not None:
            tex = imread(named, what="texture the MTL names")[..., ::-1].copy()  # BGR -> RGB
            return Part(v, f, np.asarray(vis.uv, float), tex, (1.0, 1.0, 1.0, 1.0))
        return Part(v, f, None, None, _rgba(colour if colour is not None else (180, 180, 180)))
    if isinstance(vis, trimesh.visual.color.ColorVisuals) and vis.kind is not None:
        return Part(v, f, None, None, _rgba(np.asarray(vis.face_colors, float).mean(0)))
    return Part(v, f, None, None, (0.7, 0.7, 0.7, 1.0))


def read_parts(path: Path) -> list[Part]:
    """The visual parts of a mesh file or an MJCF object file, in the file's own frame and units."""
    path = Path(path)
    if path.suffix.lower() == ".xml":
        return _read_mjcf(path)
    import trimesh

    if path.suffix.lower() == ".obj":
        check_obj_files(path)
    try:
        loaded = trimesh.load(str(path), force="scene", process=False)
    except Exception as exc:
        reason = " ".join(str(exc).split())[:160] or type(exc).__name__
        raise UserError(f"{path} is not a mesh trimesh can read ({reason})") from None
    meshes = []
    for node in loaded.graph.nodes_geometry:
        tf, geom_name = loaded.graph[node]
        g = loaded.geometry[geom_name]
        if isinstance(g, trimesh.Trimesh) and len(g.faces):
            g = g.copy()
            g.apply_transform(tf)
            meshes.append(g)
    if not meshes:
        raise UserError(f"{path} holds no triangles (an empty file, points only, or not a mesh)")
    textures = obj_textures(path) if path.suffix.lower() == ".obj" else {}
    return [_part_of(m, textures) for m in meshes]


def _read_mjcf(path: Path) -> list[Part]:
    """The geoms of the first body of an MJCF file, in the body's frame: meshes and primitives, with rgba."""
    import mujoco
    import trimesh

    try:
        model = mujoco.MjModel.from_xml_path(str(path))
    except Exception as exc:
        reason = " ".join(str(exc).split())[:200]
        raise UserError(f"{path}: MuJoCo cannot load it ({reason})") from None
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    bodies = [b for b in range(1, model.nbody) if model.body_parentid[b] == 0]
    if not bodies:
        raise UserError(f"{path} has no body in its worldbody; give the object's MJCF file")
    body = bodies[0]
    geoms = [g for g in range(model.ngeom) if model.geom_bodyid[g] == body]
    visual = [g for g in geoms if model.geom_contype[g] == 0 and model.geom_conaffinity[g] == 0]
    use = visual or geoms
    parts = []
    body_pos, body_mat = data.xpos[body].copy(), data.xmat[body].reshape(3, 3).copy()
    for g in use:
        t = model.geom_type[g]
        size = model.geom_size[g]
        if t == mujoco.mjtGeom.mjGEOM_MESH:
            m = model.geom_dataid[g]
            a, n = model.mesh_vertadr[m], model.mesh_vertnum[m]
            fa, fn = model.mesh_faceadr[m], model.mesh_facenum[m]
            v, f = model.mesh_vert[a : a + n].astype(float), model.mesh_face[fa : fa + fn].astype(np.int64)
        elif t == mujoco.mjtGeom.mjGEOM_BOX:
            mesh = trimesh.creation.box(extents=2 * size)
            v, f = mesh.vertices, mesh.faces
        elif t == mujoco.mjtGeom.mjGEOM_SPHERE:
            mesh = trimesh.creation.icosphere(3, radius=size[0])
            v, f = mesh.vertices, mesh.faces
        elif t == mujoco.mjtGeom.mjGEOM_CYLINDER:
            mesh = trimesh.creation.cylinder(radius=size[0], height=2 * size[1], sections=48)
            v, f = mesh.vertices, mesh.faces
        elif t == mujoco.mjtGeom.mjGEOM_CAPSULE:
            mesh = trimesh.creation.capsule(radius=size[0], height=2 * size[1], count=[24, 24])
            v, f = mesh.vertices, mesh.faces
        else:
            continue
        # geom -> world -> body frame
        world = v @ data.geom_xmat[g].reshape(3, 3).T + data.geom_xpos[g]
        local = (world - body_pos) @ body_mat
        rgba = model.geom_rgba[g]
        if model.geom_matid[g] >= 0:
            rgba = model.mat_rgba[model.geom_matid[g]]
        parts.append(Part(local, np.asarray(f, np.int64), None, None, _rgba(rgba)))
    if not parts:
        raise UserError(f"{path}: the first body has no mesh or primitive geoms")
    return parts


_UP = {
    "z": np.eye(3),
    "y": np.array([[1.0, 0, 0], [0, 0, -1], [0, 1, 0]]),  # +y -> +z
    "x": np.array([[0.0, 0, -1], [0, 1, 0], [1, 0, 0]]),  # +x -> +z
}


def choose_scale(largest: float, scale: str, suffix: str = ".obj") -> tuple[float, str]:
    """(factor to metres, what was assumed) for a mesh whose largest extent is ``largest`` file units.
    glTF states metres (its specification), so only unitless formats are guessed."""
    lo, hi = SIZE_RANGE_M
    if scale != "auto":
        return float(scale), f"scale {float(scale):g} (given)"
    if suffix in (".glb", ".gltf"):
        return 1.0, "metres (glTF's unit)"
    if lo <= largest <= hi:
        return 1.0, "metres"
    readings = [(f, u) for f, u in ((0.001, "millimetres"), (0.01, "centimetres")) if lo <= largest * f <= hi]
    # Both readings possible (5-150 units): millimetres, CAD's usual unit, unless only centimetres give a size
    # things a hand grasps have (20-400 mm): 10 units are a 10 cm box far more often than a 1 cm one.
    graspable = [(f, u) for f, u in readings if 0.02 <= largest * f <= 0.4]
    if graspable or readings:
        return (graspable or readings)[0]
    raise UserError(
        f"the mesh is {largest:.4g} units across: not a household object in metres, centimetres or millimetres; "
        "pass --scale FACTOR (to metres) if it is right"
    )


def solid_of(parts: list[Part], notes: list[str]) -> trimesh.Trimesh:
    """The watertight solid of the visual parts (one closed surface, outward normals), repaired with
    trimesh where it can be; one-line errors for what cannot be."""
    import trimesh

    mesh = trimesh.util.concatenate([trimesh.Trimesh(p.vertices, p.faces, process=False) for p in parts])
    mesh.merge_vertices(merge_tex=True, merge_norm=True)
    mesh.update_faces(mesh.nondegenerate_faces())
    mesh.update_faces(mesh.unique_faces())
    mesh.remove_unreferenced_vertices()
    if len(mesh.faces) < 4:
        raise UserError(
            "the mesh has fewer than 4 distinct, non-degenerate triangles: it encloses no volume (flat, lines or points)"
        )
    if not mesh.is_watertight:
        before = len(mesh.faces)
        trimesh.repair.fill_holes(mesh)
        if mesh.is_watertight:
            notes.append(f"holes filled by trimesh.repair.fill_holes ({len(mesh.faces) - before} triangles added)")
    if not mesh.is_watertight:
        open_edges = int(np.sum(np.bincount(mesh.edges_unique_inverse, minlength=len(mesh.edges_unique)) == 1))
        raise UserError(
            f"the surface is open ({open_edges} boundary edges after trimesh's hole filling): if it is a thin-walled "
            "object modelled as one sheet (a bowl, a cup), give its wall with --thickness MM; else close it in a mesh "
            "editor (e.g. Blender's 3D-Print toolbox) or export the object as a solid"
        )
    if not mesh.is_winding_consistent:
        trimesh.repair.fix_winding(mesh)
        notes.append("face winding made consistent by trimesh.repair.fix_winding")
    with np.errstate(divide="ignore", invalid="ignore"):  # a flat mesh: trimesh divides by its zero volume
        volume = float(mesh.volume)
    extent = float(np.max(mesh.extents))
    if abs(volume) < 1e-4 * extent**3:
        raise UserError(f"the mesh encloses (almost) no volume ({abs(volume):.3g} for a {extent:.3g} cube): it is flat")
    if volume < 0:
        raise UserError(
            "the mesh is inverted: its faces point inward (negative volume); flip its normals in a mesh editor"
        )
    if mesh.body_count > 1:
        mesh = _merged(mesh, notes)
    if mesh.body_count > 1 and (groups := _apart(mesh)) > 1:  # e.g. a pair of objects in one file
        notes.append(
            f"the solid falls into {groups} groups of pieces at least 1 mm apart, which move as one rigid body: if "
            "the file holds several objects, import them one by one"
        )
    return mesh


def _joined(parts: list[Part]) -> tuple[np.ndarray, np.ndarray]:
    """(position id of every vertex of the parts in order, the parts' faces on position ids): vertices at one
    point (UV seams, the borders between materials) are one."""
    allv = np.concatenate([p.vertices for p in parts])
    _, pid = np.unique(np.round(allv, 9), axis=0, return_inverse=True)
    starts = np.cumsum([0] + [len(p.vertices) for p in parts[:-1]])
    faces = np.concatenate([p.faces + s for p, s in zip(parts, starts, strict=True)])
    return pid.reshape(-1), pid.reshape(-1)[faces]


def solidify(parts: list[Part], thickness: float, notes: list[str]) -> list[Part]:
    """An open surface (one sheet: a bowl, a cup) made a solid wall ``thickness`` metres thick: each vertex gets a
    twin moved that far against its normal (the normal of the joined surface, so UV seams stay closed), each face a
    reversed twin on them, and each border edge a strip of two triangles joining the two. Every part keeps its
    UVs and texture on both sides; a closed surface comes back as it is, with a note. One-line errors where the
    sheet is not one a wall can be made of."""
    import trimesh

    pid, faces = _joined(parts)
    positions = np.zeros((int(pid.max()) + 1, 3))
    positions[pid] = np.concatenate([p.vertices for p in parts])
    joined = trimesh.Trimesh(positions, faces, process=False)
    edges = np.sort(faces[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2), axis=1)
    _, inverse, counts = np.unique(edges, axis=0, return_inverse=True, return_counts=True)
    if not np.any(counts == 1):
        notes.append(f"--thickness {thickness * 1000:g} left unused: the surface is closed, a solid already")
        return parts
    if np.any(counts > 2):
        raise UserError(
            f"--thickness: {int(np.sum(counts > 2))} edges of the surface are shared by three or more faces (not one "
            "sheet); clean the mesh in a mesh editor first"
        )
    if not joined.is_winding_consistent:
        trimesh.repair.fix_winding(joined)
        if not joined.is_winding_consistent:
            raise UserError(
                "--thickness: the sheet cannot be given one side (a Moebius-like surface, or faces that only touch at "
                "corners); fix it in a mesh editor"
            )
        notes.append("face winding made consistent by trimesh.repair.fix_winding")
    # the faces fix_winding turned: their order on position ids is no longer a rotation of the original
    fixed = np.asarray(joined.faces)
    same = np.zeros(len(faces), bool)
    for r in range(3):
        same |= np.all(np.roll(faces, r, axis=1) == fixed, axis=1)
    normals = np.asarray(joined.vertex_normals)
    border = (counts == 1)[inverse.reshape(-1, 3)]  # (F, 3): edge k of a face (vertex k -> k+1) borders nothing
    solid_parts, v0, f0 = [], 0, 0
    for p in parts:
        n_v, n_f = len(p.vertices), len(p.faces)
        kept = same[f0 : f0 + n_f, None]
        f = np.where(kept, p.faces, p.faces[:, ::-1])
        b = np.where(kept, border[f0 : f0 + n_f], border[f0 : f0 + n_f][:, [1, 0, 2]])  # edge k of the turned face
        inner = p.vertices - thickness * normals[pid[v0 : v0 + n_v]]
        turned = np.sum(trimesh.triangles.cross(inner[f]) * trimesh.triangles.cross(p.vertices[f]), axis=1) <= 0
        if np.any(turned):  # a face of the inner sheet turned over: the wall folds
            raise UserError(
                f"--thickness {thickness * 1000:g} mm folds the wall into itself: the sheet bends tighter than that "
                "somewhere; give a thinner wall"
            )
        ea, eb = f[b], f[:, [1, 2, 0]][b]  # each border edge a -> b as its face runs
        strip = np.concatenate([np.stack([eb, ea, ea + n_v], 1), np.stack([eb, ea + n_v, eb + n_v], 1)])
        solid_parts.append(
            Part(
                np.concatenate([p.vertices, inner]),
                np.concatenate([f, f[:, ::-1] + n_v, strip]).astype(np.int64),
                None if p.uv is None else np.concatenate([p.uv, p.uv]),
                p.texture,
                p.rgba,
            )
        )
        v0, f0 = v0 + n_v, f0 + n_f
    notes.append(
        f"the open surface ({int(np.sum(counts == 1))} border edges) was given a {thickness * 1000:g} mm wall "
        "(--thickness), inward of its faces' normals"
    )
    return solid_parts


def _merged(mesh: trimesh.Trimesh, notes: list[str]) -> trimesh.Trimesh:
    """``mesh``'s closed pieces as one solid where they overlap (manifold3d's union), else ``mesh``.

    Pieces that pass into each other (a CAD export's parts, a handle sunk into a body) counted their shared
    space twice: the mass came out too high, and the convex hulls "held 0.85x the solid" and were refused as a
    thin part. The visual meshes keep their pieces."""
    import trimesh

    union = trimesh.boolean.union(mesh.split(only_watertight=False), engine="manifold")
    shared = 1.0 - float(union.volume) / float(mesh.volume)
    if shared < 1e-4 or not union.is_watertight:
        return mesh
    notes.append(
        f"{mesh.body_count} pieces pass into each other ({100 * shared:.1f}% of their summed volume shared): the "
        "solid for mass and collisions is their union (manifold3d)"
    )
    return union


def _apart(mesh: trimesh.Trimesh, gap: float = 0.001) -> int:
    """How many groups the mesh's closed pieces form, pieces whose bounding boxes come within ``gap`` (m) of
    each other counting as one group (the touching geoms of an MJCF body are one object)."""
    from scipy.sparse.csgraph import connected_components

    boxes = np.array([p.bounds for p in mesh.split(only_watertight=False)])  # (n, 2, 3)
    lo, hi = boxes[:, 0] - gap / 2, boxes[:, 1] + gap / 2
    near = np.all((lo[:, None] <= hi[None]) & (lo[None] <= hi[:, None]), axis=2)
    return int(connected_components(near, directed=False)[0])


def _sha256(path: Path) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def rest_pose(hulls: list[trimesh.Trimesh], mp: dict, friction: tuple[float, ...], seconds: float) -> np.ndarray:
    """(3, 3) rotation of the object at rest after it is dropped flat onto a plane (MuJoCo, its hulls)."""
    import mujoco

    spec = mujoco.MjSpec()
    spec.option.timestep = 0.002
    spec.worldbody.add_geom(type=mujoco.mjtGeom.mjGEOM_PLANE, size=[1, 1, 0.1])
    lowest = min(float(h.vertices[:, 2].min()) for h in hulls)
    body = spec.worldbody.add_body(name="obj", pos=[0, 0, 0.002 - lowest])
    body.add_freejoint()
    body.mass, body.ipos = mp["mass"], mp["com"]
    i = mp["fullinertia"]
    body.fullinertia = [i[0], i[1], i[2], i[3], i[4], i[5]]
    body.explicitinertial = True
    for k, h in enumerate(hulls):
        spec.add_mesh(name=f"h{k}", uservert=np.asarray(h.vertices, float).ravel().tolist())
        body.add_geom(type=mujoco.mjtGeom.mjGEOM_MESH, meshname=f"h{k}", friction=list(friction), condim=6)
    model = spec.compile()
    data = mujoco.MjData(model)
    for _ in range(int(seconds / model.opt.timestep)):
        mujoco.mj_step(model, data)
    if np.linalg.norm(data.qvel) > 0.05:
        raise UserError(
            "the object does not come to rest on a plane within "
            f"{seconds:g} s (still moving at {np.linalg.norm(data.qvel):.2f}): is it a ball? it cannot be grasped from a table"
        )
    return data.xmat[1].reshape(3, 3).copy()


def _untwisted(rest: np.ndarray) -> np.ndarray:
    """The smallest rotation that takes the object's up axis at rest (``rest``'s last row: world z in the
    object's frame) to z: the resting pose without its turn about the vertical, which is arbitrary."""
    up = rest[2] / np.linalg.norm(rest[2])
    z = np.array([0.0, 0.0, 1.0])
    axis, c = np.cross(up, z), float(np.dot(up, z))
    s = float(np.linalg.norm(axis))
    if s < 1e-9:
        return np.eye(3) if c > 0 else np.diag([1.0, -1.0, -1.0])
    k = axis / s
    kx = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + s * kx + (1 - c) * kx @ kx


def _footprint_yaw(vertices: np.ndarray) -> np.ndarray:
    """(3, 3) turn about z that lays the footprint's principal axis along x (none for a round footprint)."""
    xy = vertices[:, :2] - vertices[:, :2].mean(0)
    evals, evecs = np.linalg.eigh(np.cov(xy.T))
    if evals[1] < 1.05 * evals[0]:
        return np.eye(3)
    major = evecs[:, 1] * (1 if evecs[0, 1] >= 0 else -1)
    a = -np.arctan2(major[1], major[0])
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def import_mesh(cfg: ImportConfig, source: Path, out: Path, overwrite: bool = False, verbose: bool = True) -> Path:  # noqa: PLR0912, PLR0915 (the importer's steps in order (read, units, repair or refuse, pose, write); each is a helper)
    """Turn ``source`` into the asset folder ``out`` (its model ``out/<name>.xml``); returns ``out``.
    Nothing is written unless every step succeeds."""
    from assets.mjcf import (
        COACD_MAX_FACES,
        AssetSpec,
        Material,
        coacd_input,
        convex_hulls,
        mass_properties,
        write_asset,
    )
    from graspkit.files import check_input_file, check_output_dir

    source = check_input_file(Path(source), "MESH", "mesh")
    if source.suffix.lower() not in FORMATS:
        raise UserError(f"MESH {source}: unknown format {source.suffix!r}; give one of {', '.join(FORMATS)}")
    out = Path(out)
    if out.name != cfg.name:  # a catalogue root: the asset goes into a folder of its name there
        if (out / f"{out.name}.xml").is_file() and (out / "asset.json").is_file():
            raise UserError(
                f"--out {out} is the asset folder of {out.name!r}, not a catalogue root; give its parent "
                f"({out.parent}) or {out.parent / cfg.name}"
            )
        out = out / cfg.name
    check_output_dir(out, "--out", overwrite)
    notes: list[str] = []
    parts = read_parts(source)
    rot = _UP[cfg.up]
    for p in parts:
        p.vertices = p.vertices @ rot.T
    allv = np.concatenate([p.vertices for p in parts])
    if not np.all(np.isfinite(allv)):
        raise UserError(f"{source} has vertices that are not finite numbers (NaN or inf)")
    largest = float(np.max(allv.max(0) - allv.min(0)))
    if largest <= 0:
        raise UserError(f"{source}: every vertex is at one point")
    factor, unit = choose_scale(largest, cfg.scale, source.suffix.lower())
    lo, hi = SIZE_RANGE_M
    if not lo <= largest * factor <= hi:
        raise UserError(
            f"the object would be {largest * factor:.3g} m across at scale {factor:g}: graspkit takes objects "
            f"{lo * 1000:g} mm to {hi:g} m across; check --scale"
        )
    if unit in ("millimetres", "centimetres"):
        other = 0.01 if factor == 0.001 else 0.001
        if lo <= largest * other <= hi:  # the other reading is possible too: say which --scale gives it
            msg = (
                f"the mesh's extents ({largest:.4g} units) read best as {unit}: scaled by {factor:g} to metres, "
                f"{largest * factor * 1000:.4g} mm across (if it is {largest * other * 1000:.4g} mm, pass --scale {other:g})"
            )
        else:
            msg = f"the mesh's extents ({largest:.4g} units) make sense only in {unit}: scaled by {factor:g} to metres"
        notes.append(msg)
        if verbose:
            print(f"assets import: notice: {msg} (pass --scale 1 if it really is in metres)", file=sys.stderr)
    for p in parts:
        p.vertices = p.vertices * factor
    seen = len(notes)
    if cfg.thickness_mm:
        parts = solidify(parts, cfg.thickness_mm / 1000.0, notes)
    solid = solid_of(parts, notes)
    if verbose:  # the repairs and the pieces: said on stderr as in the README
        for note in notes[seen:]:
            print(f"assets import: notice: {note}", file=sys.stderr)

    def recentre() -> np.ndarray:
        """Origin at the centre of the footprint, bottom at z = 0 (the solid and the visual parts); the shift."""
        b = solid.bounds
        shift = np.array([(b[0, 0] + b[1, 0]) / 2, (b[0, 1] + b[1, 1]) / 2, b[0, 2]])
        solid.apply_translation(-shift)
        for p in parts:
            p.vertices = p.vertices - shift
        return shift

    recentre()
    spec = AssetSpec(
        cfg.name,
        0,
        density=cfg.density,
        friction=cfg.friction,
        description=cfg.description or f"{cfg.name}, imported from {source.name}",
        coacd_threshold=cfg.coacd_threshold,
        coacd_max_hulls=cfg.coacd_max_hulls,
        hull_volume_ratio_max=cfg.hull_volume_ratio_max,
    )
    coarse = coacd_input(solid)  # CoACD's input: the solid, or a decimated copy of a very fine one
    if len(solid.faces) > COACD_MAX_FACES:
        n = len(solid.faces)
        msg = (
            f"CoACD's convex parts come from a {len(coarse.faces)}-triangle quadric decimation of the solid's {n} "
            "(the visual and watertight meshes keep every triangle)"
            if coarse is not solid
            else f"CoACD decomposes all {n} triangles (a decimated copy was not watertight or lost volume): "
            "this can take many minutes"
        )
        notes.append(msg)
        if verbose:
            print(f"assets import: notice: {msg}", file=sys.stderr)
    hulls = convex_hulls(coarse, spec.coacd_threshold, spec.coacd_max_hulls, max_vertices=HULL_VERTICES)
    mp = mass_properties(solid, cfg.density)
    rest = _untwisted(rest_pose(hulls, mp, cfg.friction, cfg.settle_s))
    tilt = float(np.degrees(np.arccos(np.clip(rest[2, 2], -1, 1))))
    if tilt > 1.0:  # it rests on another face: that pose becomes the asset's frame
        rest = _footprint_yaw(solid.vertices @ rest.T) @ rest  # its long axis along x, as a person lays it out
        notes.append(f"turned {tilt:.1f} deg to the pose it rests in when dropped on a plane (MuJoCo)")
        turn = np.block([[rest, np.zeros((3, 1))], [np.zeros((1, 3)), np.ones((1, 1))]])
        solid.apply_transform(turn)
        for p in parts:
            p.vertices = p.vertices @ rest.T
        shift = recentre()
        if coarse is not solid:
            coarse.apply_transform(turn)
            coarse.apply_translation(-shift)
        hulls = convex_hulls(coarse, spec.coacd_threshold, spec.coacd_max_hulls, max_vertices=HULL_VERTICES)
    ratio = sum(h.volume for h in hulls) / solid.volume
    if not 0.98 <= ratio <= spec.hull_volume_ratio_max:
        raise UserError(
            f"CoACD's hulls hold {ratio:.2f}x the solid's volume (bound {spec.hull_volume_ratio_max:g}): a thin or "
            "hollow part; raise --max-hulls or --hull-volume-ratio-max"
        )
    materials, visual = {}, []
    for k, p in enumerate(parts):
        mat = f"{cfg.name}_{k}" if len(parts) > 1 else cfg.name
        materials[mat] = Material(rgba=p.rgba, texture=p.texture, specular=0.3, shininess=0.4)
        visual.append((mat, p.vertices, p.faces, p.uv, mat))
    sha = _sha256(source)
    steps = [
        f"Imported from `{source.name}` (sha256 {sha[:16]}...) by `assets import`; {len(parts)} visual part(s); "
        f"units: {unit}; up axis of the file: {cfg.up}.",
        *[n[0].upper() + n[1:] + "." for n in notes],
        f"Watertight solid checked with trimesh (`is_watertight`); mass and inertia from it at {cfg.density:g} kg/m^3.",
        f"Convex decomposition with CoACD (threshold {spec.coacd_threshold}, max {spec.coacd_max_hulls} hulls of at most "
        f"{HULL_VERTICES} vertices, seed 0).",
        f"Licence of the source mesh: {cfg.license or 'not stated (pass --license)'}.",
    ]
    facts = {
        "source": f"imported from {source.name} (sha256 {sha})",
        "license": cfg.license or "unknown",
        "import": {"scale_to_m": factor, "units": unit, "up": cfg.up, "notes": notes},
    }
    write_asset(
        spec,
        solid,
        visual,
        materials,
        out,
        steps,
        extra_facts=facts,
        license_text=cfg.license or None,
        hulls=hulls,
        replace=overwrite,
    )
    return out

"""Mesh files in the formats users bring, made here (no downloads): for the import tests and benchmarks.

Each maker writes into a folder and returns the file to pass to ``assets import``.
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import trimesh


def write_obj_mtl(obj: Path, material: str, vertices, uv, faces, texture: str, decimals: int = 4) -> Path:
    """An OBJ with one material whose MTL (beside it) names ``texture`` (relative to the MTL)."""
    obj.parent.mkdir(parents=True, exist_ok=True)
    lines = [f"mtllib {obj.stem}.mtl", f"usemtl {material}"]
    lines += [f"v {a:.{decimals}f} {b:.{decimals}f} {c:.{decimals}f}" for a, b, c in vertices]
    lines += [f"vt {a:.5f} {b:.5f}" for a, b in uv]
    lines += [f"f {a}/{a} {b}/{b} {c}/{c}" for a, b, c in np.asarray(faces) + 1]
    obj.write_text("\n".join(lines) + "\n")
    obj.with_suffix(".mtl").write_text(f"newmtl {material}\nKd 1 1 1\nmap_Kd {texture}\n")
    return obj


def textured_box_obj(folder: Path, extents_mm=(80.0, 50.0, 30.0)) -> Path:
    """A soap-bar box in millimetres: ``obj/soap.obj`` whose MTL points at ``textures/soap.png`` (another
    folder), UVs per face corner."""
    box = trimesh.creation.box(extents=extents_mm)
    v = box.vertices[box.faces.ravel()]
    faces = np.arange(len(v)).reshape(-1, 3)
    half = np.asarray(extents_mm) / 2
    uv = np.c_[(v[:, 0] + half[0]) / (2 * half[0]), 0.5 * (v[:, 1] + half[1]) / (2 * half[1]) + 0.5 * (v[:, 2] > 0)]
    (folder / "obj").mkdir(parents=True, exist_ok=True)
    (folder / "textures").mkdir(parents=True, exist_ok=True)
    img = np.zeros((128, 128, 3), np.uint8)
    img[:, :64] = (60, 60, 220)
    img[:, 64:] = (230, 200, 40)
    cv2.putText(img, "SOAP", (8, 72), cv2.FONT_HERSHEY_SIMPLEX, 1.1, (255, 255, 255), 2)
    cv2.imwrite(str(folder / "textures" / "soap.png"), img)
    return write_obj_mtl(folder / "obj" / "soap.obj", "soap", v, uv, faces, "../textures/soap.png")


def bottle_stl(folder: Path) -> Path:
    """A 56 mm x 150 mm bottle with a neck (revolved profile), metres, offset from the origin: STL."""
    profile = np.array([[0, 0], [0.028, 0], [0.028, 0.10], [0.012, 0.125], [0.012, 0.15], [0, 0.15]])
    mesh = trimesh.creation.revolve(profile, sections=48)
    mesh.apply_translation([0.2, -0.1, 0.05])
    folder.mkdir(parents=True, exist_ok=True)
    mesh.export(folder / "bottle.stl")
    return folder / "bottle.stl"


def toy_glb(folder: Path) -> Path:
    """A green capsule lying along glTF's y-up convention (a 50 mm x 110 mm toy): GLB with vertex colours."""
    mesh = trimesh.creation.capsule(radius=0.025, height=0.06, count=[24, 24])
    mesh.apply_transform(trimesh.transformations.rotation_matrix(-np.pi / 2, [1, 0, 0]))  # z -> y
    mesh.visual.face_colors = [40, 170, 70, 255]
    folder.mkdir(parents=True, exist_ok=True)
    mesh.export(folder / "toy.glb")
    return folder / "toy.glb"


def mjcf_object(folder: Path) -> Path:
    """An MJCF object made for another simulator: a body with a mesh geom and a box geom, material rgba."""
    folder.mkdir(parents=True, exist_ok=True)
    trimesh.creation.cylinder(radius=0.018, height=0.10, sections=32).export(folder / "handle.stl")
    (folder / "mallet.xml").write_text(
        """<mujoco model="mallet">
  <asset><mesh name="handle" file="handle.stl"/><material name="wood" rgba="0.8 0.6 0.3 1"/></asset>
  <worldbody>
    <body name="mallet" pos="0.3 0 0.5">
      <freejoint/>
      <geom type="mesh" mesh="handle" material="wood"/>
      <geom type="box" size="0.035 0.03 0.012" pos="0 0 -0.062" rgba="0.2 0.2 0.7 1"/>
    </body>
  </worldbody>
</mujoco>
"""
    )
    return folder / "mallet.xml"


def bowl_sheet_stl(folder: Path, radius: float = 0.05) -> Path:
    """A bowl modelled as one open sheet (a hemisphere, no wall), as many downloaded models are: ``bowl.stl``."""
    folder.mkdir(parents=True, exist_ok=True)
    sphere = trimesh.creation.icosphere(4, radius=radius)
    keep = sphere.triangles_center[:, 2] < 0.0
    out = folder / "bowl.stl"
    trimesh.Trimesh(sphere.vertices, sphere.faces[keep]).export(out)
    return out


def sleeve_obj(folder: Path, radius_mm: float = 30.0, height_mm: float = 90.0, n: int = 32) -> Path:
    """A textured tube open at both ends (a cup sleeve), in millimetres: one sheet whose UVs wrap round it, so the
    vertices of its seam are stored twice (u = 0 and u = 1)."""
    u = np.linspace(0.0, 1.0, n + 1)
    ring = np.c_[radius_mm * np.cos(2 * np.pi * u), radius_mm * np.sin(2 * np.pi * u)]
    vertices = np.r_[np.c_[ring, np.zeros(n + 1)], np.c_[ring, np.full(n + 1, height_mm)]]
    uv = np.r_[np.c_[u, np.zeros(n + 1)], np.c_[u, np.ones(n + 1)]]
    faces = [(k, k + 1, n + 2 + k) for k in range(n)] + [(k, n + 2 + k, n + 1 + k) for k in range(n)]
    (folder / "sleeve").mkdir(parents=True, exist_ok=True)
    img = np.zeros((64, 128, 3), np.uint8)
    img[:, ::16] = (40, 200, 240)
    cv2.imwrite(str(folder / "sleeve" / "sleeve.png"), img)
    return write_obj_mtl(folder / "sleeve" / "sleeve.obj", "sleeve", vertices, uv, faces, "sleeve.png")


def bad_meshes(folder: Path) -> dict[str, Path]:
    """Meshes ``assets import`` must refuse: name -> file."""
    folder.mkdir(parents=True, exist_ok=True)
    out = {}
    out["empty"] = folder / "empty.obj"
    out["empty"].write_text("")
    out["not-a-mesh"] = folder / "notes.stl"
    out["not-a-mesh"].write_text("these are my notes, not a mesh\n")
    sphere = trimesh.creation.icosphere(3, radius=0.04)
    keep = sphere.triangles_center[:, 2] > -0.01
    out["open"] = folder / "bowl_shell.stl"
    trimesh.Trimesh(sphere.vertices, sphere.faces[keep]).export(out["open"])
    out["zero-volume"] = folder / "flat.obj"
    square = "v 0 0 0\nv 0.05 0 0\nv 0.05 0.05 0\nv 0 0.05 0\n"
    out["zero-volume"].write_text(square + "f 1 2 3\nf 1 3 4\nf 3 2 1\nf 4 3 1\n")
    out["flat-box"] = folder / "card.stl"  # closed, but 0 mm thick: trimesh divides by its zero volume
    trimesh.creation.box(extents=(0.05, 0.05, 0.0)).export(out["flat-box"])
    box = trimesh.creation.box(extents=(0.05, 0.04, 0.03))
    out["inverted"] = folder / "inside_out.stl"
    trimesh.Trimesh(box.vertices, box.faces[:, ::-1]).export(out["inverted"])
    out["50m"] = folder / "hangar.stl"
    trimesh.creation.box(extents=(50.0, 40.0, 12.0)).export(out["50m"])
    out["mtl-missing"] = textured_box_obj(folder / "no_mtl")  # the OBJ names an MTL that is not there
    out["mtl-missing"].with_suffix(".mtl").unlink()
    out["texture-missing"] = textured_box_obj(folder / "no_texture")  # the MTL names a PNG that is not there
    (folder / "no_texture" / "textures" / "soap.png").unlink()
    return out

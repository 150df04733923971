"""The reconstruction benchmark's reference objects nobody tuned for (issue 19, point 1), made procedurally.

    python benchmarks/reconstruct_objects.py --out data/rec_objects

Each object is a folder ``NAME/`` with ``NAME.obj`` (+ ``NAME.mtl`` and a texture where it has one: what
`reconstruct capture` photographs), ``NAME_watertight.obj`` (the reference the reconstruction is measured
against) and ``object.json`` (what it stands for, its density). Metres, z up, origin at the footprint centre.
Deterministic: the same command gives the same files. The set covers what users photograph: plain single
colours (white, black, grey, a saturated red), a glossy one, fine texture, a repeating pattern, a printed box
with sharp edges, a thin handle on a concave mug, a small object and a tall thin one.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import cv2
import numpy as np
import trimesh


def _cylinder_uv(v: np.ndarray, height: float) -> np.ndarray:
    u = np.arctan2(v[:, 1], v[:, 0]) / (2 * np.pi) + 0.5
    return np.column_stack([u, np.clip(v[:, 2] / height, 0, 1)])


def _box_uv(v: np.ndarray, extents) -> np.ndarray:
    """A planar map from the side: u around the box (x then y), v up (a printed wrap, seams allowed)."""
    ex, ey, ez = extents
    u = (v[:, 0] / ex + 0.5) * 0.5 + (v[:, 1] / ey + 0.5) * 0.5
    return np.column_stack([np.clip(u, 0, 1), np.clip(v[:, 2] / ez, 0, 1)])


def _noise(rng, size=1024, cell=2) -> np.ndarray:
    small = rng.integers(0, 256, (size // cell, size // cell, 3), dtype=np.uint8)
    return cv2.resize(small, (size, size), interpolation=cv2.INTER_NEAREST)


def _stripes(size=1024, period=64) -> np.ndarray:
    img = np.full((size, size, 3), 235, np.uint8)
    for x in range(0, size, period):
        img[:, x : x + period // 2] = (40, 60, 200)  # BGR: red-ish stripes on white
    return img


def _printed(rng, size=1024) -> np.ndarray:
    """A cereal-box print: colour blocks, a band and lettering."""
    img = np.full((size, size, 3), (30, 160, 240), np.uint8)  # orange (BGR)
    cv2.rectangle(img, (0, 380), (size, 560), (240, 240, 240), -1)
    for _ in range(6):
        c = tuple(int(x) for x in rng.integers(0, 255, 3))
        x, y = rng.integers(0, size - 200, 2)
        cv2.circle(img, (int(x) + 100, int(y) + 100), int(rng.integers(40, 110)), c, -1)
    for row, text in enumerate(("CRUNCHY", "OAT RINGS", "whole grain", "500 g")):
        cv2.putText(img, text, (40, 460 + 60 * row - 60), cv2.FONT_HERSHEY_DUPLEX, 2.2 - 0.3 * row, (20, 20, 120), 4)
    return img


def _write_obj(folder: Path, name: str, mesh: trimesh.Trimesh, uv, image, kd, ks: float = 0.1, ns: float = 50.0):
    """NAME.obj with per-vertex UVs (where given), NAME.mtl (Kd, Ks, Ns, map_Kd), the texture PNG."""
    folder.mkdir(parents=True, exist_ok=True)
    mtl = [f"newmtl {name}", f"Kd {kd[0]:.4f} {kd[1]:.4f} {kd[2]:.4f}", f"Ks {ks:.3f} {ks:.3f} {ks:.3f}", f"Ns {ns:g}"]
    if image is not None:
        cv2.imwrite(str(folder / f"{name}_texture.png"), image)
        mtl.append(f"map_Kd {name}_texture.png")
    (folder / f"{name}.mtl").write_text("\n".join(mtl) + "\n")
    lines = [f"mtllib {name}.mtl", f"usemtl {name}"]
    lines += [f"v {x:.7f} {y:.7f} {z:.7f}" for x, y, z in mesh.vertices]
    if uv is not None:
        lines += [f"vt {u:.6f} {v:.6f}" for u, v in uv]
        lines += [f"f {a + 1}/{a + 1} {b + 1}/{b + 1} {c + 1}/{c + 1}" for a, b, c in mesh.faces]
    else:
        lines += [f"f {a + 1} {b + 1} {c + 1}" for a, b, c in mesh.faces]
    (folder / f"{name}.obj").write_text("\n".join(lines) + "\n")
    mesh.export(folder / f"{name}_watertight.obj")


def _on_board(mesh: trimesh.Trimesh) -> trimesh.Trimesh:
    lo, hi = mesh.bounds
    mesh.apply_translation([-(lo[0] + hi[0]) / 2, -(lo[1] + hi[1]) / 2, -lo[2]])
    return mesh


def _mug() -> trimesh.Trimesh:
    outer = trimesh.creation.cylinder(radius=0.040, height=0.095, sections=96)
    inner = trimesh.creation.cylinder(radius=0.036, height=0.095, sections=96)
    inner.apply_translation([0, 0, 0.006])  # 6 mm bottom, open top
    cup = trimesh.boolean.difference([outer, inner], engine="manifold")
    handle = trimesh.creation.torus(major_radius=0.024, minor_radius=0.006, major_sections=64, minor_sections=16)
    handle.apply_transform(trimesh.transformations.rotation_matrix(np.pi / 2, [1, 0, 0]))
    handle.apply_translation([0.046, 0, 0.0])
    return _on_board(trimesh.boolean.union([cup, handle], engine="manifold"))


def objects(rng: np.random.Generator) -> dict:
    """name -> (mesh, uv or None, texture BGR or None, Kd, Ks, Ns, density, what it stands for)."""
    out = {}
    out["mug_white"] = (_mug(), None, None, (0.93, 0.93, 0.92), 0.1, 50, 900, "plain white, a thin handle, concave")
    remote = _on_board(trimesh.creation.box((0.045, 0.180, 0.020)))
    out["remote_black"] = (remote, None, None, (0.06, 0.06, 0.07), 0.1, 50, 700, "plain black, flat")
    block = _on_board(trimesh.creation.box((0.06, 0.06, 0.06)))
    out["block_grey"] = (block, None, None, (0.5, 0.5, 0.5), 0.05, 20, 600, "plain mid grey, sharp edges")
    ball = _on_board(trimesh.creation.icosphere(subdivisions=4, radius=0.035))
    out["ball_red"] = (ball, None, None, (0.85, 0.05, 0.05), 0.1, 50, 400, "one saturated colour, round")
    bottle = trimesh.boolean.union(
        [
            trimesh.creation.cylinder(radius=0.035, height=0.150, sections=96),
            trimesh.creation.cylinder(radius=0.013, height=0.060, sections=48).apply_translation([0, 0, 0.09]),
        ],
        engine="manifold",
    )
    bottle = _on_board(bottle)
    out["bottle_glossy"] = (bottle, None, None, (0.15, 0.45, 0.20), 0.9, 900, 1000, "glossy green, highlights")
    fine = _on_board(trimesh.creation.box((0.080, 0.050, 0.120)))
    out["box_fine_texture"] = (
        fine,
        _box_uv(fine.vertices, (0.08, 0.05, 0.12)),
        _noise(rng),
        (1, 1, 1),
        0.1,
        50,
        500,
        "fine random texture everywhere",
    )
    can = _on_board(trimesh.creation.cylinder(radius=0.033, height=0.115, sections=96))
    out["can_striped"] = (
        can,
        _cylinder_uv(can.vertices, 0.115),
        _stripes(),
        (1, 1, 1),
        0.2,
        80,
        800,
        "repeating stripes",
    )
    cereal = _on_board(trimesh.creation.box((0.100, 0.030, 0.150)))
    out["cereal_box"] = (
        cereal,
        _box_uv(cereal.vertices, (0.1, 0.03, 0.15)),
        _printed(rng),
        (1, 1, 1),
        0.05,
        20,
        300,
        "printed box, sharp edges, hides much of the board",
    )
    small = _on_board(trimesh.creation.box((0.035, 0.035, 0.035)))
    out["cube_small"] = (
        small,
        _box_uv(small.vertices, (0.035,) * 3),
        _noise(rng, cell=8),
        (1, 1, 1),
        0.1,
        50,
        700,
        "small (35 mm)",
    )
    pen = _on_board(trimesh.creation.cylinder(radius=0.011, height=0.120, sections=64))
    out["pen_tall"] = (
        pen,
        _cylinder_uv(pen.vertices, 0.120),
        _stripes(period=128),
        (1, 1, 1),
        0.2,
        80,
        900,
        "tall and thin (5.5:1)",
    )
    return out


def write_library(out: Path, objs: dict) -> None:
    """Each object of ``objs`` (as :func:`objects` gives them) as ``out/NAME/`` (the files the module names)."""
    for name, (mesh, uv, image, kd, ks, ns, density, what) in objs.items():
        if uv is not None:  # per-vertex UVs: split nothing, the reference stays the same surface
            assert len(uv) == len(mesh.vertices)
        assert mesh.is_watertight, name
        _write_obj(out / name, name, mesh, uv, image, kd, ks, ns)
        (out / name / "object.json").write_text(
            json.dumps({"name": name, "density_kg_m3": density, "stands_for": what, "extents_m": mesh.extents.tolist()})
            + "\n"
        )
        print(f"{name}: {what}, {np.round(mesh.extents * 1000).astype(int).tolist()} mm")


def library_cli(make, seed: int) -> None:
    """``--out DIR``: :func:`write_library` of ``make(numpy.random.default_rng(seed))`` (this and the held-out set)."""
    ap = argparse.ArgumentParser()
    ap.add_argument("--out", type=Path, required=True)
    args = ap.parse_args()
    write_library(args.out, make(np.random.default_rng(seed)))


def main() -> None:
    library_cli(objects, 19)


if __name__ == "__main__":
    main()

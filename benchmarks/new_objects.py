"""Three objects the project never used, made as a user would bring them, and imported with `assets import`.

    python benchmarks/new_objects.py --out data/new_objects

- ``sponge``: a kitchen sponge, 95 x 62 x 32 mm, yellow foam on a green scouring layer: OBJ + MTL + PNG texture
  in millimetres (the texture in another folder than the OBJ);
- ``bottle``: a 58 mm x 165 mm bottle with a shoulder and neck, blue: PLY with vertex colours, metres;
- ``block``: a red toy block, a 48 mm cube: GLB (glTF, y up).

Prints JSON: each asset's folder and facts. Deterministic: the same files every run. The meshes are made here
(CC0), so nothing is downloaded.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

import cv2
import numpy as np
import trimesh

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))  # the tests' mesh writers
from meshes_for_import import write_obj_mtl


def sponge(folder: Path) -> Path:
    ext = np.array([95.0, 62.0, 32.0])
    box = trimesh.creation.box(extents=ext)
    v = box.vertices[box.faces.ravel()]
    faces = np.arange(len(v)).reshape(-1, 3)
    uv = np.c_[(v[:, 0] / ext[0] + 0.5), (v[:, 2] / ext[2] + 0.5) * 0.98 + 0.01]  # v: height (layer colours)
    rng = np.random.default_rng(7)
    tex = np.zeros((256, 256, 3), np.uint8)
    tex[:] = (40, 200, 235)  # BGR yellow foam
    tex[:70] = (40, 120, 30)  # green scouring layer at the bottom (v small -> image bottom rows flipped below)
    tex = cv2.flip(tex, 0)
    pores = rng.integers(0, 256, (400, 2))
    for x, y in pores:
        cv2.circle(tex, (int(x), int(y)), int(rng.integers(1, 4)), (20, 150, 200), -1)
    (folder / "mesh").mkdir(parents=True, exist_ok=True)
    (folder / "maps").mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(folder / "maps" / "sponge_diffuse.png"), tex)
    return write_obj_mtl(folder / "mesh" / "sponge.obj", "foam", v, uv, faces, "../maps/sponge_diffuse.png", 3)


def bottle(folder: Path) -> Path:
    r, h = 0.029, 0.165
    profile = np.array(
        [[0, 0], [r - 0.004, 0], [r, 0.004], [r, 0.105], [0.022, 0.125], [0.013, 0.14], [0.013, h], [0, h]]
    )
    mesh = trimesh.creation.revolve(profile, sections=48)
    mesh.visual.vertex_colors = np.where(mesh.vertices[:, 2:3] > 0.14, [240, 240, 240, 255], [30, 90, 200, 255])
    folder.mkdir(parents=True, exist_ok=True)
    mesh.export(folder / "bottle.ply")
    return folder / "bottle.ply"


def block(folder: Path) -> Path:
    s = 0.048
    mesh = trimesh.creation.box(extents=(s, s, s))
    mesh.apply_transform(trimesh.transformations.rotation_matrix(-np.pi / 2, [1, 0, 0]))  # z up -> glTF's y up
    mesh.visual.face_colors = [210, 40, 35, 255]
    folder.mkdir(parents=True, exist_ok=True)
    mesh.export(folder / "block.glb")
    return folder / "block.glb"


OBJECTS = {
    "sponge": (sponge, ["--density", "60", "--license", "CC0-1.0"]),
    "bottle": (bottle, ["--density", "350", "--license", "CC0-1.0"]),
    "block": (block, ["--density", "700", "--up", "y", "--license", "CC0-1.0"]),
}


def main() -> int:
    os.environ.setdefault("MUJOCO_GL", "egl")
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--out", type=Path, default=Path("data/new_objects"), help="catalogue root to write")
    p.add_argument("--overwrite", action="store_true")
    args = p.parse_args()
    from assets.cli import main as assets_main

    src = args.out.parent / f"{args.out.name}_sources"
    facts = {}
    for name, (make, extra) in OBJECTS.items():
        mesh = make(src / name)
        rc = assets_main(
            ["import", str(mesh), "--name", name, "--out", str(args.out), *extra]
            + (["--overwrite"] if args.overwrite else [])
        )
        if rc:
            return rc
        facts[name] = json.loads((args.out / name / "asset.json").read_text())
    print(
        json.dumps(
            {
                k: {
                    "folder": str(args.out / k),
                    "extents_m": v["extents_m"],
                    "mass_kg": v["mass_kg"],
                    "hull_count": v["hull_count"],
                    "source": v["source"],
                }
                for k, v in facts.items()
            },
            indent=2,
        )
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

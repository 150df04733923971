"""Regenerate the five object assets deterministically: ``python -m assets.build [--only cola,cup] [--root DIR]``.

The shapes come from ``assets.shapes``, the textures from ``assets.textures``; CoACD runs with a fixed
seed, so running this twice gives the same files.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

from assets import shapes, textures
from assets.mjcf import AssetSpec, Material, write_asset
from graspkit.formats.categories import CATEGORY_IDS

ASSET_ROOT = Path(__file__).resolve().parent

SPECS = {
    "cola": AssetSpec(
        "cola",
        CATEGORY_IDS["cola"],
        density=890.0,
        friction=(0.8, 0.01, 0.001),
        description="Cola can, 66 mm x 122 mm, full (330 ml): painted aluminium",
        coacd_max_hulls=8,
        hull_volume_ratio_max=1.05,
    ),
    "cup": AssetSpec(
        "cup",
        CATEGORY_IDS["cup"],
        density=2300.0,
        friction=(0.7, 0.01, 0.0005),
        description="Mug with a loop handle, 72 mm x 92 mm, 5 mm glazed ceramic wall, empty",
        coacd_max_hulls=32,
        hull_volume_ratio_max=1.20,
    ),
    "handset": AssetSpec(
        "handset",
        CATEGORY_IDS["handset"],
        density=600.0,
        friction=(0.8, 0.01, 0.0005),
        description="Telephone handset, 205 mm long, rounded bar over ear and mouth pieces: hollow ABS "
        "(effective density of the shell and electronics)",
        coacd_max_hulls=8,
        hull_volume_ratio_max=1.10,
    ),
    "apple": AssetSpec(
        "apple",
        CATEGORY_IDS["apple"],
        density=830.0,
        friction=(0.9, 0.01, 0.003),
        description="Apple, 72 mm wide, red with a yellow blush, stem and calyx dimples",
        coacd_max_hulls=8,
        hull_volume_ratio_max=1.05,
    ),
    "pear": AssetSpec(
        "pear",
        CATEGORY_IDS["pear"],
        density=1000.0,
        friction=(0.9, 0.01, 0.003),
        description="Pear, 68 mm x 102 mm, yellow-green, with a flattened base",
        coacd_max_hulls=8,
        hull_volume_ratio_max=1.05,
    ),
}


def _wall_band(part: shapes.VisualPart, radius: float) -> tuple[float, float]:
    """v range of the vertices on the straight outer wall (radius within 0.1 mm of ``radius``)."""
    r = np.linalg.norm(part.vertices[:, :2], axis=1)
    v = part.uv[r > radius - 1e-4, 1]
    return float(v.min()), float(v.max())


def _end_tables(part: shapes.VisualPart, v_wall: tuple[float, float]) -> tuple[tuple[np.ndarray, np.ndarray], ...]:
    """(v, radius) along the meridian (the u = 0 column) below and above the wall band ``v_wall``."""
    col = np.abs(part.uv[:, 0]) < 1e-9
    v, r = part.uv[col, 1], np.linalg.norm(part.vertices[col, :2], axis=1)
    below, above = v <= v_wall[0] + 1e-9, v >= v_wall[1] - 1e-9
    return (v[below], r[below]), (v[above], r[above])


def materials_for(name: str, geom: shapes.ObjectGeometry) -> tuple[dict[str, Material], dict[str, str]]:
    """Materials of an object and the material of each visual part."""
    if name == "cola":
        band = _wall_band(geom.parts[0], 0.033)
        tex = textures.cola(band, ends=_end_tables(geom.parts[0], band))
        return {"cola": Material(texture=tex, specular=0.6, shininess=0.6)}, {"cola": "cola"}
    if name == "cup":
        return (
            {
                "cup": Material(texture=textures.cup(), specular=0.5, shininess=0.7),
                "cup_glaze": Material(rgba=(0.93, 0.92, 0.89, 1.0), specular=0.5, shininess=0.7),
            },
            {"cup": "cup", "cup_handle": "cup_glaze"},
        )
    if name == "handset":
        return {"handset": Material(texture=textures.handset(), specular=0.2, shininess=0.3)}, {"handset": "handset"}
    tex = textures.apple() if name == "apple" else textures.pear()
    return {name: Material(texture=tex, specular=0.3, shininess=0.5)}, {name: name}


def build_asset(name: str, root: Path = ASSET_ROOT) -> Path:
    """Build one asset folder ``root/name``; returns its model path."""
    spec = SPECS[name]
    geom = shapes.BUILDERS[name]()
    mats, part_mat = materials_for(name, geom)
    parts = [(p.name, p.vertices, p.faces, p.uv, part_mat[p.name]) for p in geom.parts]
    steps = [
        f"Reference geometry generated procedurally by `assets.shapes.{shapes.BUILDERS[name].__name__}()` "
        "(dimensions in its signature and docstring); metres, z up, origin at the centre of the footprint.",
        "Texture drawn procedurally by `assets.textures` (fixed generator seed) and mapped by UV.",
        "Watertight mesh checked with trimesh (`is_watertight`); mass and inertia from it at the stated density.",
        f"Convex decomposition with CoACD (threshold {spec.coacd_threshold}, max {spec.coacd_max_hulls} hulls, "
        "seed 0), each part replaced by its convex hull.",
        f"Command: `python -m assets.build --only {name}` (deterministic: same files every run).",
    ]
    facts = {"source": "procedural: python -m assets.build", "license": "CC0-1.0"}
    return write_asset(spec, geom.watertight, parts, mats, root / name, steps, extra_facts=facts)


def main(argv: list[str] | None = None) -> int:
    """``python -m assets.build``: rebuild the shipped objects; returns the exit status."""
    parser = argparse.ArgumentParser(prog="python -m assets.build", description=__doc__.splitlines()[0])
    parser.add_argument("--only", default=",".join(SPECS), help="comma-separated names (default: all five)")
    parser.add_argument("--root", type=Path, default=ASSET_ROOT, help="folder that receives <name>/ folders")
    args = parser.parse_args(argv)
    names = [n for n in args.only.split(",") if n]
    unknown = sorted(set(names) - set(SPECS))
    if unknown:
        print(f"assets.build: error: unknown asset {', '.join(unknown)}; known: {', '.join(SPECS)}", file=sys.stderr)
        return 2
    for name in names:
        t0 = time.perf_counter()
        path = build_asset(name, args.root)
        print(f"{name}: {path} ({time.perf_counter() - t0:.1f} s)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

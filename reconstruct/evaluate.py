"""Accuracy of a reconstructed asset against a reference mesh: Chamfer distance, F-score, volume error.

Both meshes are in metres, z up, and compared in an asset's frame: each is moved so that the centre of its
bounds in x and y and its lowest point are at the origin (:func:`in_asset_frame`), so a reference file centred
at the origin, or standing where a capture put it, measures the shape and not the offset. Points sampled uniformly by area (seeded) on each surface are measured to the other *surface*
(closest point on its triangles, not the nearest sample, so there is no sampling floor):

* ``chamfer_mm``: mean of the two mean point-to-surface distances (asset -> reference, reference ->
  asset), millimetres;
* ``fscore_2mm`` / ``fscore_5mm``: harmonic mean of precision (asset points within the threshold of
  the reference) and recall (reference points within it of the asset);
* ``volume_error``: |V_asset - V_ref| / V_ref (watertight meshes only, else null); ``volume_change`` the same
  signed (V_asset - V_ref) / V_ref: positive too large, negative too small.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from graspkit.errors import UserError
from graspkit.files import write_text
from graspkit.meshes import load_mesh
from graspkit.provenance import dumps, provenance

if TYPE_CHECKING:
    import trimesh


@dataclass(frozen=True)
class EvalConfig:
    samples: int = 50_000
    seed: int = 0
    thresholds_mm: tuple[float, ...] = (2.0, 5.0)


def asset_mesh_path(asset_dir: Path) -> Path:
    """The watertight mesh of an asset folder (``meshes/<name>_watertight.obj``)."""
    asset_dir = Path(asset_dir)
    record = asset_dir / "asset.json"
    name = asset_dir.name
    if record.is_file():  # the asset's own name: its folder may be called anything
        from graspkit.files import read_json

        name = read_json(record, "asset record").get("name", name)
    path = asset_dir / "meshes" / f"{name}_watertight.obj"
    if not path.is_file():
        raise UserError(f"{asset_dir} is not an asset folder: {path.relative_to(asset_dir)} is missing")
    return path


def _closed_volume(mesh) -> float | None:
    """The volume (m^3) a mesh encloses, or None if it is not closed. Vertices split only at texture or
    normal seams are merged first: a textured OBJ (as the shipped assets' visual meshes) is closed then."""
    import trimesh

    if mesh.is_watertight:
        return float(mesh.volume)
    geometry = trimesh.Trimesh(np.asarray(mesh.vertices), np.asarray(mesh.faces), process=True)
    geometry.merge_vertices(merge_tex=True, merge_norm=True)
    return float(geometry.volume) if geometry.is_watertight else None


def _distances(mesh, points: np.ndarray, signed: bool = False) -> np.ndarray:
    """(N,) distance of each point to ``mesh``'s surface, metres (``signed``: negative inside a watertight
    ``mesh``): Open3D's Embree BVH (float32: about
    0.1 um at these sizes), which stays fast however far the points lie; trimesh's closest-point search
    takes every face as a candidate for far points and ran out of memory (and minutes) on a
    reconstruction far off its reference."""
    import open3d as o3d

    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(
        o3d.core.Tensor(np.asarray(mesh.vertices, np.float32)), o3d.core.Tensor(np.asarray(mesh.faces, np.uint32))
    )
    query = o3d.core.Tensor(np.asarray(points, np.float32))
    if signed:
        return scene.compute_signed_distance(query).numpy().astype(np.float64)
    return scene.compute_distance(query).numpy().astype(np.float64)


def check_reference_units(reference: trimesh.Trimesh, path: Path | str, against: float | None = None) -> None:
    """A one-line error for a reference mesh not in metres: outside the sizes objects have, or (``against``:
    the asset's largest extent, metres) over 3x larger or smaller than the asset: millimetres read as metres
    gave a 'Chamfer' of 24.8 m and exit 0."""
    from assets.importer import SIZE_RANGE_M

    size = float(np.max(reference.extents))
    lo, hi = SIZE_RANGE_M
    ratio = size / against if against else 1.0
    if not lo <= size <= hi or not 1 / 3 <= ratio <= 3:
        vs = f", {ratio:.3g}x the asset's {against * 1000:.0f} mm" if against else ""
        raise UserError(
            f"the reference mesh {Path(path).name} is {size:.4g} units across{vs}: the figures are in metres, so "
            "give the reference in metres (a mesh in millimetres: scale it by 0.001, e.g. `assets import` it)"
        )


def compare_meshes(asset: trimesh.Trimesh, reference: trimesh.Trimesh, cfg: EvalConfig = EvalConfig()) -> dict:
    """Metrics of trimesh ``asset`` against trimesh ``reference`` (see the module docstring)."""
    import trimesh

    a, _ = trimesh.sample.sample_surface(asset, cfg.samples, seed=cfg.seed)
    r, _ = trimesh.sample.sample_surface(reference, cfg.samples, seed=cfg.seed + 1)
    d_ar = _distances(reference, a)  # asset points -> reference surface
    d_ra = _distances(asset, r)
    out = {"chamfer_mm": 1000 * 0.5 * (d_ar.mean() + d_ra.mean()), "samples": cfg.samples}
    for t in cfg.thresholds_mm:
        precision, recall = float(np.mean(d_ar * 1000 < t)), float(np.mean(d_ra * 1000 < t))
        f = 0.0 if precision + recall == 0 else 2 * precision * recall / (precision + recall)
        out[f"fscore_{t:g}mm"] = f
        out[f"precision_{t:g}mm"], out[f"recall_{t:g}mm"] = precision, recall
    out["watertight"] = bool(asset.is_watertight)
    va, vr = _closed_volume(asset), _closed_volume(reference)
    out["volume_error"] = abs(va - vr) / vr if va is not None and vr else None
    out["volume_change"] = (va - vr) / vr if va is not None and vr else None
    return {k: float(v) if isinstance(v, np.floating) else v for k, v in out.items()}


def stereo_agreement(
    points: np.ndarray,
    solid: trimesh.Trimesh,
    tol: float = 0.003,
    samples: int = 20_000,
    seed: int = 0,
    support: np.ndarray | None = None,
) -> dict:
    """How well the final solid agrees with the fused stereo surface it was carved with, with no reference:
    ``points`` (N, 3) the stereo surface of the object and ``solid`` in one frame, metres.

    ``stereo_off_surface``: the fraction of stereo points farther than ``tol`` from the solid's surface
    (stereo saw surface where the solid has none: a part lost, or a wall carved too deep);
    ``surface_unsupported``: the fraction of the solid's surface (``samples`` points, seeded) with no
    stereo point within ``tol`` (that surface comes from the silhouettes alone: concavities are filled,
    plain walls are where the silhouettes put them); ``top_unsupported``: the same of the surface that faces up
    (normal within 45 degrees of +z; None if none does): a plain top, which photos from above see from no side, is
    where a visual hull rises to a roof; median distances each way in mm;
    ``median_stereo_depth_inside_mm``: the median depth of the stereo points under the solid's surface
    (negative: outside it), and ``stereo_inside_1mm`` the fraction more than 1 mm inside (a solid too
    large all round has its stereo inside it, which the unsigned figures do not tell). ``support`` (M, 3):
    the stereo points that count for ``surface_unsupported`` where they are not ``points`` (the run checks
    what stereo saw against its confirmed depths, and counts any depth as support)."""
    import trimesh
    from scipy.spatial import cKDTree

    points = np.asarray(points, float)
    if len(points) == 0:
        return {"stereo_points": 0, "tolerance_mm": 1000 * tol, "stereo_off_surface": None, "surface_unsupported": 1.0}
    signed = _distances(solid, points, signed=True)
    d_ps = np.abs(signed)
    s, faces = trimesh.sample.sample_surface(solid, samples, seed=seed)
    held = points if support is None or not len(support) else np.asarray(support, float)
    d_sp = cKDTree(held).query(s, workers=1)[0]
    up = solid.face_normals[faces][:, 2] > 0.7  # facing up within 45 degrees: a top, or a visual hull's roof over it
    return {
        "stereo_points": len(points),
        "tolerance_mm": 1000 * tol,
        "stereo_off_surface": round(float(np.mean(d_ps > tol)), 4),
        "surface_unsupported": round(float(np.mean(d_sp > tol)), 4),
        "top_unsupported": round(float(np.mean(d_sp[up] > tol)), 4) if up.any() else None,
        "median_stereo_to_surface_mm": round(1000 * float(np.median(d_ps)), 3),
        "median_surface_to_stereo_mm": round(1000 * float(np.median(d_sp)), 3),
        "median_stereo_depth_inside_mm": round(-1000 * float(np.median(signed)), 3),
        "stereo_inside_1mm": round(float(np.mean(signed < -0.001)), 4),
    }


def footprint_shift(mesh: trimesh.Trimesh) -> np.ndarray:
    """(3,) metres: where an asset's origin is in ``mesh``'s frame: the centre of its bounds in x and y (the
    footprint centre), its lowest point in z. Every asset's frame has it at the origin (`assets import`,
    `reconstruct run`)."""
    lo, hi = mesh.bounds
    return np.array([(lo[0] + hi[0]) / 2, (lo[1] + hi[1]) / 2, lo[2]])


def in_asset_frame(mesh: trimesh.Trimesh) -> tuple[trimesh.Trimesh, np.ndarray]:
    """(a copy of ``mesh`` in an asset's frame, the shift taken off (3,) metres). A reference is compared in it:
    a mesh file is often centred at the origin, or stood wherever the capture put it (a perfect reconstruction
    of a capsule measured 12 mm Chamfer and F@2mm 0.07 against its own file, 22 mm lower)."""
    shift = footprint_shift(mesh)
    moved = mesh.copy()
    moved.apply_translation(-shift)
    return moved, shift


def turned_reference(asset: trimesh.Trimesh, reference: trimesh.Trimesh, name: str, bound: float = 0.15) -> str | None:
    """A warning where the two meshes' extents agree only in another order of the axes (each within ``bound``):
    the reference is then most likely turned (y up, or lying on another side), and the figures measure the turn,
    not the shape. None when the extents agree axis by axis, or differ in size (a shape error: the figures say it)."""
    a, r = np.asarray(asset.extents), np.asarray(reference.extents)
    if np.all(np.abs(a - r) <= bound * r) or not np.all(np.abs(np.sort(a) - np.sort(r)) <= bound * np.sort(r)):
        return None
    mm = lambda e: " x ".join(f"{1000 * v:.0f}" for v in e)  # noqa: E731
    return (
        f"the asset is {mm(a)} mm (x, y, z) and {name} {mm(r)} mm: the same sizes along other axes, so the reference "
        "is probably turned (y up, or lying on another side) and these figures measure the turn, not the shape; "
        "give the reference z up, turned about z as it stood on the board"
    )


def reference_metrics(
    asset: trimesh.Trimesh,
    reference: trimesh.Trimesh,
    name: str,
    cfg: EvalConfig,
    asset_from_reference: np.ndarray | None = None,
) -> dict:
    """:func:`compare_meshes` of ``asset`` (in its asset frame) and ``reference``: placed by
    ``asset_from_reference`` (4, 4) where the photos were a capture of it, which knows where it stood (the strict
    comparison: a reconstruction off its true place measures so), else both with their footprint centres at the
    origin (:func:`in_asset_frame`; the reference's shift is recorded as ``reference_shift_mm``). ``frame`` says
    which; a warning (:func:`turned_reference`) where the reference seems turned."""
    if asset_from_reference is not None:
        a, ref = asset, reference.copy()
        ref.apply_transform(np.asarray(asset_from_reference, float))
        metrics = compare_meshes(a, ref, cfg)
        metrics["frame"] = "the capture's placement of the reference"
    else:
        a, _ = in_asset_frame(asset)
        ref, shift = in_asset_frame(reference)
        metrics = compare_meshes(a, ref, cfg)
        metrics["frame"] = "footprint centres at the origin"
        metrics["reference_shift_mm"] = [round(1000 * float(v), 3) for v in shift]
    if (warning := turned_reference(a, ref, name)) is not None:
        metrics["warnings"] = [warning]
    return metrics


def capture_placement(asset_dir: Path) -> np.ndarray | None:
    """(4, 4) pose of the captured mesh in the asset's frame, where the asset was reconstructed from a
    `reconstruct capture` photo set (``asset.json``: ``reconstruction.capture_asset_from_object``), else None."""
    record = Path(asset_dir) / "asset.json"
    if not record.is_file():
        return None
    from graspkit.files import read_json

    placed = (read_json(record, "asset record").get("reconstruction") or {}).get("capture_asset_from_object")
    m = np.asarray(placed, float) if placed is not None else None
    return m if m is not None and m.shape == (4, 4) and np.isfinite(m).all() else None


def evaluate(asset_dir: Path, reference: Path, out: Path | None = None, cfg: EvalConfig = EvalConfig()) -> dict:
    """Compare an asset folder's watertight mesh with ``reference`` (both in an asset's frame: footprint centre at
    the origin, bottom at z = 0; see :func:`in_asset_frame`); write JSON to ``out`` if given."""
    asset, ref = load_mesh(asset_mesh_path(asset_dir)), load_mesh(Path(reference))
    check_reference_units(ref, reference, float(np.max(asset.extents)))
    metrics = reference_metrics(asset, ref, Path(reference).name, cfg, capture_placement(asset_dir))
    metrics["asset"] = Path(asset_dir).name
    metrics["reference"] = Path(reference).name
    if out is not None:
        write_text(Path(out), dumps({**metrics, "config": cfg, "provenance": provenance()}))
    return metrics


def format_metrics(metrics: dict) -> str:
    """The headline metrics as one line of JSON."""
    keys = ("chamfer_mm", "fscore_2mm", "fscore_5mm", "volume_error", "volume_change", "watertight")
    return json.dumps({k: metrics.get(k) for k in keys})

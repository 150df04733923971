"""Stereo free space stops at a surface other depth maps hold (reconstruct.hull.carve_sets).

A 60 mm box seen by a ring of cameras, its silhouettes and depth maps made exactly (Open3D ray casting), and two
depth maps that agree on a false match 15 mm behind the front face, as a striped can's one stripe off do.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

o3d = pytest.importorskip("open3d")

import trimesh  # noqa: E402

from reconstruct.dense import StereoDepth  # noqa: E402
from reconstruct.hull import HullConfig, PhotoSet, carve_sets  # noqa: E402

W, H, F = 320, 240, 300.0  # 1 mm a pixel at 0.3 m, as the photos have it
K = np.array([[F, 0, W / 2], [0, F, H / 2], [0, 0, 1.0]])


def _look_at(eye: np.ndarray, target: np.ndarray) -> np.ndarray:
    """world_from_camera (4, 4), OpenCV axes (z forward, y down)."""
    z = (target - eye) / np.linalg.norm(target - eye)
    x = np.cross(z, [0.0, 0.0, 1.0])
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    out = np.eye(4)
    out[:3, :3] = np.column_stack([x, y, z])
    out[:3, 3] = eye
    return out


def _render(box: trimesh.Trimesh, pose: np.ndarray) -> np.ndarray:
    """(H, W) depth (z in the camera, metres, 0 = none) of ``box`` seen from ``pose``."""
    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(o3d.core.Tensor(box.vertices.astype(np.float32)), o3d.core.Tensor(box.faces.astype(np.uint32)))
    v, u = np.mgrid[:H, :W]
    dirs = np.stack([(u - W / 2) / F, (v - H / 2) / F, np.ones_like(u, float)], -1).reshape(-1, 3)
    world = dirs @ pose[:3, :3].T
    rays = np.hstack([np.broadcast_to(pose[:3, 3], world.shape), world]).astype(np.float32)
    t = scene.cast_rays(o3d.core.Tensor(rays))["t_hit"].numpy().reshape(H, W)
    return np.where(np.isfinite(t), t, 0.0).astype(np.float32)  # t along a ray of unit z: the depth


def _carve(stops: bool, false_maps: bool = True) -> trimesh.Trimesh:
    box = trimesh.creation.box(extents=(0.06, 0.06, 0.06))
    box.apply_translation([0, 0, 0.03])
    poses = {}
    for k, a in enumerate(np.linspace(0, 2 * np.pi, 12, endpoint=False)):
        eye = np.array([0.3 * np.cos(a), 0.3 * np.sin(a), 0.2])
        poses[f"view_{k:03d}.png"] = _look_at(eye, np.array([0.0, 0.0, 0.03]))
    depths = {n: _render(box, p) for n, p in poses.items()}
    sils = {n: d > 0 for n, d in depths.items()}
    grey = np.zeros((H, W, 3), np.uint8)
    stereo = [StereoDepth(n, depths[n], grey, K, poses[n]) for n in list(poses)[:6]]
    # Two maps agree on a false match: 15 mm behind the face, in a central patch.
    for n in list(poses)[:2] if false_maps else []:
        wrong = depths[n].copy()
        wrong[H // 2 - 24 : H // 2 + 24, W // 2 - 24 : W // 2 + 24] += 0.015
        stereo.append(StereoDepth(n + "_wrong", wrong, grey, K, poses[n]))
    surface, _ = trimesh.sample.sample_surface(box, 20_000, seed=0)
    ps = PhotoSet(images=None, K=K, radial=0.0, poses=poses, stereo=stereo, object_points=surface)
    cfg = dataclasses.replace(HullConfig(), voxel=0.001, taubin=0, free_stops_at_held=stops)
    mesh, used = carve_sets([ps], cfg, silhouettes=[sils])
    assert used == 12
    return mesh


def test_a_false_match_behind_a_held_surface_does_not_carve_it():
    right = _carve(stops=False, false_maps=False).volume  # the hull of 12 views, carved by the right maps alone
    # With right maps only, the stop costs a little carving where a face is seen at a grazing angle (its z-buffer
    # of held voxels is a pixel nearer there): 0.75% of this box at the default 3 mm tolerance.
    assert _carve(stops=True, false_maps=False).volume == pytest.approx(right, rel=0.01)
    kept = _carve(stops=True).volume
    carved = _carve(stops=False).volume
    # Without the stop the two agreeing false maps dig a pocket into the front face; with it, they cannot.
    assert carved < right - 0.03 * 0.06**3
    assert kept == pytest.approx(right, rel=0.01)


def test_the_hull_moves_onto_the_stereo_that_supports_it_and_nowhere_else():
    """A hull 0.8 mm proud of a box (where free space stopped short), stereo points on two of its walls: those
    walls move onto them, the unsupported ones stay, the cap stays on the board; no points, no change."""
    from reconstruct.hull import snap_to_stereo

    box = trimesh.creation.box((0.06, 0.04, 0.08))
    box.apply_translation([0, 0, 0.04])
    hull = trimesh.creation.box((0.0616, 0.0416, 0.0808)).subdivide_to_size(0.002)
    hull.apply_translation([0, 0, 0.0404])
    hull.vertices[np.abs(hull.vertices[:, 2]) < 1e-6, 2] = 0.0
    rng = np.random.default_rng(0)
    walls = np.c_[rng.uniform(-0.03, 0.03, 4000), rng.uniform(-0.02, 0.02, 4000), rng.uniform(0.005, 0.075, 4000)]
    walls[:2000, 1], walls[2000:, 0] = 0.02, 0.03  # the +y and +x walls
    walls += rng.normal(0, 0.0002, walls.shape)  # stereo's noise
    cfg = HullConfig(snap_radius=0.003)
    moved, facts = snap_to_stereo(hull, walls, cfg)
    assert facts["supported"] > 0
    assert facts["median_offset_mm"] < -0.3, facts
    v = moved.vertices
    middle = (np.abs(v[:, 2] - 0.04) < 0.02) & (np.abs(v[:, 0]) < 0.02)  # of the +y wall, away from its edges
    assert np.abs(v[middle & (v[:, 1] > 0.01), 1] - 0.02).max() < 3e-4
    middle = (np.abs(v[:, 2] - 0.04) < 0.02) & (np.abs(v[:, 1]) < 0.01)  # of the +x wall
    assert np.abs(v[middle & (v[:, 0] > 0.02), 0] - 0.03).max() < 3e-4
    assert v[:, 1].min() == pytest.approx(-0.0208, abs=1e-6)  # the -y wall had no stereo: it stays
    assert v[:, 2].min() == 0.0
    assert moved.is_watertight
    same, none = snap_to_stereo(hull, walls[:5], cfg)
    assert none["supported"] == 0
    assert np.array_equal(same.vertices, hull.vertices)


def _proud_box(proud: float) -> tuple[trimesh.Trimesh, trimesh.Trimesh]:
    """(the true 60 x 40 x 80 mm box on the board, a hull ``proud`` metres larger on every face but the bottom)."""
    box = trimesh.creation.box((0.06, 0.04, 0.08))
    box.apply_translation([0, 0, 0.04])
    hull = trimesh.creation.box((0.06 + 2 * proud, 0.04 + 2 * proud, 0.08 + proud)).subdivide_to_size(0.002)
    hull.apply_translation([0, 0, (0.08 + proud) / 2])
    hull.vertices[np.abs(hull.vertices[:, 2]) < 1e-6, 2] = 0.0
    return box, hull


def test_a_solid_that_agrees_with_its_stereo_settles_onto_it_by_one_offset():
    """A hull 0.5 mm proud of a box (free space stops short of the stereo) with stereo on its walls and top: one
    inward offset of the median depth brings it onto the box (volume within 1%, the cap on the board). Stereo that
    disagrees with it (30% of the points 10 mm off: a striped can's false matches), a hull far too large, or the
    option off: no move."""
    from reconstruct.pipeline import ReconstructConfig, settle_on_stereo, surface_warnings

    box, hull = _proud_box(0.0005)
    rng = np.random.default_rng(1)
    stereo, faces = trimesh.sample.sample_surface(box, 6000, seed=2)
    stereo = stereo[box.face_normals[faces][:, 2] > -0.5]  # no stereo under the object
    stereo += rng.normal(0, 0.0002, stereo.shape)
    cfg = ReconstructConfig(name="box")  # on by default
    settled, agreement = settle_on_stereo(hull, stereo, stereo, cfg)
    assert agreement["inset_mm"] == pytest.approx(0.5, abs=0.1), agreement
    assert abs(agreement["median_stereo_depth_inside_mm"]) < 0.1
    assert settled.is_watertight
    assert settled.volume == pytest.approx(box.volume, rel=0.01)
    assert hull.volume > 1.025 * box.volume  # the proud hull was 3% too large
    assert settled.vertices[:, 2].min() == 0.0
    assert np.ptp(settled.vertices[np.abs(settled.vertices[:, 2]) < 1e-9, 2]) == 0.0  # the cap stays on z = 0

    wrong = stereo.copy()
    wrong[: len(wrong) * 3 // 10] *= 1.25  # 30% of the points 10 mm or more off the surface
    same, agreement = settle_on_stereo(hull, wrong, wrong, cfg)
    assert agreement["stereo_off_surface"] > cfg.max_stereo_off_surface
    assert "inset_mm" not in agreement
    assert same is hull
    off = dataclasses.replace(cfg, hull=HullConfig(inset_to_stereo=False))
    assert settle_on_stereo(hull, stereo, stereo, off)[0] is hull
    # 2.5 mm proud: more than free space leaves, so the silhouettes are too wide; the solid stays, and warns.
    _, wide = _proud_box(0.0025)
    same, agreement = settle_on_stereo(wide, stereo, stereo, cfg)
    assert same is wide
    assert agreement["median_stereo_depth_inside_mm"] > cfg.max_stereo_depth_inside_mm
    assert any("too large all round" in w for w in surface_warnings(agreement, cfg))

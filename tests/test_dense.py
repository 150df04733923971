"""Dense surface (SGBM pairs fused in a TSDF) and its cleaning into a watertight mesh, against the reference."""

import json
from pathlib import Path

import numpy as np
import pytest

import assets
from reconstruct.capture import CaptureConfig, capture
from reconstruct.evaluate import EvalConfig, compare_meshes

pytest.importorskip("open3d")


def test_fused_surface_lies_on_the_reference(tmp_path):
    from reconstruct.dense import DenseConfig, fuse

    cfg = CaptureConfig(width=640, height=480, elevations_deg=(25.0, 50.0), views_per_ring=24, seed=2)
    photos = capture(cfg, assets.ROOT / "cola" / "meshes" / "cola.obj", tmp_path / "photos")
    views = json.loads((photos / "cameras.json").read_text())["views"]
    poses = {Path(v["image"]).name: np.array(v["world_from_camera"]) for v in views}
    mesh, used = fuse(photos / "images", np.array(views[0]["K"]), 0.0, poses, DenseConfig(baseline=(0.05, 0.20)))
    assert used >= 20
    big = max(mesh.split(only_watertight=False), key=lambda m: len(m.faces))
    m = compare_meshes(big, assets.watertight_mesh("cola"), EvalConfig(samples=20_000))
    # What is fused lies on the can (precision); the hidden bottom keeps recall lower until cleaning closes it.
    assert m["precision_2mm"] > 0.8
    assert m["fscore_5mm"] > 0.7
    from reconstruct.clean import clean_mesh

    solid = clean_mesh(mesh)
    assert solid.is_watertight
    assert solid.bounds[0, 2] == pytest.approx(0.0, abs=1e-6)  # stands on the board plane
    c = compare_meshes(solid, assets.watertight_mesh("cola"), EvalConfig(samples=20_000))
    assert c["recall_2mm"] > m["recall_2mm"]  # the closed bottom is found
    assert c["chamfer_mm"] < 2.5
    assert c["volume_error"] < 0.10

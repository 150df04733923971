"""`reconstruct run` end to end on a small capture, and its one-line errors on bad input."""

from __future__ import annotations

import json
import shutil

import mujoco
import numpy as np
import pytest

import assets
from reconstruct.capture import CaptureConfig, capture
from reconstruct.cli import main as cli

pytest.importorskip("open3d")
pytest.importorskip("pycolmap")


@pytest.fixture(scope="module")
def photos(tmp_path_factory):
    cfg = CaptureConfig(width=640, height=480, elevations_deg=(25.0, 50.0), views_per_ring=24, seed=2)
    return capture(cfg, assets.ROOT / "cola" / "meshes" / "cola.obj", tmp_path_factory.mktemp("cap") / "photos")


def test_run_makes_an_asset_that_compiles_rests_upright_and_is_close_to_the_reference(photos, tmp_path):
    out = tmp_path / "cola_rec"
    ref = assets.ROOT / "cola" / "meshes" / "cola_watertight.obj"
    assert (
        cli(["run", str(photos), "--name", "cola", "--out", str(out), "--density", "890", "--reference", str(ref)]) == 0
    )
    facts = json.loads((out / "asset.json").read_text())
    rec = facts["reconstruction"]
    assert rec["registered"] == rec["photos"] == 48
    q = facts["quality_vs_reference"]
    assert rec["surface"] == "hull"
    assert rec["silhouettes"] == 48
    assert q["watertight"]
    assert q["chamfer_mm"] < 1.0  # 0.64 mm here; 1.57 mm with the Poisson surface of the stereo alone
    assert q["volume_error"] < 0.05
    assert "reconstructed from 48 photos" in (out / "README.md").read_text()
    # The asset tests of the foundation: compiles, rests upright on a plane, convex hulls.
    model = mujoco.MjModel.from_xml_path(str(out / "scene.xml"))
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    body = model.body("cola").id
    z0 = data.xpos[body][2]
    for _ in range(1000):
        mujoco.mj_step(model, data)
    up = data.xmat[body].reshape(3, 3)[:, 2]
    assert up[2] > 0.99  # still upright
    assert abs(data.xpos[body][2] - z0) < 0.01
    assert facts["hull_count"] >= 1
    assert facts["hull_volume_ratio"] <= facts["hull_volume_ratio_max"]


def _run_error(args, capsys) -> str:
    assert cli(args) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1
    return err


def test_bad_inputs_give_one_line_errors_and_no_asset(photos, tmp_path, capsys):
    out = tmp_path / "asset"
    empty = tmp_path / "empty"
    empty.mkdir()
    assert "no JPEG or PNG photos" in _run_error(["run", str(empty), "--name", "x", "--out", str(out)], capsys)
    few = tmp_path / "few"
    few.mkdir()
    for p in sorted((photos / "images").iterdir())[:5]:
        shutil.copy(p, few / p.name)
    assert "only 5 photos" in _run_error(["run", str(few), "--name", "x", "--out", str(out)], capsys)
    corrupt = tmp_path / "corrupt"
    shutil.copytree(photos / "images", corrupt)
    (corrupt / sorted(p.name for p in corrupt.iterdir())[3]).write_bytes(b"not a png")
    assert "cannot read the photo" in _run_error(["run", str(corrupt), "--name", "x", "--out", str(out)], capsys)
    noise = tmp_path / "noise"
    noise.mkdir()
    import cv2

    rng = np.random.default_rng(0)
    for k in range(14):  # no board, nothing SfM can tie together
        cv2.imwrite(str(noise / f"{k:03d}.png"), rng.integers(0, 255, (240, 320, 3), dtype=np.uint8))
    err = _run_error(["run", str(noise), "--name", "x", "--out", str(out)], capsys)
    assert "structure from motion registered" in err or "board was found" in err
    assert not out.exists()

"""`reconstruct run` end to end on a small capture, and its one-line errors on bad input."""

from __future__ import annotations

import json
import shutil
import signal
import subprocess
import sys
import time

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
    cfg = CaptureConfig(seed=2)  # the defaults `reconstruct capture` takes (issue 19: they must suit `run`)
    assert (cfg.width, cfg.height, cfg.elevations_deg, cfg.views_per_ring) == (640, 480, (25.0, 50.0), 24)
    return capture(cfg, assets.ROOT / "cola" / "meshes" / "cola.obj", tmp_path_factory.mktemp("cap") / "photos")


@pytest.mark.slow
def test_run_makes_an_asset_that_compiles_rests_upright_and_is_close_to_the_reference(photos, tmp_path):
    out = tmp_path / "cola_rec"
    ref = assets.ROOT / "cola" / "meshes" / "cola_watertight.obj"
    assert (
        cli(["run", str(photos), "--name", "cola", "--out", str(out), "--density", "890", "--reference", str(ref)]) == 0
    )
    facts = json.loads((out / "asset.json").read_text())
    rec = facts["reconstruction"]
    assert rec["registered"] == rec["photos"] == 48
    assert facts["reconstruct_config"]["density"] == 890  # the resolved config is recorded
    assert facts["reconstruct_config"]["dense"]["agree_maps"] == 1
    # Run-dependent stage times stay out of asset.json (issue 19 bug 5), in timing.json beside it.
    assert "seconds" not in rec
    assert json.loads((out / "timing.json").read_text())["seconds"]["sfm_s"] > 0
    q = facts["quality_vs_reference"]
    assert rec["surface"] == "hull"
    assert rec["silhouettes"] == 48
    assert q["watertight"]
    assert q["chamfer_mm"] < 1.0  # 0.58 mm here; 1.57 mm with the Poisson surface of the stereo alone
    assert q["volume_error"] < 0.05
    adjusted = rec["board_adjustment"]  # the bundle adjustment with the board's corners
    assert adjusted["corners"] >= 20
    assert adjusted["corner_error_px"][1] < 0.5 * adjusted["corner_error_px"][0]
    true_focal = json.loads((photos / "cameras.json").read_text())["views"][0]["K"][0][0]
    assert abs(adjusted["focal_px"][1] / true_focal - 1) < abs(adjusted["focal_px"][0] / true_focal - 1)
    readme = (out / "README.md").read_text()
    assert "reconstructed from 48 photos" in readme
    assert "bundle adjustment with the board" in readme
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


def test_a_run_says_its_stages_and_sigterm_during_sfm_stops_it_at_once(photos, tmp_path):
    """`reconstruct run` took minutes without a line, and SIGTERM waited for COLMAP's step to return."""
    out = tmp_path / "a"
    proc = subprocess.Popen(
        [sys.executable, "-m", "reconstruct.cli", "run", str(photos), "--name", "cola", "--out", str(out)],
        stderr=subprocess.PIPE,
        text=True,
    )
    lines = []
    while "structure from motion (COLMAP) of the 48 photos" not in (line := proc.stderr.readline()):
        assert line, lines
        lines.append(line)
    time.sleep(2.0)  # inside COLMAP's feature extraction or matching
    assert proc.poll() is None
    t0 = time.perf_counter()
    proc.send_signal(signal.SIGTERM)
    err = proc.stderr.read()
    proc.wait(timeout=120)
    assert time.perf_counter() - t0 < 3.0
    assert proc.returncode == 143, err
    assert err.strip().splitlines()[-1].startswith("reconstruct: terminated (SIGTERM)")
    assert not out.exists()


def _run_error(args, capsys) -> str:
    assert cli(args) == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert all(line.endswith(" ...") for line in lines[:-1]), lines  # the stages begun, then one error line
    assert lines[-1].startswith("reconstruct: error: ")
    return lines[-1]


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
    err = _run_error(["run", str(photos), "--turned-over", str(empty), "--name", "x", "--out", str(out)], capsys)
    assert "no JPEG or PNG photos" in err
    err = _run_error(["run", str(photos), "--board-weight", "-1", "--name", "x", "--out", str(out)], capsys)
    assert "--board-weight must be 0..100" in err
    sparse = tmp_path / "sparse"  # 12 of the 48 photos, 60 degrees apart: no stereo neighbours
    (sparse / "images").mkdir(parents=True)
    for k in range(0, 48, 4):
        shutil.copy(photos / "images" / f"view_{k:03d}.png", sparse / "images")
    err = _run_error(
        ["run", str(sparse), "--poses", str(photos / "cameras.json"), "--name", "x", "--out", str(out)], capsys
    )
    assert "stereo matched only 0 neighbour pairs among the 12 photos" in err
    assert "24 or more views a ring" in err
    noise = tmp_path / "noise"
    noise.mkdir()
    import cv2

    rng = np.random.default_rng(0)
    for k in range(14):  # no board, nothing SfM can tie together
        cv2.imwrite(str(noise / f"{k:03d}.png"), rng.integers(0, 255, (240, 320, 3), dtype=np.uint8))
    err = _run_error(["run", str(noise), "--name", "x", "--out", str(out)], capsys)
    assert "the ChArUco board (9x7, DICT_5X5_100) shows in only 0 of 14 photos" in err  # before SfM
    assert not out.exists()


def _hidden_under(mesh, step: float = 0.002, margin: float = 0.003) -> np.ndarray:
    """Grid points outside ``mesh``, more than ``margin`` from its surface, with the mesh straight above
    them: the space under the handset's bar that no photo of it lying upright looks into."""
    import trimesh

    lo, hi = mesh.bounds
    axes = [np.arange(lo[0], hi[0], step), np.arange(lo[1], hi[1], step), np.arange(lo[2] + step / 2, hi[2], step)]
    grid = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 3)
    out = grid[~mesh.contains(grid)]
    out = out[np.abs(trimesh.proximity.signed_distance(mesh, out)) > margin]
    return out[mesh.ray.intersects_any(out, np.tile([0.0, 0.0, 1.0], (len(out), 1)))]


@pytest.mark.slow
def test_photos_of_the_handset_upside_down_carve_the_space_under_its_bar(tmp_path):
    """Two photo sets (known poses, so no SfM here): the upright one alone cannot see under the bar;
    registered to it, the upside-down one carves it. Measured at 44999ad with the upright set alone:
    8.0% of that space left filled, volume error 9.2%, F@2mm 0.875; with both sets 0.2%, 3.0%, 0.950
    (the upright-only run is not repeated here: it doubled the test's 7 min)."""
    import trimesh

    from reconstruct.pipeline import ReconstructConfig, reconstruct_asset

    mesh = assets.ROOT / "handset" / "meshes" / "handset.obj"
    ref = assets.ROOT / "handset" / "meshes" / "handset_watertight.obj"
    base = {"width": 640, "height": 480, "elevations_deg": (25.0, 50.0), "views_per_ring": 16}
    up = capture(CaptureConfig(**base, seed=2), mesh, tmp_path / "up")
    down = capture(
        CaptureConfig(**base, seed=3, turned_over=True, yaw_deg=35.0, offset=(0.015, -0.01)), mesh, tmp_path / "down"
    )
    cfg = ReconstructConfig(name="handset", density=600.0)
    two = reconstruct_asset(
        cfg,
        up,
        tmp_path / "two",
        reference=ref,
        known_poses=up / "cameras.json",
        turned_over=down,
        turned_over_poses=down / "cameras.json",
    )
    side = two["reconstruction"]["turned_over"]
    assert side["registered"] == 32
    assert side["registration_fitness"] > 0.5
    # The registration against the truth: the reference placed by both transforms.
    truth = np.linalg.inv(np.array(json.loads((down / "cameras.json").read_text())["world_from_object"]))
    est = np.array(side["first_from_second"])
    v = assets.watertight_mesh("handset").vertices
    assert np.abs((v @ est[:3, :3].T + est[:3, 3]) - (v @ truth[:3, :3].T + truth[:3, 3])).max() < 0.002
    hidden = _hidden_under(assets.watertight_mesh("handset"))
    assert len(hidden) > 5000  # 8572 points: a real space, 2 mm apart
    solid = trimesh.load(tmp_path / "two" / "meshes" / "handset_watertight.obj", force="mesh")
    assert solid.contains(hidden).mean() < 0.02  # 0.080 from the upright photos alone
    q2 = two["quality_vs_reference"]
    assert q2["volume_error"] < 0.04  # 0.092 from the upright photos alone
    assert q2["fscore_2mm"] > 0.92  # 0.875 from the upright photos alone
    assert two["reconstruction"]["silhouettes"] == 64
    readme = (tmp_path / "two" / "README.md").read_text()
    assert "upside down" in readme
    facts = json.loads((tmp_path / "two" / "asset.json").read_text())
    assert facts["hull_volume_ratio"] <= facts["hull_volume_ratio_max"]


@pytest.mark.slow
def test_an_object_standing_off_the_boards_centre_gets_its_origin_at_its_footprint(tmp_path):
    """The asset stayed in the board's frame: a cola photographed 40 mm off the board's centre had its origin 40 mm
    beside it, and scenes place objects by their origin. Its reference file (the mesh the capture placed) is
    measured in the asset's frame, wherever it stood."""
    cfg = CaptureConfig(seed=5, offset=(0.04, -0.03))
    photos = capture(cfg, assets.ROOT / "cola" / "meshes" / "cola.obj", tmp_path / "photos")
    out = tmp_path / "cola_rec"
    ref = assets.ROOT / "cola" / "meshes" / "cola_watertight.obj"
    assert cli(["run", str(photos), "--name", "cola", "--out", str(out), "--reference", str(ref)]) == 0
    facts = json.loads((out / "asset.json").read_text())
    assert facts["reconstruction"]["origin_on_board_mm"][:2] == pytest.approx([40.0, -30.0], abs=1.5)
    lo, hi = trimesh_bounds(out / "meshes" / "cola_watertight.obj")
    assert np.abs((lo[:2] + hi[:2]) / 2).max() < 1e-6  # the footprint centre is the origin
    assert abs(lo[2]) < 1e-6
    q = facts["quality_vs_reference"]
    assert q["frame"] == "the capture's placement of the reference"  # where the cola truly stood
    assert q["chamfer_mm"] < 1.0  # 40 mm off before the frame
    assert q["fscore_2mm"] > 0.9
    assert "stood at (" in (out / "README.md").read_text()
    # `reconstruct evaluate` of the asset places the reference as the capture did, from asset.json
    metrics = tmp_path / "m.json"
    assert cli(["evaluate", str(out), "--reference", str(ref), "--out", str(metrics)]) == 0
    again = json.loads(metrics.read_text())
    assert again["frame"] == q["frame"]
    assert again["chamfer_mm"] == pytest.approx(q["chamfer_mm"], abs=0.01)


def trimesh_bounds(path):
    import trimesh

    return trimesh.load(path, force="mesh").bounds

"""SfM with pycolmap on a small synthetic capture, scaled to metres by the ChArUco board."""

import json
from pathlib import Path

import numpy as np
import pytest

import assets
from graspkit.charuco import BoardConfig
from reconstruct.capture import CaptureConfig, capture
from reconstruct.sfm import adjust_to_board, align_to_board, detect_board, run_sfm, umeyama

pytest.importorskip("pycolmap")


def test_umeyama_recovers_a_similarity():
    rng = np.random.default_rng(0)
    src = rng.normal(size=(20, 3))
    q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    rot = q * np.sign(np.linalg.det(q))
    dst = 0.37 * src @ rot.T + [0.1, -0.2, 0.3]
    sim = umeyama(src, dst)
    assert sim.scale == pytest.approx(0.37)
    np.testing.assert_allclose(sim.rotation, rot, atol=1e-9)
    np.testing.assert_allclose(sim.apply(src), dst, atol=1e-9)
    rigid = umeyama(src, src @ rot.T + [0.1, -0.2, 0.3], with_scale=False)  # Kabsch
    assert rigid.scale == 1.0
    np.testing.assert_allclose(rigid.apply(src), src @ rot.T + [0.1, -0.2, 0.3], atol=1e-9)


def test_robust_similarity_ignores_a_flipped_board_pose():
    from reconstruct.sfm import robust_similarity

    rng = np.random.default_rng(1)
    src = rng.normal(size=(48, 3))
    dst = 0.4 * src + [0.0, 0.0, 0.5] + rng.normal(scale=0.0005, size=(48, 3))  # 0.5 mm noise
    dst[7] += [0.3, -0.5, 0.2]  # one PnP solution 60 cm off
    assert abs(umeyama(src, dst).scale / 0.4 - 1) > 0.01  # least squares alone is off by more than 1%
    sim, keep = robust_similarity(src, dst)
    assert sim.scale == pytest.approx(0.4, rel=1e-3)
    assert not keep[7]
    assert keep.sum() >= 46


def test_sfm_registers_the_capture_and_the_board_gives_metric_scale(tmp_path):
    cfg = CaptureConfig(width=640, height=480, elevations_deg=(30.0, 50.0), views_per_ring=8, seed=1)
    photos = capture(cfg, assets.ROOT / "cola" / "meshes" / "cola.obj", tmp_path / "photos")
    sfm = run_sfm(photos / "images", tmp_path / "sfm")
    assert len(sfm.world_from_camera) == sfm.n_images == 16  # every view registered
    assert sfm.mean_reprojection_error < 1.0
    al = align_to_board(sfm, photos / "images", BoardConfig.load(photos / "board.json"))
    assert al.n_views == 16
    truth = {
        Path(v["image"]).name: np.array(v["world_from_camera"])
        for v in json.loads((photos / "cameras.json").read_text())["views"]
    }
    names = sorted(sfm.world_from_camera)
    est = np.array([al.similarity.apply_pose(sfm.world_from_camera[n])[:3, 3] for n in names])
    tru = np.array([truth[n][:3, 3] for n in names])
    assert np.abs(est - tru).max() < 0.01  # camera centres within 1 cm in metres
    d_est = np.linalg.norm(est[:, None] - est[None], axis=2)
    d_tru = np.linalg.norm(tru[:, None] - tru[None], axis=2)
    far = d_tru > 0.05
    assert np.abs(d_est[far] / d_tru[far] - 1).mean() < 0.01  # metric scale within 1%

    # The bundle adjustment with the board's corners fixed: closer to the truth than the similarity alone
    # (here: corner error 0.30 -> 0.07 px, focal error +0.52% -> +0.19%, camera centres 3.9 -> 1.3 mm RMS).
    board = BoardConfig.load(photos / "board.json")
    adjusted, report = adjust_to_board(sfm, al, detect_board(photos / "images", names, board), board)
    assert report is not None
    assert report.corners >= 20
    assert report.corner_error_after_px < 0.5 * report.corner_error_before_px
    true_focal = json.loads((photos / "cameras.json").read_text())["views"][0]["K"][0][0]
    assert abs(adjusted.K[0, 0] / true_focal - 1) < abs(sfm.K[0, 0] / true_focal - 1)
    after = np.array([adjusted.world_from_camera[n][:3, 3] for n in names])
    rms = lambda e: float(np.sqrt(np.mean(np.sum(e**2, axis=1))))  # noqa: E731
    assert rms(after - tru) < 0.6 * rms(est - tru)
    assert sfm.model.num_points3D() == len(sfm.points)  # the SfM model itself is left in SfM units
    np.testing.assert_allclose(sfm.model.points3D[next(iter(sfm.model.points3D))].xyz, sfm.points[0])

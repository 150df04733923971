"""SfM with pycolmap on a small synthetic capture, scaled to metres by the ChArUco board."""

import dataclasses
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


@pytest.mark.slow  # the edit loop (make test-fast) leaves it to make test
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

    # The same adjustment twice, to the last bit, also where Ceres would run on all cores (over 50,000
    # residuals: each corner sighting counted 100 times). On all cores the points differed from run to run.
    detections = detect_board(photos / "images", names, board)
    first, second = (adjust_to_board(sfm, al, detections, board, weight=100)[0] for _ in range(2))
    assert first.points.tobytes() == second.points.tobytes()
    assert all(np.array_equal(first.world_from_camera[n], second.world_from_camera[n]) for n in names)


def test_a_camera_model_that_does_not_fit_the_board_is_refused(tmp_path):
    """Issue 19's cereal box: 6.0 px corner error and focal 825 -> 753 px, written without a word before."""
    from graspkit.errors import UserError
    from reconstruct.pipeline import ReconstructConfig, check_board_fit
    from reconstruct.sfm import BoardAdjustment

    cfg = ReconstructConfig(name="box")
    tuned = BoardAdjustment(
        corners=48,
        observations=900,
        corner_error_before_px=0.36,
        corner_error_after_px=0.08,
        focal_before_px=515.9,
        focal_after_px=515.4,
    )
    check_board_fit(tuned, cfg, tmp_path)  # the cola's figures pass
    box = dataclasses.replace(
        tuned, corner_error_before_px=22.5, corner_error_after_px=6.0, focal_before_px=825.0, focal_after_px=753.0
    )
    with pytest.raises(UserError, match=r"6\.00 px off .* 825 -> 753 px \(8\.7%"):
        check_board_fit(box, cfg, tmp_path)
    focal_only = dataclasses.replace(tuned, focal_after_px=515.9 * 1.08)
    with pytest.raises(UserError, match="focal length moved"):
        check_board_fit(focal_only, cfg, tmp_path)


@pytest.mark.slow  # the edit loop (make test-fast) leaves it to make test
def test_portrait_stored_and_tagged_photos_register_with_the_rest(tmp_path):
    """Issue 19: COLMAP dropped photos of another orientation (CAMERA_SINGLE_DIM_ERROR) without a word;
    OpenCV and COLMAP disagree on EXIF-tagged ones. Prepared, all 16 register and see the board."""
    import cv2
    from PIL import Image

    from reconstruct.photos import prepare_photos

    cfg = CaptureConfig(width=640, height=480, elevations_deg=(30.0, 50.0), views_per_ring=8, seed=1)
    photos = capture(cfg, assets.ROOT / "cola" / "meshes" / "cola.obj", tmp_path / "photos")
    mixed = tmp_path / "mixed"
    mixed.mkdir()
    names = []
    for k, src in enumerate(sorted((photos / "images").glob("*.png"))):
        img = cv2.imread(str(src))
        name = f"IMG_{k:04d}.jpg"
        exif = Image.Exif()
        if k % 4 == 1:  # stored portrait, as an editor saves a turned photo
            img = cv2.rotate(img, cv2.ROTATE_90_CLOCKWISE)
        elif k % 4 == 2:  # stored landscape with a "turn to show" tag
            exif[0x0112] = 8
        Image.fromarray(img[..., ::-1]).save(mixed / name, quality=95, exif=exif.tobytes())
        names.append(name)
    prepared = prepare_photos(mixed, names, tmp_path / "scratch")
    assert len(prepared.turned) == 4
    sfm = run_sfm(prepared.folder, tmp_path / "sfm")
    assert len(sfm.world_from_camera) == 16
    board = BoardConfig.load(photos / "board.json")
    al = align_to_board(sfm, prepared.folder, board, detections=detect_board(prepared.folder, names, board))
    assert al.n_views == 16

"""reconstruct capture: the board in the photos gives back the true camera poses; same seed, same bytes."""

import json
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest

import assets
from graspkit.charuco import BoardConfig, corners_in_world, detect, estimate_pose
from reconstruct.capture import CaptureConfig, capture

CFG = CaptureConfig(width=640, height=480, elevations_deg=(30.0, 55.0), views_per_ring=2)
MESH = assets.ROOT / "cola" / "meshes" / "cola.obj"


@pytest.fixture(scope="module")
def photos(tmp_path_factory) -> Path:
    return capture(CFG, MESH, tmp_path_factory.mktemp("cap") / "photos")


def test_board_pose_from_each_photo_matches_the_truth(photos):
    views = json.loads((photos / "cameras.json").read_text())["views"]
    assert len(views) == CFG.n_views == 4
    board = BoardConfig.load(photos / "board.json")
    for v in views:
        img = cv2.cvtColor(cv2.imread(str(photos / v["image"])), cv2.COLOR_BGR2RGB)
        assert img.shape == (480, 640, 3)
        ids, _ = detect(board, img)
        assert len(ids) >= 10, f"{v['image']}: only {len(ids)} board corners seen"
        est = estimate_pose(board, img, np.array(v["K"]))
        truth = np.array(v["world_from_camera"])
        d_rot = est[:3, :3].T @ truth[:3, :3]
        assert np.degrees(np.arccos(np.clip((np.trace(d_rot) - 1) / 2, -1, 1))) < 0.2
        assert np.linalg.norm(est[:3, 3] - truth[:3, 3]) < 2e-3


def test_board_frame_maps_the_corners_onto_the_world_plane():
    cfg = BoardConfig()
    world = corners_in_world(cfg)
    w, h = cfg.size
    assert np.allclose(world[:, 2], 0)
    assert np.allclose(world.mean(axis=0)[:2], 0, atol=1e-6)  # centred (corners are float32)
    assert world[:, 0].max() - world[:, 0].min() == pytest.approx(w - 2 * cfg.square_length)
    assert world[:, 1].max() - world[:, 1].min() == pytest.approx(h - 2 * cfg.square_length)


def test_same_seed_same_bytes(photos, tmp_path):
    again = capture(CFG, MESH, tmp_path / "again")
    for name in ("images/view_000.png", "images/view_003.png", "cameras.json", "board.json", "capture.json"):
        assert (again / name).read_bytes() == (photos / name).read_bytes(), name


def _capture_cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "reconstruct.cli", "capture", *args], capture_output=True, text=True, check=False
    )


def test_cli_errors_are_one_line(tmp_path):
    missing = _capture_cli("--mesh", str(tmp_path / "no.obj"), "--out", str(tmp_path / "o"))
    assert missing.returncode == 2
    assert missing.stderr.strip().startswith("reconstruct: error: mesh")
    assert len(missing.stderr.strip().splitlines()) == 1
    meshes = assets.ROOT / "cola" / "meshes"
    no_uv = _capture_cli(
        "--mesh",
        str(meshes / "cola_watertight.obj"),
        "--texture",
        str(meshes / "cola.png"),
        "--out",
        str(tmp_path / "o"),
    )
    assert no_uv.returncode == 2
    assert "no texture coordinates" in no_uv.stderr
    assert not (tmp_path / "o").exists()


def test_turned_over_capture_stands_the_object_upside_down_where_asked(tmp_path):
    cfg = CaptureConfig(
        width=320,
        height=240,
        elevations_deg=(40.0,),
        views_per_ring=2,
        turned_over=True,
        yaw_deg=35.0,
        offset=(0.02, -0.01),
    )
    handset = assets.watertight_mesh("handset")
    tf = cfg.world_from_object(handset.vertices)
    assert np.allclose(tf[:3, :3] @ tf[:3, :3].T, np.eye(3))
    assert np.linalg.det(tf[:3, :3]) == pytest.approx(1.0)
    assert tf[:3, :3][2, 2] == pytest.approx(-1.0)  # upside down
    placed = handset.vertices @ tf[:3, :3].T + tf[:3, 3]
    assert placed[:, 2].min() == pytest.approx(0.0, abs=1e-9)  # its top now lies on the board
    assert placed[:, 2].max() == pytest.approx(np.ptp(handset.vertices[:, 2]), abs=1e-9)
    assert np.allclose(tf[:2, 3], [0.02, -0.01])
    photos = capture(cfg, assets.ROOT / "handset" / "meshes" / "handset.obj", tmp_path / "photos")
    meta = json.loads((photos / "cameras.json").read_text())
    assert np.allclose(meta["world_from_object"], tf)
    # The rendered object lies where the placed mesh projects (its pixels differ from an empty board's).
    view = meta["views"][0]
    empty = capture(
        CaptureConfig(width=320, height=240, elevations_deg=(40.0,), views_per_ring=2, offset=(1.0, 1.0)),
        assets.ROOT / "handset" / "meshes" / "handset.obj",
        tmp_path / "empty",
    )
    a = cv2.imread(str(photos / view["image"])).astype(int)
    b = cv2.imread(str(empty / view["image"])).astype(int)
    changed = np.abs(a - b).max(axis=2) > 40
    K, pose = np.array(view["K"]), np.array(view["world_from_camera"])
    cam = (placed - pose[:3, 3]) @ pose[:3, :3]
    uv = cam[:, :2] / cam[:, 2:] * [K[0, 0], K[1, 1]] + [K[0, 2], K[1, 2]]
    mask = np.zeros(changed.shape, np.uint8)
    cv2.fillConvexPoly(mask, cv2.convexHull(np.round(uv).astype(np.int32)), 1)
    assert changed.sum() > 200
    assert (changed & (mask > 0)).sum() > 0.95 * changed.sum()


def _textured_box(folder: Path, with_mtl: bool) -> Path:
    """A 6 cm box with UVs; with_mtl: its MTL names a pure red texture in another folder (not <stem>.png)."""
    import trimesh

    folder.mkdir(parents=True, exist_ok=True)
    box = trimesh.creation.box((0.06, 0.06, 0.06))
    box.apply_translation([0, 0, 0.03])
    uv = (box.vertices[:, :2] - box.vertices[:, :2].min(0)) / 0.06
    if with_mtl:
        (folder / "paint").mkdir(exist_ok=True)
        cv2.imwrite(str(folder / "paint" / "red.png"), np.full((16, 16, 3), (0, 0, 255), np.uint8))
        (folder / "box.mtl").write_text("newmtl paint\nKd 1 1 1\nmap_Kd paint/red.png\n")
    lines = ["mtllib box.mtl", "usemtl paint"] if with_mtl else []
    lines += [f"v {x:.6f} {y:.6f} {z:.6f}" for x, y, z in box.vertices]
    lines += [f"vt {u:.6f} {v:.6f}" for u, v in uv]
    lines += [f"f {a + 1}/{a + 1} {b + 1}/{b + 1} {c + 1}/{c + 1}" for a, b, c in box.faces]
    (folder / "box.obj").write_text("\n".join(lines) + "\n")
    return folder / "box.obj"


def test_capture_paints_the_texture_the_mtl_names_and_says_when_there_is_none(tmp_path, capfd):
    """Issue 19: the OBJ's own map_Kd is the default texture; a mesh without one is grey, with a notice."""
    cfg = CaptureConfig(width=320, height=240, elevations_deg=(60.0,), views_per_ring=1)
    red = capture(cfg, _textured_box(tmp_path / "red", with_mtl=True), tmp_path / "photos_red")
    assert "notice" not in capfd.readouterr().err
    grey = capture(cfg, _textured_box(tmp_path / "grey", with_mtl=False), tmp_path / "photos_grey")
    assert "has no texture" in capfd.readouterr().err
    meta = json.loads((red / "cameras.json").read_text())
    view = meta["views"][0]
    K, pose = np.array(view["K"]), np.array(view["world_from_camera"])
    top = (np.array([[0.0, 0.0, 0.06]]) - pose[:3, 3]) @ pose[:3, :3]  # the box's top centre, in the camera
    x, y = (top[0, :2] / top[0, 2] * [K[0, 0], K[1, 1]] + [K[0, 2], K[1, 2]]).round().astype(int)
    b, g, r = cv2.imread(str(red / view["image"]))[y - 2 : y + 3, x - 2 : x + 3].reshape(-1, 3).mean(0)
    assert r > 2 * max(g, b)  # red paint on the box
    b, g, r = cv2.imread(str(grey / view["image"]))[y - 2 : y + 3, x - 2 : x + 3].reshape(-1, 3).mean(0)
    assert max(b, g, r) - min(b, g, r) < 25  # grey
    # An MTL with a colour and no image: the object has that colour, and nothing needs saying.
    plain = _textured_box(tmp_path / "blue", with_mtl=False)
    (plain.parent / "box.mtl").write_text("newmtl paint\nKd 0.05 0.1 0.9\nKs 0.8 0.8 0.8\nNs 800\n")
    plain.write_text("mtllib box.mtl\nusemtl paint\n" + plain.read_text())
    blue = capture(cfg, plain, tmp_path / "photos_blue")
    assert "notice" not in capfd.readouterr().err
    b, g, r = cv2.imread(str(blue / view["image"]))[y - 2 : y + 3, x - 2 : x + 3].reshape(-1, 3).mean(0)
    assert b > 2 * max(g, r)  # the MTL's blue


def test_a_realistic_capture_has_the_same_views_and_a_distortion_the_true_k1_removes(photos, tmp_path):
    """Exposure, white balance, k1 -0.08, JPEG, a textured table and clutter: the same cameras as the plain
    capture of the seed; the board is still found in every photo, and its pose comes back within the plain
    capture's tolerance once the photo is undistorted with the recorded k1 (and not without)."""
    real = capture(
        CaptureConfig.realistic(**{f: getattr(CFG, f) for f in ("elevations_deg", "views_per_ring")}),
        MESH,
        tmp_path / "r",
    )
    plain_views = json.loads((photos / "cameras.json").read_text())["views"]
    views = json.loads((real / "cameras.json").read_text())["views"]
    assert [v["world_from_camera"] for v in views] == [v["world_from_camera"] for v in plain_views]
    assert all(v["image"].endswith(".jpg") and v["radial_k1"] == -0.08 for v in views)
    board = BoardConfig.load(real / "board.json")
    for v, p in zip(views, plain_views, strict=True):
        img = cv2.cvtColor(cv2.imread(str(real / v["image"])), cv2.COLOR_BGR2RGB)
        plain = cv2.cvtColor(cv2.imread(str(photos / p["image"])), cv2.COLOR_BGR2RGB)
        assert np.abs(img.astype(int) - plain.astype(int)).mean() > 5  # not the plain photo
        K, truth = np.array(v["K"]), np.array(v["world_from_camera"])
        errors = []
        for image in (img, cv2.undistort(img, K, np.array([v["radial_k1"], 0, 0, 0]))):
            ids, _ = detect(board, image)
            assert len(ids) >= 10, f"{v['image']}: only {len(ids)} board corners seen"
            errors.append(np.linalg.norm(estimate_pose(board, image, K)[:3, 3] - truth[:3, 3]))
        assert errors[1] < 2e-3 < errors[0], errors  # the distortion is there, and k1 is its true value

"""``perception grasp``: DG-BCM with the shipped weights on one frame that scenegen renders here, read from the
files a camera or a dataset writes; the answer checked against the scene's ground truth."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest

pytest.importorskip("torch")

from perception.cli import NOT_FOUND
from perception.cli import main as perception
from scenegen.config import SceneConfig
from scenegen.scene import build_scene


@pytest.fixture(scope="module")
def frame(tmp_path_factory) -> Path:
    """A cluttered scene of two colas, a cup and distractors (no handset), analytic labels only."""
    cfg = SceneConfig(objects=("cola", "cup"), clutter=3, seed=5, grasp_trials=0, grasp_turned_trials=0)
    return build_scene(cfg, tmp_path_factory.mktemp("frame") / "scene")


def _run(*args) -> int:
    return perception(["grasp", *map(str, args)])


def _truth(scene: Path, name: str) -> np.ndarray:
    """(H, W) bool: the pixels of every instance of ``name`` in the scene's instance mask."""
    meta = json.loads((scene / "meta.json").read_text())
    mask = cv2.imread(str(scene / "instance_mask.png"), cv2.IMREAD_UNCHANGED)
    ids = [i["instance_id"] for i in meta["instances"] if i["name"] == name]
    assert ids, f"no {name} in the scene"
    return np.isin(mask, ids)


def test_the_grasp_lies_on_the_named_object_and_in_the_camera_frame(frame, tmp_path, capsys):
    out = tmp_path / "cup"
    assert _run("--rgb", frame / "rgb.png", "--depth", frame / "depth_noisy.tiff", "--target", "cup", "--rule", "mask",
                "--camera", frame / "camera.json", "--out", out) == 0  # fmt: skip
    assert "cup: grasp at pixel" in capsys.readouterr().out
    r = json.loads((out / "grasp.json").read_text())
    g = r["grasp"]
    assert r["found"]
    assert g["detection"]["label"] == "cup"
    assert _truth(frame, "cup")[round(g["y"]), round(g["x"])], "the grasp centre is not on the cup"
    # The camera-frame point: the pixel back-projected at the near surface under the rectangle, which in
    # world coordinates lies on the cup (within its radius of its axis, above the table).
    cam = json.loads((frame / "camera.json").read_text())
    p = np.asarray(g["camera_frame"]["point_m"])
    k = np.asarray(cam["K"])
    assert np.allclose((k @ p)[:2] / p[2], [g["x"], g["y"]], atol=1e-3)
    world = np.asarray(cam["world_from_camera"]) @ np.append(p, 1.0)
    meta = json.loads((frame / "meta.json").read_text())
    cup = next(i for i in meta["instances"] if i["name"] == "cup")
    assert np.linalg.norm(world[:2] - np.asarray(cup["pos"][:2])) < 0.07
    assert meta["config"]["table_height"] < world[2] < meta["config"]["table_height"] + 0.12
    axis = np.asarray(g["camera_frame"]["closing_axis"])
    assert abs(np.linalg.norm(axis) - 1) < 1e-5
    assert abs(axis[2]) < 1e-9
    assert 0.02 < g["camera_frame"]["width_m"] < 0.2
    assert r["provenance"]["weights"]["grasp"]["sha256"]
    assert r["provenance"]["weights"]["detector"]["sha256"]
    picture = cv2.imread(str(out / "overlay.png"))
    assert picture.shape == (480, 640, 3)
    assert np.abs(picture.astype(int) - cv2.imread(str(frame / "rgb.png")).astype(int)).max() > 100  # drawn on


def test_depth_as_float_tiff_npy_and_millimetre_png_give_one_answer(frame, tmp_path):
    """The same depth as cameras store it: float metres (TIFF, .npy) give the same bytes of grasp; the
    dataset's 16-bit millimetre PNG (read as mm by default) the same detection and a grasp within a few pixels."""
    depth = cv2.imread(str(frame / "depth.tiff"), cv2.IMREAD_UNCHANGED)
    np.save(tmp_path / "depth.npy", depth)
    answers = {}
    for name, path in (("tiff", frame / "depth.tiff"), ("npy", tmp_path / "depth.npy"), ("png", frame / "depth.png")):
        assert _run("--rgb", frame / "rgb.png", "--depth", path, "--target", "cola", "--out", tmp_path / name) == 0
        answers[name] = json.loads((tmp_path / name / "grasp.json").read_text())
    assert answers["tiff"]["grasp"] == answers["npy"]["grasp"]
    assert answers["png"]["inputs"]["depth_scale_m"] == 0.001
    a, b = answers["tiff"]["grasp"], answers["png"]["grasp"]
    assert a["detection"] == b["detection"]
    assert np.hypot(a["x"] - b["x"], a["y"] - b["y"]) < 6


def test_a_class_not_in_the_frame_is_not_found_and_says_what_was(frame, tmp_path, capsys):
    out = tmp_path / "handset"
    assert (
        _run("--rgb", frame / "rgb.png", "--depth", frame / "depth.tiff", "--target", "handset", "--out", out)
        == NOT_FOUND
    )
    said = capsys.readouterr().out
    assert "no detection of handset" in said
    assert "cola" in said
    r = json.loads((out / "grasp.json").read_text())
    assert not r["found"]
    assert r["cause"] == "no detection"
    assert r["grasp"] is None
    assert (out / "overlay.png").is_file()


def _bad_inputs(frame: Path, tmp: Path) -> dict:
    depth = cv2.imread(str(frame / "depth.tiff"), cv2.IMREAD_UNCHANGED)
    np.save(tmp / "mm.npy", depth * 1000.0)  # millimetres in floats: read as metres, 1000x too far
    cv2.imwrite(str(tmp / "d8.png"), (depth * 100).astype(np.uint8))
    cv2.imwrite(str(tmp / "half.png"), cv2.imread(str(frame / "rgb.png"))[::2, ::2])
    (tmp / "broken.png").write_bytes((frame / "rgb.png").read_bytes()[:200])
    rgb, d = frame / "rgb.png", frame / "depth.tiff"
    return {
        "depth in millimetres as floats": (rgb, tmp / "mm.npy", "millimetres? divide by 1000"),
        "8-bit depth": (rgb, tmp / "d8.png", "8-bit"),
        "the RGB given as depth": (rgb, rgb, "one channel"),
        "the depth given as RGB": (d, d, "not a readable image"),
        "frames of two sizes": (tmp / "half.png", d, "give both of one frame"),
        "a truncated RGB": (tmp / "broken.png", d, "not a readable image"),
        "a depth that is JSON": (rgb, frame / "meta.json", "convert it"),
        "no such depth": (rgb, tmp / "none.tiff", "no such depth image file"),
    }


@pytest.mark.parametrize(
    "case",
    [
        "depth in millimetres as floats",
        "8-bit depth",
        "the RGB given as depth",
        "the depth given as RGB",
        "frames of two sizes",
        "a truncated RGB",
        "a depth that is JSON",
        "no such depth",
    ],
)
def test_bad_frames_get_one_line_and_leave_nothing(frame, tmp_path, capsys, case):
    rgb, depth, says = _bad_inputs(frame, tmp_path)[case]
    out = tmp_path / "out"
    assert _run("--rgb", rgb, "--depth", depth, "--target", "cola", "--out", out) == 2
    err = capsys.readouterr().err.strip()
    assert says in err
    assert "\n" not in err
    assert "Traceback" not in err
    assert not out.exists()


def test_a_class_the_detector_does_not_know_is_refused_before_any_work(frame, tmp_path, capsys):
    out = tmp_path / "mug"
    assert _run("--rgb", frame / "rgb.png", "--depth", frame / "depth.tiff", "--target", "mug", "--out", out) == 2
    err = capsys.readouterr().err
    assert "knows cola, cup, handset, apple, pear, not 'mug'" in err
    assert "train-detector --init" in err
    assert not out.exists()

"""Shared file formats: grasp rectangles (Cornell, Jacquard, the GG-CNN reading) and COCO RLE masks."""

import numpy as np
import pytest

from graspkit.formats.coco import decode_mask, encode_mask, mask_area, mask_bbox
from graspkit.formats.grasp import GraspRect, cornell_text, jacquard_text, read_cornell, read_jacquard, wrap_angle


def _random_rects(rng, n=50):
    return [
        GraspRect(
            *rng.uniform(0, 640, 1),
            *rng.uniform(0, 480, 1),
            wrap_angle(rng.uniform(-4, 4)),
            *rng.uniform(5, 120, 1),
            *rng.uniform(5, 40, 1),
        )
        for _ in range(n)
    ]


def test_wrap_angle_half_turn_symmetry():
    assert wrap_angle(np.pi / 2) == pytest.approx(-np.pi / 2)
    assert wrap_angle(-np.pi / 2) == pytest.approx(-np.pi / 2)
    assert wrap_angle(0.3 + np.pi) == pytest.approx(0.3)
    assert wrap_angle(-0.3 - 3 * np.pi) == pytest.approx(-0.3)


def test_corners_round_trip():
    for r in _random_rects(np.random.default_rng(0)):
        back = GraspRect.from_corners(r.corners())
        assert (back.x, back.y, back.opening, back.jaw) == pytest.approx((r.x, r.y, r.opening, r.jaw))
        assert abs(wrap_angle(back.angle - r.angle)) < 1e-9


def test_corners_as_ggcnn_reads_them():
    """GG-CNN / GR-ConvNet: points as (row, col); angle = atan2(-drow, dcol) of p0->p1; length = |p0p1|."""
    r = GraspRect(100.0, 50.0, np.deg2rad(30), 40.0, 10.0)
    pts = r.corners()[:, ::-1]  # (row, col)
    dx, dy = pts[1, 1] - pts[0, 1], pts[1, 0] - pts[0, 0]
    ggcnn_angle = (np.arctan2(-dy, dx) + np.pi / 2) % np.pi - np.pi / 2
    assert ggcnn_angle == pytest.approx(-np.deg2rad(30))
    assert np.hypot(dx, dy) == pytest.approx(40.0)  # "length": the opening
    assert np.hypot(*(pts[2] - pts[1])) == pytest.approx(10.0)  # "width": the jaw
    # Closing direction: 30 degrees below +x on screen (y down), i.e. towards larger y.
    assert pts[1, 0] > pts[0, 0]


def test_cornell_file_round_trip_skips_nan(tmp_path):
    rects = _random_rects(np.random.default_rng(1), 5)
    path = tmp_path / "pcd0100cpos.txt"
    path.write_text(cornell_text(rects) + "NaN NaN\n1 2\n3 4\nNaN NaN\n")
    back = read_cornell(path)
    assert len(back) == 5
    for a, b in zip(back, rects, strict=True):
        assert (a.x, a.y, a.opening, a.jaw) == pytest.approx((b.x, b.y, b.opening, b.jaw), abs=0.01)
    (tmp_path / "empty.txt").write_text("")
    assert read_cornell(tmp_path / "empty.txt") == []


def test_jacquard_file_round_trip(tmp_path):
    rects = _random_rects(np.random.default_rng(2), 7)
    path = tmp_path / "0_x_grasps.txt"
    path.write_text(jacquard_text(rects))
    line = path.read_text().splitlines()[0].split(";")
    assert len(line) == 5
    assert float(line[2]) == pytest.approx(np.degrees(rects[0].angle), abs=0.01)  # degrees
    for a, b in zip(read_jacquard(path), rects, strict=True):
        assert (a.x, a.y, a.opening, a.jaw) == pytest.approx((b.x, b.y, b.opening, b.jaw), abs=0.01)
        assert abs(wrap_angle(a.angle - b.angle)) < 1e-3


def test_rle_round_trip_area_and_box():
    rng = np.random.default_rng(3)
    for _ in range(20):
        mask = np.zeros((37, 53), bool)
        y0, x0 = rng.integers(0, 30), rng.integers(0, 45)
        mask[y0 : y0 + rng.integers(1, 8), x0 : x0 + rng.integers(1, 9)] = True
        mask ^= rng.random(mask.shape) < 0.02
        rle = encode_mask(mask)
        assert isinstance(rle["counts"], str)
        assert np.array_equal(decode_mask(rle), mask)
        assert mask_area(rle) == mask.sum()
        ys, xs = np.nonzero(mask)
        assert mask_bbox(rle) == [xs.min(), ys.min(), xs.max() - xs.min() + 1, ys.max() - ys.min() + 1]

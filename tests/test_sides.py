"""reconstruct.sides: the upside-down photo set's surface registered onto the upright one's."""

from pathlib import Path

import numpy as np
import pytest

import assets
from graspkit.errors import UserError
from reconstruct.capture import CaptureConfig
from reconstruct.sides import register_second_set, surface_points

pytest.importorskip("open3d")


def test_upside_down_handset_is_registered_to_within_half_a_millimetre():
    handset = assets.watertight_mesh("handset")
    tf = CaptureConfig(turned_over=True, yaw_deg=35.0, offset=(0.015, -0.01)).world_from_object(handset.vertices)
    turned = handset.copy()
    turned.apply_transform(tf)
    reg = register_second_set(surface_points(handset, seed=0), surface_points(turned, seed=1))
    truth = np.linalg.inv(tf)
    v = turned.vertices
    err = np.linalg.norm(
        (v @ reg.first_from_second[:3, :3].T + reg.first_from_second[:3, 3]) - (v @ truth[:3, :3].T + truth[:3, 3]),
        axis=1,
    )
    assert err.max() < 0.5e-3
    assert reg.fitness > 0.8  # 0.87: each leaves out the face it stands on; real hulls differ more (~0.7)


def test_another_object_is_refused_in_one_line():
    handset = assets.watertight_mesh("handset")
    apple = assets.watertight_mesh("apple")
    with pytest.raises(UserError, match="turned over, on the same board"):
        register_second_set(surface_points(handset, seed=0), surface_points(apple, seed=1))


def _label_view(texture: np.ndarray, world_from_cam: np.ndarray):
    """One rectified stereo view of a flat label 0.25 m in front of the camera: its colour is ``texture``,
    its depth a constant 0.25 m (a dense.StereoDepth, as SGBM would give it)."""
    from reconstruct.dense import StereoDepth

    h, w = texture.shape[:2]
    K = np.array([[500.0, 0.0, w / 2], [0.0, 500.0, h / 2], [0.0, 0.0, 1.0]])
    return StereoDepth("view.png", np.full((h, w), 0.25, np.float32), texture, K, world_from_cam)


def test_height_from_the_label_both_sets_see():
    """The label seen in both sets fixes the registration's vertical offset, and only that."""
    import cv2

    from reconstruct.sides import refine_height

    rng = np.random.default_rng(0)
    texture = np.full((240, 320, 3), 200, np.uint8)
    for _ in range(150):  # printed blobs and strokes: something for SIFT
        x, y = (int(t) for t in rng.integers(0, [320, 240]))
        colour = tuple(int(c) for c in rng.integers(0, 255, 3))
        cv2.circle(texture, (x, y), int(rng.integers(2, 9)), colour, -1, cv2.LINE_AA)
    # Camera of the first set looking along +y at the label, 6 cm above the board; the second set is the
    # object turned upside down (180 deg about x) and moved: its camera sees the very same picture.
    cam1 = np.eye(4)
    cam1[:3, :3] = [[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]]  # x right, y down (= -z), z forward (= +y)
    cam1[:3, 3] = [0.0, -0.25, 0.06]
    second_from_first = np.eye(4)
    second_from_first[:3, :3] = [[1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, -1.0]]
    second_from_first[:3, 3] = [0.01, -0.02, 0.12]
    view1 = _label_view(texture, cam1)
    view2 = _label_view(texture, second_from_first @ cam1)
    pts1, pts2 = view1.world_points(), view2.world_points()
    truth = np.linalg.inv(second_from_first)
    turn = np.eye(4)  # 2 deg about the vertical through the label's centre, (x, y) = (0, 0)
    turn[:2, :2] = [[np.cos(0.035), -np.sin(0.035)], [np.sin(0.035), np.cos(0.035)]]
    guess = turn @ truth
    guess[:3, 3] += [0.0004, 0.0, 0.0015]  # the hull registration: 1.5 mm too high, 0.4 mm aside
    fix = refine_height(([view1], pts1), ([view2], pts2), guess, pivot=np.zeros(2))
    assert fix.inliers >= 30
    assert fix.matches >= fix.inliers
    assert abs(fix.offset_m + 0.0015) < 5e-5
    assert abs(fix.turn_rad + 0.035) < 1e-3
    # Height and turn come from the label; the 0.4 mm aside is left to the shape's registration.
    assert np.allclose(fix.first_from_second[:3, 3], truth[:3, 3] + [0.0004, 0.0, 0.0], atol=5e-5)
    assert np.allclose(fix.first_from_second[:3, :3], truth[:3, :3], atol=1e-3)
    # A blank label: nothing to match, the registration stays as it was.
    blank = refine_height(
        ([_label_view(np.full_like(texture, 200), cam1)], pts1),
        ([_label_view(np.full_like(texture, 200), second_from_first @ cam1)], pts2),
        guess,
        pivot=np.zeros(2),
    )
    assert blank.offset_m == 0.0
    assert np.array_equal(blank.first_from_second, guess)


def test_each_set_is_seeded_by_the_others_surfaces_in_its_own_frame():
    from reconstruct.hull import PhotoSet, seeds_from_others

    rng = np.random.default_rng(1)
    obj = rng.uniform(-0.03, 0.03, (50, 3)) + np.array([0.0, 0.0, 0.06])  # points of the object, first set's frame
    first_from_second = np.eye(4)
    first_from_second[:3, :3] = [[1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, -1.0]]
    first_from_second[:3, 3] = [0.01, 0.0, 0.12]
    in_second = (obj - first_from_second[:3, 3]) @ first_from_second[:3, :3]
    sets = [
        PhotoSet(Path("a"), np.eye(3), 0.0, {}, [], obj[:20]),
        PhotoSet(Path("b"), np.eye(3), 0.0, {}, [], in_second[20:], world_from_set=first_from_second),
    ]
    assert np.allclose(seeds_from_others(sets, 0), obj[20:])
    assert np.allclose(seeds_from_others(sets, 1), in_second[:20])

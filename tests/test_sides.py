"""reconstruct.sides: the upside-down photo set's surface registered onto the upright one's."""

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

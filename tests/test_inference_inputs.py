"""The inference API's one-line errors for images it cannot use (perception.inference, perception.dgbcm)."""

from __future__ import annotations

import re

import numpy as np
import pytest

from graspkit.errors import UserError


def test_detect_takes_uint8_rgb_and_names_what_else_it_got():
    """Grey and RGBA images gave torch errors (``permute(sparse_coo)``...), floats in [0, 1] no detection at all."""
    from perception.inference import SHIPPED_DETECTOR, detect, load_detector

    model = load_detector(SHIPPED_DETECTOR)
    rgb = np.zeros((64, 96, 3), np.uint8)
    assert detect(model, rgb) == []  # a black frame: nothing, and no error
    for image, words in (
        (rgb[..., 0], "(grey: np.dstack"),
        (np.dstack([rgb, rgb[..., :1]]), "(RGBA: pass img[..., :3])"),
        (rgb.astype(np.float32) / 255, "got float32 (floats in [0, 1]"),
        (rgb[:20], "too small"),
        (rgb.tolist(), "numpy array"),
    ):
        with pytest.raises(UserError, match=re.escape(words)):
            detect(model, image)


def test_dgbcm_names_a_depth_it_cannot_use():
    """A depth in millimetres, of another size or not a float image went into the grasp network unnoticed."""
    from perception.dgbcm import DGBCM
    from perception.inference import SHIPPED_GRASP, load_grasp_net

    planner = DGBCM(lambda _rgb: [], load_grasp_net(SHIPPED_GRASP), threads=1)
    rgb = np.zeros((96, 128, 3), np.uint8)
    assert isinstance(planner.grasps(rgb, np.full((96, 128), 0.7, np.float32)), list)
    for depth, words in (
        (np.full((96, 128), 700.0, np.float32), "reads 700 at its median: depth here is in metres (millimetres?"),
        (np.full((48, 64), 0.7, np.float32), "the depth is 64x48 and the RGB 128x96"),
        (np.full((96, 128), 700, np.uint16), "an (H, W) float array in metres, got uint16"),
        (np.zeros((96, 128), np.float32), "no finite value above 0"),
    ):
        with pytest.raises(UserError, match=re.escape(words)):
            planner.grasps(rgb, depth)
    with pytest.raises(UserError, match="rule must be 'box'"):
        DGBCM(lambda _rgb: [], None, rule="centre", threads=1)

"""The depth sensor model: noise grows with distance as stated, edges drop out, same seed same noise."""

import numpy as np
import pytest

from scenegen.config import SceneConfig
from scenegen.sensor import noisy_depth

CFG = SceneConfig(objects=("cola",))


def _step_scene() -> np.ndarray:
    depth = np.full((200, 400), 0.6, np.float32)
    depth[:, 200:] = 1.2  # a step edge at x = 200
    return depth


def test_axial_noise_follows_the_stated_model():
    depth = _step_scene()
    out = noisy_depth(depth, CFG, np.random.default_rng(0))
    for z, cols in ((0.6, slice(0, 190)), (1.2, slice(210, 400))):
        region = out[:, cols]
        valid = region[region > 0]
        expected = CFG.depth_noise_base + CFG.depth_noise_quad * (z - 0.4) ** 2
        assert valid.std() == pytest.approx(expected, rel=0.05)
        assert abs(valid.mean() - z) < 3 * expected / np.sqrt(valid.size)


def test_dropout_at_edges_and_rarely_elsewhere():
    out = noisy_depth(_step_scene(), CFG, np.random.default_rng(1))
    edge = out[:, 199:201]
    flat = out[:, 10:190]
    assert (edge == 0).mean() == pytest.approx(CFG.depth_edge_dropout, abs=0.06)
    assert (flat == 0).mean() == pytest.approx(CFG.depth_random_dropout, abs=0.001)


def test_same_seed_same_noise():
    a = noisy_depth(_step_scene(), CFG, np.random.default_rng(7))
    b = noisy_depth(_step_scene(), CFG, np.random.default_rng(7))
    c = noisy_depth(_step_scene(), CFG, np.random.default_rng(8))
    assert np.array_equal(a, b)
    assert not np.array_equal(a, c)

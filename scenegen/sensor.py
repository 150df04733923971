"""A depth sensor model for sim-to-real: perfect rendered depth -> what a structured-light camera gives.

Axial noise grows with distance, sigma(z) = base + quad * (z - 0.4)^2 metres (the Kinect model of
Nguyen, Izadi and Lovell, 2012); pixels on depth edges (a jump larger than ``edge_jump`` to a
4-neighbour) drop out with probability ``edge_dropout``, as the projector's pattern is lost there; a
fraction ``random_dropout`` of other pixels drops out too. Dropped pixels read 0 (no measurement).
"""

from __future__ import annotations

import numpy as np

from scenegen.config import SceneConfig


def noisy_depth(depth: np.ndarray, cfg: SceneConfig, rng: np.random.Generator) -> np.ndarray:
    """(H, W) float32 metres -> (H, W) float32 metres with noise and dropouts (0 = no reading)."""
    z = depth.astype(np.float64)
    sigma = cfg.depth_noise_base + cfg.depth_noise_quad * (z - 0.4) ** 2
    out = z + rng.standard_normal(z.shape) * sigma
    jump = np.zeros(z.shape, bool)
    dy, dx = np.abs(np.diff(z, axis=0)) > cfg.depth_edge_jump, np.abs(np.diff(z, axis=1)) > cfg.depth_edge_jump
    jump[1:] |= dy
    jump[:-1] |= dy
    jump[:, 1:] |= dx
    jump[:, :-1] |= dx
    drop = (jump & (rng.random(z.shape) < cfg.depth_edge_dropout)) | (rng.random(z.shape) < cfg.depth_random_dropout)
    out[drop] = 0.0
    return out.astype(np.float32)

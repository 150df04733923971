"""The shipped weights on a fixed scene give the golden detections and grasps (tests/golden_weights.py).

Tolerances allow another CPU's bf16 rounding, not another model: boxes within IoU 0.9 and scores within 0.03
of the golden ones, the chosen grasps within 2 px, 0.05 rad and 0.03 quality.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

pytest.importorskip("torch")

from golden_weights import GOLDEN, figures


def _iou(a, b) -> float:
    ix = max(0.0, min(a[2], b[2]) - max(a[0], b[0]))
    iy = max(0.0, min(a[3], b[3]) - max(a[1], b[1]))
    inter = ix * iy
    return inter / ((a[2] - a[0]) * (a[3] - a[1]) + (b[2] - b[0]) * (b[3] - b[1]) - inter)


@pytest.fixture(scope="module")
def now():
    return figures()


def test_the_golden_figures_are_of_the_shipped_weights(now):
    golden = json.loads(GOLDEN.read_text())
    assert now["weights_sha256"] == golden["weights_sha256"], (
        "the shipped weights changed; if on purpose, run `python tests/golden_weights.py` and say why in the commit"
    )


def test_shipped_detector_finds_the_golden_objects(now):
    golden = json.loads(GOLDEN.read_text())["detections"]
    assert sorted(d["label"] for d in now["detections"]) == sorted(d["label"] for d in golden)
    for g in golden:
        best = max((d for d in now["detections"] if d["label"] == g["label"]), key=lambda d: _iou(d["box"], g["box"]))
        assert _iou(best["box"], g["box"]) > 0.9, g
        assert best["score"] == pytest.approx(g["score"], abs=0.03), g


@pytest.mark.parametrize("threads", [2, 1], ids=["side-by-side", "one-after-the-other"])
def test_dgbcm_with_the_shipped_weights_picks_the_golden_grasps(now, threads):
    golden = json.loads(GOLDEN.read_text())["plans"]
    if threads == 1:
        now = figures(threads=1)
    assert set(now["plans"]) == set(golden)
    for key, g in golden.items():
        p = now["plans"][key]
        if "cause" in g:
            assert p == g, key
            continue
        assert np.hypot(p["x"] - g["x"], p["y"] - g["y"]) <= 2.0, key
        # Another CPU's bf16 rounding can move a peak by a pixel; where the angle map varies between those
        # pixels (a can seen from above: every angle holds), compare the angle at the golden pixel instead.
        angle_map, step = now["angle_map"]
        at_golden = float(angle_map[round((g["y"] + 0.5) / step - 0.5), round((g["x"] + 0.5) / step - 0.5)])
        assert min(_turn(p["angle"], g["angle"]), _turn(at_golden, g["angle"])) <= 0.05, (key, p, g, at_golden)
        assert p["quality"] == pytest.approx(g["quality"], abs=0.03), key


def _turn(a: float, b: float) -> float:
    """The angle between two grasp angles (radians, modulo pi)."""
    return abs((a - b + np.pi / 2) % np.pi - np.pi / 2)

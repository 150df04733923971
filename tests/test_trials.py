"""Simulation-verified grasp labels: a floating Robotiq 2F-85 (Menagerie) tries grasps in settled scenes."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest

from scenegen.config import SceneConfig
from scenegen.scene import make_scene
from scenegen.trials import GripperTrials, rotated, trial_indices, verify_grasps

CFG = SceneConfig(objects=("cola",), seed=1, grasp_trials=0)


@pytest.fixture(scope="module")
def scene():
    return make_scene(CFG)


@pytest.fixture(scope="module")
def approach(scene):
    return scene.layout.camera.world_from_camera[:3, 2]


def test_best_analytic_grasp_lifts_the_can_and_is_deterministic(scene, approach):
    sim = GripperTrials(CFG, scene.layout, scene.spec)
    first = sim.try_grasp(scene.grasps[0], approach)
    assert first.outcome == "success"
    assert first.lift_m > CFG.trial_lift / 2
    assert sim.try_grasp(scene.grasps[0], approach) == first  # reset between trials: same bytes


def test_the_success_check_can_fail_with_slippery_pads(scene, approach):
    sim = GripperTrials(CFG, scene.layout, scene.spec)
    pads = np.flatnonzero(sim._is_pad)
    sim.model.geom_friction[pads, 0] = 0.02  # the pads have contact priority: their friction is used
    trial = sim.try_grasp(scene.grasps[0], approach)
    assert trial.outcome in ("missed", "slip")
    assert not trial.success


def test_a_grasp_in_empty_space_lifts_nothing(scene, approach):
    sim = GripperTrials(CFG, scene.layout, scene.spec)
    g = scene.grasps[0]
    can = np.asarray(scene.layout.instances[0].pos)
    # Move the grasp 15 cm sideways, away from the can, at the same height above the table.
    shift = np.array([0.15, 0.0, 0.0]) * (-1 if can[0] > 0 else 1)
    moved = dataclasses.replace(
        g,
        centre=tuple(np.asarray(g.centre) + shift),
        contacts=tuple(tuple(np.asarray(c) + shift) for c in g.contacts),
    )
    trial = sim.try_grasp(moved, approach)
    assert trial.outcome == "missed"
    assert abs(trial.lift_m) < 0.005


def test_turned_grasp_keeps_the_centre_and_turns_the_rectangle(scene):
    g = scene.grasps[0]
    t = rotated(g, scene.layout.camera, np.pi / 2)
    assert (t.rect.x, t.rect.y) == (g.rect.x, g.rect.y)
    assert t.kind == "turned"
    assert t.quality == 0.0
    d = np.linalg.norm(np.subtract(*t.contacts))
    assert d == pytest.approx(g.width, abs=1e-9)
    turn = abs((t.rect.angle - g.rect.angle) % np.pi - np.pi / 2)
    assert turn < np.deg2rad(15)  # the camera looks down within 25 degrees of vertical


def test_verify_grasps_labels_both_kinds(scene):
    cfg = dataclasses.replace(CFG, grasp_trials=2, grasp_turned_trials=2)
    grasps, trials = verify_grasps(cfg, scene.layout, scene.spec, scene.grasps, np.random.default_rng(0))
    assert len(grasps) == len(scene.grasps) + 2
    assert len(trials) == len(grasps)
    tried = [t for t in trials if t is not None]
    assert len(tried) == 4
    assert [g.kind for g in grasps[-2:]] == ["turned", "turned"]
    assert all(trials[k] is not None for k in (len(grasps) - 2, len(grasps) - 1))


def test_trial_indices_spread_from_best_to_worst():
    assert trial_indices(10, 3) == [0, 4, 9]  # linspace 0, 4.5, 9: 4.5 rounds to even
    assert trial_indices(2, 5) == [0, 1]
    assert trial_indices(7, 0) == []


REFERENCE = Path(__file__).with_name("golden") / "labels_34112ee.json"


def test_fast_labelling_gives_the_reference_labels(monkeypatch):
    """Embree ray casting, the vectorised image checks and the kinematic approach (scenegen 7) against the
    labels the first implementation gave on fixed seeds (tests/golden/labels_34112ee.json): the same
    grasps in the same order (within 0.01 px, 1e-3 rad, 1 um) and the same trial outcome for every trial.
    Grasps raised off the table (scenegen 9) are new labels, which that implementation dropped: with the
    raise switched off, everything else must be as it was."""
    from scenegen import grasps as grasps_module

    monkeypatch.setattr(grasps_module, "_table_lift", lambda cfg, forward, centre, *rest: np.zeros(len(centre)))
    ref = json.loads(REFERENCE.read_text())["scenes"]
    trials = differ = 0
    for key, rows in ref.items():
        names, rest = key.split("-seed")
        seed, clutter = (int(v) for v in rest.split("-clutter"))
        scene = make_scene(SceneConfig(objects=tuple(names.split("-")), seed=seed, clutter=clutter))
        assert len(scene.grasps) == len(rows), key
        for r, g, t in zip(rows, scene.grasps, scene.trials, strict=True):
            iid, kind, x, y, angle, width, quality, outcome = r
            assert (g.instance_id, g.kind) == (iid, kind), key
            assert np.allclose([g.rect.x, g.rect.y], [x, y], rtol=0, atol=0.01), key
            assert np.allclose(
                [g.rect.angle, g.width, g.quality], [angle, width, quality], rtol=0, atol=[1e-3, 1e-6, 1e-4]
            )
            assert (t is None) == (outcome is None), key
            if t is not None:
                trials += 1
                differ += t.outcome != outcome
    assert trials == 56
    assert differ == 0

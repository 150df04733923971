"""Grasp benchmark: Gen3 + 2F-85 model, Pinocchio kinematics vs MuJoCo, execution outcomes, reports."""

from __future__ import annotations

import dataclasses
import json

import mujoco
import numpy as np
import pytest

from grasp_eval.benchmark import RunConfig, wilson
from grasp_eval.cli import main as cli_main
from grasp_eval.execute import ExecConfig, Executor
from grasp_eval.grasp_pose import grasp_pose
from grasp_eval.kinematics import ArmKinematics, UnreachableError
from grasp_eval.planners import Observation, OraclePlanner
from grasp_eval.report import drop_flag, run_benchmark
from grasp_eval.robot import HOME, RobotConfig, RobotHandles, add_robot, gen3_xml, tcp_in_bracelet
from scenegen.config import SceneConfig
from scenegen.scene import make_scene

ROBOT = RobotConfig()


@pytest.fixture(scope="module")
def arm():
    spec = mujoco.MjSpec()
    add_robot(spec, ROBOT)
    model = spec.compile()
    data = mujoco.MjData(model)
    return model, data, RobotHandles(model), ArmKinematics(gen3_xml(), tcp_in_bracelet(model, data))


def test_pinocchio_fk_matches_mujoco(arm):
    model, data, h, kin = arm
    rng = np.random.default_rng(0)
    world_from_robot = ROBOT.world_from_robot()
    worst = 0.0
    for _ in range(50):
        q = rng.uniform(kin.lower, kin.upper)
        data.qpos[h.qpos] = q
        mujoco.mj_kinematics(model, data)
        pose = world_from_robot @ kin.fk(q)
        worst = max(worst, np.linalg.norm(pose[:3, 3] - data.site_xpos[h.tcp]))
        np.testing.assert_allclose(pose[:3, :3], data.site_xmat[h.tcp].reshape(3, 3), atol=1e-9)
    assert worst < 1e-6


def test_ik_reaches_random_reachable_poses_within_limits(arm):
    *_, kin = arm
    rng = np.random.default_rng(1)
    ok = 0
    for _ in range(50):
        target = kin.fk(rng.uniform(kin.lower, kin.upper))
        r = kin.ik(target, np.array(HOME), rng)
        ok += r.ok
        assert np.all(r.q[kin.limited] >= kin.lower[kin.limited] - 1e-9)
        assert np.all(r.q[kin.limited] <= kin.upper[kin.limited] + 1e-9)
        if r.ok:
            np.testing.assert_allclose(kin.fk(r.q)[:3, 3], target[:3, 3], atol=2e-4)
    assert ok >= 49


def test_unreachable_pose_is_a_clear_failure(arm):
    *_, kin = arm
    target = np.eye(4)
    target[:3, 3] = [2.0, 0.0, 0.3]
    assert not kin.ik(target, np.array(HOME), np.random.default_rng(0)).ok
    with pytest.raises(UnreachableError, match="cannot reach"):
        kin.ik_or_raise(target, np.array(HOME), np.random.default_rng(0))


@pytest.fixture(scope="module")
def two_objects():
    """A cola and an apple, with simulation-verified grasp labels."""
    return make_scene(SceneConfig(objects=("cola", "apple"), seed=2))


def _execute(scene, rect_plan, target, executor=None):
    classes = {i.instance_id: i.name for i in scene.layout.instances}
    ex = executor or Executor(scene.spec, classes, ROBOT)
    robot_from_camera = np.linalg.inv(ex.world_from_robot) @ scene.layout.camera.world_from_camera
    pose = grasp_pose(
        rect_plan.rect, scene.frame.depth, scene.layout.camera.K, robot_from_camera, 0.0, depth=rect_plan.depth
    )
    return ex.execute(pose.alternatives, target, np.random.default_rng(0))


def _oracle(scene, target):
    return OraclePlanner().plan(
        Observation(scene.frame.rgb, scene.frame.depth, scene.layout.camera.K, truth=scene), target
    )


def test_oracle_grasp_lifts_the_named_object(two_objects):
    r = _execute(two_objects, _oracle(two_objects, "cola"), "cola")
    assert r.outcome == "success"
    assert r.target_rise > 0.05


def test_grasp_on_the_wrong_object_is_a_wrong_object_failure(two_objects):
    apple_plan = _oracle(two_objects, "apple")  # the planner hands over the apple's grasp for "cola"
    r = _execute(two_objects, apple_plan, "cola")
    assert r.outcome == "wrong object"
    assert r.target_rise < 0.01


def test_grasp_in_empty_space_fails(two_objects):
    scene, plan = two_objects, _oracle(two_objects, "cola")
    # The table point within reach farthest from both objects, seen by the camera.
    grid = np.stack(np.meshgrid(np.linspace(-0.15, 0.15, 13), np.linspace(-0.15, 0.15, 13)), -1).reshape(-1, 2)
    objects = np.array([i.pos[:2] for i in scene.layout.instances])
    spot = grid[np.argmax(np.min(np.linalg.norm(grid[:, None] - objects[None], axis=2), axis=1))]
    px, _ = scene.layout.camera.project(np.array([[spot[0], spot[1], scene.cfg.table_height]]))
    empty = dataclasses.replace(
        plan, rect=dataclasses.replace(plan.rect, x=float(px[0, 0]), y=float(px[0, 1])), depth=None
    )
    r = _execute(scene, empty, "cola")
    assert r.outcome in ("missed", "collision")


def test_a_planned_path_into_the_table_is_a_collision_not_executed(two_objects):
    """A grasp 6 cm below the table top: the planned approach touches the table, so the arm does not move."""
    scene, plan = two_objects, _oracle(two_objects, "cola")
    deep = dataclasses.replace(plan, depth=plan.depth + 0.06)
    r = _execute(scene, deep, "cola")
    assert r.outcome == "collision"
    assert r.detail.startswith("planned path:"), r.detail
    assert r.motion["peak_speed_rad_s"] == 0.0  # nothing was commanded
    classes = {i.instance_id: i.name for i in scene.layout.instances}
    blind = Executor(scene.spec, classes, ROBOT, ExecConfig(check_path=False))
    r = _execute(scene, deep, "cola", executor=blind)
    assert r.outcome == "collision"  # executed, it hits the table on the way
    assert not r.detail.startswith("planned path:")
    assert r.motion["peak_speed_rad_s"] > 0.0


def test_timed_path_keeps_the_gen3_limits_and_ends_at_rest_on_the_last_waypoint():
    from grasp_eval.execute import GEN3_MAX_ACCELERATION, GEN3_MAX_SPEED, timed_path

    rng = np.random.default_rng(3)
    dt = 0.002
    for qs in (np.array([HOME, np.array(HOME) + rng.uniform(-1, 1, 7)]), np.cumsum(rng.normal(0, 0.05, (11, 7)), 0)):
        q = timed_path(qs, dt, 0.9 * GEN3_MAX_SPEED, 0.9 * GEN3_MAX_ACCELERATION)
        full = np.vstack([qs[:1], q, q[-1:]])  # at rest before and after
        v = np.diff(full, axis=0) / dt
        a = np.diff(v, axis=0) / dt
        assert (np.abs(v) / GEN3_MAX_SPEED).max() <= 0.91
        assert (np.abs(a) / GEN3_MAX_ACCELERATION).max() <= 0.91
        assert np.allclose(q[-1], qs[-1])
        for w in qs:  # the spline passes through every waypoint
            assert np.abs(q - w).max(axis=1).min() < 0.01


def test_the_success_check_can_fail_with_slippery_pads(two_objects):
    scene = two_objects
    classes = {i.instance_id: i.name for i in scene.layout.instances}
    ex = Executor(scene.spec, classes, ROBOT)
    ex.model.geom_friction[np.flatnonzero(ex.h.is_pad), 0] = 0.02  # pads have contact priority
    r = _execute(scene, _oracle(scene, "cola"), "cola", executor=ex)
    assert r.outcome in ("slip", "missed")


def test_same_seed_same_results_and_the_report(tmp_path):
    cfg = RunConfig(objects=("apple",), trials=1, clutter=(1,), seed=5, pictures=1)
    a = run_benchmark(cfg, tmp_path / "a", progress=False)
    assert (
        cli_main(
            [
                "run",
                "--objects",
                "apple",
                "--trials",
                "1",
                "--clutter",
                "1",
                "--seed",
                "5",
                "--out",
                str(tmp_path / "b"),
            ]
        )
        == 0
    )
    assert (tmp_path / "a/results.jsonl").read_bytes() == (tmp_path / "b/results.jsonl").read_bytes()
    for line in (tmp_path / "a/results.jsonl").read_text().splitlines():  # within the Gen3's limits
        motion = json.loads(line)["motion"]
        assert 0 < motion["speed_of_limit"] <= 1.0
        assert 0 < motion["acceleration_of_limit"] <= 1.0
    summary = json.loads((tmp_path / "b/summary.json").read_text())
    assert summary["success_rate"] == a["success_rate"]
    assert set(summary["per_class"]) == {"apple"}
    assert set(summary["per_clutter"]) == {"1"}
    html = (tmp_path / "a/report.html").read_text()
    assert "Success rate per class" in html
    assert "an ad hoc run" in html  # not "suite None"
    assert "weights" not in a["provenance"]  # the oracle reads labels, no weights
    assert (tmp_path / "a/images/trial0000_camera.png").exists()


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--planner", "psychic"], "unknown planner"),
        (["--clutter", "0,x"], "--clutter"),
        (["--objects", "spoon"], "unknown object spoon in --objects"),
        (["--trials", "0"], "--trials"),
        (["--planner", "dgbcm-box", "--detector-weights", "nowhere.safetensors"], "nowhere.safetensors"),
    ],
)
def test_bad_input_is_one_line(tmp_path, capsys, args, message):
    assert cli_main(["run", "--out", str(tmp_path / "r"), *args]) == 2
    err = capsys.readouterr().err.strip()
    assert message in err
    assert len(err.splitlines()) == 1
    assert not (tmp_path / "r").exists()


def test_hand_eye_calibration_recovers_the_camera_transform():
    from grasp_eval.calibration import calibrate
    from scenegen.layout import sample_layout

    cfg = SceneConfig(objects=("cola",), seed=0)
    _, _, camera = sample_layout(cfg, np.random.default_rng(0))
    cal = calibrate(camera, cfg.width, cfg.height, ROBOT, np.random.default_rng(0))
    assert cal.views >= 10
    assert cal.translation_error_mm < 5.0
    assert cal.rotation_error_deg < 1.0
    assert cal.reprojection_px < 0.5


def test_wilson_interval_and_drop_flag():
    lo, hi = wilson(19, 20)
    assert lo < 0.95 < hi
    assert wilson(0, 10)[0] == 0.0
    steady = [{"success_rate": 0.95, "trials": 60}] * 5
    assert drop_flag([*steady, {"success_rate": 0.93, "trials": 60}]) is None
    assert "DROP" in drop_flag([*steady, {"success_rate": 0.70, "trials": 60}])


def test_dgbcm_planners_return_a_grasp_on_the_named_object(two_objects, tmp_path):
    """Ground-truth detections + the shipped grasp network: a grasp whose centre is on the apple (mask) or
    in its box. The SOLOv2 path runs with an untrained detector: it finds nothing, and says so."""
    import torch

    from grasp_eval.planners import make_planner
    from perception.solov2 import SOLOv2, SOLOv2Config
    from perception.train_detector import save_detector

    scene = two_objects
    obs = Observation(scene.frame.rgb, scene.noisy_depth, scene.layout.camera.K, truth=scene)
    apple = next(i.instance_id for i in scene.layout.instances if i.name == "apple")
    m = scene.frame.instance_mask == apple
    ys, xs = np.nonzero(m)
    for rule in ("box", "mask"):
        plan = make_planner(f"dgbcm-{rule}-gt").plan(obs, "apple")
        assert plan.rect is not None, plan.cause
        assert plan.info["detections"] == [(i.name, 1.0) for i in scene.layout.instances]
        assert plan.info["footprint"]["rank"] >= 1  # the default choice checks the open gripper's footprint
        assert "footprint" not in make_planner(f"dgbcm-{rule}-gt", choice="best").plan(obs, "apple").info
        x, y = round(plan.rect.x), round(plan.rect.y)
        if rule == "mask":
            assert m[y, x]
        else:
            assert xs.min() <= x <= xs.max()
            assert ys.min() <= y <= ys.max()
    torch.manual_seed(0)
    save_detector(SOLOv2(SOLOv2Config()).eval(), tmp_path / "d.safetensors", {})
    plan = make_planner("dgbcm-box", detector_weights=str(tmp_path / "d.safetensors")).plan(obs, "apple")
    assert plan.rect is None
    assert plan.cause == "no detection"
    assert plan.info["detections"] == []


def test_a_catalogue_object_shares_its_class_scenes_and_new_classes_get_their_own():
    from grasp_eval.benchmark import RunConfig

    cfg = RunConfig(objects=("cola", "reconstructed/cola"))
    assert cfg.scene_seed("reconstructed/cola", 3, 1) == cfg.scene_seed("cola", 3, 1)
    assert cfg.scene_seed("cola", 3, 1) != cfg.scene_seed("cup", 3, 1)


def test_calibrated_hand_eye_runs_a_trial_and_reports_its_error(tmp_path):
    """--hand-eye calibrated: T_rc estimated from board views held by the robot, recorded per trial."""
    cfg = RunConfig(objects=("apple",), trials=1, clutter=(1,), seed=5, pictures=0, hand_eye="calibrated")
    summary = run_benchmark(cfg, tmp_path / "cal", progress=False)
    record = json.loads((tmp_path / "cal" / "results.jsonl").read_text().splitlines()[0])
    assert record["hand_eye"]["views"] >= 10
    assert record["hand_eye"]["translation_error_mm"] < 5.0
    assert record["hand_eye"]["rotation_error_deg"] < 1.0
    assert summary["hand_eye"] is not None
    same = run_benchmark(dataclasses.replace(cfg, hand_eye="true"), tmp_path / "true", progress=False)
    assert "hand_eye" not in json.loads((tmp_path / "true" / "results.jsonl").read_text().splitlines()[0])
    assert same["overall"]["trials"] == summary["overall"]["trials"] == 1


def test_a_suite_run_appends_to_the_history_and_the_report_shows_the_trend(tmp_path):
    history = tmp_path / "reports" / "history.jsonl"
    cfg = RunConfig(objects=("apple",), trials=1, clutter=(1,), seed=5, pictures=0, suite="test-v1")
    for k in range(2):
        run_benchmark(cfg, tmp_path / f"run{k}", history=history, progress=False)
    runs = [json.loads(line) for line in history.read_text().splitlines()]
    assert [r["suite"] for r in runs] == ["test-v1", "test-v1"]
    assert runs[0]["success_rate"] == runs[1]["success_rate"]  # same seed, same trials
    assert set(runs[1]["per_class"]) == {"apple"}
    html = (tmp_path / "run1" / "report.html").read_text()
    assert "No drop beyond noise." in html
    other = dataclasses.replace(cfg, planner="oracle", suite="test-v2")
    run_benchmark(other, tmp_path / "run2", history=history, progress=False)
    assert len(history.read_text().splitlines()) == 3  # one file, each suite its own trend


def test_a_report_records_the_commit_and_the_weights_it_used(tmp_path):
    """summary.json, report.html, the history line and index.html name the commit and the weights' sha256;
    index.html gives every rate with its interval."""
    import hashlib

    from grasp_eval.report import write_comparison
    from graspkit.provenance import source
    from perception.inference import SHIPPED

    sha = hashlib.sha256(SHIPPED["grasp"].read_bytes()).hexdigest()
    history = tmp_path / "history.jsonl"
    cfg = RunConfig(
        planner="dgbcm-mask-gt", objects=("apple",), trials=1, clutter=(1,), seed=5, pictures=0, suite="t-v1"
    )
    summary = run_benchmark(cfg, tmp_path / "r" / cfg.planner, history=history, progress=False)
    p = json.loads((tmp_path / "r" / cfg.planner / "summary.json").read_text())["provenance"]
    assert p["weights"] == {"grasp": {"file": str(SHIPPED["grasp"]), "sha256": sha}}
    assert p["commit"] == source()["commit"]
    assert p["versions"]["torch"] != "missing"
    html = (tmp_path / "r" / cfg.planner / "report.html").read_text()
    assert sha in html
    assert "suite t-v1" in html
    assert "Grasp choice: the first of the 10 best" in html  # how DG-BCM chose, with its counts
    assert summary["grasp_choice"] == "footprint"
    assert summary["footprint"]["none_fits"] + summary["footprint"]["turned"] <= summary["overall"]["trials"]
    entry = json.loads(history.read_text().splitlines()[-1])
    assert entry["weights_sha256"] == {"grasp": sha}
    assert entry["commit"] == p["commit"]
    write_comparison(tmp_path / "r", {cfg.planner: summary})
    index = (tmp_path / "r" / "index.html").read_text()
    lo, hi = summary["overall"]["ci95"]
    assert f"[{lo:.2f}, {hi:.2f}] n=1" in index
    assert sha[:12] in index


def test_the_heldout_suite_is_300_trials_a_planner_on_a_seed_of_its_own():
    from grasp_eval.report import suite_config

    nightly, heldout = suite_config("nightly", "oracle"), suite_config("heldout", "dgbcm-mask")
    assert len(heldout.trial_keys()) == 300
    assert heldout.suite == "heldout-v1"
    assert heldout.seed != nightly.seed
    assert not {heldout.scene_seed(*k) for k in heldout.trial_keys()} & {
        nightly.scene_seed(*k) for k in nightly.trial_keys()
    }


def test_report_bars_leave_room_for_long_names_and_their_counts():
    """The bar chart's right-hand labels ("1.00 (n=4)") were cut off at the SVG's edge, and a long class name
    (an imported object's) ran under its bar."""
    import re

    from grasp_eval.report import _bars

    rows = {"reconstructed/handset": {"success_rate": 0.5, "ci95": [0.3, 0.7], "trials": 1000}}
    svg = _bars("per class", rows)
    width = float(re.search(r'<svg width="([\d.]+)"', svg)[1])
    bar_x = float(re.search(r'<rect x="([\d.]+)"', svg)[1])
    label = re.findall(r'<text x="([\d.]+)" y="[\d.]+">([^<]+)</text>', svg)
    name_x, name = label[0]
    count_x, count = label[-1]
    assert count == "0.50 (n=1000)"
    assert float(count_x) + 7 * len(count) <= width  # ~7 px a character at 12 px sans-serif
    assert float(name_x) + 7 * len(name) <= bar_x

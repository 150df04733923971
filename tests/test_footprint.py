"""The open-gripper footprint check against the depth image, refereed by MuJoCo's own collision check."""

from __future__ import annotations

import numpy as np
import pytest

from grasp_eval.execute import Executor
from grasp_eval.footprint import FootprintCheck, gripper_reach_map
from grasp_eval.grasp_pose import grasp_pose
from grasp_eval.planners import _turned
from grasp_eval.robot import RobotConfig
from graspkit.formats.grasp import GraspRect
from perception.dgbcm import Detection, match
from scenegen.compose import compose
from scenegen.config import SceneConfig
from scenegen.render import render
from scenegen.scene import settle_layout

ROBOT = RobotConfig()


def test_the_reach_map_has_the_open_pads_and_nothing_between_them():
    m = gripper_reach_map()
    ny, nx = m.reach.shape
    y = -m.half_y + (np.arange(ny) + 0.5) * m.cell
    centre = m.reach[:, nx // 2]
    pads = np.abs(np.abs(y) - 0.0465) < 0.003  # the pads' inner faces sit 42.7 mm off the axis, 8 mm thick
    assert np.all(centre[pads] > 0.0)  # they reach past the pinch site
    between = np.abs(y) < 0.035
    assert np.all(centre[between] < -0.035)  # between them only the palm's linkage, well behind the pinch
    assert np.isinf(m.reach[0]).all()  # the map is wider than the gripper
    assert np.isinf(m.reach[:, 0]).all()


@pytest.fixture(scope="module")
def apple_beside_cola():
    """A settled apple with a cola moved to stand upright 80 mm from it (centre to centre)."""
    cfg = SceneConfig(objects=("apple", "cola"), seed=3, grasp_trials=0)
    layout, _, _ = settle_layout(cfg)
    apple = next(i for i in layout.instances if i.name == "apple")
    cola = next(i for i in layout.instances if i.name == "cola")
    a = np.array(apple.pos)
    away = np.array(cola.pos[:2]) - a[:2]
    away /= np.linalg.norm(away)
    poses = {i.instance_id: (np.array(i.pos), np.array(i.quat)) for i in layout.instances}
    poses[cola.instance_id] = (np.array([*(a[:2] + 0.080 * away), cfg.table_height]), np.array([1.0, 0, 0, 0]))
    layout = layout.with_poses(poses)
    spec = compose(cfg, layout)
    frame = render(spec.compile(), layout, cfg.width, cfg.height)
    return cfg, layout, spec, frame, apple.instance_id, cola.instance_id


def _rect_towards(frame, apple_id, cola_id, turn: float) -> GraspRect:
    """A grasp on the apple's centre (in the image) closing towards the cola, or turned by ``turn``."""
    (xa, ya), (xc, yc) = (np.argwhere(frame.instance_mask == i).mean(axis=0)[::-1] for i in (apple_id, cola_id))
    return GraspRect(float(xa), float(ya), float(np.arctan2(yc - ya, xc - xa)) + turn, 60.0, 30.0)


def test_the_check_refuses_fingers_on_a_neighbour_as_mujoco_does(apple_beside_cola):
    cfg, layout, spec, frame, apple_id, cola_id = apple_beside_cola
    check = FootprintCheck(frame.depth, layout.camera.K)
    classes = {i.instance_id: i.name for i in layout.instances}
    ex = Executor(spec, classes, ROBOT)
    robot_from_camera = np.linalg.inv(ex.world_from_robot) @ layout.camera.world_from_camera
    table_z = cfg.table_height - ROBOT.base_pos[2]
    outcomes = {}
    for name, turn in (("towards the cola", 0.0), ("turned a quarter", np.pi / 2)):
        rect = _rect_towards(frame, apple_id, cola_id, turn)
        pose = grasp_pose(rect, frame.depth, layout.camera.K, robot_from_camera, table_z)
        result = ex.execute(pose.alternatives, "apple", np.random.default_rng(0))
        outcomes[name] = (check.hits(rect), check.clear(rect), result.outcome, result.detail)
    hits, clear, outcome, detail = outcomes["towards the cola"]
    assert not clear, outcomes
    assert hits > 100, outcomes
    assert outcome == "collision", outcomes
    assert "cola" in detail, outcomes  # MuJoCo: a finger comes down on the cola
    # The planner's fallback when no candidate fits: the best one turned about its centre.
    towards = _rect_towards(frame, apple_id, cola_id, 0.0)
    assert any(check.clear(g) for _, g in _turned(towards))
    hits, clear, outcome, detail = outcomes["turned a quarter"]
    assert clear, outcomes
    assert check.hits(_rect_towards(frame, apple_id, cola_id, np.pi / 2), 0.066) >= check.min_hits  # the table
    assert outcome == "success", outcomes


def test_matching_takes_the_first_grasp_the_check_passes_else_the_best():
    apple = Detection("apple", 0.9, (0, 0, 100, 100))
    grasps = [(GraspRect(50, 50, a, 40, 20), q) for a, q in ((0.0, 0.9), (0.5, 0.8), (1.0, 0.7))]
    m = match([apple], grasps, "apple", accept=lambda g: g.angle > 0.4)
    assert (m.grasp.angle, m.checked, m.accepted) == (0.5, 2, True)
    m = match([apple], grasps, "apple", accept=lambda g: False)
    assert (m.grasp.angle, m.checked, m.accepted) == (0.0, 3, False)  # none passes: the best, flagged
    m = match([apple], grasps, "apple", accept=lambda g: False, top_k=2)
    assert m.checked == 2
    assert match([apple], grasps, "apple").accepted is None

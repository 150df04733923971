"""scenegen build: determinism, labels that match the renders, geometry that matches the camera."""

import dataclasses
import json
import shutil
import subprocess
import sys
from pathlib import Path

import cv2
import mujoco
import numpy as np
import pytest
import trimesh
from pycocotools.coco import COCO

import assets
from graspkit.camera import Camera
from graspkit.formats.categories import CATEGORY_IDS
from graspkit.formats.grasp import read_cornell, read_jacquard
from scenegen.compose import compose
from scenegen.config import SceneConfig
from scenegen.grasps import CLEARANCE
from scenegen.layout import Instance, drop_layout, quat_to_matrix
from scenegen.scene import SceneFailedError, build_scene
from scenegen.settle import settle
from scenegen.write import jacquard_transform

CFG = SceneConfig(objects=("cola", "cup"), seed=3, clutter=2)


def _files(folder: Path) -> dict[str, bytes]:
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}


@pytest.fixture(scope="module")
def scene_dir(tmp_path_factory) -> Path:
    return build_scene(CFG, tmp_path_factory.mktemp("scene") / "seed3")


@pytest.fixture(scope="module")
def meta(scene_dir) -> dict:
    return json.loads((scene_dir / "meta.json").read_text())


def test_same_seed_same_bytes_other_seed_other_scene(scene_dir, tmp_path):
    again = build_scene(CFG, tmp_path / "again")
    first, second = _files(scene_dir), _files(again)
    assert sorted(first) == sorted(second)
    assert [n for n in first if first[n] != second[n]] == []
    other = _files(build_scene(dataclasses.replace(CFG, seed=4), tmp_path / "other"))
    for name in ("rgb.png", "coco.json", "scene.xml", "grasps.json", "camera.json"):
        assert other[name] != first[name], name


def test_expected_files(scene_dir):
    for name in (
        "scene.xml",
        "rgb.png",
        "depth.tiff",
        "depth.png",
        "instance_mask.png",
        "coco.json",
        "grasps.json",
        "camera.json",
        "overlay.png",
        "meta.json",
        "cornell/01/pcd0100r.png",
        "cornell/01/pcd0100d.tiff",
        "cornell/01/pcd0100cpos.txt",
        "jacquard/scene/0_scene_RGB.png",
        "jacquard/scene/0_scene_grasps.txt",
        "jacquard/scene/0_scene_perfect_depth.tiff",
    ):
        assert (scene_dir / name).is_file(), name


def test_coco_masks_equal_rendered_instance_mask(scene_dir, meta):
    coco = COCO(str(scene_dir / "coco.json"))
    mask = cv2.imread(str(scene_dir / "instance_mask.png"), cv2.IMREAD_UNCHANGED)
    assert mask.dtype == np.uint16
    assert mask.shape == (480, 640)
    anns = coco.loadAnns(coco.getAnnIds(imgIds=[1]))
    present = sorted(int(i) for i in np.unique(mask) if i)
    assert sorted(a["instance_id"] for a in anns) == present  # one annotation per visible instance
    assert len(present) >= 3
    names = {i["instance_id"]: i["name"] for i in meta["instances"]}
    for ann in anns:
        decoded = coco.annToMask(ann).astype(bool)
        rendered = mask == ann["instance_id"]
        assert np.array_equal(decoded, rendered), f"instance {ann['instance_id']}"
        assert ann["area"] == int(rendered.sum())
        ys, xs = np.nonzero(rendered)
        assert ann["bbox"] == [
            float(xs.min()),
            float(ys.min()),
            float(xs.max() - xs.min() + 1),
            float(ys.max() - ys.min() + 1),
        ]
        assert ann["category_id"] == CATEGORY_IDS[names[ann["instance_id"]]]
        assert ann["iscrowd"] == 0
        amodal = coco.annToMask({**ann, "segmentation": ann["amodal_segmentation"]}).astype(bool)
        assert np.all(amodal[rendered]), "the amodal mask must contain the visible mask"
        assert 0 < ann["visibility"] <= 1
    assert [c["id"] for c in coco.loadCats(coco.getCatIds())] == [1, 2, 3, 4, 5]


def test_depth_files_and_camera_geometry(scene_dir):
    """Back-projected table pixels land on the table plane: K and world_from_camera are right."""
    depth = cv2.imread(str(scene_dir / "depth.tiff"), cv2.IMREAD_UNCHANGED)
    mm = cv2.imread(str(scene_dir / "depth.png"), cv2.IMREAD_UNCHANGED)
    assert depth.dtype == np.float32
    assert mm.dtype == np.uint16
    assert np.abs(mm.astype(float) - depth * 1000).max() <= 0.5 + 1e-3
    cam = json.loads((scene_dir / "camera.json").read_text())
    K, pose = np.array(cam["K"]), np.array(cam["world_from_camera"])
    mask = cv2.imread(str(scene_dir / "instance_mask.png"), cv2.IMREAD_UNCHANGED)
    ys, xs = np.nonzero((mask == 0) & (depth < 2.0))
    pick = np.linspace(0, len(xs) - 1, 200).astype(int)
    x, y, z = xs[pick], ys[pick], depth[ys[pick], xs[pick]]
    pc = np.stack([(x - K[0, 2]) / K[0, 0] * z, (y - K[1, 2]) / K[1, 1] * z, z], axis=1)
    pw = pc @ pose[:3, :3].T + pose[:3, 3]
    on_table = (np.abs(pw[:, 0]) < CFG.table_size[0] / 2 - 0.01) & (np.abs(pw[:, 1]) < CFG.table_size[1] / 2 - 0.01)
    assert on_table.sum() > 100
    assert np.abs(pw[on_table, 2] - CFG.table_height).max() < 1.5e-3


def test_scene_xml_loads_on_its_own_and_stays_at_rest(scene_dir, meta, tmp_path):
    moved = tmp_path / "moved"
    shutil.copytree(scene_dir, moved)
    model = mujoco.MjModel.from_xml_path(str(moved / "scene.xml"))
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    for inst in meta["instances"]:
        b = model.body(f"obj{inst['instance_id']}_{inst['name']}").id
        np.testing.assert_allclose(data.xpos[b], inst["pos"], atol=1e-6)
    start = data.xpos.copy()
    mujoco.mj_step(model, data, nstep=int(0.5 / model.opt.timestep))
    assert np.abs(data.xpos - start).max() < 2e-3, "the saved scene is not settled"


def test_grasp_labels_are_antipodal_visible_and_fit_the_gripper(scene_dir, meta):
    grasps = [g for g in json.loads((scene_dir / "grasps.json").read_text())["grasps"] if g["kind"] == "analytic"]
    assert len(grasps) >= 20
    mask = cv2.imread(str(scene_dir / "instance_mask.png"), cv2.IMREAD_UNCHANGED)
    inst = {i["instance_id"]: i for i in meta["instances"]}
    for g in grasps:
        r = g["rect"]
        assert mask[round(r["y"]), round(r["x"])] == g["instance_id"]
        assert g["opening_m"] <= CFG.gripper_max_opening + 1e-9
        assert g["opening_m"] == pytest.approx(g["width_m"] + 2 * CLEARANCE)
        assert -np.pi / 2 <= r["angle"] < np.pi / 2
        assert 0 <= g["quality"] <= 1
    # Contacts lie on the object's surface, with normals inside the friction cone of the closing axis.
    half = np.arctan(CFG.friction_coef)
    for g in grasps[::5]:
        i = inst[g["instance_id"]]
        mesh = assets.watertight_mesh(i["name"]).copy()
        tf = np.eye(4)
        tf[:3, :3], tf[:3, 3] = quat_to_matrix(i["quat_wxyz"]), i["pos"]
        mesh.apply_transform(tf)
        p = np.array(g["contacts_world"])
        _closest, dist, tri = trimesh.proximity.closest_point(mesh, p)
        assert dist.max() < 1e-4
        a = (p[1] - p[0]) / np.linalg.norm(p[1] - p[0])
        assert np.arccos(np.dot(-mesh.face_normals[tri[0]], a)) <= half + 0.05
        assert np.arccos(np.dot(mesh.face_normals[tri[1]], a)) <= half + 0.05


def test_cornell_and_jacquard_layouts_read_back(scene_dir):
    labels = json.loads((scene_dir / "grasps.json").read_text())["grasps"]
    grasps = [g["rect"] for g in labels if g["label"] == 1]
    negatives = [g["rect"] for g in labels if g["label"] == 0]
    rgb = cv2.imread(str(scene_dir / "cornell/01/pcd0100r.png"))
    assert rgb.shape == (480, 640, 3)
    for name, rects in (("cpos", grasps), ("cneg", negatives)):
        cornell = read_cornell(scene_dir / f"cornell/01/pcd0100{name}.txt")
        assert len(cornell) == len(rects)
        for c, g in zip(cornell, rects, strict=True):
            assert (c.x, c.y, c.opening, c.jaw) == pytest.approx((g["x"], g["y"], g["opening"], g["jaw"]), abs=0.02)
            assert abs((c.angle - g["angle"] + np.pi / 2) % np.pi - np.pi / 2) < 1e-3
    jq = read_jacquard(scene_dir / "jacquard/scene/0_scene_grasps.txt")
    img = cv2.imread(str(scene_dir / "jacquard/scene/0_scene_RGB.png"))
    depth = cv2.imread(str(scene_dir / "jacquard/scene/0_scene_perfect_depth.tiff"), cv2.IMREAD_UNCHANGED)
    assert img.shape == (1024, 1024, 3)
    assert depth.shape == (1024, 1024)
    assert depth.dtype == np.float32
    x0, _y0, s = jacquard_transform(640, 480)
    inside = [g for g in grasps if 0 <= (g["x"] - x0 + 0.5) * s - 0.5 <= 1023]
    assert len(jq) == len(inside) > 0
    for j, g in zip(jq, inside, strict=True):
        assert j.x == pytest.approx((g["x"] - x0 + 0.5) * s - 0.5, abs=0.01)
        assert j.opening == pytest.approx(g["opening"] * s, abs=0.01)


def test_settle_rejects_an_object_off_the_table():
    cfg = SceneConfig(objects=("apple",), seed=0)
    layout = drop_layout(cfg, np.random.default_rng(0))
    off = Instance(1, "apple", (0.0, cfg.table_size[1] / 2 + 0.1, cfg.table_height + 0.02), (1.0, 0.0, 0.0, 0.0), True)
    layout = dataclasses.replace(layout, instances=(off,))
    result = settle(cfg, layout, compose(cfg, layout).compile())
    assert not result.ok
    assert result.reason == "off table"


def test_settle_rejects_a_scene_still_moving():
    cfg = SceneConfig(objects=("cola", "cup"), seed=0, settle_time_max=0.05)
    layout = drop_layout(cfg, np.random.default_rng(0))
    result = settle(cfg, layout, compose(cfg, layout).compile())
    assert (result.ok, result.reason) == (False, "still moving")


def test_failed_build_leaves_no_output(tmp_path):
    cfg = SceneConfig(objects=("cola", "cup"), seed=0, settle_time_max=0.05, max_attempts=2)
    with pytest.raises(SceneFailedError, match="no valid scene in 2 attempts"):
        build_scene(cfg, tmp_path / "x")
    assert list(tmp_path.iterdir()) == []


def test_camera_projection_matches_mujoco_render():
    """A point projected with K and the pose lands where MuJoCo draws it (to a pixel)."""
    cfg = SceneConfig(objects=("apple",), seed=0)
    cam = Camera.look_at([0.3, -0.2, 1.3], [0.05, 0.02, 0.75], 50.0, 640, 480)
    layout = dataclasses.replace(drop_layout(cfg, np.random.default_rng(0)), camera=cam, instances=())
    spec = compose(cfg, layout)
    target = np.array([0.1, 0.05, 0.80])
    spec.worldbody.add_geom(
        name="marker", type=mujoco.mjtGeom.mjGEOM_SPHERE, size=[0.004, 0, 0], pos=list(target), rgba=[1, 0, 0, 1]
    )
    model = spec.compile()
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    with mujoco.Renderer(model, 480, 640) as r:
        r.enable_segmentation_rendering()
        r.update_scene(data, camera="camera")
        seg = r.render()
    ys, xs = np.nonzero(seg[..., 0] == model.geom("marker").id)
    assert len(xs) > 10
    px, _ = cam.project(target[None])
    assert np.hypot(xs.mean() - px[0, 0], ys.mean() - px[0, 1]) < 0.5


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--objects", "cola,fork"], "unknown object fork"),
        (["--objects", "cola", "--clutter", "99"], "--clutter must be a whole number from 0 to 12"),
        (["--objects", "cola", "--clutter", "two"], "argument --clutter: invalid int value"),
    ],
)
def test_cli_bad_input_one_line_error(tmp_path, args, message):
    out = tmp_path / "out"
    proc = subprocess.run(
        [sys.executable, "-m", "scenegen.cli", "build", *args, "--out", str(out)],
        capture_output=True,
        text=True,
        check=False,
    )
    assert proc.returncode == 2
    errors = [line for line in proc.stderr.splitlines() if "error" in line]
    assert len(errors) == 1
    assert message in errors[0]
    assert "Traceback" not in proc.stderr
    assert list(tmp_path.iterdir()) == []


def test_cli_unwritable_out(tmp_path):
    blocker = tmp_path / "a_file"
    blocker.write_text("not a folder")
    proc = subprocess.run(
        [sys.executable, "-m", "scenegen.cli", "build", "--objects", "cola", "--out", str(blocker / "x")],
        capture_output=True,
        text=True,
        check=False,
    )
    assert proc.returncode == 2
    assert "Traceback" not in proc.stderr
    assert (
        proc.stderr.strip().splitlines()[-1].startswith(f"scenegen: error: --out {blocker / 'x'}: {blocker} is a file")
    )
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a_file"]


def test_cli_refuses_to_overwrite_without_flag(scene_dir):
    proc = subprocess.run(
        [sys.executable, "-m", "scenegen.cli", "build", "--objects", "cola", "--out", str(scene_dir)],
        capture_output=True,
        text=True,
        check=False,
    )
    assert proc.returncode == 2
    assert "already exists" in proc.stderr


def test_coco_eval_of_ground_truth_is_perfect(scene_dir):
    from pycocotools.cocoeval import COCOeval

    gt = COCO(str(scene_dir / "coco.json"))
    dets = [
        {
            "image_id": a["image_id"],
            "category_id": a["category_id"],
            "segmentation": a["segmentation"],
            "bbox": a["bbox"],
            "score": 1.0,
        }
        for a in gt.dataset["annotations"]
    ]
    for iou_type in ("segm", "bbox"):
        ev = COCOeval(gt, gt.loadRes(dets), iou_type)
        ev.evaluate()
        ev.accumulate()
        ev.summarize()
        assert ev.stats[0] == pytest.approx(1.0)


def test_object_colour_jitter_reaches_the_materials():
    cfg = SceneConfig(objects=("cola", "apple"), seed=0)
    layout = drop_layout(cfg, np.random.default_rng(0))
    model = compose(cfg, layout).compile()
    for inst, tint in zip(layout.instances, layout.appearance.object_tints, strict=True):
        mat = model.material(f"obj{inst.instance_id}_{inst.name}")
        np.testing.assert_allclose(mat.rgba[:3], tint, rtol=1e-6)
        assert all(cfg.object_tint[0] <= t <= cfg.object_tint[1] for t in tint)


def test_amodal_masks_drawn_together_equal_each_instance_drawn_alone():
    """Instances whose image bounds cannot meet share one amodal render; each mask must be what
    rendering that instance alone gives (a crowded and a sparse scene, other objects than the golden ones)."""
    from scenegen.compose import CAMERA, instance_bodies
    from scenegen.render import AMODAL_GROUP, _apart, _instances, render
    from scenegen.scene import settle_layout

    renders = instances = 0
    for clutter, seed in ((6, 21), (1, 22)):
        cfg = SceneConfig(objects=("handset", "pear"), seed=seed, clutter=clutter)
        layout, _, _ = settle_layout(cfg)
        model = compose(cfg, layout).compile()
        frame = render(model, layout, cfg.width, cfg.height)
        data = mujoco.MjData(model)
        mujoco.mj_forward(model, data)
        geom_instance = np.zeros(model.ngeom, np.uint16)
        for iid, b in instance_bodies(model, layout).items():
            geom_instance[model.geom_bodyid == b] = iid
        saved = model.geom_group.copy()
        renders += len(_apart(model, data, layout, geom_instance, saved))
        instances += len(layout.instances)
        opt = mujoco.MjvOption()
        opt.geomgroup[:] = 0
        opt.geomgroup[AMODAL_GROUP] = 1
        with mujoco.Renderer(model, cfg.height, cfg.width) as r:
            r.enable_segmentation_rendering()
            for inst in layout.instances:
                model.geom_group[:] = saved
                model.geom_group[(geom_instance == inst.instance_id) & (saved == 2)] = AMODAL_GROUP
                r.update_scene(data, camera=CAMERA, scene_option=opt)
                alone = _instances(r.render(), geom_instance) == inst.instance_id
                assert alone.any()
                assert np.array_equal(alone, frame.amodal_masks[inst.instance_id])
        model.geom_group[:] = saved
    assert renders < instances  # some were drawn together

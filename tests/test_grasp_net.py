"""GR-ConvNet / improved GR-ConvNet, the grasp metric, the readers and DG-BCM's matching rule."""

from __future__ import annotations

import csv
import itertools
import json

import cv2
import numpy as np
import pytest
import torch

from graspkit.errors import UserError
from graspkit.formats.grasp import GraspRect, cornell_text, jacquard_text
from perception.attention import ASPP, ChannelAttention, SpatialAttention
from perception.dgbcm import NO_DETECTION, NO_GRASP_IN_BOX, Detection, by_label, match
from perception.grasp_data import GraspDataset, cornell, draw_targets, jacquard, split_files
from perception.grasp_metric import angle_difference, correct, detect_grasps, iou, post_process
from perception.grasp_net import GraspNet, GraspNetConfig
from perception.inference import load_grasp_net as load_weights
from perception.train_grasp import TrainGraspConfig, evaluate, grasp_files, train_grasp
from scenegen.dataset import DatasetConfig, build_dataset


# --- the metric ------------------------------------------------------------------------------
def test_iou_of_known_rectangles():
    a = GraspRect(50, 50, 0.0, 20, 10)  # 20 x 10 box: x 40..60, y 45..55
    assert iou(a, a) == pytest.approx(1.0)
    assert iou(a, GraspRect(60, 50, 0.0, 20, 10)) == pytest.approx(100 / 300)  # half overlap: 100 / (200 + 200 - 100)
    assert iou(a, GraspRect(200, 50, 0.0, 20, 10)) == 0.0
    # a square turned by 90 degrees is the same square
    assert iou(GraspRect(0, 0, 0.0, 10, 10), GraspRect(0, 0, np.pi / 2, 10, 10)) == pytest.approx(1.0)


def test_angle_wraps_around_at_plus_minus_90_degrees():
    assert angle_difference(np.deg2rad(89), np.deg2rad(-89)) == pytest.approx(np.deg2rad(2))
    assert angle_difference(np.deg2rad(-90), np.deg2rad(90)) == pytest.approx(0.0, abs=1e-12)
    assert angle_difference(0.0, np.deg2rad(45)) == pytest.approx(np.deg2rad(45))
    gt = [GraspRect(50, 50, np.deg2rad(88), 40, 20)]
    assert correct(GraspRect(50, 50, np.deg2rad(-85), 40, 20), gt)  # 7 degrees apart through +-90
    assert not correct(GraspRect(50, 50, np.deg2rad(50), 40, 20), gt)  # 38 degrees: too far
    assert not correct(GraspRect(75, 50, np.deg2rad(88), 40, 20), gt)  # right angle, IoU too small


def test_ground_truth_maps_give_correct_grasps():
    rects = [GraspRect(60, 70, 0.4, 40, 16), GraspRect(150, 120, -1.2, 30, 12)]
    t = draw_targets(rects, (224, 224))
    q, ang, w = post_process(t[0], t[1], t[2], t[3])
    found = detect_grasps(q, ang, w, n=2)
    assert len(found) == 2
    for g, _q in found:
        assert correct(g, rects)


# --- the networks ----------------------------------------------------------------------------
@pytest.mark.parametrize("improved", [False, True])
def test_grasp_net_shapes_and_where_the_attention_sits(improved):
    net = GraspNet(GraspNetConfig(improved=improved, channels=8)).eval()
    x = torch.randn(2, 4, 96, 128)
    outs = net(x)
    assert [tuple(o.shape) for o in outs] == [(2, 1, 96, 128)] * 4
    assert (net.aspp is not None) == improved
    assert all((b.cam is not None) == improved for b in net.res)
    assert len(net.res) == 5


def test_original_has_gr_convnet_parameter_count():
    n = sum(p.numel() for p in GraspNet(GraspNetConfig(improved=False)).parameters())
    assert n == 1_900_900  # GR-ConvNet, channel size 32, RGB-D: 1.9 M


def test_attention_modules_follow_the_equations():
    x = torch.randn(2, 16, 9, 7)
    cam = ChannelAttention(16)
    w = cam(x)
    assert w.shape == (2, 16, 1, 1)
    ref = torch.sigmoid(cam.mlp(x.mean((2, 3), keepdim=True)) + cam.mlp(x.amax((2, 3), keepdim=True)))
    torch.testing.assert_close(w, ref)
    sam = SpatialAttention()
    s = sam(x)
    assert s.shape == (2, 1, 9, 7)
    ref = torch.sigmoid(sam.conv(torch.cat([x.mean(1, keepdim=True), x.amax(1, keepdim=True)], 1)))
    torch.testing.assert_close(s, ref)
    aspp = ASPP(16, 16, rates=(1, 2, 3)).eval()
    assert aspp(x).shape == (2, 16, 9, 7)
    assert len(aspp.branches) == 4  # 1x1 + three atrous


# --- data -----------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def dataset_dir(tmp_path_factory):
    """Six generated scenes (two objects each), analytic labels: 3 train, 3 val."""
    out = tmp_path_factory.mktemp("grasps") / "ds"
    cfg = DatasetConfig(
        objects=("cola", "apple"), scenes=6, split=(0.5, 0.5, 0.0), grasp_trials=0, grasp_turned_trials=0
    )
    build_dataset(cfg, out, workers=1)
    return out


def test_readers_of_cornell_and_jacquard_layouts(tmp_path):
    rects = [GraspRect(100, 80, 0.3, 40, 20), GraspRect(200, 150, -0.7, 30, 15)]
    rgb = np.full((240, 320, 3), 120, np.uint8)
    depth = np.full((240, 320), 0.6, np.float32)
    for obj in ("objA", "objB"):
        d = tmp_path / "cornell" / "01"
        d.mkdir(parents=True, exist_ok=True)
        n = 100 if obj == "objA" else 101
        cv2.imwrite(str(d / f"pcd0{n}r.png"), rgb)
        cv2.imwrite(str(d / f"pcd0{n}d.tiff"), depth)
        (d / f"pcd0{n}cpos.txt").write_text(cornell_text(rects))
        j = tmp_path / "jacquard" / obj
        j.mkdir(parents=True)
        cv2.imwrite(str(j / f"0_{obj}_RGB.png"), rgb)
        cv2.imwrite(str(j / f"0_{obj}_perfect_depth.tiff"), depth)
        (j / f"0_{obj}_grasps.txt").write_text(jacquard_text(rects))
    for files in (cornell(tmp_path / "cornell"), jacquard(tmp_path / "jacquard")):
        assert len(files) == 2
        rgb2, depth2, rects2 = files[0].load()
        assert rgb2.shape == (240, 320, 3)
        assert depth2.dtype == np.float32
        np.testing.assert_allclose([(r.x, r.y) for r in rects2], [(r.x, r.y) for r in rects], atol=0.01)
    train, val = split_files(jacquard(tmp_path / "jacquard"), 0.5, by="object")
    assert {f.key for f in train}.isdisjoint({f.key for f in val})


def test_augmentation_moves_the_rectangles_with_the_image(dataset_dir):
    files = grasp_files(TrainGraspConfig(data=str(dataset_dir)))[0]
    ds = GraspDataset(files, crop=160, scale=0.5, augment=True, seed=3)
    x, t, rects = ds[0]
    assert x.shape == (4, 160, 160)
    assert t.shape == (4, 160, 160)
    assert rects
    # every rectangle centre sits on filled quality
    assert np.mean([t[0, round(r.y), round(r.x)] for r in rects if 0 <= r.y < 159 and 0 <= r.x < 159]) > 0.9


# --- training --------------------------------------------------------------------------------
@pytest.mark.slow
def test_tiny_overfit_resume_and_checkpoint_roundtrip(dataset_dir, tmp_path):
    net = GraspNetConfig(channels=8, dropout=0.0)
    cfg = TrainGraspConfig(
        data=str(dataset_dir),
        epochs=150,
        batch=3,
        lr=3e-3,
        crop=96,
        augment=False,
        log_every=10,
        checkpoint_every=10_000,
        eval_every=75,
        net=net,
        val_images=3,
        # float32: with bf16 autocast the 150 steps' outcome hung on the CPU's bf16 rounding (2 or 3 of 3 images
        # learnt on one Xeon, 1 of 3 on an AVX-512 one without BF16); the test is of learning and resuming.
        bf16=False,
    )
    run = tmp_path / "run"
    assert train_grasp(cfg, run, progress=False, max_steps=50) == {"steps": 50}  # "interrupted"
    train_grasp(cfg, run, progress=False)  # resumes at step 50
    rows = list(csv.DictReader((run / "log.csv").open()))
    losses = [float(r["loss"]) for r in rows if r["loss"]]
    steps = [int(r["step"]) for r in rows if r["loss"]]
    assert steps == sorted(set(steps))  # the resumed run went on, it did not restart
    assert steps[-1] == 150
    assert losses[-1] < losses[0] / 2
    model = load_weights(run / "last.safetensors")
    train_files = grasp_files(cfg)[0]
    metrics = evaluate(model, train_files, 96, 0.5, bf16=False)
    assert metrics["accuracy"] >= 2 / 3  # the training images are learnt
    # right against the nearest rectangle implies right against some rectangle
    assert 0 <= metrics["nearest_rect_accuracy"] <= metrics["accuracy"]
    assert (run / "curves.png").exists()
    with pytest.raises(UserError, match="another config"):
        train_grasp(TrainGraspConfig(data=str(dataset_dir), epochs=3, batch=3), run, progress=False)


def test_auto_precision_is_recorded_and_a_resumed_run_keeps_the_precision_it_began_with(dataset_dir, tmp_path):
    from perception.inference import native_bf16

    tiny = {
        "data": str(dataset_dir),
        "epochs": 3,  # 3 training scenes, batch 3: a step an epoch
        "batch": 3,
        "crop": 32,
        "augment": False,
        "log_every": 1,
        "net": GraspNetConfig(channels=4),
    }
    fresh = tmp_path / "fresh"
    train_grasp(TrainGraspConfig(**tiny), fresh, progress=False, max_steps=1)
    # auto (None) is resolved before the run is written: the folder says what the run computed in
    assert json.loads((fresh / "config.json").read_text())["config"]["bf16"] is native_bf16()
    run = tmp_path / "run"
    train_grasp(TrainGraspConfig(**tiny, bf16=not native_bf16()), run, progress=False, max_steps=1)
    train_grasp(TrainGraspConfig(**tiny), run, progress=False, max_steps=2)  # auto resumes in the run's own
    assert json.loads((run / "config.json").read_text())["config"]["bf16"] is (not native_bf16())
    assert [int(r["step"]) for r in csv.DictReader((run / "log.csv").open()) if r["loss"]][-1] == 2
    with pytest.raises(UserError, match="another config"):  # asked for the other precision: refused
        train_grasp(TrainGraspConfig(**tiny, bf16=native_bf16()), run, progress=False, max_steps=3)


def test_learning_rate_is_constant_then_decays_over_the_last_epochs():
    from perception.train_grasp import learning_rate

    const = TrainGraspConfig(data="d", epochs=10)
    assert {learning_rate(const, e) for e in (0, 5.5, 10)} == {1e-3}
    cfg = TrainGraspConfig(data="d", epochs=10, decay_epochs=4)
    lrs = [learning_rate(cfg, e) for e in np.linspace(0, 10, 41)]
    assert lrs[:25] == [1e-3] * 25  # epochs 0..6: constant
    assert all(b < a for a, b in itertools.pairwise(lrs[24:]))  # then falling
    assert lrs[-1] == pytest.approx(1e-5)
    with pytest.raises(UserError, match="decay-epochs"):
        TrainGraspConfig(data="d", epochs=10, decay_epochs=11)


def test_fp16_weights_round_trip(tmp_path):
    from perception.train_grasp import save_weights

    torch.manual_seed(0)
    cfgn = GraspNetConfig(channels=8)
    m = GraspNet(cfgn).eval()
    save_weights(m, tmp_path / "w.safetensors", cfgn, {"note": "test"})
    m2 = load_weights(tmp_path / "w.safetensors")
    x = torch.randn(1, 4, 64, 64)
    with torch.no_grad():
        a, b = m(x)[0], m2(x)[0]
    assert torch.allclose(a, b, atol=2e-2)
    assert json.loads((tmp_path / "w.json").read_text())["note"] == "test"


# --- DG-BCM ------------------------------------------------------------------------------------
def _mask(box, shape=(100, 200)):
    m = np.zeros(shape, bool)
    x0, y0, x1, y1 = box
    m[y0:y1, x0:x1] = True
    return m


def test_matching_picks_the_best_grasp_inside_the_named_box():
    dets = [Detection("cola", 0.9, (10, 10, 50, 60)), Detection("cup", 0.8, (100, 10, 150, 60))]
    grasps = [
        (GraspRect(120, 30, 0, 20, 10), 0.95),
        (GraspRect(30, 30, 0, 20, 10), 0.7),
        (GraspRect(20, 20, 0, 20, 10), 0.6),
    ]
    m = match(dets, grasps, "cola")
    assert m.found
    assert (m.grasp.x, m.quality, m.detection.label) == (30, 0.7, "cola")
    assert match(dets, grasps, "cup").grasp.x == 120


def test_matching_with_no_box_of_the_class_or_no_grasp_inside():
    dets = [Detection("cola", 0.9, (10, 10, 50, 60))]
    assert match(dets, [(GraspRect(30, 30, 0, 20, 10), 0.9)], "pear").cause == NO_DETECTION
    assert match(dets, [(GraspRect(90, 90, 0, 20, 10), 0.9)], "cola").cause == NO_GRASP_IN_BOX
    assert by_label([Detection("a", 0.2, (0, 0, 1, 1)), Detection("a", 0.9, (0, 0, 2, 2))])["a"][0].score == 0.9


def test_overlapping_boxes_box_vs_mask_matching():
    # The cup's box overlaps the cola's; the best grasp lies on the cola inside the cup's box.
    cola = Detection("cola", 0.9, (60, 20, 100, 80), _mask((60, 20, 100, 80)))
    cup_mask = _mask((20, 20, 70, 80))
    cup_mask[:, 60:70] = False  # the cup's pixels stop where the cola starts
    cup = Detection("cup", 0.9, (20, 20, 70, 80), cup_mask)
    grasps = [(GraspRect(65, 50, 0, 20, 10), 0.9), (GraspRect(35, 50, 0, 20, 10), 0.5)]
    assert match([cola, cup], grasps, "cup", rule="box").grasp.x == 65  # the paper's rule takes the neighbour's grasp
    assert match([cola, cup], grasps, "cup", rule="mask").grasp.x == 35  # mask matching does not

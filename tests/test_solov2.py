"""SOLOv2 with CBAM: Matrix NMS against a brute-force reference, where the attention sits, targets, loss."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from graspkit.errors import UserError
from perception.attention import ChannelAttention, SpatialAttention
from perception.backbone import ResNet, load_torchvision_weights
from perception.solov2 import SOLOv2, SOLOv2Config, matrix_nms, predict, solo_loss, targets_for_level


def _brute_force_matrix_nms(masks, labels, scores, sigma):
    n = len(scores)
    m = masks.reshape(n, -1).float()

    def iou(i, j):
        inter = float((m[i] * m[j]).sum())
        return inter / float(m[i].sum() + m[j].sum() - inter)

    def f(x):
        return np.exp(-sigma * x * x)

    out = []
    for j in range(n):
        decay = 1.0
        for i in range(j):
            if labels[i] != labels[j]:
                continue
            comp = max([iou(k, i) for k in range(i) if labels[k] == labels[i]] or [0.0])
            decay = min(decay, f(iou(i, j)) / f(comp))
        out.append(float(scores[j]) * decay)
    return np.array(out)


def test_matrix_nms_matches_brute_force():
    g = torch.Generator().manual_seed(0)
    for _ in range(5):
        n = 12
        masks = torch.zeros(n, 20, 20, dtype=torch.bool)
        for k in range(n):
            y, x = torch.randint(0, 12, (2,), generator=g)
            h, w = torch.randint(4, 9, (2,), generator=g)
            masks[k, y : y + h, x : x + w] = True
        labels = torch.randint(0, 3, (n,), generator=g)
        scores = torch.sort(torch.rand(n, generator=g), descending=True).values
        got = matrix_nms(masks, labels, scores, sigma=2.0).numpy()
        np.testing.assert_allclose(got, _brute_force_matrix_nms(masks, labels, scores, 2.0), rtol=1e-5, atol=1e-6)


def test_matrix_nms_suppresses_a_duplicate_not_another_class():
    a = torch.zeros(3, 10, 10, dtype=torch.bool)
    a[:, 2:8, 2:8] = True
    out = matrix_nms(a, torch.tensor([0, 0, 1]), torch.tensor([0.9, 0.8, 0.7]))
    assert out[0] == pytest.approx(0.9)
    assert out[1] == pytest.approx(0.8 * np.exp(-2.0))  # IoU 1 with a higher-scored mask of its class
    assert out[2] == pytest.approx(0.7)


def test_cbam_sits_where_the_paper_puts_it():
    model = SOLOv2(SOLOv2Config(cbam=True))
    assert len(model.backbone.sams) == 4  # after ResNet stages 1-4
    assert all(isinstance(s, SpatialAttention) for s in model.backbone.sams)
    assert len(model.fpn.cams) == 5  # after each FPN level P2-P6
    assert all(isinstance(c, ChannelAttention) for c in model.fpn.cams)
    plain = SOLOv2(SOLOv2Config(cbam=False))
    assert plain.backbone.sams is None
    assert plain.fpn.cams is None
    # The SAM after stage k multiplies that stage's output: hook and compare.
    seen = {}
    model.backbone.layer2.register_forward_hook(lambda _m, _i, o: seen.setdefault("stage", o))
    model.backbone.sams[1].register_forward_hook(lambda _m, i, _o: seen.setdefault("sam_in", i[0]))
    model.eval()
    with torch.no_grad():
        model.backbone(torch.rand(1, 3, 64, 64))
    torch.testing.assert_close(seen["stage"], seen["sam_in"])


def test_backbone_has_torchvision_parameter_names_and_loads_them(tmp_path):
    plain = ResNet(18)
    keys = set(plain.state_dict())
    for k in (
        "conv1.weight",
        "bn1.running_var",
        "layer1.0.conv2.weight",
        "layer2.0.downsample.0.weight",
        "layer4.1.bn2.bias",
    ):
        assert k in keys
    state = {**plain.state_dict(), "fc.weight": torch.zeros(1000, 512), "fc.bias": torch.zeros(1000)}
    torch.save(state, tmp_path / "resnet18.pth")
    with_sam = ResNet(18, spatial_attention=True)
    missing = load_torchvision_weights(with_sam, tmp_path / "resnet18.pth")
    assert missing
    assert all(k.startswith("sams.") for k in missing)
    torch.testing.assert_close(with_sam.layer3[0].conv1.weight, plain.layer3[0].conv1.weight)
    assert len(ResNet(50).state_dict()) > len(keys)


def test_targets_put_an_instance_on_its_centre_cells_of_its_level():
    masks = torch.zeros(1, 256, 256, dtype=torch.bool)
    masks[0, 100:140, 60:100] = True  # 40 x 40 px, centre (80, 120)
    cate, cells, tmasks = targets_for_level(masks, torch.tensor([3]), 16, (1, 48), 0.2, (64, 64))
    assert cate[int(120 / 256 * 16), int(80 / 256 * 16)] == 3
    assert 1 <= len(cells) <= 9
    assert tmasks.shape == (len(cells), 64, 64)
    assert tmasks[0].sum() == pytest.approx(100, abs=12)  # 10 x 10 at 1/4 resolution
    cate2, cells2, _ = targets_for_level(masks, torch.tensor([3]), 16, (96, 384), 0.2, (64, 64))
    assert len(cells2) == 0  # too small for that level
    assert (cate2 == -1).all()


def test_soft_targets_are_the_coverage_of_each_mask_cell():
    """A square whose edges fall inside mask cells: the soft target holds the covered fraction of each
    cell (sum = area / 16), the binary target only 0 and 1; the same mask as float coverage reads the same,
    and uint8 is refused (0/1 or 0/255 would be ambiguous)."""
    masks = torch.zeros(1, 256, 256, dtype=torch.bool)
    masks[0, 101:139, 62:99] = True  # 38 x 37 px, edges not on the 4-px cell grid
    _, _, soft = targets_for_level(masks, torch.tensor([3]), 16, (1, 48), 0.2, (64, 64), soft=True)
    _, _, hard = targets_for_level(masks, torch.tensor([3]), 16, (1, 48), 0.2, (64, 64))
    assert float(soft[0].sum()) == pytest.approx(38 * 37 / 16, rel=1e-5)
    edge = soft[0][(soft[0] > 0) & (soft[0] < 1)]
    assert len(edge) > 0
    assert torch.allclose(edge * 16, (edge * 16).round())
    assert set(hard[0].unique().tolist()) == {0.0, 1.0}
    cover = masks.to(torch.uint8) * 255
    _, _, from_float = targets_for_level(cover.float() / 255, torch.tensor([3]), 16, (1, 48), 0.2, (64, 64), soft=True)
    torch.testing.assert_close(from_float, soft)
    with pytest.raises(TypeError, match="bool or float coverage"):
        targets_for_level(cover, torch.tensor([3]), 16, (1, 48), 0.2, (64, 64))


def test_predict_upsamples_the_masks_to_the_frame_it_is_given():
    """``valid`` / ``out_size``: the padded top-left part is mapped to the frame size."""
    torch.manual_seed(0)
    cfg = SOLOv2Config(grids=(12, 10, 8, 6, 4), score_threshold=0.0, mask_threshold=0.0, update_threshold=0.0)
    model = SOLOv2(cfg).eval()
    x = torch.rand(3, 128, 160)
    out = predict(model, x, valid=(120, 160), out_size=(240, 320))
    assert len(out) == cfg.max_detections
    assert all(inst.mask.shape == (240, 320) for inst in out)
    assert all(inst.mask.shape == (128, 160) for inst in predict(model, x))
    # nothing above the thresholds: no instances (not an error)
    strict = SOLOv2(SOLOv2Config(grids=(12, 10, 8, 6, 4), update_threshold=2.0)).eval()
    strict.load_state_dict(model.state_dict())
    assert predict(strict, x) == []


def test_upsample_masks_matches_bilinear_interpolation_of_the_whole_frame():
    """The per-instance separable upsampling gives F.interpolate's masks (padding cropped, frame scale)."""
    from torch.nn import functional as F  # noqa: N812

    from perception.solov2 import upsample_masks

    g = torch.Generator().manual_seed(0)
    probs = torch.zeros(5, 64, 80)
    probs[0] = torch.rand(64, 80, generator=g)  # noise everywhere
    probs[1, 10:20, 30:45] = 0.9  # a box
    probs[2, 55:64, 0:3] = 0.9  # reaching into the padding (rows 60-63) at the left border
    probs[4, 61:64, 10:20] = 0.9  # only in the padding
    out = upsample_masks(probs, (256, 320), (240, 320), (480, 640), 0.5)
    ref = F.interpolate(probs[None], size=(512, 640), mode="bilinear", align_corners=False)[0, :, :480, :640] > 0.5
    assert out.shape == (5, 480, 640)
    assert (out != ref).float().mean() < 1e-4  # float rounding at the threshold only
    assert out[1].any()
    assert out[2].sum() == ref[2].sum() > 0
    assert not out[3].any()
    assert not out[4].any()
    same = upsample_masks(probs, (64, 80), (64, 80), (64, 80), 0.5)
    torch.testing.assert_close(same, probs > 0.5)


@pytest.mark.slow  # the edit loop (make test-fast) leaves it to make test
def test_tiny_overfit_recovers_the_masks():
    """One image with two coloured squares: the loss falls and inference finds both, with their classes."""
    torch.manual_seed(0)
    model = SOLOv2(SOLOv2Config(grids=(12, 10, 8, 6, 4)))
    x = torch.rand(1, 3, 128, 128, generator=torch.Generator().manual_seed(0)) * 0.2
    masks = torch.zeros(2, 128, 128, dtype=torch.bool)
    masks[0, 20:50, 20:50] = True
    masks[1, 70:110, 60:110] = True
    x[0, 0][masks[0]] = 0.9
    x[0, 2][masks[1]] = 0.9
    labels = torch.tensor([1, 4])
    opt = torch.optim.Adam(model.parameters(), lr=1e-3)
    losses = []
    for _ in range(40):
        loss, _parts = solo_loss(model, model(x), [masks], [labels], (128, 128))
        opt.zero_grad()
        loss.backward()
        opt.step()
        losses.append(float(loss.detach()))
    assert losses[-1] < 0.05 * losses[0]
    model.eval()
    out = predict(model, x[0])
    assert all(inst.mask.shape == (128, 128) for inst in out)
    top = out[:2]
    assert sorted(inst.label for inst in top) == [1, 4]
    for inst in top:
        m = masks[0] if inst.label == 1 else masks[1]
        assert float((inst.mask & m).sum() / (inst.mask | m).sum()) > 0.7
        assert inst.score > 0.5


@pytest.fixture(scope="module")
def tiny_dataset(tmp_path_factory):
    from scenegen.dataset import DatasetConfig, build_dataset

    out = tmp_path_factory.mktemp("det") / "ds"
    build_dataset(
        DatasetConfig(
            objects=("cola", "apple"), scenes=4, split=(0.5, 0.5, 0.0), grasp_trials=0, grasp_turned_trials=0
        ),
        out,
    )
    return out


def test_coco_eval_of_the_ground_truth_is_one(tiny_dataset):
    from perception.train_detector import CocoSplit, coco_metrics

    split = CocoSplit(tiny_dataset / "val")
    anns = split.coco.loadAnns(split.coco.getAnnIds())
    results = [
        {
            "image_id": a["image_id"],
            "category_id": a["category_id"],
            "segmentation": a["segmentation"],
            "bbox": a["bbox"],
            "score": 1.0,
        }
        for a in anns
    ]
    m = coco_metrics(split.coco, split.ids, results)
    assert m["segm_mAP"] == pytest.approx(1.0)
    assert m["bbox_mAP50"] == pytest.approx(1.0)
    # the training view of the same split: masks as coverage at half scale, summing to the masks' areas
    rgb, masks, labels = split.load(0, 0.5)
    assert masks.dtype == np.uint8
    assert masks.shape[1:] == rgb.shape[:2]
    assert len(masks) == len(labels)
    areas = sorted(a["area"] for a in split.coco.loadAnns(split.coco.getAnnIds(imgIds=split.ids[0])))
    covered = sorted(masks.reshape(len(masks), -1).sum(1) / 255 * 4)  # 4 full-resolution pixels a pixel
    assert len(covered) <= len(areas)
    assert covered[-1] == pytest.approx(areas[-1], rel=0.01)


def test_detector_training_resumes_and_weights_round_trip(tiny_dataset, tmp_path):
    import csv

    from perception.inference import detect, load_detector
    from perception.train_detector import TrainDetectorConfig, train_detector

    cfg = TrainDetectorConfig(
        data=str(tiny_dataset), epochs=2, batch=1, warmup_steps=2, log_every=1, val_images=1, eval_every=2
    )
    run = tmp_path / "det"
    assert train_detector(cfg, run, progress=False, max_steps=1) == {"steps": 1}
    metrics = train_detector(cfg, run, progress=False)
    steps = [int(r["step"]) for r in csv.DictReader((run / "log.csv").open()) if r["loss"]]
    assert steps == [1, 2, 3, 4]  # resumed after step 1, not restarted
    assert "segm_mAP50" in metrics
    assert (run / "curves.png").stat().st_size > 0
    model = load_detector(run / "last.safetensors")
    rgb = np.zeros((480, 640, 3), np.uint8)
    for label, score, box, mask in detect(model, rgb):
        assert label in ("cola", "cup", "handset", "apple", "pear")
        assert 0 <= score <= 1
        assert mask.shape == (480, 640)
        assert box[2] > box[0]


def test_model_sizes_and_the_papers_configuration():
    n = sum(p.numel() for p in SOLOv2(SOLOv2Config()).parameters())
    assert 4.0e6 < n < 5.0e6  # the CPU default: 9 MB in fp16, so both models fit the weights budget
    paper = SOLOv2Config.paper()
    assert (paper.depth, paper.head, paper.width, paper.fpn_channels) == (50, "standard", 64, 256)
    model = SOLOv2(paper)
    assert model.backbone.out_channels == (256, 512, 1024, 2048)
    assert len(model.cate_convs) == 4
    assert model.cate_convs[0][0].out_channels == 512
    with pytest.raises(ValueError, match="head must be one of"):
        SOLOv2Config(head="huge")
    with pytest.raises(ValueError, match="multiple of 8"):
        SOLOv2(SOLOv2Config(width=30))


def test_zoom_moves_masks_with_the_image_and_keeps_the_frame_size():
    from perception.train_detector import TrainDetectorConfig, zoom

    rgb = np.zeros((64, 96, 3), np.uint8)
    masks = np.zeros((2, 64, 96), bool)
    rgb[10:30, 20:40] = 255  # a white square and its mask
    masks[0, 10:30, 20:40] = True
    masks[1, 60:63, 90:93] = True  # a 9-pixel instance in the corner
    labels = np.array([3, 1])
    for factor in (0.6, 1.0, 1.7):
        for seed in range(5):
            out, m, lab = zoom(rgb, masks, labels, factor, np.random.default_rng(seed))
            assert out.shape == rgb.shape
            assert m.shape[1:] == masks.shape[1:]
            assert len(m) == len(lab)
            if len(m) and lab[0] == 3:
                white = out[..., 0] > 127
                # the mask still covers the square (up to the resampling at its edges)
                assert (m[0] & white).sum() >= 0.8 * max(m[0].sum(), white.sum())
                if factor <= 1:  # all of it stays in the frame
                    assert m[0].sum() == pytest.approx(400 * factor**2, rel=0.25)
                else:  # zoomed in, part of it may be cropped away
                    assert m[0].sum() <= 1.1 * 400 * factor**2
    # zoomed out, the small corner instance shrinks below 8 pixels and is dropped
    _, m, lab = zoom(rgb, masks, labels, 0.6, np.random.default_rng(0))
    assert list(lab) == [3]
    # coverage masks (uint8) are resampled (area when shrunk) and stay coverage: the zoomed square's total coverage
    # is its area times the factor squared, with fractional values on its edges
    cover = masks.astype(np.uint8) * 255
    for many in (np.repeat(cover, 6, axis=0), np.repeat(masks, 6, axis=0)):  # more masks than cv2 has channels
        for factor in (0.7, 1.3):
            out, m, lab = zoom(rgb, many, np.repeat(labels, 6), factor, np.random.default_rng(1))
            assert m.dtype == many.dtype
            assert m.shape[1:] == out.shape[:2]
    _, c, lab = zoom(rgb, cover, labels, 0.7, np.random.default_rng(1))
    assert c.dtype == np.uint8
    assert list(lab) == [3]
    assert c[0].sum() / 255 == pytest.approx(400 * 0.7**2, rel=0.05)
    assert ((c[0] > 0) & (c[0] < 255)).any()
    with pytest.raises(UserError, match="--zoom"):
        TrainDetectorConfig(data="d", zoom=(1.5, 1.2))


def test_classes_come_from_the_data_and_init_grows_the_category_branch(tiny_dataset, tmp_path):
    """A model trained on a split takes its classes from it; --init keeps every tensor of the trained
    model and the rows of the classes both know, and gives a new class a fresh row."""
    import dataclasses

    import torch

    from perception.inference import load_detector
    from perception.train_detector import TrainDetectorConfig, init_from, save_detector, with_data_classes

    cfg = with_data_classes(TrainDetectorConfig(data=str(tiny_dataset)))
    assert cfg.model.classes == ("cola", "cup", "handset", "apple", "pear")  # the split's categories, id order
    torch.manual_seed(1)
    old = SOLOv2(dataclasses.replace(cfg.model, num_classes=2, classes=("apple", "cola")))
    save_detector(old, tmp_path / "old.safetensors", {})
    old = load_detector(tmp_path / "old.safetensors")  # through fp16, as --init reads it
    torch.manual_seed(2)
    new = SOLOv2(dataclasses.replace(cfg.model, num_classes=3, classes=("cola", "soap", "apple")))
    fresh = new.state_dict()["cate_out.weight"][1].clone()
    grown = init_from(new, tmp_path / "old.safetensors")
    assert grown == {"kept": ["cola", "apple"], "new": ["soap"]}
    a, b = old.state_dict(), new.state_dict()
    assert all(torch.equal(a[k], b[k]) for k in a if not k.startswith("cate_out."))
    assert torch.equal(b["cate_out.weight"][0], a["cate_out.weight"][1])  # cola
    assert torch.equal(b["cate_out.weight"][2], a["cate_out.weight"][0])  # apple
    assert torch.equal(b["cate_out.weight"][1], fresh)  # soap: its fresh initialisation
    assert float(b["cate_out.bias"][1]) == pytest.approx(-4.595)
    other = SOLOv2(dataclasses.replace(cfg.model, cbam=False, num_classes=2, classes=("cola", "soap")))
    with pytest.raises(UserError, match="is another network"):
        init_from(other, tmp_path / "old.safetensors")


def test_detectors_evaluate_on_a_split_by_class_name(tiny_dataset, tmp_path):
    """An eight-class detector and the shipped five-class one both evaluate on a five-class split: the
    classes they share are scored, the ones either lacks are named."""
    import dataclasses

    from perception.inference import SHIPPED_DETECTOR, load_detector
    from perception.train_detector import evaluate_detector, save_detector

    eight = ("cola", "cup", "handset", "apple", "pear", "sponge", "bottle", "block")
    model = SOLOv2(dataclasses.replace(SOLOv2Config(), num_classes=8, classes=eight))
    save_detector(model, tmp_path / "eight.safetensors", {})
    split = tiny_dataset / "val"
    m8 = evaluate_detector(load_detector(tmp_path / "eight.safetensors"), split, limit=1)
    assert m8["classes_scored"] == ["cola", "cup", "handset", "apple", "pear"]
    assert m8["classes_the_split_lacks"] == ["sponge", "bottle", "block"]
    assert m8["classes_the_model_lacks"] == []
    m5 = evaluate_detector(load_detector(SHIPPED_DETECTOR), split, limit=1)
    assert m5["classes_scored"] == ["cola", "cup", "handset", "apple", "pear"]
    assert m5["segm_mAP50"] > 0.5  # the shipped detector finds the cola and the apple
    two = SOLOv2(dataclasses.replace(SOLOv2Config(), num_classes=2, classes=("sponge", "block")))
    save_detector(two, tmp_path / "two.safetensors", {})
    with pytest.raises(UserError, match="share none"):
        evaluate_detector(load_detector(tmp_path / "two.safetensors"), split, limit=1)

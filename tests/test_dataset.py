"""scenegen dataset: deterministic shards, resume after SIGKILL, clean splits, COCO sanity."""

import dataclasses
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from pycocotools.coco import COCO
from pycocotools.cocoeval import COCOeval

from graspkit.errors import UserError
from scenegen.dataset import DatasetConfig, build_dataset, build_shard, scene_id

OBJECTS = ("cola", "cup", "handset", "apple", "pear")
CFG = DatasetConfig(objects=OBJECTS, scenes=6, seed=5, clutter=(0, 2), split=(0.5, 0.25, 0.25), shard_size=2)
CLI = [
    sys.executable,
    "-m",
    "scenegen.cli",
    "dataset",
    "--objects",
    ",".join(OBJECTS),
    "--scenes",
    "6",
    "--seed",
    "5",
    "--clutter",
    "0-2",
    "--split",
    "0.5,0.25,0.25",
    "--shard-size",
    "2",
]


def _finished(out: Path) -> list[int]:
    """Ids of the shards whose manifest exists (finished)."""
    return sorted(int(p.parent.name.split("-")[1]) for p in (out / "shards").glob("shard-*/manifest.json"))


def _files(folder: Path) -> dict[str, bytes]:
    return {
        str(p.relative_to(folder)): p.read_bytes()
        for p in sorted(folder.rglob("*"))
        if p.is_file() and p.relative_to(folder).parts[0] != "logs"
    }


@pytest.fixture(scope="module")
def dataset(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("ds") / "two_workers"
    build_dataset(CFG, out, workers=2)
    return out


def test_splits_load_and_never_share_a_scene(dataset):
    seen = {}
    for split in ("train", "val", "test"):
        coco = COCO(str(dataset / split / "coco.json"))
        ids = [img["scene_id"] for img in coco.dataset["images"]]
        assert len(ids) == {"train": 3, "val": 2, "test": 1}[split]
        for sid in ids:
            assert sid not in seen, f"{sid} in {seen.get(sid)} and {split}"
            seen[sid] = split
        ann_ids = [a["id"] for a in coco.dataset["annotations"]]
        assert len(ann_ids) == len(set(ann_ids))
        assert [c["id"] for c in coco.dataset["categories"]] == [1, 2, 3, 4, 5]
        for img in coco.dataset["images"]:
            assert (dataset / split / img["file_name"]).is_file()
        n_cornell = len(list((dataset / split / "cornell").rglob("pcd*r.png")))
        assert n_cornell == len(ids)
        assert len(list((dataset / split / "jacquard").rglob("*_grasps.txt"))) == len(ids)
    assert sorted(seen) == [scene_id(i) for i in range(6)]


def test_coco_eval_of_ground_truth_is_perfect(dataset):
    gt = COCO(str(dataset / "train" / "coco.json"))
    dets = [
        {"image_id": a["image_id"], "category_id": a["category_id"], "segmentation": a["segmentation"], "score": 1.0}
        for a in gt.dataset["annotations"]
    ]
    ev = COCOeval(gt, gt.loadRes(dets), "segm")
    ev.evaluate()
    ev.accumulate()
    ev.summarize()
    assert ev.stats[0] == pytest.approx(1.0)


def test_summary_counts_classes(dataset):
    summary = json.loads((dataset / "summary.json").read_text())
    assert summary["scenes"] == 6
    assert sum(summary["splits"].values()) == 6
    assert set(summary["instances_per_class"]) <= set(OBJECTS)
    assert sum(summary["instances_per_class"].values()) >= 6
    assert (dataset / "contact_sheet.png").is_file()


def test_scene_depends_only_on_seed_and_index(dataset, tmp_path):
    """Scenes 4 and 5 made as part of a larger dataset are the same bytes."""
    bigger = DatasetConfig(objects=OBJECTS, scenes=10, seed=5, clutter=(0, 2), split=(0.5, 0.25, 0.25), shard_size=2)
    shard = build_shard(bigger, 2, tmp_path)
    for sid in ("scene-000004", "scene-000005"):
        a, b = _files(dataset / "shards" / "shard-00002" / sid), _files(shard / sid)
        assert a == b


@pytest.mark.slow
def test_sigkill_then_rerun_gives_the_same_bytes(dataset, tmp_path):
    out = tmp_path / "killed"
    proc = subprocess.Popen(
        [*CLI, "--out", str(out)], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True
    )
    deadline = time.time() + 120
    while not _finished(out):  # the first shard done (shards start longest first, not in id order)
        assert proc.poll() is None, "the run ended before it could be killed"
        assert time.time() < deadline
        time.sleep(0.05)
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait()
    finished = _finished(out)
    assert len(finished) < CFG.n_shards  # killed part-way
    done = subprocess.run([*CLI, "--out", str(out)], capture_output=True, text=True, check=False)
    assert done.returncode == 0, done.stderr
    runs = [json.loads(line) for line in (out / "logs" / "runs.jsonl").read_text().splitlines()]
    assert not set(finished) & set(runs[-1]["shards_built"])  # the finished shards were not rebuilt
    assert _files(out) == _files(dataset)


def test_other_settings_in_the_same_folder_are_refused(dataset):
    other = DatasetConfig(objects=OBJECTS, scenes=7, seed=5, clutter=(0, 2), split=(0.5, 0.25, 0.25), shard_size=2)
    with pytest.raises(UserError, match="other settings"):
        build_dataset(other, dataset)


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--split", "0.9,0.2,0"], "--split needs three fractions"),
        (["--clutter", "3-1"], "--clutter must be K or LO-HI"),
    ],
)
def test_cli_bad_dataset_args(tmp_path, args, message):
    proc = subprocess.run([*CLI, "--out", str(tmp_path / "x"), *args], capture_output=True, text=True, check=False)
    assert proc.returncode == 2
    assert message in proc.stderr
    assert not (tmp_path / "x").exists()


def test_more_workers_than_shards_is_said(tmp_path):
    """Two workers for a dataset of one shard: one of them would sit idle, so the command says so and how to split it."""
    out = tmp_path / "d"
    args = ["--scenes", "2", "--workers", "2", "--grasp-trials", "0", "--clutter", "0", "--out", str(out)]
    cmd = [sys.executable, "-m", "scenegen.cli", "dataset", "--objects", "apple", *args]
    proc = subprocess.run(cmd, capture_output=True, text=True, check=False)
    assert proc.returncode == 0, proc.stderr
    assert "2 scenes make 1 shard(s) of up to 100 scenes, so only 1 of the 2 workers will have work" in proc.stderr
    assert "--shard-size 1 gives each worker a shard" in proc.stderr


@pytest.mark.slow
def test_ray_executor_gives_the_same_bytes(dataset, tmp_path):
    pytest.importorskip("ray")
    out = tmp_path / "ray"
    build_dataset(CFG, out, workers=2, executor="ray")
    assert _files(out) == _files(dataset)


def test_every_exported_image_opens_in_tifffile_and_imageio_without_imagecodecs(dataset):
    """GR-ConvNet's loaders read depth through imageio -> tifffile; LZW TIFFs needed imagecodecs."""
    helper = Path(__file__).with_name("plain_readers.py")
    done = subprocess.run([sys.executable, str(helper), str(dataset)], capture_output=True, text=True, check=True)
    report = json.loads(done.stdout)
    assert report["failed"] == []
    tiffs = list(dataset.rglob("*.tiff"))
    assert len(tiffs) >= 6 * 4  # a scene: depth, noisy depth, Cornell and Jacquard depth (and their split copies)
    assert report["read"] == len(tiffs) + len(list(dataset.rglob("*.png")))


def _grconvnet_crop_keeps(cpos: Path) -> tuple[int, int]:
    """(rectangles wholly inside GR-ConvNet's 224 px Cornell crop, rectangles): its loader centres the crop
    on the mean of every corner in the file (utils/data/cornell_data.py, _get_crop_attrs)."""
    lines = [[float(v) for v in line.split()] for line in cpos.read_text().splitlines() if line.strip()]
    if not lines:
        return 0, 0
    corners = np.round(np.array(lines)).reshape(-1, 4, 2)  # as it reads them: whole pixels, (x, y) here
    cx, cy = corners.reshape(-1, 2).mean(axis=0).astype(int)
    left, top = max(0, min(cx - 112, 640 - 224)), max(0, min(cy - 112, 480 - 224))
    x, y = corners[..., 0], corners[..., 1]
    kept = ((x >= left) & (x < left + 224) & (y >= top) & (y < top + 224)).all(axis=1)
    return int(kept.sum()), len(corners)


def test_cornell_items_per_instance_fit_the_crop_of_readers_that_centre_on_the_rectangles(tmp_path):
    cfg = DatasetConfig(
        objects=OBJECTS, scenes=3, seed=2, clutter=(3, 4), split=(1.0, 0.0, 0.0), grasp_trials=0, grasp_turned_trials=0
    )
    per_image = tmp_path / "image"
    build_dataset(cfg, per_image)
    per_instance = tmp_path / "instance"
    build_dataset(dataclasses.replace(cfg, cornell_items="per-instance"), per_instance)
    assert _files(per_image / "shards").keys() == _files(per_instance / "shards").keys()  # scenes alike
    split = json.loads((per_instance / "train" / "split.json").read_text())
    assert split["cornell_items"] == "per-instance"
    stems = split["cornell_instances"]
    assert len(stems) > 3  # several instances a frame
    assert set(split["cornell"]) == set(stems)
    files = sorted((per_instance / "train" / "cornell").glob("*/pcd*cpos.txt"))
    assert [f.name[:7] for f in files] == sorted(stems)
    for f in files:  # each item holds the frame itself
        assert (f.parent / f.name.replace("cpos.txt", "r.png")).read_bytes() == (
            per_instance / "train" / "images" / f"{split['cornell'][f.name[:7]]}_rgb.png"
        ).read_bytes()

    def kept(root: Path) -> float:
        counts = np.array([_grconvnet_crop_keeps(f) for f in sorted(root.glob("train/cornell/*/pcd*cpos.txt"))])
        return counts[:, 0].sum() / counts[:, 1].sum()

    assert kept(per_instance) == 1.0  # every rectangle of an item lies in the window the reader crops
    assert kept(per_image) < 0.9  # cluttered frames: the mean-centred crop misses many

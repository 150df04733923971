"""The perception CLI end to end on a small split it generates: both evaluations with the shipped weights,
and a one-epoch training run that resumes from its checkpoint."""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import pytest

from graspkit.provenance import source

pytest.importorskip("torch")

from perception.cli import main as perception
from perception.inference import SHIPPED
from scenegen.dataset import DatasetConfig, build_dataset


def _sha(path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


@pytest.fixture(scope="module")
def data(tmp_path_factory):
    out = tmp_path_factory.mktemp("pc") / "ds"
    cfg = DatasetConfig(
        objects=("cola", "cup", "apple"),
        scenes=4,
        seed=3,
        clutter=(0, 2),
        split=(0.5, 0.25, 0.25),
        shard_size=4,
        grasp_trials=0,
        grasp_turned_trials=0,
    )
    build_dataset(cfg, out)
    return out


def test_eval_grasp_with_the_shipped_weights_writes_its_metrics(data, tmp_path, capsys):
    out = tmp_path / "grasp.json"
    assert perception(["eval-grasp", "--data", str(data / "test"), "--out", str(out)]) == 0
    metrics = json.loads(out.read_text())
    assert 0.0 <= metrics["accuracy"] <= 1.0
    assert metrics["images"] == 1
    assert metrics["provenance"]["weights"]["grasp"]["sha256"] == _sha(SHIPPED["grasp"])
    assert metrics["provenance"]["commit"] == source()["commit"]
    assert "accuracy" in capsys.readouterr().out
    assert perception(["eval-grasp", "--data", str(data / "test"), "--out", str(out)]) == 2  # no --overwrite


def test_eval_grasp_scores_a_cornell_and_a_jacquard_folder(data, tmp_path):
    """A split's own Cornell and Jacquard exports, copied out as a user's Cornell / Jacquard folder and scored
    with --source: the Cornell folder gives the split's figure (the same images and rectangles)."""
    import shutil

    def score(folder: Path, *extra: str) -> dict:
        out = tmp_path / f"{folder.name}.json"
        assert perception(["eval-grasp", "--data", str(folder), *extra, "--out", str(out)]) == 0
        return json.loads(out.read_text())

    split = score(data / "test", "--depth", "perfect")
    cornell = score(Path(shutil.copytree(data / "test" / "cornell", tmp_path / "c")), "--source", "cornell")
    jacquard = score(Path(shutil.copytree(data / "test" / "jacquard", tmp_path / "j")), "--source", "jacquard")
    assert (split["source"], cornell["source"], jacquard["source"]) == ("generated", "cornell", "jacquard")
    assert cornell["images"] == jacquard["images"] == split["images"] == 1
    assert cornell["accuracy"] == split["accuracy"]
    assert 0.0 <= jacquard["accuracy"] <= 1.0


def test_eval_detector_with_the_shipped_weights_scores_the_split(data, tmp_path):
    out = tmp_path / "det" / "metrics.json"
    assert perception(["eval-detector", "--data", str(data / "test"), "--out", str(out)]) == 0
    metrics = json.loads(out.read_text())
    assert metrics["images"] == 1
    assert 0.5 <= metrics["segm_mAP"] <= 1.0  # the shipped detector on scenes of its own objects
    assert set(metrics["segm_AP50_per_class"]) == {"cola", "cup", "handset", "apple", "pear"}
    assert metrics["provenance"]["weights"]["detector"]["sha256"] == _sha(SHIPPED["detector"])
    assert (out.parent / "metrics.png").is_file()


def test_train_grasp_one_epoch_then_resumes(data, tmp_path):
    run = tmp_path / "run"
    # --batch 2: the split's 3 items make one batch an epoch (at the default 8 this trained nothing unnoticed)
    args = ["train-grasp", "--data", str(data), "--out", str(run), "--batch", "2", "--epochs", "1", "--channels", "8"]
    assert perception(args) == 0
    log = (run / "log.csv").read_text().splitlines()
    assert len(log) >= 2
    assert json.loads((run / "last.json").read_text())["step"] == 1  # it trained
    assert (run / "last.safetensors").is_file()
    for record in (run / "config.json", run / "last.json"):  # what trained it
        assert json.loads(record.read_text())["provenance"]["versions"]["torch"] != "missing"
    assert perception(["eval-grasp", "--data", str(data / "test"), "--weights", str(run / "last.safetensors")]) == 0
    assert perception([*args[:-4], "--epochs", "2", "--channels", "8"]) == 0  # resumes: one more epoch
    assert len((run / "log.csv").read_text().splitlines()) > len(log)

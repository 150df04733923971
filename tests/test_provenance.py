"""What made an output: the git commit graspkit runs from, the weights' sha256, and which commit built
which shards of a dataset (kept apart from the files whose bytes the seed fixes)."""

from __future__ import annotations

import hashlib
import json
import os
import subprocess
from pathlib import Path

import numpy as np
import pytest

from graspkit.provenance import REPO, file_sha256, provenance, source
from scenegen.dataset import _record_builder


def _git(*args: str) -> str:
    return subprocess.run(["git", "-C", str(REPO), *args], capture_output=True, text=True, check=True).stdout.strip()


@pytest.mark.skipif(not (REPO / ".git").exists(), reason="graspkit runs from an installed copy, not a checkout")
def test_source_is_the_checkouts_commit_and_state():
    s = source()
    assert s["commit"] == _git("rev-parse", "HEAD")
    assert s["dirty"] == bool(_git("status", "--porcelain", "--untracked-files=no"))


def test_file_sha256_follows_the_file(tmp_path: Path):
    f = tmp_path / "w.bin"
    f.write_bytes(b"one")
    assert file_sha256(f) == hashlib.sha256(b"one").hexdigest()
    f.write_bytes(b"other")  # another size: hashed again, not taken from the cache
    os.utime(f, ns=(1, 1))
    assert file_sha256(f) == hashlib.sha256(b"other").hexdigest()
    assert provenance({"grasp": f, "detector": None})["weights"] == {
        "grasp": {"file": str(f), "sha256": hashlib.sha256(b"other").hexdigest()}
    }


def test_a_scene_folder_says_which_commit_made_it(tmp_path: Path):
    from scenegen.config import SceneConfig
    from scenegen.scene import build_scene

    out = build_scene(SceneConfig(objects=("apple",), seed=2, grasp_trials=0, grasp_turned_trials=0), tmp_path / "s")
    record = json.loads((out / "provenance.json").read_text())
    assert record == json.loads(json.dumps(provenance()))
    assert "commit" not in (out / "meta.json").read_text()  # meta.json's bytes stay those of the seed


def test_a_resumed_dataset_credits_each_shard_to_the_run_that_built_it(tmp_path: Path):
    """A run at another commit claimed shards 0-3 and finished 0 and 1; this run builds 2 and 3."""
    other = {"commit": "0" * 40, "dirty": False, "versions": {"graspkit": "0.0.1"}, "shards": [0, 1, 2, 3]}
    (tmp_path / "provenance.json").write_text(json.dumps({"built_by": [other]}))
    _record_builder(tmp_path, [2, 3])
    runs = json.loads((tmp_path / "provenance.json").read_text())["built_by"]
    assert [r["shards"] for r in runs] == [[0, 1], [2, 3]]
    assert runs[1]["commit"] == source()["commit"]
    _record_builder(tmp_path, [])  # a rerun with nothing left to build changes nothing
    assert json.loads((tmp_path / "provenance.json").read_text())["built_by"] == runs
    _record_builder(tmp_path, [0, 1])  # rebuilt here (say after their folders were removed): all four are ours
    runs = json.loads((tmp_path / "provenance.json").read_text())["built_by"]
    assert [r["shards"] for r in runs] == [[0, 1, 2, 3]]


def test_a_staged_folder_is_complete_or_absent(tmp_path: Path):
    from graspkit.files import MARKER, staged_dir

    out = tmp_path / "out"

    def fail() -> None:
        with staged_dir(out) as tmp:
            (tmp / "half.txt").write_text("half")
            raise RuntimeError("the work failed")

    with pytest.raises(RuntimeError):
        fail()
    assert list(tmp_path.iterdir()) == []  # neither the output nor its temporary folder
    with staged_dir(out) as tmp:
        (tmp / "a.txt").write_text("first")
    assert sorted(p.name for p in out.iterdir()) == [MARKER, "a.txt"]
    with staged_dir(out, marker=False) as tmp:
        (tmp / "b.txt").write_text("second")
    assert sorted(p.name for p in out.iterdir()) == ["b.txt"]  # replaced whole; no marker asked for
    assert [p.name for p in tmp_path.iterdir()] == ["out"]


def test_image_reads_from_threads_leave_stderr_where_it_was(tmp_path):
    """graspkit.files silences fd 2 while OpenCV reads (libpng's own lines); reads from several threads at
    once (reconstruct's silhouettes) must give fd 2 back: a run's warnings went to /dev/null."""
    from concurrent.futures import ThreadPoolExecutor

    import cv2

    from graspkit.files import imread

    cv2.imwrite(str(tmp_path / "a.png"), np.zeros((8, 8, 3), np.uint8))
    before = os.fstat(2)
    with ThreadPoolExecutor(8) as pool:
        assert all(im.shape == (8, 8, 3) for im in pool.map(lambda _: imread(tmp_path / "a.png"), range(2000)))
    after = os.fstat(2)
    assert (after.st_dev, after.st_ino) == (before.st_dev, before.st_ino)


def test_a_folder_another_job_filled_meanwhile_is_not_overwritten(tmp_path: Path):
    """Two jobs with one new --out both passed the check before their work; the later rename replaced the
    earlier result although neither was given --overwrite."""
    from graspkit.errors import UserError
    from graspkit.files import MARKER
    from graspkit.provenance import atomic_output_dir

    out = tmp_path / "r"

    def race() -> None:
        with atomic_output_dir(out) as tmp:
            (tmp / "a.txt").write_text("mine")
            out.mkdir()  # the other job finishes first
            (out / "b.txt").write_text("theirs")
            (out / MARKER).write_text("written by graspkit\n")

    with pytest.raises(UserError, match="written by another job while this one ran; it is left as it is"):
        race()
    assert sorted(p.name for p in out.iterdir()) == sorted([MARKER, "b.txt"])
    assert [p.name for p in tmp_path.iterdir()] == ["r"]  # no temporary folder left
    with atomic_output_dir(out, overwrite=True) as tmp:  # asked for: replaced
        (tmp / "a.txt").write_text("mine")
    assert (out / "a.txt").read_text() == "mine"

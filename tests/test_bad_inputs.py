"""Bad input and faults across the four command lines, table-driven.

Each case runs a CLI's ``main`` in this process on files made here and checks: the exit code (2 bad
input, 1 a fault of the machine), exactly one line on stderr, naming the problem, no traceback, nothing
written or changed in the case's folder, and no process left behind. The signal cases run the CLI as a
child process. Full and read-only disks are small tmpfs mounts: those cases need root (skipped otherwise).
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import signal
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
import pytest

from grasp_eval.cli import main as grasp_eval_main
from graspkit.cli import describe
from graspkit.errors import UserError
from perception.cli import main as perception_main
from reconstruct.cli import main as reconstruct_main
from scenegen.cli import main as scenegen_main

ROOT = Path(__file__).resolve().parents[1]
W = ROOT / "perception" / "weights"
MAINS = {"perception": perception_main, "scenegen": scenegen_main, "grasp-eval": grasp_eval_main}
MAINS["reconstruct"] = reconstruct_main


# --- helpers ---------------------------------------------------------------------------------------
def tree(folder: Path) -> dict[str, str]:
    """Every path under ``folder`` -> a hash of its bytes ('dir' for folders)."""
    out = {}
    for p in sorted(folder.rglob("*")):
        rel = str(p.relative_to(folder))
        if p.is_dir() and not p.is_symlink():
            out[rel] = "dir"
        elif p.is_file():
            out[rel] = hashlib.sha256(p.read_bytes()).hexdigest()
    return out


def children(pid: int) -> set[int]:
    """Live (not zombie) processes whose parent is ``pid``."""
    out = set()
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if int(fields[1]) == pid and fields[0] != "Z":
            out.add(int(stat.parent.name))
    return out


def alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"


def can_mount() -> bool:
    if os.geteuid() != 0 or not shutil.which("mount"):
        return False
    probe = Path(f"/tmp/graspkit-mount-probe-{os.getpid()}")
    probe.mkdir(exist_ok=True)
    mount = ["mount", "-t", "tmpfs", "-o", "size=64k", "tmpfs", str(probe)]
    ok = subprocess.run(mount, capture_output=True, check=False).returncode
    if ok == 0:
        subprocess.run(["umount", str(probe)], check=False)
    probe.rmdir()
    return ok == 0


MOUNTS = can_mount()
needs_mount = pytest.mark.skipif(not MOUNTS, reason="tmpfs mounts need root")


def mount_tmpfs(path: Path, options: str) -> None:
    path.mkdir(parents=True, exist_ok=True)
    subprocess.run(["mount", "-t", "tmpfs", "-o", options, "tmpfs", str(path)], check=True)


@pytest.fixture
def mounts():
    made: list[Path] = []
    yield made
    for m in reversed(made):
        subprocess.run(["umount", "-l", str(m)], check=False)


# --- shared data -------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def split(tmp_path_factory) -> Path:
    """A two-scene dataset (analytic labels); its val split is the one the cases copy and damage."""
    from scenegen.dataset import DatasetConfig, build_dataset

    out = tmp_path_factory.mktemp("bad") / "ds"
    cfg = DatasetConfig(
        objects=("cola", "apple"), scenes=2, split=(0.5, 0.5, 0.0), grasp_trials=0, grasp_turned_trials=0
    )
    build_dataset(cfg, out)
    return out / "val"


@dataclass
class Env:
    """What a case's setup sees: its own folder, a copy of the split, and the mounts it may make."""

    tmp: Path
    split: Path
    mounts: list

    @property
    def data(self) -> Path:
        d = self.tmp / "split"
        if not d.exists():
            shutil.copytree(self.split, d)
        return d

    def file(self, name: str, content: bytes | str = b"") -> Path:
        p = self.tmp / name
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_bytes(content if isinstance(content, bytes) else content.encode())
        return p

    def readonly(self) -> Path:
        m = self.tmp / "ro"
        mount_tmpfs(m, "ro,size=1m")
        self.mounts.append(m)
        return m

    def full(self, size: str = "2m") -> Path:
        m = self.tmp / "full"
        mount_tmpfs(m, f"size={size}")
        self.mounts.append(m)
        return m


def first(pattern: str):
    """Setup helper: the first file of the copied split matching ``pattern``."""
    return lambda e: sorted(e.data.glob(pattern))[0]


def truncate(p: Path) -> None:
    b = p.read_bytes()
    p.write_bytes(b[: len(b) // 3])


# Each case: (id, cli, arguments (a function of Env), expected exit code, text in the message, needs a mount).
def _coco(e: Env, text: str) -> Path:
    (e.data / "coco.json").write_text(text)
    return e.data


def _rle(e: Env, counts: str, size: list[int] | None = None) -> Path:
    """The split with its first annotation's RLE mask replaced."""
    coco = json.loads((e.data / "coco.json").read_text())
    seg = coco["annotations"][0]["segmentation"]
    coco["annotations"][0]["segmentation"] = {"size": size or seg["size"], "counts": counts}
    return _coco(e, json.dumps(coco))


def _heic(e: Env, jpegs: int) -> Path:
    """A folder of ``jpegs`` random JPEGs and five HEIC files (their first bytes only), as a phone's export may be."""
    folder = e.tmp / "phone"
    for k in range(5):
        e.file(f"phone/IMG_{k:04d}.HEIC", b"\x00\x00\x00\x18ftypheic")
    for k in range(jpegs):
        cv2.imwrite(str(folder / f"j{k:02d}.jpg"), np.random.default_rng(k).integers(0, 255, (480, 640, 3), np.uint8))
    return folder


def _det_image(e: Env, how: str) -> Path:
    img = sorted((e.data / "images").glob("*_rgb.png"))[0]
    if how == "delete":
        img.unlink()
    elif how == "truncate":
        truncate(img)
    else:
        img.write_text("not an image")
    return e.data


def _cpos(e: Env, text: str) -> Path:
    sorted(e.data.glob("cornell/*/pcd*cpos.txt"))[0].write_text(text)
    return e.data


def _noisy_depth(e: Env, image: np.ndarray) -> Path:
    """The split with its first sensor-model depth replaced by ``image`` (written as a TIFF)."""
    import tifffile

    tifffile.imwrite(sorted(e.data.glob("images/*_depth_noisy.tiff"))[0], image)
    return e.data


def _no_meta_weights(e: Env) -> Path:
    from safetensors.numpy import save_file

    p = e.tmp / "plain.safetensors"
    save_file({"w": np.zeros(3, np.float32)}, str(p))
    return p


BOARD = {"squares_x": 9, "squares_y": 7, "square_length": 0.03, "marker_length": 0.022, "dictionary": "DICT_5X5_100"}


def _box_obj(e: Env) -> Path:
    """A 50 mm cube standing on z = 0, as an OBJ."""
    v = "".join(f"v {x} {y} {z}\n" for x in (-0.025, 0.025) for y in (-0.025, 0.025) for z in (0, 0.05))
    f = "f 1 3 4 2\nf 5 6 8 7\nf 1 2 6 5\nf 3 7 8 4\nf 1 5 7 3\nf 2 4 8 6\n"
    return e.file("m.obj", v + f)


def _photos(e: Env, n: int = 3, corrupt: bool = False) -> Path:
    import cv2

    d = e.tmp / "photos"
    d.mkdir(exist_ok=True)
    for k in range(n):
        cv2.imwrite(str(d / f"p{k:02d}.png"), np.full((48, 64, 3), (20 * k) % 256, np.uint8))
    if corrupt:
        (d / "p01.png").write_text("not a photo")
    return d


def _marked(folder: Path) -> Path:
    """``folder`` marked as graspkit's output, as a `reconstruct capture` photo set is (so --overwrite may replace it)."""
    from graspkit.files import MARKER

    (folder / MARKER).write_text("written by graspkit\n")
    return folder


def _dataset_copy(e: Env) -> Path:
    d = e.tmp / "ds"
    shutil.copytree(e.split.parent, d)
    return d


def _no_rects(folder: Path) -> Path:
    """``folder`` with every Cornell positive-rectangle file emptied (a split, or a dataset's splits)."""
    for f in folder.glob("**/cornell/*/pcd*cpos.txt"):
        f.write_text("")
    return folder


def _truncated_rgb(folder: Path) -> Path:
    """``folder`` (a dataset) with its first training RGB cut short."""
    truncate(sorted(folder.glob("train/cornell/*/pcd*r.png"))[0])
    return folder


def _no_val(e: Env) -> Path:
    d = _dataset_copy(e)
    shutil.rmtree(d / "val")
    return d


def _no_train_instances(e: Env, split: str = "train") -> Path:
    d = _dataset_copy(e)
    coco = json.loads((d / split / "coco.json").read_text())
    (d / split / "coco.json").write_text(json.dumps({**coco, "annotations": []}))
    return d


def _asset(e: Env) -> Path:
    d = e.tmp / "asset"
    shutil.copytree(ROOT / "assets" / "pear", d)
    return d


# fmt: off
def _mesh(e, name: str, scale: float) -> Path:
    """A 50 x 40 x 80 mm box written as ``name``, its coordinates multiplied by ``scale`` (1000: millimetres)."""
    import trimesh

    path = e.tmp / name
    trimesh.creation.box(extents=(0.05 * scale, 0.04 * scale, 0.08 * scale)).export(path)
    return path


CASES = [
    # perception eval-detector
    ("det-data-missing", "perception", lambda e: ["eval-detector", "--data", str(e.tmp / "nope")], 2, "no such split folder", False),
    ("det-data-is-file", "perception", lambda e: ["eval-detector", "--data", str(e.file("f.txt", "x"))], 2, "is a file", False),
    ("det-data-is-the-dataset", "perception", lambda e: ["eval-detector", "--data", str(_dataset_copy(e))], 2, "give a split folder of a scenegen dataset (here: ", False),
    ("grasp-data-is-the-dataset", "perception", lambda e: ["eval-grasp", "--data", str(_dataset_copy(e))], 2, "give a split folder of a scenegen dataset (here: ", False),
    ("det-coco-truncated", "perception", lambda e: ["eval-detector", "--data", str(_coco(e, '{"images": [{"id": 1'))], 2, "not valid JSON", False),
    ("det-coco-empty-object", "perception", lambda e: ["eval-detector", "--data", str(_coco(e, "{}"))], 2, "not COCO instances", False),
    ("det-coco-no-images", "perception", lambda e: ["eval-detector", "--data", str(_coco(e, '{"images": [], "annotations": [], "categories": []}'))], 2, "lists no images", False),
    ("det-coco-binary", "perception", lambda e: ["eval-detector", "--data", str(_coco(e, "\x00\x01"))], 2, "not valid JSON", False),
    ("det-coco-unknown-class", "perception", lambda e: ["eval-detector", "--data", str(_coco(e, json.dumps({**json.loads((e.data / "coco.json").read_text()), "categories": [{"id": 1, "name": "fork"}]})))], 2, "and the split's (fork) share none", False),
    ("det-rle-wrong-size", "perception", lambda e: ["eval-detector", "--data", str(_rle(e, "PPYo0", [1, 1]))], 2, "has an RLE mask of size [1, 1], not its image's [480, 640]", False),
    ("det-image-deleted", "perception", lambda e: ["eval-detector", "--data", str(_det_image(e, "delete"))], 2, "images that", False),
    ("det-image-truncated", "perception", lambda e: ["eval-detector", "--data", str(_det_image(e, "truncate"))], 2, "not a readable image", False),
    ("det-image-not-image", "perception", lambda e: ["eval-detector", "--data", str(_det_image(e, "text"))], 2, "not a readable image", False),
    ("det-weights-text", "perception", lambda e: ["eval-detector", "--data", str(e.data), "--weights", str(e.file("w.safetensors", "hello"))], 2, "not a safetensors weights file", False),
    ("det-weights-truncated", "perception", lambda e: ["eval-detector", "--data", str(e.data), "--weights", str(e.file("t.safetensors", (W / "solov2_improved.safetensors").read_bytes()[:5000]))], 2, "not a safetensors weights file", False),
    ("det-weights-dir", "perception", lambda e: ["eval-detector", "--data", str(e.data), "--weights", str(e.tmp)], 2, "is a folder", False),
    ("det-weights-missing", "perception", lambda e: ["eval-detector", "--data", str(e.data), "--weights", str(e.tmp / "no.safetensors")], 2, "no such weights file", False),
    ("det-weights-of-grasp-net", "perception", lambda e: ["eval-detector", "--data", str(e.data), "--weights", str(W / "grasp_improved.safetensors")], 2, "pass them to --grasp-weights", False),
    ("det-weights-no-metadata", "perception", lambda e: ["eval-detector", "--data", str(e.data), "--weights", str(_no_meta_weights(e))], 2, "does not hold SOLOv2", False),
    ("det-out-is-dir", "perception", lambda e: ["eval-detector", "--data", str(e.data), "--out", str(e.tmp)], 2, "is a folder", False),
    ("det-out-exists", "perception", lambda e: ["eval-detector", "--data", str(e.data), "--out", str(e.file("m.json", "{}"))], 2, "already exists", False),
    ("det-out-proc", "perception", lambda e: ["eval-detector", "--data", str(e.data), "--out", "/proc/metrics.json"], 2, "cannot be written", False),
    ("det-out-readonly", "perception", lambda e: ["eval-detector", "--data", str(e.data), "--out", str(e.readonly() / "m.json")], 1, "read-only file system", True),
    # perception eval-grasp
    ("grasp-cpos-corrupt", "perception", lambda e: ["eval-grasp", "--data", str(_cpos(e, "378.96 abc\n"))], 2, "not a Cornell rectangle file", False),
    ("grasp-cpos-ragged", "perception", lambda e: ["eval-grasp", "--data", str(_cpos(e, "1 2\n3 4\n5 6\n"))], 2, "not a Cornell rectangle file", False),
    ("grasp-no-cornell", "perception", lambda e: ["eval-grasp", "--data", str(e.tmp)], 2, "has no cornell", False),
    ("grasp-split-json-missing", "perception", lambda e: ["eval-grasp", "--data", str((e.data / "split.json").unlink() or e.data)], 2, "split record", False),
    ("grasp-split-json-truncated", "perception", lambda e: ["eval-grasp", "--data", str(truncate(e.data / "split.json") or e.data)], 2, "not valid JSON", False),
    ("grasp-depth-truncated", "perception", lambda e: ["eval-grasp", "--data", str(truncate(sorted(e.data.glob("images/*_depth_noisy.tiff"))[0]) or e.data)], 2, "not a readable image", False),
    ("grasp-depth-wrong-size", "perception", lambda e: ["eval-grasp", "--data", str(_noisy_depth(e, np.ones((48, 64), np.float32)))], 2, "is 64x48, its RGB", False),
    ("grasp-depth-colour", "perception", lambda e: ["eval-grasp", "--data", str(_noisy_depth(e, np.zeros((480, 640, 3), np.uint8)))], 2, "has 3 channels; a depth image has one", False),
    ("grasp-depth-millimetres", "perception", lambda e: ["eval-grasp", "--data", str(_noisy_depth(e, np.full((480, 640), 650.0, np.float32)))], 2, "reads 650 at its median: depth here is in metres", False),
    ("grasp-rgb-deleted", "perception", lambda e: ["eval-grasp", "--data", str(sorted(e.data.glob("cornell/*/pcd*r.png"))[0].unlink() or e.data)], 2, "is missing", False),
    ("grasp-weights-of-detector", "perception", lambda e: ["eval-grasp", "--data", str(e.data), "--weights", str(W / "solov2_improved.safetensors")], 2, "pass them to --detector-weights", False),
    ("grasp-weights-truncated", "perception", lambda e: ["eval-grasp", "--data", str(e.data), "--weights", str(e.file("t.safetensors", (W / "grasp_improved.safetensors").read_bytes()[:-4000]))], 2, "not a safetensors weights file", False),
    ("grasp-out-is-dir", "perception", lambda e: ["eval-grasp", "--data", str(e.data), "--out", str(e.tmp)], 2, "is a folder", False),
    ("grasp-out-under-file", "perception", lambda e: ["eval-grasp", "--data", str(e.data), "--out", str(e.file("f", "x") / "m.json")], 2, "is a file, not a folder", False),
    # perception training
    ("train-grasp-data-missing", "perception", lambda e: ["train-grasp", "--data", str(e.tmp / "nope"), "--out", str(e.tmp / "run")], 2, "no such dataset folder", False),
    ("train-grasp-out-is-file", "perception", lambda e: ["train-grasp", "--data", str(e.data), "--out", str(e.file("run", "x"))], 2, "is a file", False),
    ("train-grasp-epochs-0", "perception", lambda e: ["train-grasp", "--data", str(e.data), "--out", str(e.tmp / "run"), "--epochs", "0"], 2, "--epochs and --batch", False),
    ("grasp-no-rects", "perception", lambda e: ["eval-grasp", "--data", str(_no_rects(e.data))], 2, "none of its 1 images has a positive grasp rectangle", False),
    ("train-grasp-no-rects", "perception", lambda e: ["train-grasp", "--data", str(_no_rects(_dataset_copy(e))), "--out", str(e.tmp / "run"), "--batch", "1"], 2, "has a positive grasp rectangle (its rectangle files, e.g. 01/pcd0100cpos.txt, are all empty), nothing to learn from", False),
    ("train-grasp-no-val", "perception", lambda e: ["train-grasp", "--data", str(_no_val(e)), "--out", str(e.tmp / "run")], 2, "has no val split (its splits: train)", False),
    ("train-grasp-batch", "perception", lambda e: ["train-grasp", "--data", str(_dataset_copy(e)), "--out", str(e.tmp / "run"), "--batch", "50"], 2, "fewer than one batch of 50", False),
    ("train-det-no-val", "perception", lambda e: ["train-detector", "--data", str(_no_val(e)), "--out", str(e.tmp / "run")], 2, "has no val split (its splits: train)", False),
    ("train-det-batch", "perception", lambda e: ["train-detector", "--data", str(_dataset_copy(e)), "--out", str(e.tmp / "run"), "--batch", "5"], 2, "holds 1 training item, fewer than one batch of 5", False),
    ("train-det-val-no-instances", "perception", lambda e: ["train-detector", "--data", str(_no_train_instances(e, "val")), "--out", str(e.tmp / "run"), "--batch", "1"], 2, "image(s): nothing to validate on", False),
    ("det-no-instances", "perception", lambda e: ["eval-detector", "--data", str(_coco(e, json.dumps({**json.loads((e.data / "coco.json").read_text()), "annotations": []})))], 2, "in its 1 image(s): nothing to score (COCO mAP is undefined without one)", False),
    ("train-det-no-instances", "perception", lambda e: ["train-detector", "--data", str(_no_train_instances(e)), "--out", str(e.tmp / "run"), "--batch", "1"], 2, "holds no instance of the classes to learn", False),
    ("train-det-data-missing", "perception", lambda e: ["train-detector", "--data", str(e.tmp / "nope"), "--out", str(e.tmp / "run")], 2, "no such dataset folder", False),
    ("train-det-out-is-file", "perception", lambda e: ["train-detector", "--data", str(e.data), "--out", str(e.file("run", "x"))], 2, "is a file", False),
    ("train-det-zoom", "perception", lambda e: ["train-detector", "--data", str(e.data), "--out", str(e.tmp / "run"), "--zoom", "2"], 2, "--zoom must be two numbers", False),
    ("train-det-init-text", "perception", lambda e: ["train-detector", "--data", str(e.data), "--out", str(e.tmp / "run"), "--init", str(e.file("w.safetensors", "x"))], 2, "--init", False),
    ("train-det-init-grasp-net", "perception", lambda e: ["train-detector", "--data", str(e.data), "--out", str(e.tmp / "run"), "--init", str(W / "grasp_improved.safetensors")], 2, "does not hold SOLOv2", False),
    ("train-grasp-lr-nan", "perception", lambda e: ["train-grasp", "--data", str(e.data), "--out", str(e.tmp / "run"), "--lr", "nan"], 2, "--lr must be a number > 0, got nan", False),
    ("train-grasp-threads-0", "perception", lambda e: ["train-grasp", "--data", str(e.data), "--out", str(e.tmp / "run"), "--threads", "0"], 2, "--threads must be >= 1", False),
    ("train-grasp-channels-0", "perception", lambda e: ["train-grasp", "--data", str(e.data), "--out", str(e.tmp / "run"), "--channels", "0"], 2, "--channels must be >= 1", False),
    ("train-grasp-seed-negative", "perception", lambda e: ["train-grasp", "--data", str(e.data), "--out", str(e.tmp / "run"), "--seed", "-3"], 2, "--seed must be a whole number from 0 to 2^64 - 1", False),
    ("train-det-seed-2^64", "perception", lambda e: ["train-detector", "--data", str(e.data), "--out", str(e.tmp / "run"), "--seed", str(2**64)], 2, "--seed must be a whole number from 0 to 2^64 - 1", False),
    ("train-det-epochs-0", "perception", lambda e: ["train-detector", "--data", str(e.data), "--out", str(e.tmp / "run"), "--epochs", "0"], 2, "--epochs and --batch must be >= 1", False),
    ("train-det-width", "perception", lambda e: ["train-detector", "--data", str(e.data), "--out", str(e.tmp / "run"), "--width", "0"], 2, "--width must be a multiple of 8", False),
    # A corrupt image is read only with its batch: the new run folder must not stay behind.
    ("train-grasp-rgb-truncated", "perception", lambda e: ["train-grasp", "--data", str(_truncated_rgb(_dataset_copy(e))), "--out", str(e.tmp / "run"), "--batch", "1"], 2, "not a readable image", False),
    ("grasp-cornell-folder", "perception", lambda e: ["eval-grasp", "--data", str(shutil.copytree(e.data / "cornell", e.tmp / "c"))], 2, "this looks like a Cornell folder: pass --source cornell", False),
    ("grasp-depth-with-cornell", "perception", lambda e: ["eval-grasp", "--data", str(shutil.copytree(e.data / "cornell", e.tmp / "c")), "--source", "cornell", "--depth", "noisy"], 2, "--depth is for scenegen splits", False),
    ("train-det-out-readonly", "perception", lambda e: ["train-detector", "--data", str(e.data), "--out", str(e.readonly() / "run")], 1, "read-only file system", True),
    # scenegen build
    ("build-unknown-object", "scenegen", lambda e: ["build", "--objects", "cola,fork", "--out", str(e.tmp / "s")], 2, "unknown object fork", False),
    ("build-no-objects", "scenegen", lambda e: ["build", "--objects", ",", "--out", str(e.tmp / "s")], 2, "needs at least one name", False),
    ("build-twice-named", "scenegen", lambda e: ["build", "--objects", "cola,cola", "--out", str(e.tmp / "s")], 2, "named twice", False),
    ("build-clutter", "scenegen", lambda e: ["build", "--objects", "cola", "--clutter", "99", "--out", str(e.tmp / "s")], 2, "--clutter must be", False),
    ("build-size", "scenegen", lambda e: ["build", "--objects", "cola", "--width", "8", "--out", str(e.tmp / "s")], 2, "image size", False),
    ("build-assets-missing", "scenegen", lambda e: ["build", "--objects", "cola", "--assets", str(e.tmp / "nope"), "--out", str(e.tmp / "s")], 2, "--assets", False),
    ("build-assets-a-file", "scenegen", lambda e: ["build", "--objects", "cola", "--assets", str(e.file("lib", "x")), "--out", str(e.tmp / "s")], 2, "is a file, not a folder", False),
    ("build-assets-one-asset", "scenegen", lambda e: ["build", "--objects", "pear", "--assets", str(ROOT / "assets" / "pear"), "--out", str(e.tmp / "s")], 2, "is one object's asset folder, not a folder of them; give the folder that holds it", False),
    ("build-distractor-unknown", "scenegen", lambda e: ["build", "--objects", "cola", "--distractors", "fork", "--out", str(e.tmp / "s")], 2, "unknown object fork in --distractors", False),
    ("build-turned-trials", "scenegen", lambda e: ["build", "--objects", "cola", "--turned-trials", "-2", "--out", str(e.tmp / "s")], 2, "--turned-trials must be a whole number >= 0, got -2", False),
    ("build-seed", "scenegen", lambda e: ["build", "--objects", "cola", "--seed", "-1", "--out", str(e.tmp / "s")], 2, "--seed must be", False),
    ("build-out-file-overwrite", "scenegen", lambda e: ["build", "--objects", "cola", "--out", str(e.file("mine.txt", "my notes")), "--overwrite"], 2, "is a file, not a folder", False),
    ("build-out-foreign-overwrite", "scenegen", lambda e: ["build", "--objects", "cola", "--out", str(e.file("theirs/notes.txt", "x").parent), "--overwrite"], 2, "not written by graspkit", False),
    ("build-out-exists", "scenegen", lambda e: ["build", "--objects", "cola", "--out", str(e.file("theirs/notes.txt", "x").parent)], 2, "already exists", False),
    ("build-out-cwd", "scenegen", lambda e: (os.chdir(e.tmp), ["build", "--objects", "cola", "--out", ".", "--overwrite"])[1], 2, "the current folder", False),
    ("build-out-parent-of-cwd", "scenegen", lambda e: (os.chdir(e.file("a/b/x", "").parent), ["build", "--objects", "cola", "--out", "..", "--overwrite"])[1], 2, "the current folder", False),
    ("build-out-proc", "scenegen", lambda e: ["build", "--objects", "cola", "--out", "/proc/x"], 2, "cannot be written", False),
    ("build-out-under-file", "scenegen", lambda e: ["build", "--objects", "cola", "--out", str(e.file("f", "x") / "s")], 2, "is a file, not a folder", False),
    ("build-out-readonly", "scenegen", lambda e: ["build", "--objects", "cola", "--out", str(e.readonly() / "s")], 1, "read-only file system", True),
    ("build-full-disk", "scenegen", lambda e: ["build", "--objects", "cola", "--grasp-trials", "0", "--turned-trials", "0", "--out", str(e.full() / "s")], 1, "", True),
    # scenegen dataset
    ("rec-run-name-world", "reconstruct", lambda e: ["run", str(_photos(e)), "--name", "world", "--out", str(e.tmp / "a")], 2, "--name world is the name of MuJoCo's world body", False),
    ("rec-run-into-shipped-catalogue", "reconstruct", lambda e: ["run", str(_photos(e)), "--name", "cola", "--out", str(ROOT / "assets" / "cola"), "--overwrite"], 2, "lies in graspkit's own catalogue", False),
    ("dataset-split-nan", "scenegen", lambda e: ["dataset", "--objects", "cola", "--scenes", "2", "--split", "nan,0,0", "--out", str(e.tmp / "d")], 2, "--split needs three fractions >= 0 that add up to 1", False),
    ("dataset-out-file", "scenegen", lambda e: ["dataset", "--objects", "cola", "--scenes", "2", "--out", str(e.file("mine.txt", "x"))], 2, "is a file, not a folder", False),
    ("dataset-out-cwd", "scenegen", lambda e: (os.chdir(e.tmp), ["dataset", "--objects", "cola", "--scenes", "2", "--out", "."])[1], 2, "the current folder", False),
    ("dataset-out-foreign", "scenegen", lambda e: ["dataset", "--objects", "cola", "--scenes", "2", "--out", str(e.file("theirs/a.txt", "x").parent)], 2, "not a scenegen dataset", False),
    ("dataset-other-settings", "scenegen", lambda e: ["dataset", "--objects", "cola", "--scenes", "3", "--out", str(_dataset_copy(e))], 2, "other settings", False),
    ("dataset-record-corrupt", "scenegen", lambda e: ["dataset", "--objects", "cola", "--scenes", "2", "--out", str(e.file("d/dataset.json", '{"config": ').parent)], 2, "not valid JSON", False),
    ("dataset-split", "scenegen", lambda e: ["dataset", "--objects", "cola", "--scenes", "2", "--split", "0.9,0.2,0", "--out", str(e.tmp / "d")], 2, "--split needs three fractions", False),
    ("dataset-split-text", "scenegen", lambda e: ["dataset", "--objects", "cola", "--scenes", "2", "--split", "a,b,c", "--out", str(e.tmp / "d")], 2, "--split must be three fractions", False),
    ("dataset-scenes-0", "scenegen", lambda e: ["dataset", "--objects", "cola", "--scenes", "0", "--out", str(e.tmp / "d")], 2, "--scenes must be >= 1", False),
    ("dataset-workers-0", "scenegen", lambda e: ["dataset", "--objects", "cola", "--scenes", "2", "--workers", "0", "--out", str(e.tmp / "d")], 2, "--workers must be >= 1", False),
    ("dataset-clutter", "scenegen", lambda e: ["dataset", "--objects", "cola", "--scenes", "2", "--clutter", "3-1", "--out", str(e.tmp / "d")], 2, "--clutter must be K or LO-HI", False),
    ("dataset-unknown-object", "scenegen", lambda e: ["dataset", "--objects", "spoon", "--scenes", "2", "--out", str(e.tmp / "d")], 2, "unknown object spoon in --objects", False),
    ("dataset-ray-refused", "scenegen", lambda e: ["dataset", "--objects", "cola", "--scenes", "2", "--executor", "ray", "--ray-address", "127.0.0.1:1", "--out", str(e.tmp / "d")], 1, "no Ray cluster answers at 127.0.0.1:1", False),
    ("dataset-ray-bad-address", "scenegen", lambda e: ["dataset", "--objects", "cola", "--scenes", "2", "--executor", "ray", "--ray-address", "nowhere", "--out", str(e.tmp / "d")], 2, "--ray-address must be", False),
    ("dataset-out-readonly", "scenegen", lambda e: ["dataset", "--objects", "cola", "--scenes", "2", "--out", str(e.readonly() / "d")], 1, "read-only file system", True),
    # grasp-eval run
    ("eval-planner-unknown", "grasp-eval", lambda e: ["run", "--planner", "magic", "--out", str(e.tmp / "r")], 2, "unknown planner 'magic'", False),
    ("eval-planner-twice", "grasp-eval", lambda e: ["run", "--planner", "oracle,oracle", "--out", str(e.tmp / "r")], 2, "named twice", False),
    ("eval-objects-twice", "grasp-eval", lambda e: ["run", "--objects", "cola,cola", "--out", str(e.tmp / "r")], 2, "an object is named twice in --objects", False),
    ("eval-objects-unknown", "grasp-eval", lambda e: ["run", "--objects", "cola,fork", "--out", str(e.tmp / "r")], 2, "unknown object fork in --objects", False),
    ("eval-distractor-unknown", "grasp-eval", lambda e: ["run", "--distractors", "cola,spoon", "--out", str(e.tmp / "r")], 2, "unknown object spoon in --distractors", False),
    ("eval-clutter-high", "grasp-eval", lambda e: ["run", "--clutter", "3,100", "--out", str(e.tmp / "r")], 2, "--clutter must be levels from 0 to 12 like 0,3,6, got 3,100", False),
    ("eval-clutter-text", "grasp-eval", lambda e: ["run", "--clutter", "a,b", "--out", str(e.tmp / "r")], 2, "--clutter must be whole numbers", False),
    ("eval-trials-0", "grasp-eval", lambda e: ["run", "--trials", "0", "--out", str(e.tmp / "r")], 2, "--trials must be >= 1", False),
    ("eval-grasp-weights-text", "grasp-eval", lambda e: ["run", "--planner", "dgbcm-box", "--grasp-weights", str(e.file("g.safetensors", "x")), "--out", str(e.tmp / "r")], 2, "--grasp-weights", False),
    ("eval-grasp-weights-of-detector", "grasp-eval", lambda e: ["run", "--planner", "dgbcm-box", "--grasp-weights", str(W / "solov2_improved.safetensors"), "--out", str(e.tmp / "r")], 2, "pass them to --detector-weights", False),
    ("eval-detector-weights-of-grasp", "grasp-eval", lambda e: ["run", "--planner", "dgbcm-mask", "--detector-weights", str(W / "grasp_improved.safetensors"), "--out", str(e.tmp / "r")], 2, "pass them to --grasp-weights", False),
    ("eval-detector-weights-dir", "grasp-eval", lambda e: ["run", "--planner", "dgbcm-mask", "--detector-weights", str(e.tmp), "--out", str(e.tmp / "r")], 2, "is a folder", False),
    ("eval-out-proc", "grasp-eval", lambda e: ["run", "--out", "/proc/rep"], 2, "cannot be written", False),
    ("eval-out-file", "grasp-eval", lambda e: ["run", "--out", str(e.file("mine.txt", "x")), "--overwrite"], 2, "is a file, not a folder", False),
    ("eval-out-foreign", "grasp-eval", lambda e: ["run", "--planner", "oracle,dgbcm-box", "--out", str(e.file("theirs/a.txt", "x").parent), "--overwrite"], 2, "not written by graspkit", False),
    ("eval-history-corrupt", "grasp-eval", lambda e: ["run", "--suite", "nightly", "--history", str(e.file("h.jsonl", '{"suite": 1}\n{oops\n')), "--out", str(e.tmp / "r")], 2, "line 2 is not JSON", False),
    ("eval-suite-pinned", "grasp-eval", lambda e: ["run", "--suite", "nightly", "--objects", "cola", "--trials", "2", "--out", str(e.tmp / "r")], 2, "drop --objects, --trials, or run without --suite", False),
    ("eval-history-dir", "grasp-eval", lambda e: ["run", "--suite", "nightly", "--history", str(e.tmp), "--out", str(e.tmp / "r")], 2, "is a folder", False),
    ("eval-out-readonly", "grasp-eval", lambda e: ["run", "--out", str(e.readonly() / "r")], 1, "read-only file system", True),
    # reconstruct
    ("rec-name-upper", "reconstruct", lambda e: ["run", str(_photos(e, 12)), "--name", "Mug", "--out", str(e.tmp / "a")], 2, "--name must be lower-case letters", False),
    ("rec-photos-missing", "reconstruct", lambda e: ["run", str(e.tmp / "nope"), "--name", "x", "--out", str(e.tmp / "a")], 2, "not a folder of photos", False),
    ("rec-photos-heic", "reconstruct", lambda e: ["run", str(_heic(e, 0)), "--name", "x", "--out", str(e.tmp / "a")], 2, "phone, but 5 HEIC file(s) (IMG_0000.HEIC, IMG_0001.HEIC, IMG_0002.HEIC and 2 more); reconstruct reads JPEG and PNG", False),
    ("rec-photos-none", "reconstruct", lambda e: ["run", str(e.file("empty/readme.txt", "x").parent), "--name", "x", "--out", str(e.tmp / "a")], 2, "no JPEG or PNG photos", False),
    ("rec-photo-corrupt", "reconstruct", lambda e: ["run", str(_photos(e, corrupt=True)), "--name", "x", "--out", str(e.tmp / "a")], 2, "cannot read the photo", False),
    ("rec-photos-too-few", "reconstruct", lambda e: ["run", str(_photos(e)), "--name", "x", "--out", str(e.tmp / "a")], 2, "only 3 photos", False),
    ("rec-reference-missing", "reconstruct", lambda e: ["run", str(_photos(e)), "--name", "x", "--reference", str(e.tmp / "nope.obj"), "--out", str(e.tmp / "a")], 2, "no such reference mesh file", False),
    ("rec-poses-garbage", "reconstruct", lambda e: ["run", str(_photos(e)), "--name", "x", "--poses", str(e.file("p.json", "{garbage")), "--out", str(e.tmp / "a")], 2, "not valid JSON", False),
    ("rec-poses-wrong-shape", "reconstruct", lambda e: ["run", str(_photos(e, 12)), "--name", "x", "--poses", str(e.file("p.json", '{"views": 3}')), "--out", str(e.tmp / "a")], 2, "not a cameras.json", False),
    ("rec-board-missing", "reconstruct", lambda e: ["run", str(_photos(e)), "--name", "x", "--board", str(e.tmp / "b.json"), "--out", str(e.tmp / "a")], 2, "no such board description file", False),
    ("rec-board-corrupt", "reconstruct", lambda e: ["run", str(_photos(e)), "--name", "x", "--board", str(e.file("b.json", "[1, 2")), "--out", str(e.tmp / "a")], 2, "board description", False),
    ("rec-board-unknown-field", "reconstruct", lambda e: ["run", str(_photos(e)), "--name", "x", "--board", str(e.file("b.json", '{"squares": 9}')), "--out", str(e.tmp / "a")], 2, "unknown field(s) squares (known: squares_x,", False),
    ("rec-board-field-text", "reconstruct", lambda e: ["run", str(_photos(e)), "--name", "x", "--board", str(e.file("b.json", '{"squares_x": "9"}')), "--out", str(e.tmp / "a")], 2, "squares_x is '9', not a whole number", False),
    ("rec-out-is-the-photos", "reconstruct", lambda e: ["run", str(_marked(_photos(e, 12))), "--name", "x", "--out", str(e.tmp / "photos"), "--overwrite"], 2, "is the PHOTOS folder", False),
    ("rec-out-holds-the-photos", "reconstruct", lambda e: ["run", str(_photos(e, 12)), "--name", "x", "--out", str(e.tmp), "--overwrite"], 2, "is the PHOTOS folder", False),
    ("rec-turned-over-is-the-photos", "reconstruct", lambda e: ["run", str(_photos(e, 12)), "--name", "x", "--turned-over", str(e.tmp / "photos"), "--out", str(e.tmp / "a")], 2, "photos is the PHOTOS folder itself; give the photos of the object upside down", False),
    ("rec-turned-over-missing", "reconstruct", lambda e: ["run", str(_photos(e)), "--name", "x", "--turned-over", str(e.tmp / "nope"), "--out", str(e.tmp / "a")], 2, "no such photo folder", False),
    ("rec-out-file", "reconstruct", lambda e: ["run", str(_photos(e)), "--name", "x", "--out", str(e.file("mine.txt", "x")), "--overwrite"], 2, "is a file, not a folder", False),
    ("rec-out-readonly", "reconstruct", lambda e: ["run", str(_photos(e)), "--name", "x", "--out", str(e.readonly() / "a")], 1, "read-only file system", True),
    ("rec-eval-asset-missing", "reconstruct", lambda e: ["evaluate", str(e.tmp / "nope"), "--reference", str(e.tmp / "r.obj")], 2, "no such asset folder", False),
    ("rec-eval-not-asset", "reconstruct", lambda e: ["evaluate", str(e.tmp), "--reference", str(e.file("r.obj", "v 0 0 0\n"))], 2, "is not an asset folder", False),
    ("rec-eval-reference-missing", "reconstruct", lambda e: ["evaluate", str(_asset(e)), "--reference", str(e.tmp / "r.obj")], 2, "no such reference mesh file", False),
    ("rec-eval-reference-not-mesh", "reconstruct", lambda e: ["evaluate", str(_asset(e)), "--reference", str(e.file("r.stl", "hello"))], 2, "r.stl", False),
    ("rec-eval-reference-mm", "reconstruct", lambda e: ["evaluate", str(_asset(e)), "--reference", str(_mesh(e, "box_mm.stl", 1000))], 2, "80 units across, 784x the asset's 102 mm", False),
    ("rec-run-reference-mm", "reconstruct", lambda e: ["run", str(_photos(e, 12)), "--name", "x", "--reference", str(_mesh(e, "box_mm.stl", 1000)), "--out", str(e.tmp / "a")], 2, "80 units across: the figures are in metres", False),
    ("rec-eval-out-dir", "reconstruct", lambda e: ["evaluate", str(_asset(e)), "--reference", str(e.tmp / "asset/meshes/pear_watertight.obj"), "--out", str(e.tmp)], 2, "is a folder", False),
    ("rec-capture-mesh-missing", "reconstruct", lambda e: ["capture", "--mesh", str(e.tmp / "m.obj"), "--out", str(e.tmp / "p")], 2, "not found", False),
    ("rec-capture-yaw-nan", "reconstruct", lambda e: ["capture", "--mesh", str(_box_obj(e)), "--yaw", "nan", "--out", str(e.tmp / "p")], 2, "--yaw must be a number of degrees, got nan", False),
    ("rec-capture-views-100000", "reconstruct", lambda e: ["capture", "--mesh", str(_box_obj(e)), "--views-per-ring", "100000", "--out", str(e.tmp / "p")], 2, "--views-per-ring must be 1-360", False),
    ("rec-capture-offset-off-board", "reconstruct", lambda e: ["capture", "--mesh", str(_box_obj(e)), "--offset", "1,2", "--out", str(e.tmp / "p")], 2, "lies off the board", False),
    ("rec-capture-width-10", "reconstruct", lambda e: ["capture", "--mesh", str(_box_obj(e)), "--width", "10", "--out", str(e.tmp / "p")], 2, "--width and --height must be 64-8192 pixels", False),
    ("rec-capture-seed-negative", "reconstruct", lambda e: ["capture", "--mesh", str(_box_obj(e)), "--seed", "-1", "--out", str(e.tmp / "p")], 2, "--seed must be a whole number from 0", False),
    ("rec-board-in-millimetres", "reconstruct", lambda e: ["run", str(_photos(e)), "--name", "x", "--board", str(e.file("b.json", json.dumps({**BOARD, "square_length": 30, "marker_length": 22}))), "--out", str(e.tmp / "a")], 2, "the board's lengths are in metres", False),
    ("rec-board-markers-over-dictionary", "reconstruct", lambda e: ["run", str(_photos(e)), "--name", "x", "--board", str(e.file("b.json", json.dumps({**BOARD, "squares_x": 30, "squares_y": 30}))), "--out", str(e.tmp / "a")], 2, "has 450 markers but DICT_5X5_100 only 100", False),
    ("rec-board-pixels-0", "reconstruct", lambda e: ["run", str(_photos(e)), "--name", "x", "--board", str(e.file("b.json", json.dumps({**BOARD, "pixels_per_metre": 0}))), "--out", str(e.tmp / "a")], 2, "pixels_per_metre must be 2000-40000", False),
    ("rec-capture-offset", "reconstruct", lambda e: ["capture", "--mesh", str(e.tmp / "m.obj"), "--offset", "1", "--out", str(e.tmp / "p")], 2, "--offset must be X,Y", False),
    ("rec-capture-three-vertices", "reconstruct", lambda e: ["capture", "--mesh", str(e.file("t.obj", "v 0 0 0\nv .05 0 0\nv 0 .05 0\nf 1 2 3\n")), "--out", str(e.tmp / "p")], 2, "MuJoCo cannot photograph the mesh t.obj: it has fewer than 4 vertices", False),
    ("rec-capture-flat", "reconstruct", lambda e: ["capture", "--mesh", str(e.file("f.obj", "v 0 0 0\nv .05 0 0\nv .05 .05 0\nv 0 .05 0\nf 1 2 3\nf 1 3 4\n")), "--out", str(e.tmp / "p")], 2, "all its vertices lie in one plane", False),
    ("rec-capture-open", "reconstruct", lambda e: ["capture", "--mesh", str(e.file("o.obj", "v 0 0 0\nv .05 0 0\nv .05 .05 0\nv 0 .05 .05\nf 1 2 3\n")), "--out", str(e.tmp / "p")], 2, "its faces enclose almost no volume", False),
    ("rec-capture-mesh-dir", "reconstruct", lambda e: ["capture", "--mesh", str(e.tmp), "--out", str(e.tmp / "p")], 2, "is a folder", False),
    ("rec-capture-millimetres", "reconstruct", lambda e: ["capture", "--mesh", str(_mesh(e, "box_mm.stl", 1000)), "--out", str(e.tmp / "p")], 2, "80 units across: capture takes metres", False),
    ("rec-capture-glb", "reconstruct", lambda e: ["capture", "--mesh", str(_mesh(e, "can.glb", 1)), "--out", str(e.tmp / "p")], 2, "renders OBJ or STL meshes, not .glb", False),
    ("rec-capture-out-file", "reconstruct", lambda e: ["capture", "--mesh", str(ROOT / "assets/pear/meshes/pear.obj"), "--out", str(e.file("mine.txt", "x")), "--overwrite"], 2, "is a file, not a folder", False),
    ("rec-board-squares-given-small", "reconstruct", lambda e: ["board", "--out", str(e.tmp / "b.pdf"), "--square-mm", "5"], 2, "squares of 5 mm are too small to find in photos; use a --square-mm of 10 or more", False),
    ("rec-board-squares-many", "reconstruct", lambda e: ["board", "--out", str(e.tmp / "b.pdf"), "--squares", "30x30"], 2, "squares of 6 mm are too small to find in photos; use fewer --squares or a larger --paper", False),
]
# fmt: on


@pytest.mark.parametrize(("cli", "argv", "code", "message", "mount"), [c[1:] for c in CASES], ids=[c[0] for c in CASES])
def test_bad_input_gives_one_line(cli, argv, code, message, mount, split, tmp_path, capsys, monkeypatch, mounts):
    if mount and not MOUNTS:
        pytest.skip("tmpfs mounts need root")
    monkeypatch.chdir(tmp_path)
    monkeypatch.setenv("GRASPKIT_DEBUG", "0")
    env = Env(tmp_path / "case", split, mounts)
    env.tmp.mkdir()
    args = argv(env)
    before = tree(tmp_path)
    procs = children(os.getpid())
    rc = MAINS[cli](args)
    err = capsys.readouterr().err
    lines = [line for line in err.splitlines() if ": error: " in line]
    assert rc == code, err
    assert "Traceback" not in err
    assert len(lines) == 1, err  # one error line (a command that began its work may have said so first)
    assert err.rstrip().endswith(lines[0]), err
    assert lines[0].startswith(f"{cli}: error: "), err
    assert message in lines[0]
    assert tree(tmp_path) == before, "the failed command wrote or changed files"
    assert children(os.getpid()) <= procs, "the failed command left a process behind"


def test_photos_in_formats_not_read_are_named(split, tmp_path, capsys, monkeypatch):
    """HEIC files beside JPEGs are left out with a notice naming them, never silently; alone, they are the error."""
    monkeypatch.setenv("GRASPKIT_DEBUG", "0")
    e = Env(tmp_path / "case", split, [])
    e.tmp.mkdir()
    rc = reconstruct_main(["run", str(_heic(e, 14)), "--name", "x", "--out", str(e.tmp / "a")])
    err = capsys.readouterr().err
    assert rc == 2, err  # random pictures: no board in them
    assert "reconstruct: notice:" in err
    assert "5 HEIC file(s) left out (IMG_0000.HEIC, IMG_0001.HEIC, IMG_0002.HEIC and 2 more)" in err
    assert "shows in only 0 of 14 photos" in err


@pytest.mark.parametrize(
    ("cli", "argv", "model"),
    [
        ("scenegen", ["build", "--objects", "cola", "--out", "s"], "robotiq_2f85/2f85"),
        ("scenegen", ["dataset", "--objects", "cola", "--scenes", "4", "--out", "d"], "robotiq_2f85/2f85"),
        ("grasp-eval", ["run", "--objects", "cola", "--trials", "1", "--out", "r"], "kinova_gen3/gen3"),
    ],
    ids=["build", "dataset", "grasp-eval"],
)
def test_no_menagerie_fails_before_any_work(cli, argv, model, tmp_path, capsys, monkeypatch):
    """MENAGERIE_ROOT at a folder without the models: one line at once, nothing written. A scene found out after
    settling and rendering, a dataset after four tries of its first scene (and left its folder), grasp-eval after
    its first trial began."""
    monkeypatch.chdir(tmp_path)
    monkeypatch.setenv("GRASPKIT_DEBUG", "0")
    monkeypatch.setenv("MENAGERIE_ROOT", str(tmp_path / "empty"))
    (tmp_path / "empty").mkdir()
    t0 = time.perf_counter()
    rc = MAINS[cli](argv)
    err = capsys.readouterr().err
    assert rc == 2, err
    assert "Traceback" not in err
    lines = [line for line in err.splitlines() if ": error: " in line]
    assert len(lines) == 1, err
    assert f"cannot get the Menagerie model {model}" in lines[0]
    assert "MENAGERIE_ROOT" in lines[0]
    assert "scenes:" not in err  # no progress bar: no work began
    assert "building" not in err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["empty"]
    assert time.perf_counter() - t0 < 10


def test_an_rle_mask_that_runs_past_its_image_is_named_when_training_loads_it(split, tmp_path):
    """Counts that sum past height x width pass every cheap check; pycocotools finds them only when it decodes
    the mask, which training does at the image's first batch: one line naming the annotation, not 'internal error'."""
    from pycocotools import mask as mask_utils

    from perception.train_detector import CocoSplit

    e = Env(tmp_path, split, [])
    h, w = json.loads((e.data / "coco.json").read_text())["annotations"][0]["segmentation"]["size"]
    # A whole image of background, then 10 more pixels of object: a well-formed string whose area (10) passes,
    # which only decoding refuses (a string that ends mid-number, as "P" * 40 did, made pycocotools read past it).
    counts = mask_utils.frPyObjects({"size": [h, w], "counts": [h * w, 10]}, h, w)["counts"].decode()
    data = _rle(e, counts)
    loaded = CocoSplit(data)
    k = loaded.ids.index(json.loads((data / "coco.json").read_text())["annotations"][0]["image_id"])
    with pytest.raises(UserError, match=r"annotation \d+ \(image \d+\) has an RLE mask pycocotools cannot decode"):
        loaded.load(k, 0.5)


def test_ray_client_address_without_ray_client(tmp_path, capsys):
    ray_utils = pytest.importorskip("ray._private.utils")
    if ray_utils.get_ray_client_dependency_error() is None:
        pytest.skip("Ray Client is installed here")
    args = ["dataset", "--objects", "cola", "--scenes", "2", "--executor", "ray"]
    rc = scenegen_main([*args, "--ray-address", "ray://127.0.0.1:1", "--out", str(tmp_path / "d")])
    assert rc == 2
    assert "needs Ray Client: pip install 'ray[client]'" in capsys.readouterr().err
    assert list(tmp_path.iterdir()) == []


@needs_mount
def test_full_disk_grasp_eval_leaves_no_report(tmp_path, capsys, mounts):
    """The report's pictures do not fit: one line, exit 1, no report.html linking missing pictures."""
    disk = Env(tmp_path, tmp_path, mounts).full("300k")
    args = ["run", "--objects", "cola", "--trials", "1", "--clutter", "0", "--out", str(disk / "r")]
    rc = grasp_eval_main(args)
    err = capsys.readouterr().err
    assert rc == 1, err
    assert "could not write the image" in err.strip().splitlines()[-1] or "no space" in err
    assert list(disk.iterdir()) == []


def test_the_suite_covers_enough_cases():
    assert len(CASES) >= 60


def test_debug_shows_the_traceback(tmp_path):
    proc = subprocess.run(
        [sys.executable, "-m", "perception.cli", "eval-grasp", "--data", str(tmp_path / "nope"), "--debug"],
        capture_output=True,
        text=True,
        check=False,
    )
    assert proc.returncode != 0
    assert "Traceback" in proc.stderr
    assert "no such split folder" in proc.stderr


def test_an_unexpected_error_is_one_line_and_points_to_debug():
    code, message = describe(RuntimeError("boom\nsecond line"))
    assert code == 1
    assert (
        message == "internal error (RuntimeError: boom second line); rerun with --debug for the traceback and report it"
    )
    assert describe(OSError(28, "No space left on device", "/x/y.png"))[0] == 1
    assert "no space left" in describe(OSError(28, "No space left on device", "/x/y.png"))[1]


def test_eval_detector_writes_metrics_and_picture_into_a_new_folder(split, tmp_path, capsys):
    out = tmp_path / "new" / "deeper" / "metrics.json"
    assert perception_main(["eval-detector", "--data", str(split), "--out", str(out)]) == 0
    metrics = json.loads(out.read_text())
    assert metrics["images"] == 1
    assert out.with_suffix(".png").is_file()
    assert "drawn in" in capsys.readouterr().err
    # the same --out again: refused, unless --overwrite
    assert perception_main(["eval-detector", "--data", str(split), "--out", str(out)]) == 2
    assert perception_main(["eval-detector", "--data", str(split), "--out", str(out), "--overwrite"]) == 0


def test_reconstruct_evaluate_out_in_a_new_folder(tmp_path):
    out = tmp_path / "new" / "metrics.json"
    mesh = ROOT / "assets/pear/meshes/pear_watertight.obj"
    assert reconstruct_main(["evaluate", str(ROOT / "assets/pear"), "--reference", str(mesh), "--out", str(out)]) == 0
    assert json.loads(out.read_text())["chamfer_mm"] < 0.01


@needs_mount
def test_full_disk_dataset_keeps_nothing_half_written(tmp_path, capsys, mounts):
    env = Env(tmp_path, tmp_path, mounts)
    disk = env.full("3m")
    args = ["dataset", "--objects", "cola", "--scenes", "4", "--shard-size", "1", "--grasp-trials", "0"]
    rc = scenegen_main([*args, "--turned-trials", "0", "--out", str(disk / "d")])
    err = capsys.readouterr().err
    assert rc == 1, err
    assert "Traceback" not in err
    left = list((disk / "d" / "shards").glob("*")) if (disk / "d" / "shards").exists() else []
    assert all((p / "manifest.json").is_file() for p in left), left  # finished shards only, no temp folders


def test_overwrite_replaces_a_graspkit_folder_and_keeps_it_on_failure(tmp_path):
    """--overwrite replaces a folder graspkit wrote; when the new build fails the old one is intact."""
    from graspkit.files import MARKER
    from graspkit.provenance import atomic_output_dir

    out = tmp_path / "r"
    with atomic_output_dir(out) as tmp:
        (tmp / "a.txt").write_text("old")
    assert (out / MARKER).is_file()

    def fail_inside() -> None:
        with atomic_output_dir(out, overwrite=True) as tmp:
            (tmp / "a.txt").write_text("new")
            raise RuntimeError("the work failed")

    with pytest.raises(RuntimeError, match="the work failed"):
        fail_inside()
    assert (out / "a.txt").read_text() == "old"
    with atomic_output_dir(out, overwrite=True) as tmp:
        (tmp / "a.txt").write_text("new")
    assert (out / "a.txt").read_text() == "new"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["r"]  # no temp or trash folders left


# --- signals and processes -----------------------------------------------------------------------
DATASET = [
    sys.executable,
    "-m",
    "scenegen.cli",
    "dataset",
    "--objects",
    "cola,apple",
    "--scenes",
    "24",
]  # long enough to be caught mid-job
DATASET += ["--shard-size", "1", "--workers", "2", "--grasp-trials", "0", "--turned-trials", "0"]


def _start_dataset(out: Path) -> tuple[subprocess.Popen, set[int]]:
    """Start a 2-worker dataset job; return it and its child processes once its first shard is done."""
    proc = subprocess.Popen(
        [*DATASET, "--out", str(out)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,
        # Ctrl-C as in a terminal, even where pytest itself runs in the background (which ignores SIGINT)
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),  # noqa: PLW1509 (no threads run here)
    )
    deadline = time.time() + 120
    while not (out / "shards" / "shard-00000" / "manifest.json").exists():
        assert proc.poll() is None, proc.communicate()
        assert time.time() < deadline
        time.sleep(0.05)
    kids = children(proc.pid)
    assert len(kids) >= 2  # the two workers (and multiprocessing's resource tracker)
    return proc, kids


def _all_gone(pids: set[int], seconds: float) -> bool:
    deadline = time.time() + seconds
    while time.time() < deadline:
        if not any(alive(p) for p in pids):
            return True
        time.sleep(0.1)
    return False


@pytest.mark.parametrize(
    ("sig", "code", "word"), [(signal.SIGTERM, 143, "terminated"), (signal.SIGINT, 130, "interrupted")]
)
def test_signal_stops_the_workers_and_says_how_to_resume(tmp_path, sig, code, word):
    out = tmp_path / "d"
    proc, kids = _start_dataset(out)
    if sig == signal.SIGINT:
        os.killpg(proc.pid, sig)  # Ctrl-C in a terminal signals the whole process group
    else:
        proc.send_signal(sig)
    _, err = proc.communicate(timeout=30)
    assert proc.returncode == code, err
    assert "Traceback" not in err
    last = err.strip().splitlines()[-1]
    assert last.startswith(f"scenegen: {word}")
    assert "run the same command again to resume" in last
    assert _all_gone(kids, 5.0), [p for p in kids if alive(p)]


@pytest.mark.slow  # the edit loop (make test-fast) leaves it to make test
def test_kill_9_of_the_job_takes_its_workers_with_it(tmp_path):
    out = tmp_path / "d"
    proc, kids = _start_dataset(out)
    proc.kill()
    proc.wait()
    assert _all_gone(kids, 5.0), [p for p in kids if alive(p)]
    done = subprocess.run([*DATASET, "--out", str(out)], capture_output=True, text=True, check=False)
    assert done.returncode == 0, done.stderr


def test_the_board_error_names_the_users_folder_when_the_photos_were_downsized(tmp_path, capsys):
    """Large photos are prepared as downsized copies in a temporary folder; the error named that folder."""
    import cv2

    from reconstruct.cli import main as reconstruct_main

    photos = tmp_path / "photos"
    photos.mkdir()
    rng = np.random.default_rng(1)
    for k in range(12):
        cv2.imwrite(str(photos / f"IMG_{k:04d}.jpg"), rng.integers(0, 256, (1500, 2000, 3), dtype=np.uint8))
    assert reconstruct_main(["run", str(photos), "--name", "x", "--out", str(tmp_path / "a")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert "downsized" in err[0]  # the notice of the preparation
    assert f"shows in only 0 of 12 photos in {photos} (need 3)" in err[-1]


def test_photos_without_the_board_fail_in_seconds_before_sfm(tmp_path):
    """Issue 19: 20 real photos without a board ran 68 s of SfM before saying so."""
    import cv2

    photos = tmp_path / "photos"
    photos.mkdir()
    rng = np.random.default_rng(0)
    for k in range(24):  # textured, so SfM would have work to do
        img = cv2.resize(rng.integers(0, 256, (60, 80, 3), dtype=np.uint8), (640, 480), interpolation=cv2.INTER_CUBIC)
        cv2.imwrite(str(photos / f"IMG_{k:04d}.jpg"), img)
    t0 = time.perf_counter()
    done = subprocess.run(
        [sys.executable, "-m", "reconstruct.cli", "run", str(photos), "--name", "x", "--out", str(tmp_path / "a")],
        capture_output=True,
        text=True,
        check=False,
    )
    elapsed = time.perf_counter() - t0
    assert done.returncode == 2, done.stderr
    assert "shows in only 0 of 24 photos" in done.stderr
    assert len(done.stderr.strip().splitlines()) == 1
    assert elapsed < 10.0
    assert not (tmp_path / "a").exists()


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT])
def test_a_signal_during_coacd_stops_the_import_at_once(tmp_path, sig):
    """Python runs signal handlers only between bytecodes: SIGTERM to `assets import` of a scan waited for CoACD
    to return (over 10 minutes for a 328k-triangle sphere; killed with -9)."""
    import trimesh

    scan = trimesh.boolean.union(  # 20k+ triangles, not convex: CoACD cuts it for many seconds
        [trimesh.creation.icosphere(5, radius=0.04), trimesh.creation.box(extents=(0.11, 0.02, 0.02))],
        engine="manifold",
    )
    scan.export(tmp_path / "scan.stl")
    out = tmp_path / "lib" / "scan"
    proc = subprocess.Popen(
        [sys.executable, "-m", "assets.cli", "import", str(tmp_path / "scan.stl"), "--name", "scan", "--out", str(out)],
        stderr=subprocess.PIPE,
        text=True,
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),  # noqa: PLW1509 (no threads run here)
    )
    lines = []
    while "quadric decimation" not in (line := proc.stderr.readline()):  # the notice printed just before CoACD
        assert line, lines  # the import ended before CoACD
        lines.append(line)
    time.sleep(1.0)
    assert proc.poll() is None  # still cutting
    t0 = time.perf_counter()
    proc.send_signal(sig)
    err = proc.stderr.read()
    proc.wait(timeout=60)
    assert time.perf_counter() - t0 < 3.0
    assert proc.returncode == (143 if sig == signal.SIGTERM else 130)
    assert "Traceback" not in err
    assert not out.exists()
    assert not (tmp_path / "lib").exists() or not any((tmp_path / "lib").iterdir())  # no half-written folder


def test_a_failed_sfm_is_said_in_graspkit_lines_only(tmp_path):
    """COLMAP's own error line (``E... sfm.cc:310] Failed to create any sparse model``) came before the one
    line saying what to do; without --verbose stderr holds graspkit's lines alone."""
    from reconstruct.capture import CaptureConfig, capture

    one = capture(
        CaptureConfig(width=640, height=480, elevations_deg=(40.0,), views_per_ring=1),
        ROOT / "assets/pear/meshes/pear.obj",
        tmp_path / "one",
    )
    photos = tmp_path / "photos"
    photos.mkdir()
    (img,) = (one / "images").iterdir()
    for k in range(12):  # the board in every photo, but no baseline between them
        shutil.copy(img, photos / f"IMG_{k:04d}{img.suffix}")
    done = subprocess.run(
        [sys.executable, "-m", "reconstruct.cli", "run", str(photos), "--name", "x", "--out", str(tmp_path / "a")],
        capture_output=True,
        text=True,
        check=False,
    )
    assert done.returncode == 2, done.stderr
    lines = done.stderr.strip().splitlines()
    assert all(line.startswith("reconstruct") for line in lines), done.stderr
    assert "structure from motion registered" in lines[-1]
    assert not (tmp_path / "a").exists()


def test_an_assets_root_without_assets_is_named(tmp_path, capsys, monkeypatch):
    """A wrong --assets folder (empty, or the photos) gave no word: only an unknown name later, or nothing."""
    import assets

    monkeypatch.setenv(assets.ENV, "")  # add_roots extends it; restored after the test
    (tmp_path / "lib").mkdir()
    assets.add_roots([tmp_path / "lib"])
    assert "notice: --assets" in capsys.readouterr().err
    (tmp_path / "lib" / "pear").symlink_to(ROOT / "assets" / "pear")  # a root that holds one asset: nothing said
    assets.add_roots([tmp_path / "lib"])
    assert capsys.readouterr().err == ""


def test_capture_says_when_its_set_is_too_small_for_run(tmp_path, capsys):
    """`capture --views-per-ring 2` made 4 photos without a word; `run` then refuses fewer than 12."""
    from reconstruct.cli import main as reconstruct_main

    mesh = str(ROOT / "assets/pear/meshes/pear.obj")
    argv = ["capture", "--mesh", mesh, "--width", "320", "--height", "240", "--views-per-ring", "2"]
    assert reconstruct_main([*argv, "--out", str(tmp_path / "p")]) == 0
    assert "4 photos (2 a ring) are fewer than the 12 that `reconstruct run` takes" in capsys.readouterr().err


def test_turned_trials_with_no_trials_are_said_to_be_none(tmp_path, capsys):
    """`--turned-trials 2 --grasp-trials 0` made analytic labels without a word about the turned trials asked for."""
    argv = ["build", "--objects", "cola", "--turned-trials", "2", "--grasp-trials", "0", "--out", str(tmp_path / "s")]
    assert scenegen_main(argv) == 0
    assert "--turned-trials 2 turns tried grasps, and --grasp-trials 0 tries none" in capsys.readouterr().err
    assert scenegen_main(["build", "--objects", "cola", "--grasp-trials", "0", "--out", str(tmp_path / "t")]) == 0
    assert "notice" not in capsys.readouterr().err


def test_a_second_dataset_job_on_one_folder_is_refused_at_once(tmp_path, capsys):
    """Two `scenegen dataset` runs on one --out removed each other's half-made shards: the first died with "no
    such file or folder: .../.shard-00000.tmp-.../scene-000000". The folder is now one job's at a time."""
    from graspkit.files import job_lock

    out = tmp_path / "d"
    argv = ["dataset", "--objects", "cola", "--scenes", "2", "--grasp-trials", "0", "--out", str(out)]
    assert scenegen_main(argv) == 0
    capsys.readouterr()
    with job_lock(out, "scenegen dataset", "rerun", lock=out / "logs" / "job.lock"):  # a first job, still running
        before = tree(tmp_path)
        assert scenegen_main(argv) == 2
        err = capsys.readouterr().err.strip()
        assert f"scenegen: error: another scenegen dataset job (process {os.getpid()}) is writing {out}" in err
        assert tree(tmp_path) == before
    assert scenegen_main(argv) == 0  # the first job done: this one runs


def test_a_second_training_on_one_run_folder_is_refused_at_once(split, tmp_path, capsys):
    """Two trainings on one --out would overwrite each other's checkpoints and log."""
    from perception.runs import run_lock

    e = Env(tmp_path / "case", split, [])
    e.tmp.mkdir()
    data, run = _dataset_copy(e), tmp_path / "run"
    with run_lock(run):  # a first training, running
        before = tree(tmp_path)
        assert perception_main(["train-grasp", "--data", str(data), "--out", str(run), "--batch", "1"]) == 2
        err = capsys.readouterr().err.strip()
        assert f"perception: error: another perception training job (process {os.getpid()}) is writing {run};" in err
        assert err.endswith("then rerun the same command to resume")
        assert tree(tmp_path) == before

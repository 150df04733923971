"""Train and evaluate the grasp network (GR-ConvNet or the improved one), resumable, on the CPU.

``train_grasp(cfg, out)`` writes into ``out`` (e.g. ``runs/grasp-improved``):

    config.json          the resolved config, versions
    last.pt              model + optimiser + position (epoch, batch): rerun the same command to resume
    last.safetensors     the weights at the end of the last epoch (fp16)
    best.safetensors     the weights of the best validation accuracy so far (fp16), best.json beside it
    log.csv, curves.png  loss per logged step and validation accuracy per epoch

Adam (lr 1e-3, as GR-ConvNet), constant, or with ``decay_epochs`` > 0 a cosine over the last
``decay_epochs`` epochs down to 1% of it (GR-ConvNet keeps it constant; its validation accuracy then swings
from epoch to epoch, and the best-epoch pick with it); batch 8, channels_last, and bf16 autocast where the CPU has bf16
kernels (they nearly halve a step on an AVX-512-BF16 CPU; on AVX2 alone bf16 is many times slower), one seed for the weights, the order of the images and the augmentation.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from graspkit.errors import UserError
from perception.grasp_data import GraspDataset, check_rectangles, cornell, generated_split, jacquard, split_files
from perception.grasp_metric import correct, detect_grasps
from perception.grasp_net import GraspNetConfig
from perception.inference import predict_maps
from perception.runs import (
    Checkpoint,
    Schedule,
    check_batches,
    check_training_numbers,
    dataset_split,
    open_run,
    plot_curves,
    resolve_run_bf16,
    run_lock,
    save_fp16,
    train_loop,
)

if TYPE_CHECKING:
    from perception.grasp_net import GraspNet


@dataclass(frozen=True)
class TrainGraspConfig:
    data: str  # a scenegen dataset folder (with train/ and val/), or a Cornell / Jacquard root
    source: str = "generated"  # generated | cornell | jacquard
    depth: str = "noisy"  # generated data: "noisy" (the sensor model) or "perfect" depth
    net: GraspNetConfig = field(default_factory=GraspNetConfig)
    epochs: int = 30
    batch: int = 8
    lr: float = 1e-3
    decay_epochs: int = 0  # the last ones, cosine to 1% of lr (0: constant, as GR-ConvNet)
    crop: int = 224
    scale: float = 0.5  # image scale the network works at (our 640x480 scenes -> 320x240)
    seed: int = 0
    augment: bool = True  # GR-ConvNet's rotation and zoom, and a random crop shift
    bf16: bool | None = None  # None: bf16 autocast where the CPU computes it natively (resolved, recorded)
    threads: int = 2
    val_fraction: float = 0.1  # Cornell / Jacquard only (generated data has its val split)
    split_by: str = "image"  # Cornell / Jacquard: "image" or "object"
    val_images: int = 200  # validation images evaluated each epoch (the first ones)
    eval_every: int = 1  # epochs
    log_every: int = 20  # steps
    checkpoint_every: int = 200  # steps (and at each epoch's end)

    def __post_init__(self) -> None:
        if self.source not in ("generated", "cornell", "jacquard"):
            raise UserError(f"--source must be generated, cornell or jacquard, got {self.source!r}")
        if self.depth not in ("noisy", "perfect"):
            raise UserError(f"--depth must be noisy or perfect, got {self.depth!r}")
        check_training_numbers(self)
        if self.net.channels < 1:
            raise UserError(f"--channels must be >= 1 (GR-ConvNet: 32), got {self.net.channels}")
        if not 0 <= self.decay_epochs <= self.epochs:
            raise UserError(f"--decay-epochs must be from 0 to --epochs ({self.epochs}), got {self.decay_epochs}")
        if self.crop % 4:
            raise UserError(f"--crop must be a multiple of 4, got {self.crop}")


def learning_rate(cfg: TrainGraspConfig, epoch: float) -> float:
    """The lr at (fractional) ``epoch``: constant, then a cosine to 1% over the last ``decay_epochs``."""
    start = cfg.epochs - cfg.decay_epochs
    if cfg.decay_epochs == 0 or epoch <= start:
        return cfg.lr
    t = min((epoch - start) / cfg.decay_epochs, 1.0)
    return cfg.lr * (0.01 + 0.99 * 0.5 * (1 + math.cos(math.pi * t)))


def grasp_files(cfg: TrainGraspConfig) -> tuple[list, list]:
    """(train items, validation items) of ``cfg``'s source: a scenegen dataset's splits, or Cornell / Jacquard split by image or object."""
    root = Path(cfg.data)
    if not root.exists():
        raise UserError(f"{root} does not exist: give a dataset folder")
    if cfg.source == "generated":
        return generated_split(dataset_split(root, "train"), cfg.depth), generated_split(
            dataset_split(root, "val"), cfg.depth
        )
    files = cornell(root) if cfg.source == "cornell" else jacquard(root)
    return split_files(files, cfg.val_fraction, cfg.split_by, cfg.seed)


def _torch(threads: int):
    import torch

    torch.set_num_threads(threads)
    return torch


def make_model(net: GraspNetConfig) -> GraspNet:
    """A fresh GraspNet (improved or original) of ``net``."""
    from perception.grasp_net import GraspNet

    return GraspNet(net)


def evaluate(
    model: GraspNet, files: list, crop: int, scale: float, bf16: bool | None = None, channels: str = "rgbd"
) -> dict:
    """GR-ConvNet's accuracy: the top quality peak of each image against its rectangles (crop at the
    grasps' centre, no augmentation); plus the latency of a forward pass.

    Also a stricter diagnostic, not in GR-ConvNet: the angle error to the ground-truth rectangle whose centre
    is nearest the prediction (median, degrees) and the accuracy against that rectangle alone. Where an object
    carries rectangles at many angles (our labels: every antipodal pair), "some rectangle" forgives a wrong
    angle that the nearest one does not."""
    from perception.grasp_metric import angle_difference

    model.eval()
    ds = GraspDataset(files, crop=crop, scale=scale, augment=False, cache=False, channels=channels)
    hits, n, times, nearest_err, nearest_hits = 0, 0, [], [], 0
    for i in range(len(ds)):
        x, _t, rects = ds[i]
        if not rects:
            continue
        t0 = time.perf_counter()
        q, ang, w = predict_maps(model, x, bf16)
        times.append(time.perf_counter() - t0)
        found = detect_grasps(q, ang, w, n=1)
        n += 1
        hits += bool(found) and correct(found[0][0], rects)
        if found:
            g = found[0][0]
            near = min(rects, key=lambda r: (r.x - g.x) ** 2 + (r.y - g.y) ** 2)
            nearest_err.append(float(np.degrees(angle_difference(g.angle, near.angle))))
            nearest_hits += correct(g, [near])
    return {
        "accuracy": hits / n if n else 0.0,
        "images": n,
        "nearest_rect_angle_error_deg": round(float(np.median(nearest_err)), 2) if nearest_err else None,
        "nearest_rect_accuracy": nearest_hits / n if n else 0.0,
        "latency_ms": 1000 * float(np.median(times)) if times else None,
    }


def train_grasp(cfg: TrainGraspConfig, out: Path, progress: bool = True, max_steps: int | None = None) -> dict:
    """Train (or resume) into ``out``. ``max_steps`` stops early (tests). Returns the last evaluation."""
    torch = _torch(cfg.threads)
    cfg = resolve_run_bf16(cfg, out)
    trainer = _GraspTrainer(cfg, Path(out), torch)  # the data checked before the run folder is made
    with run_lock(out):
        out = open_run(out, cfg)
        ckpt = Checkpoint(out, trainer.model, trainer.opt)
        schedule = Schedule(cfg.epochs, cfg.batch, cfg.log_every, cfg.checkpoint_every, cfg.eval_every)
        fields = ["epoch", "step", "loss", "quality", "cos", "sin", "width", "val_accuracy", "seconds"]
        return train_loop(out, trainer, ckpt, ckpt.load(), schedule, fields, progress, max_steps)


class _GraspTrainer:
    """The grasp network's part of :func:`perception.runs.train_loop`: Adam on the four maps' loss."""

    def __init__(self, cfg: TrainGraspConfig, out: Path, torch) -> None:
        train_files, self.val_files = grasp_files(cfg)
        check_rectangles(train_files, f"the training share of {cfg.data}", "learn from")
        check_rectangles(self.val_files, f"the validation share of {cfg.data}", "choose the best epoch by")
        self.channels = {4: "rgbd", 3: "rgb", 1: "depth"}[cfg.net.input_channels]
        self.ds = GraspDataset(
            train_files, crop=cfg.crop, scale=cfg.scale, augment=cfg.augment, seed=cfg.seed, channels=self.channels
        )
        torch.manual_seed(cfg.seed)
        self.model = make_model(cfg.net).to(memory_format=torch.channels_last)
        self.opt = torch.optim.Adam(self.model.parameters(), lr=cfg.lr)
        self.cfg, self.out, self.torch = cfg, out, torch
        self.batches = check_batches(len(self.ds), cfg.batch, f"the training share of {cfg.data}")

    def begin_epoch(self, epoch: int) -> np.ndarray:
        self.ds.epoch = epoch
        self.model.train()
        return np.random.default_rng([self.cfg.seed, epoch]).permutation(len(self.ds))

    def step(self, items: np.ndarray, epoch: int, batch: int, step: int) -> tuple[float, dict]:
        from perception.grasp_net import grasp_loss

        torch, cfg = self.torch, self.cfg
        for g in self.opt.param_groups:
            g["lr"] = learning_rate(cfg, epoch + batch / self.batches)
        pairs = [self.ds[int(k)] for k in items]
        x = torch.from_numpy(np.stack([it[0] for it in pairs])).contiguous(memory_format=torch.channels_last)
        y = torch.from_numpy(np.stack([it[1] for it in pairs]))
        with torch.autocast("cpu", dtype=torch.bfloat16, enabled=cfg.bf16):
            pred = self.model(x)
        loss, parts = grasp_loss(pred, y)
        self.opt.zero_grad(set_to_none=True)
        loss.backward()
        self.opt.step()
        value = float(loss.detach())
        return value, {"loss": round(value, 6), **{k: round(v, 6) for k, v in parts.items()}}

    def evaluate(self) -> tuple[float, dict, dict]:
        cfg = self.cfg
        result = evaluate(self.model, self.val_files[: cfg.val_images], cfg.crop, cfg.scale, cfg.bf16, self.channels)
        return result["accuracy"], {"val_accuracy": round(result["accuracy"], 4)}, result

    def save(self, path: Path, info: dict) -> None:
        save_weights(self.model, path, self.cfg.net, info)

    def plot(self, rows: list[dict]) -> None:
        plot_curves(
            self.out / "curves.png", rows, "loss (smooth L1, sum of 4 maps)", {"val_accuracy": "validation accuracy"}
        )


def save_weights(model: GraspNet, path: Path, net: GraspNetConfig, info: dict) -> None:
    """fp16 safetensors with the network config in its metadata, and a JSON beside it."""
    save_fp16(model, path, "net", net, info)

"""Train and evaluate the grasp network (GR-ConvNet or the improved one), resumable, on the CPU.

``train_grasp(cfg, out)`` writes into ``out`` (e.g. ``runs/grasp-improved``):

    config.json          the resolved config, versions
    last.pt              model + optimiser + position (epoch, batch): rerun the same command to resume
    last.safetensors     the weights at the end of the last epoch (fp16)
    best.safetensors     the weights of the best validation accuracy so far (fp16), best.json beside it
    log.csv, curves.png  loss per logged step and validation accuracy per epoch

Adam (lr 1e-3, as GR-ConvNet), constant, or with ``decay_epochs`` > 0 a cosine over the last
``decay_epochs`` epochs down to 1% of it (GR-ConvNet keeps it constant; its validation accuracy then swings
from epoch to epoch, and the best-epoch pick with it); batch 8, bf16 autocast and channels_last (both nearly halve a step on
an AVX-512-BF16 CPU), one seed for the weights, the order of the images and the augmentation.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from graspkit.errors import UserError
from perception.grasp_data import GraspDataset, cornell, generated_split, jacquard, split_files
from perception.grasp_metric import correct, detect_grasps
from perception.grasp_net import GraspNetConfig
from perception.inference import predict_maps
from perception.runs import Checkpoint, RunLog, open_run, plot_curves, save_fp16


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
    bf16: bool = True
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
        if self.epochs < 1 or self.batch < 1 or self.lr <= 0:
            raise UserError("--epochs and --batch must be >= 1 and --lr > 0")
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
        return generated_split(root / "train", cfg.depth), generated_split(root / "val", cfg.depth)
    files = cornell(root) if cfg.source == "cornell" else jacquard(root)
    return split_files(files, cfg.val_fraction, cfg.split_by, cfg.seed)


def _torch(threads: int):
    import torch

    torch.set_num_threads(threads)
    return torch


def make_model(net: GraspNetConfig):
    """A fresh GraspNet (improved or original) of ``net``."""
    from perception.grasp_net import GraspNet

    return GraspNet(net)


def evaluate(model, files, crop: int, scale: float, bf16: bool = True, channels: str = "rgbd") -> dict:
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


def train_grasp(cfg: TrainGraspConfig, out: Path, progress: bool = True, max_steps: int | None = None) -> dict:  # noqa: PLR0915 (the training loop; sharing one skeleton with train_detector is open (issue 23))
    """Train (or resume) into ``out``. ``max_steps`` stops early (tests). Returns the last evaluation."""
    from tqdm import tqdm

    torch = _torch(cfg.threads)
    from perception.grasp_net import grasp_loss

    out = open_run(out, cfg)
    train_files, val_files = grasp_files(cfg)
    channels = {4: "rgbd", 3: "rgb", 1: "depth"}[cfg.net.input_channels]
    ds = GraspDataset(
        train_files, crop=cfg.crop, scale=cfg.scale, augment=cfg.augment, seed=cfg.seed, channels=channels
    )
    torch.manual_seed(cfg.seed)
    model = make_model(cfg.net).to(memory_format=torch.channels_last)
    opt = torch.optim.Adam(model.parameters(), lr=cfg.lr)
    ckpt = Checkpoint(out, model, opt)
    epoch, start_batch, step, best = ckpt.load()
    fields = ["epoch", "step", "loss", "quality", "cos", "sin", "width", "val_accuracy", "seconds"]
    log = RunLog(out, fields)

    n_batches = len(ds) // cfg.batch
    last_eval: dict = {}
    t_start = time.perf_counter()
    while epoch < cfg.epochs:
        ds.epoch = epoch
        order = np.random.default_rng([cfg.seed, epoch]).permutation(len(ds))
        model.train()
        bar = tqdm(
            range(start_batch, n_batches), desc=f"epoch {epoch + 1}/{cfg.epochs}", disable=not progress, unit="batch"
        )
        for b in bar:
            for g in opt.param_groups:
                g["lr"] = learning_rate(cfg, epoch + b / n_batches)
            items = [ds[int(k)] for k in order[b * cfg.batch : (b + 1) * cfg.batch]]
            x = torch.from_numpy(np.stack([it[0] for it in items])).contiguous(memory_format=torch.channels_last)
            y = torch.from_numpy(np.stack([it[1] for it in items]))
            with torch.autocast("cpu", dtype=torch.bfloat16, enabled=cfg.bf16):
                pred = model(x)
            loss, parts = grasp_loss(pred, y)
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
            step += 1
            bar.set_postfix(loss=f"{float(loss.detach()):.4f}")
            if step % cfg.log_every == 0:
                log.append(
                    {
                        "epoch": epoch,
                        "step": step,
                        "loss": round(float(loss.detach()), 6),
                        **{k: round(v, 6) for k, v in parts.items()},
                        "seconds": round(time.perf_counter() - t_start, 1),
                    }
                )
            if step % cfg.checkpoint_every == 0:
                ckpt.save(epoch, b + 1, step, best)
            if max_steps is not None and step >= max_steps:
                ckpt.save(epoch, b + 1, step, best)
                return {"steps": step}
        start_batch = 0
        epoch += 1
        save_weights(model, out / "last.safetensors", cfg.net, {"epoch": epoch, "step": step})
        if epoch % cfg.eval_every and epoch < cfg.epochs:
            ckpt.save(epoch, 0, step, best)
            continue
        last_eval = evaluate(model, val_files[: cfg.val_images], cfg.crop, cfg.scale, cfg.bf16, channels)
        log.append(
            {
                "epoch": epoch,
                "step": step,
                "val_accuracy": round(last_eval["accuracy"], 4),
                "seconds": round(time.perf_counter() - t_start, 1),
            }
        )
        if last_eval["accuracy"] > best:
            best = last_eval["accuracy"]
            save_weights(model, out / "best.safetensors", cfg.net, {"epoch": epoch, "step": step, **last_eval})
        ckpt.save(epoch, 0, step, best)
        plot_curves(
            out / "curves.png",
            log.rows(),
            "loss (smooth L1, sum of 4 maps)",
            {"val_accuracy": "validation accuracy"},
        )
    return last_eval


def save_weights(model, path: Path, net: GraspNetConfig, info: dict) -> None:
    """fp16 safetensors with the network config in its metadata, and a JSON beside it."""
    save_fp16(model, path, "net", net, info)

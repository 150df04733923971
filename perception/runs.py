"""What both trainers share: a run folder bound to its config, its checkpoint and log, fp16 safetensors
weights, the curves picture, and the training loop itself (:func:`train_loop`)."""

from __future__ import annotations

import contextlib
import csv
import dataclasses
import json
import time
from pathlib import Path
from typing import TYPE_CHECKING, Any, Protocol

import numpy as np

from graspkit.errors import UserError, check_seed
from graspkit.provenance import provenance, write_json

if TYPE_CHECKING:
    import torch


def resolve_run_bf16(cfg: Any, out: Path) -> Any:
    """``cfg`` with ``bf16`` None (auto) made a bool: what the run in ``out`` began with (a resumed run keeps
    its numerics), else bf16 only where the CPU computes it natively (:func:`perception.inference.native_bf16`)."""
    if cfg.bf16 is not None:
        return cfg
    from perception.inference import native_bf16

    bf16 = native_bf16()
    cfg_file = Path(out) / "config.json"
    if cfg_file.is_file():  # open_run says what is wrong with a folder this cannot read
        with contextlib.suppress(json.JSONDecodeError, KeyError, TypeError, AttributeError, OSError):
            bf16 = bool(json.loads(cfg_file.read_text())["config"].get("bf16", bf16))
    return dataclasses.replace(cfg, bf16=bf16)


def check_training_numbers(cfg: Any) -> None:
    """The numbers both trainers' configs share (epochs, batch, lr, threads, seed), as the CLI flags name them."""
    import math

    from graspkit.procs import usable_cpus

    if cfg.epochs < 1 or cfg.batch < 1:
        raise UserError(f"--epochs and --batch must be >= 1, got {cfg.epochs} and {cfg.batch}")
    if not (math.isfinite(cfg.lr) and cfg.lr > 0):
        raise UserError(f"--lr must be a number > 0, got {cfg.lr}")
    if cfg.threads < 1:
        raise UserError(f"--threads must be >= 1 (this machine has {usable_cpus()} cores), got {cfg.threads}")
    check_seed(cfg.seed)


def split_folders(root: Path) -> list[Path]:
    """The split folders of a dataset folder (those holding a ``coco.json``), in name order; none if it is not one."""
    root = Path(root)
    return sorted(p for p in root.iterdir() if p.is_dir() and (p / "coco.json").is_file()) if root.is_dir() else []


def dataset_split(root: Path, name: str) -> Path:
    """``root/name``, a split folder a trainer reads; a one-line error naming the splits there when it is not."""
    root = Path(root)
    if not root.is_dir():
        raise UserError(f"--data {root}: no such dataset folder; give the folder `scenegen dataset` wrote")
    split = root / name
    if not split.is_dir():
        have = [p.name for p in split_folders(root)]
        raise UserError(
            f"--data {root} has no {name} split (its splits: {', '.join(have) or 'none'}); the trainer "
            f"{'learns from' if name == 'train' else 'validates on'} it: build the dataset with a share for it "
            "(`scenegen dataset ... --split 0.8,0.1,0.1`) and enough scenes that each split gets some"
        )
    return split


def check_batches(items: int, batch: int, what: str) -> int:
    """Full batches an epoch; a one-line error when there is not one (the run would train nothing)."""
    if items // batch == 0:
        raise UserError(
            f"{what} holds {items} training item{'s' if items != 1 else ''}, fewer than one batch of {batch}: pass "
            f"--batch {max(items, 1)} or less, or build more scenes"
        )
    return items // batch


@contextlib.contextmanager
def run_lock(out: Path):
    """The run folder ``out`` (made if new) as this process's while the context is held: a second training on
    the same --out is refused at once (two would overwrite each other's checkpoints). A new folder that the run
    fails in before its first checkpoint is removed (a corrupt image is found only when its batch is read)."""
    import shutil

    from graspkit.files import job_lock

    out = Path(out)
    new, locked = not out.exists(), False
    out.mkdir(parents=True, exist_ok=True)
    try:
        with job_lock(out, "perception training", "rerun the same command to resume"):
            locked = True
            yield
    except BaseException:
        if new and locked and not (out / "last.pt").exists():
            shutil.rmtree(out, ignore_errors=True)
        raise


def open_run(out: Path, cfg: Any) -> Path:
    """Create or reopen the run folder ``out`` for the dataclass ``cfg``. A folder holding another config
    is refused; only ``epochs`` (a finished run trains on when asked for more, a running one can be cut
    short), ``decay_epochs`` (so the schedule's tail can be set then) and ``threads`` (how it runs, not
    what it learns) may differ, and a field the folder's config lacks may be at its default. The config
    written is the latest."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    resolved = json.loads(json.dumps(dataclasses.asdict(cfg)))
    cfg_file = out / "config.json"
    if cfg_file.exists():
        old = json.loads(cfg_file.read_text())["config"]
        # A field added since the run began is taken at its default: the run trained with it.
        for f in dataclasses.fields(cfg):
            if f.name in old or (f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING):
                continue
            default = f.default if f.default is not dataclasses.MISSING else f.default_factory()
            if getattr(cfg, f.name) == default:
                old[f.name] = resolved[f.name]
        free = {"epochs": 0, "threads": 0, "decay_epochs": 0}
        if {**old, **free} != {**resolved, **free}:
            raise UserError(f"{out} holds a run with another config; use another --out or the same options to resume")
    init = getattr(cfg, "init", None)  # the weights a run starts from, if any
    write_json(cfg_file, {"config": cfg, "provenance": provenance({"init": init} if init else None, ("torch",))})
    return out


def save_fp16(model: torch.nn.Module, path: Path, key: str, model_cfg: Any, info: dict) -> None:
    """Weights as fp16 safetensors (atomically), ``model_cfg`` under metadata ``key``, a JSON beside them."""
    from safetensors.torch import save_file

    tensors = {
        k: (v.detach().half() if v.is_floating_point() else v).contiguous() for k, v in model.state_dict().items()
    }
    tmp = path.with_suffix(".tmp")
    save_file(tensors, str(tmp), metadata={key: json.dumps(dataclasses.asdict(model_cfg)), "info": json.dumps(info)})
    _sort_header(tmp)
    tmp.replace(path)
    write_json(path.with_suffix(".json"), {key: model_cfg, **info, "provenance": provenance(extra=("torch",))})


def _sort_header(path: Path) -> None:
    """Rewrite a safetensors file's JSON header with its keys sorted, in place. safetensors writes the
    metadata in hash-map order, which differs from run to run: the same weights gave other bytes. The
    header keeps its length (the same keys and values, padded as before), so the tensor offsets hold."""
    with open(path, "r+b") as f:
        n = int.from_bytes(f.read(8), "little")
        header = json.loads(f.read(n))
        text = json.dumps(header, sort_keys=True, separators=(",", ":")).encode()
        if len(text) > n:  # cannot happen: the same content, compact as safetensors writes it
            raise RuntimeError(f"{path}: the sorted safetensors header is longer than the original")
        f.seek(8)
        f.write(text.ljust(n, b" "))


def load_fp16(path: Path, key: str, what: str) -> tuple[dict, dict]:
    """(fp32 state dict, the model config dict stored under ``key``) from :func:`save_fp16`'s file."""
    from safetensors import safe_open

    path = Path(path)
    if not path.exists():
        raise UserError(f"no {what} at {path}")
    with safe_open(str(path), framework="pt") as f:
        meta = f.metadata()
        state = {k: f.get_tensor(k) for k in f.keys()}  # noqa: SIM118
    return {k: (v.float() if v.is_floating_point() else v) for k, v in state.items()}, json.loads(meta[key])


def plot_curves(path: Path, rows: list[dict], loss_label: str, metrics: dict[str, str]) -> None:
    """``log.csv`` rows -> a PNG: the training loss by step (log scale) and the validation ``metrics``
    (column -> label) by epoch. Rows leave the columns they do not fill empty."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(1, 2, figsize=(10, 3.5))
    steps = [r for r in rows if r["loss"] != ""]
    ax[0].plot([int(r["step"]) for r in steps], [float(r["loss"]) for r in steps])
    ax[0].set(xlabel="step", ylabel=loss_label, yscale="log")
    for key, label in metrics.items():
        evals = [r for r in rows if r.get(key, "") != ""]
        ax[1].plot([int(r["epoch"]) for r in evals], [float(r[key]) for r in evals], marker="o", label=label)
    ax[1].set(xlabel="epoch", ylabel="validation", ylim=(0, 1))
    if len(metrics) > 1:
        ax[1].legend()
    fig.tight_layout()
    fig.savefig(path, dpi=80)
    plt.close(fig)


class Checkpoint:
    """``out/last.pt``: the model, the optimizer, the progress (epoch, batch within it, step, best validation
    figure) and torch's RNG state, written atomically; ``load`` resumes from it when it exists."""

    def __init__(self, out: Path, model: torch.nn.Module, optimizer: torch.optim.Optimizer) -> None:
        self.path, self.model, self.optimizer = Path(out) / "last.pt", model, optimizer

    def load(self) -> tuple[int, int, int, float]:
        """(epoch, batch, step, best): the saved progress, or (0, 0, 0, -1.0) for a fresh run."""
        import torch

        if not self.path.exists():
            return 0, 0, 0, -1.0
        state = torch.load(self.path, weights_only=False)
        self.model.load_state_dict(state["model"])
        self.optimizer.load_state_dict(state["optimizer"])
        if "torch_rng" in state:
            torch.set_rng_state(state["torch_rng"])
        return state["epoch"], state["batch"], state["step"], state["best"]

    def save(self, epoch: int, batch: int, step: int, best: float) -> None:
        """Write the model, optimiser, progress and RNG state to ``last.pt`` (atomically)."""
        import torch

        state = {
            "model": self.model.state_dict(),
            "optimizer": self.optimizer.state_dict(),
            "epoch": epoch,
            "batch": batch,
            "step": step,
            "best": best,
            "torch_rng": torch.get_rng_state(),
        }
        tmp = self.path.with_suffix(".tmp")
        torch.save(state, tmp)
        tmp.replace(self.path)


class RunLog:
    """``out/log.csv``: one row per logged step or evaluation; a row leaves the columns it does not fill
    empty. The header is written when the file is new (a resumed run appends)."""

    def __init__(self, out: Path, fields: list[str]):
        self.path, self.fields = Path(out) / "log.csv", fields
        if not self.path.exists():
            with self.path.open("w", newline="") as f:
                csv.DictWriter(f, fields).writeheader()

    def append(self, row: dict) -> None:
        """Append one row (missing columns empty)."""
        with self.path.open("a", newline="") as f:
            csv.DictWriter(f, self.fields).writerow(row)

    def rows(self) -> list[dict]:
        """Every row so far, as strings (csv.DictReader)."""
        with self.path.open() as f:
            return list(csv.DictReader(f))


class Trainer(Protocol):
    """What a network plugs into :func:`train_loop`: one optimiser step, an evaluation, the weights."""

    batches: int  # batches an epoch

    def begin_epoch(self, epoch: int) -> np.ndarray:
        """Set up epoch ``epoch`` (model in train mode, augmentation state); the order of the items."""
        ...

    def step(self, items: np.ndarray, epoch: int, batch: int, step: int) -> tuple[float, dict]:
        """One optimiser step on the items ``items``: (loss, its log columns, ``loss`` among them)."""
        ...

    def evaluate(self) -> tuple[float, dict, dict]:
        """(the figure the best weights maximise, its log columns, the record saved with the best weights)."""
        ...

    def save(self, path: Path, info: dict) -> None:
        """The model's weights (fp16 safetensors) with ``info``."""
        ...

    def plot(self, rows: list[dict]) -> None:
        """The curves picture from the log's rows."""
        ...


@dataclasses.dataclass(frozen=True)
class Schedule:
    """Epochs, batch size, and how often (steps; epochs for ``eval_every``) a run logs, checkpoints and evaluates."""

    epochs: int
    batch: int
    log_every: int
    checkpoint_every: int
    eval_every: int


def train_loop(
    out: Path,
    trainer: Trainer,
    ckpt: Checkpoint,
    state: tuple[int, int, int, float],
    schedule: Schedule,
    fields: list[str],
    progress: bool = True,
    max_steps: int | None = None,
) -> dict:
    """Both trainers' loop, from the checkpoint ``state`` (epoch, batch, step, best) on: batches in a seeded
    order, a log row every ``log_every`` steps, a checkpoint every ``checkpoint_every`` steps and at each
    epoch's end, ``last.safetensors`` each epoch, an evaluation every ``eval_every`` epochs and at the
    last, ``best.safetensors`` when it improves. ``max_steps`` stops early (tests). Returns the last
    evaluation's record (``{}`` when none ran; ``{"steps": n}`` when stopped early)."""
    from tqdm import tqdm

    epoch, start_batch, step, best = state
    log = RunLog(out, fields)
    last: dict = {}
    t_start = time.perf_counter()
    s = schedule
    while epoch < s.epochs:
        order = trainer.begin_epoch(epoch)
        bar = tqdm(
            range(start_batch, trainer.batches),
            desc=f"epoch {epoch + 1}/{s.epochs}",
            disable=not progress,
            unit="batch",
        )
        for b in bar:
            loss, columns = trainer.step(order[b * s.batch : (b + 1) * s.batch], epoch, b, step)
            step += 1
            bar.set_postfix(loss=f"{loss:.4f}")
            if step % s.log_every == 0:
                log.append(
                    {"epoch": epoch, "step": step, **columns, "seconds": round(time.perf_counter() - t_start, 1)}
                )
            stop = max_steps is not None and step >= max_steps
            if step % s.checkpoint_every == 0 or stop:
                ckpt.save(epoch, b + 1, step, best)
            if stop:
                return {"steps": step}
        start_batch = 0
        epoch += 1
        trainer.save(out / "last.safetensors", {"epoch": epoch, "step": step})
        if epoch % s.eval_every == 0 or epoch == s.epochs:
            figure, columns, last = trainer.evaluate()
            log.append({"epoch": epoch, "step": step, **columns, "seconds": round(time.perf_counter() - t_start, 1)})
            if figure > best:
                best = figure
                flat = {k: v for k, v in last.items() if not isinstance(v, dict)}  # per-class tables stay out
                trainer.save(out / "best.safetensors", {"epoch": epoch, "step": step, **flat})
            trainer.plot(log.rows())
        ckpt.save(epoch, 0, step, best)
    return last

"""What both trainers share: a run folder bound to its config, its checkpoint and log, fp16 safetensors
weights, the curves picture, and the choice between given and shipped weights."""

from __future__ import annotations

import csv
import dataclasses
import json
from pathlib import Path

from graspkit.errors import UserError
from graspkit.provenance import provenance, write_json


def open_run(out: Path, cfg) -> Path:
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


def save_fp16(model, path: Path, key: str, model_cfg, info: dict) -> None:
    """Weights as fp16 safetensors (atomically), ``model_cfg`` under metadata ``key``, a JSON beside them."""
    from safetensors.torch import save_file

    tensors = {
        k: (v.detach().half() if v.is_floating_point() else v).contiguous() for k, v in model.state_dict().items()
    }
    tmp = path.with_suffix(".tmp")
    save_file(tensors, str(tmp), metadata={key: json.dumps(dataclasses.asdict(model_cfg)), "info": json.dumps(info)})
    tmp.replace(path)
    write_json(path.with_suffix(".json"), {key: model_cfg, **info, "provenance": provenance(extra=("torch",))})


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

    def __init__(self, out: Path, model, optimizer):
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
        with self.path.open("a", newline="") as f:
            csv.DictWriter(f, self.fields).writerow(row)

    def rows(self) -> list[dict]:
        with self.path.open() as f:
            return list(csv.DictReader(f))

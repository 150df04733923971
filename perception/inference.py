"""Inference: the shipped weights, loading either network (checked before any work), detection and
grasp maps on one frame. Used by the perception CLI, DG-BCM and grasp_eval; the training modules train.

Weights are fp16 safetensors written by :func:`perception.runs.save_fp16`; their metadata names the
network: ``model`` (a SOLOv2 config) for the detector, ``net`` (a GraspNet config) for the grasp network.
"""

from __future__ import annotations

import functools
import json
from pathlib import Path
from typing import TYPE_CHECKING

import cv2
import numpy as np

from graspkit.errors import UserError
from graspkit.formats.categories import CATEGORY_IDS

if TYPE_CHECKING:
    from perception.grasp_net import GraspNet
    from perception.solov2 import SOLOv2

WEIGHTS = Path(__file__).resolve().parent / "weights"
#: The shipped weights: name -> file. ``grasp`` and ``detector`` are the defaults (the improved networks).
SHIPPED = {
    "grasp": WEIGHTS / "grasp_improved.safetensors",
    "grasp-original": WEIGHTS / "grasp_original.safetensors",
    "detector": WEIGHTS / "solov2_improved.safetensors",
    "detector-original": WEIGHTS / "solov2_original.safetensors",
}
SHIPPED_GRASP = SHIPPED["grasp"]
SHIPPED_DETECTOR = SHIPPED["detector"]
CLASSES = tuple(CATEGORY_IDS)  # the labels of weights that name no classes (all shipped before classes were named)

#: kind -> (the metadata key naming its network, what the weights are)
_KINDS = {"detector": ("model", "SOLOv2 detector weights"), "grasp": ("net", "grasp-network weights")}
_FLAGS = {"detector": "--detector-weights", "grasp": "--grasp-weights"}


@functools.cache
def native_bf16() -> bool:
    """Whether this CPU has oneDNN's bf16 kernels (AVX-512 or AMX). Without them (AVX2 alone) bf16 autocast
    runs a reference path: the grasp network 25-28x and SOLOv2 6x slower than float32 on one AVX2 machine
    (docs/results-perception.md), so there float32 is the faster and the default."""
    import torch

    try:
        return bool(torch.ops.mkldnn._is_mkldnn_bf16_supported())
    except (AttributeError, RuntimeError):
        return False


def resolve_bf16(bf16: bool | None) -> bool:
    """``bf16`` as given, or (None: auto) bf16 autocast only where the CPU computes it natively."""
    return native_bf16() if bf16 is None else bool(bf16)


def weights_or_shipped(given: str | Path | None, kind: str, flag: str) -> Path:
    """``given`` weights, or the shipped ones of ``kind`` ('grasp' or 'detector'), checked by
    :func:`check_weights` before any work."""
    if given is None:
        path = SHIPPED[kind]
        if not path.exists():
            raise UserError(f"no shipped {kind} weights; pass {flag} runs/NAME/best.safetensors")
        return check_weights(path, kind, flag)
    return check_weights(Path(given), kind, flag)


def check_weights(path: Path, kind: str, flag: str = "--weights") -> Path:
    """Raise a one-line error unless ``path`` is a safetensors file of the ``kind`` network (its header
    is read, not the tensors). Returns ``path``."""
    from safetensors import SafetensorError, safe_open

    key, what = _KINDS[kind]
    path = Path(path)
    if path.is_dir():
        raise UserError(f"{flag} {path} is a folder; give its weights file, e.g. {path / 'best.safetensors'}")
    if not path.is_file():
        raise UserError(f"{flag} {path}: no such weights file")
    try:
        with safe_open(str(path), framework="pt") as f:
            meta = f.metadata() or {}
    except (SafetensorError, OSError, ValueError) as exc:
        reason = " ".join(str(exc).split())[:120]
        raise UserError(
            f"{flag} {path} is not a safetensors weights file ({reason}); pass weights that training wrote"
        ) from None
    if key not in meta:
        other = next((k for k, (m, _) in _KINDS.items() if m in meta), None)
        hint = f"; they are {_KINDS[other][1]}: pass them to {_FLAGS[other]}" if other else ""
        raise UserError(f"{flag} {path} does not hold {what}{hint}")
    try:
        json.loads(meta[key])
    except json.JSONDecodeError:
        raise UserError(f"{flag} {path}: the network config in its metadata is corrupt; retrain or re-save") from None
    return path


def _load(path: Path, kind: str, flag: str):
    from perception.runs import load_fp16

    check_weights(path, kind, flag)
    key, what = _KINDS[kind]
    try:
        return load_fp16(path, key, what)
    except Exception as exc:  # a header that reads but tensors that do not (a truncated file)
        raise UserError(
            f"{flag} {path}: the weights cannot be read ({type(exc).__name__}); the file is truncated"
        ) from None


def _build(model, state: dict, path: Path, flag: str):
    try:
        model.load_state_dict(state)
    except RuntimeError:
        raise UserError(
            f"{flag} {path}: the tensors do not fit the network its metadata describes; the file is damaged"
        ) from None
    return model


def load_detector(path: Path, flag: str = "--weights") -> SOLOv2:
    """A SOLOv2 in eval mode (fp32, channels_last) from its weights file."""
    import torch

    from perception.solov2 import SOLOv2, SOLOv2Config

    state, m = _load(path, "detector", flag)
    m["grids"] = tuple(m["grids"])
    m["scale_ranges"] = tuple(tuple(r) for r in m["scale_ranges"])
    m["classes"] = tuple(m.get("classes", ()))
    model = _build(SOLOv2(SOLOv2Config(**m)), state, path, flag)
    return model.eval().to(memory_format=torch.channels_last)


def load_grasp_net(path: Path, flag: str = "--weights") -> GraspNet:
    """A GraspNet in eval mode (fp32, channels_last, on the CPU) from its weights file."""
    import torch

    from perception.grasp_net import GraspNet, GraspNetConfig

    torch.set_num_threads(2)
    state, net = _load(path, "grasp", flag)
    net["aspp_rates"] = tuple(net["aspp_rates"])
    model = _build(GraspNet(GraspNetConfig(**net)), state, path, flag)
    return model.eval().to(memory_format=torch.channels_last)


def _pad(x: np.ndarray, mult: int = 32) -> np.ndarray:
    """Zero-pad an (H, W, ...) array at the bottom and right to multiples of ``mult``."""
    h, w = x.shape[:2]
    ph, pw = -h % mult, -w % mult
    return np.pad(x, ((0, ph), (0, pw)) + ((0, 0),) * (x.ndim - 2))


def check_rgb(rgb) -> None:
    """A one-line error unless ``rgb`` is an (H, W, 3) uint8 image: a grey, RGBA or float image gave a torch error
    (``permute(sparse_coo)``...) or, for floats in [0, 1], no detection at all."""
    if not isinstance(rgb, np.ndarray):
        raise UserError(f"the image must be a numpy array (H, W, 3) of uint8 RGB, got {type(rgb).__name__}")
    if rgb.ndim != 3 or rgb.shape[2] != 3:
        grey = rgb.ndim == 2 or (rgb.ndim == 3 and rgb.shape[2] == 1)
        rgba = rgb.ndim == 3 and rgb.shape[2] == 4
        fix = " (grey: np.dstack([g, g, g]))" if grey else " (RGBA: pass img[..., :3])" if rgba else ""
        raise UserError(f"the image must be (H, W, 3) RGB, got shape {rgb.shape}{fix}")
    if rgb.dtype != np.uint8:
        hint = " (floats in [0, 1]: (img * 255).round().astype(np.uint8))" if rgb.dtype.kind == "f" else ""
        raise UserError(f"the image must be uint8 RGB (0-255), got {rgb.dtype}{hint}")
    if min(rgb.shape[:2]) < 32:
        raise UserError(
            f"the image is {rgb.shape[1]}x{rgb.shape[0]} pixels: too small to detect in (32 or more a side)"
        )


def check_depth(depth, rgb: np.ndarray) -> None:
    """A one-line error unless ``depth`` is an (H, W) float image in metres of ``rgb``'s size (a depth in
    millimetres read as metres puts every grasp 1000x too far: no error, nonsense maps)."""
    if not isinstance(depth, np.ndarray) or depth.ndim != 2 or depth.dtype.kind != "f":
        got = f"{depth.dtype} {depth.shape}" if isinstance(depth, np.ndarray) else type(depth).__name__
        raise UserError(f"the depth must be an (H, W) float array in metres, got {got}")
    if depth.shape != rgb.shape[:2]:
        raise UserError(
            f"the depth is {depth.shape[1]}x{depth.shape[0]} and the RGB {rgb.shape[1]}x{rgb.shape[0]}: give both of one frame"
        )
    sample = depth[::4, ::4]  # the median of every 16th pixel: ~0.3 ms a frame
    seen = sample[np.isfinite(sample) & (sample > 0)]
    if seen.size == 0:
        raise UserError("the depth has no finite value above 0: nothing is seen")
    median = float(np.median(seen))
    if not 0.05 <= median <= 10.0:
        unit = " (millimetres? divide by 1000)" if median > 10 else ""
        raise UserError(f"the depth reads {median:.4g} at its median: depth here is in metres{unit}")


def detect(
    model: SOLOv2, rgb: np.ndarray, scale: float = 0.5, bf16: bool | None = None
) -> list[tuple[str, float, tuple, np.ndarray]]:
    """(H, W, 3) uint8 RGB -> [(label, score, box (x0, y0, x1, y1) in pixels, mask (H, W) bool)], highest
    score first. One image, CPU; the network sees it at ``scale``; ``bf16`` None: :func:`resolve_bf16`."""
    import torch

    from perception.solov2 import predict

    check_rgb(rgb)
    h, w = rgb.shape[:2]
    sh, sw = round(h * scale), round(w * scale)
    small = _pad(cv2.resize(rgb, (sw, sh), interpolation=cv2.INTER_AREA))
    x = torch.from_numpy(small).permute(2, 0, 1).float().div(255.0)
    with torch.autocast("cpu", dtype=torch.bfloat16, enabled=resolve_bf16(bf16)):
        instances = predict(model, x.contiguous(), valid=(sh, sw), out_size=(h, w))
    names = model.cfg.class_names
    out = []
    for inst in instances:
        m = inst.mask.numpy()
        cols, rows = np.flatnonzero(m.any(0)), np.flatnonzero(m.any(1))
        if len(cols) == 0:
            continue
        box = (float(cols[0]), float(rows[0]), float(cols[-1] + 1), float(rows[-1] + 1))  # exclusive x1, y1
        out.append((names[inst.label], inst.score, box, m))
    return out


def predict_maps(model: GraspNet, x: np.ndarray, bf16: bool | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(C, H, W) normalised input -> post-processed (quality, angle in rad, opening in pixels) maps (H, W);
    ``bf16`` None: :func:`resolve_bf16`."""
    import torch

    from perception.grasp_metric import post_process

    with torch.no_grad(), torch.autocast("cpu", dtype=torch.bfloat16, enabled=resolve_bf16(bf16)):
        t = torch.from_numpy(x[None]).contiguous(memory_format=torch.channels_last)
        q, cos, sin, w = (o.float()[0, 0].numpy() for o in model(t))
    return post_process(q, cos, sin, w)

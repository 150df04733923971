"""Train and evaluate SOLOv2 (improved or original) on a generated dataset, resumable, on the CPU.

Data: a ``scenegen dataset`` split's ``coco.json`` (visible RLE masks), read with pycocotools; images at
``scale`` (0.5: 640x480 -> 320x240, padded to multiples of 32), random horizontal flips when training and,
with ``zoom`` (lo, hi), a random zoom of each image by a log-uniform factor, cropped or padded back to the
frame size (scale jitter: objects at other sizes than the 480 training scenes show them at).
Schedule (sec. 4.2.1): SGD, momentum 0.9, weight decay 1e-4, linear warm-up then cosine decay of the
learning rate over the whole run; bf16 autocast where the CPU has bf16 kernels. ``train_detector(cfg, out)`` writes ``config.json``,
``last.pt`` (resume: rerun the same command), ``last.safetensors`` / ``best.safetensors`` (fp16),
``log.csv`` and ``curves.png``. ``evaluate_detector`` runs pycocotools' COCOeval (segm and bbox) on a
split at full resolution and reports the paper's Table 1 columns, per-class AP and latency.
"""

from __future__ import annotations

import contextlib
import dataclasses
import io
import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

import cv2
import numpy as np

from graspkit.errors import UserError
from graspkit.files import check_input_dir, imread, imwrite, read_json
from perception.inference import CLASSES, _pad, detect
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
    split_folders,
    train_loop,
)
from perception.solov2 import SOLOv2Config

if TYPE_CHECKING:
    from pycocotools.coco import COCO

    from perception.solov2 import SOLOv2

COCO_KEYS = ("images", "annotations", "categories")


@dataclass(frozen=True)
class TrainDetectorConfig:
    data: str  # a scenegen dataset folder with train/ and val/
    model: SOLOv2Config = field(default_factory=SOLOv2Config)
    epochs: int = 24
    batch: int = 4
    lr: float = 0.01
    momentum: float = 0.9
    weight_decay: float = 1e-4
    warmup_steps: int = 200
    scale: float = 0.5
    seed: int = 0
    bf16: bool | None = None  # None: bf16 autocast where the CPU computes it natively (resolved, recorded)
    threads: int = 2
    flip: bool = True
    zoom: tuple[float, float] = (1.0, 1.0)  # per-image zoom factor range (1, 1: none)
    val_images: int = 60
    eval_every: int = 2  # epochs
    log_every: int = 20
    checkpoint_every: int = 200
    init: str | None = None  # start from these trained weights (new classes grow the category branch)

    def __post_init__(self) -> None:
        check_training_numbers(self)
        if not 0 < self.zoom[0] <= self.zoom[1] <= 4:
            raise UserError(f"--zoom must be LO,HI with 0 < LO <= HI <= 4, like 0.75,1.33; got {self.zoom}")


class CocoSplit:
    """Images and instance masks of one split (pycocotools)."""

    def __init__(self, split_dir: Path, classes: tuple[str, ...] | None = None):
        """``classes``: the label of each class name (default: the split's own categories in id order);
        annotations of other classes are left out."""
        from pycocotools.coco import COCO

        self.dir = check_input_dir(Path(split_dir), "--data", "split")
        ann = self.dir / "coco.json"
        if not ann.exists():
            found = ", ".join(str(p) for p in split_folders(self.dir))  # a dataset's root given for a split
            where = f"here: {found}" if found else "e.g. data/v1/val"
            raise UserError(f"{ann} is missing: give a split folder of a scenegen dataset ({where})")
        data = read_json(ann, "COCO labels")
        if not isinstance(data, dict) or not all(isinstance(data.get(k), list) for k in COCO_KEYS):
            raise UserError(f"{ann} is not COCO instances (it needs the lists {', '.join(COCO_KEYS)})")
        if not data["images"]:
            raise UserError(f"{ann} lists no images; give a split that holds some")
        missing = [im.get("file_name") for im in data["images"] if not (self.dir / str(im.get("file_name"))).is_file()]
        if missing:
            raise UserError(f"{len(missing)} images that {ann} lists are missing, e.g. {self.dir / str(missing[0])}")
        with contextlib.redirect_stdout(io.StringIO()):
            self.coco = COCO()
            self.coco.dataset = data
            try:
                self.coco.createIndex()
            except (KeyError, TypeError) as exc:
                raise UserError(f"{ann} is not valid COCO instances (an entry lacks {exc})") from None
        _check_segmentations(data, ann)
        self.ids = sorted(self.coco.getImgIds())
        #: class name -> category id in this split, in id order
        self.category_ids = {c["name"]: c["id"] for c in sorted(data["categories"], key=lambda c: c["id"])}
        self.classes = tuple(self.category_ids) if classes is None else tuple(classes)
        self.label_of = {self.category_ids[c]: k for k, c in enumerate(self.classes) if c in self.category_ids}

    def __len__(self) -> int:
        return len(self.ids)

    def _mask(self, a: dict) -> np.ndarray:
        try:
            return self.coco.annToMask(a)
        except ValueError:  # counts that run past the image: only a decode finds them
            raise UserError(
                f"{self.dir / 'coco.json'}: annotation {a.get('id')} (image {a.get('image_id')}) has an RLE mask "
                "pycocotools cannot decode; regenerate the dataset with scenegen or fix that annotation"
            ) from None

    def load(self, k: int, scale: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(rgb (H', W', 3) uint8, masks (K, H', W') uint8, labels (K,)) at ``scale``, padded to /32.

        A mask holds each pixel's coverage by its instance (0..255, area-averaged from the full-resolution
        mask), so its edges stay sub-pixel; the instance's pixels are those of coverage >= 128, and an
        instance with none of those is left out."""
        info = self.coco.loadImgs(self.ids[k])[0]
        rgb = cv2.cvtColor(imread(self.dir / info["file_name"]), cv2.COLOR_BGR2RGB)
        anns = [
            a
            for a in self.coco.loadAnns(self.coco.getAnnIds(imgIds=self.ids[k], iscrowd=False))
            if a["category_id"] in self.label_of
        ]
        size = (round(rgb.shape[1] * scale), round(rgb.shape[0] * scale))
        rgb = cv2.resize(rgb, size, interpolation=cv2.INTER_AREA)
        masks = [cv2.resize(self._mask(a) * np.uint8(255), size, interpolation=cv2.INTER_AREA) for a in anns]
        keep = [i for i, m in enumerate(masks) if (m >= 128).any()]
        rgb = _pad(rgb)
        padded = np.stack([_pad(masks[i]) for i in keep]) if keep else np.zeros((0, *rgb.shape[:2]), np.uint8)
        labels = np.array([self.label_of[anns[i]["category_id"]] for i in keep], np.int64)
        return rgb, padded, labels


def _check_segmentations(data: dict, ann: Path) -> None:
    """Every annotation's mask is one pycocotools can decode at its image's size (RLE ``size`` = [height,
    width], ``counts`` a string or list; polygons of 3+ points), checked before any work: a broken one
    stopped training at its first batch with pycocotools' 'Invalid RLE mask representation'."""
    from pycocotools import mask as mask_utils

    sizes = {im.get("id"): (im.get("height"), im.get("width")) for im in data["images"]}
    for a in data["annotations"]:
        seg, what = a.get("segmentation"), f"{ann}: annotation {a.get('id')} (image {a.get('image_id')})"
        fix = "regenerate the dataset with scenegen or fix that annotation"
        if isinstance(seg, dict):
            if list(seg.get("size") or []) != list(sizes.get(a.get("image_id"), ())):
                raise UserError(
                    f"{what} has an RLE mask of size {seg.get('size')}, not its image's "
                    f"{list(sizes.get(a.get('image_id'), ()))}; {fix}"
                )
            if not isinstance(seg.get("counts"), str | list):
                raise UserError(f"{what} has an RLE mask without counts; {fix}")
            try:
                rle = mask_utils.frPyObjects(seg, *seg["size"]) if isinstance(seg["counts"], list) else seg
                area = int(mask_utils.area(rle))  # reads the counts, without the mask
            except (ValueError, TypeError, OverflowError):
                area = -1
            if not 0 <= area <= seg["size"][0] * seg["size"][1]:
                raise UserError(f"{what} has an RLE mask pycocotools cannot decode; {fix}")
        elif isinstance(seg, list):
            if not seg or not all(isinstance(poly, list) and len(poly) >= 6 for poly in seg):
                raise UserError(f"{what} has a polygon mask with fewer than 3 points; {fix}")
        else:
            raise UserError(f"{what} has no segmentation (an RLE dict or polygons); {fix}")


def zoom(
    rgb: np.ndarray, masks: np.ndarray, labels: np.ndarray, factor: float, rng: np.random.Generator, min_pixels: int = 8
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Zoom (H, W, 3) ``rgb`` and its (K, H, W) ``masks`` by ``factor`` about a random point and crop or pad
    (zeros) back to (H, W); instances left with fewer than ``min_pixels`` pixels are dropped. ``masks``
    bool (resampled nearest) or uint8 coverage (0..255, area-averaged when shrunk, linear when enlarged;
    pixels: coverage >= 128), and returned in the same type."""
    h, w = rgb.shape[:2]
    zh, zw = max(1, round(h * factor)), max(1, round(w * factor))
    big = cv2.resize(rgb, (zw, zh), interpolation=cv2.INTER_LINEAR)
    binary = masks.dtype == bool
    if len(masks):
        interp = cv2.INTER_NEAREST if binary else cv2.INTER_AREA if factor < 1 else cv2.INTER_LINEAR
        # one mask at a time: cv2's area resampling takes at most 4 channels
        stack = np.stack([cv2.resize(m.astype(np.uint8), (zw, zh), interpolation=interp) for m in masks], axis=-1)
    else:
        stack = np.zeros((zh, zw, 0), np.uint8)
    out_rgb = np.zeros_like(rgb)
    out_masks = np.zeros((h, w, len(masks)), np.uint8)
    # Offsets of the zoomed image in the frame: negative = cropped, positive = padded.
    oy = int(rng.integers(min(0, h - zh), max(0, h - zh) + 1))
    ox = int(rng.integers(min(0, w - zw), max(0, w - zw) + 1))
    ys, xs = slice(max(0, oy), min(h, oy + zh)), slice(max(0, ox), min(w, ox + zw))
    src_y, src_x = slice(ys.start - oy, ys.stop - oy), slice(xs.start - ox, xs.stop - ox)
    out_rgb[ys, xs] = big[src_y, src_x]
    out_masks[ys, xs] = stack[src_y, src_x]
    out_masks = out_masks.transpose(2, 0, 1)
    out_masks = out_masks.astype(bool) if binary else out_masks
    keep = (out_masks >= (1 if binary else 128)).reshape(len(masks), -1).sum(axis=1) >= min_pixels
    return out_rgb, out_masks[keep], labels[keep]


def _lr(cfg: TrainDetectorConfig, step: int, total: int) -> float:
    if step < cfg.warmup_steps:
        return cfg.lr * (0.1 + 0.9 * step / cfg.warmup_steps)
    t = (step - cfg.warmup_steps) / max(1, total - cfg.warmup_steps)
    return cfg.lr * 0.5 * (1 + math.cos(math.pi * min(t, 1.0)))


def save_detector(model: SOLOv2, path: Path, info: dict) -> None:
    """The detector's weights as fp16 safetensors, with its config and ``info`` in the metadata."""
    save_fp16(model, path, "model", model.cfg, info)


def evaluate_detector(
    model: SOLOv2, split_dir: Path, limit: int | None = None, scale: float = 0.5, picture: Path | None = None
) -> dict:
    """pycocotools COCOeval (segm, bbox) on a split: mAP, mAP@0.5, mAP@0.75, per-class AP, latency.
    ``picture``: a PNG of the detections on the first 6 images (half size, 3 x 2)."""
    from graspkit.formats.coco import encode_mask

    split = CocoSplit(split_dir)
    ids = split.ids[:limit] if limit else split.ids
    names = model.cfg.class_names
    shared = [c for c in split.category_ids if c in names]
    if not shared:
        raise UserError(
            f"the detector's classes ({', '.join(names)}) and the split's ({', '.join(split.category_ids)}) share none"
        )
    _check_instances(split, shared, ids, f"{split_dir}")
    results, times, shown = [], [], []
    for img_id in ids:
        info = split.coco.loadImgs(img_id)[0]
        rgb = cv2.cvtColor(imread(split.dir / info["file_name"]), cv2.COLOR_BGR2RGB)
        t0 = time.perf_counter()
        dets = detect(model, rgb, scale)
        times.append(time.perf_counter() - t0)
        if picture is not None and len(shown) < 6:
            from perception.overlay import draw_detections

            img = draw_detections(rgb, dets)
            shown.append(cv2.resize(img, (img.shape[1] // 2, img.shape[0] // 2), interpolation=cv2.INTER_AREA))
        for label, score, box, m in dets:
            if label not in split.category_ids:  # a class the split does not hold: not scored
                continue
            x0, y0, x1, y1 = box
            results.append(
                {
                    "image_id": img_id,
                    "category_id": split.category_ids[label],
                    "segmentation": encode_mask(m),
                    "score": score,
                    "bbox": [x0, y0, x1 - x0, y1 - y0],
                }
            )
    if shown:
        from graspkit.drawing import tile

        picture.parent.mkdir(parents=True, exist_ok=True)
        imwrite(picture, cv2.cvtColor(tile(shown, 3), cv2.COLOR_RGB2BGR))
    out = {
        "images": len(ids),
        "latency_ms": round(1000 * float(np.median(times)), 1) if times else None,
        "classes_scored": shared,
        "classes_the_model_lacks": [c for c in split.category_ids if c not in names],
        "classes_the_split_lacks": [c for c in names if c not in split.category_ids],
    }
    cat_ids = [split.category_ids[c] for c in shared]
    return {**out, **coco_metrics(split.coco, ids, results, cat_ids)}


def _check_instances(split: CocoSplit, classes: list[str], ids: list[int], what: str, use: str = "score") -> None:
    """A one-line error where the images ``ids`` of ``split`` hold no instance of ``classes``: COCO's mAP is then
    undefined (pycocotools reports -1), and an evaluation would print it with exit 0."""
    cats = {split.category_ids[c] for c in classes if c in split.category_ids}
    wanted = set(ids)
    if not any(a["category_id"] in cats and a["image_id"] in wanted for a in split.coco.dataset["annotations"]):
        raise UserError(
            f"{what} holds no instance of {', '.join(classes)} in its {len(ids)} image(s): nothing to {use} (COCO mAP "
            "is undefined without one); use a split with objects in view"
        )


def coco_metrics(coco: COCO, ids: list[int], results: list[dict], cat_ids: list[int] | None = None) -> dict:
    """COCOeval segm and bbox of ``results`` (COCO result dicts) on images ``ids`` of ``coco``, over the
    categories ``cat_ids`` (default: all of them)."""
    from pycocotools.cocoeval import COCOeval

    out: dict = {}
    for kind in ("segm", "bbox"):
        if not results:
            out.update({f"{kind}_mAP": 0.0, f"{kind}_mAP50": 0.0, f"{kind}_mAP75": 0.0})
            continue
        with contextlib.redirect_stdout(io.StringIO()):
            dt = coco.loadRes(results)
            ev = COCOeval(coco, dt, kind)
            ev.params.imgIds = ids
            if cat_ids is not None:
                ev.params.catIds = sorted(cat_ids)
            ev.evaluate()
            ev.accumulate()
            ev.summarize()
        out[f"{kind}_mAP"], out[f"{kind}_mAP50"], out[f"{kind}_mAP75"] = (round(float(v), 4) for v in ev.stats[:3])
        prec = ev.eval["precision"]  # (T, R, K, A, M); T = IoU 0.50:0.95, index 0 = IoU 0.5
        per, per50 = {}, {}
        for k, cat in enumerate(ev.params.catIds):
            name = coco.cats[int(cat)]["name"]
            p, p50 = prec[:, :, k, 0, -1], prec[0, :, k, 0, -1]
            per[name] = round(float(p[p > -1].mean()), 4) if (p > -1).any() else None
            per50[name] = round(float(p50[p50 > -1].mean()), 4) if (p50 > -1).any() else None
        out[f"{kind}_AP_per_class"] = per
        out[f"{kind}_AP50_per_class"] = per50
    return out


def with_data_classes(cfg: TrainDetectorConfig) -> TrainDetectorConfig:
    """``cfg`` with the model's classes (and their number) taken from the training split's categories."""
    if cfg.model.classes:
        return cfg
    names = CocoSplit(Path(cfg.data) / "train").classes
    return dataclasses.replace(cfg, model=dataclasses.replace(cfg.model, num_classes=len(names), classes=names))


def init_from(model: SOLOv2, path: Path) -> dict[str, list[str]]:
    """Start ``model`` from trained weights: backbone, FPN, kernel and mask branches and the category
    convolutions are copied (their shapes must match); of the category output layer, the rows of the
    classes both name are copied and a new class's row keeps its fresh initialisation (prior 0.01).
    Returns the classes kept and the new ones."""
    from perception.inference import _load

    state, m = _load(path, "detector", "--init")
    old = tuple(m.get("classes") or CLASSES[: m["num_classes"]])
    own = model.state_dict()
    extra = sorted(set(state) - set(own))
    for k, v in own.items():
        if k.startswith("cate_out."):
            continue
        if extra or k not in state or tuple(state[k].shape) != tuple(v.shape):
            bad = extra[0] if extra else k
            how = "differs in shape" if bad in state and bad in own else "is in one network only"
            raise UserError(
                f"--init {path} is another network ({bad} {how}); "
                "give weights of the same --depth, --head, --width, --fpn-channels and CBAM choice (--original)"
            )
        own[k] = state[k]
    names = model.cfg.class_names
    for j, c in enumerate(names):
        if c in old:
            own["cate_out.weight"][j] = state["cate_out.weight"][old.index(c)]
            own["cate_out.bias"][j] = state["cate_out.bias"][old.index(c)]
    model.load_state_dict(own)
    return {"kept": [c for c in names if c in old], "new": [c for c in names if c not in old]}


def train_detector(cfg: TrainDetectorConfig, out: Path, progress: bool = True, max_steps: int | None = None) -> dict:
    """Train SOLOv2 on ``cfg.data`` into the run folder ``out`` (checkpoints, ``log.csv``, curves, weights); a rerun resumes. Returns the last evaluation."""
    import torch

    torch.set_num_threads(cfg.threads)
    cfg = with_data_classes(cfg)
    cfg = resolve_run_bf16(cfg, out)
    trainer = _DetectorTrainer(cfg, Path(out))  # the data checked before the run folder is made
    with run_lock(out):
        out = open_run(out, cfg)
        ckpt = Checkpoint(out, trainer.model, trainer.opt)
        state = ckpt.load()
        if cfg.init is not None and state[2] == 0:  # a fresh run from trained weights (a resumed one has its own)
            grown = init_from(trainer.model, Path(cfg.init))
            if progress:
                print(f"perception: from {cfg.init}: kept {grown['kept'] or 'none'}, new {grown['new'] or 'none'}")
        schedule = Schedule(cfg.epochs, cfg.batch, cfg.log_every, cfg.checkpoint_every, cfg.eval_every)
        fields = ["epoch", "step", "lr", "loss", "focal", "dice", "segm_mAP", "segm_mAP50", "seconds"]
        return train_loop(out, trainer, ckpt, state, schedule, fields, progress, max_steps)


class _DetectorTrainer:
    """SOLOv2's part of :func:`perception.runs.train_loop`: SGD with warm-up and cosine decay, flips and zoom."""

    def __init__(self, cfg: TrainDetectorConfig, out: Path) -> None:
        import torch

        from perception.solov2 import SOLOv2

        self.train = CocoSplit(dataset_split(cfg.data, "train"), cfg.model.classes)
        self.val_dir = dataset_split(cfg.data, "val")
        val = CocoSplit(self.val_dir, cfg.model.classes)  # checked now: validation comes after an epoch's work
        _check_instances(val, list(cfg.model.classes), val.ids, f"the val split of {cfg.data}", "validate on")
        torch.manual_seed(cfg.seed)
        self.model = SOLOv2(cfg.model).to(memory_format=torch.channels_last)
        self.opt = torch.optim.SGD(
            self.model.parameters(), lr=cfg.lr, momentum=cfg.momentum, weight_decay=cfg.weight_decay
        )
        self.cfg, self.out = cfg, out
        self.batches = check_batches(len(self.train), cfg.batch, f"the train split of {cfg.data}")
        if not any(a["category_id"] in self.train.label_of for a in self.train.coco.dataset["annotations"]):
            raise UserError(
                f"the train split of {cfg.data} holds no instance of the classes to learn "
                f"({', '.join(cfg.model.classes)}): nothing to train on; build it with objects in view"
            )
        self.total = cfg.epochs * self.batches

    def begin_epoch(self, epoch: int) -> np.ndarray:
        self.model.train()
        return np.random.default_rng([self.cfg.seed, epoch]).permutation(len(self.train))

    def _batch(self, items: np.ndarray, rng: np.random.Generator) -> tuple:
        """(images (B, 3, H, W) in [0, 1], masks [(n, H, W) coverage], labels [(n,)]) with flips and zoom."""
        import torch

        cfg = self.cfg
        imgs, masks, labels = [], [], []
        for k in items:
            rgb, m, lab = self.train.load(int(k), cfg.scale)
            if cfg.flip and rng.uniform() < 0.5:
                rgb, m = rgb[:, ::-1], m[:, :, ::-1]
            if cfg.zoom != (1.0, 1.0):
                f = float(np.exp(rng.uniform(np.log(cfg.zoom[0]), np.log(cfg.zoom[1]))))
                rgb, m, lab = zoom(np.ascontiguousarray(rgb), np.ascontiguousarray(m), lab, f, rng)
            imgs.append(torch.from_numpy(np.ascontiguousarray(rgb)).permute(2, 0, 1).float() / 255.0)
            masks.append(torch.from_numpy(np.ascontiguousarray(m)).float().div_(255.0))  # coverage in [0, 1]
            labels.append(torch.from_numpy(lab))
        return torch.stack(imgs).contiguous(memory_format=torch.channels_last), masks, labels

    def step(self, items: np.ndarray, epoch: int, batch: int, step: int) -> tuple[float, dict]:
        import torch

        from perception.solov2 import solo_loss

        cfg = self.cfg
        x, masks, labels = self._batch(items, np.random.default_rng([cfg.seed, epoch, batch]))
        for g in self.opt.param_groups:
            g["lr"] = _lr(cfg, step, self.total)
        with torch.autocast("cpu", dtype=torch.bfloat16, enabled=cfg.bf16):
            outputs = self.model(x)
        loss, parts = solo_loss(self.model, outputs, masks, labels, tuple(x.shape[-2:]))
        self.opt.zero_grad(set_to_none=True)
        loss.backward()
        torch.nn.utils.clip_grad_norm_(self.model.parameters(), 35.0)
        self.opt.step()
        value = float(loss.detach())
        columns = {"lr": round(_lr(cfg, step + 1, self.total), 6), "loss": round(value, 5)}
        return value, {**columns, **{k: round(v, 5) for k, v in parts.items()}}

    def evaluate(self) -> tuple[float, dict, dict]:
        self.model.eval()
        result = evaluate_detector(self.model, self.val_dir, self.cfg.val_images, self.cfg.scale)
        return result["segm_mAP"], {"segm_mAP": result["segm_mAP"], "segm_mAP50": result["segm_mAP50"]}, result

    def save(self, path: Path, info: dict) -> None:
        save_detector(self.model, path, info)

    def plot(self, rows: list[dict]) -> None:
        plot_curves(
            self.out / "curves.png",
            rows,
            "loss (Focal + 3 x Dice)",
            {"segm_mAP": "segm mAP", "segm_mAP50": "segm mAP@0.5"},
        )

"""SOLOv2 (Wang et al. 2020) with the paper's CBAM improvement (sec. 3.1) switchable for the ablation.

Input (N, 3, H, W) RGB in [0, 1] (ImageNet-normalised inside), H and W multiples of 32. Levels P2..P6 of
the FPN each carry an S x S grid (``grids``); an instance belongs to the levels whose scale range holds
sqrt(its box area) (pixels of the network input), and the grid cells of its centre region (the mass
centre +- ``sigma`` times half its box, at most 3 x 3 cells) predict it:

- category branch: the level's feature resized to S x S, ``head_convs`` conv-GN-ReLU, C sigmoid outputs;
- kernel branch: the same plus two coordinate channels, E outputs = a 1x1 dynamic conv kernel per cell;
- mask-feature branch: P2..P5 (+ coordinates at P5) brought to 1/4 resolution and summed, E channels F;
- mask of a cell = sigmoid(kernel * F) at 1/4 resolution.

Mask targets (``soft_mask_targets``, the default): each instance's pixel coverage averaged over the 4 x 4
input pixels of a mask cell, in [0, 1], so the network learns anti-aliased edges (the Dice loss of SOLO's
form is smallest at prediction = target). With binary targets (SOLOv2's: the mask resized and thresholded),
even a perfect network caps COCO mask mAP at 0.83-0.84 on 640x480 scenes at input scale 0.5; with coverage
targets and the probabilities upsampled straight to the frame, at 0.99 (ground-truth masks of data/v2/test
through ``benchmarks/mask_resolution_cap.py``).

Loss (eq. 2-3): Focal loss (alpha 0.25, gamma 2) on the categories, normalised by the positives, plus
lambda (3) times the Dice loss of the positives' masks. Inference: cells above ``score_threshold``,
their masks only (fast), mask score = category score x mean probability inside the mask, Matrix NMS
(Gaussian, sigma 2), top ``max_detections``.

Head sizes (``head``): ``"standard"`` (4 x 512 channels, E = 256, 128-channel mask branch; the paper's,
with ResNet-50), ``"light"`` (2 x 256, E = 128; as the SOLOv2 authors' own Light models) and ``"compact"``
(2 x 128, E = 64, 64-channel mask branch). ``width`` narrows the ResNet (64 = torchvision's) and
``fpn_channels`` the FPN (256 = the paper's). ``SOLOv2Config.paper()`` is the paper's model.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from typing import Any

import torch
from torch import nn
from torch.nn import functional as F  # noqa: N812 (the PyTorch idiom)

from perception.backbone import FPN, ResNet

IMAGENET_MEAN = (0.485, 0.456, 0.406)
IMAGENET_STD = (0.229, 0.224, 0.225)


@dataclass(frozen=True)
class SOLOv2Config:
    num_classes: int = 5
    depth: int = 18  # ResNet-18 (CPU default) or 50 (the paper)
    cbam: bool = True  # False: the original SOLOv2 (the ablation)
    # The CPU default (the shipped models): ResNet-18 at half width, a 128-channel FPN and the compact
    # head: 4.55 M parameters (9 MB in fp16, so both models fit the weights budget), 0.49 s a training
    # step at batch 4 and 320x256 on 2 cores against 0.92 s for full width + light head (18.1 M).
    head: str = "compact"  # "standard", "light" or "compact"
    width: int = 32  # ResNet stem/layer1 channels (torchvision: 64, needed to load its weights)
    fpn_channels: int = 128  # the paper: 256
    grids: tuple[int, ...] = (24, 20, 16, 12, 8)
    scale_ranges: tuple[tuple[float, float], ...] = ((1, 48), (24, 96), (48, 192), (96, 384), (192, 4096))
    sigma: float = 0.2
    focal_alpha: float = 0.25
    focal_gamma: float = 2.0
    dice_weight: float = 3.0
    soft_mask_targets: bool = True  # mask targets = pixel coverage of each mask cell (False: SOLOv2's binary)
    score_threshold: float = 0.1
    mask_threshold: float = 0.5
    nms_sigma: float = 2.0
    nms_pre: int = 200
    update_threshold: float = 0.05
    max_detections: int = 50
    classes: tuple[str, ...] = ()  # the class of each label, from the training data (empty: the paper's five)

    @property
    def class_names(self) -> tuple[str, ...]:
        """The class name of each output label."""
        from graspkit.formats.categories import CATEGORY_IDS

        return self.classes or tuple(CATEGORY_IDS)[: self.num_classes]

    def __post_init__(self) -> None:
        if self.classes and len(self.classes) != self.num_classes:
            raise ValueError(f"classes names {len(self.classes)} labels but num_classes is {self.num_classes}")
        if self.head not in HEADS:
            raise ValueError(f"head must be one of {sorted(HEADS)}, not {self.head!r}")
        if len(self.grids) != 5 or len(self.scale_ranges) != 5:
            raise ValueError("grids and scale_ranges need one entry per FPN level P2..P6 (5)")
        if self.fpn_channels % 32:
            raise ValueError(f"fpn_channels must be a multiple of 32 (GroupNorm), not {self.fpn_channels}")

    @classmethod
    def paper(cls, **kw: Any) -> SOLOv2Config:
        """The paper's model: ResNet-50, standard head, SOLOv2's grids (40, 36, 24, 16, 12)."""
        base = {"depth": 50, "head": "standard", "width": 64, "fpn_channels": 256, "grids": (40, 36, 24, 16, 12)}
        return cls(**(base | kw))

    @property
    def head_channels(self) -> int:
        """Channels of the head's convolutions."""
        return HEADS[self.head][0]

    @property
    def head_convs(self) -> int:
        """Stacked convolutions in each head branch."""
        return HEADS[self.head][1]

    @property
    def kernel_channels(self) -> int:
        """Channels of the predicted dynamic kernels (= the mask feature's channels x 1x1)."""
        return HEADS[self.head][2]

    @property
    def mask_channels(self) -> int:
        """Channels of the unified mask feature."""
        return HEADS[self.head][3]


# head name -> (channels, convs per branch, kernel size E, mask-branch channels)
HEADS = {"standard": (512, 4, 256, 128), "light": (256, 2, 128, 128), "compact": (128, 2, 64, 64)}


def _cgr(cin: int, cout: int) -> nn.Sequential:
    return nn.Sequential(nn.Conv2d(cin, cout, 3, padding=1, bias=False), nn.GroupNorm(32, cout), nn.ReLU(inplace=True))


def coords(x: torch.Tensor) -> torch.Tensor:
    """(N, 2, H, W) normalised x, y coordinates in [-1, 1] for a feature map x."""
    n, _c, h, w = x.shape
    ys = torch.linspace(-1, 1, h, device=x.device, dtype=x.dtype)
    xs = torch.linspace(-1, 1, w, device=x.device, dtype=x.dtype)
    yy, xx = torch.meshgrid(ys, xs, indexing="ij")
    return torch.stack([xx, yy])[None].expand(n, -1, -1, -1)


class SOLOv2(nn.Module):
    def __init__(self, cfg: SOLOv2Config = SOLOv2Config()):
        super().__init__()
        self.cfg = cfg
        self.backbone = ResNet(cfg.depth, spatial_attention=cfg.cbam, width=cfg.width)
        p = cfg.fpn_channels
        self.fpn = FPN(self.backbone.out_channels, p, channel_attention=cfg.cbam)
        ch, e, m = cfg.head_channels, cfg.kernel_channels, cfg.mask_channels
        self.cate_convs = nn.Sequential(*[_cgr(p if k == 0 else ch, ch) for k in range(cfg.head_convs)])
        self.kernel_convs = nn.Sequential(*[_cgr(p + 2 if k == 0 else ch, ch) for k in range(cfg.head_convs)])
        self.cate_out = nn.Conv2d(ch, cfg.num_classes, 3, padding=1)
        self.kernel_out = nn.Conv2d(ch, e, 3, padding=1)
        nn.init.constant_(self.cate_out.bias, -4.595)  # prior 0.01, as the Focal loss paper
        # Unified mask feature branch (1/4 resolution): level k is upsampled k times.
        self.mask_levels = nn.ModuleList()
        for k in range(4):
            cin = p + 2 if k == 3 else p
            if k == 0:
                self.mask_levels.append(_cgr(cin, m))
                continue
            ops: list[nn.Module] = []
            for j in range(k):
                ops += [
                    _cgr(cin if j == 0 else m, m),
                    nn.Upsample(scale_factor=2, mode="bilinear", align_corners=False),
                ]
            self.mask_levels.append(nn.Sequential(*ops))
        self.mask_out = nn.Sequential(nn.Conv2d(m, e, 1, bias=False), nn.GroupNorm(32, e), nn.ReLU(inplace=True))
        self.register_buffer("mean", torch.tensor(IMAGENET_MEAN).view(1, 3, 1, 1), persistent=False)
        self.register_buffer("std", torch.tensor(IMAGENET_STD).view(1, 3, 1, 1), persistent=False)

    def forward(self, x: torch.Tensor) -> tuple[list[torch.Tensor], list[torch.Tensor], torch.Tensor]:
        """-> (category logits per level (N, C, S, S), kernels per level (N, E, S, S), mask features (N, E, H/4, W/4))."""
        feats = self.fpn(self.backbone((x - self.mean) / self.std))
        cates, kernels = [], []
        for k, (feat, s) in enumerate(zip(feats, self.cfg.grids, strict=True)):
            # SOLO: P2 is downsampled for the heads
            f = F.interpolate(feat, scale_factor=0.5, mode="bilinear", align_corners=False) if k == 0 else feat
            kf = F.interpolate(torch.cat([f, coords(f)], 1), size=(s, s), mode="bilinear", align_corners=False)
            kernels.append(self.kernel_out(self.kernel_convs(kf)))
            cf = kf[:, :-2]
            cates.append(self.cate_out(self.cate_convs(cf)))
        size = feats[0].shape[-2:]
        mf = 0
        for k in range(4):
            f = feats[k] if k < 3 else torch.cat([feats[3], coords(feats[3])], 1)
            y = self.mask_levels[k](f)
            mf = mf + (y if y.shape[-2:] == size else F.interpolate(y, size=size, mode="bilinear", align_corners=False))
        return cates, kernels, self.mask_out(mf)


def mask_targets(masks: torch.Tensor, feat_size: tuple[int, int], soft: bool) -> torch.Tensor:
    """(K, H, W) bool or float coverage in [0, 1] -> (K, h, w) float mask targets at ``feat_size``: each
    cell's mean coverage (``soft``), else SOLOv2's: the binary mask resized bilinearly and thresholded at 0.5."""
    cover = masks.float()
    if soft:
        return F.interpolate(cover[:, None], size=feat_size, mode="area")[:, 0]
    binary = (cover >= 0.5).float()[:, None]
    return (F.interpolate(binary, size=feat_size, mode="bilinear", align_corners=False)[:, 0] > 0.5).float()


@functools.lru_cache(maxsize=16)
def _bilinear_matrix(n_out: int, n_in: int, keep: int) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """1-D bilinear resampling as ``F.interpolate(..., align_corners=False)`` from n_in to n_out samples, of
    which the first ``keep`` are wanted: (weights (keep, n_in), first (n_in,), last (n_in,)), with first / last
    the first and last kept output sample each input sample reaches (none: first = keep, last = the last one
    an earlier input sample reaches). Cached: one frame size gives the same matrices every frame."""
    src = ((torch.arange(n_out, dtype=torch.float64) + 0.5) * (n_in / n_out) - 0.5).clamp(min=0)
    lo = src.floor().long().clamp(max=n_in - 1)
    hi = (lo + 1).clamp(max=n_in - 1)
    frac = src - lo
    m = torch.zeros(n_out, n_in, dtype=torch.float64)
    m[torch.arange(n_out), lo] += 1 - frac
    m[torch.arange(n_out), hi] += frac
    m = m[:keep].float()
    hit = m > 0  # (out, in)
    pix = torch.arange(keep)[:, None].expand_as(hit)
    last = torch.cummax(torch.where(hit, pix, -1).amax(0), 0).values
    return m, torch.where(hit, pix, keep).amin(0), last


def upsample_masks(
    probs: torch.Tensor,
    input_size: tuple[int, int],
    valid: tuple[int, int],
    out_size: tuple[int, int],
    threshold: float,
) -> torch.Tensor:
    """(N, h, w) mask probabilities over a padded (H, W) = ``input_size`` input -> (N, rows, cols) bool at
    ``out_size``: the top-left ``valid`` (h', w') part of the input (the picture; the rest is padding) is
    resampled bilinearly to ``out_size`` in one step (as ``F.interpolate``) and thresholded there.

    Separable and per instance: only the output pixels whose source cells hold a probability above the
    threshold are computed (a bilinear value is a convex mix of its four cells), which is ~10x cheaper than
    resampling whole frames for a cluttered scene's 30-50 candidate masks."""
    (h, w), (vh, vw), (oh, ow) = input_size, valid, out_size
    n, fh, fw = probs.shape
    full = (round(h * oh / vh), round(w * ow / vw))  # the padded input's size at the output's scale
    (rows, *row_reach), (cols, *col_reach) = _bilinear_matrix(full[0], fh, oh), _bilinear_matrix(full[1], fw, ow)
    out = torch.zeros((n, oh, ow), dtype=torch.bool)
    if n == 0:
        return out
    probs = probs.float()
    above = probs > threshold
    # Each instance's span of cells above the threshold (first and last row / column; none: first > last),
    # then the output pixels that any of them reaches (monotone: the first row's first pixel to the last's last).
    spans = []
    for axis_any, size in ((above.any(2), fh), (above.any(1), fw)):
        idx = torch.arange(size).expand_as(axis_any)
        spans.append((torch.where(axis_any, idx, size).amin(1), torch.where(axis_any, idx, -1).amax(1)))
    (r0, r1), (c0, c1) = spans
    for k in torch.nonzero(r0 <= r1).flatten().tolist():
        y0, y1 = int(row_reach[0][r0[k]]), int(row_reach[1][r1[k]]) + 1
        x0, x1 = int(col_reach[0][c0[k]]), int(col_reach[1][c1[k]]) + 1
        if y0 < y1 and x0 < x1:
            out[k, y0:y1, x0:x1] = (rows[y0:y1] @ probs[k] @ cols[x0:x1].T) > threshold
    return out


# --- targets and loss ---------------------------------------------------------------------------
def targets_for_level(
    masks: torch.Tensor,
    labels: torch.Tensor,
    s: int,
    scale: tuple[float, float],
    sigma: float,
    feat_size: tuple[int, int],
    soft: bool = False,
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
    """One image, one level. ``masks`` (K, H, W) at input resolution: bool, or float pixel coverage in
    [0, 1] (an instance's pixels are those of coverage >= 0.5), ``labels`` (K,) in 0..C-1.

    Returns (cate (S, S) long with -1 = background, positive cell indices (P,), their masks (P, h, w)
    float at ``feat_size``: the coverage averaged over each cell with ``soft``, else the mask resized
    bilinearly and thresholded at 0.5)."""
    cate = torch.full((s, s), -1, dtype=torch.long)
    cells, tmasks = [], []
    if len(masks) == 0:
        return cate, torch.zeros(0, dtype=torch.long), torch.zeros((0, *feat_size))
    h, w = masks.shape[-2:]
    if masks.dtype != torch.bool and not masks.is_floating_point():
        raise TypeError(f"masks must be bool or float coverage in [0, 1], not {masks.dtype}")
    binary = masks >= 0.5
    small = mask_targets(masks, feat_size, soft)
    for k in range(len(masks)):
        m = binary[k]
        ys, xs = torch.nonzero(m, as_tuple=True)
        if len(ys) == 0:
            continue
        bh, bw = float(ys.max() - ys.min() + 1), float(xs.max() - xs.min() + 1)
        if not scale[0] <= (bh * bw) ** 0.5 <= scale[1]:
            continue
        cy, cx = float(ys.float().mean()), float(xs.float().mean())  # mass centre
        hh, hw = 0.5 * sigma * bh, 0.5 * sigma * bw
        ci, cj = int(cy / h * s), int(cx / w * s)
        top, bot = max(0, int((cy - hh) / h * s), ci - 1), min(s - 1, int((cy + hh) / h * s), ci + 1)
        left, right = max(0, int((cx - hw) / w * s), cj - 1), min(s - 1, int((cx + hw) / w * s), cj + 1)
        for i in range(top, bot + 1):
            for j in range(left, right + 1):
                cate[i, j] = int(labels[k])
                cells.append(i * s + j)
                tmasks.append(small[k])
    if not cells:
        return cate, torch.zeros(0, dtype=torch.long), torch.zeros((0, *feat_size))
    return cate, torch.tensor(cells, dtype=torch.long), torch.stack(tmasks)


def dice_loss(pred: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """(P, h, w) probabilities vs targets -> (P,) 1 - 2|X.Y| / (|X|^2 + |Y|^2) (SOLO's form)."""
    p, t = pred.flatten(1), target.flatten(1)
    return 1 - 2 * (p * t).sum(1) / ((p * p).sum(1) + (t * t).sum(1) + 1e-3)


def solo_loss(
    model: SOLOv2,
    outputs: tuple[list[torch.Tensor], list[torch.Tensor], torch.Tensor],
    batch_masks: list[torch.Tensor],
    batch_labels: list[torch.Tensor],
    input_size: tuple[int, int],
) -> tuple[torch.Tensor, dict[str, float]]:
    """Focal + lambda * Dice over a batch: ``batch_masks`` per image (K, H, W) at input resolution, bool or
    float coverage in [0, 1] (see ``targets_for_level``). Returns (total, {"focal": ..., "dice": ...})."""
    cfg = model.cfg
    cates, kernels, mf = outputs
    feat_size = mf.shape[-2:]
    cate_logits, cate_targets, pred_masks, tgt_masks = [], [], [], []
    for b in range(mf.shape[0]):
        for lvl, s in enumerate(cfg.grids):
            cate, cells, tm = targets_for_level(
                batch_masks[b], batch_labels[b], s, cfg.scale_ranges[lvl], cfg.sigma, feat_size, cfg.soft_mask_targets
            )
            cate_logits.append(cates[lvl][b].permute(1, 2, 0).reshape(-1, cfg.num_classes))
            cate_targets.append(cate.reshape(-1))
            if len(cells):
                kern = kernels[lvl][b].reshape(kernels[lvl].shape[1], -1)[:, cells].T  # (P, E)
                logits = torch.einsum("pe,ehw->phw", kern.float(), mf[b].float())
                pred_masks.append(torch.sigmoid(logits))
                tgt_masks.append(tm)
    logits = torch.cat(cate_logits).float()
    tgt = torch.cat(cate_targets)
    onehot = torch.zeros_like(logits)
    pos = tgt >= 0
    onehot[pos, tgt[pos]] = 1.0
    p = torch.sigmoid(logits)
    ce = F.binary_cross_entropy_with_logits(logits, onehot, reduction="none")
    p_t = p * onehot + (1 - p) * (1 - onehot)
    alpha = cfg.focal_alpha * onehot + (1 - cfg.focal_alpha) * (1 - onehot)
    focal = (alpha * (1 - p_t) ** cfg.focal_gamma * ce).sum() / (pos.sum() + 1)
    dice = (
        torch.cat([dice_loss(pm, tm) for pm, tm in zip(pred_masks, tgt_masks, strict=True)]).mean()
        if pred_masks
        else logits.sum() * 0
    )
    return focal + cfg.dice_weight * dice, {"focal": float(focal.detach()), "dice": float(dice.detach())}


# --- inference ----------------------------------------------------------------------------------
def matrix_nms(
    masks: torch.Tensor, labels: torch.Tensor, scores: torch.Tensor, sigma: float = 2.0, kernel: str = "gaussian"
) -> torch.Tensor:
    """SOLOv2's Matrix NMS. ``masks`` (N, H, W) binary, ``scores`` sorted high to low. Returns the decayed
    scores (N,): each mask's score times min over higher-scored masks i of the same class of
    f(IoU(i, j)) / f(max IoU of i with the masks above it), f(x) = exp(-sigma x^2) or 1 - x."""
    n = len(scores)
    if n == 0:
        return scores
    m = masks.reshape(n, -1).float()
    area = m.sum(1)
    inter = m @ m.T
    union = area[:, None] + area[None, :] - inter
    iou = (inter / union.clamp(min=1e-6)).triu(diagonal=1)
    same = (labels[:, None] == labels[None, :]).float().triu(diagonal=1)
    decay_iou = iou * same
    compensate = decay_iou.max(0).values[:, None].expand(n, n)
    if kernel == "gaussian":
        decay = torch.exp(-sigma * decay_iou**2) / torch.exp(-sigma * compensate**2)
    else:
        decay = (1 - decay_iou) / (1 - compensate).clamp(min=1e-6)
    return scores * decay.min(0).values


@dataclass(frozen=True)
class Instance:
    label: int  # 0..C-1
    score: float
    mask: torch.Tensor  # (H, W) bool: at input resolution, or the output size ``predict`` was given


@torch.no_grad()
def predict(
    model: SOLOv2,
    image: torch.Tensor,
    valid: tuple[int, int] | None = None,
    out_size: tuple[int, int] | None = None,
) -> list[Instance]:
    """One (3, H, W) image in [0, 1] -> instances, highest score first. Masks are computed only for
    the grid cells above the score threshold.

    The masks are the mask probabilities upsampled bilinearly (from 1/4 resolution) straight to the output
    and thresholded there: (H, W) by default; with ``valid`` = (h, w), the top-left part of the image that
    holds the picture (the rest is padding) and ``out_size`` = (rows, cols), that part at ``out_size``
    (the original frame a resized image came from)."""
    cfg = model.cfg
    h, w = image.shape[-2:]
    vh, vw = valid if valid is not None else (h, w)
    oh, ow = out_size if out_size is not None else (vh, vw)
    cates, kernels, mf = model(image[None])
    mf = mf[0].float()
    scores_all, labels_all, kerns, strides = [], [], [], []
    for lvl in range(len(cfg.grids)):
        prob = torch.sigmoid(cates[lvl][0].float()).permute(1, 2, 0).reshape(-1, cfg.num_classes)
        idx = torch.nonzero(prob > cfg.score_threshold)
        if len(idx) == 0:
            continue
        scores_all.append(prob[idx[:, 0], idx[:, 1]])
        labels_all.append(idx[:, 1])
        kerns.append(kernels[lvl][0].float().reshape(kernels[lvl].shape[1], -1)[:, idx[:, 0]].T)
        strides.append(torch.full((len(idx),), 8.0 * 2 ** min(lvl, 3)))
    if not scores_all:
        return []
    scores, labels, kern, stride = torch.cat(scores_all), torch.cat(labels_all), torch.cat(kerns), torch.cat(strides)
    probs = torch.sigmoid(torch.einsum("pe,ehw->phw", kern, mf))
    masks = probs > cfg.mask_threshold
    area = masks.flatten(1).sum(1).float()
    keep = area > stride / 4  # at least a few pixels at 1/4 resolution
    if not keep.any():
        return []
    masks, probs, scores, labels, area = masks[keep], probs[keep], scores[keep], labels[keep], area[keep]
    maskness = (probs * masks).flatten(1).sum(1) / area
    scores = scores * maskness
    order = torch.argsort(scores, descending=True)[: cfg.nms_pre]
    masks, probs, scores, labels = masks[order], probs[order], scores[order], labels[order]
    scores = matrix_nms(masks, labels, scores, cfg.nms_sigma)
    keep = scores >= cfg.update_threshold
    if not keep.any():
        return []
    masks, probs, scores, labels = masks[keep], probs[keep], scores[keep], labels[keep]
    order = torch.argsort(scores, descending=True)[: cfg.max_detections]
    masks = upsample_masks(probs[order], (h, w), (vh, vw), (oh, ow), cfg.mask_threshold)
    labels, scores = labels[order].tolist(), scores[order].tolist()
    return [Instance(label, score, mask) for label, score, mask in zip(labels, scores, masks, strict=True)]

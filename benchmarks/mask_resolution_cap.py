"""The COCO mask mAP that a perfect SOLOv2 would reach on a split, through each way of making mask targets and
turning mask probabilities back into full-resolution masks: what the mask resolution alone costs.

    python benchmarks/mask_resolution_cap.py --data data/v2/test [--scale 0.5] [--limit 200]

Each ground-truth instance goes through the detector's own code: ``CocoSplit.load`` (coverage at ``scale``,
padded), ``mask_targets`` at the mask features' 1/4 resolution (the training target: the best mask the
network can be taught), then back to the 640x480 frame and scored by pycocotools against the ground truth
with score 1. Ways:

- ``binary_then_nearest``: SOLOv2's binary targets; probabilities upsampled to the network input,
  thresholded, then resized nearest to the frame (this project's targets and inference until the detectors
  shipped with data/v2, except that its targets then came from nearest-resized masks);
- ``binary_direct``: binary targets, probabilities upsampled straight to the frame (``upsample_masks``);
- ``coverage_direct``: coverage targets (``soft_mask_targets``, the default now), upsampled straight.

Prints JSON: per way segm mAP, mAP@0.75, the mean mask IoU and the share of instances under IoU 0.9 / 0.95.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path


def main() -> None:
    import cv2
    import numpy as np
    import torch

    from graspkit.formats.categories import CATEGORY_IDS
    from graspkit.formats.coco import encode_mask, mask_bbox
    from perception.solov2 import mask_targets, upsample_masks
    from perception.train_detector import CLASSES, CocoSplit, coco_metrics

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--data", type=Path, required=True, help="a split folder with coco.json (e.g. data/v2/test)")
    ap.add_argument("--scale", type=float, default=0.5, help="network input scale (default 0.5, as trained)")
    ap.add_argument("--limit", type=int, default=200, help="images (default 200)")
    args = ap.parse_args()
    from graspkit.provenance import provenance

    started = provenance()  # at the start: a commit made during the run is not the code it ran

    split = CocoSplit(args.data)
    category = [CATEGORY_IDS[c] for c in CLASSES]
    ids = split.ids[: args.limit]
    ways = ("binary_then_nearest", "binary_direct", "coverage_direct")
    results: dict[str, list[dict]] = {w: [] for w in ways}
    ious: dict[str, list[float]] = {w: [] for w in ways}
    for k, img_id in enumerate(ids):
        info = split.coco.loadImgs(img_id)[0]
        h, w = info["height"], info["width"]
        sh, sw = round(h * args.scale), round(w * args.scale)
        _rgb, cover, labels = split.load(k, args.scale)
        anns = split.coco.loadAnns(split.coco.getAnnIds(imgIds=img_id, iscrowd=False))
        truth = [split.coco.annToMask(a).astype(bool) for a in anns]
        cover_t = torch.from_numpy(cover).float() / 255.0
        feat = (cover.shape[1] // 4, cover.shape[2] // 4)
        for way in ways:
            targets = mask_targets(cover_t, feat, soft=way.startswith("coverage"))
            if way == "binary_then_nearest":
                up = upsample_masks(targets, cover.shape[1:], cover.shape[1:], cover.shape[1:], 0.5)[:, :sh, :sw]
                masks = [
                    cv2.resize(m.numpy().astype(np.uint8), (w, h), interpolation=cv2.INTER_NEAREST) > 0 for m in up
                ]
            else:
                masks = list(upsample_masks(targets, cover.shape[1:], (sh, sw), (h, w), 0.5).numpy())
            for label, m in zip(labels, masks, strict=True):
                # the ground-truth instance this mask came from: the one it overlaps most
                best = max(truth, key=lambda t, m=m: (t & m).sum())
                ious[way].append(float((best & m).sum() / max((best | m).sum(), 1)))
                rle = encode_mask(m)
                results[way].append(
                    {
                        "image_id": img_id,
                        "category_id": category[int(label)],
                        "segmentation": rle,
                        "score": 1.0,
                        "bbox": mask_bbox(rle),
                    }
                )
    out = {"data": str(args.data), "images": len(ids), "scale": args.scale, "ways": {}}
    for way in ways:
        m = coco_metrics(split.coco, ids, results[way])
        iou = np.array(ious[way])
        out["ways"][way] = {
            "segm_mAP": m["segm_mAP"],
            "segm_mAP75": m["segm_mAP75"],
            "mean_iou": round(float(iou.mean()), 4),
            "share_iou_below_0.9": round(float((iou < 0.9).mean()), 4),
            "share_iou_below_0.95": round(float((iou < 0.95).mean()), 4),
        }
    out["provenance"] = started  # the commit and tool versions this ran on
    print(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()

"""COCO instance annotations: masks as compressed RLE (pycocotools), boxes as [x, y, w, h] pixels.

Boxes follow COCO: x, y of the top-left pixel edge, so a single pixel at column 5 has x = 5, w = 1.
"""

from __future__ import annotations

import numpy as np
from pycocotools import mask as mask_utils


def encode_mask(mask: np.ndarray) -> dict:
    """(H, W) bool mask -> COCO RLE ``{"size": [H, W], "counts": str}`` (JSON-ready)."""
    rle = mask_utils.encode(np.asfortranarray(mask.astype(np.uint8)))
    return {"size": [int(s) for s in rle["size"]], "counts": rle["counts"].decode("ascii")}


def _native(rle: dict) -> dict:
    """pycocotools wants bytes counts; JSON holds str."""
    counts = rle["counts"]
    return {"size": rle["size"], "counts": counts.encode("ascii") if isinstance(counts, str) else counts}


def decode_mask(rle: dict) -> np.ndarray:
    """COCO RLE (str or bytes counts) -> (H, W) bool mask."""
    return mask_utils.decode(_native(rle)).astype(bool)


def mask_bbox(rle: dict) -> list[float]:
    """[x, y, w, h] of an RLE mask (all zeros for an empty mask)."""
    return [float(v) for v in mask_utils.toBbox(_native(rle))]


def mask_area(rle: dict) -> int:
    """Pixels in a COCO RLE mask (pycocotools)."""
    return int(mask_utils.area(_native(rle)))

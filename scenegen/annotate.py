"""Annotate: COCO instance labels of one rendered scene (visible masks, amodal masks as extra fields)."""

from __future__ import annotations

import numpy as np

import assets
from graspkit import __version__
from graspkit.formats.categories import category_ids, coco_categories
from graspkit.formats.coco import encode_mask, mask_area, mask_bbox
from scenegen.layout import Layout
from scenegen.render import Frame


def coco_for_scene(
    frame: Frame, layout: Layout, image_id: int = 1, file_name: str = "rgb.png", ids: dict[str, int] | None = None
) -> dict:
    """A COCO dataset dict with one image. Annotation ids equal instance ids; fully hidden instances
    (no visible pixel) get no annotation (COCO cannot score empty masks). ``ids``: class -> category id
    (default: the five's)."""
    ids = category_ids() if ids is None else ids
    h, w = frame.instance_mask.shape
    anns = []
    for inst in layout.instances:
        visible = frame.instance_mask == inst.instance_id
        if not visible.any():
            continue
        rle = encode_mask(visible)
        amodal = encode_mask(frame.amodal_masks[inst.instance_id] | visible)
        area, amodal_area = mask_area(rle), mask_area(amodal)
        anns.append(
            {
                "id": inst.instance_id,
                "image_id": image_id,
                "category_id": ids[assets.class_of(inst.name)],
                "segmentation": rle,
                "area": area,
                "bbox": mask_bbox(rle),
                "iscrowd": 0,
                "instance_id": inst.instance_id,
                "named": inst.named,
                "amodal_segmentation": amodal,
                "amodal_bbox": mask_bbox(amodal),
                "amodal_area": amodal_area,
                "visibility": area / amodal_area,
            }
        )
    return {
        "info": {"description": "graspkit scenegen scene", "version": __version__},
        "licenses": [],
        "images": [{"id": image_id, "file_name": file_name, "width": w, "height": h, "depth_file": "depth.tiff"}],
        "annotations": anns,
        "categories": coco_categories(ids),
    }


def visible_pixels(frame: Frame) -> dict[int, int]:
    """instance id -> its visible pixels in ``frame.instance_mask`` (instances with none are left out)."""
    ids, counts = np.unique(frame.instance_mask, return_counts=True)
    return {int(i): int(c) for i, c in zip(ids, counts, strict=True) if i}

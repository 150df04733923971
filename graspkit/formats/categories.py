"""The paper's five object categories with stable COCO ids (never renumber: weights depend on them)."""

CATEGORY_IDS: dict[str, int] = {"cola": 1, "cup": 2, "handset": 3, "apple": 4, "pear": 5}


def coco_categories() -> list[dict]:
    """The COCO ``categories`` list, in id order."""
    return [{"id": i, "name": n, "supercategory": "household"} for n, i in CATEGORY_IDS.items()]

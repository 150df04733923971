"""COCO category ids: the paper's five keep stable ids (never renumber: shipped weights depend on them);
any other class gets an id after them, in the sorted order of the names a dataset holds. Datasets record
their ids, weights their class names, and evaluation matches classes by name."""

from collections.abc import Iterable

CATEGORY_IDS: dict[str, int] = {"cola": 1, "cup": 2, "handset": 3, "apple": 4, "pear": 5}


def category_ids(classes: Iterable[str] = ()) -> dict[str, int]:
    """Ids for ``classes``: the five always (they are the default distractors) with their stable ids,
    then the other classes, sorted by name, from 6 on."""
    new = sorted(set(classes) - set(CATEGORY_IDS))
    return {**CATEGORY_IDS, **{n: len(CATEGORY_IDS) + 1 + k for k, n in enumerate(new)}}


def coco_categories(ids: dict[str, int] | None = None) -> list[dict]:
    """The COCO ``categories`` list of ``ids`` (default: the five), in id order."""
    ids = CATEGORY_IDS if ids is None else ids
    return [{"id": i, "name": n, "supercategory": "household"} for n, i in sorted(ids.items(), key=lambda kv: kv[1])]

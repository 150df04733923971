"""The paper's five objects as MuJoCo assets (Menagerie layout), and a registry over them.

>>> import assets
>>> assets.names()
('cola', 'cup', 'handset', 'apple', 'pear')
>>> assets.path("cola").name
'cola.xml'

Each object's frame has z up and its origin at the centre of its footprint (the bottom is z = 0).
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

from graspkit.errors import UserError
from graspkit.formats.categories import CATEGORY_IDS

if TYPE_CHECKING:
    import mujoco
    import trimesh

ROOT = Path(__file__).resolve().parent


@dataclass(frozen=True)
class AssetInfo:
    """Facts from ``asset.json``: ``mass`` kg, ``extents`` (x, y, z) metres, ``volume`` m^3."""

    name: str
    category_id: int
    mass: float
    extents: tuple[float, float, float]
    volume: float
    hull_count: int
    hull_volume_ratio: float
    hull_volume_ratio_max: float
    folder: Path


def names() -> tuple[str, ...]:
    """The object names, in category-id order."""
    return tuple(CATEGORY_IDS)


def _check(name: str) -> str:
    if name not in CATEGORY_IDS:
        raise UserError(f"unknown object '{name}'; known objects: {', '.join(names())}")
    return name


def path(name: str) -> Path:
    """Path of the object's model file ``assets/<name>/<name>.xml``."""
    return ROOT / _check(name) / f"{name}.xml"


def spec(name: str) -> mujoco.MjSpec:
    """A fresh, uncompiled MjSpec of the object (a free body named ``name``), for composing scenes."""
    import mujoco

    return mujoco.MjSpec.from_file(str(path(name)))


def load(name: str) -> mujoco.MjModel:
    """The compiled object model on its own (no floor)."""
    return spec(name).compile()


def info(name: str) -> AssetInfo:
    return read_info(ROOT / _check(name))


def read_info(folder: Path) -> AssetInfo:
    """The facts of any asset folder (``<folder>/asset.json``), e.g. a reconstructed one."""
    folder = Path(folder)
    d = json.loads((folder / "asset.json").read_text())
    return AssetInfo(
        name=d["name"],
        category_id=d["category_id"],
        mass=d["mass_kg"],
        extents=tuple(d["extents_m"]),
        volume=d["volume_m3"],
        hull_count=d["hull_count"],
        hull_volume_ratio=d["hull_volume_ratio"],
        hull_volume_ratio_max=d["hull_volume_ratio_max"],
        folder=folder,
    )


def watertight_mesh(name: str) -> trimesh.Trimesh:
    """The watertight reference mesh (object frame, metres) used for mass, grasps and reconstruction."""
    import trimesh

    return trimesh.load_mesh(ROOT / _check(name) / "meshes" / f"{name}_watertight.obj", process=False)

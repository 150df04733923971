"""The object catalogue: MuJoCo assets (Menagerie layout) found in catalogue roots, by name.

>>> import assets
>>> assets.names()
('cola', 'cup', 'handset', 'apple', 'pear')
>>> assets.path("cola").name
'cola.xml'
>>> assets.path("reconstructed/cola").parent.name
'cola'

An object is a folder ``<name>/`` holding ``<name>.xml``, ``scene.xml``, ``meshes/``, ``asset.json``,
``README.md`` and ``LICENSE``. Catalogue roots: the shipped ``assets/`` (the paper's five, and
``reconstructed/``), then the folders of the ``GRASPKIT_ASSETS`` path list, then those added with
:func:`add_roots` (the CLIs' ``--assets DIR``). An object's name is its folder's path below its root
(``cola``, ``reconstructed/cola``, ``mug``); a name found in two roots is an error naming both folders,
unless qualified by the root's folder name (``myobjects/mug``). An object's class (its COCO category) is
``asset.json``'s ``class``, else its ``name``: ``reconstructed/cola`` is a cola.

Each object's frame has z up and its origin at the centre of its footprint (the bottom is z = 0).
"""

from __future__ import annotations

import json
import os
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

from graspkit.errors import UserError
from graspkit.formats.categories import CATEGORY_IDS

if TYPE_CHECKING:
    from collections.abc import Iterable

    import mujoco
    import trimesh

ROOT = Path(__file__).resolve().parent
ENV = "GRASPKIT_ASSETS"
#: The paper's five: the default distractors, with stable category ids.
DEFAULT = tuple(CATEGORY_IDS)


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
    source: str = ""
    license: str = ""
    cls: str = ""  # the class (COCO category name); the name when asset.json gives none


@dataclass(frozen=True)
class Entry:
    """One object of the catalogue: its name below its root, the root, and its folder."""

    name: str
    root: Path
    folder: Path
    model: str = ""  # its model's name (``<model>.xml``), where it is not the folder's

    @property
    def qualified(self) -> str:
        """``root folder name/object name``: tells apart objects of one name in two roots."""
        return f"{self.root.name}/{self.name}"

    @property
    def body(self) -> str:
        """The body name in its model file: the folder's name, or the asset's own (``reconstruct run --name
        bottle --out x/asset`` writes ``asset/bottle.xml``)."""
        return self.model or self.folder.name


def _env_paths() -> list[str]:
    """The entries of ``GRASPKIT_ASSETS``, blanks dropped."""
    return [p for p in os.environ.get(ENV, "").split(os.pathsep) if p.strip()]


def roots() -> tuple[Path, ...]:
    """The catalogue roots, in search order: shipped, ``GRASPKIT_ASSETS``, then :func:`add_roots`'."""
    out = [ROOT]
    for p in map(Path, _env_paths()):
        folder = p.expanduser().resolve()
        if folder not in out:
            out.append(folder)
    return tuple(out)


def _missing_env_roots() -> str:
    """A clause naming the ``GRASPKIT_ASSETS`` entries that are not folders ('' when none): an unknown object is
    often one whose catalogue the variable names with a typo (the search skips such entries, as PATH does)."""
    bad = [p for p in _env_paths() if not Path(p).expanduser().is_dir()]
    return f"; {ENV} names {', '.join(bad)}, which {'is' if len(bad) == 1 else 'are'} not a folder" if bad else ""


def check_not_shipped(out: str | Path, flag: str = "--out") -> None:
    """A one-line error where ``out`` lies in the shipped catalogue: its objects are what the tests, the golden
    scenes and the shipped weights were made from (`--overwrite` replaced the shipped cola there)."""
    p = Path(out).expanduser().resolve()
    if p == ROOT or ROOT in p.parents:
        raise UserError(
            f"{flag} {out} lies in graspkit's own catalogue ({ROOT}); write your asset to a folder of your own "
            "(e.g. --out my_assets/NAME) and pass --assets my_assets"
        )


def add_roots(folders: Iterable[str | Path]) -> None:
    """Add catalogue roots (``--assets DIR``); they go into ``GRASPKIT_ASSETS`` so that worker processes
    (a process pool, Ray tasks) see the same catalogue. A root that is not a folder is a one-line error."""
    folders = [Path(f).expanduser() for f in folders]
    for f in folders:
        if not f.is_dir():
            what = f"--assets {f} is a file, not a folder" if f.exists() else f"--assets {f}: no such folder"
            raise UserError(f"{what}; give a folder of asset folders (as `assets import` writes)")
        if _is_asset(f):  # `assets import --out lib` wrote lib/NAME: the root is lib
            raise UserError(
                f"--assets {f} is one object's asset folder, not a folder of them; give the folder that holds it: "
                f"--assets {f.parent}"
            )
        if not _scan((f.resolve(),))[0]:
            print(
                f"{Path(sys.argv[0]).name}: notice: --assets {f} holds no asset folders (NAME/NAME.xml with "
                "asset.json, as `assets import` writes); only the other roots' objects are known",
                file=sys.stderr,
            )
    paths = _env_paths()
    paths += [str(f.resolve()) for f in folders if str(f.resolve()) not in paths]
    os.environ[ENV] = os.pathsep.join(paths)


def model_name(folder: Path) -> str | None:
    """The model name of an asset folder: the folder's (``NAME/NAME.xml``), else the ``name`` its asset.json gives
    where that model is there (``reconstruct run --name bottle --out x/asset``); None when it is no asset."""
    folder = Path(folder)
    if not (folder / "asset.json").is_file():
        return None
    if (folder / f"{folder.name}.xml").is_file():
        return folder.name
    try:
        name = json.loads((folder / "asset.json").read_text()).get("name")
    except (OSError, ValueError, AttributeError):
        return None
    return name if isinstance(name, str) and name and (folder / f"{name}.xml").is_file() else None


def _is_asset(folder: Path) -> bool:
    return model_name(folder) is not None


def _entry(name: str, root: Path, folder: Path) -> Entry:
    model = model_name(folder)
    return Entry(name, root, folder, "" if model == folder.name else model)


def _scan(roots_: tuple[Path, ...]) -> tuple[tuple[Entry, ...], list[Path]]:
    """(the entries, every folder looked into: the roots and their group folders)."""
    out, looked = [], list(roots_)
    for root in roots_:
        if not root.is_dir():
            continue
        for d in sorted(p for p in root.iterdir() if p.is_dir()):
            if _is_asset(d):
                out.append(_entry(d.name, root, d))
            else:  # one level of grouping: reconstructed/cola
                looked.append(d)
                out += [
                    _entry(f"{d.name}/{s.name}", root, s) for s in sorted(d.iterdir()) if s.is_dir() and _is_asset(s)
                ]
    return tuple(out), looked


_SCANNED: dict[tuple[Path, ...], tuple[tuple[tuple[Path, int], ...], tuple[Entry, ...]]] = {}


def _stamp(folders) -> tuple[tuple[Path, int], ...]:
    """(folder, mtime) of each folder: adding, renaming or removing an entry in one changes its mtime."""
    out = []
    for f in folders:
        try:
            out.append((f, f.stat().st_mtime_ns))
        except OSError:
            out.append((f, -1))
    return tuple(out)


def catalogue() -> tuple[Entry, ...]:
    """Every object in the catalogue roots. The scan is kept while no root or group folder changes (a
    scene looks objects up ~80 times), so an asset imported or removed meanwhile is seen at once."""
    roots_ = roots()
    kept = _SCANNED.get(roots_)
    if kept is not None and _stamp(f for f, _ in kept[0]) == kept[0]:
        return kept[1]
    entries, looked = _scan(roots_)
    _SCANNED[roots_] = (_stamp(looked), entries)
    return entries


def _named(entries: tuple[Entry, ...]) -> list[tuple[str, Entry]]:
    """(name to use, entry) of each entry: its name, qualified where two roots share it."""
    counts: dict[str, int] = {}
    for e in entries:
        counts[e.name] = counts.get(e.name, 0) + 1
    return [(e.name if counts[e.name] == 1 else e.qualified, e) for e in entries]


def all_names() -> tuple[str, ...]:
    """Every object's name (qualified where two roots share it)."""
    return tuple(n for n, _ in _named(catalogue()))


def names() -> tuple[str, ...]:
    """The paper's five, in category-id order (the default distractors): the shipped ones, qualified
    (``assets/cola``) where another root also has an object of that name."""
    entries = catalogue()
    return tuple(n if sum(e.name == n for e in entries) <= 1 else f"{ROOT.name}/{n}" for n in DEFAULT)


def _matches(name: str) -> list[Entry]:
    """The entries called ``name``, or else ``root/name``."""
    entries = catalogue()
    return [e for e in entries if e.name == name] or [e for e in entries if e.qualified == name]


def entry(name: str) -> Entry:
    """The catalogue object ``name`` (or ``root/name``); one-line errors for unknown and clashing names."""
    found = _matches(name)
    if not found:
        known = ", ".join(all_names())
        raise UserError(
            f"unknown object {name!r}; known objects: {known} (add your own with --assets DIR or `assets import`)"
            + _missing_env_roots()
        )
    if len(found) > 1:
        where = " and ".join(str(e.folder) for e in found)
        raise UserError(
            f"object {name!r} is in two catalogue roots ({where}); qualify it: {' or '.join(e.qualified for e in found)}"
        )
    return found[0]


def check_new_name(name: str) -> str:
    """``name`` if it can name a new asset (its folder, files, MJCF body and COCO class): lower-case letters,
    digits and _, a letter first, at most 40; else a one-line error."""
    import re

    if not re.fullmatch(r"[a-z][a-z0-9_]{0,39}", name):
        raise UserError(f"--name must be lower-case letters, digits and _ (a letter first), got {name!r}")
    if name == "world":  # MuJoCo's own body: the asset's model would not load ("repeated name 'world'")
        raise UserError("--name world is the name of MuJoCo's world body; choose another name")
    return name


def check_names(names_: tuple[str, ...], flag: str = "--objects") -> tuple[str, ...]:
    """``names_`` if every one resolves in the catalogue; else a one-line error naming the unknown ones."""
    bad = [n for n in names_ if not _matches(n)]
    if bad:
        raise UserError(
            f"unknown object{'s' if len(bad) > 1 else ''} {', '.join(bad)} in {flag}; known objects: "
            f"{', '.join(all_names())} (add your own with --assets DIR)" + _missing_env_roots()
        )
    for n in names_:
        check_folder(entry(n).folder)  # entry(): a name in two roots is the error that names both folders
    return names_


_CHECKED: dict[Path, tuple] = {}


def _file_stamp(path: Path) -> tuple[int, int] | None:
    """(mtime ns, size) of ``path``, None when it is not there: what the caches here compare."""
    try:
        st = path.stat()
    except OSError:
        return None
    return (st.st_mtime_ns, st.st_size)


def check_folder(folder: Path) -> None:
    """A one-line error for a damaged asset folder (a file deleted or cut short): its ``asset.json`` must be
    readable, its watertight mesh there and its model must load and compile. Checked again only when its
    model, record or ``meshes/`` folder changes (a scene looks objects up many times)."""
    import mujoco

    folder = Path(folder)
    name = model_name(folder) or folder.name
    model, mesh = folder / f"{name}.xml", folder / "meshes" / f"{name}_watertight.obj"
    files = [model, folder / "asset.json", folder / "meshes", mesh]
    stamp = tuple(_file_stamp(f) for f in files)
    if _CHECKED.get(folder) == stamp:
        return
    fix = "rebuild it (`assets import MESH --name NAME --out DIR --overwrite`, or `reconstruct run`)"
    read_info(folder)  # asset.json: its own one-line errors
    if not mesh.is_file():
        raise UserError(f"the asset folder {folder} is damaged: meshes/{mesh.name} is missing; {fix}")
    try:
        mujoco.MjSpec.from_file(str(model)).compile()
    except Exception as exc:  # MuJoCo's ValueError names the file it could not open or parse
        reason = " ".join(str(exc).split())[:200]
        raise UserError(
            f"the asset folder {folder} is damaged: MuJoCo cannot load {model.name} ({reason}); {fix}"
        ) from None
    _CHECKED[folder] = stamp


def path(name: str) -> Path:
    """Path of the object's model file ``<folder>/<name>.xml``."""
    e = entry(name)
    return e.folder / f"{e.body}.xml"


def spec(name: str) -> mujoco.MjSpec:
    """A fresh, uncompiled MjSpec of the object (a free body named after its folder), for composing scenes."""
    import mujoco

    return mujoco.MjSpec.from_file(str(path(name)))


def load(name: str) -> mujoco.MjModel:
    """The compiled object model on its own (no floor)."""
    return spec(name).compile()


def info(name: str) -> AssetInfo:
    """The facts of catalogue object ``name`` (its ``asset.json``): mass, extents, hulls, class, source."""
    return read_info(entry(name).folder)


_INFO: dict[Path, tuple[tuple[int, int], AssetInfo]] = {}


def class_of(name: str) -> str:
    """The object's class: its COCO category name."""
    return info(name).cls


def read_info(folder: Path) -> AssetInfo:
    """The facts of any asset folder (``<folder>/asset.json``), read again only when the file changes."""
    folder = Path(folder)
    record = folder / "asset.json"
    stamp = _file_stamp(record)
    if stamp is not None and (kept := _INFO.get(record)) is not None and kept[0] == stamp:
        return kept[1]
    found = _read_info(folder)
    if stamp is not None:
        _INFO[record] = (stamp, found)
    return found


def _read_info(folder: Path) -> AssetInfo:
    from graspkit.files import read_json

    d = read_json(folder / "asset.json", "asset record")
    try:
        return AssetInfo(
            name=d["name"],
            category_id=d.get("category_id", 0),
            mass=d["mass_kg"],
            extents=tuple(d["extents_m"]),
            volume=d["volume_m3"],
            hull_count=d["hull_count"],
            hull_volume_ratio=d["hull_volume_ratio"],
            hull_volume_ratio_max=d["hull_volume_ratio_max"],
            folder=folder,
            source=d.get("source", ""),
            license=d.get("license", ""),
            cls=d.get("class", d["name"]),
        )
    except (KeyError, TypeError) as exc:
        raise UserError(f"{folder / 'asset.json'} lacks {exc}; is {folder} an asset folder?") from None


def watertight_mesh(name: str) -> trimesh.Trimesh:
    """The watertight reference mesh (object frame, metres) used for mass, grasps and reconstruction."""
    import trimesh

    e = entry(name)
    return trimesh.load_mesh(e.folder / "meshes" / f"{e.body}_watertight.obj", process=False)


def listing() -> list[dict]:
    """One row per catalogue object: name, root, class, mass, extents, hull count, source, licence."""
    rows = []
    for n, e in _named(catalogue()):
        i = read_info(e.folder)
        rows.append(
            {
                "name": n,
                "root": str(e.root),
                "class": i.cls,
                "mass_kg": round(i.mass, 4),
                "extents_mm": [round(1000 * v, 1) for v in i.extents],
                "hulls": i.hull_count,
                "source": i.source,
                "license": i.license or _licence(e.folder),
            }
        )
    return rows


def _licence(folder: Path) -> str:
    f = folder / "LICENSE"
    text = f.read_text(encoding="utf-8", errors="replace").strip() if f.is_file() else ""
    return "CC0-1.0" if "CC0" in text else (text.splitlines()[0][:40] if text else "unknown")


def record(names_: Iterable[str]) -> dict[str, dict]:
    """Provenance of the objects ``names_`` from outside the shipped root: folder, class, asset.json sha256
    (the shipped ones are fixed by the graspkit version)."""
    import hashlib

    out = {}
    for n in dict.fromkeys(names_):
        e = entry(n)
        if e.root != ROOT:
            sha = hashlib.sha256((e.folder / "asset.json").read_bytes()).hexdigest()
            out[n] = {"folder": str(e.folder), "class": class_of(n), "asset_json_sha256": sha}
    return out

"""Grasp datasets as files: our generated splits, the Cornell and the Jacquard datasets, and the
GR-ConvNet training targets.

Sources (each a list of ``GraspFile``: RGB path, depth path, rectangle file, object key):

- ``generated_split(DIR/<split>)``: a ``scenegen dataset`` split, through its Cornell layout
  (``cornell/NN/pcdXXXX{r.png,d.tiff,cpos.txt}``); ``depth="noisy"`` takes the sensor-model depth of the
  same scene instead (``images/<scene>_depth_noisy.tiff``, through ``split.json``);
- ``cornell(ROOT)``: the Cornell grasping dataset as GG-CNN / GR-ConvNet use it (``pcdXXXXr.png``,
  ``pcdXXXXd.tiff`` made from the point clouds, ``pcdXXXXcpos.txt``) anywhere under ROOT; the object key
  is the file's folder + number unless an object map is given;
- ``jacquard(ROOT)``: ``<object>/<k>_<object>_{RGB.png,perfect_depth.tiff,grasps.txt}``; the object key is
  the folder.

``split_files(files, val_fraction, by="image"|"object", seed)`` splits a source by image or by object.

``GraspDataset`` crops ``crop`` x ``crop`` pixels at ``scale`` of the image (our 640x480 scenes at 0.5:
the network sees 320x240 frames), with GR-ConvNet's augmentation when training (rotation by a multiple
of 90 degrees, zoom 0.5-1.0, a random shift of the crop centre), and draws the target maps as GG-CNN
does: each positive rectangle's middle third along its closing direction is filled with quality 1,
cos 2theta, sin 2theta and opening / WIDTH_SCALE. Inputs: depth minus its mean (clipped to +-1 m; no
reading = the mean) then RGB / 255 minus its mean, (4, crop, crop) float32.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from graspkit.errors import UserError
from graspkit.files import check_input_dir, imread, read_json
from graspkit.formats.grasp import GraspRect, read_cornell, read_jacquard
from perception.grasp_net import WIDTH_SCALE
from perception.runs import split_folders


@dataclass(frozen=True)
class GraspFile:
    rgb: Path
    depth: Path
    rects: Path
    kind: str  # "cornell" or "jacquard": the rectangle file's format
    key: str  # object (or scene) key, for splits by object

    def load(self) -> tuple[np.ndarray, np.ndarray, list[GraspRect]]:
        """(RGB (H, W, 3) uint8, depth (H, W) float32 metres, the positive grasp rectangles in pixels)."""
        rgb = imread(self.rgb, cv2.IMREAD_COLOR)
        depth = imread(self.depth, cv2.IMREAD_UNCHANGED, "depth image")
        rects = read_cornell(self.rects) if self.kind == "cornell" else read_jacquard(self.rects)
        depth = depth_in_metres(depth, self.depth)
        if depth.shape != rgb.shape[:2]:
            raise UserError(
                f"the depth image {self.depth} is {depth.shape[1]}x{depth.shape[0]}, its RGB {self.rgb} "
                f"{rgb.shape[1]}x{rgb.shape[0]}: they must be the same view; regenerate them"
            )
        return cv2.cvtColor(rgb, cv2.COLOR_BGR2RGB), depth, rects


def check_rectangles(files: list[GraspFile], what: str, use: str) -> None:
    """A one-line error where no item of ``files`` has a positive grasp rectangle: training would fit empty maps
    and an evaluation score 0 of 0 images, both with exit 0. ``what`` names the items, ``use`` what they are for."""
    if not files:
        raise UserError(f"{what} holds no images, nothing to {use}; give a split with grasp labels")
    for f in files:
        if read_cornell(f.rects) if f.kind == "cornell" else read_jacquard(f.rects):
            return
    example = f"{f.rects.parent.name}/{f.rects.name}"
    raise UserError(
        f"{what}: none of its {len(files)} images has a positive grasp rectangle (its rectangle files, e.g. "
        f"{example}, are all empty), nothing to {use}; build scenes of objects the gripper can grasp (scenegen "
        "warns when an object gets none) or use another split"
    )


def depth_in_metres(depth: np.ndarray, path: Path) -> np.ndarray:
    """(H, W) float32 metres of a depth image as read: float (metres, as Cornell's and Jacquard's tools
    write it) or uint16 millimetres (a depth camera's PNG); one-line errors for what is not a depth image."""
    if depth.ndim == 3 and depth.shape[2] == 1:
        depth = depth[..., 0]
    if depth.ndim != 2:
        raise UserError(
            f"the depth image {path} has {depth.shape[2]} channels; a depth image has one (float32 metres, "
            "or uint16 millimetres)"
        )
    if depth.dtype == np.uint16:
        return depth.astype(np.float32) / 1000.0
    if depth.dtype.kind != "f":
        raise UserError(
            f"the depth image {path} holds {depth.dtype} values; a depth image holds float32 metres (or uint16 "
            "millimetres)"
        )
    depth = depth.astype(np.float32)
    seen = depth[np.isfinite(depth) & (depth > 0)]
    if seen.size and float(np.median(seen)) > 20.0:
        raise UserError(
            f"the depth image {path} reads {float(np.median(seen)):.4g} at its median: depth here is in metres "
            "(is it in millimetres?); convert it"
        )
    return depth


def generated_split(split_dir: Path, depth: str = "perfect") -> list[GraspFile]:
    """The grasp items of a scenegen split folder (its ``cornell/`` layout); ``depth`` "noisy" takes each scene's sensor-model depth instead of the perfect one."""
    split_dir = check_input_dir(Path(split_dir), "--data", "split")
    files = sorted(split_dir.glob("cornell/*/pcd*cpos.txt"))
    if not files:
        found = ", ".join(str(p) for p in split_folders(split_dir))  # a dataset's root given for a split
        where = f" (here: {found})" if found else ""
        if not found and next(split_dir.rglob("pcd*cpos.txt"), None) is not None:
            where = " (this looks like a Cornell folder: pass --source cornell)"
        elif not found and next(split_dir.rglob("*_grasps.txt"), None) is not None:
            where = " (this looks like a Jacquard folder: pass --source jacquard)"
        raise UserError(f"{split_dir} has no cornell/NN/pcd*cpos.txt: give a split folder of a scenegen dataset{where}")
    names = {}
    if depth == "noisy":
        names = read_json(split_dir / "split.json", "split record").get("cornell")
        if not isinstance(names, dict):
            raise UserError(f"{split_dir / 'split.json'} has no 'cornell' map; regenerate the split")
    out = []
    for f in files:
        stem = f.name[: -len("cpos.txt")]
        d = f.with_name(stem + "d.tiff")
        if depth == "noisy":
            if stem not in names:
                raise UserError(f"{split_dir / 'split.json'} does not name {f}; regenerate the split")
            d = split_dir / "images" / f"{names[stem]}_depth_noisy.tiff"
        out.append(GraspFile(f.with_name(stem + "r.png"), d, f, "cornell", names.get(stem, stem)))
    return out


def cornell(root: Path, object_map: dict[str, str] | None = None) -> list[GraspFile]:
    """The items of the Cornell grasping dataset under ``root`` (``pcdNNNNcpos.txt`` with its RGB and depth); ``object_map``: image -> object, for splits by object."""
    files = sorted(Path(root).rglob("pcd*cpos.txt"))
    if not files:
        raise UserError(f"no pcd*cpos.txt under {root}: is it the Cornell grasping dataset?")
    out = []
    for f in files:
        stem = f.name[: -len("cpos.txt")]
        d = f.with_name(stem + "d.tiff")
        if not d.exists():
            raise UserError(
                f"{d} is missing: make the depth images from the point clouds first (GG-CNN's generate_cornell_depth)"
            )
        key = (object_map or {}).get(stem[3:7], f"{f.parent.name}/{stem}")
        out.append(GraspFile(f.with_name(stem + "r.png"), d, f, "cornell", key))
    return out


def jacquard(root: Path) -> list[GraspFile]:
    """The items of the Jacquard dataset under ``root`` (``*_grasps.txt`` with its RGB and perfect depth; the object is the folder)."""
    files = sorted(Path(root).rglob("*_grasps.txt"))
    if not files:
        raise UserError(f"no *_grasps.txt under {root}: is it the Jacquard dataset?")
    out = []
    for f in files:
        stem = f.name[: -len("grasps.txt")]
        out.append(
            GraspFile(
                f.with_name(stem + "RGB.png"), f.with_name(stem + "perfect_depth.tiff"), f, "jacquard", f.parent.name
            )
        )
    return out


def split_files(files: list[GraspFile], val_fraction: float, by: str = "image", seed: int = 0) -> tuple[list, list]:
    """(train, val) by image or by object key (no object in both), from a seeded permutation."""
    if by not in ("image", "object"):
        raise UserError(f"split by image or object, not {by!r}")
    keys = sorted({f.key for f in files}) if by == "object" else [str(f.rects) for f in files]
    perm = np.random.default_rng(seed).permutation(len(keys))
    n_val = max(1, round(val_fraction * len(keys)))
    val_keys = {keys[i] for i in perm[:n_val]}
    pick = (lambda f: f.key) if by == "object" else (lambda f: str(f.rects))
    return [f for f in files if pick(f) not in val_keys], [f for f in files if pick(f) in val_keys]


def draw_targets(rects: list[GraspRect], shape: tuple[int, int]) -> np.ndarray:
    """(4, H, W) float32: quality, cos 2theta, sin 2theta, opening / WIDTH_SCALE (GG-CNN's compact fill)."""
    out = np.zeros((4, *shape), np.float32)
    for r in rects:
        compact = GraspRect(r.x, r.y, r.angle, r.opening / 3, r.jaw)
        mask = np.zeros(shape, np.uint8)
        cv2.fillPoly(mask, [np.round(compact.corners()).astype(np.int32)], 1)
        m = mask.astype(bool)
        out[0][m] = 1.0
        out[1][m] = np.cos(2 * r.angle)
        out[2][m] = np.sin(2 * r.angle)
        out[3][m] = min(r.opening / WIDTH_SCALE, 1.0)
    return out


def normalise_input(rgb: np.ndarray, depth: np.ndarray, channels: str = "rgbd") -> np.ndarray:
    """(C, H, W) float32 network input from (H, W, 3) uint8 RGB and (H, W) depth in metres (0 = none)."""
    parts = []
    if channels in ("rgbd", "depth"):
        valid = depth > 0
        d = depth.astype(np.float32).copy()
        mean = float(d[valid].mean()) if valid.any() else 0.0
        d[~valid] = mean
        parts.append(np.clip(d - mean, -1.0, 1.0)[None])
    if channels in ("rgbd", "rgb"):
        x = rgb.astype(np.float32) / 255.0
        parts.append((x - x.mean()).transpose(2, 0, 1))
    return np.concatenate(parts, axis=0)


class GraspDataset:
    """torch-style dataset of (input (C, crop, crop), target (4, crop, crop), rects in crop pixels)."""

    def __init__(
        self,
        files: list[GraspFile],
        crop: int = 224,
        scale: float = 0.5,
        augment: bool = False,
        seed: int = 0,
        channels: str = "rgbd",
        cache: bool = True,
    ):
        if not files:
            raise UserError("no grasp images to read")
        self.files, self.crop, self.scale, self.augment, self.seed, self.channels = (
            files,
            crop,
            scale,
            augment,
            seed,
            channels,
        )
        self.epoch = 0
        self._cache: dict[int, tuple] = {} if cache else None

    def __len__(self) -> int:
        return len(self.files)

    def _load(self, i: int):
        if self._cache is not None and i in self._cache:
            return self._cache[i]
        item = self.files[i].load()
        if self._cache is not None:
            self._cache[i] = item
        return item

    def transform(self, i: int) -> np.ndarray:
        """(2, 3) affine from image pixels to crop pixels for item ``i`` (seeded by seed, epoch, i)."""
        rgb, _depth, rects = self._load(i)
        h, w = rgb.shape[:2]
        rng = np.random.default_rng([self.seed, self.epoch, i])
        centre = np.mean([[r.x, r.y] for r in rects], axis=0) if rects else np.array([w / 2, h / 2])
        s = self.scale
        rot = 0.0
        if self.augment:
            centre = centre + rng.uniform(-1, 1, 2) * self.crop / (4 * s)
            rot = float(rng.choice([0.0, 90.0, 180.0, 270.0]))
            s = s / rng.uniform(0.5, 1.0) if rng.uniform() < 0.5 else s
        half = self.crop / (2 * s)
        centre = np.clip(centre, [min(half, w / 2), min(half, h / 2)], [max(w - half, w / 2), max(h - half, h / 2)])
        m = cv2.getRotationMatrix2D((float(centre[0]), float(centre[1])), rot, s)
        m[:, 2] += np.array([self.crop / 2, self.crop / 2]) - centre
        return m

    def __getitem__(self, i: int):
        rgb, depth, rects = self._load(i)
        m = self.transform(i)
        size = (self.crop, self.crop)
        rgb_c = cv2.warpAffine(rgb, m, size, flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REFLECT)
        depth_c = cv2.warpAffine(depth, m, size, flags=cv2.INTER_NEAREST, borderMode=cv2.BORDER_REFLECT)
        out_rects = []
        for r in rects:
            c = r.corners()
            c2 = c @ m[:, :2].T + m[:, 2]
            g = GraspRect.from_corners(c2)
            if 0 <= g.x < self.crop and 0 <= g.y < self.crop:
                out_rects.append(g)
        x = normalise_input(rgb_c, depth_c, self.channels)
        return x, draw_targets(out_rects, size), out_rects

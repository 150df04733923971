"""Write: a scene's files, including the Cornell and Jacquard grasp layouts.

Cornell (as GG-CNN / GR-ConvNet read it): ``cornell/NN/pcdNNKKr.png`` (640x480 RGB),
``pcdNNKKd.tiff`` (float32 depth, metres), ``pcdNNKKcpos.txt`` / ``cneg.txt`` (four ``x y`` corner
lines a rectangle). Jacquard: ``jacquard/<id>/<k>_<id>_RGB.png``, ``_perfect_depth.tiff`` (float32,
metres), ``_stereo_depth.tiff`` (the sensor model's depth), ``_mask.png`` and ``_grasps.txt`` (``x;y;theta;w;h``), at Jacquard's 1024x1024: the centred
square crop of our image, scaled, with the rectangles mapped the same way.
"""

from __future__ import annotations

import os
import re
import shutil
from pathlib import Path

import cv2
import mujoco
import numpy as np

from graspkit.files import imencode, imwrite, write_encoded
from graspkit.formats.grasp import GraspRect, cornell_text, jacquard_text

CORNELL_SIZE = (640, 480)
JACQUARD_SIZE = 1024


# Uncompressed, as the Cornell and Jacquard tools write depth: tifffile and imageio read it without the
# optional imagecodecs package (GR-ConvNet's pinned loaders failed on every LZW-compressed file).
TIFF_UNCOMPRESSED = [cv2.IMWRITE_TIFF_COMPRESSION, 1]


def tiff_bytes(image: np.ndarray) -> bytes:
    """A single-channel float32 TIFF, uncompressed, as bytes."""
    return imencode(".tiff", image.astype(np.float32), TIFF_UNCOMPRESSED)


def rgb_png(rgb: np.ndarray) -> bytes:
    """(H, W, 3) uint8 RGB as the bytes of an 8-bit PNG."""
    return imencode(".png", cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))


def write_tiff(path: Path, image: np.ndarray) -> None:
    """Single-channel float32 TIFF, uncompressed (checked write)."""
    write_encoded(path, tiff_bytes(image))


def write_rgb(path: Path, rgb: np.ndarray) -> None:
    """(H, W, 3) uint8 RGB -> an 8-bit PNG (checked write)."""
    write_encoded(path, rgb_png(rgb))


def write_mask(path: Path, mask: np.ndarray) -> None:
    """uint16 PNG: 0 = background, else the instance id."""
    imwrite(path, mask.astype(np.uint16))


def write_depth(folder: Path, depth: np.ndarray, stem: str = "depth", tiff: bytes | None = None) -> None:
    """``<stem>.tiff`` (float32 metres; ``tiff``: its bytes, when already encoded) and ``<stem>.png``
    (uint16 millimetres, 0 = no reading)."""
    write_encoded(folder / f"{stem}.tiff", tiff_bytes(depth) if tiff is None else tiff)
    mm = np.clip(np.round(depth * 1000.0), 0, 65535).astype(np.uint16)
    imwrite(folder / f"{stem}.png", mm)


# A body attached to a settled frame gets its pose relative to that frame: identity, or identity up to 1e-17
# from vector code numpy picks per CPU, which MuJoCo then prints as quat="1 0 0 0" (one CPU) or leaves out (another).
_BODY_TAG = re.compile(r"<body\b[^>]*>")


def identity_poses_dropped(xml: str) -> str:
    """MJCF text with ``pos="0 0 0"`` and ``quat="1 0 0 0"`` left out of ``<body>`` tags (MuJoCo's defaults:
    the same model), so scene.xml is the same bytes on every CPU."""
    return _BODY_TAG.sub(lambda m: m.group(0).replace(' quat="1 0 0 0"', "").replace(' pos="0 0 0"', ""), xml)


def write_scene_xml(spec: mujoco.MjSpec, folder: Path, meshes: Path | None = None) -> None:
    """``scene.xml`` loadable on its own: the meshes and textures it uses are copied to ``meshes``
    (default ``folder/meshes``; a dataset shares one folder between its scenes) and referenced relatively."""
    xml = identity_poses_dropped(spec.to_xml())
    meshes = folder / "meshes" if meshes is None else meshes
    meshes.mkdir(exist_ok=True)
    rel = Path(os.path.relpath(meshes, folder)).as_posix()
    files = sorted({m.file for m in spec.meshes} | {t.file for t in spec.textures if t.file})
    for f in sorted(files, key=len, reverse=True):  # longest first: no path is a prefix of a later one
        src = Path(f)
        if not (meshes / src.name).exists():
            shutil.copyfile(src, meshes / src.name)
        xml = xml.replace(f'file="{f}"', f'file="{rel}/{src.name}"')
    (folder / "scene.xml").write_text(xml)


def write_cornell(
    folder: Path,
    index: int,
    rgb: np.ndarray,
    depth: np.ndarray,
    pos: list[GraspRect],
    neg: list[GraspRect],
    encoded: tuple[bytes, bytes] | None = None,
) -> str:
    """Cornell files of image ``index`` (100..999: folder NN = index // 100). Returns the file stem.

    ``encoded``: (PNG, TIFF) bytes of ``rgb`` and ``depth`` when the scene's own files already hold them."""
    if (rgb.shape[1], rgb.shape[0]) != CORNELL_SIZE:
        raise ValueError(f"Cornell images are {CORNELL_SIZE[0]}x{CORNELL_SIZE[1]}")
    sub = folder / f"{index // 100:02d}"
    sub.mkdir(parents=True, exist_ok=True)
    stem = f"pcd{index:04d}"
    png, tiff = (rgb_png(rgb), tiff_bytes(depth)) if encoded is None else encoded
    write_encoded(sub / f"{stem}r.png", png)
    write_encoded(sub / f"{stem}d.tiff", tiff)
    (sub / f"{stem}cpos.txt").write_text(cornell_text(pos))
    (sub / f"{stem}cneg.txt").write_text(cornell_text(neg))
    return f"{sub.name}/{stem}"


def jacquard_transform(width: int, height: int) -> tuple[float, float, float]:
    """(x0, y0, scale): Jacquard pixel = (our pixel - (x0, y0)) * scale, for the centred square crop."""
    side = min(width, height)
    return (width - side) / 2, (height - side) / 2, JACQUARD_SIZE / side


def write_jacquard(
    folder: Path,
    scene_id: str,
    index: int,
    rgb: np.ndarray,
    depth: np.ndarray,
    mask: np.ndarray,
    rects: list[GraspRect],
    stereo_depth: np.ndarray | None = None,
) -> str:
    """Jacquard files of one image; rectangles whose centre leaves the crop are dropped."""
    h, w = depth.shape
    x0, y0, s = jacquard_transform(w, h)
    side = min(w, h)
    xi, yi = int(x0), int(y0)
    size = (JACQUARD_SIZE, JACQUARD_SIZE)
    sub = folder / scene_id
    sub.mkdir(parents=True, exist_ok=True)
    stem = f"{index}_{scene_id}"
    crop = (slice(yi, yi + side), slice(xi, xi + side))
    write_rgb(sub / f"{stem}_RGB.png", cv2.resize(rgb[crop], size, interpolation=cv2.INTER_LINEAR))
    write_tiff(sub / f"{stem}_perfect_depth.tiff", cv2.resize(depth[crop], size, interpolation=cv2.INTER_NEAREST))
    imwrite(
        sub / f"{stem}_mask.png",
        cv2.resize((mask[crop] > 0).astype(np.uint8) * 255, size, interpolation=cv2.INTER_NEAREST),
    )
    # Pixel centres: our x maps to (x - x0 + 0.5) * s - 0.5 in the scaled crop.
    mapped = [
        GraspRect((r.x - x0 + 0.5) * s - 0.5, (r.y - y0 + 0.5) * s - 0.5, r.angle, r.opening * s, r.jaw * s)
        for r in rects
    ]
    mapped = [r for r in mapped if 0 <= r.x <= JACQUARD_SIZE - 1 and 0 <= r.y <= JACQUARD_SIZE - 1]
    (sub / f"{stem}_grasps.txt").write_text(jacquard_text(mapped))
    if stereo_depth is not None:  # Jacquard's realistic depth: here the sensor model's
        write_tiff(
            sub / f"{stem}_stereo_depth.tiff", cv2.resize(stereo_depth[crop], size, interpolation=cv2.INTER_NEAREST)
        )
    return f"{scene_id}/{stem}"

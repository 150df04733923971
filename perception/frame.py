"""One RGB-D frame -> the grasp of a named object (DG-BCM), as files: ``perception grasp``.

The frame is read from files as cameras and datasets write them: RGB as PNG / JPEG, depth as a float TIFF
or ``.npy`` in metres or a 16-bit PNG in millimetres (scenegen's, Cornell's and most RGB-D cameras'; any other
unit with ``depth_scale``). Both networks run on it (the shipped ones unless weights are given), and
:func:`perception.dgbcm.match` picks the best grasp whose centre lies in a detection of the target class.
With the camera's intrinsics the grasp is also given in the camera frame (OpenCV: x right, y down, z
forward): the rectangle's centre back-projected at the near surface under it (the 10th percentile of the
depth readings inside it, as ``grasp_eval.grasp_pose`` takes it), its closing axis and its opening in metres.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from pathlib import Path

import cv2
import numpy as np

from graspkit.errors import UserError
from graspkit.files import check_input_file, imread, read_json

RULES = ("box", "mask")
#: depth file suffixes and what they hold
DEPTH_FORMATS = ".tif/.tiff (float metres or 16-bit), .png (16-bit), .npy (float metres)"


@dataclass(frozen=True)
class FrameGraspConfig:
    """What :func:`grasp_frame` does with a frame. ``depth_scale``: metres per unit of the depth file (None:
    1 for float files, 0.001 for integer ones); ``intrinsics``: (fx, fy, cx, cy) in pixels, or None."""

    target: str
    rule: str = "box"
    detector_weights: str | None = None
    grasp_weights: str | None = None
    depth_scale: float | None = None
    intrinsics: tuple[float, float, float, float] | None = None
    min_score: float = 0.3
    candidates: int = 60
    threads: int = 2

    def __post_init__(self) -> None:
        if not self.target:
            raise UserError("--target needs the class to grasp, e.g. --target cola")
        if self.rule not in RULES:
            raise UserError(f"--rule must be box (the paper's) or mask, got {self.rule!r}")
        if not 0.0 <= self.min_score <= 1.0:
            raise UserError(f"--min-score must be 0 to 1, got {self.min_score}")
        if self.depth_scale is not None and not (math.isfinite(self.depth_scale) and self.depth_scale > 0):
            raise UserError(f"--depth-scale must be a positive number of metres a unit, got {self.depth_scale}")
        if self.intrinsics is not None:
            fx, fy = self.intrinsics[:2]
            if not all(math.isfinite(v) for v in self.intrinsics) or fx <= 0 or fy <= 0:
                raise UserError(f"the intrinsics need fx, fy > 0 and finite cx, cy, got {self.intrinsics}")
        if self.candidates < 1 or self.threads < 1:
            raise UserError(f"--candidates and --threads must be >= 1, got {self.candidates} and {self.threads}")


def read_rgb(path: Path) -> np.ndarray:
    """(H, W, 3) uint8 RGB of an image file (a grey image is repeated to three channels, alpha dropped)."""
    check_input_file(path, "--rgb", "image")
    bgr = imread(path, cv2.IMREAD_COLOR, "RGB image", "is missing", "is not a readable image (corrupt or not PNG/JPEG)")
    return np.ascontiguousarray(bgr[:, :, ::-1])


def read_depth(path: Path, scale: float | None = None) -> tuple[np.ndarray, float]:
    """(depth (H, W) float32 metres with 0 where nothing was seen, the metres-a-unit scale used)."""
    path = check_input_file(path, "--depth", "depth image")
    if path.suffix.lower() == ".npy":
        try:
            raw = np.load(path, allow_pickle=False)
        except (ValueError, OSError) as exc:
            raise UserError(f"the depth image {path} is not a readable .npy array ({exc})") from None
    elif path.suffix.lower() in (".tif", ".tiff", ".png", ".exr"):
        raw = imread(path, cv2.IMREAD_UNCHANGED, "depth image", "is missing", "is not a readable image (corrupt?)")
    else:
        raise UserError(f"the depth image {path} is not one of {DEPTH_FORMATS}; convert it to one of them")
    if raw.ndim == 3 and raw.shape[2] == 1:
        raw = raw[:, :, 0]
    if raw.ndim != 2:
        raise UserError(
            f"the depth image {path} has shape {raw.shape}: a depth image has one channel (is it the RGB image?)"
        )
    if raw.dtype.kind not in "fiu" or raw.dtype == np.uint8:
        raise UserError(
            f"the depth image {path} is {raw.dtype}: depth needs 16-bit integers (millimetres) or floats (metres); "
            "an 8-bit image is a picture of depth, not depth"
        )
    if scale is None:
        scale = 1.0 if raw.dtype.kind == "f" else 0.001
    depth = raw.astype(np.float64) * scale
    depth[~np.isfinite(depth) | (depth < 0)] = 0.0
    return depth.astype(np.float32), scale


def read_intrinsics(path: Path) -> tuple[float, float, float, float]:
    """(fx, fy, cx, cy) of a camera JSON: scenegen's camera.json (``K``, 3x3) or ``{"fx", "fy", "cx", "cy"}``."""
    cam = read_json(check_input_file(path, "--camera", "camera JSON"), "camera JSON")
    try:
        if isinstance(cam, dict) and "K" in cam:
            k = np.asarray(cam["K"], dtype=float)
            if k.shape != (3, 3):
                raise ValueError
            return float(k[0, 0]), float(k[1, 1]), float(k[0, 2]), float(k[1, 2])
        return tuple(float(cam[key]) for key in ("fx", "fy", "cx", "cy"))  # type: ignore[return-value]
    except (KeyError, TypeError, ValueError):
        raise UserError(
            f"the camera JSON {path} holds neither K (3x3) nor fx, fy, cx, cy; give scenegen's camera.json "
            'or {"fx": ..., "fy": ..., "cx": ..., "cy": ...} in pixels'
        ) from None


def camera_frame_grasp(rect, depth: np.ndarray, intrinsics: tuple[float, float, float, float]) -> dict | None:
    """The grasp in the camera frame: ``point_m`` (the rectangle's centre at the near surface under it),
    ``closing_axis`` and ``approach_axis`` (unit vectors) and ``width_m`` (the opening at that depth); None
    where no depth reading lies inside the rectangle."""
    fx, fy, cx, cy = intrinsics
    h, w = depth.shape
    poly = np.round(rect.corners()).astype(np.int32)
    inside = np.zeros((h, w), np.uint8)
    cv2.fillConvexPoly(inside, poly, 1)
    seen = depth[(inside > 0) & (depth > 0)]
    if seen.size == 0:
        return None
    z = float(np.percentile(seen, 10))
    c, s = math.cos(rect.angle), math.sin(rect.angle)
    axis = np.array([c / fx, s / fy, 0.0])
    return {
        "point_m": [round((rect.x - cx) * z / fx, 6), round((rect.y - cy) * z / fy, 6), round(z, 6)],
        "closing_axis": [round(v, 6) for v in axis / np.linalg.norm(axis)],
        "approach_axis": [0.0, 0.0, 1.0],
        "width_m": round(rect.opening * z * float(np.linalg.norm(axis)), 6),
        "depth_readings": int(seen.size),
    }


def grasp_frame(cfg: FrameGraspConfig, rgb_path: Path, depth_path: Path, out: Path, overwrite: bool = False) -> dict:
    """DG-BCM on the frame (``rgb_path``, ``depth_path``): writes ``out``/grasp.json and ``out``/overlay.png
    (the detections, the target's candidates thin and the chosen grasp thick) and returns grasp.json's
    content. Every input is checked before the networks load; ``out`` is complete or absent."""
    from graspkit.files import check_output_dir, imwrite
    from graspkit.provenance import atomic_output_dir, provenance, write_json
    from perception.dgbcm import DGBCM, by_label, solov2_detector
    from perception.inference import check_depth, check_rgb, load_detector, load_grasp_net, weights_or_shipped
    from perception.overlay import draw_detections

    check_output_dir(out, overwrite=overwrite)
    rgb = read_rgb(Path(rgb_path))
    depth, scale = read_depth(Path(depth_path), cfg.depth_scale)
    check_rgb(rgb)
    if depth.shape != rgb.shape[:2]:
        raise UserError(
            f"the depth image is {depth.shape[1]}x{depth.shape[0]} and the RGB image {rgb.shape[1]}x{rgb.shape[0]}: "
            "give both of one frame, the depth registered to the colour camera"
        )
    try:
        check_depth(depth, rgb)
    except UserError as exc:
        hint = "" if cfg.depth_scale is not None else " (or give its unit with --depth-scale METRES_PER_UNIT)"
        raise UserError(f"{depth_path}: {exc}{hint}") from None
    detector_file = weights_or_shipped(cfg.detector_weights, "detector", "--detector-weights")
    grasp_file = weights_or_shipped(cfg.grasp_weights, "grasp", "--grasp-weights")
    detector = load_detector(detector_file, "--detector-weights")
    classes = tuple(detector.cfg.class_names)
    if cfg.target not in classes:
        raise UserError(
            f"the detector ({detector_file}) knows {', '.join(classes)}, not {cfg.target!r}: name one of those, or "
            f"train a detector that knows it (`perception train-detector --init {detector_file}`) and pass "
            "--detector-weights"
        )
    dgbcm = DGBCM(
        solov2_detector(detector, cfg.min_score),
        load_grasp_net(grasp_file, "--grasp-weights"),
        rule=cfg.rule,
        candidates=cfg.candidates,
        threads=cfg.threads,
    )
    info: dict = {}
    m = dgbcm.plan(rgb, depth, cfg.target, info=info)
    found = info.pop("detection_objects")
    candidates = info.pop("grasp_objects")
    result: dict = {
        "target": cfg.target,
        "found": m.found,
        "cause": m.cause,
        "grasp": None,
        "detections": [
            {"label": d.label, "score": round(d.score, 4), "box": [round(v, 1) for v in d.box]} for d in found
        ],
        "candidates": info["candidates"],
        "seconds": {"detector": info["detect_s"], "grasp_network": info["grasp_net_s"]},
        "inputs": {
            "rgb": str(rgb_path),
            "depth": str(depth_path),
            "depth_scale_m": scale,
            "size": list(depth.shape[::-1]),
        },
        "config": asdict(cfg),
        "frame": "pixels (x, y), top-left pixel centre at (0, 0); angle: closing direction from +x towards +y, "
        "radians in [-pi/2, pi/2); camera frame: OpenCV (x right, y down, z forward), metres",
        "provenance": provenance({"detector": detector_file, "grasp": grasp_file}, ("torch",)),
    }
    if m.found:
        r = m.grasp
        result["grasp"] = {
            "x": round(r.x, 2),
            "y": round(r.y, 2),
            "angle_rad": round(r.angle, 5),
            "opening_px": round(r.opening, 2),
            "jaw_px": round(r.jaw, 2),
            "quality": round(float(m.quality), 4),
            "detection": {"label": m.detection.label, "score": round(m.detection.score, 4)},
            "camera_frame": None if cfg.intrinsics is None else camera_frame_grasp(r, depth, cfg.intrinsics),
        }
    targets = by_label(found).get(cfg.target, [])
    in_target = [g for g, _ in candidates if any(d.contains(g.x, g.y, cfg.rule) for d in targets)]
    picture = draw_detections(rgb, found, in_target, m.grasp)
    with atomic_output_dir(out, overwrite=overwrite) as tmp:
        write_json(tmp / "grasp.json", result)
        imwrite(tmp / "overlay.png", cv2.cvtColor(picture, cv2.COLOR_RGB2BGR))
    return result

"""Dense surface on the CPU: rectified neighbour pairs -> OpenCV StereoSGBM depth -> Open3D TSDF fusion.

pycolmap's wheels have no CUDA, so no PatchMatch stereo. For each registered view the neighbour with
the most suitable baseline is paired with it; the pair is rectified (``cv2.stereoRectify``), SGBM
gives a disparity, and the depth in the rectified first camera is fused into a TSDF. Only what stands
above the board (z > ``min_height`` and within ``radius`` of the board centre) is fused: the object.

Poses: world_from_camera (4, 4), OpenCV camera frame, metres, board on z = 0 (see ``reconstruct.sfm``).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import cv2
import numpy as np

from reconstruct.photos import read_photo

if TYPE_CHECKING:
    import trimesh


@dataclass(frozen=True)
class DenseConfig:
    voxel: float = 0.0015  # metres
    sdf_trunc: float = 0.006  # metres
    baseline: tuple[float, float] = (0.05, 0.30)  # metres; pairs outside this range are not used
    max_axis_angle_deg: float = 40.0
    min_height: float = 0.002  # metres above the board
    radius: float = 0.14  # metres around the board centre
    focus_height: float = 0.06  # metres: centre of the object region above the board
    block: int = 5  # SGBM block size
    max_depth: float = 1.0
    edge_jump: float = 0.02  # metres of depth change (Sobel) that marks a depth edge
    edge_dilate: int = 5  # pixels removed around depth edges
    uniqueness: int = 10
    # Multi-view agreement (as COLMAP's fusion checks it): an object pixel's depth is dropped where another
    # depth map holds a depth at its point's projection and fewer than this many maps hold one within
    # ``agree_tol`` (a fraction of the depth) of it. A repeating pattern (stripes) lets SGBM match one period
    # off, in one pair and not in others. A depth no other map can check (plain paint leaves holes) is kept.
    # 0: keep every depth.
    agree_maps: int = 0
    agree_tol: float = 0.01
    # With agree_maps: a depth no other map can check is kept (True) or dropped (False: every depth must be
    # confirmed by agree_maps others, as in COLMAP's fusion).
    keep_unchecked: bool = True
    # Local contrast normalisation of both rectified images before SGBM (Gaussian window sigma, px; 0: off):
    # (g - local mean) / (local std + ``contrast_floor``), which is blind to a gain or offset between the two
    # photos (a phone's exposure and white balance change from photo to photo).
    contrast_sigma: float = 0.0
    contrast_floor: float = 4.0  # grey levels: keeps plain paint and noise from being stretched into texture
    # Match the pair's gain on the points SGBM matched (the same surface in both photos), then match again, where
    # the two differ by more than 3% (False: one SGBM pass as measured).
    pair_gain: bool = False


def with_changes(cfg, text: str, flag: str = "--dense"):
    """``cfg`` (a config dataclass: DenseConfig, HullConfig) with the fields of ``text`` ("contrast_sigma=15,
    pair_gain=true") changed: what the benchmarks' ``--dense`` and ``--hull`` take. An unknown field or a value
    of the wrong kind is a one-line error naming ``flag``."""
    import dataclasses

    from graspkit.errors import UserError

    changes = {}
    for item in filter(None, text.split(",")):
        key, _, value = item.partition("=")
        if key not in {f.name for f in dataclasses.fields(cfg)} or not value:
            raise UserError(f"{flag} {item!r}: give FIELD=VALUE with a {type(cfg).__name__} field")
        kind = type(getattr(cfg, key))
        if kind is bool:
            if value.lower() not in ("true", "false", "1", "0"):
                raise UserError(f"{flag} {item!r}: {key} is true or false")
            changes[key] = value.lower() in ("true", "1")
        elif kind in (int, float):
            try:
                changes[key] = kind(value)
            except ValueError:
                raise UserError(f"{flag} {item!r}: {key} is a number ({kind.__name__})") from None
        else:
            raise UserError(f"{flag} {item!r}: {key} cannot be set from the command line")
    return dataclasses.replace(cfg, **changes)


def _pairs(poses: dict[str, np.ndarray], cfg: DenseConfig) -> list[tuple[str, str]]:
    """(left, right) pairs: for each view, the neighbour to its right (along its image x axis) whose
    baseline is nearest the middle of ``cfg.baseline``, with optical axes within the angle limit."""
    names = sorted(poses)
    out = []
    for a in names:
        best, best_score = None, np.inf
        for b in names:
            if a == b:
                continue
            d = poses[b][:3, 3] - poses[a][:3, 3]
            base = float(np.linalg.norm(d))
            d_cam = poses[a][:3, :3].T @ d
            cos = float(np.dot(poses[a][:3, 2], poses[b][:3, 2]))
            if (
                cfg.baseline[0] <= base <= cfg.baseline[1]
                and d_cam[0] > 0.8 * base
                and cos > np.cos(np.deg2rad(cfg.max_axis_angle_deg))
            ):
                score = abs(base - float(np.mean(cfg.baseline)))
                if score < best_score:
                    best, best_score = b, score
        if best is not None:
            out.append((a, best))
    return out


def local_contrast(gray: np.ndarray, sigma: float, floor: float) -> np.ndarray:
    """(H, W) uint8 -> uint8: each pixel's difference from its Gaussian-weighted neighbourhood mean over that
    neighbourhood's standard deviation (plus ``floor``), mapped to 128 +- 32 per unit: the same for an image
    and that image times any gain plus any offset, where the texture is well above ``floor``."""
    g = gray.astype(np.float32)
    d = g - cv2.GaussianBlur(g, (0, 0), sigma)
    sd = np.sqrt(cv2.GaussianBlur(d * d, (0, 0), sigma))
    return np.clip(128.0 + 32.0 * d / (sd + floor) + 0.5, 0, 255).astype(np.uint8)


def matched_gain(left: np.ndarray, right: np.ndarray, disp: np.ndarray, d_min: float) -> float | None:
    """The median of left / right grey level over the pixels SGBM matched (neither clipped nor dark): the gain
    that brings the right photo to the left one's exposure on the same surface; None with under 500 matches."""
    ys, xs = np.nonzero(disp > d_min)
    xr = np.round(xs - disp[ys, xs]).astype(int)
    inside = (xr >= 0) & (xr < right.shape[1])
    a = left[ys[inside], xs[inside]].astype(np.float32)
    b = right[ys[inside], xr[inside]].astype(np.float32)
    usable = (a > 20) & (a < 235) & (b > 20) & (b < 235)
    return float(np.median(a[usable] / b[usable])) if usable.sum() >= 500 else None


def pair_depth(
    img_a: np.ndarray,
    img_b: np.ndarray,
    K: np.ndarray,
    dist: np.ndarray,
    pose_a: np.ndarray,
    pose_b: np.ndarray,
    cfg: DenseConfig,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray] | None:
    """Images (H, W, 3) uint8 of cameras a and b, intrinsics K (3, 3), distortion, world_from_camera poses
    (4, 4) -> (depth (H, W) float32 metres in camera a's rectified frame, the pixels valid in it, its
    intrinsics (3, 3), its world_from_camera (4, 4)), or None where the pair cannot be rectified."""
    h, w = img_a.shape[:2]
    b_from_a = np.linalg.inv(pose_b) @ pose_a
    R, T = b_from_a[:3, :3], b_from_a[:3, 3].reshape(3, 1)  # OpenCV 5 wants T shaped (3, 1)
    R1, R2, P1, P2, _, _, _ = cv2.stereoRectify(K, dist, K, dist, (w, h), R, T, alpha=0, flags=cv2.CALIB_ZERO_DISPARITY)
    if abs(P2[1, 3]) > abs(P2[0, 3]):  # vertical rectification: SGBM needs horizontal epipolar lines
        return None
    maps_a = cv2.initUndistortRectifyMap(K, dist, R1, P1, (w, h), cv2.CV_32FC1)
    maps_b = cv2.initUndistortRectifyMap(K, dist, R2, P2, (w, h), cv2.CV_32FC1)
    ga = cv2.remap(cv2.cvtColor(img_a, cv2.COLOR_RGB2GRAY), *maps_a, cv2.INTER_LINEAR)
    gb = cv2.remap(cv2.cvtColor(img_b, cv2.COLOR_RGB2GRAY), *maps_b, cv2.INTER_LINEAR)
    ca = cv2.remap(img_a, *maps_a, cv2.INTER_LINEAR)
    if cfg.contrast_sigma > 0:
        ga, gb = (local_contrast(g, cfg.contrast_sigma, cfg.contrast_floor) for g in (ga, gb))
    f = P1[0, 0]
    baseline = abs(P2[0, 3] / P2[0, 0])
    swap = P2[0, 3] > 0  # camera b on the left of a: match the other way round
    left, right = (gb, ga) if swap else (ga, gb)
    # Disparity search range from the depth range of the object region (a sphere of cfg.radius around
    # the board centre, raised by cfg.focus_height): d = f * B / z.
    dist_c = np.linalg.norm(pose_a[:3, 3] - np.array([0.0, 0.0, cfg.focus_height]))
    z_near, z_far = max(dist_c - cfg.radius, 0.05), dist_c + cfg.radius
    d_min = int(np.floor(f * baseline / z_far / 16) * 16)
    n_disp = int(np.ceil((f * baseline / z_near - d_min) / 16) * 16)
    if n_disp < 16 or d_min + n_disp > w - 2 * cfg.block:
        return None
    sgbm = cv2.StereoSGBM_create(
        minDisparity=d_min,
        numDisparities=n_disp,
        blockSize=cfg.block,
        P1=8 * cfg.block**2,
        P2=32 * cfg.block**2,
        uniquenessRatio=cfg.uniqueness,
        speckleWindowSize=100,
        speckleRange=2,
        disp12MaxDiff=1,
        mode=cv2.STEREO_SGBM_MODE_SGBM_3WAY,
    )
    disp = sgbm.compute(left, right).astype(np.float32) / 16.0
    if swap:  # disparity was computed for b's rectified image: not usable for a directly
        return None
    matched = max(d_min, 0.5)  # the least disparity that counts as a match (SGBM marks the rest below d_min)
    if cfg.pair_gain:
        gain = matched_gain(left, right, disp, matched)
        if gain is not None and abs(gain - 1.0) > 0.03:
            right = np.clip(right.astype(np.float32) * gain + 0.5, 0, 255).astype(np.uint8)
            disp = sgbm.compute(left, right).astype(np.float32) / 16.0
    depth = np.where(disp > matched, f * baseline / np.maximum(disp, 1e-6), 0).astype(np.float32)
    # Drop depth edges: SGBM fattens foreground at discontinuities, which would smear the silhouette.
    if cfg.edge_jump > 0:
        grad = np.maximum(
            np.abs(cv2.Sobel(depth, cv2.CV_32F, 1, 0, ksize=3)), np.abs(cv2.Sobel(depth, cv2.CV_32F, 0, 1, ksize=3))
        )
        edge = cv2.dilate(
            (grad > cfg.edge_jump).astype(np.uint8), np.ones((cfg.edge_dilate, cfg.edge_dilate), np.uint8)
        )
        depth[edge > 0] = 0
    rect_from_cam = np.eye(4)
    rect_from_cam[:3, :3] = R1
    world_from_rect = pose_a @ np.linalg.inv(rect_from_cam)
    return depth, ca, P1[:3, :3], world_from_rect


@dataclass(frozen=True)
class StereoDepth:
    """One pair's depth: (H, W) float32 metres (0 = none) in the rectified frame of view ``name``, with
    that frame's intrinsics ``K`` (3, 3) and ``world_from_cam`` (4, 4)."""

    name: str
    depth: np.ndarray
    colour: np.ndarray  # (H, W, 3) uint8 RGB, rectified like the depth
    K: np.ndarray
    world_from_cam: np.ndarray

    def world_points(self) -> np.ndarray:
        """(N, 3) world points of the pixels with a depth."""
        v, u = np.nonzero(self.depth > 0)
        return self.unproject(np.stack([u, v], axis=1), self.depth[v, u])

    def unproject(self, uv: np.ndarray, z: np.ndarray) -> np.ndarray:
        """(N, 3) world points of rectified pixels ``uv`` (N, 2) as (x, y) at depths ``z`` (N,), metres."""
        pc = np.stack(
            [(uv[:, 0] - self.K[0, 2]) / self.K[0, 0] * z, (uv[:, 1] - self.K[1, 2]) / self.K[1, 1] * z, z], axis=-1
        )
        return pc @ self.world_from_cam[:3, :3].T + self.world_from_cam[:3, 3]


def project_points(points: np.ndarray, K: np.ndarray, dist: np.ndarray, world_from_cam: np.ndarray) -> np.ndarray:
    """(N, 3) world points -> (N, 2) pixels (x, y) of a photo, lens distortion ``dist`` (OpenCV's order)
    included; NaN for points behind the camera."""
    cam_from_world = np.linalg.inv(world_from_cam)
    points = np.asarray(points, np.float64)
    d = np.zeros(0) if dist is None else np.asarray(dist, np.float64).ravel()
    if len(d) > 5 or d[2:4].any():  # tangential or rational terms: OpenCV's own projection
        rvec, _ = cv2.Rodrigues(cam_from_world[:3, :3])
        uv, _ = cv2.projectPoints(points, rvec, cam_from_world[:3, 3], K, d)
        uv = uv.reshape(-1, 2)
        z = points @ cam_from_world[2, :3] + cam_from_world[2, 3]
    else:  # OpenCV's model with k1, k2, k3 only, in numpy: 4-6x cv2.projectPoints on 1.6M points
        k1, k2, _, _, k3 = np.pad(d, (0, 5 - len(d)))
        pc = points @ cam_from_world[:3, :3].T + cam_from_world[:3, 3]
        z = pc[:, 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            xy = pc[:, :2] / z[:, None]
        if k1 or k2 or k3:
            r2 = np.einsum("ij,ij->i", xy, xy)
            xy = xy * (1 + r2 * (k1 + r2 * (k2 + r2 * k3)))[:, None]
        uv = xy * [K[0, 0], K[1, 1]] + [K[0, 2], K[1, 2]]
    uv[z <= 0] = np.nan
    return uv


def stereo_depths(
    images: Path, K: np.ndarray, radial: float, poses: dict[str, np.ndarray], cfg: DenseConfig = DenseConfig()
) -> list[StereoDepth]:
    """SGBM depth of every usable neighbour pair (see :func:`pair_depth`), whole frame (not masked)."""
    dist = np.array([radial, 0.0, 0.0, 0.0, 0.0])
    cache: dict[str, np.ndarray] = {}

    def load(name):
        if name not in cache:
            cache[name] = cv2.cvtColor(read_photo(Path(images) / name), cv2.COLOR_BGR2RGB)
        return cache[name]

    out = []
    for a, b in _pairs(poses, cfg):
        res = pair_depth(load(a), load(b), K, dist, poses[a], poses[b], cfg)
        if res is not None:
            depth, colour, Kr, world_from_rect = res
            out.append(StereoDepth(a, depth, colour, Kr, world_from_rect))
    return out


def agreeing(stereo: list[StereoDepth], cfg: DenseConfig) -> list[StereoDepth]:
    """``stereo`` with each object pixel's depth (see :func:`_mask_object`) dropped where other maps refute
    it: its point, projected into another map's rectified camera, lands on a depth there, and fewer than
    ``cfg.agree_maps`` maps hold a depth within ``cfg.agree_tol`` of its own. A depth that no other map
    can check is kept unless ``cfg.keep_unchecked`` is off; the board's pixels are kept."""
    cams = [(np.linalg.inv(s.world_from_cam).astype(np.float32), s.K.astype(np.float32)) for s in stereo]
    out = []
    for i, s in enumerate(stereo):
        v, u = np.nonzero(s.depth > 0)
        pw = s.world_points()  # the same pixels, in the same order
        obj = object_region(pw, cfg)
        v, u, pw = v[obj], u[obj], pw[obj].astype(np.float32)
        votes = np.zeros(len(pw), np.int32)
        checked = np.zeros(len(pw), bool)
        for j, t in enumerate(stereo):
            if j == i or not len(pw):
                continue
            cam_from_world, K = cams[j]
            pc = pw @ cam_from_world[:3, :3].T + cam_from_world[:3, 3]
            z = pc[:, 2]
            h, w = t.depth.shape
            with np.errstate(divide="ignore", invalid="ignore"):
                x = np.rint(pc[:, 0] / z * K[0, 0] + K[0, 2])
                y = np.rint(pc[:, 1] / z * K[1, 1] + K[1, 2])
            inside = (z > 0) & (x >= 0) & (x < w) & (y >= 0) & (y < h)
            d = np.zeros(len(pw), np.float32)
            d[inside] = t.depth[y[inside].astype(np.intp), x[inside].astype(np.intp)]
            votes += (d > 0) & (np.abs(d - z) <= cfg.agree_tol * z)
            checked |= d > 0
        depth = s.depth.copy()
        drop = (checked | (not cfg.keep_unchecked)) & (votes < cfg.agree_maps)
        depth[v[drop], u[drop]] = 0
        out.append(StereoDepth(s.name, depth, s.colour, s.K, s.world_from_cam))
    return out


def object_region(points: np.ndarray, cfg: DenseConfig) -> np.ndarray:
    """(N,) bool: world points (N, 3) above the board (``min_height``) within ``radius`` of its centre."""
    return (points[:, 2] > cfg.min_height) & (np.hypot(points[:, 0], points[:, 1]) < cfg.radius)


def _mask_object(s: StereoDepth, cfg: DenseConfig) -> np.ndarray:
    """``s.depth`` where its world point stands above the board (``min_height``) within ``radius``; else 0."""
    v, u = np.nonzero(s.depth > 0)
    pw = s.world_points()  # the same pixels, in the same order
    keep = object_region(pw, cfg)
    out = np.zeros_like(s.depth, dtype=np.float32)
    out[v[keep], u[keep]] = s.depth[v[keep], u[keep]]
    return out


def fuse(stereo: list[StereoDepth], cfg: DenseConfig = DenseConfig()) -> trimesh.Trimesh:
    """TSDF-fused triangle mesh (trimesh.Trimesh, metres, world frame) of what stands on the board, from
    :func:`stereo_depths`."""
    import open3d as o3d
    import trimesh

    volume = o3d.pipelines.integration.ScalableTSDFVolume(
        voxel_length=cfg.voxel, sdf_trunc=cfg.sdf_trunc, color_type=o3d.pipelines.integration.TSDFVolumeColorType.RGB8
    )
    for s in stereo:
        depth = _mask_object(s, cfg)
        h, w = depth.shape
        intr = o3d.camera.PinholeCameraIntrinsic(w, h, s.K[0, 0], s.K[1, 1], s.K[0, 2], s.K[1, 2])
        rgbd = o3d.geometry.RGBDImage.create_from_color_and_depth(
            o3d.geometry.Image(np.ascontiguousarray(s.colour)),
            o3d.geometry.Image(depth),
            depth_scale=1.0,
            depth_trunc=cfg.max_depth,
            convert_rgb_to_intensity=False,
        )
        volume.integrate(rgbd, intr, np.linalg.inv(s.world_from_cam))
    mesh = volume.extract_triangle_mesh()
    return trimesh.Trimesh(
        np.asarray(mesh.vertices),
        np.asarray(mesh.triangles),
        vertex_colors=(np.asarray(mesh.vertex_colors) * 255).astype(np.uint8),
        process=True,
    )

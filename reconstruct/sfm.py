"""Structure from motion with pycolmap on the CPU, then metric scale and world axes from the ChArUco board.

``run_sfm(images, work)``: SIFT extraction, exhaustive matching and incremental mapping (one shared
SIMPLE_RADIAL camera); keeps the largest model. ``align_to_board(sfm, images, board)``: in each
registered photo the board's pose (PnP with the SfM intrinsics) gives the camera centre in the board's
world frame; a similarity (scale, rotation, translation) fitted to all those centres (Umeyama) maps
the SfM model into metres, z up, board centred at the origin. ``adjust_to_board(sfm, alignment, ...)``:
a bundle adjustment of that metric model in which the board's ChArUco corners are points of known,
fixed position: the board then sets the scale, the frame and the intrinsics together with the SIFT
tracks, instead of the camera centres alone.

Pixel conventions: COLMAP puts the top-left pixel's centre at (0.5, 0.5); this project at (0, 0), so
principal points are shifted by 0.5 where they cross.
"""

from __future__ import annotations

import contextlib
import shutil
import signal
import threading
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

import cv2
import numpy as np

from graspkit.charuco import BoardConfig, corners_in_world, detect, pose_from_corners
from graspkit.errors import UserError
from graspkit.procs import call_in_child
from reconstruct.photos import read_photo

if TYPE_CHECKING:
    from collections.abc import Iterable, Iterator


def _pycolmap():
    """pycolmap, with the process's SIGTERM handler kept. Importing it installs glog's failure-signal handler,
    which answered SIGTERM with a C stack trace and no clean-up (exit 143 without the CLI's message). Off the
    main thread a handler cannot be set: the pipeline imports it first in the main thread (:func:`colmap_log`)."""
    handler = signal.getsignal(signal.SIGTERM)
    import pycolmap

    if threading.current_thread() is threading.main_thread() and handler is not None:
        signal.signal(signal.SIGTERM, handler)
    return pycolmap


@dataclass(frozen=True)
class SfmResult:
    """A sparse model. Poses: ``world_from_camera[name]`` (4, 4), OpenCV camera frame, SfM units."""

    K: np.ndarray  # (3, 3), this project's pixel convention
    radial: float  # SIMPLE_RADIAL k
    world_from_camera: dict[str, np.ndarray]
    points: np.ndarray  # (N, 3) sparse points, SfM units
    n_images: int
    mean_reprojection_error: float  # pixels
    model: object = field(default=None, compare=False, repr=False)  # the pycolmap.Reconstruction, if any


@dataclass(frozen=True)
class Similarity:
    scale: float
    rotation: np.ndarray  # (3, 3)
    translation: np.ndarray  # (3,)

    def apply(self, points: np.ndarray) -> np.ndarray:
        """(N, 3) points -> scale * R p + t."""
        return self.scale * np.asarray(points) @ self.rotation.T + self.translation

    def apply_pose(self, world_from_camera: np.ndarray) -> np.ndarray:
        """A (4, 4) camera pose mapped by the similarity (rotation and centre; the scale goes into the translation)."""
        out = np.eye(4)
        out[:3, :3] = self.rotation @ world_from_camera[:3, :3]
        out[:3, 3] = self.apply(world_from_camera[:3, 3][None])[0]
        return out


def run_sfm(images: Path, work: Path, num_threads: int = 2, focal_px: float | None = None) -> SfmResult:
    """SfM of every image in ``images`` (a folder, all photos one size); ``work`` receives COLMAP's database
    and model. ``focal_px``: the focal length to start from (EXIF), else COLMAP's guess. ``num_threads``: the
    feature extraction's (matching and mapping run on one, for the same model every run)."""
    pycolmap = _pycolmap()

    names = sorted(p.name for p in Path(images).iterdir() if p.suffix.lower() in (".png", ".jpg", ".jpeg"))
    if not names:
        raise UserError(f"no JPEG or PNG photos in {images}; point at the folder of photos")
    if work.exists():
        shutil.rmtree(work)
    work.mkdir(parents=True)
    params = ""
    if focal_px is not None:
        h, w = read_photo(Path(images) / names[0], cv2.IMREAD_COLOR | cv2.IMREAD_IGNORE_ORIENTATION).shape[:2]
        params = f"{focal_px:.3f},{w / 2:.3f},{h / 2:.3f},0"
    # COLMAP's steps take minutes and must stop at once on Ctrl-C and SIGTERM: in a child process, killed then
    # (pycolmap's own threads, stopped in a step, now and then aborted the whole process).
    models = call_in_child(
        "COLMAP's structure from motion",
        "reconstruct.colmap_steps:sfm",
        images=str(images),
        work=str(work),
        names=names,
        camera_params=params,
        num_threads=num_threads,
        minloglevel=int(pycolmap.logging.minloglevel),
    )
    if not models:
        raise UserError(
            f"structure from motion registered no images in {images}: the object and background need texture and "
            "the photos need overlap (rings of views around the object)"
        )
    index = max(models, key=lambda m: m[1])[0]  # the largest model (the first of equals)
    recon = pycolmap.Reconstruction(str(work / "sparse" / str(index)))
    return _result(recon, len(names))


@contextlib.contextmanager
def colmap_log(verbose: bool) -> Iterator[None]:
    """COLMAP's log (hundreds of lines a run) on stderr only when ``verbose``. Its error lines too: every
    failed step is checked here and said in graspkit's one line (``E... sfm.cc:310] Failed to create any
    sparse model`` came before "structure from motion registered no images")."""
    pycolmap = _pycolmap()

    level = pycolmap.logging.minloglevel
    pycolmap.logging.minloglevel = level if verbose else max(level, 3)
    try:
        yield
    except KeyboardInterrupt:  # Ctrl-C or SIGTERM: the COLMAP child is killed, quietly
        raise
    except BaseException:
        pycolmap.logging.minloglevel = level
        raise
    pycolmap.logging.minloglevel = level


def _result(recon, n_images: int) -> SfmResult:
    """SfmResult of a pycolmap.Reconstruction (one SIMPLE_RADIAL camera)."""
    cam = next(iter(recon.cameras.values()))
    f, cx, cy, k = cam.params
    K = np.array([[f, 0, cx - 0.5], [0, f, cy - 0.5], [0, 0, 1.0]])
    poses = {}
    for image in recon.images.values():
        if not image.has_pose:
            continue
        cam_from_world = np.eye(4)
        cam_from_world[:3, :] = image.cam_from_world().matrix()
        poses[image.name] = np.linalg.inv(cam_from_world)
    points = np.array([p.xyz for p in recon.points3D.values()]) if recon.num_points3D() else np.zeros((0, 3))
    recon.update_point_3d_errors()
    return SfmResult(K, float(k), poses, points, n_images, float(recon.compute_mean_reprojection_error()), recon)


def umeyama(src: np.ndarray, dst: np.ndarray, with_scale: bool = True) -> Similarity:
    """Least-squares similarity with dst ~ s R src + t (Umeyama 1991); (N, 3) each, N >= 3. Without
    ``with_scale``, s = 1: the least-squares rigid transform (Kabsch)."""
    mu_s, mu_d = src.mean(axis=0), dst.mean(axis=0)
    a, b = src - mu_s, dst - mu_d
    u, sig, vt = np.linalg.svd(b.T @ a / len(src))
    d = np.diag([1.0, 1.0, np.sign(np.linalg.det(u @ vt))])
    rot = u @ d @ vt
    scale = float(np.trace(np.diag(sig) @ d) / (a**2).sum(axis=1).mean()) if with_scale else 1.0
    return Similarity(scale, rot, mu_d - scale * rot @ mu_s)


def robust_similarity(
    src: np.ndarray, dst: np.ndarray, floor: float = 0.005, rounds: int = 10
) -> tuple[Similarity, np.ndarray]:
    """:func:`umeyama` on the pairs that agree: refit without those whose residual exceeds
    max(``floor``, 3 x the median residual) until none is dropped. Returns (similarity, inlier mask (N,)).

    A board pose from PnP is now and then flipped (on the handset capture one of 48 was 659 mm off, which
    alone moved the least-squares scale by 3.8%)."""
    keep = np.ones(len(src), bool)
    sim = umeyama(src, dst)
    for _ in range(rounds):
        r = np.linalg.norm(sim.apply(src) - dst, axis=1)
        new = r <= max(floor, 3.0 * float(np.median(r[keep])))
        if new.sum() < 3 or np.array_equal(new, keep):
            break
        keep = new
        sim = umeyama(src[keep], dst[keep])
    return sim, keep


@dataclass(frozen=True)
class BoardAlignment:
    similarity: Similarity  # SfM units -> metres, board world frame
    n_views: int  # photos whose board pose agrees with the others (used for the similarity)
    centre_residual_m: float  # RMS distance between the aligned SfM and the board camera centres (those photos)
    rejected: int = 0  # photos whose board pose disagreed (a flipped PnP solution)


Detections = dict[str, tuple[np.ndarray, np.ndarray]]  # photo name -> ChArUco (ids (N,), pixels (N, 2) (x, y))


def detect_board(images: Path, names: Iterable[str], board: BoardConfig) -> Detections:
    """The board's ChArUco corners in each named photo (those where any are found)."""
    out = {}
    for name in sorted(names):
        img = read_photo(Path(images) / name)
        ids, px = detect(board, cv2.cvtColor(img, cv2.COLOR_BGR2RGB))
        if len(ids):
            out[name] = (ids, px)
    return out


def align_to_board(
    sfm: SfmResult, images: Path, board: BoardConfig, min_views: int = 3, detections: Detections | None = None
) -> BoardAlignment:
    """The similarity from the SfM model to the board frame (see the module docstring); ``detections``:
    :func:`detect_board` of the photos, if already made."""
    if detections is None:
        detections = detect_board(images, sfm.world_from_camera, board)
    src, dst = [], []
    dist = np.array([sfm.radial, 0.0, 0.0, 0.0])
    for name, pose in sorted(sfm.world_from_camera.items()):
        if name not in detections:
            continue
        board_pose = pose_from_corners(board, *detections[name], sfm.K, dist)
        if board_pose is not None:
            src.append(pose[:3, 3])
            dst.append(board_pose[:3, 3])
    if len(src) < min_views:
        raise UserError(
            f"the ChArUco board was found in only {len(src)} registered photos (need {min_views}); keep the whole "
            "board in view, lit and in focus, or pass the right --board description"
        )
    src, dst = np.array(src), np.array(dst)
    sim, keep = robust_similarity(src, dst)
    if keep.sum() < min_views:
        raise UserError(
            f"the board poses of only {int(keep.sum())} photos agree with the camera motion (need {min_views}); "
            "keep the whole board in view, lit and in focus"
        )
    residual = float(np.sqrt(np.mean(np.sum((sim.apply(src[keep]) - dst[keep]) ** 2, axis=1))))
    return BoardAlignment(sim, int(keep.sum()), residual, int((~keep).sum()))


@dataclass(frozen=True)
class BoardAdjustment:
    """What :func:`adjust_to_board` did."""

    corners: int  # board corners in the adjustment (each seen in at least two photos)
    observations: int  # their sightings
    corner_error_before_px: float  # mean reprojection error of the fixed corners, before and after
    corner_error_after_px: float
    focal_before_px: float
    focal_after_px: float


def adjust_to_board(
    sfm: SfmResult, alignment: BoardAlignment, detections: Detections, board: BoardConfig, weight: int = 10
) -> tuple[SfmResult, BoardAdjustment | None]:
    """Bundle adjustment (pycolmap) of the SfM model, mapped into the board frame by ``alignment``, with the
    board's corners as points fixed at their printed positions, seen where ``detections`` found them;
    camera poses, SIFT points, focal length and radial distortion are refined. Returns the model in the
    board frame (metres) and the adjustment's figures, or the mapped model and None where fewer than four
    corners were seen twice.

    ``weight``: each corner sighting counts this many times (COLMAP's adjustment has no per-residual
    weights). ChArUco corners are located far better than SIFT keypoints (residuals ~0.08 px against
    ~0.3 px, an inverse-variance weight of about 14); the weight's measurement is in
    docs/results-reconstruct.md."""
    pycolmap = _pycolmap()

    old = pycolmap.Reconstruction(sfm.model)  # a copy: ``sfm`` stays in SfM units
    s = alignment.similarity
    old.transform(pycolmap.Sim3d(s.scale, pycolmap.Rotation3d(s.rotation), s.translation))
    mapped = _result(old, sfm.n_images)
    corners = corners_in_world(board)
    recon, sift, sightings = _with_corner_sightings(old, detections, weight)
    for pid, track in sift.items():
        recon.add_point3D(old.point3D(pid).xyz, pycolmap.Track(track))
    fixed = {
        i: recon.add_point3D(corners[i], pycolmap.Track(t))
        for i, t in sightings.items()
        if len({e.image_id for e in t}) >= 2
    }
    if len(fixed) < 4:
        return mapped, None

    def corner_error() -> float:
        errs = []
        for pid in fixed.values():
            point = recon.point3D(pid)
            for e in point.track.elements[::weight]:
                image = recon.image(e.image_id)
                errs.append(np.linalg.norm(image.project_point(point.xyz) - image.point2D(e.point2D_idx).xy))
        return float(np.mean(errs))

    before = corner_error()
    config = pycolmap.BundleAdjustmentConfig()
    for image_id in recon.reg_image_ids():
        config.add_image(image_id)
    for pid in fixed.values():
        config.add_constant_point(pid)
    options = pycolmap.BundleAdjustmentOptions()
    options.print_summary = False
    # One Ceres thread: on all cores (its default, above 50,000 residuals) three adjustments of the same
    # 48-photo model in one process gave three different point clouds (the same focal to 1e-10), and the
    # grey block's asset, carved from few points, moved between F@2mm 0.78 and 0.66. 2-3 s either way.
    options.ceres.solver_options.num_threads = 1
    pycolmap.create_default_bundle_adjuster(options, config, recon).solve()
    adjusted = _result(recon, sfm.n_images)
    report = BoardAdjustment(
        len(fixed),
        sum(len(t) for t in sightings.values()) // weight,
        before,
        corner_error(),
        float(mapped.K[0, 0]),
        float(adjusted.K[0, 0]),
    )
    return adjusted, report


def _with_corner_sightings(old, detections: Detections, weight: int) -> tuple:
    """COLMAP cannot add keypoints to a registered image: a new reconstruction with ``old``'s posed images,
    each with its SIFT observations followed by its corner sightings (each repeated ``weight`` times).
    Returns (the reconstruction without points, SIFT tracks by 3-D point id, corner tracks by corner id)."""
    pycolmap = _pycolmap()

    recon = pycolmap.Reconstruction()
    recon.add_camera_with_trivial_rig(next(iter(old.cameras.values())))
    sift: dict[int, list] = {}
    sightings: dict[int, list] = {}
    for image in old.images.values():
        if not image.has_pose:
            continue
        keypoints = []
        for p in image.points2D:
            if p.has_point3D():
                sift.setdefault(p.point3D_id, []).append(pycolmap.TrackElement(image.image_id, len(keypoints)))
                keypoints.append(p.xy)
        for i, xy in zip(*detections.get(image.name, ((), ())), strict=True):
            for _ in range(weight):
                sightings.setdefault(int(i), []).append(pycolmap.TrackElement(image.image_id, len(keypoints)))
                keypoints.append(np.asarray(xy) + 0.5)  # COLMAP's pixel convention
        new = pycolmap.Image(
            name=image.name,
            keypoints=np.array(keypoints, float).reshape(-1, 2),
            camera_id=image.camera_id,
            image_id=image.image_id,
        )
        recon.add_image_with_trivial_frame(new, image.cam_from_world())
    return recon, sift, sightings

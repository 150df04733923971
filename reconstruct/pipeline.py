"""``reconstruct run``: photos of an object on a ChArUco board -> a MuJoCo asset, as one straight pipeline.

check photos -> SfM (pycolmap, CPU) -> metric scale and ground plane from the board, then a bundle
adjustment with the board's corners fixed (``reconstruct.sfm.adjust_to_board``) -> dense stereo
(SGBM pairs, fused in a TSDF) -> surface: by default the visual hull carved by the stereo free space
(``reconstruct.hull``), or Poisson on the fused stereo alone (``surface="poisson"``); cut and capped on the
board, decimated, watertight ->
texture (an atlas baked from the photos, ``reconstruct.texture``) -> CoACD hulls, mass and inertia -> MJCF asset
(``assets.mjcf.write_asset``: the same format as the procedural assets) with a provenance README and,
given ``--reference``, the quality figures against it. Nothing is written unless every stage succeeds.
With ``--turned-over`` a second photo set, of the object upside down, goes through SfM, board, stereo and its
own visual hull, is registered to the first (``reconstruct.sides``) and carves the same grid.
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

import cv2
import numpy as np

from assets import check_new_name
from graspkit.charuco import BoardConfig
from graspkit.errors import UserError
from graspkit.files import check_input_dir, check_input_file, check_output_dir, is_or_holds, read_json
from graspkit.formats.categories import CATEGORY_IDS
from reconstruct.clean import CleanConfig
from reconstruct.dense import DenseConfig
from reconstruct.evaluate import footprint_shift
from reconstruct.hull import HullConfig
from reconstruct.photos import read_photo, unreadable_photo
from reconstruct.sides import RegisterConfig
from reconstruct.texture import TextureConfig

if TYPE_CHECKING:
    from collections.abc import Callable

    from reconstruct.sfm import BoardAdjustment, BoardAlignment, SfmResult

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg")
MIN_VIEWS = 12  # photos a set needs at least (`run` refuses fewer; `capture` says so)
# Photo formats the pipeline does not read (it takes JPEG and PNG, with their EXIF): named, never silently left
# out (phones export HEIC; cameras raw files).
OTHER_PHOTO_SUFFIXES = (".heic", ".heif", ".avif", ".webp", ".tif", ".tiff", ".bmp", ".dng", ".cr2", ".nef", ".arw")


@dataclass(frozen=True)
class ReconstructConfig:
    name: str
    density: float = 1000.0  # kg/m^3 of the watertight mesh
    friction: tuple[float, float, float] = (0.8, 0.01, 0.001)
    min_views: int = MIN_VIEWS
    min_registered_fraction: float = 0.6
    coacd_threshold: float = 0.05
    coacd_max_hulls: int = 16
    # A solid within 5% of its convex hull's volume collides as that one hull (assets.mjcf.AssetSpec): 10 of the
    # benchmark's 15 reconstructions are (1.004-1.049), their excess the dents of stereo and carving noise.
    single_hull_within: float = 0.05
    # CoACD's tree search at 50 iterations (its default 150) on a 2,000-triangle decimation of the solid: the
    # hulls of the library's reconstructed mug in 18 s instead of 122 s, the block's in 27 s instead of 61 s,
    # holding 99.6% of the solid or more (docs/results-reconstruct.md, "Collision hulls in less time").
    coacd_iterations: int = 50
    coacd_faces: int = 2000
    # Neighbour pairs 5-20 cm apart: on 48 views at 640x480 with SfM poses, 5-30 cm kept 13 pairs and the
    # cleaned surface was not closed; 5-20 cm kept 26 and gave 1.7 mm Chamfer.
    # SGBM blocks of 3 px: the fused surface of the cola capture (true poses) came within 1.03 mm of the
    # can on average, against 1.35 mm with 5 px blocks and 1.74 mm with 7 px.
    # The multi-view depth check at 1 (DenseConfig.agree_maps): on the benchmark's 12 objects it lifted the worst
    # (the striped can, F@2mm 0.48 -> 0.63) and the red ball (0.79 -> 0.93), and lost at most 0.003 on five; the
    # three held-out objects all gained. 2 lifted the can further but lost on the fine-textured box and on a
    # 16-views-a-ring handset (docs/results-reconstruct.md).
    dense: DenseConfig = field(default_factory=lambda: DenseConfig(baseline=(0.05, 0.20), block=3, agree_maps=1))
    surface: str = "hull"  # "hull" (silhouettes + stereo free space) or "poisson" (the stereo alone)
    hull: HullConfig = field(default_factory=HullConfig)
    texture: TextureConfig = field(default_factory=TextureConfig)
    clean: CleanConfig = field(default_factory=CleanConfig)
    register: RegisterConfig = field(default_factory=RegisterConfig)
    # Each ChArUco corner sighting counts this often in the bundle adjustment with the board (0: no
    # adjustment, the similarity alone); see reconstruct.sfm.adjust_to_board for why 10.
    board_weight: int = 10
    # Quality gates on the camera model, after the adjustment with the board. The tuned captures give
    # 0.08 px and a 0.1% focal change; a cereal box that hid most of the board gave 6.0 px and 9%.
    max_corner_error_px: float = 1.0
    max_focal_change: float = 0.05
    # The surface's agreement with the stereo it was carved with (reconstruct.evaluate.stereo_agreement):
    # above these the asset is written with a warning in its README and asset.json.
    max_stereo_off_surface: float = 0.10
    max_surface_unsupported: float = 0.60
    # Where the stereo otherwise agrees: its median depth under the surface. Realistic captures of a fine box and
    # a cereal box, 8% too large, gave 0.76 / 0.72 mm; the library's default captures -0.16 to 0.49 (2026-12-21).
    # Up to it the solid settles onto its stereo (HullConfig.inset_to_stereo); beyond it, it warns.
    max_stereo_depth_inside_mm: float = 0.6

    def __post_init__(self) -> None:
        check_new_name(self.name)  # the rule of `assets import`: the asset joins the same catalogue
        if not 100 <= self.density <= 20000:
            raise UserError(f"--density must be 100..20000 kg/m^3, got {self.density}")
        if self.surface not in ("hull", "poisson"):
            raise UserError(f"--surface must be hull or poisson, got {self.surface!r}")
        if not 0 <= self.board_weight <= 100:
            raise UserError(
                f"--board-weight must be 0..100 (0: no bundle adjustment with the board), got {self.board_weight}"
            )
        if not 10 <= self.coacd_iterations <= 1000:
            raise UserError(f"coacd_iterations must be 10..1000 (CoACD's default 150), got {self.coacd_iterations}")
        if self.coacd_faces != 0 and not 500 <= self.coacd_faces <= 100_000:
            raise UserError(f"coacd_faces must be 0 (the solid as it is) or 500..100000, got {self.coacd_faces}")
        if not 0 <= self.single_hull_within <= 0.5:
            raise UserError(
                f"single_hull_within must be 0..0.5 (0: always CoACD's parts), got {self.single_hull_within}"
            )


def photo_folder(photos: Path) -> Path:
    """The folder holding the images: ``photos`` itself or its ``images/`` (as ``reconstruct capture`` writes)."""
    photos = Path(photos)
    if not photos.is_dir():
        raise UserError(f"{photos} is not a folder of photos")
    sub = photos / "images"
    return sub if sub.is_dir() else photos


def check_photos(images: Path, min_views: int) -> list[str]:
    """The photo names in ``images`` after checking there are at least ``min_views`` readable JPEG/PNG files; one-line errors otherwise."""
    check_input_dir(images, "PHOTOS", "photo")
    listing = sorted(images.iterdir())
    names = [p.name for p in listing if p.suffix.lower() in IMAGE_SUFFIXES]
    others = [p.name for p in listing if p.suffix.lower() in OTHER_PHOTO_SUFFIXES]
    if others:
        listed = ", ".join(others[:3]) + (f" and {len(others) - 3} more" if len(others) > 3 else "")
        kinds = "/".join(sorted({Path(o).suffix.lower().lstrip(".").upper() for o in others}))
        if not names:
            raise UserError(
                f"no JPEG or PNG photos in {images}, but {len(others)} {kinds} file(s) ({listed}); reconstruct reads "
                "JPEG and PNG: convert them (e.g. heif-convert, or export as JPEG), keeping the EXIF"
            )
        print(
            f"reconstruct: notice: {images}: {len(others)} {kinds} file(s) left out ({listed}): reconstruct reads JPEG "
            "and PNG; convert them to use them",
            file=sys.stderr,
        )
    if not names:
        raise UserError(f"no JPEG or PNG photos in {images}; point at the folder of photos")
    for n in names:
        if cv2.imread(str(images / n)) is None:
            raise unreadable_photo(images / n)
    if len(names) < min_views:
        raise UserError(
            f"only {len(names)} photos in {images}; take at least {min_views} (about 20-70, in rings around the object)"
        )
    return names


def _mean_colour(images: Path, poses: dict[str, np.ndarray], K: np.ndarray, mesh) -> tuple[float, float, float]:
    """Mean RGB (0-1) of the mesh's surface points as seen in the photos (points projected into each view,
    the upper half of the surface only: the capped bottom was never seen)."""
    pts = mesh.sample(4000, seed=0) if hasattr(mesh, "sample") else mesh.vertices
    pts = np.asarray(pts)
    pts = pts[pts[:, 2] > 0.005]
    colours = []
    for name, world_from_cam in sorted(poses.items())[::4]:
        img = read_photo(images / name)
        cam = np.linalg.inv(world_from_cam)
        pc = pts @ cam[:3, :3].T + cam[:3, 3]
        front = pc[:, 2] > 0
        px = pc[front] @ K.T
        px = px[:, :2] / px[:, 2:]
        h, w = img.shape[:2]
        ok = (px[:, 0] >= 0) & (px[:, 0] < w - 1) & (px[:, 1] >= 0) & (px[:, 1] < h - 1)
        xy = np.round(px[ok]).astype(int)
        colours.append(img[xy[:, 1], xy[:, 0], ::-1].astype(float) / 255.0)
    if not colours:
        return (0.7, 0.7, 0.7)
    c = np.median(np.concatenate(colours), axis=0)
    return (float(c[0]), float(c[1]), float(c[2]))


def _known(cameras: Path, names: list[str]):
    """SfM-like results from a capture's true camera poses."""
    from reconstruct.sfm import BoardAlignment, SfmResult, Similarity

    data = read_json(cameras, "--poses file")
    try:
        views = data["views"]
        poses = {
            Path(v["image"]).name: np.array(v["world_from_camera"], float).reshape(4, 4)
            for v in views
            if Path(v["image"]).name in names
        }
        np.array(views[0]["K"], float).reshape(3, 3)
    except (KeyError, TypeError, ValueError, IndexError):
        raise UserError(
            f"{cameras} is not a cameras.json of known poses (views with image, K and world_from_camera), "
            "as `reconstruct capture` writes"
        ) from None
    if not poses:
        raise UserError(f"{cameras} names none of the photos")
    sfm = SfmResult(np.array(views[0]["K"]), 0.0, poses, np.zeros((0, 3)), len(names), 0.0)
    return sfm, BoardAlignment(Similarity(1.0, np.eye(3), np.zeros(3)), len(poses), 0.0), poses


def _adjustment_facts(adjustment: BoardAdjustment | None) -> dict | None:
    if adjustment is None:
        return None
    return {
        "corners": adjustment.corners,
        "sightings": adjustment.observations,
        "corner_error_px": [round(adjustment.corner_error_before_px, 4), round(adjustment.corner_error_after_px, 4)],
        "focal_px": [round(adjustment.focal_before_px, 3), round(adjustment.focal_after_px, 3)],
    }


@dataclass
class _Photos:
    """One photo set after SfM and the board: its photos, the model and the registered poses (board frame).

    ``sfm``: the model as SfM made it (SfM units); ``camera``: the one the later stages use, in the board
    frame (after the bundle adjustment with the board, or ``sfm`` where there was none): its ``K`` and
    ``radial`` go with ``poses``."""

    folder: Path
    images: Path
    names: list[str]
    sfm: SfmResult
    alignment: BoardAlignment
    poses: dict[str, np.ndarray]
    board: BoardConfig
    camera: SfmResult | None = None
    adjustment: BoardAdjustment | None = None

    def __post_init__(self) -> None:
        if self.camera is None:
            self.camera = self.sfm


def check_board_fit(adjustment: BoardAdjustment, cfg: ReconstructConfig, images: Path) -> None:
    """Refuse a camera model that does not fit the board: a confident wrong mesh is worse than an error."""
    after = adjustment.corner_error_after_px
    change = abs(adjustment.focal_after_px / adjustment.focal_before_px - 1.0)
    if after > cfg.max_corner_error_px or change > cfg.max_focal_change:
        raise UserError(
            f"the camera model does not fit the board in {images}: its corners are {after:.2f} px off after the "
            f"adjustment (at most {cfg.max_corner_error_px:g}) and the focal length moved "
            f"{adjustment.focal_before_px:.0f} -> {adjustment.focal_after_px:.0f} px ({100 * change:.1f}%, at most "
            f"{100 * cfg.max_focal_change:g}%); the object may hide most of the board, or the --board description "
            "is not the printed one: use a larger board or keep more of it in view"
        )


BOARD_MIN_CORNERS = 6  # ChArUco corners a photo needs for a board pose
BOARD_MIN_PHOTOS = 3  # photos with a board pose that scale and frame need


def _register_photos(
    photos: Path,
    board: BoardConfig,
    cfg: ReconstructConfig,
    known_poses: Path | None,
    times: dict,
    label: str,
    scratch: Path,
    say: Callable[[str], None] = lambda _: None,
) -> _Photos:
    """Check and prepare the photos (``reconstruct.photos``: orientation, size, EXIF focal; copies in
    ``scratch`` where needed), then SfM and the board (or the known poses); ``times`` gets
    ``<label>sfm_s`` and ``<label>board_s``."""
    from reconstruct.photos import prepare_photos
    from reconstruct.sfm import adjust_to_board, align_to_board, detect_board, run_sfm

    images = photo_folder(photos)
    names = check_photos(images, cfg.min_views)
    given = images  # the user's folder, for messages (``images`` becomes the prepared copies where needed)
    t = time.perf_counter()
    prepared = prepare_photos(images, names, scratch / (label or "first"))
    for note in prepared.notes:
        print(f"reconstruct: notice: {photos}: {note}", file=sys.stderr)
    images = prepared.folder
    times[f"{label}prepare_s"] = time.perf_counter() - t
    t = time.perf_counter()
    if known_poses is not None:
        sfm, alignment, poses = _known(Path(known_poses), names)
        return _Photos(Path(photos), images, names, sfm, alignment, poses, board)
    # The board first, in every photo: seconds, where SfM takes minutes to find out it is missing.
    detections = detect_board(images, names, board)
    seen = sum(len(ids) >= BOARD_MIN_CORNERS for ids, _ in detections.values())
    if seen < BOARD_MIN_PHOTOS:
        raise UserError(
            f"the ChArUco board ({board.squares_x}x{board.squares_y}, {board.dictionary}) shows in only {seen} of "
            f"{len(names)} photos in {given} (need {BOARD_MIN_PHOTOS}); photograph the object standing on the "
            "printed board (`reconstruct board`), whole board in view, and pass its description with --board"
        )
    times[f"{label}board_detect_s"] = time.perf_counter() - t
    t = time.perf_counter()
    say(f"structure from motion (COLMAP) of the {len(names)} photos in {given} ...")
    # ignore_cleanup_errors: after Ctrl-C, COLMAP may still be writing there until the process exits
    with tempfile.TemporaryDirectory(prefix="reconstruct-", ignore_cleanup_errors=True) as work:
        sfm = run_sfm(images, Path(work) / "sfm", focal_px=prepared.focal_px)
    times[f"{label}sfm_s"] = time.perf_counter() - t
    registered = len(sfm.world_from_camera)
    if registered < cfg.min_registered_fraction * len(names):
        raise UserError(
            f"structure from motion registered only {registered} of {len(names)} photos in {given}: the object or "
            "the background lacks texture, or the views overlap too little; add texture (a patterned cloth) or more views"
        )
    t = time.perf_counter()
    detections = {n: d for n, d in detections.items() if n in sfm.world_from_camera}
    alignment = align_to_board(sfm, images, board, detections=detections)
    if cfg.board_weight:
        camera, adjustment = adjust_to_board(sfm, alignment, detections, board, cfg.board_weight)
        poses = camera.world_from_camera
    else:
        camera, adjustment = sfm, None
        poses = {n: alignment.similarity.apply_pose(p) for n, p in sfm.world_from_camera.items()}
    times[f"{label}board_s"] = time.perf_counter() - t
    if adjustment is not None:
        check_board_fit(adjustment, cfg, given)
    return _Photos(Path(photos), images, names, sfm, alignment, poses, board, camera, adjustment)


def reconstruct_asset(
    cfg: ReconstructConfig,
    photos: Path,
    out: Path,
    board: BoardConfig | None = None,
    reference: Path | None = None,
    overwrite: bool = False,
    known_poses: Path | None = None,
    cameras_out: Path | None = None,
    turned_over: Path | None = None,
    turned_over_poses: Path | None = None,
    verbose: bool = False,
    progress: Callable[[str], None] | None = None,
) -> dict:
    """Run every stage; write the asset folder ``out`` (atomically). Returns the facts and timings.
    ``verbose``: COLMAP's own log on stderr; ``progress``: called with a line as each stage starts (the CLI
    prints them: a run takes minutes). See :func:`_reconstruct` for the rest."""
    from reconstruct.sfm import colmap_log

    with (
        colmap_log(verbose),
        tempfile.TemporaryDirectory(prefix="reconstruct-photos-", ignore_cleanup_errors=True) as scratch,
    ):
        return _reconstruct(
            cfg,
            photos,
            out,
            board,
            reference,
            overwrite,
            known_poses,
            cameras_out,
            turned_over,
            turned_over_poses,
            Path(scratch),
            progress or (lambda _: None),
        )


def _reconstruct(
    cfg: ReconstructConfig,
    photos: Path,
    out: Path,
    board: BoardConfig | None,
    reference: Path | None,
    overwrite: bool,
    known_poses: Path | None,
    cameras_out: Path | None,
    turned_over: Path | None,
    turned_over_poses: Path | None,
    scratch: Path,
    say: Callable[[str], None],
) -> dict:
    """Every stage, the photos prepared in ``scratch``: check -> register (SfM + board) -> surface (stereo +
    hull, retried with other pairs) -> texture -> asset folder with its facts and README.

    ``known_poses``: a ``cameras.json`` (as ``reconstruct capture`` writes: K and world_from_camera in
    metres, board frame) used instead of SfM and the board, to measure the dense and cleaning stages alone.
    ``cameras_out``: write the registered photos' world_from_camera (board frame, metres) there as JSON.
    ``turned_over``: a second photo folder, of the object upside down on the same board (anywhere, turned
    any way about the vertical): it is registered to the first (``reconstruct.sides``) and carves the
    underside that the board hid; ``turned_over_poses``: its known poses, as ``known_poses``."""
    out = Path(out)
    _check_inputs(cfg, out, overwrite, reference, known_poses, turned_over, Path(photos))
    times: dict[str, float] = {}
    if board is None:  # the first set's board.json (a capture writes one), else the default board; both sets use it
        board_file = Path(photos) / "board.json"
        board = BoardConfig.load(board_file) if board_file.exists() else BoardConfig()
    sets = _register_sets(cfg, photos, board, known_poses, turned_over, turned_over_poses, times, scratch, say)
    if cameras_out is not None:
        from graspkit.provenance import write_json

        write_json(Path(cameras_out), {n: np.round(p, 7).tolist() for n, p in sorted(sets[0].poses.items())})
    say("stereo depth maps, silhouettes and carving ...")
    t = time.perf_counter()
    surface = _surface(cfg, sets)
    times["dense_and_clean_s"] = time.perf_counter() - t
    first = sets[0]
    colour = _mean_colour(first.images, first.poses, first.camera.K, surface.solid)
    say("texture from the photos ...")
    t = time.perf_counter()
    textured = _texture(cfg, sets, surface)
    times["texture_s"] = time.perf_counter() - t
    # The asset's origin at its footprint centre, as every asset's: the object may have stood anywhere on the
    # board, and scenes take an object's origin for its footprint's centre (scenegen.layout's bounding spheres).
    origin = footprint_shift(surface.solid)
    surface.solid.apply_translation(-origin)
    textured.vertices = textured.vertices - origin
    facts = _facts(cfg, sets, surface, textured, colour, times)
    facts["reconstruction"]["origin_on_board_mm"] = [round(1000 * float(v), 2) for v in origin]
    placed = _capture_placement(Path(photos))
    if placed is not None:  # a capture's photos: where its mesh stood, for comparing it in its true place
        placed[:3, 3] -= origin
        facts["reconstruction"]["capture_asset_from_object"] = np.round(placed, 9).tolist()
    steps = _steps(cfg, photos, out, known_poses, board, sets, surface, textured)
    steps.append(
        "Frame: z up, the origin at the footprint's centre on the board plane; it stood at "
        f"({1000 * origin[0]:.1f}, {1000 * origin[1]:.1f}) mm from the board's centre."
    )
    if reference is not None:
        steps.append(_compare_to_reference(surface.solid, Path(reference), facts, placed))
    say("collision hulls (CoACD), resting pose and the asset folder ...")
    _write(cfg, sets, surface, textured, facts, steps, out, replace=overwrite)
    written = json.loads((out / "asset.json").read_text())  # the asset step may add warnings (its hulls)
    if written.get("warnings"):
        facts["warnings"] = written["warnings"]
    return facts


def _check_inputs(cfg, out: Path, overwrite: bool, reference, known_poses, turned_over, photos: Path) -> None:
    """Every check that needs no photo processed, before any work."""
    for folder, flag in ((photos, "PHOTOS"), (turned_over, "--turned-over")):
        if folder is not None and is_or_holds(out, folder):
            # A capture's photo folder is graspkit output, so --overwrite would have replaced the photos with the asset.
            raise UserError(f"--out {out} is the {flag} folder {folder} or holds it; write the asset to another folder")
    if turned_over is not None and Path(turned_over).resolve() == photos.resolve():
        raise UserError(
            f"--turned-over {turned_over} is the PHOTOS folder itself; give the photos of the object upside down"
        )
    check_output_dir(out, overwrite=overwrite)  # before any work, and the old asset stays until the new is written
    if reference is not None:
        from graspkit.meshes import load_mesh
        from reconstruct.evaluate import check_reference_units

        check_input_file(reference, "--reference", "reference mesh")
        check_reference_units(load_mesh(Path(reference)), reference)  # before the work: a mesh in millimetres
    if known_poses is not None:
        read_json(known_poses, "--poses file")
    if turned_over is not None and cfg.surface != "hull":
        raise UserError("--turned-over needs --surface hull (the photo sets are merged by carving)")
    if turned_over is not None:
        check_photos(photo_folder(turned_over), cfg.min_views)  # before the first set's SfM: fail fast


def _register_sets(
    cfg, photos, board, known_poses, turned_over, turned_over_poses, times: dict, scratch: Path, say
) -> list[_Photos]:
    """The photo set (and the upside-down one) registered: SfM and the board, or the known poses."""
    if turned_over is None:
        return [_register_photos(photos, board, cfg, known_poses, times, "", scratch, say)]
    # The two sets' SfM side by side: pycolmap releases the GIL for much of it (two 48-photo SfMs took 57 s
    # together against 40 s each one after the other); their feature matching takes turns (reconstruct.sfm).
    # Each set's result does not depend on the other's.
    from graspkit.procs import side_by_side

    return side_by_side(
        lambda: _register_photos(photos, board, cfg, known_poses, times, "", scratch, say),
        lambda: _register_photos(turned_over, board, cfg, turned_over_poses, times, "turned_over_", scratch, say),
    )


@dataclass
class _Surface:
    """The watertight surface and how it was made."""

    solid: object  # trimesh.Trimesh, board frame, metres
    dense: DenseConfig  # the stereo settings that closed it
    pairs: int  # stereo pairs of the first set
    silhouettes: int = 0
    registration: object = None  # reconstruct.sides registration of the second set, if any
    height: object = None  # reconstruct.sides height/turn refinement of the second set, if any
    agreement: dict | None = None  # the solid against the stereo surfaces (reconstruct.evaluate.stereo_agreement)
    board_hull: list | None = None  # per set: the print hull's core, the stereo's cover of it, whether it was used
    snap: dict | None = None  # the hull's vertices moved onto the confirmed stereo (reconstruct.hull.snap_to_stereo)
    top_lowered: dict | None = None  # how far the tops no stereo holds came down (HullConfig.lower_tops)


def _surface(cfg: ReconstructConfig, sets: list[_Photos]) -> _Surface:
    """Dense + clean; when the surface does not close, again with other stereo pairs (nearer, then wider
    neighbours): which pairs a ring of views yields depends on the SfM poses, and SfM is not bit-stable."""
    from reconstruct.clean import clean_mesh
    from reconstruct.dense import fuse, stereo_depths

    failure, most_pairs = None, [0] * len(sets)
    for baseline in (cfg.dense.baseline, (0.03, 0.15), (0.05, 0.30)):
        dense = dataclasses.replace(cfg.dense, baseline=baseline)
        try:
            stereo = [stereo_depths(ph.images, ph.camera.K, ph.camera.radial, ph.poses, dense) for ph in sets]
            most_pairs = [max(m, len(s)) for m, s in zip(most_pairs, stereo, strict=True)]
            if cfg.surface == "poisson":  # one set (checked before)
                return _Surface(clean_mesh(fuse(stereo[0], dense), cfg.clean), dense, len(stereo[0]))
            return _carve(cfg, sets, stereo, dense)
        except UserError as e:
            failure = e
    for ph, n in zip(sets, most_pairs, strict=True):
        if n < len(ph.names) / 3:  # a capture of 48 photos in two rings of 24 makes 26-30 pairs
            raise UserError(
                f"stereo matched only {n} neighbour pairs among the {len(ph.names)} photos of {ph.folder}, too "
                "few to make the object's surface; take 24 or more views a ring, so that neighbours stand "
                f"{100 * cfg.dense.baseline[0]:.0f}-{100 * cfg.dense.baseline[1]:.0f} cm apart and look within "
                f"{cfg.dense.max_axis_angle_deg:.0f} degrees of each other"
            ) from None
    raise failure


def _carve(cfg: ReconstructConfig, sets: list[_Photos], stereo: list, dense: DenseConfig) -> _Surface:
    """The visual hull of every photo's silhouette, carved by the stereo free space, closed on the board."""
    from reconstruct.clean import finish, object_part
    from reconstruct.dense import agreeing, fuse
    from reconstruct.hull import (
        PhotoSet,
        board_hull,
        carve_sets,
        seeds_from_others,
        set_silhouettes,
        snap_to_stereo,
        stereo_cover,
    )

    photo_sets, prints, board_facts = [], [], []
    for ph, depths in zip(sets, stereo, strict=True):
        failure = None
        try:
            points = np.asarray(object_part(fuse(depths, dense), cfg.clean).vertices)
        except UserError as e:
            points, failure = np.zeros((0, 3)), e
        # The free space and the stereo-held voxels come from the depths that other maps do not refute (a
        # striped can's depths one stripe off carved a quarter of it away); the seeds from all of them (the
        # silhouettes of a glossy bottle held its neck by its few, rough stereo points).
        carving, confirmed = depths, None
        if dense.agree_maps > 0:
            carving = agreeing(depths, dense)
            # The finished mesh is checked against the stereo surface the views confirm: against every depth,
            # a mesh the check made right (a red ball, F@2mm 0.79 -> 0.93) was called 63% off its stereo.
            with contextlib.suppress(UserError):
                confirmed = np.asarray(object_part(fuse(carving, dense), cfg.clean).vertices)
            if cfg.hull.free_from_confirmed and dense.keep_unchecked:
                # Free space and held voxels from the depths other maps confirm; the check above keeps its own.
                carving = agreeing(depths, dataclasses.replace(dense, keep_unchecked=False))
        ps = PhotoSet(
            ph.images, ph.camera.K, ph.camera.radial, ph.poses, carving, points, ph.board, confirmed_points=confirmed
        )
        # Where stereo saw little of the object (a plain grey block, a black remote), the board's print holds
        # it: its certain core seeds the silhouettes, sets the box and is never carved by a silhouette.
        found = board_hull(ps, cfg.hull) if cfg.hull.board_core_below > 0 else None
        cover = None if found is None else stereo_cover(found.core, found.voxel, points)
        # Not in place of stereo pairs: a set too sparse to pair is refused (_surface says how to photograph it).
        paired = len(depths) >= len(ph.names) / 3
        used = found is not None and paired and len(found.core) >= 100 and cover < cfg.hull.board_core_below
        if used:
            ps = dataclasses.replace(ps, board_core=found.core)
        elif failure is not None:
            raise failure
        photo_sets.append(ps)
        prints.append(None if found is None else found.prints)
        board_facts.append(
            None
            if found is None
            else {"core_voxels": len(found.core), "stereo_cover": round(cover, 4), "core_used": bool(used)}
        )
    registration = height = None
    if len(photo_sets) == 1:
        masks = [set_silhouettes(photo_sets[0], cfg.hull, prints=prints[0])]
    else:
        registration, height = _register_second_set(cfg, photo_sets)
        photo_sets[1] = dataclasses.replace(photo_sets[1], world_from_set=height.first_from_second)
        # ... then every photo's silhouette, seeded by both sets' stereo surfaces.
        masks = [
            set_silhouettes(ps, cfg.hull, seeds=seeds_from_others(photo_sets, k), prints=prints[k])
            for k, ps in enumerate(photo_sets)
        ]
    hull, silhouettes = carve_sets(photo_sets, cfg.hull, silhouettes=masks)
    lowered = hull.metadata.get("top_lowered")
    confirmed_points = np.concatenate([ps.world_points(confirmed=True) for ps in photo_sets])
    hull, snap = snap_to_stereo(hull, confirmed_points, cfg.hull)
    solid = finish(hull, cfg.clean)
    # Off the surface: what the views confirm. Support: any depth (the confirmed ones alone left 63% of the
    # two-set cola's good mesh "unsupported", over the 60% bound).
    solid, agreement = settle_on_stereo(
        solid, confirmed_points, np.concatenate([ps.world_points() for ps in photo_sets]), cfg, len(photo_sets)
    )
    return _Surface(
        solid, dense, len(stereo[0]), silhouettes, registration, height, agreement, board_facts, snap, lowered
    )


def _stereo_agrees(agreement: dict, cfg: ReconstructConfig) -> bool:
    """Whether the solid's stereo lies on it (at most ``max_stereo_off_surface`` of the points off it)."""
    off = agreement.get("stereo_off_surface")
    return off is not None and off <= cfg.max_stereo_off_surface


def settle_on_stereo(
    solid, confirmed: np.ndarray, support: np.ndarray, cfg: ReconstructConfig, sets: int = 1
) -> tuple[object, dict]:
    """(the solid, its agreement with the stereo: :func:`reconstruct.evaluate.stereo_agreement` of ``confirmed``
    (N, 3), with ``support`` (M, 3) any depth). With ``HullConfig.inset_to_stereo``, a solid that agrees with its
    stereo (``max_stereo_off_surface``) and has it a median depth inside, up to ``max_stereo_depth_inside_mm``,
    comes back moved inward by that depth, checked again; ``inset_mm`` in the agreement says by how much. A deeper
    median is more than the carving leaves (a free-space margin): the silhouettes are too wide (a realistic
    capture's fine box, 3 mm a side, had 0.76 mm), and the solid stays as it is, with its warning. One photo set
    only (``sets``): with two, the second set's stereo is placed by an estimated registration, and the offset took
    the two-set handset of tests/test_reconstruct_run.py to a 5.2% volume error (its bound: 4%)."""
    from reconstruct.clean import finish
    from reconstruct.evaluate import stereo_agreement
    from reconstruct.hull import inset

    agreement = stereo_agreement(confirmed, solid, support=support)
    inside = agreement.get("median_stereo_depth_inside_mm")
    if not cfg.hull.inset_to_stereo or sets != 1 or not _stereo_agrees(agreement, cfg):
        return solid, agreement
    if not 0 < (inside or 0) <= cfg.max_stereo_depth_inside_mm:
        return solid, agreement
    depth = inside / 1000
    solid = finish(inset(solid, depth), cfg.clean)
    return solid, {**stereo_agreement(confirmed, solid, support=support), "inset_mm": round(1000 * depth, 3)}


def _register_second_set(cfg: ReconstructConfig, photo_sets: list):
    """(registration, height): the upside-down set's hull registered to the first set's, then its height
    and turn set by the texture both sets see."""
    from reconstruct.hull import carve_sets, set_silhouettes
    from reconstruct.sides import refine_height, register_second_set, surface_points

    # Each set's own hull, from every other photo's silhouette (enough to register them), ...
    # Their tops as the silhouettes bound them (no lower_tops): the registration was measured on those hulls.
    single, quick = [], dataclasses.replace(cfg.hull, stereo_keep=0.0, lower_tops=False)
    for ps in photo_sets:
        half = dataclasses.replace(ps, poses={n: ps.poses[n] for n in sorted(ps.poses)[::2]})
        single.append(carve_sets([half], quick, silhouettes=[set_silhouettes(half, quick)])[0])
    registration = register_second_set(surface_points(single[0]), surface_points(single[1]), cfg.register)
    height = refine_height(
        (photo_sets[0].stereo, photo_sets[0].object_points),
        (photo_sets[1].stereo, photo_sets[1].object_points),
        registration.first_from_second,
        np.asarray(single[0].center_mass)[:2],
        cfg.register,
    )
    return registration, height


def _texture(cfg: ReconstructConfig, sets: list[_Photos], surface: _Surface):
    """The texture atlas baked from every photo of both sets."""
    from reconstruct.texture import bake_texture

    first, more = sets[0], []
    if surface.height is not None:
        tf = surface.height.first_from_second
        second = sets[1]
        more = [(second.images, second.camera.K, second.camera.radial, {n: tf @ p for n, p in second.poses.items()})]
    return bake_texture(
        surface.solid, first.images, first.camera.K, first.camera.radial, first.poses, cfg.texture, more=more
    )


def surface_warnings(
    agreement: dict | None, cfg: ReconstructConfig, board_core: bool = False, lowered: dict | None = None
) -> list[str]:
    """What the surface's agreement with its stereo (:func:`reconstruct.evaluate.stereo_agreement`) says is
    likely wrong, one sentence each; none when it is within ``cfg``'s bounds. ``board_core``: the board's
    print held part of the shape (where stereo saw little), which the unsupported surface then comes from."""
    if not agreement:
        return []
    out = []
    off, bare, tol = agreement["stereo_off_surface"], agreement["surface_unsupported"], agreement["tolerance_mm"]
    if not _stereo_agrees(agreement, cfg):
        share = "no" if off is None else f"{100 * off:.0f}% of the"
        out.append(
            f"{share} stereo surface points lie more than {tol:g} mm from the mesh (bound "
            f"{100 * cfg.max_stereo_off_surface:.0f}%): the mesh and its stereo disagree, so part of the object "
            "may be missing or carved too deep (or gloss misled the stereo); compare the mesh with the photos"
        )
    inside = agreement.get("median_stereo_depth_inside_mm")
    if _stereo_agrees(agreement, cfg) and inside is not None and inside > cfg.max_stereo_depth_inside_mm:
        out.append(
            f"the stereo surface lies a median {inside:.2f} mm inside the mesh (bound "
            f"{cfg.max_stereo_depth_inside_mm:g} mm): the mesh is likely too large all round, its silhouettes "
            "wider than the object (a background much like the object, or photos at different exposures: lock "
            "the exposure); compare its size with the object's"
        )
    # Photos from above bound a plain top by a roof; HullConfig.lower_tops takes it down to the flattest surface
    # the silhouettes allow, which is right for a flat top and too low for a round one.
    moved = lowered is not None and lowered.get("max_mm", 0) > 2 * tol / 3  # it came down, or would have
    down, round_top = moved and not lowered.get("undone"), moved and bool(lowered.get("undone"))
    roof = (
        f"the top, which no stereo held, was lowered by up to {lowered['max_mm']:.0f} mm to the flattest surface the "
        "silhouettes allow (right for a flat top such as a box's; a plain round top, a ball's or a fruit's, comes "
        "out flattened: rerun with --plain-tops roof to keep the silhouettes' bound)"
        if down
        else "the top, which no stereo held, keeps the silhouettes' bound: lowering it bared the silhouettes as a "
        "round top does (a flat plain top may stand a little high)"
        if round_top
        else "photos from above make a plain top rise to a roof"
    )
    top = agreement.get("top_unsupported")
    if bare <= cfg.max_surface_unsupported and top is not None and top > cfg.max_surface_unsupported:
        out.append(
            f"{100 * top:.0f}% of the mesh's upward-facing surface has no stereo point within {tol:g} mm (bound "
            f"{100 * cfg.max_surface_unsupported:.0f}%): a plain top comes from the silhouettes alone, and {roof}; "
            "photograph it with some texture on its top (stickers, tape) or add a ring of photos from lower angles"
        )
    if bare > cfg.max_surface_unsupported:
        head = (
            f"{100 * bare:.0f}% of the mesh has no stereo point within {tol:g} mm (bound "
            f"{100 * cfg.max_surface_unsupported:.0f}%): "
        )
        if board_core:
            out.append(
                head
                + "that surface comes from the board's print and the silhouettes alone, so concavities are "
                + ("filled, and " + roof if down or round_top else "filled and a plain top may rise to a roof")
                + "; photograph it with some texture on it (stickers, tape) or add a ring of photos from lower angles"
            )
        else:
            out.append(
                head + "that surface comes from the silhouettes alone, so concavities are filled and plain walls "
                "may be off"
                + (", and " + roof if down or round_top else "")
                + "; photograph it with more texture or light"
            )
    return out


def _facts(cfg: ReconstructConfig, sets: list[_Photos], surface: _Surface, textured, colour, times: dict) -> dict:
    """asset.json's record of the reconstruction."""
    from graspkit.provenance import to_jsonable

    first = sets[0]
    sfm, alignment, camera = first.sfm, first.alignment, first.camera
    facts = {
        "source": f"reconstructed from {len(first.names)} photos by reconstruct run",
        "license": "CC0-1.0",
        "reconstruction": {
            "photos": len(first.names),
            "registered": len(first.poses),
            "sfm_points": len(sfm.points),
            "reprojection_error_px": round(sfm.mean_reprojection_error, 4),
            "board_views": alignment.n_views,
            "board_views_rejected": alignment.rejected,
            "board_centre_residual_mm": round(1000 * alignment.centre_residual_m, 3),
            "metric_scale": round(alignment.similarity.scale, 6),
            "board_adjustment": _adjustment_facts(first.adjustment),
            "focal_px": round(float(camera.K[0, 0]), 3),
            "radial": round(camera.radial, 6),
            "stereo_pairs": surface.pairs,
            "surface": cfg.surface,
            "silhouettes": surface.silhouettes,
            "stereo_baseline_m": list(surface.dense.baseline),
            "seconds": {k: round(v, 1) for k, v in times.items()},
            "colour_rgb": [round(c, 4) for c in colour],
            "texture_px": cfg.texture.size,
            "texture_seen_fraction": round(textured.seen_fraction, 4),
            "surface_check": surface.agreement,
            "board_hull": surface.board_hull,
            "stereo_snap": surface.snap,
            "top_lowered": surface.top_lowered,
        },
        "reconstruct_config": to_jsonable(cfg),  # the resolved ReconstructConfig the run used
    }
    # The board's print warns through the final surface check only: a set's own stereo cover (its board core's
    # shell) said "stereo saw only 5%" of the two-set cola, whose mesh both sets' stereo support (F@2mm 0.98).
    core = any(b and b["core_used"] for b in surface.board_hull or [])
    warnings = surface_warnings(surface.agreement, cfg, board_core=core, lowered=surface.top_lowered)
    if warnings:
        facts["warnings"] = warnings
    if surface.registration is not None:
        second, registration, height = sets[1], surface.registration, surface.height
        facts["reconstruction"]["turned_over"] = {
            "photos": len(second.names),
            "registered": len(second.poses),
            "sfm_points": len(second.sfm.points),
            "board_views": second.alignment.n_views,
            "metric_scale": round(second.alignment.similarity.scale, 6),
            "board_adjustment": _adjustment_facts(second.adjustment),
            "registration_fitness": round(registration.fitness, 4),
            "registration_rms_mm": round(1000 * registration.rms_m, 3),
            "height_from_texture": {
                "sift_matches": height.matches,
                "agreeing": height.inliers,
                "offset_mm": round(1000 * height.offset_m, 3),
                "turn_deg": round(float(np.degrees(height.turn_rad)), 3),
            },
            "first_from_second": np.round(height.first_from_second, 7).tolist(),
        }
    return facts


def _steps(cfg, photos, out, known_poses, board, sets: list[_Photos], surface: _Surface, textured) -> list[str]:
    """The README's provenance: what each stage did, with its figures."""
    first = sets[0]
    sfm, alignment, names, adjustment = first.sfm, first.alignment, first.names, first.adjustment
    dense, solid = surface.dense, surface.solid
    pose_note = f" (known camera poses from {Path(known_poses).name}, not SfM)" if known_poses else ""
    steps = [
        f"`reconstruct run {photos} --name {cfg.name} --out {out}`{pose_note}: {len(names)} photos of the object standing on a "
        f"{board.squares_x}x{board.squares_y} ChArUco board ({board.square_length * 1000:.0f} mm squares).",
        f"pycolmap SfM on the CPU: {len(first.poses)}/{len(names)} photos registered, {len(sfm.points)} points, "
        f"reprojection error {sfm.mean_reprojection_error:.2f} px.",
        f"Metric scale, up axis and ground plane from the board seen in {alignment.n_views} photos "
        + (f"({alignment.rejected} more gave a board pose that disagreed, left out) " if alignment.rejected else "")
        + f"(camera centres agree within {1000 * alignment.centre_residual_m:.1f} mm RMS)"
        + (
            f"; then a bundle adjustment with the board's {adjustment.corners} corners fixed at their printed "
            f"positions ({adjustment.observations} sightings, each weighted {cfg.board_weight}x): corner error "
            f"{adjustment.corner_error_before_px:.2f} -> {adjustment.corner_error_after_px:.2f} px, focal "
            f"length {adjustment.focal_before_px:.1f} -> {adjustment.focal_after_px:.1f} px."
            if adjustment
            else "."
        ),
        f"Dense: OpenCV StereoSGBM on {surface.pairs} rectified neighbour pairs, fused in an Open3D TSDF "
        f"(voxel {cfg.dense.voxel * 1000:.1f} mm, baselines {dense.baseline[0] * 100:.0f}-{dense.baseline[1] * 100:.0f} cm).",
        (
            f"Surface: the visual hull of {surface.silhouettes} GrabCut silhouettes (seeded by the stereo surface and the "
            f"board), carved by the stereo free space up to the first surface stereo holds "
            f"({cfg.hull.voxel * 1000:.1f} mm voxels), marching cubes"
            if cfg.surface == "hull"
            else f"Surface: Poisson (depth {cfg.clean.poisson_depth}) on the fused stereo"
        )
        + f"; cut and capped on the board plane, decimated to {len(solid.faces)} faces, watertight. "
        f"Texture: a {cfg.texture.size}x{cfg.texture.size} xatlas atlas baked from the photos (each texel from the "
        f"photos that see it, weighted by the squared cosine of the view; {100 * textured.seen_fraction:.0f}% of "
        "the texels seen, the rest from the nearest seen texel).",
        f"CoACD (threshold {cfg.coacd_threshold}, {cfg.coacd_iterations} search iterations"
        + (f", on a {cfg.coacd_faces}-triangle decimation of the solid" if cfg.coacd_faces else "")
        + f"), mass and inertia at {cfg.density:.0f} kg/m^3.",
    ]
    if surface.registration is not None:
        steps.insert(4, _underside_step(cfg, sets[1], surface))
    return steps


def _underside_step(cfg: ReconstructConfig, second: _Photos, surface: _Surface) -> str:
    registration, height = surface.registration, surface.height
    return (
        f"Underside: {len(second.names)} more photos of the object upside down (`--turned-over {second.folder}`), "
        f"{len(second.poses)} registered, the same SfM and board; their visual hull registered to the first "
        f"set's (Open3D ICP over {cfg.register.turns} turns: {100 * registration.fitness:.0f}% of its surface within "
        f"{cfg.register.fine * 1000:.0f} mm, {1000 * registration.rms_m:.2f} mm RMS); "
        + (
            f"its height and turn then set by the texture both sets see ({height.inliers} of {height.matches} "
            f"SIFT matches agreeing: {1000 * height.offset_m:+.2f} mm, {np.degrees(height.turn_rad):+.1f} deg)"
            if height.inliers >= cfg.register.min_feature_matches
            else f"too few SIFT matches of the texture agreed ({height.inliers} of {height.matches}) to correct "
            "its height and turn"
        )
        + "; then both sets carve one grid, each set's silhouettes seeded by both sets' stereo surfaces."
    )


def _capture_placement(photos: Path) -> np.ndarray | None:
    """The world_from_object (4, 4) of a `reconstruct capture` photo set (its ``cameras.json``), else None."""
    record = photos / "cameras.json"
    if not record.is_file():
        return None
    try:
        m = np.asarray(json.loads(record.read_text()).get("world_from_object"), float)
    except (OSError, ValueError, TypeError, AttributeError):
        return None
    return m if m.shape == (4, 4) and np.isfinite(m).all() else None


def _compare_to_reference(solid, reference: Path, facts: dict, placed: np.ndarray | None) -> str:
    """Record the surface's quality against ``reference`` in ``facts`` (placed by ``placed``, the capture's
    pose of it in the asset's frame, when known); returns the README line."""
    from graspkit.meshes import load_mesh
    from reconstruct.evaluate import EvalConfig, reference_metrics

    ref = load_mesh(reference)
    metrics = reference_metrics(solid, ref, reference.name, EvalConfig(), placed)
    warnings = metrics.pop("warnings", [])
    facts["quality_vs_reference"] = {k: (round(v, 4) if isinstance(v, float) else v) for k, v in metrics.items()}
    if warnings:
        facts["warnings"] = [*facts.get("warnings", []), *warnings]
    return (
        f"Against the reference {reference.name}: Chamfer {metrics['chamfer_mm']:.2f} mm, "
        f"F@2mm {metrics['fscore_2mm']:.3f}, F@5mm {metrics['fscore_5mm']:.3f}, "
        f"volume error {100 * metrics['volume_error']:.1f}%."
    )


def _write(
    cfg: ReconstructConfig, sets: list[_Photos], surface: _Surface, textured, facts, steps, out: Path, replace: bool
) -> None:
    """The asset folder (atomically, by assets.mjcf.write_asset): meshes, hulls, MJCF, README, asset.json."""
    from assets.mjcf import AssetSpec, Material, write_asset

    names = sets[0].names
    spec = AssetSpec(
        name=cfg.name,
        category_id=CATEGORY_IDS.get(cfg.name, 0),
        density=cfg.density,
        friction=cfg.friction,
        description=f"{cfg.name}, reconstructed from {len(names)} photos on a ChArUco board"
        + (f" and {len(sets[1].names)} of it upside down" if len(sets) > 1 else ""),
        coacd_threshold=cfg.coacd_threshold,
        coacd_max_hulls=cfg.coacd_max_hulls,
        # A reconstructed surface is bumpier than a procedural one, and its hulls cover a little more
        # (1.15 on the 48-view test capture of the cola, against 1.03 for the procedural can).
        hull_volume_ratio_max=1.2,
        # Dents of a few tenths of a millimetre made CoACD cut a reconstructed ball into 16 parts in 117 s.
        single_hull_within=cfg.single_hull_within,
        coacd_iterations=cfg.coacd_iterations,
        coacd_faces=cfg.coacd_faces,
        coacd_preprocess="off",  # the solid is watertight (write_asset checks): CoACD's remesh only slowed and grew it
    )
    material = Material(rgba=(1.0, 1.0, 1.0, 1.0), specular=0.3, shininess=0.3, texture=textured.texture)
    write_asset(
        spec,
        surface.solid,
        [(cfg.name, textured.vertices, textured.faces, textured.uv, cfg.name)],
        {cfg.name: material},
        out,
        steps,
        # The stage times differ from run to run: beside asset.json, which the same photos make the same.
        extra_facts={**facts, "reconstruction": {k: v for k, v in facts["reconstruction"].items() if k != "seconds"}},
        extra_files={"timing.json": {"seconds": facts["reconstruction"]["seconds"]}},
        replace=replace,
    )

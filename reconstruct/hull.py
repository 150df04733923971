"""The object as a visual hull carved further by the stereo free space: a closed surface where stereo has holes.

SGBM finds little on plain paint (the cola's red, the handset's dark plastic): on the 48-view test capture
of the cola the fused stereo surface came within 2 mm of only half the can, and Poisson invented the rest.
The silhouettes hold what stereo misses, and the stereo holds what silhouettes miss (concavities seen
from above, such as the recessed lid of a can):

1. **Silhouettes** (OpenCV GrabCut, one per photo) seeded by geometry, not by hand: definite object where
   the fused stereo surface projects (eroded), definite background outside the projected box of the object
   grown by ``margin``, and where stereo saw the board plane (within ``board_tol``); GrabCut's colour
   models decide the rest. Where the photo shows the board's printed pattern at the very pixels where
   the board plane would show it (:func:`board_print_mask`: the board's picture projected through the
   camera, matched by local normalised cross-correlation), the pixel is background for certain and is
   left out of the silhouette: this is how the board seen through a gap (under a handset's bar) leaves
   the silhouette, where GrabCut would take dark squares beside a dark object for the object.
2. **Carving** on a voxel grid (``voxel``) over the object's box: a voxel stays when at most
   ``max_misses`` of the photos that see it put it outside their silhouette (one bad silhouette then
   does not cut the object), and when fewer than ``free_votes`` stereo depth maps see it more than
   ``free_margin`` in front of their surface (free space). Silhouettes do not carve what stereo saw:
   voxels up to ``stereo_keep`` behind the surface of ``free_votes`` depth maps. With one photo set, a
   depth map frees a ray only up to the first of those voxels (or the board's core) that the silhouettes
   keep too: a depth more than ``free_stop_tolerance`` beyond it sees through a surface other maps hold, so
   it is a false match (``free_stops_at_held``). A striped can's depths one stripe off carved a quarter of
   it away. With two sets free space is as before. Then a top that no stereo holds comes down to the
   flattest surface the silhouettes allow (``lower_tops``): photos from above bound a plain flat top by a roof.
3. **Surface**: the occupancy smoothed by a Gaussian (``smooth`` voxels) and its 0.5 level by marching
   cubes (scikit-image), closed on the board plane z = 0: watertight by construction; then ``taubin``
   iterations of Taubin smoothing (trimesh), which keep the volume.

A visual hull cannot see a concavity that no photo looks into, nor what the board hides (a can's domed
bottom, the underside of a handset's bar): those come out filled, unless a second photo set of the object
upside down (``carve_sets``, registered by ``reconstruct.sides``) carves them. Then each set's silhouettes
are seeded by both sets' stereo surfaces (:func:`seeds_from_others`). Frames: world = board frame, metres, z up; poses world_from_camera
(4, 4), OpenCV camera frame; pixels (x, y).
"""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path
from typing import TYPE_CHECKING

import cv2
import numpy as np

from graspkit.charuco import BoardConfig
from graspkit.errors import UserError
from reconstruct.dense import StereoDepth, project_points
from reconstruct.photos import read_photo

if TYPE_CHECKING:
    import trimesh


@dataclass(frozen=True)
class HullConfig:
    voxel: float = 0.001  # metres
    # metres around the fused object's box: the voxel grid, and GrabCut's unknown band (beyond it is
    # background). 20 mm, not 10: a photo set's own stereo may miss an end of the object (that of the
    # upside-down handset's ear piece by ~20 mm), and its silhouettes then cut the end off.
    margin: float = 0.02
    max_misses: int = 1  # photos whose silhouette may leave out a voxel that is kept
    # metres in front of a stereo surface that count as free space. 1 mm, not 2: the upside-down handset's
    # underside is carved by stereo alone and stopped this far short (SfM poses: F@2 0.907 -> 0.921);
    # the cola alone 0.906 -> 0.909.
    free_margin: float = 0.001
    free_votes: int = 2  # stereo depth maps that must see a voxel as free to carve it
    # metres behind a stereo surface (along its rays) that no silhouette carves when ``free_votes`` maps
    # see it so: GrabCut gives a can's bright rim to the bright wall behind it in the low views, and the
    # rim came out 2-3 mm low. Measured on the carve inputs of the benchmark capture of the can with printed
    # ends (two sets, no smoothing): F@2 0.954 -> 0.964 (1 mm: 0.958, 3 mm: 0.948, stereo's errors then
    # stay); its upright set alone 0.936 -> 0.945; the benchmark handset 0.969 -> 0.969. It roughens the
    # can's wall (median normal error 5.8 -> 7.9 deg): ``taubin`` smooths it.
    stereo_keep: float = 0.002
    # Free space ends at the first voxel stereo or the board's core holds along a ray (module docstring, step 2).
    # The benchmark (SfM poses): the striped can F@2mm 0.634 -> 0.815 (volume error 21% -> 7%), the other nine
    # within -0.001 / +0.005, held out +0.013 / +0.029 (docs/results-reconstruct.md, 2026-12-21).
    free_stops_at_held: bool = True
    free_stop_tolerance: float = 0.003  # metres
    board_tol: float = 0.0015  # metres: stereo points this near the board plane seed the background
    grabcut_iterations: int = 5
    # The board's print (board_print_mask): a pixel shows it when, in a window of print_window px, the
    # projected print has contrast (std > print_contrast, of the black-white range) and correlates with the
    # photo (NCC > print_ncc), and the pixel's grey lies within print_tol (of the range) of the print's.
    # Measured on the 48-view cola capture (true poses): no pixel of the can was taken for the board.
    print_window: int = 9
    print_contrast: float = 0.15
    print_ncc: float = 0.8
    print_tol: float = 0.1
    # The print hull (board_hull): voxel step, height (metres), the photos through which the print must show to
    # free a voxel, the photos that must see it over the board, and the core's erosion (voxels). One photo
    # frees: the print mask never took a pixel of an object for the board. On the benchmark's plain block (48
    # photos, true poses) the core with 2 was 98.7% inside it (6 mm out at worst), with 1 all inside.
    board_hull_voxel: float = 0.0025
    board_hull_height: float = 0.25
    board_hull_free: int = 1
    board_hull_views: int = 3
    board_hull_erode: int = 2
    # Use the print hull's core where stereo's surface comes within 10 mm of less than this fraction of the
    # core's outer voxels (0: never). Set before any benchmark run looked at it.
    board_core_below: float = 0.5
    smooth: float = 1.0  # Gaussian sigma of the occupancy, voxels
    # Taubin iterations on the surface (0: none). 10 iterations on the same carve inputs: the printed-ends can
    # (two sets) F@2 0.964 -> 0.962 and median normal error on its wall 7.9 -> 4.6 deg; the benchmark
    # handset F@2 0.969 -> 0.972, 11.4 -> 7.6 deg.
    taubin: int = 10
    max_voxels: int = 20_000_000
    # Free space stops ``free_margin`` in front of the stereo surface, so where stereo carved the object its hull
    # stands up to that far proud (boxes of the benchmark: the stereo a median 0.4-0.5 mm inside their meshes,
    # volume +5.5-10%). Each vertex with ``snap_points`` or more confirmed stereo points within ``snap_radius``
    # moves along its normal by their median offset (at most free_margin + voxel); the offsets are then averaged
    # over ``snap_spread`` rings of neighbours so that the mesh does not step where support ends. 0: off.
    # Off: at 3 mm on the benchmark (2026-12-23) the fine-texture box went F@2mm 0.992 -> 0.994, Chamfer 0.77 ->
    # 0.46 mm, volume +5.5% -> +2.2%, but the striped can 0.815 -> 0.811 (Chamfer 1.27 -> 1.36 mm), the cube and
    # the pen rougher (Chamfer +0.03 mm), the worst (the remote) 0.6342 -> 0.6341 (docs/results-reconstruct.md).
    snap_radius: float = 0.0
    snap_points: int = 6
    snap_spread: int = 3
    # One offset for the whole surface instead of one a vertex: where the finished solid agrees with its confirmed
    # stereo (the run's own check, ReconstructConfig.max_stereo_off_surface) and that stereo lies a median depth
    # inside it, every vertex moves inward along its normal by that median, where it is no deeper than the bias
    # free space leaves (ReconstructConfig.max_stereo_depth_inside_mm; deeper, the run warns of a mesh too large
    # all round). A median of thousands of points, not of the few near a vertex. On the benchmark
    # (2026-12-23, docs/results-reconstruct.md) it moved the eight objects whose stereo agrees by 0.01-0.53 mm:
    # cereal box F@2mm 0.924 -> 0.965, volume error 6.5% -> 2.1%; held out, the striped box 0.825 -> 0.868, the
    # carton's volume 6.0% -> 1.8%; the seven it leaves (stereo that disagrees, or lies outside) are not touched.
    inset_to_stereo: bool = True
    # GrabCut's object colours shared between the photos of a set: a plain light top (the benchmark's grey block)
    # stands against the board in the high views and is kept there, but against the light table in the low ones,
    # where GrabCut had seen only the sides' colours and gave it to the background. With this, a second pass
    # seeds each photo's object model with the colours every photo shows for certain (inside its first-pass
    # silhouette, eroded, where the board lies behind and its print is not seen). The whole benchmark
    # (2026-12-24, docs/results-reconstruct.md): the block F@2mm 0.778 -> 0.871 (volume 18.8% -> 9.7%), the worst
    # object (the remote) 0.634 -> 0.665 but its volume 17.5% -> 20.0%, five others 0.0001-0.0012 lower; held out,
    # the worst (the striped box) 0.867 -> 0.871. Realistic captures: the library's worst 0.571 -> 0.670 (the block's
    # volume 43.7% -> 4.6%), held out the worst 0.8596 -> 0.8579.
    shared_colours: bool = True
    shared_colours_max: int = 2560
    # Free space (and the voxels stereo holds) only from depths that another map confirms, where the multi-view
    # check runs (DenseConfig.agree_maps): a depth no other map can check is left out of the carve, not only one
    # that another refutes; the surface check keeps its own depths (reconstruct.pipeline._carve). SGBM fills a
    # plain red ball with the disparity of its outline, 14-20 mm behind its front, and those depths dig dents of
    # 4 mm (F@2mm 1.000 from the silhouettes alone, 0.933 carved). Off: on the benchmark (2026-12-24) the ball
    # 0.934 -> 0.959 and the library median 0.947 -> 0.960, but the worst object (the remote) 0.6646 -> 0.6633 and
    # every held-out object lower (the textured checker jar 0.929 -> 0.920; docs/results-reconstruct.md).
    free_from_confirmed: bool = False
    # Tops that no stereo holds lowered to the smoothest surface the silhouettes allow (:func:`_lower_plain_tops`):
    # photos from 25-50 degrees up bound a plain flat top by a roof (the benchmark's remote: 31 mm over a 20 mm top,
    # 20 + 22.5 mm * tan 25 deg). The box filter's half-width (voxels), its steps at most, the pixel (pixels a side)
    # in which a silhouette must still see a voxel, the pixels taken off each silhouette's edge first, and the
    # photos in which a dropped voxel may leave such a pixel bare. Silhouettes hold a round top only to about a
    # pixel, so it comes down too (the plain red ball's upper half), unless ``top_round_bare`` undoes it. The benchmark (2026-12-24,
    # docs/results-reconstruct.md), off -> on: remote F@2mm 0.665 -> 0.867 (volume +20.0% -> +1.8%), block 0.871 ->
    # 0.971, the worst (the mug) 0.664 -> 0.670, median 0.947 -> 0.970, the red ball 0.934 -> 0.887; with 1
    # photo the ball keeps 0.925 and the remote gets 0.751, with 2-pixel cells and 1 photo 0.797 and 0.867. Held
    # out: the worst (the striped box) 0.871 -> 0.946, all five within every target. The run's warning says when
    # it lowered a top, and `reconstruct run --plain-tops roof` keeps the silhouettes' bound.
    lower_tops: bool = True
    top_radius: int = 4
    top_iterations: int = 600
    top_pixel: int = 1  # in cells about a voxel across, in each photo
    top_erode: int = 0  # pixels off each silhouette's edge before it holds a top (a silhouette a little too large)
    top_misses: int = 2  # photos in which a dropped voxel may leave a (coarse) silhouette pixel bare
    # The lowering undone where it left more than this many silhouette pixels bare per voxel it took: a flat top's
    # roof goes leaving next to none, a round top (a ball's, a ring's) leaves them along every outline. Benchmark
    # library (2026-12-24, docs/results-reconstruct.md): the flat tops that came down most 0.008-0.026 (the block,
    # the mug, the remote), the plain red ball 0.136; a top lowered by a few voxels only gives any ratio.
    top_round_bare: float = 0.07

    def __post_init__(self) -> None:
        if not 0.0002 <= self.voxel <= 0.01:
            raise UserError(f"--hull-voxel-mm must be 0.2-10, got {self.voxel * 1000:.2f}")


BOARD_EDGE = 0.005  # metres inside the board's edge: nearer it, the print is not compared and colours not taken


def _splat(uv: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    """(H, W) uint8: 1 where a pixel holds one of the projected points."""
    h, w = shape
    ok = np.isfinite(uv).all(axis=1)
    p = np.round(uv[ok]).astype(int)
    p = p[(p[:, 0] >= 0) & (p[:, 0] < w) & (p[:, 1] >= 0) & (p[:, 1] < h)]
    out = np.zeros(shape, np.uint8)
    out[p[:, 1], p[:, 0]] = 1
    return out


PRINT_PX_PER_M = 2000  # resolution of the board picture that photos are compared with (0.5 mm texels)


@lru_cache(maxsize=4)
def _print_pyramid(board: BoardConfig) -> tuple[np.ndarray, ...]:
    """The board's picture (albedo 0-1, ``PRINT_PX_PER_M``), blurred for texel footprints of 1, 2, 4, 8."""
    w, h = board.size
    img = (
        cv2.resize(
            board.image(), (round(w * PRINT_PX_PER_M), round(h * PRINT_PX_PER_M)), interpolation=cv2.INTER_AREA
        ).astype(np.float32)
        / 255.0
    )
    return tuple(img if s == 1 else cv2.GaussianBlur(img, (0, 0), 0.5 * s) for s in (1, 2, 4, 8))


def board_print_mask(
    image: np.ndarray,
    K: np.ndarray,
    dist: np.ndarray,
    world_from_cam: np.ndarray,
    board: BoardConfig,
    cfg: HullConfig = HullConfig(),
) -> np.ndarray:
    """(H, W) bool: the pixels of a photo (H, W, 3 uint8 RGB) that show the board's print where the board
    plane z = 0 would show it, so that nothing stands between the camera and the board there.

    Each pixel's ray meets the board plane at a point of the print; the print, blurred by the pixel's
    footprint, gives the expected albedo; the photo's black and white levels are the medians over the board.
    A pixel shows the board when the expected pattern has contrast around it and correlates with the photo
    there, and its grey is near the expected one: a plain object in front of a plain square is never
    taken for the board, a gap through which the printed pattern shows always is."""
    h, w = image.shape[:2]
    grey = cv2.cvtColor(image, cv2.COLOR_RGB2GRAY).astype(np.float32)
    u, v = np.meshgrid(np.arange(w, dtype=np.float32), np.arange(h, dtype=np.float32))
    rays = cv2.undistortPoints(np.stack([u, v], -1).reshape(-1, 1, 2), K, dist).reshape(-1, 2)
    rays = np.concatenate([rays, np.ones((len(rays), 1), np.float32)], axis=1) @ world_from_cam[:3, :3].T
    c = world_from_cam[:3, 3]
    with np.errstate(divide="ignore", invalid="ignore"):
        t = -c[2] / rays[:, 2]
    hit = c[:2] + t[:, None] * rays[:, :2]  # (N, 2) board-plane points (world x, y)
    bw, bh = board.size
    pyramid = _print_pyramid(board)
    mx = ((hit[:, 0] + bw / 2) * PRINT_PX_PER_M - 0.5).reshape(h, w).astype(np.float32)
    my = ((bh / 2 - hit[:, 1]) * PRINT_PX_PER_M - 0.5).reshape(h, w).astype(np.float32)
    ok = (t.reshape(h, w) > 0) & (mx >= 1) & (mx < pyramid[0].shape[1] - 2) & (my >= 1) & (my < pyramid[0].shape[0] - 2)
    if not ok.any():
        return np.zeros((h, w), bool)
    mx[~ok], my[~ok] = -10.0, -10.0
    footprint = np.hypot(*np.gradient(mx)) + np.hypot(*np.gradient(my))  # texels a pixel spans (about)
    level = np.clip(np.round(np.log2(np.maximum(footprint, 1.0))), 0, 3).astype(int)
    expected = np.zeros((h, w), np.float32)
    for k, blurred in enumerate(pyramid):
        band = ok & (level == k)
        if band.any():
            expected[band] = cv2.remap(blurred, mx, my, cv2.INTER_LINEAR)[band]
    inner = cv2.erode(ok.astype(np.uint8), np.ones((5, 5), np.uint8)) > 0
    black, white = grey[inner & (expected < 0.1)], grey[inner & (expected > 0.9)]
    if len(black) < 100 or len(white) < 100:
        return np.zeros((h, w), bool)
    b0, w0 = float(np.median(black)), float(np.median(white))
    if w0 - b0 < 20:  # no contrast: not a photo of this board
        return np.zeros((h, w), bool)
    win = (cfg.print_window, cfg.print_window)
    me, mg = cv2.boxFilter(expected, -1, win), cv2.boxFilter(grey, -1, win)
    ve = cv2.boxFilter(expected * expected, -1, win) - me * me
    vg = cv2.boxFilter(grey * grey, -1, win) - mg * mg
    ncc = (cv2.boxFilter(expected * grey, -1, win) - me * mg) / np.sqrt(np.maximum(ve * vg, 1e-9))
    shows = (
        inner
        & (np.sqrt(np.maximum(ve, 0.0)) > cfg.print_contrast)
        & (ncc > cfg.print_ncc)
        & (np.abs(grey - (b0 + (w0 - b0) * expected)) < cfg.print_tol * (w0 - b0))
    )
    return cv2.erode(shows.astype(np.uint8), np.ones((3, 3), np.uint8)) > 0


def _pixels(
    points: np.ndarray, K: np.ndarray, dist: np.ndarray, world_from_cam: np.ndarray, shape: tuple[int, int]
) -> tuple[np.ndarray, np.ndarray]:
    """(N, 2) int pixel (x, y) of each point (-1 where it does not project) and (N,) bool: inside the image."""
    h, w = shape
    uv = project_points(points, K, dist, world_from_cam)
    inside = np.isfinite(uv).all(axis=1)
    p = np.where(inside[:, None], np.round(np.nan_to_num(uv)), -1).astype(int)
    inside &= (p[:, 0] >= 0) & (p[:, 0] < w) & (p[:, 1] >= 0) & (p[:, 1] < h)
    return p, inside


@dataclass(frozen=True)
class BoardHull:
    """What the board's print says of the object, with no help from stereo (:func:`board_hull`).

    ``core`` (M, 3): centres of the voxels (step ``voxel``, metres, the set's board frame) that fewer than
    ``board_hull_free`` photos see the print through, that every photo seeing them sees over the board, connected to the board and
    eroded by ``board_hull_erode`` voxels: inside the object, but for the roof that a visual hull leaves over
    a plain top (no photo sees the board through the space just above it). ``prints``: each photo's
    :func:`board_print_mask`. ``core`` is empty where it would cover most of the board (the print could not be
    confirmed: photos too small or blurred to match it)."""

    core: np.ndarray
    voxel: float
    prints: dict[str, np.ndarray]


def board_hull(ps: PhotoSet, cfg: HullConfig = HullConfig(), threads: int = 2) -> BoardHull | None:
    """The object from the board alone. A voxel over the board is free when ``board_hull_free`` photos or more
    see the board's print through it (:func:`board_print_mask`: nothing stands between the camera and the
    print there). What stays and is seen over the board by every photo that sees it (``board_hull_views`` at
    least) is the object and the band around it where the print is not confirmed; eroded, the core. Plain
    objects (a grey block, a black remote) give stereo nothing to fuse; the print still holds them. None when
    the set has no board or fewer than 3 photos can be read. ``threads``: photos whose print is matched at a
    time (the same result for any count)."""
    from scipy import ndimage

    if ps.board is None:
        return None
    bw, bh = ps.board.size
    step = cfg.board_hull_voxel
    axes = [
        np.arange(-bw / 2 + BOARD_EDGE, bw / 2 - BOARD_EDGE, step) + step / 2,
        np.arange(-bh / 2 + BOARD_EDGE, bh / 2 - BOARD_EDGE, step) + step / 2,
        np.arange(0.0, cfg.board_hull_height, step) + step / 2,
    ]
    shape = tuple(len(a) for a in axes)
    centres = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
    dist = np.array([ps.radial, 0.0, 0.0, 0.0, 0.0])
    free = np.zeros(len(centres), np.int16)
    over = np.zeros(len(centres), np.int16)  # photos that see the voxel with the board behind it
    beside = np.zeros(len(centres), bool)  # seen by a photo with something else behind it
    prints = {}
    alive = np.arange(len(centres))  # voxels that may still be the core: only these are projected

    def print_of(name: str) -> np.ndarray | None:
        image = read_photo(Path(ps.images) / name)
        return board_print_mask(cv2.cvtColor(image, cv2.COLOR_BGR2RGB), ps.K, dist, ps.poses[name], ps.board, cfg)

    names = sorted(ps.poses)
    with ThreadPoolExecutor(max(1, threads)) as pool:  # OpenCV releases the GIL: two photos at a time
        matched = dict(zip(names, pool.map(print_of, names), strict=True))
    for name in names:
        if (shows := matched[name]) is None:
            continue
        pose = ps.poses[name]
        prints[name] = shows
        h, w = shows.shape
        at = centres[alive]
        p, inside = _pixels(at, ps.K, dist, pose, (h, w))
        c = pose[:3, 3]
        with np.errstate(divide="ignore", invalid="ignore"):
            t = c[2] / (c[2] - at[:, 2])  # the ray from the camera through the voxel meets z = 0 at t
        hit = c[:2] + t[:, None] * (at[:, :2] - c[:2])
        on_board = (t > 0) & (np.abs(hit[:, 0]) < bw / 2 - BOARD_EDGE) & (np.abs(hit[:, 1]) < bh / 2 - BOARD_EDGE)
        over[alive] += inside & on_board
        beside[alive] |= inside & ~on_board
        seen = np.zeros(len(alive), bool)
        seen[inside] = shows[p[inside, 1], p[inside, 0]]
        free[alive] += seen
        alive = alive[(free[alive] < cfg.board_hull_free) & ~beside[alive]]  # the others cannot be the core
    if len(prints) < 3:
        return None
    held = ((free < cfg.board_hull_free) & (over >= cfg.board_hull_views) & ~beside).reshape(shape)
    labels, _ = ndimage.label(held, structure=np.ones((3, 3, 3)))
    standing = np.unique(labels[:, :, 0][labels[:, :, 0] > 0])  # parts that stand on the board
    if len(standing) == 0:
        return BoardHull(np.zeros((0, 3)), step, prints)
    sizes = ndimage.sum(held, labels, standing)
    part = labels == standing[int(np.argmax(sizes))]
    core = ndimage.binary_erosion(part, np.ones((3, 3, 3)), iterations=cfg.board_hull_erode)
    if core.any(axis=2).mean() > 0.5:
        # Over half the board: the print was not confirmed (photos too small, blurred or dim to match it), not
        # an object (the benchmark's cereal box, which hides much of the board, stands on 5% of it). No core
        # then, rather than the board for the object.
        return BoardHull(np.zeros((0, 3)), step, prints)
    return BoardHull(centres.reshape(*shape, 3)[core], step, prints)


def stereo_cover(core: np.ndarray, voxel: float, points: np.ndarray, within: float = 0.01) -> float:
    """The fraction of the core's outer voxels (those missing a neighbour) that have a point of ``points``
    (N, 3) within ``within`` metres: how much of the object the stereo surface saw (1 where ``core`` is
    empty)."""
    from scipy.spatial import cKDTree

    if not len(core):
        return 1.0
    counts = cKDTree(core).query_ball_point(core, 1.75 * voxel, return_length=True)
    shell = core[counts < 27]
    if not len(shell) or not len(points):
        return 0.0 if len(shell) else 1.0
    gap, _ = cKDTree(points).query(shell, distance_upper_bound=within)
    return float(np.isfinite(gap).mean())


def silhouette(
    image: np.ndarray,
    K: np.ndarray,
    dist: np.ndarray,
    world_from_cam: np.ndarray,
    object_points: np.ndarray,
    board_points: np.ndarray | None,
    box: tuple[np.ndarray, np.ndarray],
    cfg: HullConfig = HullConfig(),
    board_print: np.ndarray | None = None,
    colours: np.ndarray | None = None,
) -> np.ndarray:
    """(H, W) bool object mask of one photo (H, W, 3 uint8) by GrabCut, seeded as the module says;
    ``board_print``: :func:`board_print_mask` of the photo (background, and never in the mask); ``colours``
    (M, 3) uint8: more colours of the object (other photos'), given to GrabCut's object model as rows of
    certain object below the photo."""
    h, w = image.shape[:2]
    lo, hi = box
    corners = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])
    uv = project_points(corners, K, dist, world_from_cam)
    mask = np.full((h, w), cv2.GC_BGD, np.uint8)
    if not np.isfinite(uv).all():
        return np.zeros((h, w), bool)
    cv2.fillConvexPoly(mask, cv2.convexHull(np.round(uv).astype(np.int32)), cv2.GC_PR_BGD)
    if board_points is not None and len(board_points):
        board = _splat(project_points(board_points, K, dist, world_from_cam), (h, w))
        board = cv2.morphologyEx(board, cv2.MORPH_CLOSE, np.ones((3, 3), np.uint8))
        mask[board > 0] = cv2.GC_BGD
    seen = _splat(project_points(object_points, K, dist, world_from_cam), (h, w))
    seen = cv2.morphologyEx(seen, cv2.MORPH_CLOSE, np.ones((5, 5), np.uint8))
    if not seen.any():
        return np.zeros((h, w), bool)
    mask[seen > 0] = cv2.GC_PR_FGD
    if board_print is not None:
        mask[board_print] = cv2.GC_BGD
    mask[cv2.erode(seen, np.ones((7, 7), np.uint8)) > 0] = cv2.GC_FGD
    bgd, fgd = np.zeros((1, 65)), np.zeros((1, 65))
    if colours is not None and len(colours):
        rows = -(-len(colours) // w)
        patch = np.resize(colours.astype(np.uint8), (rows * w, 3)).reshape(rows, w, 3)
        image = np.concatenate([image, patch])
        mask = np.concatenate([mask, np.full((rows, w), cv2.GC_FGD, np.uint8)])
    cv2.setRNGSeed(0)  # GrabCut's k-means draws from OpenCV's global RNG: same photo, same silhouette
    cv2.grabCut(np.ascontiguousarray(image), mask, None, bgd, fgd, cfg.grabcut_iterations, cv2.GC_INIT_WITH_MASK)
    sil = np.isin(mask[:h], (cv2.GC_FGD, cv2.GC_PR_FGD))
    return sil if board_print is None else sil & ~board_print


@dataclass(frozen=True)
class PhotoSet:
    """One set of photos of the object standing on the board, in that set's own board frame.

    ``poses``: world_from_camera (4, 4) of each photo named in ``images``; ``stereo``: its SGBM depths;
    ``object_points`` (N, 3): its fused stereo surface of the object; ``world_from_set`` (4, 4): that
    board frame in the object frame of the first set (identity for the first; for the photos of the
    object turned over, the registration of ``reconstruct.sides``)."""

    images: Path
    K: np.ndarray
    radial: float
    poses: dict[str, np.ndarray]
    stereo: list[StereoDepth]
    object_points: np.ndarray
    board: BoardConfig | None = None
    world_from_set: np.ndarray = field(default_factory=lambda: np.eye(4))
    # (M, 3) voxel centres inside the object for certain by the board's print (BoardHull.core), in this set's
    # frame, where stereo saw too little of the object (see reconstruct.pipeline): they seed the silhouettes,
    # give the box and are never carved by a silhouette.
    board_core: np.ndarray | None = None
    # (K, 3) the fused surface of the depths other maps confirm (DenseConfig.agree_maps), where that check ran:
    # what the finished mesh is checked against (reconstruct.evaluate.stereo_agreement).
    confirmed_points: np.ndarray | None = None

    def world_points(self, confirmed: bool = False) -> np.ndarray:
        """``object_points`` (N, 3), or with ``confirmed`` the ``confirmed_points`` where there are any, in the
        first set's object frame (by ``world_from_set``)."""
        pts = self.confirmed_points if confirmed and self.confirmed_points is not None else self.object_points
        return _apply(self.world_from_set, pts)

    def seed_points(self) -> np.ndarray:
        """The points that seed the silhouettes and give the box: ``object_points`` and ``board_core`` (N, 3),
        in this set's frame."""
        if self.board_core is None or not len(self.board_core):
            return self.object_points
        return np.concatenate([self.object_points, self.board_core])


def _apply(tf: np.ndarray, points: np.ndarray) -> np.ndarray:
    return points @ tf[:3, :3].T + tf[:3, 3]


def carve(
    images: Path,
    K: np.ndarray,
    radial: float,
    poses: dict[str, np.ndarray],
    stereo: list[StereoDepth],
    object_points: np.ndarray,
    cfg: HullConfig = HullConfig(),
    progress: bool = False,
    board: BoardConfig | None = None,
) -> tuple[trimesh.Trimesh, int]:
    """Watertight trimesh.Trimesh (world frame, metres, standing on z = 0) of the object, and the number of
    silhouettes used. ``object_points`` (N, 3): the fused stereo surface of the object (seeds and box);
    ``board``: the board the object stands on (its print is then matched, see :func:`board_print_mask`)."""
    return carve_sets([PhotoSet(Path(images), K, radial, poses, stereo, object_points, board)], cfg, progress)


def _rectified_pixels(s: StereoDepth, points: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(z, u, v, ok) (N,) each: the points' depth in the rectified camera of ``s``, their pixel (-1 behind
    the camera), and whether that pixel is in the map's image with the point in front."""
    cam = (points - s.world_from_cam[:3, 3]) @ s.world_from_cam[:3, :3]
    h, w = s.depth.shape
    z = cam[:, 2]
    front = z > 1e-6
    u = np.full(len(points), -1)
    v = np.full(len(points), -1)
    u[front] = np.round(cam[front, 0] / z[front] * s.K[0, 0] + s.K[0, 2])
    v[front] = np.round(cam[front, 1] / z[front] * s.K[1, 1] + s.K[1, 2])
    ok = front & (u >= 0) & (u < w) & (v >= 0) & (v < h)
    return z, u, v, ok


def _depth_at(s: StereoDepth, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Each point's depth in the rectified camera of ``s`` and the stereo depth at its pixel (N,) each,
    metres (0 where the map has none or the point is outside the image or behind the camera)."""
    z, u, v, ok = _rectified_pixels(s, points)
    d = np.zeros(len(points), np.float32)
    d[ok] = s.depth[v[ok], u[ok]]
    return z, d


def _held_depth(s: StereoDepth, held: np.ndarray, voxel: float, points: np.ndarray) -> np.ndarray:
    """(N,) depth in the rectified camera of ``s`` of the nearest ``held`` voxel centre (M, 3) at the pixel of each
    of ``points`` (N, 3) (inf where none): a z-buffer of the held voxels, each spread over the pixels its cube
    covers (a minimum filter of its size at the nearest depth)."""
    from scipy import ndimage

    buf = np.full(s.depth.shape, np.inf, np.float32)
    z, u, v, ok = _rectified_pixels(s, held)
    if ok.any():
        np.minimum.at(buf, (v[ok], u[ok]), z[ok].astype(np.float32))
        nearest = float(z[z > 1e-6].min())  # of all in front, in the image or not
        size = 1 + 2 * int(np.ceil(0.5 * s.K[0, 0] * voxel / max(nearest, 1e-3)))
        buf = ndimage.minimum_filter(buf, size=size, mode="nearest")
    z, u, v, ok = _rectified_pixels(s, points)
    out = np.full(len(points), np.inf, np.float32)
    out[ok] = buf[v[ok], u[ok]]
    return out


def set_silhouettes(
    ps: PhotoSet,
    cfg: HullConfig = HullConfig(),
    progress: bool = False,
    seeds: np.ndarray | None = None,
    prints: dict[str, np.ndarray] | None = None,
    threads: int = 2,
) -> dict[str, np.ndarray]:
    """Silhouette (H, W) bool of each photo of a set that gave one (see :func:`silhouette`), seeded by the
    set's own surface, board and stereo (its own frame: the masks do not depend on ``world_from_set``)
    and by ``seeds`` (N, 3), more points of the object in the set's frame (see :func:`seeds_from_others`);
    ``prints``: the photos' :func:`board_print_mask`, where already made. ``threads`` photos at a time
    (GrabCut is single-threaded and releases the GIL; each seeds its own thread's RNG, so the masks do
    not depend on the count)."""
    from tqdm import tqdm

    dist = np.array([ps.radial, 0.0, 0.0, 0.0, 0.0])
    own = ps.seed_points() if seeds is None else np.concatenate([ps.seed_points(), seeds])
    box = (np.array([*(own[:, :2].min(axis=0) - cfg.margin), 0.0]), own.max(axis=0) + cfg.margin)
    board_seen = {s.name: s.world_points() for s in ps.stereo}
    board_seen = {n: p[np.abs(p[:, 2]) < cfg.board_tol] for n, p in board_seen.items()}

    shown: dict[str, np.ndarray | None] = dict(prints or {})
    share = cfg.shared_colours and ps.board is not None
    certain: dict[str, np.ndarray] = {}  # each photo's colours of the object for certain, from its first pass

    def one(name: str, colours: np.ndarray | None = None) -> np.ndarray:
        image = read_photo(Path(ps.images) / name)
        pose = ps.poses[name]
        if shown.get(name) is None and ps.board is not None:
            shown[name] = board_print_mask(cv2.cvtColor(image, cv2.COLOR_BGR2RGB), ps.K, dist, pose, ps.board, cfg)
        sil = silhouette(image, ps.K, dist, pose, own, board_seen.get(name), box, cfg, shown.get(name), colours)
        if share and colours is None:
            certain[name] = _certain_colours(ps, name, image, sil, shown.get(name))
        return sil

    names = sorted(ps.poses)
    with ThreadPoolExecutor(max(1, threads)) as pool:
        sils = dict(
            zip(
                names,
                tqdm(
                    pool.map(one, names),
                    total=len(names),
                    desc="silhouettes",
                    unit="photo",
                    disable=not progress,
                    leave=False,
                ),
                strict=True,
            )
        )
        if share:
            colours = np.concatenate([np.zeros((0, 3), np.uint8), *(certain[n] for n in names)])
            if len(colours) > cfg.shared_colours_max:  # evenly spaced, in name order
                colours = colours[np.linspace(0, len(colours) - 1, cfg.shared_colours_max).round().astype(int)]
            if len(colours):
                sils = dict(zip(names, pool.map(lambda n: one(n, colours), names), strict=True))
    return {name: sil for name, sil in sils.items() if sil.any()}


def _certain_colours(
    ps: PhotoSet, name: str, image: np.ndarray, sil: np.ndarray, board_print: np.ndarray | None
) -> np.ndarray:
    """(M, 3) uint8 colours of the object for certain in one photo (``image``, its first-pass silhouette ``sil``):
    inside the silhouette eroded by 3 pixels, where the board lies behind (inside the board's image,
    BOARD_EDGE in from its edge) and its print (``board_print``) is not seen."""
    bw, bh = ps.board.size
    corners = np.array([[x, y, 0.0] for x, y in ((-1, -1), (1, -1), (1, 1), (-1, 1))]) * [
        bw / 2 - BOARD_EDGE,
        bh / 2 - BOARD_EDGE,
        0,
    ]
    uv = project_points(corners, ps.K, np.array([ps.radial, 0.0, 0.0, 0.0, 0.0]), ps.poses[name])
    if not sil.any() or not np.isfinite(uv).all():
        return np.zeros((0, 3), np.uint8)
    over = np.zeros(sil.shape, np.uint8)
    cv2.fillConvexPoly(over, np.round(uv).astype(np.int32), 1)
    sure = (cv2.erode(sil.astype(np.uint8), np.ones((7, 7), np.uint8)) > 0) & (over > 0)
    if board_print is not None:
        sure &= ~board_print
    return image[sure]


def seeds_from_others(sets: list[PhotoSet], k: int) -> np.ndarray:
    """The fused stereo surfaces of all sets but the ``k``-th, in the ``k``-th set's board frame (N, 3):
    registered, they seed its silhouettes where its own stereo found nothing. A point of the object
    projects inside the object's silhouette whether or not that photo sees it, so another set's surface
    holds there too: the upside-down can's neck stands dark on the board and its own stereo starts 28 mm
    up, but the upright photos' stereo has the neck."""
    to_k = np.linalg.inv(sets[k].world_from_set)
    others = [_apply(to_k @ ps.world_from_set, ps.object_points) for j, ps in enumerate(sets) if j != k]
    return np.concatenate(others) if others else np.zeros((0, 3))


def carve_sets(  # noqa: PLR0912, PLR0915 (one carve over all photo sets; splitting it would pass the grid state around)
    sets: list[PhotoSet],
    cfg: HullConfig = HullConfig(),
    progress: bool = False,
    silhouettes: list[dict[str, np.ndarray]] | None = None,
) -> tuple[trimesh.Trimesh, int]:
    """As :func:`carve`, from one or more photo sets (the object's upright photos first): every photo's
    silhouette and every stereo depth votes on one voxel grid in the first set's frame, so the side the
    board hid in one set is carved by the photos of another. ``silhouettes``: each set's
    :func:`set_silhouettes`, if already made."""
    import trimesh
    from scipy import ndimage
    from skimage.measure import marching_cubes

    for k, ps in enumerate(sets):
        if len(ps.seed_points()) < 100:
            raise UserError(
                f"stereo found too little of the object{f' in photo set {k + 1}' if k else ''} to carve it; "
                "capture sharper or more textured photos"
            )
    points = np.concatenate([_apply(ps.world_from_set, ps.seed_points()) for ps in sets])
    points = points[points[:, 2] > 0]
    lo = np.array([*(points[:, :2].min(axis=0) - cfg.margin), 0.0])
    hi = points.max(axis=0) + cfg.margin
    shape = np.ceil((hi - lo) / cfg.voxel).astype(int)
    if np.prod(shape) > cfg.max_voxels:
        raise UserError(
            f"the object's box ({', '.join(f'{1000 * e:.0f}' for e in hi - lo)} mm) needs {np.prod(shape):,} voxels "
            f"of {cfg.voxel * 1000:.1f} mm; raise --hull-voxel-mm or check that only the object stands on the board"
        )
    axes = [lo[i] + cfg.voxel * (np.arange(shape[i]) + 0.5) for i in range(3)]
    world_centres = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
    misses = np.zeros(len(world_centres), np.int16)
    outside = np.zeros(len(world_centres), np.int16)  # silhouettes that leave out a held voxel
    free = np.zeros(len(world_centres), np.int16)
    alive = np.arange(len(world_centres))  # voxels not carved yet: only these are projected
    used = 0
    # The voxel centres in each set's board frame (the first set's is the grid's own).
    centres = [_apply(np.linalg.inv(ps.world_from_set), world_centres) for ps in sets]
    # The voxels that stereo saw as the object: within ``stereo_keep`` behind the surface of a depth map
    # (along its rays), in ``free_votes`` maps or more. No silhouette carves them.
    # Only voxels near the fused surfaces can be (a k-d tree query is much cheaper than projecting all).
    protected = np.zeros(len(world_centres), bool)
    if cfg.stereo_keep > 0:
        from scipy.spatial import cKDTree

        gap, _ = cKDTree(points).query(world_centres, distance_upper_bound=cfg.stereo_keep + cfg.voxel)
        near = np.flatnonzero(np.isfinite(gap))
        behind = np.zeros(len(near), np.int16)
        for ps, in_set in zip(sets, centres, strict=True):
            for s in ps.stereo:
                z, d = _depth_at(s, in_set[near])
                behind += (d > 0) & (z >= d) & (z < d + cfg.stereo_keep)
        protected[near[behind >= cfg.free_votes]] = True
    stereo_held = protected.copy()  # the core below is a hull too (of the print), so it cannot hold a top
    for ps in sets:  # the board's certain core: no silhouette carves it either
        if ps.board_core is not None and len(ps.board_core):
            from scipy.spatial import cKDTree

            gap, _ = cKDTree(_apply(ps.world_from_set, ps.board_core)).query(
                world_centres,
                distance_upper_bound=0.87 * cfg.board_hull_voxel,  # half the cell diagonal
            )
            protected |= np.isfinite(gap)
    silhouettes = silhouettes or [set_silhouettes(ps, cfg, progress) for ps in sets]
    for ps, in_set, sils in zip(sets, centres, silhouettes, strict=True):
        dist = np.array([ps.radial, 0.0, 0.0, 0.0, 0.0])
        for name, sil in sils.items():
            used += 1
            h, w = sil.shape
            p, inside_image = _pixels(in_set[alive], ps.K, dist, ps.poses[name], (h, w))
            on = np.zeros(len(alive), bool)
            on[inside_image] = sil[p[inside_image, 1], p[inside_image, 0]]
            misses[alive] += inside_image & ~on & ~protected[alive]
            outside[alive] += inside_image & ~on & protected[alive]
            alive = alive[misses[alive] <= cfg.max_misses]
    # The held voxels that stop free space: those the silhouettes would keep too (a false stereo match in
    # front of the object is held, but lies outside them, and would stop rays that rightly pass it).
    # One set only: with two sets the stop cost the handset (both sets' held voxels: F@2mm 0.969 -> 0.948; each
    # set's own: 0.966, volume error 1.4% -> 2.5%, and 0.049 in tests/test_reconstruct_run.py, over its 0.04).
    held = np.flatnonzero(protected & (outside <= cfg.max_misses))
    stop = cfg.free_stops_at_held and len(sets) == 1 and len(held) > 0
    held_points = centres[0][held]  # in the (one) set's frame
    for ps, in_set in zip(sets, centres, strict=True):
        for s in ps.stereo:
            z, d = _depth_at(s, in_set[alive])
            if stop:
                # A ray sees nothing behind what stereo (in free_votes maps) or the board's core holds: a depth
                # beyond it is a false match (a striped can's, one stripe off), and frees only up to it.
                # Within free_stop_tolerance of it, a depth is the same surface seen from another side.
                first = _held_depth(s, held_points, cfg.voxel, in_set[alive])
                d = np.where(d > first + cfg.free_stop_tolerance, first, d)
            free[alive] += (d > 0) & (z < d - cfg.free_margin)
            alive = alive[free[alive] < cfg.free_votes]
    if used < 3:
        raise UserError(f"only {used} photos gave the object's silhouette; capture the object from all around")
    occupied = np.zeros(len(world_centres), bool)
    occupied[alive] = True  # what neither the silhouettes nor the free space carved
    if not occupied.any():
        raise UserError("the silhouettes and the stereo depth left nothing of the object; check the photos' focus")
    lowered_facts = None
    if cfg.lower_tops:
        occupied, lowered_facts = _lowered(occupied, stereo_held, shape, sets, centres, silhouettes, cfg)
    field_ = ndimage.gaussian_filter(occupied.reshape(shape).astype(np.float32), cfg.smooth, mode="nearest")
    if field_.max() < 0.5:  # a few stray voxels, smoothed away: marching cubes would find no surface
        raise UserError("the silhouettes and the stereo depth left almost nothing of the object; take more photos")
    # A zero layer below z = 0 closes the object on the board plane; zero borders close its other sides.
    padded = np.pad(field_, 1)
    verts, faces, _normals, _ = marching_cubes(padded, 0.5, spacing=(cfg.voxel,) * 3)
    verts = verts + lo - cfg.voxel * 0.5  # padded index 0 is the voxel centre at lo - voxel / 2
    mesh = trimesh.Trimesh(verts, faces[:, ::-1], process=True)
    mesh = max(mesh.split(only_watertight=False), key=lambda m: len(m.faces))
    mesh = mesh.slice_plane([0.0, 0.0, 0.0], [0.0, 0.0, 1.0], cap=True)
    if cfg.taubin > 0:  # volume-keeping smoothing of the voxel steps and stereo's ripples; the cap stays on z = 0
        cap = np.abs(mesh.vertices[:, 2]) < 1e-9
        trimesh.smoothing.filter_taubin(mesh, lamb=0.5, nu=-0.53, iterations=cfg.taubin)
        mesh.vertices[cap, 2] = 0.0
    if lowered_facts is not None:
        mesh.metadata["top_lowered"] = lowered_facts
    return mesh, used


def _lowered(
    occupied: np.ndarray,
    held: np.ndarray,
    shape: np.ndarray,
    sets: list[PhotoSet],
    centres: list[np.ndarray],
    silhouettes: list[dict[str, np.ndarray]],
    cfg: HullConfig,
) -> tuple[np.ndarray, dict]:
    """``occupied`` (flat) after :func:`_lower_plain_tops`, with every photo's silhouette as its constraint, and
    that function's figures; ``occupied`` as it was where the lowering left too many silhouette pixels bare for a
    flat top (``top_round_bare``; ``undone`` in the figures)."""
    ids = np.flatnonzero(occupied)
    s = cfg.top_pixel
    views, cells = [], []
    for ps, in_set, sils in zip(sets, centres, silhouettes, strict=True):
        dist = np.array([ps.radial, 0.0, 0.0, 0.0, 0.0])
        points = in_set[ids]
        middle = points.mean(0)
        for name, sil in sils.items():
            h, w = sil.shape
            p, ok = _pixels(points, ps.K, dist, ps.poses[name], (h, w))
            inner = sil
            if cfg.top_erode > 0:
                inner = cv2.erode(sil.astype(np.uint8), np.ones((3, 3), np.uint8), iterations=cfg.top_erode) > 0
            ok[ok] = inner[p[ok, 1], p[ok, 0]]
            # cells about a voxel across in this photo (a pixel at 640x480 here, 2 at 1280x960): in finer photos
            # the voxels' centres leave pixels between them, which a 1-pixel cell would count as bare
            c = max(1, round(ps.K[0, 0] * cfg.voxel / np.linalg.norm(ps.poses[name][:3, 3] - middle)))
            sc = s * c
            wc = (w + sc - 1) // sc
            views.append((np.where(ok, (p[:, 1] // sc) * wc + p[:, 0] // sc, -1), wc * ((h + sc - 1) // sc)))
            if s == 1:  # the votes' cells are these cells: one index array serves both
                cells.append((views[-1][0], c))
            else:
                wv = (w + c - 1) // c
                cells.append((np.where(ok, (p[:, 1] // c) * wv + p[:, 0] // c, -1), c))
    lowered, facts = _lower_plain_tops(occupied.reshape(tuple(shape)), held.reshape(tuple(shape)), views, cfg)
    facts.update(_bare_cells(cells, lowered.reshape(-1)[ids], facts["voxels"]))
    facts["undone"] = facts["bare_per_voxel"] > cfg.top_round_bare  # a round top: the roof lies nearer it
    return (occupied if facts["undone"] else lowered.reshape(-1)), facts


def _bare_cells(cells: list[tuple[np.ndarray, int]], kept: np.ndarray, taken: int) -> dict:
    """What the silhouettes lost to the lowering, in cells about a voxel across: ``cells`` per photo (each voxel's
    cell, -1 outside the silhouette; the cell's side in pixels), ``kept`` which voxels stayed. A flat top's roof
    goes leaving next to no cell bare; a round top's cap bares cells along every outline."""
    bare, covered = [], 0
    for cell, _side in cells:
        before = np.unique(cell[cell >= 0])
        covered += len(before)
        bare.append(len(before) - len(np.unique(cell[kept & (cell >= 0)])))
    total = int(sum(bare))
    return {
        "bare_cells": total,
        "bare_share": round(total / max(covered, 1), 6),
        "bare_photos": int(np.count_nonzero(bare)),
        "bare_per_voxel": round(total / max(taken, 1), 4),
        "cell_px": int(np.median([side for _, side in cells])),
    }


def _lower_plain_tops(
    occupied: np.ndarray,
    held: np.ndarray,
    views: list[tuple[np.ndarray, np.ndarray]],
    cfg: HullConfig,
) -> tuple[np.ndarray, dict]:
    """Lower the tops that nothing holds to the smoothest surface the silhouettes still allow.

    Silhouettes seen from above the board (25-50 degrees) cannot see a plain flat top: they bound it by the
    rays that graze its far edges, which meet over the middle in a roof (a 45 mm wide remote: 10.5 mm high). The
    top of every column of ``occupied`` (nx, ny, nz) above its highest ``held`` voxel (stereo's) moves down
    towards the mean of its neighbours, step by step, while the voxels it drops leave no silhouette pixel
    without a voxel in more than ``top_misses`` photos: a roof flows down to the plane
    its edges hold, and a top that the photos do constrain stays.
    ``views``: per photo, the (N,) coarse pixel index of each occupied voxel (-1: outside its silhouette) and
    the number of coarse pixels. Returns the new occupancy and how far the tops came down."""
    from scipy import ndimage

    nz = occupied.shape[2]
    ids = np.full(occupied.shape, -1, np.int64)
    ids[occupied] = np.arange(int(occupied.sum()))
    has = occupied.any(axis=2)
    k = np.arange(nz)
    top = np.where(has, nz - 1 - np.argmax(occupied[:, :, ::-1], axis=2), -1)
    kept = held & occupied
    floor = np.where(kept.any(axis=2), nz - 1 - np.argmax(kept[:, :, ::-1], axis=2), -1)
    free_col = has & (top > floor)
    counts = _pixel_counts(views, np.arange(int(occupied.sum())))
    height = top.astype(float)
    size = 2 * cfg.top_radius + 1
    weight = ndimage.uniform_filter(has.astype(float), size, mode="constant")
    cur = top.copy()
    removed_total = 0
    for _ in range(cfg.top_iterations):
        mean = ndimage.uniform_filter(np.where(has, height, 0.0), size, mode="constant") / np.maximum(weight, 1e-9)
        target = np.where(free_col, np.maximum(np.minimum(height, mean), floor), height)
        new = np.round(target).astype(int)
        drop = (k[None, None, :] > new[:, :, None]) & (k[None, None, :] <= cur[:, :, None]) & occupied
        if not drop.any():
            if np.allclose(target, height, atol=1e-3):
                break
            height = target
            continue
        gone = ids[drop]
        decs = _pixel_counts(views, gone)
        need = _bare_votes(views, counts, decs, gone) > cfg.top_misses
        # A needed voxel keeps its column up to it.
        di, dj, dk = np.nonzero(drop)
        hold = np.full(has.shape, -1)
        np.maximum.at(hold, (di[need], dj[need]), dk[need])
        new = np.maximum(new, hold)
        stopped = hold >= 0
        if need.any():  # fewer voxels go: count them again
            drop &= k[None, None, :] > new[:, :, None]
            gone = ids[drop]
            decs = _pixel_counts(views, gone)
        for c, dec in zip(counts, decs, strict=True):
            np.subtract(c, dec, out=c)
        occupied = occupied & ~drop
        removed_total += len(gone)
        height = np.where(stopped, new.astype(float), target)
        free_col &= ~stopped
        cur = new
    drop_mm = np.where(has, top - cur, 0) * cfg.voxel * 1000
    return occupied, {
        "max_mm": round(float(drop_mm.max()), 1),  # the most a column's top came down
        "share_over_2mm": round(float((drop_mm[has] > 2).mean()), 4) if has.any() else 0.0,  # of the footprint
        "voxels": int(removed_total),
    }


def _bare_votes(views, counts, decs, gone: np.ndarray) -> np.ndarray:
    """(len(gone),) in how many photos each of the ``gone`` voxels leaves a silhouette pixel bare, were they all
    to go (``decs``: their pixel counts, ``counts``: those of every voxel still there)."""
    votes = np.zeros(gone.shape, np.int16)
    for (p, _n), c, dec in zip(views, counts, decs, strict=True):
        pg = p[gone]
        ok = pg >= 0
        votes[ok] += ((c > 0) & (c - dec <= 0))[pg[ok]]
    return votes


def _pixel_counts(views: list[tuple[np.ndarray, np.ndarray]], voxels: np.ndarray) -> list[np.ndarray]:
    """Per photo of ``views`` (see :func:`_lower_plain_tops`): how many of ``voxels`` (indices) fall in each of its
    silhouette pixels."""
    out = []
    for p, n in views:
        pv = p[voxels]
        out.append(np.bincount(pv[pv >= 0], minlength=n))
    return out


def _along_normals(mesh: trimesh.Trimesh, offset) -> trimesh.Trimesh:
    """``mesh`` with each vertex moved ``offset`` metres (a number, or one a vertex) along its normal; the cap on
    the board plane stays on it, and nothing goes below it."""
    import trimesh

    v, n = np.asarray(mesh.vertices), np.asarray(mesh.vertex_normals)
    cap = np.abs(v[:, 2]) < 1e-9
    moved = v + np.reshape(offset, (-1, 1)) * n
    moved[cap, 2] = 0.0
    moved[:, 2] = np.maximum(moved[:, 2], 0.0)
    return trimesh.Trimesh(moved, np.asarray(mesh.faces), process=False)


def inset(mesh: trimesh.Trimesh, depth: float) -> trimesh.Trimesh:
    """``mesh`` with every vertex moved ``depth`` metres inward along its normal; the cap on the board plane stays
    on it."""
    return _along_normals(mesh, -depth)


def snap_to_stereo(mesh: trimesh.Trimesh, points: np.ndarray, cfg: HullConfig) -> tuple[trimesh.Trimesh, dict]:
    """``mesh`` (the carved hull, metres) with the vertices that confirmed stereo ``points`` (N, 3) support moved
    onto them along their normals (see ``HullConfig.snap_radius``), and what moved. The cap on the board plane
    stays on it."""
    from scipy.spatial import cKDTree

    facts = {"vertices": len(mesh.vertices), "supported": 0, "median_offset_mm": None}
    if cfg.snap_radius <= 0 or len(points) < cfg.snap_points:
        return mesh, facts
    v, n = np.asarray(mesh.vertices), np.asarray(mesh.vertex_normals)
    near = cKDTree(points).query_ball_point(v, cfg.snap_radius)
    offset, ok = np.zeros(len(v)), np.zeros(len(v), bool)
    for i, idx in enumerate(near):
        if len(idx) >= cfg.snap_points:
            offset[i] = np.median((points[idx] - v[i]) @ n[i])
            ok[i] = True
    bound = cfg.free_margin + cfg.voxel
    offset = np.clip(offset, -bound, bound)
    # Spread: each ring averages a vertex's offset with its neighbours' (unsupported ones count as 0).
    from scipy import sparse

    e = np.asarray(mesh.edges_unique)
    ring = sparse.coo_matrix((np.ones(2 * len(e)), (np.r_[e[:, 0], e[:, 1]], np.r_[e[:, 1], e[:, 0]])), (len(v),) * 2)
    ring = (ring + sparse.identity(len(v))).tocsr()
    ring = sparse.diags(1.0 / np.asarray(ring.sum(axis=1)).ravel()) @ ring
    for _ in range(cfg.snap_spread):
        offset = ring @ offset
    out = _along_normals(mesh, offset)
    facts["supported"] = int(ok.sum())
    facts["median_offset_mm"] = round(1000 * float(np.median(offset[ok])), 3) if ok.any() else None
    return out, facts

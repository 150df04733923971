"""The object's other side: register a second photo set, of the object turned over, to the first.

Standing on the board hides an object's underside (a can's domed bottom, the space under a handset's
bar), and no photo of the first set can see it. Photographed again upside down (anywhere on the board,
turned any way about the vertical), the underside faces the cameras. Each set is reconstructed in its
own board frame; this module finds the rigid transform from the second set's board frame to the
first's (``world_from_set``), after which both sets carve one voxel grid (``hull.carve_sets``).

Registration (Open3D) of the two sets' visual hulls (each carved from its own photos alone; their
surfaces less the flat caps on the board): for 24 turns about the vertical (15 deg apart) of the second
hull upside down, its box centre is put on the first's and point-to-plane ICP refines the pose on
surfaces downsampled to 2 ``voxel``; the ``refine`` best are refined again at ``voxel``, and the pose
that brings most of the second surface within ``fine`` of the first wins (ties: the smaller RMS), and a
last ICP with a robust (Tukey) loss refines it. The
hulls differ where each set could not see (the underside), so the fitness of a correct pose is under 1.
(The fused stereo surfaces alone overlap too little: on the handset the right pose brought 20% of one
within 2 mm of the other, a wrong one 55%.)

Then :func:`refine_height` corrects the height and the turn about the vertical from SIFT matches of the
texture both sets see, which ICP cannot pin on vertical walls.

Frames: both board frames, metres, z up. ICP registers a rotationally symmetric object (a can) up to its
turn about its axis, which changes nothing of its shape but would put the second set's colours on the
wrong side of it; the texture's matches set the turn.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from graspkit.errors import UserError

if TYPE_CHECKING:
    import trimesh


@dataclass(frozen=True)
class RegisterConfig:
    voxel: float = 0.002  # metres: downsampling of both surfaces
    coarse: float = 0.008  # metres: ICP correspondence distance, first pass
    fine: float = 0.002  # metres: second pass, and what counts as overlap
    turns: int = 24  # starting turns about the vertical per "up" direction
    refine: int = 8  # best coarse poses refined at full resolution
    tukey: float = 0.001  # metres: scale of the robust loss of the last refinement
    min_fitness: float = 0.3  # of the second surface within ``fine`` of the first
    # Search all six "which way up" hypotheses, not only upside down. Off: a can's two ends (a recessed
    # lid, a domed bottom) look alike to ICP, and on the test capture the search put the can back upright.
    any_way_up: bool = False
    # Height from the texture (refine_height): SIFT matches between the sets' rectified stereo images with
    # a depth, a RANSAC rigid fit (inliers within ``feature_tol``), and the median vertical offset of its
    # inliers under the hull registration, applied when at least ``min_feature_matches`` agree.
    feature_tol: float = 0.002  # metres
    min_feature_matches: int = 30
    ransac_rounds: int = 1000


@dataclass(frozen=True)
class Registration:
    first_from_second: np.ndarray  # (4, 4)
    fitness: float  # fraction of the second set's surface within ``fine`` of the first's
    rms_m: float  # RMS distance of those points


def surface_points(hull: trimesh.Trimesh, n: int = 20_000, seed: int = 0) -> np.ndarray:
    """(M, 3) points sampled on a visual hull's surface (trimesh, its set's board frame), less its flat cap on
    the board (z < 2 mm, a cut, not a seen surface): what :func:`register_second_set` matches."""
    import trimesh

    points, _ = trimesh.sample.sample_surface(hull, n, seed=seed)
    return points[points[:, 2] > 0.002]


def _ups(any_way_up: bool) -> list[np.ndarray]:
    """Rotations taking the second set's down (-z: the object upside down) or, with ``any_way_up``, each of
    its six axis directions to +z."""
    out = []
    for axis in np.eye(3).tolist() + (-np.eye(3)).tolist() if any_way_up else [[0.0, 0.0, -1.0]]:
        a = np.array(axis)
        # Rotation with third row = a (a goes to +z), first rows completing a right-handed frame.
        helper = np.array([1.0, 0.0, 0.0]) if abs(a[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
        x = np.cross(helper, a)
        x /= np.linalg.norm(x)
        out.append(np.stack([x, np.cross(a, x), a]))
    return out


def register_second_set(first: np.ndarray, second: np.ndarray, cfg: RegisterConfig = RegisterConfig()) -> Registration:
    """Rigid transform mapping the second set's surface points (N2, 3) onto the first's (N1, 3)."""
    import open3d as o3d

    def cloud(points: np.ndarray, voxel: float):
        pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(np.asarray(points, float)))
        pcd = pcd.voxel_down_sample(voxel)
        pcd.estimate_normals(o3d.geometry.KDTreeSearchParamHybrid(radius=4 * voxel, max_nn=30))
        return pcd

    a, b = cloud(first, cfg.voxel), cloud(second, cfg.voxel)
    a2, b2 = cloud(first, 2 * cfg.voxel), cloud(second, 2 * cfg.voxel)
    if len(a.points) < 50 or len(b.points) < 50:
        raise UserError("too little of the object was seen in one of the photo sets to match them; capture both fully")
    pa, pb = np.asarray(a.points), np.asarray(b.points)
    centre_a = (pa.min(axis=0) + pa.max(axis=0)) / 2
    reg = o3d.pipelines.registration
    point_to_plane = reg.TransformationEstimationPointToPlane()
    criteria = reg.ICPConvergenceCriteria(max_iteration=30)
    coarse = []
    for up in _ups(cfg.any_way_up):
        for k in range(cfg.turns):
            t = 2 * np.pi * k / cfg.turns
            rz = np.array([[np.cos(t), -np.sin(t), 0.0], [np.sin(t), np.cos(t), 0.0], [0.0, 0.0, 1.0]])
            rot = rz @ up
            moved = pb @ rot.T
            init = np.eye(4)
            init[:3, :3] = rot
            init[:3, 3] = centre_a - (moved.min(axis=0) + moved.max(axis=0)) / 2
            res = reg.registration_icp(b2, a2, cfg.coarse, init, point_to_plane, criteria)
            fit = reg.evaluate_registration(b2, a2, 2 * cfg.fine, res.transformation).fitness
            coarse.append((fit, np.asarray(res.transformation).copy()))
    coarse.sort(key=lambda c: -c[0])
    best: Registration | None = None
    for _fit, tf in coarse[: cfg.refine]:
        fine = reg.registration_icp(b, a, cfg.fine, tf, point_to_plane, criteria)
        cand = Registration(np.asarray(fine.transformation).copy(), float(fine.fitness), float(fine.inlier_rmse))
        if (
            best is None
            or cand.fitness > best.fitness + 1e-3
            or (abs(cand.fitness - best.fitness) <= 1e-3 and cand.rms_m < best.rms_m)
        ):
            best = cand
    assert best is not None
    # Last, a robust refinement (Tukey loss of ``tukey`` m, correspondences up to 2 ``fine``): the parts each
    # hull got wrong (what its set could not see) no longer pull. With the true camera poses it took the
    # upside-down can's offset along its axis from 2.0 to 0.4 mm, and the handset's error from 0.6 to 0.3 mm.
    robust = reg.registration_icp(
        b,
        a,
        2 * cfg.fine,
        best.first_from_second,
        reg.TransformationEstimationPointToPlane(reg.TukeyLoss(k=cfg.tukey)),
        reg.ICPConvergenceCriteria(max_iteration=60),
    )
    check = reg.evaluate_registration(b, a, cfg.fine, robust.transformation)
    best = Registration(np.asarray(robust.transformation).copy(), float(check.fitness), float(check.inlier_rmse))
    if best.fitness < cfg.min_fitness:
        raise UserError(
            f"the second photo set matches the first on only {100 * best.fitness:.0f}% of its surface (need "
            f"{100 * cfg.min_fitness:.0f}%): photograph the same object, turned over, on the same board"
        )
    return best


@dataclass(frozen=True)
class HeightFix:
    """What :func:`refine_height` did: ``matches`` SIFT matches between the sets, ``inliers`` of them
    agreeing on one rigid pose, ``offset_m`` the vertical shift and ``turn_rad`` the turn about the
    vertical applied (0 when too few agreed)."""

    first_from_second: np.ndarray  # (4, 4)
    matches: int
    inliers: int
    offset_m: float
    turn_rad: float = 0.0


def _features(stereo, object_points: np.ndarray, near: float = 0.003) -> tuple[np.ndarray, np.ndarray]:
    """SIFT keypoints of a set's rectified stereo images that have a depth and lie within ``near`` of
    its fused object surface: (N, 3) points in the set's board frame and (N, 128) float32 descriptors."""
    import cv2
    from scipy.spatial import cKDTree

    sift = cv2.SIFT_create(nfeatures=4000)
    tree = cKDTree(object_points)
    points, descriptors = [], []
    for s in stereo:
        kps, des = sift.detectAndCompute(cv2.cvtColor(s.colour, cv2.COLOR_RGB2GRAY), None)
        if des is None or not len(kps):
            continue
        uv = np.array([k.pt for k in kps])
        px = np.clip(np.round(uv).astype(int), 0, [s.depth.shape[1] - 1, s.depth.shape[0] - 1])
        z = s.depth[px[:, 1], px[:, 0]].astype(float)
        world = s.unproject(uv, z)
        d, _ = tree.query(world, distance_upper_bound=near)
        keep = (z > 0) & np.isfinite(d) & (world[:, 2] > near)
        points.append(world[keep])
        descriptors.append(des[keep])
    if not points:
        return np.zeros((0, 3)), np.zeros((0, 128), np.float32)
    return np.concatenate(points), np.concatenate(descriptors).astype(np.float32)


def refine_height(
    first: trimesh.Trimesh,
    second: trimesh.Trimesh,
    first_from_second: np.ndarray,
    pivot: np.ndarray,
    cfg: RegisterConfig = RegisterConfig(),
    seed: int = 0,
) -> HeightFix:
    """The hull registration's vertical offset corrected by the texture both sets see.

    ``first``, ``second``: the sets' stereo depths (lists of ``dense.StereoDepth``) and fused object
    surfaces, as ``(stereo, object_points)``; ``pivot`` (2,): (x, y) in the first set's frame of the
    vertical the turn is about, the object's centre (the centroid of the first set's visual hull: for a
    can, on its axis, so the turn leaves where ICP put the axis). A surface whose sides are vertical (a can's wall) lets ICP
    slide along them, and where the slide stops is decided by the ends, where each hull is wrong (the end
    that stood on the board was hidden, the top edge is where silhouettes err): on a capture of the can
    the hulls put the second set 0.68 mm too high. Points of the label seen in both sets do not slide.
    The rigid fit of the matches (RANSAC over 3-point samples, drawn from ``seed``) finds which matches
    agree; from them only the median vertical offset and the turn about the vertical through ``pivot``
    are taken, as shape pins tilt and position across the axis better than ~100
    features with 0.6 mm of stereo noise do (on that can their own fit tilted the axis 0.3 deg). The
    turn matters to a symmetric object, where ICP leaves it anywhere: the second set's photos then
    texture the right side of it."""
    import cv2

    from reconstruct.sfm import umeyama

    p2, d2 = _features(*second)
    p1, d1 = _features(*first)
    if len(p1) < 3 or len(p2) < 3:
        return HeightFix(first_from_second, 0, 0, 0.0)
    knn = cv2.BFMatcher(cv2.NORM_L2).knnMatch(d2, d1, k=2)
    pairs = np.array(
        [(m[0].queryIdx, m[0].trainIdx) for m in knn if len(m) == 2 and m[0].distance < 0.8 * m[1].distance]
    )
    if len(pairs) < cfg.min_feature_matches:
        return HeightFix(first_from_second, len(pairs), 0, 0.0)
    src, dst = p2[pairs[:, 0]], p1[pairs[:, 1]]
    rng = np.random.default_rng(seed)
    best = np.zeros(len(src), bool)
    for _ in range(cfg.ransac_rounds):
        pick = rng.choice(len(src), 3, replace=False)
        inl = np.linalg.norm(umeyama(src[pick], dst[pick], with_scale=False).apply(src) - dst, axis=1)
        inl = inl < 1.5 * cfg.feature_tol
        if inl.sum() > best.sum():
            best = inl
    if best.sum() < 3:
        return HeightFix(first_from_second, len(pairs), 0, 0.0)
    fit = umeyama(src[best], dst[best], with_scale=False)
    inliers = np.linalg.norm(fit.apply(src) - dst, axis=1) < cfg.feature_tol
    if inliers.sum() < cfg.min_feature_matches:
        return HeightFix(first_from_second, len(pairs), int(inliers.sum()), 0.0)
    placed = src[inliers] @ first_from_second[:3, :3].T + first_from_second[:3, 3]
    offset = float(np.median(dst[inliers, 2] - placed[:, 2]))
    # The turn about the vertical through the pivot that best lays the matches over each other (2D
    # Procrustes about a fixed point).
    centre = np.asarray(pivot, float)[:2]
    a, b = placed[:, :2] - centre, dst[inliers, :2] - centre
    turn = float(np.arctan2(np.sum(a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]), np.sum(a * b)))
    fix = np.eye(4)
    fix[:2, :2] = [[np.cos(turn), -np.sin(turn)], [np.sin(turn), np.cos(turn)]]
    fix[:2, 3] = centre - fix[:2, :2] @ centre
    fix[2, 3] = offset
    return HeightFix(fix @ first_from_second, len(pairs), int(inliers.sum()), offset, turn)

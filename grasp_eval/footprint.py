"""Will the open 2F-85 fit where a grasp rectangle puts it? A check of the gripper against the depth image.

A grasp network scores a rectangle by what lies between the jaws; it does not see whether the fingers,
opened to their full 85 mm, come down on a cup's handle or a neighbour. This module answers that from
what the camera sees, before the arm moves:

- the gripper's **reach map**: for each 1 mm cell of the plane across the approach (tool x, y; pinch-site
  frame, +z along the approach), how far towards the fingertips its collision geometry reaches, opened as
  the executor opens it. It is computed once from the Menagerie model's convex collision geoms (exact for
  convex geoms: the top of a convex body over a point is the lowest of its upward-facing planes there);
- the frame's **surface points**: the depth image back-projected, less the table (the largest plane,
  found by a seeded RANSAC), which is checked as a plane, free of the depth noise;
- a grasp is **clear** when fewer than ``min_hits`` surface points lie in the gripper's swept column
  nearer the camera than its reach there, by more than ``margin``, and no part of the open gripper comes
  within ``table_clearance`` of the table plane. The approach runs along the optical axis (``grasp_pose``),
  so that column is the gripper's shadow along the camera's z.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from graspkit.formats.grasp import GraspRect

#: The reach map's extent across the approach (tool x, y), metres, and its cell.
_HALF_X, _HALF_Y, _CELL = 0.045, 0.080, 0.001


@dataclass(frozen=True)
class ReachMap:
    """``reach[iy, ix]``: metres along the approach (from the pinch site, + towards the fingertips) that the
    open gripper reaches over the cell (x, y) = (-half_x + (ix + 0.5) cell, -half_y + (iy + 0.5) cell); -inf
    where it has no geometry (between the open pads). ``cells`` (N, 3): (x, y, reach) of every cell with
    geometry, the gripper's lowest points in the tool frame."""

    reach: np.ndarray
    half_x: float
    half_y: float
    cell: float
    cells: np.ndarray


@lru_cache(maxsize=1)
def gripper_reach_map() -> ReachMap:
    """The open Robotiq 2F-85's reach map, from Menagerie's ``2f85.xml`` (its collision geoms at qpos0: open)."""
    import mujoco
    from scipy.spatial import ConvexHull

    from assets.robots import menagerie_xml

    m = mujoco.MjModel.from_xml_path(str(menagerie_xml("robotiq_2f85", "2f85")))
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)
    site = m.site("pinch").id
    rot, origin = d.site_xmat[site].reshape(3, 3), d.site_xpos[site]
    nx, ny = round(2 * _HALF_X / _CELL), round(2 * _HALF_Y / _CELL)
    xs = -_HALF_X + (np.arange(nx) + 0.5) * _CELL
    ys = -_HALF_Y + (np.arange(ny) + 0.5) * _CELL
    gx, gy = np.meshgrid(xs, ys)
    reach = np.full((ny, nx), -np.inf)
    corners = np.array([[a, b, c] for a in (-1, 1) for b in (-1, 1) for c in (-1, 1)], float)
    for g in range(m.ngeom):
        if m.geom_contype[g] == 0 and m.geom_conaffinity[g] == 0:
            continue  # visual only
        if m.geom_type[g] == mujoco.mjtGeom.mjGEOM_MESH:
            mid = m.geom_dataid[g]
            local = m.mesh_vert[m.mesh_vertadr[mid] : m.mesh_vertadr[mid] + m.mesh_vertnum[mid]]
        else:  # boxes (the pads); other primitives by their bounding box
            local = corners * m.geom_size[g]
        pts = (d.geom_xpos[g] + local @ d.geom_xmat[g].reshape(3, 3).T - origin) @ rot
        planes = ConvexHull(pts).equations  # a x + b y + c z + e <= 0 inside
        a, b, c, e = (planes[:, i, None, None] for i in range(4))
        level = -(a * gx + b * gy + e) / np.where(np.abs(c) > 1e-9, c, 1.0)
        up, down, side = planes[:, 2] > 1e-9, planes[:, 2] < -1e-9, np.abs(planes[:, 2]) <= 1e-9
        top = level[up].min(axis=0)
        bottom = level[down].max(axis=0) if down.any() else np.full_like(top, -np.inf)
        inside = top >= bottom
        if side.any():
            inside &= ((a * gx + b * gy + e)[side] <= 1e-9).all(axis=0)
        reach = np.where(inside, np.maximum(reach, top), reach)
    iy, ix = np.nonzero(np.isfinite(reach))
    return ReachMap(reach, _HALF_X, _HALF_Y, _CELL, np.column_stack([xs[ix], ys[iy], reach[iy, ix]]))


def table_plane(points: np.ndarray, rng: np.random.Generator, tol: float = 0.003, tries: int = 200) -> np.ndarray:
    """The plane (unit normal n, offset o: n . p + o = 0, n towards the camera) with the most ``points``
    (N, 3) within ``tol`` metres: RANSAC over a subsample, refined by least squares on its inliers."""
    sample = points[rng.choice(len(points), min(len(points), 4000), replace=False)]
    best, best_count = None, -1
    for _ in range(tries):
        p0, p1, p2 = sample[rng.choice(len(sample), 3, replace=False)]
        n = np.cross(p1 - p0, p2 - p0)
        if np.linalg.norm(n) < 1e-12:
            continue
        n /= np.linalg.norm(n)
        count = int((np.abs(sample @ n - n @ p0) < tol).sum())
        if count > best_count:
            best, best_count = (n, -n @ p0), count
    n, o = best
    near = sample[np.abs(sample @ n + o) < tol]
    centre = near.mean(axis=0)
    n = np.linalg.svd(near - centre)[2][-1]
    if n[2] > 0:  # the camera looks along +z: the table's normal towards it has negative z
        n = -n
    return np.array([*n, -n @ centre])


class FootprintCheck:
    """Built once per frame from its depth (H, W) metres (0 = no reading) and intrinsics ``K``; then
    :meth:`hits` and :meth:`clear` for any number of grasp rectangles.

    The pinch site goes where ``grasp_pose`` puts it: ``depth_offset`` below the near surface under the
    rectangle (``rect_depth``), along the rectangle centre's ray.

    Not done: going deeper where the gripper has room (up to the pads' length, 33 mm). On a development
    seed it lost 3 pear trials of 12 (the palm on the stem, which the sensor model drops out as an edge,
    and a slip lower on the body) and gained none; see docs/results-grasp-eval.md."""

    def __init__(
        self,
        depth: np.ndarray,
        K: np.ndarray,
        margin: float = 0.003,
        min_hits: int = 5,
        table_margin: float = 0.005,
        table_clearance: float = 0.002,
        depth_offset: float = 0.015,
        seed: int = 0,
    ):
        self.K, self.margin, self.min_hits, self.table_clearance = K, margin, min_hits, table_clearance
        self.depth_offset = depth_offset
        self.depth = depth
        v, u = np.nonzero(depth > 0)
        z = depth[v, u].astype(np.float64)
        pts = np.column_stack([(u - K[0, 2]) * z / K[0, 0], (v - K[1, 2]) * z / K[1, 1], z])
        self.table = table_plane(pts, np.random.default_rng(seed)) if len(pts) >= 3 else None
        if self.table is not None:  # what stands above the table; the table itself is checked as a plane
            pts = pts[pts @ self.table[:3] + self.table[3] > table_margin]
        self.points = pts
        self.map = gripper_reach_map()

    def hits(self, rect: GraspRect, offset: float | None = None) -> int:
        """Surface points in the open gripper's way (deeper than ``margin``) with the pinch site ``offset``
        metres (default ``depth_offset``) below the near surface under ``rect``, along its ray as
        ``grasp_pose`` places it; ``min_hits`` when the gripper comes within ``table_clearance`` of the table."""
        from grasp_eval.grasp_pose import rect_depth

        m = self.map
        ray = np.linalg.solve(self.K, np.array([rect.x, rect.y, 1.0]))
        pinch = (rect_depth(self.depth, rect) + (self.depth_offset if offset is None else offset)) * ray
        near = self.points[np.abs(self.points[:, :2] - pinch[:2]).max(axis=1) < np.hypot(m.half_x, m.half_y)]
        closing = np.array([np.cos(rect.angle), np.sin(rect.angle), 0.0])
        frame = np.column_stack([np.cross(closing, [0.0, 0.0, 1.0]), closing, [0.0, 0.0, 1.0]])  # tool axes
        q = (near - pinch) @ frame
        ix = np.floor((q[:, 0] + m.half_x) / m.cell).astype(int)
        iy = np.floor((q[:, 1] + m.half_y) / m.cell).astype(int)
        ok = (ix >= 0) & (ix < m.reach.shape[1]) & (iy >= 0) & (iy < m.reach.shape[0])
        n = int((q[ok, 2] < m.reach[iy[ok], ix[ok]] - self.margin).sum())
        if self.table is not None:  # the open gripper within table_clearance of the table: blocked outright
            low = pinch + m.cells @ frame.T
            if (low @ self.table[:3] + self.table[3] < self.table_clearance).any():
                n = max(n, self.min_hits)
        return n

    def clear(self, rect: GraspRect) -> bool:
        """Whether the open gripper comes down to ``depth_offset`` below the near surface at ``rect``."""
        return self.hits(rect) < self.min_hits

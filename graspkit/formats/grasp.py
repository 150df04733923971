"""Image grasp rectangles and the Cornell and Jacquard file layouts.

A :class:`GraspRect` is a planar parallel-jaw grasp in pixels (x right, y down):

* ``(x, y)``: centre; ``angle``: closing direction, radians from +x towards +y, in [-pi/2, pi/2);
* ``opening``: rectangle length along the closing direction (the gripper opening), pixels;
* ``jaw``: rectangle size along the jaws (the finger width), pixels.

Corner order (Cornell files, as GG-CNN and GR-ConvNet read them): p0 -> p1 runs along the closing
direction (its length is the opening), p1 -> p2 along the jaw. Those loaders compute the angle as
``atan2(-(y1 - y0), x1 - x0)`` (counter-clockwise on screen), which is ``-angle`` here. Jacquard's
``x;y;theta;w;h`` has theta in degrees in the same sense as ``angle`` here (the loaders negate it),
``w`` the opening and ``h`` the jaw size.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from graspkit.errors import UserError

# Decimals that label files keep: far finer than any use (a nanometre, a millionth of a pixel), far coarser
# than the last-bit differences between CPUs (numpy and OpenBLAS pick AVX2 or AVX-512 code at run time),
# so one seed gives the same bytes on every x86 machine.
PIXEL_DECIMALS = 6
ANGLE_DECIMALS = 9
METRE_DECIMALS = 9


def rounded(values, decimals: int):
    """A float, or a nested tuple/list of floats, rounded to ``decimals`` (as plain floats, nested lists)."""
    if isinstance(values, (list, tuple, np.ndarray)):
        return [rounded(v, decimals) for v in values]
    return round(float(values), decimals)


def wrap_angle(a: float) -> float:
    """Wrap to [-pi/2, pi/2): a parallel-jaw grasp is the same after a half turn."""
    return float((a + np.pi / 2) % np.pi - np.pi / 2)


@dataclass(frozen=True)
class GraspRect:
    x: float
    y: float
    angle: float
    opening: float
    jaw: float

    def corners(self) -> np.ndarray:
        """(4, 2) float corners as (x, y), in Cornell order."""
        a = np.array([np.cos(self.angle), np.sin(self.angle)]) * self.opening / 2
        b = np.array([-np.sin(self.angle), np.cos(self.angle)]) * self.jaw / 2
        c = np.array([self.x, self.y])
        return np.stack([c - a - b, c + a - b, c + a + b, c - a + b])

    @staticmethod
    def from_corners(pts: np.ndarray) -> GraspRect:
        """Inverse of :meth:`corners` for (4, 2) (x, y) corners in Cornell order."""
        pts = np.asarray(pts, float)
        d01, d12 = pts[1] - pts[0], pts[2] - pts[1]
        c = pts.mean(axis=0)
        return GraspRect(
            float(c[0]),
            float(c[1]),
            wrap_angle(np.arctan2(d01[1], d01[0])),
            float(np.hypot(*d01)),
            float(np.hypot(*d12)),
        )

    def to_json(self) -> dict:
        """x, y (pixels), angle (radians), opening and jaw (pixels) as plain floats, rounded (1e-6 px, 1e-9 rad)
        below any use, so the last-bit differences of a CPU's vector code do not change the file's bytes."""
        px = PIXEL_DECIMALS
        return {
            "x": rounded(self.x, px),
            "y": rounded(self.y, px),
            "angle": rounded(self.angle, ANGLE_DECIMALS),
            "opening": rounded(self.opening, px),
            "jaw": rounded(self.jaw, px),
        }


def cornell_text(rects: list[GraspRect]) -> str:
    """Cornell ``pcdNNNNcpos.txt`` / ``cneg.txt`` text: four ``x y`` lines per rectangle."""
    return "".join(f"{x:.2f} {y:.2f}\n" for r in rects for x, y in r.corners())


def read_cornell(path: Path) -> list[GraspRect]:
    """Read a Cornell corner file; rectangles with NaN corners (present in the original data) are skipped."""
    vals = [line.split() for line in Path(path).read_text().splitlines() if line.strip()]
    try:
        pts = np.array(vals, float).reshape(-1, 4, 2) if vals else np.zeros((0, 4, 2))
    except ValueError:
        raise UserError(
            f"{path} is not a Cornell rectangle file (four 'x y' lines of numbers a rectangle); regenerate it"
        ) from None
    return [GraspRect.from_corners(p) for p in pts if np.all(np.isfinite(p))]


def jacquard_text(rects: list[GraspRect]) -> str:
    """Jacquard ``*_grasps.txt`` text: ``x;y;theta;w;h`` per line, theta in degrees."""
    return "".join(f"{r.x:.2f};{r.y:.2f};{np.degrees(r.angle):.2f};{r.opening:.2f};{r.jaw:.2f}\n" for r in rects)


def read_jacquard(path: Path) -> list[GraspRect]:
    """The grasps of a Jacquard ``*_grasps.txt`` (x;y;angle degrees;opening;jaw, pixels a line)."""
    out = []
    for line in Path(path).read_text().splitlines():
        if line.strip():
            try:
                x, y, theta, w, h = (float(v) for v in line.split(";"))
            except ValueError:
                raise UserError(f"{path}: {line.strip()!r} is not a Jacquard grasp line (x;y;theta;w;h)") from None
            out.append(GraspRect(x, y, wrap_angle(np.radians(theta)), w, h))
    return out

"""The ChArUco calibration board: a capture's metric scale, up axis and ground plane (reconstruct), and
the target of the hand-eye calibration (grasp_eval).

Board frame (OpenCV's): origin at the board's top-left chessboard corner as printed, x to the right,
y down the printed page, z into the board. In the capture scene the board lies on the plane z = 0 with
its centre at the world origin and the printed page's "up" along world +y, so a board point (X, Y, 0)
is the world point (X - W/2, H/2 - Y, 0) with W, H the board's size: see :func:`board_to_world`.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, fields
from pathlib import Path

import cv2
import numpy as np

from graspkit.errors import UserError
from graspkit.files import write_text


@dataclass(frozen=True)
class BoardConfig:
    squares_x: int = 9
    squares_y: int = 7
    square_length: float = 0.03  # metres
    marker_length: float = 0.022  # metres
    dictionary: str = "DICT_5X5_100"
    pixels_per_metre: int = 8000  # resolution of the printed (rendered) board texture

    def __post_init__(self) -> None:
        if self.squares_x < 3 or self.squares_y < 3:
            raise UserError("a ChArUco board needs at least 3 x 3 squares")
        if not 0.005 <= self.square_length <= 0.2:  # what `reconstruct board` prints: 5-200 mm squares
            raise UserError(
                f"square_length must be 0.005-0.2 metres (0.03 for 30 mm squares), got {self.square_length}: the "
                "board's lengths are in metres"
            )
        if not 0 < self.marker_length < self.square_length:
            raise UserError("marker_length must be positive and smaller than square_length")
        if not hasattr(cv2.aruco, self.dictionary):
            raise UserError(f"unknown ArUco dictionary {self.dictionary}; use e.g. DICT_5X5_100")
        markers = self.squares_x * self.squares_y // 2
        known = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, self.dictionary)).bytesList.shape[0]
        if markers > known:
            raise UserError(
                f"a {self.squares_x}x{self.squares_y} board has {markers} markers but {self.dictionary} only {known}; "
                "use fewer squares or a larger dictionary (e.g. DICT_5X5_1000)"
            )
        if not 2000 <= self.pixels_per_metre <= 40000:
            raise UserError(f"pixels_per_metre must be 2000-40000 (default 8000), got {self.pixels_per_metre}")

    @property
    def size(self) -> tuple[float, float]:
        """(W, H) of the board in metres."""
        return self.squares_x * self.square_length, self.squares_y * self.square_length

    def board(self) -> cv2.aruco.CharucoBoard:
        """The OpenCV board object of this layout (squares and markers in metres)."""
        dictionary = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, self.dictionary))
        return cv2.aruco.CharucoBoard(
            (self.squares_x, self.squares_y), self.square_length, self.marker_length, dictionary
        )

    def image(self) -> np.ndarray:
        """(H_px, W_px) uint8 board picture, exactly ``pixels_per_metre`` pixels a metre, no margin."""
        w, h = self.size
        return self.board().generateImage(
            (round(w * self.pixels_per_metre), round(h * self.pixels_per_metre)), marginSize=0
        )

    def save(self, path: Path) -> None:
        """``path`` as JSON (written atomically)."""
        write_text(path, json.dumps(asdict(self), indent=2, sort_keys=True) + "\n")

    @staticmethod
    def load(path: Path) -> BoardConfig:
        """The board in a ``board.json``; a missing or foreign file is a one-line error."""
        try:
            data = json.loads(Path(path).read_text())
        except (OSError, ValueError) as exc:
            raise UserError(f"cannot read the board description {path}: {exc}") from None
        kinds = {f.name: f.type for f in fields(BoardConfig)}
        fix = "write it with `reconstruct board`, or give every field as that file does"
        if not isinstance(data, dict):
            raise UserError(f"the board description {path} is not a JSON object of {', '.join(kinds)}; {fix}")
        if unknown := sorted(set(data) - set(kinds)):
            raise UserError(
                f"the board description {path} has unknown field(s) {', '.join(unknown)} "
                f"(known: {', '.join(kinds)}); {fix}"
            )
        accepts = {"int": ((int,), "a whole number"), "float": ((int, float), "a number")}
        accepts["str"] = ((str,), "a name such as DICT_5X5_100")
        for name, value in data.items():
            want, what = accepts[kinds[name]]
            if isinstance(value, bool) or not isinstance(value, want):
                raise UserError(f"the board description {path}: {name} is {value!r}, not {what}")
        try:
            return BoardConfig(**data)
        except UserError as exc:
            raise UserError(f"the board description {path}: {exc}") from None


def board_to_world(cfg: BoardConfig) -> np.ndarray:
    """(4, 4) transform from the board frame to the world (board centred at the origin, face up)."""
    w, h = cfg.size
    tf = np.eye(4)
    tf[:3, :3] = np.diag([1.0, -1.0, -1.0])  # x stays, y (down the page) -> -y, z (into board) -> -z (down)
    tf[:3, 3] = [-w / 2, h / 2, 0.0]
    return tf


def corners_in_world(cfg: BoardConfig) -> np.ndarray:
    """(N, 3) the board's ChArUco corners in the world frame (metres, on z = 0), in corner-id order."""
    corners = cfg.board().getChessboardCorners().astype(np.float64)
    tf = board_to_world(cfg)
    return corners @ tf[:3, :3].T + tf[:3, 3]


def detect(cfg: BoardConfig, image: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """ChArUco corners in an image: (ids (N,), pixels (N, 2) as (x, y)); empty arrays if none."""
    gray = image if image.ndim == 2 else cv2.cvtColor(image, cv2.COLOR_RGB2GRAY)
    corners, ids, _, _ = cv2.aruco.CharucoDetector(cfg.board()).detectBoard(gray)
    if ids is None or len(ids) == 0:
        return np.zeros(0, int), np.zeros((0, 2))
    return ids.ravel().astype(int), corners.reshape(-1, 2).astype(float)


def estimate_pose(cfg: BoardConfig, image: np.ndarray, K: np.ndarray, min_corners: int = 6) -> np.ndarray | None:
    """World-from-camera (4, 4, OpenCV camera frame) from the board seen in ``image``; None if too few corners."""
    return estimate_pose_with(cfg, image, K, None, min_corners)


def estimate_pose_with(
    cfg: BoardConfig, image: np.ndarray, K: np.ndarray, dist: np.ndarray | None, min_corners: int = 6
) -> np.ndarray | None:
    """As :func:`estimate_pose`, with OpenCV distortion coefficients ``dist`` (or None)."""
    return pose_from_corners(cfg, *detect(cfg, image), K, dist, min_corners)


def pose_from_corners(
    cfg: BoardConfig, ids: np.ndarray, px: np.ndarray, K: np.ndarray, dist: np.ndarray | None, min_corners: int = 6
) -> np.ndarray | None:
    """World-from-camera (4, 4) by PnP from the corners :func:`detect` found; None if fewer than ``min_corners``."""
    if len(ids) < min_corners:
        return None
    obj = cfg.board().getChessboardCorners()[ids]
    ok, rvec, tvec = cv2.solvePnP(obj.astype(np.float64), px, K, dist, flags=cv2.SOLVEPNP_ITERATIVE)
    if not ok:
        return None
    cam_from_board = np.eye(4)
    cam_from_board[:3, :3], _ = cv2.Rodrigues(rvec)
    cam_from_board[:3, 3] = tvec.ravel()
    return board_to_world(cfg) @ np.linalg.inv(cam_from_board)


def write_board_mesh(path: Path, cfg: BoardConfig, thickness: float = 0.002) -> None:
    """OBJ of a thin slab whose top face (z = 0, normal +z) carries the board texture, centred on the
    origin: uv (0, 0) at (-W/2, -H/2), so the printed page's "up" is +y (as :func:`board_to_world`)."""
    w, h = cfg.size
    top = [(-w / 2, -h / 2, 0), (w / 2, -h / 2, 0), (w / 2, h / 2, 0), (-w / 2, h / 2, 0)]
    bottom = [(x, y, -thickness) for x, y, _ in top]
    uv = [(0, 0), (1, 0), (1, 1), (0, 1)] * 2
    faces = [
        (1, 2, 3),
        (1, 3, 4),
        (5, 7, 6),
        (5, 8, 7),
        (1, 5, 6),
        (1, 6, 2),
        (2, 6, 7),
        (2, 7, 3),
        (3, 7, 8),
        (3, 8, 4),
        (4, 8, 5),
        (4, 5, 1),
    ]
    lines = [f"v {x:.6f} {y:.6f} {z:.6f}" for x, y, z in top + bottom]
    lines += [f"vt {u} {v}" for u, v in uv]
    lines += [f"f {a}/{a} {b}/{b} {c}/{c}" for a, b, c in faces]
    Path(path).write_text("\n".join(lines) + "\n")

"""Render a realistic photo set of a reference mesh standing on a ChArUco board, with the true poses.

``capture(cfg, mesh, out)`` writes::

    images/view_NNN.png   RGB photos (rings of views around the object, lighting varied per view,
                          optional Gaussian blur and sensor noise); ``view_NNN.jpg`` with ``jpeg_quality``
    cameras.json          K and world_from_camera (OpenCV frame) of every view, and world_from_object
                          (where the mesh stands): the ground truth
    board.json            the board (squares, sizes, dictionary) for `reconstruct run --board`
    capture.json          config, seed, mesh checksum, commit and versions

World frame: the board lies on z = 0 centred at the origin (see ``reconstruct.board``); the mesh's
origin (its footprint centre) stands at the origin, or, for the second photo set of an object (the
side the board hid: ``turned_over``), the mesh stands upside down (turned 180 deg about the world x
axis, then ``yaw_deg`` about the vertical), its lowest point on the board, at ``offset``.
Units: metres; pixels (x, y).

Closer to real photos (``CaptureConfig.realistic()``, ``reconstruct capture --realistic``): exposure and white
balance drawn per photo, radial lens distortion (COLMAP's SIMPLE_RADIAL model, the true k1 in cameras.json),
JPEG compression, a textured table and other objects around the board. All off by default: the benchmark's
default capture stays what it was measured on.
"""

from __future__ import annotations

import hashlib
import shutil
import sys
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

from graspkit.camera import Camera
from graspkit.charuco import BoardConfig, write_board_mesh
from graspkit.errors import UserError, check_seed
from graspkit.files import imwrite
from graspkit.meshes import load_mesh
from graspkit.provenance import atomic_output_dir, provenance, write_json


@dataclass(frozen=True)
class CaptureConfig:
    """Camera rings: ``views_per_ring`` views at each elevation (degrees above the board), at
    ``distance`` metres (a range, drawn per view) from a point ``target_height`` above the board."""

    # The defaults are the capture `reconstruct run` is measured and tested on (benchmarks/reconstruct_accuracy.py):
    # 48 photos, two rings of 24, neighbours 15 degrees apart, as its stereo needs on a plain object.
    seed: int = 0
    width: int = 640
    height: int = 480
    fovy_deg: float = 50.0
    elevations_deg: tuple[float, ...] = (25.0, 50.0)
    views_per_ring: int = 24
    distance: tuple[float, float] = (0.40, 0.50)
    target_height: float = 0.05
    jitter_deg: float = 4.0  # azimuth and elevation jitter per view
    light_intensity: tuple[float, float] = (0.5, 0.9)
    blur_sigma_px: tuple[float, float] = (0.0, 0.6)
    noise_sigma: float = 2.0  # sensor noise, 8-bit grey levels
    board: BoardConfig = field(default_factory=BoardConfig)
    turned_over: bool = False  # the object stands upside down (the photos of its other side)
    yaw_deg: float = 0.0  # the object's turn about the vertical
    offset: tuple[float, float] = (0.0, 0.0)  # metres: where on the board the object stands
    # Closer to real photos (all off by default; ``realistic()`` turns them on):
    exposure: tuple[float, float] = (1.0, 1.0)  # gain on the whole photo, drawn per photo
    white_balance: float = 0.0  # each channel's gain drawn from 1 +- this, per photo
    radial_k1: float = 0.0  # lens distortion x_d = x (1 + k1 r^2), normalised coordinates (COLMAP's SIMPLE_RADIAL)
    jpeg_quality: int = 0  # 0: PNG; else JPEG of this quality
    clutter: int = 0  # things standing around the board (boxes and cylinders, textured)
    table_texture: bool = False  # a wood-like noise texture on the table instead of a plain colour

    @staticmethod
    def realistic(**overrides) -> CaptureConfig:
        """The capture closer to real photos: exposure 0.7-1.3, white balance +-6%, k1 -0.08 (a phone's main
        camera is of this order, barrel), JPEG quality 85, 6 things around the board, a textured table."""
        values = {"exposure": (0.7, 1.3), "white_balance": 0.06, "radial_k1": -0.08, "jpeg_quality": 85}
        return CaptureConfig(**{**values, "clutter": 6, "table_texture": True, **overrides})

    def __post_init__(self) -> None:
        if not 0 < self.exposure[0] <= self.exposure[1]:
            raise UserError("exposure must be a range (low, high) of gains with 0 < low <= high")
        if not 0 <= self.white_balance < 0.5 or not -0.5 < self.radial_k1 < 0.5:
            raise UserError("white balance must lie in [0, 0.5) and the radial distortion k1 in (-0.5, 0.5)")
        if not (self.jpeg_quality == 0 or 10 <= self.jpeg_quality <= 100):
            raise UserError("JPEG quality must be 0 (PNG) or 10-100")
        if not 0 <= self.clutter <= 20:
            raise UserError("clutter must be 0-20 things around the board")
        if self.views_per_ring < 1 or not self.elevations_deg:
            raise UserError("a capture needs at least one ring with one view")
        if self.views_per_ring > 360:  # one a degree; 100,000 rendered for minutes before anything was said
            raise UserError(f"--views-per-ring must be 1-360 (default 24), got {self.views_per_ring}")
        if not all(0 < e < 90 for e in self.elevations_deg):
            raise UserError("ring elevations must lie strictly between 0 and 90 degrees")
        if not 0.05 < self.distance[0] <= self.distance[1]:
            raise UserError("distance must be a range (low, high) of metres with 0.05 < low <= high")
        check_seed(self.seed)
        if min(self.width, self.height) < 64 or max(self.width, self.height) > 8192:
            raise UserError(f"--width and --height must be 64-8192 pixels, got {self.width} x {self.height}")
        if not np.isfinite(self.yaw_deg):
            raise UserError(f"--yaw must be a number of degrees, got {self.yaw_deg}")
        if not np.all(np.isfinite(self.offset)):
            raise UserError(f"--offset must be X,Y in metres, got {self.offset}")

    def world_from_object(self, vertices: np.ndarray) -> np.ndarray:
        """(4, 4) pose of the mesh (vertices (V, 3) in its own frame) on the board: turned over and about
        the vertical as configured, lowest point on z = 0, origin above ``offset``."""
        turn = np.diag([1.0, -1.0, -1.0]) if self.turned_over else np.eye(3)
        c, s = np.cos(np.deg2rad(self.yaw_deg)), np.sin(np.deg2rad(self.yaw_deg))
        rot = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]) @ turn
        tf = np.eye(4)
        tf[:3, :3] = rot
        tf[:3, 3] = [self.offset[0], self.offset[1], -float((np.asarray(vertices) @ rot.T)[:, 2].min())]
        return tf

    @property
    def n_views(self) -> int:
        """Photos in the set: rings x views a ring."""
        return len(self.elevations_deg) * self.views_per_ring


@dataclass(frozen=True)
class Look:
    """How the object's surface renders: its MTL's first material (Kd, Ks, Ns), else plain grey."""

    rgba: tuple[float, float, float, float] = (0.7, 0.7, 0.7, 1.0)
    specular: float = 0.3
    shininess: float = 0.5
    from_mtl: bool = False


def _look(mesh: Path) -> Look:
    """The first material of the OBJ's MTL: diffuse colour, specular (mean of Ks) and shininess (Ns / 1000)."""
    from assets.importer import obj_materials

    materials = obj_materials(mesh) if mesh.suffix.lower() == ".obj" else {}
    values = next(iter(materials.values()), {})
    values = {k: v for k, v in values.items() if k in ("Kd", "Ks", "Ns")}
    if not values:
        return Look()
    kd = (values.get("Kd", [0.7, 0.7, 0.7]) * 3)[:3]
    return Look(
        rgba=(*(float(np.clip(c, 0, 1)) for c in kd), 1.0),
        specular=float(np.clip(np.mean(values.get("Ks", [0.3])), 0, 1)),
        shininess=float(np.clip(values.get("Ns", 500.0) / 1000.0, 0, 1)),
        from_mtl=True,
    )


def _own_texture(mesh: Path) -> Path | None:
    """The mesh's own texture: the first ``map_Kd`` image of its MTL that exists, else ``<stem>.png``."""
    from assets.importer import obj_textures

    if mesh.suffix.lower() == ".obj":
        for image in obj_textures(mesh).values():
            if image.is_file():
                return image
    png = mesh.with_suffix(".png")
    return png if png.is_file() else None


def _uv(path: Path) -> np.ndarray | None:
    """Per-vertex UVs (V, 2) of the mesh at ``path``, or None if it has none."""
    uv = getattr(load_mesh(path, process=False).visual, "uv", None)
    return None if uv is None else np.asarray(uv)


def _scene_xml(
    mesh: Path,
    texture: Path | None,
    look: Look,
    board_obj: Path,
    board_png: Path,
    cfg: CaptureConfig,
    world_from_object: np.ndarray,
    clutter: tuple[str, str] = ("", ""),
) -> str:
    import mujoco

    clutter_assets, clutter_geoms = clutter
    quat = np.zeros(4)
    mujoco.mju_mat2Quat(quat, world_from_object[:3, :3].ravel())
    pose = f'pos="{" ".join(f"{x:.9g}" for x in world_from_object[:3, 3])}" quat="{" ".join(f"{q:.9g}" for q in quat)}"'
    shine = f'specular="{look.specular:.4g}"' + (f' shininess="{look.shininess:.4g}"' if look.from_mtl else "")
    obj_material = (
        f'<texture name="obj" type="2d" file="{texture}"/><material name="obj" texture="obj" {shine}/>'
        if texture
        else f'<material name="obj" rgba="{" ".join(f"{c:.4g}" for c in look.rgba)}" {shine}/>'
    )
    table, plane = "", 'rgba="0.45 0.42 0.38 1"'
    if cfg.table_texture:
        table = (
            '<texture name="table" type="2d" file="table.png"/><material name="table" texture="table" texrepeat="4 4"/>'
        )
        plane = 'material="table"'
    return f"""<mujoco model="capture">
  <visual>
    <global offwidth="{max(cfg.width, 640)}" offheight="{max(cfg.height, 480)}"/>
    <quality shadowsize="0" offsamples="0"/>
    <headlight ambient="0.25 0.25 0.25" diffuse="0.3 0.3 0.3" specular="0 0 0"/>
    <map znear="0.01" zfar="10"/>
  </visual>
  <asset>
    <texture name="board" type="2d" file="{board_png}"/>
    <material name="board" texture="board" specular="0.05"/>
    {obj_material}
    {table}
    {clutter_assets}
    <mesh name="board" file="{board_obj}"/>
    <mesh name="obj" file="{mesh}"/>
  </asset>
  <worldbody>
    <light name="key" pos="0.6 -0.4 1.2" dir="-0.6 0.4 -1.2" diffuse="0.7 0.7 0.7" castshadow="false"/>
    <light name="fill" pos="-0.5 0.6 0.9" dir="0.5 -0.6 -0.9" diffuse="0.3 0.3 0.3" castshadow="false"/>
    <geom type="plane" size="2 2 0.1" pos="0 0 -0.002" {plane}/>
    {clutter_geoms}
    <geom type="mesh" mesh="board" material="board" contype="0" conaffinity="0"/>
    <body name="obj" {pose}><geom type="mesh" mesh="obj" material="obj" contype="0" conaffinity="0"/></body>
    <camera name="cam" pos="0 0 1" fovy="{cfg.fovy_deg}"/>
  </worldbody>
</mujoco>
"""


def _clutter(cfg: CaptureConfig, rng: np.random.Generator) -> tuple[str, str]:
    """(assets, geoms) of ``cfg.clutter`` boxes and cylinders, 25-80 mm, standing 0.21-0.32 m from the board's
    centre (beyond its corners), each with its own checker-and-speckle texture, as MJCF fragments."""
    assets, geoms = [], []
    for k in range(cfg.clutter):
        a = 2 * np.pi * (k + rng.uniform(0.2, 0.8)) / cfg.clutter
        r = rng.uniform(0.21, 0.32)
        w, h = rng.uniform(0.025, 0.08), rng.uniform(0.025, 0.08)
        c1, c2 = rng.uniform(0.1, 0.9, 3), rng.uniform(0.1, 0.9, 3)
        rgb = lambda c: " ".join(f"{v:.3f}" for v in c)  # noqa: E731
        assets.append(
            f'<texture name="clutter{k}" type="cube" builtin="checker" rgb1="{rgb(c1)}" rgb2="{rgb(c2)}" '
            f'mark="random" random="0.3" markrgb="{rgb(1 - c1)}" width="64" height="64"/>'
            f'<material name="clutter{k}" texture="clutter{k}"/>'
        )
        kind = "box" if k % 2 == 0 else "cylinder"
        size = f"{w / 2:.4f} {w / 2:.4f} {h / 2:.4f}" if kind == "box" else f"{w / 2:.4f} {h / 2:.4f}"
        geoms.append(
            f'<geom type="{kind}" size="{size}" pos="{r * np.cos(a):.4f} {r * np.sin(a):.4f} {h / 2:.4f}" '
            f'euler="0 0 {rng.uniform(0, 180):.1f}" material="clutter{k}" contype="0" conaffinity="0"/>'
        )
    return "".join(assets), "\n    ".join(geoms)


def _table_texture(rng: np.random.Generator, size: int = 512) -> np.ndarray:
    """(size, size, 3) uint8 BGR: a wood-like table top (streaks along x and fine grain), seeded."""
    # Filtered in the Fourier domain, so the texture tiles without seams (texrepeat on the table).
    fy, fx = np.meshgrid(np.fft.fftfreq(size), np.fft.fftfreq(size), indexing="ij")
    blur = np.exp(-2 * np.pi**2 * ((12.0 * fx) ** 2 + (0.8 * fy) ** 2))
    grain = np.real(np.fft.ifft2(np.fft.fft2(rng.normal(0.0, 1.0, (size, size))) * blur)).astype(np.float32)
    fine = rng.normal(0.0, 0.25, (size, size)).astype(np.float32)
    v = np.clip(0.5 + 0.18 * grain / max(float(grain.std()), 1e-6) + 0.05 * fine, 0, 1)
    wood = np.array([40, 85, 140], np.float32)  # BGR
    return np.clip(v[..., None] * wood * 1.6, 0, 255).astype(np.uint8)


def distortion_maps(K: np.ndarray, k1: float, width: int, height: int) -> tuple[np.ndarray, np.ndarray]:
    """cv2.remap maps that turn an ideal pinhole image into one with radial distortion k1 (SIMPLE_RADIAL:
    x_d = x (1 + k1 r^2) in normalised coordinates): for each distorted pixel, where it lies undistorted."""
    u, v = np.meshgrid(np.arange(width, dtype=np.float64), np.arange(height, dtype=np.float64))
    xd, yd = (u - K[0, 2]) / K[0, 0], (v - K[1, 2]) / K[1, 1]
    x, y = xd.copy(), yd.copy()
    for _ in range(20):  # fixed point: x = x_d / (1 + k1 |x|^2)
        f = 1 + k1 * (x * x + y * y)
        x, y = xd / f, yd / f
    return (x * K[0, 0] + K[0, 2]).astype(np.float32), (y * K[1, 1] + K[1, 2]).astype(np.float32)


def _as_photographed(img: np.ndarray, cfg: CaptureConfig, rng: np.random.Generator, maps) -> np.ndarray:
    """The exposure and white balance of one photo, then the lens distortion (uint8 RGB in and out)."""
    if cfg.exposure != (1.0, 1.0) or cfg.white_balance:
        gain = rng.uniform(*cfg.exposure) * rng.uniform(1 - cfg.white_balance, 1 + cfg.white_balance, 3)
        img = np.clip(img.astype(np.float32) * gain.astype(np.float32), 0, 255).astype(np.uint8)
    if maps is not None:
        img = cv2.remap(img, maps[0], maps[1], cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
    return img


def camera_poses(cfg: CaptureConfig, rng: np.random.Generator) -> list[Camera]:
    """Rings of views looking at (0, 0, target_height), jittered; the image x axis stays horizontal."""
    cams = []
    for ring, elev in enumerate(cfg.elevations_deg):
        for k in range(cfg.views_per_ring):
            az = np.deg2rad(
                360.0 * k / cfg.views_per_ring + ring * 180.0 / cfg.views_per_ring + rng.uniform(-1, 1) * cfg.jitter_deg
            )
            el = np.deg2rad(elev + rng.uniform(-1, 1) * cfg.jitter_deg)
            dist = rng.uniform(*cfg.distance)
            target = np.array([0.0, 0.0, cfg.target_height])
            eye = target + dist * np.array([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)])
            cams.append(Camera.look_at(eye, target, cfg.fovy_deg, cfg.width, cfg.height))
    return cams


def _appearance(mesh: Path, texture: Path | None) -> tuple:
    """(the MTL's look, the texture image or None) of ``mesh``; a notice on stderr where it will be plain
    grey, a one-line error where a texture is given for a mesh without texture coordinates."""
    uv = _uv(mesh)
    look = _look(mesh)
    if texture is None:
        texture = _own_texture(mesh) if uv is not None else None
        if texture is None and not look.from_mtl:
            print(
                f"reconstruct capture: notice: {mesh.name} has no texture (no UVs, no map_Kd in its MTL, no "
                f"{mesh.with_suffix('.png').name} beside it): photographing it plain grey; pass --texture IMAGE",
                file=sys.stderr,
            )
    if texture is not None:
        texture = Path(texture).resolve()
        if uv is None:
            raise UserError(f"{mesh} has no texture coordinates, so the texture {texture} cannot be applied")
    return look, texture


def _checked_mesh(mesh: Path) -> np.ndarray:
    """The vertices of the mesh to photograph; one-line errors for a missing file, a format MuJoCo does not
    render, and a size that is not metres."""
    from assets.importer import SIZE_RANGE_M

    if not mesh.is_file():
        what = "is a folder" if mesh.is_dir() else "not found"
        raise UserError(f"mesh {mesh} {what}; pass an OBJ file, e.g. assets/cola/meshes/cola.obj")
    via_import = (
        f"`assets import {mesh.name} --name NAME --out DIR` converts, scales and poses it; capture "
        "DIR/NAME/meshes/NAME.obj"
    )
    if mesh.suffix.lower() not in (".obj", ".stl"):  # the formats MuJoCo renders
        raise UserError(
            f"reconstruct capture renders OBJ or STL meshes, not {mesh.suffix or 'a file without a suffix'}: {via_import}"
        )
    vertices = load_mesh(mesh, process=False).vertices
    _check_mujoco_takes(mesh)
    largest = float(np.max(np.ptp(vertices, axis=0)))
    lo, hi = 0.001, SIZE_RANGE_M[1]  # down to 1 mm: the tests photograph a near-empty board around a 3 mm cube
    if not lo <= largest <= hi:  # a mesh in millimetres would be photographed as a building on the board
        raise UserError(
            f"the mesh {mesh.name} is {largest:.3g} units across: capture takes metres (objects {lo * 1000:g} mm to "
            f"{hi:g} m); {via_import}"
        )
    return vertices


def _check_mujoco_takes(mesh: Path) -> None:
    """MuJoCo's own refusal of the mesh (under 4 vertices, flat, or open with no volume), as one line before any
    photo, instead of an internal error from the scene's compile."""
    import mujoco

    xml = (
        f'<mujoco><asset><mesh name="m" file="{mesh}"/></asset>'
        '<worldbody><body><freejoint/><geom type="mesh" mesh="m"/></body></worldbody></mujoco>'
    )
    try:
        mujoco.MjModel.from_xml_string(xml)
    except ValueError as exc:
        text = str(exc)
        known = {
            "at least 4 vertices": "it has fewer than 4 vertices",
            "coplanar": "all its vertices lie in one plane",
            "volume is too small": "its faces enclose almost no volume: an open surface",
        }
        why = next((v for k, v in known.items() if k in text), text.splitlines()[0].removeprefix("Error: ")[:120])
        raise UserError(
            f"MuJoCo cannot photograph the mesh {mesh.name}: {why}; capture photographs a solid object, so pass a "
            "closed mesh (OBJ or STL, metres)"
        ) from None


def capture(cfg: CaptureConfig, mesh: Path, out: Path, texture: Path | None = None, overwrite: bool = False) -> Path:
    """Render the photo set of ``mesh`` (OBJ, metres, z up, origin at its footprint centre) into ``out``.

    ``texture``: the mesh's UV texture; by default the image its MTL names (``map_Kd``), else ``<mesh
    stem>.png`` beside it (the layout of this project's assets). Without one the object has its MTL's
    colour (Kd), or is plain grey, with a notice on stderr. The MTL's Ks and Ns set how glossy it looks.
    """
    import mujoco

    mesh = Path(mesh).resolve()
    vertices = _checked_mesh(mesh)
    look, texture = _appearance(mesh, texture)
    rng = np.random.default_rng(cfg.seed)
    with atomic_output_dir(Path(out), overwrite=overwrite) as tmp:
        work = tmp / ".scene"
        work.mkdir()
        board_png = work / "board.png"
        imwrite(board_png, cv2.cvtColor(cfg.board.image(), cv2.COLOR_GRAY2BGR))
        write_board_mesh(work / "board.obj", cfg.board)
        world_from_object = cfg.world_from_object(vertices)
        # Its own generator: the realism options leave the views and the lighting of a seed as they were.
        scene_rng = np.random.default_rng([cfg.seed, 1])
        if cfg.table_texture:
            imwrite(work / "table.png", _table_texture(scene_rng))
        xml = _scene_xml(
            mesh, texture, look, work / "board.obj", board_png, cfg, world_from_object, _clutter(cfg, scene_rng)
        )
        (work / "scene.xml").write_text(xml)  # beside table.png, which it names relative to itself
        model = mujoco.MjModel.from_xml_path(str(work / "scene.xml"))
        data = mujoco.MjData(model)
        cams = camera_poses(cfg, rng)
        images = tmp / "images"
        images.mkdir()
        base_diffuse = model.light_diffuse.copy()
        records = []
        maps = distortion_maps(cams[0].K, cfg.radial_k1, cfg.width, cfg.height) if cfg.radial_k1 else None
        with mujoco.Renderer(model, cfg.height, cfg.width) as renderer:
            for k, cam in enumerate(cams):
                rot_mj = cam.world_from_camera[:3, :3] @ np.diag([1.0, -1.0, -1.0])  # MuJoCo camera: y up, z back
                quat = np.zeros(4)
                mujoco.mju_mat2Quat(quat, rot_mj.ravel())
                model.cam_pos[0], model.cam_quat[0] = cam.eye, quat
                model.light_diffuse[:] = base_diffuse * rng.uniform(*cfg.light_intensity) / 0.7
                mujoco.mj_forward(model, data)
                renderer.update_scene(data, camera="cam")
                img = renderer.render().astype(np.float32)
                sigma = rng.uniform(*cfg.blur_sigma_px)
                if sigma > 0.05:
                    img = cv2.GaussianBlur(img, (0, 0), sigma)
                img = np.clip(img + rng.normal(0.0, cfg.noise_sigma, img.shape), 0, 255).astype(np.uint8)
                img = _as_photographed(img, cfg, scene_rng, maps)
                name = f"view_{k:03d}." + ("jpg" if cfg.jpeg_quality else "png")
                params = (cv2.IMWRITE_JPEG_QUALITY, cfg.jpeg_quality) if cfg.jpeg_quality else ()
                imwrite(images / name, cv2.cvtColor(img, cv2.COLOR_RGB2BGR), params)
                records.append(
                    {
                        "image": f"images/{name}",
                        "K": cam.K,
                        "radial_k1": cfg.radial_k1,
                        "world_from_camera": cam.world_from_camera,
                    }
                )
        shutil.rmtree(work)
        write_json(
            tmp / "cameras.json",
            {
                "frame": "OpenCV; world: board on z = 0, centred",
                "world_from_object": world_from_object,
                "views": records,
            },
        )
        cfg.board.save(tmp / "board.json")
        write_json(
            tmp / "capture.json",
            {
                "config": cfg,
                "mesh": mesh.name,
                "mesh_sha256": hashlib.sha256(mesh.read_bytes()).hexdigest(),
                "texture": texture.name if texture else None,
                "provenance": provenance(),
            },
        )
    return Path(out)

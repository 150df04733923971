"""Offscreen MuJoCo rendering that keeps one OpenGL context per thread.

``mujoco.Renderer`` makes a new OpenGL context for every model it renders. On Mesa's llvmpipe (the
machines this runs on) a model's first ``MjrContext`` in a fresh GL context costs ~150 ms more than in one
that has rendered before, so a dataset job paid that for every scene. :class:`Renderer` here takes the
same arguments and gives the same pixels as ``mujoco.Renderer`` (RGB, metric depth, segmentation; the
same code, tested bit for bit in ``tests/test_render.py``), but draws on its thread's GL context, made once.
"""

from __future__ import annotations

import atexit
import os
import threading

import cv2
import mujoco
import numpy as np

_local = threading.local()  # .gl: (GLContext, width, height, pid) of this thread
_inherited: list = []  # contexts a fork copied: kept, never freed (they belong to the parent)


def _gl_context(width: int, height: int):
    """This thread's GL context, made (or remade larger) on first use; None where mujoco has none (Filament)."""
    if mujoco.GLContext is None:
        return None
    held = getattr(_local, "gl", None)
    if held is not None and held[3] != os.getpid():  # inherited through fork: unusable here, and not ours to free
        _inherited.append(held)
        held = None
    if held is None or held[1] < width or held[2] < height:
        # A smaller one is dropped, not freed: renderers still open on it hold it until they are gone.
        size = (max(width, 640), max(height, 480)) if held is None else (max(width, held[1]), max(height, held[2]))
        _local.gl = (mujoco.GLContext(*size), *size, os.getpid())
    return _local.gl[0]


def _free_main() -> None:
    """Free the calling (main) thread's GL context before the interpreter tears modules down."""
    held = getattr(_local, "gl", None)
    if held is not None and held[3] == os.getpid():
        held[0].free()
    _local.gl = None


atexit.register(_free_main)


class Renderer:
    """``mujoco.Renderer``'s interface (``update_scene``, ``render``, the depth and segmentation switches,
    a context manager) on the thread's shared GL context. ``close`` frees the model's render context only."""

    def __init__(self, model: mujoco.MjModel, height: int = 240, width: int = 320, max_geom: int | None = None):
        off = model.vis.global_
        if width > off.offwidth or height > off.offheight:
            raise ValueError(
                f"image {width}x{height} is larger than the model's offscreen framebuffer {off.offwidth}x{off.offheight}"
                " (<visual><global offwidth=... offheight=.../></visual>)"
            )
        self._model, self._width, self._height = model, width, height
        self._gl = _gl_context(width, height)
        if self._gl is not None:
            self._gl.make_current()
        # Room for every geom and the decorations mjv adds: mujoco.Renderer's 10,000 cost 30-50 ms to allocate.
        self._scene = mujoco.MjvScene(model=model, maxgeom=max_geom or 2 * model.ngeom + 1000)
        self._option = mujoco.MjvOption()
        self._rect = mujoco.MjrRect(0, 0, width, height)
        self._ctx = mujoco.MjrContext(model, mujoco.mjtFontScale.mjFONTSCALE_150.value)
        mujoco.mjr_setBuffer(mujoco.mjtFramebuffer.mjFB_OFFSCREEN.value, self._ctx)
        self._ctx.readDepthMap = mujoco.mjtDepthMap.mjDEPTH_ZEROFAR
        self._depth = self._segmentation = False

    def enable_depth_rendering(self) -> None:
        self._segmentation, self._depth = False, True

    def disable_depth_rendering(self) -> None:
        self._depth = False

    def enable_segmentation_rendering(self) -> None:
        self._segmentation, self._depth = True, False

    def disable_segmentation_rendering(self) -> None:
        self._segmentation = False

    def update_scene(self, data: mujoco.MjData, camera: int | str = -1, scene_option=None) -> None:
        """Pose the scene from ``data`` as seen from ``camera`` (a name, an id, or -1 for the free camera)."""
        cam_id = camera
        if isinstance(camera, str):
            cam_id = mujoco.mj_name2id(self._model, mujoco.mjtObj.mjOBJ_CAMERA.value, camera)
            if cam_id == -1:
                raise ValueError(f'the camera "{camera}" does not exist')
        cam = mujoco.MjvCamera()
        cam.fixedcamid = cam_id
        if cam_id == -1:
            cam.type = mujoco.mjtCamera.mjCAMERA_FREE
            mujoco.mjv_defaultFreeCamera(self._model, cam)
        else:
            cam.type = mujoco.mjtCamera.mjCAMERA_FIXED
        mujoco.mjv_updateScene(
            self._model, data, scene_option or self._option, None, cam, mujoco.mjtCatBit.mjCAT_ALL.value, self._scene
        )

    def render(self) -> np.ndarray:
        """(H, W, 3) uint8 RGB, (H, W) float32 depth in metres, or (H, W, 2) int32 (object id, object type)."""
        self._draw(
            segment=self._depth or self._segmentation
        )  # as mujoco.Renderer: segment colours make far depth exact
        if self._depth:
            return self._upright(self._read_depth())
        if self._segmentation:
            return self._read_segmentation()
        out = np.empty((self._height, self._width, 3), np.uint8)
        mujoco.mjr_readPixels(out, None, self._rect, self._ctx)
        return self._upright(out)

    def render_depth_and_segmentation(self) -> tuple[np.ndarray, np.ndarray]:
        """(depth, segmentation) as :meth:`render` gives them in those two modes, from one draw: both modes draw
        the same segment-coloured scene, and one read takes its colour and depth buffers."""
        self._draw(segment=True)
        rgb = np.empty((self._height, self._width, 3), np.uint8)
        depth = np.empty((self._height, self._width), np.float32)
        mujoco.mjr_readPixels(rgb, depth, self._rect, self._ctx)
        return self._upright(self._metres(depth)), self._segments(rgb)

    def _draw(self, segment: bool) -> None:
        """Draw the posed scene into the offscreen buffer (``segment``: in segment colours), leaving the GL
        context current for the reads; the scene's flags are as they were afterwards."""
        if self._ctx is None:
            raise RuntimeError("render called after close")
        flags = self._scene.flags.copy()
        try:
            if segment:
                self._scene.flags[mujoco.mjtRndFlag.mjRND_SEGMENT] = True
                self._scene.flags[mujoco.mjtRndFlag.mjRND_IDCOLOR] = True
            if self._gl is not None:
                self._gl.make_current()
            mujoco.mjr_render(self._rect, self._scene, self._ctx)
        finally:
            np.copyto(self._scene.flags, flags)

    def _upright(self, image: np.ndarray) -> np.ndarray:
        """GL rows run bottom-up (cv2.flip: a tenth of numpy's flipud and copy here)."""
        return cv2.flip(image, 0) if self._gl is not None else image

    def _read_depth(self) -> np.ndarray:
        """The z-buffer as metres along the optical axis."""
        buf = np.empty((self._height, self._width), np.float32)
        mujoco.mjr_readPixels(None, buf, self._rect, self._ctx)
        return self._metres(buf)

    def _metres(self, buf: np.ndarray) -> np.ndarray:
        """z-buffer values -> metres along the optical axis, by mujoco.Renderer's arithmetic (reversed z)."""
        extent = self._model.stat.extent
        zfar = np.float32(self._model.vis.map.zfar * extent)
        znear = np.float32(self._model.vis.map.znear * extent)
        z = buf.astype(np.float64)
        if self._scene.camera[0].orthographic:
            z = zfar - z * (zfar - znear)
        else:
            c = -(zfar + znear) / (zfar - znear)
            d = -(np.float32(2) * zfar * znear) / (zfar - znear)
            c, d = np.float32(-0.5) * c - np.float32(0.5), np.float32(-0.5) * d
            z = d / (z + c)
        return z.astype(np.float32)

    def _read_segmentation(self) -> np.ndarray:
        rgb = np.empty((self._height, self._width, 3), np.uint8)
        mujoco.mjr_readPixels(rgb, None, self._rect, self._ctx)
        return self._segments(rgb)

    def _segments(self, rgb: np.ndarray) -> np.ndarray:
        """Segment colours (as read, bottom-up) -> (object id, object type) per pixel, upright; (-1, -1) for background."""
        c = rgb.astype(np.uint32)
        segid = c[..., 0] | (c[..., 1] << 8) | (c[..., 2] << 16)  # r + g * 2**8 + b * 2**16, as mujoco.Renderer sums
        if self._gl is not None:
            segid = segid[::-1]
        n = self._scene.ngeom
        table = np.full((n + 1, 2), -1, np.int32)
        shown = [(g.segid + 1, g.objid, g.objtype) for g in self._scene.geoms[:n] if g.segid != -1]
        if shown:
            rows = np.array(shown, np.int32)
            table[rows[:, 0]] = rows[:, 1:]
        # Each (id, type) row read as one int64: one gather a pixel (numpy's 2-column fancy index took 10x longer).
        return np.take(table.view(np.int64)[:, 0], segid).view(np.int32).reshape(self._height, self._width, 2)

    def close(self) -> None:
        """Free the model's render context (the thread's GL context stays for the next model)."""
        if self._ctx is not None:
            if self._gl is not None:
                self._gl.make_current()
            self._ctx.free()
            self._ctx = None

    def __enter__(self) -> Renderer:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

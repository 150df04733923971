"""graspkit.render.Renderer: the pixels mujoco.Renderer gives, on one GL context per thread."""

from __future__ import annotations

import os
import threading

import mujoco
import numpy as np
import pytest

os.environ.setdefault("MUJOCO_GL", "egl")

from graspkit.render import Renderer

XML = """
<mujoco>
  <visual><global offwidth="320" offheight="240"/></visual>
  <asset>
    <texture name="grid" type="2d" builtin="checker" width="64" height="64" rgb1=".2 .3 .4" rgb2=".8 .7 .1"/>
    <material name="grid" texture="grid" texrepeat="4 4"/>
  </asset>
  <worldbody>
    <light pos="0 0 2"/>
    <camera name="cam" pos="0.4 -0.5 0.6" xyaxes="0.78 0.62 0 -0.35 0.44 0.83"/>
    <geom type="plane" size="1 1 .01" material="grid"/>
    <body pos="0 0 .05"><freejoint/><geom type="box" size=".05 .03 .05" rgba="1 0 0 1"/></body>
    <body pos=".1 .05 .04"><freejoint/><geom type="sphere" size=".04" rgba="0 1 0 1"/></body>
    <body pos="-.1 .05 .06"><freejoint/><geom type="capsule" size=".02 .04" rgba="0 0 1 1"/></body>
  </worldbody>
</mujoco>
"""


def _images(cls, model, data, camera):
    with cls(model, 240, 320) as r:
        r.update_scene(data, camera=camera)
        rgb = r.render().copy()
        r.enable_depth_rendering()
        r.update_scene(data, camera=camera)
        depth = r.render().copy()
        r.enable_segmentation_rendering()
        r.update_scene(data, camera=camera)
        seg = r.render().copy()
    return rgb, depth, seg


@pytest.mark.parametrize("camera", ["cam", -1])
def test_same_pixels_as_mujoco_renderer(camera):
    model = mujoco.MjModel.from_xml_string(XML)
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    ours = _images(Renderer, model, data, camera)
    theirs = _images(mujoco.Renderer, model, data, camera)
    for a, b in zip(ours, theirs, strict=True):
        assert a.dtype == b.dtype
        assert a.shape == b.shape
        assert np.array_equal(a, b)
    _rgb, depth, seg = ours
    with Renderer(model, 240, 320) as r:  # the scene's depth and segmentation from one draw: the same arrays
        r.update_scene(data, camera=camera)
        both = r.render_depth_and_segmentation()
    assert np.array_equal(both[0], depth)
    assert np.array_equal(both[1], seg)
    assert len(np.unique(seg[..., 0])) >= 4  # the plane and the three bodies are all in view
    assert 0.3 < float(np.median(depth)) < 2.0  # metres, not the z-buffer's [0, 1]


def test_one_context_per_thread_and_models_one_after_another():
    """Renderers for two models in turn (each freed) on the same context, and one in another thread at once."""
    model = mujoco.MjModel.from_xml_string(XML)
    other = mujoco.MjModel.from_xml_string(XML.replace('rgba="1 0 0 1"', 'rgba="1 1 0 1"'))
    data, data2 = mujoco.MjData(model), mujoco.MjData(other)
    mujoco.mj_forward(model, data)
    mujoco.mj_forward(other, data2)
    first = _images(Renderer, model, data, "cam")
    second = _images(Renderer, other, data2, "cam")
    again = _images(Renderer, model, data, "cam")
    assert np.array_equal(first[0], again[0])
    assert not np.array_equal(first[0], second[0])  # the box's colour changed
    box = first[2][..., 0] == 1  # geom 1: the box, red in the first model, yellow in the second
    assert box.sum() > 100
    assert np.median(second[0][box][:, 1]) > np.median(first[0][box][:, 1]) + 50  # green came in: red -> yellow
    found = {}
    t = threading.Thread(target=lambda: found.setdefault("rgb", _images(Renderer, model, data, "cam")[0]))
    with Renderer(model, 240, 320) as open_here:  # one still open in this thread meanwhile
        t.start()
        t.join()
        open_here.update_scene(data, camera="cam")
        assert np.array_equal(open_here.render(), first[0])
    assert np.array_equal(found["rgb"], first[0])


def test_too_large_for_the_framebuffer_and_closed():
    model = mujoco.MjModel.from_xml_string(XML)
    with pytest.raises(ValueError, match="offscreen framebuffer 320x240"):
        Renderer(model, 480, 640)
    r = Renderer(model, 240, 320)
    r.close()
    with pytest.raises(RuntimeError, match="after close"):
        r.render()

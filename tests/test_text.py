"""Label text: projection to raster positions, sprites painted with clipping."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from scn_mujoco.text import Sprite, paint, projection

XML = """
<mujoco>
  <worldbody>
    <camera name="top" pos="1 2 5"/>
    <camera name="ortho" pos="1 2 5" projection="orthographic" fovy="4"/>
    <geom type="plane" size="5 5 0.1"/>
  </worldbody>
</mujoco>
"""


@pytest.mark.parametrize("camera", ["top", "ortho"])
def test_projection_centre_edges_and_validity(camera: str) -> None:
    m = mujoco.MjModel.from_xml_string(XML)
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)
    scene = mujoco.MjvScene(m, maxgeom=10)
    cam = mujoco.MjvCamera()
    cam.type, cam.fixedcamid = mujoco.mjtCamera.mjCAMERA_FIXED, m.camera(camera).id
    mujoco.mjv_updateScene(m, d, mujoco.MjvOption(), None, cam, int(mujoco.mjtCatBit.mjCAT_ALL),
                           scene)
    proj = projection(scene, 200, 100)
    # The camera looks straight down from (1, 2, 5): its axis meets the floor mid-frame; +x is
    # to the right, +y up (smaller rows); half the view's height is 2 m (ortho: fovy = 4 m).
    half_h = 5.0 * np.tan(np.deg2rad(45.0) / 2.0) if camera == "top" else 2.0
    pts = np.array([[1.0, 2.0, 0.0], [1.5, 2.0, 0.0], [1.0, 2.0 + half_h, 0.0],
                    [1.0, 2.0, 6.0], [1.0 + 5 * half_h, 2.0, 0.0]])
    x, y, ok = proj(pts)
    np.testing.assert_allclose([x[0], y[0]], [100.0, 50.0], atol=1e-4)
    np.testing.assert_allclose(x[1] - 100.0, 0.5 * 50.0 / half_h, rtol=1e-5)
    np.testing.assert_allclose(y[2], 0.0, atol=1e-4)  # the top edge
    assert ok[[0, 1, 3, 4]].tolist() == [True, True, False, False]  # behind; off the side


def test_paint_places_and_clips_a_sprite() -> None:
    mask = np.array([[True, False, True], [True, True, False]])
    rgb = np.array([[1, 1, 1], [2, 2, 2], [3, 3, 3], [4, 4, 4]], np.uint8)
    sprite = Sprite(dx=1, dy=-2, mask=mask, rgb=rgb)
    frame = np.zeros((4, 5, 3), np.uint8)
    paint(frame, sprite, 1.7, 3.2)  # raster (1, 3): top-left pixel at row 1, column 2
    want = np.zeros((4, 5), np.uint8)
    want[1, 2], want[1, 4], want[2, 2], want[2, 3] = 1, 2, 3, 4
    np.testing.assert_array_equal(frame[..., 0], want)
    clipped = np.zeros((4, 5, 3), np.uint8)
    paint(clipped, sprite, 3.0, 1.0)  # rows -1..0, columns 4..6: only (0, 4) and its value 3
    want = np.zeros((4, 5), np.uint8)
    want[0, 4] = 3
    np.testing.assert_array_equal(clipped[..., 0], want)
    untouched = np.zeros((4, 5, 3), np.uint8)
    paint(untouched, sprite, 40.0, 1.0)
    assert not untouched.any()

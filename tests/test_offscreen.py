"""OffscreenRenderer: the same pixels as mujoco.Renderer, read into reused buffers."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from scn_mujoco.offscreen import OffscreenRenderer

XML = """
<mujoco>
  <visual><global offwidth="96" offheight="64"/></visual>
  <worldbody>
    <light pos="0 0 3"/>
    <camera name="top" pos="0 0 3"/>
    <geom type="plane" size="2 2 0.1" rgba="0.8 0.8 0.8 1"/>
    <geom type="box" pos="0.6 0.5 0.1" size="0.2 0.2 0.1" rgba="1 0 0 1"/>
  </worldbody>
</mujoco>
"""


@pytest.fixture(scope="module")
def scene() -> tuple[mujoco.MjModel, mujoco.MjData]:
    m = mujoco.MjModel.from_xml_string(XML)
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)
    return m, d


def test_frames_equal_mujoco_renderer_and_bottom_up_is_the_flip(scene) -> None:
    m, d = scene
    option = mujoco.MjvOption()
    with mujoco.Renderer(m, 64, 96) as ref:
        ref.update_scene(d, 0, scene_option=option)
        want = ref.render()
    with OffscreenRenderer(m, 64, 96) as r:
        r.update_scene(d, 0, option)
        got = r.render()
        out = np.zeros_like(got)
        assert r.render(out) is out
        raw = r.render_bottom_up()
        np.testing.assert_array_equal(got, want)
        np.testing.assert_array_equal(out, want)
        np.testing.assert_array_equal(raw, want[::-1])
    # The red box (+x right, +y up in the top camera) lies in the frame's upper right quarter.
    red = (got[..., 0] > 150) & (got[..., 1] < 80)
    ys, xs = np.nonzero(red)
    assert red.sum() > 20 and ys.max() < 32 and xs.min() > 48


def test_bad_sizes_camera_and_closed_renderer(scene) -> None:
    m, d = scene
    with pytest.raises(ValueError, match="framebuffer"):
        OffscreenRenderer(m, 65, 96)
    r = OffscreenRenderer(m, 64, 96)
    with pytest.raises(ValueError, match="camera id 1"):
        r.update_scene(d, 1, mujoco.MjvOption())
    r.close()
    r.close()  # idempotent
    with pytest.raises(RuntimeError, match="closed"):
        r.render()


FORKED = """
import multiprocessing as mp, os, sys
import mujoco
from scn_mujoco.offscreen import OffscreenRenderer
XML = sys.argv[1]

def child(q):
    try:
        r = OffscreenRenderer(mujoco.MjModel.from_xml_string(XML), 64, 96)
        q.put("made a context")
        r.close()
    except Exception as exc:
        q.put(f"{type(exc).__name__}: {exc}")

if __name__ == "__main__":
    m = mujoco.MjModel.from_xml_string(XML)
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)
    parent = OffscreenRenderer(m, 64, 96)  # the parent holds an EGL context
    q = mp.get_context("fork").Queue()
    p = mp.get_context("fork").Process(target=child, args=(q,))
    p.start()
    p.join(60)
    if p.is_alive():
        p.kill()
        print("the child hung")
    else:
        print(q.get(timeout=5))
    sq = mp.get_context("spawn").Queue()
    ok = mp.get_context("spawn").Process(target=child, args=(sq,))  # spawn works
    ok.start()
    ok.join(60)
    print(sq.get(timeout=5) if not ok.is_alive() else "the spawned child hung")
"""


def test_a_forked_child_of_an_egl_process_is_refused_not_left_hanging(tmp_path) -> None:
    import os
    import subprocess
    import sys

    if (os.environ.get("MUJOCO_GL") or "egl").lower() != "egl":
        pytest.skip("the check is EGL's")
    script = tmp_path / "forked.py"
    script.write_text(FORKED)
    proc = subprocess.run([sys.executable, str(script), XML], capture_output=True, text=True,
                          timeout=180)
    lines = proc.stdout.splitlines()
    assert proc.returncode == 0, proc.stderr
    assert lines[0].startswith("RenderError: this process was forked from process"), lines
    assert "'spawn' or 'forkserver'" in lines[0]
    assert lines[1] == "made a context", lines

"""An offscreen renderer that reads frames into reused buffers, upright or as OpenGL stores them.

:class:`OffscreenRenderer` does what :class:`mujoco.Renderer` does for RGB frames (one GL
context, one ``MjrContext`` drawing into the offscreen framebuffer, one ``MjvScene``, built from
MuJoCo's public API), with two differences in how a frame leaves OpenGL:

* the pixels are read into one buffer made once, not into a new array per frame;
* the flip from OpenGL's bottom-up row order is a single copy (``out[:] = raw[::-1]``), or is
  skipped altogether by :meth:`OffscreenRenderer.render_bottom_up` for a consumer that flips for
  free (ffmpeg's ``vflip`` filter only negates a stride). ``mujoco.Renderer`` flips in place
  (``buffer[:] = np.flipud(buffer)``), which numpy performs through a temporary array (with the
  allocation, 0.65 ms against 0.04 ms for one flipped copy of a 640x480 frame, timed on a loaded
  machine; the renderer with no overlays draws at 1.02-1.04 of ``mujoco.Renderer`` in
  ``scn-mujoco bench render``).

The GL platform is the one ``MUJOCO_GL`` names (see :func:`scn_mujoco.render.check_gl`).

A process forked (``multiprocessing``'s default ``fork`` start method on Linux) from one that had
made an EGL context can hang when it renders (a gymnasium AsyncVectorEnv rendering after its
parent rendered did): :func:`check_gl_fork` refuses instead, naming
the start methods that work (``spawn``, ``forkserver``).
"""

from __future__ import annotations

import os

import mujoco
import numpy as np

from scn_mujoco.errors import RenderError

#: Geoms a scene holds at most (as ``mujoco.Renderer``'s default).
MAX_GEOM = 10_000

#: The process that made this interpreter's first EGL context (inherited by a forked child).
_EGL_PID: int | None = None


def gl_platform() -> str:
    """The offscreen GL platform in use: ``MUJOCO_GL`` (lower case), ``egl`` when unset."""
    return (os.environ.get("MUJOCO_GL") or "egl").strip().lower()


def note_gl_context(platform: str) -> None:
    """After a GL context was made: note this process as holding an EGL one."""
    global _EGL_PID
    if platform == "egl" and _EGL_PID is None:
        _EGL_PID = os.getpid()


def check_gl_fork(platform: str) -> None:
    """Before a GL context is made: raise RenderError in a process forked from one that had made
    an EGL context (MuJoCo's EGL can hang there)."""
    if platform != "egl":
        return
    if _EGL_PID is not None and _EGL_PID != os.getpid():
        raise RenderError(
            f"this process was forked from process {_EGL_PID}, which had made an EGL context,"
            " and EGL can hang in a forked child: start the worker processes with 'spawn' or"
            " 'forkserver' (gymnasium.vector.AsyncVectorEnv(..., context='spawn'),"
            " multiprocessing.get_context('spawn'))")


class OffscreenRenderer:
    """Renders an ``MjModel``'s scenes offscreen to uint8 RGB frames (``close()`` when done).

    Args:
        model: the model (its ``vis.global_.offwidth/offheight`` must hold the frame).
        height, width: frame size [px].
        font_scale: size of label text (``mujoco.mjtFontScale``).
        max_geom: capacity of the scene.

    Raises:
        ValueError: the frame is larger than the model's offscreen framebuffer.
        Exception: whatever the GL platform raises when no context can be made.
    """

    def __init__(self, model: mujoco.MjModel, height: int, width: int, *,
                 font_scale: mujoco.mjtFontScale = mujoco.mjtFontScale.mjFONTSCALE_100,
                 max_geom: int = MAX_GEOM) -> None:
        self._gl = None
        self._con: mujoco.MjrContext | None = None
        if width > model.vis.global_.offwidth or height > model.vis.global_.offheight:
            raise ValueError(
                f"a {width}x{height} frame does not fit the model's offscreen framebuffer"
                f" ({model.vis.global_.offwidth}x{model.vis.global_.offheight})")
        self.model = model
        self.height, self.width = int(height), int(width)
        self._scene = mujoco.MjvScene(model, maxgeom=max_geom)
        self._camera = mujoco.MjvCamera()
        self._camera.type = mujoco.mjtCamera.mjCAMERA_FIXED
        self._rect = mujoco.MjrRect(0, 0, self.width, self.height)
        if mujoco.GLContext is not None:
            platform = gl_platform()
            check_gl_fork(platform)
            self._gl = mujoco.GLContext(self.width, self.height)
            note_gl_context(platform)
            self._gl.make_current()
        self._con = mujoco.MjrContext(model, int(font_scale))
        mujoco.mjr_setBuffer(int(mujoco.mjtFramebuffer.mjFB_OFFSCREEN), self._con)
        #: The last frame read, bottom row first (OpenGL's order), (height, width, 3) uint8.
        self._raw = np.empty((self.height, self.width, 3), dtype=np.uint8)

    @property
    def scene(self) -> mujoco.MjvScene:
        """The scene the next frame draws (overlays edit it after :meth:`update_scene`)."""
        return self._scene

    def char_width(self, char: str) -> int:
        """Advance [px] of one character of the label font (``MjrContext.charWidth``)."""
        if self._con is None:
            raise RuntimeError("the renderer is closed")
        return int(self._con.charWidth[ord(char)])

    def update_scene(self, data: mujoco.MjData, camera: int,
                     scene_option: mujoco.MjvOption) -> None:
        """Fill the scene from ``data`` as seen by model camera ``camera`` (its id)."""
        if not 0 <= camera < self.model.ncam:
            raise ValueError(f"camera id {camera} is out of range [0, {self.model.ncam})")
        self._camera.fixedcamid = camera
        mujoco.mjv_updateScene(self.model, data, scene_option, None, self._camera,
                               int(mujoco.mjtCatBit.mjCAT_ALL), self._scene)

    def _draw(self) -> np.ndarray:
        if self._con is None:
            raise RuntimeError("the renderer is closed")
        if self._gl is not None:
            self._gl.make_current()
        mujoco.mjr_render(self._rect, self._scene, self._con)
        mujoco.mjr_readPixels(self._raw, None, self._rect, self._con)
        return self._raw

    def render(self, out: np.ndarray | None = None) -> np.ndarray:
        """Draw the scene; the frame upright, (height, width, 3) uint8 (in ``out`` if given,
        else a new array)."""
        raw = self._draw()
        if out is None:
            out = np.empty_like(raw)
        out[:] = raw[::-1]
        return out

    def render_bottom_up(self) -> np.ndarray:
        """Draw the scene; the frame bottom row first, (height, width, 3) uint8.

        The array is the renderer's own buffer: the next render overwrites it.
        """
        return self._draw()

    def close(self) -> None:
        """Free the MjrContext and the GL context (idempotent)."""
        con, gl = self._con, self._gl
        self._con, self._gl = None, None
        if con is not None:
            if gl is not None:
                with gl.as_current():
                    con.free()
            else:
                con.free()
        if gl is not None:
            gl.free()

    def __enter__(self) -> OffscreenRenderer:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def __del__(self) -> None:
        self.close()

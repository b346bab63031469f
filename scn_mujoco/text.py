"""Label text painted into frames from glyphs that MuJoCo drew once.

MuJoCo draws a scene label (``mjGEOM_LABEL``) as bitmap text with a shadow: every character
twice (a black outline glyph, then the white glyph on top). Mesa's llvmpipe makes each of those
strings a bitmap upload that waits for the frame's pending drawing, about 12 us of CPU per
character and more in wall time (the frame's rasterizer threads are drained at every string).
:class:`GlyphSet` has MuJoCo draw every character it will need once, on two backgrounds, keeps
the pixels that do not depend on the background (the glyph, exactly as MuJoCo draws it), and
then paints whole strings into finished frames with numpy: the same pixels, at the pixel where
OpenGL puts the string's raster position (:func:`project`), in microseconds.

Strings are composed as MuJoCo's ``mjr_textActual`` draws them: each character's glyph placed
at the raster position advanced by the widths of the characters before it (the font's
``charWidth``), all outline glyphs first and all white glyphs over them.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from typing import NamedTuple

import mujoco
import numpy as np

from scn_mujoco.errors import RenderError

#: Cells of the capture grid [px]: room for one glyph and its outline; the raster position sits
#: a quarter cell from the cell's left and bottom edges (glyphs grow right and up from it).
_CELL = 64
_LEAD = _CELL // 4


class Sprite(NamedTuple):
    """A string's pixels relative to its raster position (column x, row y of the upright frame).

    Attributes:
        dx, dy: offset [px] of the sprite's top-left pixel from the raster position.
        mask: (h, w) bool, the pixels the string covers.
        rgb: (k, 3) uint8, their colours in row-major order of ``mask``.
    """

    dx: int
    dy: int
    mask: np.ndarray
    rgb: np.ndarray


def camera_frame(scene: mujoco.MjvScene) -> tuple[np.ndarray, ...]:
    """The mono GL camera of a filled scene as ``mjr_render`` uses it: eye (3,), right s (3,),
    up u (3,), forward f (3,) [unit vectors], and (center, halfwidth, bottom, top, near, far,
    orthographic) of its frustum; halfwidth 0 means "from the aspect ratio"."""
    c0, c1 = scene.camera[0], scene.camera[1]
    eye = 0.5 * (np.asarray(c0.pos, float) + np.asarray(c1.pos, float))
    f = 0.5 * (np.asarray(c0.forward, float) + np.asarray(c1.forward, float))
    up = 0.5 * (np.asarray(c0.up, float) + np.asarray(c1.up, float))
    f /= np.linalg.norm(f)
    s = np.cross(f, up)
    s /= np.linalg.norm(s)
    u = np.cross(s, f)
    frustum = np.array([c0.frustum_center, c0.frustum_width, c0.frustum_bottom, c0.frustum_top,
                        c0.frustum_near, c0.frustum_far, float(c0.orthographic)])
    return eye, s, u, f, frustum


class Projection(NamedTuple):
    """World points to raster positions for one camera pose and frame size (:func:`projection`).

    Attributes:
        matrix: (3, 4); for a world point p [m], ``matrix @ (p, 1)`` is (x w, y w, w), with
            (x, y) the raster position [px] (column, row of the upright frame) and w > 0 the
            depth along the view axis [m] (1 for an orthographic camera).
        depth: (4,), ``depth @ (p, 1)`` is the depth along the view axis [m].
        near, far: the view volume's depth range [m].
        width, height: frame size [px].
    """

    matrix: np.ndarray
    depth: np.ndarray
    near: float
    far: float
    width: int
    height: int

    def __call__(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Raster positions of world points [m] (k, 3): column x (k,) and row y (k,) [px] of
        the upright frame (OpenGL's window position, y counted from the top), and whether each
        is valid (inside the view volume: OpenGL draws no text at an invalid one)."""
        pts = np.asarray(points, float)
        hom = pts @ self.matrix[:, :3].T + self.matrix[:, 3]
        depth = pts @ self.depth[:3] + self.depth[3]
        with np.errstate(divide="ignore", invalid="ignore"):
            x, y = hom[:, 0] / hom[:, 2], hom[:, 1] / hom[:, 2]
        visible = ((depth >= self.near) & (depth <= self.far) & (x >= 0.0) & (x <= self.width)
                   & (y >= 0.0) & (y <= self.height))
        return x, y, visible


def projection(scene: mujoco.MjvScene, width: int, height: int) -> Projection:
    """The projection ``mjr_render`` applies to a filled scene (its mono camera, glFrustum or
    glOrtho, the viewport transform), for a ``width`` x ``height`` frame."""
    eye, s, u, f, (center, halfw, bottom, top, near, far, ortho) = camera_frame(scene)
    if halfw == 0.0:
        halfw = 0.5 * width / height * (top - bottom)
    halfh, mid = 0.5 * (top - bottom), 0.5 * (top + bottom)
    view = np.array([[*s, -s @ eye], [*u, -u @ eye], [*f, -f @ eye]])  # (xs, yu, depth)
    scale = 1.0 if ortho else near
    # x = W/2 (1 + (scale xs / w - center) / halfw), y = H/2 (1 - (scale yu / w - mid) / halfh),
    # with w = depth (perspective) or 1 (orthographic).
    w_row = np.array([0.0, 0.0, 0.0, 1.0]) if ortho else view[2]
    x_row = 0.5 * width * (scale * view[0] / halfw + (1.0 - center / halfw) * w_row)
    y_row = 0.5 * height * (-scale * view[1] / halfh + (1.0 + mid / halfh) * w_row)
    return Projection(np.array([x_row, y_row, w_row]), view[2].copy(), float(near), float(far),
                      int(width), int(height))


def project(points: np.ndarray, scene: mujoco.MjvScene, width: int,
            height: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Raster positions of world points [m] (k, 3) in a frame of the scene's camera: see
    :meth:`Projection.__call__`."""
    return projection(scene, width, height)(points)


def _unproject(x: np.ndarray, y: np.ndarray, depth: float, scene: mujoco.MjvScene,
               width: int, height: int) -> np.ndarray:
    """World points (k, 3) [m] at camera depth ``depth`` whose raster positions are (x, y)."""
    eye, s, u, f, (center, halfw, bottom, top, near, _far, ortho) = camera_frame(scene)
    if halfw == 0.0:
        halfw = 0.5 * width / height * (top - bottom)
    px = center + (2.0 * np.asarray(x, float) / width - 1.0) * halfw
    py = 0.5 * (top + bottom) + (1.0 - 2.0 * np.asarray(y, float) / height) * 0.5 * (top - bottom)
    scale = 1.0 if ortho else depth / near
    return eye + depth * f + np.outer(px * scale, s) + np.outer(py * scale, u)


class GlyphSet:
    """Glyphs of one renderer's label font, captured from MuJoCo (see the module docstring).

    Args:
        renderer: an :class:`~scn_mujoco.offscreen.OffscreenRenderer` (its scene is
            overwritten; fill it again before the next frame).
        data, camera, option: what its scene is filled from (the camera to capture with).
        chars: the characters to capture (printable ASCII).

    Raises:
        RenderError: a character is not printable ASCII, or the font drew nothing for a
            printable one other than the space.
    """

    def __init__(self, renderer, data: mujoco.MjData, camera: int,  # noqa: ANN001
                 option: mujoco.MjvOption, chars: Iterable[str]) -> None:
        wanted = sorted(set(chars))
        bad = [c for c in wanted if not (32 <= ord(c) < 127)]
        if bad:
            raise RenderError(f"label text must be printable ASCII, got {bad!r}")
        self.advance = {c: int(renderer.char_width(c)) for c in wanted}
        self._glyphs: dict[str, tuple[int, int, np.ndarray, np.ndarray, np.ndarray]] = {}
        self._cache: dict[str, Sprite] = {}
        w, h = renderer.width, renderer.height
        cols, rows = w // _CELL, h // _CELL
        if cols < 1 or rows < 1:
            raise RenderError(f"a {w}x{h} frame is too small to capture label glyphs")
        todo = [c for c in wanted if c != " "]
        if " " in wanted:  # draws nothing, only advances
            self._glyphs[" "] = (0, 0, np.zeros((0, 0), bool), np.zeros((0, 0), bool),
                                 np.zeros((0, 0, 3), np.uint8))
        for start in range(0, len(todo), cols * rows):
            self._capture(renderer, data, camera, option, todo[start : start + cols * rows],
                          cols)

    def _capture(self, renderer, data: mujoco.MjData, camera: int,  # noqa: ANN001
                 option: mujoco.MjvOption, chars: list[str], cols: int) -> None:
        w, h = renderer.width, renderer.height
        # One raster position per grid cell, at a pixel's centre.
        gx = np.array([_LEAD + _CELL * (k % cols) + 0.5 for k in range(len(chars))])
        gy = np.array([_CELL - _LEAD + _CELL * (k // cols) + 0.5 for k in range(len(chars))])
        frames = []
        for backdrop in ((0.15, 0.55, 0.3, 1.0), (0.8, 0.3, 0.75, 1.0)):
            renderer.update_scene(data, camera, option)
            scene = renderer.scene
            near, far = scene.camera[0].frustum_near, scene.camera[0].frustum_far
            depth = near + 0.25 * (far - near)
            scene.ngeom = 0
            plate = scene.geoms[0]
            centre = _unproject(np.array([w / 2.0]), np.array([h / 2.0]), 1.02 * depth, scene,
                                w, h)[0]
            corner = _unproject(np.array([-w]), np.array([-h]), 1.02 * depth, scene, w, h)[0]
            _, s, u, f, _ = camera_frame(scene)
            mat = np.column_stack([s, u, -f]).reshape(-1)
            half = float(np.linalg.norm(corner - centre))
            mujoco.mjv_initGeom(plate, int(mujoco.mjtGeom.mjGEOM_BOX),
                                np.array([half, half, 1e-3]), centre, mat,
                                np.asarray(backdrop, np.float32))
            plate.emission = 1.0
            anchors = _unproject(gx, gy, depth, scene, w, h)
            scene.ngeom = 1
            for c, p in zip(chars, anchors, strict=True):
                g = scene.geoms[scene.ngeom]
                scene.ngeom += 1
                mujoco.mjv_initGeom(g, int(mujoco.mjtGeom.mjGEOM_LABEL), np.zeros(3), p,
                                    np.eye(3).reshape(-1), np.ones(4, np.float32))
                g.label = c
            frames.append(renderer.render().astype(np.int16))
            x, y, _ = project(anchors, scene, w, h)
        fixed = np.all(frames[0] == frames[1], axis=2)  # glyph pixels: not the backdrop's
        top_frame = frames[0].astype(np.uint8)
        for k, c in enumerate(chars):
            ax, ay = int(np.floor(x[k])), int(np.floor(y[k]))
            x0, y0 = ax - _LEAD, ay - (_CELL - _LEAD)
            cell = fixed[y0 : y0 + _CELL, x0 : x0 + _CELL]
            ys, xs = np.nonzero(cell)
            if ys.size == 0:
                raise RenderError(f"the label font drew nothing for {c!r}")
            r0, r1, c0, c1 = ys.min(), ys.max() + 1, xs.min(), xs.max() + 1
            mask = cell[r0:r1, c0:c1]
            rgb = top_frame[y0 + r0 : y0 + r1, x0 + c0 : x0 + c1]
            white = mask & np.all(rgb == 255, axis=2)
            self._glyphs[c] = (int(x0 + c0 - ax), int(y0 + r0 - ay), mask, white, rgb)

    def sprite(self, text: str) -> Sprite:
        """The pixels of ``text`` relative to its raster position (cached per string).

        Raises:
            RenderError: ``text`` has a character that was not captured.
        """
        hit = self._cache.get(text)
        if hit is not None:
            return hit
        missing = sorted(set(text) - set(self._glyphs))
        if missing:
            raise RenderError(f"no glyph captured for {missing!r}")
        placed, pen = [], 0
        for c in text:
            dx, dy, mask, white, rgb = self._glyphs[c]
            if mask.size:
                placed.append((pen + dx, dy, mask, white, rgb))
            pen += self.advance[c]
        if not placed:
            sprite = Sprite(0, 0, np.zeros((0, 0), bool), np.zeros((0, 3), np.uint8))
        else:
            x0 = min(p[0] for p in placed)
            y0 = min(p[1] for p in placed)
            x1 = max(p[0] + p[2].shape[1] for p in placed)
            y1 = max(p[1] + p[2].shape[0] for p in placed)
            mask = np.zeros((y1 - y0, x1 - x0), bool)
            canvas = np.zeros((y1 - y0, x1 - x0, 3), np.uint8)
            for layer in (2, 3):  # outlines (every glyph pixel) first, white glyphs over them
                for dx, dy, m, white, rgb in placed:
                    sel = m if layer == 2 else white
                    win = (slice(dy - y0, dy - y0 + m.shape[0]),
                           slice(dx - x0, dx - x0 + m.shape[1]))
                    canvas[win][sel] = rgb[sel]
                    mask[win] |= sel
            sprite = Sprite(x0, y0, mask, canvas[mask])
        self._cache[text] = sprite
        return sprite


def paint(frame: np.ndarray, sprite: Sprite, x: float, y: float) -> None:
    """Paint ``sprite`` into an upright frame (H, W, 3) uint8 at raster position (x, y) [px],
    clipped to the frame."""
    h, w = frame.shape[:2]
    mh, mw = sprite.mask.shape
    if mh == 0:
        return
    top, left = math.floor(y) + sprite.dy, math.floor(x) + sprite.dx
    r0, c0 = max(0, -top), max(0, -left)
    r1, c1 = min(mh, h - top), min(mw, w - left)
    if r0 >= r1 or c0 >= c1:
        return
    if (r0, c0, r1, c1) == (0, 0, mh, mw):
        frame[top : top + mh, left : left + mw][sprite.mask] = sprite.rgb
        return
    full = np.zeros((mh, mw, 3), np.uint8)
    full[sprite.mask] = sprite.rgb
    sub = sprite.mask[r0:r1, c0:c1]
    frame[top + r0 : top + r1, left + c0 : left + c1][sub] = full[r0:r1, c0:c1][sub]

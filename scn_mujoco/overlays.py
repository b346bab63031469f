"""Scene overlays: everything a replay frame shows besides the posed world, one mechanism for all.

An overlay is any callable ``overlay(scene, t)``: it gets the :class:`mujoco.MjvScene` of a
frame after ``update_scene`` (the world's geoms, posed at sim time ``t`` [s]) and before it is
drawn, and may change those geoms or append new ones (:func:`add_geom`). An overlay may also
have a method ``paint(frame, t)``: it is called with the finished frame (upright (H, W, 3)
uint8, writable) after it is read back, for marks cheaper on pixels than through OpenGL (text).
A :class:`~scn_mujoco.render.Replay` calls its list ``Replay.overlays`` in order for every frame
(the scene calls, then the ``paint`` calls): first the built-in overlays below (those its
options turn on), then the user's.

Built-ins (each bound to its replay, whose posed positions ``Replay.xy`` it reads):

* :class:`ArrivedDimming`: agents that have reached their goal drawn faded into the floor colour;
* :class:`Trails`: a line per control step through each agent's last ``trail_steps``
  positions, fading with age;
* :class:`Labels`: each agent's index and policy next to it, the sim time in a corner (painted
  into the frame from glyphs MuJoCo drew once, :mod:`scn_mujoco.text`).

They are cheap (a frame's trails, labels and dimming cost tens of microseconds of Python): every
trail segment's pose, size and colour is computed once per agent and control step when the
overlay is made, so a frame only copies precomputed rows into scene geoms.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING

import mujoco
import numpy as np

from scn_mujoco.errors import RenderError
from scn_mujoco.text import GlyphSet, Projection, projection
from scn_mujoco.text import paint as paint_sprite

if TYPE_CHECKING:
    from scn_mujoco.render import Replay

#: The hook's type: ``overlay(scene, t)`` with ``t`` the frame's sim time [s].
Overlay = Callable[[mujoco.MjvScene, float], None]

#: Trail geometry: half the width of the band a trail covers on the floor [m] (lines as wide
#: in pixels), height above the floor [m], and the colour old segments fade into (the floor's).
TRAIL_RADIUS = 0.03
TRAIL_HEIGHT = 0.012
TRAIL_FADE = (0.9, 0.9, 0.87, 1.0)
#: Agents that have reached their goal are drawn this far faded into :data:`TRAIL_FADE`.
ARRIVED_FADE = 0.55
#: Segments shorter than this (|dx| + |dy| [m]) are not drawn.
MIN_SEGMENT = 1e-4

_EYE = np.eye(3).reshape(-1)
_ZERO = np.zeros(3)


def add_geom(scene: mujoco.MjvScene) -> mujoco.MjvGeom | None:
    """The scene's next free geom, counted in ``scene.ngeom``; None when the scene is full.

    The caller initialises it (``mujoco.mjv_initGeom``).
    """
    n = scene.ngeom
    if n >= scene.maxgeom:
        return None
    scene.ngeom = n + 1
    return scene.geoms[n]


def as_overlays(overlay: Overlay | Sequence[Overlay] | None) -> list[Overlay]:
    """A user's ``overlay=`` argument as a list: None, one callable, or a sequence of them.

    Raises:
        RenderError: an element is not callable.
    """
    if overlay is None:
        return []
    items = [overlay] if callable(overlay) else list(overlay)
    for item in items:
        if not callable(item):
            raise RenderError(f"an overlay must be callable as overlay(scene, t), got {item!r}")
    return items


class ArrivedDimming:
    """Fades the geoms of agents that have arrived (by sim time ``t``) into :data:`TRAIL_FADE`.

    Which scene geoms belong to which agent is found once (the scene's geom list is the same
    for every frame of a replay) and looked up again only if the scene's geom count changes.

    Args:
        replay: the replay whose trajectory (``arrival_steps``, ``dt``) and world
            (``index.geom_agent``) it reads.
        fade: share of the fade colour in a dimmed geom (0: unchanged, 1: floor colour).
    """

    def __init__(self, replay: Replay, fade: float = ARRIVED_FADE) -> None:
        traj = replay.traj
        steps = np.asarray(traj.arrival_steps)
        #: Sim time [s] each agent arrived, (n,); inf for never.
        self.arrival_t = np.where(steps >= 0, steps * traj.dt, np.inf)
        self.fade = float(fade)
        self._when = [float(x) for x in self.arrival_t]
        self._first = min(self._when, default=np.inf)
        self._geom_agent = np.asarray(replay.world.index.geom_agent)
        self._target = np.asarray(TRAIL_FADE[:3], dtype=np.float32)
        self._ngeom = -1
        self._rows: list[tuple[int, int, np.ndarray]] = []  # (scene index, agent, dimmed rgba)

    def _index(self, scene: mujoco.MjvScene) -> None:
        geom_obj = int(mujoco.mjtObj.mjOBJ_GEOM)
        n_model = len(self._geom_agent)
        rows = []
        for g in range(scene.ngeom):
            geom = scene.geoms[g]
            if geom.objtype == geom_obj and 0 <= geom.objid < n_model:
                agent = int(self._geom_agent[geom.objid])
                if agent >= 0:
                    dim = geom.rgba.copy()
                    dim[:3] = (1.0 - self.fade) * dim[:3] + self.fade * self._target
                    rows.append((g, agent, dim))
        self._rows, self._ngeom = rows, scene.ngeom

    def __call__(self, scene: mujoco.MjvScene, t: float) -> None:
        now = t + 1e-9
        if now < self._first:  # nobody has arrived yet
            return
        if scene.ngeom != self._ngeom:
            self._index(scene)
        geoms, when = scene.geoms, self._when
        for g, agent, dim in self._rows:
            if when[agent] <= now:
                geoms[g].rgba[:] = dim


class Trails:
    """Lines through each agent's last ``steps`` positions, fading with age.

    Segment k of agent i joins ``positions[k, i]`` and ``positions[k + 1, i]``; a frame at sim
    time t draws the whole segments of the last ``steps`` control steps before t and the part of
    the current one up to the agent's position at t (linear between control steps, as
    :meth:`~scn_mujoco.render.Replay.pose` places it). The s-th drawn segment (0: oldest) has
    the agent's colour mixed with :data:`TRAIL_FADE` at weight ``0.25 + 0.75 (s + 1) /
    (steps + 1)`` (opaque: no alpha blending, which costs several times more on a CPU).

    Segments are ``mjGEOM_LINE`` geoms, unlit and ``width_px`` pixels wide: one line costs the
    renderer a fraction of a box, and from the top camera a line as wide as a 2
    :data:`TRAIL_RADIUS` band on the floor looks the same. Every segment's pose, length and
    colour is computed here, once; a frame only copies rows into scene geoms.

    Args:
        replay: the replay whose trajectory and agent colours it reads.
        steps: control steps of history drawn (> 0).
        width_px: line width [px] (default: ``2 TRAIL_RADIUS`` at the replay's
            ``pixels_per_metre``, at least 1).
    """

    def __init__(self, replay: Replay, steps: int, width_px: float | None = None) -> None:
        if steps <= 0:
            raise RenderError(f"trail steps must be positive, got {steps}")
        self.steps = int(steps)
        if width_px is None:
            width_px = 2.0 * TRAIL_RADIUS * replay.pixels_per_metre
        self.width_px = max(1.0, float(width_px))
        traj = replay.traj
        self._dt = float(traj.dt)
        pos = np.asarray(traj.positions, dtype=np.float64)  # (T + 1, n, 2)
        self._last = pos.shape[0] - 1
        fade = np.asarray(TRAIL_FADE, dtype=np.float32)
        colours = np.asarray(replay.world.colours, dtype=np.float32)  # (n, 4)
        w = 0.25 + 0.75 * np.arange(1, self.steps + 2, dtype=np.float32) / (self.steps + 1)
        rgba = w[None, :, None] * colours[:, None, :] + (1.0 - w[None, :, None]) * fade
        rgba[..., 3] = 1.0
        #: Colour of the s-th drawn segment of agent i, (n, steps + 1, 4) float32.
        self.rgba = np.ascontiguousarray(rgba, dtype=np.float32)
        d = pos[1:] - pos[:-1]  # (T, n, 2)
        #: Length [m] of every segment, (T, n); and |dx| + |dy|, what MIN_SEGMENT bounds.
        self.length = np.hypot(d[..., 0], d[..., 1])
        self._extent = np.abs(d[..., 0]) + np.abs(d[..., 1])
        safe = np.where(self._extent >= MIN_SEGMENT, self.length, 1.0)
        c, s = d[..., 0] / safe, d[..., 1] / safe
        # A line geom runs from its pos along its local z axis for size[2]: z = the segment's
        # direction, x = z turned by +90 degrees, y = up (right-handed).
        mat = np.zeros((*d.shape[:-1], 9))
        mat[..., 0], mat[..., 2], mat[..., 3], mat[..., 5], mat[..., 7] = -s, c, c, s, 1.0
        start = np.empty((*d.shape[:-1], 3))
        start[..., :2] = pos[:-1]
        start[..., 2] = TRAIL_HEIGHT
        size = np.empty((*d.shape[:-1], 3))
        size[..., :2] = self.width_px
        size[..., 2] = self.length
        # One tuple of contiguous rows per (step, agent), None where too short to draw.
        self._segments = [
            [(size[k, i], start[k, i], mat[k, i]) if self._extent[k, i] >= MIN_SEGMENT else None
             for i in range(d.shape[1])]
            for k in range(d.shape[0])
        ]
        self._size = np.empty(3)  # the partial segment's size, rewritten each frame
        self._size[:2] = self.width_px
        self._kind = int(mujoco.mjtGeom.mjGEOM_LINE)
        # Per-frame lookups as Python objects: no numpy view or scalar made while drawing.
        self._colour_rows = [[self.rgba[i, s] for s in range(self.steps + 1)]
                             for i in range(self.rgba.shape[0])]
        self._length_list = self.length.tolist()
        self._extent_list = self._extent.tolist()

    def __call__(self, scene: mujoco.MjvScene, t: float) -> None:
        s_now = min(max(t / self._dt, 0.0), float(self._last))
        k_now = int(np.floor(s_now + 1e-9))
        k0 = max(0, k_now - self.steps)
        n_whole = k_now - k0
        # The current segment drawn up to the posed position: its share ``alpha`` of segment k.
        alpha = s_now - k_now if k_now < self._last else 0.0
        init, kind, segments = mujoco.mjv_initGeom, self._kind, self._segments
        geoms, maxgeom = scene.geoms, scene.maxgeom
        partial = self._size
        window = segments[k0:k_now]
        current = segments[k_now] if alpha > 0.0 else None
        n = scene.ngeom
        for i, colours in enumerate(self._colour_rows):
            for s, step in enumerate(window):
                seg = step[i]
                if seg is None:
                    continue
                if n >= maxgeom:
                    scene.ngeom = n
                    return
                init(geoms[n], kind, seg[0], seg[1], seg[2], colours[s])
                n += 1
            if current is not None and alpha * self._extent_list[k_now][i] >= MIN_SEGMENT:
                if n >= maxgeom:
                    break
                seg = current[i]
                partial[2] = alpha * self._length_list[k_now][i]
                init(geoms[n], kind, partial, seg[1], seg[2], colours[n_whole])
                n += 1
        scene.ngeom = n


class Labels:
    """Each agent's index and policy beside it, and the sim time in the frame's top-left corner.

    The agent labels float 0.35 m above the highest agent body (as the replay's data holds it
    when the overlay is made: bases move in the plane), offset (+0.3, +0.2) m from the posed
    position; the time stamp sits in the camera frame, 2 m in front of the camera.

    The text looks as MuJoCo draws label geoms (white glyphs in a black outline, the replay's
    font) but is painted into the finished frame (:meth:`paint`) from glyphs MuJoCo drew once
    when the overlay was made (:class:`scn_mujoco.text.GlyphSet`): through OpenGL every
    character costs two bitmap draws that stall llvmpipe's rasterizer. The scene call works
    out where this frame's strings go; :meth:`paint` puts them there.

    Args:
        replay: the replay whose policies, posed positions, camera, frame size and renderer
            (to capture the glyphs with) it reads.
    """

    #: Characters a time stamp is made of.
    TIME_CHARS = "t= .-0123456789s"

    def __init__(self, replay: Replay) -> None:
        self.replay = replay
        self.names = [f"{i} {p}" for i, p in enumerate(replay.traj.policies)]
        # Label height: above the highest agent body (bases move in the plane only, so their
        # height is that of the replay's data as made).
        z = float(np.max(replay.data.xpos[np.asarray(replay.world.index.body), 2])) + 0.35
        #: World anchors [m] of this frame's strings, (1 + n, 3): the time stamp, then agents.
        self.anchors = np.full((len(self.names) + 1, 3), z)
        self._offset = np.array([0.3, 0.2])
        m, cam = replay.model, replay.camera_id
        self._fixed_camera = int(m.cam_bodyid[cam]) == 0
        self._corner: np.ndarray | None = None
        self._projection: Projection | None = None
        self.glyphs = GlyphSet(replay.renderer, replay.data, cam, replay.option,
                               "".join(self.names) + self.TIME_CHARS)
        self._sprites = [self.glyphs.sprite(name) for name in self.names]
        self._pending: list[tuple[object, float, float]] = []

    def corner(self) -> np.ndarray:
        """Where the time stamp goes, (3,) [m]: near the top-left corner of the camera's view."""
        rp = self.replay
        d, cam = rp.data, rp.camera_id
        axes = d.cam_xmat[cam].reshape(3, 3)  # columns: right, up, backwards
        half = np.tan(np.deg2rad(rp.model.cam_fovy[cam]) / 2.0)
        aspect = rp.width / rp.height
        return d.cam_xpos[cam] + 2.0 * (
            -axes[:, 2] + half * (-0.96 * aspect * axes[:, 0] + 0.86 * axes[:, 1])
        )

    def text(self, t: float) -> list[str]:
        """The strings of the frame at sim time ``t`` [s], in :attr:`anchors` order."""
        return [f"t = {t:.1f} s", *self.names]

    def __call__(self, scene: mujoco.MjvScene, t: float) -> None:
        rp = self.replay
        corner, proj = self._corner, self._projection
        if corner is None or proj is None:  # a fixed camera keeps both
            corner, proj = self.corner(), projection(scene, rp.width, rp.height)
            if self._fixed_camera:
                self._corner, self._projection = corner, proj
        self.anchors[0] = corner
        np.add(rp.xy, self._offset, out=self.anchors[1:, :2])
        x, y, visible = proj(self.anchors)
        sprites = [self.glyphs.sprite(f"t = {t:.1f} s"), *self._sprites]
        self._pending = [(sp, px, py) for sp, px, py, ok
                         in zip(sprites, x.tolist(), y.tolist(), visible.tolist(), strict=True)
                         if ok]

    def paint(self, frame: np.ndarray, t: float) -> None:
        """Paint the strings placed by the last scene call into the frame, upright (H, W, 3)
        uint8."""
        for sprite, x, y in self._pending:
            paint_sprite(frame, sprite, x, y)

"""Offscreen rendering of recorded trajectories: frames and mp4 videos.

A :class:`Replay` poses a private copy of the world's model at any time of a
:class:`~scn_mujoco.trajectory.Trajectory` (the agents' planar slide joints set from the
recorded base positions, then ``mj_forward``) and renders it offscreen
(:class:`scn_mujoco.offscreen.OffscreenRenderer`, MuJoCo's own renderer reading into reused
buffers; closed after use). What a frame shows:

* the arena (floor, walls) from the arena's ``top`` camera (straight down) or its
  ``perspective`` camera;
* the agents in their world colours (the run command colours SCN agents red);
* the goal markers (the world's ``goal{i}`` discs, geom group 2, which the scene option shows);
* what the overlays add (:mod:`scn_mujoco.overlays`; the scene-modification hook pattern): every
  overlay is a callable ``overlay(scene, t)`` run after ``update_scene`` and before the scene is
  drawn, the built-in ones first (agents that have arrived drawn faded; a short trail per agent
  through its last ``trail_steps`` recorded positions (2 s), fading into the floor colour with
  age; each agent's index and policy beside it and the sim time in a corner), then the user's
  (``overlay=``).

The model is copied: the copy gets softer lighting (true colours on upward faces), a floor that
reaches past the camera's view, and its camera moved along its axis so that the walls fill the
frame whatever the aspect ratio. Geom groups 0-2 are drawn (3 holds the shipped robots'
collision geoms); a robot with no geom in groups 0-2 has its geoms drawn anyway.

Timing: by default video time equals simulated time. Frame j shows sim time
``j * speed / fps`` (``fps`` default :data:`DEFAULT_FPS` = 25, i.e. 5 frames per 0.2 s control
step); positions between control steps are linearly interpolated, so a larger ``fps`` gives
smoother motion at the same playback speed, and ``speed`` > 1 plays faster than real time.
A trajectory of T control steps gives ``floor(T * dt * fps / speed) + 1`` frames.

Requires an offscreen OpenGL platform (``MUJOCO_GL=egl`` by default, or ``osmesa``);
:func:`check_gl` fails early with the Debian packages to install.
"""

from __future__ import annotations

import copy
import os
import time
from collections.abc import Iterator, Sequence
from pathlib import Path

import mujoco
import numpy as np

from scn_mujoco.arenas import WALL_HEIGHT, WALL_THICKNESS, Arena
from scn_mujoco.errors import RenderError
from scn_mujoco.io import current_umask
from scn_mujoco.offscreen import OffscreenRenderer, check_gl_fork, gl_platform, note_gl_context
from scn_mujoco.overlays import (  # noqa: F401  (re-exported: the overlay constants' old home)
    ARRIVED_FADE,
    TRAIL_FADE,
    TRAIL_HEIGHT,
    TRAIL_RADIUS,
    ArrivedDimming,
    Labels,
    Overlay,
    Trails,
    as_overlays,
)
from scn_mujoco.trajectory import Trajectory
from scn_mujoco.video import H264Writer, verify_video
from scn_mujoco.video import first_line as _first_line
from scn_mujoco.video import free_space_hint as _free_space_hint
from scn_mujoco.world import World

#: Default video frames per second (video time = sim time: 5 frames per 0.2 s control step).
DEFAULT_FPS = 25
#: Control steps of history drawn as each agent's trail (2 s at dt = 0.2 s).
TRAIL_STEPS = 10
#: MSAA samples per pixel. Off: on a CPU (Mesa llvmpipe) 4x MSAA takes ~2.5x the frame time
#: for a barely visible gain in a 640x480 top-down view.
DEFAULT_SAMPLES = 0
#: Frames narrower than this [px] get no text labels (they would cover the scene).
MIN_LABEL_WIDTH = 320
#: Debian packages that provide each offscreen GL platform.
GL_PACKAGES = {
    "egl": "libegl1 libopengl0 libegl-mesa0 libgl1-mesa-dri",
    "osmesa": "libosmesa6",
}
CAMERAS = ("top", "perspective")

_PROBE_XML = """
<mujoco><worldbody><light pos="0 0 1"/><geom type="sphere" size="0.1"/></worldbody></mujoco>
"""



def _install_hint(platform: str) -> str:
    """What to install (Debian) for ``platform``, and the alternative platform."""
    others = " or ".join(
        f"MUJOCO_GL={p} (apt-get install {pkgs})" for p, pkgs in GL_PACKAGES.items()
        if p != platform
    )
    if platform in GL_PACKAGES:
        return f"apt-get install {GL_PACKAGES[platform]}, or use {others}"
    return f"use {others}"


def check_gl() -> str:
    """Check that an offscreen OpenGL context can be made; return the platform name.

    Renders one 16 x 16 frame of a trivial model with the platform named by ``MUJOCO_GL``.

    Raises:
        RenderError: the platform is unknown or its libraries are missing; the message names
            the Debian packages to install.
    """
    platform = gl_platform()
    if platform not in ("egl", "osmesa", "glfw", "glx"):
        raise RenderError(
            f"MUJOCO_GL={platform!r} is not an offscreen GL platform; set MUJOCO_GL=egl"
            f" ({GL_PACKAGES['egl']}) or MUJOCO_GL=osmesa ({GL_PACKAGES['osmesa']})"
        )
    check_gl_fork(platform)
    try:
        model = mujoco.MjModel.from_xml_string(_PROBE_XML)
        data = mujoco.MjData(model)
        mujoco.mj_forward(model, data)
        with mujoco.Renderer(model, 16, 16) as renderer:
            note_gl_context(platform)
            renderer.update_scene(data)
            renderer.render()
    except Exception as exc:  # missing libraries surface as many error types
        raise RenderError(
            f"cannot create an offscreen OpenGL context with MUJOCO_GL={platform}"
            f" ({_first_line(exc)}); {_install_hint(platform)}"
        ) from None
    return platform


def frame_times(n_steps: int, dt: float, fps: float, speed: float = 1.0) -> np.ndarray:
    """Sim times [s] of the video frames, shape (F,) with F = floor(n_steps dt fps / speed) + 1."""
    if fps <= 0 or speed <= 0:
        raise RenderError(f"fps and speed must be positive, got {fps} and {speed}")
    duration = n_steps * dt
    count = int(np.floor(duration * fps / speed + 1e-9)) + 1
    return np.arange(count) * (speed / fps)


def interpolate_positions(positions: np.ndarray, dt: float, t: float) -> np.ndarray:
    """Positions (n, 2) [m] at sim time ``t`` [s], linear between control steps, clamped."""
    last = positions.shape[0] - 1
    s = min(max(t / dt, 0.0), float(last))
    k = min(int(np.floor(s)), max(last - 1, 0))
    a = s - k
    if last == 0:
        return positions[0].copy()
    return (1.0 - a) * positions[k] + a * positions[k + 1]


def _outline(arena: Arena) -> np.ndarray:
    """Points on the walls' outer edges at floor and wall-top height, (k, 3) [m] (the arena's
    own outline, pushed out by the wall thickness)."""
    xy = arena.outline(WALL_THICKNESS)
    return np.concatenate([np.c_[xy, np.zeros(len(xy))], np.c_[xy, np.full(len(xy), WALL_HEIGHT)]])


def _fit_camera(m: mujoco.MjModel, cam: int, points: np.ndarray, aspect: float,
                margin: float = 1.05) -> None:
    """Move a fixed world camera along its axis until ``points`` (k, 3) fill the frame.

    The camera keeps its orientation and the spot where its axis meets the floor; cameras
    attached to bodies, or looking at the horizon, are left alone.
    """
    if m.cam_bodyid[cam] != 0:
        return
    mat = np.empty(9)
    mujoco.mju_quat2Mat(mat, m.cam_quat[cam])
    axes = mat.reshape(3, 3)  # columns: right, up, backwards
    right, up, fwd = axes[:, 0], axes[:, 1], -axes[:, 2]
    pos = m.cam_pos[cam].copy()
    if fwd[2] > -1e-3:
        return
    target = pos + (-pos[2] / fwd[2]) * fwd
    tan_y = np.tan(np.deg2rad(m.cam_fovy[cam]) / 2.0) / margin
    tan_x = tan_y * aspect

    def fits(dist: float) -> bool:
        v = points - (target - dist * fwd)
        depth = v @ fwd
        if np.any(depth <= 1e-3):
            return False
        return bool(np.all(np.abs(v @ right) <= tan_x * depth)
                    and np.all(np.abs(v @ up) <= tan_y * depth))

    lo, hi = 0.1, 500.0
    if not fits(hi):
        return
    for _ in range(40):
        mid = 0.5 * (lo + hi)
        lo, hi = (lo, mid) if fits(mid) else (mid, hi)
    m.cam_pos[cam] = target - hi * fwd


def pixels_per_metre(m: mujoco.MjModel, d: mujoco.MjData, cam: int, height: int) -> float:
    """Frame pixels per metre [px/m] on the floor where camera ``cam``'s axis meets it (needs
    ``mj_forward``); for a camera that does not look down, at the distance of the origin."""
    pos = d.cam_xpos[cam]
    fwd = -d.cam_xmat[cam].reshape(3, 3)[:, 2]
    depth = -pos[2] / fwd[2] if fwd[2] < -1e-3 else float(np.linalg.norm(pos))
    return float(height / (2.0 * max(depth, 1e-6) * np.tan(np.deg2rad(m.cam_fovy[cam]) / 2.0)))


def _soften_lighting(m: mujoco.MjModel) -> None:
    """Light the scene so that lit top faces show the agents' true colours (total ~1).

    The arenas' headlight plus the overhead sun sum to ~1.7 on upward faces, which washes blue
    out to cyan and orange to yellow; a top-down video needs colours a viewer can match to plots.
    """
    m.vis.headlight.ambient[:] = 0.42
    m.vis.headlight.diffuse[:] = 0.18
    m.vis.headlight.specular[:] = 0.0
    m.light_diffuse[:] = 0.42
    m.light_specular[:] = 0.05
    m.mat_specular[:] = np.minimum(m.mat_specular, 0.2)


def _extend_floor(m: mujoco.MjModel, half_size: float = 60.0) -> None:
    """Stretch the floor plane(s) so that no camera sees past their edge (no black borders)."""
    for g in np.flatnonzero(m.geom_type == int(mujoco.mjtGeom.mjGEOM_PLANE)):
        old = m.geom_size[g, :2].copy()
        if np.any(old <= 0) or np.all(old >= half_size):
            continue  # infinite planes (size 0) already reach the horizon
        m.geom_size[g, :2] = half_size
        mat = m.geom_matid[g]
        if mat >= 0 and not m.mat_texuniform[mat]:  # keep the checker's tile size
            m.mat_texrepeat[mat] *= half_size / old


class Replay:
    """Renders frames of a trajectory in its world (use as a context manager, or ``close()``).

    Args:
        traj: the recorded episode (positions (T + 1, n, 2) [m]).
        world: the world it was recorded in (its model is copied, never modified).
        width, height: frame size [px].
        camera: ``"top"`` or ``"perspective"``.
        trail_steps: control steps of history drawn as trails (0: none).
        labels: draw each agent's index and policy next to it and the sim time in a corner
            (frames narrower than :data:`MIN_LABEL_WIDTH` get none).
        samples: multisample anti-aliasing samples per pixel (default
            :data:`DEFAULT_SAMPLES` = 0; None keeps the arena's ``offsamples``, 4).
        overlay: the user's overlays: one callable ``overlay(scene, t)`` or a sequence of them
            (see :mod:`scn_mujoco.overlays`), called in order after the built-in ones.
        dim_arrived: draw agents that have arrived faded.

    Attributes:
        overlays: every overlay a frame goes through, in order: the built-ins the options turn
            on (:class:`~scn_mujoco.overlays.ArrivedDimming`, :class:`~scn_mujoco.overlays.Trails`,
            :class:`~scn_mujoco.overlays.Labels`), then the user's. Each is called as
            ``overlay(scene, t)`` after ``update_scene`` and before the scene is drawn, and those
            with a ``paint(frame, t)`` method are then called with the finished upright frame;
            the list may be edited.
        xy: the agents' positions (n, 2) [m] as last posed (:meth:`pose`).
        pixels_per_metre: frame pixels per metre on the floor at the centre of the view [px/m].
    """

    def __init__(
        self,
        traj: Trajectory,
        world: World,
        *,
        width: int = 640,
        height: int = 480,
        camera: str = "top",
        trail_steps: int = TRAIL_STEPS,
        labels: bool = True,
        samples: int | None = DEFAULT_SAMPLES,
        overlay: Overlay | Sequence[Overlay] | None = None,
        dim_arrived: bool = True,
    ) -> None:
        if camera not in CAMERAS:
            raise RenderError(f"unknown camera {camera!r}; choose one of: {', '.join(CAMERAS)}")
        if traj.n_agents != world.n_agents:
            raise RenderError(
                f"trajectory has {traj.n_agents} agents but the world has {world.n_agents}"
            )
        if width <= 0 or height <= 0:
            raise RenderError(f"frame size must be positive, got {width}x{height}")
        self.traj = traj
        self.world = world
        self.width, self.height = int(width), int(height)
        self.trail_steps = int(trail_steps)
        self.labels = bool(labels) and self.width >= MIN_LABEL_WIDTH
        user_overlays = as_overlays(overlay)
        m = copy.copy(world.model)  # private copy: sizes and camera may change below
        m.vis.global_.offwidth = max(m.vis.global_.offwidth, self.width)
        m.vis.global_.offheight = max(m.vis.global_.offheight, self.height)
        if samples is not None:
            m.vis.quality.offsamples = int(samples)
        self.camera_id = m.camera(camera).id
        _fit_camera(m, self.camera_id, _outline(world.arena), self.width / self.height)
        _soften_lighting(m)
        _extend_floor(m)
        for i in range(world.n_agents):  # robots whose geoms are all hidden: show them
            geoms = np.flatnonzero(world.index.geom_agent == i)
            if geoms.size and np.all(m.geom_group[geoms] > 2):
                m.geom_group[geoms] = 1
        goal_geoms = [m.geom(f"goal{i}").id for i in range(world.n_agents)]
        m.geom_pos[goal_geoms, :2] = traj.goals  # the world may have been placed elsewhere since
        self.model = m
        self.data = mujoco.MjData(m)
        idx = world.index
        self._qpos = idx.qpos[:, :2]
        self._base_xy = m.body_pos[idx.body, :2].copy()
        self._q0 = m.qpos0.copy()
        self.xy = np.asarray(traj.positions[0], dtype=np.float64).copy()
        mujoco.mj_forward(m, self.data)
        self.pixels_per_metre = pixels_per_metre(m, self.data, self.camera_id, self.height)
        self.option = mujoco.MjvOption()
        self.option.geomgroup[:] = 0
        self.option.geomgroup[[0, 1, 2]] = 1  # world, robot visuals, goal markers
        try:
            font = mujoco.mjtFontScale.mjFONTSCALE_100 if self.width <= 800 else (
                mujoco.mjtFontScale.mjFONTSCALE_150)
            self.renderer: OffscreenRenderer | None = OffscreenRenderer(
                m, self.height, self.width, font_scale=font)
        except RenderError:  # (a forked child of an EGL process: its own message)
            raise
        except Exception as exc:
            raise RenderError(
                f"cannot create a {self.width}x{self.height} offscreen renderer with"
                f" MUJOCO_GL={gl_platform()} ({_first_line(exc)}); {_install_hint(gl_platform())}"
            ) from None
        try:
            builtins: list[Overlay] = []
            if dim_arrived:
                builtins.append(ArrivedDimming(self))
            if self.trail_steps > 0:
                builtins.append(Trails(self, self.trail_steps))
            if self.labels:
                builtins.append(Labels(self))  # captures its glyphs with the renderer
        except BaseException:
            self.close()
            raise
        self.overlays: list[Overlay] = [*builtins, *user_overlays]

    # -- context management --------------------------------------------------------------------
    def close(self) -> None:
        """Free the GL context (idempotent)."""
        renderer = getattr(self, "renderer", None)
        if renderer is not None:
            renderer.close()
            self.renderer = None

    @property
    def closed(self) -> bool:
        return self.renderer is None

    def __enter__(self) -> Replay:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -- frames --------------------------------------------------------------------------------
    def pose(self, t: float) -> np.ndarray:
        """Set the agents to their positions at sim time ``t`` [s]; returns them, (n, 2) [m]."""
        xy = interpolate_positions(self.traj.positions, self.traj.dt, t)
        d = self.data
        d.qpos[:] = self._q0
        d.qpos[self._qpos] = xy - self._base_xy
        mujoco.mj_forward(self.model, d)
        self.xy = xy
        return xy

    def _draw_scene(self, t: float) -> OffscreenRenderer:
        """Pose the agents at ``t``, fill the scene and run every overlay on it."""
        if self.renderer is None:
            raise RenderError("the renderer is closed")
        self.pose(t)
        r = self.renderer
        r.update_scene(self.data, self.camera_id, scene_option=self.option)
        scene = r.scene
        for overlay in self.overlays:
            overlay(scene, t)
        return r

    def _paint(self, frame: np.ndarray, t: float) -> None:
        """Run the overlays' ``paint`` step on the finished, upright frame."""
        for overlay in self.overlays:
            paint = getattr(overlay, "paint", None)
            if paint is not None:
                paint(frame, t)

    def render(self, t: float, out: np.ndarray | None = None) -> np.ndarray:
        """The frame at sim time ``t`` [s]: uint8 RGB of shape (height, width, 3), in ``out``
        when given (else a new array)."""
        frame = self._draw_scene(t).render(out)
        self._paint(frame, t)
        return frame

    def render_bottom_up(self, t: float) -> np.ndarray:
        """The frame at sim time ``t`` [s] with its bottom row first (OpenGL's order), (height,
        width, 3) uint8: the renderer's own buffer, overwritten by the next frame. For a
        consumer that flips for free (:class:`scn_mujoco.video.H264Writer` with
        ``bottom_up=True``)."""
        raw = self._draw_scene(t).render_bottom_up()
        self._paint(raw[::-1], t)
        return raw

    def frames(self, times: np.ndarray) -> Iterator[np.ndarray]:
        """Frames at the given sim times [s], each (height, width, 3) uint8."""
        for t in times:
            yield self.render(float(t))


def _even(frame: np.ndarray) -> np.ndarray:
    """Pad an odd-sized bottom-up frame (OpenGL's row order) by one edge row at the image's
    bottom (the array's first row) and/or one edge column at its right (yuv420p needs even
    sizes)."""
    h, w = frame.shape[:2]
    if h % 2 == 0 and w % 2 == 0:
        return frame
    return np.pad(frame, ((h % 2, 0), (0, w % 2), (0, 0)), mode="edge")


def write_video(
    traj: Trajectory,
    world: World,
    path: str | Path,
    *,
    width: int = 640,
    height: int = 480,
    camera: str = "top",
    fps: float | None = None,
    speed: float = 1.0,
    trail_steps: int = TRAIL_STEPS,
    labels: bool = True,
    samples: int | None = DEFAULT_SAMPLES,
    overlay: Overlay | Sequence[Overlay] | None = None,
    dim_arrived: bool = True,
    progress: bool | None = None,
) -> dict:
    """Render ``traj`` to an H.264 mp4 at ``path`` (written to a temporary file, then renamed).

    Frames are rendered here and encoded by ffmpeg in its own process at the same time
    (:class:`scn_mujoco.video.H264Writer`; frames go as OpenGL stores them, bottom row first,
    and ffmpeg turns them upright); the finished file is read back and its frames counted
    before the rename.

    Args:
        traj: the episode; world: the world it ran in (see :class:`Replay`).
        path: output file (parent folders are created); an mp4 whatever its suffix.
        width, height: frame size [px] (an odd size is padded by one pixel in the file).
        camera: ``"top"`` or ``"perspective"``.
        fps: frames per second of the video (default :data:`DEFAULT_FPS`).
        speed: sim seconds per video second (1: real time).
        trail_steps, labels, samples, overlay, dim_arrived: see :class:`Replay`.
        progress: show a progress bar on stderr (default: only when stderr is a terminal).

    Returns:
        ``{"frames", "fps", "render_fps" (frames rendered per wall second, encoding excluded),
        "width", "height", "duration_s" (video length [s]), "path"}``.

    Raises:
        RenderError: no GL context, or the video cannot be written (no partial file is left).
    """
    from tqdm import tqdm

    fps = float(DEFAULT_FPS if fps is None else fps)
    times = frame_times(traj.n_steps, traj.dt, fps, speed)
    path = Path(path)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise RenderError(f"cannot write video {path}: {exc}") from None
    # A hidden sibling (same file system, so the rename is atomic; normal permissions).
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp.mp4")
    size = (width + width % 2, height + height % 2)
    render_s = 0.0
    try:
        with Replay(traj, world, width=width, height=height, camera=camera,
                    trail_steps=trail_steps, labels=labels, samples=samples,
                    overlay=overlay, dim_arrived=dim_arrived) as replay, \
                H264Writer(tmp, size, fps, name=path, bottom_up=True) as writer:
            bar = tqdm(times, desc=f"video {path.name}", unit="frame", leave=False,
                       disable=None if progress is None else not progress)
            for t in bar:
                t0 = time.perf_counter()
                frame = replay.render_bottom_up(float(t))
                render_s += time.perf_counter() - t0
                writer.write(_even(frame))
        verify_video(tmp, path, len(times))
        os.chmod(tmp, 0o666 & ~current_umask())
        os.replace(tmp, path)
    except RenderError:
        raise
    except (OSError, RuntimeError) as exc:
        raise RenderError(f"cannot write video {path}: {_first_line(exc)}"
                          f"{_free_space_hint(path)}") from None
    finally:
        if tmp.exists():
            tmp.unlink()
    return {
        "frames": int(len(times)),
        "fps": fps,
        "render_fps": float(len(times) / render_s) if render_s > 0 else float("inf"),
        "width": int(width),
        "height": int(height),
        "duration_s": float(len(times) / fps),
        "path": str(path),
    }

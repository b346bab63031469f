"""Rerun recordings (.rrd, rerun-sdk 0.41) of a trajectory, for scrubbing through a run.

Timelines: ``step`` (control step k, a sequence) and ``time`` (k dt, a duration [s]).
Entities (world frame, metres; open the file with ``rerun run.rrd``):

* ``arena/walls`` (static line strips of the outline the trajectory recorded), ``arena/goals``
  and ``arena/starts`` (static points, goal-region radius), one colour per agent (the policy
  registry's colour: SCN agents red; others by index);
* ``agents`` (points with the recorded footprint radii and labels ``"i policy"``) and
  ``agents/{i}/trail`` (the last ``trail_steps`` positions) at every step;
  ``agents/{i}/speed`` [m/s] series;
* ``contacts`` (points at the contact, labelled ``"a-b"`` or ``"a-wall"`` with the depth) and
  ``contacts/log`` (text) at the steps where contacts happened;
* ``braid/{i}/crossings`` (crossings so far of the x-projection in agent i's frame F_i, a
  series) and ``braid/{i}/word`` (text, whenever the word grows); steps at which the prefix's
  braid is undefined (coincident projection) are skipped;
* ``planner/...``: the policies' per-step diagnostics in ``traj.extras`` where present (the SCN
  planner's ``entropy``, ``chosen_action``, ``chosen_heading``, ``fallback`` as series;
  ``cost``, ``cost_E``, ``cost_H``, ``collision_free`` over the 31 actions as bar charts;
  ``candidate_paths`` as line strips from the planning agent, collision-free ones green, the
  chosen one thick). Steps without a value (NaN, e.g. social-force warm-up) are skipped; unknown
  keys are logged as series when they hold at most 8 numbers per step.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from scn_mujoco.errors import ScnError
from scn_mujoco.trajectory import Trajectory

if TYPE_CHECKING:
    import rerun

APP_ID = "scn-mujoco"
#: Control steps of history in each agent's trail.
TRAIL_STEPS = 10
_MAX_SERIES = 8
_SERIES_KEYS = ("entropy", "chosen_action", "chosen_heading", "fallback")
_BAR_KEYS = ("cost", "cost_E", "cost_H", "collision_free")


def _colours(traj: Trajectory) -> np.ndarray:
    """RGBA uint8 (n, 4): each policy's registry colour (SCN red), else the agent's index colour."""
    from scn_mujoco.policies import agent_colours

    return (agent_colours(traj.policies) * 255).round().astype(np.uint8)


def _radii(traj: Trajectory) -> np.ndarray | None:
    """Footprint radius per agent [m], as the trajectory recorded it (None: a file from before
    trajectories stored radii; rerun then draws its default point size)."""
    radii = np.asarray(traj.radii, dtype=float)
    return radii if radii.shape == (traj.n_agents,) and np.isfinite(radii).all() else None


def _wall_strips(traj: Trajectory) -> list[np.ndarray]:
    """The arena's inner wall outline as the trajectory recorded it, (k, 2) strips [m]."""
    outline = np.asarray(traj.outline, dtype=float).reshape(-1, 2)
    return [outline] if len(outline) >= 2 else []


def _braid_words(traj: Trajectory, agent: int) -> list[tuple[int, ...] | None]:
    """Word so far at every step k = 0..T of the x-projection in agent ``agent``'s frame.

    ``None`` where the prefix's braid is undefined (coincident projections at a sample).
    """
    from scn_mujoco.topology import BraidExtractionError, agent_frame_angle, braid_crossings

    try:
        angle = agent_frame_angle(traj.starts[agent], traj.goals[agent])
    except ScnError:
        return [None] * (traj.n_steps + 1)
    try:  # one pass: the crossings of a prefix are those completed by its last sample
        crossings = braid_crossings(traj.positions, angle=angle)
    except BraidExtractionError:
        crossings = None
    if crossings is not None:
        return [tuple(c.generator for c in crossings if c.interval < k)
                for k in range(traj.n_steps + 1)]
    from scn_mujoco.topology import braid_from_positions

    words: list[tuple[int, ...] | None] = []
    for k in range(traj.n_steps + 1):
        try:
            words.append(braid_from_positions(traj.positions[: k + 1], angle=angle))
        except BraidExtractionError:
            words.append(None)
    return words


def _word_text(word: tuple[int, ...]) -> str:
    if not word:
        return "e"
    return " ".join(f"s{g}" if g > 0 else f"s{-g}^-1" for g in word)


class _Logger:
    """Writes one trajectory into a RecordingStream."""

    def __init__(self, rec: rerun.RecordingStream, traj: Trajectory, trail_steps: int) -> None:
        import rerun as rr

        self.rr = rr
        self.rec = rec
        self.traj = traj
        self.trail_steps = trail_steps
        self.colours = _colours(traj)
        self.radii = _radii(traj)
        self.labels = [f"{i} {p}" for i, p in enumerate(traj.policies)]
        self.steps = np.arange(traj.n_steps + 1)

    def _time(self, k: int) -> None:
        self.rec.set_time("step", sequence=int(k))
        self.rec.set_time("time", duration=float(k * self.traj.dt))

    def _series(self, entity: str, steps: np.ndarray, values: np.ndarray, names: list[str],
                colours: np.ndarray | None = None) -> None:
        """Scalar series (one or more columns of ``values`` (S, m)) as columns, NaNs dropped."""
        rr = self.rr
        values = np.asarray(values, dtype=np.float64).reshape(len(steps), -1)
        self.rec.log(entity, rr.SeriesLines(names=names, colors=colours), static=True)
        ok = np.isfinite(values).all(axis=1)
        if not ok.any():
            return
        self.rec.send_columns(
            entity,
            indexes=[rr.TimeColumn("step", sequence=steps[ok]),
                     rr.TimeColumn("time", duration=steps[ok] * self.traj.dt)],
            columns=rr.Scalars.columns(scalars=values[ok]),
        )

    def static(self) -> None:
        rr, t = self.rr, self.traj
        walls = _wall_strips(t)
        if walls:
            self.rec.log("arena/walls", rr.LineStrips2D(walls, radii=0.05,
                                                        colors=[[90, 97, 115, 255]]), static=True)
        faded = self.colours.copy()
        faded[:, 3] = 90
        self.rec.log("arena/goals", rr.Points2D(t.goals, radii=t.goal_radius, colors=faded,
                                                labels=[f"goal {i}" for i in range(t.n_agents)]),
                     static=True)
        self.rec.log("arena/starts", rr.Points2D(t.starts, radii=0.06, colors=self.colours),
                     static=True)

    def agents(self) -> None:
        rr, t = self.rr, self.traj
        for k in range(t.n_steps + 1):
            self._time(k)
            self.rec.log("agents", rr.Points2D(t.positions[k], radii=self.radii,
                                               colors=self.colours, labels=self.labels))
            k0 = max(0, k - self.trail_steps)
            if k > k0:
                for i in range(t.n_agents):
                    self.rec.log(f"agents/{i}/trail", rr.LineStrips2D(
                        [t.positions[k0 : k + 1, i]], radii=0.03, colors=[self.colours[i]]))
        speed = np.linalg.norm(t.velocities, axis=2)
        for i in range(t.n_agents):
            self._series(f"agents/{i}/speed", self.steps, speed[:, i], [f"speed {i} [m/s]"],
                         self.colours[i : i + 1])

    def contacts(self) -> None:
        rr, t = self.rr, self.traj
        c = t.contacts.reshape(-1, 4)
        for k in np.unique(c[:, 0]).astype(int):
            rows = c[c[:, 0] == k]
            pts, labels, lines = [], [], []
            for _, a, b, depth in rows:
                a, b = int(a), int(b)
                pa = t.positions[k, a]
                if b >= 0:
                    pts.append((pa + t.positions[k, b]) / 2)
                    name = f"{a}-{b}"
                else:
                    pts.append(pa)
                    name = f"{a}-wall"
                labels.append(f"{name} {depth * 1000:.1f} mm")
                lines.append(f"contact {name}, depth {depth * 1000:.1f} mm")
            self._time(k)
            self.rec.log("contacts", rr.Points2D(np.array(pts), radii=0.12, labels=labels,
                                                 colors=[[230, 30, 30, 200]]))
            self.rec.log("contacts/log", rr.TextLog("; ".join(lines), level="WARN"))

    def braids(self) -> None:
        rr, t = self.rr, self.traj
        for i in range(t.n_agents):
            words = _braid_words(t, i)
            ok = np.array([w is not None for w in words])
            counts = np.array([len(w) if w is not None else np.nan for w in words])
            self._series(f"braid/{i}/crossings", self.steps[ok], counts[ok],
                         [f"crossings in F_{i}"], self.colours[i : i + 1])
            last = None
            for k, w in enumerate(words):
                if w is not None and w != last:
                    self._time(k)
                    self.rec.log(f"braid/{i}/word", rr.TextLog(_word_text(w)))
                    last = w

    def extras(self) -> None:
        rr, t = self.rr, self.traj
        planner = next((i for i, p in enumerate(t.policies) if p == "scn"), None)
        for key, arr in t.extras.items():
            arr = np.asarray(arr)
            if arr.ndim == 0 or arr.shape[0] == 0 or not np.issubdtype(arr.dtype, np.number):
                continue
            steps = np.arange(arr.shape[0])
            flat = arr.reshape(arr.shape[0], -1).astype(np.float64)
            if key == "candidate_paths":
                self._candidates(arr, planner)
            elif key in _BAR_KEYS or (key not in _SERIES_KEYS and flat.shape[1] > _MAX_SERIES):
                if arr.ndim != 2:
                    continue
                for k in range(arr.shape[0]):
                    if np.isfinite(flat[k]).any():
                        self._time(k)
                        self.rec.log(f"planner/{key}", rr.BarChart(np.nan_to_num(flat[k])))
            elif flat.shape[1] <= _MAX_SERIES:
                names = [key] if flat.shape[1] == 1 else [f"{key}[{j}]"
                                                          for j in range(flat.shape[1])]
                self._series(f"planner/{key}", steps, flat, names)

    def _candidates(self, paths: np.ndarray, planner: int | None) -> None:
        rr, t = self.rr, self.traj
        if paths.ndim != 4 or paths.shape[-1] != 2:
            return
        free = t.extras.get("collision_free")
        chosen = t.extras.get("chosen_action")
        for k in range(paths.shape[0]):
            p = paths[k]
            if not np.isfinite(p).all():
                continue
            if planner is not None and k <= t.n_steps:
                p = np.concatenate([np.broadcast_to(t.positions[k, planner], (len(p), 1, 2)), p],
                                   axis=1)
            ok = (np.asarray(free[k]) > 0.5) if free is not None else np.ones(len(p), bool)
            colours = np.where(ok[:, None], [[40, 170, 60, 160]], [[150, 150, 150, 90]])
            radii = np.full(len(p), 0.01)
            if chosen is not None and np.isfinite(chosen[k]):
                j = int(chosen[k])
                if 0 <= j < len(p):
                    radii[j] = 0.04
                    colours[j] = [220, 20, 20, 255]
            self._time(k)
            self.rec.log("planner/candidates", rr.LineStrips2D(
                list(p), radii=radii, colors=colours.astype(np.uint8)))


def write_recording(traj: Trajectory, path: str | Path, *, trail_steps: int = TRAIL_STEPS,
                    application_id: str = APP_ID) -> None:
    """Write ``traj`` as a rerun recording to ``path`` atomically (:mod:`scn_mujoco.io`).

    Args:
        traj: the episode (positions (T + 1, n, 2) [m], extras of shape (T, ...)).
        path: the .rrd file to write (parent folders are created).
        trail_steps: control steps of history in each agent's trail.
        application_id: rerun application id.

    Raises:
        ScnError: the file cannot be written (no partial file is left behind).
    """
    import rerun as rr

    from scn_mujoco.io import atomic_write

    def write(tmp: Path) -> None:
        # The recording is encoded in memory and written here, not by rerun's file sink: on a
        # full disk that sink logs several lines to stderr from its own thread; a Python write
        # fails with one OSError that atomic_write turns into one clean error line.
        rec = rr.RecordingStream(application_id)
        stream = rec.binary_stream()
        log = _Logger(rec, traj, trail_steps)
        log.static()
        log.agents()
        log.contacts()
        log.braids()
        log.extras()
        rec.flush()
        data = stream.read(flush=True) or b""
        rec.disconnect()
        data += stream.read(flush=True) or b""
        with open(tmp, "wb") as f:
            f.write(data)

    def verify(tmp: Path) -> None:
        if tmp.stat().st_size == 0:
            raise ScnError(f"cannot write recording {path}: rerun wrote nothing")

    atomic_write(path, write, verify=verify, what="recording")

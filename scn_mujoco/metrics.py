"""Per-episode metrics: time to destination, collisions, and the social-navigation metrics.

Every per-agent quantity is measured over the agent's active period, from step 0 to its arrival
(or to the end of the episode when it never arrives). The *other agents in the scene* are, under
the arrival rule ``leave`` (default), those that have not arrived yet (arrived robots leave the
scene), and under ``stay`` every other agent (arrived robots stay parked at their goals).
Distances between agents are centre to centre. Definitions:

* ``ttd``: arrival step x dt [s]; NaN for agents that never arrived (counted in ``timeouts``).
* ``rr_contact_steps``: robot-robot contacts, (pair, control step) rows involving the agent;
  ``wall_contact_steps`` likewise for walls.
* ``path_length``: sum of step displacements [m].
* ``path_ratio``: path length divided by the shortest path to success l = |goal - start| -
  goal radius [m] (the straight line to the goal region); NaN for agents that never arrived.
* ``spl``: success weighted by path length (Anderson et al. 2018), S l / max(p, l) with S = 1
  for an arrival and 0 otherwise.
* ``path_irregularity``: total absolute heading change of the displacement direction divided by
  the path length [rad/m] (steps shorter than 1 mm are skipped).
* ``min_distance``: closest approach to any other agent in the scene [m].
* ``time_intimate``, ``time_personal``: time [s] during which another agent in the scene is
  closer than 0.45 m (Hall's intimate distance) / 1.2 m (the outer edge of personal distance,
  so it includes intimate) to the agent, counted in control steps of dt.
* ``min_ttc``: minimum time-to-collision [s] over the active period: for every other agent in
  the scene and every recorded state, the time until the two footprint discs (radii r_i + r_j)
  would touch if both kept their current velocities (0 while touching); NaN when the agent was
  never on a collision course.
* ``jerk``: mean squared jerk magnitude from the third finite difference of positions [m^2/s^6].

Per episode (:func:`episode_metrics`), ``min_pairwise_distance`` is the least ``min_distance``:
the closest approach of two agents while both are in the scene [m] (null for one agent).
"""

from __future__ import annotations

from functools import lru_cache
from typing import Any

import numpy as np

from scn_mujoco.errors import ConfigError
from scn_mujoco.trajectory import ARRIVAL_RULES, Trajectory

#: Hall's proxemic distances used by the metrics [m]: intimate, personal.
INTIMATE_DISTANCE = 0.45
PERSONAL_DISTANCE = 1.2


def _active_mask(traj: Trajectory) -> np.ndarray:
    """(T + 1, n) True while agent i has not yet arrived (its arrival step included)."""
    T1 = traj.positions.shape[0]
    end = np.where(traj.arrival_steps >= 0, traj.arrival_steps, T1 - 1)
    return np.arange(T1)[:, None] <= end[None, :]


def present_mask(traj: Trajectory, arrival: str | None = None) -> np.ndarray:
    """(T + 1, n) True where agent j is in the scene (an obstacle to the others).

    Args:
        traj: the episode.
        arrival: ``leave`` (arrived agents leave after their arrival step) or ``stay``
            (default: the rule the trajectory ran under).
    """
    if arrival is None:
        arrival = getattr(traj, "arrival_rule", "leave")
    if arrival not in ARRIVAL_RULES:
        raise ConfigError(f"unknown arrival rule {arrival!r}; choose one of: leave, stay")
    if arrival == "stay":
        return np.ones(traj.positions.shape[:2], dtype=bool)
    return _active_mask(traj)


@lru_cache(maxsize=16)
def _robot_radius(name: str) -> float:
    from scn_mujoco.robots import load_robot

    return float(load_robot(name).footprint_radius)


def footprint_radii(traj: Trajectory) -> np.ndarray:
    """(n,) footprint radii [m]: the trajectory's own when it stores them, else its robots'."""
    radii = getattr(traj, "radii", None)
    if radii is not None and len(radii) == traj.n_agents and np.isfinite(radii).all():
        return np.asarray(radii, dtype=float)
    if len(traj.robots) != traj.n_agents:
        raise ConfigError("the trajectory names no robots, so footprint radii are unknown")
    return np.array([_robot_radius(r) for r in traj.robots])


def time_to_collision(rel_pos: np.ndarray, rel_vel: np.ndarray, radius: np.ndarray
                      ) -> np.ndarray:
    """Constant-velocity time until two discs touch [s] (inf: never; 0: touching now).

    Args:
        rel_pos: (..., 2) position of the other agent relative to this one [m].
        rel_vel: (..., 2) velocity of the other agent relative to this one [m/s].
        radius: (...) sum of the two footprint radii [m].
    """
    a = (rel_vel**2).sum(-1)
    b = 2.0 * (rel_pos * rel_vel).sum(-1)
    c = (rel_pos**2).sum(-1) - radius**2
    disc = b**2 - 4.0 * a * c
    with np.errstate(invalid="ignore", divide="ignore"):
        t = (-b - np.sqrt(np.maximum(disc, 0.0))) / (2.0 * a)
    hit = (a > 1e-12) & (b < 0.0) & (disc >= 0.0)
    return np.where(c <= 0.0, 0.0, np.where(hit, t, np.inf))


def agent_metrics(traj: Trajectory, *, arrival: str | None = None,
                  radii: np.ndarray | None = None) -> dict[str, np.ndarray]:
    """Per-agent metric arrays of shape (n,) (see the module docstring for the definitions).

    Args:
        traj: the episode.
        arrival: the arrival rule (``leave`` or ``stay``): which agents count as in the scene
            after arriving (default: the rule the trajectory ran under).
        radii: (n,) footprint radii [m] for the time-to-collision (default
            :func:`footprint_radii`).
    """
    p = traj.positions
    n = traj.n_agents
    dt = traj.dt
    active = _active_mask(traj)
    present = present_mask(traj, arrival)
    step = np.diff(p, axis=0)  # (T, n, 2)
    step_active = active[1:]
    seg = np.linalg.norm(step, axis=-1) * step_active
    path_length = seg.sum(axis=0)
    heading = np.arctan2(step[..., 1], step[..., 0])
    valid = (seg > 1e-3)
    irregularity = np.zeros(n)
    for i in range(n):
        h = heading[valid[:, i], i]
        if len(h) > 1:
            turn = np.abs(np.angle(np.exp(1j * np.diff(h))))
            irregularity[i] = turn.sum() / max(path_length[i], 1e-9)
    # pairs (i observed while active, j another agent in the scene)
    pair = active[:, :, None] & present[:, None, :] & ~np.eye(n, dtype=bool)[None]
    rel = p[:, None, :, :] - p[:, :, None, :]  # (T + 1, i, j, 2): j relative to i
    dist = np.where(pair, np.linalg.norm(rel, axis=-1), np.inf)
    nearest = dist.min(axis=2)  # (T + 1, n)
    min_distance = np.where(np.isfinite(nearest).any(axis=0), nearest.min(axis=0), np.nan)
    intimate = (nearest < INTIMATE_DISTANCE).sum(axis=0) * dt
    personal = (nearest < PERSONAL_DISTANCE).sum(axis=0) * dt
    r = footprint_radii(traj) if radii is None else np.asarray(radii, dtype=float)
    v = traj.velocities
    rel_v = v[:, None, :, :] - v[:, :, None, :]
    ttc = np.where(pair, time_to_collision(rel, rel_v, r[:, None] + r[None, :]), np.inf)
    min_ttc = ttc.min(axis=(0, 2))
    min_ttc = np.where(np.isfinite(min_ttc), min_ttc, np.nan)
    jerk = np.full(n, np.nan)
    if p.shape[0] >= 4:
        j = np.diff(p, n=3, axis=0) / dt**3
        j2 = (j**2).sum(axis=-1)
        mask = active[3:]
        jerk = np.where(mask.any(axis=0), (j2 * mask).sum(axis=0) / np.maximum(mask.sum(0), 1),
                        np.nan)
    rr = traj.robot_robot_contacts()
    wall = traj.robot_wall_contacts()
    rr_count = np.array([((rr[:, 1] == i) | (rr[:, 2] == i)).sum() for i in range(n)])
    wall_count = np.array([(wall[:, 1] == i).sum() for i in range(n)])
    arrived = traj.arrival_steps >= 0
    shortest = np.maximum(np.linalg.norm(traj.goals - traj.starts, axis=1) - traj.goal_radius,
                          1e-9)
    with np.errstate(invalid="ignore", divide="ignore"):
        ratio = np.where(arrived, path_length / shortest, np.nan)
    spl = np.where(arrived, shortest / np.maximum(path_length, shortest), 0.0)
    return {
        "arrived": arrived,
        "ttd": np.where(arrived, traj.arrival_steps * dt, np.nan),
        "path_length": path_length,
        "path_ratio": ratio,
        "spl": spl,
        "path_irregularity": irregularity,
        "min_distance": min_distance,
        "time_intimate": intimate,
        "time_personal": personal,
        "min_ttc": min_ttc,
        "jerk": jerk,
        "rr_contact_steps": rr_count,
        "wall_contact_steps": wall_count,
    }


def left_arena_steps(traj: Trajectory) -> np.ndarray:
    """The first step at which each agent's base origin was outside the arena's wall outline
    while under way, (n,) int (-1: never, or no outline recorded).

    Walls are MuJoCo contacts, and a robot with very soft contact parameters (its geoms'
    solref / solimp) can be pushed through one; the contact counts do not show that.
    """
    n = traj.n_agents
    outline = np.asarray(traj.outline, dtype=float).reshape(-1, 2)
    if len(outline) < 3:
        return np.full(n, -1)
    if not np.array_equal(outline[0], outline[-1]):
        outline = np.vstack([outline, outline[:1]])
    (x1, y1), (x2, y2) = outline[:-1].T, outline[1:].T
    p = traj.positions.reshape(-1, 2)
    px, py = p[:, :1], p[:, 1:]
    straddle = (y1 > py) != (y2 > py)  # even-odd rule: crossings of a ray towards +x
    with np.errstate(invalid="ignore", divide="ignore"):
        cross = px < x1 + (x2 - x1) * (py - y1) / np.where(y2 != y1, y2 - y1, 1.0)
    inside = ((straddle & cross).sum(axis=1) % 2 == 1).reshape(traj.positions.shape[:2])
    out = ~inside & _active_mask(traj)
    return np.where(out.any(axis=0), out.argmax(axis=0), -1)


def contact_events(rows: np.ndarray) -> int:
    """Contact events: runs of consecutive steps per pair."""
    if len(rows) == 0:
        return 0
    events = 0
    for pair in {(int(a), int(b)) for a, b in rows[:, 1:3]}:
        steps = np.sort(rows[(rows[:, 1] == pair[0]) & (rows[:, 2] == pair[1]), 0])
        events += 1 + int(np.sum(np.diff(steps) > 1))
    return events


def _jsonable(x: Any) -> Any:
    if isinstance(x, dict):
        return {k: _jsonable(v) for k, v in x.items()}
    if isinstance(x, np.ndarray):
        return [_jsonable(v) for v in x.tolist()]
    if isinstance(x, list):
        return [_jsonable(v) for v in x]
    if isinstance(x, float | np.floating):
        return None if not np.isfinite(x) else float(x)
    if isinstance(x, np.integer | np.bool_):
        return x.item()
    return x


def episode_metrics(traj: Trajectory, *, arrival: str | None = None) -> dict[str, Any]:
    """The metrics.json content of one episode (JSON-ready: NaN becomes null)."""
    per = agent_metrics(traj, arrival=arrival)
    rr = traj.robot_robot_contacts()
    wall = traj.robot_wall_contacts()
    n = traj.n_agents
    # the closest approach of two agents in the scene (per_agent min_distance, least of all):
    # an agent that has left it (``leave``) no longer collides and is not counted
    near = per["min_distance"]
    min_pair = float(np.nanmin(near)) if np.isfinite(near).any() else float("nan")
    return _jsonable(
        {
            "arena": traj.arena,
            "n_agents": n,
            "policies": traj.policies,
            "robots": traj.robots,
            "seed": traj.seed,
            "steps": traj.n_steps,
            "dt": traj.dt,
            "all_arrived": bool(per["arrived"].all()),
            "timeouts": int((~per["arrived"]).sum()),
            "time_to_destination": per["ttd"],
            "collisions": {
                "robot_robot_events": contact_events(rr),
                "robot_robot_steps": int(len(rr)),
                "robot_wall_events": contact_events(wall),
                "robot_wall_steps": int(len(wall)),
                "max_penetration": float(traj.contacts[:, 3].max()) if len(traj.contacts) else 0.0,
            },
            "min_pairwise_distance": min_pair,
            "left_arena_step": left_arena_steps(traj),
            "per_agent": {k: v for k, v in per.items()},
        }
    )

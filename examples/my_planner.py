"""A complete user planner: an artificial potential field, as a scn-mujoco plug-in.

Each agent it drives is pulled towards its goal and pushed away from the other agents in the
scene (arrived agents that left it excepted) and from the arena's walls; the resulting
direction is driven at up to ``speed`` through the robot's velocity controller, slowing down
inside the last control step so as not to overshoot the goal.

Use it from the command line (from the repository root; the current folder is importable)::

    scn-mujoco run --policy examples.my_planner:make,sf,sf,sf --out /tmp/apf

or from Python::

    from scn_mujoco import RunConfig, run_episode
    traj = run_episode(RunConfig(policies=("examples.my_planner:make", "sf", "sf", "sf")))

Options (``RunConfig(options={"examples.my_planner:make": {"speed": 1.0}})``): ``speed``
[m/s], ``agent_range`` and ``wall_range`` [m] (influence distances), ``agent_gain`` and
``wall_gain`` (repulsion weights relative to the unit pull towards the goal).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from scn_mujoco import Observation, PlanarVelocity, ScnError


@dataclasses.dataclass(frozen=True)
class PotentialFieldParams:
    """Gains and ranges of the field (SI units)."""

    speed: float = 1.2  # cruise speed [m/s]
    agent_range: float = 1.5  # other agents repel inside this centre distance [m]
    agent_gain: float = 1.2
    wall_range: float = 0.6  # walls repel inside this clearance [m]
    wall_gain: float = 0.8


class PotentialField:
    """Goal attraction plus agent and wall repulsion, as planar velocity commands.

    Args:
        arena: the scenario's arena (its ``wall_distance`` gives clearances and normals).
        radii: footprint radius of every agent, shape (n,) [m].
        params: gains and ranges.
    """

    name = "potential_field"

    def __init__(self, arena: Any, radii: np.ndarray, params: PotentialFieldParams) -> None:
        self.arena = arena
        self.radii = np.asarray(radii, dtype=float)
        self.params = params

    def direction(self, obs: Observation, agent: int) -> np.ndarray:
        """Unit-free field at agent ``agent``'s position, shape (2,)."""
        p = self.params
        pos = obs.positions[agent]
        to_goal = obs.goals[agent] - pos
        field = to_goal / max(float(np.linalg.norm(to_goal)), 1e-9)
        # Other agents still in the scene: push apart, stronger as the gap closes.
        others = np.flatnonzero(~obs.absent & (np.arange(len(obs.positions)) != agent))
        if len(others):
            away = pos - obs.positions[others]
            dist = np.linalg.norm(away, axis=1)
            gap = np.maximum(dist - self.radii[agent] - self.radii[others], 0.05)
            near = dist < p.agent_range
            weight = p.agent_gain * (1.0 / gap - 1.0 / p.agent_range) * near
            field = field + (weight[:, None] * away / np.maximum(dist, 1e-9)[:, None]).sum(0)
        # Walls: push along each wall's inward normal inside wall_range of clearance.
        d, normal = self.arena.wall_distance(pos[None])
        clearance = np.maximum(d[0] - self.radii[agent], 0.05)
        weight = p.wall_gain * np.maximum(1.0 / clearance - 1.0 / p.wall_range, 0.0)
        return field + (weight[:, None] * normal[0]).sum(0)

    def act(self, obs: Observation, agents: np.ndarray) -> PlanarVelocity:
        out = np.zeros((len(agents), 3))
        for j, a in enumerate(agents):
            f = self.direction(obs, int(a))
            norm = float(np.linalg.norm(f))
            dist = float(np.linalg.norm(obs.goals[a] - obs.positions[a]))
            speed = min(self.params.speed, dist / obs.dt)
            if norm > 1e-9:
                out[j, :2] = f / norm * speed
        return PlanarVelocity(out)


def make(scenario: Any, agents: np.ndarray, robots: Sequence[Any],
         options: Mapping[str, Any]) -> PotentialField:
    """The plug-in factory: ``factory(scenario, agents, robots, options) -> Policy``."""
    known = {f.name for f in dataclasses.fields(PotentialFieldParams)}
    given = {k: float(v) for k, v in options.items() if k != "dt"}
    unknown = set(given) - known
    if unknown:
        raise ScnError(f"unknown option(s) for the potential field: {', '.join(sorted(unknown))};"
                       f" known: {', '.join(sorted(known))}")
    radii = np.array([r.footprint_radius for r in robots])
    return PotentialField(scenario.arena, radii, PotentialFieldParams(**given))

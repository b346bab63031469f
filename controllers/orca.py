"""ORCA crowds: optimal reciprocal collision avoidance (van den Berg et al., ISRR 2011).

The velocities come from RVO2, the reference ORCA library, through its maintained Python
bindings ``pyrvo`` (manylinux wheels, no compiler needed). One :class:`ORCA` instance drives
all of its agents: every control step it mirrors the scene into an ``RVOSimulator``
(positions and measured velocities of every agent in the scene; under the ``leave`` arrival
rule arrived agents have left it, as with social force), sets its own agents' preferred
velocities towards their goals, and reads back the ORCA velocities, which the simulator hands
to each robot's velocity controller (mink IK -> actuators). The physical robots therefore only
approximately follow the ORCA velocities; ``radius_margin`` pads the footprints for that
tracking error.

Agents of the scene that ORCA does not drive (social force, SCN, the robot under test in the
gymnasium environment) are mirrored too, with their current velocity as preferred velocity, so
ORCA's agents avoid them; ORCA assumes they take half of every avoidance manoeuvre, which
non-ORCA agents need not do.

The arena's walls are ORCA obstacles: the inner surface of the walls as a bounding polygon
(listed clockwise, RVO2's convention for a "negative" obstacle that encloses the agents), see
:func:`wall_polygon`.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np

from scn_mujoco.arenas import ATRIUM_SEGMENTS, Arena, Atrium, Hallway
from scn_mujoco.constants import ACTION_SPEED
from scn_mujoco.controllers.base import Observation, PlanarVelocity
from scn_mujoco.errors import ConfigError, SimulationError


@dataclasses.dataclass(frozen=True)
class ORCAParams:
    """ORCA parameters (RVO2's agent defaults), SI units. Chosen here, not from the paper.

    Attributes:
        neighbor_dist: how far other agents are taken into account [m].
        max_neighbors: how many of the nearest other agents are taken into account.
        time_horizon: velocities are collision-free with other agents for this long [s].
        time_horizon_obst: velocities are collision-free with the walls for this long [s].
        max_speed: speed cap [m/s] (the SCN planner's action speed by default).
        radius_margin: added to every footprint radius [m] (the tracking error of the robots).
    """

    neighbor_dist: float = 5.0
    max_neighbors: int = 10
    time_horizon: float = 2.0
    time_horizon_obst: float = 0.6
    max_speed: float = ACTION_SPEED
    radius_margin: float = 0.05

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            value = getattr(self, f.name)
            if not np.isfinite(value) or value < 0 or (value == 0 and f.name != "radius_margin"):
                raise ConfigError(f"ORCA parameter {f.name} must be positive, got {value}")


def wall_polygon(arena: Arena) -> np.ndarray:
    """The inner surface of the arena's walls as a closed polygon, clockwise, shape (k, 2) [m].

    The atrium's wall is ``ATRIUM_SEGMENTS`` boxes whose inner faces lie ``radius`` from the
    centre, i.e. a regular polygon with apothem ``radius``; the hallway's is its rectangle.
    """
    if isinstance(arena, Atrium):
        k = ATRIUM_SEGMENTS
        # Face j is centred at angle 2 pi j / k; its corners at the odd multiples of pi / k.
        angles = -(2 * np.arange(k) + 1) * np.pi / k  # decreasing angle: clockwise
        r = arena.radius / np.cos(np.pi / k)
        return r * np.stack([np.cos(angles), np.sin(angles)], axis=1)
    if isinstance(arena, Hallway):
        hx, hy = arena.length / 2, arena.width / 2
        return np.array([[-hx, -hy], [-hx, hy], [hx, hy], [hx, -hy]])
    raise ConfigError(f"ORCA has no wall polygon for the arena {arena.name!r}")


class ORCA:
    """ORCA velocities for a group of agents (one call per control step for all of them).

    Args:
        arena: the workspace (its walls are ORCA obstacles).
        params: ORCA parameters, shared by the group.
    """

    name = "orca"

    def __init__(self, arena: Arena, params: ORCAParams = ORCAParams()) -> None:
        _require_pyrvo()
        self.arena = arena
        self.params = params
        self._polygon = [tuple(map(float, p)) for p in wall_polygon(arena)]
        self._sim = None
        self._key: tuple[int, float] | None = None

    def _simulator(self, n: int, dt: float):  # -> pyrvo.RVOSimulator
        """The RVO2 simulator with the walls and one agent per scene agent (built once).

        RVO2's ``clearAgents`` leaves its k-d tree pointing at the deleted agents, so agents are
        never removed: absent ones are parked far outside the arena instead.
        """
        if self._key != (n, dt):
            import pyrvo

            sim = pyrvo.RVOSimulator()
            sim.set_time_step(float(dt))
            sim.add_obstacle(self._polygon)
            sim.process_obstacles()
            p = self.params
            for a in range(n):
                sim.add_agent(_parking(a), p.neighbor_dist, p.max_neighbors, p.time_horizon,
                              p.time_horizon_obst, 0.0, p.max_speed, (0.0, 0.0))
            self._sim, self._key = sim, (n, dt)
        return self._sim

    def preferred_velocities(self, obs: Observation, agents: np.ndarray) -> np.ndarray:
        """Straight to the goal at ``max_speed``, slowing inside the last control step; (m, 2)."""
        delta = obs.goals[agents] - obs.positions[agents]
        dist = np.linalg.norm(delta, axis=1, keepdims=True)
        speed = np.minimum(self.params.max_speed, dist / obs.dt)
        return np.where(dist > 1e-9, delta / np.maximum(dist, 1e-9) * speed, 0.0)

    def velocities(self, obs: Observation, agents: np.ndarray) -> np.ndarray:
        """ORCA velocities of ``agents`` (indices, shape (m,)), shape (m, 2) [m/s]."""
        agents = np.asarray(agents, dtype=int)
        pos = np.asarray(obs.positions, float)
        vel = np.asarray(obs.velocities, float)
        n = pos.shape[0]
        if not (np.isfinite(pos).all() and np.isfinite(vel).all()):
            raise SimulationError(f"ORCA got a non-finite state at control step {obs.step}")
        p = self.params
        sim = self._simulator(n, float(obs.dt))
        own = np.zeros(n, bool)
        own[agents] = True
        present = own | ~np.asarray(obs.absent, bool)
        pref = vel.copy()
        pref[agents] = self.preferred_velocities(obs, agents)
        for a in range(n):
            if not present[a]:  # left the scene: out of everyone's view, far outside the arena
                sim.set_agent_position(a, _parking(a))
                sim.set_agent_velocity(a, (0.0, 0.0))
                sim.set_agent_pref_velocity(a, (0.0, 0.0))
                sim.set_agent_radius(a, 0.0)
                continue
            sim.set_agent_position(a, (float(pos[a, 0]), float(pos[a, 1])))
            sim.set_agent_velocity(a, (float(vel[a, 0]), float(vel[a, 1])))
            sim.set_agent_pref_velocity(a, (float(pref[a, 0]), float(pref[a, 1])))
            sim.set_agent_radius(a, float(obs.radii[a]) + p.radius_margin)
            # Others get a speed cap that never binds: ORCA only predicts them.
            vmax = p.max_speed if own[a] else max(p.max_speed, 2.0 * float(np.hypot(*vel[a])))
            sim.set_agent_max_speed(a, vmax)
        sim.do_step()
        out = np.empty((len(agents), 2))
        for j, a in enumerate(agents):
            v = sim.get_agent_velocity(int(a))
            out[j] = (v.x, v.y)
        if not np.isfinite(out).all():
            raise SimulationError(f"ORCA returned a non-finite velocity at control step {obs.step}")
        return out

    def act(self, obs: Observation, agents: np.ndarray) -> PlanarVelocity:
        v = self.velocities(obs, agents)
        return PlanarVelocity(np.concatenate([v, np.zeros((len(v), 1))], axis=1))


def _require_pyrvo() -> None:
    try:
        import pyrvo  # noqa: F401
    except ImportError as exc:
        raise ConfigError(
            f"the orca policy needs pyrvo ({exc}); install it with: pip install pyrvo==0.4.3"
            " (wheels exist for Linux x86_64, macOS and Windows)"
        ) from None


def _parking(agent: int) -> tuple[float, float]:
    """Where an absent agent waits: far outside every arena, 10 m from the next one [m]."""
    return (1.0e4 + 10.0 * agent, 1.0e4)


def make_policy(scenario: Any, agents: np.ndarray, robots: Any, options: dict) -> ORCA:
    """Registry factory: one ORCA instance for all ORCA agents of the scene.

    Options: any :class:`ORCAParams` field (e.g. ``{"time_horizon": 3.0}``); ``dt`` is ignored
    (the control step comes with every observation).
    """
    opts = {k: v for k, v in dict(options).items() if k != "dt"}
    known = {f.name for f in dataclasses.fields(ORCAParams)}
    unknown = sorted(set(opts) - known)
    if unknown:
        raise ConfigError(f"unknown option(s) for policy orca: {', '.join(unknown)}; known:"
                          f" {', '.join(sorted(known))}")
    try:
        params = ORCAParams(**{k: type(getattr(ORCAParams(), k))(v) for k, v in opts.items()})
    except (TypeError, ValueError) as exc:
        raise ConfigError(f"bad option for policy orca: {exc}") from None
    return ORCA(scenario.arena, params)

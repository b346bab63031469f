"""The SCN planner: Algorithm 1 of the paper (section VI), as a policy emitting planar velocities.

Every control step, for its one agent i:

1. **UpdateContext**: the last T_p positions of all agents, in agent i's frame F_i (agent i
   first, then the others in increasing index).
2. **CollisionChecking**: the 31 candidate actions (straight segments of 3 waypoints at 1.2 m/s
   and dt = 0.2 s, headings 6 degrees apart over [-pi/2, pi/2] around the direction to the goal,
   generated once) are checked with MuJoCo: the robot's own collision geoms at every waypoint
   against the walls and the other agents' constant-velocity predictions
   (:class:`~scn_mujoco.controllers.collision.PathCollisionChecker`).
3. **GetTopologies**: every braid word of length <= K (the permutohedron walk,
   :func:`scn_mujoco.topology.topologies`), enumerated once.
4. **ScoreTopologies**: the learned P(tau | M_T^i, a) for all collision-free actions in one
   batched model call.
5. **MinimizeUtilityCost**: C(a) = lambda E(a) + (1 - lambda) H(a), lambda = 0.6 by default.
   H is the entropy [nats] of the predicted topology distribution; E is, as in the paper, the
   Euclidean distance [m] from the action's last waypoint to the goal (``efficiency="metres"``,
   the default). ``efficiency="action_lengths"`` divides E by the action's length L = 0.72 m
   (an earlier choice of this project, which makes the effective lambda 0.68); it is kept
   only as an ablation.

The chosen action's first segment is executed as a velocity (vx, vy, 0) through the robot's
velocity controller, slowed inside the last step so as not to overshoot the goal. The first 5
steps run social force to gather context, as in the paper.

Fallback when every action collides: the action whose first collision comes latest is taken
(collision-free for the most waypoints); if every action collides already at its first waypoint,
the robot stops (zero velocity) and lets the social-force agents go around it.
"""

from __future__ import annotations

import functools
import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from scn_mujoco.arenas import Arena
from scn_mujoco.constants import (
    ACTION_SPEED,
    ACTION_STEPS,
    DT,
    LAMBDA,
    N_ACTIONS,
    SF_WARMUP_STEPS,
    T_P,
)
from scn_mujoco.controllers.base import Observation, PlanarVelocity
from scn_mujoco.controllers.collision import PathCollisionChecker
from scn_mujoco.controllers.social_force import SocialForce
from scn_mujoco.errors import CheckpointError, ConfigError
from scn_mujoco.robots import RobotSpec
from scn_mujoco.scenarios import Scenario
from scn_mujoco.topology import to_agent_frame, topologies


def action_offsets(n_actions: int = N_ACTIONS, steps: int = ACTION_STEPS,
                   speed: float = ACTION_SPEED, dt: float = DT) -> tuple[np.ndarray, np.ndarray]:
    """The action set in the goal-aligned frame: headings (A,) [rad] and waypoints (A, W, 2) [m].

    Heading 0 points at the goal; waypoint j is (j + 1) * speed * dt along the heading.
    """
    headings = np.linspace(-np.pi / 2, np.pi / 2, n_actions)
    dist = speed * dt * np.arange(1, steps + 1)
    way = np.stack([np.cos(headings)[:, None] * dist, np.sin(headings)[:, None] * dist], axis=-1)
    return headings, way


@functools.lru_cache(maxsize=8)
def _collision_checker(arena: Arena, robot: RobotSpec, n_actions: int, n_waypoints: int,
                       radii: tuple[float, ...]) -> PathCollisionChecker:
    """Probe models are composed once per (arena, robot, action set, other agents' radii)."""
    return PathCollisionChecker(arena, robot, n_actions, n_waypoints, np.array(radii))


#: Units of the efficiency term E: the paper's metres, or action lengths (ablation only).
EFFICIENCY_UNITS = ("metres", "action_lengths")


def utility_cost(E: np.ndarray, H: np.ndarray, lam: float, scale: float = 1.0) -> np.ndarray:
    """C(a) = lam E(a) / scale + (1 - lam) H(a).

    Args:
        E: (A,) distances [m] from each action's end to the goal.
        H: (A,) entropies [nats].
        lam: lambda in [0, 1].
        scale: unit of E [m]: 1 (the paper's metres) or the action length (ablation).
    """
    return lam * E / scale + (1.0 - lam) * H


class SCNPlanner:
    """Socially competent navigation for one agent.

    Args:
        agent: index of the planning agent in the scene.
        scenario: the scene (arena, starts, goals, social-force parameters for the warm-up).
        robots: every agent's robot model (the planner's own footprint and the others' radii).
        model: a trained action-conditioned topology predictor for n agents.
        lam: lambda of the utility cost, in [0, 1].
        efficiency: unit of E, ``"metres"`` (the paper's, default) or ``"action_lengths"``
            (E divided by the action length; ablation only).
        warmup: steps of social force before planning.
        dt: control step [s] (the world's; the action set's waypoints are dt apart).
    """

    name = "scn"

    def __init__(self, agent: int, scenario: Scenario, robots: Sequence[RobotSpec], model: Any,
                 *, lam: float = LAMBDA, efficiency: str = "metres",
                 warmup: int = SF_WARMUP_STEPS, dt: float = DT) -> None:
        n = scenario.n_agents
        if model.config.n != n or not model.config.with_action:
            raise CheckpointError(
                f"the SCN planner needs an action-conditioned model for n={n} agents, got one"
                f" for n={model.config.n} (with_action={model.config.with_action})"
            )
        if not 0.0 <= lam <= 1.0:
            raise ConfigError(f"lambda must lie in [0, 1], got {lam}")
        if efficiency not in EFFICIENCY_UNITS:
            raise ConfigError(f"unknown efficiency unit {efficiency!r}; choose one of:"
                              f" {', '.join(EFFICIENCY_UNITS)}")
        self.agent = agent
        self.n = n
        self.model = model
        self.lam = lam
        self.warmup = max(warmup, T_P - 1)
        self.start = scenario.starts[agent]
        self.goal = scenario.goals[agent]
        self.order = np.array([agent] + [j for j in range(n) if j != agent])
        self.dt = float(dt)
        self.headings, self.offsets = action_offsets(dt=self.dt)
        self.length = float(np.linalg.norm(self.offsets[0, -1]))
        self.efficiency = efficiency
        self.e_scale = self.length if efficiency == "action_lengths" else 1.0
        # a tuple: the scorer reads an unchanged word list only once
        self.topologies = tuple(topologies(n, model.config.K))
        others = self.order[1:]
        self.checker = _collision_checker(
            scenario.arena, robots[agent], len(self.headings), self.offsets.shape[1],
            tuple(float(robots[j].footprint_radius) for j in others),
        )
        self.social_force = SocialForce(scenario.arena, list(scenario.sf_params))
        self.last_info: dict[str, Any] | None = None

    @classmethod
    def for_scenario(cls, scenario: Scenario, agent: int, robots: Sequence[RobotSpec], *,
                     checkpoint: str | Path | None = None, **options: Any) -> SCNPlanner:
        """A planner with the shipped (or given) checkpoint for the scenario's agent count.

        ``options`` are the constructor's keyword options (``lam``, ``warmup``, ``dt``).
        """
        from scn_mujoco.training.checkpoint import default_checkpoint_path

        path = checkpoint or default_checkpoint_path(scenario.n_agents, with_action=True)
        if checkpoint is None and not Path(path).exists():
            raise CheckpointError(
                f"no shipped SCN model for {scenario.n_agents} agents ({path}); train one with"
                " `scn-mujoco train` and pass --checkpoint"
            )
        try:
            st = os.stat(path)
            stamp = (st.st_mtime_ns, st.st_size)
        except OSError:
            stamp = (0, 0)  # load_checkpoint names the missing file
        model = _load_model(str(path), scenario.n_agents, stamp)
        return cls(agent, scenario, robots, model, **options)

    # -- Algorithm 1 -----------------------------------------------------------------------
    def candidate_paths(self, position: np.ndarray) -> np.ndarray:
        """The action set around the direction to the goal, world frame (A, W, 2)."""
        to_goal = self.goal - position
        theta = np.arctan2(to_goal[1], to_goal[0])
        c, s = np.cos(theta), np.sin(theta)
        rot = np.array([[c, -s], [s, c]])
        return position + self.offsets @ rot.T

    def context(self, history: np.ndarray) -> np.ndarray:
        """UpdateContext: (T_p, n, 2) positions in F_i, planning agent first."""
        window = history[-T_P:][:, self.order]
        return to_agent_frame(window, self.start, self.goal)

    def model_inputs(self, context: np.ndarray, paths: np.ndarray) -> np.ndarray:
        """The model's inputs (A', T_p + T_f, 2n+1) for paths (A', T_f, 2) and one context."""
        from scn_mujoco.training.features import build_inputs

        local = to_agent_frame(paths, self.start, self.goal)
        ctx = np.broadcast_to(context, (len(paths), *context.shape))
        return build_inputs(ctx, local)

    def score(self, context: np.ndarray, paths: np.ndarray) -> np.ndarray:
        """ScoreTopologies: (A', W) probabilities of every topology for each path (A', T_f, 2)."""
        return self.model.topology_distribution(self.model_inputs(context, paths),
                                                self.topologies)

    def collisions(self, obs: Observation, paths: np.ndarray) -> np.ndarray:
        """CollisionChecking: (A, W) bool hits of the paths against walls and the other agents'
        constant-velocity predictions (agents that left the scene ignored)."""
        others = self.order[1:]
        steps = np.arange(1, paths.shape[1] + 1)[None, :, None] * obs.dt
        predicted = obs.positions[others, None, :] + obs.velocities[others, None, :] * steps
        predicted[obs.absent[others]] = np.nan
        return self.checker.check(paths, predicted)

    def act(self, obs: Observation, agents: np.ndarray) -> PlanarVelocity:
        i = self.agent
        if len(agents) != 1 or agents[0] != i:
            raise ConfigError(f"the SCN planner of agent {i} was asked to command {agents}")
        if obs.step < self.warmup:
            v = self.social_force.velocity_targets(obs, agents)
            self.last_info = None
            return PlanarVelocity(np.concatenate([v, [[0.0]]], axis=1))
        pos = obs.positions[i]
        paths = self.candidate_paths(pos)
        hits = self.collisions(obs, paths)
        free = ~hits.any(axis=1)
        A = len(paths)
        E = np.linalg.norm(paths[:, -1] - self.goal, axis=1)
        H = np.full(A, np.nan)
        cost = np.full(A, np.nan)
        if free.any():
            probs = self.score(self.context(obs.history), paths[free])
            H[free] = -(probs * np.log(np.maximum(probs, 1e-12))).sum(axis=1)  # probs <= 1
            cost[free] = utility_cost(E[free], H[free], self.lam, self.e_scale)
            candidates = np.flatnonzero(free)
            best = int(candidates[np.argmin(cost[candidates])])  # the first of equal minima
            direction = paths[best, 0] - pos
        else:
            first_hit = np.argmax(hits, axis=1)  # index of the first colliding waypoint
            best = int(np.argmax(first_hit))
            direction = paths[best, 0] - pos if first_hit[best] > 0 else np.zeros(2)
        norm = np.linalg.norm(direction)
        dist = np.linalg.norm(self.goal - pos)
        speed = min(ACTION_SPEED, dist / obs.dt)
        v = direction / norm * speed if norm > 1e-9 else np.zeros(2)
        self.last_info = {
            "chosen_action": best,
            "chosen_heading": float(self.headings[best]),
            "cost": cost,
            "cost_E": E,
            "cost_H": H,
            "entropy": float(H[best]) if free.any() else np.nan,
            "collision_free": free.astype(float),
            "candidate_paths": paths,
            "fallback": float(not free.any()),
        }
        return PlanarVelocity(np.array([[v[0], v[1], 0.0]]))


@functools.lru_cache(maxsize=8)
def _load_model(path: str, n: int, stamp: tuple[int, int]) -> Any:
    """A checkpoint's model, loaded and verified once per process and file version ``stamp``
    (mtime, size); planners share it (it is only evaluated)."""
    from scn_mujoco.training.checkpoint import load_checkpoint

    model, _ = load_checkpoint(path, expect_n=n, expect_action=True)
    return model


#: Options of the SCN planner's registry factory (keyword arguments of :class:`SCNPlanner`).
SCN_OPTIONS = ("lam", "efficiency", "warmup")


def make_policy(scenario: Scenario, agents: np.ndarray, robots: Sequence[RobotSpec],
                options: dict[str, Any]) -> SCNPlanner:
    """Registry factory: the SCN planner of one agent (options ``lam``, ``efficiency``,
    ``warmup``; ``dt`` and ``checkpoint`` from the run)."""
    opts = dict(options)
    checkpoint = opts.pop("checkpoint", None)
    dt = opts.pop("dt", DT)
    unknown = set(opts) - set(SCN_OPTIONS)
    if unknown:
        raise ConfigError(f"unknown option(s) for policy scn: {', '.join(sorted(unknown))};"
                          f" known: {', '.join(SCN_OPTIONS)}")
    if len(agents) != 1:
        raise ConfigError(f"an SCN planner drives one agent, asked for {len(agents)}")
    return SCNPlanner.for_scenario(scenario, int(agents[0]), robots, checkpoint=checkpoint,
                                   dt=dt, **opts)

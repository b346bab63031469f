"""build_episode: the one assembly of a run, from a RunConfig to a steppable Episode.

Every entry point (``run``, ``demo``, ``bench``, the study runner, the environments) builds its
run here: arena -> scenario (from the seed) -> robots -> world -> policies (registry) ->
:class:`~scn_mujoco.sim.Simulator`. Everything that can be refused (names, robot files,
checkpoints, options) is refused here, before any simulation.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from functools import lru_cache

import numpy as np

from scn_mujoco.arenas import Arena, make_arena
from scn_mujoco.config import RunConfig
from scn_mujoco.constants import ACTION_SPEED
from scn_mujoco.controllers.base import Command, Observation, Policy
from scn_mujoco.policies import agent_colours, make_policies, parse_policies, policy_role
from scn_mujoco.robots import RobotSpec, check_fits, load_robot
from scn_mujoco.robots import speed_note as robot_speed_note
from scn_mujoco.scenarios import MIN_SEPARATION, Scenario, scenario_from_seed
from scn_mujoco.sim import Simulator, StepResult, world_for
from scn_mujoco.trajectory import Trajectory
from scn_mujoco.world import World


@lru_cache(maxsize=16)
def _robot(name: str) -> RobotSpec:
    return load_robot(name)


def resolve_robots(config: RunConfig, names: list[str] | tuple[str, ...]) -> list[RobotSpec]:
    """One robot per agent: ``config.robots``, else the planner robot for planner policies and
    the crowd robot for crowd policies (see :class:`~scn_mujoco.config.RunConfig`)."""
    if config.robots is not None:
        return [_robot(r) for r in config.robots]
    roles = [policy_role(n) for n in names]
    planner = _robot(config.robot)
    if config.crowd_robot is not None:
        crowd = _robot(config.crowd_robot)
    elif all(r == "crowd" for r in roles):
        crowd = planner
    else:
        crowd = _robot("disc")
    return [crowd if r == "crowd" else planner for r in roles]


def make_scenario(config: RunConfig, arena: Arena | None = None) -> Scenario:
    """The scenario the config's seed determines (with the config's goal radius)."""
    arena = arena if arena is not None else make_arena(config.arena, **config.arena_sizes)
    scenario = scenario_from_seed(arena, config.n_agents, config.seed,
                                  variation=config.variation)
    if scenario.goal_radius != config.goal_radius:
        scenario = dataclasses.replace(scenario, goal_radius=config.goal_radius)
    return scenario


@dataclasses.dataclass
class Episode:
    """An assembled run: use :meth:`run`, or :meth:`reset` / :meth:`step` for control.

    Attributes:
        config: what was asked for.
        scenario: starts, goals, social-force parameters, seed.
        robots: one RobotSpec per agent.
        names: policy name per agent (registry names or import paths).
        world: the compiled scene.
        policies: one policy object per agent (shared instances repeat).
        simulator: the loop.
        seed_globals: whether building the policies seeds the global random generators from
            the scenario's seed where a plug-in takes part (:func:`~scn_mujoco.policies.
            seed_global_random`).
    """

    config: RunConfig
    scenario: Scenario
    robots: list[RobotSpec]
    names: list[str]
    world: World
    policies: list[Policy]
    simulator: Simulator
    seed_globals: bool = True

    @property
    def n_agents(self) -> int:
        return self.scenario.n_agents

    @property
    def done(self) -> bool:
        """Every agent has arrived."""
        return self.simulator.done

    @property
    def truncated(self) -> bool:
        """The time limit was reached first."""
        return self.simulator.truncated

    @property
    def step_index(self) -> int:
        """Control steps taken since the reset."""
        return self.simulator.k

    @property
    def arrived(self) -> np.ndarray:
        """Whether each agent has arrived, shape (n,)."""
        return self.simulator.arrived

    def reset(self, seed: int | None = None) -> Observation:
        """Restart with fresh policies (planner state cleared); returns the first observation.

        Args:
            seed: a new scenario seed: the scenario ``config.replace(seed=seed)`` determines,
                on the same compiled world (no recompilation). None: the same scenario again.
        """
        if seed is not None and seed != self.config.seed:
            self.config = self.config.replace(seed=seed)
            self.scenario = make_scenario(self.config, self.scenario.arena)
        self.policies = make_policies(self.names, self.scenario, self.robots,
                                      checkpoint=self.config.checkpoint,
                                      options=self.config.options, dt=self.config.dt,
                                      seed_globals=self.seed_globals)
        self.simulator = _simulator(self.config, self.world, self.policies, self.scenario,
                                    self.names)
        return self.simulator.reset()

    def observation(self) -> Observation:
        """The scene at the current step."""
        return self.simulator.observation()

    def step(self, overrides: Mapping[int, Command] | None = None) -> StepResult:
        """One control step; ``overrides`` replace the policy command of the given agents."""
        return self.simulator.step(overrides)

    def trajectory(self) -> Trajectory:
        """The record so far."""
        return self.simulator.trajectory()

    def run(self) -> Trajectory:
        """The whole episode from its start (policies rebuilt if it ran or stepped before)."""
        if self.simulator.started:
            self.reset()
        return self.simulator.run()


def _simulator(config: RunConfig, world: World, policies: list[Policy], scenario: Scenario,
               names: list[str]) -> Simulator:
    return Simulator(world, policies, scenario, max_steps=config.steps, arrival=config.arrival,
                     policy_names=[p.name for p in policies], policy_labels=names)


def build_episode(config: RunConfig, *, scenario: Scenario | None = None,
                  reuse_world: bool = False, seed_globals: bool = True) -> Episode:
    """Assemble the run ``config`` describes.

    Args:
        config: the run.
        scenario: use this scenario instead of the one ``config.seed`` determines (e.g. the
            study's reduced scene); ``config.n_agents`` must match it.
        reuse_world: take the compiled world from the process-wide cache (one live episode per
            arena and robots at a time; for loops over many episodes), instead of compiling a
            private one.
        seed_globals: where a plug-in policy takes part, seed ``random``, ``numpy.random``
            and ``torch`` from the scenario's seed before its factory runs (and at every
            :meth:`Episode.reset`), so a plug-in drawing from them gives the same results on
            every run and worker count; the environments pass False.

    Raises:
        ConfigError, ScenarioError, RobotContractError, CheckpointError: the config cannot run
            (nothing has been simulated).
    """
    names = parse_policies(config.policies, config.n_agents)
    arena = make_arena(config.arena, **config.arena_sizes)
    if scenario is None:
        scenario = make_scenario(config, arena)
    elif scenario.n_agents != config.n_agents:
        from scn_mujoco.errors import ConfigError

        raise ConfigError(f"a scenario of {scenario.n_agents} agents given for a config of"
                          f" {config.n_agents}")
    robots = resolve_robots(config, names)
    for robot in {r.path: r for r in robots}.values():  # copies must start apart and pass
        check_fits(robot, arena, MIN_SEPARATION)
    colours = agent_colours(names)
    if reuse_world:
        world = world_for(scenario, robots, colours=colours, dt=config.dt,
                          physics_timestep=config.physics_timestep)
    else:
        world = World(scenario.arena, robots, scenario.starts, scenario.goals, colours=colours,
                      dt=config.dt, physics_timestep=config.physics_timestep,
                      goal_radius=scenario.goal_radius)
    policies = make_policies(names, scenario, robots, checkpoint=config.checkpoint,
                             options=config.options, dt=config.dt, seed_globals=seed_globals)
    sim = _simulator(config, world, policies, scenario, names)
    return Episode(config, scenario, robots, names, world, policies, sim, seed_globals)


def speed_note(episode: Episode) -> str | None:
    """:func:`scn_mujoco.robots.speed_note` for ``episode``: a social-force agent asks for its
    desired speed (capped at its v_max), every other policy for the planners' 1.2 m/s."""
    wanted = [p.desired_speed if name == "sf" else ACTION_SPEED
              for name, p in zip(episode.names, episode.scenario.sf_params, strict=True)]
    return robot_speed_note(episode.robots, wanted)


def run_episode(config: RunConfig, *, scenario: Scenario | None = None) -> Trajectory:
    """Build and run one episode; returns its trajectory."""
    return build_episode(config, scenario=scenario).run()

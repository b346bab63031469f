"""The gymnasium environment: one robot under test (agent 0) among a crowd, on MuJoCo physics.

``CrowdNavEnv`` wraps an :class:`~scn_mujoco.episode.Episode` built by
:func:`~scn_mujoco.episode.build_episode` from a :class:`~scn_mujoco.config.RunConfig`: agent 0
is the learning robot (any contract robot, ``robot=``), agents 1 .. n-1 the crowd (``sf``,
``orca``, ``scn``, ``straight`` or a plug-in, one name for all or one per crowd agent).

* **Action**: ``Box(-1, 1, (2,))``, the robot's planar velocity in its frame F_0 (see
  :mod:`scn_mujoco.envs.observe`) in units of ``max_speed``: the command is ``max_speed *
  action`` [m/s], scaled down to ``max_speed`` when faster, tracked by the robot's velocity
  controller (mink IK -> actuators), heading held.
* **Observation**: the ``Dict`` of :mod:`scn_mujoco.envs.observe` (own position, velocity and
  goal in F_0; the others' relative positions and velocities with a mask; optionally the braid
  word so far and the evaluation model's topology entropy).
* **Reward**: :mod:`scn_mujoco.envs.reward` (progress, contacts, arrival, time, entropy).
* **Episode end**: ``terminated`` when the robot reaches its goal region, ``truncated`` at the
  time limit (``max_steps`` control steps, default 300 = 60 s). The limit is the environment's
  own: the ids are registered without ``max_episode_steps`` (gymnasium strips it from the spec
  the environment sees, so it could not follow one), and a ``max_episode_steps`` longer than
  ``max_steps`` has no effect. Change the horizon with ``gymnasium.make(id, max_steps=K)``.
* ``reset(seed=s)`` determines the scenario: its seed is drawn from the environment's
  ``np_random`` (seeded by ``s``), or given directly with ``options={"scenario_seed": k}``.
* ``render_mode="rgb_array"``: frames of the scene so far through the offscreen renderer
  (:class:`scn_mujoco.render.Replay`, top camera).

The compiled world is the environment's own (two environments in one process never share one)
and is kept across resets; only the scenario's placement and the policies change.

Pickling or copying an environment (``pickle``, ``copy.deepcopy``, cloudpickle in SuperSuit's and
gymnasium's vector environments) gives a fresh one built with the same arguments
(:class:`gymnasium.utils.EzPickle`, as gymnasium's own MuJoCo environments): reset it before use.
The episode in progress is not carried over (its MuJoCo state and policies are rebuilt).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from typing import Any

import gymnasium
import numpy as np
from gymnasium import spaces
from gymnasium.utils import EzPickle

from scn_mujoco.config import RunConfig
from scn_mujoco.constants import ACTION_SPEED
from scn_mujoco.controllers.base import Observation, PlanarVelocity
from scn_mujoco.controllers.straight import StraightToGoal
from scn_mujoco.envs.features import BraidFeature, EntropyFeature
from scn_mujoco.envs.observe import AgentFrame, ObservationLayout, observe
from scn_mujoco.envs.reward import RewardConfig, step_reward, touched
from scn_mujoco.episode import Episode, build_episode, make_scenario
from scn_mujoco.errors import ConfigError
from scn_mujoco.scenarios import Variation
from scn_mujoco.sim import checked_command
from scn_mujoco.validation import split_names

#: The robot under test is agent 0.
_ROBOT = np.array([0])


class ResetNeeded(ConfigError, gymnasium.error.ResetNeeded):
    """A step without a live episode (before the first reset, or after it ended): both the
    project's ConfigError and gymnasium's ResetNeeded."""


def check_reward(reward: Any, entropy: bool) -> RewardConfig:
    """``reward`` after its checks: a RewardConfig whose entropy weight has the entropy
    observation to weigh (a weight without it was ignored)."""
    if not isinstance(reward, RewardConfig):
        raise ConfigError(f"reward must be a RewardConfig, got {type(reward).__name__}")
    if reward.entropy and not entropy:
        raise ConfigError(f"reward entropy weight {reward.entropy:g} needs the entropy"
                          " observation: pass entropy=True")
    return reward


class Learner(StraightToGoal):
    """A learning agent's nominal policy: its command is the action, so it only names the agent
    in recordings (``learner``, where ``straight`` mislabelled it) and gives it a velocity
    controller; asked only for an agent given no action, it drives straight at the goal."""

    name = "learner"


def learner_policy(scenario: Any, agents: np.ndarray, robots: Any, options: dict) -> Learner:
    """Factory of :class:`Learner` (the environments' ``LEARNER_POLICY``)."""
    return Learner()


#: Policy of every learning agent.
LEARNER_POLICY = "scn_mujoco.envs.crowd_env:learner_policy"
#: Largest scenario seed drawn on reset.
MAX_SCENARIO_SEED = 2**31 - 1
#: Largest scenario seed given by ``options={"scenario_seed": k}``: every seed ``run --seed``
#: and the studies use (a study's 63-bit scenario seeds were refused).
MAX_GIVEN_SCENARIO_SEED = 2**63 - 1


#: Longest ``braid_length`` an environment takes (its observation holds that many generators).
MAX_BRAID_LENGTH = 256


def _count(value: Any) -> bool:
    return isinstance(value, int | np.integer) and not isinstance(value, bool)


def check_env_args(arena: str, n_agents: Any, low: int, max_speed: Any, braid_length: Any,
                   render_size: Any) -> int:
    """The environments' own arguments, checked before anything is sized by them; returns
    ``n_agents`` as an int. ``low``: the fewest agents the environment takes.

    Raises:
        ConfigError, ScenarioError: an argument of the wrong type or out of range, an unknown
            arena, or more agents than its start curve holds.
    """
    from scn_mujoco.arenas import make_arena
    from scn_mujoco.scenarios import MIN_SEPARATION, capacity

    if not _count(n_agents) or n_agents < low:
        need = "the robot and a crowd: " if low == 2 else ""
        raise ConfigError(f"the environment needs {need}n_agents an integer >= {low}, got"
                          f" {n_agents!r}")
    room = capacity(make_arena(arena), MIN_SEPARATION)
    if n_agents > room:  # (before any per-agent tuple: 10**9 agents hung here)
        raise ConfigError(f"{int(n_agents)} agents do not fit in the {arena}: its start curve"
                          f" holds {room} at {MIN_SEPARATION:g} m apart")
    from scn_mujoco.controllers.velocity import VelocityLimits

    top = VelocityLimits().linear
    if isinstance(max_speed, bool) or not isinstance(max_speed, int | float | np.floating) \
            or not (np.isfinite(max_speed) and 0 < max_speed <= top):
        raise ConfigError(f"max_speed must be a number in (0, {top:g}] m/s (the velocity"
                          f" controller's limit per slide), got {max_speed!r}")
    if not _count(braid_length) or not 0 <= braid_length <= MAX_BRAID_LENGTH:
        raise ConfigError(f"braid_length must be an integer from 0 to {MAX_BRAID_LENGTH}, got"
                          f" {braid_length!r}")
    if not (isinstance(render_size, tuple | list) and len(render_size) == 2
            and all(_count(v) and 16 <= v <= 4096 for v in render_size)):
        raise ConfigError(f"render_size must be (width, height) in pixels, each 16..4096, got"
                          f" {render_size!r}")
    return int(n_agents)


def crowd_names(crowd: str | Sequence[str], n_crowd: int) -> tuple[str, ...]:
    """``"sf"`` or ``"sf,orca,scn"`` -> one policy name per crowd agent."""
    if not (isinstance(crowd, str) or (isinstance(crowd, Sequence)
                                       and all(isinstance(c, str) for c in crowd))):
        raise ConfigError(f"crowd must be a policy name, a comma-separated list or a sequence of"
                          f" names, got {crowd!r}"[:300])
    names = list(split_names(crowd, "the crowd", "sf,orca"))
    if not names:
        raise ConfigError("the crowd needs at least one policy name")
    if len(names) == 1:
        names = names * n_crowd
    if len(names) != n_crowd:
        raise ConfigError(f"{len(names)} crowd policies given for {n_crowd} crowd agents"
                          f" (give 1 or {n_crowd})")
    return tuple(names)


def checked_scenario_seed(value: Any) -> int:
    """``reset(options={"scenario_seed": s})``: s an integer in [0, MAX_GIVEN_SCENARIO_SEED]."""
    if isinstance(value, bool) or not isinstance(value, int | np.integer) \
            or not 0 <= int(value) <= MAX_GIVEN_SCENARIO_SEED:
        raise ConfigError(f"options['scenario_seed'] must be an integer in [0, 2**63), got"
                          f" {value!r}")
    return int(value)


class SceneRunner:
    """What both environments share: the episode across resets, frames, features, rendering.

    Args:
        config: the run (its policies name every agent; learners carry ``LEARNER_POLICY``).
        learners: indices of the agents driven by actions.
        layout: observation layout.
        braid_length, entropy: optional observation features.
        entropy_checkpoint: context-only model for the entropy (default: the shipped one).
        render_size: (width, height) of rendered frames [px].
    """

    def __init__(self, config: RunConfig, learners: Sequence[int], *, braid_length: int = 0,
                 entropy: bool = False, entropy_checkpoint: str | None = None,
                 max_others: int | None = None, render_size: tuple[int, int] = (480, 480)
                 ) -> None:
        self.config = config
        self.learners = [int(i) for i in learners]
        self.entropy_model = (EntropyFeature(config.n_agents, entropy_checkpoint) if entropy
                              else None)
        # (validates everything, compiles the world; a learner's global generators are its own)
        self.episode: Episode = build_episode(config, seed_globals=False)
        self.layout = ObservationLayout.for_arena(
            self.episode.world.arena, config.n_agents, max_others, braid_length=braid_length,
            entropy=entropy,
            entropy_bound=self.entropy_model.bound if self.entropy_model else 0.0)
        self.braid_length = int(braid_length)
        self.render_size = render_size
        self._replay = None
        self.frames: dict[int, AgentFrame] = {}
        self.braids: dict[int, BraidFeature] = {}

    @property
    def n_agents(self) -> int:
        return self.config.n_agents

    def reset(self, scenario_seed: int) -> None:
        """Restart on the scenario ``scenario_seed`` determines (the world is kept)."""
        config = self.config.replace(seed=int(scenario_seed))
        scenario = make_scenario(config, self.episode.world.arena)
        self.episode = dataclasses.replace(self.episode, config=config, scenario=scenario)
        self.episode.reset()  # places the world, fresh policies and simulator
        sc = self.episode.scenario
        self.frames = {i: AgentFrame(sc.starts[i], sc.goals[i]) for i in self.learners}
        self.braids = ({i: BraidFeature(sc.starts[i], sc.goals[i], self.braid_length)
                        for i in self.learners} if self.braid_length else {})
        self.close_renderer()

    def present(self) -> np.ndarray:
        """Agents in the scene, (n,) bool."""
        return ~np.asarray(self.episode.observation().absent, bool)

    def observe(self, agent: int) -> tuple[dict[str, np.ndarray], float | None]:
        """Agent ``agent``'s observation, and its entropy (None when not observed)."""
        obs = self.episode.observation()
        extras: dict[str, np.ndarray] = {}
        h = None
        if agent in self.braids:
            extras["braid"] = self.braids[agent](obs.history)
        if self.entropy_model is not None:
            sc = self.episode.scenario
            extras["entropy"] = self.entropy_model(obs.history, agent, sc.starts[agent],
                                                   sc.goals[agent])
            h = float(extras["entropy"][0])
        return observe(self.layout, self.frames[agent], obs, agent, self.present(), extras), h

    def command(self, agent: int, action: np.ndarray, max_speed: float) -> PlanarVelocity:
        """The action (F_i velocity in units of ``max_speed``, (2,)) as a world-frame velocity
        command [m/s], scaled down whole to ``max_speed`` when faster (its direction kept, also
        for values beyond the action box)."""
        try:
            given = np.asarray(action)
            if given.dtype.kind not in "iuf":  # (booleans and strings would convert)
                raise TypeError
            a = given.astype(np.float64)
        except (TypeError, ValueError):
            a = np.full(1, np.nan)  # not numbers: refused below
        if a.shape != (2,) or not np.isfinite(a).all():  # ((1, 2) is outside the space too)
            raise ConfigError(f"an action is 2 finite numbers (vx, vy) in units of max_speed,"
                              f" got {np.asarray(action).tolist()}")
        a = a * max_speed  # (values beyond the box are not clipped apart: that bent the heading)
        speed = float(np.sqrt(a[0] * a[0] + a[1] * a[1]))
        if speed > max_speed:
            a = a * (max_speed / speed)
        cmd = np.zeros(3)
        cmd[:2] = a @ self.frames[agent].rotation  # F_i -> world
        return PlanarVelocity(cmd)

    def distance(self, agent: int) -> float:
        """Agent ``agent``'s distance to its destination now [m]."""
        obs = self.episode.observation()
        dx, dy = obs.goals[agent] - obs.positions[agent]
        return float(np.sqrt(dx * dx + dy * dy))

    # -- rendering -----------------------------------------------------------------------------
    def render(self) -> np.ndarray:
        """The scene now: uint8 RGB (height, width, 3)."""
        from scn_mujoco.render import Replay

        traj = self.episode.trajectory()
        if self._replay is None:
            w, h = self.render_size
            self._replay = Replay(traj, self.episode.world, width=w, height=h, labels=False)
        self._replay.traj = traj  # the same episode, recorded further
        return self._replay.render(self.episode.step_index * traj.dt)

    def close_renderer(self) -> None:
        if self._replay is not None:
            self._replay.close()
            self._replay = None


class CrowdNavEnv(gymnasium.Env, EzPickle):
    """A robot under test (agent 0) among a crowd; see the module docstring.

    Args:
        arena: ``atrium`` or ``hallway``.
        n_agents: agents in the scene, the robot included.
        crowd: crowd policy, one name for all crowd agents or ``"sf,orca,scn"``-style, one each.
        robot: the robot under test (a shipped name or a contract MJCF path).
        crowd_robot: the crowd's robot.
        max_speed: the speed of a unit action and the speed cap [m/s].
        max_steps: time limit in control steps (None: 300, 60 s).
        max_others: K, observation slots for the other agents (None: n - 1).
        braid_length: L > 0 adds the ``braid`` observation (last L generators).
        entropy: add the ``entropy`` observation (shipped models: n = 2, 3, 4).
        reward: reward weights.
        variation: scenario perturbations (default: the dataset's variation).
        arrival: ``leave`` or ``stay`` (arrived crowd agents leave the scene or stay put).
        checkpoint: SCN checkpoint for ``scn`` crowd agents (None: the shipped one).
        render_mode: None or ``"rgb_array"``.
        render_size: (width, height) [px].
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 5}

    def __init__(
        self,
        arena: str = "atrium",
        n_agents: int = 4,
        crowd: str | Sequence[str] = "sf",
        *,
        robot: str = "disc",
        crowd_robot: str = "disc",
        max_speed: float = ACTION_SPEED,
        max_steps: int | None = None,
        max_others: int | None = None,
        braid_length: int = 0,
        entropy: bool = False,
        reward: RewardConfig = RewardConfig(),
        variation: Variation = Variation(),
        arrival: str = "leave",
        checkpoint: str | None = None,
        render_mode: str | None = None,
        render_size: tuple[int, int] = (480, 480),
    ) -> None:
        EzPickle.__init__(self, arena, n_agents, crowd, robot=robot, crowd_robot=crowd_robot,
                          max_speed=max_speed, max_steps=max_steps, max_others=max_others,
                          braid_length=braid_length, entropy=entropy, reward=reward,
                          variation=variation, arrival=arrival, checkpoint=checkpoint,
                          render_mode=render_mode, render_size=render_size)
        if render_mode not in (None, *self.metadata["render_modes"]):
            raise ConfigError(f"unknown render_mode {render_mode!r}; choose None or rgb_array")
        n_agents = check_env_args(arena, n_agents, 2, max_speed, braid_length, render_size)
        reward = check_reward(reward, entropy)
        names = (LEARNER_POLICY, *crowd_names(crowd, n_agents - 1))
        config = RunConfig(arena=arena, n_agents=n_agents, policies=names,
                           robots=(robot,) + (crowd_robot,) * (n_agents - 1),
                           max_steps=max_steps, variation=variation, arrival=arrival,
                           checkpoint=checkpoint)
        self.runner = SceneRunner(config, [0], braid_length=braid_length, entropy=entropy,
                                  max_others=max_others, render_size=render_size)
        self.reward_config = reward
        self.max_speed = float(max_speed)
        self.render_mode = render_mode
        self.observation_space = self.runner.layout.space()
        self.action_space = spaces.Box(-1.0, 1.0, (2,), np.float32)
        self._ready = False

    @property
    def episode(self) -> Episode:
        """The running episode (its world, scenario, policies and trajectory so far)."""
        return self.runner.episode

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None
              ) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
        super().reset(seed=seed)
        # Other option keys are ignored (PettingZoo's API test passes arbitrary ones).
        scenario_seed = (options or {}).get("scenario_seed")
        if scenario_seed is None:
            scenario_seed = int(self.np_random.integers(0, MAX_SCENARIO_SEED))
        self._ready = False  # (a reset that fails leaves no episode to step on)
        self.runner.reset(checked_scenario_seed(scenario_seed))
        self._ready = True
        obs, _ = self.runner.observe(0)
        return obs, {"scenario_seed": int(scenario_seed), "step": 0}

    def step(self, action: np.ndarray) -> tuple[dict[str, np.ndarray], float, bool, bool,
                                                 dict[str, Any]]:
        if not self._ready:
            raise ResetNeeded("reset() the environment before stepping it (after the first"
                              " reset, after an episode ended, or after a failed reset)")
        run = self.runner
        before = run.distance(0)
        res = self.episode.step({0: run.command(0, action, self.max_speed)})
        after = run.distance(0)
        arrived = bool(self.episode.arrived[0])
        obs, h = run.observe(0)
        collided = bool(touched(res.contacts, run.n_agents)[0])
        reward, terms = step_reward(self.reward_config, before, after, collided,
                                    0 in res.arrived, h)
        terminated = arrived
        truncated = (not arrived) and self.episode.step_index >= self.episode.simulator.max_steps
        if terminated or truncated:
            self._ready = False
        info = {"step": res.step, "collision": collided, "distance": after,
                "reward_terms": terms, "crowd_arrived": int(self.episode.arrived[1:].sum())}
        return obs, reward, terminated, truncated, info

    def scene(self) -> Observation:
        """The whole scene now, world frame: what a :class:`~scn_mujoco.controllers.base.Policy`
        sees (so a planner written for ``scn-mujoco run`` can drive the robot, see
        :meth:`action_for`)."""
        if not self._ready:
            raise ConfigError("reset() the environment first")
        return self.episode.observation()

    def action_for(self, command: PlanarVelocity) -> np.ndarray:
        """The action that commands the robot's world-frame velocity ``command`` (a policy's
        ``PlanarVelocity`` for agent 0, shape (3,) or (1, 3)): F_0 components in units of
        ``max_speed``, float32 (2,). A command faster than ``max_speed`` is scaled down whole
        to it, keeping its direction, as the environment does with its actions."""
        if not isinstance(command, PlanarVelocity):
            raise ConfigError(f"the robot takes velocity commands (PlanarVelocity), got"
                              f" {type(command).__name__}")
        v = checked_command("action_for got", command, _ROBOT)[0, :2]  # shape, finite
        local = self.runner.frames[0].rotation @ v / self.max_speed
        local = local / max(1.0, float(np.hypot(local[0], local[1])))
        return np.clip(local, -1.0, 1.0).astype(np.float32)  # (rounding only)

    def render(self) -> np.ndarray | None:
        if self.render_mode != "rgb_array":
            return None
        return self.runner.render()

    def close(self) -> None:
        self.runner.close_renderer()

"""The PettingZoo ``ParallelEnv``: every agent of the scene learns (same layout for all).

Agents ``agent_0`` .. ``agent_{n-1}``, each with the observation and action of
:class:`~scn_mujoco.envs.crowd_env.CrowdNavEnv` in its own frame F_i, and the same reward terms.
An agent that reaches its goal region is terminated and leaves ``agents`` (and, under the
``leave`` arrival rule, the scene); at the time limit every remaining agent is truncated.
``reset(seed=s)`` determines the scenario as in the gymnasium environment, and pickling or
copying gives a fresh environment built with the same arguments, as there.
"""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
from gymnasium import spaces
from gymnasium.utils import EzPickle, seeding
from pettingzoo import ParallelEnv

from scn_mujoco.config import RunConfig
from scn_mujoco.constants import ACTION_SPEED
from scn_mujoco.envs.crowd_env import (
    LEARNER_POLICY,
    MAX_SCENARIO_SEED,
    ResetNeeded,
    SceneRunner,
    check_env_args,
    check_reward,
    checked_scenario_seed,
)
from scn_mujoco.envs.reward import RewardConfig, step_reward, touched
from scn_mujoco.errors import ConfigError
from scn_mujoco.scenarios import Variation


class CrowdParallelEnv(ParallelEnv, EzPickle):
    """n learning robots in one scene (see the module docstring).

    Args:
        arena: ``atrium`` or ``hallway``.
        n_agents: agents in the scene.
        robot: every agent's robot (shipped name or contract MJCF path), or one per agent.
        max_speed, max_steps, max_others, braid_length, entropy, reward, variation, arrival,
        render_mode, render_size: as for :class:`~scn_mujoco.envs.crowd_env.CrowdNavEnv`.
    """

    metadata = {"name": "scn_mujoco_crowd_v0", "render_modes": ["rgb_array"], "render_fps": 5}

    def __init__(
        self,
        arena: str = "atrium",
        n_agents: int = 4,
        *,
        robot: str | Sequence[str] = "disc",
        max_speed: float = ACTION_SPEED,
        max_steps: int | None = None,
        max_others: int | None = None,
        braid_length: int = 0,
        entropy: bool = False,
        reward: RewardConfig = RewardConfig(),
        variation: Variation = Variation(),
        arrival: str = "leave",
        render_mode: str | None = None,
        render_size: tuple[int, int] = (480, 480),
    ) -> None:
        EzPickle.__init__(self, arena, n_agents, robot=robot, max_speed=max_speed,
                          max_steps=max_steps, max_others=max_others, braid_length=braid_length,
                          entropy=entropy, reward=reward, variation=variation, arrival=arrival,
                          render_mode=render_mode, render_size=render_size)
        if render_mode not in (None, *self.metadata["render_modes"]):
            raise ConfigError(f"unknown render_mode {render_mode!r}; choose None or rgb_array")
        n_agents = check_env_args(arena, n_agents, 1, max_speed, braid_length, render_size)
        reward = check_reward(reward, entropy)
        robots = ((robot,) * n_agents if isinstance(robot, str | os.PathLike)
                  else tuple(robot))
        config = RunConfig(arena=arena, n_agents=n_agents, policies=(LEARNER_POLICY,),
                           robots=robots, max_steps=max_steps, variation=variation,
                           arrival=arrival)
        self.runner = SceneRunner(config, range(n_agents), braid_length=braid_length,
                                  entropy=entropy, max_others=max_others,
                                  render_size=render_size)
        self.reward_config = reward
        self.max_speed = float(max_speed)
        self.render_mode = render_mode
        self.possible_agents = [f"agent_{i}" for i in range(n_agents)]
        self.agents: list[str] = []
        self._index = {name: i for i, name in enumerate(self.possible_agents)}
        obs_space = self.runner.layout.space()
        act_space = spaces.Box(-1.0, 1.0, (2,), np.float32)
        self.observation_spaces = {a: obs_space for a in self.possible_agents}
        self.action_spaces = {a: act_space for a in self.possible_agents}
        self.np_random, _ = seeding.np_random(None)

    def observation_space(self, agent: str) -> spaces.Dict:
        return self.observation_spaces[self._known(agent)]

    def action_space(self, agent: str) -> spaces.Box:
        return self.action_spaces[self._known(agent)]

    def _known(self, agent: str) -> str:
        if agent not in self.observation_spaces:
            raise ConfigError(f"unknown agent {agent!r}; this environment's agents are"
                              f" {', '.join(self.possible_agents)}"[:300])
        return agent

    def reset(self, seed: int | None = None, options: dict[str, Any] | None = None
              ) -> tuple[dict[str, dict], dict[str, dict]]:
        if seed is not None:
            self.np_random, _ = seeding.np_random(seed)
        # Other option keys are ignored (PettingZoo's API test passes arbitrary ones).
        scenario_seed = (options or {}).get("scenario_seed")
        if scenario_seed is None:
            scenario_seed = int(self.np_random.integers(0, MAX_SCENARIO_SEED))
        scenario_seed = checked_scenario_seed(scenario_seed)
        self.agents = []  # (a reset that fails leaves no episode to step on)
        self.runner.reset(scenario_seed)
        self.agents = list(self.possible_agents)
        obs = {a: self.runner.observe(self._index[a])[0] for a in self.agents}
        infos = {a: {"scenario_seed": int(scenario_seed), "step": 0} for a in self.agents}
        return obs, infos

    def step(self, actions: dict[str, np.ndarray]) -> tuple[dict, dict, dict, dict, dict]:
        if not self.runner.episode.simulator.started:
            raise ResetNeeded("step() before reset(): reset() the environment first")
        if not self.agents:
            raise ResetNeeded("every agent is done; reset() the environment to run again")
        if not isinstance(actions, Mapping):
            raise ConfigError(f"actions must be a dict {{agent name: action}}, got a"
                              f" {type(actions).__name__}")
        unknown = sorted(str(a) for a in actions if a not in self._index)
        if unknown:
            raise ConfigError(f"actions for unknown agent(s) {', '.join(unknown)}; the agents"
                              f" are {', '.join(self.possible_agents)}")
        missing = [a for a in self.agents if a not in actions]
        if missing:
            raise ConfigError(f"no action for the live agent(s) {', '.join(missing)}")
        run = self.runner
        live = [self._index[a] for a in self.agents]
        before = {i: run.distance(i) for i in live}
        commands = {i: run.command(i, actions[self.possible_agents[i]], self.max_speed)
                    for i in live}
        res = run.episode.step(commands)
        hit = touched(res.contacts, run.n_agents)
        arrived_now = set(int(a) for a in res.arrived)
        time_up = run.episode.step_index >= run.episode.simulator.max_steps
        obs, rewards, terms, truncs, infos = {}, {}, {}, {}, {}
        for i in live:
            a = self.possible_agents[i]
            obs[a], h = run.observe(i)
            after = run.distance(i)
            rewards[a], parts = step_reward(self.reward_config, before[i], after, bool(hit[i]),
                                            i in arrived_now, h)
            terms[a] = bool(run.episode.arrived[i])
            truncs[a] = (not terms[a]) and time_up
            infos[a] = {"step": res.step, "collision": bool(hit[i]), "distance": after,
                        "reward_terms": parts}
        self.agents = [a for a in self.agents if not (terms[a] or truncs[a])]
        return obs, rewards, terms, truncs, infos

    def render(self) -> np.ndarray | None:
        if self.render_mode != "rgb_array":
            return None
        return self.runner.render()

    def close(self) -> None:
        self.runner.close_renderer()

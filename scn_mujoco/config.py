"""RunConfig: everything that determines one episode, frozen, with named defaults.

A run is fully described by a :class:`RunConfig`; :func:`scn_mujoco.episode.build_episode` turns
it into a steppable :class:`~scn_mujoco.episode.Episode`. Every entry point (``run``, ``demo``,
``bench``, the study, the environments) builds its config and calls that one builder, so a run
is assembled in exactly one place. Change a field with ``dataclasses.replace(config, ...)``
(the result is validated again).

Example::

    from scn_mujoco import RunConfig, run_episode
    cfg = RunConfig(arena="hallway", n_agents=3, policies=("scn", "sf", "sf"), seed=4)
    traj = run_episode(cfg)
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping, Sequence
from typing import Any

from scn_mujoco.constants import DT, GOAL_RADIUS, PHYSICS_TIMESTEP, TIME_LIMIT
from scn_mujoco.errors import ConfigError
from scn_mujoco.scenarios import Variation
from scn_mujoco.trajectory import ARRIVAL_RULES
from scn_mujoco.validation import MAX_STEPS, split_names

#: The shipped demo: one SCN robot among three social-force agents in the atrium.
DEMO_POLICIES = ("scn", "sf", "sf", "sf")


#: Agents of a run that lists a single policy and no robots (``RunConfig``, ``run --agents``).
DEFAULT_AGENTS = 4


@dataclasses.dataclass(frozen=True)
class RunConfig:
    """One episode's full description.

    Attributes:
        arena: arena name (``atrium``, ``hallway``).
        arena_sizes: keyword sizes of the arena [m], e.g. ``{"radius": 5.0}`` (default sizes
            when empty).
        n_agents: number of agents n (None, the default: one per policy where several are
            listed, else one per robot of ``robots``, else 4, as ``run --agents``).
        policies: one policy name for all agents, or one per agent (registry names or
            ``"pkg.module:factory"`` import paths).
        robot: robot of the planning agents (every agent that is not a crowd policy such as
            ``sf``), a shipped name or an MJCF path; with only crowd agents, the robot of all.
        crowd_robot: robot of the crowd agents (default: ``robot`` when every agent is a crowd
            agent, else the shipped ``disc``).
        robots: one robot per agent; overrides ``robot`` and ``crowd_robot`` when given.
        seed: scenario seed (determines starts, goals and social-force parameters).
        variation: the scenario's Gaussian perturbations (``Variation.none()`` for the
            paper's exact set-up).
        max_steps: time limit in control steps (None: ``TIME_LIMIT / dt`` = 300).
        goal_radius: arrival radius [m].
        checkpoint: SCN model checkpoint (None: the shipped one for ``n_agents``).
        arrival: ``leave`` (arrived robots leave the scene) or ``stay`` (they stay as parked
            obstacles: colliding, repelling, braking to rest).
        options: per-policy options, policy name -> keyword options of its factory, e.g.
            ``{"scn": {"lam": 0.4}}``.
        dt: control step [s].
        physics_timestep: MuJoCo timestep [s] (``dt`` must be a whole multiple of it).
    """

    arena: str = "atrium"
    arena_sizes: Mapping[str, float] = dataclasses.field(default_factory=dict)
    n_agents: int | None = None
    policies: tuple[str, ...] = ("sf",)
    robot: str = "disc"
    crowd_robot: str | None = None
    robots: tuple[str, ...] | None = None
    seed: int = 0
    variation: Variation = Variation()
    max_steps: int | None = None
    goal_radius: float = GOAL_RADIUS
    checkpoint: str | None = None
    arrival: str = "leave"
    options: Mapping[str, Mapping[str, Any]] = dataclasses.field(default_factory=dict)
    dt: float = DT
    physics_timestep: float = PHYSICS_TIMESTEP

    def __post_init__(self) -> None:
        set_ = object.__setattr__
        policies = self.policies
        if isinstance(policies, str):
            policies = policies.split(",")
        set_(self, "policies", policies_from_text(policies))
        if self.robots is not None:
            set_(self, "robots", tuple(str(r) for r in self.robots))
        if self.n_agents is None:
            set_(self, "n_agents", len(self.policies) if len(self.policies) > 1 else
                 len(self.robots) if self.robots else DEFAULT_AGENTS)
        set_(self, "arena_sizes", dict(self.arena_sizes))
        if not isinstance(self.options, Mapping) or not all(
                isinstance(v, Mapping) for v in self.options.values()):
            raise ConfigError("options must map policy names to dicts of their options, e.g."
                              f" {{'scn': {{'lam': 0.6}}}}, got {self.options!r}"[:300])
        options = {_policy_key(str(k)): dict(v) for k, v in self.options.items()}
        if len(options) < len(self.options):
            raise ConfigError(f"options name a policy twice (names are case-insensitive):"
                              f" {', '.join(map(repr, self.options))}"[:300])
        set_(self, "options", options)
        self.validate()

    def validate(self) -> None:
        """Raise ConfigError naming the first invalid field (cheap checks only; no files)."""
        if not isinstance(self.n_agents, int) or isinstance(self.n_agents, bool) \
                or self.n_agents <= 0:
            raise ConfigError(f"the number of agents must be a positive integer, got"
                              f" {self.n_agents!r}")
        if not self.policies:
            raise ConfigError("at least one policy name is needed")
        if len(self.policies) not in (1, self.n_agents):
            raise ConfigError(f"{len(self.policies)} policies given for {self.n_agents} agents"
                              f" (give 1 or {self.n_agents})")
        if self.robots is not None and len(self.robots) != self.n_agents:
            raise ConfigError(f"{len(self.robots)} robots given for {self.n_agents} agents")
        if not isinstance(self.seed, int) or isinstance(self.seed, bool) \
                or not 0 <= self.seed < 2**63:
            raise ConfigError(f"the seed must be an integer in [0, 2**63), got {self.seed!r}")
        if self.max_steps is not None and (not isinstance(self.max_steps, int)
                                           or isinstance(self.max_steps, bool)
                                           or not 0 < self.max_steps <= MAX_STEPS):
            raise ConfigError(f"max_steps must be an integer from 1 to {MAX_STEPS:,} (20,000 s"
                              f" simulated), got {self.max_steps!r}")
        if not (self.goal_radius > 0 and self.goal_radius < float("inf")):
            raise ConfigError(f"goal_radius must be positive and finite, got {self.goal_radius}")
        if self.arrival not in ARRIVAL_RULES:
            raise ConfigError(f"unknown arrival rule {self.arrival!r}; choose from:"
                              f" {', '.join(ARRIVAL_RULES)}")
        if not (self.dt > 0 and self.physics_timestep > 0):
            raise ConfigError(f"dt and physics_timestep must be positive, got {self.dt} and"
                              f" {self.physics_timestep}")
        unused = sorted(set(self.options) - {_policy_key(p) for p in self.policies})
        if unused:  # (a typo, "SCN" for "scn", would run with the defaults unnoticed)
            raise ConfigError(f"options for {', '.join(map(repr, unused))}, which is not a policy"
                              f" of this run ({', '.join(dict.fromkeys(self.policies))}): key"
                              " options by the policy names as given")
        if not isinstance(self.variation, Variation):
            raise ConfigError(f"variation must be a Variation, got {type(self.variation)}")

    # -- derived -------------------------------------------------------------------------------
    @property
    def agent_policies(self) -> tuple[str, ...]:
        """One policy name per agent (a single name expanded to all)."""
        if len(self.policies) == 1:
            return self.policies * self.n_agents
        return self.policies

    @property
    def steps(self) -> int:
        """The time limit in control steps."""
        return self.max_steps if self.max_steps is not None else int(round(TIME_LIMIT / self.dt))

    def policy_options(self, name: str) -> dict[str, Any]:
        """The options given for policy ``name`` (empty when none)."""
        return dict(self.options.get(_policy_key(name), {}))

    def replace(self, **changes: Any) -> RunConfig:
        """``dataclasses.replace`` as a method (validated again)."""
        return dataclasses.replace(self, **changes)


def default_config(arena: str = "atrium", n_agents: int = 4, **overrides: Any) -> RunConfig:
    """The defaults of ``scn-mujoco run`` for an arena and agent count, with overrides."""
    return RunConfig(**{"arena": arena, "n_agents": n_agents, **overrides})


def demo_config(seed: int = 0, **overrides: Any) -> RunConfig:
    """The shipped demo: atrium, 1 SCN robot and 3 social-force agents (with overrides)."""
    return RunConfig(**{"arena": "atrium", "n_agents": 4, "policies": DEMO_POLICIES,
                        "seed": seed, **overrides})


def _policy_key(name: str) -> str:
    """A policy name as the registry looks it up (``SCN`` is ``scn``; plug-in paths as given)."""
    return name if ":" in name else name.lower()


def policies_from_text(text: str | Sequence[str]) -> tuple[str, ...]:
    """``"scn,sf,sf"`` -> ``("scn", "sf", "sf")``; an empty item ("sf,,sf", "sf,") is refused
    (a typo, not a shorter list); "" gives () (no policy given)."""
    return split_names(text, "the policy list", "scn,sf,sf")

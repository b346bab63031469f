"""The policy protocol and the typed commands policies emit.

A policy controls one or more agents. Every control step the simulator gives it an
:class:`Observation` of the whole scene and the indices of its agents; it answers with one
command for those agents: a :class:`PlanarForce` (applied through the robot's actuators) or a
:class:`PlanarVelocity` (tracked by the robot's velocity controller). Policies never touch
actuators, so every policy drives every robot that follows the contract.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Mapping, Sequence
from typing import Any, NamedTuple, Protocol, runtime_checkable

import numpy as np


@dataclasses.dataclass(frozen=True)
class Observation:
    """What every policy sees at control step ``step`` (world frame, SI units).

    The simulator hands out every array as a read-only view of its state (copy to change one).

    Attributes:
        step: control step index k (time k * dt).
        dt: control step [s].
        positions: base positions, shape (n, 2) [m].
        velocities: planar base velocities, shape (n, 2) [m/s].
        starts: start positions, shape (n, 2) [m].
        goals: destinations, shape (n, 2) [m].
        history: positions of every step so far, shape (step + 1, n, 2) [m].
        arrived: whether each agent has reached its goal region, shape (n,).
        masses: robot masses, shape (n,) [kg].
        radii: footprint radii, shape (n,) [m].
        left_scene: agents no longer in the scene, shape (n,): arrived agents under the
            ``leave`` arrival rule (None: the same as ``arrived``). Agents in the scene are
            obstacles to react to, whether they have arrived or not.
    """

    step: int
    dt: float
    positions: np.ndarray
    velocities: np.ndarray
    starts: np.ndarray
    goals: np.ndarray
    history: np.ndarray
    arrived: np.ndarray
    masses: np.ndarray
    radii: np.ndarray
    left_scene: np.ndarray | None = None

    @property
    def absent(self) -> np.ndarray:
        """Agents that left the scene, shape (n,) (``left_scene``, or ``arrived`` if None)."""
        return self.arrived if self.left_scene is None else self.left_scene


class PlanarForce(NamedTuple):
    """Planar forces for a policy's agents, shape (m, 2) [N], world frame."""

    force: np.ndarray


class PlanarVelocity(NamedTuple):
    """Planar velocities (vx, vy, wz) for a policy's agents, shape (m, 3) [m/s, rad/s]."""

    velocity: np.ndarray


Command = PlanarForce | PlanarVelocity


@runtime_checkable
class Policy(Protocol):
    """One method from observation to command."""

    name: str

    def act(self, obs: Observation, agents: np.ndarray) -> Command:
        """Command for ``agents`` (indices, shape (m,)) given the scene ``obs``."""
        ...


class StepInfo(Protocol):
    """Optional: policies that log per-step diagnostics expose ``last_info`` (a dict)."""

    last_info: dict[str, Any] | None


#: ``factory(scenario, agents, robots, options) -> Policy``: builds the policy of ``agents``
#: (indices, shape (m,); one agent unless the spec is ``shared_instance``) for a scenario
#: (:class:`scn_mujoco.scenarios.Scenario`), given every agent's
#: :class:`scn_mujoco.robots.RobotSpec` and the policy's options (a dict: the user's options
#: plus ``dt``, the control step [s], and ``checkpoint`` for policies that need one).
PolicyFactory = Callable[[Any, np.ndarray, Sequence[Any], Mapping[str, Any]], Policy]


@dataclasses.dataclass(frozen=True)
class PolicySpec:
    """A policy's registry entry: how to build it and how to show it.

    Attributes:
        name: the name on the command line (``--policy NAME``).
        factory: a :data:`PolicyFactory`, or its import path ``"package.module:function"``
            (imported when first used, so listing policies imports nothing).
        role: ``"crowd"`` (drives the crowd robot, e.g. social force) or ``"planner"`` (drives
            the planner robot under test).
        colour: RGBA in [0, 1] for its agents in videos and recordings (None: the agent's
            index colour).
        needs_checkpoint: the factory takes a model checkpoint (``options["checkpoint"]``;
            None means the shipped one).
        shared_instance: one instance drives all agents of this policy in a scene (the factory
            is called once with all of them), instead of one instance per agent.
        help: one line for ``--help``.
    """

    name: str
    factory: PolicyFactory | str
    role: str = "planner"
    colour: tuple[float, float, float, float] | None = None
    needs_checkpoint: bool = False
    shared_instance: bool = False
    help: str = ""

    def __post_init__(self) -> None:
        if self.role not in ("crowd", "planner"):
            raise ValueError(f"policy role must be 'crowd' or 'planner', got {self.role!r}")

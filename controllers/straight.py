"""Straight-to-goal policy: a constant-speed velocity command towards the destination.

It exercises the velocity controller (mink IK -> actuators) without any planning.
"""

from __future__ import annotations

import numpy as np

from scn_mujoco.constants import ACTION_SPEED
from scn_mujoco.controllers.base import Observation, PlanarVelocity


class StraightToGoal:
    """Drive at ``speed`` [m/s] straight at the goal, slowing down inside the last step."""

    name = "straight"

    def __init__(self, speed: float = ACTION_SPEED) -> None:
        self.speed = float(speed)

    def act(self, obs: Observation, agents: np.ndarray) -> PlanarVelocity:
        delta = obs.goals[agents] - obs.positions[agents]
        dist = np.linalg.norm(delta, axis=1, keepdims=True)
        speed = np.minimum(self.speed, dist / obs.dt)
        v = np.where(dist > 1e-9, delta / np.maximum(dist, 1e-9) * speed, 0.0)
        return PlanarVelocity(np.concatenate([v, np.zeros((len(agents), 1))], axis=1))


def make_policy(scenario: object, agents: np.ndarray, robots: object,
                options: dict) -> StraightToGoal:
    """Registry factory: one straight-line agent (option ``speed`` [m/s])."""
    from scn_mujoco.errors import ConfigError

    unknown = set(options) - {"speed", "dt"}
    if unknown:
        raise ConfigError(f"unknown option(s) for policy straight: {', '.join(sorted(unknown))}"
                          "; known: speed")
    return StraightToGoal(**({"speed": options["speed"]} if "speed" in options else {}))

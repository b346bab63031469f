"""What a learning agent observes, in its own frame, as a fixed-size ``gymnasium.spaces.Dict``.

Agent i's frame is F_i (DESIGN.md "Agent frame F_i"): origin at its start, y-axis from its start
to its destination, x-axis the y-axis rotated by -90 degrees. Keys (float32 unless noted):

* ``position`` (2,): its position in F_i [m];
* ``velocity`` (2,): its planar velocity in F_i [m/s];
* ``goal`` (2,): its destination minus its position, in F_i [m];
* ``others_position`` (K, 2): the other agents' positions minus its own, in F_i [m];
* ``others_velocity`` (K, 2): the other agents' velocities minus its own, in F_i [m/s];
* ``others_mask`` (K,) int8: 1 where the slot holds an agent in the scene, else 0 (and the slot
  is zeros). Slots hold the K nearest agents still in the scene (arrived agents have left it
  under the ``leave`` arrival rule), in increasing agent index;
* ``braid`` (L,) int64, optional: the last L generators of the braid word so far of every
  agent's path, projected on F_i's x-axis (braidlab's convention; +k / -k), 0-padded;
* ``entropy`` (1,), optional: the entropy [nats] of the evaluation model's topology distribution
  P(tau | M_T^i) on the last T_p positions (see :mod:`scn_mujoco.envs.features`).

Positions and velocities are clipped to the space's bounds: positions to twice the arena's
bounding-box diagonal (no point of the arena is farther from a start), velocities to
:data:`MAX_SPEED`.
"""

from __future__ import annotations

import dataclasses

import numpy as np
from gymnasium import spaces

from scn_mujoco.arenas import Arena
from scn_mujoco.controllers.base import Observation
from scn_mujoco.errors import ConfigError

#: Bound of the observed velocities [m/s] (faster readings, e.g. in a collision, are clipped).
MAX_SPEED = 10.0


@dataclasses.dataclass(frozen=True)
class ObservationLayout:
    """The observation's layout for a scene of ``n_agents``.

    Attributes:
        n_agents: agents in the scene (n).
        max_others: K, slots for the other agents (default n - 1).
        braid_length: L, generators of the braid word kept (0: no ``braid`` key).
        entropy: include the ``entropy`` key.
        position_bound: bound of every observed position [m].
        entropy_bound: upper bound of the entropy [nats] (log of the number of topologies).
    """

    n_agents: int
    max_others: int
    position_bound: float
    braid_length: int = 0
    entropy: bool = False
    entropy_bound: float = 0.0

    def __post_init__(self) -> None:
        if self.n_agents < 1:
            raise ConfigError(f"the scene needs at least one agent, got {self.n_agents}")
        if self.max_others < 0 or self.braid_length < 0:
            raise ConfigError(f"max_others and braid_length must be >= 0, got"
                              f" {self.max_others} and {self.braid_length}")

    @staticmethod
    def for_arena(arena: Arena, n_agents: int, max_others: int | None = None, *,
                  braid_length: int = 0, entropy: bool = False,
                  entropy_bound: float = 0.0) -> ObservationLayout:
        ex, ey = arena.extent
        return ObservationLayout(
            n_agents=n_agents,
            max_others=n_agents - 1 if max_others is None else int(max_others),
            position_bound=float(np.ceil(4.0 * np.hypot(ex, ey))),
            braid_length=int(braid_length), entropy=bool(entropy),
            entropy_bound=float(entropy_bound),
        )

    def space(self) -> spaces.Dict:
        """The ``gymnasium.spaces.Dict`` of one agent's observation."""
        B, V, K = self.position_bound, MAX_SPEED, self.max_others
        box = {
            "position": spaces.Box(-B, B, (2,), np.float32),
            "velocity": spaces.Box(-V, V, (2,), np.float32),
            "goal": spaces.Box(-B, B, (2,), np.float32),
            "others_position": spaces.Box(-B, B, (K, 2), np.float32),
            "others_velocity": spaces.Box(-2 * V, 2 * V, (K, 2), np.float32),
            "others_mask": spaces.Box(0, 1, (K,), np.int8),
        }
        if self.braid_length:
            k = max(self.n_agents - 1, 1)
            box["braid"] = spaces.Box(-k, k, (self.braid_length,), np.int64)
        if self.entropy:
            box["entropy"] = spaces.Box(0.0, self.entropy_bound, (1,), np.float32)
        return spaces.Dict(box)


class AgentFrame:
    """The rotation and origin of F_i, for points and vectors (world <-> agent frame).

    Args:
        start, goal: the agent's start and destination, shape (2,) [m].
    """

    def __init__(self, start: np.ndarray, goal: np.ndarray) -> None:
        start = np.asarray(start, float)
        delta = np.asarray(goal, float) - start
        norm = float(np.hypot(*delta))
        if norm <= 1e-12:
            raise ConfigError("start and goal coincide: the agent frame is undefined")
        u = delta / norm
        self.origin = start
        self.rotation = np.array([[u[1], -u[0]], [u[0], u[1]]])  # rows: x_hat, y_hat = u

    def point(self, xy: np.ndarray) -> np.ndarray:
        """World points (..., 2) -> F_i coordinates [m]."""
        return (np.asarray(xy, float) - self.origin) @ self.rotation.T

    def vector(self, v: np.ndarray) -> np.ndarray:
        """World vectors (..., 2) -> F_i components."""
        return np.asarray(v, float) @ self.rotation.T

    def vector_to_world(self, v: np.ndarray) -> np.ndarray:
        """F_i vectors (..., 2) -> world components."""
        return np.asarray(v, float) @ self.rotation


def observe(layout: ObservationLayout, frame: AgentFrame, obs: Observation, agent: int,
            present: np.ndarray, extras: dict[str, np.ndarray] | None = None
            ) -> dict[str, np.ndarray]:
    """Agent ``agent``'s observation of the scene ``obs`` (see the module docstring).

    Args:
        layout: the observation layout.
        frame: agent ``agent``'s frame F_i.
        obs: the scene at this step (world frame).
        agent: the observing agent i.
        present: (n,) bool, the agents in the scene (slots of absent ones are masked).
        extras: the optional keys (``braid``, ``entropy``), already computed.
    """
    B, V, K = layout.position_bound, MAX_SPEED, layout.max_others
    pos, vel = obs.positions, obs.velocities
    me, v_me = pos[agent], vel[agent]
    # One rotation for everything: rows 0..n-1 relative positions, then the origin offset, the
    # goal, and the relative velocities (n rows).
    n = pos.shape[0]
    rows = np.empty((2 * n + 2, 2))
    np.subtract(pos, me, out=rows[:n])
    np.subtract(me, frame.origin, out=rows[n])
    np.subtract(obs.goals[agent], me, out=rows[n + 1])
    np.subtract(vel, v_me, out=rows[n + 2:])
    local = rows @ frame.rotation.T
    np.clip(local[: n + 2], -B, B, out=local[: n + 2])
    np.clip(local[n + 2:], -2 * V, 2 * V, out=local[n + 2:])
    rel_p = np.zeros((K, 2), np.float32)
    rel_v = np.zeros((K, 2), np.float32)
    mask = np.zeros(K, np.int8)
    if K:
        keep = present.copy()
        keep[agent] = False
        others = np.flatnonzero(keep)
        if len(others) > K:  # keep the K nearest, in index order
            d = np.einsum("ij,ij->i", rows[others], rows[others])
            others = np.sort(others[np.argsort(d, kind="stable")[:K]])
        m = len(others)
        rel_p[:m] = local[others]
        rel_v[:m] = local[n + 2 + others]
        mask[:m] = 1
    own_v = frame.rotation @ v_me
    out = {
        "position": local[n].astype(np.float32),
        "velocity": np.clip(own_v, -V, V).astype(np.float32),
        "goal": local[n + 1].astype(np.float32),
        "others_position": rel_p,
        "others_velocity": rel_v,
        "others_mask": mask,
    }
    if extras:
        out.update(extras)
    return out

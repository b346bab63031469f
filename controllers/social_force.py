"""Social force model (Helbing & Molnar, Phys. Rev. E 51, 1995), vectorised over agents.

Per agent a (accelerations [m/s^2]; a robot's actuators apply mass times this):

* driving: (v0 e_a - v_a) / tau_a, e_a the unit vector towards the destination;
* agent repulsion: f_ab = -grad_r V(b(r)), r = r_a - r_b, V(b) = V0 exp(-b / sigma), with the
  ellipse 2b = sqrt((|r| + |r - s_b e_b|)^2 - s_b^2), s_b = |v_b| step_time, e_b b's direction
  of motion. ``step_time`` is Helbing & Molnar's Delta t = 2 s;
* field of view: f_ab is weighted 1 when e_a . (-f_ab) >= |f_ab| cos(phi), else c;
* wall repulsion: f_aW = -grad U(d_aW) = (U0 / R) exp(-d_aW / R) n_aW, with d_aW and n_aW the
  distance and unit normal from each wall's nearest point (the arena's own wall geometry);
* speed cap: the velocity after one control step, v + a dt, is scaled down to v_max.

The policy turns the capped velocity change into the planar force m (v_next - v) / dt held over
the control step, so that, absent contacts, the physics ends the step at v_next.

Arrived agents have left the scene: they no longer repel anyone (the simulator also takes their
footprints out of collision), so an agent parked on its destination cannot keep a neighbour
whose destination lies within a metre from reaching it.
"""

from __future__ import annotations

import dataclasses
import functools
from typing import TYPE_CHECKING, Any

import numpy as np

from scn_mujoco._numba import f64
from scn_mujoco.arenas import HALLWAY_NORMALS, Arena, Atrium, Hallway
from scn_mujoco.controllers.base import Observation, PlanarForce
from scn_mujoco.errors import ConfigError

if TYPE_CHECKING:
    from scn_mujoco.controllers._sf_kernel import SceneSocialForce

_EPS = 1e-9


@dataclasses.dataclass(frozen=True)
class SocialForceParams:
    """The paper's social-force parameters (DESIGN.md), SI units."""

    v_max: float = 1.7  # speed cap [m/s]
    c: float = 1.0  # weight outside the field of view
    phi: float = np.deg2rad(100.0)  # half-angle of the field of view [rad]
    R: float = 0.2  # wall potential range [m]
    sigma: float = 0.5  # agent potential range [m]
    tau_a: float = 0.4  # relaxation time [s]
    V0: float = 20.0  # agent potential strength [m^2/s^2]
    U0: float = 10.0  # wall potential strength [m^2/s^2]
    v0: float = 1.6  # desired speed [m/s]
    step_time: float = 2.0  # Helbing & Molnar's Delta t for the ellipse's step width [s]

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            value = getattr(self, f.name)
            if not np.isfinite(value) or (value <= 0 and f.name not in ("c",)) or value < 0:
                raise ConfigError(f"social-force parameter {f.name} must be positive, got {value}")

    @property
    def desired_speed(self) -> float:
        """The speed [m/s] the agent drives at when free: its desired speed, under its cap."""
        return min(self.v0, self.v_max)

    def perturbed(self, rng: np.random.Generator, spread: float) -> SocialForceParams:
        """A copy with every parameter but c and phi multiplied by N(1, spread), clipped > 0.3."""
        keep = {"c", "phi"}
        values = {
            f.name: (
                getattr(self, f.name)
                if f.name in keep
                else getattr(self, f.name) * max(0.3, 1.0 + spread * rng.standard_normal())
            )
            for f in dataclasses.fields(self)
        }
        return SocialForceParams(**values)


_FIELDS = [f.name for f in dataclasses.fields(SocialForceParams)]


def stack_params(params: list[SocialForceParams]) -> dict[str, np.ndarray]:
    """Per-agent parameters as arrays of shape (n,) keyed by field name.

    The extra key ``_anisotropic`` records whether any c differs from 1 (else the field-of-view
    weighting, a no-op, is skipped).
    """
    table = np.ascontiguousarray(
        np.array([[getattr(p, name) for name in _FIELDS] for p in params], dtype=float)
        .reshape(len(params), len(_FIELDS)).T)
    out = dict(zip(_FIELDS, table, strict=True))  # rows: contiguous (n,) views
    out["_anisotropic"] = bool(np.any(out["c"] != 1.0))
    return out


@functools.lru_cache(maxsize=16)
def _off_diagonal(n: int) -> np.ndarray:
    return ~np.eye(n, dtype=bool)


def _ellipse(r: np.ndarray, step: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Semi-minor axis b and its gradient w.r.t. r.

    Args:
        r: r_a - r_b, shape (..., 2).
        step: s_b e_b, shape (..., 2).

    Returns:
        b of shape (...) and grad_r b of shape (..., 2).
    """
    rn = np.linalg.norm(r, axis=-1)
    q = r - step
    qn = np.linalg.norm(q, axis=-1)
    s = np.linalg.norm(step, axis=-1)
    total = rn + qn
    b = 0.5 * np.sqrt(np.maximum(total**2 - s**2, _EPS))
    grad_total = r / np.maximum(rn, _EPS)[..., None] + q / np.maximum(qn, _EPS)[..., None]
    grad = (total / (4.0 * np.maximum(b, _EPS)))[..., None] * grad_total
    return b, grad


def agent_potential(r: np.ndarray, vb: np.ndarray, V0: float, sigma: float,
                    step_time: float) -> np.ndarray:
    """V(b(r)) for relative positions r (..., 2) and the other agent's velocities vb (..., 2)."""
    b, _ = _ellipse(np.asarray(r, float), np.asarray(vb, float) * step_time)
    return V0 * np.exp(-b / sigma)


def wall_potential(arena: Arena, xy: np.ndarray, U0: float, R: float) -> np.ndarray:
    """Sum over walls of U0 exp(-d / R) at points xy (n, 2); shape (n,)."""
    d, _ = arena.wall_distance(np.asarray(xy, float))
    return (U0 * np.exp(-d / R)).sum(axis=1)


def social_accelerations(
    positions: np.ndarray,
    velocities: np.ndarray,
    goals: np.ndarray,
    params: dict[str, np.ndarray],
    arena: Arena,
    ignore: np.ndarray | None = None,
) -> np.ndarray:
    """Social-force accelerations of every agent, shape (..., n, 2) [m/s^2].

    Args:
        positions, velocities, goals: shape (..., n, 2); leading dimensions are independent
            scenes (the dataset generator steps many episodes at once).
        params: per-agent parameters, arrays of shape (n,) or (..., n), keyed by field name.
        arena: the walls.
        ignore: (..., n) bool, agents that no longer repel anyone (arrived agents).

    Planar vectors are complex numbers (x + iy): for a handful of agents numpy's per-call
    overhead, not arithmetic, is the cost, and complex arrays halve the number of calls.
    """
    pos = np.asarray(positions, float)
    vel = np.asarray(velocities, float)
    goals = np.asarray(goals, float)
    n = pos.shape[-2]
    z = pos[..., 0] + 1j * pos[..., 1]  # (..., n)
    v = vel[..., 0] + 1j * vel[..., 1]
    to_goal = (goals[..., 0] + 1j * goals[..., 1]) - z
    e = to_goal / (np.abs(to_goal) + _EPS)
    acc = (params["v0"] * e - v) / params["tau_a"]

    # Agent repulsion, all (a, b) pairs at once: r = r_a - r_b, q = r - s_b e_b.
    step = v * params["step_time"]  # s_b e_b = v_b Delta t, shape (..., n)
    r = z[..., :, None] - z[..., None, :]  # (..., n, n), [a, b]
    q = r - step[..., None, :]
    rn = np.abs(r) + _EPS
    qn = np.abs(q) + _EPS
    total = rn + qn
    s2 = (step.real**2 + step.imag**2)[..., None, :]
    b = 0.5 * np.sqrt(np.maximum(total * total - s2, _EPS))
    sigma = params["sigma"][..., :, None]
    # -grad V = (V0 / sigma) exp(-b / sigma) grad b, grad b = total / (4 b) (r/|r| + q/|q|).
    mag = (params["V0"][..., :, None] / sigma) * np.exp(-b / sigma) * total / (4.0 * b + _EPS)
    f = mag * (r / rn + q / qn)
    mask = _off_diagonal(n)  # no self-repulsion
    if ignore is not None and ignore.any():
        mask = mask & ~np.asarray(ignore, bool)[..., None, :]
    f = f * mask
    if params.get("_anisotropic", True) and np.any(params["c"] != 1.0):
        c = np.broadcast_to(params["c"], z.shape)
        # Field of view: weight 1 when b lies ahead (e_a . (-f) >= |f| cos phi), else c.
        cos_phi = np.cos(params["phi"])[..., :, None]
        ahead = -(e.conj()[..., :, None] * f).real >= np.abs(f) * cos_phi
        f = np.where(ahead, f, c[..., :, None] * f)
    acc = acc + f.sum(axis=-1)

    # Walls: every wall's nearest point (distance d, unit normal from the wall into the arena).
    d, normal = arena.wall_distance_complex(z)
    R = params["R"][..., :, None]
    acc = acc + ((params["U0"][..., :, None] / R) * np.exp(-d / R) * normal).sum(axis=-1)
    out = np.empty(pos.shape)
    out[..., 0] = acc.real
    out[..., 1] = acc.imag
    return out


def capped_velocity(v: np.ndarray, acc: np.ndarray, dt: float, v_max: np.ndarray) -> np.ndarray:
    """v + acc dt scaled down to v_max where faster; shapes (..., 2), v_max (...)."""
    v_next = v + acc * dt
    speed = np.sqrt(v_next[..., 0] ** 2 + v_next[..., 1] ** 2) + _EPS
    return v_next * np.minimum(1.0, v_max / speed)[..., None]


class SocialForce:
    """Social-force policy for a group of agents (one call per control step for all of them).

    Args:
        arena: the workspace (its walls repel).
        params: one SocialForceParams per agent of the scene (length n), or one for all.
    """

    name = "sf"

    def __init__(self, arena: Arena, params: list[SocialForceParams] | SocialForceParams,
                 n_agents: int | None = None) -> None:
        if isinstance(params, SocialForceParams):
            if n_agents is None:
                raise ConfigError("n_agents is needed with a single SocialForceParams")
            params = [params] * n_agents
        self.arena = arena
        self.params = list(params)
        self._arrays = stack_params(self.params)
        self._kernel = scene_kernel(arena, self._arrays)

    def velocity_targets(self, obs: Observation, agents: np.ndarray) -> np.ndarray:
        """The capped velocities the model asks for at the end of this step, shape (m, 2)."""
        fast = self._compiled(obs, agents)
        if fast is not None:
            return fast[0]
        acc = social_accelerations(obs.positions, obs.velocities, obs.goals, self._arrays,
                                   self.arena, ignore=obs.absent)[agents]
        return capped_velocity(obs.velocities[agents], acc, obs.dt, self._arrays["v_max"][agents])

    def act(self, obs: Observation, agents: np.ndarray) -> PlanarForce:
        fast = self._compiled(obs, agents)
        if fast is not None:
            return PlanarForce(fast[1])
        v_next = self.velocity_targets(obs, agents)
        force = obs.masses[agents, None] * (v_next - obs.velocities[agents]) / obs.dt
        return PlanarForce(force)

    def scene_forces(self, positions: np.ndarray, velocities: np.ndarray, goals: np.ndarray,
                     absent: np.ndarray, agents: np.ndarray, masses: np.ndarray, dt: float
                     ) -> np.ndarray | None:
        """:meth:`act` from the scene's arrays, for loops that skip building an Observation:
        the forces (m, 2) [N] of ``agents``, or None where the compiled kernel does not apply
        (then call :meth:`act`). Arrays as in :class:`Observation` (``absent`` its
        ``absent``), float64, ``agents`` int64; bit for bit what :meth:`act` returns."""
        kernel = self._kernel
        if kernel is None or positions.shape != kernel.shape:
            return None
        return kernel.step(positions, velocities, goals, absent, agents, masses, dt)[1]

    def _compiled(self, obs: Observation, agents: np.ndarray) -> np.ndarray | None:
        """Velocities and forces (2, m, 2) from the compiled kernel (bit for bit the numpy
        path's), or None where it does not apply."""
        kernel = self._kernel
        pos = obs.positions
        if kernel is None or pos.shape != kernel.shape:
            return None
        vel, goals, masses, absent = obs.velocities, obs.goals, obs.masses, obs.absent
        if not (pos.dtype == vel.dtype == goals.dtype == masses.dtype == np.float64
                and absent.dtype == np.bool_):
            pos, vel, goals, masses = (f64(a) for a in (pos, vel, goals, masses))
            absent = np.ascontiguousarray(absent, dtype=np.bool_)
        if not isinstance(agents, np.ndarray) or agents.dtype != np.int64:
            agents = np.asarray(agents, dtype=np.int64)
        return kernel.step(pos, vel, goals, absent, agents, masses, float(obs.dt))


def scene_kernel(arena: Arena, arrays: dict[str, np.ndarray]) -> SceneSocialForce | None:
    """The compiled single-scene social force for these parameters (``stack_params``), or None
    where :func:`social_accelerations` must be used: the anisotropic field of view (some
    c != 1), arenas other than the atrium and the hallway, more than ``MAX_AGENTS`` agents.

    The kernel module (numba) is imported here, not with this module: dataset workers use only
    the batched numpy path and so never load numba (about 60 MB and 0.15 s per worker)."""
    from scn_mujoco.controllers._sf_kernel import MAX_AGENTS, SceneSocialForce

    n = len(arrays["v0"])
    if arrays.get("_anisotropic", True) or np.any(arrays["c"] != 1.0) or not 1 <= n <= MAX_AGENTS:
        return None
    if type(arena) is Atrium:
        return SceneSocialForce(arrays, atrium=True, radius=arena.radius)
    if type(arena) is Hallway:
        return SceneSocialForce(arrays, atrium=False,
                                half_sizes=(arena.length / 2, arena.width / 2),
                                normals=HALLWAY_NORMALS)
    return None


def make_policy(scenario: Any, agents: np.ndarray, robots: Any, options: dict) -> SocialForce:
    """Registry factory: one vectorised instance for all social-force agents of the scene
    (every agent's parameters from the scenario; no options)."""
    unknown = set(options) - {"dt"}
    if unknown:
        raise ConfigError(f"unknown option(s) for policy sf: {', '.join(sorted(unknown))}")
    return SocialForce(scenario.arena, list(scenario.sf_params))

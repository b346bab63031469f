"""Many social-force episodes in lock-step: the dataset generator's engine.

All episodes share one arena, agent count and robot model. Each has its own ``MjModel`` copy
(arrived agents are taken out of collision per episode) and ``MjData``. Every control step the
social force is computed for all episodes and agents in one vectorised call, and each episode's
physics advances ``substeps`` steps inside MuJoCo (``mj_step(..., nstep)``), so the per-step
Python cost is shared by the whole batch and the loop runs close to the bare physics rate.

Differences from :class:`scn_mujoco.sim.Simulator`, which records everything for one episode:
contacts are counted at control-step ends only, and MuJoCo warnings are checked once per episode
at its end (MuJoCo's warning counters accumulate, so none is missed); NaN states are checked every
control step. Arrivals, contacts and warnings use the same functions as the episode loop
(:mod:`scn_mujoco.recorder`); the batch loop has the ``leave`` arrival rule only. Both loops
apply the same forces, so a scenario gives the same trajectory in both (tested).
"""

from __future__ import annotations

import copy
import dataclasses
from collections.abc import Sequence

import mujoco
import numpy as np

from scn_mujoco.constants import TIME_LIMIT
from scn_mujoco.controllers.social_force import capped_velocity, social_accelerations, stack_params
from scn_mujoco.errors import ConfigError
from scn_mujoco.recorder import PhysicsMonitor, arrived_within, has_robot_contact
from scn_mujoco.robots import ACTUATOR_MOTOR, ACTUATOR_VELOCITY, RobotSpec
from scn_mujoco.scenarios import Scenario
from scn_mujoco.world import World


@dataclasses.dataclass(frozen=True)
class EpisodeResult:
    """One episode of a batch: positions (T + 1, n, 2) [m], arrival steps (n,) (-1: never)."""

    positions: np.ndarray
    arrival_steps: np.ndarray
    robot_contact_steps: int

    @property
    def n_steps(self) -> int:
        return int(self.positions.shape[0] - 1)


def run_social_force_batch(
    scenarios: Sequence[Scenario], robot: RobotSpec, *, max_steps: int | None = None
) -> list[EpisodeResult]:
    """Run every scenario with all agents on social force; returns one result per scenario."""
    if not scenarios:
        return []
    first = scenarios[0]
    n = first.n_agents
    if any(s.n_agents != n or s.arena != first.arena for s in scenarios):
        raise ConfigError("a batch needs scenarios of one arena and one agent count")
    if robot.actuator_kind not in (ACTUATOR_MOTOR, ACTUATOR_VELOCITY):
        raise ConfigError(
            f"the batch runner drives motor or velocity actuators, robot {robot.name!r} has"
            f" {robot.actuator_kind}"
        )
    world = World(first.arena, [robot] * n, first.starts, first.goals)
    dt = world.dt
    T = int(max_steps if max_steps is not None else round(TIME_LIMIT / dt))
    B = len(scenarios)
    idx = world.index
    body = idx.body
    slides = idx.dof[:, :2]
    acts = idx.actuator[:, :2].ravel()
    gear = world.model.actuator_gear[acts, 0]
    hinge_acts = idx.actuator[:, 2]
    hinge_acts = hinge_acts[hinge_acts >= 0]
    base_xy = world.model.body_pos[body, :2]
    collision_geoms = world.agent_collision_geoms  # per agent

    models = [copy.copy(world.model) for _ in range(B)]
    datas = [mujoco.MjData(m) for m in models]
    monitors = [PhysicsMonitor(d, f"scenario seed {s.seed}: ")
                for d, s in zip(datas, scenarios, strict=True)]
    goals = np.stack([s.goals for s in scenarios])  # (B, n, 2)
    params = stack_batch_params(scenarios)
    v_max = params["v_max"]
    mass = world.masses  # (n,)
    goal_radius = np.array([s.goal_radius for s in scenarios])[:, None]
    for d, s in zip(datas, scenarios, strict=True):
        d.qpos[idx.qpos[:, :2]] = s.starts - base_xy
        mujoco.mj_forward(world.model, d)

    positions = np.empty((T + 1, B, n, 2))
    vel = np.zeros((B, n, 2))
    for b, d in enumerate(datas):
        positions[0, b] = d.xpos[body, :2]
    arrived = arrived_within(positions[0], goals, goal_radius)
    arrival = np.where(arrived, 0, -1)
    running = ~arrived.all(axis=1)
    end_step = np.where(running, T, 0)
    contact_steps = np.zeros(B, dtype=np.int64)
    velocity_actuated = robot.actuator_kind == ACTUATOR_VELOCITY
    substeps = world.substeps
    for k in range(T):
        live = np.flatnonzero(running)
        if len(live) == 0:
            break
        pos = positions[k, live]
        acc = social_accelerations(pos, vel[live], goals[live],
                                   {key: (a[live] if isinstance(a, np.ndarray) else a)
                                    for key, a in params.items()},
                                   world.arena, ignore=arrived[live])
        v_next = capped_velocity(vel[live], acc, dt, v_max[live])
        v_next[arrived[live]] = 0.0  # arrived agents brake to rest and stay put
        if velocity_actuated:
            ctrl = v_next.reshape(len(live), -1)
        else:
            ctrl = (mass[None, :, None] * (v_next - vel[live]) / dt).reshape(len(live), -1)
        ctrl = ctrl / gear
        for j, b in enumerate(live):
            m, d = models[b], datas[b]
            d.ctrl[acts] = ctrl[j]
            d.ctrl[hinge_acts] = 0.0
            mujoco.mj_step(m, d, nstep=substeps)
            positions[k + 1, b] = d.xpos[body, :2]
            vel[b] = d.qvel[slides]
            if d.ncon:
                contact_steps[b] += has_robot_contact(d, idx.geom_agent)
        positions[k + 1, ~running] = positions[k, ~running]
        if not np.isfinite(positions[k + 1, live]).all():
            bad = live[~np.isfinite(positions[k + 1, live]).all(axis=(1, 2))][0]
            monitors[bad].check(k + 1, dt, finite=False)
        now = arrived_within(positions[k + 1], goals, goal_radius)
        newly = now & ~arrived & running[:, None]
        arrival[newly] = k + 1
        for b, a in zip(*np.nonzero(newly), strict=True):
            models[b].geom_contype[collision_geoms[a]] = 0
            models[b].geom_conaffinity[collision_geoms[a]] = 0
        arrived |= now & running[:, None]
        finished = running & arrived.all(axis=1)
        end_step[finished] = k + 1
        running &= ~finished
    for b, monitor in enumerate(monitors):  # counters accumulate: none is missed
        monitor.check(int(end_step[b]), dt, finite=True)
    return [
        EpisodeResult(
            positions=positions[: end_step[b] + 1, b].copy(),
            arrival_steps=arrival[b].astype(np.int64),
            robot_contact_steps=int(contact_steps[b]),
        )
        for b in range(B)
    ]


def stack_batch_params(scenarios: Sequence[Scenario]) -> dict[str, np.ndarray]:
    """Social-force parameters of a batch, arrays of shape (B, n) keyed by field name."""
    per = [stack_params(list(s.sf_params)) for s in scenarios]
    out = {key: np.stack([p[key] for p in per]) for key in per[0] if not key.startswith("_")}
    out["_anisotropic"] = any(p["_anisotropic"] for p in per)
    return out

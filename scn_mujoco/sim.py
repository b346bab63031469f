"""The episode loop: policies -> actuators -> MuJoCo substeps -> recorded trajectory.

Every control step (dt = 0.2 s) each policy is asked once for all of its agents that have not
arrived; forces go to the actuators directly, velocity commands through each robot's
:class:`~scn_mujoco.controllers.velocity.VelocityController` (mink IK) and the actuator driver.
MuJoCo then integrates ``dt / physics_timestep`` substeps. After every substep the contact list
is scanned (only when MuJoCo reports contacts) for robot-robot and robot-wall pairs.
Arrived agents brake to rest and stay put, and leave the scene: their footprints stop colliding
and other agents stop reacting to them (a parked robot would otherwise keep a neighbour whose
destination lies within a metre from ever reaching it). The episode ends when every
agent has arrived or at the time limit. A NaN state or any MuJoCo warning ends the run with
:class:`~scn_mujoco.errors.SimulationError`.
"""

from __future__ import annotations

from collections.abc import Sequence

import mujoco
import numpy as np

from scn_mujoco.constants import TIME_LIMIT
from scn_mujoco.controllers.actuation import ActuatorDriver
from scn_mujoco.controllers.base import Observation, PlanarForce, PlanarVelocity, Policy
from scn_mujoco.controllers.velocity import VelocityController
from scn_mujoco.errors import ConfigError, SimulationError
from scn_mujoco.recorder import warning_text
from scn_mujoco.robots import RobotSpec
from scn_mujoco.scenarios import Scenario
from scn_mujoco.trajectory import Trajectory
from scn_mujoco.world import World


class Simulator:
    """Runs one episode of ``world`` with one policy per agent.

    Args:
        world: the compiled scene (its starts and goals are the scenario's).
        policies: one policy per agent; agents sharing a policy object are commanded together.
        goal_radius: arrival radius [m].
        max_steps: time limit in control steps (default TIME_LIMIT / dt).
        scenario: optional, recorded in the trajectory (seed).
    """

    def __init__(
        self,
        world: World,
        policies: Sequence[Policy],
        *,
        goal_radius: float,
        max_steps: int | None = None,
        seed: int | None = None,
    ) -> None:
        if len(policies) != world.n_agents:
            raise ConfigError(f"{len(policies)} policies given for {world.n_agents} agents")
        self.world = world
        self.policies = list(policies)
        self.goal_radius = float(goal_radius)
        self.max_steps = int(max_steps if max_steps is not None else round(TIME_LIMIT / world.dt))
        if self.max_steps <= 0:
            raise ConfigError(f"max_steps must be positive, got {self.max_steps}")
        self.seed = seed
        groups: dict[int, list[int]] = {}
        for i, p in enumerate(self.policies):
            groups.setdefault(id(p), []).append(i)
        self.groups = [(self.policies[ids[0]], np.array(ids)) for ids in groups.values()]
        self.driver = ActuatorDriver(world)
        self._velocity_controllers: dict[int, VelocityController] = {}

    def _velocity_controller(self, agent: int) -> VelocityController:
        vc = self._velocity_controllers.get(agent)
        if vc is None:
            vc = VelocityController(self.world.robots[agent])
            self._velocity_controllers[agent] = vc
        return vc

    def run(self) -> Trajectory:
        w = self.world
        m, d = w.model, w.data
        n = w.n_agents
        w.reset()
        dt = w.dt
        idx = w.index
        T = self.max_steps
        positions = np.empty((T + 1, n, 2))
        velocities = np.empty((T + 1, n, 2))
        positions[0] = d.xpos[idx.body, :2]
        velocities[0] = d.qvel[idx.dof[:, :2]]
        arrived = np.linalg.norm(positions[0] - w.goals, axis=1) <= self.goal_radius
        arrival = np.where(arrived, 0, -1)
        contacts: list[tuple[int, int, int, float]] = []
        infos: dict[str, list] = {}
        info_owner: int | None = None
        geom_agent = idx.geom_agent
        is_wall = idx.is_wall
        substeps = w.substeps
        driver = self.driver
        masses = w.masses
        warnings = [d.warning[i] for i in range(len(d.warning))]  # views, read every step
        warn0 = sum(x.number for x in warnings)
        k = 0
        for k in range(T):
            obs = Observation(
                step=k,
                dt=dt,
                positions=positions[k],
                velocities=velocities[k],
                starts=w.starts,
                goals=w.goals,
                history=positions[: k + 1],
                arrived=arrived,
                masses=masses,
                radii=w.footprint_radii,
            )
            for policy, agents in self.groups:
                active = agents[~arrived[agents]]
                if len(active) == 0:
                    continue
                cmd = policy.act(obs, active)
                info = getattr(policy, "last_info", None)
                if info:
                    # The first reporting agent keeps plain names; any other gets a prefix.
                    owner = int(agents[0])
                    if info_owner is None:
                        info_owner = owner
                    prefix = "" if owner == info_owner else f"agent{owner}."
                    for key, value in info.items():
                        infos.setdefault(prefix + key, [None] * T)[k] = value
                if isinstance(cmd, PlanarForce):
                    driver.apply_forces(active, np.asarray(cmd.force, float), dt)
                elif isinstance(cmd, PlanarVelocity):
                    vel = np.asarray(cmd.velocity, float)
                    q = d.qpos[idx.qpos[active]]
                    targets = np.stack(
                        [self._velocity_controller(a).joint_velocities(q[j], vel[j], dt)
                         for j, a in enumerate(active)]
                    )
                    driver.set_velocity_targets(active, targets)
                else:
                    raise ConfigError(f"policy {policy.name!r} returned {type(cmd).__name__}")
            stopped = np.flatnonzero(arrived)
            if len(stopped):
                brake = -masses[stopped, None] * velocities[k][stopped] / dt
                driver.apply_forces(stopped, brake, dt)

            # Physics: substeps, contact scan after each one (cheap when ncon == 0).
            step_contacts: dict[tuple[int, int], float] = {}
            tracking = driver.needs_tracking
            chunk = driver.tracking_steps if tracking else 1
            done = 0
            while done < substeps:
                h = min(chunk, substeps - done)
                if tracking:  # feedback of actuators tracking velocity targets, every chunk
                    driver.update_tracking()
                mujoco.mj_step(m, d, nstep=h)
                done += h
                if d.ncon:
                    _scan_contacts(d, geom_agent, is_wall, step_contacts)
            warn = sum(x.number for x in warnings)
            if warn != warn0 or not np.isfinite(d.qpos).all():
                raise SimulationError(
                    f"MuJoCo reported an unstable state at control step {k + 1}"
                    f" (t = {(k + 1) * dt:.1f} s): {warning_text(d)}"
                )
            positions[k + 1] = d.xpos[idx.body, :2]
            velocities[k + 1] = d.qvel[idx.dof[:, :2]]
            for (a, b), depth in step_contacts.items():
                contacts.append((k + 1, a, b, depth))
            gap = positions[k + 1] - w.goals
            now = gap[:, 0] ** 2 + gap[:, 1] ** 2 <= self.goal_radius**2
            newly = now & ~arrived
            arrival[newly] = k + 1
            for a in np.flatnonzero(newly):
                w.set_collidable(int(a), False)
            arrived = arrived | now
            if arrived.all():
                k += 1
                break
        else:
            k = T
        extras = _collect_infos(infos, k)
        return Trajectory(
            positions=positions[: k + 1].copy(),
            velocities=velocities[: k + 1].copy(),
            starts=w.starts.copy(),
            goals=w.goals.copy(),
            dt=dt,
            arrival_steps=arrival.astype(np.int64),
            policies=[p.name for p in self.policies],
            contacts=np.array(contacts, dtype=float).reshape(-1, 4),
            arena=w.arena.name,
            goal_radius=self.goal_radius,
            seed=self.seed,
            robots=[r.name for r in w.robots],
            extras=extras,
        )


def _scan_contacts(
    d: mujoco.MjData, geom_agent: np.ndarray, is_wall: np.ndarray,
    out: dict[tuple[int, int], float],
) -> None:
    con = d.contact
    g = np.asarray(con.geom).reshape(-1, 2)
    depth = -np.asarray(con.dist).reshape(-1)
    a = geom_agent[g]
    for (a0, a1), (g0, g1), pen in zip(a, g, depth, strict=True):
        if a0 >= 0 and a1 >= 0 and a0 != a1:
            key = (int(min(a0, a1)), int(max(a0, a1)))
        elif a0 >= 0 and is_wall[g1]:
            key = (int(a0), -1)
        elif a1 >= 0 and is_wall[g0]:
            key = (int(a1), -1)
        else:
            continue
        if pen > out.get(key, -np.inf):
            out[key] = float(pen)


def _collect_infos(infos: dict[str, list], n_steps: int) -> dict[str, np.ndarray]:
    """Per-step policy diagnostics as arrays (steps without a value are NaN-filled)."""
    out: dict[str, np.ndarray] = {}
    for key, values in infos.items():
        values = values[:n_steps]
        sample = next((v for v in values if v is not None), None)
        if sample is None:
            continue
        shape = np.shape(sample)
        arr = np.full((n_steps, *shape), np.nan)
        for t, v in enumerate(values):
            if v is not None:
                arr[t] = v
        out[key] = arr
    return out


_WORLDS: dict[tuple, World] = {}
_MAX_CACHED_WORLDS = 8


def world_for(scenario: Scenario, robots: Sequence[RobotSpec]) -> World:
    """A compiled world for the scenario, reused across scenarios of the same arena and robots.

    Composing and compiling MJCF costs far more than a whole social-force episode, so worlds are
    cached per (arena, robots) and moved to each scenario's starts with ``World.place``.
    """
    key = (scenario.arena, tuple(r.path for r in robots))
    world = _WORLDS.get(key)
    if world is None:
        if len(_WORLDS) >= _MAX_CACHED_WORLDS:
            _WORLDS.pop(next(iter(_WORLDS)))
        world = World(scenario.arena, list(robots), scenario.starts, scenario.goals)
        _WORLDS[key] = world
    else:
        world.place(scenario.starts, scenario.goals)
    return world


def simulate(
    scenario: Scenario,
    policies: Sequence[Policy],
    robots: Sequence[RobotSpec],
    *,
    max_steps: int | None = None,
) -> Trajectory:
    """Run one episode of ``scenario`` (on a cached world, see :func:`world_for`)."""
    world = world_for(scenario, robots)
    sim = Simulator(world, policies, goal_radius=scenario.goal_radius, max_steps=max_steps,
                    seed=scenario.seed)
    return sim.run()

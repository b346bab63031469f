"""The episode loop: policies -> actuators -> MuJoCo substeps -> recorded trajectory.

Every control step (``world.dt``, 0.2 s by default) each policy is asked once for all of its
agents that have not arrived (agents whose command is given from outside, see
:meth:`Simulator.step`, are left out); forces go to the actuators directly, velocity commands
through each robot's :class:`~scn_mujoco.controllers.velocity.VelocityController` (mink IK) and
the actuator driver. MuJoCo then integrates ``dt / physics_timestep`` substeps. Every
substep's contact list is scanned for robot-robot and robot-wall pairs. Where no actuator
tracks a target inside the step, the substeps run as one ``mj_step(..., nstep)`` call from a
saved state (``mj_getState``, ``mjSTATE_INTEGRATION``) with MuJoCo's contact high-water mark
``data.maxuse_con`` zeroed; if it shows that some substep had contacts, the state is restored
and the step is redone one substep at a time with a scan after each (the same physics, bit for
bit, so the result does not depend on the path; contacts occur in a few % of steps).

Arrived agents brake to rest. What else they do is the arrival rule (``arrival``):

* ``leave`` (default): they leave the scene: their footprints stop colliding and other agents
  stop reacting to them (a parked robot would otherwise keep a neighbour whose destination lies
  within a metre from ever reaching it);
* ``stay``: they stay as parked obstacles: they keep colliding, the social force still repels
  from them (``Observation.left_scene`` stays False), and they brake to rest every step.

The episode ends when every agent has arrived or at the time limit. A NaN state or any MuJoCo
warning ends the run with :class:`~scn_mujoco.errors.SimulationError`.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import NamedTuple

import mujoco
import numpy as np

from scn_mujoco._loop_kernels import read_step
from scn_mujoco.arenas import Arena
from scn_mujoco.controllers.actuation import ActuatorDriver
from scn_mujoco.controllers.base import Command, Observation, PlanarForce, PlanarVelocity, Policy
from scn_mujoco.controllers.velocity import VelocityController
from scn_mujoco.errors import ConfigError
from scn_mujoco.recorder import PhysicsMonitor, Recorder, scan_contacts
from scn_mujoco.robots import RobotSpec
from scn_mujoco.scenarios import Scenario
from scn_mujoco.trajectory import ARRIVAL_RULES, Trajectory
from scn_mujoco.world import World

#: The state saved before a one-call step: everything the integration depends on.
_STATE = mujoco.mjtState.mjSTATE_INTEGRATION
#: No agents (an empty index array, shared; read-only).
_NO_AGENTS = np.zeros(0, dtype=np.int64)
_NO_AGENTS.flags.writeable = False
#: No contacts (shape (0, 3), shared; read-only).
_NO_CONTACTS = np.zeros((0, 3))
_NO_CONTACTS.flags.writeable = False


class StepResult(NamedTuple):
    """What one control step did.

    Attributes:
        step: the step just completed (1-based; the state is ``positions[step]``).
        contacts: pairs that touched during the step, shape (C, 3): (agent a, agent b or -1
            for a wall, deepest penetration [m]).
        arrived: agents that reached their goal in this step, indices, shape (m,).
        done: every agent has arrived.
        truncated: the time limit was reached before every agent arrived.
    """

    step: int
    contacts: np.ndarray
    arrived: np.ndarray
    done: bool
    truncated: bool


class Simulator:
    """Runs one episode of ``scenario`` in ``world`` with one policy per agent.

    Use :meth:`run` for a whole episode, or :meth:`reset`, then :meth:`observation` and
    :meth:`step` until :attr:`done` or :attr:`truncated`, then :meth:`trajectory`.

    Args:
        world: the compiled scene (placed at the scenario's starts and goals on reset).
        policies: one policy per agent; agents sharing a policy object are commanded together.
        scenario: starts, goals, goal radius and seed of the episode.
        max_steps: time limit in control steps (default ``TIME_LIMIT / dt``).
        arrival: arrival rule, ``leave`` or ``stay`` (see the module docstring).
        policy_names: names recorded in the trajectory (default each policy's ``name``).
        policy_labels: how errors name each agent's policy: as it was asked for (a registry
            name or import path; default ``policy_names``), with its own ``name`` where that
            differs.
        substep_scan: always step and scan substep by substep (the reference for the one-call
            path; same trajectory and contacts, slower).
    """

    def __init__(
        self,
        world: World,
        policies: Sequence[Policy],
        scenario: Scenario,
        *,
        max_steps: int | None = None,
        arrival: str = "leave",
        policy_names: Sequence[str] | None = None,
        policy_labels: Sequence[str] | None = None,
        substep_scan: bool = False,
    ) -> None:
        from scn_mujoco.constants import TIME_LIMIT

        if len(policies) != world.n_agents or scenario.n_agents != world.n_agents:
            raise ConfigError(f"{len(policies)} policies and a scenario of {scenario.n_agents}"
                              f" agents given for a world of {world.n_agents}")
        if arrival not in ARRIVAL_RULES:
            raise ConfigError(f"unknown arrival rule {arrival!r}; choose from:"
                              f" {', '.join(ARRIVAL_RULES)}")
        self.world = world
        self.scenario = scenario
        self.policies = list(policies)
        self.policy_names = list(policy_names) if policy_names is not None else [
            p.name for p in self.policies]
        self.goal_radius = float(scenario.goal_radius)
        self.max_steps = int(max_steps if max_steps is not None else round(TIME_LIMIT / world.dt))
        if self.max_steps <= 0:
            raise ConfigError(f"max_steps must be positive, got {self.max_steps}")
        self.arrival_rule = arrival
        groups: dict[int, list[int]] = {}
        for i, p in enumerate(self.policies):
            groups.setdefault(id(p), []).append(i)
        self.groups = [(self.policies[ids[0]], np.array(ids)) for ids in groups.values()]
        labels = self.policy_names if policy_labels is None else list(policy_labels)
        self._returned: dict[int, str] = {}  # the start of a bad command's error, per policy
        for p, ids in self.groups:
            label = str(labels[int(ids[0])])
            own = getattr(p, "name", label)
            self._returned[id(p)] = (f"policy {label!r} returned" if own == label else
                                     f"policy {label!r} (named {own!r}) returned")
        self.driver = ActuatorDriver(world)
        self.substep_scan = bool(substep_scan)
        self._state = np.empty(mujoco.mj_stateSize(world.model, _STATE))
        self.fast_steps = 0  # control steps run as one mj_step(nstep) call
        self._velocity_controllers: dict[int, VelocityController] = {}
        self.monitor = PhysicsMonitor(world.data)
        self.recorder = Recorder(world.n_agents, self.max_steps, scenario.goals,
                                 self.goal_radius)
        self.k = 0
        self._obs: Observation | None = None
        self._started = False
        # Hot-loop constants: views made once (each MjData attribute access builds a new
        # array), index arrays, and per-arrival-state caches (rebuilt when an agent arrives).
        d, idx = world.data, world.index
        self._xpos, self._qvel, self._qpos = d.xpos, d.qvel, d.qpos
        # The warning counters as one array: kept where it is a view of the MjData (else None:
        # read afresh every step).
        numbers = d.warning.number
        self._warnings = (numbers if numbers.ctypes.data == d.warning.number.ctypes.data
                          else None)
        self._body = np.ascontiguousarray(idx.body, dtype=np.int64)
        self._slides = np.ascontiguousarray(idx.dof[:, :2], dtype=np.int64)
        self._goal_r2 = float(np.square(self.goal_radius))
        self._goals = np.ascontiguousarray(scenario.goals, dtype=float)
        self._newly = np.zeros(world.n_agents, dtype=bool)
        self._stay_left = np.zeros(world.n_agents, dtype=bool)
        self._stay_left.flags.writeable = False
        self._active: list[tuple[Policy, np.ndarray, np.ndarray, object]] | None = None
        # Policies that take the scene's arrays directly (``scene_forces``, the social force):
        # only where the arrays have the dtypes it needs and the robots are motor-driven.
        arrays_ok = (world.goals.dtype == np.float64 and world.masses.dtype == np.float64
                     and self.driver.motors_only)
        self._scene_forces = [getattr(p, "scene_forces", None) if arrays_ok else None
                              for p, _ in self.groups]
        self._stopped = _NO_AGENTS
        self._neg_mass = np.zeros((0, 1))
        self._all_arrived = False

    def _velocity_controller(self, agent: int) -> VelocityController:
        vc = self._velocity_controllers.get(agent)
        if vc is None:
            vc = VelocityController(self.world.robots[agent])
            self._velocity_controllers[agent] = vc
        return vc

    # -- stepping ------------------------------------------------------------------------------
    def reset(self) -> Observation:
        """Back to the scenario's starts, at rest; returns the first observation."""
        w = self.world
        w.place(self.scenario.starts, self.scenario.goals)
        self.monitor.rebase()
        idx = w.index
        d = w.data
        self.recorder.start(d.xpos[idx.body, :2], d.qvel[idx.dof[:, :2]])
        self.k = 0
        self._obs = None
        self._started = True
        self._arrivals_changed()
        return self.observation()

    def _arrivals_changed(self) -> None:
        """Rebuild what depends on who has arrived: each policy's active agents, the agents
        that brake, whether all have arrived."""
        arrived = self.recorder.arrived
        self._active = [(p, agents, agents[~arrived[agents]].astype(np.int64), fast)
                        for (p, agents), fast in zip(self.groups, self._scene_forces,
                                                     strict=True)]
        self._stopped = np.flatnonzero(arrived)
        self._neg_mass = -self.world.masses[self._stopped, None]
        self._all_arrived = bool(arrived.all())

    def _left_scene(self) -> np.ndarray:
        """The agents the others no longer react to, (n,) bool: the arrived ones under
        ``leave``, none under ``stay``."""
        return self.recorder.arrived if self.arrival_rule == "leave" else self._stay_left

    @property
    def started(self) -> bool:
        """Whether :meth:`reset` has been called (the loop has state)."""
        return self._started

    @property
    def arrived(self) -> np.ndarray:
        """Whether each agent has reached its goal region, shape (n,)."""
        return self.recorder.arrived

    @property
    def done(self) -> bool:
        """Every agent has arrived."""
        return self._all_arrived if self._started else bool(self.recorder.arrived.all())

    @property
    def truncated(self) -> bool:
        """The time limit was reached before every agent arrived."""
        return self.k >= self.max_steps and not self.done

    def observation(self) -> Observation:
        """What the policies see at the current step (the scene, world frame)."""
        if not self._started:
            raise ConfigError("call reset() before observing or stepping (Episode or Simulator)")
        if self._obs is None or self._obs.step != self.k:
            w, rec, k = self.world, self.recorder, self.k
            arrived = rec.arrived
            # read-only views: a policy's in-place slip (``g = obs.goals[a]; g -= ...``) would
            # otherwise move the simulator's goals or rewrite the recorded trajectory
            self._obs = Observation(
                step=k,
                dt=w.dt,
                positions=_read_only(rec.positions[k]),
                velocities=_read_only(rec.velocities[k]),
                starts=_read_only(w.starts),
                goals=_read_only(w.goals),
                history=_read_only(rec.positions[: k + 1]),
                arrived=_read_only(arrived),
                masses=_read_only(w.masses),
                radii=_read_only(w.footprint_radii),
                left_scene=_read_only(self._left_scene()),
            )
        return self._obs

    def step(self, overrides: Mapping[int, Command] | None = None) -> StepResult:
        """One control step.

        Args:
            overrides: agent -> command for that one agent (``PlanarVelocity`` of shape (3,) or
                (1, 3), or ``PlanarForce`` of shape (2,) or (1, 2)); it replaces the agent's
                policy, which is not asked for it. Ignored for agents that have arrived.

        Returns:
            The step's contacts and arrivals, and whether the episode is over.
        """
        if not self._started:
            raise ConfigError("step() before reset(): reset() the episode first")
        if self.done or self.truncated:
            raise ConfigError("the episode is over; reset() it to run again")
        if overrides is not None and not isinstance(overrides, Mapping):
            raise ConfigError(f"overrides must be a dict {{agent index: command}}, got a"
                              f" {type(overrides).__name__}")
        w = self.world
        d = w.data
        k = self.k
        dt = w.dt
        rec = self.recorder
        driver = self.driver
        if overrides:
            self._act_with_overrides(self.observation(), overrides)
        else:
            absent = None
            for policy, agents, active, fast in self._active:
                if len(active) == 0:
                    continue
                if fast is not None:  # the scene's arrays, no Observation (same forces)
                    if absent is None:
                        absent = self._left_scene()
                    force = fast(rec.positions[k], rec.velocities[k], w.goals, absent, active,
                                 w.masses, dt)
                    if force is not None:
                        driver.apply_forces(active, force, dt)
                        continue
                cmd = policy.act(self.observation(), active)
                info = getattr(policy, "last_info", None)
                if info:
                    rec.log_info(k, int(agents[0]), info)
                self._apply(self._returned[id(policy)], cmd, active)
        stopped = self._stopped
        if len(stopped):  # -m v / dt
            driver.apply_brakes(stopped, self._neg_mass, rec.velocities[k], dt)

        # Physics: all substeps in one call unless some substep had contacts (then redone from
        # the saved state with a scan after each substep; see the module docstring).
        step_contacts: dict[tuple[int, int], float] = {}
        tracking = driver.needs_tracking
        done = 0
        m = w.model
        if not tracking and not self.substep_scan:
            mujoco.mj_getState(m, d, self._state, _STATE)
            d.maxuse_con = 0
            mujoco.mj_step(m, d, nstep=w.substeps)
            if d.maxuse_con == 0:
                done = w.substeps
                self.fast_steps += 1
            else:
                mujoco.mj_setState(m, d, self._state, _STATE)
        if done < w.substeps:
            self._substeps(done, tracking, step_contacts)
        # State, checks and arrivals in one compiled pass (rows of the recorder written in place).
        newly = self._newly
        counters = self._warnings if self._warnings is not None else d.warning.number
        finite, warnings, n_new = read_step(
            self._xpos, self._qvel, self._qpos, counters, self._body,
            self._slides, rec.positions, rec.velocities, k + 1, self._goals, self._goal_r2,
            rec.arrived, newly)
        if not finite or warnings != self.monitor.baseline:
            self.monitor.check(k + 1, dt)  # raises SimulationError
        self.k = k + 1
        if n_new:
            rec.commit(k + 1, newly.copy(), step_contacts)
            arrived_now = np.flatnonzero(newly)
            if self.arrival_rule == "leave":
                for a in arrived_now:
                    w.set_collidable(int(a), False)
            self._arrivals_changed()
        else:
            rec.commit(k + 1, None, step_contacts)
            arrived_now = _NO_AGENTS
        if step_contacts:
            contacts = np.array([(a, b, depth) for (a, b), depth in step_contacts.items()],
                                dtype=float).reshape(-1, 3)
        else:
            contacts = _NO_CONTACTS
        done_now = self._all_arrived
        return StepResult(k + 1, contacts, arrived_now, done_now,
                          k + 1 >= self.max_steps and not done_now)

    def _act_with_overrides(self, obs: Observation, overrides: Mapping[int, Command]) -> None:
        """Ask the policies for the agents without an override, then apply the overrides."""
        arrived = self.recorder.arrived
        n = len(arrived)
        for a in overrides:
            if isinstance(a, bool) or not isinstance(a, int | np.integer) or not 0 <= a < n:
                raise ConfigError(f"override for agent {a!r}: agents are the integers 0.."
                                  f"{n - 1}")
        external = np.array(sorted(int(a) for a in overrides), dtype=int)
        for policy, agents in self.groups:
            active = agents[~arrived[agents]]
            active = active[~np.isin(active, external)]
            if len(active) == 0:
                continue
            cmd = policy.act(obs, active)
            info = getattr(policy, "last_info", None)
            if info:
                self.recorder.log_info(self.k, int(agents[0]), info)
            self._apply(self._returned[id(policy)], cmd, active)
        for a in external:
            if not arrived[a]:
                self._apply(f"the override for agent {a} is", overrides[int(a)], np.array([a]))

    def _substeps(self, done: int, tracking: bool, step_contacts: dict) -> None:
        """The rest of the control step from substep ``done``, one chunk at a time, with the
        contact scan after each (chunks of ``tracking_steps`` where actuators track targets)."""
        w, d, driver = self.world, self.world.data, self.driver
        idx = w.index
        m = w.model
        chunk = driver.tracking_steps if tracking else 1
        while done < w.substeps:
            h = min(chunk, w.substeps - done)
            if tracking:  # feedback of actuators tracking velocity targets, every chunk
                driver.update_tracking()
            mujoco.mj_step(m, d, nstep=h)
            done += h
            if d.ncon:
                scan_contacts(d, idx.geom_agent, idx.is_wall, step_contacts)

    def _apply(self, who: str, cmd: object, agents: np.ndarray) -> None:
        """Hand a command to the driver; ``who`` starts any error ("policy 'x' returned")."""
        w = self.world
        if isinstance(cmd, PlanarForce):
            self.driver.apply_forces(agents, checked_command(who, cmd, agents), w.dt)
        elif isinstance(cmd, PlanarVelocity):
            vel = checked_command(who, cmd, agents)
            q = w.data.qpos[w.index.qpos[agents]]
            targets = np.stack(
                [self._velocity_controller(a).joint_velocities(q[j], vel[j], w.dt)
                 for j, a in enumerate(agents)]
            )
            self.driver.set_velocity_targets(agents, targets)
        else:
            raise ConfigError(f"{who} {type(cmd).__name__}, not a PlanarForce or "
                              "PlanarVelocity")

    def trajectory(self) -> Trajectory:
        """The episode so far (the whole episode once done or truncated)."""
        w, sc = self.world, self.scenario
        return self.recorder.trajectory(
            starts=w.starts.copy(),
            dt=w.dt,
            policies=list(self.policy_names),
            arena=w.arena.name,
            radii=w.footprint_radii.copy(),
            outline=_outline(w.arena),
            seed=sc.seed,
            robots=[r.name for r in w.robots],
            arrival_rule=self.arrival_rule,
        )

    def run(self) -> Trajectory:
        """Reset and run the whole episode; returns its trajectory."""
        self.reset()
        while not (self.done or self.truncated):
            self.step()
        return self.trajectory()


def _read_only(a: np.ndarray) -> np.ndarray:
    """A view of ``a`` that cannot be written through (``a`` itself stays writable)."""
    v = a.view()
    v.flags.writeable = False
    return v


def checked_command(who: str, cmd: Command, agents: np.ndarray) -> np.ndarray:
    """A command as a float array of shape (m, 3) or (m, 2), finite; ConfigError starting with
    ``who`` otherwise ("policy 'x' returned": a plug-in's mistake is not the simulator's)."""
    velocity = isinstance(cmd, PlanarVelocity)
    raw = cmd.velocity if velocity else cmd.force
    what, width = ("PlanarVelocity", 3) if velocity else ("PlanarForce", 2)
    try:
        arr = np.asarray(raw)
        if arr.dtype.kind not in "iuf":  # (strings would convert, "1" -> 1.0; True -> 1 m/s)
            raise TypeError
        arr = arr.astype(float, copy=False)
    except (TypeError, ValueError):
        raise ConfigError(f"{who} a {what} that is not numbers: {raw!r:.80}") from None
    m = len(agents)
    if arr.shape != (m, width) and not (m == 1 and arr.shape == (width,)):
        raise ConfigError(f"{who} a {what} of shape {arr.shape} for {m} agent"
                          f"{'s' if m != 1 else ''}; expected ({m}, {width})")
    if not np.isfinite(arr).all():
        raise ConfigError(f"{who} a {what} with NaN or infinite values for agents "
                          f"{agents.tolist()}")
    return arr.reshape(m, width)


_OUTLINES: dict = {}


def _outline(arena: Arena) -> np.ndarray:
    """``arena.outline()`` (a copy; computed once per arena)."""
    try:
        outline = _OUTLINES.get(arena)
    except TypeError:  # an unhashable arena
        return arena.outline()
    if outline is None:
        if len(_OUTLINES) >= 16:
            _OUTLINES.clear()
        outline = _OUTLINES[arena] = arena.outline()
    return outline.copy()


_WORLDS: dict[tuple, World] = {}
_MAX_CACHED_WORLDS = 8


def world_for(scenario: Scenario, robots: Sequence[RobotSpec], *,
              colours: np.ndarray | None = None, dt: float | None = None,
              physics_timestep: float | None = None) -> World:
    """A compiled world for the scenario, reused across scenarios of the same arena and robots.

    Composing and compiling MJCF costs far more than a whole social-force episode, so worlds are
    cached per (arena, robots, colours, timing, goal radius) and moved to each scenario's starts
    with ``World.place``. A cached world is shared: one episode at a time.
    """
    from scn_mujoco.constants import DT, PHYSICS_TIMESTEP

    dt = DT if dt is None else dt
    physics_timestep = PHYSICS_TIMESTEP if physics_timestep is None else physics_timestep
    key = (scenario.arena, tuple(r.path for r in robots),
           None if colours is None else np.asarray(colours, float).tobytes(),
           dt, physics_timestep, scenario.goal_radius)
    world = _WORLDS.get(key)
    if world is None:
        if len(_WORLDS) >= _MAX_CACHED_WORLDS:
            _WORLDS.pop(next(iter(_WORLDS)))
        world = World(scenario.arena, list(robots), scenario.starts, scenario.goals,
                      colours=colours, dt=dt, physics_timestep=physics_timestep,
                      goal_radius=scenario.goal_radius)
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
    arrival: str = "leave",
) -> Trajectory:
    """Run one episode of ``scenario`` (on a cached world, see :func:`world_for`)."""
    world = world_for(scenario, robots)
    return Simulator(world, policies, scenario, max_steps=max_steps, arrival=arrival).run()

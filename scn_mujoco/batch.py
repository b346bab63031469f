"""Many social-force episodes in lock-step: the dataset generator's engine.

All episodes share one arena, agent count and robot model, and one compiled world
(:class:`BatchRunner`, kept per process by :func:`run_social_force_batch`): one ``MjModel``
whose collision switches are set per episode before it steps (arrived agents are taken out of
collision per episode), and a pool of ``MjData`` reset and reused from call to call. Episodes run
in lanes of at most :data:`LANES` at a time (bounding memory); every control step the social force
is computed for all episodes and agents of a lane in one vectorised call, and each episode's
physics advances ``substeps`` steps inside MuJoCo (``mj_step(..., nstep)``), so the per-step
Python cost is shared by the lane and the loop runs close to the bare physics rate. Episodes
evolve independently, so results do not depend on the lane size or on what ran before.

Differences from :class:`scn_mujoco.sim.Simulator`, which records everything for one episode:
contacts are counted at control-step ends only, and MuJoCo warnings are checked once per episode
at its end (MuJoCo's warning counters accumulate, so none is missed); NaN states are checked every
control step. Arrivals, contacts and warnings use the same functions as the episode loop
(:mod:`scn_mujoco.recorder`); the batch loop has the ``leave`` arrival rule only. Both loops
apply the same forces, so a scenario gives the same trajectory in both (tested).

Exploration (``explore = p > 0``, datasets with counterfactual actions, issue 11): at every
control step each agent that is neither arrived nor already exploring starts, with probability
p, an *exploration*: for the next T_f control steps it is commanded one of the SCN planner's
candidate actions instead of its social force, a heading drawn uniformly from the planner's
:data:`~scn_mujoco.constants.N_ACTIONS` headings around the direction from its position to its
goal, at the planner's speed (capped at the agent's v_max). The other agents react by social
force as usual. So on the windows whose action starts with an exploration, the planning agent's
action is drawn independently of the context, which social-force data alone never gives. The
draws of an episode come from its own generator, seeded by (:data:`EXPLORE_STREAM`, scenario
seed), one uniform and one heading index per (control step, agent), so an episode's exploration
does not depend on the lane it runs in. ``explore = 0`` draws nothing: the loop is the plain
social-force loop, bit for bit.

Forced actions (``forced``, the counterfactual branches of
``scripts/counterfactual_braids.py``): instead of random draws, one scheduled exploration per
episode, ``(k, a, j)``: agent a executes candidate action j from control step k (if it has not
arrived by then). Social force is deterministic, so branches of one scenario that differ only in
j are identical up to step k and differ only by the action afterwards.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence

import mujoco
import numpy as np

from scn_mujoco.constants import ACTION_SPEED, N_ACTIONS, T_F, TIME_LIMIT
from scn_mujoco.controllers.social_force import capped_velocity, social_accelerations, stack_params
from scn_mujoco.errors import ConfigError
from scn_mujoco.recorder import PhysicsMonitor, arrived_within, has_robot_contact
from scn_mujoco.robots import ACTUATOR_MOTOR, ACTUATOR_VELOCITY, RobotSpec
from scn_mujoco.scenarios import Scenario
from scn_mujoco.world import World

#: Episodes stepped in lock-step at a time (one MjData each, ~0.5 MB for 4 discs).
LANES = 64
#: Compiled worlds kept per process by :func:`run_social_force_batch`.
_MAX_RUNNERS = 4
#: First entropy word of an episode's exploration generator (the scenario seed is the second).
EXPLORE_STREAM = 0x5C4E


@dataclasses.dataclass(frozen=True)
class EpisodeResult:
    """One episode of a batch: positions (T + 1, n, 2) [m], arrival steps (n,) (-1: never)."""

    positions: np.ndarray
    arrival_steps: np.ndarray
    robot_contact_steps: int
    #: with ``record_controls``: (K, nu) actuator controls of each step (else None)
    controls: np.ndarray | None = None
    #: with ``record_controls``: (K,) collision switches of each step (bit a: agent a out)
    switch_keys: np.ndarray | None = None
    #: with ``explore > 0``: (K, n) bool, True where agent a started an exploration at control
    #: step k (its positions k + 1 .. k + T_f come from it); else None
    explore_starts: np.ndarray | None = None

    @property
    def n_steps(self) -> int:
        return int(self.positions.shape[0] - 1)


def check_batch_robot(robot: RobotSpec, option: str | None = None) -> None:
    """ConfigError, naming ``option``, unless the batch runner (datasets) can drive ``robot``:
    it sets one control per 0.2 s step, which motor and velocity actuators take as they are;
    a position actuator needs the reference moved inside the step (the ActuatorDriver of
    ``run``, ``evaluate`` and the environments does that, the batch runner does not)."""
    if robot.actuator_kind not in (ACTUATOR_MOTOR, ACTUATOR_VELOCITY):
        where = f"{option}: " if option else ""
        raise ConfigError(
            f"{where}robot {robot.name} ({robot.path}) has {robot.actuator_kind} actuators on"
            " its slides; datasets are generated with motor or velocity actuators only (run,"
            " evaluate and the environments drive position actuators too)")


class BatchRunner:
    """Runs social-force episodes of one arena, agent count and robot on one compiled world.

    Args:
        scenario: any scenario of the arena and agent count (composes the world).
        robot: the robot model of every agent (motor or velocity actuators).
        lanes: episodes stepped together at most (memory: one ``MjData`` per lane).
    """

    def __init__(self, scenario: Scenario, robot: RobotSpec, lanes: int = LANES) -> None:
        check_batch_robot(robot)
        if lanes < 1:
            raise ConfigError(f"lanes must be positive, got {lanes}")
        self.arena = scenario.arena
        self.n = scenario.n_agents
        self.robot = robot
        self.lanes = int(lanes)
        self.world = World(scenario.arena, [robot] * self.n, scenario.starts, scenario.goals)
        w = self.world
        idx = w.index
        m = w.model
        self._acts = idx.actuator[:, :2].ravel()
        self._gear = m.actuator_gear[self._acts, 0]
        self._base_xy = m.body_pos[idx.body, :2]
        # Collision switches: all collidable, and with agent a's footprint off (per agent).
        self._contype = m.geom_contype.copy()
        self._conaffinity = m.geom_conaffinity.copy()
        self._switches: dict[int, tuple[np.ndarray, np.ndarray]] = {}
        self._bits = 1 << np.arange(self.n)
        self._datas: list[mujoco.MjData] = []
        self._views: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []
        # Flat indices of the bases' (x, y) in xpos and of the slide joints in qvel.
        self._xy_flat = (idx.body[:, None] * 3 + np.arange(2)).ravel()
        self._slides_flat = idx.dof[:, :2].ravel()

    def _data(self, j: int) -> mujoco.MjData:
        while len(self._datas) <= j:
            d = mujoco.MjData(self.world.model)
            self._datas.append(d)
            # Views made once (each attribute access builds a new array).
            self._views.append((d.ctrl, d.xpos.reshape(-1), d.qvel))
        return self._datas[j]

    def run(self, scenarios: Sequence[Scenario], max_steps: int | None = None, *,
            record_controls: bool = False, explore: float = 0.0,
            forced: Sequence[tuple[int, int, int]] | None = None) -> list[EpisodeResult]:
        """Run every scenario (of this runner's arena and n); one result per scenario.

        ``record_controls`` also returns each episode's controls and collision switches per
        step (what :meth:`replay` needs to redo its physics). ``explore``: the probability per
        control step and agent of starting an exploration (module doc); 0 is plain social force.
        ``forced``: one ``(step k, agent a, candidate j)`` per scenario instead (module doc).
        """
        if any(s.n_agents != self.n or s.arena != self.arena for s in scenarios):
            raise ConfigError("a batch needs scenarios of one arena and one agent count")
        check_explore(explore)
        T = int(max_steps if max_steps is not None else round(TIME_LIMIT / self.world.dt))
        if forced is not None:
            _check_forced(forced, len(scenarios), T, self.n, explore)
        out: list[EpisodeResult] = []
        for s0 in range(0, len(scenarios), self.lanes):
            lane = slice(s0, s0 + self.lanes)
            out.extend(self._run_lane(scenarios[lane], T, record_controls, explore,
                                      None if forced is None else forced[lane]))
        return out

    def replay(self, scenario: Scenario, result: EpisodeResult) -> np.ndarray:
        """Redo an episode's physics from its recorded controls, one ``mj_step(nstep)`` per
        control step and nothing else (the physics limit of the loop); returns the final base
        positions (n, 2) [m]."""
        if result.controls is None or result.switch_keys is None:
            raise ConfigError("replay needs a result run with record_controls=True")
        m = self.world.model
        d = self._data(0)
        idx = self.world.index
        mujoco.mj_resetData(m, d)
        d.qpos[idx.qpos[:, :2]] = scenario.starts - self._base_xy
        mujoco.mj_forward(m, d)
        substeps = self.world.substeps
        loaded = -1
        for c, key in zip(result.controls, result.switch_keys.tolist(), strict=True):
            if key != loaded:
                loaded = key
                self._set_collisions(key)
            d.ctrl[:] = c
            mujoco.mj_step(m, d, nstep=substeps)
        self._set_collisions(0)
        return d.xpos[idx.body, :2].copy()

    def _set_collisions(self, key: int) -> None:
        """Load one episode's collision switches: agent a out of collision where bit a of
        ``key`` is set (its arrived agents)."""
        switches = self._switches.get(key)
        if switches is None:
            contype, conaffinity = self._contype.copy(), self._conaffinity.copy()
            for a in range(self.n):
                if key >> a & 1:
                    contype[self.world.agent_collision_geoms[a]] = 0
                    conaffinity[self.world.agent_collision_geoms[a]] = 0
            switches = self._switches[key] = (contype, conaffinity)
        m = self.world.model
        m.geom_contype[:] = switches[0]
        m.geom_conaffinity[:] = switches[1]

    def _run_lane(self, scenarios: Sequence[Scenario], T: int, record: bool,
                  explore: float = 0.0, forced: Sequence[tuple[int, int, int]] | None = None
                  ) -> list[EpisodeResult]:
        w = self.world
        m = w.model
        dt = w.dt
        n = self.n
        B = len(scenarios)
        idx = w.index
        body = idx.body
        datas = [self._data(j) for j in range(B)]
        self._set_collisions(0)
        for d, s in zip(datas, scenarios, strict=True):
            mujoco.mj_resetData(m, d)
            d.qpos[idx.qpos[:, :2]] = s.starts - self._base_xy
            mujoco.mj_forward(m, d)
        monitors = [PhysicsMonitor(d, f"scenario seed {s.seed}: ")
                    for d, s in zip(datas, scenarios, strict=True)]
        goals = np.stack([s.goals for s in scenarios])  # (B, n, 2)
        params = stack_batch_params(scenarios)
        v_max = params["v_max"]
        mass = w.masses  # (n,)
        goal_radius = np.array([s.goal_radius for s in scenarios])[:, None]

        positions = np.empty((T + 1, B, n, 2))
        vel = np.zeros((B, n, 2))
        for b, d in enumerate(datas):
            positions[0, b] = d.xpos[body, :2]
        arrived = arrived_within(positions[0], goals, goal_radius)
        arrival = np.where(arrived, 0, -1)
        running = ~arrived.all(axis=1)
        end_step = np.where(running, T, 0)
        contact_steps = np.zeros(B, dtype=np.int64)
        velocity_actuated = self.robot.actuator_kind == ACTUATOR_VELOCITY
        substeps = w.substeps
        ctrl_full = np.zeros((B, m.nu))  # hinge actuators stay at 0
        views = self._views
        xy_flat, slides_flat = self._xy_flat, self._slides_flat
        pos_flat = positions.reshape(T + 1, B, n * 2)
        ctrl_log = np.zeros((T, B, m.nu)) if record else None
        key_log = np.zeros((T, B), dtype=np.int64) if record else None
        vel_flat = vel.reshape(B, n * 2)
        explorer = (_Exploration(scenarios, T, n, v_max, explore, forced)
                    if explore > 0 or forced is not None else None)
        loaded = 0  # the collision switches loaded in the model (bits: agents out)
        for k in range(T):
            live = np.flatnonzero(running)
            if len(live) == 0:
                break
            pos = positions[k, live]
            acc = social_accelerations(pos, vel[live], goals[live],
                                       {key: (a[live] if isinstance(a, np.ndarray) else a)
                                        for key, a in params.items()},
                                       w.arena, ignore=arrived[live])
            v_next = capped_velocity(vel[live], acc, dt, v_max[live])
            if explorer is not None:
                explorer.override(k, live, pos, goals[live], arrived[live], v_next)
            v_next[arrived[live]] = 0.0  # arrived agents brake to rest and stay put
            if velocity_actuated:  # (the actuator's length is gear x the joint's coordinate)
                ctrl = v_next.reshape(len(live), -1) * self._gear
            else:  # (a motor's force is the joint's over its gear)
                ctrl = (mass[None, :, None] * (v_next - vel[live]) / dt).reshape(len(live), -1)
                ctrl = ctrl / self._gear
            ctrl_full[:len(live), self._acts] = ctrl
            keys = (arrived[live] @ self._bits).tolist()
            # Episodes with the same switches step one after another (they are independent).
            for j in sorted(range(len(live)), key=keys.__getitem__):
                b = live[j]
                d = datas[b]
                ctrl_v, xpos_v, qvel_v = views[b]
                if keys[j] != loaded:
                    loaded = keys[j]
                    self._set_collisions(loaded)
                ctrl_v[:] = ctrl_full[j]
                if record:
                    ctrl_log[k, b] = ctrl_full[j]
                    key_log[k, b] = keys[j]
                mujoco.mj_step(m, d, nstep=substeps)
                np.take(xpos_v, xy_flat, out=pos_flat[k + 1, b])
                np.take(qvel_v, slides_flat, out=vel_flat[b])
                if d.ncon:
                    contact_steps[b] += has_robot_contact(d, idx.geom_agent)
            positions[k + 1, ~running] = positions[k, ~running]
            if not np.isfinite(positions[k + 1, live]).all():
                bad = live[~np.isfinite(positions[k + 1, live]).all(axis=(1, 2))][0]
                monitors[bad].check(k + 1, dt, finite=False)
            now = arrived_within(positions[k + 1], goals, goal_radius)
            newly = now & ~arrived & running[:, None]
            arrival[newly] = k + 1
            arrived |= now & running[:, None]
            finished = running & arrived.all(axis=1)
            end_step[finished] = k + 1
            running &= ~finished
        self._set_collisions(0)
        for b, monitor in enumerate(monitors):  # counters accumulate: none is missed
            monitor.check(int(end_step[b]), dt, finite=True)
        return [
            EpisodeResult(
                positions=positions[: end_step[b] + 1, b].copy(),
                arrival_steps=arrival[b].astype(np.int64),
                robot_contact_steps=int(contact_steps[b]),
                controls=ctrl_log[: end_step[b], b].copy() if record else None,
                switch_keys=key_log[: end_step[b], b].copy() if record else None,
                explore_starts=(explorer.starts[: end_step[b], b].copy()
                                if explorer is not None else None),
            )
            for b in range(B)
        ]


def _check_forced(forced: Sequence[tuple[int, int, int]], B: int, T: int, n: int,
                  explore: float) -> None:
    if explore > 0:
        raise ConfigError("give either an exploration probability or forced actions, not both")
    if len(forced) != B:
        raise ConfigError(f"{len(forced)} forced actions for {B} scenarios")
    for k, a, j in forced:
        if not (0 <= k < T and 0 <= a < n and 0 <= j < N_ACTIONS):
            raise ConfigError(f"forced action (step {k}, agent {a}, candidate {j}) outside "
                              f"steps [0, {T}), agents [0, {n}), candidates [0, {N_ACTIONS})")


def check_explore(explore: float) -> None:
    """ConfigError unless 0 <= explore <= 1 (a probability per control step and agent)."""
    if not isinstance(explore, (int, float)) or not 0.0 <= float(explore) <= 1.0:
        raise ConfigError(f"the exploration probability must lie in [0, 1], got {explore!r}")


class _Exploration:
    """A lane's exploration state (module doc): per-episode draws, who explores, with what."""

    def __init__(self, scenarios: Sequence[Scenario], T: int, n: int, v_max: np.ndarray,
                 p: float, forced: Sequence[tuple[int, int, int]] | None = None) -> None:
        from scn_mujoco.controllers.scn import action_offsets

        self.headings, _ = action_offsets()
        B = len(scenarios)
        #: (B, T, n) where an agent free to explore starts one, and with which candidate
        self.wants = np.zeros((B, T, n), dtype=bool)
        self.choice = np.zeros((B, T, n), dtype=np.int64)
        if forced is None:
            for b, s in enumerate(scenarios):
                rng = np.random.default_rng([EXPLORE_STREAM, int(s.seed)])
                self.wants[b] = rng.random((T, n)) < p
                self.choice[b] = rng.integers(len(self.headings), size=(T, n))
        else:  # one start per episode, where scheduled
            for b, (k, a, j) in enumerate(forced):
                self.wants[b, k, a], self.choice[b, k, a] = True, j
        self.speed = np.minimum(ACTION_SPEED, v_max)  # (B, n)
        self.left = np.zeros((B, n), dtype=np.int64)  # control steps of exploration left
        self.velocity = np.zeros((B, n, 2))
        self.starts = np.zeros((T, B, n), dtype=bool)

    def override(self, k: int, live: np.ndarray, pos: np.ndarray, goals: np.ndarray,
                 arrived: np.ndarray, v_next: np.ndarray) -> None:
        """Replace ``v_next`` (live episodes, in place) by the explorations of step ``k``."""
        left = self.left[live]
        left[arrived] = 0
        start = (left == 0) & ~arrived & self.wants[live, k]
        bl, al = np.nonzero(start)
        if bl.size:
            to_goal = goals[bl, al] - pos[bl, al]
            theta = (np.arctan2(to_goal[:, 1], to_goal[:, 0])
                     + self.headings[self.choice[live[bl], k, al]])
            speed = self.speed[live[bl], al]
            heading = np.stack([np.cos(theta), np.sin(theta)], -1)
            self.velocity[live[bl], al] = heading * speed[:, None]
            left[bl, al] = T_F
            self.starts[k, live[bl], al] = True
        active = left > 0
        v_next[active] = self.velocity[live][active]
        left[active] -= 1
        self.left[live] = left


_RUNNERS: dict[tuple, BatchRunner] = {}


def batch_runner(scenario: Scenario, robot: RobotSpec) -> BatchRunner:
    """This process's runner for the scenario's arena and agent count and ``robot`` (cached)."""
    key = (scenario.arena, scenario.n_agents, robot.path)
    runner = _RUNNERS.get(key)
    if runner is None:
        if len(_RUNNERS) >= _MAX_RUNNERS:
            _RUNNERS.pop(next(iter(_RUNNERS)))
        runner = _RUNNERS[key] = BatchRunner(scenario, robot)
    return runner


def run_social_force_batch(
    scenarios: Sequence[Scenario], robot: RobotSpec, *, max_steps: int | None = None,
    explore: float = 0.0, forced: Sequence[tuple[int, int, int]] | None = None,
) -> list[EpisodeResult]:
    """Run every scenario with all agents on social force; returns one result per scenario.

    Uses this process's :class:`BatchRunner` for the arena, n and robot (compiled once).
    ``explore``: probability per control step and agent of an exploration; ``forced``: one
    scheduled candidate action per scenario instead (module doc).
    """
    if not scenarios:
        return []
    first = scenarios[0]
    if any(s.n_agents != first.n_agents or s.arena != first.arena for s in scenarios):
        raise ConfigError("a batch needs scenarios of one arena and one agent count")
    return batch_runner(first, robot).run(scenarios, max_steps, explore=explore, forced=forced)


def stack_batch_params(scenarios: Sequence[Scenario]) -> dict[str, np.ndarray]:
    """Social-force parameters of a batch, arrays of shape (B, n) keyed by field name."""
    per = [stack_params(list(s.sf_params)) for s in scenarios]
    out = {key: np.stack([p[key] for p in per]) for key in per[0] if not key.startswith("_")}
    out["_anisotropic"] = any(p["_anisotropic"] for p in per)
    return out

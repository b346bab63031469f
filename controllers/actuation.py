"""Actuation: map policy commands onto each robot's own actuators, vectorised over agents.

* A planar force (social force) goes straight to motor actuators on the slides; for velocity
  and position actuators it becomes the velocity it would reach in one control step
  (v + F / m dt), tracked like a velocity command.
* Joint-velocity targets (from the velocity controller) go straight to velocity actuators; for
  motor actuators a deadbeat feedback on joint velocity, F = M_jj (qdot* - qdot) / h (plus the
  joint's damping times qdot* as feedforward), is
  recomputed every ``tracking_period`` h inside the control step; position actuators follow a
  reference position advanced by qdot* h every period, offset by (kv / kp) qdot* so that the
  actuator's own damping term pulls towards qdot* rather than towards rest.
"""

from __future__ import annotations

import weakref
from typing import NamedTuple

import mujoco
import numpy as np

from scn_mujoco._loop_kernels import write_motor_brakes, write_motor_forces
from scn_mujoco._numba import f64
from scn_mujoco.robots import ACTUATOR_MOTOR, ACTUATOR_POSITION, ACTUATOR_VELOCITY
from scn_mujoco.world import World


def _mass_matrix_diagonal(m: mujoco.MjModel, d: mujoco.MjData) -> np.ndarray:
    """Diagonal of the joint-space mass matrix (armature included), shape (nv,)."""
    diag = np.empty(m.nv)
    unit = np.zeros(m.nv)
    res = np.zeros(m.nv)
    for j in range(m.nv):
        unit[j] = 1.0
        mujoco.mj_mulM(m, d, res, unit)
        diag[j] = res[j]
        unit[j] = 0.0
    return diag


class _Static(NamedTuple):
    """What a driver derives from the compiled model alone (shared by a world's drivers)."""

    inertia: np.ndarray
    kinds: np.ndarray
    gear: np.ndarray
    damping: np.ndarray
    tracking_steps: int
    kv_over_kp: np.ndarray
    all_motors: bool
    act64: np.ndarray
    gear64: np.ndarray


_STATIC: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def _static(world: World, tracking_period: float) -> _Static:
    """The model-derived part of a driver of ``world`` (cached per world and period)."""
    per_world = _STATIC.setdefault(world, {})
    static = per_world.get(tracking_period)
    if static is not None:
        return static
    m = world.model
    act = world.index.actuator
    kinds = np.array([r.actuator_kind for r in world.robots])
    gear = np.where(act >= 0, m.actuator_gear[np.maximum(act, 0), 0], 1.0)
    gear = np.where(np.abs(gear) > 1e-12, gear, 1.0)
    steps = max(1, int(round(tracking_period / m.opt.timestep)))
    acts = np.maximum(act, 0)
    kp = m.actuator_gainprm[acts, 0]
    kv = -m.actuator_biasprm[acts, 2]
    # The joint-space inertia of the planar joints in the model's reference pose: the slides'
    # is the robot's mass anywhere, the hinge's depends on the pose of an arm above the base,
    # and read from the state a driver was made in it carried one episode into the next.
    reference = mujoco.MjData(m)
    mujoco.mj_forward(m, reference)
    static = per_world[tracking_period] = _Static(
        inertia=_mass_matrix_diagonal(m, reference)[world.index.dof],  # (n, 3)
        kinds=kinds,
        gear=gear,
        damping=m.dof_damping[world.index.dof],  # (n, 3)
        tracking_steps=min(steps, world.substeps),
        kv_over_kp=np.where(np.abs(kp) > 1e-12, kv / np.where(kp == 0, 1, kp), 0.0),
        all_motors=bool(np.all(kinds == ACTUATOR_MOTOR)) and bool(np.all(act[:, :2] >= 0)),
        act64=np.ascontiguousarray(act, dtype=np.int64),
        gear64=np.ascontiguousarray(gear, dtype=np.float64),
    )
    for a in static:
        if isinstance(a, np.ndarray):
            a.flags.writeable = False
    return static


class ActuatorDriver:
    """Writes ``data.ctrl`` for every agent of a world from forces or joint-velocity targets."""

    def __init__(self, world: World, tracking_period: float = 0.02) -> None:
        self.world = world
        d = world.data
        static = _static(world, tracking_period)
        self.kinds = static.kinds
        self.act = world.index.actuator
        self.dof = world.index.dof
        self.qpos = world.index.qpos
        self.gear = static.gear
        self.inertia = static.inertia
        self.damping = static.damping
        self.tracking_steps = static.tracking_steps
        self.masses = world.masses
        self._qdot_target: np.ndarray | None = None
        self._tracked = np.zeros(world.n_agents, dtype=bool)
        self._qref = np.full((world.n_agents, 3), np.nan)
        self.kv_over_kp = static.kv_over_kp
        self._all_motors = static.all_motors
        self._any_tracked = False
        # Made once for the motor fast path (each MjData attribute access builds a new array).
        self._ctrl = d.ctrl
        self._act64 = static.act64
        self._gear64 = static.gear64

    def _set(self, agents: np.ndarray, cols: slice, values: np.ndarray, *,
             joint_space: bool = False) -> None:
        """Write ``values`` onto the actuators of ``agents``: joint forces (motors: the
        actuator's force is the joint's over its gear) or, with ``joint_space``, joint
        velocities or positions (velocity and position actuators act on the actuator length,
        gear times the joint's coordinate, so their control is the value times the gear)."""
        acts = self.act[agents, cols]
        ok = acts >= 0
        gear = self.gear[agents, cols]
        ctrl = values * gear if joint_space else values / gear
        self.world.data.ctrl[acts[ok]] = ctrl[ok]

    def apply_forces(self, agents: np.ndarray, force: np.ndarray, dt: float) -> None:
        """Planar forces (m, 2) [N] for ``agents``; hinge actuators get zero / hold."""
        if len(agents) == 0:
            return
        if self._any_tracked:
            self._tracked[agents] = False
            self._any_tracked = bool(self._tracked.any())
        if self._all_motors:  # fast path: forces straight onto the slide motors
            agents = np.asarray(agents)
            write_motor_forces(self._ctrl, self._act64, self._gear64,
                               agents if agents.dtype == np.int64 else agents.astype(np.int64),
                               f64(force).reshape(len(agents), 2))
            return
        d = self.world.data
        kinds = self.kinds[agents]
        qdot = d.qvel[self.dof[agents]]
        v_next = qdot[:, :2] + force / self.masses[agents, None] * dt
        targets = np.concatenate([v_next, np.zeros((len(agents), 1))], axis=1)
        mot = kinds == ACTUATOR_MOTOR
        if mot.any():
            vals = np.concatenate([force[mot], np.zeros((mot.sum(), 1))], axis=1)
            self._set(agents[mot], slice(0, 3), vals)
        if (~mot).any():  # velocity / position actuators: the velocity the force would reach
            self.set_velocity_targets(agents[~mot], targets[~mot])

    def apply_brakes(self, agents: np.ndarray, neg_mass: np.ndarray, velocities: np.ndarray,
                     dt: float) -> None:
        """Brake ``agents`` (m,) to rest: :meth:`apply_forces` of ``neg_mass * velocities[agents]
        / dt``, with ``neg_mass`` = ``-masses[agents, None]`` (m, 1) [kg] and ``velocities``
        (n, 2) [m/s] (the same arithmetic, compiled for motor-driven robots)."""
        if len(agents) == 0:
            return
        if self._all_motors and not self._any_tracked and velocities.dtype == np.float64:
            write_motor_brakes(self._ctrl, self._act64, self._gear64, agents, neg_mass,
                               velocities, dt)
            return
        self.apply_forces(agents, neg_mass * velocities[agents] / dt, dt)

    def set_velocity_targets(self, agents: np.ndarray, qdot_target: np.ndarray) -> None:
        """Joint-velocity targets (m, 3) for ``agents``, tracked during the next physics steps."""
        if len(agents) == 0:
            return
        if self._qdot_target is None:
            self._qdot_target = np.zeros((self.world.n_agents, 3))
        self._qdot_target[agents] = qdot_target
        kinds = self.kinds[agents]
        vel = agents[kinds == ACTUATOR_VELOCITY]
        if len(vel):
            self._set(vel, slice(0, 3), qdot_target[kinds == ACTUATOR_VELOCITY],
                      joint_space=True)
        self._tracked[agents] = kinds != ACTUATOR_VELOCITY
        self._any_tracked = bool(self._tracked.any())

    @property
    def motors_only(self) -> bool:
        """Every agent's planar slides are driven by motor actuators (forces go straight on)."""
        return self._all_motors

    @property
    def needs_tracking(self) -> bool:
        """Whether some agent's actuators need feedback updates inside the control step."""
        return self._any_tracked

    def update_tracking(self) -> None:
        """Recompute the feedback of motor / position actuators tracking velocity targets.

        Call it once before every ``tracking_steps`` physics steps of the control step.
        """
        agents = np.flatnonzero(self._tracked)
        if len(agents) == 0:
            return
        d = self.world.data
        h = self.tracking_steps * self.world.model.opt.timestep
        target = self._qdot_target[agents]
        kinds = self.kinds[agents]
        qdot = d.qvel[self.dof[agents]]
        mot = kinds == ACTUATOR_MOTOR
        if mot.any():
            # Deadbeat feedback plus feedforward of the joints' own viscous damping.
            force = (self.inertia[agents[mot]] * (target[mot] - qdot[mot]) / h
                     + self.damping[agents[mot]] * target[mot])
            self._set(agents[mot], slice(0, 3), force)
        pos = kinds == ACTUATOR_POSITION
        if pos.any():
            # A reference position advanced by the target velocity; with the actuator's own
            # damping the force is kp (q_ref - q) + kv (qdot* - qdot), which tracks qdot*.
            sel = agents[pos]
            fresh = np.isnan(self._qref[sel, 0])
            if fresh.any():
                self._qref[sel[fresh]] = d.qpos[self.qpos[sel[fresh]]]
            # Held over the period, the reference is best at the period's midpoint.
            ctrl = self._qref[sel] + target[pos] * (h / 2 + self.kv_over_kp[sel])
            self._set(sel, slice(0, 3), ctrl, joint_space=True)
            self._qref[sel] += target[pos] * h


__all__ = ["ActuatorDriver", "ACTUATOR_MOTOR", "ACTUATOR_POSITION", "ACTUATOR_VELOCITY"]

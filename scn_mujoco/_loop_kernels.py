"""Compiled helpers of the episode loop (numba): the per-step bookkeeping in one call each.

* :func:`read_step`: after the physics of a control step, copy the bases' positions and planar
  velocities into the recorder's rows, check that ``qpos`` is finite, total MuJoCo's warning
  counters and mark the agents that entered their goal disc (the arithmetic of
  :func:`scn_mujoco.recorder.arrived_within`: ``dx * dx + dy * dy <= r * r``);
* :func:`write_motor_forces`: planar forces onto slide motors (``force / gear``), hinge motors
  to zero (what :meth:`~scn_mujoco.controllers.actuation.ActuatorDriver.apply_forces` does for
  motor-driven robots); :func:`write_motor_brakes` the same for braking forces.

Both do the same floating-point operations as the numpy code they replace, so results are
bit-identical. Compilation is cached on disk where numba finds a writable cache directory.
"""

from __future__ import annotations

from scn_mujoco._numba import jit as _jit


@_jit
def read_step(xpos, qvel, qpos, warnings, body, slides, positions, velocities, row, goals,  # noqa: ANN001, ANN201, PLR0913
              r2, arrived, newly):
    """Read one control step's end state.

    Args:
        xpos: ``data.xpos`` (nbody, 3); qvel, qpos: ``data.qvel``, ``data.qpos``.
        warnings: ``data.warning.number`` (counters, any integer dtype).
        body: (n,) base body ids; slides: (n, 2) dof addresses of the x and y slides.
        positions, velocities: (T + 1, n, 2) records; their ``row`` is written with the
            positions [m] and velocities [m/s].
        goals: (n, 2) [m]; r2: the goal radius squared [m^2].
        arrived: (n,) bool, agents arrived before; newly: (n,) bool out, arrived now.

    Returns:
        (whether qpos is finite, the total of the warning counters, agents newly arrived).
    """
    n = body.shape[0]
    pos_out = positions[row]
    vel_out = velocities[row]
    for a in range(n):
        b = body[a]
        pos_out[a, 0] = xpos[b, 0]
        pos_out[a, 1] = xpos[b, 1]
        vel_out[a, 0] = qvel[slides[a, 0]]
        vel_out[a, 1] = qvel[slides[a, 1]]
    finite = True
    for i in range(qpos.shape[0]):
        v = qpos[i]
        if not v - v == 0.0:  # inf or NaN
            finite = False
    total = 0
    for i in range(warnings.shape[0]):
        total += warnings[i]
    count = 0
    for a in range(n):
        dx = pos_out[a, 0] - goals[a, 0]
        dy = pos_out[a, 1] - goals[a, 1]
        now = dx * dx + dy * dy <= r2
        newly[a] = now and not arrived[a]
        if newly[a]:
            count += 1
    return finite, total, count


@_jit
def write_motor_brakes(ctrl, act, gear, agents, neg_mass, vel, dt):  # noqa: ANN001, ANN201
    """:func:`write_motor_forces` of the braking forces ``neg_mass[j] * vel[a] / dt`` (the
    numpy expression ``-m[agents, None] * v[agents] / dt``); neg_mass (m, 1) [kg], vel (n, 2)."""
    for j in range(agents.shape[0]):
        a = agents[j]
        ctrl[act[a, 0]] = neg_mass[j, 0] * vel[a, 0] / dt / gear[a, 0]
        ctrl[act[a, 1]] = neg_mass[j, 0] * vel[a, 1] / dt / gear[a, 1]
        if act[a, 2] >= 0:
            ctrl[act[a, 2]] = 0.0


@_jit
def write_motor_forces(ctrl, act, gear, agents, force):  # noqa: ANN001, ANN201
    """``ctrl[act[a, :2]] = force[j] / gear[a, :2]`` and ``ctrl[act[a, 2]] = 0`` (where the
    hinge has a motor, ``act[a, 2] >= 0``) for each agent ``a = agents[j]``; force (m, 2) [N]."""
    for j in range(agents.shape[0]):
        a = agents[j]
        ctrl[act[a, 0]] = force[j, 0] / gear[a, 0]
        ctrl[act[a, 1]] = force[j, 1] / gear[a, 1]
        if act[a, 2] >= 0:
            ctrl[act[a, 2]] = 0.0

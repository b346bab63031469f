"""Velocity controller: a planar base velocity (vx, vy, wz) -> joint velocities via mink IK.

The controller owns a copy of the robot compiled alone (a mink ``Configuration``). Each control
step it sets the configuration to the robot's current planar joint positions, asks a mink
``FrameTask`` on the base body for the pose the commanded twist reaches after ``dt``, and
solves the differential IK (daqp) under joint velocity limits. The resulting joint velocities
are what the robot's actuators then track (see :mod:`scn_mujoco.controllers.actuation`). Nothing
here assumes a disc: any robot that follows the contract works.
"""

from __future__ import annotations

import dataclasses

import mink
import numpy as np

from scn_mujoco.robots import RobotSpec, compiled_alone


@dataclasses.dataclass(frozen=True)
class VelocityLimits:
    """Joint velocity limits for the IK [m/s for the slides, rad/s for the hinge]."""

    linear: float = 2.0
    angular: float = 3.0


class VelocityController:
    """Differential IK from a planar base twist to planar joint velocities for one robot model.

    Args:
        robot: the robot model (its base body and planar joint names are used).
        limits: joint velocity limits enforced by the IK.
        solver: QP solver name for ``mink.solve_ik``.
    """

    def __init__(self, robot: RobotSpec, limits: VelocityLimits = VelocityLimits(),
                 solver: str = "daqp") -> None:
        self.model = compiled_alone(robot)
        self.configuration = mink.Configuration(self.model)
        self.base = robot.base
        self.solver = solver
        jx, jy, jz = robot.joints
        self._qadr = np.array([self.model.joint(j).qposadr[0] for j in (jx, jy, jz)])
        self._dadr = np.array([self.model.joint(j).dofadr[0] for j in (jx, jy, jz)])
        self.task = mink.FrameTask(self.base, "body", position_cost=1.0, orientation_cost=1.0,
                                   lm_damping=1e-6)
        self.limits = [
            mink.VelocityLimit(
                self.model, {jx: limits.linear, jy: limits.linear, jz: limits.angular}
            )
        ]
        self._linear, self._angular = float(limits.linear), float(limits.angular)
        self._q = self.model.qpos0.copy()

    def joint_velocities(self, q_planar: np.ndarray, twist: np.ndarray, dt: float) -> np.ndarray:
        """Joint velocities of the (slide x, slide y, hinge z) joints, shape (3,).

        Args:
            q_planar: current planar joint positions, shape (3,) [m, m, rad].
            twist: desired base velocity (vx, vy, wz) in the world frame, shape (3,).
            dt: integration time of the IK step [s] (the control step).
        """
        # The command brought within the limits first, keeping its direction: the IK alone
        # clipped each slide on its own (1e6, 1e5 m/s drove at 45 degrees instead of 5.7) and
        # traded translation for an out-of-range yaw rate (100 rad/s left 0.05 m/s of 1 m/s).
        vx, vy, wz = (float(t) for t in twist)
        largest = max(abs(vx), abs(vy))
        if largest > self._linear:
            scale = self._linear / largest
            vx, vy = vx * scale, vy * scale
        twist = (vx, vy, min(max(wz, -self._angular), self._angular))
        self._q[self._qadr] = q_planar
        self.configuration.update(self._q)
        pose = self.configuration.get_transform_frame_to_world(self.base, "body")
        # The frame task's error is the body twist that reaches the target in one step, so the
        # target is the pose advanced by the commanded twist expressed in the base frame.
        linear = pose.rotation().inverse().apply(np.array([twist[0], twist[1], 0.0]))
        body_twist = np.concatenate([linear, [0.0, 0.0, float(twist[2])]]) * dt
        self.task.set_target(pose @ mink.SE3.exp(body_twist))
        v = mink.solve_ik(self.configuration, [self.task], dt, self.solver, damping=1e-9,
                          limits=self.limits)
        return v[self._dadr]

"""CollisionChecking with MuJoCo: candidate paths of the planning robot against walls and agents.

A probe model is composed once per planner: the arena's walls, one free body per (action,
waypoint) carrying copies of the planning robot's own collision geoms, and one free body per
(other agent, waypoint time) carrying a cylinder of that agent's footprint radius. (Free, not
mocap, bodies: MuJoCo never collides two bodies welded to the world, and mocap bodies are.) The
model is never stepped; poses are written to ``qpos`` before each query. Collision
bits separate the waypoint times: the probe at time j only meets walls and the other agents'
predicted positions at time j (contype = 1 << j on probes, conaffinity = 1 << j on obstacles,
walls collide with every bit), and probes never meet each other. One ``mj_kinematics`` +
``mj_collision`` then answers every (action, waypoint) at once; a geom margin adds a safety
clearance (distance queries within the margin count as contacts).
"""

from __future__ import annotations

import mujoco
import numpy as np
from dm_control import mjcf

from scn_mujoco.arenas import Arena
from scn_mujoco.robots import RobotSpec

_FAR = np.array([0.0, 0.0, -50.0])  # where unused obstacles wait (below the floor, apart)


class PathCollisionChecker:
    """Checks A candidate paths of W waypoints each against walls and predicted agents.

    Args:
        arena: the workspace (its wall geoms are copied from the arena MJCF).
        robot: the planning robot; its collision geoms are the probe's footprint.
        n_actions: A, number of candidate paths.
        n_waypoints: W, waypoints per path (at most 8).
        obstacle_radii: footprint radius [m] of every other agent, shape (m,).
        margin: safety clearance [m] added to the probe geoms.
    """

    def __init__(self, arena: Arena, robot: RobotSpec, n_actions: int, n_waypoints: int,
                 obstacle_radii: np.ndarray, margin: float = 0.05) -> None:
        if not 1 <= n_waypoints <= 8:
            raise ValueError("between 1 and 8 waypoints are supported")
        self.n_actions, self.n_waypoints = n_actions, n_waypoints
        self.obstacle_radii = np.asarray(obstacle_radii, dtype=float)
        all_bits = (1 << n_waypoints) - 1
        root = mjcf.RootElement(model="collision_probe")
        arena_root = arena.build_mjcf()
        for geom in arena_root.worldbody.get_children("geom"):
            if geom.name in arena.wall_names:
                root.worldbody.add("geom", name=geom.name, type=geom.type, size=geom.size,
                                   pos=geom.pos, euler=geom.euler, contype=0,
                                   conaffinity=all_bits)
        footprint = _footprint_geoms(robot)
        for a in range(n_actions):
            for j in range(n_waypoints):
                body = root.worldbody.add("body", name=f"probe_{a}_{j}", pos=_FAR + [a, j, 0])
                body.add("freejoint")
                for k, (gtype, size, pos, quat) in enumerate(footprint):
                    body.add("geom", name=f"probe_{a}_{j}_{k}", type=gtype, size=size, pos=pos,
                             quat=quat, contype=1 << j, conaffinity=0, margin=margin)
        for b, r in enumerate(self.obstacle_radii):
            for j in range(n_waypoints):
                body = root.worldbody.add("body", name=f"agent_{b}_{j}",
                                          pos=_FAR + [-1 - b, j, 0])
                body.add("freejoint")
                body.add("geom", type="cylinder", size=[r, 0.15], contype=0,
                         conaffinity=1 << j)
        self.model = mujoco.MjModel.from_xml_string(root.to_xml_string())
        self.data = mujoco.MjData(self.model)
        m = self.model
        n_probe = n_actions * n_waypoints

        def qadr(name: str) -> int:
            return int(m.jnt_qposadr[m.body_jntadr[m.body(name).id]])

        self._probe_q = np.array(
            [qadr(f"probe_{a}_{j}") for a in range(n_actions) for j in range(n_waypoints)]
        )
        self._agent_q = np.array(
            [[qadr(f"agent_{b}_{j}") for j in range(n_waypoints)]
             for b in range(len(self.obstacle_radii))], dtype=np.int64
        ).reshape(len(self.obstacle_radii), n_waypoints)
        # geom id -> flat probe index (a * W + j), -1 for walls and obstacles
        self._geom_probe = np.full(m.ngeom, -1, dtype=np.int64)
        for p in range(n_probe):
            body = m.body(f"probe_{p // n_waypoints}_{p % n_waypoints}").id
            self._geom_probe[m.geom_bodyid == body] = p
        self._park = m.qpos0.copy()

    def check(self, paths: np.ndarray, obstacles: np.ndarray, yaw: float = 0.0) -> np.ndarray:
        """Which waypoints collide.

        Args:
            paths: candidate waypoints, shape (A, W, 2) [m], world frame.
            obstacles: predicted positions of the other agents, shape (m, W, 2) [m]; rows of
                NaN are agents that left the scene (arrived).
            yaw: the planning robot's heading [rad] (orients non-round footprints).

        Returns:
            (A, W) bool, True where the footprint at that waypoint touches a wall or an agent.
        """
        d, m = self.data, self.model
        q = d.qpos
        q[:] = self._park
        flat = paths.reshape(-1, 2)
        q[self._probe_q] = flat[:, 0]
        q[self._probe_q + 1] = flat[:, 1]
        q[self._probe_q + 2] = 0.16
        if yaw:
            q[self._probe_q[:, None] + np.arange(3, 7)] = [np.cos(yaw / 2), 0, 0, np.sin(yaw / 2)]
        live = ~np.isnan(obstacles[:, 0, 0])
        if live.any():
            ids = self._agent_q[live].ravel()
            pts = obstacles[live].reshape(-1, 2)
            q[ids] = pts[:, 0]
            q[ids + 1] = pts[:, 1]
            q[ids + 2] = 0.16
        mujoco.mj_kinematics(m, d)
        mujoco.mj_collision(m, d)
        hits = np.zeros(self.n_actions * self.n_waypoints, dtype=bool)
        if d.ncon:
            g = np.asarray(d.contact.geom).reshape(-1, 2)
            p = np.maximum(self._geom_probe[g[:, 0]], self._geom_probe[g[:, 1]])
            hits[p[p >= 0]] = True
        return hits.reshape(self.n_actions, self.n_waypoints)


def _footprint_geoms(robot: RobotSpec) -> list[tuple[str, np.ndarray, np.ndarray, np.ndarray]]:
    """(type, size, pos, quat) of the robot's collision geoms relative to its base body."""
    root = robot.mjcf_model()
    model = mujoco.MjModel.from_xml_string(root.to_xml_string(), root.get_assets())
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    base = model.body(robot.base).id
    out = []
    names = {int(mujoco.mjtGeom.mjGEOM_BOX): "box", int(mujoco.mjtGeom.mjGEOM_CYLINDER): "cylinder",
             int(mujoco.mjtGeom.mjGEOM_SPHERE): "sphere", int(mujoco.mjtGeom.mjGEOM_CAPSULE):
             "capsule", int(mujoco.mjtGeom.mjGEOM_ELLIPSOID): "ellipsoid"}
    for name in robot.footprint_geoms:
        g = model.geom(name).id
        gtype = names.get(int(model.geom_type[g]))
        rel = data.geom_xpos[g] - data.xpos[base]
        size = model.geom_size[g].copy()
        if gtype is None:  # meshes and others: their bounding cylinder in the plane
            gtype, size = "cylinder", np.array([model.geom_rbound[g], 0.15, 0.0])
        quat = np.empty(4)
        mujoco.mju_mat2Quat(quat, data.geom_xmat[g])
        out.append((gtype, size, np.array([rel[0], rel[1], 0.0]), quat))
    return out

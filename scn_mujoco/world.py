"""World: an arena and n robot copies composed with dm_control.mjcf and compiled for MuJoCo.

Each robot copy is attached to the arena's worldbody through a frame placed at the agent's start,
so every name gets the prefix ``agent{i}/``. After compilation the world resolves, once, the
integer addresses the hot loop needs (base bodies, planar joint qpos/qvel addresses, actuators,
collision geoms per agent, wall geoms) from those names; reading state is then a fancy index.
"""

from __future__ import annotations

import dataclasses

import mujoco
import numpy as np
from dm_control import mjcf

from scn_mujoco.arenas import Arena
from scn_mujoco.constants import DT, GOAL_RADIUS, PHYSICS_TIMESTEP
from scn_mujoco.errors import ConfigError, RobotContractError
from scn_mujoco.robots import RobotSpec, compiled_alone

# A colour per agent (RGBA); agent 0 first. Planner agents are re-coloured red by renderers.
AGENT_COLOURS = np.array(
    [
        [0.12, 0.47, 0.71, 1.0],
        [1.00, 0.50, 0.05, 1.0],
        [0.17, 0.63, 0.17, 1.0],
        [0.58, 0.40, 0.74, 1.0],
        [0.55, 0.34, 0.29, 1.0],
        [0.89, 0.47, 0.76, 1.0],
        [0.50, 0.50, 0.50, 1.0],
        [0.74, 0.74, 0.13, 1.0],
        [0.09, 0.75, 0.81, 1.0],
    ]
)
SCN_COLOUR = np.array([0.85, 0.1, 0.1, 1.0])


def agent_colour(i: int) -> np.ndarray:
    return AGENT_COLOURS[i % len(AGENT_COLOURS)]


@dataclasses.dataclass(frozen=True)
class WorldIndex:
    """Integer addresses into MjModel/MjData arrays, resolved once from names.

    Shapes: ``body`` (n,), ``qpos``/``dof``/``actuator`` (n, 3) for (slide x, slide y, hinge z)
    with -1 where a joint has no actuator, ``geom_agent`` (ngeom,) the agent owning each geom or
    -1, ``wall_geoms`` the arena's wall geom ids.
    """

    body: np.ndarray
    qpos: np.ndarray
    dof: np.ndarray
    actuator: np.ndarray
    geom_agent: np.ndarray
    wall_geoms: np.ndarray
    is_wall: np.ndarray


class World:
    """The compiled scene: ``model``, ``data``, and named access to the agents' bases.

    Args:
        arena: the workspace.
        robots: one RobotSpec per agent (the same spec may repeat).
        starts: start positions of shape (n, 2) [m].
        goals: destinations of shape (n, 2) [m] (drawn as markers, not collided with).
        colours: optional (n, 4) RGBA per agent.
        physics_timestep: MuJoCo timestep [s]; ``dt`` / ``physics_timestep`` must be an integer.
        dt: control step [s].
        goal_radius: radius of the drawn goal markers [m] (the arrival radius).
    """

    def __init__(
        self,
        arena: Arena,
        robots: list[RobotSpec],
        starts: np.ndarray,
        goals: np.ndarray,
        *,
        colours: np.ndarray | None = None,
        physics_timestep: float = PHYSICS_TIMESTEP,
        dt: float = DT,
        goal_radius: float = GOAL_RADIUS,
    ) -> None:
        starts = np.asarray(starts, dtype=float)
        goals = np.asarray(goals, dtype=float)
        n = len(robots)
        if n <= 0:
            raise ConfigError("a world needs at least one agent")
        if starts.shape != (n, 2) or goals.shape != (n, 2):
            raise ConfigError(f"starts and goals must have shape ({n}, 2)")
        ratio = dt / physics_timestep
        if physics_timestep <= 0 or abs(ratio - round(ratio)) > 1e-9 or round(ratio) < 1:
            raise ConfigError(
                f"control step {dt} s must be a whole multiple of the physics timestep"
                f" {physics_timestep} s"
            )
        self.arena = arena
        self.robots = list(robots)
        self.n_agents = n
        self.starts = starts
        self.goals = goals
        self.dt = dt
        self.physics_timestep = physics_timestep
        self.goal_radius = float(goal_radius)
        self.substeps = int(round(ratio))
        self.colours = np.array(
            colours if colours is not None else [agent_colour(i) for i in range(n)], dtype=float
        )
        self.mjcf_root = self._compose()
        try:
            self.model = mujoco.MjModel.from_xml_string(
                self.mjcf_root.to_xml_string(), self.mjcf_root.get_assets()
            )
        except Exception as exc:
            raise RobotContractError(f"the composed world does not compile: {exc}") from None
        self.model.opt.timestep = physics_timestep
        self.data = mujoco.MjData(self.model)
        self.index = self._resolve()
        self.masses = np.array([r.mass for r in self.robots])
        self.footprint_radii = np.array([r.footprint_radius for r in self.robots])
        self._contype = self.model.geom_contype.copy()
        self._conaffinity = self.model.geom_conaffinity.copy()
        collide = (self._contype != 0) | (self._conaffinity != 0)
        self.agent_collision_geoms = [
            np.flatnonzero(collide & (self.index.geom_agent == i)) for i in range(n)
        ]
        self._goal_geoms = np.array([self.model.geom(f"goal{i}").id for i in range(n)])
        self.place(starts, goals)

    def place(self, starts: np.ndarray, goals: np.ndarray) -> None:
        """Move the agents to new starts (at rest) and their goal markers to new goals."""
        starts = np.asarray(starts, dtype=float)
        goals = np.asarray(goals, dtype=float)
        if starts.shape != (self.n_agents, 2) or goals.shape != (self.n_agents, 2):
            raise ConfigError(f"starts and goals must have shape ({self.n_agents}, 2)")
        self.starts, self.goals = starts, goals
        base_xy = self.model.body_pos[self.index.body, :2]
        self._reset_qpos = self.model.qpos0.copy()
        self._reset_qpos[self.index.qpos[:, :2]] = starts - base_xy
        self.model.geom_pos[self._goal_geoms, :2] = goals
        self.reset()

    # -- composition ---------------------------------------------------------------------------
    def _compose(self) -> mjcf.RootElement:
        root = self.arena.build_mjcf()
        root.option.timestep = self.physics_timestep
        for i, spec in enumerate(self.robots):
            robot = spec.mjcf_model()
            robot.model = f"agent{i}"
            colour = self.colours[i]
            for geom in _coloured_geoms(spec, robot):
                geom.rgba = colour
            # Frames sit at the origin; the slide joints' reference positions place each robot
            # at its start (see ``place``), so one compiled world serves every scenario.
            root.worldbody.attach(robot)
            root.worldbody.add(
                "geom",
                name=f"goal{i}",
                type="cylinder",
                size=[self.goal_radius, 0.002],
                pos=[0.0, 0.0, 0.002],
                rgba=[colour[0], colour[1], colour[2], 0.35],
                contype=0,
                conaffinity=0,
                group=2,
            )
        return root

    def _resolve(self) -> WorldIndex:
        m = self.model
        n = self.n_agents
        body = np.empty(n, dtype=np.int64)
        qpos = np.full((n, 3), -1, dtype=np.int64)
        dof = np.full((n, 3), -1, dtype=np.int64)
        act = np.full((n, 3), -1, dtype=np.int64)
        joint_to_act = {
            int(m.actuator_trnid[a, 0]): a
            for a in range(m.nu)
            if m.actuator_trntype[a] == mujoco.mjtTrn.mjTRN_JOINT
        }
        for i, spec in enumerate(self.robots):
            body[i] = m.body(f"agent{i}/{spec.base}").id
            for k, jname in enumerate(spec.joints):
                if jname is None:
                    continue
                j = m.joint(f"agent{i}/{jname}").id
                qpos[i, k] = m.jnt_qposadr[j]
                dof[i, k] = m.jnt_dofadr[j]
                act[i, k] = joint_to_act.get(j, -1)
        # Each geom's agent: walk up the body tree to the agent's base.
        geom_agent = np.full(m.ngeom, -1, dtype=np.int64)
        body_agent = np.full(m.nbody, -1, dtype=np.int64)
        body_agent[body] = np.arange(n)
        for b in range(m.nbody):
            a, p = body_agent[b], b
            while a < 0 and p > 0:
                p = m.body_parentid[p]
                a = body_agent[p]
            body_agent[b] = a
        geom_agent[:] = body_agent[m.geom_bodyid]
        wall_names = set(self.arena.wall_names)
        walls = np.array(
            [g for g in range(m.ngeom)
             if m.geom(g).name in wall_names and m.geom_bodyid[g] == 0],
            dtype=np.int64,
        )
        is_wall = np.zeros(m.ngeom, dtype=bool)
        is_wall[walls] = True
        return WorldIndex(body, qpos, dof, act, geom_agent, walls, is_wall)

    # -- state access --------------------------------------------------------------------------
    def set_collidable(self, agent: int, collidable: bool) -> None:
        """Switch an agent's collision geoms on or off (arrived agents leave the scene)."""
        geoms = self.agent_collision_geoms[agent]
        self.model.geom_contype[geoms] = self._contype[geoms] if collidable else 0
        self.model.geom_conaffinity[geoms] = self._conaffinity[geoms] if collidable else 0

    def reset(self) -> None:
        """Back to the starts, at rest, every agent collidable."""
        self.model.geom_contype[:] = self._contype
        self.model.geom_conaffinity[:] = self._conaffinity
        mujoco.mj_resetData(self.model, self.data)
        self.data.qpos[:] = self._reset_qpos
        mujoco.mj_forward(self.model, self.data)

    def positions(self) -> np.ndarray:
        """Base positions in the world frame, shape (n, 2) [m] (from body xpos)."""
        return self.data.xpos[self.index.body, :2].copy()

    def velocities(self) -> np.ndarray:
        """Planar base velocities, shape (n, 2) [m/s] (slide joint velocities)."""
        return self.data.qvel[self.index.dof[:, :2]].copy()

    def yaw_rates(self) -> np.ndarray:
        """Yaw rates, shape (n,) [rad/s]."""
        return self.data.qvel[self.index.dof[:, 2]].copy()


#: MuJoCo's colour of a geom given none.
_DEFAULT_RGBA = (0.5, 0.5, 0.5, 1.0)


def _coloured_geoms(spec: RobotSpec, robot: mjcf.RootElement) -> list[mjcf.Element]:
    """The geoms of ``robot`` (a fresh tree of ``spec``) that take their agent's colour.

    Its light visual geoms (contype = conaffinity = 0, or of class ``visual``); a robot with no
    visual geom is drawn by its collision geoms, and those its file left uncoloured (no rgba,
    no material) take it. What a geom is and how it is coloured are read as MuJoCo compiles
    the robot, so ``<default>`` classes count (a dark heading marker coloured by its class was
    painted over, and hid the heading).
    """
    model = compiled_alone(spec)
    geoms = robot.find_all("geom")
    ids = [model.geom(g.full_identifier).id for g in geoms]
    visual = [(model.geom_contype[k] == 0 and model.geom_conaffinity[k] == 0) or (
        g.dclass is not None and g.dclass.dclass == "visual") for g, k in zip(geoms, ids,
                                                                             strict=True)]
    if any(visual):
        return [g for g, k, v in zip(geoms, ids, visual, strict=True)
                if v and float(np.mean(model.geom_rgba[k, :3])) > 0.3]
    return [g for g, k in zip(geoms, ids, strict=True)
            if tuple(model.geom_rgba[k]) == _DEFAULT_RGBA and model.geom_matid[k] < 0]

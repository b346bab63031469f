"""ORCA crowds (RVO2 through pyrvo): walls as obstacles, velocities tracked by physical robots."""

from __future__ import annotations

import numpy as np
import pytest

from scn_mujoco.arenas import make_arena
from scn_mujoco.controllers.base import Observation
from scn_mujoco.controllers.orca import ORCA, ORCAParams, wall_polygon
from scn_mujoco.controllers.social_force import SocialForceParams
from scn_mujoco.controllers.straight import StraightToGoal
from scn_mujoco.errors import ConfigError
from scn_mujoco.robots import load_robot
from scn_mujoco.scenarios import Scenario
from scn_mujoco.sim import simulate

DISC = load_robot("disc")
HALLWAY = make_arena("hallway")


def _scenario(arena, starts, goals) -> Scenario:
    starts = np.asarray(starts, float)
    return Scenario(arena, starts, np.asarray(goals, float),
                    (SocialForceParams(),) * len(starts), seed=0)


def _signed_area(poly: np.ndarray) -> float:
    x, y = poly[:, 0], poly[:, 1]
    return 0.5 * float(np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y))


@pytest.mark.parametrize("name", ["atrium", "hallway"])
def test_wall_polygon_is_the_clockwise_inner_wall_surface(name: str) -> None:
    arena = make_arena(name)
    poly = wall_polygon(arena)
    assert _signed_area(poly) < 0  # clockwise: RVO2's bounding ("negative") obstacle
    mid = 0.5 * (poly + np.roll(poly, -1, axis=0))
    d, _ = arena.wall_distance(mid)
    # Every edge midpoint lies on a wall's inner surface (distance 0 to the nearest wall).
    np.testing.assert_allclose(d.min(axis=1), 0.0, atol=1e-9)


def test_head_on_in_the_hallway_both_pass_without_contact() -> None:
    sc = _scenario(HALLWAY, [[-4.0, 0.0], [4.0, 0.0]], [[4.0, 0.0], [-4.0, 0.0]])
    orca = ORCA(HALLWAY)
    traj = simulate(sc, [orca, orca], [DISC, DISC])
    assert (traj.arrival_steps > 0).all()
    assert traj.contacts.shape[0] == 0
    gap = np.linalg.norm(traj.positions[:, 0] - traj.positions[:, 1], axis=1)
    assert gap.min() > 2 * DISC.footprint_radius
    # They passed each other: the x order of the two agents swapped.
    assert traj.positions[0, 0, 0] < traj.positions[0, 1, 0]
    assert traj.positions[-1, 0, 0] > traj.positions[-1, 1, 0]
    # Same scenario, same trajectory.
    again = simulate(sc, [ORCA(HALLWAY)] * 2, [DISC, DISC])
    assert again.positions.tobytes() == traj.positions.tobytes()


def test_an_agent_driven_at_a_wall_is_kept_off_it() -> None:
    # The goal lies beyond the north wall (y = 2): ORCA's wall constraint stops the robot.
    sc = _scenario(HALLWAY, [[0.0, 0.0]], [[0.0, 3.0]])
    traj = simulate(sc, [ORCA(HALLWAY)], [DISC], max_steps=40)
    assert traj.contacts.shape[0] == 0
    y = traj.positions[:, 0, 1]
    assert y.max() < HALLWAY.width / 2 - DISC.footprint_radius
    assert y[-1] > 1.0  # it did drive towards the wall
    # The same drive without ORCA hits the wall.
    blind = simulate(sc, [StraightToGoal()], [DISC], max_steps=40)
    assert (blind.contacts[:, 2] == -1).any()


def _obs(positions, velocities, goals, arrived) -> Observation:
    positions = np.asarray(positions, float)
    n = len(positions)
    return Observation(step=3, dt=0.2, positions=positions,
                       velocities=np.asarray(velocities, float), starts=positions.copy(),
                       goals=np.asarray(goals, float),
                       history=positions[None], arrived=np.asarray(arrived, bool),
                       masses=np.full(n, 20.0), radii=np.full(n, 0.25))


def test_arrived_agents_leave_orcas_view() -> None:
    orca = ORCA(HALLWAY)
    # Agent 1 stands 1 m ahead of agent 0, on its way to its goal.
    pos, vel, goals = [[-3.0, 0.0], [-2.0, 0.0]], [[1.2, 0.0], [0.0, 0.0]], [[4.0, 0.0], [-2, 0]]
    pref = orca.preferred_velocities(_obs(pos, vel, goals, [False, True]), np.array([0]))
    np.testing.assert_allclose(pref, [[1.2, 0.0]])
    blocked = orca.velocities(_obs(pos, vel, goals, [False, False]), np.array([0]))
    assert np.linalg.norm(blocked[0] - pref[0]) > 0.1  # avoids it
    free = orca.velocities(_obs(pos, vel, goals, [False, True]), np.array([0]))
    np.testing.assert_allclose(free, pref, atol=1e-5)  # arrived: not there any more
    again = orca.velocities(_obs(pos, vel, goals, [False, False]), np.array([0]))
    np.testing.assert_array_equal(again, blocked)  # and back, with no state left over


def test_orca_avoids_a_non_orca_agent() -> None:
    # A straight-line robot crosses the ORCA agent's path; ORCA (alone) must give way.
    sc = _scenario(HALLWAY, [[-3.0, 0.0], [3.0, 0.0]], [[3.0, 0.0], [-3.0, 0.0]])
    traj = simulate(sc, [ORCA(HALLWAY), StraightToGoal()], [DISC, DISC])
    assert (traj.arrival_steps > 0).all()
    assert traj.contacts.shape[0] == 0


@pytest.mark.parametrize("field,value", [("time_horizon", 0.0), ("max_speed", -1.0),
                                         ("radius_margin", float("nan"))])
def test_bad_orca_parameters_are_config_errors(field: str, value: float) -> None:
    with pytest.raises(ConfigError, match=field):
        ORCAParams(**{field: value})


def test_orca_steers_around_an_agent_parked_on_its_goal_under_the_stay_rule() -> None:
    # Agent 1 parks in the middle of agent 0's straight path and stays there as an obstacle.
    sc = _scenario(HALLWAY, [[-4.0, 0.0], [0.0, 1.2]], [[4.0, 0.0], [0.0, 0.0]])
    orca = ORCA(HALLWAY)
    traj = simulate(sc, [orca, orca], [DISC, DISC], arrival="stay")
    assert (traj.arrival_steps > 0).all()
    assert traj.arrival_steps[1] < traj.arrival_steps[0]
    assert traj.contacts.shape[0] == 0
    gap = np.linalg.norm(traj.positions[:, 0] - traj.positions[:, 1], axis=1)
    assert gap.min() > 2 * DISC.footprint_radius


def test_orca_is_a_registered_crowd_policy(tmp_path) -> None:
    from scn_mujoco.cli import main
    from scn_mujoco.config import RunConfig
    from scn_mujoco.episode import build_episode
    from scn_mujoco.policies import policy_spec

    spec = policy_spec("orca")
    assert spec.role == "crowd" and spec.shared_instance
    ep = build_episode(RunConfig(arena="atrium", n_agents=4, policies=("orca",), seed=3))
    assert len({id(p) for p in ep.policies}) == 1  # one instance for the whole crowd
    traj = ep.run()
    assert (traj.arrival_steps > 0).all() and traj.contacts.shape[0] == 0
    tuned = build_episode(RunConfig(n_agents=2, policies=("orca",),
                                    options={"orca": {"time_horizon": 3.0}}))
    assert tuned.policies[0].params.time_horizon == 3.0
    with pytest.raises(ConfigError, match="bogus"):
        build_episode(RunConfig(n_agents=2, policies=("orca",), options={"orca": {"bogus": 1}}))
    out = tmp_path / "run"
    assert main(["run", "--policy", "straight,orca,sf", "--agents", "3", "--out", str(out)]) == 0
    assert (out / "trajectory.npz").exists()

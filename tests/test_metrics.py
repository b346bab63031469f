"""Per-agent metrics on hand-made trajectories with known answers."""

from __future__ import annotations

import numpy as np
import pytest

from scn_mujoco.errors import ConfigError
from scn_mujoco.metrics import agent_metrics, footprint_radii, time_to_collision
from scn_mujoco.trajectory import Trajectory


def _traj(positions: np.ndarray, velocities: np.ndarray, goals: np.ndarray,
          arrival: list[int], rule: str = "leave") -> Trajectory:
    n = positions.shape[1]
    return Trajectory(positions=positions, velocities=velocities, starts=positions[0].copy(),
                      goals=goals, dt=0.2, arrival_steps=np.array(arrival),
                      policies=["sf"] * n, contacts=np.zeros((0, 4)), arena="atrium",
                      goal_radius=0.3, radii=np.full(n, np.nan), outline=np.zeros((0, 2)),
                      robots=["disc"] * n, arrival_rule=rule)


def _approach() -> Trajectory:
    """Agent 0 drives at 1 m/s along x towards agent 1, parked at (1, 0) from step 0."""
    k = np.arange(6)
    p = np.zeros((6, 2, 2))
    p[:, 0, 0] = -1.0 + 0.2 * k
    p[:, 1] = [1.0, 0.0]
    v = np.zeros_like(p)
    v[:, 0, 0] = 1.0
    return _traj(p, v, np.array([[3.0, 0.0], [1.0, 0.0]]), [-1, 0])


def test_time_to_collision_of_two_discs() -> None:
    ttc = time_to_collision(np.array([[2.0, 0.0], [2.0, 0.0], [0.3, 0.0], [2.0, 0.0]]),
                            np.array([[-1.0, 0.0], [1.0, 0.0], [0.0, 0.0], [0.0, -1.0]]),
                            np.array([0.5, 0.5, 0.5, 0.5]))
    # closing at 1 m/s from 2 m: 1.5 s; separating: never; touching: 0; passing 2 m aside: never
    np.testing.assert_allclose(ttc, [1.5, np.inf, 0.0, np.inf])
    # an offset pass that grazes: |(2, 0.4) + t (-1, 0)| = 0.5 at t = 2 - 0.3
    assert time_to_collision(np.array([2.0, 0.4]), np.array([-1.0, 0.0]),
                             np.array(0.5)) == pytest.approx(1.7)


def test_parked_robot_counts_only_under_stay() -> None:
    tr = _approach()
    assert footprint_radii(tr) == pytest.approx([0.25, 0.25])
    leave = agent_metrics(tr, arrival="leave")
    stay = agent_metrics(tr, arrival="stay")
    # leave: agent 1 is in the scene only at its arrival step 0 (2 m away, closing at 1 m/s)
    assert leave["min_distance"][0] == pytest.approx(2.0)
    assert leave["min_ttc"][0] == pytest.approx(1.5)
    assert leave["time_personal"][0] == 0.0
    # stay: distances 2.0 .. 1.0 m; within 1.2 m only at the last step (1.0 m)
    assert stay["min_distance"][0] == pytest.approx(1.0)
    assert stay["min_ttc"][0] == pytest.approx(0.5)
    assert stay["time_personal"][0] == pytest.approx(0.2)
    assert stay["time_intimate"][0] == 0.0
    with pytest.raises(ConfigError, match="arrival rule"):
        agent_metrics(tr, arrival="hover")
    # by default the rule the trajectory ran under
    parked = _traj(tr.positions, tr.velocities, tr.goals, [-1, 0], rule="stay")
    assert agent_metrics(parked)["min_distance"][0] == pytest.approx(1.0)
    assert agent_metrics(tr)["min_distance"][0] == pytest.approx(2.0)


def test_episode_min_pairwise_distance_skips_agents_that_left() -> None:
    """The parked agent 1 of _approach is 1.0 m from agent 0 at the end (stay), never under
    leave after its arrival at step 0: there the closest approach is the 2.0 m of step 0."""
    from scn_mujoco.metrics import episode_metrics

    tr = _approach()
    assert episode_metrics(tr)["min_pairwise_distance"] == pytest.approx(2.0)
    assert episode_metrics(tr, arrival="stay")["min_pairwise_distance"] == pytest.approx(1.0)
    one = _traj(tr.positions[:, :1], tr.velocities[:, :1], tr.goals[:1], [-1])
    assert episode_metrics(one)["min_pairwise_distance"] is None


def test_path_ratio_and_spl() -> None:
    p = np.zeros((5, 3, 2))
    p[:, 0, 0] = 0.425 * np.arange(5)  # straight to (2, 0): arrives at step 4, 0.3 m short
    p[:, 1] = [[0, 3], [0.5, 3.5], [1.0, 4.0], [1.5, 3.5], [2.0, 3.0]]  # a tent to (2.3, 3)
    p[:, 2] = [[-3.0, -3.0]] * 5  # never moves, never arrives
    tr = _traj(p, np.zeros_like(p), np.array([[2.0, 0.0], [2.3, 3.0], [3.0, -3.0]]),
               [4, 4, -1])
    m = agent_metrics(tr, radii=np.full(3, 0.25))
    assert m["path_ratio"][0] == pytest.approx(1.0)
    assert m["spl"][0] == pytest.approx(1.0)
    tent = 4 * np.hypot(0.5, 0.5)
    assert m["path_ratio"][1] == pytest.approx(tent / 2.0)
    assert m["spl"][1] == pytest.approx(2.0 / tent)
    assert np.isnan(m["path_ratio"][2]) and m["spl"][2] == 0.0
    np.testing.assert_allclose(m["ttd"], [0.8, 0.8, np.nan])

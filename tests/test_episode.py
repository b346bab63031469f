"""RunConfig and build_episode: one assembly, a steppable episode, overrides, arrival rules."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from scn_mujoco.config import RunConfig, default_config, demo_config
from scn_mujoco.controllers.base import PlanarForce, PlanarVelocity
from scn_mujoco.episode import build_episode, make_scenario, run_episode
from scn_mujoco.errors import ConfigError
from scn_mujoco.trajectory import Trajectory


def test_config_defaults_replace_and_validation() -> None:
    cfg = default_config("hallway", 3)
    assert cfg.agent_policies == ("sf", "sf", "sf")
    assert cfg.steps == 300 and cfg.arrival == "leave" and cfg.goal_radius == 0.3
    assert demo_config(2).agent_policies == ("scn", "sf", "sf", "sf")
    assert dataclasses.replace(cfg, n_agents=2).agent_policies == ("sf", "sf")
    assert RunConfig(n_agents=2, policies="scn, sf").policies == ("scn", "sf")
    # the agent count follows the listed policies (or robots), as ``run --agents`` does
    assert RunConfig(policies=("straight", "sf", "sf")).n_agents == 3
    assert RunConfig(robots=("disc", "square")).n_agents == 2 and RunConfig().n_agents == 4
    for bad in ({"n_agents": 0}, {"arrival": "hover"}, {"policies": ("sf", "sf")},
                {"max_steps": 0}, {"goal_radius": -1.0}, {"seed": -3}):
        with pytest.raises(ConfigError):
            dataclasses.replace(cfg, **bad)


def test_unknown_names_refused_before_any_work() -> None:
    with pytest.raises(ConfigError, match="unknown policy 'nope'"):
        build_episode(RunConfig(policies=("nope",)))
    with pytest.raises(ConfigError, match="unknown arena"):
        build_episode(RunConfig(arena="moon"))
    with pytest.raises(ConfigError, match=r"options for 'scnn', which is not a policy of this"
                                          r" run \(scn, sf\)"):  # (it ran with the defaults)
        RunConfig(policies=("scn", "sf", "sf", "sf"), options={"scnn": {"lam": 0.0}})
    # names are case-insensitive, as in --policy (options keyed "SCN" were dropped unnoticed)
    assert RunConfig(policies=("scn", "sf"), n_agents=2,
                     options={"SCN": {"lam": 0.0}}).policy_options("scn") == {"lam": 0.0}
    with pytest.raises(ConfigError, match="name a policy twice"):
        RunConfig(policies=("scn",), options={"scn": {}, "Scn": {}})


def test_stepping_by_hand_equals_run() -> None:
    cfg = RunConfig(n_agents=3, seed=5, max_steps=25)
    whole = run_episode(cfg)
    ep = build_episode(cfg)
    obs = ep.reset()
    assert obs.step == 0 and np.array_equal(obs.positions, whole.positions[0])
    arrived = []
    while not (ep.done or ep.truncated):
        result = ep.step()
        arrived += result.arrived.tolist()
        assert result.step == ep.step_index
    traj = ep.trajectory()
    assert np.array_equal(traj.positions, whole.positions)
    assert np.array_equal(traj.velocities, whole.velocities)
    assert sorted(arrived) == sorted(np.flatnonzero(whole.arrival_steps > 0).tolist())
    with pytest.raises(ConfigError, match="over"):
        ep.step()
    # reset() starts again from scratch and gives the same episode.
    ep.reset()
    assert np.array_equal(ep.run().positions, whole.positions)


def test_override_replaces_the_policy_of_one_agent() -> None:
    cfg = RunConfig(n_agents=3, seed=1, max_steps=10)
    free = run_episode(cfg)
    ep = build_episode(cfg)
    ep.reset()
    hold = {0: PlanarVelocity(np.zeros(3))}
    while not (ep.done or ep.truncated):
        ep.step(hold)
    held = ep.trajectory()
    moved_free = np.linalg.norm(free.positions[-1, 0] - free.positions[0, 0])
    moved_held = np.linalg.norm(held.positions[-1, 0] - held.positions[0, 0])
    assert moved_free > 1.0
    assert moved_held < 0.05
    ep.reset()
    with pytest.raises(ConfigError, match=r"override for agent 1 is a PlanarVelocity of shape"
                                          r" \(2,\) for 1 agent; expected \(1, 3\)"):
        ep.step({1: PlanarVelocity(np.zeros(2))})
    with pytest.raises(ConfigError, match="override for agent 1 is a PlanarVelocity that is "
                                          "not numbers"):
        ep.step({1: PlanarVelocity(["a", "b", "c"])})


def _crossing_config(arrival: str) -> tuple[RunConfig, object]:
    """Agent 0 parks on (0, 0) after 1.5 m; agent 1 drives through that spot later."""
    cfg = RunConfig(arena="hallway", n_agents=2, policies=("sf",), seed=0, max_steps=80,
                    arrival=arrival)
    base = make_scenario(cfg)
    scenario = dataclasses.replace(base, starts=np.array([[-1.5, 0.0], [-5.0, 0.15]]),
                                   goals=np.array([[0.0, 0.0], [5.0, 0.15]]))
    return cfg, scenario


def test_arrival_rule_stay_keeps_parked_robots_as_obstacles() -> None:
    runs: dict[str, Trajectory] = {}
    collidable: dict[str, bool] = {}
    for rule in ("leave", "stay"):
        cfg, scenario = _crossing_config(rule)
        ep = build_episode(cfg, scenario=scenario)
        runs[rule] = ep.run()
        geoms = ep.world.agent_collision_geoms[0]
        collidable[rule] = bool((ep.world.model.geom_contype[geoms] != 0).all())
        assert runs[rule].arrival_rule == rule
    assert collidable == {"leave": False, "stay": True}
    for traj in runs.values():
        assert 0 < traj.arrival_steps[0] < traj.arrival_steps[1]
    parked = {rule: slice(int(t.arrival_steps[0]), None) for rule, t in runs.items()}
    gap = {rule: np.linalg.norm(t.positions[parked[rule], 1] - t.positions[parked[rule], 0],
                                axis=1).min() for rule, t in runs.items()}
    # leave: agent 1 drives through the parked robot's footprint (0.25 m + 0.25 m): it is
    # not there for anyone. stay: the social force keeps agent 1 well clear of it.
    assert gap["leave"] < 0.5
    assert gap["stay"] > 0.8
    stay = runs["stay"]
    v_parked = np.linalg.norm(stay.velocities[-1, 0])
    assert v_parked < 0.05


def test_config_fields_reach_the_loop_world_and_planner() -> None:
    cfg = RunConfig(n_agents=4, policies=("scn", "sf", "sf", "sf"), max_steps=3,
                    goal_radius=0.5, dt=0.1, physics_timestep=0.005)
    ep = build_episode(cfg)
    assert ep.world.dt == 0.1 and ep.world.substeps == 20
    goal_geom = ep.world.model.geom("goal0")
    assert goal_geom.size[0] == pytest.approx(0.5)
    planner = ep.policies[0]
    assert np.linalg.norm(planner.offsets[0, -1]) == pytest.approx(3 * 1.2 * 0.1)
    traj = ep.run()
    assert traj.dt == 0.1 and traj.goal_radius == 0.5
    assert traj.radii.tolist() == [0.25] * 4
    assert np.allclose(np.linalg.norm(traj.outline, axis=1), 4.0)


def test_trajectory_round_trip_keeps_radii_outline_rule(tmp_path) -> None:
    cfg = RunConfig(arena="hallway", n_agents=2, max_steps=4, arrival="stay",
                    robots=("disc", "square"))
    traj = run_episode(cfg)
    traj.save(tmp_path / "t.npz")
    back = Trajectory.load(tmp_path / "t.npz")
    assert np.array_equal(back.radii, traj.radii) and back.radii[0] == 0.25
    assert back.radii[1] != 0.25
    assert back.outline.shape == (5, 2) and np.abs(back.outline).max(axis=0).tolist() == [6, 2]
    assert back.arrival_rule == "stay" and back.robots == ["disc", "square"]


def test_reset_with_a_seed_equals_a_fresh_build() -> None:
    cfg = RunConfig(n_agents=3, seed=0, max_steps=15)
    ep = build_episode(cfg)
    world = ep.world
    first = ep.run()
    ep.reset(seed=7)
    again = ep.run()
    assert ep.world is world and again.seed == 7
    fresh = run_episode(cfg.replace(seed=7))
    assert np.array_equal(again.positions, fresh.positions)
    assert not np.array_equal(again.positions[0], first.positions[0])
    assert np.array_equal(world.model.geom("goal0").pos[:2], fresh.goals[0])


class _Returns:
    """A policy that returns whatever it is given (a plug-in's mistakes)."""

    name = "returns"

    def __init__(self, cmd: object) -> None:
        self.cmd = cmd

    def act(self, obs, agents):
        return self.cmd


@pytest.mark.parametrize("cmd, match", [
    (PlanarVelocity(np.zeros(3)), None),  # one agent: (3,) is taken as (1, 3)
    (PlanarVelocity(np.zeros((2, 3))), r"shape \(2, 3\) for 1 agent; expected \(1, 3\)"),
    (PlanarVelocity(np.zeros((1, 2))), r"shape \(1, 2\)"),
    (PlanarVelocity(np.full((1, 3), np.nan)), "NaN or infinite values for agents \\[0\\]"),
    (PlanarVelocity(np.array([["a", "b", "c"]])), "not numbers"),
    (PlanarVelocity(np.array([["1", "2", "3"]])), "not numbers"),  # (they would convert)
    (PlanarVelocity(np.array([[True, False, False]])), "not numbers"),  # (True was 1 m/s)
    (PlanarForce(np.zeros((1, 3))), r"PlanarForce of shape \(1, 3\)"),
    (PlanarForce(np.array([0.0, np.inf])), "NaN or infinite"),
])
def test_a_policys_command_is_checked_and_the_error_names_it(cmd: object, match: str | None,
                                                             monkeypatch) -> None:
    from scn_mujoco import policies

    for table in ("_REGISTERED", "_RESOLVED"):  # the registration ends with the test
        monkeypatch.setattr(policies, table, dict(getattr(policies, table)))
    policies.register(policies.PolicySpec("returns", lambda s, a, r, o: _Returns(cmd)))
    ep = build_episode(RunConfig(n_agents=2, policies=("returns", "sf"), seed=1, max_steps=5))
    ep.reset()
    if match is None:
        ep.step()
        assert ep.step_index == 1
    else:
        with pytest.raises(ConfigError, match="policy 'returns' returned a .*" + match):
            ep.step()


def test_a_bad_command_names_the_policy_as_asked_for_and_by_its_own_name(monkeypatch) -> None:
    from scn_mujoco import policies

    for table in ("_REGISTERED", "_RESOLVED"):
        monkeypatch.setattr(policies, table, dict(getattr(policies, table)))
    bad = PlanarVelocity(np.full((1, 3), np.nan))
    policies.register(policies.PolicySpec("my-planner", lambda s, a, r, o: _Returns(bad)))
    ep = build_episode(RunConfig(n_agents=2, policies=("my-planner", "sf"), seed=1, max_steps=5))
    ep.reset()
    with pytest.raises(ConfigError, match=r"^policy 'my-planner' \(named 'returns'\) returned a"
                       r" PlanarVelocity with NaN"):
        ep.step()
    assert ep.trajectory().policies[0] == "returns"  # the record keeps the policy's own name


def test_misuse_of_the_python_api_is_one_config_error() -> None:
    for kw, match in ((dict(max_steps=10**12), "max_steps must be an integer from 1 to"),
                      (dict(options=5), "options must map policy names"),
                      (dict(seed=2**64), r"seed must be an integer in \[0, 2\*\*63\)"),
                      (dict(policies="sf,,sf"), "empty item")):
        with pytest.raises(ConfigError, match=match):
            RunConfig(**kw)
    ep = build_episode(RunConfig(n_agents=2, max_steps=5))
    with pytest.raises(ConfigError, match="before reset"):
        ep.step()
    ep.reset()
    with pytest.raises(ConfigError, match="overrides must be a dict"):
        ep.step([1, 2])  # type: ignore[arg-type]
    ep.step()


def test_observation_arrays_are_read_only_views() -> None:
    ep = build_episode(RunConfig(n_agents=3, seed=2, max_steps=10))
    ep.reset()
    ep.step()
    obs = ep.observation()
    goals = ep.world.goals.copy()
    for field in ("positions", "velocities", "starts", "goals", "history", "arrived", "masses",
                  "radii", "left_scene"):
        with pytest.raises(ValueError, match="read-only"):
            getattr(obs, field)[...] = 0
    g = obs.goals[0]
    with pytest.raises(ValueError, match="read-only"):
        g -= obs.positions[0]
    np.testing.assert_array_equal(ep.world.goals, goals)
    # views, not copies: the arrived flags seen now change when the simulator's do
    arrived = obs.arrived
    ep.simulator.recorder.arrived[1] = True
    assert arrived[1]


@pytest.mark.parametrize("key", [7, -1, "0", 1.0, True])
def test_override_for_an_agent_that_does_not_exist_is_refused(key: object) -> None:
    ep = build_episode(RunConfig(n_agents=4, seed=1, max_steps=5))
    ep.reset()
    with pytest.raises(ConfigError, match="agents are the integers 0..3"):
        ep.step({key: PlanarVelocity(np.zeros(3))})


def test_a_robot_too_big_for_the_arena_is_refused_by_the_python_api(tmp_path) -> None:
    from scn_mujoco.errors import RobotContractError

    big = tmp_path / "big.xml"
    big.write_text('<mujoco model="big"><worldbody><body name="base" pos="0 0 0.15">'
                   '<joint name="jx" type="slide" axis="1 0 0"/>'
                   '<joint name="jy" type="slide" axis="0 1 0"/>'
                   '<joint name="jz" type="hinge" axis="0 0 1"/>'
                   '<geom name="foot" type="cylinder" size="0.7 0.1" mass="20"/></body>'
                   '</worldbody><actuator><motor joint="jx" gear="1" ctrlrange="-2000 2000"/>'
                   '<motor joint="jy" gear="1" ctrlrange="-2000 2000"/></actuator></mujoco>')
    with pytest.raises(RobotContractError, match="does not fit the atrium"):
        build_episode(RunConfig(n_agents=2, robot=str(big), policies=("straight", "sf")))

"""Simulation core: arenas, world, social force, velocity controller, contacts, episodes."""

from __future__ import annotations

import dataclasses
import json

import mujoco
import numpy as np
import pytest

from scn_mujoco.arenas import make_arena
from scn_mujoco.batch import run_social_force_batch
from scn_mujoco.cli import main
from scn_mujoco.controllers.base import Observation, PlanarVelocity
from scn_mujoco.controllers.social_force import (
    SocialForce,
    SocialForceParams,
    agent_potential,
    social_accelerations,
    stack_params,
    wall_potential,
)
from scn_mujoco.errors import ConfigError, ScenarioError
from scn_mujoco.robots import load_robot
from scn_mujoco.scenarios import Scenario, Variation, scenario_from_seed
from scn_mujoco.sim import Simulator, simulate
from scn_mujoco.world import World

DISC = load_robot("disc")


@pytest.mark.parametrize("arena_name", ["atrium", "hallway"])
@pytest.mark.parametrize("n", [1, 2, 3, 4, 5, 6])
def test_arenas_compile_and_step_without_warnings(arena_name: str, n: int) -> None:
    arena = make_arena(arena_name)
    sc = scenario_from_seed(arena, n, seed=n)
    world = World(arena, [DISC] * n, sc.starts, sc.goals)
    assert world.model.nbody >= n + 1
    np.testing.assert_allclose(world.positions(), sc.starts, atol=1e-9)
    d = world.data
    d.ctrl[:] = 5.0  # push every actuator for 1 s
    mujoco.mj_step(world.model, d, nstep=int(round(1.0 / world.physics_timestep)))
    assert all(d.warning[i].number == 0 for i in range(len(d.warning)))
    assert np.isfinite(d.qpos).all()
    assert world.index.wall_geoms.size > 0


def test_same_seed_bit_identical_trajectory() -> None:
    arena = make_arena("atrium")
    runs = []
    for _ in range(2):
        sc = scenario_from_seed(arena, 4, seed=11)
        runs.append(simulate(sc, [SocialForce(arena, list(sc.sf_params))] * 4, [DISC] * 4))
    assert runs[0].positions.tobytes() == runs[1].positions.tobytes()
    other = scenario_from_seed(arena, 4, seed=12)
    assert not np.allclose(other.starts, scenario_from_seed(arena, 4, seed=11).starts)


def test_batch_loop_matches_episode_loop() -> None:
    arena = make_arena("atrium")
    scs = [scenario_from_seed(arena, 3, seed=s) for s in range(3)]
    batch = run_social_force_batch(scs, DISC)
    for sc, res in zip(scs, batch, strict=True):
        tr = simulate(sc, [SocialForce(arena, list(sc.sf_params))] * 3, [DISC] * 3)
        assert tr.positions.shape == res.positions.shape
        np.testing.assert_array_equal(tr.positions, res.positions)
        np.testing.assert_array_equal(tr.arrival_steps, res.arrival_steps)


def test_head_on_hallway_pass_without_contact() -> None:
    arena = make_arena("hallway")
    starts = np.array([[-5.0, 0.05], [5.0, -0.05]])
    sc = Scenario(arena, starts, -starts[:, ::1] * np.array([1, 1]),
                  (SocialForceParams(),) * 2, seed=0)
    sc = dataclasses.replace(sc, goals=np.array([[5.0, 0.05], [-5.0, -0.05]]))
    tr = simulate(sc, [SocialForce(arena, list(sc.sf_params))] * 2, [DISC] * 2)
    assert (tr.arrival_steps > 0).all()
    assert len(tr.robot_robot_contacts()) == 0
    gap = np.linalg.norm(tr.positions[:, 0] - tr.positions[:, 1], axis=1).min()
    assert gap > 2 * DISC.footprint_radius
    # They really met: the x order swapped.
    assert tr.positions[-1, 0, 0] > tr.positions[-1, 1, 0]


def _fd_gradient(f, x: np.ndarray, h: float = 1e-6) -> np.ndarray:
    g = np.zeros_like(x)
    for k in range(x.size):
        e = np.zeros_like(x)
        e.flat[k] = h
        g.flat[k] = (f(x + e) - f(x - e)) / (2 * h)
    return g


@pytest.mark.parametrize("arena_name", ["atrium", "hallway"])
def test_social_force_is_negative_gradient_of_potentials(arena_name: str) -> None:
    arena = make_arena(arena_name)
    rng = np.random.default_rng(3)
    p = SocialForceParams()
    n = 3
    pos = rng.uniform(-1.5, 1.5, (n, 2))
    vel = rng.normal(0, 0.8, (n, 2))
    goals = rng.uniform(-1.5, 1.5, (n, 2))
    params = stack_params([p] * n)
    acc = social_accelerations(pos, vel, goals, params, arena)
    for a in range(n):
        def potential(xa: np.ndarray, a: int = a) -> float:
            total = wall_potential(arena, xa[None], p.U0, p.R)[0]
            for b in range(n):
                if b != a:
                    total += agent_potential(xa - pos[b], vel[b], p.V0, p.sigma, p.step_time)
            return float(total)

        e = goals[a] - pos[a]
        driving = (p.v0 * e / np.linalg.norm(e) - vel[a]) / p.tau_a
        expected = driving - _fd_gradient(potential, pos[a].copy())
        np.testing.assert_allclose(acc[a], expected, rtol=1e-5, atol=1e-5)


def test_field_of_view_weight() -> None:
    arena = make_arena("atrium", radius=40.0, start_radius=30.0)
    p = SocialForceParams(c=0.2)
    params = stack_params([p, p])
    pos = np.array([[0.0, 0.0], [0.0, -1.0]])  # agent 1 is behind agent 0 (0 walks +y)
    goals = np.array([[0.0, 5.0], [0.0, -6.0]])
    vel = np.zeros((2, 2))
    weighted = social_accelerations(pos, vel, goals, params, arena)
    iso = social_accelerations(pos, vel, goals, stack_params([SocialForceParams()] * 2), arena)
    drive = (p.v0 * np.array([0, 1.0])) / p.tau_a
    np.testing.assert_allclose(weighted[0] - drive, 0.2 * (iso[0] - drive), rtol=1e-9)


class _Constant:
    name = "constant"

    def __init__(self, command: np.ndarray) -> None:
        self.command = command

    def act(self, obs: Observation, agents: np.ndarray) -> PlanarVelocity:
        return PlanarVelocity(np.tile(self.command, (len(agents), 1)))


def test_velocity_controller_tracks_command_within_5_percent() -> None:
    arena = make_arena("atrium", radius=20.0, start_radius=15.0)
    command = np.array([0.8, -0.6, 0.5])
    for robot in (DISC, load_robot("square")):
        world = World(arena, [robot], np.array([[-5.0, 0.0]]), np.array([[5.0, 0.0]]))
        scenario = Scenario(arena, world.starts, world.goals, (SocialForceParams(),))
        tr = Simulator(world, [_Constant(command)], scenario, max_steps=5).run()
        v = tr.velocities[-1, 0]
        assert np.linalg.norm(v - command[:2]) <= 0.05 * np.linalg.norm(command[:2]), robot.name
        assert abs(world.yaw_rates()[0] - command[2]) <= 0.05 * command[2]


@pytest.mark.parametrize("command, expected", [
    ((1e6, 1e5, 0.0), (2.0, 0.2, 0.0)),   # scaled whole (clipped per slide it drove at 45 deg)
    ((0.8, -0.6, 100.0), (0.8, -0.6, 3.0)),  # yaw clipped alone (it left 0.05 m/s of 1 m/s)
])
def test_commands_past_the_limits_keep_their_direction_and_translation(command, expected
                                                                       ) -> None:
    arena = make_arena("atrium", radius=20.0, start_radius=15.0)
    world = World(arena, [DISC], np.array([[-5.0, 0.0]]), np.array([[5.0, 0.0]]))
    scenario = Scenario(arena, world.starts, world.goals, (SocialForceParams(),))
    tr = Simulator(world, [_Constant(np.array(command))], scenario, max_steps=8).run()
    v, expected = tr.velocities[-1, 0], np.array(expected)
    assert np.linalg.norm(v - expected[:2]) <= 0.05 * np.linalg.norm(expected[:2])
    assert abs(world.yaw_rates()[0] - expected[2]) <= 0.05 * max(expected[2], 1.0)


def test_overlapping_discs_register_contact() -> None:
    arena = make_arena("atrium")
    starts = np.array([[0.0, 0.0], [0.4, 0.0]])  # 0.1 m overlap
    sc = Scenario(arena, starts, np.array([[0.0, 0.0], [0.4, 0.0]]) + [[-2, 0], [2, 0]],
                  (SocialForceParams(),) * 2, seed=0)
    tr = simulate(sc, [SocialForce(arena, list(sc.sf_params))] * 2, [DISC] * 2, max_steps=1)
    rr = tr.robot_robot_contacts()
    assert len(rr) == 1
    step, a, b, depth = rr[0]
    assert (step, a, b) == (1, 0, 1) and depth > 0


def test_wall_contact_registered() -> None:
    arena = make_arena("hallway")
    starts = np.array([[0.0, 1.9]])  # footprint pokes through the north wall (y = 2)
    sc = Scenario(arena, starts, np.array([[3.0, 1.5]]), (SocialForceParams(),), seed=0)
    tr = simulate(sc, [SocialForce(arena, list(sc.sf_params))], [DISC], max_steps=1)
    assert len(tr.robot_wall_contacts()) == 1


def test_scenarios_follow_the_paper_setup() -> None:
    atrium = make_arena("atrium")
    sc = scenario_from_seed(atrium, 5, 2, variation=Variation.none())
    np.testing.assert_allclose(np.linalg.norm(sc.starts, axis=1), atrium.start_radius)
    np.testing.assert_allclose(sc.goals, -sc.starts)
    d = np.linalg.norm(sc.starts[:, None] - sc.starts[None], axis=-1) + np.eye(5) * 9
    assert d.min() >= 1.0
    hallway = make_arena("hallway")
    sh = scenario_from_seed(hallway, 4, 2, variation=Variation.none())
    ax, ay = hallway.length / 2 - hallway.margin, hallway.width / 2 - hallway.margin
    on_edge = np.isclose(np.abs(sh.starts[:, 0]), ax) | np.isclose(np.abs(sh.starts[:, 1]), ay)
    assert on_edge.all()
    varied = scenario_from_seed(atrium, 5, 2)
    assert not np.allclose(varied.starts, sc.starts)
    assert len({p.v0 for p in varied.sf_params}) == 5


def test_impossible_scenarios_refused() -> None:
    with pytest.raises(ScenarioError, match="do not fit"):
        scenario_from_seed(make_arena("atrium"), 40, 0)
    with pytest.raises(ScenarioError):
        scenario_from_seed(make_arena("hallway"), 0, 0)
    with pytest.raises(ConfigError, match="unknown arena"):
        make_arena("moon")


def test_cli_run_writes_outputs(tmp_path, capsys) -> None:
    out = tmp_path / "run"
    rc = main(["run", "--arena", "hallway", "--agents", "3", "--policy", "sf", "--seed", "4",
               "--out", str(out), "--max-steps", "80"])
    assert rc == 0
    with np.load(out / "trajectory.npz") as z:
        pos = z["positions"]
        assert pos.ndim == 3 and pos.shape[1:] == (3, 2) and pos.dtype == np.float64
        assert z["arrival_steps"].shape == (3,)
        assert list(z["policies"]) == ["sf"] * 3
        steps = z["arrival_steps"]
    metrics = json.loads((out / "metrics.json").read_text())
    for i, t in enumerate(metrics["time_to_destination"]):
        assert (t is None) == (steps[i] < 0)
        if t is not None:
            assert t == pytest.approx(steps[i] * 0.2)
    assert "robot_robot_events" in metrics["collisions"]
    assert "arrived" in capsys.readouterr().out


@pytest.mark.parametrize(
    "argv, message",
    [
        (["--arena", "moon"], "unknown arena"),
        (["--policy", "dance"], "unknown policy"),
        (["--agents", "0"], "must be positive"),
        (["--agents", "60"], "do not fit"),
        (["--agents", "3", "--policy", "sf,sf"], "2 policies given for 3 agents"),
        (["--robot", "/no/such/robot.xml"], "does not exist"),
    ],
)
def test_cli_bad_input_one_line_exit_2_nothing_written(tmp_path, capsys, argv, message) -> None:
    out = tmp_path / "out"
    rc = main(["run", "--out", str(out), *argv])
    err = capsys.readouterr().err.strip()
    assert rc == 2
    assert message in err and len(err.splitlines()) == 1
    assert not out.exists()


def test_agents_default_to_one_per_listed_policy(tmp_path, capsys) -> None:
    import json

    for policy, n in (("scn,sf,sf", 3), ("sf", 4)):  # (one name: the default 4)
        out = tmp_path / policy.replace(",", "_")
        assert main(["run", "--policy", policy, "--max-steps", "2", "--out", str(out)]) == 0
        assert json.loads((out / "metrics.json").read_text())["n_agents"] == n


def test_cli_malformed_robot(tmp_path, capsys) -> None:
    bad = tmp_path / "bad.xml"
    bad.write_text("<mujoco><worldbody><body name='b'>")
    out = tmp_path / "out"
    assert main(["run", "--robot", str(bad), "--out", str(out)]) == 2
    assert "not valid MJCF" in capsys.readouterr().err
    assert not out.exists()


@pytest.mark.parametrize("angle_deg", [0.0, 37.0, 90.0, 180.0, 270.0])
def test_atrium_wall_is_a_continuous_ring(angle_deg: float) -> None:
    """A disc touching the wall anywhere on the ring registers a wall contact; 5 cm off, none."""
    arena = make_arena("atrium")
    a = np.deg2rad(angle_deg)
    direction = np.array([np.cos(a), np.sin(a)])
    for centre, touching in ((arena.radius - 0.24, True), (arena.radius - 0.30, False)):
        start = centre * direction
        world = World(arena, [DISC], start[None], -start[None])
        mujoco.mj_forward(world.model, world.data)
        geoms = np.asarray(world.data.contact.geom).reshape(-1, 2)
        walls = world.index.is_wall[geoms].any(axis=1) if len(geoms) else np.zeros(0, bool)
        assert bool(walls.any()) == touching, (angle_deg, centre)

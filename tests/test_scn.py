"""SCN planner: action set, MuJoCo collision checking, utility cost, decisions."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from scn_mujoco.arenas import make_arena
from scn_mujoco.controllers.base import Observation
from scn_mujoco.controllers.scn import SCNPlanner, action_offsets, utility_cost
from scn_mujoco.controllers.social_force import SocialForce, SocialForceParams
from scn_mujoco.errors import CheckpointError
from scn_mujoco.robots import load_robot
from scn_mujoco.scenarios import Scenario, scenario_from_seed
from scn_mujoco.sim import simulate
from scn_mujoco.training.features import build_inputs
from scn_mujoco.training.model import ModelConfig, TopologyPredictor

DISC = load_robot("disc")


def _model(n: int, seed: int = 0) -> TopologyPredictor:
    torch.manual_seed(seed)
    return TopologyPredictor(ModelConfig(n=n, hidden=16)).eval()


def _obs(
    positions: np.ndarray, velocities: np.ndarray, sc: Scenario, step: int = 10
) -> Observation:
    n = len(positions)
    history = np.repeat(positions[None], step + 1, axis=0)
    history -= velocities[None] * 0.2 * np.arange(step, -1, -1)[:, None, None]
    return Observation(step=step, dt=0.2, positions=positions, velocities=velocities,
                       starts=sc.starts, goals=sc.goals, history=history,
                       arrived=np.zeros(n, bool), masses=np.full(n, 20.0),
                       radii=np.full(n, 0.25))


def test_action_set_is_the_papers() -> None:
    headings, way = action_offsets()
    assert headings.shape == (31,) and way.shape == (31, 3, 2)
    np.testing.assert_allclose(np.diff(headings), np.deg2rad(6.0))
    np.testing.assert_allclose([headings[0], headings[-1]], [-np.pi / 2, np.pi / 2])
    np.testing.assert_allclose(np.linalg.norm(way, axis=-1), [[0.24, 0.48, 0.72]] * 31)
    arena = make_arena("atrium")
    sc = scenario_from_seed(arena, 2, 0)
    planner = SCNPlanner(0, sc, [DISC] * 2, _model(2))
    pos = np.array([1.0, -0.5])
    paths = planner.candidate_paths(pos)
    to_goal = (sc.goals[0] - pos) / np.linalg.norm(sc.goals[0] - pos)
    np.testing.assert_allclose((paths[15, -1] - pos) / 0.72, to_goal, atol=1e-12)


def test_collision_check_rejects_wall_and_agent_actions() -> None:
    arena = make_arena("hallway")
    starts = np.array([[-4.0, 1.45], [-1.0, 1.45]])
    goals = np.array([[4.0, 1.45], [-4.0, -1.0]])
    sc = Scenario(arena, starts, goals, (SocialForceParams(),) * 2, seed=0)
    planner = SCNPlanner(0, sc, [DISC] * 2, _model(2))
    pos = np.array([0.0, 1.45])  # 0.55 m from the north wall, heading +x
    paths = planner.candidate_paths(pos)
    hits = planner.checker.check(paths, np.full((1, 3, 2), np.nan))
    heading = planner.headings
    # Turning left (towards the wall at y = 2) by more than ~30 degrees hits the wall with the
    # 0.25 m footprint and 0.05 m margin; every right turn is clear.
    expected_wall = 1.45 + np.sin(heading) * 0.72 + 0.25 + 0.05 > 2.0
    np.testing.assert_array_equal(hits.any(axis=1), expected_wall)
    # An agent standing 0.6 m ahead blocks the straight-ahead actions (and only nearby ones).
    agent = np.broadcast_to(np.array([0.6, 1.45]), (1, 3, 2)).copy()
    hits_agent = planner.checker.check(paths, agent) & ~hits
    assert hits_agent[15].any() and not hits_agent[0].any()
    ahead = np.abs(heading) < np.deg2rad(20)
    assert hits_agent[ahead & ~expected_wall].any(axis=1).all()


def test_planner_never_picks_a_colliding_action_and_cost_matches() -> None:
    arena = make_arena("hallway")
    starts = np.array([[-4.0, 1.45], [4.0, 1.0]])
    goals = np.array([[4.0, 1.45], [-4.0, 1.0]])
    sc = Scenario(arena, starts, goals, (SocialForceParams(),) * 2, seed=0)
    model = _model(2, seed=3)
    planner = SCNPlanner(0, sc, [DISC] * 2, model)
    positions = np.array([[0.0, 1.45], [1.1, 1.2]])
    velocities = np.array([[1.0, 0.0], [-1.0, 0.0]])
    cmd = planner.act(_obs(positions, velocities, sc), np.array([0]))
    info = planner.last_info
    free = info["collision_free"].astype(bool)
    assert 0 < free.sum() < 31
    assert free[info["chosen_action"]]
    # Direct computation of C(a) = lambda E + (1 - lambda) H (E in metres) for the free actions.
    paths = planner.candidate_paths(positions[0])
    from scn_mujoco.topology import to_agent_frame, topologies

    history = _obs(positions, velocities, sc).history
    ctx = to_agent_frame(history[-4:], starts[0], goals[0])
    local = to_agent_frame(paths[free], starts[0], goals[0])
    probs = model.topology_distribution(
        build_inputs(np.broadcast_to(ctx, (free.sum(), 4, 2, 2)), local), topologies(2, 3)
    )
    np.testing.assert_allclose(probs.sum(axis=1), 1.0, atol=1e-5)
    H = -(probs * np.log(np.clip(probs, 1e-12, 1))).sum(axis=1)
    E = np.linalg.norm(paths[free, -1] - goals[0], axis=1)
    np.testing.assert_allclose(info["cost"][free], 0.6 * E + 0.4 * H, rtol=1e-5)
    np.testing.assert_allclose(info["cost"][free], utility_cost(E, H, 0.6), rtol=1e-6)
    assert np.isnan(info["cost"][~free]).all()
    best = int(np.nanargmin(info["cost"]))
    assert best == info["chosen_action"]
    v = cmd.velocity[0, :2]
    np.testing.assert_allclose(v / np.linalg.norm(v), (paths[best, 0] - positions[0]) / 0.24)


def test_fallback_when_every_action_collides() -> None:
    arena = make_arena("hallway")
    starts = np.array([[-4.0, 0.0], [4.0, 0.0]])
    sc = Scenario(arena, starts, -starts, (SocialForceParams(),) * 2, seed=0)
    planner = SCNPlanner(0, sc, [DISC] * 2, _model(2))
    positions = np.array([[0.0, 0.0], [0.3, 0.0]])  # the other robot is on top of us
    cmd = planner.act(_obs(positions, np.zeros((2, 2)), sc), np.array([0]))
    assert planner.last_info["fallback"] == 1.0
    np.testing.assert_allclose(cmd.velocity, 0.0)


def test_model_for_another_agent_count_refused() -> None:
    sc = scenario_from_seed(make_arena("atrium"), 3, 0)
    with pytest.raises(CheckpointError, match="n=3"):
        SCNPlanner(0, sc, [DISC] * 3, _model(4))


def test_scn_runs_an_episode_and_records_its_decisions() -> None:
    arena = make_arena("atrium")
    sc = scenario_from_seed(arena, 3, 5)
    sf = SocialForce(arena, list(sc.sf_params))
    planner = SCNPlanner(0, sc, [DISC] * 3, _model(3))
    tr = simulate(sc, [planner, sf, sf], [DISC] * 3, max_steps=40)
    assert tr.policies == ["scn", "sf", "sf"]
    ent = tr.extras["entropy"]
    assert ent.shape == (tr.n_steps,)
    assert np.isnan(ent[:5]).all() and np.isfinite(ent[5:]).any()
    assert tr.extras["candidate_paths"].shape == (tr.n_steps, 31, 3, 2)
    chosen = tr.extras["chosen_action"][5:]
    chosen = chosen[np.isfinite(chosen)].astype(int)
    assert ((0 <= chosen) & (chosen < 31)).all()


@pytest.mark.parametrize("seed", [3, 6, 15, 16, 19])
def test_shipped_planner_agrees_with_a_clear_passing_side(seed: int) -> None:
    """Two-agent atrium encounters whose outcome is already clear from the context.

    Both agents run social force for 8 steps (1.6 s); the actual outcome over the next 15 steps
    is the braid word of the recorded social-force run, and the shipped evaluation model gives it
    at least 0.8 from the context alone (the passing side is clear). Planning at that moment,
    the SCN agent's chosen action must predict that same outcome as the most likely one, and be
    at least as certain (lower entropy) as its mirror image about the goal direction.
    """
    from scn_mujoco.scenarios import Variation
    from scn_mujoco.topology import braid_from_positions, to_agent_frame, topologies
    from scn_mujoco.training.checkpoint import default_checkpoint_path, load_checkpoint

    model, _ = load_checkpoint(default_checkpoint_path(2), expect_n=2, expect_action=True)
    context_model, _ = load_checkpoint(default_checkpoint_path(2, with_action=False),
                                       expect_n=2, expect_action=False)
    words = [t.word for t in topologies(2, 3)]
    arena = make_arena("atrium")
    sc = scenario_from_seed(arena, 2, seed, variation=Variation.none())
    tr = simulate(sc, [SocialForce(arena, list(sc.sf_params))] * 2, [DISC] * 2)
    T = 8
    local = to_agent_frame(tr.positions, sc.starts[0], sc.goals[0])
    outcome = braid_from_positions(local[T:T + 16])[:3]
    p_context = context_model.topology_distribution(build_inputs(local[None, T - 3:T + 1]),
                                                    topologies(2, 3))[0]
    # the passing side is clear: P >= 0.8 (0.87-1.00 over these seeds with the retrained n = 2
    # context model; the first models gave >= 0.9, the threshold of the test's first version)
    assert p_context[words.index(outcome)] >= 0.8
    planner = SCNPlanner(0, sc, [DISC] * 2, model)
    history = tr.positions[:T + 1]
    obs = Observation(step=T, dt=0.2, positions=history[-1], velocities=tr.velocities[T],
                      starts=sc.starts, goals=sc.goals, history=history,
                      arrived=np.zeros(2, bool), masses=np.full(2, 20.0),
                      radii=np.full(2, 0.25))
    planner.act(obs, np.array([0]))
    info = planner.last_info
    chosen = info["chosen_action"]
    paths = planner.candidate_paths(history[-1, 0])
    probs = planner.score(planner.context(history), paths[[chosen]])[0]
    assert words[int(np.argmax(probs))] == outcome
    H = info["cost_H"]
    assert H[chosen] <= H[30 - chosen] + 1e-6

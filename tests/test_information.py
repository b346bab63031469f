"""Information gain of the action and the planner's entropy spread, against direct computations."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from scn_mujoco.controllers.scn import action_offsets
from scn_mujoco.topology import to_agent_frame, topologies
from scn_mujoco.training.features import build_inputs
from scn_mujoco.training.information import (
    candidate_actions_local,
    entropy_spreads,
    info_gain_nats,
    mean_log_prob,
)
from scn_mujoco.training.model import ModelConfig, TopologyPredictor, entropy

K = 3


def _model(n: int, with_action: bool, seed: int) -> TopologyPredictor:
    torch.manual_seed(seed)
    return TopologyPredictor(ModelConfig(n=n, with_action=with_action, hidden=8)).eval()


def _p_true(model: TopologyPredictor, x: np.ndarray, words: np.ndarray) -> np.ndarray:
    """P(true word) looked up in the full distribution over all words (prefix-tree path)."""
    tops = topologies(3, K)
    table = model.topology_distribution(x, tops)
    keys = [tuple(int(t) for t in w if t != 0) for w in words]
    index = {tuple(getattr(t, "word", t)): j for j, t in enumerate(tops)}
    return table[np.arange(len(x)), [index[k] for k in keys]]


def test_info_gain_equals_the_difference_of_mean_log_probabilities():
    rng = np.random.default_rng(0)
    x = rng.normal(size=(12, 7, 7)).astype(np.float32)
    words = np.array([[1, -2, 0], [0, 0, 0], [2, 2, 1], [-1, 0, 0]] * 3, dtype=np.int8)
    act, ctx = _model(3, True, 1), _model(3, False, 2)
    want = (np.log(_p_true(act, x, words).astype(np.float64)).mean()
            - np.log(_p_true(ctx, x[:, :4], words).astype(np.float64)).mean())
    got = info_gain_nats(act, ctx, x, x[:, :4], words, batch_size=5)
    assert got == pytest.approx(want, abs=1e-5)
    assert mean_log_prob(act, x, words) == pytest.approx(
        np.log(_p_true(act, x, words).astype(np.float64)).mean(), abs=1e-5)
    assert info_gain_nats(act, act, x, x, words) == pytest.approx(0.0, abs=1e-12)


def test_candidate_actions_match_the_planners_action_set():
    start, goal = np.array([1.0, -2.0]), np.array([-2.0, 2.0])
    pos_world = np.array([0.3, -0.5])
    headings, offsets = action_offsets()
    theta = np.arctan2(*(goal - pos_world)[::-1])
    rot = np.array([[np.cos(theta), -np.sin(theta)], [np.sin(theta), np.cos(theta)]])
    world = pos_world + offsets @ rot.T  # what SCNPlanner.candidate_paths gives
    want = to_agent_frame(world, start, goal)
    pos_local = to_agent_frame(pos_world[None], start, goal)[0]
    got = candidate_actions_local(pos_local[None], np.array([np.linalg.norm(goal - start)]))[0]
    np.testing.assert_allclose(got, want, atol=1e-12)


def test_entropy_spread_is_max_minus_min_over_the_actions():
    rng = np.random.default_rng(3)
    ctx = rng.normal(size=(2, 4, 3, 2))
    inputs = build_inputs(ctx)
    model = _model(3, True, 4)
    dist = np.array([5.0, 6.0])
    got = entropy_spreads(model, inputs, dist, topologies(3, K))
    for j in range(2):
        acts = candidate_actions_local(ctx[j, -1, 0][None].astype(np.float32).astype(np.float64),
                                       dist[j : j + 1])[0]
        H = entropy(model.topology_distribution(
            build_inputs(np.broadcast_to(ctx[j].astype(np.float32), (31, 4, 3, 2)), acts),
            topologies(3, K)))
        assert got[j] == pytest.approx(H.max() - H.min(), abs=1e-5)
    assert np.all(got >= 0)

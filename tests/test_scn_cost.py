"""The planner's utility cost: the paper's E in metres, lambda as an option, the ablation unit."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from scn_mujoco.arenas import make_arena
from scn_mujoco.controllers.scn import SCNPlanner
from scn_mujoco.controllers.social_force import SocialForce
from scn_mujoco.errors import ConfigError
from scn_mujoco.robots import load_robot
from scn_mujoco.scenarios import scenario_from_seed
from scn_mujoco.sim import simulate
from scn_mujoco.training.model import ModelConfig, TopologyPredictor

DISC = load_robot("disc")


def _model(n: int, seed: int = 0) -> TopologyPredictor:
    torch.manual_seed(seed)
    return TopologyPredictor(ModelConfig(n=n, hidden=16)).eval()


def _episode(lam: float, efficiency: str = "metres", seed: int = 2):
    arena = make_arena("atrium")
    sc = scenario_from_seed(arena, 3, seed)
    sf = SocialForce(arena, list(sc.sf_params))
    planner = SCNPlanner(0, sc, [DISC] * 3, _model(3), lam=lam, efficiency=efficiency)
    return simulate(sc, [planner, sf, sf], [DISC] * 3, max_steps=60)


def test_lambda_one_picks_the_most_efficient_collision_free_action_every_time() -> None:
    tr = _episode(1.0)
    ex = tr.extras
    decided = np.isfinite(ex["chosen_action"]) & (ex["fallback"] == 0)
    assert decided.sum() >= 10
    for k in np.flatnonzero(decided):
        free = ex["collision_free"][k].astype(bool)
        E = ex["cost_E"][k]
        chosen = int(ex["chosen_action"][k])
        assert free[chosen]
        assert E[chosen] == pytest.approx(E[free].min(), abs=1e-12)
        np.testing.assert_allclose(ex["cost"][k][free], E[free], rtol=1e-12)


def test_cost_uses_metres_by_default_and_action_lengths_as_ablation() -> None:
    for efficiency, scale in (("metres", 1.0), ("action_lengths", 0.72)):
        tr = _episode(0.6, efficiency)
        ex = tr.extras
        k = int(np.flatnonzero(np.isfinite(ex["chosen_action"]) & (ex["fallback"] == 0))[0])
        free = ex["collision_free"][k].astype(bool)
        expected = 0.6 * ex["cost_E"][k][free] / scale + 0.4 * ex["cost_H"][k][free]
        np.testing.assert_allclose(ex["cost"][k][free], expected, rtol=1e-9)


def test_lambda_zero_picks_the_lowest_entropy() -> None:
    ex = _episode(0.0).extras
    decided = np.flatnonzero(np.isfinite(ex["chosen_action"]) & (ex["fallback"] == 0))
    for k in decided:
        free = ex["collision_free"][k].astype(bool)
        H = ex["cost_H"][k]
        assert H[int(ex["chosen_action"][k])] == pytest.approx(H[free].min(), abs=1e-12)


@pytest.mark.parametrize("kwargs, match", [({"lam": 1.5}, "lambda"),
                                           ({"efficiency": "feet"}, "efficiency unit")])
def test_bad_cost_options_refused(kwargs: dict, match: str) -> None:
    sc = scenario_from_seed(make_arena("atrium"), 3, 0)
    with pytest.raises(ConfigError, match=match):
        SCNPlanner(0, sc, [DISC] * 3, _model(3), **kwargs)

"""The arrival rules in the study: ``stay`` keeps parked robots colliding and repelling."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest

from scn_mujoco.cli import main
from scn_mujoco.metrics import agent_metrics
from scn_mujoco.study import load_result, parse_planners
from scn_mujoco.study.experiments import conditions, measured_agents
from scn_mujoco.study.runner import ScenarioTask, _run, study_scenario
from scn_mujoco.trajectory import Trajectory


def _crossing(rule: str, crosser: str) -> Trajectory:
    """Agent 0 parks at the hallway's centre at about step 7; agent 1 drives through it."""
    base = study_scenario("hallway", 2, 3)
    scenario = dataclasses.replace(base, starts=np.array([[-1.5, 0.0], [-5.0, 0.15]]),
                                   goals=np.array([[0.0, 0.0], [5.0, 0.15]]))
    task = ScenarioTask(arena="hallway", n=2, index=0, seed=0, max_steps=80, robot="disc",
                        crowd_robot="disc", arrival=rule, crowd="sf", planners=(), checkpoint="",
                        path="")
    return _run(task, scenario, ["straight", crosser])


def _parked_contacts(traj: Trajectory) -> np.ndarray:
    rr = traj.robot_robot_contacts()
    return rr[rr[:, 0] > traj.arrival_steps[0]]


def test_parked_robot_collides_with_a_straight_driver_only_under_stay() -> None:
    leave, stay = _crossing("leave", "straight"), _crossing("stay", "straight")
    assert leave.arrival_rule == "leave" and stay.arrival_rule == "stay"
    assert 0 < stay.arrival_steps[0] < 15
    assert len(_parked_contacts(leave)) == 0  # it left the scene: nothing to hit
    assert len(_parked_contacts(stay)) > 0  # parked: a MuJoCo contact with the passer-by
    assert np.linalg.norm(stay.velocities[-1, 0]) < 0.05  # and it does not drive away


def test_parked_robot_repels_a_social_force_agent_only_under_stay() -> None:
    gaps = {}
    for rule in ("leave", "stay"):
        traj = _crossing(rule, "sf")
        after = slice(int(traj.arrival_steps[0]), None)
        gaps[rule] = np.linalg.norm(traj.positions[after, 1] - traj.positions[after, 0],
                                    axis=1).min()
        m = agent_metrics(traj)
        if rule == "stay":  # the parked robot counts as an agent in the scene
            assert m["min_distance"][1] == pytest.approx(gaps[rule], abs=1e-9)
    assert gaps["leave"] < 0.5 < 0.8 < gaps["stay"]


def test_study_runs_both_rules_with_the_same_entropy_rule(tmp_path: Path) -> None:
    import torch

    from scn_mujoco.training.checkpoint import save_checkpoint
    from scn_mujoco.training.model import ModelConfig, TopologyPredictor

    models = tmp_path / "models"
    torch.manual_seed(0)
    for n in (2, 3):
        save_checkpoint(models / f"scn_n{n}_context.safetensors",
                        TopologyPredictor(ModelConfig(n=n, with_action=False, hidden=8)))
    out = tmp_path / "study"
    assert main(["evaluate", "--agents", "3", "--scenarios", "1", "--seed", "2", "--max-steps",
                 "60", "--checkpoint-dir", str(models), "--workers", "1", "--planner",
                 "straight", "--arrived", "leave,stay", "--variation", "dataset", "--quiet",
                 "--out", str(out)]) == 0
    report = json.loads((out / "report.json").read_text())
    assert sorted(report["cells"]) == ["leave", "stay"]
    planners = parse_planners("straight")
    with np.load(out / "samples.npz") as z:
        for rule in ("leave", "stay"):
            r = load_result(out / "runs" / rule / "n3" / "scenario_000.npz", planners)
            for c in conditions(planners):
                assert r[c.key].arrival_rule == rule, (rule, c.key)
                ent = z[f"{rule}/n3/{c.key}/entropy"][0]
                assert np.isfinite(ent[3:]).all()
                arrival = r[c.key].arrival_steps[measured_agents(c.role, 3)]
                if (arrival >= 0).all():
                    assert (ent[max(arrival.max(), 3):] == 0).all()

"""From saved trajectories to the numbers of the report, one cell (arrival rule, n) at a time.

Per scenario (:func:`scenario_rows`, run in parallel workers) and condition, the measured
agents #2..#n (:func:`~scn_mujoco.study.experiments.measured_agents`) give their
``metrics.agent_metrics`` rows (under the cell's arrival rule) and their entropies
(:func:`~scn_mujoco.study.entropy.entropy_with_arrivals`, with the evaluation model of the
condition's own scene size) averaged over agents into a (t_max,) per-scenario profile. A cell
stacks them into (S, n-1) and (S, t_max) arrays (:func:`analyse_cell`). Scenarios are kept in
index order, so row s of every condition is the same scenario (the paired tests rely on this).

Comparisons, for every planner under test P (``like-for-like``: one model over one agent set):

* ``1Pv(n-1)SF`` vs ``nSF``: TTD, and entropy with the n-agent model (like for like);
* ``1Pv(n-1)SF-1P`` vs ``(n-1)SF``: entropy with the (n-1)-agent model (like for like);
* ``1Pv(n-1)SF`` vs ``(n-1)SF``: TTD, and the paper's **mixed** entropy comparison (the n-agent
  model against the (n-1)-agent model: their entropies differ by construction; shown, labelled,
  not read as evidence);
* with the straight-line control in the study, for P != straight: ``1Pv(n-1)SF`` vs
  ``1STRAIGHTv(n-1)SF`` (TTD, entropy with the n-agent model) and their playbacks (entropy with
  the (n-1)-agent model).
"""

from __future__ import annotations

import dataclasses
import warnings
from collections.abc import Mapping, Sequence
from functools import lru_cache
from pathlib import Path
from typing import Any

import numpy as np

from scn_mujoco.constants import DT
from scn_mujoco.metrics import agent_metrics

from .entropy import entropy_with_arrivals
from .experiments import Condition, PlannerSpec, conditions, measured_agents
from .runner import load_result
from .stats import aggregate_metrics, entropy_comparison, ttd_comparison, ttd_summary, window_mean

LIKE_FOR_LIKE = "like-for-like"
MIXED = "mixed (paper's Fig. 10: n-agent vs (n-1)-agent evaluation model)"


@dataclasses.dataclass(frozen=True)
class ScenarioJob:
    """The per-scenario analysis of one result file.

    Attributes:
        path: the result file.
        n: agents in the full scene.
        arrival: the arrival rule it ran under.
        planners: the study's planners under test.
        context_checkpoints: ((m, path), ...) evaluation models for m = n - 1 and n.
        t_max: length of the time axis (time limit + 1).
    """

    path: str
    n: int
    arrival: str
    planners: tuple[PlannerSpec, ...]
    context_checkpoints: tuple[tuple[int, str], ...]
    t_max: int


@lru_cache(maxsize=8)
def _context_model(path: str, m: int) -> Any:
    from scn_mujoco.training.checkpoint import load_checkpoint

    return load_checkpoint(path, expect_n=m, expect_action=False)[0]


def scenario_rows(job: ScenarioJob) -> dict[str, dict[str, Any]]:
    """Condition key -> ``metrics`` (key -> (n-1,) per measured agent), ``entropy`` ((t_max,)
    mean over measured agents [nats]), and for full/agent ``agent1`` (metrics of agent #1, (1,))
    and ``policy0``."""
    models = dict(job.context_checkpoints)
    result = load_result(Path(job.path), job.planners)
    rows: dict[str, dict[str, Any]] = {}
    for cond in conditions(job.planners):
        traj = result[cond.key]
        agents = measured_agents(cond.role, job.n)
        m = cond.scene_size(job.n)
        per = agent_metrics(traj, arrival=job.arrival)
        ent = entropy_with_arrivals(traj, agents, _context_model(models[m], m), job.t_max)
        row: dict[str, Any] = {"metrics": {k: v[agents] for k, v in per.items()},
                               "entropy": ent.mean(axis=0)}
        if cond.role in ("full", "agent"):
            row["agent1"] = {k: v[[0]] for k, v in per.items()}
            row["policy0"] = traj.policies[0]
        rows[cond.key] = row
    return rows


def _stack(rows: Sequence[Mapping[str, Any]], key: str, field: str) -> dict[str, np.ndarray]:
    first = rows[0][key][field]
    return {k: np.stack([r[key][field][k] for r in rows]) for k in first}


def _none(x: np.ndarray) -> list[Any]:
    return [float(v) if np.isfinite(v) else None for v in np.asarray(x, dtype=float)]


def comparison_plan(planners: Sequence[PlannerSpec]) -> list[dict[str, Any]]:
    """The comparisons of a cell: ``a``, ``b`` (condition keys), ``kind``, ``ttd``, ``entropy``."""
    plan = []
    straight = next((p for p in planners if p.name == "straight"), None)
    for p in planners:
        agent, play = Condition("agent", p).key, Condition("playback", p).key
        plan += [
            {"a": agent, "b": "full", "kind": LIKE_FOR_LIKE, "ttd": True, "entropy": True},
            {"a": play, "b": "reduced", "kind": LIKE_FOR_LIKE, "ttd": False, "entropy": True},
            {"a": agent, "b": "reduced", "kind": MIXED, "ttd": True, "entropy": True},
        ]
        if straight is not None and p != straight:
            plan += [
                {"a": agent, "b": Condition("agent", straight).key, "kind": LIKE_FOR_LIKE,
                 "ttd": True, "entropy": True},
                {"a": play, "b": Condition("playback", straight).key, "kind": LIKE_FOR_LIKE,
                 "ttd": False, "entropy": True},
            ]
    return plan


def analyse_cell(
    rows: Sequence[Mapping[str, Any]],
    n: int,
    planners: tuple[PlannerSpec, ...],
    *,
    arrival: str,
    crowd: str = "sf",
) -> dict[str, Any]:
    """Everything the report says about the n-agent scenes under one arrival rule.

    Args:
        rows: per scenario (in index order), :func:`scenario_rows`.
        n: agents in the full scene.
        planners: the planners under test.
        arrival: the arrival rule the cell ran under.
        crowd: the crowd policy (for the names).

    Returns:
        ``{"scenarios", "arrival", "n", "names", "experiments": name -> {...}, "comparisons":
        key -> {...}}`` plus ``"_samples"`` (condition key -> ``ttd`` (S, n-1) [s] and
        ``entropy`` (S, t_max) [nats]) for the figures and ``samples.npz`` (removed before
        writing JSON).
    """
    conds = conditions(planners)
    names = {c.key: c.name(n, crowd) for c in conds}
    experiments: dict[str, Any] = {}
    samples: dict[str, dict[str, np.ndarray]] = {}
    for cond in conds:
        m = cond.scene_size(n)
        per = _stack(rows, cond.key, "metrics")
        ent = np.stack([r[cond.key]["entropy"] for r in rows])
        samples[cond.key] = {"ttd": per["ttd"], "entropy": ent}
        with warnings.catch_warnings():  # steps before the first window are NaN everywhere
            warnings.simplefilter("ignore", RuntimeWarning)
            prof = np.nanmean(ent, axis=0)
        entry: dict[str, Any] = {
            "condition": cond.key, "role": cond.role,
            "planner": cond.planner.record() if cond.planner else None,
            "scene_agents": m, "evaluation_model": f"scn_n{m}_context",
            **ttd_summary(per["ttd"]),
            "ttd_scenario_mean": _none(per["ttd"].mean(axis=1)),  # (S,) [s], null: not all
            "ttd_per_agent": per["ttd"],  # (S, n-1) [s], null = did not arrive
            "entropy_profile": _none(prof),  # (t_max,) [nats], mean over scenarios
            "entropy_window_mean": _none(window_mean(ent)),  # (S,) [nats], steps 25-31
            "metrics": aggregate_metrics(per),
        }
        if cond.role in ("full", "agent"):  # agent #1 itself (excluded from the tests)
            own = _stack(rows, cond.key, "agent1")
            entry["agent1"] = {"policy": rows[0][cond.key]["policy0"], **ttd_summary(own["ttd"]),
                               "metrics": aggregate_metrics(own)}
        experiments[names[cond.key]] = entry
    comparisons: dict[str, Any] = {}
    for c in comparison_plan(planners):
        a, b = samples[c["a"]], samples[c["b"]]
        entry = {"a": names[c["a"]], "b": names[c["b"]], "kind": c["kind"],
                 "models": [experiments[names[c["a"]]]["evaluation_model"],
                            experiments[names[c["b"]]]["evaluation_model"]]}
        if c["ttd"]:  # (the time limit: the last step the entropy axis holds)
            limit = (a["entropy"].shape[1] - 1) * DT
            entry["ttd"] = ttd_comparison(a["ttd"], b["ttd"], limit=limit)
        if c["entropy"]:
            entry["entropy"] = entropy_comparison(a["entropy"], b["entropy"],
                                                  ttd=(a["ttd"], b["ttd"]), dt=DT)
        comparisons[f"{names[c['a']]} vs {names[c['b']]}"] = entry
    return {"scenarios": len(rows), "arrival": arrival, "n": n,
            "names": names, "experiments": experiments, "comparisons": comparisons,
            "_samples": samples}

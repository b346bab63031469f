"""The paper's evaluation study (section VII, Figs. 9 and 10) on MuJoCo physics.

Public API:

- :class:`StudyConfig`, :func:`run_study`: run or resume a study into a folder and write
  ``report.json``, ``report.md``, ``samples.npz`` and the figures.
- :class:`PlannerSpec`, :class:`Condition`, :func:`conditions`, :func:`parse_planners`: the
  planners under test and the experiments of a scenario.
- :func:`experiment_names`, :func:`scenario_seed`, :func:`measured_agents`: the paper's four
  experiments' names for n agents, the scenario seeds, the measured agents.
- :func:`load_result`, :func:`result_path`: a scenario's saved trajectories (every condition).
- :func:`entropy_samples`, :func:`entropy_with_arrivals`: entropies of P(tau | M_T^i) of a
  trajectory's agents (the latter with the arrival rule: 0 after arrival).
"""

from __future__ import annotations

from .config import StudyConfig, parse_agents
from .entropy import entropy_samples, entropy_with_arrivals
from .experiments import (
    Condition,
    PlannerSpec,
    conditions,
    experiment_names,
    measured_agents,
    parse_planners,
    scenario_seed,
)
from .pipeline import make_report, run_study
from .runner import load_result, result_path

__all__ = [
    "Condition",
    "PlannerSpec",
    "StudyConfig",
    "conditions",
    "entropy_samples",
    "entropy_with_arrivals",
    "experiment_names",
    "load_result",
    "make_report",
    "measured_agents",
    "parse_agents",
    "parse_planners",
    "result_path",
    "run_study",
    "scenario_seed",
]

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

import importlib
from typing import TYPE_CHECKING

#: Public name -> the submodule defining it. Imported on first use, so that importing a light
#: submodule (``scn_mujoco.study.options`` for the CLI's parser, ``.config``) does not pull in
#: torch and scipy through the pipeline.
_API = {
    "StudyConfig": "config", "parse_agents": "config",
    "entropy_samples": "entropy", "entropy_with_arrivals": "entropy",
    "Condition": "experiments", "PlannerSpec": "experiments", "conditions": "experiments",
    "experiment_names": "experiments", "measured_agents": "experiments",
    "parse_planners": "experiments", "scenario_seed": "experiments",
    "make_report": "pipeline", "run_study": "pipeline",
    "load_result": "runner", "result_path": "runner",
}

if TYPE_CHECKING:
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


def __getattr__(name: str):
    module = _API.get(name)
    if module is None:  # a submodule (``scn_mujoco.study.pipeline``), as eager imports bound
        try:
            return importlib.import_module(f"{__name__}.{name}")
        except ModuleNotFoundError as exc:
            if exc.name != f"{__name__}.{name}":
                raise
        raise AttributeError(f"module 'scn_mujoco.study' has no attribute {name!r}")
    obj = getattr(importlib.import_module(f"{__name__}.{module}"), name)
    globals()[name] = obj
    return obj


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_API))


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

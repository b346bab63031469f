"""Cost estimate of a study (``evaluate --dry-run``), measured on a few of its own scenarios.

The first ``k`` scenarios of every (arrival rule, n) cell are simulated in one process into a
temporary folder (the real output folder is not touched) and their report is made there. The
per-scenario part of the analysis (metrics and entropy model calls of every condition) is timed
separately; the rest of the report (statistics, figures) does not grow with the scenarios:

    simulation [s] = sum over cells of (mean wall time per scenario x scenarios) / workers
    analysis [s]   = sum over cells of (per-scenario analysis time x scenarios) / workers
                     + (report time - measured per-scenario analysis time)

The per-scenario analysis runs in the workers, the rest in one process. With more than one
worker, each of the two phases starts a pool of fresh ``spawn`` processes, and one worker's
start-up (an interpreter importing the study's modules and torch) is measured and counted
twice: on small studies it was most of the time. Both are estimates on the machine as loaded
at the time of measuring (the statistics' cost grows slowly with the scenarios and is taken
as fixed).
"""

from __future__ import annotations

import dataclasses
import tempfile
import time
from pathlib import Path
from typing import Any

from .config import StudyConfig, check_checkpoints, config_record, prepare_out_dir
from .pipeline import make_report, study_tasks
from .runner import run_tasks


def estimate_cost(cfg: StudyConfig, *, workers: int, k: int = 2) -> dict[str, Any]:
    """Measure k scenarios per cell and extrapolate (see the module docstring).

    Returns:
        ``{"measured_scenarios", "simulation_s_per_scenario": {cell: s}, "simulation_s",
        "analysis_s", "total_s", "workers", "tasks"}``.
    """
    cfg.validate()
    small = dataclasses.replace(cfg, scenarios=min(k, cfg.scenarios))
    checkpoints = check_checkpoints(small)
    with tempfile.TemporaryDirectory(prefix="scn-estimate-") as tmp:
        out = Path(tmp) / "study"
        prepare_out_dir(out, config_record(small, checkpoints))
        tasks = study_tasks(small, out)
        per_cell: dict[str, list[float]] = {}
        for task in tasks:
            t0 = time.perf_counter()
            run_tasks([task], 1, progress=False)
            per_cell.setdefault(f"{task.arrival}/n{task.n}", []).append(
                time.perf_counter() - t0)
        t0 = time.perf_counter()
        make_report(small, out, config_record(small, checkpoints))
        report_s = time.perf_counter() - t0
        per_scenario = _per_scenario_analysis(small, out, tasks)
    sim_per = {c: sum(v) / len(v) for c, v in per_cell.items()}
    total_tasks = len(per_cell) * cfg.scenarios
    startup = _worker_startup_s() if workers > 1 and total_tasks > 1 else 0.0
    simulation = sum(sim_per.values()) * cfg.scenarios / max(workers, 1) + startup
    fixed = max(report_s - per_scenario * len(tasks), 0.0)
    analysis_total = per_scenario * total_tasks / max(workers, 1) + fixed + startup
    return {
        "measured_scenarios": len(tasks),
        "simulation_s_per_scenario": sim_per,
        "worker_startup_s": startup,
        "simulation_s": simulation,
        "analysis_s": analysis_total,
        "total_s": simulation + analysis_total,
        "analysis_s_per_scenario": per_scenario,
        "report_fixed_s": fixed,
        "workers": workers,
        "tasks": total_tasks,
    }


def _per_scenario_analysis(cfg: StudyConfig, out: Path, tasks: list[Any]) -> float:
    """Mean time [s] of one task's metrics and entropies over every condition (one thread)."""
    import torch

    from .analysis import ScenarioJob, scenario_rows

    ckpts = tuple((m, str(cfg.context_checkpoint(m))) for m in cfg.context_sizes())
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        scenario_rows(ScenarioJob(tasks[0].path, tasks[0].n, tasks[0].arrival, cfg.planners,
                                  ckpts, cfg.max_steps + 1))  # loads the models
        t0 = time.perf_counter()
        for task in tasks:
            scenario_rows(ScenarioJob(task.path, task.n, task.arrival, cfg.planners, ckpts,
                                      cfg.max_steps + 1))
        return (time.perf_counter() - t0) / max(len(tasks), 1)
    finally:
        torch.set_num_threads(threads)


def _import_study_modules(_: object) -> None:
    """What a study worker imports before its first task (the task itself is not run)."""
    import scn_mujoco.study.analysis  # noqa: F401
    import scn_mujoco.study.runner  # noqa: F401


def _worker_startup_s() -> float:
    """Wall time [s] to start one ``spawn`` worker of the study's pools and import its modules."""
    from scn_mujoco.backend import process_map

    from .runner import _init_worker

    t0 = time.perf_counter()
    list(process_map(_import_study_modules, [None], 1, initializer=_init_worker))
    return time.perf_counter() - t0

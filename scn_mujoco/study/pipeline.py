"""The whole study: validate, simulate what is missing, analyse, write report and figures.

Output folder layout::

    DIR/config.json                                 the study's arguments and model hashes
    DIR/runs/{arrival}/n{n}/scenario_{s:03d}.npz    the simulated conditions of a scenario
    DIR/report.json, DIR/report.md                  numbers, tables, claims
    DIR/samples.npz                                 per-scenario TTD and entropy of every cell
    DIR/fig9_ttd_{arrival}.png, DIR/fig10_entropy_n{n}_{arrival}.png,
    DIR/fig_lambda_n{n}_{arrival}.png (lambda sweeps)
"""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Any

import numpy as np
from tqdm import tqdm

from scn_mujoco.trajectory import save_npz_atomic

from .analysis import ScenarioJob, analyse_cell, scenario_rows
from .config import StudyConfig, check_checkpoints, check_out_dir, config_record, prepare_out_dir
from .figures import write_figures
from .notes import study_notes
from .report import build_report, write_report
from .runner import ScenarioTask, parallel_map, result_path, run_tasks


def study_tasks(cfg: StudyConfig, out: Path) -> list[ScenarioTask]:
    """Every (arrival rule, n, scenario) task of the study, arrival-major then n-major."""
    return [
        ScenarioTask(arena=cfg.arena, n=n, index=s, seed=cfg.seed, max_steps=cfg.max_steps,
                     robot=cfg.robot, crowd_robot=cfg.crowd_robot, arrival=arrival,
                     crowd=cfg.crowd, planners=cfg.planners,
                     variation=cfg.variation,
                     checkpoint=str(cfg.action_checkpoint(n)) if cfg.uses_scn else "",
                     path=str(result_path(out, n, s, arrival)))
        for arrival in cfg.arrivals
        for n in cfg.agents
        for s in range(cfg.scenarios)
    ]


def write_samples(out: Path, cells: dict[str, dict[int, dict[str, Any]]]) -> None:
    """``samples.npz``: ``{arrival}/n{n}/{condition}/ttd`` (S, n-1) [s] and ``.../entropy``
    (S, t_max) [nats] per-scenario means, for every cell (float32 for entropy)."""
    arrays: dict[str, Any] = {}
    for arrival, by_n in cells.items():
        for n, cell in by_n.items():
            for key, s in cell["_samples"].items():
                arrays[f"{arrival}/n{n}/{key}/ttd"] = s["ttd"]
                arrays[f"{arrival}/n{n}/{key}/entropy"] = s["entropy"].astype(np.float32)
    save_npz_atomic(out / "samples.npz", arrays)


def make_report(cfg: StudyConfig, out: Path, record: dict[str, Any], *, workers: int = 1,
                progress: bool = False) -> dict[str, Any]:
    """Analyse every saved scenario and write report.json/.md, samples.npz and the figures.

    The per-scenario analysis (metrics, entropy model calls) runs in ``workers`` processes.
    """
    ckpts = tuple((m, str(cfg.context_checkpoint(m))) for m in cfg.context_sizes())
    jobs = [ScenarioJob(path=str(result_path(out, n, s, arrival)), n=n, arrival=arrival,
                        planners=cfg.planners, context_checkpoints=ckpts,
                        t_max=cfg.max_steps + 1)
            for arrival in cfg.arrivals for n in cfg.agents for s in range(cfg.scenarios)]
    bar = tqdm(total=len(jobs), unit="scenario", desc="analyse", file=sys.stderr,
               disable=not progress, dynamic_ncols=True)
    rows = []
    try:
        for row in parallel_map(scenario_rows, jobs, workers, ordered=True):
            rows.append(row)
            bar.update(1)
    finally:
        bar.close()
    cells: dict[str, dict[int, dict[str, Any]]] = {}
    i = 0
    for arrival in cfg.arrivals:
        cells[arrival] = {}
        for n in cfg.agents:
            cells[arrival][n] = analyse_cell(rows[i: i + cfg.scenarios], n, cfg.planners,
                                             arrival=arrival, crowd=cfg.crowd)
            i += cfg.scenarios
    report = build_report(cells, record, cfg.planners)
    report["notes"] = [note.removeprefix("scn-mujoco: note: ") for note in study_notes(cfg)]
    write_samples(out, cells)
    figures = write_figures(cells, cfg.planners, cfg.arena, out)
    write_report(out, report, figures)
    return report


def run_study(
    cfg: StudyConfig, out: str | Path, *, workers: int = 1, progress: bool = True,
    backend: Any = None,
) -> dict[str, Any]:
    """Run (or resume) the study into ``out`` and write its report.

    Args:
        cfg: the study's arguments.
        out: output folder (created; an existing one must hold the same study).
        workers: simulation processes (1 = in this process).
        progress: tqdm bar on stderr.
        backend: :class:`~scn_mujoco.backend.BackendSpec` of the simulations (None: local).

    Returns:
        The report (report.json's content) with ``"run"`` added: counts of scenarios done before
        and simulated now, and wall time [s].

    Raises:
        ConfigError, CheckpointError, SimulationError: bad arguments, missing models, failures.
    """
    cfg.validate()
    out = Path(out)
    checkpoints = check_checkpoints(cfg)
    record = config_record(cfg, checkpoints)
    existed = out.exists()
    resumed = prepare_out_dir(out, record)
    try:
        run = run_tasks(study_tasks(cfg, out), workers, progress=progress, backend=backend)
    except BaseException:
        if not resumed:
            _discard_empty_study(out, existed)
        raise
    report = make_report(cfg, out, record, workers=workers, progress=progress)
    return {**report, "run": run}


def study_is_current(cfg: StudyConfig, out: str | Path) -> bool:
    """Whether ``out``'s study was made with ``cfg``'s arguments, files, plug-in code and context
    models, writing nothing (a sweep's finished cell is skipped only then; with other context
    models it is run again, which measures its entropies anew).

    Raises:
        ConfigError, CheckpointError: ``out`` holds another study; missing models.
    """
    cfg.validate()
    record = config_record(cfg, check_checkpoints(cfg))
    old = check_out_dir(Path(out), record)
    return old is not None and old.get("context_checkpoints") == record["context_checkpoints"]


def _discard_empty_study(out: Path, existed: bool) -> None:
    """Remove what a new study wrote when it failed before its first result (a planner that
    raises or returns NaN at once): its config.json and empty folders, and ``out`` itself when
    this run made it. A study with any result is left to resume."""
    from .config import CONFIG_NAME

    files = [p for p in out.rglob("*") if not p.is_dir()]
    if any(p.name != CONFIG_NAME and not (p.name.startswith(".") and p.name.endswith(".tmp"))
           for p in files):
        return
    for p in files:
        p.unlink(missing_ok=True)
    for d in sorted((p for p in out.rglob("*") if p.is_dir()), key=lambda p: len(p.parts),
                    reverse=True):
        d.rmdir()
    if not existed:
        out.rmdir()

"""The whole study: validate, simulate what is missing, analyse, write report and figures.

Output folder layout::

    DIR/config.json                         the study's arguments and model hashes
    DIR/runs/n{n}/scenario_{s:03d}.npz      the three simulated experiments of a scenario
    DIR/report.json, DIR/report.md          numbers, tables, claims
    DIR/fig9_ttd.png, DIR/fig10_entropy_n{n}.png
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from .analysis import analyse
from .config import StudyConfig, check_checkpoints, config_record, prepare_out_dir
from .figures import write_figures
from .report import build_report, write_report
from .runner import ScenarioTask, load_result, result_path, run_tasks


def study_tasks(cfg: StudyConfig, out: Path) -> list[ScenarioTask]:
    """Every (n, scenario) task of the study, n-major."""
    return [
        ScenarioTask(arena=cfg.arena, n=n, index=s, seed=cfg.seed, max_steps=cfg.max_steps,
                     robot=cfg.robot, checkpoint=str(cfg.action_checkpoint(n)),
                     path=str(result_path(out, n, s)))
        for n in cfg.agents
        for s in range(cfg.scenarios)
    ]


def make_report(cfg: StudyConfig, out: Path, record: dict[str, Any]) -> dict[str, Any]:
    """Analyse every saved scenario of the study and write report.json/.md and the figures."""
    from scn_mujoco.training.checkpoint import load_checkpoint

    models = {
        m: load_checkpoint(cfg.context_checkpoint(m), expect_n=m, expect_action=False)[0]
        for m in cfg.context_sizes()
    }
    blocks = {}
    for n in cfg.agents:
        results = [load_result(result_path(out, n, s)) for s in range(cfg.scenarios)]
        blocks[n] = analyse(results, n, models, t_max=cfg.max_steps + 1)
    report = build_report(blocks, record)
    figures = write_figures(report, out)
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
    prepare_out_dir(out, record)
    run = run_tasks(study_tasks(cfg, out), workers, progress=progress, backend=backend)
    report = make_report(cfg, out, record)
    return {**report, "run": run}

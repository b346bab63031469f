"""``scn-mujoco evaluate``: the paper's evaluation study (section VII) with a control.

For every agent count n, arrival rule and scenario s, the same scenario runs nSF, (n-1)SF and,
for every planner P under test (``--planner``, default ``scn``), 1Pv(n-1)SF and its playback
1Pv(n-1)SF-1P (for n = 4 and P = scn: 4SF, 3SF, 1SCNv3SF, 1SCNv3SF-1SCN; with ``straight``
also 1STRAIGHTv3SF and 1STRAIGHTv3SF-1STRAIGHT). Results land in ``--out`` (runs/, report.json,
report.md, samples.npz, figures). A rerun with the same arguments resumes: finished scenarios
are skipped and the report is rebuilt. ``--dry-run`` measures a few scenarios in a temporary
folder and prints the estimated cost without writing anything under ``--out``.
"""

from __future__ import annotations

import argparse
import os
import sys

from scn_mujoco.backend import add_backend_arguments, spec_from_args
from scn_mujoco.constants import DT, LAMBDA, TIME_LIMIT
from scn_mujoco.errors import ConfigError
from scn_mujoco.locking import output_lock
from scn_mujoco.study.options import config_from_args
from scn_mujoco.validation import (
    check_count,
    check_output_dir,
    check_steps,
    positive_int,
    seed,
)

#: Most simulation processes one study starts.
MAX_WORKERS = 256


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("evaluate", help="the paper's evaluation study (Figs. 9 and 10)",
                       description=__doc__.split("\n\n", 1)[1])
    p.add_argument("--agents", default="3,4",
                   help="agent counts n of the full scenes, comma-separated, each >= 3"
                        " (default 3,4)")
    p.add_argument("--scenarios", type=positive_int, default=50,
                   help="scenarios per agent count (default 50, as in the paper)")
    p.add_argument("--arena", default="atrium", help="atrium or hallway (default atrium)")
    p.add_argument("--seed", type=seed, default=0, help="study seed in [0, 2**63) (default 0)")
    p.add_argument("--out", required=True, help="output directory (resumed when it exists)")
    p.add_argument("--planner", default="scn",
                   help="planners under test for agent #1, comma-separated policy names"
                        " (scn, straight, or pkg.module:factory); default scn")
    p.add_argument("--lambda", dest="lambdas", default=None,
                   help=f"SCN lambdas to sweep, comma-separated in [0, 1] (default {LAMBDA})")
    p.add_argument("--efficiency", default="metres", choices=("metres", "action_lengths"),
                   help="unit of the SCN cost's E: metres (the paper's, default) or"
                        " action_lengths (ablation only)")
    p.add_argument("--arrived", default="leave",
                   help="what arrived robots do: leave (stop colliding, ignored by the"
                        " others), stay (parked obstacles), or leave,stay for both (default"
                        " leave)")
    p.add_argument("--crowd", default="sf",
                   help="policy of the measured agents #2..#n: sf or orca (default sf)")
    p.add_argument("--robot", default="disc",
                   help="agent #1's robot (the planners under test, and agent #1 of the"
                        " all-crowd baseline): a shipped robot (disc, square) or an MJCF file"
                        " that follows the robot contract (default disc)")
    p.add_argument("--crowd-robot", default="disc",
                   help="the robot of agents #2..#n (default disc)")
    p.add_argument("--variation", default="none",
                   help="scenario variation: none (the paper's set-up, default) or dataset (the"
                        " training datasets' Gaussian offsets and parameter spreads)")
    p.add_argument("--workers", type=positive_int, default=None,
                   help="simulation processes (default: the number of CPU cores)")
    p.add_argument("--checkpoint-dir", default=None,
                   help="folder with scn_n{n}_action (SCN's P(tau | M, a)), scn_n{n}_context"
                        " and scn_n{n-1}_context (the evaluation models of the full and the"
                        " reduced scenes) checkpoints for every agent count n (default: the"
                        " shipped assets/models; the README's \"Models for your own robot\""
                        " lists the steps)")
    p.add_argument("--max-steps", type=positive_int, default=None,
                   help=f"time limit in control steps of {DT} s"
                        f" (default {round(TIME_LIMIT / DT)} = {TIME_LIMIT:.0f} s)")
    p.add_argument("--dry-run", action="store_true",
                   help="measure 2 scenarios per cell in a temporary folder and print the"
                        " estimated cost; nothing is written under --out")
    p.add_argument("--quiet", "--no-progress", action="store_true", help="no progress bar")
    add_backend_arguments(p)
    p.set_defaults(func=handle)


def handle(args: argparse.Namespace) -> int:
    from scn_mujoco.study import run_study

    cfg = config_from_args(args)
    workers = args.workers if args.workers is not None else (os.cpu_count() or 1)
    if workers <= 0:
        raise ConfigError(f"--workers must be positive, got {workers}")
    check_count(workers, "--workers", high=MAX_WORKERS)
    check_steps(cfg.max_steps, max(cfg.agents), processes=workers)
    backend = spec_from_args(args)
    backend.preflight()
    if args.dry_run:
        from scn_mujoco.study.estimate import estimate_cost

        _note_robots(cfg)
        est = estimate_cost(cfg, workers=workers)
        cells = ", ".join(f"{c} {v:.2f} s" for c, v in est["simulation_s_per_scenario"].items())
        print(f"measured {est['measured_scenarios']} scenarios (simulation per scenario: {cells})")
        print(f"analysis per scenario task {est['analysis_s_per_scenario']:.2f} s, report"
              f" overhead {est['report_fixed_s']:.1f} s, worker start-up"
              f" {est['worker_startup_s']:.1f} s per pool (2 pools)")
        print(f"estimate for {est['tasks']} scenario tasks with {workers} workers:"
              f" simulation {est['simulation_s'] / 60:.1f} min, analysis"
              f" {est['analysis_s'] / 60:.1f} min, total {est['total_s'] / 60:.1f} min")
        return 0
    out = check_output_dir(args.out)
    _note_robots(cfg)  # (after the output's checks: a refused command prints one line)
    with output_lock(out):
        report = run_study(cfg, out, workers=workers, progress=not args.quiet, backend=backend)
    run = report["run"]
    print(f"{run['simulated']} scenarios simulated, {run['done_before']} done before"
          f" ({run['wall_time_s']:.1f} s)")
    for arrival, by_n in report["cells"].items():
        for n, cell in by_n.items():
            for label, claims in cell["claims"].items():
                for claim in claims.values():
                    print(f"- [{arrival}, n={n}, {label}] {claim['text']}")
    figs = ", ".join(str(p) for p in sorted(out.glob("fig*.png")))
    print(f"wrote {out / 'report.json'}, {out / 'report.md'}, {figs}")
    return 0


def _note_robots(cfg) -> None:
    """The study's notes on stderr (:func:`scn_mujoco.study.notes.study_notes`): robots slower
    than their policies ask, or not those its models were trained on."""
    from scn_mujoco.study.notes import study_notes

    for note in study_notes(cfg):
        print(note, file=sys.stderr)

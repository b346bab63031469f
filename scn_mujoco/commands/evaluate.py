"""``scn-mujoco evaluate``: the paper's evaluation study (section VII, Figs. 9 and 10).

For every agent count n and scenario s the four experiments nSF, 1SCNv(n-1)SF, (n-1)SF and
1SCNv(n-1)SF-1SCN (for n = 4: 4SF, 1SCNv3SF, 3SF, 1SCNv3SF-1SCN) run on the same scenario;
results land in ``--out`` (runs/, report.json, report.md, fig9_ttd.png,
fig10_entropy_n{n}.png). A rerun with the same arguments resumes: finished scenarios are
skipped and the report is rebuilt.
"""

from __future__ import annotations

import argparse
import os
from pathlib import Path

from scn_mujoco.backend import add_backend_arguments, spec_from_args
from scn_mujoco.constants import DT, TIME_LIMIT
from scn_mujoco.errors import ConfigError
from scn_mujoco.locking import output_lock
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
    p.add_argument("--workers", type=positive_int, default=None,
                   help="simulation processes (default: the number of CPU cores)")
    p.add_argument("--checkpoint-dir", default=None,
                   help="folder with scn_n{n}_action and scn_n{n}_context checkpoints"
                        " (default: the shipped assets/models)")
    p.add_argument("--max-steps", type=positive_int, default=None,
                   help=f"time limit in control steps of {DT} s"
                        f" (default {round(TIME_LIMIT / DT)} = {TIME_LIMIT:.0f} s)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    add_backend_arguments(p)
    p.set_defaults(func=handle)


def config_from_args(args: argparse.Namespace):
    """The validated :class:`~scn_mujoco.study.StudyConfig` of the command line."""
    from scn_mujoco.study import StudyConfig, parse_agents

    cfg = StudyConfig(
        arena=args.arena,
        agents=tuple(sorted(parse_agents(args.agents))),
        scenarios=args.scenarios,
        seed=args.seed,
        max_steps=args.max_steps if args.max_steps is not None else round(TIME_LIMIT / DT),
        checkpoint_dir=Path(args.checkpoint_dir) if args.checkpoint_dir else None,
    )
    cfg.validate()
    return cfg


def handle(args: argparse.Namespace) -> int:
    from scn_mujoco.study import run_study

    cfg = config_from_args(args)
    workers = args.workers if args.workers is not None else (os.cpu_count() or 1)
    if workers <= 0:
        raise ConfigError(f"--workers must be positive, got {workers}")
    check_count(workers, "--workers", high=MAX_WORKERS)
    check_steps(cfg.max_steps, max(cfg.agents), processes=workers)
    out = check_output_dir(args.out)
    backend = spec_from_args(args)
    backend.preflight()
    with output_lock(out):
        report = run_study(cfg, out, workers=workers, progress=not args.quiet, backend=backend)
    run = report["run"]
    print(f"{run['simulated']} scenarios simulated, {run['done_before']} done before"
          f" ({run['wall_time_s']:.1f} s)")
    for block in report["agents"].values():
        for claim in block["claims"].values():
            print(f"- {claim['text']}")
    figs = ", ".join(sorted(p.name for p in out.glob("fig*.png")))
    print(f"wrote {out / 'report.json'}, {out / 'report.md'}, {figs}")
    return 0

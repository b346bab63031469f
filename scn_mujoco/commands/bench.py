"""``scn-mujoco bench``: throughput and latency figures, each a ratio to a limit of the same run.

One module per benchmark (``bench_<name>.py`` beside this file, each with ``add_parser``);
the shared interleaving and report helpers are in :mod:`scn_mujoco.commands.bench_timing`.
"""

from __future__ import annotations

import argparse

from scn_mujoco.commands import bench_labeller, bench_sim


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("bench", help="benchmarks: ratios to limits measured in the same run")
    bsub = p.add_subparsers(dest="bench", required=True, parser_class=type(p))
    bench_sim.add_parser(bsub)
    pl = bsub.add_parser("planner", help="SCN planner per-decision latency on one core")
    pl.add_argument("--agents", type=int, default=None, help="3 or 4 (default: both)")
    pl.add_argument("--episodes", type=int, default=20,
                    help="seeded 1 SCN + (n-1) SF atrium scenarios per agent count (default 20)")
    pl.add_argument("--json", default=None)
    pl.set_defaults(func=_bench_planner)
    bench_labeller.add_parser(bsub)


def _bench_planner(args: argparse.Namespace) -> int:
    from scn_mujoco.controllers.scn_bench import bench_planner

    return bench_planner(args)

"""``scn-mujoco bench``: throughput and latency figures, each a ratio to a limit of the same run.

One module per benchmark (``bench_<name>.py`` beside this file, each with ``add_parser``);
the shared interleaving and report helpers are in :mod:`scn_mujoco.commands.bench_timing`.
"""

from __future__ import annotations

import argparse

from scn_mujoco.commands import (
    bench_dataset,
    bench_labeller,
    bench_peers,
    bench_planner,
    bench_render,
    bench_sim,
)
from scn_mujoco.errors import ConfigError


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("bench", help="benchmarks: ratios to limits measured in the same run")
    bsub = p.add_subparsers(dest="bench", required=True, parser_class=type(p))
    bench_sim.add_parser(bsub)
    bench_planner.add_parser(bsub)
    bench_labeller.add_parser(bsub)
    bench_peers.add_parser(bsub)
    bench_dataset.add_parser(bsub)
    bench_render.add_parser(bsub)
    _add_env_parser(bsub)
    from scn_mujoco.training.bench_cli import add_train_bench

    add_train_bench(bsub)


def _add_env_parser(bsub: argparse._SubParsersAction) -> None:
    e = bsub.add_parser("env", help="gymnasium environment steps/s beside the Simulator's"
                        " control steps/s (needs the [rl] extra)")
    e.add_argument("--arena", default="atrium", help="atrium or hallway (default atrium)")
    e.add_argument("--agents", type=int, default=4, help="agents, robot included (default 4)")
    e.add_argument("--crowd", default="sf", help="crowd policy or policies (default sf)")
    e.add_argument("--episodes", type=int, default=10, help="seeded scenes per pass (default 10)")
    e.add_argument("--seed", type=int, default=0, help="first scenario seed (default 0)")
    e.add_argument("--repeats", type=int, default=5, help="interleaved repeats, >= 3 (default 5)")
    e.add_argument("--json", default="reports/bench_env.json",
                   help="write the figures here (default reports/bench_env.json)")
    e.set_defaults(func=_bench_env)


def _bench_env(args: argparse.Namespace) -> int:
    try:
        from scn_mujoco.envs.bench import bench_env
    except ImportError as exc:
        raise ConfigError(f"bench env needs the [rl] extra ({exc})") from None
    return bench_env(args)

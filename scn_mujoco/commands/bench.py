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
    bench_render,
    bench_sim,
)
from scn_mujoco.commands.bench_timing import MIN_REPEATS
from scn_mujoco.errors import ConfigError
from scn_mujoco.validation import check_count, check_output_file, positive_int

#: Most episodes one planner benchmark runs.
MAX_EPISODES = 10_000


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("bench", help="benchmarks: ratios to limits measured in the same run")
    bsub = p.add_subparsers(dest="bench", required=True, parser_class=type(p))
    bench_sim.add_parser(bsub)
    pl = bsub.add_parser(
        "planner",
        help="SCN decision time against a plain nn.LSTM model call of the same prefix tree",
        description="Runs 1 SCN + (n-1) SF seeded atrium episodes (outcomes as before), records"
        " every planning decision, then replays them on one torch thread, interleaved over"
        " --repeats rounds: the limit is the model call alone of a plain implementation (the"
        " same prefix tree of braid words scored with the model's own torch.nn.LSTM encoder and"
        " decoder, on the inputs the planner builds for its collision-free actions), the subject"
        " the whole decision (SCNPlanner.act: collision query, context, model call, entropies,"
        " cost). Prints the ratio (limit time / decision time; above 1 a whole decision is"
        " faster than the plain model call alone), min / median / max over the rounds, the"
        " decision's median and p95 [ms] and its profile (model call and collision query"
        " shares).")
    pl.add_argument("--agents", type=int, default=None, choices=(2, 3, 4),
                    help="2, 3 or 4 (a shipped model each; default: 3 and 4)")
    pl.add_argument("--episodes", type=positive_int, default=10,
                    help="seeded 1 SCN + (n-1) SF atrium scenarios per agent count (default 10)")
    pl.add_argument("--repeats", type=int, default=3,
                    help="interleaved replay rounds, >= 3 (default 3)")
    pl.add_argument("--checkpoint", default=None,
                    help="action model checkpoint (default: the shipped one for the count)")
    pl.add_argument("--json", default="reports/bench_planner.json",
                    help="report file (default reports/bench_planner.json; '' for none)")
    pl.set_defaults(func=_bench_planner)
    bench_labeller.add_parser(bsub)
    bench_peers.add_parser(bsub)
    bench_dataset.add_parser(bsub)
    bench_render.add_parser(bsub)
    _add_env_parser(bsub)
    from scn_mujoco.training.bench import add_train_bench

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


def _bench_planner(args: argparse.Namespace) -> int:
    from scn_mujoco.controllers.scn_bench import bench_planner

    check_count(args.episodes, "--episodes", high=MAX_EPISODES)
    check_count(args.repeats, "--repeats", low=MIN_REPEATS, high=100)
    if args.checkpoint is not None and args.agents is None:
        raise ConfigError("--checkpoint needs --agents (one checkpoint is for one agent count)")
    if args.json:
        check_output_file(args.json, "--json")
    return bench_planner(args)

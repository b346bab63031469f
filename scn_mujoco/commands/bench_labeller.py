"""``scn-mujoco bench labeller``: braid-labelling windows/s against the numpy floor.

The limit ("numpy floor") is the least any labeller must compute, done by numpy in one pass
over the same windows and pairs: every pair's order (x'_a < x'_b) at every sample and the sign
changes between consecutive samples, counted per window (chunks of 2048 windows, so that the
floor's intermediates stay in cache). The subject is :func:`scn_mujoco.topology.label_windows`
(first K generators with every validity check). Two workloads: goal-directed walks (agents
heading for random goals, few crossings) and dense random walks (many crossings).
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from scn_mujoco.commands.bench_timing import (
    interleaved,
    ratio_figures,
    ratio_line,
    write_report,
)
from scn_mujoco.errors import ConfigError
from scn_mujoco.topology import label_windows
from scn_mujoco.topology._crossings import pair_indices
from scn_mujoco.validation import check_count, check_memory, check_output_file, check_seed


def dense_windows(rng: np.random.Generator, n_windows: int, steps: int, agents: int) -> np.ndarray:
    """Dense random walks (N, T, n, 2) [m]: start within 1 m, ~0.2 m noisy steps."""
    start = rng.uniform(-0.5, 0.5, size=(n_windows, 1, agents, 2))
    drift = rng.normal(0.0, 0.1, size=(n_windows, 1, agents, 2))
    steps_xy = drift + rng.normal(0.0, 0.2, size=(n_windows, steps - 1, agents, 2))
    return np.concatenate([start, start + np.cumsum(steps_xy, axis=1)], axis=1)


def goal_directed_windows(
    rng: np.random.Generator, n_windows: int, steps: int, agents: int
) -> np.ndarray:
    """Walks to random goals (N, T, n, 2) [m] in a 4 m square: 1.2 m/s at dt 0.2 s plus noise."""
    start = rng.uniform(-2.0, 2.0, size=(n_windows, 1, agents, 2))
    goal = rng.uniform(-2.0, 2.0, size=(n_windows, 1, agents, 2))
    heading = (goal - start) / np.linalg.norm(goal - start, axis=-1, keepdims=True)
    steps_xy = 0.24 * heading + rng.normal(0.0, 0.05, size=(n_windows, steps - 1, agents, 2))
    return np.concatenate([start, start + np.cumsum(steps_xy, axis=1)], axis=1)


def numpy_floor(windows: np.ndarray, chunk: int = 2048) -> np.ndarray:
    """Sign changes of x_a - x_b per window ((N,) int64) from windows (N, T, n, 2)."""
    n_win, _, n, _ = windows.shape
    a, b = pair_indices(n)
    out = np.empty(n_win, dtype=np.int64)
    for c0 in range(0, n_win, chunk):
        x = windows[c0 : c0 + chunk, :, :, 0]
        neg = x[:, :, a] < x[:, :, b]  # (C, T, P)
        out[c0 : c0 + chunk] = np.count_nonzero(neg[:, 1:] != neg[:, :-1], axis=(1, 2))
    return out


def _rate(func, windows: np.ndarray) -> float:  # noqa: ANN001
    t0 = time.perf_counter()
    func(windows)
    return len(windows) / (time.perf_counter() - t0)


def add_parser(bsub: argparse._SubParsersAction) -> None:
    p = bsub.add_parser("labeller", help="braid labelling windows/s vs the numpy floor")
    p.add_argument("--windows", type=int, default=200_000, help="windows per workload")
    p.add_argument("--steps", type=int, default=16, help="samples per window T (default 16)")
    p.add_argument("--agents", type=int, default=4)
    p.add_argument("--K", type=int, default=3)
    p.add_argument("--repeats", type=int, default=5)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--json", default="reports/bench_labeller.json",
                   help="report file (default reports/bench_labeller.json; '' for none)")
    p.set_defaults(func=bench_labeller)


def bench_labeller(args: argparse.Namespace) -> int:
    if args.windows < 1 or args.steps < 2 or not 2 <= args.agents <= 128 or args.K < 0:
        raise ConfigError("need --windows >= 1, --steps >= 2, 2 <= --agents <= 128, --K >= 0")
    check_seed(args.seed)
    check_count(args.repeats, "--repeats", high=100)
    check_count(args.K, "--K", low=0, high=64)
    check_memory(4 * 8 * args.windows * args.steps * args.agents * 2,
                 f"--windows {args.windows} of --steps {args.steps} x --agents {args.agents}")
    if args.json:
        check_output_file(args.json, "--json")
    rng = np.random.default_rng(args.seed)
    shape = (args.windows, args.steps, args.agents)
    report: dict = {"windows": args.windows, "T": args.steps, "agents": args.agents, "K": args.K,
                    "repeats": args.repeats, "limit": "numpy floor (pair order sign changes)",
                    "workloads": {}}
    print(f"labeller, {args.windows} windows of T={args.steps} samples, n={args.agents},"
          f" K={args.K}; interleaved x {args.repeats}:")
    for name, make in (("goal_directed", goal_directed_windows), ("dense", dense_windows)):
        w = make(rng, *shape)
        label_windows(w[:100], args.K)  # compile / load the kernel before timing
        tokens, valid = label_windows(w, args.K)
        crossings = numpy_floor(w)
        rates = interleaved({
            "numpy_floor": lambda w=w: _rate(numpy_floor, w),
            "label_windows": lambda w=w: _rate(lambda v: label_windows(v, args.K), w),
        }, args.repeats)
        fig = ratio_figures(rates, "numpy_floor")
        fig["crossings_per_window"] = float(crossings.mean())
        fig["valid_share"] = float(valid.mean())
        fig["tokens_per_window"] = float(np.count_nonzero(tokens) / len(w))
        report["workloads"][name] = fig
        print(ratio_line(f"{name:13s} label_windows", fig["label_windows"], "the numpy floor")
              + f"; floor median {fig['numpy_floor']['rate']['median']:,.0f} windows/s,"
              f" {fig['crossings_per_window']:.2f} crossings/window")
    write_report(args.json or None, report)
    return 0

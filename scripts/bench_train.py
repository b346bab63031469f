"""Benchmark: training throughput and planner-side inference latency of the topology predictor.

Prints
* training examples per second of the real step and of a bare ``nn.LSTM`` encoder-decoder, with
  their ratio, interleaved, at batch 1,000 and 10,000 (``scn-mujoco bench train``, which is the
  same code);
* ``topology_distribution`` latency for B = 31 candidate actions and every braid word of length
  <= K, single thread, median and p95 in milliseconds, for n = 3 and 4.

Usage: ``python scripts/bench_train.py [--examples 40000] [--reps 300]``
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np
import torch

from scn_mujoco.constants import N_ACTIONS, T_P, K
from scn_mujoco.topology.permutohedron import topologies
from scn_mujoco.training.bench import bench_train, format_bench
from scn_mujoco.training.model import ModelConfig, TopologyPredictor

#: Training examples of the paper for n = 4 (X_C,4 + X_R,4, Table I), to extrapolate an epoch.
PAPER_EXAMPLES_N4 = 2_300_000 + 1_800_000


def bench_latency(
    n: int, reps: int, batch: int = N_ACTIONS, threads: int = 1, shared_context: bool = True
) -> tuple[float, float]:
    """(median, p95) ms of one topology_distribution call on ``threads`` CPU threads."""
    torch.manual_seed(0)
    model = TopologyPredictor(ModelConfig(n=n)).eval()
    tops = topologies(n, K)
    x = np.random.default_rng(1).normal(size=(batch, 7, 2 * n + 1)).astype(np.float32)
    if shared_context:  # the planner's case: one scene, `batch` candidate actions
        x[:, :T_P] = x[:1, :T_P]
    prev = torch.get_num_threads()
    torch.set_num_threads(threads)
    try:
        for _ in range(20):
            model.topology_distribution(x, tops)
        times = []
        for _ in range(reps):
            t0 = time.perf_counter()
            model.topology_distribution(x, tops)
            times.append((time.perf_counter() - t0) * 1e3)
    finally:
        torch.set_num_threads(prev)
    return float(np.median(times)), float(np.percentile(times, 95))


def main() -> None:
    """Run both benchmarks and print the figures."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=4, help="agents for the training benchmark")
    ap.add_argument("--examples", type=int, default=40_000)
    ap.add_argument("--batch-size", type=int, default=10_000)
    ap.add_argument("--threads", type=int, default=os.cpu_count() or 1)
    ap.add_argument("--reps", type=int, default=300)
    args = ap.parse_args()

    r = bench_train(args.n, (1_000, args.batch_size), 3, args.examples, threads=args.threads)
    print(format_bench(r))
    eps = r["batches"][str(args.batch_size)]["real_median"]
    if args.n == 4:
        print(f"  -> one epoch of the paper's n=4 data ({PAPER_EXAMPLES_N4:,} examples): "
              f"{PAPER_EXAMPLES_N4 / eps / 60:.1f} min")  # fmt: skip
    for n in (3, 4):
        w = len(topologies(n, K))
        for shared in (True, False):
            med, p95 = bench_latency(n, args.reps, shared_context=shared)
            what = "one context, 31 actions" if shared else "31 unrelated inputs"
            print(
                f"topology_distribution n={n}: B={N_ACTIONS} ({what}), W={w} words, 1 thread: "
                f"median {med:.2f} ms, p95 {p95:.2f} ms"
            )
    if args.threads > 1:
        med, p95 = bench_latency(4, args.reps, threads=args.threads)
        print(f"  (n=4 on {args.threads} threads: median {med:.2f} ms, p95 {p95:.2f} ms)")


if __name__ == "__main__":
    main()

"""Where the SCN planner's model call spends its time, kernel by kernel (thread CPU time).

Records the decisions of a few seeded 1 SCN + (n-1) SF atrium episodes (as ``bench planner``
does), then runs the fast scorer's plan for each decision with every planned kernel call timed
on its own, and prints each kind's share of the model call: the encoder, the decoder's matrix
products (the last level's input product separately), the compiled LSTM cells, log-softmax, the
word gather, and what remains (input checks, plan lookup, Python).

Usage: ``python scripts/profile_scorer.py [--agents 4] [--episodes 4] [--rounds 5]``
"""

from __future__ import annotations

import argparse
import time
from collections import defaultdict

import numpy as np
import torch

from scn_mujoco.commands.bench_planner import planner_episodes
from scn_mujoco.training._lstm_kernel import gather_words


def _kind(op: object, last_mm: set[int]) -> str:
    name = op.__code__.co_names  # type: ignore[attr-defined]
    if "lstm_cells" in name:
        return "LSTM cells (compiled)"
    if "log_softmax_columns" in name:
        return "log-softmax"
    if id(op) in last_mm:
        return "matrix products: last level's input product"
    return "matrix products: the others"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--agents", type=int, default=4)
    ap.add_argument("--episodes", type=int, default=4)
    ap.add_argument("--rounds", type=int, default=5)
    args = ap.parse_args()
    torch.set_num_threads(1)
    _, decisions = planner_episodes(args.agents, args.episodes)
    decisions = [d for d in decisions if d.inputs is not None]
    model = decisions[0].planner.model
    words = decisions[0].planner.topologies
    model.topology_distribution(decisions[0].inputs, words)
    scorer = model.__dict__["_scorer"]
    acc: dict[str, float] = defaultdict(float)
    whole = 0.0
    C = model.V - 1
    with torch.inference_mode():
        for _ in range(args.rounds):
            for d in decisions:
                x = d.inputs
                c0 = time.thread_time()
                model.topology_distribution(x, words)
                whole += time.thread_time() - c0
                w = scorer._fast_weights()
                plan = scorer._plan(w, len(x), scorer._shared_context(x))
                mm = [op for op in plan.ops if "mm" in op.__code__.co_names]
                last_mm = {id(mm[-2])}  # the last level: rec, input product, head
                t = time.thread_time()
                plan.encoder.run(x)
                acc["encoder"] += time.thread_time() - t
                for op in plan.ops:
                    t = time.thread_time()
                    op()
                    acc[_kind(op, last_mm)] += time.thread_time() - t
                out = np.empty((len(x), len(words)), dtype=np.float32)
                codes = scorer._word_codes(words)
                t = time.thread_time()
                gather_words(plan.flat_np, codes, len(x), C, plan.offsets_np, out)
                acc["word gather"] += time.thread_time() - t
    parts = sum(acc.values())
    acc["the rest (checks, plan lookup, Python)"] = max(whole - parts, 0.0)
    n = args.rounds * len(decisions)
    print(f"model call, n = {args.agents}, {len(decisions)} decisions x {args.rounds} rounds:"
          f" {whole / n * 1e3:.2f} ms CPU per call (median B ="
          f" {int(np.median([len(d.inputs) for d in decisions]))} actions)")
    for k, v in sorted(acc.items(), key=lambda kv: -kv[1]):
        print(f"  {k:45s} {v / whole:6.1%}")


if __name__ == "__main__":
    main()

"""``scn-mujoco bench train``: the real training step against a bare ``torch.nn.LSTM`` limit.

Both sides run on the same synthetic n-agent examples of the real shape, held in memory as
tensors, with the same sizes (2 + 2 LSTM layers, hidden H, the K-token teacher-forced decoder),
RMSProp, and the same threads. The limit is a plain encoder-decoder built from ``nn.LSTM`` and
``nn.Linear`` without dropout, loss masking or batch assembly; the subject is the project's
training step (batch assembly by ``index_select``, dropout, masked loss, optimizer step). They
alternate (limit, subject, limit, ...) over ``repeats`` rounds, so load drift hits both alike;
each round times ``steps`` optimizer steps per side. Reported: examples/s of each and their
ratio, min / median / max over the rounds. ``device="cuda"`` runs both sides on a GPU (each
timing ends with ``torch.cuda.synchronize``).
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from scn_mujoco.constants import K

from .model import ModelConfig, TopologyPredictor, tokens_to_indices
from .train import RMSPROP_ALPHA, _loss


def synthetic(n: int, count: int, seed: int = 0) -> tuple[torch.Tensor, torch.Tensor]:
    """(count, 7, 2n+1) float32 inputs and (count, K) class indices of e-absorbing words."""
    rng = np.random.default_rng(seed)
    x = rng.normal(size=(count, 7, 2 * n + 1)).astype(np.float32)
    gens = np.array([g for k in range(1, n) for g in (k, -k)], dtype=np.int8)
    tokens = gens[rng.integers(0, len(gens), size=(count, K))]
    tokens[np.arange(K)[None, :] >= rng.integers(0, K + 1, size=count)[:, None]] = 0
    return torch.from_numpy(x), torch.from_numpy(tokens_to_indices(tokens, n))


class BareSeq2Seq(nn.Module):
    """The limit: nn.LSTM encoder and decoder of the model's sizes, no dropout."""

    def __init__(self, c: ModelConfig) -> None:
        super().__init__()
        self.encoder = nn.LSTM(c.n_features, c.hidden, c.layers, batch_first=True)
        self.embedding = nn.Embedding(c.vocab + 1, c.embedding_dim)
        self.decoder = nn.LSTM(c.embedding_dim, c.hidden, c.layers, batch_first=True)
        self.head = nn.Linear(c.hidden, c.vocab)
        self.start = c.vocab

    def forward(self, x: torch.Tensor, y: torch.Tensor) -> torch.Tensor:
        _, state = self.encoder(x)
        dec_in = torch.cat([torch.full_like(y[:, :1], self.start), y[:, :-1]], dim=1)
        out, _ = self.decoder(self.embedding(dec_in), state)
        return self.head(out)


def _sync(device: torch.device) -> None:
    if device.type == "cuda":
        torch.cuda.synchronize(device)


def _time_bare(model: BareSeq2Seq, opt: torch.optim.Optimizer, x: torch.Tensor,
               y: torch.Tensor, steps: int) -> float:
    """Seconds for ``steps`` optimizer steps on the fixed batch (x, y)."""
    _sync(x.device)
    t0 = time.perf_counter()
    for _ in range(steps):
        logits = model(x, y)
        loss = F.cross_entropy(logits.reshape(-1, logits.shape[-1]), y.reshape(-1))
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
    _sync(x.device)
    return time.perf_counter() - t0


def _time_real(model: TopologyPredictor, opt: torch.optim.Optimizer, xs: torch.Tensor,
               ys: torch.Tensor, batch: int, steps: int, rng: np.random.Generator) -> float:
    """Seconds for ``steps`` real training steps, each on a fresh shuffled batch."""
    model.train()
    idx = [torch.from_numpy(rng.choice(len(xs), batch, replace=False)) for _ in range(steps)]
    _sync(xs.device)
    t0 = time.perf_counter()
    idx = [p.to(xs.device) for p in idx]  # (as the trainer does; no copy on the CPU)
    for p in idx:
        loss, _, _ = _loss(model, xs.index_select(0, p), ys.index_select(0, p))
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
    _sync(xs.device)
    return time.perf_counter() - t0


def bench_train(n: int = 4, batches: tuple[int, ...] = (1_000, 10_000), repeats: int = 3,
                examples_per_round: int = 40_000, hidden: int = 80,
                threads: int | None = None, device: str | None = None) -> dict[str, Any]:
    """Interleaved examples/s of the real step and the bare limit per batch size.

    Returns:
        {"n", "hidden", "threads", "device", "repeats", "batches": {B: {"real": [..], "bare": [..],
        "ratio": [..], "ratio_min_median_max": [..], ...}}} (examples/s per round).
    """
    from .train import resolve_device

    where = resolve_device(device)
    prev = torch.get_num_threads()
    if threads:
        torch.set_num_threads(threads)
    try:
        torch.manual_seed(0)
        c = ModelConfig(n=n, hidden=hidden)
        xs, ys = synthetic(n, max(batches) * 3)
        xs, ys = xs.to(where), ys.to(where)
        out: dict[str, Any] = {"n": n, "hidden": hidden, "threads": torch.get_num_threads(),
                               "device": str(where), "repeats": repeats, "batches": {}}
        rng = np.random.default_rng(1)
        for b in batches:
            steps = max(2, examples_per_round // b)
            real, bare = TopologyPredictor(c).to(where), BareSeq2Seq(c).to(where)
            opt_r = torch.optim.RMSprop(real.parameters(), lr=1e-3, alpha=RMSPROP_ALPHA)
            opt_b = torch.optim.RMSprop(bare.parameters(), lr=1e-3, alpha=RMSPROP_ALPHA)
            xb, yb = xs[:b].contiguous(), ys[:b].contiguous()
            _time_bare(bare, opt_b, xb, yb, 1)  # warm-up both
            _time_real(real, opt_r, xs, ys, b, 1, rng)
            r_rates, b_rates = [], []
            for _ in range(repeats):
                b_rates.append(steps * b / _time_bare(bare, opt_b, xb, yb, steps))
                r_rates.append(steps * b / _time_real(real, opt_r, xs, ys, b, steps, rng))
            ratios = [r / q for r, q in zip(r_rates, b_rates, strict=True)]
            out["batches"][str(b)] = {
                "steps_per_round": steps, "real": r_rates, "bare": b_rates, "ratio": ratios,
                "ratio_min_median_max": [min(ratios), float(np.median(ratios)), max(ratios)],
                "real_median": float(np.median(r_rates)),
                "bare_median": float(np.median(b_rates)),
            }
        return out
    finally:
        torch.set_num_threads(prev)


def format_bench(r: dict[str, Any]) -> str:
    """The printed lines of :func:`bench_train`."""
    lines = [f"training step vs bare nn.LSTM encoder-decoder, n={r['n']}, hidden {r['hidden']},"
             f" {r['threads']} threads, {r.get('device', 'cpu')}, {r['repeats']} interleaved"
             " rounds"]
    for b, v in r["batches"].items():
        lo, med, hi = v["ratio_min_median_max"]
        lines.append(f"  batch {int(b):>6,}: real {v['real_median']:,.0f} examples/s, bare "
                     f"{v['bare_median']:,.0f} examples/s, ratio {lo:.2f} / {med:.2f} / {hi:.2f}"
                     " (min / median / max; aim >= 0.8)")
    return "\n".join(lines)

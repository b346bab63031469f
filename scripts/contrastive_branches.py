"""Fine-tune an action model on counterfactual branches, with a loss that contrasts the branches
of one state (issue 11: does the model learn to use the effect of its own action?).

make: the branches of fresh states (scripts/counterfactual_braids.py's ``branches``: each state
replayed once per candidate action of the planning agent), in chunks of ``--chunk`` states with
scenario seeds ``SEED + c`` for chunk c, kept when all 31 words are defined:
    python scripts/contrastive_branches.py make --states S --seed SEED --out F.npz

train: from ``--init`` (an action checkpoint), RMSProp (alpha 0.99) on batches of
``--states-per-batch`` states x 31 branches; loss = the teacher-forced cross-entropy of every
branch's word + ``--weight`` x the contrastive term, the mean over branches j of
``-(log P(w_j | M, a_j) - log sum_k P(w_j | M, a_k) + log 31)``: minus the gain over the model's
own mixture, the quantity scripts/counterfactual_braids.py reports (``--weight 0``: the
cross-entropy alone, the control). Writes an ordinary checkpoint (its metadata names this
fine-tuning under ``training.fine_tune``), scored with ``model evaluate`` and
counterfactual_braids.py like any other:
    python scripts/contrastive_branches.py train --data F.npz [F.npz ...] --init CKPT --out CKPT
        [--epochs E] [--states-per-batch B] [--weight W] [--lr LR] [--seed S] [--threads T]
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))
from counterfactual_braids import branches  # noqa: E402

from scn_mujoco.constants import N_ACTIONS, T_F, T_P  # noqa: E402
from scn_mujoco.training.checkpoint import load_checkpoint, save_checkpoint  # noqa: E402
from scn_mujoco.training.examples import build_examples  # noqa: E402
from scn_mujoco.training.model import TopologyPredictor, loss_mask, tokens_to_indices  # noqa: E402
from scn_mujoco.training.train import _loss  # noqa: E402

A = N_ACTIONS


def make(a: argparse.Namespace) -> None:
    xs, ws, t0 = [], [], time.perf_counter()
    for c, lo in enumerate(range(0, a.states, a.chunk)):
        pos, starts, goals, _, agent, T, valid, tokens, _ = branches(
            a.arena, a.agents, min(a.chunk, a.states - lo), a.seed + c)
        S = len(T) // A
        ok = np.repeat(valid.reshape(S, A).all(axis=1), A)
        e = np.flatnonzero(ok)
        xs.append(build_examples(pos, starts, goals, e, agent[e], T[e], T_p=T_P, T_f=T_F))
        ws.append(tokens[e])
        print(f"chunk {c}: {len(e) // A} states ({time.perf_counter() - t0:.0f} s)", flush=True)
    np.savez(a.out, x=np.concatenate(xs), tokens=np.concatenate(ws), arena=a.arena,
             agents=a.agents, seed=a.seed, chunk=a.chunk)


def pair_log_probs(model: TopologyPredictor, x: torch.Tensor, y: torch.Tensor) -> torch.Tensor:
    """(B, A, A) log P(word of branch j | M, a_k) [b, k, j] for B states of A branches each
    (x (B A, T, F), y (B A, K) class indices), teacher forced, e-absorbing."""
    B = x.shape[0] // A
    _, (h, c) = model.encoder(model.encoder_inputs(x))  # (L, B A, H)
    rows = (torch.arange(B)[:, None, None] * A + torch.arange(A)[None, :, None]).expand(B, A, A)
    words = (torch.arange(B)[:, None, None] * A + torch.arange(A)[None, None, :]).expand(B, A, A)
    rows, words = rows.reshape(-1), words.reshape(-1)
    target = y[words]  # (B A A, K)
    start = torch.full_like(target[:, :1], model.start_index)
    emb = model.dropout(model.embedding(torch.cat([start, target[:, :-1]], dim=1)))
    out, _ = model.decoder(emb, (h[:, rows], c[:, rows]))
    logp = torch.log_softmax(model.head(model.dropout(out)), dim=-1)
    lp = logp.gather(-1, target.unsqueeze(-1)).squeeze(-1)
    lp = torch.where(loss_mask(target), lp, torch.zeros_like(lp)).sum(-1)
    return lp.view(B, A, A)


def train(a: argparse.Namespace) -> None:
    torch.set_num_threads(a.threads)
    torch.manual_seed(a.seed)
    model, meta = load_checkpoint(a.init, expect_action=True)
    model.train()
    data = [np.load(p) for p in a.data]
    x = torch.from_numpy(np.concatenate([d["x"] for d in data]))
    y = torch.from_numpy(tokens_to_indices(np.concatenate([d["tokens"] for d in data]), model.n))
    S = len(x) // A
    opt = torch.optim.RMSprop(model.parameters(), lr=a.lr, alpha=0.99)
    rng = np.random.default_rng(a.seed)
    history, t0 = [], time.perf_counter()
    for epoch in range(a.epochs):
        order = rng.permutation(S)
        sums = np.zeros(3)
        for b in range(0, S, a.states_per_batch):
            st = torch.from_numpy(order[b : b + a.states_per_batch])
            idx = (st[:, None] * A + torch.arange(A)[None, :]).reshape(-1)
            xb, yb = x[idx], y[idx]
            ce, _, _ = _loss(model, xb, yb)  # the trainer's masked token cross-entropy
            loss = ce
            if a.weight > 0:
                lp = pair_log_probs(model, xb, yb)  # [b, k, j]
                own = torch.diagonal(lp, dim1=1, dim2=2)  # [b, j]
                gain = own - torch.logsumexp(lp, dim=1) + np.log(A)
                loss = ce - a.weight * gain.mean()
                sums[2] += float(gain.mean().detach()) * len(st)
            opt.zero_grad()
            loss.backward()
            opt.step()
            sums[0] += float(ce.detach()) * len(st)
            sums[1] += len(st)
        rec = {"epoch": epoch + 1, "ce": float(sums[0] / sums[1]),
               "gain_over_mixture": float(sums[2] / sums[1]), "wall_s": time.perf_counter() - t0}
        history.append(rec)
        print(rec, flush=True)
    model.eval()
    training = dict(meta.get("training", {}))
    training["fine_tune"] = {
        "script": "scripts/contrastive_branches.py", "init": str(a.init),
        "data": [str(p) for p in a.data], "states": S, "epochs": a.epochs,
        "states_per_batch": a.states_per_batch, "weight": a.weight, "lr": a.lr, "seed": a.seed,
        "history": history}
    save_checkpoint(a.out, model, datasets=meta.get("datasets", []), training=training)


def main(argv: list[str]) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    m = sub.add_parser("make")
    m.add_argument("--states", type=int, required=True)
    m.add_argument("--seed", type=int, required=True)
    m.add_argument("--out", type=Path, required=True)
    m.add_argument("--arena", default="atrium")
    m.add_argument("--agents", type=int, default=4)
    m.add_argument("--chunk", type=int, default=250)
    t = sub.add_parser("train")
    t.add_argument("--data", type=Path, nargs="+", required=True)
    t.add_argument("--init", type=Path, required=True)
    t.add_argument("--out", type=Path, required=True)
    t.add_argument("--epochs", type=int, default=3)
    t.add_argument("--states-per-batch", type=int, default=8)
    t.add_argument("--weight", type=float, default=1.0)
    t.add_argument("--lr", type=float, default=1e-4)
    t.add_argument("--seed", type=int, default=0)
    t.add_argument("--threads", type=int, default=1)
    a = ap.parse_args(argv)
    make(a) if a.cmd == "make" else train(a)


if __name__ == "__main__":
    main(sys.argv[1:])

"""The most the planner's action can tell about the braid: counterfactual branches of real states.

For each of S states (fresh social-force experiments, scenario seeds ``experiment_seed(SEED,
e)``; one window per experiment, agent i and time T drawn uniformly among the windows of the
project's protocol whose agent has not arrived by T), the experiment is run again 31 times,
agent i executing the SCN planner's candidate action j from control step T (j = 0..30, the
exploration of ``dataset generate --explore``), and the braid word of window (i, T) (samples
T..T + T_h in F_i, first K tokens) is labelled as in the datasets.

Social force and the physics are deterministic, so the full state S at T and the action fix the
word: H(tau | S, a) = 0, and for the uniform choice among the 31 candidates (the exploration's
distribution) I(tau; a | S) = H of the word over the 31 branches, exactly. The model's context M
is a function of S and the action is drawn independently of S, so by the chain rule
I(tau; a | M) <= I(tau, S; a | M) = I(tau; a | S): the mean branch entropy bounds the information
gain any model P(tau | M, a) can have on these windows. Beside it, each model pair given is
scored on the same 31 S windows (mean log P(tau | M, a) - mean log P(tau | M), nats).

Usage: python scripts/counterfactual_braids.py [--states S] [--seed SEED] [--arena A] [--agents N]
    [--models ACTION:CONTEXT ...] [--json OUT]   (markdown on stdout)
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np
from scipy import stats

from scn_mujoco.arenas import make_arena
from scn_mujoco.batch import run_social_force_batch
from scn_mujoco.constants import N_ACTIONS, T_F, T_H, T_P, K
from scn_mujoco.robots import load_robot
from scn_mujoco.scenarios import scenario_from_seed
from scn_mujoco.training.examples import build_examples
from scn_mujoco.training.generate import experiment_seed
from scn_mujoco.training.information import info_gain_nats, mean_log_prob
from scn_mujoco.training.windows import label_window_set


def word_entropy(tokens: np.ndarray) -> float:
    """Entropy [nats] of the empirical distribution of the rows of ``tokens`` (A, K)."""
    return float(stats.entropy(np.unique(tokens, axis=0, return_counts=True)[1]))


def gain_over_mixture(model, x: np.ndarray, tokens: np.ndarray) -> float:
    """Mean over windows of log P(w_j | M, a_j) - log (1/A) sum_k P(w_j | M, a_k) [nats].

    ``x`` (S * A, T, F), ``tokens`` (S * A, K): A = N_ACTIONS branches per state, in order
    (one context per state). The action model's own marginal over the candidates replaces the
    context model: for a correct model the mean is I(tau; a | M) <= I(tau; a | S).
    """
    A = N_ACTIONS
    S = len(x) // A
    total = 0.0
    for s in range(S):
        xs, ws = x[s * A : (s + 1) * A], tokens[s * A : (s + 1) * A]
        # pairs (k, j): input of action k, word of branch j
        lp = model.log_prob(np.repeat(xs, A, axis=0), np.tile(ws, (A, 1))).astype(np.float64)
        lp = lp.reshape(A, A)  # [k, j]
        mix = np.logaddexp.reduce(lp, axis=0) - np.log(A)
        total += float((np.diag(lp) - mix).sum())
    return total / len(x)


def branches(arena_name: str, n: int, states: int, seed: int):
    """Simulate the states and their branches.

    Returns:
        positions (S * A, T_b, n, 2) [m] (each branch held at its last sample after it ends),
        starts, goals (S * A, n, 2), lengths (S * A,), agent (S * A,), T (S * A,), valid (S * A,)
        (the word is well defined), tokens (S * A, K), with A = N_ACTIONS branches per state
        in candidate order; and the number of experiments without a usable window.
    """
    arena = make_arena(arena_name)
    robot = load_robot("disc")
    scs = [scenario_from_seed(arena, n, experiment_seed(seed, e)) for e in range(states)]
    plain = run_social_force_batch(scs, robot)
    rng = np.random.default_rng([seed, 1])
    picks = []
    for r in plain:
        cands = [(i, t) for t in range(T_P - 1, r.n_steps - T_H + 1) for i in range(n)
                 if not 0 <= r.arrival_steps[i] <= t]
        picks.append(cands[rng.integers(len(cands))] if cands else None)
    keep = [s for s, p in enumerate(picks) if p is not None]
    rep = [scs[s] for s in keep for _ in range(N_ACTIONS)]
    forced = [(picks[s][1], picks[s][0], j) for s in keep for j in range(N_ACTIONS)]
    T_b = max(picks[s][1] for s in keep) + T_H + 1
    res = run_social_force_batch(rep, robot, max_steps=T_b - 1, forced=forced)
    B = len(rep)
    pos = np.empty((B, T_b, n, 2))
    lengths = np.empty(B, dtype=np.int64)
    for b, r in enumerate(res):
        m = r.positions.shape[0]
        pos[b, :m], pos[b, m:] = r.positions, r.positions[-1]
        lengths[b] = r.n_steps
    agent = np.array([f[1] for f in forced])
    T = np.array([f[0] for f in forced])
    starts = np.stack([s.starts for s in rep])
    goals = np.stack([s.goals for s in rep])
    # A branch stops at T_b - 1 >= T + T_h steps, or earlier when every agent has arrived (then
    # its agents are parked, as in a dataset's padding): the window's samples are all there.
    tokens, valid = label_window_set(pos, starts, goals, lengths, np.arange(B), agent, T,
                                     T_h=T_H, K=K)
    return pos, starts, goals, lengths, agent, T, valid, tokens, len(plain) - len(keep)


def main(argv: list[str]) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--states", type=int, default=1000)
    ap.add_argument("--seed", type=int, default=301)
    ap.add_argument("--arena", default="atrium")
    ap.add_argument("--agents", type=int, default=4)
    ap.add_argument("--models", nargs="*", default=[], help="ACTION:CONTEXT checkpoint pairs")
    ap.add_argument("--json", type=Path)
    a = ap.parse_args(argv)
    t0 = time.perf_counter()
    pos, starts, goals, lengths, agent, T, valid, tokens, skipped = branches(
        a.arena, a.agents, a.states, a.seed)
    S = len(T) // N_ACTIONS
    tok = tokens.reshape(S, N_ACTIONS, K)
    ok = valid.reshape(S, N_ACTIONS).all(axis=1)  # states whose 31 words are all defined
    H = np.array([word_entropy(tok[s]) for s in range(S)])
    distinct = np.array([len(np.unique(tok[s], axis=0)) for s in range(S)])
    out = {"command": "python scripts/counterfactual_braids.py " + " ".join(argv),
           "arena": a.arena, "agents": a.agents, "seed": a.seed, "states": int(ok.sum()),
           "states_skipped": int(skipped + (~ok).sum()),
           "bound_nats": float(H[ok].mean()), "bound_median_nats": float(np.median(H[ok])),
           "share_one_word": float(np.mean(distinct[ok] == 1)),
           "mean_distinct_words": float(distinct[ok].mean()),
           "max_entropy_nats": float(np.log(N_ACTIONS)), "models": []}
    sel = np.repeat(ok, N_ACTIONS)
    e = np.flatnonzero(sel)
    for pair in a.models:
        from scn_mujoco.training.checkpoint import load_checkpoint

        act_path, ctx_path = pair.split(":")
        act, _ = load_checkpoint(act_path, expect_n=a.agents, expect_action=True)
        ctx, _ = load_checkpoint(ctx_path, expect_n=a.agents, expect_action=False)
        x = build_examples(pos, starts, goals, e, agent[e], T[e], T_p=T_P, T_f=T_F)
        out["models"].append({
            "action": act_path, "context": ctx_path,
            "mean_log_prob_action_nats": mean_log_prob(act, x, tokens[e]),
            "mean_log_prob_context_nats": mean_log_prob(ctx, x[:, :T_P], tokens[e]),
            "info_gain_nats": info_gain_nats(act, ctx, x, x[:, :T_P], tokens[e]),
            "gain_over_own_mixture_nats": gain_over_mixture(act, x, tokens[e])})
    out["seconds"] = time.perf_counter() - t0
    lines = [f"# Counterfactual branches: {a.arena}, n = {a.agents}", "",
             f"Produced by `{out['command']}` in {out['seconds']:.0f} s. {out['states']} states"
             f" x {N_ACTIONS} candidate actions ({out['states_skipped']} states without a"
             " usable window or with an undefined braid in a branch left out).", "",
             "| quantity | value |", "|---|---:|",
             f"| I(tau; a \\| S) = mean entropy of the word over the 31 branches [nats] "
             f"| {out['bound_nats']:.3f} |",
             f"| median over states [nats] | {out['bound_median_nats']:.3f} |",
             f"| states whose 31 branches all give one word | {out['share_one_word']:.3f} |",
             f"| mean distinct words per state | {out['mean_distinct_words']:.2f} |",
             f"| log 31 (the action's own entropy) [nats] | {out['max_entropy_nats']:.3f} |"]
    for m in out["models"]:
        lines += [
            f"| `{m['action']}`: mean log P(tau \\| M, a) [nats] | "
            f"{m['mean_log_prob_action_nats']:.3f} |",
            f"| `{m['context']}`: mean log P(tau \\| M) [nats] | "
            f"{m['mean_log_prob_context_nats']:.3f} |",
            f"| info gain (action minus context model) [nats] | {m['info_gain_nats']:.3f} |",
            f"| gain over the action model's own mixture over the 31 candidates [nats] | "
            f"{m['gain_over_own_mixture_nats']:.3f} |"]
    print("\n".join(lines))
    if a.json:
        a.json.write_text(json.dumps(out, indent=2) + "\n")


if __name__ == "__main__":
    main(sys.argv[1:])

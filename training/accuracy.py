"""Prediction accuracy tables of the paper (Table II and Table III, section V-D).

Table II: accuracy of the whole word tau (all K tokens right) and of each event tau_1 .. tau_K,
predicting greedily (argmax per step, e absorbing). Positions after the last crossing count (they
are e), which is why later events are easier, as the paper notes.

Table III: per-token accuracy of tau_1 (for each true token class, the share of examples of that
class whose tau_1 is predicted correctly), beside the prior baseline (each generator gets a
probability equal to its frequency; its "accuracy" for token t is the frequency of t as tau_1)
and random guessing (1/V).

The table maths is in :func:`accuracy_tables`, which takes predicted and true tokens and so can be
checked exactly without a model.
"""

from __future__ import annotations

import re
from collections.abc import Callable, Mapping
from typing import Any

import numpy as np

from scn_mujoco.errors import DatasetError
from scn_mujoco.topology.tokens import token_names

from .model import TopologyPredictor, tokens_to_indices

Report = dict[str, Any]
_EVENT = re.compile(r"tau(\d+)")


def predict_tokens(
    model: TopologyPredictor, inputs: np.ndarray, batch_size: int = 50_000,
    progress: Callable[[int], object] | None = None,
) -> np.ndarray:
    """Greedy predictions (N, K) int8 signed tokens for inputs (N, T, 2n+1), in batches.

    ``progress`` is called with each batch's window count.
    """
    out = []
    for s in range(0, len(inputs), batch_size):
        out.append(model.predict_tokens(inputs[s : s + batch_size]))
        if progress is not None:
            progress(len(out[-1]))
    if not out:
        return np.zeros((0, model.K), dtype=np.int8)
    return np.concatenate(out, axis=0)


def accuracy_tables(pred_tokens: np.ndarray, true_tokens: np.ndarray, n: int) -> Report:
    """Accuracy figures from predicted and true signed tokens.

    Args:
        pred_tokens: (N, K) predicted signed tokens.
        true_tokens: (N, K) true signed tokens (0-padded).
        n: number of agents (vocabulary of V = 2(n-1)+1 tokens).

    Returns:
        dict with "n", "n_examples", "tau" (whole word), "tau1".."tauK" (per event),
        "per_token" {token name: accuracy of tau_1 among examples whose true tau_1 is that
        token, None if there are none}, "per_token_count" {token name: number of such examples},
        "prior" {token name: frequency of the token as tau_1}, "random" (1/V).
    """
    pred = np.asarray(pred_tokens)
    true = np.asarray(true_tokens)
    if pred.shape != true.shape or pred.ndim != 2:
        raise DatasetError(f"predicted {pred.shape} and true {true.shape} tokens differ in shape")
    N, K = true.shape
    names = list(token_names(n))
    V = len(names)
    report: Report = {"n": n, "n_examples": int(N)}
    ok = pred == true
    report["tau"] = float(ok.all(axis=1).mean()) if N else None
    for j in range(K):
        report[f"tau{j + 1}"] = float(ok[:, j].mean()) if N else None
    true_idx = tokens_to_indices(true[:, 0], n)
    pred_idx = tokens_to_indices(pred[:, 0], n)
    counts = np.bincount(true_idx, minlength=V)
    hits = np.bincount(true_idx[pred_idx == true_idx], minlength=V)
    report["per_token"] = {
        names[v]: (float(hits[v] / counts[v]) if counts[v] else None) for v in range(V)
    }
    report["per_token_count"] = {names[v]: int(counts[v]) for v in range(V)}
    report["prior"] = {names[v]: (float(counts[v] / N) if N else None) for v in range(V)}
    report["random"] = 1.0 / V
    return report


def accuracy_report(
    model: TopologyPredictor, inputs: np.ndarray, tokens: np.ndarray, batch_size: int = 50_000,
    progress: Callable[[int], object] | None = None,
) -> Report:
    """Greedy-prediction accuracy of a model on (inputs (N, T, F), tokens (N, K)).

    See :func:`accuracy_tables` for the keys; ``progress`` as in :func:`predict_tokens`.
    """
    if len(inputs) != len(tokens):
        raise DatasetError(f"{len(inputs)} inputs but {len(tokens)} token rows")
    pred = predict_tokens(model, inputs, batch_size=batch_size, progress=progress)
    return accuracy_tables(pred, np.asarray(tokens), model.n)


def _fmt(v: Any) -> str:
    return "-" if v is None else f"{v:.2f}"


def _markdown(header: list[str], rows: list[list[str]]) -> str:
    widths = [max(len(r[c]) for r in [header, *rows]) for c in range(len(header))]

    def line(cells: list[str]) -> str:
        return (
            "| "
            + " | ".join(
                c.ljust(w) if i == 0 else c.rjust(w)
                for i, (c, w) in enumerate(zip(cells, widths, strict=True))
            )
            + " |"
        )

    sep = "|" + "|".join("-" * (w + 2) for w in widths) + "|"
    return "\n".join([line(header), sep, *(line(r) for r in rows)])


def format_tables(reports: Mapping[str, Report]) -> str:
    """Both tables as fixed-width markdown text.

    Table III groups datasets by n; its prior baseline row is the tau_1 token frequency pooled
    over the datasets of that group.
    """
    if not reports:
        return "(no reports)"
    K = max(int(m.group(1)) for r in reports.values() for k in r if (m := _EVENT.fullmatch(k)))
    header = ["Dataset", "N", "tau", *[f"tau{j + 1}" for j in range(K)]]
    rows = [
        [
            name,
            str(r["n_examples"]),
            _fmt(r["tau"]),
            *(_fmt(r.get(f"tau{j + 1}")) for j in range(K)),
        ]
        for name, r in reports.items()
    ]
    parts = ["Table II: braid prediction accuracy (whole word tau and events tau_j)", ""]
    parts += [_markdown(header, rows), ""]
    parts += ["Table III: accuracy of the next generator tau_1 per true token", ""]
    for n in sorted({int(r["n"]) for r in reports.values()}):
        group = {k: r for k, r in reports.items() if int(r["n"]) == n}
        names = list(token_names(n))
        rows = [[name, *[_fmt(r["per_token"].get(t)) for t in names]] for name, r in group.items()]
        total = sum(r["n_examples"] for r in group.values())
        prior = [
            _fmt(sum(r["per_token_count"][t] for r in group.values()) / total if total else None)
            for t in names
        ]
        rows.append(["Prior baseline", *prior])
        rows.append(["Random guessing", *[_fmt(1.0 / len(names))] * len(names)])
        parts += [f"n = {n}", _markdown(["Dataset", *names], rows), ""]
    return "\n".join(parts).rstrip() + "\n"

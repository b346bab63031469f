"""reports/relative_features.md from the results of scripts/relative_features.sh.

Usage: python scripts/relative_features_report.py SMALL_DIR FULL_DIR  (markdown on stdout)
A stage whose files are missing is reported as not run.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path


def load(path: Path) -> dict | None:
    return json.loads(path.read_text()) if path.exists() else None


def history(ckpt_json: Path) -> list[dict]:
    meta = load(ckpt_json)
    return [] if meta is None else meta["training"]["state"]["history"]


def ds(report: dict | None, name: str) -> dict | None:
    return None if report is None else report["datasets"].get(name)


def f3(v: float | None) -> str:
    return "-" if v is None else f"{v:.3f}"


def small(S: Path) -> list[str]:
    out = ["## Equal compute, X_C,4 (20,000 experiments, 3 epochs, 5,508 steps per model)", ""]
    names = {"a_pos": "action, positions", "a_rel": "action, relative",
             "c_pos": "context, positions", "c_rel": "context, relative (its own constant-"
             "velocity extrapolation)"}
    hist = {k: history(S / f"{k}.json") for k in names}
    if not all(hist.values()):
        return out + ["Not run (missing checkpoints in " + str(S) + ").", ""]
    out += ["Validation split (5 % of the training experiments), after each epoch:", "",
            "| model | val log-loss ep. 1 / 2 / 3 [nats] | val tau_1 ep. 1 / 2 / 3 |",
            "|---|---|---|"]
    for k, label in names.items():
        h = hist[k]
        out.append(f"| {label} | " + " / ".join(f"{r['val_log_loss[X_C,4]']:.3f}" for r in h)
                   + " | " + " / ".join(f"{r['val_tau1[X_C,4]']:.3f}" for r in h) + " |")
    out += ["", "Held-out X_C,4 (seed 105, all 2,000 experiments, stride 1, inside):", "",
            "| action model | context model | tau_1 | tau | mean log P(tau \\| M, a) | "
            "info gain [nats] | entropy spread [nats] |", "|---|---|---:|---:|---:|---:|---:|"]
    for a, c in (("a_pos", "c_pos"), ("a_rel", "c_rel"), ("a_rel", "c_pos")):
        r = ds(load(S / f"eval_{a}_{c}.json"), "X_C,4")
        if r is None:
            continue
        out.append(f"| {names[a]} | {names[c]} | {r['tau1']:.3f} | {r['tau']:.3f} | "
                   f"{r['mean_log_prob_nats']:.3f} | {r['info_gain_nats']:.3f} | "
                   f"{r['entropy_spread_nats']:.3f} |")
    out += branch_table(load(S / "branches.json"), names, S)
    return out


def branch_table(b: dict | None, names: dict[str, str] | None, where: Path) -> list[str]:
    if b is None:
        return ["", "Counterfactual branches: not run.", ""]
    out = ["", f"Counterfactual branches (`{b['command']}`): {b['states']} atrium states x 31 "
           f"candidates; I(tau; a | S) = {b['bound_nats']:.3f} nats bounds any model's gain.", "",
           "| action model | context model | log P(tau \\| M, a) | log P(tau \\| M) | "
           "gain vs context model | gain vs own mixture |", "|---|---|---:|---:|---:|---:|"]
    for m in b["models"]:
        def label(p: str) -> str:
            key = Path(p).stem
            return names.get(key, f"`{p}`") if names else f"`{p}`"
        out.append(f"| {label(m['action'])} | {label(m['context'])} | "
                   f"{m['mean_log_prob_action_nats']:.3f} | {m['mean_log_prob_context_nats']:.3f}"
                   f" | {m['info_gain_nats']:.3f} | {m['gain_over_own_mixture_nats']:.3f} |")
    return out + [""]


def full(F: Path) -> list[str]:
    out = ["## The shipped n = 4 recipe with relative features (`assets/models/relative/`)", ""]
    ha, hc = history(F / "scn_n4_action.json"), history(F / "scn_n4_context.json")
    if not ha or not hc:
        return out + ["Not run yet (no finished checkpoints in " + str(F) + ").", ""]
    shipped = {k: history(Path("assets/models") / f"scn_n4_{k}.json") for k in ("action",
                                                                              "context")}
    out += ["Validation split (the shipped models' split: same data, seed and fraction):", "",
            "| model | val log-loss X_C,4 / X_R,4 [nats] | val tau_1 X_C,4 / X_R,4 |",
            "|---|---|---|"]
    for label, h in (("action, relative", ha), ("action, positions (shipped)",
                                                 shipped["action"]),
                     ("context, relative", hc), ("context, positions (shipped)",
                                                  shipped["context"])):
        r = h[-1]
        out.append(f"| {label} | {r['val_log_loss[X_C,4]']:.3f} / {r['val_log_loss[X_R,4]']:.3f}"
                   f" | {r['val_tau1[X_C,4]']:.3f} / {r['val_tau1[X_R,4]']:.3f} |")
    out += ["", "Held-out data (seeds 105 / 106, all 2,000 experiments each, stride 1, inside):",
            "", "| dataset | models | tau_1 | tau | info gain [nats] | entropy spread [nats] |",
            "|---|---|---:|---:|---:|---:|"]
    for arena in ("C", "R"):
        name = f"X_{arena},4"
        for key, label in (("rel_rel", "relative action, relative context"),
                           ("rel_shipped", "relative action, shipped context"),
                           ("shipped", "shipped action, shipped context")):
            r = ds(load(F / f"eval_{arena}_{key}.json"), name)
            if r is not None:
                out.append(f"| {name} | {label} | {r['tau1']:.3f} | {r['tau']:.3f} | "
                           f"{r['info_gain_nats']:.3f} | {r['entropy_spread_nats']:.3f} |")
    return out + branch_table(load(F / "branches.json"), None, F)


def main(argv: list[str]) -> None:
    S, F = Path(argv[0]), Path(argv[1])
    lines = ["# Relative action features against positions", "",
             "Produced by `bash scripts/relative_features.sh` (settings in its header, fixed "
             "before any result). `relative`: the action model's encoder also reads, on each "
             "action step, the planning agent's offset from every other agent's "
             "constant-velocity extrapolation (`train --action-features relative`, "
             "`training/features.py`); the relative context model reads its own "
             "constant-velocity extrapolation in that layout, so the gain of the relative "
             "action model over it is what the action adds to the same architecture. Info "
             "gain: mean log P(tau | M, a) - mean log P(tau | M) (`model evaluate`).", ""]
    lines += small(S) + full(F)
    print("\n".join(lines))


if __name__ == "__main__":
    main(sys.argv[1:])

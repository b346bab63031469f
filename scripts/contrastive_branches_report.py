"""reports/contrastive_branches.md from the results of scripts/contrastive_branches.sh.

Usage: python scripts/contrastive_branches_report.py DIR  (markdown on stdout)
"""

from __future__ import annotations

import json
import sys
from pathlib import Path


def main(d: Path) -> None:
    shipped = json.loads(Path("reports/model_accuracy.json").read_text())
    lines = ["# Fine-tuning on counterfactual branches, with and without a contrastive loss", "",
             "Produced by `bash scripts/contrastive_branches.sh` (settings in its header, fixed "
             "before any result; the fine-tuning is `scripts/contrastive_branches.py`). Both runs "
             "start from the shipped n = 4 action model and see the same 8,000 states x 31 "
             "branches; *contrast* adds minus the gain over the model's own mixture over the 31 "
             "candidates to the cross-entropy, *control* trains on the cross-entropy alone.", "",
             "Training (means over each epoch's batches, dropout on):", "",
             "| run | epoch | cross-entropy [nats/token] | gain over own mixture [nats] |"
             " wall [s] |",
             "|---|---:|---:|---:|---:|"]
    for w, name in (("1", "contrast"), ("0", "control")):
        meta = json.loads((d / f"weight{w}.json").read_text())
        for r in meta["training"]["fine_tune"]["history"]:
            g = f"{r['gain_over_mixture']:.3f}" if w == "1" else "-"
            lines.append(f"| {name} | {r['epoch']} | {r['ce']:.3f} | {g} | {r['wall_s']:.0f} |")
    b = json.loads((d / "branches_eval.json").read_text())
    lines += ["", f"Held-out branches (`{b['command']}`): {b['states']} atrium states x 31; "
              f"I(tau; a | S) = {b['bound_nats']:.3f} nats.", "",
              "| action model | log P(tau \\| M, a) | gain vs shipped context model | "
              "gain vs own mixture |", "|---|---:|---:|---:|"]
    names = {"weight1": "contrast", "weight0": "control", "scn_n4_action": "shipped"}
    for m in b["models"]:
        lines.append(f"| {names.get(Path(m['action']).stem, m['action'])} | "
                     f"{m['mean_log_prob_action_nats']:.3f} | {m['info_gain_nats']:.3f} | "
                     f"{m['gain_over_own_mixture_nats']:.3f} |")
    lines += ["", "Held-out social-force data (seeds 105 / 106, all 2,000 experiments, stride 1, "
              "inside), against the shipped context model:", "",
              "| dataset | action model | tau_1 | tau | info gain [nats] | entropy spread [nats] |",
              "|---|---|---:|---:|---:|---:|"]
    for arena in ("C", "R"):
        name = f"X_{arena},4"
        for w, label in (("1", "contrast"), ("0", "control")):
            r = json.loads((d / f"eval_weight{w}_{arena}.json").read_text())["datasets"][name]
            lines.append(f"| {name} | {label} | {r['tau1']:.3f} | {r['tau']:.3f} | "
                         f"{r['info_gain_nats']:.3f} | {r['entropy_spread_nats']:.3f} |")
        s = shipped["datasets"][name]  # reports/model_accuracy.json: the shipped action model
        lines.append(f"| {name} | shipped | {s['tau1']:.3f} | {s['tau']:.3f} | "
                     f"{s['info_gain_nats']:.3f} | {s['entropy_spread_nats']:.3f} |")
    print("\n".join(lines))


if __name__ == "__main__":
    main(Path(sys.argv[1]))

"""reports/relative_epochs.md from the results of scripts/relative_epochs.sh.

Usage: python scripts/relative_epochs_report.py FULL_DIR EPOCHS_DIR  (markdown on stdout)
FULL_DIR holds the 1-epoch pair of scripts/relative_features.sh, EPOCHS_DIR its continuation.
A stage whose files are missing is reported as not run.
"""

from __future__ import annotations

import sys
from pathlib import Path

from relative_features_report import branch_table, ds, history, load

ARENAS = ("X_C,4", "X_R,4")


def epochs(E: Path) -> list[int]:
    """The continued epochs with a finished pair, in order."""
    return sorted(int(d.name[2:]) for d in E.glob("ep*") if (d / "scn_n4_context.json").exists()
                  and (d / "scn_n4_action.json").exists())


def validation(E: Path) -> list[str]:
    last = E / f"ep{max(epochs(E), default=0)}"
    ha, hc = history(last / "scn_n4_action.json"), history(last / "scn_n4_context.json")
    if not ha or not hc:
        return ["Not run yet (no continued checkpoints in " + str(E) + ").", ""]
    out = ["Validation split (5 % of the training experiments; the same split for both models), "
           "after each epoch. Gain: context log-loss minus action log-loss.", "",
           "| epoch | steps | LR | " + " | ".join(
               f"{d} action / context log-loss [nats] | {d} gain [nats] | {d} action tau_1"
               for d in ARENAS) + " |", "|---:|---:|---:|" + "---|---:|---:|" * len(ARENAS)]
    for a, c in zip(ha, hc, strict=False):  # the shorter history sets the rows
        cells = []
        for d in ARENAS:
            la, lc = a[f"val_log_loss[{d}]"], c[f"val_log_loss[{d}]"]
            cells.append(f"{la:.3f} / {lc:.3f} | {lc - la:.3f} | {a[f'val_tau1[{d}]']:.3f}")
        out.append(f"| {a['epoch']} | {a['steps']} | {a['lr']:.0e} | " + " | ".join(cells) + " |")
    return out + [""]


def heldout(F: Path, E: Path) -> list[str]:
    out = ["Held-out data (seeds 105 / 106, all 2,000 experiments each, stride 1, inside), the "
           "relative action model against the relative context model of the same epoch:", "",
           "| dataset | epoch | tau_1 | tau | mean log P(tau \\| M, a) | info gain [nats] | "
           "entropy spread [nats] |", "|---|---:|---:|---:|---:|---:|---:|"]
    for arena, name in zip("CR", ARENAS, strict=True):
        files = [(1, F / f"eval_{arena}_rel_rel.json")] + [
            (ep, E / f"eval_ep{ep}_{arena}.json") for ep in epochs(E)]
        for ep, path in files:
            r = ds(load(path), name)
            out.append(f"| {name} | {ep} | " + ("not run | | | | |" if r is None else
                       f"{r['tau1']:.3f} | {r['tau']:.3f} | {r['mean_log_prob_nats']:.3f} | "
                       f"{r['info_gain_nats']:.3f} | {r['entropy_spread_nats']:.3f} |"))
    return out


def main(argv: list[str]) -> None:
    F, E = Path(argv[0]), Path(argv[1])
    names = {str(F / "scn_n4_action.safetensors"): "epoch 1", str(F / "scn_n4_context.safetensors"):
             "epoch 1"}
    for ep in epochs(E):
        for kind in ("action", "context"):
            names[str(E / f"ep{ep}" / f"scn_n4_{kind}.safetensors")] = f"epoch {ep}"
    b = load(E / "branches.json")
    if b is not None:  # later epochs were scored on the same states, one file each
        for ep in epochs(E):
            more = load(E / f"branches_ep{ep}.json")
            if more is not None:
                assert more["bound_nats"] == b["bound_nats"], "branches from other states"
                b["models"] += more["models"]
        for m in b["models"]:
            m["action"], m["context"] = names.get(m["action"], m["action"]), names.get(
                m["context"], m["context"])
    lines = ["# More compute for the relative-features pair", "",
             "Produced by `bash scripts/relative_epochs.sh` (settings in its header, fixed before "
             "any result): the full-scale relative-features action and context models of "
             "`reports/relative_features.md` (X_C,4 + X_R,4, 19.5M training windows, batch "
             "1,000) continued with `train --resume`, one epoch at a time. Info gain: mean "
             "log P(tau | M, a) - mean log P(tau | M) (`model evaluate`).", ""]
    lines += validation(E) + heldout(F, E) + branch_table(b, None, E)
    print("\n".join(lines))


if __name__ == "__main__":
    main(sys.argv[1:])

"""Table and figure of the learning-curve points written by scripts/learning_curve.sh.

Usage: python scripts/learning_curve.py OUT_DIR [OUT_DIR ...] [--md reports/learning_curve.md]
       [--png reports/learning_curve.png]
Reads every OUT_DIR/lc_*.json checkpoint sidecar (one table per folder: a folder is one
step budget on one set of datasets): training subset per dataset ("all" = every training
window; plotted at the mean training-window count of the datasets), hidden size,
optimizer steps, examples presented, time inside training steps, and the validation log-loss
[nats per example] and tau_1 accuracy per dataset (at the step/time budget, or the last epoch end
when the run ended there).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path


def points(folder: Path) -> list[dict]:
    out = []
    for p in sorted(folder.glob("lc_*.json")):
        meta = json.loads(p.read_text())
        tr = meta["training"]
        val = meta["metrics"].get("val_at_stop") or {}
        if not val and tr["state"]["history"]:
            last = tr["state"]["history"][-1]
            names = [k[len("val_tau1["):-1] for k in last if k.startswith("val_tau1[")]
            val = {n: {"tau1": last[f"val_tau1[{n}]"], "log_loss": last[f"val_log_loss[{n}]"]}
                   for n in names}
        subset = tr["options"]["max_examples"]
        n_train = [d["train_examples"] for d in meta["datasets"]]
        out.append({"file": p.name, "examples": subset,
                    "x": subset if subset is not None else sum(n_train) / len(n_train),
                    "hidden": tr["config"]["hidden"], "steps": tr["state"]["steps"],
                    "seen": tr["state"]["examples_seen"], "train_s": tr["state"]["train_s"],
                    "epochs": tr["state"]["epoch"], "val": val,
                    "stopped": ("budget reached" if meta["metrics"].get("val_at_stop")
                                else meta["metrics"].get("stopped")
                                or ("epochs done" if tr["state"]["epoch"] >= tr["config"]["epochs"]
                                    else "running")),
                    "history": tr["state"]["history"],
                    "datasets": [d["name"] for d in meta["datasets"]]})
    return out


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("folders", type=Path, nargs="+")
    ap.add_argument("--md", type=Path, default=None)
    ap.add_argument("--png", type=Path, default=None)
    a = ap.parse_args()
    groups = [(f, points(f)) for f in a.folders]
    sections = []
    for folder, pts in groups:
        sections.append(f"## {folder.name}: {', '.join(pts[0]['datasets']) if pts else 'empty'}\n")
        sections.append(table(pts))
    text = "\n".join(sections)
    print(text)
    if a.md:
        a.md.write_text(text)
    if a.png and any(pts for _, pts in groups):
        plot(groups, a.png)


def _subset(p: dict) -> str:
    return "all" if p["examples"] is None else f"{p['examples']:,}"


def table(pts: list[dict]) -> str:
    """The points' table and their per-epoch validation, markdown."""
    names = sorted({n for p in pts for n in p["val"]})
    head = ("| training examples per dataset | hidden | state | steps | examples presented | "
            "train time [s] | " + " | ".join(f"{n} val log-loss | {n} val tau1" for n in names)
            + " |")
    lines = [head, "|" + "---:|" * (6 + 2 * len(names))]
    for p in pts:
        cells = [_subset(p), str(p["hidden"]), p["stopped"], str(p["steps"]),
                 f"{p['seen']:,}", f"{p['train_s']:.0f}"]
        for n in names:
            v = p["val"].get(n)
            cells += [f"{v['log_loss']:.3f}", f"{v['tau1']:.3f}"] if v else ["-", "-"]
        lines.append("| " + " | ".join(cells) + " |")
    lines += ["", "Validation after every completed epoch:", "",
              "| training examples per dataset | hidden | epoch | steps | train loss | "
              + " | ".join(f"{n} val log-loss | {n} val tau1" for n in names) + " |",
              "|" + "---:|" * (5 + 2 * len(names))]
    for p in pts:
        for h in p["history"]:
            cells = [_subset(p), str(p["hidden"]), str(h["epoch"]), str(h["steps"]),
                     f"{h['loss']:.3f}"]
            for n in names:
                cells += [f"{h[f'val_log_loss[{n}]']:.3f}", f"{h[f'val_tau1[{n}]']:.3f}"]
            lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def plot(groups: list[tuple[Path, list[dict]]], png: Path) -> None:
    """Validation log-loss and tau_1 against training examples, one line per folder,
    dataset and hidden size."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(11, 4.5))
    for folder, pts in groups:
        steps = max((p["steps"] for p in pts if p["hidden"] == 80), default=0)
        for n in sorted({n for p in pts for n in p["val"]}):
            for h, marker in ((80, "o-"), (160, "s--")):
                sel = sorted((p for p in pts if p["hidden"] == h and n in p["val"]),
                             key=lambda p: p["x"])
                if not sel:
                    continue
                x = [p["x"] for p in sel]
                label = f"{n}, hidden {h}, {steps:,}-step budget ({folder.name})"
                axes[0].plot(x, [p["val"][n]["log_loss"] for p in sel], marker, label=label)
                axes[1].plot(x, [p["val"][n]["tau1"] for p in sel], marker, label=label)
    for ax, lab in zip(axes, ("validation log-loss [nats]", "validation tau_1 accuracy"),
                       strict=True):
        ax.set_xscale("log")
        ax.set_xlabel("training examples per dataset")
        ax.set_ylabel(lab)
        ax.grid(alpha=0.3)
    axes[1].legend(fontsize=6)
    fig.tight_layout()
    fig.savefig(png, dpi=120)

if __name__ == "__main__":
    main()

"""Table I analogue of the paper-scale datasets beside the paper's, under two window protocols.

Usage: python scripts/dataset_table.py FILE [FILE ...]   (markdown on stdout)
For each dataset: training and test examples under the project's protocol (stride 1, inside)
and under stride 4 inside (see reports/window_protocols.md), next to the paper's Table I.
"""

from __future__ import annotations

import sys

from scn_mujoco.training.dataset import open_dataset
from scn_mujoco.training.windows import WindowSpec

PAPER = {"X_C,2": ("900k", "200k"), "X_C,3": ("1.6M", "400k"), "X_C,4": ("2.3M", "500k"),
         "X_R,2": ("800k", "200k"), "X_R,3": ("1.3M", "300k"), "X_R,4": ("1.8M", "500k")}


def main(paths: list[str]) -> None:
    print("| dataset | experiments (train / test) | stride 1, inside: train / test examples "
          "| stride 4, inside: train / test | paper Table I: train / test |")
    print("|---|---:|---:|---:|---:|")
    for p in paths:
        with open_dataset(p) as ds:
            c1 = {s: ds.counts(s) for s in ("train", "test")}
            c4 = {s: ds.counts(s, WindowSpec(stride=4)) for s in ("train", "test")}
            pt = PAPER.get(ds.name, ("-", "-"))
            print(f"| {ds.name} | {c1['train']['experiments']:,} / {c1['test']['experiments']:,}"
                  f" | {c1['train']['examples']:,} / {c1['test']['examples']:,}"
                  f" | {c4['train']['examples']:,} / {c4['test']['examples']:,}"
                  f" | {pt[0]} / {pt[1]} |", flush=True)


if __name__ == "__main__":
    main(sys.argv[1:])

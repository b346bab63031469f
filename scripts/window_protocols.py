"""Examples per experiment and tau_1 priors under six window protocols, beside the paper.

For each dataset file given: stride 1 and stride T_p = 4, each with the last window inside the
experiment (the project's protocol), up to the dataset's longest experiment, and over the whole
padded tensor (see scn_mujoco/training/windows.py). Prints markdown (reports/window_protocols.md).

Usage: python scripts/window_protocols.py FILE [FILE ...] > reports/window_protocols.md
"""

from __future__ import annotations

import sys
import time

import numpy as np

from scn_mujoco.training.dataset import open_dataset
from scn_mujoco.training.windows import LAST_RULES, WindowSpec

#: Paper Table I: training / test examples (80,000 / 20,000 experiments).
PAPER_TABLE_I = {"X_C,2": (900e3, 200e3), "X_C,3": (1.6e6, 400e3), "X_C,4": (2.3e6, 500e3),
                 "X_R,2": (800e3, 200e3), "X_R,3": (1.3e6, 300e3), "X_R,4": (1.8e6, 500e3)}
#: Paper Table III prior baseline, share of e as tau_1, pooled over both arenas per n.
PAPER_PRIOR_E = {2: 0.92, 3: 0.47, 4: 0.29}


def main(paths: list[str]) -> None:
    specs = [WindowSpec(stride=s, last=r) for s in (1, 4) for r in LAST_RULES]
    out = ["# Window protocols against the paper's Tables I and III", "",
           "Produced by `python scripts/window_protocols.py " + " ".join(paths) + "`.",
           "Per dataset and protocol: examples per training experiment (the paper's Table I gives",
           "training examples from 80,000 experiments) and the share of e as tau_1 in the",
           "training split (the paper's Table III prior baseline, pooled over both arenas per n).",
           "Protocols: stride 1 or 4 (T = 3, 3 + s, ...); last window: `inside` (label horizon",
           "inside the experiment, the project's protocol), `longest` (up to the dataset's longest",
           "experiment), `padded` (over the whole padded tensor, T_max = 301).", ""]
    header = "| dataset | experiments | " + " | ".join(s.name for s in specs) + " | paper |"
    rows_ex, rows_e = [], []
    for p in paths:
        t0 = time.perf_counter()
        with open_dataset(p) as ds:
            ex, es = [], []
            for s in specs:
                c = ds.counts("train", s)
                ex.append(c["examples"] / max(c["experiments"], 1))
                es.append(c["tau1"][0] / max(int(c["tau1"].sum()), 1))
            paper_tr = PAPER_TABLE_I.get(ds.name, (np.nan, 0))[0] / 80_000
            n_train = int(ds.split("train").size)
            lead = f"| {ds.name} | {n_train:,} train | "
            rows_ex.append(lead + " | ".join(f"{v:.1f}" for v in ex) + f" | {paper_tr:.1f} |")
            rows_e.append(lead + " | ".join(f"{v:.2f}" for v in es)
                          + f" | {PAPER_PRIOR_E[ds.n_agents]:.2f} (n = {ds.n_agents}, pooled) |")
            print(f"{p}: {time.perf_counter() - t0:.0f} s", file=sys.stderr)
    sep = "|---|---|" + "---:|" * (len(specs) + 1)
    out += ["## Training examples per training experiment (Table I analogue)", "", header, sep,
            *rows_ex, "", "## Share of e as tau_1, training split (Table III prior analogue)", "",
            header, sep, *rows_e, ""]
    print("\n".join(out))


if __name__ == "__main__":
    main(sys.argv[1:])

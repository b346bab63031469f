"""The committed studies' entropy claims over the agents still under way, from samples.npz.

    python scripts/underway_entropy.py reports/study_atrium reports/study_hallway ... \
        --md reports/study_underway_entropy.md

The study's entropy counts an arrived agent as 0 from its arrival step on, in every condition
alike, so a condition whose crowd arrives sooner has more zeros in the pre-registered window
(steps 25-31) and a lower mean for that reason alone. This script measures the same window over
the (agent, step) samples in which the agent is still under way: arrived agents are left out
rather than counted as 0. No simulation is needed: an arrived agent's entropy is exactly 0, so
the sum over the agents under way at step T is A times the per-scenario mean over all A measured
agents that ``samples.npz`` holds, and the arrival steps are the times to destination over dt
(``scn_mujoco.study.stats.underway_window_mean``). The script checks this on every sample: where
no measured agent is under way the mean must be exactly 0, and where one is it must be above 0.

Settings fixed before any result was seen: the window, the comparisons and the verdict rule of
``study/report.py`` (the same two like-for-like comparisons, Wilcoxon signed-rank, the
direction from its one-sided p below 0.025), applied to the under-way means; nothing chosen
here. The report's own verdicts stay those of the pre-registered measure.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from scn_mujoco.study.report import _verdict
from scn_mujoco.study.stats import WINDOW, paired_tests, underway, underway_window_mean
from scn_mujoco.study.summaries import study_script


def _fmt(x: float | None, digits: int = 3) -> str:
    return "-" if x is None else f"{x:+.{digits}f}"


def _p(x: float | None) -> str:
    return "n/a" if x is None else f"{x:.2g}"


def check_zeros(entropy: np.ndarray, ttd: np.ndarray, dt: float) -> int:
    """Raise ValueError unless the per-scenario means are 0 exactly where no measured agent is
    under way (and above 0 where one is), over the window; returns the samples checked."""
    moving = underway(ttd, dt).any(axis=1)  # (S, W)
    window = entropy[:, WINDOW[0]: WINDOW[1] + 1]
    if np.any(window[~moving] != 0.0) or np.any(window[moving] <= 0.0):
        raise ValueError("the per-scenario entropies do not vanish exactly when every agent"
                         " has arrived: the arrival steps do not match the samples")
    return int(window.size)


def study_rows(folder: Path) -> tuple[list[dict], int]:
    """One row per (arrival, n, planner) of the study in ``folder``, and the samples checked."""
    config = json.loads((folder / "config.json").read_text())
    report = json.loads((folder / "report.json").read_text())
    dt = float(config["dt"])
    samples = np.load(folder / "samples.npz")
    straight = next((p["key"] for p in config["planners"] if p["name"] == "straight"), None)
    rows, checked = [], 0
    for arrival, by_n in report["cells"].items():
        for n, cell in by_n.items():
            def get(key: str, what: str, arrival: str = arrival, n: str = n) -> np.ndarray:
                return samples[f"{arrival}/n{n}/{key}/{what}"]

            for key in {"full", "reduced", *(f"{r}:{p['key']}" for p in config["planners"]
                                             for r in ("agent", "playback"))}:
                checked += check_zeros(get(key, "entropy"), get(key, "ttd"), dt)

            def test(a: str, b: str) -> dict:
                ua = underway_window_mean(get(a, "entropy"), get(a, "ttd"), dt)
                ub = underway_window_mean(get(b, "entropy"), get(b, "ttd"), dt)
                out = paired_tests(ua, ub)
                out["arrived_share"] = [float(1.0 - underway(get(k, "ttd"), dt).mean())
                                        for k in (a, b)]
                return out

            for planner in config["planners"]:
                label, key = planner["label"], planner["key"]
                agent, playback = f"agent:{key}", f"playback:{key}"
                full, red = test(agent, "full"), test(playback, "reduced")
                row = {"study": folder.name, "arrival": arrival, "n": n, "planner": label,
                       "full": full, "reduced": red,
                       "verdict_report": cell["claims"][label]["entropy"]["verdict"],
                       "verdict_underway": _verdict([full, red], "yes",
                                                    "lower, but not significantly")}
                if straight is not None and key != straight:
                    row["straight"] = test(agent, f"agent:{straight}")
                    row["straight_playback"] = test(playback, f"playback:{straight}")
                rows.append(row)
    return rows, checked


def _cell(t: dict | None) -> str:
    if t is None:
        return "-"
    share = t["arrived_share"]
    lower = t["mean_diff"] is not None and t["mean_diff"] < 0
    side = "p_wilcoxon_less" if lower else "p_wilcoxon_greater"
    return (f"{_fmt(t['mean_diff'])}, p = {_p(t['p_wilcoxon'])} ({'lower' if lower else 'higher'}:"
            f" {_p(t[side])}), {t['n_pairs']} pairs ({share[0]:.0%} / {share[1]:.0%})")


def markdown(rows: list[dict], checked: int, argv: list[str]) -> str:
    lines = [
        "# The committed studies' entropy over the agents still under way",
        "",
        f"Produced by `python scripts/underway_entropy.py {' '.join(argv)}` from each study's"
        " `samples.npz` (no simulation; the method and the settings are in the script's"
        f" docstring). Window: steps {WINDOW[0]}-{WINDOW[1]}. Each cell: the mean paired"
        " difference a - b [nats] of the per-scenario under-way means, its two-sided Wilcoxon"
        " p and, in brackets, its one-sided p in the direction of the difference (a verdict's"
        " direction needs it below 0.025), the scenarios paired (a scenario in which every"
        " measured agent had arrived before the window, in a or in b, has no under-way sample"
        " and drops out: which ones do depends on arrival), and the share of the window's"
        " agent-steps at which the agent had arrived, in a / in b (what the pre-registered"
        " measure counts as 0). Checked: the per-scenario"
        f" means vanish exactly where every measured agent had arrived, on all {checked:,}"
        " window samples.",
        "",
        "| study | rule | n | planner | agent vs nSF | playback vs (n-1)SF | agent vs straight |"
        " playback vs straight playback | verdict (report -> under way) |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    changed = 0
    for r in rows:
        changed += r["verdict_report"] != r["verdict_underway"]
        lines.append(f"| {r['study']} | {r['arrival']} | {r['n']} | {r['planner']} |"
                     f" {_cell(r['full'])} | {_cell(r['reduced'])} | {_cell(r.get('straight'))} |"
                     f" {_cell(r.get('straight_playback'))} |"
                     f" {r['verdict_report']} -> {r['verdict_underway']} |")
    lines += ["", f"Entropy verdicts that differ under way: {changed} of {len(rows)}.", ""]
    return "\n".join(lines)


def _table(folders: list[Path], shown: list[str]) -> str:
    rows, checked = [], 0
    for folder in folders:
        got, n = study_rows(folder)
        rows += got
        checked += n
    return markdown(rows, checked, shown)


def main(argv: list[str] | None = None) -> int:
    return study_script(__doc__, argv, _table)


if __name__ == "__main__":
    raise SystemExit(main())

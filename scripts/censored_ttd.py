"""The committed studies' verdicts again, under the report's current rules, from samples.npz.

    python scripts/censored_ttd.py reports/study_atrium reports/study_hallway ... \
        --md reports/study_censoring.md

The reports in ``reports/study_*`` were written before two changes of ``study/report.py``
(session 15): the direction of a verdict is the Wilcoxon test's (its one-sided p below 0.025),
not the mean difference's, and a TTD verdict of "yes" must also hold on every scenario with
the crowd agents that did not arrive counted at the time limit (``censored``; before, a
scenario with one such agent was left out of the test). Each study's ``samples.npz`` holds the
per-scenario, per-agent times to destination (NaN: did not arrive) and per-scenario entropies
of every condition, and its ``config.json`` the time limit, so both rules can be applied to the
committed results without simulating again. Settings fixed before any result was seen: the
comparisons and window of ``study/report.py``, nothing chosen here.

For every study, arrival rule, n and planner: the TTD claim against nSF and (n-1)SF (scenarios
kept and left out, the difference with them at the limit and its p) and the entropy claim, the
verdict the committed report gives and the one the current rules give.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from scn_mujoco.study.report import _verdict
from scn_mujoco.study.stats import entropy_comparison, ttd_comparison
from scn_mujoco.study.summaries import study_script


def _fmt(x: float | None, digits: int = 2) -> str:
    return "-" if x is None else f"{x:+.{digits}f}"


def _p(x: float | None) -> str:
    return "n/a" if x is None else f"{x:.2g}"


def study_rows(folder: Path) -> list[dict]:
    """One row per (arrival, n, planner) of the study in ``folder``."""
    config = json.loads((folder / "config.json").read_text())
    report = json.loads((folder / "report.json").read_text())
    samples = np.load(folder / "samples.npz")
    limit = float(config["max_steps"]) * float(config["dt"])
    rows = []
    for arrival, by_n in report["cells"].items():
        for n, cell in by_n.items():
            def get(key: str, what: str, arrival: str = arrival, n: str = n) -> np.ndarray:
                return samples[f"{arrival}/n{n}/{key}/{what}"]

            for planner in config["planners"]:
                label, key = planner["label"], planner["key"]
                agent, playback = f"agent:{key}", f"playback:{key}"
                t_full = ttd_comparison(get(agent, "ttd"), get("full", "ttd"), limit=limit)
                t_red = ttd_comparison(get(agent, "ttd"), get("reduced", "ttd"), limit=limit)
                ttd_v = _verdict([t_full, t_red, t_full["censored"], t_red["censored"]], "yes",
                                 "faster, but not significantly")
                w_full = entropy_comparison(get(agent, "entropy"), get("full", "entropy"))
                w_red = entropy_comparison(get(playback, "entropy"), get("reduced", "entropy"))
                ent_v = _verdict([w_full["window"], w_red["window"]], "yes",
                                 "lower, but not significantly")
                claims = cell["claims"][label]
                rows.append({
                    "study": folder.name, "arrival": arrival, "n": n, "planner": label,
                    "ttd_before": claims["ttd"]["verdict"], "ttd_now": ttd_v,
                    "full": t_full, "reduced": t_red,
                    "entropy_before": claims["entropy"]["verdict"], "entropy_now": ent_v,
                })
    return rows


def markdown(rows: list[dict], argv: list[str]) -> str:
    lines = [
        "# The committed studies under the report's current verdict rules",
        "",
        f"Produced by `python scripts/censored_ttd.py {' '.join(argv)}` from each study's"
        " `samples.npz` and `config.json` (no simulation; the rules in the script's"
        " docstring). TTD differences [s] of the crowd (agents #2..#n), per scenario, against"
        " nSF and (n-1)SF: on the scenarios in which every crowd agent arrived in both (kept /"
        " left out), and on every scenario with the agents that did not arrive at the time"
        " limit (a lower bound of their time).",
        "",
        "| study | rule | n | planner | vs nSF (kept / left out) | censored vs nSF, p |"
        " vs (n-1)SF (kept / left out) | censored vs (n-1)SF, p | TTD verdict (report -> now) |"
        " entropy verdict (report -> now) |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    changed = 0
    for r in rows:
        f, d = r["full"], r["reduced"]
        cells = []
        for t in (f, d):
            c = t["censored"]
            cells += [f"{_fmt(t['mean_diff'])} ({t['n_pairs']} / {t['dropped_pairs']})",
                      f"{_fmt(c['mean_diff'])}, {_p(c['p_wilcoxon'])}"]
        same = r["ttd_before"] == r["ttd_now"] and r["entropy_before"] == r["entropy_now"]
        changed += not same
        lines.append(f"| {r['study']} | {r['arrival']} | {r['n']} | {r['planner']} | "
                     + " | ".join(cells)
                     + f" | {r['ttd_before']} -> {r['ttd_now']} |"
                     f" {r['entropy_before']} -> {r['entropy_now']} |")
    lines += ["", f"Verdicts that change under the current rules: {changed} of {len(rows)}.", ""]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    return study_script(__doc__, argv, lambda folders, shown: markdown(
        [r for folder in folders for r in study_rows(folder)], shown))


if __name__ == "__main__":
    raise SystemExit(main())

"""The study's report: ``report.json`` (every number), ``report.md`` (tables and claims).

The paper's two claims (section VII-B) are checked per cell (arrival rule, n) and planner under
test P, always with the scenario as the unit and the Wilcoxon signed-rank test of the paired
per-scenario means as the deciding test (p < 0.05):

1. *The crowd agents reach their destinations faster in 1Pv(n-1)SF than in nSF and (n-1)SF*:
   "yes" when, against both, the mean paired difference is negative and the rank test says
   lower at p < 0.05 (its one-sided p below 0.025, the two-sided test's level in that
   direction: the mean and the test can disagree, and the test decides) both on the scenarios
   in which every crowd agent arrived and on every scenario with the agents that did not
   arrive counted at the time limit (``censored``: a planner that keeps agents from arriving
   cannot look faster by their being left out); "no" when the rank test says higher in either
   test, or the mean difference is not negative; else "faster, but not significantly". The
   claim names the scenarios left out and the agents that did not arrive, and the
   straight-line control's difference beside it, with its direction.
2. *Entropy is lower with P in the scene* (the pre-registered window test, mean entropy over
   steps 25-31, like for like): 1Pv(n-1)SF against nSF with the n-agent model, and the playback
   1Pv(n-1)SF-1P against (n-1)SF with the (n-1)-agent model; "yes", "lower, but not
   significantly" and "no" by the same rule.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

from scn_mujoco.training.checkpoint import jsonable

from .config import write_json_atomic
from .experiments import Condition, PlannerSpec
from .stats import ALPHA, CORRECTION, PER_STEP_RANGE, WINDOW

DEFINITIONS = {
    "conditions": "nSF: every agent social force; (n-1)SF: agent #1 removed; 1Pv(n-1)SF: agent"
                  " #1 runs planner P; 1Pv(n-1)SF-1P: the 1Pv(n-1)SF trajectories without agent"
                  " #1 (playback, treated as invisible)",
    "measured_agents": "agents #2..#n (indices 1..n-1 in the n-agent scenes, all agents of the"
                       " (n-1)-agent scenes)",
    "arrival_rule": "leave: arrived robots brake, stop colliding and are ignored by the others;"
                    " stay: arrived robots stay parked at their goals as obstacles (contacts and"
                    " social force), they do not move",
    "ttd": "arrival step x dt [s]; ttd_scenario_mean = mean over agents #2..#n of a scenario"
           " (null when one of them did not arrive)",
    "entropy": "entropy [nats] of P(tau | M_T^i), context-only model of the condition's own"
               " scene size, in F_i; an arrived agent's entropy is 0 from its arrival step to"
               " the end of the time axis (every condition alike); entropy_profile[T] = mean"
               " over scenarios of the per-scenario mean over agents #2..#n",
    "tests": "unit = scenario (per-scenario means of agents #2..#n), paired across conditions"
             " sharing scenarios: p_wilcoxon (scipy.stats.wilcoxon, the deciding test),"
             " p_ttest_rel (scipy.stats.ttest_rel), p_welch (scipy.stats.ttest_ind,"
             " equal_var=False, unpaired); p_wilcoxon_less / p_wilcoxon_greater: its one-sided"
             " p (a below / above b), which gives a verdict its direction; TTD also"
             " p_student_agents (the paper's agent-level Student t-test, agents treated as"
             " independent; for comparison only), dropped_pairs (scenarios left out because an"
             " agent did not arrive) and censored (the same tests over every scenario, agents"
             " that did not arrive counted at the time limit: a lower bound of their time)",
    "effect_size": "mean_diff = mean over paired scenarios of a - b, ci95 = 95 % percentile"
                   " bootstrap interval (9,999 resamples of scenarios), d_z = mean_diff /"
                   " sd(diff)",
    "per_step_correction": f"{CORRECTION} over the steps {PER_STEP_RANGE[0]}..{PER_STEP_RANGE[1]}"
                           " at which the test is defined; significant = corrected Wilcoxon p"
                           f" < {ALPHA}",
    "window_test": f"pre-registered: mean entropy over steps {WINDOW[0]}-{WINDOW[1]} per"
                   " scenario, paired tests as above",
    "window_underway": "secondary: the mean over the window's (agent, step) samples in which"
                       " the agent is still under way (arrived agents left out rather than"
                       " counted as 0; exact from the per-scenario means, since an arrived"
                       " agent's entropy is 0); arrived_share: the share of the window's"
                       " agent-steps at which the agent had arrived, a and b",
}


def _fmt(x: Any, digits: int = 2) -> str:
    if x is None:
        return "-"
    if isinstance(x, float):
        return f"{x:.{digits}f}"
    return str(x)


def _p(x: float | None) -> str:
    if x is None:
        return "n/a"
    return f"{x:.2g}" if x >= 1e-3 else f"{x:.1e}"


def _ci(t: Mapping[str, Any], digits: int = 2) -> str:
    ci = t.get("ci95")
    d = _fmt(t.get("mean_diff"), digits)
    return f"{d} [{_fmt(ci[0], digits)}, {_fmt(ci[1], digits)}]" if ci else d


def _underway(e: Mapping[str, Any]) -> str:
    """The entropy table's under-way cell: difference, p and the arrived shares, or "-"."""
    u, share = e.get("window_underway"), e.get("arrived_share")
    if not u or not share:
        return "-"
    return (f"{_ci(u, 3)}, {_p(u.get('p_wilcoxon'))}, {u['n_pairs']} pairs ({share[0]:.0%} /"
            f" {share[1]:.0%})")


def _below(t: Mapping[str, Any], key: str) -> bool:
    """The rank test's one-sided ``key`` p below ALPHA / 2 (two-sided ALPHA, that direction)."""
    p = t.get(key)
    return p is not None and p < ALPHA / 2


def _verdict(diffs: list[Mapping[str, Any] | None], yes: str, weak: str) -> str:
    if any(t is None or t.get("mean_diff") is None for t in diffs):
        return "undetermined"
    lower = all(t["mean_diff"] < 0 for t in diffs)  # type: ignore[index]
    if not lower or any(_below(t, "p_wilcoxon_greater") for t in diffs):  # type: ignore[arg-type]
        return "no"
    return yes if all(_below(t, "p_wilcoxon_less") for t in diffs) else weak  # type: ignore[arg-type]


def _direction(t: Mapping[str, Any] | None, lower: str, higher: str) -> str:
    """"significantly LOWER", "significantly HIGHER" or "no significant difference" (the rank
    test's one-sided p against ALPHA / 2)."""
    if t is None or t.get("mean_diff") is None:
        return "undetermined"
    if _below(t, "p_wilcoxon_less"):
        return f"significantly {lower}"
    if _below(t, "p_wilcoxon_greater"):
        return f"significantly {higher}"
    return "no significant difference"


def _counts(t: Mapping[str, Any]) -> str:
    """The pairs a TTD test used and left out, and its censored twin's difference."""
    text = f"{t['n_pairs']} scenarios"
    if t.get("dropped_pairs"):
        text += f", {t['dropped_pairs']} left out: an agent did not arrive"
    c = t.get("censored")
    if c and t.get("dropped_pairs"):
        text += (f"; with them at the {c['limit_s']:g} s limit {_fmt(c['mean_diff'])} s, p ="
                 f" {_p(c['p_wilcoxon'])}")
    return text


def cell_claims(cell: Mapping[str, Any], planners: tuple[PlannerSpec, ...]) -> dict[str, Any]:
    """Claims 1 and 2 (module docstring) for every planner of one cell."""
    names, comps = cell["names"], cell["comparisons"]
    straight = next((p for p in planners if p.name == "straight"), None)
    out: dict[str, Any] = {}
    for p in planners:
        a = names[Condition("agent", p).key]
        pb = names[Condition("playback", p).key]
        full, red = names["full"], names["reduced"]
        t_full = comps[f"{a} vs {full}"]["ttd"]
        t_red = comps[f"{a} vs {red}"]["ttd"]
        tested = [t_full, t_red, *(t["censored"] for t in (t_full, t_red) if "censored" in t)]
        ttd_v = _verdict(tested, "yes", "faster, but not significantly")
        text = (f"crowd agents reach their destinations faster in {a} than in {full} and {red}:"
                f" {ttd_v} (per-scenario mean difference {_ci(t_full)} s vs {full}, Wilcoxon p ="
                f" {_p(t_full['p_wilcoxon'])}, {_counts(t_full)}; {_ci(t_red)} s vs {red}, p ="
                f" {_p(t_red['p_wilcoxon'])}, {_counts(t_red)}")
        if straight is not None and p != straight:
            s = names[Condition("agent", straight).key]
            t_s = comps[f"{a} vs {s}"]["ttd"]
            text += (f"; vs the straight-line control {s}:"
                     f" {_direction(t_s, 'faster', 'slower')}, {_ci(t_s)} s, p ="
                     f" {_p(t_s['p_wilcoxon'])}, {_counts(t_s)}")
        not_arrived = {k: cell["experiments"][k]["not_arrived"] for k in (a, full, red)
                       if cell["experiments"].get(k, {}).get("not_arrived")}
        if not_arrived:
            text += "; crowd agents that did not arrive: " + ", ".join(
                f"{v} in {k}" for k, v in not_arrived.items())
        own = cell["experiments"].get(a, {}).get("agent1", {}).get("not_arrived")
        if own:  # (excluded from the tests, which measure the crowd, but not to be hidden)
            text += f"; agent #1 itself did not arrive in {own} scenarios"
        ttd = {"verdict": ttd_v, "text": text + ")"}
        w_full = comps[f"{a} vs {full}"]["entropy"]["window"]
        w_red = comps[f"{pb} vs {red}"]["entropy"]["window"]
        ent_v = _verdict([w_full, w_red], "yes", "lower, but not significantly")
        text = (f"entropy over steps {WINDOW[0]}-{WINDOW[1]} is lower in {a} than in {full}"
                f" (n-agent model) and in {pb} than in {red} ((n-1)-agent model): {ent_v}")
        if w_full and w_red:
            text += (f" (differences {_ci(w_full, 3)} nats, p = {_p(w_full['p_wilcoxon'])};"
                     f" {_ci(w_red, 3)} nats, p = {_p(w_red['p_wilcoxon'])}")
            if straight is not None and p != straight:
                s = names[Condition("agent", straight).key]
                sp = names[Condition("playback", straight).key]
                ws = comps[f"{a} vs {s}"]["entropy"]["window"]
                wsp = comps[f"{pb} vs {sp}"]["entropy"]["window"]
                text += (f"; against the straight-line control:"
                         f" {_direction(ws, 'lower', 'higher')}, {_ci(ws, 3)} nats, p ="
                         f" {_p(ws['p_wilcoxon'])}, playbacks {_direction(wsp, 'lower', 'higher')},"
                         f" {_ci(wsp, 3)}, p = {_p(wsp['p_wilcoxon'])}")
            u_full = comps[f"{a} vs {full}"]["entropy"].get("window_underway")
            u_red = comps[f"{pb} vs {red}"]["entropy"].get("window_underway")
            if u_full and u_red:  # (a secondary measure: the verdict is the window test's)
                text += (f"; over the agents still under way only (arrived agents left out, not"
                         f" counted as 0): {_ci(u_full, 3)} nats, p = {_p(u_full['p_wilcoxon'])};"
                         f" {_ci(u_red, 3)} nats, p = {_p(u_red['p_wilcoxon'])}")
            text += ")"
        out[p.label] = {"ttd": ttd, "entropy": {"verdict": ent_v, "text": text}}
    return out


def build_report(cells: Mapping[str, Mapping[int, Mapping[str, Any]]],
                 config: Mapping[str, Any], planners: tuple[PlannerSpec, ...]) -> dict[str, Any]:
    """report.json's content: ``config``, ``models``, ``cells[arrival][n]`` (``_samples``
    dropped), with each cell's ``claims``."""
    out: dict[str, Any] = {}
    for arrival, by_n in cells.items():
        out[arrival] = {}
        for n, cell in sorted(by_n.items()):
            entry = {k: v for k, v in cell.items() if not k.startswith("_")}
            entry["claims"] = cell_claims(cell, planners)
            out[arrival][str(n)] = entry
    return jsonable({"config": {**config, "definitions": DEFINITIONS},
                     "models": config.get("model_files", {}), "cells": out})


_METRIC_COLUMNS = (
    ("success_rate", "success", 2), ("rr_collision_rate", "r-r coll.", 2),
    ("wall_collision_rate", "wall coll.", 2), ("path_ratio_mean", "path ratio", 3),
    ("spl_mean", "SPL", 3), ("min_distance_mean", "min dist [m]", 2),
    ("time_intimate_mean", "intimate [s]", 2), ("time_personal_mean", "personal [s]", 2),
    ("min_ttc_mean", "min TTC [s]", 2), ("ttc_below_1s", "TTC<1 s", 2),
    ("path_irregularity_mean", "irreg. [rad/m]", 2), ("jerk_mean", "jerk [m²/s⁶]", 1),
)


def _steps(steps: list[int]) -> str:
    """Compact ranges: [3, 4, 5, 9] -> '3-5, 9'."""
    out, start = [], None
    for i, s in enumerate(steps):
        if start is None:
            start = s
        if i + 1 == len(steps) or steps[i + 1] != s + 1:
            out.append(f"{start}" if start == s else f"{start}-{s}")
            start = None
    return ", ".join(out)


def _cell_markdown(arrival: str, n: str, cell: Mapping[str, Any],
                   figures: Mapping[str, str]) -> list[str]:
    exps, comps = cell["experiments"], cell["comparisons"]
    lines = [f"## arrival rule `{arrival}`, n = {n} ({cell['scenarios']} scenarios)", "",
             "### Claims", ""]
    for label, claims in cell["claims"].items():
        lines += [f"- **{label}**: {claims['ttd']['text']}",
                  f"- **{label}**: {claims['entropy']['text']}"]
    lines += ["", "### Time to destination and entropy (agents #2..#n)", "",
              "| experiment | arrived | not arrived | TTD mean [s] | p25 | p75 | entropy"
              f" {WINDOW[0]}-{WINDOW[1]} [nats] | model |", "|---|---|---|---|---|---|---|---|"]
    for name, e in exps.items():
        w = [v for v in e["entropy_window_mean"] if v is not None]
        wm = sum(w) / len(w) if w else None
        lines.append(f"| {name} | {e['arrived']} | {e['not_arrived']} | {_fmt(e['ttd_mean'])} |"
                     f" {_fmt(e['ttd_p25'])} | {_fmt(e['ttd_p75'])} | {_fmt(wm, 3)} |"
                     f" {e['evaluation_model']} |")
    lines += ["", "### TTD tests (per-scenario means, paired)", "",
              "| a vs b | mean diff [s] [95 % CI] | rel. | Wilcoxon p | paired t p | Welch p |"
              " paper's Student p (agents) | pairs |", "|---|---|---|---|---|---|---|---|"]
    for key, c in comps.items():
        t = c.get("ttd")
        if t:
            lines.append(f"| {key} | {_ci(t)} | {_fmt(t['relative_diff'], 3)} |"
                         f" {_p(t['p_wilcoxon'])} | {_p(t['p_ttest_rel'])} | {_p(t['p_welch'])} |"
                         f" {_p(t['p_student_agents'])} | {t['n_pairs']} |")
    lines += ["", f"### Entropy tests (window {WINDOW[0]}-{WINDOW[1]}; per step with"
              " Benjamini-Hochberg correction)", "",
              "| a vs b | kind | window diff [nats] [95 % CI] | Wilcoxon p | paired t p |"
              " Welch p | steps significantly lower (BH) | under way only: diff, Wilcoxon p,"
              " scenarios paired (arrived share a / b) |", "|---|---|---|---|---|---|---|---|"]
    for key, c in comps.items():
        e = c.get("entropy")
        if not e:
            continue
        w = e["window"] or {}
        low = e["significant_lower_steps"]
        lines.append(f"| {key} | {c['kind']} | {_ci(w, 3) if w else '-'} |"
                     f" {_p(w.get('p_wilcoxon'))} | {_p(w.get('p_ttest_rel'))} |"
                     f" {_p(w.get('p_welch'))} | {len(low)}{': ' + _steps(low) if low else ''}"
                     f" (different: {len(e['significant_steps'])}) | {_underway(e)} |")
    lines += ["", "### Social-navigation metrics (mean over agents #2..#n and scenarios)", "",
              "| experiment | " + " | ".join(c[1] for c in _METRIC_COLUMNS) + " |",
              "|---|" + "---|" * len(_METRIC_COLUMNS)]
    for name, e in exps.items():
        m = e["metrics"]
        lines.append(f"| {name} | " + " | ".join(_fmt(m[k], d) for k, _, d in _METRIC_COLUMNS)
                     + " |")
    agent1 = [(name, e["agent1"]) for name, e in exps.items() if "agent1" in e]
    if agent1:
        lines += ["", "Agent #1 itself (excluded above): " + "; ".join(
            f"{name} ({a['policy']}): TTD {_fmt(a['ttd_mean'])} s, arrived {a['arrived']},"
            f" not arrived {a['not_arrived']}, robot-robot collision rate"
            f" {_fmt(a['metrics']['rr_collision_rate'])}, robot-wall"
            f" {_fmt(a['metrics']['wall_collision_rate'])}" for name, a in agent1) + "."]
    for key in (f"fig10_n{n}_{arrival}", f"lambda_n{n}_{arrival}"):
        if key in figures:
            lines += ["", f"![{key}]({figures[key]})"]
    return lines + [""]


def _crowd_robot(cfg: Mapping[str, Any]) -> str:
    """", crowd robot X" when the crowd's robot is not agent #1's (studies before it: none)."""
    other = cfg.get("crowd_robot", cfg["robot"])
    return "" if other == cfg["robot"] else f" (agent #1), crowd robot {other}"


def render_markdown(report: Mapping[str, Any], figures: Mapping[str, str]) -> str:
    """report.md: models, definitions, and per cell the claims, tables and figures."""
    cfg = report["config"]
    planners = ", ".join(p["label"] for p in cfg["planners"])
    control = any(p["name"] == "straight" for p in cfg["planners"])
    lines = [
        "# Evaluation study (paper section VII)"
        + (" with a straight-line control" if control else ""),
        "",
        f"Arena **{cfg['arena']}**, agents {cfg['agents']}, {cfg['scenarios']} scenarios each,"
        f" seed {cfg['seed']}, time limit {cfg['max_steps']} steps of {cfg['dt']} s, robot"
        f" {cfg['robot']}{_crowd_robot(cfg)}, crowd `{cfg['crowd']}`, scenario variation"
        f" `{cfg.get('variation', 'none')}`, planners under test: {planners}; arrival"
        f" rules: {', '.join(cfg['arrivals'])}.",
        "",
        "Models used:",
        "",
    ]
    lines += [f"- `{k}`: `{v['file']}`, sha256 `{v['sha256']}`"
              for k, v in report["models"].items()]
    if report.get("notes"):  # (what evaluate printed about the robots, kept)
        lines += ["", "Notes:", ""]
        lines += [f"- {note}" for note in report["notes"]]
    lines += ["", "Definitions:", ""]
    lines += [f"- {k}: {v}" for k, v in cfg["definitions"].items()]
    lines += [""]
    for arrival, by_n in report["cells"].items():
        if f"fig9_{arrival}" in figures:
            lines += [f"![time to destination, {arrival}]({figures[f'fig9_{arrival}']})", ""]
        for n, cell in by_n.items():
            lines += _cell_markdown(arrival, n, cell, figures)
    return "\n".join(lines)


def write_report(out: Path, report: Mapping[str, Any], figures: Mapping[str, str]) -> None:
    """Write report.json and report.md atomically."""
    write_json_atomic(out / "report.json", report)
    md = out / "report.md"
    tmp = out / ".report.md.tmp"
    tmp.write_text(render_markdown(report, figures))
    tmp.replace(md)

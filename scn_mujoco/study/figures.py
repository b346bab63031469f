"""Figures of the study (matplotlib, Agg backend): Figs. 9 and 10 analogues and the lambda sweep.

* ``fig9_ttd_{arrival}.png``: mean TTD of agents #2..#n per experiment (nSF, (n-1)SF and
  1Pv(n-1)SF for every planner P, the straight-line control included), grouped by n, with error
  bars from the 25th to the 75th percentile over the arrived agents (as in the paper).
* ``fig10_entropy_n{n}_{arrival}.png``: entropy profiles over control steps T in three panels:
  like for like with the n-agent model (nSF and every 1Pv(n-1)SF), like for like with the
  (n-1)-agent model ((n-1)SF and every playback), and the paper's mixed comparison (1SCNv(n-1)SF
  against (n-1)SF, two different models), labelled as such. Markers where the
  Benjamini-Hochberg-corrected Wilcoxon test finds the experiment significantly lower than the
  panel's reference; the shaded band is the paper's window, steps 25-31.
* ``fig_lambda_n{n}_{arrival}.png`` (with two or more SCN lambdas): the crowd agents' mean TTD
  (95 % bootstrap interval of the per-scenario means) and the playback's mean entropy over
  steps 25-31 against lambda, with nSF, (n-1)SF and the straight-line control as reference
  lines.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from .experiments import Condition, PlannerSpec
from .stats import WINDOW, bootstrap_ci

REF_COLOURS = {"full": "#1f77b4", "reduced": "#2ca02c", "straight": "#7f7f7f"}
_PALETTE = ("#d62728", "#ff7f0e", "#9467bd", "#8c564b", "#e377c2", "#bcbd22", "#17becf",
            "#aec7e8", "#ffbb78")


def planner_colours(planners: tuple[PlannerSpec, ...]) -> dict[str, str]:
    """Planner key -> colour (the straight-line control grey, the others from a palette)."""
    out, k = {}, 0
    for p in planners:
        if p.name == "straight":
            out[p.key] = REF_COLOURS["straight"]
        else:
            out[p.key] = _PALETTE[k % len(_PALETTE)]
            k += 1
    return out


def _plt() -> Any:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _save(fig: Any, path: Path) -> None:
    tmp = path.with_name(f".{path.stem}.tmp.png")
    fig.savefig(tmp, dpi=120)
    tmp.replace(path)


def _colour(cond: Condition, colours: Mapping[str, str]) -> str:
    if cond.planner is None:
        return REF_COLOURS[cond.role]
    return colours[cond.planner.key]


def fig9(cells: Mapping[int, Mapping[str, Any]], planners: tuple[PlannerSpec, ...],
         title: str, path: Path) -> None:
    """Bars of mean TTD with 25/75-percentile error bars, per n (agents #2..#n)."""
    plt = _plt()
    conds = [Condition("full"), Condition("reduced")] + [Condition("agent", p) for p in planners]
    colours = planner_colours(planners)
    fig, ax = plt.subplots(figsize=(2.2 + 0.55 * len(conds) * len(cells), 3.8))
    width = 0.8 / len(conds)
    ticks, labels = [], []
    for g, (_n, cell) in enumerate(sorted(cells.items())):
        for r, cond in enumerate(conds):
            name = cell["names"][cond.key]
            e = cell["experiments"][name]
            x = g + (r - (len(conds) - 1) / 2) * width
            ticks.append(x)
            labels.append(name)
            if e["ttd_mean"] is None:
                continue
            lo = max(e["ttd_mean"] - e["ttd_p25"], 0.0)
            hi = max(e["ttd_p75"] - e["ttd_mean"], 0.0)
            ax.bar(x, e["ttd_mean"], width * 0.9, color=_colour(cond, colours))
            ax.errorbar(x, e["ttd_mean"], yerr=[[lo], [hi]], color="black", capsize=3, lw=1)
            if e["not_arrived"]:
                ax.annotate(f"{e['not_arrived']} n/a", (x, e["ttd_p75"]), ha="center",
                            va="bottom", fontsize=6, xytext=(0, 2), textcoords="offset points")
    from matplotlib.transforms import blended_transform_factory

    top = blended_transform_factory(ax.transData, ax.transAxes)
    for g, n in enumerate(sorted(cells)):
        ax.text(g, 0.97, f"n = {n}", transform=top, ha="center", va="top", fontsize=8)
    ax.set_ylim(top=ax.get_ylim()[1] * 1.12)
    ax.set_xticks(ticks, labels, rotation=35, ha="right", fontsize=7)
    ax.set_ylabel("time to destination [s]")
    ax.set_title(title, fontsize=9)
    fig.tight_layout()
    _save(fig, path)
    plt.close(fig)


def _profile(cell: Mapping[str, Any], cond: Condition) -> np.ndarray:
    e = cell["experiments"][cell["names"][cond.key]]
    return np.array([np.nan if v is None else v for v in e["entropy_profile"]], float)


def _panel(ax: Any, cell: Mapping[str, Any], ref: Condition, others: list[Condition],
           colours: Mapping[str, str], t_end: int, title: str) -> None:
    names, comps = cell["names"], cell["comparisons"]
    ax.axvspan(WINDOW[0], WINDOW[1], color="0.9", zorder=0)
    prof = _profile(cell, ref)[: t_end + 1]
    ax.plot(np.arange(prof.size), prof, color=_colour(ref, colours), lw=1.8, label=names[ref.key])
    for cond in others:
        prof = _profile(cell, cond)[: t_end + 1]
        ax.plot(np.arange(prof.size), prof, color=_colour(cond, colours), lw=1.3,
                label=names[cond.key])
        comp = comps.get(f"{names[cond.key]} vs {names[ref.key]}")
        if comp and "entropy" in comp:
            steps = [T for T in comp["entropy"]["significant_lower_steps"] if T <= t_end]
            if steps:
                ax.scatter(steps, prof[steps], s=12, color=_colour(cond, colours),
                           edgecolors="black", linewidths=0.5, zorder=3)
    ax.set_title(title, fontsize=8)
    ax.set_xlabel("time step T (dt = 0.2 s)")
    ax.legend(fontsize=6, loc="upper right")


def fig10(cell: Mapping[str, Any], planners: tuple[PlannerSpec, ...], n: int, path: Path,
          t_end: int = 60) -> None:
    """Like-for-like entropy panels and the paper's mixed comparison (module docstring)."""
    plt = _plt()
    colours = planner_colours(planners)
    fig, axes = plt.subplots(1, 3, figsize=(13.0, 3.8), sharey=True)
    _panel(axes[0], cell, Condition("full"), [Condition("agent", p) for p in planners],
           colours, t_end, f"like for like: {n}-agent model")
    _panel(axes[1], cell, Condition("reduced"), [Condition("playback", p) for p in planners],
           colours, t_end, f"like for like: {n - 1}-agent model (playbacks)")
    scn = [Condition("agent", p) for p in planners if p.is_scn][:1]
    _panel(axes[2], cell, Condition("reduced"), scn, colours, t_end,
           f"paper's mixed comparison ({n}- vs {n - 1}-agent model)")
    axes[0].set_ylabel(r"entropy of $P(\tau \mid M_T^i)$ [nats]")
    fig.suptitle(f"Entropy profiles, agents #2..#{n}, arrival rule {cell['arrival']}; markers:"
                 " significantly lower (Wilcoxon, BH-corrected); band: steps 25-31", fontsize=8)
    fig.tight_layout()
    _save(fig, path)
    plt.close(fig)


def _mean_ci(values: list[Any]) -> tuple[float, float, float]:
    x = np.array([v for v in values if v is not None], dtype=float)
    if not x.size:
        return np.nan, np.nan, np.nan
    ci = bootstrap_ci(x - x.mean())
    lo, hi = (ci if ci else [0.0, 0.0])
    return float(x.mean()), float(x.mean() + lo), float(x.mean() + hi)


def fig_lambda(cell: Mapping[str, Any], planners: tuple[PlannerSpec, ...], n: int,
               path: Path) -> None:
    """TTD and playback entropy (steps 25-31) against the SCN planner's lambda."""
    plt = _plt()
    names, exps = cell["names"], cell["experiments"]
    scn = sorted((p for p in planners if p.is_scn and p.efficiency == "metres"),
                 key=lambda p: float(p.lam if p.lam is not None else 0.6))
    lams = [float(p.lam if p.lam is not None else 0.6) for p in scn]
    fig, axes = plt.subplots(1, 2, figsize=(9.0, 3.6))
    panels = (("ttd_scenario_mean", "agent", "TTD of agents #2..#n [s]",
               (("full", "full"), ("reduced", "reduced"), ("straight", "agent"))),
              ("entropy_window_mean", "playback", f"playback entropy, steps {WINDOW[0]}-"
               f"{WINDOW[1]} [nats] ({n - 1}-agent model)",
               (("reduced", "reduced"), ("straight", "playback"))))
    straight = next((p for p in planners if p.name == "straight"), None)
    for ax, (field, role, ylabel, refs) in zip(axes, panels, strict=True):
        stats = [_mean_ci(exps[names[Condition(role, p).key]][field]) for p in scn]
        mean = np.array([s[0] for s in stats])
        ax.errorbar(lams, mean, yerr=[mean - [s[1] for s in stats], [s[2] for s in stats] - mean],
                    color=_PALETTE[0], marker="o", capsize=3, label=f"SCN agent #1 ({role})")
        for ref, ref_role in refs:
            if ref == "straight":
                if straight is None:
                    continue
                cond = Condition(ref_role, straight)
            else:
                cond = Condition(ref)
            m = _mean_ci(exps[names[cond.key]][field])[0]
            ax.axhline(m, color=REF_COLOURS[ref], ls="--", lw=1.2, label=names[cond.key])
        ax.set_xlabel(r"$\lambda$ (C = $\lambda$ E + (1 - $\lambda$) H, E in m)")
        ax.set_ylabel(ylabel, fontsize=8)
        ax.legend(fontsize=6)
    fig.suptitle(f"Lambda sweep, n = {n}, arrival rule {cell['arrival']} (95 % bootstrap"
                 " intervals over scenarios)", fontsize=8)
    fig.tight_layout()
    _save(fig, path)
    plt.close(fig)


def write_figures(cells: Mapping[str, Mapping[int, Mapping[str, Any]]],
                  planners: tuple[PlannerSpec, ...], arena: str, out: Path) -> dict[str, str]:
    """Write every figure; returns key -> file name."""
    files: dict[str, str] = {}
    n_scn = sum(1 for p in planners if p.is_scn and p.efficiency == "metres")
    for arrival, by_n in cells.items():
        files[f"fig9_{arrival}"] = f"fig9_ttd_{arrival}.png"
        fig9(by_n, planners, f"Time to destination, agents #2..#n ({arena}, arrival rule"
             f" {arrival})", out / files[f"fig9_{arrival}"])
        for n, cell in by_n.items():
            key = f"fig10_n{n}_{arrival}"
            files[key] = f"fig10_entropy_n{n}_{arrival}.png"
            fig10(cell, planners, int(n), out / files[key])
            if n_scn >= 2:
                key = f"lambda_n{n}_{arrival}"
                files[key] = f"fig_lambda_n{n}_{arrival}.png"
                fig_lambda(cell, planners, int(n), out / files[key])
    return files

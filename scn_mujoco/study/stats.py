"""Statistics of the study, with the scenario as the unit.

Every comparison is between two conditions run on the same S scenarios (rows aligned by
scenario index). The samples are per-scenario means over the measured agents #2..#n:

* **TTD**: the mean time to destination of agents #2..#n of a scenario [s]; a scenario in
  which one of them did not arrive has no mean (NaN) and is left out of the tests that need it
  (the non-arrivals are counted).
* **Entropy**: the mean over agents #2..#n of the entropy at control step T [nats] (with the
  arrival rule of :mod:`scn_mujoco.study.entropy`: 0 from an agent's arrival on, so every
  scenario has a value at every step from T_p - 1 on).

Tests (``scipy.stats``), for per-scenario samples a and b:

* ``p_wilcoxon``: Wilcoxon signed-rank test of the paired differences (``wilcoxon(a, b)``,
  zero differences dropped; the **primary** test of every claim);
* ``p_ttest_rel``: paired t-test (``ttest_rel(a, b)``);
* ``p_welch``: Welch's unequal-variance t-test on the two sets of per-scenario means
  (``ttest_ind(a, b, equal_var=False)``), which ignores the pairing;
* the paper's test for TTD, kept for comparison only: Student's t-test on the agent-level TTDs
  (``ttest_ind``, the agents of a scenario treated as independent), ``p_student_agents``.

Effect sizes: the mean paired difference a - b with a 95 % percentile bootstrap confidence
interval (9,999 resamples of the scenarios, fixed generator seed :data:`BOOTSTRAP_SEED`), and
Cohen's d_z (mean difference over its standard deviation).

Per-step entropy tests run at every step of :data:`PER_STEP_RANGE` (inclusive; cut at the time
axis' end); the p-values of each test are corrected for multiple comparisons with the
**Benjamini-Hochberg** procedure (``scipy.stats.false_discovery_control(p, method="bh")``) over
the steps at which that test is defined (a step where all differences are zero has none). A
step is significant when the BH-corrected Wilcoxon p is below :data:`ALPHA`. The pre-registered
test is one test of the mean entropy over the paper's window :data:`WINDOW` = steps 25-31.
"""

from __future__ import annotations

import warnings
from typing import Any

import numpy as np
from scipy import stats as sps

ALPHA = 0.05
#: Steps T (inclusive) of the per-step entropy tests.
PER_STEP_RANGE = (3, 60)
#: The paper's window of the entropy claim (steps, inclusive).
WINDOW = (25, 31)
BOOTSTRAP_SEED = 20170924
BOOTSTRAP_RESAMPLES = 9999
CORRECTION = "Benjamini-Hochberg (scipy.stats.false_discovery_control, method='bh')"


def _finite(x: float) -> float | None:
    x = float(x)
    return x if np.isfinite(x) else None


def _quiet(fn: Any, *args: Any, **kwargs: Any) -> Any:
    with warnings.catch_warnings(), np.errstate(all="ignore"):
        warnings.simplefilter("ignore")
        return fn(*args, **kwargs)


def ttd_summary(ttd: np.ndarray) -> dict[str, Any]:
    """Summary of agent-level TTDs [s] of shape (S, A) (NaN = did not arrive).

    Returns:
        ``ttd_mean``, ``ttd_p25``, ``ttd_p75``, ``ttd_median``, ``ttd_std`` [s] over the arrived
        agents (None when none arrived), ``arrived``, ``not_arrived`` (counts of agents).
    """
    t = np.asarray(ttd, dtype=float).ravel()
    ok = t[np.isfinite(t)]
    out: dict[str, Any] = {"arrived": int(ok.size), "not_arrived": int(t.size - ok.size)}
    if ok.size:
        out.update(
            ttd_mean=float(ok.mean()),
            ttd_p25=float(np.percentile(ok, 25)),
            ttd_p75=float(np.percentile(ok, 75)),
            ttd_median=float(np.median(ok)),
            ttd_std=float(ok.std(ddof=1)) if ok.size > 1 else None,
        )
    else:
        out.update(ttd_mean=None, ttd_p25=None, ttd_p75=None, ttd_median=None, ttd_std=None)
    return out


def scenario_means(per_agent: np.ndarray) -> np.ndarray:
    """Per-scenario mean over agents, (S, A) -> (S,); NaN where any agent's value is NaN."""
    x = np.asarray(per_agent, dtype=float)
    return x.mean(axis=1)


def bootstrap_ci(diff: np.ndarray) -> list[float] | None:
    """95 % percentile bootstrap interval of the mean of ``diff`` (None for < 2 values)."""
    d = np.asarray(diff, dtype=float)
    if d.size < 2:
        return None
    if np.all(d == d[0]):
        return [float(d[0]), float(d[0])]
    res = _quiet(sps.bootstrap, (d,), np.mean, n_resamples=BOOTSTRAP_RESAMPLES,
                 confidence_level=0.95, method="percentile",
                 rng=np.random.default_rng(BOOTSTRAP_SEED))
    lo, hi = res.confidence_interval
    return [float(lo), float(hi)]


def _wilcoxon(a: np.ndarray, b: np.ndarray) -> float | None:
    if a.size < 1 or not np.any(a != b):
        return None
    try:
        return _finite(_quiet(sps.wilcoxon, a, b).pvalue)
    except ValueError:
        return None


def _wilcoxon_sided(a: np.ndarray, b: np.ndarray, alternative: str) -> float | None:
    """One-sided Wilcoxon signed-rank p of a - b (``less``: a below b), None where undefined."""
    if a.size < 1 or not np.any(a != b):
        return None
    try:
        return _finite(_quiet(sps.wilcoxon, a, b, alternative=alternative).pvalue)
    except ValueError:
        return None


def paired_tests(a: np.ndarray, b: np.ndarray, *, effect: bool = True, sided: bool = True
                 ) -> dict[str, Any]:
    """Tests of per-scenario samples a against b (rows aligned, NaN = no sample).

    Args:
        a, b: (S,) per-scenario means of the two conditions.
        effect: also compute the bootstrap interval (slower).
        sided: also the one-sided rank tests (None without; the per-step tests need none).

    Returns:
        ``n_pairs`` (scenarios with both), ``mean_a``, ``mean_b`` (over the pairs),
        ``mean_diff`` (a - b), ``ci95`` ([low, high] of the mean difference), ``d_z``,
        ``p_wilcoxon`` (two-sided), ``p_wilcoxon_less`` and ``p_wilcoxon_greater`` (one-sided:
        a below, above b; the direction of a verdict is the rank test's, not the mean's),
        ``p_ttest_rel``, ``t_rel``, ``n_a``, ``n_b`` (scenarios with a sample on each side),
        ``p_welch``, ``t_welch``; None where undefined.
    """
    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float)
    both = np.isfinite(a) & np.isfinite(b)
    xa, xb = a[both], b[both]
    d = xa - xb
    out: dict[str, Any] = {
        "n_pairs": int(both.sum()),
        "mean_a": _finite(xa.mean()) if xa.size else None,
        "mean_b": _finite(xb.mean()) if xb.size else None,
        "mean_diff": _finite(d.mean()) if d.size else None,
        "ci95": bootstrap_ci(d) if effect else None,
        "d_z": None, "p_wilcoxon": _wilcoxon(xa, xb),
        "p_wilcoxon_less": _wilcoxon_sided(xa, xb, "less") if sided else None,
        "p_wilcoxon_greater": _wilcoxon_sided(xa, xb, "greater") if sided else None,
        "p_ttest_rel": None, "t_rel": None,
    }
    if d.size >= 2 and d.std(ddof=1) > 0:
        out["d_z"] = float(d.mean() / d.std(ddof=1))
        res = _quiet(sps.ttest_rel, xa, xb)
        out["p_ttest_rel"], out["t_rel"] = _finite(res.pvalue), _finite(res.statistic)
    ua, ub = a[np.isfinite(a)], b[np.isfinite(b)]
    out.update(n_a=int(ua.size), n_b=int(ub.size), p_welch=None, t_welch=None)
    if ua.size >= 2 and ub.size >= 2 and (ua.std() > 0 or ub.std() > 0):
        res = _quiet(sps.ttest_ind, ua, ub, equal_var=False)
        out["p_welch"], out["t_welch"] = _finite(res.pvalue), _finite(res.statistic)
    return out


def ttd_comparison(ttd_a: np.ndarray, ttd_b: np.ndarray, limit: float | None = None
                   ) -> dict[str, Any]:
    """TTD of condition a against b: scenario-level tests plus the paper's agent-level test.

    Args:
        ttd_a, ttd_b: (S, A) agent TTDs [s] of the same scenarios, NaN = did not arrive.
        limit: the time limit [s]; given, the comparison is also made with every agent that
            did not arrive counted as arriving at the limit (``censored``).

    Returns:
        :func:`paired_tests` of the per-scenario means (scenarios in which every agent
        arrived on both sides), plus ``dropped_pairs`` (scenarios left out because an agent
        did not arrive on one side), ``relative_diff`` (mean_diff / mean_b),
        ``p_student_agents`` and ``t_student_agents`` (Student's t on all arrived agents, the
        paper's test), ``agents_a``, ``agents_b`` (arrived agents) and, with ``limit``,
        ``censored``: :func:`paired_tests` (no interval) over every scenario with the agents
        that did not arrive at ``limit``, a lower bound of their time (a condition that keeps
        agents from arriving can only look faster by leaving them out, and this test does not
        leave them out), with ``limit_s``.
    """
    a = np.asarray(ttd_a, dtype=float)
    b = np.asarray(ttd_b, dtype=float)
    out = paired_tests(scenario_means(a), scenario_means(b))
    out["dropped_pairs"] = int(a.shape[0] - out["n_pairs"])
    if limit is not None:
        out["censored"] = {"limit_s": float(limit),
                           **paired_tests(scenario_means(np.where(np.isfinite(a), a, limit)),
                                          scenario_means(np.where(np.isfinite(b), b, limit)),
                                          effect=False)}
    mb, md = out["mean_b"], out["mean_diff"]
    out["relative_diff"] = md / mb if md is not None and mb else None
    xa, xb = a[np.isfinite(a)], b[np.isfinite(b)]
    out.update(agents_a=int(xa.size), agents_b=int(xb.size), p_student_agents=None,
               t_student_agents=None)
    if xa.size >= 2 and xb.size >= 2:
        res = _quiet(sps.ttest_ind, xa, xb)
        out["p_student_agents"] = _finite(res.pvalue)
        out["t_student_agents"] = _finite(res.statistic)
    return out


def bh(pvalues: list[float | None]) -> list[float | None]:
    """Benjamini-Hochberg adjusted p-values over the defined entries (None stays None)."""
    idx = [i for i, p in enumerate(pvalues) if p is not None]
    out: list[float | None] = [None] * len(pvalues)
    if idx:
        adj = sps.false_discovery_control(np.array([pvalues[i] for i in idx]), method="bh")
        for i, q in zip(idx, adj, strict=True):
            out[i] = float(q)
    return out


def window_mean(per_scenario: np.ndarray, window: tuple[int, int] = WINDOW) -> np.ndarray:
    """Mean over steps ``window`` (inclusive) of (S, t_max) per-scenario entropies -> (S,)."""
    lo, hi = window
    x = np.asarray(per_scenario, dtype=float)
    if x.shape[1] <= hi:
        return np.full(x.shape[0], np.nan)
    return x[:, lo: hi + 1].mean(axis=1)


def underway(ttd: np.ndarray, dt: float, window: tuple[int, int] = WINDOW) -> np.ndarray:
    """Which agents are under way at each step of ``window``: (S, A, W) bool.

    Args:
        ttd: (S, A) times to destination [s] (arrival step x ``dt``; NaN: did not arrive).
        dt: the control step [s].
    """
    t = np.asarray(ttd, dtype=float)
    arrival = np.where(np.isfinite(t), np.rint(t / dt), np.inf)  # (its entropy is 0 from here)
    steps = np.arange(window[0], window[1] + 1)
    return arrival[:, :, None] > steps[None, None, :]


def underway_window_mean(per_scenario: np.ndarray, ttd: np.ndarray, dt: float,
                         window: tuple[int, int] = WINDOW) -> np.ndarray:
    """Mean entropy over the (agent, step) samples of ``window`` in which the agent is still
    under way, per scenario, (S,) [nats]; NaN where every agent had arrived.

    An arrived agent's entropy is exactly 0 (:mod:`scn_mujoco.study.entropy`), so the sum over
    the agents under way at step T is A times the per-scenario mean over all A agents: the
    under-way mean follows from the per-scenario means and the arrival steps alone.

    Args:
        per_scenario: (S, t_max) per-scenario mean entropies over the A measured agents.
        ttd: (S, A) their times to destination [s] (NaN: did not arrive).
        dt: the control step [s].
    """
    x = np.asarray(per_scenario, dtype=float)
    lo, hi = window
    if x.shape[1] <= hi:
        return np.full(x.shape[0], np.nan)
    count = underway(ttd, dt, window).sum(axis=(1, 2))
    total = np.asarray(ttd).shape[1] * x[:, lo: hi + 1].sum(axis=1)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(count > 0, total / np.maximum(count, 1), np.nan)


def entropy_comparison(ent_a: np.ndarray, ent_b: np.ndarray, ttd: tuple[np.ndarray, np.ndarray]
                       | None = None, dt: float | None = None) -> dict[str, Any]:
    """Per-step and window tests of per-scenario entropies of condition a against b.

    Args:
        ent_a, ent_b: (S, t_max) per-scenario mean entropies [nats] (NaN = no sample).
        ttd: optional (S, A) times to destination [s] of a's and b's measured agents, with
            ``dt``: adds ``window_underway``, the window test on the agents still under way
            (:func:`underway_window_mean`), and ``arrived_share`` (of the window's agent-steps
            at which the agent had arrived, a and b).
        dt: the control step [s] (with ``ttd``).

    Returns:
        ``steps`` (tested steps), per step ``mean_a``, ``mean_b``, ``p_wilcoxon``,
        ``p_ttest_rel``, ``p_welch`` (raw) and ``p_wilcoxon_bh``, ``p_ttest_rel_bh``,
        ``p_welch_bh`` (corrected, see the module docstring); ``significant_steps`` (BH-corrected
        Wilcoxon p < alpha), ``significant_lower_steps`` (of those, a below b),
        ``window`` (:func:`paired_tests` of the mean over :data:`WINDOW`, or None when the time
        axis is shorter), ``correction``, ``alpha``; with ``ttd``, ``window_underway`` and
        ``arrived_share`` (None when the time axis is shorter).
    """
    a = np.asarray(ent_a, dtype=float)
    b = np.asarray(ent_b, dtype=float)
    t_len = min(a.shape[1], b.shape[1])
    steps = list(range(PER_STEP_RANGE[0], min(PER_STEP_RANGE[1], t_len - 1) + 1))
    per: dict[str, list[Any]] = {k: [] for k in ("mean_a", "mean_b", "p_wilcoxon",
                                                  "p_ttest_rel", "p_welch")}
    for T in steps:
        r = paired_tests(a[:, T], b[:, T], effect=False, sided=False)
        for k in per:
            per[k].append(r[k])
    for k in ("p_wilcoxon", "p_ttest_rel", "p_welch"):
        per[f"{k}_bh"] = bh(per[k])
    sig = [T for T, q in zip(steps, per["p_wilcoxon_bh"], strict=True)
           if q is not None and q < ALPHA]
    lower = [T for T in sig
             if per["mean_a"][steps.index(T)] < per["mean_b"][steps.index(T)]]
    window = None
    if t_len > WINDOW[1]:
        window = {"steps": list(WINDOW), **paired_tests(window_mean(a), window_mean(b))}
    out = {"steps": steps, **per, "significant_steps": sig, "significant_lower_steps": lower,
           "window": window, "correction": CORRECTION, "alpha": ALPHA}
    if ttd is not None:
        if dt is None:
            raise ValueError("entropy_comparison: ttd needs dt")
        out["window_underway"] = out["arrived_share"] = None
        if t_len > WINDOW[1]:
            out["window_underway"] = {"steps": list(WINDOW), **paired_tests(
                underway_window_mean(a, ttd[0], dt), underway_window_mean(b, ttd[1], dt))}
            out["arrived_share"] = [float(1.0 - underway(t, dt).mean()) for t in ttd]
    return out


def _nanmean(x: np.ndarray) -> float | None:
    x = np.asarray(x, dtype=float)
    x = x[np.isfinite(x)]
    return float(x.mean()) if x.size else None


#: Per-agent metrics averaged over agents and scenarios in :func:`aggregate_metrics`.
MEAN_METRICS = ("path_length", "path_ratio", "spl", "path_irregularity", "min_distance",
                "time_intimate", "time_personal", "min_ttc", "jerk")


def aggregate_metrics(per_agent: dict[str, np.ndarray]) -> dict[str, Any]:
    """Social-navigation metrics over the measured agents of every scenario.

    Args:
        per_agent: ``metrics.agent_metrics`` keys -> (S, A) arrays (agents #2..#n).

    Returns:
        ``agents``, ``success_rate``, ``timeouts`` (agents that never arrived),
        ``rr_contact_steps_mean`` / ``wall_contact_steps_mean`` (per agent),
        ``rr_collision_rate`` / ``wall_collision_rate`` (fraction of agents with any contact),
        ``min_distance_min`` [m], ``min_ttc_min`` [s], ``ttc_below_1s`` (fraction of agents
        whose minimum time-to-collision fell below 1 s), and ``{key}_mean`` for every key of
        :data:`MEAN_METRICS` (over the agents where it is defined).
    """
    arrived = np.asarray(per_agent["arrived"], dtype=bool)
    rr = np.asarray(per_agent["rr_contact_steps"], dtype=float)
    wall = np.asarray(per_agent["wall_contact_steps"], dtype=float)
    md = np.asarray(per_agent["min_distance"], dtype=float)
    md = md[np.isfinite(md)]
    ttc = np.asarray(per_agent["min_ttc"], dtype=float)
    out: dict[str, Any] = {
        "agents": int(arrived.size),
        "success_rate": float(arrived.mean()) if arrived.size else None,
        "timeouts": int((~arrived).sum()),
        "rr_contact_steps_mean": _nanmean(rr),
        "rr_collision_rate": float((rr > 0).mean()) if rr.size else None,
        "wall_contact_steps_mean": _nanmean(wall),
        "wall_collision_rate": float((wall > 0).mean()) if wall.size else None,
        "min_distance_min": float(md.min()) if md.size else None,
        "min_ttc_min": _finite(np.nanmin(ttc)) if np.isfinite(ttc).any() else None,
        "ttc_below_1s": float((np.nan_to_num(ttc, nan=np.inf) < 1.0).mean())
        if ttc.size else None,
    }
    for key in MEAN_METRICS:
        out[f"{key}_mean"] = _nanmean(per_agent[key])
    return out

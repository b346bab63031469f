"""The evaluation study (``scn-mujoco evaluate``) end to end on tiny random checkpoints.

The main fixture is a 3-scenario study (n = 3, SCN and the straight-line control); its report is
checked against a recomputation with scipy from the saved trajectories.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch
from scipy import stats as sps

from scn_mujoco.cli import main
from scn_mujoco.study import (
    PlannerSpec,
    experiment_names,
    load_result,
    measured_agents,
    parse_planners,
    scenario_seed,
)
from scn_mujoco.study.entropy import contexts, entropy_samples, profile
from scn_mujoco.study.experiments import Condition, conditions
from scn_mujoco.training.checkpoint import save_checkpoint
from scn_mujoco.training.model import ModelConfig, TopologyPredictor
from scn_mujoco.trajectory import Trajectory

N = 3
SCENARIOS = 3
MAX_STEPS = 60
PLANNERS = parse_planners("scn,straight")


def _cli(argv: list[str], capsys: pytest.CaptureFixture[str]) -> tuple[int, str, str]:
    """Run the CLI; (exit code, stdout, stderr), argparse's SystemExit included."""
    try:
        code = main(argv)
    except SystemExit as exc:
        code = int(exc.code or 0)
    captured = capsys.readouterr()
    return code, captured.out, captured.err


def _save_models(folder: Path, sizes: tuple[int, ...], action: bool = True) -> Path:
    torch.manual_seed(0)
    for n in sizes:
        for with_action in ((True, False) if action else (False,)):
            model = TopologyPredictor(ModelConfig(n=n, with_action=with_action, hidden=8))
            kind = "action" if with_action else "context"
            save_checkpoint(folder / f"scn_n{n}_{kind}.safetensors", model)
    return folder


@pytest.fixture(scope="module")
def checkpoints(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return _save_models(tmp_path_factory.mktemp("models"), (N - 1, N))


def _args(out: Path, checkpoints: Path, *extra: str) -> list[str]:
    return ["evaluate", "--agents", str(N), "--scenarios", str(SCENARIOS), "--seed", "7",
            "--max-steps", str(MAX_STEPS), "--checkpoint-dir", str(checkpoints), "--workers", "1",
            "--planner", "scn,straight", "--quiet", "--out", str(out), *extra]


@pytest.fixture(scope="module")
def study(tmp_path_factory: pytest.TempPathFactory, checkpoints: Path) -> Path:
    out = tmp_path_factory.mktemp("study") / "run"
    assert main(_args(out, checkpoints)) == 0
    return out


def _runs(study: Path) -> list[Path]:
    return [study / "runs" / "leave" / f"n{N}" / f"scenario_{s:03d}.npz"
            for s in range(SCENARIOS)]


def _trajectories(path: Path) -> dict[str, Trajectory]:
    """Every condition of a result file, read directly (not through load_result)."""
    with np.load(path, allow_pickle=False) as z:
        arrays = {k: z[k] for k in z.files}
    out = {}
    for c in conditions(PLANNERS):
        if c.simulated:
            out[c.key] = Trajectory.from_arrays(arrays, f"{c.key}.")
    for c in conditions(PLANNERS):
        if not c.simulated:
            out[c.key] = out[Condition("agent", c.planner).key].without(0)
    return out


def _p_or_none(fn, *args, **kwargs) -> float | None:
    try:
        p = float(fn(*args, **kwargs).pvalue)
    except ValueError:
        return None
    return p if np.isfinite(p) else None


def test_experiment_names_follow_the_paper() -> None:
    assert experiment_names(4) == {"full": "4SF", "scn": "1SCNv3SF", "reduced": "3SF",
                                   "playback": "1SCNv3SF-1SCN"}
    assert list(experiment_names(3).values()) == ["3SF", "1SCNv2SF", "2SF", "1SCNv2SF-1SCN"]
    straight = Condition("agent", PlannerSpec("straight"))
    assert straight.name(4) == "1STRAIGHTv3SF"
    assert Condition("playback", PlannerSpec("straight")).name(4) == "1STRAIGHTv3SF-1STRAIGHT"
    assert Condition("agent", PlannerSpec("scn", 0.2)).name(4) == "1SCN[lambda=0.2]v3SF"
    assert Condition("agent", PlannerSpec("scn", 0.6)).name(4, "orca") == "1SCNv3ORCA"
    assert PlannerSpec("examples.my_planner:make").label == "MY_PLANNER"
    assert PlannerSpec("plugs.steer:steer").label == "STEER"  # two factories of one module
    assert [PlannerSpec(f"plugs.steer:{f}").label for f in ("left", "right")] == [
        "STEER_LEFT", "STEER_RIGHT"]
    assert PlannerSpec("scn", 0.6, "action_lengths").label == "SCN[E/L]"
    assert measured_agents("full", 4).tolist() == [1, 2, 3]
    assert measured_agents("playback", 4).tolist() == [0, 1, 2]
    sweep = parse_planners("scn,straight", (0.0, 0.6, 1.0))
    assert [p.label for p in sweep] == ["SCN[lambda=0]", "SCN", "SCN[lambda=1]", "STRAIGHT"]


def test_scenario_seeds_are_deterministic_and_distinct() -> None:
    seeds = {scenario_seed(0, n, s) for n in (3, 4) for s in range(50)}
    assert len(seeds) == 100
    assert scenario_seed(5, 4, 3) == scenario_seed(5, 4, 3) != scenario_seed(6, 4, 3)


def test_outputs_exist(study: Path) -> None:
    for name in ("config.json", "report.json", "report.md", "samples.npz", "fig9_ttd_leave.png",
                 f"fig10_entropy_n{N}_leave.png"):
        assert (study / name).is_file(), name
    files = sorted(p.name for p in (study / "runs" / "leave" / f"n{N}").iterdir())
    assert files == [f"scenario_{s:03d}.npz" for s in range(SCENARIOS)]
    md = (study / "report.md").read_text()
    assert md.startswith("# Evaluation study (paper section VII) with a straight-line control\n")
    assert "crowd agents reach their destinations faster in 1SCNv2SF than in 3SF and 2SF:" in md
    assert "1STRAIGHTv2SF" in md and "sha256" in md and "mixed (paper's Fig. 10" in md
    report = json.loads((study / "report.json").read_text())
    models = report["models"]
    assert set(models) == {"scn_n3_action", "scn_n2_context", "scn_n3_context"}
    assert all(len(m["sha256"]) == 64 for m in models.values())
    for name, e in report["cells"]["leave"][str(N)]["experiments"].items():
        if "agent1" in e:  # agent #1's own collision rates, beside its TTD
            from scn_mujoco.study.report import _fmt

            a = e["agent1"]
            assert (f"{name} ({a['policy']}): TTD {_fmt(a['ttd_mean'])} s, arrived"
                    f" {a['arrived']}, not arrived {a['not_arrived']}, robot-robot collision"
                    f" rate {_fmt(a['metrics']['rr_collision_rate'])}, robot-wall"
                    f" {_fmt(a['metrics']['wall_collision_rate'])}") in md, name


def test_a_rerun_with_other_context_models_says_it_measures_again(
        study: Path, checkpoints: Path, tmp_path: Path,
        capsys: pytest.CaptureFixture[str]) -> None:
    import shutil

    out, models = tmp_path / "study", tmp_path / "models"
    shutil.copytree(study, out)
    shutil.copytree(checkpoints, models)
    torch.manual_seed(99)  # another context model for n = N, same file name
    save_checkpoint(models / f"scn_n{N}_context.safetensors",
                    TopologyPredictor(ModelConfig(n=N, with_action=False, hidden=8)))
    code, _, err = _cli(_args(out, models), capsys)
    assert code == 0, err
    assert f"note: the context models for n = {N} differ from those this study was measured" \
        " with" in err, err
    code, _, err = _cli(_args(out, models), capsys)  # (now recorded: no note)
    assert code == 0 and "note:" not in err, err


def test_the_report_title_names_a_straight_control_only_when_there_is_one(study: Path) -> None:
    from scn_mujoco.study.report import render_markdown

    report = json.loads((study / "report.json").read_text())
    report["config"]["planners"] = [p for p in report["config"]["planners"]
                                    if p["name"] != "straight"]
    assert report["config"]["planners"]  # (SCN stays)
    md = render_markdown(report, {})
    assert md.startswith("# Evaluation study (paper section VII)\n"), md[:80]


def test_report_matches_a_scipy_recomputation_from_the_trajectories(
        study: Path, checkpoints: Path) -> None:
    from scn_mujoco.training.checkpoint import load_checkpoint

    report = json.loads((study / "report.json").read_text())
    cell = report["cells"]["leave"][str(N)]
    assert cell["scenarios"] == SCENARIOS
    results = [_trajectories(p) for p in _runs(study)]
    models = {m: load_checkpoint(checkpoints / f"scn_n{m}_context.safetensors")[0]
              for m in (N - 1, N)}
    ttd, ent, underway = {}, {}, {}
    for c in conditions(PLANNERS):
        agents = measured_agents(c.role, N)
        m = c.scene_size(N)
        rows_t, rows_e, rows_u = [], [], []
        for r in results:
            tr = r[c.key]
            a = tr.arrival_steps[agents]
            rows_t.append(np.where(a >= 0, a * tr.dt, np.nan))
            h = entropy_samples(tr, agents, models[m], MAX_STEPS + 1)
            # the window's samples of the agents still under way, from the model directly
            moving = [h[row, T] for row, step in enumerate(a) for T in range(25, 32)
                      if step < 0 or T < step]
            rows_u.append(np.mean(moving) if moving else np.nan)
            for row, step in enumerate(a):
                if step >= 0:
                    h[row, max(step, 3):] = 0.0  # the arrival rule of every condition
            rows_e.append(h.mean(axis=0))
        ttd[c.key], ent[c.key] = np.array(rows_t), np.array(rows_e)
        underway[c.key] = np.array(rows_u)
        e = cell["experiments"][c.name(N)]
        got = np.array([np.nan if v is None else v for v in e["ttd_scenario_mean"]])
        np.testing.assert_allclose(got, ttd[c.key].mean(axis=1), rtol=1e-12)
        assert e["arrived"] == int(np.isfinite(ttd[c.key]).sum())
    paired = 0
    for key, comp in cell["comparisons"].items():
        ka = next(c.key for c in conditions(PLANNERS) if c.name(N) == comp["a"])
        kb = next(c.key for c in conditions(PLANNERS) if c.name(N) == comp["b"])
        if "ttd" in comp:
            a, b = ttd[ka].mean(axis=1), ttd[kb].mean(axis=1)
            ok = np.isfinite(a) & np.isfinite(b)
            t = comp["ttd"]
            assert t["n_pairs"] == int(ok.sum()), key
            assert t["dropped_pairs"] == len(a) - int(ok.sum()), key
            paired += int(ok.sum() >= 2)
            # every scenario, the agents that did not arrive at the time limit (a lower bound)
            ca, cb = (np.where(np.isfinite(ttd[k]), ttd[k], MAX_STEPS * 0.2).mean(axis=1)
                      for k in (ka, kb))
            c = t["censored"]
            assert c["limit_s"] == pytest.approx(MAX_STEPS * 0.2) and c["n_pairs"] == len(ca)
            assert c["mean_diff"] == pytest.approx((ca - cb).mean(), abs=1e-12), key
            if np.any(ca != cb):
                assert c["p_wilcoxon"] == pytest.approx(sps.wilcoxon(ca, cb).pvalue), key
                assert c["p_wilcoxon_less"] == pytest.approx(
                    sps.wilcoxon(ca, cb, alternative="less").pvalue), key
            if not ok.any():  # e.g. a scene in which nobody arrived within the time limit
                assert t["mean_diff"] is None and t["p_wilcoxon"] is None, key
                continue
            assert t["mean_diff"] == pytest.approx((a[ok] - b[ok]).mean(), abs=1e-12)
            ref = _p_or_none(sps.wilcoxon, a[ok], b[ok]) if np.any(a[ok] != b[ok]) else None
            assert t["p_wilcoxon"] == pytest.approx(ref), key
            if np.std(a[ok] - b[ok]) > 0:
                assert t["p_ttest_rel"] == pytest.approx(sps.ttest_rel(a[ok], b[ok]).pvalue)
            assert t["p_welch"] == pytest.approx(
                sps.ttest_ind(a[np.isfinite(a)], b[np.isfinite(b)], equal_var=False).pvalue)
        e = comp["entropy"]
        steps = list(range(3, MAX_STEPS + 1))
        assert e["steps"] == steps and "Benjamini-Hochberg" in e["correction"]
        raw = []
        for T in steps:
            xa, xb = ent[ka][:, T], ent[kb][:, T]
            raw.append(_p_or_none(sps.wilcoxon, xa, xb) if np.any(xa != xb) else None)
        assert e["p_wilcoxon"] == pytest.approx(raw), key
        defined = [p for p in raw if p is not None]
        if defined:
            q = sps.false_discovery_control(defined, method="bh")
            got = [p for p in e["p_wilcoxon_bh"] if p is not None]
            np.testing.assert_allclose(got, q, rtol=1e-12)
        wa, wb = ent[ka][:, 25:32].mean(axis=1), ent[kb][:, 25:32].mean(axis=1)
        w = e["window"]
        assert w["steps"] == [25, 31]
        # entropies are float32 model outputs whose last bits depend on the batch the model saw
        # (the study's workers score other batches than this test): as for samples.npz below
        assert w["mean_diff"] == pytest.approx((wa - wb).mean(), abs=1e-6)
        ref = _p_or_none(sps.wilcoxon, wa, wb) if np.any(wa != wb) else None
        assert w["p_wilcoxon"] == pytest.approx(ref), key
        ua, ub = underway[ka], underway[kb]  # arrived agents left out, not counted as 0
        ok = np.isfinite(ua) & np.isfinite(ub)
        u = e["window_underway"]
        assert u["steps"] == [25, 31] and u["n_pairs"] == int(ok.sum()), key
        if ok.any():
            assert u["mean_diff"] == pytest.approx((ua[ok] - ub[ok]).mean(), abs=1e-6), key
            ref = (_p_or_none(sps.wilcoxon, ua[ok], ub[ok])
                   if np.any(np.abs(ua[ok] - ub[ok]) > 1e-9) else None)
            assert u["p_wilcoxon"] == pytest.approx(ref, abs=1e-6), key
        arrivals = [np.where(np.isfinite(t.ravel()), np.rint(t.ravel() / 0.2), np.inf)
                    for t in (ttd[ka], ttd[kb])]
        share = [1 - np.mean([[T < s for T in range(25, 32)] for s in st]) for st in arrivals]
        assert e["arrived_share"] == pytest.approx(share), key
    assert paired >= 3  # the TTD tests were exercised on real pairs
    with np.load(study / "samples.npz") as z:
        for c in conditions(PLANNERS):
            np.testing.assert_allclose(z[f"leave/n{N}/{c.key}/entropy"], ent[c.key], rtol=1e-6,
                                       atol=1e-6)


def test_one_arrival_rule_for_every_conditions_entropy(study: Path) -> None:
    """Every condition has a sample at every step from T_p - 1 on, 0 once all have arrived."""
    results = [load_result(p, PLANNERS) for p in _runs(study)]
    with np.load(study / "samples.npz") as z:
        for c in conditions(PLANNERS):
            ent = z[f"leave/n{N}/{c.key}/entropy"]
            assert ent.shape == (SCENARIOS, MAX_STEPS + 1)
            assert np.isnan(ent[:, :3]).all() and np.isfinite(ent[:, 3:]).all(), c.key
            for s, r in enumerate(results):
                arrival = r[c.key].arrival_steps[measured_agents(c.role, N)]
                if (arrival >= 0).all():
                    assert (ent[s, max(arrival.max(), 3):] == 0.0).all(), (c.key, s)
                    assert (ent[s, 3:arrival.min()] > 0).all(), (c.key, s)


def test_playback_is_the_agent_run_without_agent_1(study: Path) -> None:
    path = _runs(study)[0]
    r = load_result(path, PLANNERS)
    for p in PLANNERS:
        agent, play = Condition("agent", p).key, Condition("playback", p).key
        with np.load(path) as z:
            positions = z[f"{agent}.positions"]
            arrival = z[f"{agent}.arrival_steps"]
        np.testing.assert_array_equal(r[play].positions, positions[:, 1:])
        np.testing.assert_array_equal(r[play].arrival_steps, arrival[1:])
        assert r[agent].policies[0] == p.name and set(r[agent].policies[1:]) == {"sf"}
        assert r[play].policies == ["sf"] * (N - 1)
        np.testing.assert_array_equal(r[agent].starts, r["full"].starts)
    assert r["reduced"].n_agents == N - 1
    np.testing.assert_array_equal(r["reduced"].starts, r["full"].starts[1:])
    np.testing.assert_array_equal(r["reduced"].goals, r["full"].goals[1:])


def test_bootstrap_interval_is_scipys(study: Path) -> None:
    report = json.loads((study / "report.json").read_text())
    t = report["cells"]["leave"][str(N)]["comparisons"]["1SCNv2SF vs 3SF"]["ttd"]
    assert t["n_pairs"] >= 2
    a = np.array([np.nan if v is None else v for v in
                  report["cells"]["leave"][str(N)]["experiments"]["1SCNv2SF"]["ttd_scenario_mean"]])
    b = np.array([np.nan if v is None else v for v in
                  report["cells"]["leave"][str(N)]["experiments"]["3SF"]["ttd_scenario_mean"]])
    ok = np.isfinite(a) & np.isfinite(b)
    d = a[ok] - b[ok]
    if np.all(d == d[0]):
        assert t["ci95"] == [d[0], d[0]]
        return
    res = sps.bootstrap((d,), np.mean, n_resamples=9999, method="percentile",
                        rng=np.random.default_rng(20170924))
    assert t["ci95"] == pytest.approx(list(res.confidence_interval))
    assert t["ci95"][0] <= t["mean_diff"] <= t["ci95"][1]


def test_resume_skips_done_scenarios(study: Path, checkpoints: Path,
                                     capsys: pytest.CaptureFixture[str]) -> None:
    runs = _runs(study)
    before = {p: p.stat().st_mtime_ns for p in runs}
    code, out, _ = _cli(_args(study, checkpoints), capsys)
    assert code == 0
    assert f"0 scenarios simulated, {SCENARIOS} done before" in out
    assert {p: p.stat().st_mtime_ns for p in runs} == before
    # A deleted scenario is redone, identically (a seed fully determines a run).
    with np.load(runs[1]) as z:
        old = {k: z[k] for k in z.files if not k.startswith("wall_time_s")}
    runs[1].unlink()
    code, out, _ = _cli(_args(study, checkpoints), capsys)
    assert code == 0 and f"1 scenarios simulated, {SCENARIOS - 1} done before" in out
    assert runs[0].stat().st_mtime_ns == before[runs[0]]
    with np.load(runs[1]) as z:
        for k, v in old.items():
            np.testing.assert_array_equal(z[k], v, err_msg=k)


def test_refuses_a_folder_of_another_study(study: Path, checkpoints: Path, tmp_path: Path,
                                          capsys: pytest.CaptureFixture[str]) -> None:
    code, _, err = _cli(_args(study, checkpoints, "--seed", "8"), capsys)
    assert code == 2
    assert err.count("\n") == 1 and err.startswith("scn-mujoco: error:") and "seed" in err
    code, _, err = _cli(_args(study, checkpoints, "--planner", "scn"), capsys)
    assert code == 2 and "planners" in err
    other = tmp_path / "busy"
    other.mkdir()
    (other / "notes.txt").write_text("mine")
    code, _, err = _cli(_args(other, checkpoints), capsys)
    assert code == 2 and err.count("\n") == 1 and "not empty" in err
    assert sorted(p.name for p in other.iterdir()) == ["notes.txt"]


@pytest.mark.parametrize(
    ("change", "needle"),
    [
        (["--arena", "moon"], "unknown arena"),
        (["--agents", "1"], "at least 3"),
        (["--agents", "3,x"], "comma-separated"),
        (["--scenarios", "0"], "--scenarios"),
        (["--scenarios", "many"], "--scenarios"),
        (["--max-steps", "0"], "--max-steps"),
        (["--workers", "0"], "--workers"),
        (["--seed", "-1"], "--seed"),
        (["--planner", "warp"], "unknown policy 'warp'"),
        (["--planner", "scn,scn"], "twice"),
        (["--planner", "scn,SF"], "--planner SF is the crowd's own policy (--crowd sf)"),
        (["--lambda", "0,2"], "[0, 1]"),
        (["--lambda", "0,x"], "comma-separated numbers"),
        (["--planner", "straight", "--lambda", "0.5"], "add scn"),
        (["--arrived", "park"], "--arrived"),
        (["--arrived", "leave,leave"], "twice"),
        (["--crowd", "zombies"], "unknown crowd"),
        (["--efficiency", "feet"], "--efficiency"),
        (["--planner", "straight", "--efficiency", "action_lengths"],
         "--efficiency action_lengths is the SCN planner's unit of E; add scn"),
        (["--variation", "wild"], "--variation"),
        (["--robot", "no_such_robot.xml"], "no_such_robot.xml"),
        (["--crowd-robot", "no_such_robot.xml"], "no_such_robot.xml"),
        (["--checkpoint-dir", "no_such_models"], "--checkpoint-dir no_such_models does not exist"),
    ],
)
def test_bad_input_exits_2_with_one_line(change: list[str], needle: str, checkpoints: Path,
                                         tmp_path: Path,
                                         capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "out"
    code, _, err = _cli(_args(out, checkpoints) + change, capsys)
    assert code == 2
    assert err.count("\n") == 1 and needle in err, err
    assert not out.exists()


def _edit_result(key_end: str, make):
    def edit(study: Path) -> None:
        path = _runs(study)[0]
        with np.load(path) as z:
            arrays = {k: z[k] for k in z.files}
        for k in [k for k in arrays if k.endswith(key_end)]:
            arrays[k] = make(arrays[k])
        np.savez(path, **arrays)
    return edit


def _edit_config(text: str):
    def edit(study: Path) -> None:
        (study / "config.json").write_text(text)
    return edit


def _nan_one(a: np.ndarray) -> np.ndarray:
    a = a.astype(float)
    a[1, 0, 0] = np.nan
    return a


# Damaged study files found by a fuzz (issue 11's last session): each ended in a traceback
# (IndexError, TypeError, broadcasting, RecursionError) or was read as good data (NaN).
DAMAGED = {
    "positions 1-D": (_edit_result(".positions", lambda a: a.ravel()), "positions"),
    "positions NaN": (_edit_result(".positions", _nan_one), "non-finite"),
    "positions of another n": (_edit_result(".positions", lambda a: a[:, :2]), "shape"),
    "policies 0-d": (_edit_result(".policies", lambda a: np.array("x")), "policies"),
    "dt 0": (_edit_result(".dt", lambda a: np.float64(0)), "dt"),
    "format version array": (_edit_result("format_version", lambda a: np.array([1, 1])),
                             "scenario_000"),
    "config nested": (_edit_config("[" * 100_000), "nested too deeply"),
    "config huge integer": (_edit_config('{"seed": ' + "9" * 5000 + "}"), "config.json"),
    "config sources an int": (_edit_config('{"policy_sources": 3}'), "not a study"),
}


@pytest.mark.parametrize("case", list(DAMAGED))
def test_a_damaged_study_folder_exits_2_with_one_line(case: str, study: Path, checkpoints: Path,
                                                      tmp_path: Path,
                                                      capsys: pytest.CaptureFixture[str]) -> None:
    import shutil

    edit, needle = DAMAGED[case]
    copy = tmp_path / "copy"
    shutil.copytree(study, copy)
    edit(copy)
    before = {p: p.read_bytes() for p in copy.rglob("*") if p.is_file()}
    code, _, err = _cli(_args(copy, checkpoints), capsys)
    assert code == 2, err
    assert err.count("\n") == 1 and err.startswith("scn-mujoco: error:") and needle in err, err
    assert {p: p.read_bytes() for p in copy.rglob("*") if p.is_file()} == before


def test_a_planner_failing_at_once_leaves_no_study_behind(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
        capsys: pytest.CaptureFixture[str]) -> None:
    (tmp_path / "nan_planner.py").write_text(
        "import numpy as np\nfrom scn_mujoco import PlanarVelocity\n\n"
        "class NaN:\n    name = 'nan'\n\n    def act(self, obs, agents):\n"
        "        return PlanarVelocity(np.full((len(agents), 3), np.nan))\n\n\n"
        "def make(scenario, agents, robots, options):\n    return NaN()\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    models = _save_models(tmp_path / "ctx", (N - 1, N), action=False)
    for out in (tmp_path / "new", tmp_path / "empty"):
        if out.name == "empty":
            out.mkdir()
        args = _args(out, models)
        args[args.index("--planner") + 1] = "nan_planner:make"
        code, _, err = _cli(args, capsys)
        assert code == 2 and "NaN" in err and err.count("\n") == 1, err
        assert (out.exists() and not any(out.iterdir())) if out.name == "empty" else \
            not out.exists()


def test_missing_checkpoint_exits_2(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "out"
    code, _, err = _cli(_args(out, tmp_path / "no-models"), capsys)
    assert code == 2 and err.count("\n") == 1 and "no-models does not exist (it is a folder of" \
        " scn_n{n}_action and scn_n{n}_context checkpoints" in err, err
    assert not out.exists()


def test_entropy_samples_match_a_direct_model_call(study: Path, checkpoints: Path) -> None:
    from scn_mujoco.topology import to_agent_frame, topologies
    from scn_mujoco.training.checkpoint import load_checkpoint
    from scn_mujoco.training.features import build_inputs
    from scn_mujoco.training.model import entropy

    traj = load_result(_runs(study)[0], PLANNERS)["full"]
    model, _ = load_checkpoint(checkpoints / f"scn_n{N}_context.safetensors")
    h = entropy_samples(traj, np.array([1, 2]), model, MAX_STEPS + 1)
    assert h.shape == (2, MAX_STEPS + 1)
    agent, T = 2, 5
    window = traj.positions[T - 3: T + 1][:, [2, 0, 1]]
    ctx = to_agent_frame(window, traj.starts[agent], traj.goals[agent])
    np.testing.assert_allclose(contexts(traj, agent, np.array([T]))[0], ctx)
    probs = model.topology_distribution(build_inputs(ctx[None]), topologies(N, 3))
    assert h[1, T] == pytest.approx(float(entropy(probs.astype(float))[0]), rel=1e-5)
    assert np.isnan(h[:, :3]).all()
    mean, count = profile(h)
    assert count[3] == 2 and mean[3] == pytest.approx(h[:, 3].mean())


def test_parallel_workers_give_the_same_runs_and_report(study: Path, checkpoints: Path,
                                                        tmp_path: Path) -> None:
    out = tmp_path / "parallel"
    args = _args(out, checkpoints)
    args[args.index("--workers") + 1] = "2"
    assert main(args) == 0
    for a_path, b_path in zip(_runs(study), _runs(out), strict=True):
        with np.load(a_path) as a, np.load(b_path) as b:
            assert sorted(a.files) == sorted(b.files)
            for k in a.files:
                if not k.startswith("wall_time_s"):
                    np.testing.assert_array_equal(a[k], b[k], err_msg=f"{a_path.name}: {k}")
    ra = json.loads((study / "report.json").read_text())["cells"]
    rb = json.loads((out / "report.json").read_text())["cells"]
    assert ra == rb


def test_straight_control_alone_in_the_hallway_needs_no_scn_model(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    models = _save_models(tmp_path / "ctx", (N - 1, N), action=False)
    out = tmp_path / "hallway"
    args = _args(out, models, "--arena", "hallway")
    args[args.index("--scenarios") + 1] = "1"
    args[args.index("--planner") + 1] = "straight"
    code, stdout, err = _cli(args, capsys)
    assert code == 0, err
    report = json.loads((out / "report.json").read_text())
    assert report["config"]["arena"] == "hallway"
    cell = report["cells"]["leave"][str(N)]
    assert set(cell["experiments"]) == {"3SF", "2SF", "1STRAIGHTv2SF", "1STRAIGHTv2SF-1STRAIGHT"}
    assert cell["experiments"]["1STRAIGHTv2SF"]["agent1"]["policy"] == "straight"
    assert "scn_n3_action" not in report["models"]
    assert "[leave, n=3, STRAIGHT]" in stdout


def test_agent_1_drives_the_users_robot_among_the_crowds_robots(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from scn_mujoco.robots import load_robot

    disc = Path(__file__).resolve().parents[1] / "assets" / "robots" / "disc.xml"
    mine = tmp_path / "mine.xml"
    mine.write_text(disc.read_text().replace('size="0.25 0.15"', 'size="0.3 0.15"'))
    models = _save_models(tmp_path / "ctx", (N - 1, N), action=False)
    out = tmp_path / "mine"
    args = _args(out, models, "--robot", str(mine))
    args[args.index("--scenarios") + 1] = "1"
    args[args.index("--planner") + 1] = "straight"
    code, _, err = _cli(args, capsys)
    assert code == 0, err
    config = json.loads((out / "config.json").read_text())
    assert config["robot"] == str(mine) and config["crowd_robot"] == "disc"
    assert config["robot_sha256"] == load_robot(mine).digest != load_robot("disc").digest
    assert f"robot {mine} (agent #1), crowd robot disc" in (out / "report.md").read_text()
    with np.load(next(out.glob("runs/leave/n3/*.npz")), allow_pickle=False) as z:
        arrays = {k: z[k] for k in z.files}
    prefixes = [k[: -len("seed")] for k in arrays if k.endswith(".seed")]
    assert len(prefixes) == 3  # the all-crowd scene, the reduced one, the straight planner's
    for key in prefixes:  # agent #1 is the user's robot wherever it takes part
        traj = Trajectory.from_arrays(arrays, key)
        want = [0.25] * (N - 1) if len(traj.radii) == N - 1 else [0.3] + [0.25] * (N - 1)
        np.testing.assert_allclose(traj.radii, want, atol=1e-6, err_msg=key)
    mine.write_text(disc.read_text())  # the same path, another robot: no resume
    code, _, err = _cli(args, capsys)
    assert code == 2, err
    assert (f"agent #1's robot file, sha256 {config['robot_sha256'][:12]} there,"
            f" {load_robot(mine).digest[:12]} now") in err, err


def test_lambda_sweep_names_its_planners_and_draws_its_figure(
        checkpoints: Path, tmp_path: Path) -> None:
    out = tmp_path / "sweep"
    args = _args(out, checkpoints, "--lambda", "0,1")
    args[args.index("--scenarios") + 1] = "2"
    assert main(args) == 0
    report = json.loads((out / "report.json").read_text())
    exps = report["cells"]["leave"][str(N)]["experiments"]
    for name in ("1SCN[lambda=0]v2SF", "1SCN[lambda=1]v2SF", "1STRAIGHTv2SF"):
        assert name in exps
    assert exps["1SCN[lambda=1]v2SF"]["planner"]["lam"] == 1.0
    assert (out / f"fig_lambda_n{N}_leave.png").is_file()
    # lambda = 1: every decision of the SCN agent is the most efficient collision-free action
    r = load_result(out / "runs" / "leave" / f"n{N}" / "scenario_000.npz",
                    parse_planners("scn,straight", (0.0, 1.0)))
    ex = r["agent:scn_lambda1"].extras
    for k in np.flatnonzero(np.isfinite(ex["chosen_action"]) & (ex["fallback"] == 0)):
        free = ex["collision_free"][k].astype(bool)
        assert ex["cost_E"][k][int(ex["chosen_action"][k])] == pytest.approx(
            ex["cost_E"][k][free].min())


def test_dry_run_estimates_and_writes_nothing(checkpoints: Path, tmp_path: Path,
                                              capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "planned"
    code, stdout, err = _cli(_args(out, checkpoints, "--dry-run"), capsys)
    assert code == 0, err
    assert "estimate for 3 scenario tasks with 1 workers" in stdout
    assert "measured 2 scenarios" in stdout
    assert "worker start-up 0.0 s per pool" in stdout  # (one worker: no pool to start)
    assert not out.exists()


def test_a_slow_crowd_robot_gets_a_note_naming_the_studys_own_desired_speeds(
        checkpoints: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from scn_mujoco.study.experiments import scenario_seed
    from scn_mujoco.study.runner import study_scenario

    slow = tmp_path / "slow.xml"  # velocity actuators that cannot ask for more than 0.5 m/s
    slow.write_text(
        '<mujoco model="slow"><worldbody><body name="base" pos="0 0 0.15">'
        '<joint name="jx" type="slide" axis="1 0 0"/><joint name="jy" type="slide" axis="0 1 0"/>'
        '<joint name="jz" type="hinge" axis="0 0 1"/>'
        '<geom name="foot" type="cylinder" size="0.2 0.1" mass="10"/></body></worldbody>'
        '<actuator><velocity joint="jx" kv="500" ctrllimited="true" ctrlrange="-0.5 0.5"/>'
        '<velocity joint="jy" kv="500" ctrllimited="true" ctrlrange="-0.5 0.5"/></actuator>'
        "</mujoco>")
    code, _, err = _cli(_args(tmp_path / "planned", checkpoints, "--dry-run", "--crowd-robot",
                              str(slow), "--variation", "dataset"), capsys)
    assert code == 0, err
    wanted = max(min(p.v0, p.v_max) for s in range(SCENARIOS)
                 for p in study_scenario("atrium", N, scenario_seed(7, N, s), "dataset").sf_params)
    note = next(x for x in err.splitlines() if "reaches only" in x)
    assert "robot 'slow' reaches only 0.50 m/s" in note
    assert f"asked for up to {wanted:.2f} m/s" in note and wanted != 1.6  # (not the default)
    out = tmp_path / "kept"  # the study keeps its notes in its report
    code, _, err = _cli([*_args(out, checkpoints, "--crowd-robot", str(slow), "--variation",
                                "dataset", "--max-steps", "30"), "--planner", "straight"],
                        capsys)
    assert code == 0, err
    report = json.loads((out / "report.json").read_text())
    assert [n for n in report["notes"] if "reaches only" in n] == [
        note.removeprefix("scn-mujoco: note: ")]
    assert f"Notes:\n\n- {report['notes'][0]}" in (out / "report.md").read_text()


def test_dry_run_counts_the_worker_start_up_of_a_pool(checkpoints: Path) -> None:
    """With workers, each phase starts a pool of spawn processes; on a small study that was
    most of the time (estimated 0.1 min, took 13 s), and the estimate left it out."""
    from scn_mujoco.cli import build_parser
    from scn_mujoco.study.estimate import estimate_cost
    from scn_mujoco.study.options import config_from_args

    args = build_parser().parse_args(_args(Path("unused"), checkpoints))
    est = estimate_cost(config_from_args(args), workers=2)
    assert est["worker_startup_s"] > 0.0
    per = est["simulation_s_per_scenario"]
    assert est["simulation_s"] == pytest.approx(sum(per.values()) * SCENARIOS / 2
                                                + est["worker_startup_s"])


def test_the_verdict_takes_its_direction_from_the_rank_test_and_counts_the_non_arrived(
        ) -> None:
    """A mean below zero with most scenarios slower was rated faster (the two-sided rank test
    significant the other way); a planner that kept crowd agents from arriving was rated faster
    because the scenarios it spoiled were left out of the test."""
    from scn_mujoco.study.report import _verdict
    from scn_mujoco.study.stats import paired_tests, ttd_comparison

    diff = np.r_[np.full(34, 0.2), np.full(6, -3.0)]  # mean -0.28 s, 85 % of scenarios slower
    base = np.linspace(6.0, 9.0, 40)
    t = paired_tests(base + diff, base)
    assert t["mean_diff"] < 0 and t["p_wilcoxon"] < 0.05
    assert t["p_wilcoxon_greater"] < 0.025 < t["p_wilcoxon_less"]
    assert _verdict([t], "yes", "weak") == "no"
    assert _verdict([paired_tests(base - 0.5 + 0.01 * np.sin(base), base)], "yes", "weak") == \
        "yes"
    # 12 scenarios of 2 crowd agents: the planner is 1 s faster where all arrive, but in two
    # scenarios one crowd agent never arrives (a 30 s limit)
    rng = np.random.default_rng(0)
    b = rng.uniform(6.0, 9.0, (12, 2))
    a = b - 1.0
    a[:2, 0] = np.nan
    t = ttd_comparison(a, b, limit=30.0)
    assert t["n_pairs"] == 10 and t["dropped_pairs"] == 2 and t["mean_diff"] == pytest.approx(-1)
    ca = np.where(np.isfinite(a), a, 30.0).mean(axis=1)
    c = t["censored"]
    assert c["mean_diff"] == pytest.approx((ca - b.mean(axis=1)).mean())
    assert c["mean_diff"] > 0  # with the two spoiled scenarios the planner is slower on average
    assert c["p_wilcoxon"] == pytest.approx(sps.wilcoxon(ca, b.mean(axis=1)).pvalue)
    assert _verdict([t, c], "yes", "weak") != "yes"


def test_the_committed_studies_rules_script_agrees_with_a_fresh_report(study: Path) -> None:
    """scripts/censored_ttd.py applies the report's verdict rules to a study's samples.npz;
    on a study reported by this code, its verdicts are the report's, and its TTD differences
    the report's comparisons."""
    import importlib.util

    path = Path(__file__).resolve().parents[1] / "scripts" / "censored_ttd.py"
    spec = importlib.util.spec_from_file_location("censored_ttd", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    rows = module.study_rows(study)
    report = json.loads((study / "report.json").read_text())
    assert len(rows) == sum(len(by_n) for by_n in report["cells"].values()) * 2
    for r in rows:
        assert r["ttd_now"] == r["ttd_before"] and r["entropy_now"] == r["entropy_before"], r
        cell = report["cells"][r["arrival"]][r["n"]]
        names = cell["names"]
        agent = next(v for k, v in names.items() if k.startswith("agent:")
                     and v.startswith(f"1{r['planner']}v"))
        committed = cell["comparisons"][f"{agent} vs {names['full']}"]["ttd"]
        assert r["full"]["mean_diff"] == pytest.approx(committed["mean_diff"])
        assert r["full"]["censored"]["mean_diff"] == pytest.approx(
            committed["censored"]["mean_diff"])
    assert "Verdicts that change under the current rules: 0 of" in module.markdown(rows, [])


def test_the_underway_entropy_script_agrees_with_a_fresh_report(study: Path) -> None:
    """scripts/underway_entropy.py recovers the under-way window test from samples.npz alone;
    on a study reported by this code, it is the report's ``window_underway``."""
    import importlib.util

    path = Path(__file__).resolve().parents[1] / "scripts" / "underway_entropy.py"
    spec = importlib.util.spec_from_file_location("underway_entropy", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    rows, checked = module.study_rows(study)
    report = json.loads((study / "report.json").read_text())
    assert checked == sum(len(by_n) for by_n in report["cells"].values()) * 6 * SCENARIOS * 7
    for r in rows:
        cell = report["cells"][r["arrival"]][r["n"]]
        names = cell["names"]
        key = {"SCN": "scn", "STRAIGHT": "straight"}[r["planner"]]
        for which, a, b in (("full", f"agent:{key}", "full"),
                            ("reduced", f"playback:{key}", "reduced")):
            committed = cell["comparisons"][f"{names[a]} vs {names[b]}"]["entropy"]
            assert r[which]["mean_diff"] == pytest.approx(
                committed["window_underway"]["mean_diff"], abs=1e-6), (r, which)
            assert r[which]["arrived_share"] == pytest.approx(committed["arrived_share"])
    ent = np.zeros((1, 40))  # two agents, both arrived at step 26: mean 0 from step 26 on
    ent[0, 3:26] = 1.0
    ttd = np.array([[26 * 0.2, 26 * 0.2]])
    assert module.check_zeros(ent, ttd, 0.2) == 7
    with pytest.raises(ValueError, match="do not vanish exactly"):
        module.check_zeros(ent, ttd - 0.2, 0.2)  # arrival steps one early
    with pytest.raises(ValueError, match="do not vanish exactly"):
        module.check_zeros(ent, ttd + 0.2, 0.2)  # one late


def test_the_rerun_agreement_script_finds_a_changed_scenario(study: Path, tmp_path: Path) -> None:
    import importlib.util
    import shutil

    path = Path(__file__).resolve().parents[1] / "scripts" / "rerun_agreement.py"
    spec = importlib.util.spec_from_file_location("rerun_agreement", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    same = module.compare(study, study)
    assert all(x["differing"] == 0 and x["max_diff"] == 0 for x in same["arrays"])
    assert all(v["ttd"][0] == v["ttd"][1] and v["entropy"][0] == v["entropy"][1]
               for v in same["verdicts"])
    other = tmp_path / "other"
    shutil.copytree(study, other, ignore=shutil.ignore_patterns("runs"))
    with np.load(study / "samples.npz") as z:
        arrays = {k: z[k].copy() for k in z.files}
    key = f"leave/n{N}/full/ttd"
    arrays[key][1, 0] = np.nan if np.isfinite(arrays[key][1, 0]) else 5.0  # one agent changed
    arrays[f"leave/n{N}/full/entropy"][2, 30] += 5e-5  # float32 noise: not a difference
    np.savez(other / "samples.npz", **arrays)
    found = {x["key"]: x for x in module.compare(study, other)["arrays"]}
    assert found[key]["differing"] == 1 and found[key]["max_diff"] == np.inf
    assert found[f"leave/n{N}/full/entropy"]["differing"] == 0
    assert sum(x["differing"] for x in found.values()) == 1

"""bench sim / labeller / peers: tiny runs write their ratio reports (values, not timings)."""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path

import numpy as np
import pytest

from scn_mujoco.arenas import make_arena
from scn_mujoco.cli import main
from scn_mujoco.commands.bench_labeller import dense_windows, numpy_floor
from scn_mujoco.commands.bench_sim import record, replay, run_episode
from scn_mujoco.robots import load_robot
from scn_mujoco.scenarios import scenario_from_seed
from scn_mujoco.world import World


def test_replayed_controls_reproduce_the_episode_bit_for_bit() -> None:
    arena = make_arena("atrium")
    sc = scenario_from_seed(arena, 3, 4)
    world = World(arena, [load_robot("disc")] * 3, sc.starts, sc.goals)
    rec, traj = record(world, sc, 3)
    assert rec.ctrl.shape == (traj.n_steps, world.model.nu) and np.abs(rec.ctrl).max() > 0
    assert len(rec.switches) == 3  # the start, then one per arrival before the last
    replay(world, [rec])
    np.testing.assert_array_equal(world.data.qpos, rec.final_qpos)
    np.testing.assert_array_equal(world.data.xpos[world.index.body, :2], traj.positions[-1])
    again = run_episode(world, sc, 3)  # recording changed nothing
    np.testing.assert_array_equal(again.positions, traj.positions)


def test_bench_sim_report(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    out = tmp_path / "r" / "bench_sim.json"
    assert main(["bench", "sim", "--agents", "2", "--episodes", "2", "--json", str(out)]) == 0
    rep = json.loads(out.read_text())
    for key in ("episode_loop", "batch_loop"):
        r = rep[key]["ratio"]
        assert 0 < r["min"] <= r["median"] <= r["max"] and len(rep[key]["ratios"]) == 3
    assert rep["control_steps"] > 10 and rep["all_arrived_share"] == 1.0
    assert "of physics (min / median / max" in capsys.readouterr().out


def test_bench_rejects_bad_input(capsys: pytest.CaptureFixture) -> None:
    assert main(["bench", "sim", "--episodes", "0"]) == 2
    assert main(["bench", "labeller", "--repeats", "2", "--windows", "10", "--json", ""]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 2 and all(e.startswith("scn-mujoco: error:") for e in err)


def test_numpy_floor_counts_sign_changes() -> None:
    w = dense_windows(np.random.default_rng(0), 50, 8, 3)
    x = w[..., 0]
    want = [sum(int(np.sum(np.diff(np.sign(x[i, :, a] - x[i, :, b])) != 0))
                for a in range(3) for b in range(a + 1, 3)) for i in range(50)]
    np.testing.assert_array_equal(numpy_floor(w, chunk=16), want)


def test_bench_labeller_report(tmp_path: Path) -> None:
    out = tmp_path / "bench_labeller.json"
    assert main(["bench", "labeller", "--windows", "2000", "--json", str(out)]) == 0
    rep = json.loads(out.read_text())
    for name in ("goal_directed", "dense"):
        w = rep["workloads"][name]
        assert w["label_windows"]["ratio"]["median"] > 0 and len(w["label_windows"]["ratios"]) == 5
        assert w["crossings_per_window"] > 1 and 0.9 < w["valid_share"] <= 1


def test_bench_peers_report(tmp_path: Path) -> None:
    if not all(importlib.util.find_spec(m) for m in ("jupedsim", "pysocialforce")):
        pytest.skip("the [peers] extra is not installed")  # (importing it here would log)
    out = tmp_path / "bench_peers.json"
    assert main(["bench", "peers", "--agents", "2", "--episodes", "1", "--json", str(out)]) == 0
    rep = json.loads(out.read_text())
    assert set(rep["ours_over_peer"]) == {"pysocialforce", "jupedsim_social_force",
                                          "jupedsim_collision_free_speed"}
    assert all(r["median"] > 0 for r in rep["ours_over_peer"].values())
    assert not (Path.cwd() / "file.log").exists()


def test_bench_dataset_report(tmp_path: Path) -> None:
    out = tmp_path / "bench_dataset.json"
    assert main(["bench", "dataset", "--agents", "2", "--experiments", "6", "--workers", "2",
                 "--json", str(out)]) == 0
    rep = json.loads(out.read_text())
    r = rep["generation"]["ratio"]
    assert 0 < r["min"] <= r["median"] <= r["max"] and len(rep["generation"]["ratios"]) == 3
    assert 50 < rep["worker_peak_rss_mb"] < 2000 and rep["control_steps"] > 6


def test_bench_planner_report(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    out = tmp_path / "bench_planner.json"
    assert main(["bench", "planner", "--agents", "2", "--episodes", "1", "--json", str(out)]) == 0
    rep = json.loads(out.read_text())["agents"]["2"]
    fig = rep["figures"]["decision"]
    r = fig["ratio"]
    assert 0 < r["min"] <= r["median"] <= r["max"] and len(fig["ratios"]) == 3
    assert rep["decisions"] > 10 and rep["scn_arrived_share"] == 1.0
    assert 0 < rep["median_ms"]["min"] <= rep["median_ms"]["max"] <= rep["p95_ms"]["max"]
    assert 0 < rep["cpu_time"]["median_ms"]["median"] <= rep["cpu_time"]["p95_ms"]["median"]
    shares = rep["share_of_decision"]
    assert shares["model_call"]["median"] > 0 and shares["collision_query"]["median"] > 0
    text = capsys.readouterr().out
    assert "of the plain nn.LSTM prefix tree's model call alone (min / median / max" in text
    assert main(["bench", "planner", "--repeats", "2", "--json", ""]) == 2
    assert main(["bench", "planner", "--checkpoint", "x.safetensors", "--json", ""]) == 2

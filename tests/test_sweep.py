"""``scn-mujoco sweep``: suite parsing, dry run, a 2-cell sweep that runs and resumes."""

from __future__ import annotations

import json
import shutil
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from scn_mujoco.cli import main
from scn_mujoco.errors import ConfigError
from scn_mujoco.sweep import estimate, headline, parse_suite
from scn_mujoco.training.checkpoint import save_checkpoint
from scn_mujoco.training.model import ModelConfig, TopologyPredictor

REPO = Path(__file__).resolve().parents[1]
N = 3


@pytest.fixture(scope="module")
def checkpoints(tmp_path_factory: pytest.TempPathFactory) -> Path:
    folder = tmp_path_factory.mktemp("models")
    torch.manual_seed(0)
    for n in (N - 1, N):
        for action in (True, False):
            model = TopologyPredictor(ModelConfig(n=n, with_action=action, hidden=8))
            kind = "action" if action else "context"
            save_checkpoint(folder / f"scn_n{n}_{kind}.safetensors", model)
    return folder


def _write_suite(path: Path, checkpoints: Path, study: str, grid: str) -> Path:
    """A suite of N-agent, 1-scenario cells: ``study`` and ``grid`` are their tables' lines."""
    path.write_text(f"""
[sweep]
name = "{path.stem}"

[study]
agents = {N}
scenarios = 1
checkpoint_dir = "{checkpoints}"
{study}

[grid]
{grid}
""")
    return path


def _suite(tmp_path: Path, checkpoints: Path, name: str = "two.toml") -> Path:
    return _write_suite(tmp_path / name, checkpoints, "max_steps = 40",
                        'arena = "atrium"\nseed = [3, 4]')


def _cli(argv: list[str], capsys: pytest.CaptureFixture[str]) -> tuple[int, str, str]:
    try:
        code = main(argv)
    except SystemExit as exc:
        code = int(exc.code or 0)
    captured = capsys.readouterr()
    return code, captured.out, captured.err


@pytest.fixture(scope="module")
def swept(tmp_path_factory: pytest.TempPathFactory, checkpoints: Path) -> Path:
    tmp = tmp_path_factory.mktemp("sweep")
    out = tmp / "out"
    assert main(["sweep", str(_suite(tmp, checkpoints)), "--out", str(out), "--workers", "1",
                 "--quiet"]) == 0
    return out


def test_suite_cells_are_the_grid_product(tmp_path: Path, checkpoints: Path):
    suite = parse_suite(_suite(tmp_path, checkpoints))
    assert [c.name for c in suite.cells] == ["000_seed-3", "001_seed-4"]
    assert suite.cells[1].values == {"agents": N, "scenarios": 1, "max_steps": 40,
                                     "checkpoint_dir": str(checkpoints), "arena": "atrium",
                                     "seed": 4}
    argv = suite.cells[0].argv
    assert argv[argv.index("--max-steps") + 1] == "40" and argv[argv.index("--seed") + 1] == "3"
    est = estimate(suite, workers=2)
    # per cell: 1 scenario x (nSF + 1SCNv(n-1)SF + (n-1)SF) = 3 episodes of 3 + 3 + 2 agents
    assert est["episodes"] == 6 and est["agent_episodes"] == 16 and est["experiments"] == 0


def test_two_cell_sweep_writes_studies_and_index(swept: Path):
    index = json.loads((swept / "sweep.json").read_text())
    assert index["format"] == "scn-mujoco-sweep" and sorted(index["cells"]) == [
        "000_seed-3", "001_seed-4"]
    for name, cell in index["cells"].items():
        report = json.loads((swept / "cells" / name / "report.json").read_text())
        assert cell["done"] and report["config"]["seed"] == cell["values"]["seed"]
        assert cell["headline"] == headline(report)
        exps = cell["headline"][f"leave/{N}"]["experiments"]
        assert set(exps) == {"3SF", "1SCNv2SF", "2SF", "1SCNv2SF-1SCN"}
        assert exps["3SF"]["arrived"] + exps["3SF"]["not_arrived"] == N - 1
        assert exps["3SF"]["ttd_mean"] == report["cells"]["leave"][str(N)]["experiments"]["3SF"][
            "ttd_mean"]
    a, b = (json.loads((swept / "cells" / n / "report.json").read_text())
            for n in ("000_seed-3", "001_seed-4"))
    assert a["cells"] != b["cells"]  # other seeds, other scenarios


_KILL_AFTER_FIRST_CELL = """
import os, signal, sys
import scn_mujoco.sweep as s
real = s._write_json
def write(path, data):
    real(path, data)
    if len(data.get("cells", {})) == 1:  # the first cell is recorded: the driver dies
        os.kill(os.getpid(), signal.SIGKILL)
s._write_json = write
from scn_mujoco.cli import main
main(["sweep", sys.argv[1], "--out", sys.argv[2], "--workers", "1", "--quiet"])
"""


def test_killed_sweep_resumes_to_the_same_index(swept: Path, checkpoints: Path, tmp_path: Path,
                                                capsys: pytest.CaptureFixture[str]):
    suite, out = _suite(tmp_path, checkpoints), tmp_path / "out"
    proc = subprocess.run([sys.executable, "-c", _KILL_AFTER_FIRST_CELL, str(suite), str(out)],
                          capture_output=True, text=True, timeout=600, cwd=REPO)
    assert proc.returncode == -signal.SIGKILL, proc.stderr[-2000:]
    first = out / "cells" / "000_seed-3" / "report.json"
    stamp = first.stat().st_mtime_ns
    assert not (out / "cells" / "001_seed-4" / "report.json").exists()
    code, stdout, err = _cli(["sweep", str(suite), "--out", str(out), "--workers", "1",
                              "--quiet"], capsys)
    assert code == 0, err
    assert "001_seed-4: done" in err and "000_seed-3" not in err  # the done cell is skipped
    assert first.stat().st_mtime_ns == stamp
    want = json.loads((swept / "sweep.json").read_text())["cells"]
    got = json.loads((out / "sweep.json").read_text())["cells"]
    assert {k: v["headline"] for k, v in got.items()} == {k: v["headline"]
                                                          for k, v in want.items()}
    for name in want:
        path = Path("cells") / name / "runs" / "leave" / f"n{N}" / "scenario_000.npz"
        with np.load(swept / path) as x, np.load(out / path) as y:
            for k in x.files:
                if not k.startswith("wall_time_s"):
                    np.testing.assert_array_equal(x[k], y[k], err_msg=k)


def test_rerun_of_a_finished_sweep_does_nothing(swept: Path, tmp_path: Path, checkpoints: Path,
                                                capsys: pytest.CaptureFixture[str]):
    before = (swept / "sweep.json").read_text()
    code, stdout, err = _cli(["sweep", str(_suite(tmp_path, checkpoints)), "--out", str(swept),
                              "--quiet"], capsys)
    assert code == 0 and "cell " not in err  # no cell ran again
    assert json.loads((swept / "sweep.json").read_text())["cells"] == json.loads(before)["cells"]


_WAIT_PLANNER = """
import numpy as np
from scn_mujoco import PlanarVelocity


class Wait:
    name = "wait"

    def act(self, obs, agents):
        return PlanarVelocity(np.zeros((len(agents), 3)))


def make(scenario, agents, robots, options):
    return Wait()
"""


def test_a_cell_whose_plugin_raises_is_named_and_a_sweep_with_nothing_done_leaves_nothing(
        tmp_path: Path, checkpoints: Path, capsys: pytest.CaptureFixture[str],
        monkeypatch: pytest.MonkeyPatch):
    """The error of a plug-in's own code named no cell; a new sweep whose only cell failed
    left OUT/sweep.json with no cells (a new study that fails leaves nothing)."""
    monkeypatch.chdir(tmp_path)
    (tmp_path / "raiseplug.py").write_text(_WAIT_PLANNER.replace(
        "        return PlanarVelocity", "        raise ValueError('boom')\n        return X"))
    suite = _write_suite(tmp_path / "r.toml", checkpoints, 'max_steps = 5', 'planner = '
                         '["raiseplug:make"]')
    code, _, err = _cli(["sweep", str(suite), "--out", "out/sw", "--workers", "1", "--quiet"],
                        capsys)
    assert code == 1 and err.count("\n") == 1, err
    assert err.startswith("scn-mujoco: error in your code: cell 000_cell: ValueError: boom (at"
                          " raiseplug.py:"), err
    assert not (tmp_path / "out").exists()


def test_a_finished_cell_whose_plugin_or_robot_was_edited_is_refused_not_kept(
        tmp_path: Path, checkpoints: Path, capsys: pytest.CaptureFixture[str],
        monkeypatch: pytest.MonkeyPatch):
    monkeypatch.chdir(tmp_path)
    plugin, robot = tmp_path / "waitplug.py", tmp_path / "bot.xml"
    plugin.write_text(_WAIT_PLANNER)
    robot.write_text((REPO / "assets" / "robots" / "disc.xml").read_text())
    suite = _write_suite(tmp_path / "edit.toml", checkpoints,
                         'max_steps = 20\nplanner = "waitplug:make"\nrobot = "bot.xml"',
                         "seed = [3]")
    argv = ["sweep", str(suite), "--out", "out", "--workers", "1", "--quiet"]
    assert _cli(argv, capsys)[0] == 0
    index = (tmp_path / "out" / "sweep.json").read_bytes()
    plugin.write_text(_WAIT_PLANNER + "# edited\n")
    code, _, err = _cli(argv, capsys)  # (the cell was kept as done, with the old code's results)
    assert code == 2 and err.count("\n") == 1, err
    assert "cell 000_cell:" in err and "other code of the plug-in waitplug:make" in err, err
    plugin.write_text(_WAIT_PLANNER)
    robot.write_text(robot.read_text().replace('size="0.25 0.15" mass="20"',
                                               'size="0.25 0.15" mass="25"', 1))
    code, _, err = _cli(argv, capsys)
    assert code == 2 and "cell 000_cell:" in err and "robot" in err, err
    assert (tmp_path / "out" / "sweep.json").read_bytes() == index
    robot.write_text((REPO / "assets" / "robots" / "disc.xml").read_text())
    code, _, err = _cli(argv, capsys)  # the files as they were: nothing runs again
    assert code == 0 and "cell " not in err, err
    assert (tmp_path / "out" / "sweep.json").read_bytes() == index


def test_every_finished_cell_is_checked_before_any_cell_runs(
        tmp_path: Path, checkpoints: Path, capsys: pytest.CaptureFixture[str],
        monkeypatch: pytest.MonkeyPatch):
    monkeypatch.chdir(tmp_path)
    disc = (REPO / "assets" / "robots" / "disc.xml").read_text()
    for name in ("a.xml", "b.xml"):
        (tmp_path / name).write_text(disc)
    suite = _write_suite(tmp_path / "ab.toml", checkpoints, "max_steps = 20",
                         'robot = ["a.xml", "b.xml"]')
    argv = ["sweep", str(suite), "--out", "out", "--workers", "1", "--quiet"]
    assert _cli(argv, capsys)[0] == 0
    index = (tmp_path / "out" / "sweep.json").read_bytes()
    first, second = sorted((tmp_path / "out" / "cells").iterdir())
    shutil.rmtree(first)  # the first cell is to run again, and the second's robot was edited:
    (tmp_path / "b.xml").write_text(disc.replace('mass="20"', 'mass="25"', 1))
    code, out, err = _cli(argv, capsys)
    assert code == 2 and err.count("\n") == 1 and f"cell {second.name}:" in err, err
    assert not first.exists() and "done" not in out  # (it used to run the first cell, then stop)
    assert (tmp_path / "out" / "sweep.json").read_bytes() == index
    monkeypatch.chdir(tmp_path / "out")  # from another folder: the robot files are not there
    code, _, err = _cli(["sweep", str(suite), "--out", ".", "--workers", "1", "--quiet"], capsys)
    assert code == 2 and err.startswith("scn-mujoco: error: cell 000_robot-a.xml (") and \
        err.endswith("robot=a.xml): robot file a.xml does not exist\n"), err


def _resume_damaged(swept: Path, tmp_path: Path, checkpoints: Path, capsys, damage) -> tuple:
    """Copy the finished sweep, ``damage(out, index_path)`` it, resume it; returns
    (exit code, stderr, index bytes before, index bytes after)."""
    out = tmp_path / "copy"
    shutil.copytree(swept, out)
    index = out / "sweep.json"
    damage(out, index)
    before = index.read_bytes()
    code, _, err = _cli(["sweep", str(_suite(tmp_path, checkpoints)), "--out", str(out),
                         "--quiet"], capsys)
    return code, err, before, index.read_bytes()


def _edit_index(index: Path, edit) -> None:
    data = json.loads(index.read_text())
    edit(data)
    index.write_text(json.dumps(data))  # not as the sweep writes it: any rewrite shows


def test_an_index_holding_nan_is_refused_and_kept(swept: Path, tmp_path: Path,
                                                  checkpoints: Path,
                                                  capsys: pytest.CaptureFixture[str]):
    def damage(out: Path, index: Path) -> None:
        index.write_text(index.read_text().replace('"wall_time_s": ',
                                                   '"wall_time_s": NaN, "x": ', 1))
    code, err, before, after = _resume_damaged(swept, tmp_path, checkpoints, capsys, damage)
    assert code == 2 and err.count("\n") == 1 and "sweep.json is unreadable" in err
    assert after == before  # a NaN index was rewritten (and failed: exit 1)


def test_an_index_whose_cell_record_is_not_an_object_is_refused(
        swept: Path, tmp_path: Path, checkpoints: Path, capsys: pytest.CaptureFixture[str]):
    def damage(out: Path, index: Path) -> None:  # was taken as "not done" and rerun
        _edit_index(index, lambda d: d.update(cells={name: "x" for name in d["cells"]}))
    code, err, before, after = _resume_damaged(swept, tmp_path, checkpoints, capsys, damage)
    assert code == 2 and err.count("\n") == 1 and "sweep.json is unreadable" in err
    assert after == before


def test_a_cell_refused_on_resume_leaves_the_index_byte_for_byte(
        swept: Path, tmp_path: Path, checkpoints: Path, capsys: pytest.CaptureFixture[str]):
    def damage(out: Path, index: Path) -> None:
        _edit_index(index, lambda d: [r.update(done=False) for r in d["cells"].values()])
        config = next((out / "cells").glob("*/config.json"))
        config.write_bytes(config.read_bytes()[:100])
    code, err, before, after = _resume_damaged(swept, tmp_path, checkpoints, capsys, damage)
    assert code == 2 and err.count("\n") == 1 and "config.json is unreadable" in err
    assert after == before


def test_another_suite_into_the_same_out_is_refused(swept: Path, tmp_path: Path,
                                                    checkpoints: Path,
                                                    capsys: pytest.CaptureFixture[str]):
    other = _suite(tmp_path, checkpoints)
    other.write_text(other.read_text().replace("seed = [3, 4]", "seed = [3, 5]"))
    code, _, err = _cli(["sweep", str(other), "--out", str(swept), "--quiet"], capsys)
    assert code == 2 and err.count("\n") == 1 and "holds another suite" in err


def test_dry_run_prints_cells_and_cost_and_writes_nothing(tmp_path: Path, checkpoints: Path,
                                                          capsys: pytest.CaptureFixture[str]):
    suite = _suite(tmp_path, checkpoints)
    code, out, err = _cli(["sweep", str(suite), "--dry-run", "--out", str(tmp_path / "o")],
                          capsys)
    assert code == 0, err
    assert "2 cells" in out and "cell 000_seed-3: evaluate" in out and "--seed 4" in out
    assert "estimated cost: 6 study episodes" in out and "core-hours" in out
    assert not (tmp_path / "o").exists()


MALFORMED = [
    ("[grid\nseed = [1]\n", "not valid TOML"),
    ("[grids]\nseed = [1]\n", "grids: unknown table"),
    ("[grid]\nsede = [1, 2]\n", "grid.sede: evaluate has no --sede option"),
    ("[study]\nscenarios = \"fifty\"\n", "study.scenarios: argument --scenarios: invalid int"),
    ("[grid]\nseed = []\n", "grid.seed: empty list"),
    ("[grid]\nseed = [1, 1]\n", "grid.seed: a value is listed twice"),
    ("[grid]\nout = [\"a\"]\n", "grid.out: set by the sweep command itself"),
    ("[study]\nquiet = true\n", "study.quiet: set by the sweep command itself"),
    ("[grid]\nno_progress = [true, false]\n", "grid.no_progress: set by the sweep command itself"),
    ("[study]\ndry_run = true\n", "study.dry_run: set by the sweep command itself"),
    ("[study]\nseed = 1\n[grid]\nseed = [2]\n", "grid.seed: also set in [study]"),
    ("[sweep]\ntitle = \"x\"\n", "sweep.title: unknown key"),
    ("[study]\nseed = {a = 1}\n", "study.seed: expected a number"),
    ("[[datasets]]\narena = \"atrium\"\nagents = 3\nout = \"a.h5\"\n",
     "datasets[0].experiments: missing"),
    ("[[datasets]]\narena = \"moon\"\nagents = 3\nexperiments = 4\nout = \"a.h5\"\n",
     "datasets[0].arena: unknown arena"),
    ("[[datasets]]\narena = \"atrium\"\nagents = 3\nexperiments = \"4\"\nout = \"a.h5\"\n",
     "datasets[0].experiments: expected int"),
    ("[[datasets]]\narena = \"atrium\"\nagents = 3\nexperiments = 4\nout = \"../a.h5\"\n",
     "datasets[0].out: '../a.h5' must be a file path inside the sweep's --out"),
    ("[[datasets]]\narena = \"atrium\"\nagents = 3\nexperiments = 4\nout = \"/tmp/a.h5\"\n",
     "datasets[0].out: '/tmp/a.h5' must be a file path inside"),
    ("[[datasets]]\narena = \"atrium\"\nagents = 3\nexperiments = 4\nout = \".\"\n",
     "datasets[0].out: '.' must be a file path inside"),
    ("[[datasets]]\narena = \"atrium\"\nagents = 3\nexperiments = 4\nout = \"sweep.json\"\n",
     "datasets[0].out: 'sweep.json' is the sweep's own sweep.json"),
    ("[[datasets]]\narena = \"atrium\"\nagents = 3\nexperiments = 4\nout = \"./a.h5\"\n"
     "[[datasets]]\narena = \"hallway\"\nagents = 3\nexperiments = 4\nout = \"a.h5\"\n",
     "datasets: two entries write the same out path"),
    ("[[datasets]]\narena = \"atrium\"\nagents = 3\nexperiments = 4\nout = \"a.h5\"\n"
     "robot = \"no_such_robot.xml\"\n", "datasets[0].robot: "),
    ("[study]\nagents = 2\n", "--agents values must be at least 3"),
    ("", "grid: the suite declares no cells and no datasets"),
    # counted before any cell is built (10,000 cells took 749 s to refuse or print)
    (f"[grid]\nseed = {list(range(101))}\nscenarios = {list(range(1, 11))}\n",
     "grid: 101 x 10 = 1,010 cells, more than 1,000; split the suite"),
]


@pytest.mark.parametrize(("text", "needle"), MALFORMED)
def test_malformed_suite_is_one_line_exit_2(text: str, needle: str, tmp_path: Path,
                                            capsys: pytest.CaptureFixture[str]):
    suite = tmp_path / "bad.toml"
    suite.write_text(text)
    out = tmp_path / "out"
    code, stdout, err = _cli(["sweep", str(suite), "--out", str(out)], capsys)
    assert code == 2 and err.count("\n") == 1 and err.startswith("scn-mujoco: error: ")
    assert needle in err and str(suite) in err
    assert not out.exists()


def test_dry_run_refuses_a_dataset_robot_that_does_not_fit(tmp_path: Path,
                                                         capsys: pytest.CaptureFixture[str]):
    disc = Path(__file__).resolve().parents[1] / "assets" / "robots" / "disc.xml"
    big = tmp_path / "big.xml"
    big.write_text(disc.read_text().replace('size="0.25 0.15"', 'size="0.9 0.15"'))
    suite = tmp_path / "s.toml"
    suite.write_text(f"[[datasets]]\narena = \"hallway\"\nagents = 3\nexperiments = 4\n"
                     f"out = \"a.h5\"\nrobot = \"{big}\"\n")
    out = tmp_path / "out"
    code, _, err = _cli(["sweep", str(suite), "--out", str(out), "--dry-run"], capsys)
    assert code == 2 and err.count("\n") == 1
    assert "datasets[0].robot: " in err and "footprint" in err, err
    assert not out.exists()
    # a position-actuated robot, which the dataset generator cannot drive: the dry run passed
    # it, and the real run left sweep.json and a .partial behind
    positioned = tmp_path / "pos.xml"
    positioned.write_text(disc.read_text().replace("<motor ", '<position kp="2000" ')
                          .replace("<velocity ", '<position kp="2000" '))
    suite.write_text(suite.read_text().replace(str(big), str(positioned)))
    for extra in (["--dry-run"], []):
        code, _, err = _cli(["sweep", str(suite), "--out", str(out), *extra], capsys)
        assert code == 2 and err.count("\n") == 1, err
        assert "datasets[0].robot: robot pos (" in err and "position actuators" in err, err
        assert not out.exists()


def test_missing_suite_file(tmp_path: Path, capsys: pytest.CaptureFixture[str]):
    code, _, err = _cli(["sweep", str(tmp_path / "none.toml"), "--dry-run"], capsys)
    assert code == 2 and "does not exist" in err and err.count("\n") == 1
    with pytest.raises(ConfigError, match="--out is required"):
        main_args = ["sweep", str(_suite(tmp_path, tmp_path))]
        from scn_mujoco.cli import build_parser

        args = build_parser().parse_args(main_args)
        args.func(args)


@pytest.mark.parametrize("path", sorted((REPO / "examples" / "suites").glob("*.toml")),
                         ids=lambda p: p.name)
def test_example_suites_dry_run(path: Path, capsys: pytest.CaptureFixture[str]):
    try:
        suite = parse_suite(path)
    except ConfigError as exc:
        if "option in this build" in str(exc):  # issue 12/13 options not in this build yet
            pytest.skip(str(exc))
        raise
    assert suite.cells or suite.datasets
    code, out, err = _cli(["sweep", str(path), "--dry-run"], capsys)
    assert code == 0 and "estimated cost" in out


@pytest.mark.parametrize("out", ["afile", ""])
def test_sweep_out_that_cannot_be_a_folder(out: str, tmp_path: Path,
                                           capsys: pytest.CaptureFixture[str]):
    (tmp_path / "afile").write_text("keep")
    target = str(tmp_path / out) if out else ""
    code, _, err = _cli(["sweep", str(_suite(tmp_path, tmp_path)), "--out", target], capsys)
    assert code == 2 and err.count("\n") == 1
    assert ("existing file, not a folder" if out else "--out must not be empty") in err
    assert (tmp_path / "afile").read_text() == "keep"

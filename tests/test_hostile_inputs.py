"""Hostile inputs through the real command line: one clear line, exit 2, nothing half-written.

Every case runs ``python -m scn_mujoco.cli`` in a subprocess inside a scratch folder and checks
the promise of the error boundary: exit code 2, exactly one non-empty stderr line, no
"Traceback", and the scratch folder afterwards exactly as before (nothing new, nothing changed,
no temporary or lock file). The cases are grouped by the classes of issue 13/15: unstable
physics, unbounded work, training settings, output paths, seeds, robots that cannot work, and
other crashes. Property tests (hypothesis) feed arbitrary argument strings to ``run`` and
``dataset generate`` in-process: never a traceback, never an internal error.
"""

from __future__ import annotations

import argparse
import contextlib
import hashlib
import io
import os
import shlex
import shutil
import subprocess
import sys
import threading
from pathlib import Path

import numpy as np
import pytest

ENV = dict(os.environ, MUJOCO_GL=os.environ.get("MUJOCO_GL", "egl"), PYTHONWARNINGS="ignore")
TEMP_MARKS = (".tmp", ".partial", ".lock")


# --- helpers -------------------------------------------------------------------------------------

def cli(args: list[str], cwd: Path, timeout: float = 240) -> subprocess.CompletedProcess:
    """Run ``scn-mujoco ARGS`` in ``cwd`` (a subprocess); returns the completed process."""
    return subprocess.run([sys.executable, "-m", "scn_mujoco.cli", *args], cwd=cwd, env=ENV,
                          capture_output=True, text=True, timeout=timeout)


def tree(root: Path) -> dict[str, str]:
    """Every file and folder under ``root``: relative path -> sha256 (files) or "dir"."""
    out = {}
    for p in sorted(root.rglob("*")):
        rel = str(p.relative_to(root))
        out[rel] = "dir" if p.is_dir() else hashlib.sha256(p.read_bytes()).hexdigest()
    return out


def stderr_lines(proc: subprocess.CompletedProcess) -> list[str]:
    return [line for line in proc.stderr.splitlines() if line.strip()]


def assert_refused(proc: subprocess.CompletedProcess, before: dict[str, str], root: Path,
                   match: str | None = None) -> str:
    """Exit 2, one stderr line without a traceback, ``root`` unchanged; returns the line."""
    lines = stderr_lines(proc)
    assert "Traceback" not in proc.stderr, proc.stderr
    assert proc.returncode == 2, (proc.returncode, proc.stderr)
    assert len(lines) == 1, proc.stderr
    after = tree(root)
    assert after == before, {"new": sorted(set(after) - set(before)),
                             "changed": sorted(k for k in before if after.get(k) != before[k])}
    leftovers = [k for k in after if any(m in Path(k).name for m in TEMP_MARKS)]
    assert not leftovers
    if match is not None:
        assert match in lines[0], lines[0]
    return lines[0]


def in_process(args: list[str], cwd: Path) -> subprocess.CompletedProcess:
    """``main(ARGS)`` in this interpreter, in ``cwd``: the CLI without the interpreter start-up.

    The same boundary as a subprocess, minus what only a fresh process shows (output written
    to the original stderr by C code or logging handlers); each class also has subprocess cases.
    """
    from scn_mujoco.cli import main

    err, out = io.StringIO(), io.StringIO()
    old = Path.cwd()
    os.chdir(cwd)
    try:
        with contextlib.redirect_stderr(err), contextlib.redirect_stdout(out):
            try:
                code = main(args)
            except SystemExit as exc:  # argparse
                code = exc.code if isinstance(exc.code, int) else 2
    finally:
        os.chdir(old)
    return subprocess.CompletedProcess(args, code, out.getvalue(), err.getvalue())


def refused(args: list[str], root: Path, match: str | None = None, timeout: float = 240,
            isolated: bool = True) -> str:
    """Run a hostile command (a subprocess, or in-process when not ``isolated``) and check it."""
    before = tree(root)
    proc = cli(args, root, timeout=timeout) if isolated else in_process(args, root)
    return assert_refused(proc, before, root, match)


def first_only(cases: list) -> list:
    """``pytest.param(case, isolated)``: the first case in a subprocess, the others in-process."""
    return [pytest.param(*(c if isinstance(c, tuple) else (c,)), i == 0) for i, c in
            enumerate(cases)]


# --- robots written for the cases (contract-valid MJCF that cannot work) -------------------------

_ROBOT = """<mujoco model="{name}"><worldbody><body name="base" pos="0 0 0.15">
<joint name="jx" type="slide" axis="1 0 0" {jx}/><joint name="jy" type="slide" axis="0 1 0"/>
<joint name="jz" type="hinge" axis="0 0 1"/>
<geom name="foot" type="cylinder" size="{radius} 0.1" mass="{mass}"/></body></worldbody>
<actuator>{actuators}</actuator></mujoco>
"""
_MOTORS = ('<motor joint="jx" gear="{g}" ctrlrange="-2000 2000"/>'
           '<motor joint="jy" gear="{g}" ctrlrange="-2000 2000"/>')
_VELOCITY = '<velocity joint="jx" kv="{kv}"/><velocity joint="jy" kv="{kv}"/>'
ROBOTS = {
    # class 1: unstable physics (each was a traceback from the warning reader, or NaN)
    "kv_huge": dict(jx="", radius=0.2, mass=10, actuators=_VELOCITY.format(kv="1e12")),
    "negative_damping": dict(jx='damping="-1e4"', radius=0.2, mass=10,
                             actuators=_MOTORS.format(g=1)),
    # stable enough to pass a push test, but tracking 1.2 m/s at up to 2.1 m/s
    "mild_negative_damping": dict(jx='damping="-500"', radius=0.2, mass=10,
                                  actuators=_VELOCITY.format(kv="800")),
    "infinite_mass": dict(jx="", radius=0.2, mass="inf", actuators=_MOTORS.format(g=1)),
    # NaNs are refused before the dry run: MuJoCo reads mass="nan" as "not given"
    "nan_gear": dict(jx="", radius=0.2, mass=10, actuators=_MOTORS.format(g="nan")),
    "nan_kv": dict(jx="", radius=0.2, mass=10, actuators=_VELOCITY.format(kv="nan")),
    "nan_mass": dict(jx="", radius=0.2, mass="nan", actuators=_MOTORS.format(g=1)),
    # class 8: robots that cannot work
    "zero_gear": dict(jx="", radius=0.2, mass=10, actuators=_MOTORS.format(g=0)),
    "huge_mass": dict(jx="", radius=0.2, mass=1e7, actuators=_MOTORS.format(g=1)),
    "radius_3m": dict(jx="", radius=3.0, mass=10, actuators=_MOTORS.format(g=1)),
    "radius_0.6m": dict(jx="", radius=0.6, mass=10, actuators=_MOTORS.format(g=1)),
}
UNSTABLE = ("kv_huge", "negative_damping", "mild_negative_damping", "infinite_mass")
NAN = {"nan_gear": "<motor> (unnamed) has gear NaN", "nan_kv": "<velocity> (unnamed) has kv NaN",
       "nan_mass": "<geom> foot has mass NaN"}
CANNOT_MOVE = ("zero_gear", "huge_mass")
TOO_BIG = ("radius_3m", "radius_0.6m")


@pytest.fixture(scope="module")
def robot_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    d = tmp_path_factory.mktemp("robots")
    for name, fields in ROBOTS.items():
        (d / f"{name}.xml").write_text(_ROBOT.format(name=name, **fields))
    return d


@pytest.fixture(scope="module")
def small_dataset(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A complete 4-experiment hallway dataset of 3 agents (made by the CLI)."""
    d = tmp_path_factory.mktemp("data")
    proc = cli(["dataset", "generate", "--arena", "hallway", "--agents", "3", "--experiments",
                "4", "--out", "x.h5", "--workers", "1", "--no-progress"], d)
    assert proc.returncode == 0, proc.stderr
    return d / "x.h5"


RUN = ["run", "--max-steps", "3"]
GEN = ["dataset", "generate", "--arena", "hallway", "--agents", "3", "--workers", "1",
       "--no-progress"]


# --- class 1 and 8: robots ------------------------------------------------------------------------

@pytest.mark.parametrize("name", sorted(NAN))
def test_robot_with_a_nan_number_is_refused_before_it_runs(name: str, robot_dir: Path,
                                                          tmp_path: Path) -> None:
    line = refused([*RUN, "--robot", str(robot_dir / f"{name}.xml"), "--out", "o"], tmp_path,
                   match=NAN[name])
    assert f"{name}.xml" in line


@pytest.mark.parametrize("name", UNSTABLE + CANNOT_MOVE)
def test_robot_that_cannot_work_is_refused_by_run(name: str, robot_dir: Path,
                                                  tmp_path: Path) -> None:
    line = refused([*RUN, "--robot", str(robot_dir / f"{name}.xml"), "--out", "o"], tmp_path,
                   match="negative damping" if "negative" in name else "fails the dry run")
    assert f"{name}.xml" in line
    assert ("cannot move" in line) == (name in CANNOT_MOVE)


@pytest.mark.parametrize("name", ["kv_huge", "zero_gear"])
def test_robot_that_cannot_work_is_refused_by_dataset_generate(name: str, robot_dir: Path,
                                                               tmp_path: Path) -> None:
    refused([*GEN, "--experiments", "2", "--robot", str(robot_dir / f"{name}.xml"),
             "--out", "d.h5"], tmp_path, match="fails the dry run")


@pytest.mark.parametrize("name", TOO_BIG)
@pytest.mark.parametrize("arena", ["hallway", "atrium"])
def test_robot_too_big_for_the_arena(name: str, arena: str, robot_dir: Path,
                                     tmp_path: Path) -> None:
    isolated = (name, arena) == ("radius_3m", "hallway")
    robot = str(robot_dir / f"{name}.xml")
    refused([*RUN, "--arena", arena, "--robot", robot, "--out", "o"], tmp_path,
            match=f"does not fit the {arena}", isolated=isolated)
    refused(["dataset", "generate", "--arena", arena, "--agents", "3", "--workers", "1",
             "--no-progress", "--experiments", "2", "--robot", robot, "--out", "d.h5"],
            tmp_path, match=f"does not fit the {arena}", isolated=False)


def test_mujoco_compile_refusal_is_one_line(tmp_path: Path) -> None:
    bad = tmp_path / "bad.xml"
    # contract-valid structure, but MuJoCo refuses the negative mass (a multi-line XML error)
    bad.write_text(_ROBOT.format(name="bad", jx="", radius=0.2, mass=-5,
                                 actuators=_MOTORS.format(g=1)))
    refused([*RUN, "--robot", str(bad), "--out", "o"], tmp_path, match="bad.xml")


# --- class 3: unbounded work is refused before it starts ----------------------------------------

@pytest.mark.parametrize("args, match, isolated", first_only([
    ([*GEN, "--experiments", "1000000000", "--out", "d.h5"], "free"),
    ([*GEN, "--experiments", "4", "--workers", "100000", "--out", "d.h5"], "--workers"),
    ([*GEN, "--experiments", "100000", "--chunk-size", "100000000", "--workers", "64",
      "--out", "d.h5"], "memory"),
    (["run", "--agents", "1000000000", "--out", "o"], "agents"),
    (["run", "--max-steps", "1000000000", "--out", "o"], "--max-steps"),
    (["run", "--max-steps", "3", "--fps", "100000", "--video", "v.mp4", "--out", "o"], "--fps"),
    (["run", "--max-steps", "3", "--size", "100000x100000", "--video", "v.mp4", "--out", "o"],
     "--size"),
    (["bench", "sim", "--episodes", "1000000000"], "--episodes"),
    (["evaluate", "--scenarios", "1000000", "--out", "o"], "--scenarios"),
    (["evaluate", "--max-steps", "1000000000", "--out", "o"], "--max-steps"),
    (["bench", "dataset", "--experiments", "1000000000000", "--json", ""], "--experiments"),
    (["bench", "dataset", "--experiments", "2000", "--workers", "1000", "--json", ""],
     "--workers"),
    (["bench", "dataset", "--agents", "1000", "--experiments", "2", "--json", ""],
     "do not fit"),
]), ids=["dataset-experiments", "dataset-workers", "dataset-chunk-memory", "run-agents",
        "run-max-steps", "run-fps", "run-size", "bench-episodes", "evaluate-scenarios",
        "evaluate-max-steps", "bench-dataset-experiments", "bench-dataset-workers",
        "bench-dataset-agents"])
def test_unbounded_work_is_refused_quickly(args: list[str], match: str, isolated: bool,
                                           tmp_path: Path) -> None:
    refused(args, tmp_path, match=match, timeout=60, isolated=isolated)


# --- class 4: training settings (validated before any training) ----------------------------------

@pytest.mark.parametrize("option, value, isolated", first_only([
    ("--lr", "inf"), ("--lr", "nan"), ("--lr", "-1"), ("--max-steps", "-1"), ("--epochs", "0"),
    ("--batch-size", "0"), ("--max-examples", "0"), ("--seed", "-1"), ("--threads", "0"),
    ("--lr", "1e300"), ("--stride", "1000000000000000000000"), ("--device", "tpu"),
]))
def test_training_settings_are_validated(option: str, value: str, isolated: bool,
                                         small_dataset: Path, tmp_path: Path) -> None:
    refused(["train", "--agents", "3", "--dataset", str(small_dataset), "--out", "m.safetensors",
             option, value], tmp_path, match=option, isolated=isolated)


# --- class 6: output paths -----------------------------------------------------------------------

def test_run_out_is_an_existing_file(tmp_path: Path) -> None:
    (tmp_path / "o").write_text("not a folder")
    refused([*RUN, "--out", "o"], tmp_path, match="--out")


@pytest.mark.parametrize("command, isolated", first_only([
    [*RUN, "--out", "/proc/scn-out"],
    ["demo", "--out", "/proc/scn-out"],
    [*GEN, "--experiments", "2", "--out", "/proc/scn.h5"],
    ["evaluate", "--out", "/proc/scn-out"],
    ["bench", "sim", "--episodes", "1", "--json", "/proc/scn.json"],
    ["train", "--agents", "3", "--dataset", "d.h5", "--out", "/proc/m.safetensors"],
    ["model", "evaluate", "--agents", "3", "--dataset", "d.h5", "--json", "/proc/x.json"],
    ["model", "evaluate", "--agents", "3", "--dataset", "d.h5", "--markdown", "/sys/x.md"],
]), ids=["run", "demo", "dataset", "evaluate", "bench", "train", "model-json", "model-md"])
def test_outputs_under_proc_are_refused(command: list[str], isolated: bool,
                                        tmp_path: Path) -> None:
    refused(command, tmp_path, match="/proc" if "/proc" in " ".join(command) else "/sys",
            isolated=isolated)


def test_unwritable_output_folder(tmp_path: Path) -> None:
    if os.geteuid() == 0:
        pytest.skip("root writes through permission bits (the read-only mount is in"
                    " test_full_disk.py)")
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o555)
    try:
        refused([*RUN, "--out", "ro/o"], tmp_path, match="permission")
    finally:
        ro.chmod(0o755)


@pytest.mark.parametrize("option", ["--video", "--rerun"])
def test_bad_video_or_rerun_path_fails_before_out_is_created(option: str, tmp_path: Path) -> None:
    (tmp_path / "afile").write_text("x")
    refused([*RUN, option, "afile/x.out", "--out", "o"], tmp_path, match=option)
    refused([*RUN, option, "/proc/x.out", "--out", "o"], tmp_path, match=option)


def test_robot_for_planners_is_refused_where_every_agent_is_crowd_and_has_its_own(
        tmp_path: Path) -> None:
    refused(["run", "--agents", "3", "--policy", "sf", "--robot", "square", "--crowd-robot",
             "disc", "--out", "o"], tmp_path, match="every agent of --policy sf is a crowd agent",
            isolated=False)
    refused(["run", "--agents", "2", "--policy", "straight", "--crowd-robot", "square", "--out",
             "o"], tmp_path, match="--policy straight has no crowd agent", isolated=False)
    from scn_mujoco.commands.run import add_parser, run_config  # (the two alone: accepted)
    from scn_mujoco.episode import resolve_robots

    parser = argparse.ArgumentParser()
    add_parser(parser.add_subparsers())
    for extra, want in ((["--robot", "square"], "square"), (["--crowd-robot", "square"], "square"),
                        ([], "disc")):
        config = run_config(parser.parse_args(["run", "--agents", "3", "--policy", "sf",
                                               *extra, "--out", "o"]))
        assert [r.name for r in resolve_robots(config, config.policies * 3)] == [want] * 3


@pytest.mark.parametrize("args, match", [
    (["--out", ""], "--out must not be empty"),
    (["--out", "o", "--video", ""], "--video must not be empty"),
    (["--out", "o", "--rerun", " "], "--rerun must not be empty"),
    (["--out", "o", "--fps", "10"], "--fps shapes the video"),
    (["--out", "o", "--size", "320x240", "--camera", "top"], "--camera, --size shape the video"),
    (["--out", "o", "--video", "v.mp4", "--size", "321x241"], "even"),
    (["--out", "o", "--video", "v.mp4", "--size", "2x2"], "16..4096"),
    (["--out", "o", "--video", "v.mp4", "--size", ""], "--size must look like 640x480"),
    (["--out", "  "], "--out must not be empty"),
], ids=["empty-out", "empty-video", "blank-rerun", "fps-no-video", "size-no-video", "odd-size",
        "tiny-size", "empty-size", "blank-out"])
def test_empty_paths_and_video_options_without_a_video(args: list[str], match: str,
                                                        tmp_path: Path) -> None:
    refused([*RUN, *args], tmp_path, match=match, isolated=False)


@pytest.mark.parametrize("command", [
    ["demo"], [*GEN, "--experiments", "2"], ["train", "--agents", "3", "--dataset", "d.h5"]],
    ids=["demo", "dataset", "train"])
def test_empty_out_is_refused(command: list[str], tmp_path: Path) -> None:
    refused([*command, "--out", ""], tmp_path, match="must not be empty", isolated=False)


@pytest.mark.parametrize("side", [".json", ".optim.safetensors"])
def test_train_never_replaces_a_checkpoints_side_file(side: str, small_dataset: Path,
                                                      tmp_path: Path) -> None:
    (tmp_path / f"m{side}").write_text("precious")
    refused(["train", "--agents", "3", "--dataset", str(small_dataset), "--out", "m.safetensors",
             "--epochs", "1"], tmp_path, match=f"m{side} exists", isolated=False)


def test_train_refuses_a_dataset_given_twice_and_a_huge_hidden_size(small_dataset: Path,
                                                                    tmp_path: Path) -> None:
    base = ["train", "--agents", "3", "--out", "m.safetensors"]
    (tmp_path / "link.h5").symlink_to(small_dataset)  # another name for the same file
    refused([*base, "--dataset", str(small_dataset), "--dataset", "link.h5"], tmp_path,
            match="name the same file", isolated=False)
    refused([*base, "--dataset", str(small_dataset), "--hidden", "10000000"], tmp_path,
            match="--hidden must be at most 4,096", isolated=False)


def test_a_file_that_is_not_a_checkpoint_is_named_as_given(small_dataset: Path,
                                                           tmp_path: Path) -> None:
    (tmp_path / "notes.txt").write_text("hello")
    line = refused(["model", "evaluate", "--agents", "3", "--dataset", str(small_dataset),
                    "--checkpoint", "notes.txt"], tmp_path, isolated=False)
    assert "notes.txt is not a checkpoint" in line and "notes.txt.safetensors" not in line


@pytest.mark.parametrize("text", ["[" * 100_000, '{"a": ' + "9" * 5000 + "}"],
                         ids=["nested", "huge-integer"])
def test_a_checkpoint_whose_metadata_is_hostile_json_is_refused(text: str, small_dataset: Path,
                                                                tmp_path: Path) -> None:
    """JSON nested 100,000 deep raised RecursionError, a 5,000-digit integer ValueError."""
    src = Path(__file__).resolve().parents[1] / "assets" / "models"
    shutil.copy(src / "scn_n3_action.safetensors", tmp_path / "m.safetensors")
    (tmp_path / "m.json").write_text(text)
    line = refused(["model", "evaluate", "--agents", "3", "--dataset", str(small_dataset),
                    "--checkpoint", "m.safetensors"], tmp_path, isolated=False)
    assert "m.json is unreadable" in line


@pytest.mark.parametrize("text", ["a = " + "[" * 100_000, "a = " + "{b = " * 100_000],
                         ids=["arrays", "inline-tables"])
def test_a_suite_nested_too_deeply_is_refused(text: str, tmp_path: Path) -> None:
    (tmp_path / "suite.toml").write_text(text)
    refused(["sweep", "suite.toml", "--dry-run"], tmp_path, match="nested too deeply",
            isolated=False)


def test_checkpoint_without_a_model_reading_policy_is_refused(tmp_path: Path) -> None:
    refused([*RUN, "--checkpoint", "m.safetensors", "--out", "o"], tmp_path,
            match="--checkpoint is read by policies that need a model", isolated=False)


def test_evaluate_checkpoint_dir_that_is_a_file(tmp_path: Path) -> None:
    (tmp_path / "m.safetensors").write_text("x")
    refused(["evaluate", "--scenarios", "1", "--checkpoint-dir", "m.safetensors", "--out", "o"],
            tmp_path, match="--checkpoint-dir m.safetensors is not a folder", isolated=False)


def test_run_metrics_name_the_model_the_planner_read(tmp_path: Path) -> None:
    import json

    proc = in_process(["run", "--agents", "2", "--policy", "scn,sf", "--max-steps", "2", "--out",
                       "o"], tmp_path)
    assert proc.returncode == 0, proc.stderr
    used = json.loads((tmp_path / "o" / "metrics.json").read_text())["checkpoint"]
    models = Path(__file__).resolve().parents[1] / "assets" / "models"
    shipped = models / "scn_n2_action.safetensors"
    assert Path(used["path"]).resolve() == shipped
    assert used["sha256"] == hashlib.sha256(shipped.read_bytes()).hexdigest()


def test_second_run_into_a_run_folder_needs_overwrite(tmp_path: Path) -> None:
    first = cli([*RUN, "--out", "o"], tmp_path)
    assert first.returncode == 0, first.stderr
    refused([*RUN, "--seed", "1", "--out", "o"], tmp_path, match="--overwrite")
    again = cli([*RUN, "--seed", "1", "--out", "o", "--overwrite"], tmp_path)
    assert again.returncode == 0, again.stderr
    with np.load(tmp_path / "o" / "trajectory.npz") as z:
        assert int(z["seed"]) == 1


def test_concurrent_runs_into_one_out_are_refused_by_a_lock(tmp_path: Path) -> None:
    from scn_mujoco.locking import output_lock

    with output_lock(tmp_path / "o"):
        before = {k: v for k, v in tree(tmp_path).items() if not k.endswith(".lock")}
        proc = cli([*RUN, "--out", "o"], tmp_path)
        lines = stderr_lines(proc)
        assert proc.returncode == 2 and len(lines) == 1 and "another" in lines[0], proc.stderr
        assert {k: v for k, v in tree(tmp_path).items() if not k.endswith(".lock")} == before
    assert not (tmp_path / "o.lock").exists()


def _umask() -> int:
    old = os.umask(0)
    os.umask(old)
    return old


def test_outputs_follow_the_umask(tmp_path: Path) -> None:
    proc = cli([*RUN, "--rerun", "r.rrd", "--out", "o"], tmp_path)
    assert proc.returncode == 0, proc.stderr
    mask = _umask()
    for p in [*(tmp_path / "o").iterdir(), tmp_path / "r.rrd"]:
        assert p.stat().st_mode & 0o777 == 0o666 & ~mask, p
    from scn_mujoco.study.config import write_json_atomic

    write_json_atomic(tmp_path / "report.json", {"a": 1})  # the study's config and report
    assert (tmp_path / "report.json").stat().st_mode & 0o777 == 0o666 & ~mask


# --- class 7: seeds ------------------------------------------------------------------------------

@pytest.mark.parametrize("value", ["-1", str(2**63), str(2**64), "1.5", "x"])
@pytest.mark.parametrize("command", [
    [*RUN, "--out", "o"], ["demo", "--out", "o"], [*GEN, "--experiments", "2", "--out", "d.h5"],
    ["evaluate", "--out", "o"], ["train", "--agents", "3", "--dataset", "DATA",
                                 "--out", "m.safetensors"],
], ids=["run", "demo", "dataset", "evaluate", "train"])
def test_seeds_outside_the_63_bit_range(command: list[str], value: str, small_dataset: Path,
                                        tmp_path: Path) -> None:
    if value in ("1.5", "x") and command[0] != "run":
        pytest.skip("non-integer seeds: one command suffices (argparse types are shared)")
    command = [str(small_dataset) if a == "DATA" else a for a in command]
    refused([*command, "--seed", value], tmp_path, match="--seed",
            isolated=(command[0], value) in (("run", "-1"), ("dataset", str(2**64))))


def test_largest_seed_runs(tmp_path: Path) -> None:
    proc = cli([*RUN, "--seed", str(2**63 - 1), "--out", "o"], tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert (tmp_path / "o" / "trajectory.npz").is_file()


# --- class 9: other crashes ----------------------------------------------------------------------

def test_run_with_one_agent_prints_its_summary(tmp_path: Path) -> None:
    proc = cli(["run", "--agents", "1", "--max-steps", "5", "--out", "o"], tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert "1 agents" in proc.stdout or "1 agent" in proc.stdout
    assert (tmp_path / "o" / "metrics.json").is_file()


@pytest.mark.parametrize("bench", ["sim", "planner"])
def test_bench_with_zero_episodes(bench: str, tmp_path: Path) -> None:
    refused(["bench", bench, "--episodes", "0"], tmp_path, match="--episodes")


def test_dataset_info_on_out_of_range_tokens(small_dataset: Path, tmp_path: Path) -> None:
    import h5py

    bad = tmp_path / "bad.h5"
    bad.write_bytes(small_dataset.read_bytes())
    with h5py.File(bad, "r+") as f:
        status = f["label_status"][()]
        tokens = f["label_tokens"][()]
        tokens[status == 1, 0] = 7  # n = 3 has tokens -2..2
        f["label_tokens"][...] = tokens
    refused(["dataset", "info", "bad.h5"], tmp_path, match="bad.h5")


def test_dataset_info_on_a_missing_or_foreign_file(tmp_path: Path) -> None:
    (tmp_path / "junk.h5").write_bytes(b"\x89HDF\r\n\x1a\n" + b"\0" * 100)
    refused(["dataset", "info", "junk.h5"], tmp_path, match="junk.h5")
    refused(["dataset", "info", "missing.h5"], tmp_path, match="missing.h5")


@pytest.mark.parametrize("command", [
    ["dataset", "info", "{data}", "--stride", "9223372036854775808"],
    ["model", "evaluate", "--agents", "3", "--dataset", "{data}", "--stride",
     "1000000000000000000000"],
])
def test_a_huge_stride_is_refused(command: list[str], small_dataset: Path,
                                  tmp_path: Path) -> None:
    args = [c.format(data=small_dataset) for c in command]
    refused(args, tmp_path, match="--stride", isolated=False)


def test_folders_and_devices_given_as_input_files_are_named_so(small_dataset: Path,
                                                               tmp_path: Path) -> None:
    (tmp_path / "dir.xml").mkdir()
    (tmp_path / "data").mkdir()
    refused([*RUN, "--robot", "dir.xml", "--out", "o"], tmp_path,
            match="dir.xml is not a regular file")
    refused(["dataset", "info", "data"], tmp_path, match="data: not a dataset file",
            isolated=False)
    refused(["sweep", "/dev/zero", "--dry-run"], tmp_path, match="not a regular file",
            isolated=False)
    pipes = tmp_path.parent / f"{tmp_path.name}-pipes"  # outside the checked tree (a FIFO
    pipes.mkdir()                                       # would block reading it)
    os.mkfifo(pipes / "suite.toml")
    refused(["sweep", str(pipes / "suite.toml"), "--dry-run"], tmp_path,
            match="not a regular file", isolated=False)
    (tmp_path / "big.toml").write_text("# " + "x" * (1 << 20) + "\n")
    refused(["sweep", "big.toml", "--dry-run"], tmp_path, match="at most", isolated=False)


def test_a_sweep_whose_dataset_cannot_fit_writes_nothing(tmp_path: Path) -> None:
    (tmp_path / "s.toml").write_text(
        '[sweep]\nname = "big"\n'
        '[[datasets]]\narena = "atrium"\nagents = 2\nexperiments = 1000000000000\n'
        'out = "x.h5"\n')
    refused(["sweep", "s.toml", "--dry-run", "--out", "sw"], tmp_path,
            match="datasets[0] (x.h5)", isolated=False)
    line = refused(["sweep", "s.toml", "--out", "sw", "--workers", "1", "--quiet"], tmp_path,
                   isolated=False)
    assert "needs" in line and "free" in line and not (tmp_path / "sw").exists()
    # two datasets that each fit but not together
    from scn_mujoco.training.generate import FILE_OVERHEAD, file_bytes
    from scn_mujoco.validation import free_disk_bytes

    each = file_bytes(2, 1000) + FILE_OVERHEAD
    count = int(0.6 * free_disk_bytes(tmp_path) / each * 1000)
    entry = '[[datasets]]\narena = "atrium"\nagents = 2\nexperiments = {}\nout = "{}"\n'
    (tmp_path / "two.toml").write_text('[sweep]\nname = "two"\n' + entry.format(count, "a.h5")
                                       + entry.format(count, "b.h5"))
    line = refused(["sweep", "two.toml", "--dry-run", "--out", "sw"], tmp_path, isolated=False)
    assert "need" in line and "together" in line, line


@pytest.mark.parametrize("option, value", [
    ("--lambda", "0.5,,0.6"), ("--lambda", "0.6,"), ("--agents", "3,,4"),
    ("--planner", "scn,,straight"), ("--arrived", "leave,"),
])
def test_empty_list_items_are_refused(option: str, value: str, tmp_path: Path) -> None:
    refused(["evaluate", option, value, "--scenarios", "1", "--out", "o"], tmp_path,
            match=option, isolated=False)


def test_refusals_say_what_to_pass(small_dataset: Path, tmp_path: Path) -> None:
    refused(["train", "--agents", "3", "--dataset", f"{small_dataset},{small_dataset}", "--out",
             "m.safetensors"], tmp_path,
            match="no such dataset file (for several files repeat the option: --dataset A.h5"
                  " --dataset B.h5)", isolated=False)
    shutil.copy(Path(__file__).resolve().parents[1] / "assets" / "robots" / "square.xml",
                tmp_path / "sq.xml")
    made = in_process([*GEN, "--experiments", "4", "--chunk-size", "2", "--max-chunks", "1",
                       "--robot", "sq.xml", "--out", "r.h5"], tmp_path)
    assert made.returncode == 0, made.stderr
    before = (tmp_path / "r.h5.partial").read_bytes()
    proc = in_process([*GEN, "--experiments", "4", "--chunk-size", "2", "--out", "r.h5",
                       "--resume"], tmp_path)
    lines = stderr_lines(proc)
    assert proc.returncode == 2 and len(lines) == 1, proc.stderr
    assert lines[0].endswith("pass --robot sq.xml)"), lines[0]  # (it said only "differs")
    assert (tmp_path / "r.h5.partial").read_bytes() == before


def test_model_evaluate_never_writes_onto_its_inputs_or_twice(small_dataset: Path,
                                                              tmp_path: Path) -> None:
    (tmp_path / "keep.json").write_text("precious\n")
    base = ["model", "evaluate", "--agents", "3", "--dataset", str(small_dataset)]
    refused([*base, "--json", "keep.json", "--markdown", "keep.json"], tmp_path,
            match="name the same file", isolated=False)
    refused([*base, "--json", str(small_dataset)], tmp_path, match="name the same file",
            isolated=False)
    # a checkpoint is three files: the report beside it as A.json replaced its description
    from scn_mujoco.training.checkpoint import default_checkpoint_path

    (tmp_path / "ck").mkdir()
    for kind in (True, False):
        shipped = default_checkpoint_path(3, with_action=kind)
        for src in (shipped, shipped.with_suffix(".json")):
            shutil.copy(src, tmp_path / "ck" / src.name.replace("scn_n3_", ""))
    own = [*base, "--checkpoint", "ck/action.safetensors"]
    refused([*own, "--json", "ck/action.json"], tmp_path,
            match="--checkpoint's description ck/action.json and --json ck/action.json name"
                  " the same file", isolated=False)
    refused([*own, "--markdown", "ck/action.optim.safetensors"], tmp_path,
            match="--checkpoint's optimizer state", isolated=False)
    refused([*own, "--context-checkpoint", "ck/context.safetensors", "--json",
             "ck/context.json"], tmp_path, match="--context-checkpoint's description",
            isolated=False)
    refused([*base, "--json", str(default_checkpoint_path(3, with_action=False)
                                  .with_suffix(".json"))],
            tmp_path, match="--context-checkpoint's description", isolated=False)


_RAISES_IN_ACT = """
class Boom:
    name = "boom"

    def act(self, obs, agents):
        raise RuntimeError("boom in act")


def make(scenario, agents, robots, options):
    return Boom()
"""


def test_a_plugin_error_in_a_worker_names_the_plugins_file(tmp_path: Path) -> None:
    (tmp_path / "boomplug.py").write_text(_RAISES_IN_ACT)
    proc = cli(["evaluate", "--agents", "3", "--scenarios", "2", "--max-steps", "5",
                "--workers", "2", "--quiet", "--planner", "boomplug:make", "--out", "o"],
               tmp_path)
    lines = stderr_lines(proc)
    assert proc.returncode == 1 and len(lines) == 1 and "Traceback" not in proc.stderr
    assert lines[0].startswith("scn-mujoco: error in your code: RuntimeError: boom in act"
                               " (at boomplug.py:6)"), lines[0]  # its raise line
    assert not (tmp_path / "o").exists()


_BROKEN_FACTORIES = """
class Planner:
    name = "p"

    def act(self, obs, agents):
        return None


class Nameless:
    def act(self, obs, agents):
        return None


def returns_class(scenario, agents, robots, options):
    return Planner


def returns_nameless(scenario, agents, robots, options):
    return Nameless()


def returns_nothing(scenario, agents, robots, options):
    return None


def raises(scenario, agents, robots, options):
    raise ValueError("no map for " + str(len(agents)) + " agents")


class OneArgument:
    name = "one"

    def act(self, obs):
        return None


class NotCallable:
    name = "five"
    act = 5


def returns_one_argument(scenario, agents, robots, options):
    return OneArgument()


def returns_not_callable(scenario, agents, robots, options):
    return NotCallable()


class NumberName:
    name = 42

    def act(self, obs, agents):
        return None


def returns_number_name(scenario, agents, robots, options):
    return NumberName()
"""


@pytest.mark.parametrize(("factory", "match"), [
    ("returns_class", "its factory returned the class Planner, not an instance of it"),
    ("returns_nameless", "returned a Nameless, not a Policy (an object with a name and"
                         " act(obs, agents)): it has no name"),
    ("returns_nothing", "it has no name and no act(obs, agents) method"),
    ("raises", "failed to build: ValueError: no map for 1 agents (at brokenfac.py:27)"),
    ("returns_one_argument", "OneArgument.act(obs) cannot be called as act(obs, agents)"),
    ("returns_not_callable", "returned a NotCallable, not a Policy (an object with a name and"
                             " act(obs, agents)): it has no act(obs, agents) method"),
    ("returns_number_name", "its NumberName.name is 42, not a non-empty string"),
])
def test_a_broken_factory_is_named_in_one_line(factory: str, match: str, tmp_path: Path) -> None:
    (tmp_path / "brokenfac.py").write_text(_BROKEN_FACTORIES)
    refused(["run", "--agents", "3", "--policy", f"brokenfac:{factory},sf,sf", "--max-steps", "3",
             "--out", "o"],
            tmp_path, match=match)


def test_a_plugin_given_as_a_file_or_not_on_the_path_says_how_to_import_it(
        tmp_path: Path) -> None:
    (tmp_path / "sub").mkdir()
    (tmp_path / "sub" / "elsewhere.py").write_text(_BROKEN_FACTORIES)
    refused(["run", "--agents", "3", "--policy", "sub/elsewhere.py:raises,sf,sf", "--out", "o"],
            tmp_path,
            match="give the module's import name, not its file")
    refused(["run", "--agents", "3", "--policy", "elsewhere:raises,sf,sf", "--out", "o"], tmp_path,
            match="No module named 'elsewhere' (it must be importable from the current folder"
                  " or from PYTHONPATH)", isolated=False)


def test_where_the_error_was_raised_decides_whose_it_is(monkeypatch: pytest.MonkeyPatch) -> None:
    import types

    from scn_mujoco import sim
    from scn_mujoco.errors import user_code_frame

    ours = (sim.__file__, 296)
    script, plugin = ("/home/u/run_it.py", 3), ("/home/u/plans/wait_go.py", 12)
    library = (np.__file__, 40)  # (site-packages)
    assert user_code_frame([script, ours, plugin]) == plugin
    assert user_code_frame([script, ours, plugin, library]) == plugin  # a library it called
    assert user_code_frame([script, ours, plugin, ours]) is None  # the project's own bug
    assert user_code_frame([script, ours]) is None and user_code_frame([script, plugin]) is None
    # a distribution's module outside site-packages (pip --target, editable) is a library
    fake = types.ModuleType("numpy._elsewhere")
    fake.__file__ = "/opt/deps/numpy/_elsewhere.py"
    monkeypatch.setitem(sys.modules, "numpy._elsewhere", fake)
    assert user_code_frame([script, ours, (fake.__file__, 5)]) is None
    assert user_code_frame([script, ours, plugin, (fake.__file__, 5)]) == plugin


_OPENS_A_MISSING_FILE = _RAISES_IN_ACT.replace('raise RuntimeError("boom in act")',
                                               'open("/nonexistent/plan.txt")')


def test_an_os_error_in_act_is_the_plugins_too(tmp_path: Path) -> None:
    (tmp_path / "osplug1.py").write_text(_OPENS_A_MISSING_FILE)
    proc = in_process(["run", "--agents", "3", "--policy", "osplug1:make,sf,sf", "--max-steps",
                       "5", "--out", "o"], tmp_path)
    lines = stderr_lines(proc)
    assert proc.returncode == 1 and len(lines) == 1, proc.stderr
    assert lines[0].startswith("scn-mujoco: error in your code: FileNotFoundError:") and \
        "(at osplug1.py:6)" in lines[0], lines[0]


_UNPRINTABLE_IN_ACT = _RAISES_IN_ACT.replace(
    'raise RuntimeError("boom in act")', 'raise Unprintable()').replace(
    "class Boom:", "class Unprintable(Exception):\n    def __str__(self):\n"
    "        raise TypeError('no')\n\n\nclass Boom:")
_EXITS_IN_ACT = _RAISES_IN_ACT.replace('raise RuntimeError("boom in act")', "raise SystemExit(0)")
_SCN_ERROR_IN_ACT = "from scn_mujoco import ScnError\n" + _RAISES_IN_ACT.replace(
    'raise RuntimeError("boom in act")', 'raise ScnError("my planner gave up")')


@pytest.mark.parametrize(("module", "source", "start"), [  # (one module name each: in-process)
    ("oddplug1", _UNPRINTABLE_IN_ACT,
     "scn-mujoco: error in your code: Unprintable: <Unprintable whose message cannot be shown>"
     " (at "),
    ("oddplug2", _EXITS_IN_ACT, "scn-mujoco: error in your code: SystemExit: 0 (at "),
    ("oddplug3", _SCN_ERROR_IN_ACT,  # (not "error: ..." and exit 2 as if the input were bad)
     "scn-mujoco: error in your code: ScnError: my planner gave up (at "),
])
def test_an_unprintable_error_or_a_system_exit_in_act_is_the_plugins(
        module: str, source: str, start: str, tmp_path: Path) -> None:
    (tmp_path / f"{module}.py").write_text(source)
    proc = in_process(["run", "--agents", "3", "--policy", f"{module}:make,sf,sf", "--max-steps",
                       "5", "--out", "o"], tmp_path)
    lines = stderr_lines(proc)
    assert proc.returncode == 1 and len(lines) == 1, (proc.returncode, proc.stderr)
    assert lines[0].startswith(start) and f"{module}.py:" in lines[0], lines[0]
    assert not (tmp_path / "o").exists()


@pytest.mark.parametrize(("module", "source", "start", "workers"), [
    # (a worker that exits was lost by the pool, which then waited for its task for ever)
    ("exitplug", _EXITS_IN_ACT, "scn-mujoco: error in your code: SystemExit: 0 (at exitplug.py:",
     "2"),
    # (the worker's wrapper dropped the traceback: "error: ... scenario 0: ..." and exit 2)
    ("scnplug", _SCN_ERROR_IN_ACT,
     "scn-mujoco: error in your code: ScnError: my planner gave up (at scnplug.py:", "1"),
])
def test_a_system_exit_or_scn_error_in_act_is_the_plugins_in_a_study_too(
        module: str, source: str, start: str, workers: str, tmp_path: Path) -> None:
    (tmp_path / f"{module}.py").write_text(source)
    proc = cli(["evaluate", "--agents", "3", "--scenarios", "2", "--max-steps", "5",
                "--workers", workers, "--quiet", "--planner", f"{module}:make", "--out", "o"],
               tmp_path, timeout=180)
    lines = stderr_lines(proc)
    assert proc.returncode == 1 and len(lines) == 1, (proc.returncode, proc.stderr)
    assert lines[0].startswith(start), lines[0]
    assert not (tmp_path / "o").exists()


def test_a_plugin_module_refusing_its_set_up_with_scn_error_is_bad_input(tmp_path: Path) -> None:
    (tmp_path / "setupplug.py").write_text(
        "from scn_mujoco import ScnError\n\nraise ScnError('set MY_PLANNER_HOME first')\n")
    refused(["run", "--agents", "3", "--policy", "setupplug:make,sf,sf", "--out", "o"], tmp_path,
            match="scn-mujoco: error: policy plug-in 'setupplug:make': set MY_PLANNER_HOME first",
            isolated=False)


def test_a_factory_refusing_its_options_with_scn_error_is_bad_input(tmp_path: Path) -> None:
    (tmp_path / "optplug.py").write_text(
        "from scn_mujoco import ScnError\n\n\ndef make(scenario, agents, robots, options):\n"
        "    raise ScnError('unknown option gain')\n")
    refused(["run", "--agents", "3", "--policy", "optplug:make,sf,sf", "--out", "o"], tmp_path,
            match="scn-mujoco: error: policy 'optplug:make': unknown option gain",
            isolated=False)


def test_a_relative_module_path_is_refused_in_one_line(tmp_path: Path) -> None:
    refused(["run", "--agents", "3", "--policy", ".rel:make,sf,sf", "--out", "o"], tmp_path,
            match="a relative module path needs a package to be relative to", isolated=False)


def test_a_closed_stdout_is_not_an_error(tmp_path: Path) -> None:
    make = in_process([*GEN, "--experiments", "2", "--out", "d.h5"], tmp_path)
    assert make.returncode == 0, make.stderr
    proc = subprocess.run(f"{shlex.quote(sys.executable)} -m scn_mujoco.cli dataset info d.h5"
                          " >&-", shell=True, cwd=tmp_path, env=ENV, capture_output=False,
                          stderr=subprocess.PIPE, text=True, timeout=240)
    assert proc.returncode == 0 and "Traceback" not in proc.stderr, proc.stderr


def test_an_error_in_act_names_the_users_line_and_debug_drops_its_hint(tmp_path: Path) -> None:
    (tmp_path / "boomplug1.py").write_text(_RAISES_IN_ACT)
    args = ["run", "--agents", "3", "--policy", "boomplug1:make,sf,sf", "--max-steps", "5",
            "--out", "o"]
    proc = cli(args, tmp_path)
    lines = stderr_lines(proc)
    assert proc.returncode == 1 and len(lines) == 1, proc.stderr
    assert lines[0] == ("scn-mujoco: error in your code: RuntimeError: boom in act (at"
                        " boomplug1.py:6); run again with --debug for the traceback"), lines[0]
    proc = cli(["--debug", *args], tmp_path)
    assert proc.returncode == 1 and "Traceback" in proc.stderr
    assert stderr_lines(proc)[-1].endswith("(at boomplug1.py:6)"), proc.stderr


def test_a_broken_partial_generation_is_refused_in_one_line(tmp_path: Path) -> None:
    import h5py

    base = [*GEN, "--experiments", "4", "--chunk-size", "2"]
    (tmp_path / "e.h5.partial").write_bytes(b"")  # an empty file: not made an HDF5 one
    proc = in_process([*base, "--out", "e.h5", "--resume"], tmp_path)
    lines = stderr_lines(proc)
    assert proc.returncode == 2 and len(lines) == 1 and "not an HDF5 file" in lines[0], lines
    assert (tmp_path / "e.h5.partial").stat().st_size == 0 and not (tmp_path / "e.h5").exists()
    made = in_process([*base, "--out", "c.h5", "--max-chunks", "1"], tmp_path)
    assert made.returncode == 0, made.stderr
    with h5py.File(tmp_path / "c.h5.partial", "r+") as f:
        f.attrs["chunk_size"] = 0
    proc = in_process([*base, "--out", "c.h5", "--resume"], tmp_path)
    lines = stderr_lines(proc)
    assert proc.returncode == 2 and len(lines) == 1, proc.stderr
    assert "attribute 'chunk_size' should be an integer in [1, 4], holds 0" in lines[0], lines[0]


def test_a_partial_with_garbage_metadata_is_refused_not_hung_on(tmp_path: Path,
                                                                 monkeypatch) -> None:
    """Bytes 3000-6000 of this partial overwritten make h5py's attribute read loop for ever
    (found by a fuzz); the resume reads them in a child process it can kill."""
    import scn_mujoco.training.dataset as dataset

    base = ["dataset", "generate", "--arena", "atrium", "--agents", "3", "--seed", "1",
            "--workers", "1", "--no-progress", "--experiments", "8", "--chunk-size", "2",
            "--out", "g.h5"]
    made = in_process([*base, "--max-chunks", "1"], tmp_path)
    assert made.returncode == 0, made.stderr
    partial = tmp_path / "g.h5.partial"
    raw = bytearray(partial.read_bytes())
    raw[3000:6000] = b"\xff" * 3000
    partial.write_bytes(bytes(raw))
    monkeypatch.setattr(dataset, "PROBE_TIMEOUT_S", 5.0)
    proc = in_process([*base, "--resume"], tmp_path)
    lines = stderr_lines(proc)
    assert proc.returncode == 2 and len(lines) == 1, proc.stderr
    assert "g.h5.partial" in lines[0] and ("corrupt" in lines[0] or "cannot be read" in lines[0])
    assert partial.read_bytes() == bytes(raw) and not (tmp_path / "g.h5").exists()


@pytest.fixture(scope="module")
def garbage_metadata_dataset(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A complete dataset whose bytes 3000-6000 are garbage: h5py's attribute read of this
    file loops for ever (checked: `dataset info` on it spun until killed before the probe)."""
    d = tmp_path_factory.mktemp("garbage")
    proc = cli(["dataset", "generate", "--arena", "atrium", "--agents", "3", "--seed", "1",
                "--workers", "1", "--no-progress", "--experiments", "8", "--chunk-size", "2",
                "--out", "g.h5"], d)
    assert proc.returncode == 0, proc.stderr
    raw = bytearray((d / "g.h5").read_bytes())
    raw[3000:6000] = b"\xff" * 3000
    (d / "bad.h5").write_bytes(bytes(raw))
    (d / "g.h5").unlink()
    return d / "bad.h5"


@pytest.mark.parametrize("args", [
    ["dataset", "info", "bad.h5"],
    ["train", "--agents", "3", "--dataset", "bad.h5", "--out", "m.safetensors"],
    ["model", "evaluate", "--agents", "3", "--dataset", "bad.h5", "--json", "r.json"],
], ids=["dataset-info", "train", "model-evaluate"])
def test_readers_refuse_a_dataset_with_garbage_metadata_instead_of_hanging(
        args: list[str], garbage_metadata_dataset: Path, tmp_path: Path) -> None:
    """Every command that reads a finished dataset probes it in a child process first; run
    here with a 5 s probe limit, in a subprocess killed after 120 s should that ever hang."""
    (tmp_path / "bad.h5").write_bytes(garbage_metadata_dataset.read_bytes())
    code = ("import sys; import scn_mujoco.training.dataset as d; d.PROBE_TIMEOUT_S = 5.0\n"
            "from scn_mujoco.cli import main; sys.exit(main(sys.argv[1:]))")
    before = tree(tmp_path)
    proc = subprocess.run([sys.executable, "-c", code, *args], cwd=tmp_path, env=ENV,
                          capture_output=True, text=True, timeout=120)
    line = assert_refused(proc, before, tmp_path)
    assert "bad.h5" in line and ("corrupt" in line or "cannot be read" in line), line


def test_train_on_all_labelled_status(small_dataset: Path, tmp_path: Path) -> None:
    """label_status all 1, including windows past each experiment's end (was examples.py:135).

    The windows past an experiment's end are not examples under any window rule, so training
    may go on with the real ones; what it may not do is crash.
    """
    import h5py

    bad = tmp_path / "bad.h5"
    bad.write_bytes(small_dataset.read_bytes())
    with h5py.File(bad, "r+") as f:
        f["label_status"][...] = 1
    proc = cli(["train", "--agents", "3", "--dataset", "bad.h5", "--out", "m.safetensors",
                "--epochs", "1", "--batch-size", "64"], tmp_path)
    assert "Traceback" not in proc.stderr and proc.returncode in (0, 2), proc.stderr
    if proc.returncode == 2:
        assert stderr_lines(proc)[-1].startswith("scn-mujoco: error:")
    else:  # checkpoints follow the umask too (mkstemp alone would make them 0600)
        mask = _umask()
        for p in tmp_path.glob("m*"):
            assert p.stat().st_mode & 0o777 == 0o666 & ~mask, p


@pytest.mark.parametrize("value", [np.inf, 1e300, np.nan])
def test_a_position_no_generator_writes_is_refused_naming_the_sample(
        value: float, small_dataset: Path, tmp_path: Path) -> None:
    """inf and 1e300 inside an experiment were numpy overflow warnings, then 'inputs hold
    non-finite values' naming no file from train and a report from model evaluate."""
    import h5py

    bad = tmp_path / "bad.h5"
    bad.write_bytes(small_dataset.read_bytes())
    with h5py.File(bad, "r+") as f:
        f["positions"][1, :, :, 0] = value  # step 1 of experiment 0, every agent
    for args in (["train", "--agents", "3", "--dataset", "bad.h5", "--out", "m.safetensors",
                  "--epochs", "1", "--threads", "1"],
                 ["model", "evaluate", "--agents", "3", "--dataset", "bad.h5", "--split", "all",
                  "--no-progress"]):
        line = refused(args, tmp_path, isolated=False,
                       match="experiment 0, agent 0, step 1 is at")
        assert "bad.h5" in line and "not a dataset this program wrote" in line


def test_two_simultaneous_resumes_of_one_dataset(tmp_path: Path) -> None:
    args = [*GEN, "--experiments", "6", "--chunk-size", "2", "--out", "d.h5", "--resume"]
    procs: list[subprocess.CompletedProcess] = []
    threads = [threading.Thread(target=lambda: procs.append(cli(args, tmp_path)))
               for _ in range(2)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    codes = sorted(p.returncode for p in procs)
    assert "Traceback" not in "".join(p.stderr for p in procs)
    assert codes in ([0, 0], [0, 2]), [p.stderr for p in procs]
    for p in procs:
        if p.returncode == 2:
            assert len(stderr_lines(p)) == 1 and "another" in p.stderr
    assert sorted(os.listdir(tmp_path)) == ["d.h5"]
    done = cli(["dataset", "info", "d.h5"], tmp_path)
    assert done.returncode == 0 and "| all | 6 |" in done.stdout, done.stdout + done.stderr


# --- the boundary itself -------------------------------------------------------------------------

def test_a_refused_study_leaves_no_folder_made_for_its_out(tmp_path: Path) -> None:
    refused(["evaluate", "--agents", "3", "--scenarios", "1", "--checkpoint-dir", "nomodels",
             "--out", "new/parent/x"], tmp_path, match="--checkpoint-dir nomodels does not exist",
            isolated=False)


def test_a_reader_that_leaves_early_stops_the_command_quietly(small_dataset: Path) -> None:
    proc = subprocess.Popen([sys.executable, "-m", "scn_mujoco.cli", "dataset", "info",
                             str(small_dataset)], env=ENV, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE)
    proc.stdout.close()  # (as `| head` does before the table is written)
    err = proc.stderr.read().decode()
    assert proc.wait(timeout=120) == 141 and err == "", err


def test_a_worker_that_dies_ends_the_pool_in_one_error_not_a_hang() -> None:
    """multiprocessing.Pool replaced a dead worker and waited for its lost task forever (a
    plug-in's os._exit or SIGKILL hung ``evaluate --workers 2``, and so would the
    out-of-memory killer a dataset's worker)."""
    from scn_mujoco.backend import BackendError, process_map

    assert list(process_map(abs, [-1, -2, -3], 2)) == [1, 2, 3]
    assert sorted(process_map(abs, [-1, -2, -3], 2, ordered=False)) == [1, 2, 3]
    with pytest.raises(BackendError, match=r"a worker process died while running a task \(exit"
                                           r" code [34]"):
        list(process_map(os._exit, [3, 4], 2))
    # A consumer that stops early, while workers send results of megabytes, returns at once
    # (killed mid-send, a worker left the pool's reader waiting for ever), and a result is let
    # go once yielded (every one was kept until the end).
    results = process_map(np.ones, [4_000_000] * 6, 2)
    assert next(results).shape == (4_000_000,)
    results.close()


def _study_with_plugin(root: Path, head: str, act: str) -> subprocess.CompletedProcess:
    """``evaluate --workers 2`` in ``root`` with the plug-in ``plug:make`` whose ``act`` is
    the one line ``act`` (``head``: the module's first lines)."""
    (root / "plug.py").write_text(
        f"{head}\n\n\nclass P:\n    name = 'p'\n\n    def act(self, obs, agents):\n"
        f"        {act}\n\n\ndef make(scenario, agents, robots, options):\n    return P()\n")
    return cli(["evaluate", "--agents", "3", "--scenarios", "2", "--planner", "plug:make",
                "--workers", "2", "--max-steps", "10", "--quiet", "--out", "study"], root,
               timeout=200)


def test_a_study_whose_plugin_kills_its_worker_ends_with_one_line(tmp_path: Path) -> None:
    proc = _study_with_plugin(tmp_path, "import os", "os._exit(7)")
    assert proc.returncode == 2, proc.stderr
    assert proc.stderr.strip().splitlines() == [
        "scn-mujoco: error: a worker process died while running a task (exit code 7: a signal"
        " such as the out-of-memory killer's, or os._exit); what finished is kept: run evaluate"
        " or sweep again, or dataset generate with --resume, to go on"], proc.stderr
    assert not (tmp_path / "study").exists()  # (a new study with no result leaves nothing)


def test_a_plugin_exception_that_cannot_cross_processes_is_named_as_such(tmp_path: Path
                                                                         ) -> None:
    """An exception class whose __init__ takes two arguments cannot be rebuilt from its pickle
    in this process: the pool broke and it was reported as a dead worker (and Pool hung)."""
    proc = _study_with_plugin(
        tmp_path, "class PlannerError(Exception):\n    def __init__(self, agent, reason):\n"
        "        super().__init__(f'agent {agent}: {reason}')", "raise PlannerError(0, 'no')")
    assert proc.returncode == 2 and len(proc.stderr.strip().splitlines()) == 1, proc.stderr
    assert "a worker's result or exception could not be passed back to this process: TypeError:" \
        " PlannerError.__init__() missing 1 required positional argument" in proc.stderr


def test_a_finished_run_keeps_its_outputs_when_stdout_is_closed(tmp_path: Path) -> None:
    """``run ... | true``: the summary cannot be printed, but the simulation is done and its
    files were in place; they were removed as a failed run's (three times out of three)."""
    out = tmp_path / "r"
    proc = subprocess.Popen([sys.executable, "-m", "scn_mujoco.cli", "run", "--agents", "2",
                             "--max-steps", "5", "--out", str(out)], env=ENV,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    proc.stdout.close()
    err = proc.stderr.read().decode()
    assert proc.wait(timeout=120) == 141 and err == "", err
    assert sorted(p.name for p in out.iterdir()) == ["metrics.json", "trajectory.npz"]


def test_internal_errors_are_one_line_with_a_debug_hint() -> None:
    from scn_mujoco.cli import describe_error

    try:
        {}["missing"]
    except KeyError as exc:
        line, code = describe_error(exc)
    assert code == 1 and "\n" not in line and "--debug" in line and "KeyError" in line
    line, code = describe_error(PermissionError(13, "Permission denied", "/x/y"))
    assert (line, code) == ("scn-mujoco: error: /x/y: Permission denied", 2)
    # HDF5 reports a full disk as a RuntimeError (h5py's flush on close)
    full = RuntimeError("Disable slist on flush dest failure failed (file write failed: time ="
                        " ..., filename = 'x.h5', file descriptor = 4, errno = 28, error message"
                        " = 'No space left on device')")
    line, code = describe_error(full)
    assert code == 2 and line.startswith("scn-mujoco: error: no space left on device")


def test_path_checks_refuse_blank_and_nul_paths_in_the_python_api() -> None:
    from scn_mujoco.errors import ConfigError
    from scn_mujoco.validation import check_output_dir, check_output_file

    for bad, why in (("a\x00b", "NUL character"), ("  ", "must not be empty")):
        with pytest.raises(ConfigError, match=why):
            check_output_dir(bad)
        with pytest.raises(ConfigError, match=why):
            check_output_file(bad, "--json")


@pytest.mark.parametrize("argv", [
    ["run", "--max-steps", "2", "--out", "a\x00b"],
    ["model", "evaluate", "--agents", "3", "--dataset", "a\x00b"],
    ["sweep", "a\x00b", "--dry-run"],
])
def test_a_nul_character_in_an_argument_is_refused(argv: list[str], tmp_path: Path) -> None:
    """Python callers of main() can pass one (a shell cannot); os calls raise ValueError."""
    refused(argv, tmp_path, match="contains a NUL character", isolated=False)


def test_debug_prints_the_traceback(tmp_path: Path) -> None:
    proc = cli(["--debug", "dataset", "info", "missing.h5"], tmp_path)
    assert proc.returncode == 2 and "Traceback" in proc.stderr
    assert stderr_lines(proc)[-1].startswith("scn-mujoco: error:")


# --- property tests: arbitrary argument strings --------------------------------------------------

hypothesis = pytest.importorskip("hypothesis")
from hypothesis import HealthCheck, given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

_VALUES = st.one_of(
    st.text(max_size=12),
    # small or astronomically large integers: nothing in between, which could be a real job
    st.integers(min_value=-5, max_value=5).map(str),
    st.integers(min_value=2**40, max_value=2**70).map(lambda v: str(v) if v % 2 else str(-v)),
    st.sampled_from(["0", "-1", "1e309", "nan", "inf", "-inf", "2", "3", "", " ", "--",
                     "/proc/x", "/sys", "/dev/null", ".", "..", "x" * 300, "1,2", "0x10",
                     "hallway", "atrium", "sf", "scn", "straight", "disc", "square"]),
)


def _argv(options: list[str], fixed: list[str]) -> st.SearchStrategy[list[str]]:
    pair = st.tuples(st.sampled_from(options), _VALUES).map(list)
    return st.lists(pair, max_size=4).map(lambda ps: fixed + [a for p in ps for a in p])


def _main_in_process(argv: list[str], cwd: Path) -> tuple[int, str]:
    proc = in_process(argv, cwd)
    return proc.returncode, proc.stderr


_RUN_OPTIONS = ["--arena", "--agents", "--policy", "--seed", "--robot", "--crowd-robot",
                "--max-steps", "--checkpoint", "--camera", "--fps", "--size", "--video",
                "--rerun", "--out"]
_GEN_OPTIONS = ["--arena", "--agents", "--experiments", "--seed", "--out", "--workers",
                "--robot", "--chunk-size", "--max-chunks"]


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(argv=_argv(_RUN_OPTIONS, ["run", "--max-steps", "2", "--out", "o"]))
def test_run_never_tracebacks(argv: list[str], tmp_path_factory: pytest.TempPathFactory) -> None:
    if "--video" in argv:  # rendering a real video would make the property slow, not stronger
        argv = argv + ["--size", "0x0"]
    code, err = _main_in_process(argv, tmp_path_factory.mktemp("prop"))
    assert "Traceback" not in err
    assert code in (0, 2), err
    if code == 2:
        assert len([x for x in err.splitlines() if x.strip()]) == 1, err


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(argv=_argv(_GEN_OPTIONS, ["dataset", "generate", "--arena", "hallway", "--agents", "2",
                                 "--experiments", "1", "--workers", "1", "--no-progress",
                                 "--out", "d.h5"]))
def test_dataset_generate_never_tracebacks(argv: list[str],
                                           tmp_path_factory: pytest.TempPathFactory) -> None:
    code, err = _main_in_process(argv, tmp_path_factory.mktemp("prop"))
    assert "Traceback" not in err
    assert code in (0, 2), err
    if code == 2:
        assert len([x for x in err.splitlines() if x.strip()]) == 1, err


# --- checkpoints whose two copies of the description agree but were written by hand ---------

def _forge(src: Path, dst: Path, edit, tensors_edit=None) -> None:
    """Copy checkpoint ``src`` to ``dst`` with its description changed by ``edit`` (a function
    of the dict), consistently in the weights file and the sidecar, hashes recomputed: what
    only a deliberate forger or a buggy tool writes, and every reader must still survive."""
    import json

    from safetensors import safe_open
    from safetensors.torch import save_file

    from scn_mujoco.training.checkpoint import checkpoint_paths, sha256_file

    weights, sidecar, optim = checkpoint_paths(src)
    out_w, out_side, out_optim = checkpoint_paths(dst)
    side = json.loads(sidecar.read_text())
    with safe_open(str(weights), framework="pt") as f:
        tensors = {k: f.get_tensor(k) for k in f.keys()}  # noqa: SIM118
        info = dict(f.metadata())
    meta = json.loads(info["meta"])
    edit(meta)
    if tensors_edit is not None:
        tensors_edit(tensors)
    info["meta"] = json.dumps(meta, sort_keys=True)
    save_file(tensors, str(out_w), info)
    new_side = {**meta, **{k: side[k] for k in side if k.endswith(("_sha256", "_file"))}}
    new_side["weights_file"], new_side["weights_sha256"] = out_w.name, sha256_file(out_w)
    if optim.is_file() and optim != out_optim:
        shutil.copy(optim, out_optim)
    out_side.write_text(json.dumps(new_side))


def _set(path: str, value):
    def edit(meta: dict) -> None:
        *head, last = path.split(".")
        d = meta
        for k in head:
            d = d[k]
        if value is KeyError:
            del d[last]
        else:
            d[last] = value
    return edit


FORGED = {
    "n a float": (_set("n", 3.0), "n should be"),
    "n missing": (_set("n", KeyError), "n should be"),
    "with_action text": (_set("with_action", "yes"), "with_action"),
    "hidden text": (_set("hyperparameters.hidden", "80x"), "hyperparameters.hidden"),
    "hyperparameters a list": (_set("hyperparameters", [80]), "hyperparameters"),
    "windows missing": (_set("windows", KeyError), "windows"),
    "K 0": (_set("windows.K", 0), "windows.K"),
    # the planner enumerated every braid word of length 100: out of memory
    "K 100": (_set("windows.K", 100), "windows.K should be 3 (this program's windows), holds 100"),
    "T_f 7": (_set("windows.T_f", 7), "windows.T_f should be 3"),
    "format_version text": (_set("format_version", "1"), "has format version '1', this"),
    "format_version true": (_set("format_version", True), "has format version True, this"),
    "datasets text": (_set("datasets", "x"), "datasets"),
    "metrics text": (_set("metrics", "x"), "metrics"),
    "training a list": (_set("training", []), "training"),
}


@pytest.mark.parametrize("case", list(FORGED))
def test_a_forged_checkpoint_description_is_refused(case: str, small_dataset: Path,
                                                    tmp_path: Path) -> None:
    """Each was a KeyError, ValueError, TypeError or RuntimeError (K = 0), or was accepted."""
    edit, match = FORGED[case]
    src = Path(__file__).resolve().parents[1] / "assets" / "models" / "scn_n3_action"
    _forge(src.with_suffix(".safetensors"), tmp_path / "m.safetensors", edit)
    line = refused(["model", "evaluate", "--agents", "3", "--dataset", str(small_dataset),
                    "--checkpoint", "m.safetensors"], tmp_path, isolated=False)
    assert "m.safetensors" in line and match in line, line


@pytest.fixture(scope="module")
def resumable(small_dataset: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A 1-epoch checkpoint of a run of 2 epochs, with its optimizer state."""
    d = tmp_path_factory.mktemp("resumable")
    proc = cli(["train", "--agents", "3", "--dataset", str(small_dataset), "--out",
                "m.safetensors", "--epochs", "1", "--batch-size", "64", "--threads", "1"], d)
    assert proc.returncode == 0, proc.stderr
    return d / "m.safetensors"


FORGED_STATES = {
    "epoch -1": (_set("training.state.epoch", -1), "epoch"),
    "steps text": (_set("training.state.steps", "x"), "steps"),
    "best loss text": (_set("training.state.best_loss", "low"), "best_loss"),
    "history a number": (_set("training.state.history", 3), "history"),
    "rng garbage": (_set("training.state.rng", "!!not base64!!"), "rng"),
    "batch past the epoch": (_set("training.state.batch", 10**9), "batch 1000000000"),
    "max_examples -5": (_set("training.options.max_examples", -5), "--max-examples"),
    "datasets a number": (_set("training.options.dataset", 3), "dataset 3"),
    "lr text": (_set("training.options.lr", "fast"), "records options"),
    # resumed before: the recorded rate replaced it, but no program writes it
    "optimizer lr text": (lambda m: m["optimizer_param_groups"][0].update(lr="fast"),
                          "optimizer_param_groups.0.lr should be a finite number >= 0, holds"
                          " 'fast'"),
}


@pytest.mark.parametrize("case", list(FORGED_STATES))
def test_a_resume_of_a_forged_training_state_is_refused(case: str, resumable: Path,
                                                        small_dataset: Path,
                                                        tmp_path: Path) -> None:
    """Each ended in a TypeError or ValueError, or resumed into nonsense (a batch past the
    epoch's end trained nothing and wrote loss 0)."""
    edit, match = FORGED_STATES[case]
    _forge(resumable, tmp_path / "m.safetensors", edit)
    args = ["train", "--resume", "--out", "m.safetensors", "--epochs", "2", "--dataset",
            str(small_dataset), "--threads", "1"]
    if case != "batch past the epoch":
        line = refused(args, tmp_path, isolated=False)
    else:  # found once the data are loaded, so after their progress lines
        before = tree(tmp_path)
        proc = in_process(args, tmp_path)
        assert proc.returncode == 2 and "Traceback" not in proc.stderr, proc.stderr
        line = stderr_lines(proc)[-1]
        assert line.startswith("scn-mujoco: error:") and tree(tmp_path) == before
    assert match in line, line


def test_a_checkpoint_with_integer_weights_is_refused(small_dataset: Path, tmp_path: Path) -> None:
    """Integer tensors of the right shapes were cast silently into the model."""
    def to_int(tensors: dict) -> None:
        k = sorted(tensors)[0]
        tensors[k] = tensors[k].round().to(torch.int32)

    import torch

    src = Path(__file__).resolve().parents[1] / "assets" / "models" / "scn_n3_action"
    _forge(src.with_suffix(".safetensors"), tmp_path / "m.safetensors", lambda m: None, to_int)
    line = refused(["model", "evaluate", "--agents", "3", "--dataset", str(small_dataset),
                    "--checkpoint", "m.safetensors"], tmp_path, isolated=False)
    assert "dtype torch.int32, expected torch.float32" in line, line

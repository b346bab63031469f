"""Dataset generation, storage, resuming, examples and the ``dataset`` CLI (tiny datasets)."""

from __future__ import annotations

import argparse
import hashlib
import shutil
import signal
import subprocess
import sys
from pathlib import Path

import h5py
import numpy as np
import pytest

from scn_mujoco.errors import DatasetError
from scn_mujoco.robots import load_robot
from scn_mujoco.topology import BraidExtractionError, braid_from_positions, to_agent_frame
from scn_mujoco.training.dataset import T_MAX, open_dataset
from scn_mujoco.training.dataset_cli import add_dataset_parser, info_markdown
from scn_mujoco.training.examples import STATUS_DROPPED, STATUS_NONE, STATUS_VALID
from scn_mujoco.training.features import POSITION_SCALE
from scn_mujoco.training.generate import (
    DatasetSpec,
    GenerationResult,
    generate_dataset,
    partial_path,
)

ARRAYS = ("positions", "starts", "goals", "experiment_seed", "sf_params", "arrival_steps",
          "lengths", "robot_contact_steps", "split", "label_tokens", "label_status", "done")
ATRIUM = DatasetSpec("atrium", 3, 6, 11)
HALLWAY = DatasetSpec("hallway", 3, 5, 12)


def _run(path: Path, spec: DatasetSpec, **kw: object) -> GenerationResult:
    kw = {"workers": 1, "chunk_size": 2, "progress": False, **kw}
    return generate_dataset(path, spec, **kw)  # type: ignore[arg-type]


def _make(path: Path, spec: DatasetSpec, **kw: object) -> Path:
    _run(path, spec, **kw)
    return path


@pytest.fixture(scope="module")
def atrium(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return _make(tmp_path_factory.mktemp("ds") / "atrium.h5", ATRIUM)


@pytest.fixture(scope="module")
def hallway(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return _make(tmp_path_factory.mktemp("ds") / "hallway.h5", HALLWAY)


def _arrays(path: Path) -> dict[str, np.ndarray]:
    with h5py.File(path, "r") as f:
        return {k: f[k][()] for k in ARRAYS}


def _assert_same(a: Path, b: Path) -> None:
    x, y = _arrays(a), _arrays(b)
    for k in ARRAYS:
        np.testing.assert_array_equal(x[k], y[k], err_msg=k)


def _sha(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


@pytest.mark.parametrize("which", ["atrium", "hallway"])
def test_labels_match_braid_from_stored_positions(which: str, request: pytest.FixtureRequest):
    with open_dataset(request.getfixturevalue(which)) as ds:
        pos = ds.positions[()].transpose(3, 0, 2, 1)  # (E, T, n, 2)
        tokens, status = ds.labels("all")
        n, T_p, T_h, K = ds.n_agents, ds.T_p, ds.T_h, ds.K
        checked = 0
        for e in range(ds.n_experiments):
            length = ds.lengths[e]
            assert np.all(pos[e, length:] == pos[e, length])  # held after the end
            for i in range(n):
                for t in range(T_MAX):
                    if not T_p - 1 <= t <= length - T_h:
                        assert status[e, i, t] == STATUS_NONE
                        continue
                    local = to_agent_frame(pos[e, t : t + T_h + 1], ds.starts[e, i], ds.goals[e, i])
                    try:
                        word = braid_from_positions(local)
                    except BraidExtractionError:
                        assert status[e, i, t] == STATUS_DROPPED
                        continue
                    assert status[e, i, t] == STATUS_VALID
                    want = (list(word[:K]) + [0] * K)[:K]
                    assert tokens[e, i, t].tolist() == want
                    checked += 1
        assert checked > 100
        assert np.any(tokens != 0)


def test_examples_layout(atrium: Path):
    with open_dataset(atrium) as ds:
        ex = ds.examples("all")
        n = ds.n_agents
        assert ex.inputs.shape == (len(ex), ds.T_p + ds.T_f, 2 * n + 1)
        assert ex.inputs.dtype == np.float32 and ex.tokens.dtype == np.int8
        tokens, status = ds.labels("all")
        assert len(ex) == int((status == STATUS_VALID).sum())
        np.testing.assert_array_equal(ex.tokens, tokens[ex.experiment, ex.agent, ex.time])
        pos = ds.positions[()].transpose(3, 0, 2, 1)
        rng = np.random.default_rng(0)
        for j in rng.choice(len(ex), 20, replace=False):
            e, i, t = ex.experiment[j], ex.agent[j], ex.time[j]
            order = [i] + [k for k in range(n) if k != i]
            local = to_agent_frame(pos[e, t - 3 : t + 4], ds.starts[e, i], ds.goals[e, i])
            want_ctx = local[:4, order].reshape(4, 2 * n) / POSITION_SCALE
            np.testing.assert_allclose(ex.inputs[j, :4, : 2 * n], want_ctx, rtol=1e-6, atol=1e-6)
            np.testing.assert_allclose(ex.inputs[j, 4:, :2], local[4:, i] / POSITION_SCALE,
                                       rtol=1e-6, atol=1e-6)
            assert np.all(ex.inputs[j, 4:, 2 : 2 * n] == 0) and np.all(ex.inputs[j, 4:, -1] == 1)
        ctx = ds.examples("all", with_action=False)
        assert ctx.inputs.shape == (len(ex), ds.T_p, 2 * n + 1)
        np.testing.assert_array_equal(ctx.inputs, ex.inputs[:, : ds.T_p])


def test_split_by_experiment(atrium: Path):
    with open_dataset(atrium) as ds:
        train, test = ds.split("train"), ds.split("test")
        assert len(test) == round(0.2 * ds.n_experiments) and len(train) + len(test) == 6
        assert not set(train) & set(test)
        a, b = ds.examples("train"), ds.examples("test")
        assert set(a.experiment) <= set(train) and set(b.experiment) <= set(test)
        assert not set(a.experiment) & set(b.experiment)
        assert ds.name == "X_C,3" and ds.arena.name == "atrium"


def test_same_dataset_with_two_workers_and_other_chunks(atrium: Path, tmp_path: Path):
    other = _make(tmp_path / "w2.h5", ATRIUM, workers=2, chunk_size=3)
    _assert_same(atrium, other)


def test_interrupted_run_resumes_to_the_same_dataset(atrium: Path, tmp_path: Path):
    out = tmp_path / "r.h5"

    def stop(chunk: object) -> None:
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        _make(out, ATRIUM, on_chunk=stop)
    assert not out.exists() and partial_path(out).exists()
    with pytest.raises(DatasetError, match="incomplete"):
        open_dataset(partial_path(out))
    with pytest.raises(DatasetError, match="interrupted"):
        _make(out, ATRIUM)
    r = _run(out, ATRIUM, resume=True, max_chunks=1)  # one more chunk, still partial
    assert not r.complete and r.experiments_written == 2
    r = _run(out, ATRIUM, resume=True)
    assert r.complete and r.experiments_written == 2 and not partial_path(out).exists()
    _assert_same(atrium, out)
    assert _make(out, ATRIUM, resume=True).exists()  # complete: nothing to do


def test_resume_regenerates_exactly_the_chunks_not_done(atrium: Path, tmp_path: Path):
    part = partial_path(tmp_path / "m.h5")
    shutil.copy(atrium, part)
    with h5py.File(part, "r+") as f:
        f["done"][2:4] = False
        f["positions"][..., 2:4] = 0.0
        f["label_tokens"][2:4] = 0
    seen: list[tuple[int, int]] = []
    _make(tmp_path / "m.h5", ATRIUM, resume=True, on_chunk=lambda c: seen.append((c.start, c.stop)))
    assert seen == [(2, 4)]
    _assert_same(atrium, tmp_path / "m.h5")


def test_resume_refuses_other_settings(tmp_path: Path):
    out = tmp_path / "o.h5"
    _make(out, ATRIUM, max_chunks=1)
    before = _sha(partial_path(out))
    for other in (DatasetSpec("atrium", 3, 6, 99), DatasetSpec("atrium", 3, 7, 11),
                  DatasetSpec("hallway", 3, 6, 11), DatasetSpec("atrium", 4, 6, 11)):
        with pytest.raises(DatasetError, match="other settings"):
            _make(out, other, resume=True)
    assert _sha(partial_path(out)) == before


def test_resume_knows_the_robot_by_its_contents(tmp_path: Path, monkeypatch: pytest.MonkeyPatch):
    disc = Path(__file__).resolve().parents[1] / "assets" / "robots" / "disc.xml"
    robot = tmp_path / "mine.xml"
    robot.write_text(disc.read_text())
    monkeypatch.chdir(tmp_path)
    out = tmp_path / "r.h5"
    spec = DatasetSpec("atrium", 3, 6, 11, robot="mine.xml")
    _make(out, spec, max_chunks=1)
    with h5py.File(partial_path(out)) as f:
        assert f.attrs["robot_sha256"] == load_robot(robot).digest
    before = _sha(partial_path(out))
    robot.write_text(disc.read_text().replace('mass="20"', 'mass="40"'))  # same path, heavier
    with pytest.raises(DatasetError, match="robot 'mine.xml' differs from the one the file was"):
        _make(out, spec, resume=True)
    assert _sha(partial_path(out)) == before
    robot.write_text(disc.read_text())  # the same robot named by another path resumes
    _make(out, DatasetSpec("atrium", 3, 6, 11, robot=str(robot)), resume=True)
    assert out.exists() and not partial_path(out).exists()


def test_existing_output_is_refused_and_untouched(atrium: Path, tmp_path: Path):
    out = tmp_path / "e.h5"
    shutil.copy(atrium, out)
    before = _sha(out)
    with pytest.raises(DatasetError, match="exists"):
        _make(out, ATRIUM)
    with pytest.raises(DatasetError, match="other settings"):
        _make(out, DatasetSpec("atrium", 3, 6, 5), resume=True)
    assert _sha(out) == before and not partial_path(out).exists()


def _corrupt_truncated(src: Path, dst: Path) -> None:
    data = src.read_bytes()
    dst.write_bytes(data[: len(data) // 2])


def _corrupt_random(src: Path, dst: Path) -> None:
    dst.write_bytes(np.random.default_rng(0).bytes(4096))


def _corrupt_missing(src: Path, dst: Path) -> None:
    shutil.copy(src, dst)
    with h5py.File(dst, "r+") as f:
        del f["label_tokens"]


def _corrupt_shape(src: Path, dst: Path) -> None:
    shutil.copy(src, dst)
    with h5py.File(dst, "r+") as f:
        del f["lengths"]
        f["lengths"] = np.zeros(3, dtype=np.int32)


def _corrupt_not_done(src: Path, dst: Path) -> None:
    shutil.copy(src, dst)
    with h5py.File(dst, "r+") as f:
        f["done"][0] = False


def _corrupt_header(src: Path, dst: Path) -> None:
    data = bytearray(src.read_bytes())
    data[:64] = bytes(64)
    dst.write_bytes(bytes(data))


@pytest.mark.parametrize("corrupt", [_corrupt_truncated, _corrupt_random, _corrupt_missing,
                                     _corrupt_shape, _corrupt_not_done, _corrupt_header])
def test_corrupt_files_raise_dataset_error_naming_the_file(corrupt, atrium: Path, tmp_path: Path):
    bad = tmp_path / f"bad_{corrupt.__name__}.h5"
    corrupt(atrium, bad)
    with pytest.raises(DatasetError, match=bad.name):
        open_dataset(bad)


def _attr_edit(key: str, value: object):
    def edit(f: h5py.File) -> None:
        f.attrs[key] = value
    return edit


def _array_edit(key: str, value: int):
    def edit(f: h5py.File) -> None:
        f[key][0] = value
    return edit


def _relink(make):
    def edit(f: h5py.File) -> None:
        del f["positions"]
        f["positions"] = make(f)
    return edit


# Each made by the fuzz of issue 11's last session; before these checks they were read as
# good data (wrong windows, a negative seed, infinite arena sizes), ended in an IndexError,
# TypeError or UnicodeDecodeError, or crashed the reader (the self-referencing virtual dataset).
BAD_CONTENTS = {
    "T_p 1000": (_attr_edit("T_p", 1000), "T_p = 1000"),
    "T_h -1": (_attr_edit("T_h", -1), "'T_h'"),
    "T_f 0": (_attr_edit("T_f", 0), "T_f = 0"),
    "K as a float": (_attr_edit("K", 3.0), "'K'"),
    "negative seed": (_attr_edit("seed", -5), "'seed'"),
    "n_experiments an array": (_attr_edit("n_experiments", np.array([6, 6])), "'n_experiments'"),
    "chunk size text": (_attr_edit("chunk_size", "two"), "'chunk_size'"),
    "chunk size over N_exp": (_attr_edit("chunk_size", 7), "'chunk_size'"),
    "dt text": (_attr_edit("dt", "0.2"), "dt"),
    "dt 0.1": (_attr_edit("dt", 0.1), "dt = 0.1"),
    "explore 2": (_attr_edit("explore", 2.0), "'explore'"),
    "arena not UTF-8": (_attr_edit("arena", np.void(b"\xff\xfe")), "'arena'"),
    "robot not UTF-8": (_attr_edit("robot", np.bytes_(b"\xff")), "'robot'"),
    "arena sizes infinite": (_attr_edit("arena_sizes", '{"radius": 1e400}'), "arena_sizes"),
    "arena sizes nested": (_attr_edit("arena_sizes", "[" * 100_000), "arena_sizes"),
    "negative length": (_array_edit("lengths", -3), "'lengths'"),
    "length past T_MAX": (_array_edit("lengths", 10**6), "'lengths'"),
    "split 5": (_array_edit("split", 5), "'split'"),
    "arrival -7": (_array_edit("arrival_steps", -7), "'arrival_steps'"),
    "soft link loop": (_relink(lambda f: h5py.SoftLink("/positions")), "SoftLink"),
    "external link": (_relink(lambda f: h5py.ExternalLink("gone.h5", "/x")), "ExternalLink"),
}


@pytest.mark.parametrize("case", list(BAD_CONTENTS))
def test_bad_attributes_values_and_links_are_refused_naming_them(case: str, atrium: Path,
                                                                 tmp_path: Path):
    edit, match = BAD_CONTENTS[case]
    bad = tmp_path / "bad.h5"
    shutil.copy(atrium, bad)
    with h5py.File(bad, "r+") as f:
        edit(f)
    before = _sha(bad)
    with pytest.raises(DatasetError) as err:
        open_dataset(bad)
    assert str(bad) in str(err.value) and match in str(err.value), err.value
    assert _sha(bad) == before


def test_a_virtual_dataset_is_refused_before_it_is_read(atrium: Path, tmp_path: Path):
    """A virtual ``positions`` that maps the file onto itself crashed h5py (SIGSEGV)."""
    bad = tmp_path / "bad.h5"
    shutil.copy(atrium, bad)
    with h5py.File(bad, "r+") as f:
        shape, dtype = f["positions"].shape, f["positions"].dtype
        del f["positions"]
        layout = h5py.VirtualLayout(shape=shape, dtype=dtype)
        layout[...] = h5py.VirtualSource(str(bad), "positions", shape=shape)
        f.create_virtual_dataset("positions", layout)
    with pytest.raises(DatasetError, match="stored outside the file"):
        open_dataset(bad)


def test_resume_refuses_done_flags_over_unwritten_experiments(tmp_path: Path):
    out = tmp_path / "d.h5"
    _run(out, ATRIUM, max_chunks=1)
    partial = partial_path(out)
    with h5py.File(partial, "r+") as f:
        f["done"][...] = True  # chunks 2 and 3 were never written
    before = _sha(partial)
    with pytest.raises(DatasetError, match="experiment 2 is flagged done"):
        _run(out, ATRIUM, resume=True)
    assert _sha(partial) == before and not out.exists()


def test_missing_file(tmp_path: Path):
    with pytest.raises(DatasetError, match="nope.h5"):
        open_dataset(tmp_path / "nope.h5")


def _cli(argv: list[str]) -> int:
    parser = argparse.ArgumentParser()
    add_dataset_parser(parser.add_subparsers(dest="command", required=True))
    args = parser.parse_args(argv)
    return args.func(args)


def test_cli_generate_and_info(hallway: Path, tmp_path: Path, capsys: pytest.CaptureFixture):
    out = tmp_path / "cli.h5"
    argv = ["dataset", "generate", "--arena", "hallway", "--agents", "3", "--experiments", "5",
            "--seed", "12", "--out", str(out), "--workers", "1", "--chunk-size", "2",
            "--no-progress"]
    assert _cli(argv) == 0
    _assert_same(hallway, out)
    capsys.readouterr()
    assert _cli(["dataset", "info", str(out)]) == 0
    text = capsys.readouterr().out
    assert "## X_R,3" in text and "| training set | 4 |" in text and "| test set | 1 |" in text
    assert "s2^-1" in text and "prior accuracy" in text


def test_cli_errors_exit_2(tmp_path: Path, capsys: pytest.CaptureFixture):
    from scn_mujoco.cli import main

    bad = tmp_path / "junk.h5"
    bad.write_bytes(b"not hdf5")
    assert main(["dataset", "info", str(bad)]) == 2
    err = capsys.readouterr().err
    assert "junk.h5" in err and len(err.strip().splitlines()) == 1
    assert main(["dataset", "generate", "--arena", "atrium", "--agents", "1", "--experiments",
                 "2", "--out", str(tmp_path / "x.h5")]) == 2
    capsys.readouterr()
    assert main(["dataset", "generate", "--arena", "atrium", "--agents", "2", "--experiments",
                 "2", "--explore", "1.5", "--out", str(tmp_path / "x.h5")]) == 2
    err = capsys.readouterr().err
    assert "--explore" in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "x.h5").exists()
    # a position-actuated robot (run drives it, the batch runner cannot) is refused before
    # anything is written: it left a .partial that --resume could not finish either
    robot = tmp_path / "pos.xml"
    robot.write_text(
        '<mujoco><worldbody><body name="b" pos="0 0 0.1"><joint name="x" type="slide"'
        ' axis="1 0 0"/><joint name="y" type="slide" axis="0 1 0"/><joint name="z"'
        ' type="hinge" axis="0 0 1"/><geom size="0.2" mass="10"/></body></worldbody><actuator>'
        '<position joint="x" kp="2000" kv="200"/><position joint="y" kp="2000" kv="200"/>'
        "</actuator></mujoco>")
    assert main(["dataset", "generate", "--arena", "atrium", "--agents", "2", "--experiments",
                 "2", "--robot", str(robot), "--out", str(tmp_path / "d" / "x.h5")]) == 2
    err = capsys.readouterr().err
    assert err.startswith("scn-mujoco: error: --robot: robot pos (") and "position" in err
    assert len(err.strip().splitlines()) == 1 and not (tmp_path / "d").exists()


_CRASH = """
import os, signal, sys
import scn_mujoco.training.generate as g

real = g._write_chunk


def write(f, r):
    if r.start == 2:  # chunk [2, 4): a hard crash in the middle of writing it
        f["positions"][:, :, :, 2:4] = r.positions
        f["label_tokens"][2:4] = r.label_tokens
        f.flush()
        f["starts"][2:4] = r.starts
        os.kill(os.getpid(), signal.SIGKILL)
    real(f, r)


g._write_chunk = write
g.generate_dataset(sys.argv[1], g.DatasetSpec("atrium", 3, 6, 11), workers=1, chunk_size=2,
                   progress=False)
"""


def test_hard_crash_mid_write_resumes_to_the_same_dataset(atrium: Path, tmp_path: Path):
    out = tmp_path / "k.h5"
    proc = subprocess.run([sys.executable, "-c", _CRASH, str(out)], capture_output=True)
    assert proc.returncode == -signal.SIGKILL, proc.stderr.decode()
    assert not out.exists() and partial_path(out).exists()
    with h5py.File(partial_path(out), "r") as f:
        assert f["done"][()].tolist() == [True, True, False, False, False, False]
    seen: list[int] = []
    r = _run(out, ATRIUM, resume=True, on_chunk=lambda c: seen.append(c.start))
    assert r.complete and seen == [2, 4]
    _assert_same(atrium, out)


def test_explore_dataset_records_which_windows_have_counterfactual_actions(
        atrium: Path, tmp_path: Path):
    from scn_mujoco.batch import run_social_force_batch
    from scn_mujoco.robots import load_robot
    from scn_mujoco.scenarios import scenario_from_seed

    spec = DatasetSpec("atrium", 3, 4, 11, explore=0.2)
    out = _make(tmp_path / "e.h5", spec)
    with open_dataset(out) as ds:
        assert ds.explore == 0.2
        ex = ds.examples("all")
        flags = ds.explored(ex)
        scs = [scenario_from_seed(ds.arena, 3, int(s)) for s in ds.experiment_seeds]
        res = run_social_force_batch(scs, load_robot("disc"), max_steps=T_MAX - 1, explore=0.2)
        for e, r in enumerate(res):  # the same episodes as a direct batch run
            np.testing.assert_array_equal(ds.positions[: r.n_steps + 1, :, :, e],
                                          r.positions.transpose(0, 2, 1))
        want = [bool(res[e].explore_starts[t, i]) for e, i, t in
                zip(ex.experiment, ex.agent, ex.time, strict=True)]
        np.testing.assert_array_equal(flags, want)
        assert 0 < flags.sum() < len(flags)
        assert "Exploration: probability 0.2 " in info_markdown(ds)
    with open_dataset(atrium) as ds:  # all social force: no explored window, no extra array
        assert ds.explore == 0.0 and not ds.explored(ds.examples("all")).any()
        assert "explore_start" not in ds._file
    part = tmp_path / "p.h5"
    _make(part, spec, max_chunks=1)
    with pytest.raises(DatasetError, match="other settings"):
        _make(part, DatasetSpec("atrium", 3, 4, 11, explore=0.1), resume=True)
    assert _run(part, spec, resume=True).complete
    _assert_same(part, out)
    with h5py.File(part, "r") as f, h5py.File(out, "r") as g:
        np.testing.assert_array_equal(f["explore_start"][()], g["explore_start"][()])


def test_a_refused_partial_is_left_byte_for_byte(tmp_path: Path):
    """Checked read-only: opening it read-write to check it rewrote bytes of a partial whose
    ``positions`` is an external link to a missing file (found by a fuzz)."""
    out = tmp_path / "d.h5"
    _run(out, ATRIUM, max_chunks=1)
    partial = partial_path(out)
    with h5py.File(partial, "r+") as f:
        del f["positions"]
        f["positions"] = h5py.ExternalLink("gone.h5", "/positions")
    before = _sha(partial)
    with pytest.raises(DatasetError, match="ExternalLink"):
        _run(out, ATRIUM, resume=True)
    assert _sha(partial) == before and not out.exists()


def test_oracle_hidden_state_is_each_agents_goal_in_the_planners_frame_and_its_parameters(
        atrium: Path) -> None:
    """``scripts/oracle_state.py``'s hidden state, recomputed example by example."""
    import importlib.util

    from scn_mujoco.controllers.social_force import SocialForceParams

    script = Path(__file__).resolve().parents[1] / "scripts" / "oracle_state.py"
    spec = importlib.util.spec_from_file_location("oracle_state", script)
    oracle = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(oracle)
    with open_dataset(atrium) as ds:
        ex = ds.examples("all")
        state = oracle.hidden_state(ds, ex)
        n, names = ds.n_agents, ds.sf_param_names
        kept = [k for k, name in enumerate(names) if name not in ("c", "phi")]
        assert state.shape == (len(ex), 2 * n + n * len(kept))
        defaults = SocialForceParams()
        for j in range(0, len(ex), 37):
            e, i = ex.experiment[j], ex.agent[j]
            order = [i] + [a for a in range(n) if a != i]
            goals = to_agent_frame(ds.goals[e, order], ds.starts[e, i], ds.goals[e, i])
            np.testing.assert_allclose(goals[0], [0.0, np.linalg.norm(ds.goals[e, i]
                                                                      - ds.starts[e, i])],
                                       atol=1e-12)
            params = [ds.sf_params[e, a, k] / getattr(defaults, names[k]) - 1.0
                      for a in order for k in kept]
            np.testing.assert_allclose(state[j], np.r_[goals.ravel() / POSITION_SCALE, params],
                                       rtol=1e-6, atol=1e-6)
        wide = oracle.with_state(ex.inputs, state)
        assert np.array_equal(wide[:, :, : ex.inputs.shape[2]], ex.inputs)
        assert np.array_equal(wide[:, 2, ex.inputs.shape[2]:], state)


def test_a_dataset_another_process_is_writing_is_named_as_such(atrium: Path,
                                                                tmp_path: Path) -> None:
    live = tmp_path / "live.h5"
    shutil.copy(atrium, live)
    holder = subprocess.Popen([sys.executable, "-c", "import h5py, sys, time\n"
                               "f = h5py.File(sys.argv[1], 'r+'); print('open', flush=True)\n"
                               "time.sleep(120)", str(live)], stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline().strip() == "open"
        with pytest.raises(DatasetError, match="is open for writing in another process"):
            open_dataset(live)
    finally:
        holder.kill()
        holder.wait()
    with open_dataset(live) as ds:  # (and readable again once it is closed)
        assert ds.n_experiments == ATRIUM.n_experiments

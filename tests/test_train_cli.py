"""``scn-mujoco train`` on a tiny dataset: validation split, option checks, --resume."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch
from safetensors.torch import load_file

from scn_mujoco.cli import main
from scn_mujoco.errors import ConfigError
from scn_mujoco.training.checkpoint import read_metadata
from scn_mujoco.training.dataset import open_dataset
from scn_mujoco.training.generate import DatasetSpec, generate_dataset
from scn_mujoco.training.windows import WindowSpec


@pytest.fixture(scope="module")
def tiny(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("cli") / "c2.h5"
    generate_dataset(path, DatasetSpec("atrium", 2, 20, 31), workers=1, chunk_size=10,
                     progress=False)
    return path


BASE = ["--agents", "2", "--epochs", "2", "--batch-size", "64", "--hidden", "8", "--seed", "4",
        "--val-fraction", "0.25", "--stride", "2"]


def _train(tiny: Path, out: Path, *extra: str, base: bool = True) -> int:
    return main(["train", *(BASE if base else []), "--dataset", str(tiny), "--out", str(out),
                 *extra])


def test_validation_split_shares_no_experiment_with_test(tiny: Path):
    with open_dataset(tiny) as ds:
        train, val = ds.validation_split(0.25)
        test = ds.split("test")
        assert val.size == 4 and train.size == 12
        assert not set(val) & set(test) and not set(val) & set(train)
        assert set(train) | set(val) == set(ds.split("train"))


def test_checkpoint_records_the_options_and_resume_equals_the_uninterrupted_run(
        tiny: Path, tmp_path: Path, capsys: pytest.CaptureFixture):
    full, part = tmp_path / "full.safetensors", tmp_path / "part.safetensors"
    assert _train(tiny, full) == 0
    meta = read_metadata(full)
    opts = meta["training"]["options"]
    assert opts["stride"] == 2 and opts["val_fraction"] == 0.25 and opts["batch_size"] == 64
    assert meta["training"]["config"]["batch_size"] == 64
    assert meta["datasets"][0]["windows"] == {"stride": 2, "first": 3, "last": "inside"}
    assert meta["datasets"][0]["val_experiments"] == 4
    assert "val_tau1[X_C,2]" in meta["training"]["state"]["history"][-1]
    assert _train(tiny, part, "--max-steps", "3") == 0
    assert read_metadata(part)["training"]["state"]["steps"] == 3
    # every option from the checkpoint; the device is not one of them
    assert _train(tiny, part, "--resume", "--device", "cpu", base=False) == 0
    a, b = load_file(str(full)), load_file(str(part))
    for k in a:
        assert torch.equal(a[k], b[k]), k
    capsys.readouterr()
    before = part.read_bytes()
    for bad in (["--batch-size", "32"], ["--seed", "5"], ["--stride", "1"], ["--no-action"],
                ["--max-examples", "10"], ["--lr", "0.01"], ["--agents", "3"],
                ["--dataset", str(tiny.with_name("other.h5"))], ["--val-fraction", "0.1"]):
        code = main(["train", "--out", str(part), "--resume", *bad])
        err = capsys.readouterr().err.strip()
        assert code == 2 and bad[0] in err and len(err.splitlines()) == 1, err
    assert part.read_bytes() == before


@pytest.mark.parametrize("bad,word", [(["--lr", "inf"], "--lr"), (["--lr", "nan"], "--lr"),
                                      (["--max-steps", "-1"], "--max-steps"),
                                      (["--epochs", "0"], "--epochs"),
                                      (["--batch-size", "0"], "--batch-size"),
                                      (["--seed", "-1"], "--seed"),
                                      (["--device", "tpu"], "--device"),
                                      *([(["--device", "cuda"], "--device cuda: this machine"
                                          " has no CUDA GPU")]
                                        if not torch.cuda.is_available() else [])])
def test_bad_options_are_refused_in_one_line(tiny: Path, tmp_path: Path, bad, word,
                                             capsys: pytest.CaptureFixture):
    out = tmp_path / "m.safetensors"
    assert _train(tiny, out, *bad) == 2
    err = capsys.readouterr().err.strip()
    assert word in err and len(err.splitlines()) == 1 and "Traceback" not in err
    assert not any(tmp_path.iterdir())


def test_zero_training_examples_are_refused(tiny: Path, tmp_path: Path,
                                            capsys: pytest.CaptureFixture):
    # every training experiment goes to validation
    assert _train(tiny, tmp_path / "m.safetensors", "--val-fraction", "0.99") == 2
    err = capsys.readouterr().err
    assert "no training examples" in err
    assert not any(tmp_path.iterdir())


def test_accuracy_report_names_its_protocol_and_the_action_information(
        tiny: Path, tmp_path: Path, capsys: pytest.CaptureFixture):
    import json

    act, ctx = tmp_path / "a.safetensors", tmp_path / "c.safetensors"
    assert _train(tiny, act, "--epochs", "1") == 0
    assert _train(tiny, ctx, "--epochs", "1", "--no-action") == 0
    assert read_metadata(act)["datasets"][0]["windows"]["stride"] == 2
    out = tmp_path / "r.json"
    assert main(["model", "evaluate", "--agents", "2", "--dataset", str(tiny), "--checkpoint",
                 str(act), "--context-checkpoint", str(ctx), "--stride", "4", "--windows",
                 "padded", "--spread-windows", "3", "--json", str(out), "--markdown",
                 str(tmp_path / "r.md")]) == 0
    rep = json.loads(out.read_text())
    assert rep["windows"] == {"stride": 4, "first": 3, "last": "padded"}
    r = rep["datasets"]["X_C,2"]
    assert r["windows"] == rep["windows"]
    assert np.isfinite(r["info_gain_nats"]) and r["entropy_spread_nats"] >= 0
    assert r["entropy_spread_windows"] == 3
    assert "windows stride 4, padded" in capsys.readouterr().out
    md = (tmp_path / "r.md").read_text()  # the markdown names both models and the gain
    assert f"checkpoint {act}" in md and f"context model {ctx}" in md
    assert f"info_gain_nats {r['info_gain_nats']:.3f}" in md
    # an existing report is refused without --overwrite, and left as it was
    again = ["model", "evaluate", "--agents", "2", "--dataset", str(tiny), "--checkpoint",
             str(act), "--stride", "2", "--json", str(out)]
    before = out.read_bytes()
    capsys.readouterr()
    assert main(again) == 2
    assert f"--json {out} exists; pass --overwrite" in capsys.readouterr().err
    assert out.read_bytes() == before
    assert main([*again, "--overwrite"]) == 0
    assert json.loads(out.read_text())["windows"]["stride"] == 2


def test_evaluate_shows_stage_bars_and_its_gain_equals_the_direct_computation(
        tiny: Path, tmp_path: Path, capsys: pytest.CaptureFixture):
    import json

    from scn_mujoco.training.checkpoint import load_checkpoint
    from scn_mujoco.training.information import info_gain_nats

    act, ctx = tmp_path / "a.safetensors", tmp_path / "c.safetensors"
    assert _train(tiny, act, "--epochs", "1") == 0
    assert _train(tiny, ctx, "--epochs", "1", "--no-action") == 0
    capsys.readouterr()
    args = ["model", "evaluate", "--agents", "2", "--dataset", str(tiny), "--checkpoint",
            str(act), "--context-checkpoint", str(ctx), "--spread-windows", "2"]
    out = tmp_path / "r.json"
    assert main([*args, "--json", str(out)]) == 0
    err = capsys.readouterr().err
    for stage in ("accuracy", "log P", "context log P", "entropy spread"):
        assert f"X_C,2 {stage}" in err, err
    quiet = tmp_path / "q.json"
    assert main([*args, "--json", str(quiet), "--no-progress"]) == 0
    assert capsys.readouterr().err == ""
    r = json.loads(out.read_text())["datasets"]["X_C,2"]
    assert json.loads(quiet.read_text())["datasets"]["X_C,2"] == r
    with open_dataset(tiny) as ds:
        ex = ds.examples("test")
    a, _ = load_checkpoint(act)
    c, _ = load_checkpoint(ctx)
    want = info_gain_nats(a, c, ex.inputs, ex.inputs[:, :4], ex.tokens)
    assert r["info_gain_nats"] == want  # the reused action log P changes no bit


def test_evaluate_reports_the_information_gain_on_explored_windows(
        tiny: Path, tmp_path: Path):
    import json

    from scn_mujoco.training.checkpoint import load_checkpoint
    from scn_mujoco.training.information import info_gain_nats

    explore = tmp_path / "e2.h5"
    generate_dataset(explore, DatasetSpec("atrium", 2, 12, 32, explore=0.3), workers=1,
                     chunk_size=6, progress=False)
    act, ctx = tmp_path / "a.safetensors", tmp_path / "c.safetensors"
    assert _train(tiny, act, "--epochs", "1") == 0
    assert _train(tiny, ctx, "--epochs", "1", "--no-action") == 0
    out, plain = tmp_path / "r.json", tmp_path / "p.json"
    for data, js in ((explore, out), (tiny, plain)):
        assert main(["model", "evaluate", "--agents", "2", "--dataset", str(data),
                     "--checkpoint", str(act), "--context-checkpoint", str(ctx), "--split",
                     "all", "--spread-windows", "0", "--json", str(js)]) == 0
    r = json.loads(out.read_text())["datasets"]["X_C,2"]
    with open_dataset(explore) as ds:
        ex = ds.examples("all")
        m = ds.explored(ex)
    a, _ = load_checkpoint(act)
    c, _ = load_checkpoint(ctx)
    assert r["explored_windows"] == int(m.sum()) > 0
    want = info_gain_nats(a, c, ex.inputs[m], ex.inputs[m][:, :4], ex.tokens[m])
    assert r["info_gain_explored_nats"] == pytest.approx(want, abs=1e-9)
    assert r["info_gain_explored_nats"] != pytest.approx(r["info_gain_nats"], abs=1e-6)
    assert "info_gain_explored_nats" not in json.loads(plain.read_text())["datasets"]["X_C,2"]
    both = tmp_path / "b.json"  # two files of one name: both reported, the second by its path
    assert main(["model", "evaluate", "--agents", "2", "--dataset", str(tiny), "--dataset",
                 str(explore), "--checkpoint", str(act), "--context-checkpoint", str(ctx),
                 "--split", "all", "--spread-windows", "0", "--json", str(both)]) == 0
    reps = json.loads(both.read_text())["datasets"]
    assert list(reps) == ["X_C,2", f"X_C,2 ({explore})"]
    assert reps[f"X_C,2 ({explore})"]["info_gain_explored_nats"] == r["info_gain_explored_nats"]


def test_explored_only_trains_on_the_counterfactual_windows(tiny: Path, tmp_path: Path,
                                                           capsys: pytest.CaptureFixture):
    explore = tmp_path / "e2.h5"
    generate_dataset(explore, DatasetSpec("atrium", 2, 12, 33, explore=0.3), workers=1,
                     chunk_size=6, progress=False)
    out = tmp_path / "x.safetensors"
    assert main(["train", *BASE, "--epochs", "1", "--dataset", str(explore), "--out", str(out),
                 "--explored-only"]) == 0
    meta = read_metadata(out)
    with open_dataset(explore) as ds:
        train_ids, _ = ds.validation_split(0.25)
        ex = ds.examples(train_ids, windows=WindowSpec(stride=2))
        want = int(ds.explored(ex).sum())
    assert 0 < want < len(ex)
    assert meta["datasets"][0]["explored_only"] == {"train_examples": want}
    assert meta["training"]["options"]["explored_only"] is True
    capsys.readouterr()
    assert _train(tiny, tmp_path / "y.safetensors", "--explored-only") == 2
    err = capsys.readouterr().err
    assert "--explored-only" in err and len(err.strip().splitlines()) == 1


def test_relative_action_features_are_recorded_and_read_back(tiny: Path, tmp_path: Path,
                                                             capsys: pytest.CaptureFixture):
    from scn_mujoco.topology import topologies
    from scn_mujoco.training.checkpoint import load_checkpoint
    from scn_mujoco.training.features import relative_action

    out = tmp_path / "r.safetensors"
    assert _train(tiny, out, "--epochs", "1", "--action-features", "relative") == 0
    meta = read_metadata(out)
    assert meta["feature_layout"]["action_features"] == "relative"
    assert meta["training"]["options"]["action_features"] == "relative"
    assert meta["training"]["config"]["action_features"] == "relative"
    model, _ = load_checkpoint(out)
    assert model.config.action_features == "relative"
    with open_dataset(tiny) as ds:
        ex = ds.examples(ds.split("test"), windows=WindowSpec(stride=2))
    x, words = ex.inputs[:20], ex.tokens[:20]
    # the model reads the relative features of whatever it is given: raw inputs and their
    # transform score the same, and positions-only reading of the same weights differs
    lp = model.log_prob(x, words)
    np.testing.assert_allclose(model.log_prob(relative_action(x, 2), words), lp, atol=1e-6)
    plain = type(model)(type(model.config)(**{**model.config.to_dict(),
                                              "action_features": "positions"}))
    plain.load_state_dict(model.state_dict())
    assert np.abs(plain.log_prob(x, words) - lp).max() > 1e-4
    capsys.readouterr()
    # a resume may not switch it
    assert main(["train", "--out", str(out), "--resume", "--action-features", "positions"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--action-features" in err[0]
    # the context model of that architecture reads its own constant-velocity extrapolation: the
    # same as the action model given exactly that action
    ctx = tmp_path / "c.safetensors"
    assert _train(tiny, ctx, "--epochs", "1", "--no-action", "--action-features",
                  "relative") == 0
    cmodel, _ = load_checkpoint(ctx)
    assert cmodel.config.action_features == "relative" and not cmodel.config.with_action
    with open_dataset(tiny) as ds:
        cx = ds.examples(ds.split("test"), with_action=False,
                         windows=WindowSpec(stride=2)).inputs[:20]
    as_action = type(model)(type(model.config)(**{**cmodel.config.to_dict(),
                                                  "with_action": True}))
    as_action.load_state_dict(cmodel.state_dict())
    cv = cx[:, 3:4, :2] + np.arange(1, 4)[None, :, None] * (cx[:, 3:4, :2] - cx[:, 2:3, :2])
    ax = np.concatenate([cx, np.zeros((20, 3, cx.shape[2]), np.float32)], axis=1)
    ax[:, 4:, :2], ax[:, 4:, -1] = cv, 1.0
    np.testing.assert_allclose(cmodel.log_prob(cx, words), as_action.log_prob(ax, words),
                               atol=1e-5)
    words_all = topologies(2, 3)
    np.testing.assert_allclose(cmodel.topology_distribution(cx[:3], words_all),
                               np.exp(np.stack([cmodel.log_prob(
                                   np.repeat(cx[b:b + 1], len(words_all), 0),
                                   np.array([list(t.word) + [0] * (3 - len(t.word))
                                             for t in words_all], np.int8))
                                   for b in range(3)])), atol=2e-6)


def test_resume_refuses_other_data_at_the_recorded_path_and_follows_a_moved_file(
        tiny: Path, tmp_path: Path, capsys: pytest.CaptureFixture):
    import shutil

    data = tmp_path / "d.h5"
    shutil.copy(tiny, data)
    full, part = tmp_path / "full.safetensors", tmp_path / "part.safetensors"
    assert _train(data, full) == 0
    assert _train(data, part, "--max-steps", "3") == 0
    before = part.read_bytes()
    # the same path, another dataset (seed 32): refused before any training
    other = tmp_path / "other.h5"
    generate_dataset(other, DatasetSpec("atrium", 2, 20, 32), workers=1, chunk_size=10,
                     progress=False)
    data.unlink()
    shutil.copy(other, data)
    capsys.readouterr()
    assert main(["train", "--out", str(part), "--resume"]) == 2
    err = capsys.readouterr().err
    assert "is not the dataset" in err and "seed 32 (trained on 31)" in err, err
    assert part.read_bytes() == before
    # the recorded file gone: the refusal says how to follow it (it named only the path)
    data.unlink()
    assert main(["train", "--out", str(part), "--resume"]) == 2
    err = capsys.readouterr().err
    assert "is not there; if it moved, give every dataset again with --dataset" in err, err
    assert main(["train", "--out", str(part), "--resume", "--dataset", str(other), "--dataset",
                 str(tiny)]) == 2
    err = capsys.readouterr().err
    assert "was trained on 1 dataset(s)" in err and "(got 2)" in err, err
    # the right data under a new name: resumed, and equal to the uninterrupted run
    moved = tmp_path / "moved.h5"
    shutil.copy(tiny, moved)
    assert main(["train", "--out", str(part), "--resume", "--dataset", str(moved)]) == 0
    a, b = load_file(str(full)), load_file(str(part))
    assert all(torch.equal(a[k], b[k]) for k in a)
    assert read_metadata(part)["training"]["options"]["dataset"] == [str(moved.resolve())]


def test_resume_knows_the_datas_robot_by_its_contents_not_its_path(
        tmp_path: Path, capsys: pytest.CaptureFixture, monkeypatch: pytest.MonkeyPatch):
    disc = Path(__file__).resolve().parents[1] / "assets" / "robots" / "disc.xml"
    (tmp_path / "a").mkdir()
    (tmp_path / "b").mkdir()
    mine = disc.read_text().replace('size="0.25 0.15"', 'size="0.24 0.15"')
    (tmp_path / "a" / "cart.xml").write_text(mine)
    (tmp_path / "b" / "cart.xml").write_text(mine.replace('size="0.24 0.15"',
                                                          'size="0.23 0.15"'))
    monkeypatch.chdir(tmp_path / "a")
    spec = DatasetSpec("atrium", 2, 12, 31, robot="cart.xml")
    generate_dataset(tmp_path / "a" / "d.h5", spec, workers=1, chunk_size=6, progress=False)
    part = tmp_path / "part.safetensors"
    assert _train(tmp_path / "a" / "d.h5", part, "--max-steps", "2") == 0
    # the same robot file given by another path: the same data
    monkeypatch.chdir(tmp_path)
    same = DatasetSpec("atrium", 2, 12, 31, robot=str(tmp_path / "a" / "cart.xml"))
    generate_dataset(tmp_path / "same.h5", same, workers=1, chunk_size=6, progress=False)
    capsys.readouterr()
    assert main(["train", "--out", str(part), "--resume", "--dataset",
                 str(tmp_path / "same.h5"), "--max-steps", "3"]) == 0, capsys.readouterr().err
    # another robot under the same name: refused, by its digest
    monkeypatch.chdir(tmp_path / "b")
    generate_dataset(tmp_path / "b" / "d.h5", spec, workers=1, chunk_size=6, progress=False)
    before = part.read_bytes()
    capsys.readouterr()
    assert main(["train", "--out", str(part), "--resume", "--dataset",
                 str(tmp_path / "b" / "d.h5")]) == 2
    err = capsys.readouterr().err
    assert "is not the dataset" in err and "robot_sha256" in err, err
    assert part.read_bytes() == before


@pytest.mark.parametrize(("sig", "code"), [("SIGINT", 130), ("SIGTERM", 143)])
def test_ctrl_c_saves_a_checkpoint_that_resumes_to_the_uninterrupted_run(
        sig: str, code: int, tiny: Path, tmp_path: Path, capsys: pytest.CaptureFixture):
    import os
    import signal
    import subprocess
    import sys
    import threading
    import time

    args = [*BASE, "--epochs", "60", "--save-every", "0", "--dataset", str(tiny)]
    full, cut = tmp_path / "full.safetensors", tmp_path / "cut.safetensors"
    proc = subprocess.Popen([sys.executable, "-m", "scn_mujoco.cli", "train", *args, "--out",
                             str(cut)], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            env={**os.environ, "MUJOCO_GL": "egl"})
    seen: list[bytes] = []
    reader = threading.Thread(target=lambda: seen.extend(iter(lambda: proc.stderr.read(64),
                                                               b"")), daemon=True)
    reader.start()
    deadline = time.monotonic() + 120
    while b"epoch 3/60" not in b"".join(seen) and proc.poll() is None:  # training is under way
        assert time.monotonic() < deadline, b"".join(seen)[-500:]
        time.sleep(0.01)
    proc.send_signal(getattr(signal, sig))  # (SIGTERM: a batch scheduler's, before its kill)
    proc.wait(timeout=120)  # (not communicate(): it would race the reader for stderr's tail)
    out = proc.stdout.read()  # (one line: the pipe cannot have filled)
    reader.join(timeout=30)
    err = b"".join(seen).decode()
    assert proc.returncode == code, err[-800:]
    assert "(interrupted)" in out.decode() and "continue with `scn-mujoco train --out" in err
    state = read_metadata(cut)["training"]["state"]
    assert 2 <= state["epoch"] < 60
    assert main(["train", "--out", str(cut), "--resume"]) == 0  # on to the end
    assert main(["train", *args, "--out", str(full)]) == 0
    a, b = load_file(str(full)), load_file(str(cut))
    assert all(torch.equal(a[k], b[k]) for k in a)


def test_no_progress_keeps_bars_out_of_the_log(tiny: Path, tmp_path: Path,
                                               capsys: pytest.CaptureFixture):
    capsys.readouterr()
    assert _train(tiny, tmp_path / "a.safetensors", "--max-steps", "2") == 0
    assert "epoch 1/2" in capsys.readouterr().err  # (the bar's label)
    assert _train(tiny, tmp_path / "b.safetensors", "--max-steps", "2", "--no-progress") == 0
    out = capsys.readouterr()
    assert "epoch 1/2" not in out.err, out.err
    assert "trained 0 epochs, 2 steps (--max-steps reached)" in out.out, out.out


def test_evaluate_refuses_an_action_model_given_as_the_context_model(
        tiny: Path, tmp_path: Path, capsys: pytest.CaptureFixture):
    act = tmp_path / "a.safetensors"
    assert _train(tiny, act, "--max-steps", "2") == 0
    capsys.readouterr()
    assert main(["model", "evaluate", "--agents", "2", "--dataset", str(tiny), "--checkpoint",
                 str(act), "--no-action"]) == 2
    assert "is an action-conditioned model, a context-only model is needed" in \
        capsys.readouterr().err


def test_resume_without_its_optimizer_state_is_refused_before_the_data_load(
        tiny: Path, tmp_path: Path, capsys: pytest.CaptureFixture):
    import shutil

    full = tmp_path / "full.safetensors"
    assert _train(tiny, full, "--max-steps", "2") == 0
    copy = tmp_path / "copy.safetensors"  # weights and sidecar, as the shipped models come
    shutil.copy(full, copy)
    shutil.copy(full.with_suffix(".json"), copy.with_suffix(".json"))
    capsys.readouterr()
    assert main(["train", "--out", str(copy), "--resume"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "has no optimizer state" in err[0], err  # no "training on" line
    optim = tmp_path / "full.optim.safetensors"
    raw = bytearray(optim.read_bytes())
    raw[-1] ^= 0xFF
    optim.write_bytes(bytes(raw))
    assert main(["train", "--out", str(full), "--resume"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "is corrupt or was modified" in err[0], err


def test_model_evaluate_refuses_to_write_over_the_default_models_it_reads(
        tiny: Path, tmp_path: Path, capsys: pytest.CaptureFixture, monkeypatch):
    import scn_mujoco.training.checkpoint as checkpoint

    action, context = tmp_path / "a.safetensors", tmp_path / "c.safetensors"
    assert _train(tiny, action, "--max-steps", "1") == 0
    assert _train(tiny, context, "--max-steps", "1", "--no-action") == 0
    monkeypatch.setattr(checkpoint, "default_checkpoint_path",  # the "shipped" models here
                        lambda n, with_action=True: action if with_action else context)
    before = action.read_bytes(), context.read_bytes()
    capsys.readouterr()
    for out in (action, context):
        assert main(["model", "evaluate", "--agents", "2", "--dataset", str(tiny),
                     "--no-progress", "--json", str(out)]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and "name the same file" in err[0], err
    assert (action.read_bytes(), context.read_bytes()) == before
    # the default context model alone (--no-action) is not taken for a clash with itself
    assert main(["model", "evaluate", "--agents", "2", "--dataset", str(tiny), "--no-progress",
                 "--no-action", "--spread-windows", "0"]) == 0


def test_two_datasets_of_one_name_keep_their_metrics_apart_and_a_copy_is_refused(
        tiny: Path, tmp_path: Path, capsys: pytest.CaptureFixture):
    import json
    import shutil

    other = tmp_path / "c2_seed9.h5"  # X_C,2 too: its metrics overwrote the first's
    generate_dataset(other, DatasetSpec("atrium", 2, 20, 9), workers=1, chunk_size=10,
                     progress=False)
    out = tmp_path / "two.safetensors"
    assert main(["train", *BASE, "--dataset", str(tiny), "--dataset", str(other), "--out",
                 str(out), "--max-steps", "2"]) == 0
    meta = json.loads(out.with_suffix(".json").read_text())
    assert sorted(meta["metrics"]["val_at_stop"]) == sorted([f"X_C,2 ({tiny})", f"X_C,2 ({other})"])
    assert [d["seed"] for d in meta["datasets"]] == [31, 9]
    assert meta["metrics"]["stopped"] == "max_steps"  # (it was null but after the LR floor)
    copy = tmp_path / "copy.h5"
    shutil.copy(tiny, copy)
    capsys.readouterr()
    assert main(["train", *BASE, "--dataset", str(tiny), "--dataset", str(copy), "--out",
                 str(tmp_path / "c.safetensors")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err[-1].endswith(f"--dataset {copy} holds the same data as {tiny} (the same arena,"
                            " agents, experiments, seed, robot and exploration): give it once"), err
    assert not (tmp_path / "c.safetensors").exists()
    # the same data made with the robot's file named by path: the same robot by its contents
    by_path = tmp_path / "by_path.h5"
    generate_dataset(by_path, DatasetSpec("atrium", 2, 20, 31, robot=str(
        Path(__file__).resolve().parents[1] / "assets" / "robots" / "disc.xml")), workers=1,
        chunk_size=10, progress=False)
    assert main(["train", *BASE, "--dataset", str(tiny), "--dataset", str(by_path), "--out",
                 str(tmp_path / "c.safetensors")]) == 2
    assert "holds the same data as" in capsys.readouterr().err


def test_resume_refuses_the_same_spec_made_with_exploration(tiny: Path, tmp_path: Path,
                                                            capsys: pytest.CaptureFixture):
    out = tmp_path / "p.safetensors"
    assert _train(tiny, out, "--max-steps", "1") == 0
    explored = tmp_path / "explored.h5"
    generate_dataset(explored, DatasetSpec("atrium", 2, 20, 31, explore=0.2), workers=1,
                     chunk_size=10, progress=False)
    before = out.read_bytes()
    capsys.readouterr()
    assert main(["train", "--out", str(out), "--resume", "--dataset", str(explored)]) == 2
    err = capsys.readouterr().err
    assert "is not the dataset" in err and "explore 0.2 (trained on 0.0)" in err, err
    assert out.read_bytes() == before
    # a checkpoint of before round 3 records no explore: not compared (it resumed before)
    from scn_mujoco.training.model_cli import _check_same_data

    with open_dataset(explored) as ds:
        recorded = {k: v for k, v in ds.identity().items() if k != "explore"}
        _check_same_data(ds, recorded, out)
        with pytest.raises(ConfigError, match=r"explore 0.2 \(trained on 0.0\)"):
            _check_same_data(ds, {**recorded, "explore": 0.0}, out)


def test_a_finished_run_whose_data_are_gone_has_nothing_to_train(
        tiny: Path, tmp_path: Path, capsys: pytest.CaptureFixture):
    import shutil

    data = tmp_path / "gone.h5"
    shutil.copy(tiny, data)
    out = tmp_path / "fin.safetensors"
    assert _train(data, out, "--epochs", "1") == 0
    data.unlink()
    capsys.readouterr()
    assert main(["train", "--out", str(out), "--resume"]) == 0  # (not "gone.h5 is not there")
    assert "finished (1 epoch," in capsys.readouterr().out
    assert main(["train", "--out", str(out), "--resume", "--epochs", "2"]) == 2
    assert f"gone.h5, which {out} was trained on, is not there" in capsys.readouterr().err


def test_datasets_of_different_robots_get_a_note(tiny: Path, tmp_path: Path,
                                                  capsys: pytest.CaptureFixture):
    square = tmp_path / "square.h5"
    generate_dataset(square, DatasetSpec("atrium", 2, 20, 5, robot="square"), workers=1,
                     chunk_size=10, progress=False)
    capsys.readouterr()
    assert main(["train", *BASE, "--dataset", str(tiny), "--dataset", str(square), "--out",
                 str(tmp_path / "m.safetensors"), "--max-steps", "1", "--no-progress"]) == 0
    err = capsys.readouterr().err
    assert ("note: these datasets were made with 2 different robots (disc, square); the model"
            " learns their mix") in err, err


def test_overwrite_replaces_a_checkpoint_only_when_the_new_run_writes(
        tiny: Path, tmp_path: Path, capsys: pytest.CaptureFixture):
    from safetensors.numpy import load_file

    from scn_mujoco.training.checkpoint import checkpoint_paths

    out = tmp_path / "m.safetensors"
    assert _train(tiny, out) == 0
    files = checkpoint_paths(out)
    before = {p: p.read_bytes() for p in files}
    capsys.readouterr()
    assert _train(tiny, out) == 2  # without --overwrite: refused, named
    assert "--overwrite to replace it" in capsys.readouterr().err
    assert _train(tiny, out, "--overwrite", "--resume") == 2
    assert "give one of them" in capsys.readouterr().err
    assert _train(tiny, out, "--overwrite", "--lr", "-1") == 2  # refused: nothing replaced
    assert {p: p.read_bytes() for p in files} == before
    assert _train(tiny, out, "--overwrite", "--seed", "5") == 0
    meta = read_metadata(out)
    assert meta["training"]["options"]["seed"] == 5  # the new run's, in all three files
    assert all(p.read_bytes() != before[p] for p in files)
    again = tmp_path / "again.safetensors"  # the same weights as a run into a fresh path
    assert _train(tiny, again, "--seed", "5") == 0
    replaced, fresh = load_file(str(out)), load_file(str(again))
    assert replaced.keys() == fresh.keys()
    assert all(np.array_equal(replaced[k], fresh[k]) for k in fresh)


def test_a_run_stopped_mid_epoch_labels_its_losses_as_the_checkpoint_does(
        tiny: Path, tmp_path: Path, capsys: pytest.CaptureFixture):
    out = tmp_path / "mid.safetensors"
    assert _train(tiny, out, "--max-steps", "4") == 0  # epoch 2 of 3-step epochs, unfinished
    printed = capsys.readouterr().out
    metrics = read_metadata(out)["metrics"]
    assert metrics["partial_epoch"] and metrics["partial_epoch_loss"] is not None
    assert (f"loss {metrics['partial_epoch_loss']:.4f} in the unfinished epoch so far,"
            f" {metrics['final_train_loss']:.4f} in the last full epoch") in printed, printed
    done = tmp_path / "done.safetensors"
    assert _train(tiny, done) == 0
    metrics = read_metadata(done)["metrics"]
    assert metrics["partial_epoch_loss"] is None
    assert f"final loss {metrics['final_train_loss']:.4f}" in capsys.readouterr().out


def test_model_evaluate_names_the_datasets_robot_and_notes_models_of_another(
        tmp_path: Path, capsys: pytest.CaptureFixture):
    import json

    robot = tmp_path / "puck.xml"  # the shipped disc's physics under another name and file
    disc = Path(__file__).resolve().parents[1] / "assets" / "robots" / "disc.xml"
    robot.write_text(disc.read_text().replace('model="disc"',
                                                                      'model="puck"'))
    data = tmp_path / "p2.h5"
    generate_dataset(data, DatasetSpec("atrium", 2, 8, 3, robot=str(robot)), workers=1,
                     progress=False)
    out = tmp_path / "r.json"
    assert main(["model", "evaluate", "--agents", "2", "--dataset", str(data), "--no-action",
                 "--no-progress", "--json", str(out)]) == 0  # the shipped (disc) model
    err = capsys.readouterr().err
    assert ("the models scoring X_C,2" in err and "scn_n2_context.safetensors was trained on"
            " data of 'disc', not of 'puck'") in err, err
    r = json.loads(out.read_text())["datasets"]["X_C,2"]
    assert r["robot"] == str(robot) and len(r["robot_sha256"]) == 64

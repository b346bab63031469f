"""Training sanity (non-finite loss/weights, empty data, bad settings) and exact resuming."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch
from safetensors.torch import load_file

from scn_mujoco.errors import CheckpointError, ConfigError, DatasetError, TrainingError
from scn_mujoco.training.checkpoint import checkpoint_paths, read_metadata
from scn_mujoco.training.train import TrainData, train
from scn_mujoco.training.train_config import TrainConfig

K = 3


def learnable_data(n: int, count: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """tau_1 = s1 when the first feature of the last step is positive, else s1^-1."""
    rng = np.random.default_rng(seed)
    x = rng.normal(size=(count, 7, 2 * n + 1)).astype(np.float32)
    tokens = np.zeros((count, K), dtype=np.int8)
    tokens[:, 0] = np.where(x[:, -1, 0] > 0, 1, -1)
    return x, tokens


RUN = {"progress": False, "num_threads": 1}


def _data(count: int = 300) -> TrainData:
    x, t = learnable_data(2, count, seed=0)
    xv, tv = learnable_data(2, 60, seed=2)
    return TrainData("toy", x, t, val_inputs=xv, val_tokens=tv)


def _cfg(**kw: object) -> TrainConfig:
    return TrainConfig(**{"n": 2, "epochs": 3, "batch_size": 64, "lr": 1e-2, "seed": 5,
                          "hidden": 12, **kw})  # type: ignore[arg-type]


def _assert_same_tensors(a: Path, b: Path) -> None:
    ta, tb = load_file(str(a)), load_file(str(b))
    assert ta.keys() == tb.keys()
    for k in ta:
        assert torch.equal(ta[k], tb[k]), k
    oa, ob = (load_file(str(checkpoint_paths(p)[2])) for p in (a, b))
    for k in oa:
        assert torch.equal(oa[k], ob[k]), k


def test_mid_epoch_interruption_resumes_bit_for_bit(tmp_path: Path):
    data = [_data()]
    full = train(data, _cfg(), out_path=tmp_path / "full.safetensors", **RUN)
    part = train(data, _cfg(), out_path=tmp_path / "part.safetensors", max_steps=7, **RUN)
    assert part.stopped == "max_steps" and part.steps == 7 and part.epochs == 1
    assert read_metadata(part.path)["training"]["state"]["batch"] == 2  # 5 batches per epoch
    assert 0 <= part.metrics["val_at_stop"]["toy"]["tau1"] <= 1
    again = train(data, _cfg(), out_path=tmp_path / "part.safetensors",
                  resume_from=tmp_path / "part.safetensors", max_steps=12, **RUN)
    assert again.steps == 12
    done = train(data, _cfg(), out_path=tmp_path / "part.safetensors",
                 resume_from=tmp_path / "part.safetensors", **RUN)
    assert done.steps == full.steps and done.epochs == 3
    _assert_same_tensors(full.path, done.path)
    assert [h["loss"] for h in done.history] == [h["loss"] for h in full.history]
    assert "val_log_loss[toy]" in full.history[0] and full.history[-1]["val_tau1[toy]"] > 0.5


def test_timed_saves_do_not_change_the_run(tmp_path: Path):
    data = [_data()]
    a = train(data, _cfg(epochs=2), out_path=tmp_path / "a.safetensors", **RUN)
    b = train(data, _cfg(epochs=2), out_path=tmp_path / "b.safetensors", save_every_s=1e-9, **RUN)
    _assert_same_tensors(a.path, b.path)


@pytest.mark.parametrize("field,value", [("batch_size", 32), ("seed", 6), ("lr", 2e-2),
                                         ("hidden", 16)])
def test_resume_with_a_different_setting_is_refused(tmp_path: Path, field: str, value: object):
    out = tmp_path / "m.safetensors"
    train([_data()], _cfg(epochs=1), out_path=out, **RUN)
    before = out.read_bytes()
    with pytest.raises(CheckpointError, match=field):
        train([_data()], _cfg(epochs=2, **{field: value}), out_path=out, resume_from=out, **RUN)
    assert out.read_bytes() == before


def test_divergence_stops_without_a_checkpoint(tmp_path: Path):
    out = tmp_path / "nan.safetensors"
    with pytest.raises(TrainingError, match="diverged"):
        train([_data()], _cfg(lr=1e38), out_path=out, **RUN)
    assert not any(tmp_path.iterdir())


def test_divergence_in_the_last_step_writes_nothing(tmp_path: Path):
    out = tmp_path / "nan1.safetensors"
    with pytest.raises(TrainingError, match="not finite"):  # one batch: weights checked at save
        train([_data(50)], _cfg(lr=1e38, batch_size=1000, epochs=1), out_path=out, **RUN)
    assert not any(tmp_path.iterdir())


def test_non_finite_inputs_and_empty_data_are_refused(tmp_path: Path):
    d = _data()
    x = d.inputs.copy()
    x[3, 2, 1] = np.nan
    with pytest.raises(DatasetError, match="non-finite"):
        train([TrainData("nan", x, d.tokens)], _cfg(), out_path=tmp_path / "m", **RUN)
    with pytest.raises(DatasetError, match="no training examples"):
        train([TrainData("empty", d.inputs[:0], d.tokens[:0])], _cfg(), out_path=tmp_path / "m",
              **RUN)
    assert not any(tmp_path.iterdir())


@pytest.mark.parametrize("kw", [{"lr": float("inf")}, {"lr": float("nan")}, {"lr": 0.0},
                                {"epochs": 0}, {"batch_size": -1}, {"seed": -1},
                                {"seed": 2**63}, {"dropout": 1.0}, {"min_lr": 1.0}])
def test_bad_settings_are_refused(kw):
    with pytest.raises(ConfigError):
        _cfg(**kw)


def test_max_steps_must_be_positive(tmp_path: Path):
    with pytest.raises(ConfigError, match="max_steps"):
        train([_data()], _cfg(), out_path=tmp_path / "m", max_steps=0, **RUN)


def test_max_train_seconds_stops_resumably(tmp_path: Path):
    data = [_data()]
    out = tmp_path / "t.safetensors"
    first = train(data, _cfg(), out_path=out, max_train_s=1e-9, **RUN)
    assert first.stopped == "time" and first.steps == 1
    full = train(data, _cfg(), out_path=tmp_path / "f.safetensors", **RUN)
    done = train(data, _cfg(), out_path=out, resume_from=out, **RUN)
    _assert_same_tensors(full.path, done.path)

"""Tests of training, checkpoints and accuracy tables."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch
from safetensors import safe_open
from safetensors.torch import load_file, save_file

from scn_mujoco.errors import CheckpointError, ConfigError, DatasetError
from scn_mujoco.topology.permutohedron import topologies
from scn_mujoco.training.accuracy import accuracy_report, accuracy_tables, format_tables
from scn_mujoco.training.checkpoint import (
    checkpoint_paths,
    default_checkpoint_path,
    load_checkpoint,
    save_checkpoint,
    sha256_file,
)
from scn_mujoco.training.model import ModelConfig, TopologyPredictor
from scn_mujoco.training.train import (
    TrainData,
    _batches,
    resolve_device,
    schedule_step,
    train,
)
from scn_mujoco.training.train_config import TrainConfig

K = 3


def learnable_data(n: int, count: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """tau_1 = s1 when the first feature of the last step is positive, else s1^-1; a third of
    the examples have a larger |feature| and a second token s1 (word s1 s1 / s1^-1 s1^-1)."""
    rng = np.random.default_rng(seed)
    x = rng.normal(size=(count, 7, 2 * n + 1)).astype(np.float32)
    sign = np.where(x[:, -1, 0] > 0, 1, -1)
    tokens = np.zeros((count, K), dtype=np.int8)
    tokens[:, 0] = sign
    two = np.abs(x[:, -1, 0]) > 1.0
    tokens[two, 1] = sign[two]
    return x, tokens


def tiny_train(tmp: Path, name: str, **kw: object):  # type: ignore[no-untyped-def]
    x, t = learnable_data(2, 600, seed=0)
    xt, tt = learnable_data(2, 200, seed=1)
    data = TrainData("toy", x, t, xt, tt, identity={"sha256": "abc"})
    cfg = dict(epochs=6, batch_size=100, lr=1e-2, seed=3, hidden=16)
    run = {"progress": False, "num_threads": 1}
    for k, v in kw.items():
        (run if k in ("resume_from", "max_steps", "save_every_s", "device") else cfg)[k] = v
    return train([data], TrainConfig(n=2, **cfg), out_path=tmp / f"{name}.safetensors",  # type: ignore[arg-type]
                 **run)  # type: ignore[arg-type]


def test_training_loss_falls_and_checkpoint_records_it(tmp_path: Path) -> None:
    res = tiny_train(tmp_path, "m")
    losses = [h["loss"] for h in res.history]
    assert len(losses) == 6 and res.epochs == 6 and res.steps == 36
    assert losses[-1] < 0.6 * losses[0]
    assert res.history[-1]["token_acc"] > res.history[0]["token_acc"]
    assert res.metrics["test"]["toy"]["tau1"] > 0.8
    model, meta = load_checkpoint(res.path, expect_n=2, expect_action=True)
    assert meta["n"] == 2 and meta["with_action"] is True
    assert meta["vocabulary"] == ["e", "s1", "s1^-1"]
    assert meta["windows"] == {"T_p": 4, "T_f": 3, "T_h": 15, "K": 3}
    assert meta["hyperparameters"]["hidden"] == 16
    assert meta["datasets"][0] == {"name": "toy", "sha256": "abc", "n_train": 600, "n_val": 0,
                                   "n_test": 200}
    assert meta["metrics"]["final_train_loss"] == pytest.approx(losses[-1])
    assert meta["metrics"]["examples_per_s"] > 0
    assert meta["training"]["state"]["epoch"] == 6
    assert meta["training"]["config"] == TrainConfig(n=2, epochs=6, batch_size=100, lr=1e-2,
                                                     seed=3, hidden=16).to_dict()
    x, _ = learnable_data(2, 50, seed=5)
    rep = accuracy_report(model, x, learnable_data(2, 50, seed=5)[1])
    assert rep["tau1"] > 0.8


def test_resume_continues_like_an_uninterrupted_run(tmp_path: Path) -> None:
    full = tiny_train(tmp_path, "full", epochs=3)
    tiny_train(tmp_path, "part", epochs=2)
    resumed = tiny_train(tmp_path, "resumed", epochs=3, resume_from=tmp_path / "part.safetensors")
    assert resumed.epochs == 3 and resumed.steps == full.steps
    a, b = load_file(str(full.path)), load_file(str(resumed.path))
    for k in a:
        torch.testing.assert_close(a[k], b[k], rtol=1e-5, atol=1e-6)


def test_max_steps_stops_and_saves(tmp_path: Path) -> None:
    res = tiny_train(tmp_path, "short", max_steps=4)
    assert res.steps == 4 and res.stopped == "max_steps" and res.epochs == 0
    assert res.path.is_file() and checkpoint_paths(res.path)[1].is_file()


def test_proportional_batches() -> None:
    batches = _batches([100, 300], 100, np.random.default_rng(0))
    assert len(batches) == 4
    assert all(len(b[0]) == 25 and len(b[1]) == 75 for b in batches)
    second = np.sort(np.concatenate([b[1].numpy() for b in batches]))
    np.testing.assert_array_equal(second, np.arange(300))


def test_schedule_step() -> None:
    s = schedule_step(1e-3, None, 0, 1.0)
    assert s == (1e-3, 1.0, 0, False)
    s = schedule_step(1e-3, 1.0, 2, 1.0)  # third epoch without improvement: halve
    assert s.lr == pytest.approx(5e-4) and s.bad == 0 and not s.stop
    s = schedule_step(1e-3, 1.0, 1, 0.5)
    assert s == (1e-3, 0.5, 0, False)
    s = schedule_step(1.5625e-5, 1.0, 2, 1.0)  # halving would go below 1e-5: stop
    assert s.stop and s.lr == pytest.approx(1.5625e-5)


def test_bad_dataset_is_refused(tmp_path: Path) -> None:
    x, t = learnable_data(2, 20, seed=0)
    with pytest.raises(DatasetError, match="n=3"):
        train([TrainData("d", x, t)], TrainConfig(n=3, epochs=1), out_path=tmp_path / "m",
              progress=False)
    bad = t.copy()
    bad[0] = [0, 1, 0]
    with pytest.raises(DatasetError, match="after the identity"):
        train([TrainData("d", x, bad)], TrainConfig(n=2, epochs=1), out_path=tmp_path / "m",
              progress=False)


def small_model(n: int, with_action: bool = True) -> TopologyPredictor:
    torch.manual_seed(0)
    return TopologyPredictor(ModelConfig(n=n, with_action=with_action, hidden=8)).eval()


def test_checkpoint_round_trip(tmp_path: Path) -> None:
    model = small_model(3)
    path = save_checkpoint(tmp_path / "c.safetensors", model, metrics={"x": float("nan")})
    loaded, meta = load_checkpoint(tmp_path / "c.json", expect_n=3)
    x = np.random.default_rng(0).normal(size=(4, 7, 7)).astype(np.float32)
    tops = topologies(3, K)
    np.testing.assert_array_equal(
        model.topology_distribution(x, tops), loaded.topology_distribution(x, tops)
    )
    assert meta["metrics"]["x"] is None  # non-finite metrics are stored as null
    assert meta["weights_sha256"] == sha256_file(path)
    with safe_open(str(path), framework="pt") as f:  # plain tensors, description embedded
        assert "meta" in f.metadata()


def test_checkpoint_refusals(tmp_path: Path) -> None:
    path = save_checkpoint(tmp_path / "c.safetensors", small_model(3))
    with pytest.raises(CheckpointError, match=r"trained for n=3 agents, 4 are needed here"):
        load_checkpoint(path, expect_n=4)
    with pytest.raises(CheckpointError, match="action-conditioned model, a context-only"):
        load_checkpoint(path, expect_action=False)
    with pytest.raises(CheckpointError, match="does not exist"):
        load_checkpoint(tmp_path / "missing.safetensors")


def test_tampered_weights_are_refused(tmp_path: Path) -> None:
    path = save_checkpoint(tmp_path / "c.safetensors", small_model(2))
    data = bytearray(path.read_bytes())
    data[-10] ^= 0xFF
    path.write_bytes(bytes(data))
    with pytest.raises(CheckpointError, match=r"c\.safetensors is corrupt or was modified"):
        load_checkpoint(path)


def test_edited_sidecar_is_refused(tmp_path: Path) -> None:
    path = save_checkpoint(tmp_path / "c.safetensors", small_model(2))
    sidecar = path.with_suffix(".json")
    meta = json.loads(sidecar.read_text())
    meta["with_action"] = False
    sidecar.write_text(json.dumps(meta))
    with pytest.raises(CheckpointError, match="does not match the description"):
        load_checkpoint(path)
    sidecar.unlink()
    with pytest.raises(CheckpointError, match="no metadata file"):
        load_checkpoint(path)


def test_missing_tensor_is_refused(tmp_path: Path) -> None:
    path = save_checkpoint(tmp_path / "c.safetensors", small_model(2))
    with safe_open(str(path), framework="pt") as f:
        metadata = f.metadata()
    tensors = load_file(str(path))
    del tensors["head.bias"]
    save_file(tensors, str(path), metadata)
    sidecar = path.with_suffix(".json")
    meta = json.loads(sidecar.read_text())
    meta["weights_sha256"] = sha256_file(path)  # a consistent but incomplete checkpoint
    sidecar.write_text(json.dumps(meta))
    with pytest.raises(CheckpointError, match="missing tensors.*head.bias"):
        load_checkpoint(path)


def test_non_finite_weights_are_refused(tmp_path: Path) -> None:
    path = save_checkpoint(tmp_path / "c.safetensors", small_model(2))
    with safe_open(str(path), framework="pt") as f:
        metadata = f.metadata()
    tensors = load_file(str(path))
    tensors["decoder.bias_hh_l0"][3] = float("nan")
    save_file(tensors, str(path), metadata)
    sidecar = path.with_suffix(".json")
    meta = json.loads(sidecar.read_text())
    meta["weights_sha256"] = sha256_file(path)  # consistent, but the model cannot score
    sidecar.write_text(json.dumps(meta))
    with pytest.raises(CheckpointError, match="decoder.bias_hh_l0 holds NaN or infinite"):
        load_checkpoint(path)


def test_default_checkpoint_path() -> None:
    p = default_checkpoint_path(4)
    assert p.name == "scn_n4_action.safetensors" and p.parent.name == "models"
    assert default_checkpoint_path(3, with_action=False).name == "scn_n3_context.safetensors"


def test_accuracy_tables_hand_case() -> None:
    true = np.array([[1, 0, 0], [1, -1, 0], [-1, 0, 0], [0, 0, 0], [0, 0, 0]], dtype=np.int8)
    pred = np.array([[1, 0, 0], [1, 1, 0], [1, 0, 0], [0, 0, 0], [-1, 0, 0]], dtype=np.int8)
    r = accuracy_tables(pred, true, 2)
    assert r["n_examples"] == 5
    assert r["tau"] == pytest.approx(2 / 5)  # rows 0 and 3 fully right
    assert r["tau1"] == pytest.approx(3 / 5)
    assert r["tau2"] == pytest.approx(4 / 5)
    assert r["tau3"] == pytest.approx(1.0)
    assert r["per_token"] == {"e": 0.5, "s1": 1.0, "s1^-1": 0.0}
    assert r["prior"] == {"e": pytest.approx(0.4), "s1": pytest.approx(0.4),
                          "s1^-1": pytest.approx(0.2)}  # fmt: skip
    assert r["random"] == pytest.approx(1 / 3)
    r3 = accuracy_tables(true[:, :], true, 3)
    assert r3["per_token"]["s2"] is None and r3["tau"] == 1.0
    text = format_tables({"X_C,2": r, "X_C,3": r3})
    assert "| X_C,2" in text and "0.40" in text and "Prior baseline" in text
    assert "s2^-1" in text and "Random guessing" in text
    assert "0.33" in text and "0.20" in text  # random guessing for n=2 and n=3


def test_training_stops_at_the_learning_rate_floor(tmp_path: Path) -> None:
    kw = dict(epochs=10, lr=1.5e-9, min_lr=1e-9, lr_patience=1, dropout=0.0)
    res = tiny_train(tmp_path, "floor", **kw)
    assert res.stopped == "lr_floor" and res.epochs == 2
    again = tiny_train(tmp_path, "floor2", resume_from=res.path, **kw)
    assert again.stopped == "lr_floor" and again.epochs == 2 and again.steps == res.steps


def test_resuming_a_finished_run_in_place_leaves_its_checkpoint_untouched(tmp_path: Path) -> None:
    res = tiny_train(tmp_path, "done", epochs=2)
    files = sorted(tmp_path.iterdir())
    before = {f.name: f.read_bytes() for f in files}
    again = tiny_train(tmp_path, "done", epochs=2, resume_from=res.path)
    assert {f.name: f.read_bytes() for f in sorted(tmp_path.iterdir())} == before
    assert (again.epochs, again.steps, again.stopped) == (2, res.steps, "epochs")
    assert again.metrics["test"] == res.metrics["test"] and again.metrics["test"]
    more = tiny_train(tmp_path, "done", epochs=3, resume_from=res.path)  # a raised target trains
    assert more.epochs == 3 and more.steps > res.steps


def test_device_names_are_checked_and_cpu_is_the_default_run(tmp_path: Path) -> None:
    assert resolve_device(None) == torch.device("cpu") == resolve_device("cpu")
    for bad in ("gpu", "cuda:x", "", "tpu"):
        with pytest.raises(ConfigError, match="--device must be cpu, cuda or cuda:N"):
            resolve_device(bad)
    if not torch.cuda.is_available():
        with pytest.raises(ConfigError, match="no CUDA GPU"):
            resolve_device("cuda")
    default = tiny_train(tmp_path, "default", epochs=2)
    cpu = tiny_train(tmp_path, "cpu", epochs=2, device="cpu")
    a, b = load_file(str(default.path)), load_file(str(cpu.path))
    assert a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)
    assert cpu.metrics["device"] == "cpu"
    assert load_checkpoint(cpu.path)[1]["metrics"]["device"] == "cpu"


@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs a CUDA GPU (issue 11, item 8)")
def test_a_gpu_trained_checkpoint_scores_on_cpu_as_on_the_gpu(tmp_path: Path) -> None:
    full = tiny_train(tmp_path, "gpu", epochs=3, device="cuda")
    assert full.metrics["device"].startswith("cuda")
    model, _ = load_checkpoint(full.path, expect_n=2, expect_action=True)
    assert model.device.type == "cpu"
    x, t = learnable_data(2, 300, seed=7)
    on_cpu = model.log_prob(x, t)
    words = [w.word for w in topologies(2, K)]
    dist_cpu = model.topology_distribution(x[:20], words)
    on_gpu = model.to("cuda").log_prob(x, t)
    np.testing.assert_allclose(on_gpu, on_cpu, rtol=1e-4, atol=1e-5)
    # the planner's scorer reads a GPU model's weights too (its kernels run on the CPU)
    np.testing.assert_allclose(model.topology_distribution(x[:20], words), dist_cpu,
                               rtol=1e-5, atol=1e-6)
    # a mid-epoch stop on the GPU resumes with the recorded dropout RNG state: the GPU
    # generator is moved on in between, so only a restored state gives the same masks
    tiny_train(tmp_path, "part", epochs=3, max_steps=8, device="cuda")
    torch.cuda.manual_seed_all(12345)
    torch.rand(1000, device="cuda")
    resumed = tiny_train(tmp_path, "resumed", epochs=3, device="cuda",
                         resume_from=tmp_path / "part.safetensors")
    again = tiny_train(tmp_path, "again", epochs=3, device="cuda")
    a, b = load_file(str(again.path)), load_file(str(resumed.path))
    for k in a:
        torch.testing.assert_close(a[k], b[k], rtol=1e-5, atol=1e-6)

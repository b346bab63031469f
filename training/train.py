"""Training of the topology predictor (paper section V-D).

RMSProp (alpha 0.99), batches of 10,000, learning rate 1e-3 halved whenever the epoch's training
loss has not improved for 3 epochs; training stops when the next halving would take the rate
below 1e-5, or when the epochs run out. Every mini-batch holds a proportional share of every
dataset: each epoch, each dataset's indices are shuffled and split into the same number of
chunks, and batch b is the union of the b-th chunks.

The loss is the token cross-entropy of the teacher-forced decoder, averaged over the scored
positions: those up to and including the first e of the target (later tokens are e with
probability 1 by construction, see :mod:`scn_mujoco.training.model`).

Randomness: epoch e shuffles with ``numpy.random.default_rng([seed, e])`` and seeds dropout with
``torch.manual_seed``, so a resumed run repeats the epochs an uninterrupted one would run.
A checkpoint is written atomically after every epoch (see :mod:`scn_mujoco.training.checkpoint`),
with the optimizer state for ``resume_from``, and mid-epoch when ``max_steps`` or ``save_every_s``
stops or pauses the run: it then holds the position inside the epoch, its partial sums and the
dropout RNG state, and a resume continues bit for bit where the run stopped (with the code that
wrote it: the masks depend on how the model draws them, :func:`~scn_mujoco.training.model.dropout`;
a checkpoint of an older version continues with the same distribution, other masks).

Sanity: a non-finite loss (checked every step) or non-finite weights (checked before every save)
raise :class:`~scn_mujoco.errors.TrainingError`; the bad state is never written.

Examples live in memory as torch tensors for the whole run (``torch.from_numpy``: no copy); a
batch is one ``index_select`` per dataset.

Device: ``device="cuda"`` (``train --device cuda``) holds the model, its optimizer and every
example on that GPU (n = 4 at paper scale: ~6 GB); batches, shuffling and the schedule are the
same, the arithmetic is not (GPU kernels sum in other orders), so a GPU run is not the CPU run
bit for bit. Checkpoints are always written from CPU copies and load on either; a mid-epoch
resume on the device that wrote it draws the same dropout masks (its GPU RNG state is
recorded), so it continues as the uninterrupted run did, to the GPU kernels' own determinism
(cuDNN's LSTM backward is not guaranteed bit for bit); on another device the masks of that
epoch's rest differ.
"""

from __future__ import annotations

import contextlib
import math
import os
import signal
import sys
import threading
import time
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np
import torch
import torch.nn.functional as F
from tqdm import tqdm

from scn_mujoco.errors import (
    CheckpointError,
    ConfigError,
    DatasetError,
    ScnError,
    Terminated,
    TrainingError,
)

from .accuracy import accuracy_report
from .checkpoint import checkpoint_paths, load_checkpoint, load_optimizer_state, save_checkpoint
from .model import ModelConfig, TopologyPredictor, check_padding, loss_mask, tokens_to_indices
from .train_config import TrainConfig, TrainState

RMSPROP_ALPHA = 0.99


@dataclass(frozen=True)
class TrainData:
    """One labelled dataset, independent of the dataset module.

    Attributes:
        name: dataset name (e.g. "X_C,4").
        inputs: (N, T, 2n+1) float32 features (see :func:`features.build_inputs`).
        tokens: (N, K) int8 signed tokens, 0-padded.
        test_inputs: optional (M, T, 2n+1) held-out features.
        test_tokens: optional (M, K) held-out tokens.
        identity: extra identity recorded in the checkpoint (e.g. {"sha256": ..., "path": ...}).
        val_inputs, val_tokens: optional validation examples (from training experiments,
            never the test split), evaluated after every epoch.
    """

    name: str
    inputs: np.ndarray
    tokens: np.ndarray
    test_inputs: np.ndarray | None = None
    test_tokens: np.ndarray | None = None
    identity: Mapping[str, Any] = field(default_factory=dict)
    val_inputs: np.ndarray | None = None
    val_tokens: np.ndarray | None = None


@dataclass
class TrainResult:
    """Outcome of :func:`train`.

    Attributes:
        path: checkpoint weights path.
        epochs: completed epochs (including those before a resume).
        steps: optimizer steps (including those before a resume).
        final_loss: last completed epoch's mean training loss (or the partial epoch's).
        lr: learning rate at the end.
        stopped: "lr_floor", "epochs", "max_steps", "time" or "interrupted" (Ctrl-C or
            SIGTERM).
        signal: the signal that interrupted it (SIGINT or SIGTERM), else None.
        history: one dict per epoch (epoch, loss, token_acc, lr, wall_s, test accuracies).
        metrics: the metrics stored in the checkpoint.
    """

    path: Path
    epochs: int
    steps: int
    final_loss: float
    lr: float
    stopped: str
    history: list[dict[str, Any]]
    metrics: dict[str, Any]
    signal: int | None = None


class ScheduleState(NamedTuple):
    """Learning-rate schedule after an epoch: rate, best loss, bad epochs, stop flag."""

    lr: float
    best: float
    bad: int
    stop: bool


def schedule_step(
    lr: float,
    best: float | None,
    bad: int,
    loss: float,
    *,
    factor: float = 0.5,
    patience: int = 3,
    min_lr: float = 1e-5,
) -> ScheduleState:
    """One epoch of the paper's schedule.

    An epoch improves when its loss is below the best so far by a relative 1e-4. After
    ``patience`` epochs in a row without improvement the rate is multiplied by ``factor``; when
    that would take it below ``min_lr``, ``stop`` is set instead (the rate stays).
    """
    if best is None or loss < best * (1.0 - 1e-4):
        return ScheduleState(lr, loss, 0, False)
    bad += 1
    if bad < patience:
        return ScheduleState(lr, best, bad, False)
    if lr * factor < min_lr * (1.0 - 1e-9):
        return ScheduleState(lr, best, 0, True)
    return ScheduleState(lr * factor, best, 0, False)


def _check_data(d: TrainData, n: int, config: ModelConfig) -> None:
    """Raise DatasetError unless d fits a model for n agents (naming its file where known)."""
    path = d.identity.get("path") if isinstance(d.identity, Mapping) else None
    name = f"{d.name} in {path}" if path else d.name
    if len(d.tokens) == 0:
        raise DatasetError(f"dataset {name}: no training examples")
    pairs = [("training", d.inputs, d.tokens)]
    for part in ("test", "val"):
        x, t = getattr(d, f"{part}_inputs"), getattr(d, f"{part}_tokens")
        if (x is None) != (t is None):
            raise DatasetError(f"dataset {name}: {part} inputs and tokens must come together")
        if x is not None:
            pairs.append((part, x, t))
    for part, x, t in pairs:
        x, t = np.asarray(x), np.asarray(t)
        if x.size and not np.isfinite(x).all():
            raise DatasetError(f"dataset {name} ({part}): inputs hold non-finite values")
        want = (config.n_steps, config.n_features)
        if x.ndim != 3 or x.shape[1:] != want:
            raise DatasetError(
                f"dataset {name} ({part}): inputs have shape {x.shape}, a "
                f"{'context+action' if config.with_action else 'context-only'} model for n={n} "
                f"needs (N, {want[0]}, {want[1]})"
            )
        if t.ndim != 2 or t.shape != (len(x), config.K):
            raise DatasetError(
                f"dataset {name} ({part}): tokens have shape {t.shape}, expected "
                f"({len(x)}, {config.K})"
            )
        if t.size and (t.min() < -(n - 1) or t.max() > n - 1):
            raise DatasetError(f"dataset {name} ({part}): token out of range for n={n}")
        try:
            check_padding(t)
        except ConfigError as exc:
            raise DatasetError(f"dataset {name} ({part}): {exc}") from exc


def _batches(sizes: Sequence[int], batch_size: int, rng: np.random.Generator) -> list[list[Any]]:
    """Per batch, one index array per dataset (proportional shares of a shuffled epoch)."""
    n_batches = max(1, math.ceil(sum(sizes) / batch_size))
    chunks = [np.array_split(rng.permutation(s), n_batches) for s in sizes]
    return [[torch.from_numpy(c[b]) for c in chunks] for b in range(n_batches)]


def _loss(model: TopologyPredictor, x: torch.Tensor, y: torch.Tensor) -> tuple[Any, ...]:
    """(mean loss, scored positions, correct tokens) of a teacher-forced batch."""
    logits = model(x, y)
    mask = loss_mask(y)
    ce = F.cross_entropy(logits.reshape(-1, model.V), y.reshape(-1), reduction="none")
    count = mask.sum()
    loss = (ce.view_as(y) * mask).sum() / count.clamp(min=1)
    correct = ((logits.argmax(-1) == y) & mask).sum()
    return loss, int(count), int(correct)


class _Data(NamedTuple):
    """The training examples of every dataset as tensors: inputs, class indices, sizes."""

    xs: list[torch.Tensor]
    ys: list[torch.Tensor]
    sizes: list[int]


def train(
    datasets: Sequence[TrainData],
    config: TrainConfig,
    *,
    out_path: str | os.PathLike[str],
    resume_from: str | os.PathLike[str] | None = None,
    max_steps: int | None = None,
    save_every_s: float | None = None,
    progress: bool = True,
    num_threads: int | None = None,
    record: Mapping[str, Any] | None = None,
    max_train_s: float | None = None,
    device: str | torch.device | None = None,
    stop_signals: Sequence[int] = (signal.SIGINT,),
) -> TrainResult:
    """Train (or resume training) a topology predictor and checkpoint it after every epoch.

    Args:
        datasets: one or more datasets for ``config.n`` (mini-batches mix them proportionally).
        config: the run's settings. On resume it must equal the checkpoint's (``epochs``, the
            target, may be larger); CheckpointError names the settings that differ.
        out_path: checkpoint path (``x.safetensors``; ``x.json`` and ``x.optim.safetensors``
            are written beside it).
        resume_from: a checkpoint written by this function: weights, optimizer, schedule and
            the position inside an unfinished epoch are restored.
        max_steps: stop after this many optimizer steps in total (this invocation only; a
            mid-epoch checkpoint is written and a resume continues from it exactly).
        save_every_s: also write a mid-epoch checkpoint after this many seconds [s] of training
            since the last save (long epochs in jobs that may be killed).
        progress: show a tqdm bar on stderr.
        num_threads: torch CPU threads (default: all cores); restored on return.
        max_train_s: stop (like ``max_steps``) once the time inside training steps, summed over
            all invocations (``TrainState.train_s``), reaches this many seconds [s]: learning
            curves at equal compute time.
        record: the options that produced the data (the CLI's), recorded in the checkpoint as
            ``meta["training"]["options"]`` for ``train --resume``.
        device: where to train (``cpu``, the default, ``cuda`` or ``cuda:N``; see the module
            docstring). Not part of the run's identity: a resume may use another.
        stop_signals: signals that stop the run after its current step, which then saves a
            resumable checkpoint (``stopped="interrupted"``; a second one stops at once). The
            default is Ctrl-C alone; the CLI adds SIGTERM, which a script calling this may want
            to keep ending its process.

    Returns:
        :class:`TrainResult`.

    Raises:
        ConfigError: bad arguments; DatasetError: data that does not fit (or no examples);
        CheckpointError: a resume checkpoint that is missing, tampered with or of another run;
        TrainingError: a non-finite loss or non-finite weights (nothing written for them).
    """
    if not datasets:
        raise ConfigError("train needs at least one dataset")
    if max_steps is not None and (isinstance(max_steps, bool) or max_steps < 1):
        raise ConfigError(f"max_steps must be a positive integer, got {max_steps}")
    for name, v in (("save_every_s", save_every_s), ("max_train_s", max_train_s)):
        if v is not None and not (math.isfinite(v) and v > 0):
            raise ConfigError(f"{name} must be a positive number of seconds, got {v}")
    where = resolve_device(device)
    prev_threads = torch.get_num_threads()
    torch.set_num_threads(num_threads or os.cpu_count() or 1)
    try:
        run = _Run(datasets, config, Path(out_path), resume_from, record, where)
        run.max_train_s = max_train_s
        run.stop_signals = tuple(stop_signals)
        return run.run(max_steps, save_every_s, progress)
    finally:
        torch.set_num_threads(prev_threads)


def resolve_device(device: str | torch.device | None) -> torch.device:
    """``None``/``"cpu"`` -> CPU, ``"cuda"``/``"cuda:N"`` -> that GPU, checked to exist.

    Raises:
        ConfigError: not a device name, or a GPU this machine does not have.
    """
    if device is None:
        return torch.device("cpu")
    try:
        where = torch.device(device)
    except (RuntimeError, TypeError, ValueError):
        raise ConfigError(f"--device must be cpu, cuda or cuda:N, got {device!r}") from None
    if where.type == "cpu":
        return torch.device("cpu")  # (torch also takes "cpu:N": one CPU device all the same)
    if where.type != "cuda":
        raise ConfigError(f"--device must be cpu, cuda or cuda:N, got {device!r}")
    if not torch.cuda.is_available():
        raise ConfigError(f"--device {device}: this machine has no CUDA GPU that torch can use"
                          " (torch.cuda.is_available() is False); train with --device cpu")
    count = torch.cuda.device_count()
    if where.index is not None and not 0 <= where.index < count:
        raise ConfigError(f"--device {device}: this machine has {count} CUDA GPU(s),"
                          f" cuda:0..cuda:{count - 1}")
    return where if where.index is not None else torch.device("cuda", torch.cuda.current_device())


class _Run:
    """One invocation of :func:`train`: model, optimizer, data and state, and their saving."""

    def __init__(self, datasets: Sequence[TrainData], config: TrainConfig, out_path: Path,
                 resume_from: str | os.PathLike[str] | None,
                 record: Mapping[str, Any] | None = None,
                 device: torch.device | None = None) -> None:
        self.datasets, self.config, self.out_path = list(datasets), config, out_path
        self.device = device if device is not None else torch.device("cpu")
        self.record = dict(record or {})
        #: resuming the checkpoint at out_path itself (a finished one is then left untouched)
        self.in_place = (resume_from is not None
                         and Path(resume_from).resolve() == Path(out_path).resolve())
        self.recorded_metrics: dict[str, Any] | None = None
        if resume_from is not None:
            model, meta = load_checkpoint(resume_from, expect_n=config.n,
                                          expect_action=config.with_action)
            self.recorded_metrics = meta.get("metrics")
            training = meta.get("training", {})
            recorded = TrainConfig.from_dict(training.get("config"), f"checkpoint {resume_from}")
            diff = recorded.differences(config)
            if diff:
                raise CheckpointError(
                    f"checkpoint {resume_from} was trained with "
                    + ", ".join(f"{k}={getattr(recorded, k)!r}" for k in diff)
                    + "; resuming needs the same settings ("
                    + ", ".join(f"{k}={getattr(config, k)!r}" for k in diff) + " given)"
                )
            self.state = TrainState.from_dict(training.get("state"), f"checkpoint {resume_from}")
            self.model = model
        else:
            torch.manual_seed(config.seed)
            self.model = TopologyPredictor(config.model_config())
            self.state = TrainState(lr=config.lr)
        for d in self.datasets:
            _check_data(d, config.n, self.model.config)
        self.model.to(self.device)
        self.optimizer = torch.optim.RMSprop(self.model.parameters(), lr=self.state.lr,
                                             alpha=RMSPROP_ALPHA)
        if resume_from is not None:
            load_optimizer_state(resume_from, self.optimizer)
            self._set_lr(self.state.lr)
        xs = [torch.from_numpy(np.ascontiguousarray(d.inputs, dtype=np.float32)).to(self.device)
              for d in self.datasets]
        ys = [torch.from_numpy(tokens_to_indices(d.tokens, config.n)).to(self.device)
              for d in self.datasets]
        self.data = _Data(xs, ys, [len(x) for x in xs])
        self.identities = [
            {"name": d.name, **dict(d.identity), "n_train": len(d.inputs),
             "n_val": 0 if d.val_inputs is None else len(d.val_inputs),
             "n_test": 0 if d.test_inputs is None else len(d.test_inputs)}
            for d in self.datasets
        ]
        self.test_reports: dict[str, Any] = {}
        self.val_reports: dict[str, Any] = {}  # at a max_steps stop (mid-epoch)
        self.max_train_s: float | None = None
        #: the first stop signal received (Ctrl-C, or SIGTERM from the CLI): the run stops
        #: after the step and saves
        self.signal: int | None = None
        self.stop_signals: tuple[int, ...] = (signal.SIGINT,)
        #: why this invocation stopped (``TrainResult.stopped``), recorded with its last save
        self.stopped_why: str | None = None

    @property
    def interrupted(self) -> bool:
        return self.signal is not None

    def _set_lr(self, lr: float) -> None:
        for g in self.optimizer.param_groups:
            g["lr"] = lr

    def metrics(self) -> dict[str, Any]:
        """The metrics recorded in the checkpoint and returned."""
        s = self.state
        last = s.history[-1]["loss"] if s.history else math.nan
        partial = s.loss_sum / max(s.count, 1) if s.batch > 0 else None
        return {"final_train_loss": last, "partial_epoch_loss": partial,
                "epochs": s.epoch, "steps": s.steps,
                "wall_s": s.wall_s, "examples_per_s": s.examples_seen / max(s.train_s, 1e-9),
                "test": self.test_reports, "val_at_stop": self.val_reports,
                "stopped": self.stopped_why or s.stopped,
                "partial_epoch": s.batch > 0, "device": str(self.device)}

    def save(self) -> None:
        """Checkpoint the current state (refused when a weight is not finite)."""
        for name, p in self.model.named_parameters():
            if not torch.isfinite(p).all():
                raise TrainingError(
                    f"training diverged: parameter {name} is not finite after step "
                    f"{self.state.steps} (lr {self.state.lr:g}); no checkpoint written"
                )
        save_checkpoint(self.out_path, self.model, datasets=self.identities,
                        metrics=self.metrics(), optimizer=self.optimizer,
                        training={"config": self.config.to_dict(),
                                  "state": self.state.to_dict(), "options": self.record})

    def run(self, max_steps: int | None, save_every_s: float | None, progress: bool
            ) -> TrainResult:
        s, c = self.state, self.config
        t_start = time.perf_counter() - s.wall_s
        stopped = "lr_floor" if s.stopped == "lr_floor" else "epochs"
        if self.in_place and s.finished(c.epochs):
            # A finished run resumed in place: nothing to train, and the checkpoint (its
            # creation time included) stays as it is.
            return TrainResult(path=checkpoint_paths(self.out_path)[0], epochs=s.epoch,
                               steps=s.steps, final_loss=s.history[-1]["loss"] if s.history
                               else math.nan, lr=s.lr, stopped=stopped, history=s.history,
                               metrics=self.recorded_metrics or self.metrics())
        with self._saving_on_signals():
            while s.epoch < c.epochs and stopped != "lr_floor":
                done = run_epoch(self, max_steps, save_every_s, progress, t_start)
                s.wall_s = time.perf_counter() - t_start
                if not done:
                    over = self.max_train_s is not None and s.train_s >= self.max_train_s
                    stopped = ("interrupted" if self.interrupted else
                               "time" if over else "max_steps")
                    if not self.interrupted:  # (an interrupted run stops without it)
                        self.val_reports = _evaluate(self.model, self.datasets,
                                                     c.eval_batch_size, "val")
                    self.stopped_why = stopped
                    self.save()
                    break
                stopped = self.end_epoch(progress)
        if stopped not in ("max_steps", "time", "interrupted"):
            self.test_reports = _evaluate(self.model, self.datasets, c.eval_batch_size, "test")
            self.stopped_why = stopped
            self.save()
        weights_path = checkpoint_paths(self.out_path)[0]
        return TrainResult(path=weights_path, epochs=s.epoch, steps=s.steps,
                           final_loss=(s.history[-1]["loss"] if s.history and s.batch == 0
                                       else s.loss_sum / max(s.count, 1)),
                           lr=s.lr, stopped=stopped, history=s.history, metrics=self.metrics(),
                           signal=self.signal if stopped == "interrupted" else None)

    @contextlib.contextmanager
    def _saving_on_signals(self) -> Iterator[None]:
        """While training: the first of ``stop_signals`` (Ctrl-C) stops the run after its
        current step, which then saves a resumable checkpoint (``stopped="interrupted"``); a
        second one stops at once, as Python does. Only in the main thread (signal handlers
        live there)."""
        if threading.current_thread() is not threading.main_thread():
            yield
            return

        def first(signum: int, frame: Any) -> None:
            if self.interrupted:  # (the second: at once, unsaved)
                raise Terminated if signum == signal.SIGTERM else KeyboardInterrupt
            self.signal = signum
            what = signal.Signals(signum).name if signum != signal.SIGINT else "Ctrl-C"
            print(f"scn-mujoco: {what}: stopping after this step to save a resumable checkpoint"
                  f" ({'Ctrl-C' if signum == signal.SIGINT else 'the signal'} again to stop at"
                  " once, unsaved)", file=sys.stderr, flush=True)

        # (SIGTERM, from the CLI: what batch schedulers send before their kill, so it saves)
        previous = {sig: signal.signal(sig, first) for sig in self.stop_signals}
        try:
            yield
        finally:
            for sig, handler in previous.items():
                signal.signal(sig, handler)

    def end_epoch(self, progress: bool) -> str:
        """Schedule, validation and history after a completed epoch; returns the stop reason."""
        s, c = self.state, self.config
        loss = s.loss_sum / max(s.count, 1)
        record: dict[str, Any] = {"epoch": s.epoch + 1, "loss": loss,
                                  "token_acc": s.correct / max(s.count, 1), "lr": s.lr,
                                  "steps": s.steps, "examples_seen": s.examples_seen}
        sched = schedule_step(s.lr, s.best_loss, s.bad_epochs, loss, factor=c.lr_factor,
                              patience=c.lr_patience, min_lr=c.min_lr)
        s.lr, s.best_loss, s.bad_epochs = sched.lr, sched.best, sched.bad
        self._set_lr(s.lr)
        s.epoch += 1
        s.batch, s.loss_sum, s.count, s.correct, s.rng = 0, 0.0, 0, 0, ""
        if sched.stop:
            s.stopped = "lr_floor"
        for name, r in _evaluate(self.model, self.datasets, c.eval_batch_size, "val").items():
            record[f"val_log_loss[{name}]"] = r["log_loss"]
            record[f"val_tau1[{name}]"] = r["tau1"]
            record[f"val_tau[{name}]"] = r["tau"]
        record["wall_s"] = s.wall_s
        s.history.append(record)
        self.save()
        if progress:
            tqdm.write(f"epoch {s.epoch}: loss {loss:.4f} token acc {record['token_acc']:.3f} "
                       f"lr {record['lr']:.1e}" + "".join(
                           f" {k} {v:.3f}" for k, v in record.items() if k.startswith("val_")),
                       file=sys.stderr)
        return "lr_floor" if sched.stop else "epochs"


def run_epoch(run: _Run, max_steps: int | None, save_every_s: float | None, progress: bool,
              t_start: float) -> bool:
    """Run the current epoch from its recorded position; False when stopped by ``max_steps``.

    Batches come from ``default_rng([seed, epoch])``; dropout from ``torch.manual_seed`` at the
    epoch's start (or the RNG state recorded mid-epoch). Raises TrainingError on a non-finite
    loss, before the step is applied.
    """
    s, c, model, opt = run.state, run.config, run.model, run.optimizer
    batches = _batches(run.data.sizes, c.batch_size, np.random.default_rng([c.seed, s.epoch]))
    if s.batch > len(batches):
        raise CheckpointError(f"the checkpoint records batch {s.batch} of an epoch of"
                              f" {len(batches)} batches: it was not trained on these data")
    if s.batch == 0:
        torch.manual_seed(c.seed * 1_000_003 + s.epoch + 1)
    else:
        s.restore_rng(run.device)
    model.train()
    last_save = time.perf_counter()
    # a resumed epoch's bar starts where it stopped (batch s.batch of len(batches))
    bar = tqdm(batches[s.batch:], desc=f"epoch {s.epoch + 1}/{c.epochs}", file=sys.stderr,
               disable=not progress, leave=False, dynamic_ncols=True, initial=s.batch,
               total=len(batches))
    try:
        for parts in bar:
            if run.interrupted or (max_steps is not None and s.steps >= max_steps) or (
                run.max_train_s is not None and s.train_s >= run.max_train_s
            ):
                s.save_rng(run.device)
                return False
            t0 = time.perf_counter()
            parts = [p.to(run.device) for p in parts]  # (no copy on the CPU)
            x = torch.cat([run.data.xs[i].index_select(0, p) for i, p in enumerate(parts)])
            y = torch.cat([run.data.ys[i].index_select(0, p) for i, p in enumerate(parts)])
            loss, count, correct = _loss(model, x, y)
            value = float(loss.detach())
            if not math.isfinite(value):
                raise TrainingError(
                    f"training diverged: loss {value} at epoch {s.epoch + 1}, step {s.steps + 1}"
                    f" (lr {s.lr:g}); no checkpoint written for it"
                )
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
            s.train_s += time.perf_counter() - t0
            s.steps += 1
            s.batch += 1
            s.examples_seen += len(x)
            s.loss_sum += value * count
            s.count += count
            s.correct += correct
            bar.set_postfix(loss=f"{s.loss_sum / max(s.count, 1):.4f}", lr=f"{s.lr:.1e}")
            if (save_every_s is not None and s.batch < len(batches)
                    and time.perf_counter() - last_save >= save_every_s):
                s.save_rng(run.device)
                s.wall_s = time.perf_counter() - t_start
                run.save()
                last_save = time.perf_counter()
    finally:
        bar.close()
    return True


def _evaluate(model: TopologyPredictor, datasets: Sequence[TrainData], batch_size: int,
              part: str) -> dict[str, Any]:
    """Accuracy report (plus ``log_loss`` [nats per example]) per dataset with ``part`` data."""
    out: dict[str, Any] = {}
    for d in datasets:
        x, t = getattr(d, f"{part}_inputs"), getattr(d, f"{part}_tokens")
        if x is None or t is None or not len(x):
            continue
        try:
            r = accuracy_report(model, x, t, batch_size)
            lp = np.concatenate([model.log_prob(x[i : i + batch_size], t[i : i + batch_size])
                                 for i in range(0, len(x), batch_size)])
        except ScnError as exc:
            raise DatasetError(f"dataset {d.name}: {exc}") from exc
        r["log_loss"] = float(-lp.astype(np.float64).mean())
        out[d.name] = r
    return out

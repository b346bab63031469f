"""What a training run is (:class:`TrainConfig`, frozen) and where it stands (:class:`TrainState`).

The config holds every setting that changes the trained weights: the model's hyperparameters,
the optimiser and schedule, the batch size, the seed and the epoch target. A checkpoint records
it (``meta["training"]["config"]``); resuming rebuilds it from there, and any setting given
again must agree (:meth:`TrainConfig.differences`), except ``epochs``, the stopping target, which
a resume may extend.

The state is everything that moves during training, including the position inside an epoch
(batches done, partial sums, the torch RNG state of dropout), so a run stopped mid-epoch resumes
exactly where it stopped.
"""

from __future__ import annotations

import base64
import math
from dataclasses import asdict, dataclass, field, fields
from typing import Any

import torch

from scn_mujoco.constants import K as K_DEFAULT
from scn_mujoco.errors import CheckpointError, ConfigError
from scn_mujoco.validation import brief, in_range

from .features import ACTION_FEATURES
from .model import ModelConfig

#: Settings a resume may change: the stopping target only.
RESUMABLE_CHANGES = ("epochs",)


@dataclass(frozen=True)
class TrainConfig:
    """Settings of one training run (validated on construction).

    Attributes:
        n: number of agents; with_action: P(tau | M, a) (True) or P(tau | M).
        epochs: total epochs (counting those before a resume), >= 1.
        batch_size: examples per mini-batch (10,000 in the paper), >= 1.
        lr: initial learning rate (finite, > 0); min_lr: floor; lr_factor: halving factor in
            (0, 1); lr_patience: epochs without improvement before a halving.
        seed: seed of initialisation, shuffling and dropout, in [0, 2**63).
        hidden, layers, dropout, embedding_dim: the model's hyperparameters.
        eval_batch_size: batch size of evaluations (does not change the weights).
        action_features: how the model reads its action steps (``ModelConfig``).
    """

    n: int
    with_action: bool = True
    epochs: int = 30
    batch_size: int = 10_000
    lr: float = 1e-3
    min_lr: float = 1e-5
    lr_factor: float = 0.5
    lr_patience: int = 3
    seed: int = 0
    hidden: int = 80
    layers: int = 2
    dropout: float = 0.3
    embedding_dim: int = 16
    eval_batch_size: int = 50_000
    action_features: str = ACTION_FEATURES[0]

    def __post_init__(self) -> None:
        def bad(name: str, want: str) -> ConfigError:
            return ConfigError(f"training setting {name}={getattr(self, name)!r}: {want}")

        if not isinstance(self.n, int) or self.n < 2:
            raise bad("n", "needs at least 2 agents")
        for name in ("epochs", "batch_size", "lr_patience", "hidden", "layers", "embedding_dim",
                     "eval_batch_size"):
            v = getattr(self, name)
            if not isinstance(v, int) or isinstance(v, bool) or v < 1:
                raise bad(name, "must be a positive integer")
        if self.batch_size > 10_000_000:
            raise bad("batch_size", "must be at most 10,000,000")
        for name in ("lr", "min_lr"):
            v = getattr(self, name)
            if not isinstance(v, int | float) or not math.isfinite(v) or v <= 0:
                raise bad(name, "must be a finite number > 0")
        if self.min_lr > self.lr:
            raise bad("min_lr", f"must not exceed lr={self.lr}")
        if not 0 < self.lr_factor < 1:
            raise bad("lr_factor", "must lie in (0, 1)")
        if not 0 <= self.dropout < 1:
            raise bad("dropout", "must lie in [0, 1)")
        if not isinstance(self.seed, int) or not 0 <= self.seed < 2**63:
            raise bad("seed", "must be an integer in [0, 2**63)")
        if self.action_features not in ACTION_FEATURES:
            raise bad("action_features", f"must be one of {', '.join(ACTION_FEATURES)}")

    def model_config(self) -> ModelConfig:
        """The :class:`ModelConfig` of a fresh model."""
        return ModelConfig(n=self.n, with_action=self.with_action, hidden=self.hidden,
                           layers=self.layers, dropout=self.dropout,
                           embedding_dim=self.embedding_dim, K=K_DEFAULT,
                           action_features=self.action_features)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready dictionary."""
        return asdict(self)

    @classmethod
    def from_dict(cls, d: Any, where: str = "checkpoint") -> TrainConfig:
        """Rebuild from :meth:`to_dict`; CheckpointError naming ``where`` on a bad record."""
        names = {f.name for f in fields(cls)}
        if not isinstance(d, dict) or set(d) - names or "n" not in d:
            raise CheckpointError(f"{where} records no usable training configuration")
        try:
            return cls(**d)
        except (ConfigError, TypeError) as exc:
            raise CheckpointError(f"{where}: {exc}") from exc

    def differences(self, other: TrainConfig, allow: tuple[str, ...] = RESUMABLE_CHANGES
                    ) -> list[str]:
        """Names of the settings (outside ``allow``) in which ``other`` differs from self."""
        return [f.name for f in fields(self)
                if f.name not in allow and getattr(self, f.name) != getattr(other, f.name)]


@dataclass
class TrainState:
    """Where a run stands (saved in every checkpoint, restored by a resume).

    Attributes:
        epoch: completed epochs; steps: optimizer steps; lr: current rate.
        best_loss, bad_epochs: the schedule's memory; stopped: "lr_floor" once converged.
        wall_s: wall time of all invocations [s]; train_s: time inside training steps [s];
        examples_seen: examples through training steps.
        batch: batches done of the current (unfinished) epoch; loss_sum, count, correct: its
            partial sums (loss x scored tokens, scored tokens, correct tokens).
        rng: base64 torch CPU RNG state at ``batch`` (dropout), "" at an epoch boundary.
        rng_cuda: the same of the CUDA generator of the GPU that trained (dropout there), ""
            for CPU runs.
        history: one record per completed epoch.
    """

    epoch: int = 0
    steps: int = 0
    lr: float = 1e-3
    best_loss: float | None = None
    bad_epochs: int = 0
    stopped: str | None = None
    wall_s: float = 0.0
    train_s: float = 0.0
    examples_seen: int = 0
    batch: int = 0
    loss_sum: float = 0.0
    count: int = 0
    correct: int = 0
    rng: str = ""
    rng_cuda: str = ""
    history: list[dict[str, Any]] = field(default_factory=list)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready dictionary."""
        return asdict(self)

    @classmethod
    def from_dict(cls, d: Any, where: str = "checkpoint") -> TrainState:
        """Rebuild from :meth:`to_dict` (unknown keys are an error)."""
        names = {f.name for f in fields(cls)}
        if not isinstance(d, dict) or set(d) - names:
            raise CheckpointError(f"{where} records no usable training state")
        for f in fields(cls):
            if f.name in d and not _of_type(d[f.name], str(f.type)):
                raise CheckpointError(f"{where}: training state {f.name} should be {f.type}"
                                      f" (>= 0), holds {brief(d[f.name])}")
        for key in ("rng", "rng_cuda"):
            if d.get(key) and not _is_rng_state(d[key], cpu=key == "rng"):
                raise CheckpointError(f"{where}: training state {key} is not a recorded torch"
                                      " RNG state")
        out = cls(**d)
        out.history = list(out.history)
        return out

    def finished(self, epochs: int) -> bool:
        """Nothing is left to train for a target of ``epochs``: converged to the LR floor or
        ``epochs`` epochs complete (and no epoch half done)."""
        return self.batch == 0 and (self.stopped == "lr_floor" or self.epoch >= epochs)

    def save_rng(self, device: torch.device | None = None) -> None:
        """Record the torch CPU RNG state, and a GPU's when training on one (mid-epoch
        checkpoints)."""
        self.rng = _b64(torch.get_rng_state())
        on_gpu = device is not None and device.type == "cuda"
        self.rng_cuda = _b64(torch.cuda.get_rng_state(device)) if on_gpu else ""

    def restore_rng(self, device: torch.device | None = None) -> None:
        """Restore the recorded torch CPU RNG state, if any, and the GPU's when it was recorded
        and training goes on on a GPU."""
        if self.rng:
            torch.set_rng_state(_unb64(self.rng))
        if self.rng_cuda and device is not None and device.type == "cuda":
            torch.cuda.set_rng_state(_unb64(self.rng_cuda), device)


def _of_type(v: Any, kind: str) -> bool:
    """``v`` is a JSON value of a field annotated ``kind`` (counts and sums are >= 0)."""
    if kind.endswith(" | None"):
        return v is None or _of_type(v, kind[:-7])
    if kind in ("int", "float"):
        return in_range(v, 0, integer=kind == "int")
    if kind == "str":
        return isinstance(v, str)
    if kind.startswith("list["):
        return isinstance(v, list) and all(isinstance(x, dict) for x in v)
    raise AssertionError(f"TrainState field type {kind} has no check")


def _is_rng_state(text: str, cpu: bool) -> bool:
    """``text`` decodes to a torch RNG state (for the CPU: of this torch's size)."""
    try:
        raw = base64.b64decode(text, validate=True)
    except (ValueError, TypeError):
        return False
    return not cpu or len(raw) == torch.get_rng_state().numel()


def _b64(state: torch.Tensor) -> str:
    return base64.b64encode(state.cpu().numpy().tobytes()).decode()


def _unb64(text: str) -> torch.Tensor:
    return torch.frombuffer(bytearray(base64.b64decode(text)), dtype=torch.uint8).clone()

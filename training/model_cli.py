"""``scn-mujoco train`` and ``scn-mujoco model evaluate``."""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import os
import signal
import sys
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from scn_mujoco.errors import ConfigError
from scn_mujoco.validation import (
    MAX_STEPS,
    check_distinct,
    check_output_file,
    check_path_text,
)

from .dataset import IDENTITY_KEYS
from .features import ACTION_FEATURES
from .windows import LAST_RULES, WindowSpec

if TYPE_CHECKING:
    from .dataset import Dataset
    from .train import TrainData

#: Training options recorded in a checkpoint and taken from it by --resume: option -> default.
TRAIN_OPTIONS: dict[str, Any] = {
    "agents": None, "dataset": None, "no_action": False, "epochs": 30, "batch_size": 10_000,
    "lr": 1e-3, "seed": 0, "max_examples": None, "val_fraction": 0.05,
    "max_val_examples": 100_000, "stride": 1, "windows": "inside", "hidden": 80,
    "explored_only": False, "action_features": ACTION_FEATURES[0],
}
#: Largest --hidden (the paper uses 80; 4,096 already means ~2 GB of LSTM weights and optimizer
#: state), checked before any data is loaded.
MAX_HIDDEN = 4096
#: Default of ``train --save-every`` [s]: a killed run loses at most this much training.
DEFAULT_SAVE_EVERY_S = 600.0
#: Options added after checkpoints were first written (those checkpoints ran with the default).
LATER_OPTIONS = ("explored_only", "action_features")


def add_model_parsers(sub: argparse._SubParsersAction) -> None:
    t = sub.add_parser(
        "train", help="train a topology predictor on one or more datasets",
        description="Train a topology predictor. Every option is recorded in the checkpoint; "
        "--resume takes them all from there (a differing option given again is refused; "
        "--epochs may change the target). --max-steps, --max-train-s and --save-every only "
        "shape this invocation and never change the weights a finished run ends with; "
        "--no-test, --no-progress, --threads and --device are not recorded. Ctrl-C (or SIGTERM) "
        "stops after the current step and saves a resumable checkpoint (exit 130, or 143); a "
        "second one stops at once, unsaved.")
    t.add_argument("--agents", type=int, default=None, help="number of agents n (required)")
    t.add_argument("--dataset", action="append", default=None,
                   help="dataset file (repeat to train on several, e.g. X_C,n and X_R,n)")
    t.add_argument("--out", required=True, help="checkpoint path (.safetensors)")
    t.add_argument("--no-action", action="store_const", const=True, default=None,
                   help="train the evaluation model P(tau | M) instead of P(tau | M, a)")
    t.add_argument("--epochs", type=int, default=None, help="total epochs (default 30)")
    t.add_argument("--batch-size", type=int, default=None, help="default 10,000")
    t.add_argument("--lr", type=float, default=None, help="initial learning rate (default 1e-3)")
    t.add_argument("--seed", type=int, default=None, help="default 0")
    t.add_argument("--hidden", type=int, default=None, help="LSTM hidden size (default 80)")
    t.add_argument("--max-examples", type=int, default=None,
                   help="train on a seeded random subset of at most this many training examples"
                        " per dataset; validation and test examples are never subsampled by it")
    t.add_argument("--val-fraction", type=float, default=None,
                   help="share of the training experiments held out for validation, evaluated"
                        " after every epoch (default 0.05; 0: none)")
    t.add_argument("--max-val-examples", type=int, default=None,
                   help="seeded subset of the validation examples per dataset (default 100,000)")
    t.add_argument("--stride", type=int, default=None, help="window stride (default 1)")
    t.add_argument("--windows", default=None, choices=LAST_RULES,
                   help="last window rule (default inside; see `dataset info --help`)")
    t.add_argument("--explored-only", action="store_const", const=True, default=None,
                   help="train, validate and test on the explored windows only (datasets made "
                        "with `dataset generate --explore`: actions drawn independently of the "
                        "context); --max-examples subsamples before this filter")
    t.add_argument("--action-features", default=None, choices=ACTION_FEATURES,
                   help="how the action model reads its action steps: positions (the paper's, "
                        "default) or relative (also the planning agent's offset from each other "
                        "agent's constant-velocity extrapolation; with --no-action the encoder "
                        "reads that extrapolation in the same layout: the relative model's "
                        "architecture without the action; see features.py)")
    t.add_argument("--resume", action="store_true",
                   help="continue the checkpoint at --out with its recorded options")
    t.add_argument("--overwrite", action="store_true",
                   help="start afresh where a checkpoint exists at --out: its three files"
                        " (NAME.safetensors, NAME.json, NAME.optim.safetensors) are replaced when"
                        " this run writes its first checkpoint, and stay as they are until then")
    t.add_argument("--max-steps", type=int, default=None,
                   help="stop after this many optimizer steps in total (resumable mid-epoch)")
    t.add_argument("--save-every", type=float, default=DEFAULT_SAVE_EVERY_S, metavar="SECONDS",
                   help="also checkpoint mid-epoch every SECONDS of training, so that a killed "
                        f"job resumes from there (default {DEFAULT_SAVE_EVERY_S:.0f}; 0: only "
                        "at epoch ends)")
    t.add_argument("--max-train-s", type=float, default=None, metavar="SECONDS",
                   help="stop once the time inside training steps (all invocations) reaches "
                        "SECONDS (learning curves at equal compute time; resumable)")
    t.add_argument("--no-test", action="store_true",
                   help="do not load or evaluate the test split (learning curves use validation;"
                        " for this invocation only, not recorded for --resume)")
    t.add_argument("--no-progress", "--quiet", action="store_true",
                   help="no progress bars (for logs; this invocation only)")
    t.add_argument("--device", default="cpu",
                   help="cpu (default), cuda or cuda:N: train on that GPU (model, optimizer and"
                        " examples held there; checkpoints load on CPU); not recorded for"
                        " --resume, which may use another")
    t.add_argument("--threads", type=int, default=None,
                   help="torch CPU threads for this invocation (default: all cores). On a machine"
                        " shared with other jobs use 1: a 2-thread step waiting for a busy core"
                        " slows down many times over. Weights are reproducible for a fixed count")
    t.set_defaults(func=handle_train)

    m = sub.add_parser("model", help="inspect trained models")
    msub = m.add_subparsers(dest="model_command", required=True, parser_class=type(m))
    e = msub.add_parser("evaluate", help="accuracy tables (paper Tables II and III)")
    e.add_argument("--agents", type=int, required=True)
    e.add_argument("--dataset", action="append", required=True,
                   help="dataset file; its test split is evaluated (repeatable)")
    e.add_argument("--checkpoint", default=None,
                   help="checkpoint (default: the shipped one for --agents)")
    e.add_argument("--no-action", action="store_true",
                   help="evaluate the context-only model (default: the action model)")
    e.add_argument("--split", default="test", choices=("test", "train", "all"))
    e.add_argument("--stride", type=int, default=1, help="window stride (default 1)")
    e.add_argument("--windows", default="inside", choices=LAST_RULES,
                   help="last window rule (default inside; see `dataset info --help`)")
    e.add_argument("--context-checkpoint", default=None,
                   help="context model for the action's information gain (default: the "
                        "shipped one when --checkpoint is not given)")
    e.add_argument("--spread-windows", type=int, default=1000,
                   help="seeded sample of windows for the planner's entropy spread "
                        "(default 1,000; 0: skip)")
    e.add_argument("--json", default=None, help="write the report as JSON here")
    e.add_argument("--markdown", default=None, help="write the tables as markdown here")
    e.add_argument("--overwrite", action="store_true",
                   help="replace an existing --json or --markdown file (else refused)")
    e.add_argument("--no-progress", "--quiet", action="store_true", help="no progress bars")
    e.set_defaults(func=handle_evaluate)


def _check_agents(n: int) -> None:
    if n < 2:
        raise ConfigError(f"--agents must be at least 2 (a braid needs two strands), got {n}")


def _open(paths: list[str], n: int):
    from scn_mujoco.training.dataset import open_dataset

    out = []
    for p in paths:
        ds = open_dataset(p)
        if ds.n_agents != n:
            raise ConfigError(f"dataset {p} has {ds.n_agents} agents, --agents is {n}")
        out.append(ds)
    return out


#: The largest learning rate accepted (the paper's is 1e-3): far larger rates only diverge, and
#: above float32's range torch cannot even hold them.
MAX_LR = 10.0


def _check_train_options(o: dict[str, Any]) -> None:
    """ConfigError naming the option for a value out of range (before any work)."""
    def positive(name: str, flag: str) -> None:
        v = o[name]
        if v is not None and (not isinstance(v, int) or v < 1):
            raise ConfigError(f"{flag} must be a positive integer, got {v}")

    for name in ("epochs", "batch_size", "max_examples", "max_val_examples", "stride", "hidden"):
        positive(name, "--" + name.replace("_", "-"))
    if o["hidden"] is not None and o["hidden"] > MAX_HIDDEN:
        raise ConfigError(f"--hidden must be at most {MAX_HIDDEN:,}, got {o['hidden']}")
    if o["batch_size"] is not None and o["batch_size"] > 10_000_000:
        raise ConfigError(f"--batch-size must be at most 10,000,000, got {o['batch_size']}")
    if o["lr"] is not None and not (math.isfinite(o["lr"]) and 0 < o["lr"] <= MAX_LR):
        raise ConfigError(f"--lr must be a number > 0 and at most {MAX_LR:g}, got {o['lr']}")
    if o["stride"] is not None and o["stride"] > MAX_STEPS:
        raise ConfigError(f"--stride must be at most {MAX_STEPS:,} (no experiment is longer),"
                          f" got {o['stride']}")
    if o["seed"] is not None and not 0 <= o["seed"] < 2**63:
        raise ConfigError(f"--seed must lie in [0, 2**63), got {o['seed']}")
    v = o["val_fraction"]
    if v is not None and not (math.isfinite(v) and 0 <= v < 1):
        raise ConfigError(f"--val-fraction must lie in [0, 1), got {v}")
    if o["agents"] is not None:
        _check_agents(o["agents"])


def _resolve_options(args: argparse.Namespace, out: Path, meta: dict[str, Any] | None
                     ) -> dict[str, Any]:
    """The run's options: from the checkpoint on --resume (``meta``, its metadata; explicit
    ones must agree)."""
    given = {k: getattr(args, k) for k in TRAIN_OPTIONS}
    if given["dataset"]:
        check_distinct(("--dataset", p) for p in given["dataset"])  # would count twice
        given["dataset"] = [str(Path(p).resolve()) for p in given["dataset"]]
    _check_train_options(given)
    if not args.resume:
        if given["agents"] is None or not given["dataset"]:
            raise ConfigError("train needs --agents and at least one --dataset")
        return {k: (TRAIN_OPTIONS[k] if v is None else v) for k, v in given.items()}
    from scn_mujoco.errors import CheckpointError

    recorded = (meta or {}).get("training", {}).get("options")
    if isinstance(recorded, dict):
        recorded = {**{k: TRAIN_OPTIONS[k] for k in LATER_OPTIONS}, **recorded}
    if not isinstance(recorded, dict) or set(recorded) != set(TRAIN_OPTIONS):
        raise CheckpointError(f"--resume: checkpoint {out} records no options of `scn-mujoco"
                              " train` (written by an older trainer, or by the Python train()"
                              " without record=); resume it from Python with the same data, or"
                              " train again into a new --out")
    _check_recorded_options(recorded, out)
    for k, v in given.items():
        if v is None or k == "epochs" or v == recorded[k]:
            continue
        if k == "dataset" and len(v) == len(recorded[k]):  # moved files: handle_train checks
            for p in v:                                     # that they hold the recorded data
                if not Path(p).is_file():
                    raise ConfigError(f"--resume: --dataset {p} does not exist")
            continue
        if k == "dataset":
            raise ConfigError(f"--resume: {out} was trained on {len(recorded[k])} dataset(s)"
                              f" ({', '.join(map(str, recorded[k]))}); give each with --dataset,"
                              f" in that order, where files moved (got {len(v)})")
        flag = "--" + k.replace("_", "-")
        shown = " ".join(map(str, v)) if isinstance(v, list) else v
        raise ConfigError(f"--resume: {flag} {shown} differs from the checkpoint's "
                          f"{recorded[k]}; omit it to continue the recorded run")
    opts = dict(recorded)
    if given["epochs"] is not None:
        opts["epochs"] = given["epochs"]
    if given["dataset"]:
        opts["dataset"] = given["dataset"]
    return opts


def _check_recorded_options(recorded: dict[str, Any], out: Path) -> None:
    """CheckpointError unless the options a checkpoint records are ones ``train`` accepts."""
    from scn_mujoco.errors import CheckpointError
    from scn_mujoco.validation import brief

    problem = None
    try:
        _check_train_options(recorded)
    except (ConfigError, TypeError) as exc:
        problem = str(exc)
    files = recorded["dataset"]
    if not (isinstance(files, list) and files and all(isinstance(p, str) for p in files)):
        problem = f"dataset {brief(files)} is not a list of files"
    for k in ("no_action", "explored_only"):
        if not isinstance(recorded[k], bool):
            problem = f"{k} {brief(recorded[k])} is not true or false"
    for k in ("windows", "action_features"):
        if not isinstance(recorded[k], str):
            problem = f"{k} {brief(recorded[k])} is not text"
    if problem is not None:
        raise CheckpointError(f"--resume: checkpoint {out} records options train would refuse"
                              f" ({problem})")


def _check_same_data(ds: Any, recorded: dict[str, Any], out: Path) -> None:
    """ConfigError unless ``ds`` holds the dataset ``recorded`` in checkpoint ``out``."""
    have = ds.identity()
    keys = list(IDENTITY_KEYS)
    if "robot_sha256" in have and "robot_sha256" in recorded:  # the robot by its contents, not
        keys[keys.index("robot")] = "robot_sha256"  # by the path it was given as
    diff = [f"{k} {have.get(k)!r} (trained on {recorded.get(k)!r})" for k in keys
            if k in recorded and have.get(k) != recorded.get(k)]
    if "explore" in recorded and have.get("explore") != recorded["explore"]:  # (checkpoints
        diff.append(f"explore {have.get('explore')!r} (trained on"  # of before round 3
                    f" {recorded['explore']!r})")  # record no explore, and are not compared)
    if diff:
        raise ConfigError(f"--resume: {ds.path} is not the dataset {out} was trained on: "
                          + "; ".join(diff))


def _check_apart(datasets: list[Any]) -> None:
    """ConfigError when two of ``datasets`` hold the same data (a copy under another name:
    same arena, agents, experiments, seed, robot and exploration): it would be trained on
    twice per epoch."""
    seen: dict[str, Any] = {}
    for ds in datasets:
        ident = {k: v for k, v in ds.identity().items()
                 if k not in ("path", "name", "robot", "robot_sha256")}
        key = json.dumps({**ident, "robot": ds.robot_key}, sort_keys=True, default=str)
        if key in seen:
            raise ConfigError(f"--dataset {ds.path} holds the same data as {seen[key].path}"
                              " (the same arena, agents, experiments, seed, robot and"
                              " exploration): give it once")
        seen[key] = ds


def _subset(rng: np.random.Generator, size: int, keep: int | None) -> np.ndarray | None:
    """Sorted seeded subset of range(size) of at most ``keep`` items (None: all)."""
    if keep is None or size <= keep:
        return None
    return np.sort(rng.choice(size, keep, replace=False))


def _only(ex: Any, keep: Any) -> Any:
    """``ex`` restricted to the windows ``keep(ex)`` marks (None: all)."""
    return ex if keep is None else ex.take(keep(ex))


def _check_train_args(args: argparse.Namespace) -> Path:
    """The output checkpoint of ``train``, after every option that needs no file is checked."""
    from scn_mujoco.training.checkpoint import checkpoint_paths

    check_path_text(args.out, "--out")
    out = Path(args.out)
    if out.suffix != ".safetensors":
        raise ConfigError(f"--out must name a .safetensors file, got {out}")
    check_output_file(out, "--out")
    if args.resume and args.overwrite:
        raise ConfigError("--resume continues the checkpoint at --out and --overwrite replaces"
                          " it: give one of them")
    if out.exists() and not (args.resume or args.overwrite):
        raise ConfigError(f"{out} exists; pass --resume to continue it, --overwrite to replace"
                          " it, or choose another --out")
    if not (args.resume or args.overwrite):  # a new checkpoint also writes its two side files
        for side in checkpoint_paths(out)[1:]:
            if side.exists() or side.is_symlink():
                raise ConfigError(f"{side} exists and a new checkpoint at {out} would replace "
                                  "it; pass --overwrite, move it away or choose another --out")
    if args.resume and not out.exists():
        raise ConfigError(f"--resume: no checkpoint at {out}")
    if args.max_steps is not None and args.max_steps < 1:
        raise ConfigError(f"--max-steps must be a positive integer, got {args.max_steps}")
    if args.threads is not None and not 1 <= args.threads <= 1024:
        raise ConfigError(f"--threads must be an integer from 1 to 1024, got {args.threads}")
    if not (math.isfinite(args.save_every) and args.save_every >= 0):
        raise ConfigError(f"--save-every must be a number of seconds >= 0, got "
                          f"{args.save_every}")
    if args.max_train_s is not None and not (math.isfinite(args.max_train_s)
                                             and args.max_train_s > 0):
        raise ConfigError(f"--max-train-s must be a positive number of seconds, got "
                          f"{args.max_train_s}")
    return out


def _training_data(ds: Dataset, o: dict[str, Any], windows: WindowSpec, rng: np.random.Generator,
                   no_test: bool) -> TrainData:
    """One dataset's training, validation and (unless ``no_test``) test examples, with the
    identity its checkpoint records; options ``o`` as resolved by ``_resolve_options``."""
    from scn_mujoco.training.train import TrainData

    with_action = not o["no_action"]
    if o["explored_only"] and ds.explore == 0:
        raise ConfigError(f"--explored-only: {ds.path} was made without exploration "
                          "(`dataset generate --explore P`)")
    keep = ds.explored if o["explored_only"] else None
    train_ids, val_ids = ds.validation_split(o["val_fraction"])
    counted: list[int] = []

    def pick(total: int) -> np.ndarray | None:
        counted.append(total)
        return _subset(rng, total, o["max_examples"])

    train_ex = ds.examples(train_ids, with_action=with_action, windows=windows, select=pick)
    subset = len(train_ex) < counted[0]
    train_ex = _only(train_ex, keep)
    inputs, tokens = train_ex.inputs, train_ex.tokens
    identity = dict(ds.identity(), windows=windows.to_dict(),
                    train_experiments=int(train_ids.size), val_experiments=int(val_ids.size),
                    train_examples=counted[0])
    if subset:
        identity["train_subset"] = {"size": int(o["max_examples"]), "seed": o["seed"]}
    if keep is not None:
        identity["explored_only"] = {"train_examples": len(train_ex)}
    del train_ex
    val_x = val_t = None
    if val_ids.size:
        vrng = np.random.default_rng([o["seed"], 1])
        val_ex = _only(ds.examples(
            val_ids, with_action=with_action, windows=windows,
            select=lambda t, r=vrng: _subset(r, t, o["max_val_examples"])), keep)
        val_x, val_t = val_ex.inputs, val_ex.tokens
    test_ex = None if no_test else _only(
        ds.examples("test", with_action=with_action, windows=windows), keep)
    print(f"{ds.name}: training on {len(tokens)} of {counted[0]} training "
          f"examples ({windows.name}), {0 if val_x is None else len(val_x)} validation,"
          f" {0 if test_ex is None else len(test_ex)} test examples ({ds.path})",
          file=sys.stderr)
    return TrainData(name=ds.name, inputs=inputs, tokens=tokens,
                     test_inputs=None if test_ex is None else test_ex.inputs,
                     test_tokens=None if test_ex is None else test_ex.tokens,
                     identity=identity, val_inputs=val_x, val_tokens=val_t)


#: Why training stopped (``TrainResult.stopped``), as ``train`` says it.
_STOPPED = {"epochs": "all epochs done", "lr_floor": "the learning rate reached its floor",
            "max_steps": "--max-steps reached", "time": "--max-train-s reached",
            "interrupted": "interrupted"}


def handle_train(args: argparse.Namespace) -> int:
    from scn_mujoco.training.checkpoint import read_metadata
    from scn_mujoco.training.train import resolve_device, train
    from scn_mujoco.training.train_config import TrainConfig

    out = _check_train_args(args)
    device = resolve_device(args.device)
    meta = read_metadata(out) if args.resume else None  # (verified once: sha256 of the weights)
    o = _resolve_options(args, out, meta)
    if meta is not None:
        from scn_mujoco.training.train_config import TrainState

        state = TrainState.from_dict(meta["training"].get("state"), f"checkpoint {out}")
        if state.finished(o["epochs"]):  # before any data is loaded; the file stays as it is
            more = (f"; --epochs {args.epochs} asks for no more than that"
                    if args.epochs is not None and args.epochs <= state.epoch else "")
            print(f"{out}: finished ({state.epoch} epoch{'' if state.epoch == 1 else 's'},"
                  f" {state.steps} step{'' if state.steps == 1 else 's'}){more}; nothing to"
                  " train")
            return 0
        from scn_mujoco.training.checkpoint import check_optimizer_file

        check_optimizer_file(out)  # before the data are loaded
    config = TrainConfig(n=o["agents"], with_action=not o["no_action"], epochs=o["epochs"],
                         batch_size=o["batch_size"], lr=o["lr"], seed=o["seed"],
                         hidden=o["hidden"], action_features=o["action_features"])
    windows = WindowSpec(stride=o["stride"], last=o["windows"])
    if args.resume and not args.dataset:  # (after the finished and optimizer checks)
        for p in o["dataset"]:  # the recorded files, where they were
            if not Path(p).exists():
                raise ConfigError(f"--resume: {p}, which {out} was trained on, is not there;"
                                  " if it moved, give every dataset again with --dataset, in"
                                  " the order trained on")
    data = []
    t0 = time.perf_counter()
    rng = np.random.default_rng(o["seed"])  # (one stream across the datasets, in order)
    trained_on = meta.get("datasets", []) if meta is not None else []
    opened = _open(o["dataset"], o["agents"])
    _check_apart(opened)
    robots = {d.robot_key: d.attrs["robot"] for d in opened}
    if len(robots) > 1:  # (allowed: a model of a mixed crowd; but rarely what was meant)
        print(f"scn-mujoco: note: these datasets were made with {len(robots)} different robots"
              f" ({', '.join(sorted(map(str, robots.values())))}); the model learns their mix",
              file=sys.stderr)
    for i, ds in enumerate(opened):
        if i < len(trained_on):
            _check_same_data(ds, trained_on[i], out)
        data.append(_training_data(ds, o, windows, rng, args.no_test))
        ds.close()
    names = [d.name for d in data]  # two X_C,3 files: their metrics apart, as model evaluate
    data = [dataclasses.replace(d, name=f"{d.name} ({d.identity['path']})")
            if names.count(d.name) > 1 else d for d in data]  # labels them
    print(f"examples loaded in {time.perf_counter() - t0:.1f} s", file=sys.stderr)
    result = train(data, config, out_path=out, resume_from=out if args.resume else None,
                   max_steps=args.max_steps, save_every_s=args.save_every or None,
                   num_threads=args.threads or os.cpu_count(), record=o,
                   max_train_s=args.max_train_s, device=device, progress=not args.no_progress,
                   stop_signals=(signal.SIGINT, signal.SIGTERM))
    why = _STOPPED.get(result.stopped, result.stopped)
    partial = result.metrics.get("partial_epoch_loss")
    full = result.metrics.get("final_train_loss")
    if partial is None:
        loss = f"final loss {result.final_loss:.4f}"
    else:  # (the checkpoint's final_train_loss is the last full epoch's: both, labelled)
        loss = f"loss {partial:.4f} in the unfinished epoch so far" + (
            f", {full:.4f} in the last full epoch" if full is not None and math.isfinite(full)
            else "")
    print(f"trained {result.epochs} epoch{'' if result.epochs == 1 else 's'}, {result.steps}"
          f" step{'' if result.steps == 1 else 's'} ({why}); {loss}; checkpoint {result.path}")
    if result.stopped == "interrupted":
        print(f"scn-mujoco: interrupted; saved after step {result.steps}: continue with"
              f" `scn-mujoco train --out {out} --resume`", file=sys.stderr)
        return 128 + (result.signal or signal.SIGINT)  # 130 (Ctrl-C) or 143 (SIGTERM)
    return 0


def _checkpoint_files(option: str, path: str | Path | None) -> list[tuple[str, Path | None]]:
    """(label, file) of each file of the checkpoint ``path`` names, for ``check_distinct``."""
    from scn_mujoco.training.checkpoint import checkpoint_paths

    if path is None:
        return []
    weights, sidecar, optim = checkpoint_paths(path)
    return [(option, weights), (f"{option}'s description", sidecar),
            (f"{option}'s optimizer state", optim)]


def handle_evaluate(args: argparse.Namespace) -> int:
    from scn_mujoco.topology import topologies
    from scn_mujoco.training.accuracy import accuracy_report, format_tables
    from scn_mujoco.training.checkpoint import default_checkpoint_path, load_checkpoint
    from scn_mujoco.training.information import entropy_spreads, info_gain_nats, mean_log_prob

    _check_agents(args.agents)
    path = args.checkpoint or default_checkpoint_path(args.agents, with_action=not args.no_action)
    default_context = default_checkpoint_path(args.agents, False)
    context = args.context_checkpoint or (
        default_context if not args.checkpoint and not args.no_action else None)
    # no file twice, and no output onto an input (the default models included), nor onto a
    # checkpoint's description or optimizer state (``--json A.json`` beside ``A.safetensors``)
    check_distinct([*(("--dataset", p) for p in args.dataset), ("--json", args.json or None),
                    ("--markdown", args.markdown or None),
                    *_checkpoint_files("--checkpoint", path),
                    *_checkpoint_files("--context-checkpoint", context)])
    if args.spread_windows < 0:
        raise ConfigError(f"--spread-windows must be >= 0, got {args.spread_windows}")
    for option, target in (("--json", args.json), ("--markdown", args.markdown)):
        if target:
            check_output_file(target, option)
            if not args.overwrite and (Path(target).exists() or Path(target).is_symlink()):
                raise ConfigError(f"{option} {target} exists; pass --overwrite to replace it, or"
                                  " choose another file")
    windows = WindowSpec(stride=args.stride, last=args.windows)
    # --no-action names a context model; without it --checkpoint may be either kind
    model, meta = load_checkpoint(path, expect_n=args.agents, expect_action=False
                                  if args.no_action else (None if args.checkpoint else True))
    with_action = bool(meta["with_action"])
    context_model = context_path = None
    if with_action and (args.context_checkpoint or not args.checkpoint):
        context_path = args.context_checkpoint or default_context
        context_model, _ = load_checkpoint(context_path, expect_n=args.agents,
                                           expect_action=False)
    reports = {}
    for ds in _open(args.dataset, args.agents):
        ex = ds.examples(args.split, with_action=with_action, windows=windows)
        with _bar(f"{ds.name} accuracy", len(ex), args.no_progress) as step:
            r = accuracy_report(model, ex.inputs, ex.tokens, progress=step)
        r["windows"] = windows.to_dict()
        r["robot"] = str(ds.attrs.get("robot", ""))  # (the dataset's; a note when the models
        r["robot_sha256"] = ds.attrs.get("robot_sha256")  # were trained on another)
        if isinstance(r["robot_sha256"], str):
            from types import SimpleNamespace

            from scn_mujoco.training.checkpoint import robot_note

            note = robot_note([p for p in (path, context_path) if p is not None],
                              [SimpleNamespace(name=Path(r["robot"]).stem,
                                               digest=r["robot_sha256"])],
                              what=f"the models scoring {ds.name} ({ds.path})",
                              roles=("the dataset's agents",))
            if note:
                print(note, file=sys.stderr)
        r["mean_log_prob_nats"] = None
        if len(ex):
            with _bar(f"{ds.name} log P", len(ex), args.no_progress) as step:
                r["mean_log_prob_nats"] = mean_log_prob(model, ex.inputs, ex.tokens,
                                                        progress=step)
        if with_action and len(ex):
            ctx = ex.inputs[:, : model.config.T_p]
            if context_model is not None:
                # info_gain_nats, with the action model's mean log P above reused
                with _bar(f"{ds.name} context log P", len(ex), args.no_progress) as step:
                    r["info_gain_nats"] = r["mean_log_prob_nats"] - mean_log_prob(
                        context_model, ctx, ex.tokens, progress=step)
                explored = ds.explored(ex)
                if explored.any():  # a dataset made with --explore: its counterfactual windows
                    r["explored_windows"] = int(explored.sum())
                    with _bar(f"{ds.name} explored windows", 2 * int(explored.sum()),
                              args.no_progress) as step:
                        r["info_gain_explored_nats"] = info_gain_nats(
                            model, context_model, ex.inputs[explored], ctx[explored],
                            ex.tokens[explored], progress=step)
            if args.spread_windows:
                pick = np.random.default_rng(0).permutation(len(ex))[: args.spread_windows]
                pick.sort()
                dist = np.linalg.norm(ds.goals[ex.experiment[pick], ex.agent[pick]]
                                      - ds.starts[ex.experiment[pick], ex.agent[pick]], axis=1)
                with _bar(f"{ds.name} entropy spread", pick.size, args.no_progress) as step:
                    spread = entropy_spreads(model, ctx[pick], dist,
                                             topologies(args.agents, model.config.K),
                                             progress=step)
                r["entropy_spread_nats"] = float(np.median(spread))
                r["entropy_spread_windows"] = int(pick.size)
        key = ds.name if ds.name not in reports else f"{ds.name} ({ds.path})"  # two X_C,4 files
        reports[key] = r
        ds.close()
    text = format_tables(reports)
    head = (f"checkpoint {path} ({'P(tau | M, a)' if with_action else 'P(tau | M)'})"
            + (f", context model {context_path}" if context_path else "")
            + f", {args.split} split, windows {windows.name}")
    info = []  # the information figures, on stdout and in the markdown alike
    for name, r in reports.items():
        extra = [f"{k} {r[k]:.3f}" for k in ("mean_log_prob_nats", "info_gain_nats",
                                               "info_gain_explored_nats", "entropy_spread_nats")
                 if r.get(k) is not None]
        if extra:
            info.append(f"{name}: " + ", ".join(extra))
    print(head)
    print(text)
    if info:
        print("\n".join(info))
    if args.json:
        _write(Path(args.json), json.dumps(
            {"checkpoint": str(path), "context_checkpoint": context_path and str(context_path),
             "split": args.split, "windows": windows.to_dict(), "datasets": reports}, indent=2))
    if args.markdown:
        _write(Path(args.markdown), f"{head} (first T = {windows.first}).\n\n" + text
               + "".join(f"\n- {line}" for line in info) + "\n")
    return 0


@contextmanager
def _bar(desc: str, total: int, off: bool) -> Iterator[Callable[[int], object]]:
    """A tqdm bar on stderr for one stage of ``model evaluate``; yields its ``update``."""
    from tqdm import tqdm

    with tqdm(total=total, desc=desc, unit="window", file=sys.stderr, leave=False,
              disable=off, dynamic_ncols=True) as bar:
        yield bar.update


def _write(path: Path, text: str) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(text)
    tmp.replace(path)

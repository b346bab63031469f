"""Model checkpoints that cannot execute code on load.

A checkpoint ``NAME.safetensors`` holds the weights (safetensors: plain tensors, no pickle). Its
metadata embeds the full description (``meta``) as JSON. Beside it, ``NAME.json`` repeats that
description for people and tools and adds the sha256 of the weights file (and of the optional
optimizer file ``NAME.optim.safetensors`` written by the trainer for resuming). On load:

* the sidecar's ``weights_sha256`` must equal the weights file's hash (detects an edited or
  truncated weights file),
* the description embedded in the weights file must equal the sidecar's (detects an edited
  sidecar),
* n and with_action are checked against what the caller expects, and every tensor must be
  present with the right shape.

Every failure raises :class:`scn_mujoco.errors.CheckpointError` naming the file.
"""

from __future__ import annotations

import contextlib
import hashlib
import importlib.resources
import json
import math
import os
import tempfile
import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch
from safetensors import safe_open
from safetensors.torch import load_file, save_file

from scn_mujoco.constants import T_F, T_H, T_P
from scn_mujoco.constants import K as K_BRAID
from scn_mujoco.errors import CheckpointError
from scn_mujoco.io import read_json
from scn_mujoco.topology.tokens import token_names
from scn_mujoco.validation import brief, in_range

from .features import ACTION_FEATURES, AGENT_ORDER, POSITION_SCALE, FeatureLayout
from .model import ModelConfig, TopologyPredictor

#: Identifier and version of the checkpoint layout described in this module.
CHECKPOINT_FORMAT = "scn-mujoco-topology-predictor"
CHECKPOINT_FORMAT_VERSION = 1

_HASH_KEYS = ("weights_sha256", "optimizer_sha256", "weights_file", "optimizer_file")


def checkpoint_paths(path: str | os.PathLike[str]) -> tuple[Path, Path, Path]:
    """(weights, sidecar, optimizer) paths of a checkpoint given any one of its names.

    ``x.safetensors`` or ``x.json`` both name the checkpoint ``x``; a path with another suffix
    gets ``.safetensors`` appended.
    """
    p = Path(path)
    if p.name.endswith(".optim.safetensors"):
        p = p.with_name(p.name[: -len(".optim.safetensors")] + ".safetensors")
    elif p.suffix == ".json":
        p = p.with_suffix(".safetensors")
    elif p.suffix != ".safetensors":
        p = p.with_name(p.name + ".safetensors")
    return p, p.with_suffix(".json"), p.with_suffix(".optim.safetensors")


def default_checkpoint_path(n: int, with_action: bool = True) -> Path:
    """Shipped checkpoint for n agents: ``assets/models/scn_n{n}_{action|context}.safetensors``."""
    folder = Path(str(importlib.resources.files("scn_mujoco.assets") / "models"))
    return folder / f"scn_n{n}_{'action' if with_action else 'context'}.safetensors"


def sha256_file(path: Path) -> str:
    """Hex sha256 of a file's bytes."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def jsonable(value: Any) -> Any:
    """Convert numpy scalars/arrays, tuples and non-finite floats (-> None) to plain JSON."""
    if isinstance(value, Mapping):
        return {str(k): jsonable(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [jsonable(v) for v in value]
    if isinstance(value, np.ndarray):
        return jsonable(value.tolist())
    if isinstance(value, np.generic):
        value = value.item()
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, Path):
        return str(value)
    return value


def build_meta(
    model: TopologyPredictor,
    *,
    datasets: Sequence[Mapping[str, Any]] = (),
    metrics: Mapping[str, Any] | None = None,
    training: Mapping[str, Any] | None = None,
) -> dict[str, Any]:
    """The description stored with a model (see module docstring)."""
    c = model.config
    layout = FeatureLayout(
        n=c.n, T_p=c.T_p, T_f=c.T_f if c.with_action else 0, position_scale=POSITION_SCALE,
        action_features=c.action_features,
    )
    meta = {
        "format": CHECKPOINT_FORMAT,
        "format_version": CHECKPOINT_FORMAT_VERSION,
        "n": c.n,
        "with_action": c.with_action,
        "vocabulary": list(token_names(c.n)),
        "windows": {"T_p": c.T_p, "T_f": c.T_f, "T_h": T_H, "K": c.K},
        "feature_layout": layout.to_dict(),
        "hyperparameters": {
            "hidden": c.hidden,
            "layers": c.layers,
            "dropout": c.dropout,
            "embedding_dim": c.embedding_dim,
            "parameters": sum(p.numel() for p in model.parameters()),
        },
        "datasets": [dict(d) for d in datasets],
        "metrics": dict(metrics or {}),
        "training": dict(training or {}),
        "created": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
        "torch_version": torch.__version__,
    }
    return jsonable(meta)


def _write_atomic(target: Path, write: Any) -> Path:
    """Call ``write(tmp_path)`` on a temporary file beside target; return the temp path."""
    from scn_mujoco.io import current_umask

    fd, tmp = tempfile.mkstemp(dir=target.parent, prefix=f".{target.name}.", suffix=".tmp")
    os.fchmod(fd, 0o666 & ~current_umask())  # mkstemp makes 0600; outputs follow the umask
    os.close(fd)
    try:
        write(Path(tmp))
        os.chmod(tmp, 0o666 & ~current_umask())  # the writer may have made a new 0600 file
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise
    return Path(tmp)


def _optimizer_tensors(optimizer: torch.optim.Optimizer) -> tuple[dict[str, torch.Tensor], Any]:
    """Flatten an optimizer state dict: tensors "state.{param}.{key}" + JSON param groups."""
    sd = optimizer.state_dict()
    tensors: dict[str, torch.Tensor] = {}
    for idx, st in sd["state"].items():
        for k, v in st.items():
            t = v if isinstance(v, torch.Tensor) else torch.tensor(v)
            tensors[f"state.{idx}.{k}"] = t.detach().cpu().contiguous()
    return tensors, jsonable(sd["param_groups"])


def save_checkpoint(
    path: str | os.PathLike[str],
    model: TopologyPredictor,
    *,
    datasets: Sequence[Mapping[str, Any]] = (),
    metrics: Mapping[str, Any] | None = None,
    training: Mapping[str, Any] | None = None,
    optimizer: torch.optim.Optimizer | None = None,
) -> Path:
    """Write a checkpoint atomically (temporary files, then ``os.replace``).

    Args:
        path: checkpoint name (``x.safetensors``; the sidecar ``x.json`` is written beside).
        model: the model to save.
        datasets: identity of the training data (e.g. ``{"name": ..., "sha256": ...}``).
        metrics: results to record (losses, accuracies, timings).
        training: trainer state (epoch, lr, ...), needed to resume.
        optimizer: when given, its state goes to ``x.optim.safetensors`` for resuming.

    Returns:
        The weights path.
    """
    weights, sidecar, optim_path = checkpoint_paths(path)
    weights.parent.mkdir(parents=True, exist_ok=True)
    meta = build_meta(model, datasets=datasets, metrics=metrics, training=training)
    tmps: list[tuple[Path, Path]] = []
    try:
        side = dict(meta)
        if optimizer is not None:
            tensors, groups = _optimizer_tensors(optimizer)
            side["optimizer_param_groups"] = groups
            meta["optimizer_param_groups"] = groups
            info = {"format": CHECKPOINT_FORMAT + "-optimizer"}
            tmp = _write_atomic(optim_path, lambda p: save_file(tensors, str(p), info))
            tmps.append((tmp, optim_path))
            side["optimizer_file"] = optim_path.name
            side["optimizer_sha256"] = sha256_file(tmp)
        state = {k: v.detach().cpu().contiguous() for k, v in model.state_dict().items()}
        smeta = {"format": CHECKPOINT_FORMAT, "meta": json.dumps(meta, sort_keys=True)}
        tmp = _write_atomic(weights, lambda p: save_file(state, str(p), smeta))
        tmps.append((tmp, weights))
        side["weights_file"] = weights.name
        side["weights_sha256"] = sha256_file(tmp)
        text = json.dumps(side, indent=2, sort_keys=True, allow_nan=False) + "\n"
        tmps.append((_write_atomic(sidecar, lambda p: p.write_text(text)), sidecar))
    except BaseException:
        for tmp, _ in tmps:
            with contextlib.suppress(OSError):
                os.unlink(tmp)
        raise
    for tmp, final in tmps:
        os.replace(tmp, final)
    if optimizer is None and optim_path.exists():
        optim_path.unlink()  # a stale optimizer file would no longer match this checkpoint
    return weights


def read_metadata(path: str | os.PathLike[str]) -> dict[str, Any]:
    """Verified description of a checkpoint (the sidecar's content) without building a model.

    Raises:
        CheckpointError: missing files, hash mismatch, unreadable or inconsistent metadata.
    """
    weights, sidecar, _ = checkpoint_paths(path)
    if not weights.is_file():
        given = Path(path)
        if given.exists() and given not in checkpoint_paths(given):  # a text file, a folder
            raise CheckpointError(f"{given} is not a checkpoint (one is NAME.safetensors with "
                                  "NAME.json beside it)")
        raise CheckpointError(f"checkpoint {weights} does not exist")
    if not sidecar.is_file():
        raise CheckpointError(f"checkpoint {weights} has no metadata file {sidecar.name} beside it")
    try:
        side = read_json(sidecar)
    except (OSError, ValueError) as exc:
        raise CheckpointError(f"checkpoint metadata {sidecar} is unreadable: "
                              f"{str(exc)[:200]}") from exc
    if not isinstance(side, dict) or side.get("format") != CHECKPOINT_FORMAT:
        raise CheckpointError(f"{sidecar} is not a {CHECKPOINT_FORMAT} checkpoint")
    version = side.get("format_version")
    if type(version) is not int or version != CHECKPOINT_FORMAT_VERSION:  # not "1", not true
        raise CheckpointError(
            f"checkpoint {weights} has format version {brief(version)}, this program reads "
            f"version {CHECKPOINT_FORMAT_VERSION}"
        )
    if sha256_file(weights) != side.get("weights_sha256"):
        raise CheckpointError(
            f"checkpoint {weights} is corrupt or was modified: its sha256 does not match "
            f"{sidecar.name}"
        )
    try:
        with safe_open(str(weights), framework="pt") as f:
            embedded = json.loads((f.metadata() or {}).get("meta", "null"))
    except Exception as exc:  # safetensors raises its own error types
        raise CheckpointError(f"checkpoint {weights} is unreadable: {exc}") from exc
    stripped = {k: v for k, v in side.items() if k not in _HASH_KEYS}
    if embedded != stripped:
        raise CheckpointError(
            f"checkpoint metadata {sidecar} does not match the description inside {weights.name} "
            "(edited?)"
        )
    check_description(weights, side)
    return side


#: The largest layer size a checkpoint may describe (``train --hidden`` is bounded at 4,096).
_MAX_SIZE = 4096


def check_description(weights: Path, meta: Mapping[str, Any]) -> None:
    """CheckpointError naming ``weights`` and the entry unless ``meta`` has the types and ranges
    :func:`build_meta` writes: a checkpoint whose two copies of the description agree can still
    have been written by hand, and every reader indexes with these values."""
    def bad(key: str, want: str) -> CheckpointError:
        return CheckpointError(f"checkpoint {weights}: {key} should be {want}, holds "
                               f"{brief(_get(meta, key))}")

    def integer(key: str, lo: int, hi: int) -> None:
        v = _get(meta, key)
        if not in_range(v, lo, hi, integer=True):
            raise bad(key, f"an integer in [{lo}, {hi}]")

    for key, kind in (("hyperparameters", dict), ("windows", dict), ("feature_layout", dict),
                      ("datasets", list), ("metrics", dict), ("training", dict),
                      ("vocabulary", list)):
        if not isinstance(meta.get(key, kind()), kind):
            raise bad(key, f"a JSON {'object' if kind is dict else 'array'}")
    for key in ("hyperparameters", "windows"):
        if key not in meta:
            raise CheckpointError(f"checkpoint {weights}: its description has no {key}")
    integer("n", 2, 64)
    if not isinstance(meta.get("with_action"), bool):
        raise bad("with_action", "true or false")
    for key in ("hidden", "embedding_dim"):
        integer(f"hyperparameters.{key}", 1, _MAX_SIZE)
    integer("hyperparameters.layers", 1, 64)
    dropout = _get(meta, "hyperparameters.dropout")
    if not in_range(dropout, 0, 1, open_high=True):
        raise bad("hyperparameters.dropout", "a probability in [0, 1)")
    # the windows are the project's: the planner enumerates every braid word of length K
    # (K = 100 exhausted memory) and the features are built for T_p + T_f steps
    for key, want in (("T_p", (T_P,)), ("T_f", (T_F,) if meta["with_action"] else (0, T_F)),
                      ("T_h", (T_H,)), ("K", (K_BRAID,))):
        v = _get(meta, f"windows.{key}")
        if isinstance(v, bool) or v not in want:
            raise bad(f"windows.{key}", " or ".join(map(str, want)) + " (this program's "
                      "windows)")
    if not all(isinstance(d, dict) for d in meta.get("datasets", [])):
        raise bad("datasets", "an array of objects")
    groups = meta.get("optimizer_param_groups", [])
    if not isinstance(groups, list) or not all(isinstance(g, dict) for g in groups):
        raise bad("optimizer_param_groups", "an array of objects")
    for i, group in enumerate(groups):  # RMSProp's numbers, as torch writes them
        for key in ("lr", "alpha", "eps", "momentum", "weight_decay"):
            v = group.get(key, 0.0)
            if not in_range(v, 0):
                raise bad(f"optimizer_param_groups.{i}.{key}", "a finite number >= 0")


def _get(meta: Mapping[str, Any], dotted: str) -> Any:
    v: Any = meta
    for part in dotted.split("."):
        if isinstance(v, list) and part.isdigit() and int(part) < len(v):
            v = v[int(part)]
        else:
            v = v.get(part) if isinstance(v, dict) else None
    return v


def load_checkpoint(
    path: str | os.PathLike[str],
    *,
    expect_n: int | None = None,
    expect_action: bool | None = None,
) -> tuple[TopologyPredictor, dict[str, Any]]:
    """Load a verified checkpoint as an eval-mode model.

    Args:
        path: checkpoint name (``x.safetensors`` or ``x.json``).
        expect_n: refuse a model trained for another number of agents.
        expect_action: refuse a context-only model when True, an action model when False.

    Returns:
        (model, meta) with meta the sidecar's content (see :func:`build_meta`).

    Raises:
        CheckpointError: missing/corrupt/tampered file, mismatched n or action, missing tensors.
    """
    weights, _, _ = checkpoint_paths(path)
    meta = read_metadata(path)
    n, with_action = int(meta["n"]), bool(meta["with_action"])
    if expect_n is not None and n != expect_n:
        raise CheckpointError(
            f"checkpoint {weights} was trained for n={n} agents, {expect_n} are needed here"
        )
    if expect_action is not None and with_action != expect_action:
        have = "an action-conditioned" if with_action else "a context-only"
        need = "an action-conditioned" if expect_action else "a context-only"
        raise CheckpointError(f"checkpoint {weights} is {have} model, {need} model is needed")
    if list(meta.get("vocabulary", [])) != list(token_names(n)):
        raise CheckpointError(
            f"checkpoint {weights} uses the token vocabulary {meta.get('vocabulary')}, "
            f"this program uses {list(token_names(n))}"
        )
    layout = meta.get("feature_layout", {})
    if layout.get("position_scale") != POSITION_SCALE or layout.get("order") != AGENT_ORDER:
        raise CheckpointError(
            f"checkpoint {weights} expects features scaled by {layout.get('position_scale')} m "
            f"with agent order {layout.get('order')!r}; this program builds "
            f"{POSITION_SCALE} m, {AGENT_ORDER!r}"
        )
    # Checkpoints written before the option existed read positions.
    action_features = layout.get("action_features", ACTION_FEATURES[0])
    if action_features not in ACTION_FEATURES:
        raise CheckpointError(
            f"checkpoint {weights} reads its action as {action_features!r}; this program knows "
            f"{', '.join(ACTION_FEATURES)}"
        )
    hp, win = meta["hyperparameters"], meta["windows"]
    config = ModelConfig(
        n=n,
        with_action=with_action,
        hidden=int(hp["hidden"]),
        layers=int(hp["layers"]),
        dropout=float(hp["dropout"]),
        embedding_dim=int(hp["embedding_dim"]),
        K=int(win["K"]),
        T_p=int(win["T_p"]),
        T_f=int(win["T_f"]),
        action_features=action_features,
    )
    model = TopologyPredictor(config)
    try:
        state = load_file(str(weights))
    except Exception as exc:
        raise CheckpointError(f"checkpoint {weights} is unreadable: {exc}") from exc
    expected = model.state_dict()
    missing = sorted(set(expected) - set(state))
    unexpected = sorted(set(state) - set(expected))
    if missing or unexpected:
        raise CheckpointError(
            f"checkpoint {weights} does not fit the model: missing tensors {missing}, "
            f"unexpected tensors {unexpected}"
        )
    for k, v in expected.items():
        if tuple(state[k].shape) != tuple(v.shape):
            raise CheckpointError(
                f"checkpoint {weights}: tensor {k} has shape {tuple(state[k].shape)}, "
                f"expected {tuple(v.shape)}"
            )
        if state[k].dtype != v.dtype:
            raise CheckpointError(f"checkpoint {weights}: tensor {k} has dtype {state[k].dtype},"
                                  f" expected {v.dtype}")
        if state[k].is_floating_point() and not torch.isfinite(state[k]).all():
            raise CheckpointError(f"checkpoint {weights}: tensor {k} holds NaN or infinite"
                                  " values; such a model cannot score anything")
    model.load_state_dict(state)
    model.eval()
    return model, meta


def check_optimizer_file(path: str | os.PathLike[str]) -> dict[str, Any]:
    """The checkpoint's metadata once its optimizer file exists and matches its sha256 (what a
    resume needs, checked before any data is loaded).

    Raises:
        CheckpointError: no optimizer file, or one whose sha256 does not match the sidecar.
    """
    weights, sidecar, optim_path = checkpoint_paths(path)
    meta = read_metadata(weights)
    if "optimizer_sha256" not in meta or not optim_path.is_file():
        raise CheckpointError(
            f"checkpoint {weights} has no optimizer state ({optim_path.name}); cannot resume"
            " (the shipped models come without one)"
        )
    if sha256_file(optim_path) != meta["optimizer_sha256"]:
        raise CheckpointError(
            f"optimizer state {optim_path} is corrupt or was modified: its sha256 does not "
            f"match {sidecar.name}"
        )
    return meta


def load_optimizer_state(path: str | os.PathLike[str], optimizer: torch.optim.Optimizer) -> None:
    """Restore the optimizer state saved with a checkpoint (for resuming training).

    Raises:
        CheckpointError: no optimizer file, hash mismatch or a state that does not fit.
    """
    weights, sidecar, optim_path = checkpoint_paths(path)
    meta = check_optimizer_file(path)
    try:
        flat = load_file(str(optim_path))
    except Exception as exc:
        raise CheckpointError(f"optimizer state {optim_path} is unreadable: {exc}") from exc
    state: dict[int, dict[str, torch.Tensor]] = {}
    for name, t in flat.items():
        head, idx, key = (*name.split(".", 2), "", "")[:3]
        if head != "state" or not idx.isdigit() or not key:
            raise CheckpointError(f"optimizer state {optim_path} holds a tensor {name[:60]!r},"
                                  " not one of the form state.INDEX.NAME")
        state.setdefault(int(idx), {})[key] = t
    n_params = sum(len(g["params"]) for g in optimizer.param_groups)
    if not set(state) <= set(range(n_params)):
        raise CheckpointError(f"optimizer state {optim_path} holds state for parameter"
                              f" {max(state)}; the model has {n_params}")
    try:
        optimizer.load_state_dict({"state": state, "param_groups": meta["optimizer_param_groups"]})
    except (ValueError, KeyError, RuntimeError) as exc:
        raise CheckpointError(f"optimizer state {optim_path} does not fit: {exc}") from exc


def robots_not_trained_on(paths: Sequence[str | os.PathLike[str]],
                          robots: Sequence[Any]) -> list[tuple[Path, list[str], list[Any]]]:
    """Per checkpoint whose datasets' robots are known: (checkpoint, the names of the robots its
    datasets were made with, the ``robots`` (:class:`~scn_mujoco.robots.RobotSpec`) none of them
    was made with), for the checkpoints with such a robot.

    A dataset's robot is matched by its contents' sha256 where the checkpoint records it, else
    (checkpoints from before round 3, such as the shipped ones) by its name or file stem. A
    checkpoint that records no robot for some dataset (one trained from Python on data without
    ``identity``), or that cannot be read, is left out: its robots are unknown.
    """
    out = []
    for path in paths:
        try:
            datasets = read_json(checkpoint_paths(path)[1]).get("datasets")
        except (OSError, ValueError, AttributeError):
            continue
        if not isinstance(datasets, list) or not datasets or not all(
                isinstance(d, Mapping) and isinstance(d.get("robot"), str) for d in datasets):
            continue
        trained = [(d["robot"], d.get("robot_sha256")) for d in datasets]

        def known(robot: Any, trained: list[tuple[str, Any]] = trained) -> bool:
            return any(sha == robot.digest if isinstance(sha, str) else
                       Path(name).stem == robot.name for name, sha in trained)

        missing = list({r.digest: r for r in robots if not known(r)}.values())
        if missing:
            out.append((Path(path), sorted({Path(n).stem for n, _ in trained}), missing))
    return out


def robot_note(paths: Sequence[str | os.PathLike[str]], robots: Sequence[Any],
               what: str = "the SCN model", roles: Sequence[str] | None = None) -> str | None:
    """A one-line note when agents here use a robot that a model of ``paths`` was not trained
    on (its predictions then describe crowds of other bodies and controllers), else None.

    Args:
        paths: the checkpoints the run uses.
        robots: the run's robots (:class:`~scn_mujoco.robots.RobotSpec`), one per role.
        what: what the models are, for the note ("the SCN model", "the study's models").
        roles: who uses each of ``robots`` ("agent #1", "the crowd"), parallel to it; None:
            the robots are named without roles.
    """
    found = robots_not_trained_on(paths, robots)
    if not found:
        return None
    who: dict[str, list[str]] = {}
    for i, robot in enumerate(robots):
        if roles is not None and roles[i] not in who.get(robot.digest, []):
            who.setdefault(robot.digest, []).append(roles[i])
    groups: dict[tuple[tuple[str, ...], tuple[str, ...]], list[str]] = {}
    shown: dict[str, Any] = {}
    files = [checkpoint_paths(path)[0] for path, _, _ in found]
    bare = [f.name for f in files]  # (two files of one name are shown with their folders)
    for (_, names, missing), f in zip(found, files, strict=True):
        key = (tuple(names), tuple(r.digest for r in missing))
        groups.setdefault(key, []).append(f.name if bare.count(f.name) == 1 else str(f))
        shown.update({r.digest: r for r in missing})
    parts = []
    for (names, digests), files in groups.items():
        def label(d: str, names: tuple[str, ...] = names) -> str:
            r = shown[d]
            other = ", other contents than the file of that name" if r.name in names else ""
            role = f", {' and '.join(who[d])}" if who.get(d) else ""
            return f"{r.name!r} ({d[:12]}{other}{role})"

        verb = "was" if len(files) == 1 else "were"
        parts.append(f"{', '.join(files)} {verb} trained on data of {', '.join(map(repr, names))},"
                     f" not of {', '.join(label(d) for d in digests)}")
    mixed = ("" if roles is None or len({r.digest for r in robots}) == 1 else
             "; a dataset has one robot for every agent, so no model is trained on a scene of"
             " two robots: models match only when every agent runs the robot they were"
             " trained on")
    return (f"scn-mujoco: note: {what}: {'; '.join(parts)}; predictions may not carry over"
            f" (models for a robot: the README's \"Models for your own robot\"){mixed}")

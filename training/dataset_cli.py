"""``scn-mujoco dataset``: ``generate`` a social-force dataset, or print its ``info``.

``info`` prints the Table I analogue (experiments and examples per split) and the tau_1 token
frequencies (the prior baseline of Table III) as markdown tables.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from scn_mujoco.backend import add_backend_arguments, spec_from_args
from scn_mujoco.errors import ConfigError
from scn_mujoco.topology import token_names
from scn_mujoco.validation import check_path_text, positive_int, probability, seed

from .dataset import Dataset, open_dataset
from .generate import CHUNK_SIZE, DatasetSpec, experiment_seed, generate_dataset
from .windows import LAST_RULES, PROJECT_WINDOWS, WindowSpec


def add_dataset_parser(subparsers: argparse._SubParsersAction) -> argparse.ArgumentParser:
    """Register ``dataset`` with its ``generate`` and ``info`` subcommands; returns its parser."""
    p = subparsers.add_parser("dataset", help="generate or inspect a social-force dataset",
                              description=__doc__)
    sub = p.add_subparsers(dest="dataset_command", required=True, parser_class=type(p))
    g = sub.add_parser("generate", help="run social-force experiments into an HDF5 dataset",
                       description="Run N_exp social-force experiments of n agents, label every "
                       "window, write PATH (via PATH.partial; --resume finishes an interrupted "
                       "run).")
    g.add_argument("--arena", required=True, choices=("atrium", "hallway"))
    g.add_argument("--agents", required=True, type=positive_int,
                   help="agents per experiment (n >= 2)")
    g.add_argument("--experiments", required=True, type=positive_int,
                   help="number of experiments N_exp (the file is preallocated: it must fit the"
                        " free disk)")
    g.add_argument("--seed", type=seed, default=0, help="dataset seed in [0, 2**63) (default 0)")
    g.add_argument("--out", required=True, type=_path, help="output HDF5 file")
    g.add_argument("--workers", type=positive_int, default=None,
                   help="worker processes (default: cores)")
    g.add_argument("--resume", action="store_true",
                   help="finish PATH.partial of an earlier run (without one: a new run, so one "
                        "command both starts and resumes)")
    g.add_argument("--robot", default="disc", help="robot name or MJCF path (default disc)")
    g.add_argument("--explore", type=probability, default=0.0, metavar="P",
                   help="probability per control step and agent of executing one of the SCN "
                        "planner's candidate actions (a heading drawn uniformly, for T_f steps) "
                        "instead of social force: counterfactual actions, independent of the "
                        "context (default 0: all social force, the paper's data)")
    g.add_argument("--chunk-size", type=positive_int, default=CHUNK_SIZE,
                   help=f"experiments per chunk, the unit of resuming (default {CHUNK_SIZE};"
                        " a --resume keeps the chunk size the file was made with)")
    g.add_argument("--max-chunks", type=positive_int, default=None,
                   help="stop after this many chunks (continue later with --resume)")
    g.add_argument("--no-progress", "--quiet", action="store_true", help="no progress bar")
    add_backend_arguments(g)
    g.set_defaults(func=_generate)
    i = sub.add_parser("info", help="sizes and tau_1 token frequencies of a dataset (markdown)",
                       description="Table I (examples per split) and Table III prior (tau_1 "
                       "frequencies) analogues of a dataset under a window protocol.")
    i.add_argument("path", type=Path)
    i.add_argument("--stride", type=int, default=1,
                   help="window times T advance by this many steps (default 1; the paper's "
                        "Table I fits 4)")
    i.add_argument("--windows", default="inside", choices=LAST_RULES,
                   help="last window: label horizon inside the experiment (default), up to the "
                        "dataset's longest experiment, or over the whole padded tensor")
    i.set_defaults(func=_info)
    return p


def _generate(args: argparse.Namespace) -> int:
    spec = DatasetSpec(args.arena, args.agents, args.experiments, args.seed, args.robot,
                       args.explore)
    def notes() -> None:  # (once every check passed: a refused command prints one line)
        slow = _speed_note(spec)
        if slow:
            print(slow, file=sys.stderr)

    r = generate_dataset(args.out, spec, workers=args.workers, resume=args.resume,
                         chunk_size=args.chunk_size, progress=not args.no_progress,
                         max_chunks=args.max_chunks, backend=spec_from_args(args),
                         on_start=notes)
    rate = f"{r.experiments_per_s:.1f} experiments/s" if r.experiments_written else "nothing to do"
    if r.complete:
        print(f"{spec.name}: {r.path} complete; this run wrote {r.experiments_written} experiments"
              f" ({r.examples_written} examples) in {r.seconds:.1f} s, {rate}")
    else:
        print(f"{spec.name}: wrote {r.experiments_written} experiments to {r.path} in "
              f"{r.seconds:.1f} s ({rate}); run again with --resume to finish")
    return 0


def _speed_note(spec: DatasetSpec) -> str | None:
    """The robots' speed note for a generation: every agent runs social force, asking for its
    desired speed (the first ``SPEED_NOTE_SCENARIOS`` experiments' scenarios)."""
    from scn_mujoco.arenas import make_arena
    from scn_mujoco.robots import SPEED_NOTE_SCENARIOS, load_robot, speed_note
    from scn_mujoco.scenarios import scenario_from_seed

    arena = make_arena(spec.arena)
    wanted = max(p.desired_speed for e in range(min(spec.n_experiments, SPEED_NOTE_SCENARIOS))
                 for p in scenario_from_seed(arena, spec.n_agents,
                                             experiment_seed(spec.seed, e)).sf_params)
    robot = load_robot(spec.robot)
    return speed_note([robot], [wanted])


def info_markdown(ds: Dataset, windows: WindowSpec = PROJECT_WINDOWS) -> str:
    """The ``info`` report of an open dataset under a window protocol, as markdown."""
    n = ds.n_agents
    sizes = ", ".join(f"{k} {v} m" for k, v in sorted(_sizes(ds).items()))
    arrived = float(np.mean((ds.arrival_steps >= 0).all(axis=1)))
    contact = float(np.mean(ds.robot_contact_steps > 0))
    mean_len = float(ds.lengths.mean())
    lines = [
        f"## {ds.name} ({ds.path})",
        "",
        f"{ds.arena_name} ({sizes}), n = {n}, seed {ds.seed}, robot {ds.attrs['robot']}, "
        f"dt {ds.attrs['dt']} s; windows T_p = {ds.T_p}, T_f = {ds.T_f}, T_h = {ds.T_h}, "
        f"K = {ds.K}; window protocol: stride {windows.stride}, first T = {windows.first}, "
        f"last T: {windows.last}.",
        f"Experiments last {mean_len:.1f} control steps on average ({mean_len * ds.attrs['dt']:.1f}"
        f" s, max {int(ds.lengths.max())}); every agent arrived in {100 * arrived:.1f} % of them;"
        f" robots touched in {100 * contact:.1f} %.",
        *([f"Exploration: probability {ds.explore} per control step and agent of one of the"
           " planner's candidate actions instead of social force (`dataset generate"
           " --explore`)."] if ds.explore > 0 else []),
        "",
        "| split | experiments | examples | examples per experiment | dropped windows |",
        "|---|---:|---:|---:|---:|",
    ]
    counts = {s: ds.counts(s, windows) for s in ("train", "test")}
    keys = ("experiments", "examples", "dropped")
    tot = {k: counts["train"][k] + counts["test"][k] for k in keys}
    for label, c in (("training set", counts["train"]), ("test set", counts["test"]), ("all", tot)):
        per = c["examples"] / max(c["experiments"], 1)
        lines.append(f"| {label} | {c['experiments']:,} | {c['examples']:,} | {per:.1f} |"
                     f" {c['dropped']:,} |")
    names = token_names(n)
    prior = int(np.argmax(counts["train"]["tau1"]))
    lines += [
        "",
        f"tau_1 frequencies (the prior baseline always predicts the most frequent training "
        f"token, {names[prior]}):",
        "",
        "| split | " + " | ".join(names) + " | prior accuracy |",
        "|---|" + "---:|" * (len(names) + 1),
    ]
    for label, s in (("training set", "train"), ("test set", "test")):
        t = counts[s]["tau1"]
        f = t / max(int(t.sum()), 1)
        lines.append(f"| {label} | " + " | ".join(f"{x:.3f}" for x in f) + f" | {f[prior]:.3f} |")
    return "\n".join(lines) + "\n"


def _sizes(ds: Dataset) -> dict[str, float]:
    return json.loads(ds.attrs["arena_sizes"])


def _info(args: argparse.Namespace) -> int:
    windows = WindowSpec(stride=args.stride, last=args.windows)  # validated before any work
    with open_dataset(args.path) as ds:
        sys.stdout.write(info_markdown(ds, windows))
    return 0


def _path(text: str) -> Path:
    """An argparse type: a path by :func:`~scn_mujoco.validation.check_path_text`'s rule."""
    try:
        check_path_text(text, "the path")
    except ConfigError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None
    return Path(text)

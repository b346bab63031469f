"""Sweeps: a grid of studies (and the datasets they need) declared in a TOML suite file.

A suite file has up to four tables, every other top-level key is refused::

    [sweep]                      # optional: name, description (strings)
    name = "lambda"

    [study]                      # evaluate options shared by every cell
    scenarios = 50

    [grid]                       # evaluate options swept: every combination is one cell
    arena = ["atrium", "hallway"]
    agents = [3, 4]              # a nested list is one value: [[3, 4]] = --agents 3,4
    lambda = [0.0, 0.6, 1.0]

    [[datasets]]                 # generated first (resumed when partial, kept when complete)
    arena = "atrium"
    agents = 4
    experiments = 20000
    seed = 1
    out = "datasets/atrium_4.h5" # relative to the sweep's --out
    robot = "disc"               # optional: a shipped robot or an MJCF file (checked on load)

The keys of ``[study]`` and ``[grid]`` are the options of ``scn-mujoco evaluate`` in this build
(``max_steps`` is ``--max-steps``; a list value becomes a comma-separated one; ``true``/``false``
set or leave a flag), so any option evaluate gains (``--planner``, ``--lambda``, ``--arrived``,
``--crowd``) can be swept without touching this module; ``out``, ``workers``, ``backend``,
``ray_address``, ``quiet`` (``no_progress``) and ``dry_run`` belong to the ``sweep`` command
itself. Cells are
the product of the grid's values in the file's key order; each runs ``evaluate`` into
``OUT/cells/<cell name>`` (resumable on its own) and is recorded, with its headline figures,
in ``OUT/sweep.json`` (rewritten atomically after every cell). A rerun of the same suite into
the same ``OUT`` skips the cells recorded as done, once each is checked as ``evaluate`` checks a
rerun (a robot file or plug-in edited since is refused; other context models run the cell
again, which measures its entropies anew), and resumes the others; another suite is refused.
Paths in ``[study]`` and ``[grid]`` (``robot``, ``checkpoint_dir``) are read from the current
folder, as evaluate reads them, and plug-in modules are imported from it; a dataset's ``out``
is relative to the sweep's ``--out``.

Every problem in the file is found before anything runs and reported as one
:class:`~scn_mujoco.errors.ConfigError` naming the key (``grid.scenarios: ...``).
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import hashlib
import io
import itertools
import json
import math
import re
import time
import tomllib
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path, PurePosixPath
from typing import Any

from scn_mujoco.errors import ConfigError, ScnError, in_context, prefixed
from scn_mujoco.io import read_json

SWEEP_FORMAT = "scn-mujoco-sweep"
SWEEP_FORMAT_VERSION = 1
INDEX_NAME = "sweep.json"
#: The largest suite file read (a suite is a few lines; this bounds reading a wrong path).
MAX_SUITE_BYTES = 1 << 20
#: The most cells a suite may declare (each cell is a whole study; a grid past this is a typo
#: or a job for several suites).
MAX_CELLS = 1_000
#: Folder under the sweep's --out that holds one study folder per cell.
CELLS_DIR = "cells"
TABLES = ("sweep", "study", "grid", "datasets")
SWEEP_KEYS = {"name": str, "description": str}
#: Options of ``evaluate`` that the ``sweep`` command sets itself.
RESERVED = ("out", "workers", "backend", "ray_address", "quiet", "no_progress", "dry_run",
            "help")
DATASET_KEYS = {"arena": str, "agents": int, "experiments": int, "seed": int, "out": str,
                "robot": str, "chunk_size": int}
DATASET_REQUIRED = ("arena", "agents", "experiments", "out")

#: Cost model of ``--dry-run`` [core-seconds], from this project's measurements on the 2-core
#: development machine: the committed studies took 0.29-0.39 s per scenario of 3 episodes
#: (n = 3, 4; ``wall_time_s`` of reports/study_*/runs), i.e. about 0.033 s per agent-episode;
#: a study's report (models, entropies, tests, figures) takes about 10 s plus 0.05 s per
#: scenario; dataset generation runs 70 experiments/s per core at n = 4
#: (reports/dataset_bench.md), about 0.0036 s per agent-experiment.
SECONDS_PER_AGENT_EPISODE = 0.033
SECONDS_PER_REPORT = 10.0
SECONDS_PER_REPORTED_SCENARIO = 0.05
SECONDS_PER_AGENT_EXPERIMENT = 0.0036


@dataclasses.dataclass(frozen=True)
class Cell:
    """One study of the sweep.

    Attributes:
        index: position in the grid (0-based, file order).
        name: folder name under ``OUT/cells`` (from the swept values).
        values: the evaluate options of this cell, TOML key -> value (study + grid).
        argv: the same as ``evaluate`` arguments (without ``--out`` and back-end options).
    """

    index: int
    name: str
    values: Mapping[str, Any]
    argv: tuple[str, ...]


@dataclasses.dataclass(frozen=True)
class DatasetEntry:
    """One ``[[datasets]]`` entry (``out`` relative to the sweep's output folder)."""

    arena: str
    agents: int
    experiments: int
    out: str
    seed: int = 0
    robot: str = "disc"
    chunk_size: int | None = None


@dataclasses.dataclass(frozen=True)
class Suite:
    """A parsed, validated suite file."""

    path: Path
    name: str
    description: str
    study: Mapping[str, Any]
    grid: Mapping[str, tuple[Any, ...]]
    datasets: tuple[DatasetEntry, ...]
    cells: tuple[Cell, ...]
    digest: str  #: sha256 of the parsed content (what a rerun must match)


def _evaluate_parser() -> argparse.ArgumentParser:
    """``scn-mujoco evaluate``'s own parser (so the suite follows its options)."""
    from scn_mujoco.cli import build_parser

    parser = build_parser()
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    if "evaluate" not in sub.choices:
        raise ConfigError("this build has no `evaluate` command to sweep")
    return sub.choices["evaluate"]


def _options(parser: argparse.ArgumentParser) -> dict[str, argparse.Action]:
    """TOML key (option name without dashes, ``-`` as ``_``) -> its argparse action."""
    out = {}
    for action in parser._actions:
        for opt in action.option_strings:
            if opt.startswith("--"):
                out[opt[2:].replace("-", "_")] = action
    return out


def _arg_text(key: str, value: Any) -> str:
    """A TOML value as evaluate's argument text; raises ConfigError on tables and empties."""
    if isinstance(value, bool):
        raise ConfigError(f"{key}: true/false only suits a flag option")
    if isinstance(value, int | float | str):
        text = repr(value) if isinstance(value, float) else str(value)
        if not text.strip():
            raise ConfigError(f"{key}: empty value")
        return text
    if isinstance(value, list) and value:
        return ",".join(_arg_text(key, v) for v in value)
    raise ConfigError(f"{key}: expected a number, a string or a list of them, got "
                      f"{type(value).__name__} {value!r}")


def _argv_for(key: str, value: Any, action: argparse.Action) -> list[str]:
    opt = next(o for o in action.option_strings if o.startswith("--"))
    if action.nargs == 0:  # a flag
        if not isinstance(value, bool):
            raise ConfigError(f"{key}: {opt} is a flag, give true or false")
        return [opt] if value else []
    return [opt, _arg_text(key, value)]


class _ParseFailure(Exception):
    pass


class _QuietParser(argparse.ArgumentParser):
    def error(self, message: str) -> None:
        raise _ParseFailure(message)


def _check_arg(parser: argparse.ArgumentParser, key: str, argv: list[str]) -> None:
    """Parse ``--out x`` plus one option with evaluate's parser; ConfigError naming ``key``."""
    original = parser.error
    parser.error = _QuietParser.error.__get__(parser)  # type: ignore[method-assign]
    try:
        with contextlib.redirect_stderr(io.StringIO()):
            parser.parse_args(["--out", "x", *argv])
    except _ParseFailure as exc:
        raise ConfigError(f"{key}: {exc}") from None
    except SystemExit:
        raise ConfigError(f"{key}: refused by evaluate") from None
    finally:
        parser.error = original  # type: ignore[method-assign]


def _shown(value: Any) -> str:
    """A cell's value as the suite gives it (``planner=nosuch:make``, not its folder's slug)."""
    return _arg_text("", value) if not isinstance(value, bool) else str(value).lower()


def _slug(value: Any) -> str:
    text = _arg_text("", value) if not isinstance(value, bool) else str(value).lower()
    return re.sub(r"[^A-Za-z0-9.,+-]+", "-", text).strip("-") or "x"


def _dataset(i: int, entry: Any) -> DatasetEntry:
    where = f"datasets[{i}]"
    if not isinstance(entry, dict):
        raise ConfigError(f"{where}: expected a table ([[datasets]])")
    for key, value in entry.items():
        if key not in DATASET_KEYS:
            raise ConfigError(f"{where}.{key}: unknown key; known: {', '.join(DATASET_KEYS)}")
        want = DATASET_KEYS[key]
        if not isinstance(value, want) or isinstance(value, bool):
            raise ConfigError(f"{where}.{key}: expected {want.__name__}, got {value!r}")
    for key in DATASET_REQUIRED:
        if key not in entry:
            raise ConfigError(f"{where}.{key}: missing (required: {', '.join(DATASET_REQUIRED)})")
    if not entry["out"].strip():
        raise ConfigError(f"{where}.out: empty path")
    rel = PurePosixPath(entry["out"].replace("\\", "/"))
    if rel.is_absolute() or ".." in rel.parts or not rel.parts:  # under the sweep's --out only
        raise ConfigError(f"{where}.out: {entry['out']!r} must be a file path inside the "
                          "sweep's --out (relative, without '..')")
    if rel.parts[0] in (INDEX_NAME, CELLS_DIR):
        raise ConfigError(f"{where}.out: {entry['out']!r} is the sweep's own "
                          f"{rel.parts[0]}")
    entry = {**entry, "out": str(rel)}  # one spelling per file ("./a.h5" is "a.h5")
    for key in ("agents", "experiments", "chunk_size"):
        if key in entry and entry[key] < 1:
            raise ConfigError(f"{where}.{key}: must be positive, got {entry[key]}")
    if entry.get("seed", 0) < 0:
        raise ConfigError(f"{where}.seed: must be non-negative, got {entry['seed']}")
    from scn_mujoco.arenas import ARENAS

    if entry["arena"] not in ARENAS:
        raise ConfigError(f"{where}.arena: unknown arena {entry['arena']!r}; choose one of: "
                          f"{', '.join(ARENAS)}")
    if "robot" in entry:  # the contract and the fit, before --dry-run says the suite is fine
        from scn_mujoco.arenas import make_arena
        from scn_mujoco.batch import check_batch_robot
        from scn_mujoco.errors import RobotContractError
        from scn_mujoco.robots import check_fits, load_robot
        from scn_mujoco.scenarios import MIN_SEPARATION

        try:
            robot = load_robot(entry["robot"])
            check_fits(robot, make_arena(entry["arena"]), MIN_SEPARATION)
            check_batch_robot(robot)
        except (RobotContractError, ConfigError) as exc:
            raise ConfigError(f"{where}.robot: {exc}") from None
    return DatasetEntry(**entry)


def parse_suite(path: str | Path) -> Suite:
    """Read and validate a suite file (nothing runs).

    Raises:
        ConfigError: unreadable file, TOML syntax, or the first bad key, named.
    """
    path = Path(path)
    if path.exists() and not path.is_file():
        raise ConfigError(f"suite file {path} is not a regular file (a folder, device or pipe)")
    if path.is_file() and path.stat().st_size > MAX_SUITE_BYTES:
        raise ConfigError(f"suite file {path} is {path.stat().st_size:,} bytes; a suite is a"
                          f" short TOML file (at most {MAX_SUITE_BYTES:,} bytes)")
    try:
        raw = tomllib.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise ConfigError(f"suite file {path} does not exist") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise ConfigError(f"cannot read suite file {path}: {exc}") from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{path}: not valid TOML: {exc}") from None
    except RecursionError:  # arrays or inline tables nested thousands deep
        raise ConfigError(f"{path}: not a suite (nested too deeply)") from None
    try:
        return _build_suite(path, raw)
    except ConfigError as exc:
        raise ConfigError(f"{path}: {exc}") from None


def _build_suite(path: Path, raw: dict[str, Any]) -> Suite:
    for key in raw:
        if key not in TABLES:
            raise ConfigError(f"{key}: unknown table or key; a suite has: {', '.join(TABLES)}")
    for key in ("sweep", "study", "grid"):
        if key in raw and not isinstance(raw[key], dict):
            raise ConfigError(f"{key}: expected a table ([{key}])")
    meta = raw.get("sweep", {})
    for key, value in meta.items():
        if key not in SWEEP_KEYS:
            raise ConfigError(f"sweep.{key}: unknown key; known: {', '.join(SWEEP_KEYS)}")
        if not isinstance(value, str):
            raise ConfigError(f"sweep.{key}: expected a string, got {value!r}")
    study, grid = dict(raw.get("study", {})), dict(raw.get("grid", {}))
    datasets = raw.get("datasets", [])
    if not isinstance(datasets, list):
        raise ConfigError("datasets: expected an array of tables ([[datasets]])")
    entries = tuple(_dataset(i, d) for i, d in enumerate(datasets))
    outs = [e.out for e in entries]
    if len(set(outs)) != len(outs):
        raise ConfigError("datasets: two entries write the same out path")
    if not study and not grid and not entries:
        raise ConfigError("grid: the suite declares no cells and no datasets")

    parser = _evaluate_parser()
    options = _options(parser)
    known = sorted(k for k in options if k not in RESERVED)
    for table, values in (("study", study), ("grid", grid)):
        for key, value in values.items():
            where = f"{table}.{key}"
            if key in RESERVED:
                raise ConfigError(f"{where}: set by the sweep command itself, not by the suite")
            if key not in options:
                raise ConfigError(f"{where}: evaluate has no --{key.replace('_', '-')} option in"
                                  f" this build; known: {', '.join(known)}")
            if table == "grid":
                vals = value if isinstance(value, list) else [value]
                if not vals:
                    raise ConfigError(f"{where}: empty list (a grid key needs one value or more)")
                if len({json.dumps(v, sort_keys=True) for v in vals}) != len(vals):
                    raise ConfigError(f"{where}: a value is listed twice")
                grid[key] = tuple(vals)
                for v in vals:
                    _check_arg(parser, where, _argv_for(where, v, options[key]))
            else:
                _check_arg(parser, where, _argv_for(where, value, options[key]))
    both = sorted(set(study) & set(grid))
    if both:
        raise ConfigError(f"grid.{both[0]}: also set in [study]; set it in one place")

    count = math.prod(len(v) for v in grid.values())
    if count > MAX_CELLS:
        raise ConfigError(f"grid: {' x '.join(str(len(v)) for v in grid.values())} = {count:,}"
                          f" cells, more than {MAX_CELLS:,}; split the suite")
    cells = _cells(study, grid, options) if (study or grid) else ()
    _check_cells(cells, parser)
    canon = json.dumps({"study": study, "grid": {k: list(v) for k, v in grid.items()},
                        "datasets": [dataclasses.asdict(e) for e in entries]}, sort_keys=True)
    return Suite(path=path, name=meta.get("name", path.stem),
                 description=meta.get("description", ""), study=study, grid=grid,
                 datasets=entries, cells=cells,
                 digest=hashlib.sha256(canon.encode()).hexdigest())


def _cells(study: Mapping[str, Any], grid: Mapping[str, tuple[Any, ...]],
           options: Mapping[str, argparse.Action]) -> tuple[Cell, ...]:
    swept = [k for k, v in grid.items() if len(v) > 1]
    cells = []
    for index, combo in enumerate(itertools.product(*grid.values())):
        values = {**study, **dict(zip(grid, combo, strict=True))}
        argv: list[str] = []
        for key, value in values.items():
            argv += _argv_for(key, value, options[key])
        name = "_".join(f"{k}-{_slug(values[k])}" for k in swept) or "cell"
        cells.append(Cell(index=index, name=f"{index:03d}_{name}", values=values,
                          argv=tuple(argv)))
    return tuple(cells)


def _check_cells(cells: Sequence[Cell], parser: argparse.ArgumentParser) -> None:
    """Validate every cell's study configuration with evaluate's own check (when it has one)."""
    from scn_mujoco.study.options import config_from_args

    for cell in cells:
        try:
            config_from_args(cell_args(cell, Path("x"), parser=parser))
        except ScnError as exc:  # (a robot file that is not there, say)
            keys = ", ".join(f"{k}={_shown(v)}" for k, v in cell.values.items())
            raise prefixed(exc, f"cell {cell.name} ({keys})") from None


def cell_args(cell: Cell, out: Path, extra: Sequence[str] = (), *,
              parser: argparse.ArgumentParser | None = None) -> argparse.Namespace:
    """The parsed ``evaluate`` arguments of a cell writing into ``out`` (``parser``: evaluate's,
    built once by a caller that parses many cells; building it takes ~70 ms)."""
    parser = parser if parser is not None else _evaluate_parser()
    return parser.parse_args([*cell.argv, "--out", str(out), *extra])


def estimate(suite: Suite, workers: int) -> dict[str, Any]:
    """Episodes, experiments and estimated time of a suite (the ``--dry-run`` numbers).

    Returns:
        ``{"episodes", "agent_episodes", "experiments", "core_seconds", "hours"}`` with hours
        the wall time on ``workers`` cores under the module's cost model.
    """
    episodes = agent_episodes = scenarios_reported = 0
    parser = _evaluate_parser()
    for cell in suite.cells:
        args = cell_args(cell, Path("x"), parser=parser)
        from scn_mujoco.study.config import parse_agents

        agents = parse_agents(str(getattr(args, "agents", "3,4")))
        scenarios = int(getattr(args, "scenarios", 50))
        names = [p for p in str(getattr(args, "planner", "scn") or "scn").split(",") if p]
        lambdas = len(str(getattr(args, "lambdas", None) or "0").split(","))
        # one 1Pv(n-1)SF per planner, the SCN planner once per lambda
        planners = len(names) - ("scn" in names) + ("scn" in names) * lambdas
        rules = len(str(getattr(args, "arrived", "leave") or "leave").split(","))
        per_scenario = 2 + planners  # nSF, (n-1)SF, the planners' runs
        for n in agents:
            episodes += rules * scenarios * per_scenario
            agent_episodes += rules * scenarios * (n + (n - 1) + planners * n)
        scenarios_reported += rules * scenarios * len(agents)
    experiments = sum(d.experiments for d in suite.datasets)
    agent_experiments = sum(d.experiments * d.agents for d in suite.datasets)
    core = (agent_episodes * SECONDS_PER_AGENT_EPISODE
            + agent_experiments * SECONDS_PER_AGENT_EXPERIMENT)
    serial = len(suite.cells) * SECONDS_PER_REPORT + scenarios_reported * \
        SECONDS_PER_REPORTED_SCENARIO
    wall = core / max(workers, 1) + serial
    return {"cells": len(suite.cells), "episodes": episodes, "agent_episodes": agent_episodes,
            "experiments": experiments, "core_seconds": core + serial,
            "hours": wall / 3600.0}


def headline(report: Mapping[str, Any]) -> dict[str, Any]:
    """The figures ``sweep.json`` keeps of a cell's report: per ``{arrival}/{n}`` and
    experiment the arrivals, mean TTD [s] and success rate; per planner the claims' verdicts."""
    out: dict[str, Any] = {}
    for arrival, by_n in (report.get("cells") or {}).items():
        for n, block in by_n.items():
            exps = {}
            for name, e in (block.get("experiments") or {}).items():
                exps[name] = {k: e[k] for k in ("arrived", "not_arrived", "ttd_mean",
                                                 "ttd_median") if k in e}
            claims = {label: {k: c.get("verdict") for k, c in per.items()
                              if isinstance(c, Mapping)}
                      for label, per in (block.get("claims") or {}).items()}
            out[f"{arrival}/{n}"] = {"experiments": exps, "claims": claims}
    return out


def _write_json(path: Path, data: Any) -> None:
    from scn_mujoco.study.config import write_json_atomic

    write_json_atomic(path, data)


def _load_index(out: Path, suite: Suite) -> dict[str, Any]:
    index_path = out / INDEX_NAME
    fresh = {"format": SWEEP_FORMAT, "format_version": SWEEP_FORMAT_VERSION,
             "suite": suite.name, "suite_file": str(suite.path), "suite_sha256": suite.digest,
             "grid": {k: list(v) for k, v in suite.grid.items()}, "study": dict(suite.study),
             "datasets": {}, "cells": {}}
    if not index_path.exists():
        if out.exists() and any(out.iterdir()):
            raise ConfigError(f"{out} is not empty and holds no {INDEX_NAME}; choose another "
                              "--out")
        return fresh
    try:
        index = read_json(index_path)
        same = (index["format"] == SWEEP_FORMAT and index["suite_sha256"] == suite.digest)
        if not (isinstance(index.get("cells"), dict) and isinstance(index.get("datasets"), dict)
                and all(isinstance(r, dict) for r in index["cells"].values())):
            raise TypeError("not a sweep index")
    except (OSError, ValueError, KeyError, TypeError):
        raise ConfigError(f"{index_path} is unreadable; delete {out} or choose another --out"
                          ) from None
    if not same:
        raise ConfigError(f"{out} holds another suite ({index.get('suite')!r}, other settings);"
                          " choose another --out")
    return index


def check_datasets(suite: Suite, out: str | Path, workers: int | None = None) -> None:
    """Every check of the suite's datasets that needs no simulation (the free disk for those
    still to be made, each and all together per filesystem, and the memory of the chunks in
    flight), before anything is written.

    Raises:
        ConfigError: naming the dataset and the bound it exceeds.
    """
    import os

    from scn_mujoco.training.generate import (
        CHUNK_SIZE,
        FILE_OVERHEAD,
        DatasetSpec,
        check_generation,
        file_bytes,
        partial_path,
    )
    from scn_mujoco.validation import existing_ancestor, free_disk_bytes, human_bytes

    need: dict[int, tuple[int, Path]] = {}  # filesystem -> (bytes still to write, a folder on it)
    for i, entry in enumerate(suite.datasets):
        target = Path(out) / entry.out
        spec = DatasetSpec(entry.arena, entry.agents, entry.experiments, entry.seed, entry.robot)
        try:
            check_generation(target, spec, workers or os.cpu_count() or 1,
                             entry.chunk_size or CHUNK_SIZE, None)
        except ConfigError as exc:
            raise ConfigError(f"{suite.path}: datasets[{i}] ({entry.out}): {exc}") from None
        if not target.exists() and not partial_path(target).exists():
            folder = existing_ancestor(target)
            dev = os.stat(folder).st_dev
            total = need.get(dev, (0, folder))[0]
            need[dev] = (total + file_bytes(entry.agents, entry.experiments) + FILE_OVERHEAD,
                         folder)
    for total, folder in need.values():
        free = free_disk_bytes(folder)
        if total > free:
            raise ConfigError(f"{suite.path}: its datasets still to be made need"
                              f" {human_bytes(total)} together but only {human_bytes(free)}"
                              f" are free on {folder}")


def run_sweep(suite: Suite, out: str | Path, *, backend_argv: Sequence[str] = (),
              dataset_backend: Any = None, workers: int | None = None,
              progress: bool = True, say: Callable[[str], None] = print) -> dict[str, Any]:
    """Generate the suite's datasets, then run (or resume) every cell; returns the index.

    Args:
        suite: from :func:`parse_suite`.
        out: the sweep's folder (``sweep.json``, ``cells/``, the datasets).
        backend_argv: back-end options passed to every cell's evaluate (``--backend ray``, ...).
        dataset_backend: :class:`~scn_mujoco.backend.BackendSpec` for the datasets.
        workers: worker processes of datasets and cells (None: CPU cores).
        progress: progress bars.
        say: where one line per finished cell goes.

    Raises:
        ConfigError: ``out`` holds something else. ScnError: from a dataset or a cell.
    """

    out = Path(out)
    index = _load_index(out, suite)
    from scn_mujoco.study.options import config_from_args
    from scn_mujoco.study.pipeline import study_is_current

    extra = [*backend_argv, *(["--workers", str(workers)] if workers else []),
             *([] if progress else ["--quiet"])]
    parser = _evaluate_parser()
    finished: set[str] = set()
    for cell in suite.cells:  # every finished cell is checked before anything runs or is written
        record = index["cells"].get(cell.name)
        folder = out / CELLS_DIR / cell.name
        if isinstance(record, dict) and record.get("done") and (folder / "report.json").is_file():
            try:  # (an edited plug-in or robot file is refused here, as evaluate refuses it)
                if study_is_current(config_from_args(cell_args(cell, folder, extra,
                                                               parser=parser)), folder):
                    finished.add(cell.name)
            except ScnError as exc:
                raise prefixed(exc, f"cell {cell.name}") from None
    check_datasets(suite, out, workers)
    made = _missing_folders(out / CELLS_DIR)
    out.mkdir(parents=True, exist_ok=True)
    index_path = out / INDEX_NAME
    new_index = not index_path.exists()
    if new_index:  # an existing index changes only when a dataset or cell lands
        _write_json(index_path, index)
    try:
        return _run_landing(suite, out, index, index_path, finished, extra, parser,
                            dataset_backend, workers, progress, say)
    except BaseException:
        if new_index and not index["datasets"] and not index["cells"]:
            # Nothing landed: a new sweep that fails leaves nothing behind (its cells' own
            # studies removed themselves), as a new study does; a dataset's .partial keeps the
            # index, which a rerun resumes through.
            with contextlib.suppress(OSError):
                (out / CELLS_DIR).rmdir()
            with contextlib.suppress(OSError):
                if [p.name for p in out.iterdir()] == [INDEX_NAME]:
                    index_path.unlink()
            for folder in made:
                with contextlib.suppress(OSError):
                    folder.rmdir()  # only folders this run made, and only when empty
        raise


def _missing_folders(folder: Path) -> list[Path]:
    """``folder`` and those of its parents that do not exist yet, deepest first."""
    missing = []
    for f in (folder, *folder.parents):
        if f.exists():
            break
        missing.append(f)
    return missing


def _run_landing(suite: Suite, out: Path, index: dict[str, Any], index_path: Path,
                 finished: set[str], extra: list[str], parser: argparse.ArgumentParser,
                 dataset_backend: Any, workers: int | None, progress: bool,
                 say: Callable[[str], None]) -> dict[str, Any]:
    """:func:`run_sweep` once every check passed: the datasets, then the cells to run."""
    from scn_mujoco.training.generate import DatasetSpec, generate_dataset

    for entry in suite.datasets:
        target = out / entry.out
        spec = DatasetSpec(entry.arena, entry.agents, entry.experiments, entry.seed, entry.robot)
        kw = {"chunk_size": entry.chunk_size} if entry.chunk_size else {}
        r = generate_dataset(target, spec, workers=workers, resume=True, progress=progress,
                             backend=dataset_backend, **kw)
        index["datasets"][entry.out] = {"path": str(target), "complete": r.complete,
                                        "experiments": entry.experiments}
        _write_json(index_path, index)
        say(f"dataset {entry.out}: complete")
    for cell in suite.cells:
        if cell.name in finished:
            continue
        folder = out / CELLS_DIR / cell.name
        args = cell_args(cell, folder, extra, parser=parser)
        t0 = time.perf_counter()
        try:
            with contextlib.redirect_stdout(io.StringIO()):  # evaluate's own summary lines
                args.func(args)
        except Exception as exc:  # (a plug-in's own error keeps its type: "error in your code")
            in_context(exc, f"cell {cell.name}")
            raise
        report = read_json(folder / "report.json")
        index["cells"][cell.name] = {
            "index": cell.index, "folder": str(folder.relative_to(out)), "values": cell.values,
            "done": True, "wall_time_s": round(time.perf_counter() - t0, 3),
            "headline": headline(report),
        }
        _write_json(index_path, index)
        say(f"cell {cell.index + 1}/{len(suite.cells)} {cell.name}: done")
    return index


def format_dry_run(suite: Suite, workers: int) -> str:
    """The ``--dry-run`` text: datasets, cells (their evaluate arguments) and the estimate."""
    lines = [f"suite {suite.name} ({suite.path}): {len(suite.datasets)} datasets, "
             f"{len(suite.cells)} cells"]
    for d in suite.datasets:
        lines.append(f"  dataset {d.out}: {d.arena} n={d.agents} {d.experiments} experiments "
                     f"seed {d.seed}")
    for cell in suite.cells:
        lines.append(f"  cell {cell.name}: evaluate {' '.join(cell.argv)}")
    est = estimate(suite, workers)
    hours = est["hours"]
    when = f"{hours * 60:.0f} min" if hours < 1 else f"{hours:.1f} h"
    lines.append(
        f"estimated cost: {est['episodes']:,} study episodes, {est['experiments']:,} dataset "
        f"experiments, {est['core_seconds'] / 3600:.2f} core-hours, about {when} on "
        f"{workers} workers (cost model of scn_mujoco/sweep.py, measured on the 2-core "
        "development machine)")
    return "\n".join(lines)


"""Dataset generation: social-force experiments run in chunks, labelled, stored in HDF5.

Reproducibility: experiment e's scenario is ``scenario_from_seed(arena, n, experiment_seed(seed,
e))``, a function of (dataset seed, e) alone, and every episode of a batch evolves independently
of the others, so a dataset is determined by (arena, n, N_exp, seed, robot) whatever the number
of workers or the chunk size.

Files and resuming. Generation writes ``PATH.partial`` (made as ``PATH.partial.tmp`` and renamed
once all its datasets exist) and renames it to ``PATH`` when every experiment is done, so ``PATH``
only ever names a complete dataset. All datasets of the partial file are allocated at creation
(HDF5 early allocation, no compression), so writing a chunk only overwrites raw bytes at fixed
places and never touches the file's metadata: a crash mid-write can only affect the chunk in
flight. Only the main process writes; for each chunk (in experiment order) it writes the data,
flushes, then sets ``done`` for the chunk's experiments and flushes again. ``resume=True``
reopens the partial file (refusing one made for another arena, n, N_exp, seed, robot or
generator settings) and regenerates exactly the chunks not marked done (the file's own chunk
size is kept); with no partial file it starts one; on a complete ``PATH`` that matches it does
nothing. Without ``resume`` an existing ``PATH`` or ``PATH.partial`` is
refused with DatasetError and left untouched.
"""

from __future__ import annotations

import contextlib
import dataclasses
import datetime
import json
import os
import platform
import time
from collections.abc import Callable, Iterable, Iterator
from functools import lru_cache
from importlib import metadata
from pathlib import Path
from typing import Any

import h5py
import numpy as np
from tqdm import tqdm

from scn_mujoco.arenas import ARENAS, Arena, make_arena
from scn_mujoco.backend import BackendSpec, make_backend, process_map
from scn_mujoco.batch import check_batch_robot, check_explore, run_social_force_batch
from scn_mujoco.constants import DT, GOAL_RADIUS, PHYSICS_TIMESTEP, T_F, T_H, T_P, TIME_LIMIT, K
from scn_mujoco.controllers.social_force import SocialForceParams
from scn_mujoco.errors import ConfigError, DatasetError
from scn_mujoco.locking import output_lock
from scn_mujoco.robots import RobotSpec, check_fits, load_robot
from scn_mujoco.scenarios import MIN_SEPARATION, Variation, scenario_from_seed
from scn_mujoco.validation import (
    check_count,
    check_free_disk,
    check_memory,
    check_output_file,
    check_seed,
)

from .dataset import (
    FORMAT,
    FORMAT_VERSION,
    T_MAX,
    TEST_FRACTION,
    check_file,
    dataset_name,
    layout,
    probe_file,
    split_labels,
)
from .examples import STATUS_VALID, label_experiments

#: Experiments per chunk (one batch of ``run_social_force_batch``, one unit of resuming).
CHUNK_SIZE = 256
SF_FIELDS = [f.name for f in dataclasses.fields(SocialForceParams)]
WINDOW_RULE = (
    "T from T_p - 1 to length - T_h; context T-T_p+1..T, action T+1..T+T_f, label T..T+T_h"
)

#: Attributes that must agree for ``resume`` to continue a partial file.
IDENTITY_ATTRS = (
    "format_version", "arena", "arena_sizes", "n_agents", "n_experiments", "seed", "robot",
    "dt", "physics_timestep", "time_limit", "goal_radius", "t_max", "T_p", "T_f", "T_h", "K",
    "variation", "base_sf_params", "test_fraction", "explore",
)
#: Values of identity attributes that files made before the attribute existed hold implicitly.
IDENTITY_DEFAULTS = {"explore": 0.0}


@dataclasses.dataclass(frozen=True)
class DatasetSpec:
    """What determines a dataset: arena name, agent count n, N_exp, seed, robot name or path,
    and ``explore``, the probability per control step and agent that an agent executes one of
    the planner's candidate actions instead of its social force (:mod:`scn_mujoco.batch`;
    0, the default, is the paper's all-social-force data)."""

    arena: str
    n_agents: int
    n_experiments: int
    seed: int
    robot: str = "disc"
    explore: float = 0.0

    def validate(self) -> None:
        """Raise ConfigError on an unknown arena, n < 2, N_exp < 1 or a seed outside [0, 2**63)."""
        if self.arena not in ARENAS:
            raise ConfigError(f"unknown arena {self.arena!r}; choose one of: {', '.join(ARENAS)}")
        if self.n_agents < 2:
            raise ConfigError(f"a dataset needs at least 2 agents, got {self.n_agents}")
        if self.n_experiments < 1:
            raise ConfigError(f"the number of experiments must be positive, got "
                              f"{self.n_experiments}")
        check_seed(self.seed, "the dataset seed")
        check_explore(self.explore)

    @property
    def name(self) -> str:
        return dataset_name(self.arena, self.n_agents)


@dataclasses.dataclass(frozen=True)
class SimulatedChunk:
    """One simulated chunk, experiments [start, stop) (C of them), in the file's layout."""

    start: int
    stop: int
    positions: np.ndarray  #: (T_MAX, 2, n, C) float64 [m]
    starts: np.ndarray  #: (C, n, 2)
    goals: np.ndarray  #: (C, n, 2)
    experiment_seed: np.ndarray  #: (C,) int64
    sf_params: np.ndarray  #: (C, n, P)
    arrival_steps: np.ndarray  #: (C, n) int32
    lengths: np.ndarray  #: (C,) int32
    robot_contact_steps: np.ndarray  #: (C,) int32
    #: (C, n, T_MAX) bool, exploration started at control step k (explore > 0), else None
    explore_start: np.ndarray | None


@dataclasses.dataclass(frozen=True)
class ChunkResult(SimulatedChunk):
    """A simulated chunk with its labels."""

    label_tokens: np.ndarray  #: (C, n, T_MAX, K) int8
    label_status: np.ndarray  #: (C, n, T_MAX) int8

    @property
    def n_examples(self) -> int:
        return int(np.count_nonzero(self.label_status == STATUS_VALID))


@dataclasses.dataclass(frozen=True)
class GenerationResult:
    """Outcome of :func:`generate_dataset`: where, complete or not, what this call did."""

    path: Path
    complete: bool
    experiments_written: int
    examples_written: int
    seconds: float

    @property
    def experiments_per_s(self) -> float:
        return self.experiments_written / max(self.seconds, 1e-9)


def experiment_seed(seed: int, e: int) -> int:
    """Scenario seed of experiment e of a dataset seeded ``seed`` (63-bit, from SeedSequence)."""
    return int(np.random.SeedSequence([seed, e]).generate_state(1, np.uint64)[0] >> np.uint64(1))


#: Most worker processes one generation starts.
MAX_WORKERS = 256
#: Bytes one experiment occupies in a chunk's buffers, relative to its size in the file
#: (simulated positions, their transposed copy, labels, the batch loop's own state).
_CHUNK_MEMORY_FACTOR = 4


#: HDF5's own structures beside the data (superblock, object headers, attributes): ~45 KB
#: measured on files of 4 and 40 experiments; the disk check adds this margin.
FILE_OVERHEAD = 1 << 20


def file_bytes(n_agents: int, n_experiments: int, explore: bool = False) -> int:
    """Bytes of the preallocated datasets of a file of ``n_experiments`` of ``n_agents``."""
    return sum(int(np.prod(shape, dtype=np.float64)) * np.dtype(dtype).itemsize
               for shape, dtype in layout(n_agents, n_experiments, len(SF_FIELDS), K,
                                          explore).values())


def check_generation(path: Path, spec: DatasetSpec, workers: int, chunk_size: int,
                     max_chunks: int | None) -> None:
    """Every check of a generation that needs no simulation; raises ConfigError naming the option.

    Bounds from the machine: the preallocated file must fit the free disk (checked only when
    the file is still to be created), the chunks in flight (``min(workers, chunks)`` of
    ``min(chunk_size, N_exp)`` experiments) must fit the available memory.
    """
    spec.validate()
    check_count(workers, "--workers", high=MAX_WORKERS)
    check_count(chunk_size, "--chunk-size")
    if max_chunks is not None:
        check_count(max_chunks, "--max-chunks")
    check_output_file(path, "--out")
    arena = make_arena(spec.arena)
    scenario_from_seed(arena, spec.n_agents, experiment_seed(spec.seed, 0))  # fits the arena?
    check_fits(_robot(spec.robot), arena, MIN_SEPARATION)
    check_batch_robot(_robot(spec.robot), "--robot")
    _check_chunk_memory(spec, workers, min(chunk_size, spec.n_experiments),
                        "--workers, --chunk-size")
    if not path.exists() and not partial_path(path).exists():
        check_free_disk(path, file_bytes(spec.n_agents, spec.n_experiments, spec.explore > 0)
                        + FILE_OVERHEAD,
                        f"the dataset of {spec.n_experiments} experiments of {spec.n_agents}"
                        " agents (preallocated)")


def _check_chunk_memory(spec: DatasetSpec, workers: int, c: int, why: str) -> None:
    """ConfigError unless the chunks of ``c`` experiments in flight fit the available memory
    (``min(workers, chunks)`` of them, plus the main process's copy); ``why`` names what set
    their size."""
    in_flight = min(workers, -(-spec.n_experiments // c)) + 1
    check_memory(_CHUNK_MEMORY_FACTOR * file_bytes(spec.n_agents, c, spec.explore > 0)
                 * in_flight, f"{in_flight - 1} chunk(s) of {c} experiments in flight ({why})")


def partial_path(path: Path) -> Path:
    """Where an unfinished generation of ``path`` lives: ``PATH.partial``."""
    return path.with_name(path.name + ".partial")


@lru_cache(maxsize=4)
def _robot(name: str) -> RobotSpec:
    return load_robot(name)


def run_chunk(spec: DatasetSpec, start: int, stop: int) -> SimulatedChunk:
    """Run experiments [start, stop) of ``spec`` (a worker's job; pure function).

    The episodes run on this process's :class:`~scn_mujoco.batch.BatchRunner` (world compiled
    and ``MjData`` allocated once per worker), straight into the file's position layout.
    """
    arena = make_arena(spec.arena)
    n = spec.n_agents
    seeds = np.array([experiment_seed(spec.seed, e) for e in range(start, stop)], dtype=np.int64)
    scenarios = [scenario_from_seed(arena, n, int(s)) for s in seeds]
    results = run_social_force_batch(scenarios, _robot(spec.robot), max_steps=T_MAX - 1,
                                     explore=spec.explore)
    c = stop - start
    pos = np.empty((T_MAX, 2, n, c))  # the file's layout
    lengths = np.empty(c, dtype=np.int32)
    explore_start = np.zeros((c, n, T_MAX), dtype=bool) if spec.explore > 0 else None
    for j, r in enumerate(results):
        steps = r.n_steps
        lengths[j] = steps
        pos[: steps + 1, :, :, j] = r.positions.transpose(0, 2, 1)
        pos[steps + 1 :, :, :, j] = r.positions[-1].T  # hold every agent's last position
        if explore_start is not None:
            explore_start[j, :, :steps] = r.explore_starts.T
    params = np.array([[[getattr(p, k) for k in SF_FIELDS] for p in s.sf_params]
                       for s in scenarios], dtype=np.float64)
    return SimulatedChunk(
        start=start,
        stop=stop,
        positions=pos,
        starts=np.stack([s.starts for s in scenarios]),
        goals=np.stack([s.goals for s in scenarios]),
        experiment_seed=seeds,
        sf_params=params,
        arrival_steps=np.stack([r.arrival_steps for r in results]).astype(np.int32),
        lengths=lengths,
        robot_contact_steps=np.array([r.robot_contact_steps for r in results], dtype=np.int32),
        explore_start=explore_start,
    )


def label_chunk(sim: SimulatedChunk) -> ChunkResult:
    """Label every window of a simulated chunk (done where the file is written: the labelling
    kernel is fast, and keeping its compiler out of the workers keeps them small)."""
    pos = sim.positions.transpose(3, 0, 2, 1)  # (C, T_MAX, n, 2) view
    tokens, status = label_experiments(pos, sim.starts, sim.goals, sim.lengths, T_p=T_P,
                                       T_h=T_H, K=K)
    fields = {f.name: getattr(sim, f.name) for f in dataclasses.fields(SimulatedChunk)}
    return ChunkResult(**fields, label_tokens=tokens, label_status=status)


def simulate_chunk(spec: DatasetSpec, start: int, stop: int) -> ChunkResult:
    """Run and label experiments [start, stop) of ``spec`` (pure function)."""
    return label_chunk(run_chunk(spec, start, stop))


def _run_task(task: tuple[DatasetSpec, int, int]) -> SimulatedChunk:
    return run_chunk(*task)


def _identity_attrs(spec: DatasetSpec, arena: Arena) -> dict[str, Any]:
    sizes = {f.name: getattr(arena, f.name) for f in dataclasses.fields(arena) if f.init}
    return {
        "format_version": FORMAT_VERSION,
        "arena": spec.arena,
        "arena_sizes": json.dumps(sizes, sort_keys=True),
        "n_agents": spec.n_agents,
        "n_experiments": spec.n_experiments,
        "seed": spec.seed,
        "robot": spec.robot,
        "robot_sha256": _robot(spec.robot).digest,
        "dt": DT,
        "physics_timestep": PHYSICS_TIMESTEP,
        "time_limit": TIME_LIMIT,
        "goal_radius": GOAL_RADIUS,
        "t_max": T_MAX,
        "T_p": T_P,
        "T_f": T_F,
        "T_h": T_H,
        "K": K,
        "variation": json.dumps(dataclasses.asdict(Variation()), sort_keys=True),
        "base_sf_params": json.dumps(dataclasses.asdict(SocialForceParams()), sort_keys=True),
        "test_fraction": TEST_FRACTION,
        "explore": float(spec.explore),
    }


def _creation_attrs() -> dict[str, str]:
    versions = {"python": platform.python_version()}
    for pkg in ("scn-mujoco", "mujoco", "numpy", "h5py"):
        try:
            versions[pkg] = metadata.version(pkg)
        except metadata.PackageNotFoundError:
            versions[pkg] = "unknown"
    now = datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds")
    return {"created_utc": now, "created_with": json.dumps(versions, sort_keys=True),
            "host": platform.node()}


def _create_partial(partial: Path, spec: DatasetSpec, arena: Arena, chunk_size: int) -> None:
    """Create the preallocated partial file (via a temporary name, renamed when complete)."""
    tmp = partial.with_name(partial.name + ".tmp")
    c = min(chunk_size, spec.n_experiments)
    robot = _robot(spec.robot)
    try:
        _fill_partial(tmp, spec, arena, c, robot)
    except BaseException:
        tmp.unlink(missing_ok=True)  # a full disk or an interrupt leaves no half-made file
        raise
    os.replace(tmp, partial)


def _fill_partial(tmp: Path, spec: DatasetSpec, arena: Arena, c: int, robot: RobotSpec) -> None:
    """Write the attributes and the preallocated datasets of a new partial file at ``tmp``."""
    n, n_exp = spec.n_agents, spec.n_experiments
    with h5py.File(tmp, "w") as f:
        f.attrs.update(_identity_attrs(spec, arena))
        f.attrs.update(_creation_attrs())
        f.attrs.update({
            "format": FORMAT, "name": spec.name, "chunk_size": c, "robot_name": robot.name,
            "robot_path": str(robot.path), "window_rule": WINDOW_RULE,
            "label_status_codes": "0 no window, 1 labelled, 2 dropped (no well-defined braid)",
            "split_codes": "0 train, 1 test",
        })
        for key, (shape, dtype) in layout(n, n_exp, len(SF_FIELDS), K, spec.explore > 0).items():
            axis = len(shape) - 1 if key == "positions" else 0  # the experiment axis
            chunks = tuple(c if a == axis else s for a, s in enumerate(shape))
            dcpl = h5py.h5p.create(h5py.h5p.DATASET_CREATE)
            dcpl.set_alloc_time(h5py.h5d.ALLOC_TIME_EARLY)
            f.create_dataset(key, shape=shape, dtype=dtype, chunks=chunks, dcpl=dcpl)
        f["split"][...] = split_labels(spec.seed, n_exp)
        f["sf_params"].attrs["fields"] = json.dumps(SF_FIELDS)


def _check_identity(path: Path, f: h5py.File, spec: DatasetSpec, arena: Arena) -> None:
    want = _identity_attrs(spec, arena)
    diff = []
    keys = IDENTITY_ATTRS
    made_with = f.attrs.get("robot_sha256")  # absent in files made before it was recorded
    if made_with is not None:  # the robot is its contents: compare those, not how it was named
        made_with = made_with.decode() if isinstance(made_with, bytes) else str(made_with)
        keys = tuple(k for k in keys if k != "robot")
        if made_with != want["robot_sha256"]:
            was = f.attrs.get("robot")
            was = was.decode() if isinstance(was, bytes) else str(was)
            same = was == str(spec.robot) or Path(was).resolve() == Path(str(spec.robot)).resolve()
            hint = ": the file was edited since" if same else f": pass --robot {was}"
            diff.append(f"robot {spec.robot!r} differs from the one the file was made with "
                        f"({was!r}, sha256 {made_with[:12]}, now "
                        f"{want['robot_sha256'][:12]}{hint})")
    for key in keys:
        have = f.attrs.get(key, IDENTITY_DEFAULTS.get(key))
        have = have.decode() if isinstance(have, bytes) else have
        have = have.item() if isinstance(have, np.generic) else have
        if have is None or have != want[key]:
            diff.append(f"{key} {have!r} (asked: {want[key]!r})")
    if diff:
        raise DatasetError(f"{path} was made with other settings, refusing to resume it: "
                           + "; ".join(diff[:4]))


def _check_written(path: Path, f: h5py.File, spec: DatasetSpec) -> None:
    """Every experiment flagged done must hold what generation writes: its own scenario seed
    and at least one recorded step (a ``done`` flag set over unwritten zeros is refused)."""
    done = np.flatnonzero(f["done"][()])
    if not len(done):
        return
    seeds = f["experiment_seed"][()][done]
    lengths = f["lengths"][()][done]
    for e, have, length in zip(done.tolist(), seeds.tolist(), lengths.tolist(), strict=True):
        if have != experiment_seed(spec.seed, e) or length < 1:
            raise DatasetError(f"{path}: experiment {e} is flagged done but does not hold its"
                               " data (its seed or length is wrong), so the file is corrupt;"
                               " delete it to start again")


def _open_existing(path: Path, mode: str, *, probe: bool = True) -> h5py.File:
    """Open an existing output; ``probe``: read its metadata in a child first (and refuse a
    file that is not HDF5, which mode "r+" would otherwise take, empty, as a new one)."""
    if probe:
        probe_file(path, what="if no other generation is using it, delete it or choose another"
                              " output")
    try:
        return h5py.File(path, mode)
    except OSError as exc:
        raise DatasetError(f"{path}: exists but cannot be opened as HDF5 "
                           f"({str(exc).splitlines()[0]}); if no other generation is using it, "
                           "delete it or choose another output") from None


def _write_chunk(f: h5py.File, r: ChunkResult) -> None:
    s = slice(r.start, r.stop)
    f["positions"][:, :, :, s] = r.positions
    for key in ("starts", "goals", "experiment_seed", "sf_params", "arrival_steps", "lengths",
                "robot_contact_steps", "label_tokens", "label_status"):
        f[key][s] = getattr(r, key)
    if r.explore_start is not None:
        f["explore_start"][s] = r.explore_start
    f.flush()
    f["done"][s] = True
    f.flush()


def _results(
    spec: DatasetSpec, chunks: list[tuple[int, int]], workers: int,
    backend: BackendSpec | None = None,
) -> Iterator[ChunkResult]:
    """The labelled chunks, in order (simulated by the workers, labelled here)."""
    sims = _simulated(spec, chunks, workers, backend)
    try:
        for sim in sims:
            yield label_chunk(sim)
    finally:
        sims.close()  # ends the workers when the caller stops early


def _simulated(
    spec: DatasetSpec, chunks: list[tuple[int, int]], workers: int,
    backend: BackendSpec | None = None,
) -> Iterator[SimulatedChunk]:
    tasks = [(spec, a, b) for a, b in chunks]
    if tasks and backend is not None and backend.name != "local":
        with make_backend(dataclasses.replace(backend, workers=workers)) as runner:
            yield from runner.run(_run_task, tasks, ordered=True)
        return
    procs = min(workers, len(tasks))
    if procs <= 1:
        yield from map(_run_task, tasks)
        return
    # spawn: fresh interpreters, no MuJoCo or OpenGL state inherited through fork.
    yield from process_map(_run_task, tasks, procs)


def generate_dataset(
    path: str | Path,
    spec: DatasetSpec,
    *,
    workers: int | None = None,
    resume: bool = False,
    chunk_size: int = CHUNK_SIZE,
    progress: bool = True,
    max_chunks: int | None = None,
    on_chunk: Callable[[ChunkResult], None] | None = None,
    backend: BackendSpec | None = None,
    on_start: Callable[[], None] | None = None,
) -> GenerationResult:
    """Generate (or finish) the dataset ``spec`` at ``path``.

    Args:
        path: output file; written as ``PATH.partial`` and renamed when complete.
        spec: arena, n, N_exp, seed, robot.
        workers: worker processes (default ``os.cpu_count()``); 1 runs in this process.
        resume: continue ``PATH.partial`` (or accept a matching complete ``PATH``).
        chunk_size: experiments per chunk for a new file (a resumed file keeps its own).
        progress: show a tqdm bar (experiments/s) on stderr.
        max_chunks: stop after writing this many chunks (incremental runs, tests); the partial
            file is then left for ``resume``.
        on_chunk: called with each chunk after it is written and marked done.
        on_start: called once every check has passed and the lock is held, before the first
            chunk runs (not when there is nothing to do): the CLI's notes go there, so that a
            refused command prints only its error.
        backend: ``ray`` runs the chunks as Ray tasks (:mod:`scn_mujoco.backend`; ``workers``
            sizes a private instance); None or ``local``: the process pool below.

    Raises:
        ConfigError: bad spec or options. DatasetError: output exists (without ``resume``), or
        ``resume`` meets a file made otherwise or an unreadable one. ScenarioError,
        SimulationError: from the scenarios and the physics.
    """
    path = Path(path)
    workers = (os.cpu_count() or 1) if workers is None else workers
    _robot.cache_clear()  # a robot file edited since an earlier call is read afresh
    check_generation(path, spec, workers, chunk_size, max_chunks)
    if backend is not None:
        backend.preflight()
    with output_lock(path, "--out"):
        return _generate_locked(path, spec, workers, resume, chunk_size, progress, max_chunks,
                                on_chunk, backend, on_start)


def _generate_locked(
    path: Path,
    spec: DatasetSpec,
    workers: int,
    resume: bool,
    chunk_size: int,
    progress: bool,
    max_chunks: int | None,
    on_chunk: Callable[[ChunkResult], None] | None,
    backend: BackendSpec | None,
    on_start: Callable[[], None] | None = None,
) -> GenerationResult:
    """:func:`generate_dataset` once the checks passed and the output's lock is held."""
    arena = make_arena(spec.arena)
    partial = partial_path(path)
    t0 = time.perf_counter()
    if path.exists():
        if not resume:
            raise DatasetError(f"{path} exists; refusing to overwrite it (choose another --out, "
                               "or --resume to finish an interrupted generation)")
        with _open_existing(path, "r") as f:
            check_file(path, f)  # (first: the identity check compares validated attributes)
            _check_identity(path, f, spec, arena)
            _check_written(path, f, spec)
        return GenerationResult(path, True, 0, 0, time.perf_counter() - t0)
    if partial.exists() and not resume:
        raise DatasetError(f"{partial} holds an interrupted generation of {path}; pass --resume "
                           "to finish it, or delete it to start again")
    if not partial.exists():
        path.parent.mkdir(parents=True, exist_ok=True)
        _create_partial(partial, spec, arena, chunk_size)
    written = examples = 0
    with _open_existing(partial, "r") as f:  # checked read-only: a refused file stays as it is
        check_file(partial, f, require_done=False)
        _check_identity(partial, f, spec, arena)
        _check_written(partial, f, spec)
    with _open_existing(partial, "r+", probe=False) as f:  # (probed and checked just above)
        c = int(f.attrs["chunk_size"])  # the file's, which may differ from --chunk-size
        if c > min(chunk_size, spec.n_experiments):
            _check_chunk_memory(spec, workers, c, f"the chunk size {partial} was made with")
        done = f["done"][()]
        todo = [(a, b) for a, b in chunk_ranges(spec.n_experiments, c) if not done[a:b].all()]
        if max_chunks is not None:
            todo = todo[:max_chunks]
        if todo and on_start is not None:
            on_start()
        bar = tqdm(total=sum(b - a for a, b in todo), unit="exp", desc=spec.name,
                   disable=not progress, smoothing=0.05, dynamic_ncols=True)
        with bar, contextlib.closing(_results(spec, todo, workers, backend)) as results:
            for r in results:
                _write_chunk(f, r)
                written += r.stop - r.start
                examples += r.n_examples
                bar.set_postfix(examples=examples, refresh=False)
                bar.update(r.stop - r.start)
                if on_chunk is not None:
                    on_chunk(r)
        complete = bool(f["done"][()].all())
    if complete:
        os.replace(partial, path)
    return GenerationResult(path if complete else partial, complete, written, examples,
                            time.perf_counter() - t0)


def chunk_ranges(n_experiments: int, chunk_size: int) -> Iterable[tuple[int, int]]:
    """The chunks [a, b) of a dataset of ``n_experiments`` with ``chunk_size``."""
    return ((a, min(a + chunk_size, n_experiments)) for a in range(0, n_experiments, chunk_size))

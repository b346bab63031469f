"""Simulating the study: one task per (n, scenario), parallel, resumable.

Each task simulates the three physical experiments of one scenario (``full``: all social force;
``scn``: agent 0 runs SCN; ``reduced``: agent 0 removed, all social force; see
:mod:`scn_mujoco.study.experiments`) and writes them to ``DIR/runs/n{n}/scenario_{s:03d}.npz``
atomically (temporary file, then rename), so a file that exists is complete. The playback
experiment is derived from the ``scn`` trajectories when the report is made. A rerun skips tasks
whose file exists.

Workers are fresh ``spawn`` interpreters (no MuJoCo/OpenGL state inherited through fork) with
``torch.set_num_threads(1)``; the in-process path (one worker) uses one torch thread too, so a
scenario's result does not depend on the number of workers.
"""

from __future__ import annotations

import dataclasses
import multiprocessing as mp
import os
import sys
import time
import zipfile
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
from tqdm import tqdm

from scn_mujoco.errors import ScnError
from scn_mujoco.trajectory import Trajectory, save_npz_atomic

from .experiments import SIMULATED_ROLES, scenario_seed

RESULT_FORMAT_VERSION = 1


@dataclasses.dataclass(frozen=True)
class ScenarioTask:
    """One unit of work: scenario ``index`` of the n-agent scenes.

    Attributes:
        arena: arena name.
        n: agents in the full scene.
        index: scenario number s (0-based).
        seed: the study seed (the scenario seed is derived from (seed, n, index)).
        max_steps: time limit [control steps].
        robot: robot name of every agent.
        checkpoint: the SCN model for n agents.
        path: the result file.
    """

    arena: str
    n: int
    index: int
    seed: int
    max_steps: int
    robot: str
    checkpoint: str
    path: str


def result_path(out: Path, n: int, index: int) -> Path:
    """``out/runs/n{n}/scenario_{index:03d}.npz``."""
    return out / "runs" / f"n{n}" / f"scenario_{index:03d}.npz"


def simulate_scenario(task: ScenarioTask) -> dict[str, Trajectory]:
    """Simulate the ``full``, ``scn`` and ``reduced`` experiments of one scenario.

    Returns:
        role -> Trajectory (the ``reduced`` one has n - 1 agents).
    """
    from scn_mujoco.config import RunConfig
    from scn_mujoco.episode import build_episode, make_scenario

    n = task.n
    full = RunConfig(arena=task.arena, n_agents=n, policies=("sf",), robots=(task.robot,) * n,
                     seed=scenario_seed(task.seed, n, task.index), max_steps=task.max_steps,
                     checkpoint=task.checkpoint)
    scenario = make_scenario(full)
    out: dict[str, Trajectory] = {}
    out["full"] = build_episode(full, scenario=scenario, reuse_world=True).run()
    scn = full.replace(policies=("scn",) + ("sf",) * (n - 1))
    out["scn"] = build_episode(scn, scenario=scenario, reuse_world=True).run()
    reduced = full.replace(n_agents=n - 1, robots=(task.robot,) * (n - 1))
    out["reduced"] = build_episode(reduced, scenario=scenario.without(0),
                                   reuse_world=True).run()
    return out


def run_task(task: ScenarioTask) -> tuple[ScenarioTask, float]:
    """Simulate one task and write its result file; returns (task, wall time [s]).

    Raises:
        ScnError: of the same type as the failure, naming the scenario.
    """
    t0 = time.perf_counter()
    try:
        trajs = simulate_scenario(task)
    except ScnError as exc:
        message = f"n={task.n} scenario {task.index}: {exc}"
        try:
            wrapped = type(exc)(message)
        except TypeError:  # a subclass with another constructor
            wrapped = ScnError(message)
        raise wrapped from None
    arrays: dict[str, Any] = {
        "format_version": np.int64(RESULT_FORMAT_VERSION),
        "n": np.int64(task.n),
        "scenario": np.int64(task.index),
        "scenario_seed": np.int64(scenario_seed(task.seed, task.n, task.index)),
    }
    for role, traj in trajs.items():
        for key, value in traj.to_arrays().items():
            arrays[f"{role}.{key}"] = value
    wall = time.perf_counter() - t0
    arrays["wall_time_s"] = np.float64(wall)
    save_npz_atomic(task.path, arrays)
    return task, wall


def run_task_bytes(task: ScenarioTask) -> tuple[ScenarioTask, float, bytes]:
    """:func:`run_task` into a temporary folder of the worker; returns the file's bytes.

    The driver writes them to ``task.path`` (so workers on other machines need no shared
    file system, and the file is byte for byte the one :func:`run_task` writes).
    """
    import tempfile

    with tempfile.TemporaryDirectory(prefix="scn-study-") as tmp:
        local = dataclasses.replace(task, path=str(Path(tmp) / Path(task.path).name))
        _, wall = run_task(local)
        return task, wall, Path(local.path).read_bytes()


def _write_bytes_atomic(path: Path, data: bytes) -> None:
    tmp = path.with_name(path.name[: -len(".npz")] + ".tmp.npz")
    tmp.write_bytes(data)
    os.replace(tmp, path)


def load_result(path: Path) -> dict[str, Trajectory]:
    """The simulated trajectories of one result file plus the derived ``playback``.

    Returns:
        role -> Trajectory for all four roles (``playback`` = ``scn.without(0)``).

    Raises:
        ScnError: unreadable or incomplete file (delete it and rerun to redo the scenario).
    """
    try:
        with np.load(path, allow_pickle=False) as z:
            arrays = {k: z[k] for k in z.files}
        if int(arrays["format_version"]) != RESULT_FORMAT_VERSION:
            raise ValueError(f"format version {int(arrays['format_version'])}")
        out = {role: Trajectory.from_arrays(arrays, f"{role}.") for role in SIMULATED_ROLES}
    except (OSError, KeyError, ValueError, EOFError, zipfile.BadZipFile) as exc:
        raise ScnError(
            f"cannot read study result {path} ({exc}); delete it and rerun to redo it"
        ) from None
    out["playback"] = out["scn"].without(0)
    return out


def _init_worker() -> None:
    import torch

    torch.set_num_threads(1)


def _results(tasks: list[ScenarioTask], workers: int, backend: Any = None
             ) -> Iterator[tuple[ScenarioTask, float]]:
    if tasks and backend is not None and backend.name != "local":  # scn_mujoco.backend
        from scn_mujoco.backend import make_backend

        with make_backend(dataclasses.replace(backend, workers=workers), _init_worker) as pool:
            for task, wall, data in pool.run(run_task_bytes, tasks, ordered=False):
                _write_bytes_atomic(Path(task.path), data)
                yield task, wall
        return
    if workers <= 1 or len(tasks) <= 1:
        import torch

        threads = torch.get_num_threads()
        torch.set_num_threads(1)
        try:
            for task in tasks:
                yield run_task(task)
        finally:
            torch.set_num_threads(threads)
        return
    ctx = mp.get_context("spawn")
    with ctx.Pool(min(workers, len(tasks)), initializer=_init_worker) as pool:
        yield from pool.imap_unordered(run_task, tasks)


def run_tasks(tasks: list[ScenarioTask], workers: int, *, progress: bool = True,
              backend: Any = None) -> dict[str, Any]:
    """Run the tasks whose result file is missing; returns counts and timing.

    Args:
        tasks: every task of the study (done ones are skipped).
        workers: processes (1 = in this process).
        progress: show a tqdm bar on stderr.
        backend: a :class:`~scn_mujoco.backend.BackendSpec`; ``ray`` runs the tasks as Ray
            tasks (None or ``local``: the process pool).

    Returns:
        ``{"done_before": .., "simulated": .., "wall_time_s": ..}``.
    """
    todo = [t for t in tasks if not Path(t.path).is_file()]
    for folder in {Path(t.path).parent for t in tasks}:
        folder.mkdir(parents=True, exist_ok=True)
        for stale in folder.glob("scenario_*.tmp.npz"):  # left by a killed worker
            stale.unlink(missing_ok=True)
    t0 = time.perf_counter()
    bar = tqdm(total=len(tasks), initial=len(tasks) - len(todo), unit="scenario",
               desc="evaluate", file=sys.stderr, disable=not progress or not todo,
               dynamic_ncols=True)
    try:
        for task, wall in _results(todo, workers, backend):
            bar.set_postfix_str(f"n={task.n} s={task.index} {wall:.1f}s", refresh=False)
            bar.update(1)
    finally:
        bar.close()
    return {
        "done_before": len(tasks) - len(todo),
        "simulated": len(todo),
        "wall_time_s": time.perf_counter() - t0,
    }

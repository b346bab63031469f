"""Simulating the study: one task per (arrival rule, n, scenario), parallel, resumable.

Each task simulates the physical conditions of one scenario under one arrival rule (``full``:
every agent runs the crowd policy; ``reduced``: agent #1 removed; ``agent:P`` for each planner
under test P: agent #1 runs P; see :mod:`scn_mujoco.study.experiments`) and writes them to
``DIR/runs/{arrival}/n{n}/scenario_{s:03d}.npz`` atomically (temporary file, then rename), so a
file that exists is complete. The playback conditions are derived from the ``agent:P``
trajectories when the report is made. A rerun skips tasks whose file exists.

Workers are fresh ``spawn`` interpreters (no MuJoCo/OpenGL state inherited through fork) with
``torch.set_num_threads(1)``; the in-process path (one worker) uses one torch thread too, so a
scenario's result does not depend on the number of workers.
"""

from __future__ import annotations

import dataclasses
import os
import sys
import time
import zipfile
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
from tqdm import tqdm

from scn_mujoco.errors import PluginExit, ScnError, prefixed, raised_in_user_code
from scn_mujoco.trajectory import Trajectory, save_npz_atomic

from .experiments import Condition, PlannerSpec, conditions, scenario_seed

RESULT_FORMAT_VERSION = 2


@dataclasses.dataclass(frozen=True)
class ScenarioTask:
    """One unit of work: scenario ``index`` of the n-agent scenes under one arrival rule.

    Attributes:
        arena: arena name.
        n: agents in the full scene.
        index: scenario number s (0-based).
        seed: the study seed (the scenario seed is derived from (seed, n, index)).
        max_steps: time limit [control steps].
        robot: agent #1's robot (name or MJCF file).
        crowd_robot: the robot of agents #2..#n.
        arrival: arrival rule, ``leave`` or ``stay``.
        crowd: the crowd policy (``sf`` or ``orca``).
        variation: the scenario variation, ``none`` or ``dataset``.
        planners: the planners under test for agent #1.
        checkpoint: the SCN model for n agents ("" when no planner is SCN).
        path: the result file.
    """

    arena: str
    n: int
    index: int
    seed: int
    max_steps: int
    robot: str
    crowd_robot: str
    arrival: str
    crowd: str
    planners: tuple[PlannerSpec, ...]
    checkpoint: str
    path: str
    variation: str = "none"

    def conditions(self) -> list[Condition]:
        return conditions(self.planners)


def result_path(out: Path, n: int, index: int, arrival: str = "leave") -> Path:
    """``out/runs/{arrival}/n{n}/scenario_{index:03d}.npz``."""
    return out / "runs" / arrival / f"n{n}" / f"scenario_{index:03d}.npz"


def _run(task: ScenarioTask, scenario: Any, names: list[str],
         planner: PlannerSpec | None = None, first: bool = True) -> Trajectory:
    """One episode of ``scenario`` with these policy names, through ``build_episode``;
    ``first``: the scene holds agent #1 (its first agent gets ``task.robot``)."""
    from scn_mujoco.config import RunConfig
    from scn_mujoco.episode import build_episode
    from scn_mujoco.scenarios import Variation

    m = scenario.n_agents
    options = {planner.name: planner.options()} if planner and planner.options() else {}
    cfg = RunConfig(arena=task.arena, n_agents=m, policies=tuple(names),
                    robots=((task.robot,) if first else (task.crowd_robot,))
                    + (task.crowd_robot,) * (m - 1), seed=int(scenario.seed),
                    variation=Variation.none(), max_steps=task.max_steps,
                    checkpoint=task.checkpoint or None, arrival=task.arrival, options=options)
    return build_episode(cfg, scenario=scenario, reuse_world=True).run()


def study_scenario(arena: str, n: int, seed: int, variation: str = "none") -> Any:
    """The study's scenario of seed ``seed``: with variation ``none`` the paper's set-up (starts
    uniform on the start curve, destinations opposite, the paper's social-force parameters),
    with ``dataset`` the training datasets' spreads."""
    from scn_mujoco.arenas import make_arena
    from scn_mujoco.scenarios import Variation, scenario_from_seed

    var = Variation.none() if variation == "none" else Variation()
    return scenario_from_seed(make_arena(arena), n, seed, variation=var)


def simulate_scenario(task: ScenarioTask) -> tuple[dict[str, Trajectory], dict[str, float]]:
    """Simulate every physical condition of one scenario.

    Returns:
        condition key -> Trajectory (``reduced`` has n - 1 agents), and condition key -> wall
        time of its simulation [s].
    """
    scenario = study_scenario(task.arena, task.n, scenario_seed(task.seed, task.n, task.index),
                              task.variation)
    crowd = task.crowd
    out: dict[str, Trajectory] = {}
    walls: dict[str, float] = {}
    for cond in task.conditions():
        if not cond.simulated:
            continue
        t0 = time.perf_counter()
        if cond.role == "full":
            out[cond.key] = _run(task, scenario, [crowd] * task.n)
        elif cond.role == "reduced":
            out[cond.key] = _run(task, scenario.without(0), [crowd] * (task.n - 1),
                                 first=False)
        else:
            assert cond.planner is not None
            out[cond.key] = _run(task, scenario, [cond.planner.name] + [crowd] * (task.n - 1),
                                 cond.planner)
        walls[cond.key] = time.perf_counter() - t0
    return out, walls


def run_task(task: ScenarioTask) -> tuple[ScenarioTask, float]:
    """Simulate one task and write its result file; returns (task, wall time [s]).

    Raises:
        ScnError: of the same type as the failure, naming the scenario.
    """
    t0 = time.perf_counter()
    try:
        trajs, walls = simulate_scenario(task)
    except SystemExit as exc:  # (a plug-in's: ours never exit)
        raise PluginExit(str(exc.code)).with_traceback(exc.__traceback__) from None
    except ScnError as exc:
        if raised_in_user_code(exc):  # a plug-in's own (raised in its act): its traceback stays
            raise
        raise prefixed(exc, f"{task.arrival} n={task.n} scenario {task.index}") from None
    arrays: dict[str, Any] = {
        "format_version": np.int64(RESULT_FORMAT_VERSION),
        "arrival": np.array(task.arrival),
        "n": np.int64(task.n),
        "scenario": np.int64(task.index),
        "scenario_seed": np.int64(scenario_seed(task.seed, task.n, task.index)),
    }
    for role, traj in trajs.items():
        for key, value in traj.to_arrays().items():
            arrays[f"{role}.{key}"] = value
        arrays[f"wall_time_s.{role}"] = np.float64(walls[role])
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


def load_result(path: Path, planners: tuple[PlannerSpec, ...]) -> dict[str, Trajectory]:
    """The simulated trajectories of one result file plus the derived playbacks.

    Args:
        path: the result file.
        planners: the study's planners under test.

    Returns:
        condition key -> Trajectory for every condition (``playback:P`` =
        ``agent:P`` without agent #1).

    Raises:
        ScnError: unreadable or incomplete file (delete it and rerun to redo the scenario).
    """
    conds = conditions(planners)
    try:
        with np.load(path, allow_pickle=False) as z:
            arrays = {k: z[k] for k in z.files}
        if int(arrays["format_version"]) != RESULT_FORMAT_VERSION:
            raise ValueError(f"format version {int(arrays['format_version'])}")
        out = {c.key: Trajectory.from_arrays(arrays, f"{c.key}.") for c in conds if c.simulated}
    except (OSError, KeyError, ValueError, TypeError, EOFError, zipfile.BadZipFile) as exc:
        raise ScnError(
            f"cannot read study result {path} ({str(exc)[:200]}); delete it and rerun to redo it"
        ) from None
    for c in conds:
        if not c.simulated:
            assert c.planner is not None
            out[c.key] = out[Condition("agent", c.planner).key].without(0)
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
    yield from parallel_map(run_task, tasks, workers)


def parallel_map(fn: Any, items: list[Any], workers: int, *, ordered: bool = False
                 ) -> Iterator[Any]:
    """``fn`` over ``items`` in ``workers`` spawn processes (in this process for 1), one torch
    thread each; results in completion order, or in item order with ``ordered``."""
    if workers <= 1 or len(items) <= 1:
        import torch

        threads = torch.get_num_threads()
        torch.set_num_threads(1)
        try:
            for item in items:
                yield fn(item)
        finally:
            torch.set_num_threads(threads)
        return
    from scn_mujoco.backend import process_map

    yield from process_map(fn, items, min(workers, len(items)), initializer=_init_worker,
                           ordered=ordered)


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

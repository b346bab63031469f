"""``scn-mujoco bench dataset``: dataset generation against the physics of the same experiments.

The limit is the physics of the very experiments generated, on as many cores as workers: each
of ``--workers`` replay processes (started once) first runs its share of the experiments with
the batch loop, recording every step's controls and collision switches, and checks that the
replay reproduces them; the limit then replays all shares at once (one ``mj_step(nstep)`` per
control step and nothing else), timed from the parent. The subject is a whole
:func:`~scn_mujoco.training.generate.generate_dataset` of the same experiments with
``--workers`` workers (start-up, simulation, labelling, HDF5 writing), into a temporary file.
Limit and subject alternate over the repeats; each ratio is experiments/s over the limit's.
A worker's peak memory is measured in a fresh process (started like a generation worker) that
runs the chunks one worker runs (``run_chunk``, chunk after chunk) and reports its own peak
resident set.
"""

from __future__ import annotations

import argparse
import multiprocessing as mp
import resource
import tempfile
import time
from multiprocessing.connection import Connection
from pathlib import Path

import numpy as np

from scn_mujoco.arenas import ARENAS
from scn_mujoco.commands.bench_timing import interleaved, ratio_figures, ratio_line, write_report
from scn_mujoco.errors import ConfigError
from scn_mujoco.validation import check_count

#: The paper's scale: 6 datasets x 100,000 experiments.
PAPER_EXPERIMENTS = 6 * 100_000


def _replay_worker(conn: Connection, spec: object, start: int, stop: int) -> None:
    """Record experiments [start, stop) of ``spec`` once, then replay them on each request."""
    from scn_mujoco.arenas import make_arena
    from scn_mujoco.batch import batch_runner
    from scn_mujoco.scenarios import scenario_from_seed
    from scn_mujoco.training.dataset import T_MAX
    from scn_mujoco.training.generate import _robot, experiment_seed

    arena = make_arena(spec.arena)
    scs = [scenario_from_seed(arena, spec.n_agents, experiment_seed(spec.seed, e))
           for e in range(start, stop)]
    runner = batch_runner(scs[0], _robot(spec.robot))
    recs = runner.run(scs, T_MAX - 1, record_controls=True)
    for sc, r in zip(scs, recs, strict=True):
        if not np.array_equal(runner.replay(sc, r), r.positions[-1]):
            conn.send("the replay of the recorded controls diverged from the experiment")
            return
    conn.send(sum(r.n_steps for r in recs))
    while conn.recv() == "go":
        for sc, r in zip(scs, recs, strict=True):
            runner.replay(sc, r)
        conn.send("done")


def _peak_worker(conn: Connection, spec: object, chunks: list[tuple[int, int]]) -> None:
    """Run ``chunks`` as a generation worker does; send this process's peak RSS [MB]."""
    from scn_mujoco.training.generate import run_chunk

    for a, b in chunks:
        run_chunk(spec, a, b)
    conn.send(_own_peak_mb())


def _own_peak_mb() -> float:
    """This process's peak resident set [MB]: VmHWM, which exec resets (Linux's ru_maxrss
    keeps the forking parent's resident set across the exec of a spawned child)."""
    try:
        with open("/proc/self/status") as f:
            for line in f:
                if line.startswith("VmHWM:"):
                    return int(line.split()[1]) / 1024
    except OSError:
        pass
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


def worker_peak_mb(spec: object, workers: int) -> float:
    """Peak RSS [MB] of a process running one worker's share of the dataset's chunks."""
    from scn_mujoco.training.generate import CHUNK_SIZE, chunk_ranges

    chunks = list(chunk_ranges(spec.n_experiments, CHUNK_SIZE))[::workers]
    ctx = mp.get_context("spawn")
    parent, child = ctx.Pipe()
    proc = ctx.Process(target=_peak_worker, args=(child, spec, chunks), daemon=True)
    proc.start()
    try:
        return float(parent.recv())
    finally:
        proc.join(timeout=30)


def add_parser(bsub: argparse._SubParsersAction) -> None:
    p = bsub.add_parser("dataset", help="dataset generation vs the physics limit of its cores")
    p.add_argument("--arena", default="atrium", choices=tuple(ARENAS))
    p.add_argument("--agents", type=int, default=4)
    p.add_argument("--experiments", type=int, default=512)
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--json", default="reports/bench_dataset.json",
                   help="report file (default reports/bench_dataset.json; '' for none)")
    p.set_defaults(func=bench_dataset)


#: The largest benchmark (experiments per pass).
MAX_BENCH_EXPERIMENTS = 100_000


def bench_dataset(args: argparse.Namespace) -> int:
    from scn_mujoco.arenas import make_arena
    from scn_mujoco.scenarios import scenario_from_seed
    from scn_mujoco.training.generate import (
        MAX_WORKERS,
        DatasetSpec,
        experiment_seed,
        generate_dataset,
    )

    spec = DatasetSpec(args.arena, args.agents, args.experiments, args.seed)
    spec.validate()
    # a benchmark, not a generation: bounded so a typo cannot run for days
    check_count(args.experiments, "--experiments", high=MAX_BENCH_EXPERIMENTS,
                why="a benchmark's size; `dataset generate` makes larger files")
    check_count(args.workers, "--workers", high=MAX_WORKERS)
    if args.workers > args.experiments:
        raise ConfigError(f"need 1 <= --workers <= --experiments, got {args.workers}")
    check_count(args.repeats, "--repeats", low=3, high=100)
    # the scene must fit the arena (as `dataset generate` checks) before workers start
    scenario_from_seed(make_arena(args.arena), args.agents, experiment_seed(args.seed, 0))
    # and the temporary file of each repeat the free disk there, its chunks the memory
    from scn_mujoco.training.generate import CHUNK_SIZE, check_generation

    check_generation(Path(tempfile.gettempdir()) / "scn-bench-dataset" / "bench.h5", spec,
                     args.workers, CHUNK_SIZE, None)
    bounds = np.linspace(0, args.experiments, args.workers + 1).round().astype(int)
    ctx = mp.get_context("spawn")
    conns, procs = [], []
    for a, b in zip(bounds[:-1], bounds[1:], strict=True):
        parent, child = ctx.Pipe()
        proc = ctx.Process(target=_replay_worker, args=(child, spec, int(a), int(b)), daemon=True)
        proc.start()
        conns.append(parent)
        procs.append(proc)
    try:
        steps = 0
        for c in conns:
            got = c.recv()
            if isinstance(got, str):
                raise ConfigError(got)
            steps += got

        def limit() -> float:
            t0 = time.perf_counter()
            for c in conns:
                c.send("go")
            for c in conns:
                c.recv()
            return args.experiments / (time.perf_counter() - t0)

        examples = []

        def subject() -> float:
            with tempfile.TemporaryDirectory(prefix="scn-bench-dataset-") as tmp:
                r = generate_dataset(Path(tmp) / "bench.h5", spec, workers=args.workers,
                                     progress=False)
            examples.append(r.examples_written)
            return r.experiments_per_s

        rates = interleaved({"physics_replay": limit, "generation": subject}, args.repeats)
    finally:
        for c in conns:
            try:
                c.send("stop")
            except OSError:
                pass
        for proc in procs:
            proc.join(timeout=30)
    peak_mb = worker_peak_mb(spec, args.workers)
    fig = ratio_figures(rates, "physics_replay")
    gen = fig["generation"]["rate"]["median"]
    out = {
        "arena": args.arena, "agents": args.agents, "experiments": args.experiments,
        "workers": args.workers, "repeats": args.repeats, "seed": args.seed,
        "control_steps": steps,
        "limit": f"replay of the recorded controls of the same experiments on {args.workers}"
                 " processes at once, mj_step(nstep)",
        "examples_per_generation": examples[0],
        "worker_peak_rss_mb": peak_mb,
        "paper_scale_minutes_at_median": PAPER_EXPERIMENTS / gen / 60,
        **fig,
    }
    print(f"dataset {spec.name}, {args.experiments} experiments ({steps} control steps),"
          f" {args.workers} workers, interleaved x {args.repeats}:")
    print(f"  physics limit ({args.workers} cores, replayed controls): median"
          f" {fig['physics_replay']['rate']['median']:.1f} experiments/s")
    print(ratio_line("generation", fig["generation"], "the physics limit"))
    print(f"  peak memory of a worker process: {peak_mb:.0f} MB; paper scale (6 x 100,000) at"
          f" the median rate: {out['paper_scale_minutes_at_median']:.0f} min")
    write_report(args.json or None, out)
    return 0

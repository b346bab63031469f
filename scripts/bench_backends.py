"""Local process pool vs Ray on one machine: dataset throughput and per-task overhead.

Usage: MUJOCO_GL=egl .venv/bin/python scripts/bench_backends.py [--experiments 2000]
       [--workers 2] [--repeats 3] [--json reports/bench_backends.json]

Generates the same 4-agent atrium dataset (``--experiments``, seed 0, default chunk size)
alternately with the local pool and with Ray (a private instance with ``--workers`` CPUs, started
once: its start-up time is reported apart), ``--repeats`` times each, interleaved so that both
see the same machine load; every Ray dataset is checked equal to the local one. Then the
per-task overhead: 1,000 empty tasks (``int("1")``) through each back end (pipelined, 2 x CPUs in
flight for Ray), and 200 sequential Ray round trips. Prints a summary and writes JSON.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import shutil
import statistics
import sys
import tempfile
import time
from pathlib import Path

import h5py
import numpy as np


def _arrays(path: Path) -> dict[str, np.ndarray]:
    with h5py.File(path, "r") as f:
        return {k: f[k][()] for k in f.keys()}


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--experiments", type=int, default=2000)
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--json", type=Path, default=None)
    a = p.parse_args()

    from scn_mujoco.backend import BackendSpec, LocalBackend, RayBackend
    from scn_mujoco.training.generate import DatasetSpec, generate_dataset

    spec = DatasetSpec("atrium", 4, a.experiments, 0)
    tmp = Path(tempfile.mkdtemp(prefix="bench-backends-"))
    t0 = time.perf_counter()
    ray_backend = RayBackend(workers=a.workers)
    list(ray_backend.run(int, ["1"] * (2 * a.workers)))  # workers started
    ray_start = time.perf_counter() - t0
    runs: dict[str, list[float]] = {"local": [], "ray": []}
    reference = None
    try:
        for rep in range(a.repeats):
            for name in ("local", "ray") if rep % 2 == 0 else ("ray", "local"):
                out = tmp / f"{name}_{rep}.h5"
                backend = BackendSpec("ray") if name == "ray" else None
                r = generate_dataset(out, spec, workers=a.workers, progress=False,
                                     backend=backend)
                runs[name].append(r.experiments_per_s)
                print(f"repeat {rep} {name}: {r.experiments_per_s:.1f} experiments/s "
                      f"({r.seconds:.1f} s)", file=sys.stderr)
                arrays = _arrays(out)
                if reference is None:
                    reference = arrays
                else:
                    for k, v in reference.items():
                        np.testing.assert_array_equal(v, arrays[k], err_msg=k)
                out.unlink()

        n_empty = 1000
        t = time.perf_counter()
        list(ray_backend.run(int, ["1"] * n_empty))
        ray_pipelined = (time.perf_counter() - t) / n_empty
        remote = ray_backend._remote  # noqa: SLF001 - the exact task wrapper the back end uses
        ray = ray_backend._ray  # noqa: SLF001
        fn_ref, init_ref = ray.put(int), ray.put(ray_backend.worker_init)
        ray.get(remote.remote(fn_ref, init_ref, "1"))
        t = time.perf_counter()
        for _ in range(200):
            ray.get(remote.remote(fn_ref, init_ref, "1"))
        ray_round_trip = (time.perf_counter() - t) / 200
        local = LocalBackend(a.workers)
        t = time.perf_counter()
        list(local.run(int, ["1"] * 2))
        local_start = time.perf_counter() - t
        t = time.perf_counter()
        list(local.run(int, ["1"] * (n_empty + 2)))
        local_pipelined = (time.perf_counter() - t - local_start) / n_empty
    finally:
        ray_backend.close()
        shutil.rmtree(tmp, ignore_errors=True)

    med = {k: statistics.median(v) for k, v in runs.items()}
    result = {
        "what": f"{a.experiments} 4-agent atrium experiments (dataset generate, seed 0), "
                f"{a.workers} workers, {a.repeats} interleaved repeats per back end",
        "machine": {"cpus": os.cpu_count(), "python": platform.python_version(),
                    "load_average_end": os.getloadavg()},
        "experiments_per_s": runs,
        "median_experiments_per_s": med,
        "ray_over_local": med["ray"] / med["local"],
        "ray_instance_start_s": ray_start,
        "ray_empty_task_pipelined_ms": 1e3 * ray_pipelined,
        "ray_empty_task_round_trip_ms": 1e3 * ray_round_trip,
        "local_empty_task_pipelined_ms": 1e3 * local_pipelined,
        "local_pool_start_s": local_start,
        "identical_datasets": True,
    }
    print(json.dumps(result, indent=2))
    if a.json:
        a.json.parent.mkdir(parents=True, exist_ok=True)
        a.json.write_text(json.dumps(result, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())

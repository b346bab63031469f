"""Offscreen rendering throughput: frames per second of a 4-agent atrium replay.

Usage: ``MUJOCO_GL=egl python scripts/bench_render.py [--size 640x480] [--frames 200]``.

Runs one social-force episode, then times :meth:`scn_mujoco.render.Replay.render` (posing,
scene update with trails and labels, GL render and read-back) for each MSAA setting asked for,
and one whole :func:`scn_mujoco.render.write_video` (rendering plus H.264 encoding). Besides
wall-clock frames per second it prints the CPU time per frame summed over all threads (Mesa's
llvmpipe renders on every core), which does not depend on what else the machine is running.
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from pathlib import Path

import numpy as np

from scn_mujoco.arenas import make_arena
from scn_mujoco.policies import make_policies
from scn_mujoco.render import DEFAULT_SAMPLES, Replay, check_gl, frame_times, write_video
from scn_mujoco.robots import load_robot
from scn_mujoco.scenarios import scenario_from_seed
from scn_mujoco.sim import Simulator
from scn_mujoco.trajectory import Trajectory
from scn_mujoco.world import World


def _episode() -> tuple[Trajectory, World]:
    arena = make_arena("atrium")
    scenario = scenario_from_seed(arena, 4, 0)
    robots = [load_robot("disc")] * 4
    world = World(arena, robots, scenario.starts, scenario.goals)
    policies = make_policies(["sf"] * 4, scenario, robots)
    traj = Simulator(world, policies, scenario).run()
    return traj, world


def time_frames(traj: Trajectory, world: World, times: np.ndarray, *, width: int, height: int,
                camera: str, samples: int | None) -> tuple[float, float]:
    """(frames per wall second, CPU seconds per frame) of Replay.render over ``times``."""
    with Replay(traj, world, width=width, height=height, camera=camera,
                samples=samples) as replay:
        replay.render(0.0)  # warm-up: shader compilation, first allocations
        wall0, cpu0 = time.perf_counter(), time.process_time()
        for t in times:
            replay.render(float(t))
        wall, cpu = time.perf_counter() - wall0, time.process_time() - cpu0
    return len(times) / wall, cpu / len(times)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--size", default="640x480", help="frame size WxH (default 640x480)")
    parser.add_argument("--frames", type=int, default=200, help="frames to time (default 200)")
    parser.add_argument("--camera", default="top", choices=("top", "perspective"))
    parser.add_argument("--samples", type=int, nargs="+", default=[DEFAULT_SAMPLES, 4],
                        help=f"MSAA settings to time (default {DEFAULT_SAMPLES} 4)")
    args = parser.parse_args()
    width, height = (int(v) for v in args.size.lower().split("x"))
    platform = check_gl()
    traj, world = _episode()
    times = np.resize(frame_times(traj.n_steps, traj.dt, 25.0), args.frames)
    load = os.getloadavg()[0]
    print(f"MUJOCO_GL={platform}, {width}x{height}, camera {args.camera}, {len(times)} frames,"
          f" {os.cpu_count()} CPUs, load average {load:.1f}")
    for samples in args.samples:
        fps, cpu = time_frames(traj, world, times, width=width, height=height,
                               camera=args.camera, samples=samples)
        print(f"  MSAA {samples}: {fps:6.1f} frames/s, {cpu * 1000:5.1f} ms CPU per frame")
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        stats = write_video(traj, world, Path(tmp) / "bench.mp4", width=width, height=height,
                            camera=args.camera)
        total = time.perf_counter() - t0
    print(f"  write_video (MSAA {DEFAULT_SAMPLES}, H.264): {stats['frames']} frames in"
          f" {total:.2f} s = {stats['frames'] / total:.1f} frames/s"
          f" (render_fps {stats['render_fps']:.1f})")


if __name__ == "__main__":
    main()

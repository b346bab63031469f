"""``scn-mujoco bench render``: the overlay renderer against a bare renderer, and ``write_video``.

Workload: one seeded social-force episode (atrium, 4 agents, seed 0 by default), rendered at
640x480 from the top camera at 25 frames per sim second.

* **Overlay renderer** (subject): :meth:`scn_mujoco.render.Replay.render` with its built-in
  overlays (arrived-agent dimming, trails, labels) going through ``Replay.overlays``.
  **Limit**: a bare :class:`mujoco.Renderer` of the replay's own model copy (same lighting,
  floor, camera and geom groups), posed the same way (``Replay.pose``), ``update_scene`` and
  ``render`` with no overlay. Limit and subject render the same frame times, alternating in
  blocks of ``--block`` frames within each repeat (so that load drift on a shared machine hits
  both alike); a repeat's ratio is the subject's frames/s over the limit's, across its blocks.
  Also reported: the overlays' own share, the overlay renderer against the same
  :class:`~scn_mujoco.render.Replay` with every overlay off (same offscreen renderer and
  read-back), interleaved in the same blocks; and the overlays' own Python time per frame
  (timed apart, not in the ratio). The replay reads frames into a reused buffer with one copy
  for the flip (:mod:`scn_mujoco.offscreen`) where ``mujoco.Renderer`` flips through a
  temporary array, so the first ratio includes that saving and the second does not.
* **write_video** (subject): frames per wall second of the whole call, end to end (replay
  set-up, rendering, H.264 encoding in ffmpeg, the read-back check, the rename), against the
  bare renderer rendering the same frames just before it, each repeat.

Every ratio is also given per CPU second (this process's threads, llvmpipe's included, and its
ffmpeg children): on a loaded machine that figure moves less than the wall-clock one.
"""

from __future__ import annotations

import argparse
import os
import resource
import statistics
import tempfile
import time
from pathlib import Path

import mujoco
import numpy as np

from scn_mujoco.arenas import ARENAS, make_arena
from scn_mujoco.commands.bench_timing import (
    MIN_REPEATS,
    ratio_figures,
    ratio_line,
    spread,
    write_report,
)
from scn_mujoco.errors import ConfigError
from scn_mujoco.policies import make_policies
from scn_mujoco.robots import load_robot
from scn_mujoco.scenarios import scenario_from_seed
from scn_mujoco.trajectory import Trajectory
from scn_mujoco.validation import check_count, check_output_file, check_seed, parse_size
from scn_mujoco.video import DEFAULT_CRF, DEFAULT_PRESET, X264_PARAMS
from scn_mujoco.world import World

#: Bounds on the options (the run stays short and its frames fit in memory).
MAX_FRAMES = 100_000
MAX_REPEATS = 100
MAX_STEPS = 3000


def add_parser(bsub: argparse._SubParsersAction) -> None:
    p = bsub.add_parser("render", help="overlay renderer vs a bare mujoco.Renderer;"
                        " write_video frames/s")
    p.add_argument("--arena", default="atrium", choices=tuple(ARENAS))
    p.add_argument("--agents", type=int, default=4)
    p.add_argument("--seed", type=int, default=0, help="scenario seed (default 0)")
    p.add_argument("--max-steps", type=int, default=60,
                   help="control steps of the episode at most (default 60; 25 frames each 5)")
    p.add_argument("--size", default="640x480", help="frame size WxH (default 640x480)")
    p.add_argument("--camera", default="top", choices=("top", "perspective"))
    p.add_argument("--frames", type=int, default=200,
                   help="frames per side per repeat for the renderer ratio (default 200;"
                   " the episode's frame times, cycled)")
    p.add_argument("--block", type=int, default=10,
                   help="frames per interleaved block (default 10)")
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--json", default="reports/bench_render.json",
                   help="report file (default reports/bench_render.json; '' for none)")
    p.set_defaults(func=bench_render)


def episode(arena_name: str, agents: int, seed: int, max_steps: int) -> tuple[Trajectory, World]:
    """One seeded social-force episode and its world (the benchmark's workload)."""
    from scn_mujoco.sim import Simulator

    arena = make_arena(arena_name)
    scenario = scenario_from_seed(arena, agents, seed)
    robots = [load_robot("disc")] * agents
    world = World(arena, robots, scenario.starts, scenario.goals)
    policies = make_policies(["sf"] * agents, scenario, robots)
    traj = Simulator(world, policies, scenario, max_steps=max_steps).run()
    return traj, world


class BareRenderer:
    """The limit: a plain :class:`mujoco.Renderer` of a replay's model, posed like the replay."""

    def __init__(self, replay) -> None:  # noqa: ANN001  (a scn_mujoco.render.Replay)
        self.replay = replay
        self.renderer = mujoco.Renderer(replay.model, replay.height, replay.width)

    def render(self, t: float) -> np.ndarray:
        rp = self.replay
        rp.pose(t)
        self.renderer.update_scene(rp.data, rp.camera_id, scene_option=rp.option)
        return self.renderer.render()

    def close(self) -> None:
        self.renderer.close()


def _cpu_s() -> float:
    """CPU seconds of this process (all its threads: llvmpipe renders on several) and of its
    finished children (ffmpeg)."""
    kids = resource.getrusage(resource.RUSAGE_CHILDREN)
    return time.process_time() + kids.ru_utime + kids.ru_stime


def _timed(render, times: np.ndarray) -> tuple[float, float]:  # noqa: ANN001
    """(wall seconds, CPU seconds) of rendering ``times`` with ``render(t)``."""
    c0, t0 = _cpu_s(), time.perf_counter()
    for t in times:
        render(float(t))
    return time.perf_counter() - t0, _cpu_s() - c0


def bench_render(args: argparse.Namespace) -> int:
    from scn_mujoco.render import Replay, check_gl, frame_times, write_video

    if not 1 <= args.agents <= 16:
        raise ConfigError(f"--agents must be 1..16, got {args.agents}")
    check_seed(args.seed)
    check_count(args.max_steps, "--max-steps", high=MAX_STEPS)
    check_count(args.frames, "--frames", high=MAX_FRAMES)
    check_count(args.block, "--block", high=MAX_FRAMES)
    check_count(args.repeats, "--repeats", low=MIN_REPEATS, high=MAX_REPEATS)
    width, height = parse_size(args.size)
    if args.json:
        check_output_file(args.json, "--json")
    platform = check_gl()
    traj, world = episode(args.arena, args.agents, args.seed, args.max_steps)
    video_times = frame_times(traj.n_steps, traj.dt, 25.0)
    times = np.resize(video_times, args.frames)
    blocks = [times[i : i + args.block] for i in range(0, len(times), args.block)]
    names = ("bare_renderer", "overlays_off", "overlay_renderer")
    rates: dict[str, list[float]] = {k: [] for k in names}
    cpu_rates: dict[str, list[float]] = {k: [] for k in names}
    overlay_us: list[float] = []
    added: list[float] = []
    video_rates: dict[str, list[float]] = {"bare_renderer": [], "write_video": []}
    video_cpu: dict[str, list[float]] = {"bare_renderer": [], "write_video": []}
    with Replay(traj, world, width=width, height=height, camera=args.camera) as replay, \
            Replay(traj, world, width=width, height=height, camera=args.camera, trail_steps=0,
                   labels=False, dim_arrived=False) as plain:
        bare = BareRenderer(replay)
        try:
            bare.render(0.0), plain.render(0.0), replay.render(0.0)  # warm-up: shaders, buffers
            for _ in range(args.repeats):
                wall = dict.fromkeys(names, 0.0)
                cpu = dict.fromkeys(names, 0.0)
                for block in blocks:
                    for name, fn in (("bare_renderer", bare.render),
                                     ("overlays_off", plain.render),
                                     ("overlay_renderer", replay.render)):
                        w, c = _timed(fn, block)
                        wall[name] += w
                        cpu[name] += c
                for name in names:
                    rates[name].append(len(times) / wall[name])
                    cpu_rates[name].append(len(times) / max(cpu[name], 1e-9))
                us, geoms = _overlay_cost(replay, times)
                overlay_us.append(us)
                added.append(geoms)
            with tempfile.TemporaryDirectory(prefix="scn-bench-render-") as tmp:
                for _ in range(args.repeats):
                    w, c = _timed(bare.render, video_times)
                    video_rates["bare_renderer"].append(len(video_times) / w)
                    video_cpu["bare_renderer"].append(len(video_times) / max(c, 1e-9))
                    c0, t0 = _cpu_s(), time.perf_counter()
                    stats = write_video(traj, world, Path(tmp) / "bench.mp4", width=width,
                                        height=height, camera=args.camera, fps=25.0,
                                        progress=False)
                    w, c = time.perf_counter() - t0, _cpu_s() - c0
                    video_rates["write_video"].append(stats["frames"] / w)
                    video_cpu["write_video"].append(stats["frames"] / max(c, 1e-9))
                    video_bytes = (Path(tmp) / "bench.mp4").stat().st_size
        finally:
            bare.close()
    fig = ratio_figures(rates, "bare_renderer")
    cfig = ratio_figures(cpu_rates, "bare_renderer")
    share = ratio_figures({k: rates[k] for k in names[1:]}, "overlays_off")
    cshare = ratio_figures({k: cpu_rates[k] for k in names[1:]}, "overlays_off")
    vfig = ratio_figures(video_rates, "bare_renderer")
    vcfig = ratio_figures(video_cpu, "bare_renderer")
    out = {
        "arena": args.arena, "agents": args.agents, "seed": args.seed,
        "control_steps": traj.n_steps, "size": f"{width}x{height}", "camera": args.camera,
        "gl": platform, "frames": len(times), "block": args.block, "repeats": args.repeats,
        "limit": "bare mujoco.Renderer of the replay's model, same poses, no overlays",
        "overlays": [type(o).__name__ for o in replay.overlays],
        **fig,
        "cpu_time": {"note": "the same runs as ratios of frames per CPU second (this process's"
                     " threads and its ffmpeg children), less sensitive to other load", **cfig},
        "overlay_share": {"note": "the overlay renderer against the same Replay with every"
                          " overlay off (same renderer and read-back), same blocks",
                          "wall": share, "cpu_time": cshare},
        "overlay_python_us_per_frame": spread(overlay_us),
        "overlay_geoms_per_frame": statistics.mean(added),
        "video": {"frames": len(video_times), "fps": 25.0, "bytes": video_bytes,
                  "encoder": {"codec": "libx264", "preset": DEFAULT_PRESET, "crf": DEFAULT_CRF,
                              "x264_params": X264_PARAMS, "pix_fmt": "yuv420p",
                              "movflags": "+faststart"},
                  "write_video_frames_per_s": spread(video_rates["write_video"]), **vfig,
                  "cpu_time": vcfig},
    }
    print(f"render: {args.arena}, {args.agents} social-force agents, seed {args.seed}"
          f" ({traj.n_steps} control steps), {width}x{height} {args.camera} camera,"
          f" MUJOCO_GL={platform}, {os.cpu_count()} CPUs, load average {os.getloadavg()[0]:.1f};"
          f" interleaved x {args.repeats} (blocks of {args.block} frames):")
    print(f"  bare mujoco.Renderer: median {fig['bare_renderer']['rate']['median']:,.1f}"
          " frames/s")
    print(ratio_line("overlay renderer (dimming, trails, labels)", fig["overlay_renderer"],
                     "the bare renderer"))
    r = cfig["overlay_renderer"]["ratio"]
    print(f"    per CPU second: {r['min']:.2f} / {r['median']:.2f} / {r['max']:.2f}"
          " of the bare renderer")
    r = share["overlay_renderer"]["ratio"]
    c = cshare["overlay_renderer"]["ratio"]
    print(f"    the overlays' own share: {r['min']:.2f} / {r['median']:.2f} / {r['max']:.2f} of the"
          f" same replay with overlays off (per CPU second {c['min']:.2f} / {c['median']:.2f} /"
          f" {c['max']:.2f})")
    o = out["overlay_python_us_per_frame"]
    print(f"  overlays' Python: {o['min']:.0f} / {o['median']:.0f} / {o['max']:.0f} us a frame"
          f" (min / median / max), {out['overlay_geoms_per_frame']:.1f} geoms added a frame")
    w = out["video"]["write_video_frames_per_s"]
    print(ratio_line(f"write_video, {len(video_times)} frames end to end (H.264 {DEFAULT_PRESET}"
                     f" crf {DEFAULT_CRF})", vfig["write_video"], "the bare renderer")
          + f"; {w['min']:.1f} / {w['median']:.1f} / {w['max']:.1f} frames/s")
    r = vcfig["write_video"]["ratio"]
    print(f"    per CPU second (ffmpeg included): {r['min']:.2f} / {r['median']:.2f} /"
          f" {r['max']:.2f} of the bare renderer")
    write_report(args.json or None, out)
    return 0


def _overlay_cost(replay, times: np.ndarray) -> tuple[float, float]:  # noqa: ANN001
    """The overlays' own time [us] and geoms added, per frame: their scene calls (posed and
    updated, not drawn) and their ``paint`` steps (on a scratch frame)."""
    r = replay.renderer
    scratch = np.zeros((replay.height, replay.width, 3), dtype=np.uint8)
    spent, geoms = 0.0, 0
    for t in times:
        replay.pose(float(t))
        r.update_scene(replay.data, replay.camera_id, scene_option=replay.option)
        scene = r.scene
        n0 = scene.ngeom
        t0 = time.perf_counter()
        for overlay in replay.overlays:
            overlay(scene, float(t))
        for overlay in replay.overlays:
            paint = getattr(overlay, "paint", None)
            if paint is not None:
                paint(scratch, float(t))
        spent += time.perf_counter() - t0
        geoms += scene.ngeom - n0
    return spent / len(times) * 1e6, geoms / len(times)

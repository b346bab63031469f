"""``scn-mujoco demo``: the main job on the shipped defaults, with every output written.

One atrium scenario with 1 SCN robot and 3 social-force agents (the shipped model for n = 4),
built from :func:`scn_mujoco.config.demo_config` and run through ``scn-mujoco run``'s own code
path (:func:`scn_mujoco.commands.run.execute_episode`) with a video and a rerun recording:
DIR/video.mp4, DIR/run.rrd, DIR/metrics.json and DIR/trajectory.npz.
"""

from __future__ import annotations

import argparse

from scn_mujoco.commands.run import (
    DEFAULT_VIDEO_SIZE,
    execute_episode,
    print_summary,
    video_options,
)
from scn_mujoco.config import DEMO_POLICIES, RunConfig, demo_config, policies_from_text
from scn_mujoco.episode import build_episode
from scn_mujoco.outputs import RunOutputs
from scn_mujoco.validation import check_output_dir, positive_int, seed

DEMO_POLICY = ",".join(DEMO_POLICIES)
DEMO_OUT = "scn-demo"


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "demo",
        help="run the shipped demo (atrium, 1 SCN + 3 social-force agents) and write a video,"
             " a rerun recording and metrics",
        description="Run one atrium scenario with 1 SCN robot and 3 social-force agents and"
                    " write DIR/video.mp4, DIR/run.rrd, DIR/metrics.json, DIR/trajectory.npz.",
    )
    p.add_argument("--out", default=DEMO_OUT, help=f"output directory (default ./{DEMO_OUT})")
    p.add_argument("--seed", type=seed, default=0,
                   help="scenario seed, an integer in [0, 2**63) (default 0)")
    p.add_argument("--size", default=DEFAULT_VIDEO_SIZE,
                   help=f"video size WxH (default {DEFAULT_VIDEO_SIZE})")
    p.add_argument("--fps", type=positive_int, default=None,
                   help="video frames per second (default 25, at most 120; playback is real"
                        " time)")
    p.add_argument("--overwrite", action="store_true",
                   help="replace the demo already in --out (refused without it)")
    p.add_argument("--policy", default=DEMO_POLICY, help=argparse.SUPPRESS)
    p.set_defaults(func=handle)


def config(args: argparse.Namespace) -> RunConfig:
    """The demo's RunConfig: :func:`~scn_mujoco.config.demo_config` with the given seed."""
    return demo_config(args.seed, policies=policies_from_text(args.policy))


def handle(args: argparse.Namespace) -> int:
    out = check_output_dir(args.out)  # (an empty --out is refused, not taken as ".")
    outputs = RunOutputs.of(out, out / "video.mp4", out / "run.rrd", overwrite=args.overwrite,
                            video_option="--out (its video)",
                            rerun_option="--out (its recording)")
    outputs.check()
    video = video_options(args.size, args.fps, "top")
    episode = build_episode(config(args))
    with outputs.writing():
        traj, metrics = execute_episode(episode, out, video=video,
                                        video_path=str(out / "video.mp4"),
                                        rerun_path=str(out / "run.rrd"))
    # (reported once every output is in place: a closed stdout keeps them)
    print_summary(traj, metrics, out, [str(out / "video.mp4"), str(out / "run.rrd")])
    video = metrics.get("video", {})
    print(f"demo written to {out}/:")
    print(f"  video.mp4       {video.get('frames', '?')} frames at {video.get('fps', '?')} fps"
          f" ({video.get('width', '?')}x{video.get('height', '?')})")
    print(f"  run.rrd         rerun recording (view with: rerun {out / 'run.rrd'})")
    print("  metrics.json    episode metrics")
    print("  trajectory.npz  positions, velocities, contacts, planner diagnostics")
    return 0

"""``scn-mujoco run``: one headless scenario, written to DIR/trajectory.npz and metrics.json."""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from scn_mujoco.arenas import ARENAS, make_arena
from scn_mujoco.config import DEFAULT_AGENTS, RunConfig, policies_from_text
from scn_mujoco.episode import Episode, build_episode, speed_note
from scn_mujoco.errors import ConfigError, ScenarioError
from scn_mujoco.io import write_json_atomic
from scn_mujoco.metrics import episode_metrics
from scn_mujoco.outputs import RunOutputs
from scn_mujoco.policies import parse_policies, policy_help, policy_role, policy_spec
from scn_mujoco.scenarios import MIN_SEPARATION, capacity
from scn_mujoco.trajectory import ARRIVAL_RULES, Trajectory
from scn_mujoco.validation import (
    check_fps,
    check_output_dir,
    check_steps,
    parse_size,
    positive_int,
    seed,
)

#: Video size of ``run --video`` and ``demo`` when ``--size`` is not given.
DEFAULT_VIDEO_SIZE = "640x480"


def add_scenario_arguments(p: argparse.ArgumentParser, *, policy_default: str) -> None:
    p.add_argument("--arena", default="atrium", help=f"one of {', '.join(ARENAS)}")
    p.add_argument("--agents", type=positive_int, default=None,
                   help="number of agents (default: one per --policy name when it lists more"
                        " than one, else 4)")
    p.add_argument("--policy", default=policy_default,
                   help="one policy for all agents or one per agent, comma-separated:"
                        f" {policy_help()} (default {policy_default})")
    p.add_argument("--seed", type=seed, default=0,
                   help="scenario seed, an integer in [0, 2**63) (default 0)")
    p.add_argument("--robot", default=None,
                   help="robot of the planning agents (scn, straight, plug-ins), a shipped name"
                        " (disc, square) or an MJCF path (default disc); with only crowd agents,"
                        " the robot of all")
    p.add_argument("--crowd-robot", default=None,
                   help="robot of the crowd agents (sf, orca, plug-ins whose PolicySpec says"
                        " crowd; default disc, or --robot when every agent is a crowd agent)")
    p.add_argument("--max-steps", type=positive_int, default=None,
                   help="time limit in control steps of 0.2 s (default 300 = 60 s, at most"
                        " 100,000)")
    p.add_argument("--checkpoint", default=None,
                   help="SCN model checkpoint (default: the shipped one for --agents)")
    p.add_argument("--arrived", default="leave", choices=ARRIVAL_RULES,
                   help="what arrived robots do: leave the scene (default) or stay as parked"
                        " obstacles (colliding and repelling, braking to rest)")
    p.add_argument("--video", default=None, help="write an mp4 of the run to this path")
    p.add_argument("--camera", default=None, choices=("top", "perspective"),
                   help="video camera (default top)")
    p.add_argument("--fps", type=positive_int, default=None,
                   help="video frames per second (default 25, at most 120; playback is real"
                        " time, positions interpolated between the 0.2 s control steps)")
    p.add_argument("--size", default=None, help="video size WxH, each 16..4096 and even"
                   f" (default {DEFAULT_VIDEO_SIZE})")
    p.add_argument("--rerun", default=None, help="write a rerun recording (.rrd) to this path")


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("run", help="run one headless scenario")
    add_scenario_arguments(p, policy_default="sf")
    p.add_argument("--out", required=True, help="output directory")
    p.add_argument("--overwrite", action="store_true",
                   help="replace the run already in --out (refused without it)")
    p.set_defaults(func=handle)


def run_config(args: argparse.Namespace) -> RunConfig:
    """The RunConfig of ``run``'s (or ``demo``'s) arguments (validated, nothing built)."""
    listed = policies_from_text(args.policy)
    n = getattr(args, "agents", None)
    if n is None:  # ``--policy scn,sf,sf`` is three agents
        n = len(listed) if len(listed) > 1 else DEFAULT_AGENTS
    if n <= 0:
        raise ConfigError(f"--agents must be positive, got {n}")
    if args.max_steps is not None and args.max_steps <= 0:
        raise ConfigError(f"--max-steps must be positive, got {args.max_steps}")
    arena = make_arena(args.arena)  # (an unknown arena is named before the agents are counted)
    room = capacity(arena, MIN_SEPARATION)
    if n > room:  # before anything is sized by the agent count
        given = "--agents" if getattr(args, "agents", None) is not None else "--policy lists them"
        raise ScenarioError(f"{n} agents do not fit in the {arena.name}: at"
                            f" {MIN_SEPARATION:g} m apart its start curve holds {room} ({given})")
    check_steps(args.max_steps, n)
    names = parse_policies(listed, n)
    if args.checkpoint is not None and not any(policy_spec(n).needs_checkpoint for n in names):
        raise ConfigError(f"--checkpoint is read by policies that need a model (scn); "
                          f"--policy {args.policy} has none")
    if (args.robot is not None and args.crowd_robot is not None
            and all(policy_role(n) == "crowd" for n in names)):
        raise ConfigError(f"--robot sets the planning agents' robot, and every agent of --policy"
                          f" {args.policy} is a crowd agent, whose robot --crowd-robot sets:"
                          " give one of them")
    if args.crowd_robot is not None and all(policy_role(n) != "crowd" for n in names):
        raise ConfigError(f"--crowd-robot sets the crowd agents' robot, and --policy"
                          f" {args.policy} has no crowd agent (sf, orca or a crowd plug-in):"
                          " drop it, or give the planning agents' robot with --robot")
    return RunConfig(
        arena=args.arena,
        n_agents=n,
        policies=listed,
        robot="disc" if args.robot is None else args.robot,
        crowd_robot=args.crowd_robot,
        seed=args.seed,
        max_steps=args.max_steps,
        checkpoint=args.checkpoint,
        arrival=getattr(args, "arrived", "leave"),
    )


def prepare(args: argparse.Namespace) -> tuple[Episode, dict | None]:
    """Validate everything and build the episode and video options (writes nothing)."""
    config = run_config(args)
    if not args.video:
        given = [f"--{k}" for k in ("camera", "fps", "size") if getattr(args, k) is not None]
        if given:
            verb = "shapes" if len(given) == 1 else "shape"
            raise ConfigError(f"{', '.join(given)} {verb} the video: add --video PATH.mp4")
    video = video_options(args.size, args.fps, args.camera) if args.video else None
    episode = build_episode(config)  # (build_episode checks that the robots fit)
    slow = speed_note(episode)
    if slow:
        print(slow, file=sys.stderr)
    model = _model_used(episode, digest=False)
    if model is not None:
        from scn_mujoco.training.checkpoint import robot_note

        agents: dict[str, list[int]] = {}  # robot -> its agents (1-based)
        for i, robot in enumerate(episode.robots):
            agents.setdefault(robot.digest, []).append(i + 1)
        firsts = [next(r for r in episode.robots if r.digest == d) for d in agents]
        roles = [("agent #" if len(a) == 1 else "agents #") + ", #".join(map(str, a))
                 for a in agents.values()]
        note = robot_note([model["path"]], firsts, roles=roles)
        if note:
            print(note, file=sys.stderr)
    return episode, video


def video_options(size: str | None, fps: int | None, camera: str | None = None) -> dict:
    """Validated video options (``--size WxH``, ``--fps``, ``--camera``; None: the default
    640x480, 25 fps, top camera); checks the GL platform."""
    w, h = parse_size(DEFAULT_VIDEO_SIZE if size is None else size)
    camera = "top" if camera is None else camera
    if fps is not None and fps <= 0:
        raise ConfigError(f"--fps must be positive, got {fps}")
    check_fps(fps)
    from scn_mujoco.render import check_gl

    check_gl()
    return {"width": w, "height": h, "camera": camera, "fps": fps}



def execute(args: argparse.Namespace, out: Path, *, quiet: bool = False) -> tuple[Trajectory, dict]:
    """``run``: check the outputs, build from the arguments, simulate, write every output.

    The outputs are checked before anything is built and written under the output lock; a
    failure after the first file removes what this run wrote (:class:`RunOutputs`).
    """
    outputs = RunOutputs.of(out, args.video, args.rerun,
                            overwrite=bool(getattr(args, "overwrite", False)))
    outputs.check()
    episode, video = prepare(args)
    with outputs.writing():
        traj, metrics = execute_episode(episode, out, video=video, video_path=args.video,
                                        rerun_path=args.rerun)
    if not quiet:  # (after the outputs are in place: a closed stdout keeps them)
        print_summary(traj, metrics, out, [p for p in (args.video, args.rerun) if p])
    return traj, metrics


def execute_episode(episode: Episode, out: Path, *, video: dict | None = None,
                    video_path: str | None = None, rerun_path: str | None = None
                    ) -> tuple[Trajectory, dict]:
    """Run a built episode and write DIR/trajectory.npz, DIR/metrics.json and, when asked, the
    video and the rerun recording; returns the trajectory and the metrics (prints nothing:
    callers report once the outputs are in place)."""
    t0 = time.perf_counter()
    traj = episode.run()
    wall = time.perf_counter() - t0
    metrics = episode_metrics(traj)
    metrics["wall_time_s"] = wall
    model = _model_used(episode)
    if model is not None:
        metrics["checkpoint"] = model
    if video is not None and video_path:
        from scn_mujoco.render import write_video

        stats = write_video(traj, episode.world, video_path, **video)
        metrics["video"] = stats
    if rerun_path:
        from scn_mujoco.record import write_recording

        write_recording(traj, rerun_path)
    traj.save(out / "trajectory.npz")
    write_json_atomic(out / "metrics.json", metrics, what="metrics")
    return traj, metrics


def _model_used(episode: Episode, digest: bool = True) -> dict | None:
    """The predictor the episode's model-reading policies loaded: its path and (``digest``)
    sha256."""
    if not any(policy_spec(n).needs_checkpoint for n in episode.names):
        return None
    from scn_mujoco.training.checkpoint import (
        checkpoint_paths,
        default_checkpoint_path,
        sha256_file,
    )

    given = episode.config.checkpoint
    path = (checkpoint_paths(given)[0] if given is not None
            else default_checkpoint_path(episode.config.n_agents))
    return {"path": str(path), **({"sha256": sha256_file(path)} if digest else {})}


def print_summary(traj: Trajectory, metrics: dict, out: Path, extra: list) -> None:
    """The run's summary on stdout: arrivals, collisions, the files written."""
    wall = metrics["wall_time_s"]
    ttd = metrics["time_to_destination"]
    arrived = sum(t is not None for t in ttd)
    c = metrics["collisions"]
    print(
        f"{traj.arena}, {traj.n_agents} agents ({','.join(traj.policies)}), seed {traj.seed}:"
        f" {arrived}/{traj.n_agents} arrived in {traj.n_steps} steps"
        f" ({traj.n_steps * traj.dt:.1f} s simulated, {wall:.2f} s wall);"
        f" robot-robot contacts {c['robot_robot_events']}, robot-wall {c['robot_wall_events']};"
        + (f" min distance {metrics['min_pairwise_distance']:.2f} m"
           if metrics.get("min_pairwise_distance") is not None else " one agent")
    )
    print("time to destination [s]: " + ", ".join("-" if t is None else f"{t:.1f}" for t in ttd))
    left = [(i, k) for i, k in enumerate(metrics.get("left_arena_step", [])) if k >= 0]
    if left:
        print("left the arena through a wall: " + ", ".join(
            f"agent {i} at step {k}" for i, k in left) + " (its robot's contacts are too soft to"
            " hold it: check the geoms' solref/solimp)")
    print(f"wrote {out / 'trajectory.npz'}, {out / 'metrics.json'}"
          + "".join(f", {p}" for p in extra), file=sys.stdout)


def handle(args: argparse.Namespace) -> int:
    execute(args, check_output_dir(args.out))  # (an empty --out is refused, not taken as ".")
    return 0

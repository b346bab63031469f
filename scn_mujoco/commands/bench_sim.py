"""``scn-mujoco bench sim``: the episode and batch loops against the physics of their own episodes.

The limit is the physics of the very episodes the loops run: every episode is first run once
(untimed) while a MuJoCo control callback records the actuator controls of each control step and
the collision switches of arrived agents; the limit then replays those controls, one
``mj_step(model, data, nstep=substeps)`` per control step and nothing else. The replay is checked
to reproduce each episode's final state bit for bit, so it integrates exactly the same contacts.
Limit, episode loop and batch loop are timed interleaved over the repeats; each figure is the
ratio of physics steps per second (control steps x substeps / wall time).
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Sequence
from dataclasses import dataclass

import mujoco
import numpy as np

from scn_mujoco.arenas import ARENAS, make_arena
from scn_mujoco.batch import run_social_force_batch
from scn_mujoco.commands.bench_timing import (
    interleaved,
    ratio_figures,
    ratio_line,
    write_report,
)
from scn_mujoco.controllers.social_force import SocialForce
from scn_mujoco.errors import ConfigError, SimulationError
from scn_mujoco.metrics import contact_events
from scn_mujoco.robots import load_robot
from scn_mujoco.scenarios import Scenario, scenario_from_seed
from scn_mujoco.sim import Simulator
from scn_mujoco.trajectory import Trajectory
from scn_mujoco.validation import check_count, check_output_file
from scn_mujoco.world import World

#: Most episodes and repeats one benchmark runs (its scenarios are built up front).
MAX_EPISODES = 10_000
MAX_REPEATS = 100


@dataclass(frozen=True)
class Recording:
    """The physics inputs of one episode: what a replay needs to redo its integration."""

    starts: np.ndarray  #: (n, 2) [m]
    goals: np.ndarray  #: (n, 2) [m]
    ctrl: np.ndarray  #: (K, nu) actuator controls of each control step
    switches: list[tuple[int, np.ndarray, np.ndarray]]  #: (step, contype, conaffinity) changes
    final_qpos: np.ndarray  #: (nq,) state after the last step, for the bit-for-bit check


def run_episode(world: World, sc: Scenario, n: int) -> Trajectory:
    """One social-force episode of ``sc`` on ``world`` (the subject's unit of work)."""
    world.place(sc.starts, sc.goals)
    sf = SocialForce(world.arena, list(sc.sf_params))
    return Simulator(world, [sf] * n, sc).run()


def record(world: World, sc: Scenario, n: int) -> tuple[Recording, Trajectory]:
    """Run ``sc`` once with a control callback recording controls and collision switches."""
    d = world.data
    sub = world.substeps
    h = world.model.opt.timestep
    ctrl: dict[int, np.ndarray] = {}
    types: dict[int, tuple[np.ndarray, np.ndarray]] = {}

    def cb(model: mujoco.MjModel, data: mujoco.MjData) -> None:
        # Called by every mj_forward: each substep, and the forward of a reset (time 0, before
        # the policies act); the last call at a control step's start time is its first substep.
        k, j = divmod(int(round(data.time / h)), sub)
        if j == 0:
            ctrl[k] = data.ctrl.copy()
            types[k] = (model.geom_contype.copy(), model.geom_conaffinity.copy())
        elif not np.array_equal(data.ctrl, ctrl[k]):
            raise SimulationError("bench sim replays one control per control step; this robot"
                                  " changes its controls between substeps")

    mujoco.set_mjcb_control(cb)
    try:
        traj = run_episode(world, sc, n)
    finally:
        mujoco.set_mjcb_control(None)
    if not set(range(traj.n_steps)) <= set(ctrl) <= set(range(traj.n_steps + 1)):
        raise SimulationError("control recording does not match the episode's steps")
    switches = []
    last: tuple = (None, None)
    for k in range(traj.n_steps):
        ct, ca = types[k]
        if last[0] is None or not (np.array_equal(ct, last[0]) and np.array_equal(ca, last[1])):
            switches.append((k, ct, ca))
            last = (ct, ca)
    ctrl_arr = np.array([ctrl[k] for k in range(traj.n_steps)])
    rec = Recording(sc.starts.copy(), sc.goals.copy(), ctrl_arr, switches, d.qpos.copy())
    return rec, traj


def replay(world: World, recs: Sequence[Recording]) -> None:
    """The physics limit: each episode's recorded controls, one mj_step(nstep) per step."""
    m, d = world.model, world.data
    sub = world.substeps
    for rec in recs:
        world.place(rec.starts, rec.goals)
        switches = iter(rec.switches)
        nxt = next(switches, None)
        for k, c in enumerate(rec.ctrl):
            if nxt is not None and nxt[0] == k:
                m.geom_contype[:] = nxt[1]
                m.geom_conaffinity[:] = nxt[2]
                nxt = next(switches, None)
            d.ctrl[:] = c
            mujoco.mj_step(m, d, nstep=sub)


def add_parser(bsub: argparse._SubParsersAction) -> None:
    s = bsub.add_parser("sim", help="episode and batch loops vs the physics of the same episodes")
    s.add_argument("--arena", default="atrium", choices=tuple(ARENAS))
    s.add_argument("--agents", type=int, default=4)
    s.add_argument("--episodes", type=int, default=100)
    s.add_argument("--repeats", type=int, default=3)
    s.add_argument("--json", default="reports/bench_sim.json",
                   help="report file (default reports/bench_sim.json; '' for none)")
    s.set_defaults(func=bench_sim)


def bench_sim(args: argparse.Namespace) -> int:
    n = args.agents
    if not 1 <= n <= 16 or args.episodes < 1:
        raise ConfigError(f"need 1 <= --agents <= 16 and --episodes >= 1, got {n},"
                          f" {args.episodes}")
    check_count(args.episodes, "--episodes", high=MAX_EPISODES)
    check_count(args.repeats, "--repeats", high=MAX_REPEATS)
    if args.json:
        check_output_file(args.json, "--json")
    arena = make_arena(args.arena)
    disc = load_robot("disc")
    scenarios = [scenario_from_seed(arena, n, s) for s in range(args.episodes)]
    world = World(arena, [disc] * n, scenarios[0].starts, scenarios[0].goals)
    recs, trajs = zip(*(record(world, sc, n) for sc in scenarios), strict=True)
    # The replay must integrate exactly what the episodes did.
    d = world.data
    for rec in recs:
        replay(world, [rec])
        if not np.array_equal(d.qpos, rec.final_qpos):
            raise SimulationError("the replay of the recorded controls diverged from the episode")
    steps = sum(t.n_steps for t in trajs)
    physics = steps * world.substeps

    def timed(fn) -> float:  # noqa: ANN001
        t0 = time.perf_counter()
        fn()
        return physics / (time.perf_counter() - t0)

    def episodes() -> None:
        for sc in scenarios:
            run_episode(world, sc, n)

    rates = interleaved({
        "physics_replay": lambda: timed(lambda: replay(world, recs)),
        "episode_loop": lambda: timed(episodes),
        "batch_loop": lambda: timed(lambda: run_social_force_batch(scenarios, disc)),
    }, args.repeats)
    fig = ratio_figures(rates, "physics_replay")
    rr = [t.robot_robot_contacts() for t in trajs]
    out = {
        "arena": args.arena, "agents": n, "episodes": len(scenarios), "repeats": args.repeats,
        "control_steps": steps, "substeps_per_control_step": world.substeps,
        "limit": "replay of the recorded controls of the same episodes, mj_step(nstep)",
        "all_arrived_share": float(np.mean([(t.arrival_steps >= 0).all() for t in trajs])),
        "robot_robot_contact_events": int(sum(contact_events(r) for r in rr)),
        "steps_with_contacts": int(sum(len(np.unique(t.contacts[:, 0])) for t in trajs)),
        "agent_seconds_per_wall_second": {
            k: steps * world.dt * n * fig[k]["rate"]["median"] / physics
            for k in ("physics_replay", "episode_loop", "batch_loop")},
        **fig,
    }
    print(f"{args.arena}, {n} agents, {len(scenarios)} social-force episodes ({steps} control"
          f" steps x {world.substeps} substeps), one process, interleaved x {args.repeats}:")
    limit = fig["physics_replay"]["rate"]["median"]
    print(f"  physics limit (replayed controls): median {limit:,.0f} physics steps/s")
    print(ratio_line("episode loop (Simulator)", fig["episode_loop"], "physics"))
    print(ratio_line("batch loop (datasets)   ", fig["batch_loop"], "physics"))
    print(f"  every agent arrived in {out['all_arrived_share']:.0%} of the episodes;"
          f" {out['robot_robot_contact_events']} robot-robot contact events,"
          f" contacts in {out['steps_with_contacts']} of {steps} control steps")
    write_report(args.json or None, out)
    return 0

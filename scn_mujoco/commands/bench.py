"""``scn-mujoco bench``: throughput and latency figures (printed; optional JSON)."""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import mujoco

from scn_mujoco.arenas import make_arena
from scn_mujoco.batch import run_social_force_batch
from scn_mujoco.controllers.social_force import SocialForce
from scn_mujoco.metrics import contact_events
from scn_mujoco.robots import load_robot
from scn_mujoco.scenarios import scenario_from_seed
from scn_mujoco.sim import Simulator
from scn_mujoco.world import World


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("bench", help="benchmarks: sim throughput, planner latency")
    bsub = p.add_subparsers(dest="bench", required=True, parser_class=type(p))
    s = bsub.add_parser("sim", help="social-force episodes/s beside the bare mj_step rate")
    s.add_argument("--arena", default="atrium")
    s.add_argument("--agents", type=int, default=4)
    s.add_argument("--episodes", type=int, default=100)
    s.add_argument("--json", default=None, help="also write the figures to this JSON file")
    s.set_defaults(func=bench_sim)
    pl = bsub.add_parser("planner", help="SCN planner per-decision latency on one core")
    pl.add_argument("--agents", type=int, default=None, help="3 or 4 (default: both)")
    pl.add_argument("--episodes", type=int, default=20,
                    help="seeded 1 SCN + (n-1) SF atrium scenarios per agent count (default 20)")
    pl.add_argument("--json", default=None)
    pl.set_defaults(func=_bench_planner)
    from scn_mujoco.commands import bench_labeller

    bench_labeller.add_parser(bsub)


def _bench_planner(args: argparse.Namespace) -> int:
    from scn_mujoco.controllers.scn_bench import bench_planner

    return bench_planner(args)


def bare_physics_rate(world: World, scenarios: list, n_steps: int = 20000) -> float:
    """mj_step calls per second on the world's model, nothing else in the loop.

    The agents coast through the arena from the benchmark's own start positions (a velocity
    towards their goals, no actuation, no contacts), which is the physics work of a
    collision-free social-force step.
    """
    m, d = world.model, world.data
    dof = world.index.dof[:, :2]
    done = 0
    elapsed = 0.0
    k = 0
    while done < n_steps:
        sc = scenarios[k % len(scenarios)]
        k += 1
        world.place(sc.starts, sc.goals)
        d.qvel[dof] = (sc.goals - sc.starts) / 6.0  # ~1.2 m/s, arrives after ~6 s
        t0 = time.perf_counter()
        mujoco.mj_step(m, d, nstep=1000)  # 10 s
        elapsed += time.perf_counter() - t0
        done += 1000
    return done / elapsed


def bench_sim(args: argparse.Namespace) -> dict:
    arena = make_arena(args.arena)
    disc = load_robot("disc")
    n = args.agents
    scenarios = [scenario_from_seed(arena, n, s) for s in range(args.episodes)]
    world = World(arena, [disc] * n, scenarios[0].starts, scenarios[0].goals)
    bare = bare_physics_rate(world, scenarios)

    t0 = time.perf_counter()
    steps = 0
    all_arrived = 0
    rr_events = 0
    rr_steps = 0
    for sc in scenarios:
        world.place(sc.starts, sc.goals)
        sf = SocialForce(arena, list(sc.sf_params))
        traj = Simulator(world, [sf] * n, goal_radius=sc.goal_radius, seed=sc.seed).run()
        steps += traj.n_steps
        all_arrived += bool((traj.arrival_steps >= 0).all())
        rr = traj.robot_robot_contacts()
        rr_steps += len(rr)
        rr_events += contact_events(rr)
    single = time.perf_counter() - t0

    t0 = time.perf_counter()
    results = run_social_force_batch(scenarios, disc)
    batch = time.perf_counter() - t0
    batch_steps = sum(r.n_steps for r in results)
    sub = world.substeps

    def figures(wall: float, control_steps: int) -> dict:
        physics_rate = control_steps * sub / wall
        return {
            "episodes_per_s": len(scenarios) / wall,
            "agent_steps_per_s": control_steps * n / wall,
            "physics_steps_per_s": physics_rate,
            "ratio_to_bare": physics_rate / bare,
        }

    out = {
        "arena": args.arena,
        "agents": n,
        "episodes": len(scenarios),
        "control_steps": steps,
        "substeps_per_control_step": sub,
        "bare_mj_step_per_s": bare,
        "all_arrived_share": all_arrived / len(scenarios),
        "robot_robot_contact_events": rr_events,
        "robot_robot_contact_steps": rr_steps,
        "episode_loop": figures(single, steps),
        "batch_loop": figures(batch, batch_steps),
    }
    print(f"{args.arena}, {n} agents, {len(scenarios)} social-force episodes"
          f" ({steps} control steps x {sub} physics substeps), one process:")
    print(f"  bare mj_step:                 {bare:10.0f} physics steps/s (the physics limit)")
    for label, key in (("episode loop (Simulator)", "episode_loop"),
                       ("batch loop (datasets)", "batch_loop")):
        f = out[key]
        print(f"  {label:28s} {f['physics_steps_per_s']:10.0f} physics steps/s ="
              f" {f['ratio_to_bare']:.0%} of bare; {f['episodes_per_s']:.1f} episodes/s,"
              f" {f['agent_steps_per_s']:.0f} agent-steps/s")
    print(f"  episodes where every agent arrived: {all_arrived}/{len(scenarios)};"
          f" robot-robot contacts: {rr_events} events ({rr_steps} pair-steps)")
    if args.json:
        Path(args.json).write_text(json.dumps(out, indent=2))
    return 0

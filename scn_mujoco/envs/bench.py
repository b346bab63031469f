"""``scn-mujoco bench env``: gymnasium environment steps/s beside the Simulator's control steps/s.

Both loops run the same scenes (arena, agent count, crowd, seeds) with the same work per
control step: agent 0 drives straight to its goal through the velocity controller, in the
Simulator as the ``straight`` policy, in the environment as the equivalent action computed from
its observation (``gymnasium.make`` with its default wrappers, as users get it). Each episode
runs until agent 0 arrives or the time limit. Only ``step`` calls are timed (resets are timed
apart). The two loops alternate episode by episode (which goes first alternates too), and the
whole set is run ``--repeats`` times; the figures are min / median / max over the repeats, and
the overhead is ``sim_rate / env_rate - 1`` per repeat (aim: at most 20 %).
"""

from __future__ import annotations

import argparse
import os
import statistics
import time
from pathlib import Path

import numpy as np

from scn_mujoco.config import RunConfig
from scn_mujoco.constants import ACTION_SPEED
from scn_mujoco.episode import build_episode, make_scenario
from scn_mujoco.errors import ConfigError
from scn_mujoco.io import write_json_atomic

#: The aim: the environment adds at most this much time per step.
OVERHEAD_AIM = 0.20


def _simulator_episode(ep, config: RunConfig, seed: int) -> tuple[int, float, float]:
    """(control steps, seconds in step(), seconds in the reset) of the plain episode loop."""
    t0 = time.perf_counter()
    cfg = config.replace(seed=seed)
    ep.scenario = make_scenario(cfg, ep.world.arena)
    ep.config = cfg
    ep.reset()
    t1 = time.perf_counter()
    steps = 0
    while not (ep.arrived[0] or ep.truncated):
        ep.step()
        steps += 1
    return steps, time.perf_counter() - t1, t1 - t0


def _env_episode(env, seed: int, max_speed: float, dt: float) -> tuple[int, float, float]:
    """(environment steps, seconds in step() incl. the action, seconds in the reset)."""
    t0 = time.perf_counter()
    obs, _ = env.reset(options={"scenario_seed": seed})
    t1 = time.perf_counter()
    steps = 0
    done = False
    while not done:
        g = obs["goal"].astype(np.float64)
        d = float(np.hypot(*g))
        action = (g / max(d, 1e-9) * min(1.0, d / dt / max_speed)).astype(np.float32)
        obs, _, terminated, truncated, _ = env.step(action)
        done = terminated or truncated
        steps += 1
    return steps, time.perf_counter() - t1, t1 - t0


def _stats(values: list[float]) -> dict[str, float]:
    return {"min": min(values), "median": statistics.median(values), "max": max(values)}


def bench_env(args: argparse.Namespace) -> int:
    import gymnasium

    import scn_mujoco.envs  # noqa: F401  (registers the ids)

    if args.repeats < 3 or args.episodes < 1 or args.agents < 2:
        raise ConfigError("bench env needs --repeats >= 3, --episodes >= 1 and --agents >= 2")
    crowd = args.crowd
    n = args.agents
    env_id = {"atrium": "scn_mujoco/Atrium-v0", "hallway": "scn_mujoco/Hallway-v0"}.get(args.arena)
    if env_id is None:
        raise ConfigError(f"unknown arena {args.arena!r}; choose atrium or hallway")
    env = gymnasium.make(env_id, n_agents=n, crowd=crowd)  # validates the crowd names
    config = RunConfig(arena=args.arena, n_agents=n,
                       policies=("straight", *env.unwrapped.runner.config.policies[1:]),
                       robots=env.unwrapped.runner.config.robots)
    dt = config.dt
    seeds = list(range(args.seed, args.seed + args.episodes))
    episode = build_episode(config.replace(seed=seeds[0]))
    sim_rates, env_rates, overheads, sim_resets, env_resets = [], [], [], [], []
    counts = None
    for r in range(args.repeats):
        tot = {"sim": [0, 0.0, 0.0], "env": [0, 0.0, 0.0]}
        for j, s in enumerate(seeds):  # interleaved per episode, order alternating
            order = ("sim", "env") if (r + j) % 2 == 0 else ("env", "sim")
            for which in order:
                res = (_simulator_episode(episode, config, s) if which == "sim"
                       else _env_episode(env, s, ACTION_SPEED, dt))
                for k in range(3):
                    tot[which][k] += res[k]
        (s_steps, s_time, s_reset), (e_steps, e_time, e_reset) = tot["sim"], tot["env"]
        counts = (s_steps, e_steps)
        sim_rates.append(s_steps / s_time)
        env_rates.append(e_steps / e_time)
        overheads.append(sim_rates[-1] / env_rates[-1] - 1.0)
        sim_resets.append(s_reset / len(seeds))
        env_resets.append(e_reset / len(seeds))
        print(f"  repeat {r + 1}/{args.repeats}: simulator {sim_rates[-1]:7.1f} steps/s,"
              f" environment {env_rates[-1]:7.1f} steps/s, overhead {overheads[-1]:+.1%}")
    env.close()
    out = {
        "arena": args.arena, "agents": n, "crowd": crowd, "episodes": len(seeds),
        "seeds": [seeds[0], seeds[-1]], "repeats": args.repeats,
        "steps_per_pass": {"simulator": counts[0], "environment": counts[1]},
        "simulator_steps_per_s": _stats(sim_rates),
        "environment_steps_per_s": _stats(env_rates),
        "overhead": _stats(overheads),
        "overhead_aim": OVERHEAD_AIM,
        "reset_s": {"simulator": _stats(sim_resets), "environment": _stats(env_resets)},
        "cpu_count": os.cpu_count(),
    }
    med = out["overhead"]["median"]
    print(f"{args.arena}, {n} agents (robot + {crowd} crowd), {len(seeds)} episodes x"
          f" {args.repeats} repeats, interleaved:")
    print(f"  simulator control steps/s   min {min(sim_rates):7.1f}  median"
          f" {statistics.median(sim_rates):7.1f}  max {max(sim_rates):7.1f}")
    print(f"  environment steps/s         min {min(env_rates):7.1f}  median"
          f" {statistics.median(env_rates):7.1f}  max {max(env_rates):7.1f}")
    print(f"  environment overhead: median {med:+.1%} (min {min(overheads):+.1%}, max"
          f" {max(overheads):+.1%}); aim <= {OVERHEAD_AIM:.0%}:"
          f" {'met' if med <= OVERHEAD_AIM else 'missed'}")
    print(f"  reset: simulator {statistics.median(sim_resets) * 1e3:.1f} ms, environment"
          f" {statistics.median(env_resets) * 1e3:.1f} ms per episode (median; not in the rates)")
    if args.json:
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        write_json_atomic(args.json, out, what="benchmark report")
    return 0

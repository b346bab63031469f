"""ORCA crowds on the physical robots: share of episodes where every agent arrived, and contacts.

Runs ``--episodes`` seeded scenarios (seeds ``--seed`` .. ``--seed + episodes - 1``, the
paper's evaluation set-up: no variation, destinations opposite the starts) with every agent
driven by one shared ORCA instance, and reports the share of episodes in which every agent
arrived within the time limit, the contact events (one per touching pair and control step,
split robot-robot / robot-wall), the episodes with any contact, and the mean arrival time.
Writes the per-episode figures and the summary to ``--out`` (JSON).

Usage: python scripts/orca_crowds.py [--arena atrium] [--agents 4] [--episodes 100] [--seed 0]
       [--out reports/orca_atrium.json]
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

from scn_mujoco.arenas import make_arena
from scn_mujoco.controllers.orca import ORCA
from scn_mujoco.errors import ScnError
from scn_mujoco.io import write_json_atomic
from scn_mujoco.robots import load_robot
from scn_mujoco.scenarios import Variation, scenario_from_seed
from scn_mujoco.sim import simulate


def run(arena_name: str, n: int, episodes: int, seed: int, robot: str) -> dict:
    arena = make_arena(arena_name)
    robots = [load_robot(robot)] * n
    rows = []
    t0 = time.perf_counter()
    for s in range(seed, seed + episodes):
        sc = scenario_from_seed(arena, n, s, variation=Variation.none())
        orca = ORCA(arena)
        traj = simulate(sc, [orca] * n, robots)
        c = traj.contacts
        rows.append({
            "seed": s,
            "all_arrived": bool((traj.arrival_steps >= 0).all()),
            "arrived": int((traj.arrival_steps >= 0).sum()),
            "robot_robot_contacts": int((c[:, 2] >= 0).sum()),
            "robot_wall_contacts": int((c[:, 2] < 0).sum()),
            "steps": int(traj.positions.shape[0] - 1),
            "mean_arrival_s": float(traj.arrival_steps[traj.arrival_steps >= 0].mean() * traj.dt)
            if (traj.arrival_steps >= 0).any() else None,
        })
    wall = time.perf_counter() - t0
    rr = np.array([r["robot_robot_contacts"] for r in rows])
    rw = np.array([r["robot_wall_contacts"] for r in rows])
    times = [r["mean_arrival_s"] for r in rows if r["mean_arrival_s"] is not None]
    summary = {
        "arena": arena_name, "agents": n, "episodes": episodes,
        "seeds": [seed, seed + episodes - 1],
        "robot": robot, "policy": "orca (pyrvo 0.4.3, default ORCAParams)",
        "share_all_arrived": float(np.mean([r["all_arrived"] for r in rows])),
        "share_agents_arrived": float(sum(r["arrived"] for r in rows) / (n * episodes)),
        "robot_robot_contact_events": int(rr.sum()),
        "robot_wall_contact_events": int(rw.sum()),
        "episodes_with_contact": int(((rr + rw) > 0).sum()),
        "mean_arrival_s": float(np.mean(times)) if times else None,
        "wall_s": wall,
    }
    return {"summary": summary, "episodes": rows}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--arena", default="atrium")
    ap.add_argument("--agents", type=int, default=4)
    ap.add_argument("--episodes", type=int, default=100)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--robot", default="disc")
    ap.add_argument("--out", type=Path, default=Path("reports/orca_atrium.json"))
    a = ap.parse_args(argv)
    try:
        if a.episodes <= 0 or a.agents <= 0:
            raise ScnError("--episodes and --agents must be positive")
        result = run(a.arena, a.agents, a.episodes, a.seed, a.robot)
    except ScnError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    a.out.parent.mkdir(parents=True, exist_ok=True)
    write_json_atomic(a.out, result, what="ORCA report")
    print(json.dumps(result["summary"], indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""Contacts of the one-call control step vs the per-substep scan on seeded episodes.

Usage: python scripts/check_contact_scan.py [--episodes 100] [--agents 4]

For each arena, runs every seeded social-force episode twice (``Simulator`` as used, and with
``substep_scan=True``), and checks that positions, velocities, arrivals and robot-robot /
robot-wall contact rows are identical. Prints the counts; exits 1 on any difference.
"""

from __future__ import annotations

import argparse
import sys

import numpy as np

from scn_mujoco.arenas import ARENAS, make_arena
from scn_mujoco.controllers.social_force import SocialForce
from scn_mujoco.metrics import contact_events
from scn_mujoco.robots import load_robot
from scn_mujoco.scenarios import scenario_from_seed
from scn_mujoco.sim import Simulator
from scn_mujoco.world import World


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--episodes", type=int, default=100)
    p.add_argument("--agents", type=int, default=4)
    args = p.parse_args()
    bad = 0
    for name in ARENAS:
        arena = make_arena(name)
        n = args.agents
        scs = [scenario_from_seed(arena, n, s) for s in range(args.episodes)]
        world = World(arena, [load_robot("disc")] * n, scs[0].starts, scs[0].goals)
        rows = events = fast = steps = 0
        for sc in scs:
            sf = SocialForce(arena, list(sc.sf_params))
            sim = Simulator(world, [sf] * n, sc)
            a = sim.run()
            b = Simulator(world, [sf] * n, sc, substep_scan=True).run()
            same = all(np.array_equal(getattr(a, f), getattr(b, f))
                       for f in ("positions", "velocities", "contacts", "arrival_steps"))
            if not same:
                print(f"{name} seed {sc.seed}: DIFFERENT")
                bad += 1
            rows += len(a.contacts)
            events += contact_events(a.robot_robot_contacts())
            fast += sim.fast_steps
            steps += a.n_steps
        print(f"{name}, n={n}, {len(scs)} episodes: {'identical' if not bad else 'DIFFERENT'};"
              f" {rows} contact rows ({events} robot-robot events); {fast}/{steps} control steps"
              " in one mj_step call")
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())

"""The one-call control step (mj_step nstep, redone substep by substep on contact) records the
same contacts and trajectory as the per-substep scan. The 100-episode version of this check:
``python scripts/check_contact_scan.py``."""

from __future__ import annotations

import numpy as np
import pytest

from scn_mujoco.arenas import make_arena
from scn_mujoco.controllers.social_force import SocialForce
from scn_mujoco.robots import load_robot
from scn_mujoco.scenarios import scenario_from_seed
from scn_mujoco.sim import Simulator
from scn_mujoco.world import World


@pytest.mark.parametrize("arena_name", ["atrium", "hallway"])
def test_contacts_and_trajectories_equal_the_per_substep_scan(arena_name: str) -> None:
    arena = make_arena(arena_name)
    n = 4
    scs = [scenario_from_seed(arena, n, s) for s in range(12)]
    world = World(arena, [load_robot("disc")] * n, scs[0].starts, scs[0].goals)
    contact_rows = fast = steps = 0
    for sc in scs:
        sf = SocialForce(arena, list(sc.sf_params))
        sim = Simulator(world, [sf] * n, sc)
        a = sim.run()
        b = Simulator(world, [sf] * n, sc, substep_scan=True).run()
        np.testing.assert_array_equal(a.positions, b.positions)
        np.testing.assert_array_equal(a.velocities, b.velocities)
        np.testing.assert_array_equal(a.contacts, b.contacts)
        np.testing.assert_array_equal(a.arrival_steps, b.arrival_steps)
        contact_rows += len(a.contacts)
        fast += sim.fast_steps
        steps += a.n_steps
    assert contact_rows > 0  # the redo path ran
    assert 0.9 < fast / steps < 1.0

"""BatchRunner: reused MjData, shared model with per-episode collision switches, lanes."""

from __future__ import annotations

import numpy as np

from scn_mujoco.arenas import make_arena
from scn_mujoco.batch import BatchRunner, batch_runner, run_social_force_batch
from scn_mujoco.robots import load_robot
from scn_mujoco.scenarios import scenario_from_seed


def test_results_do_not_depend_on_lanes_or_on_what_ran_before() -> None:
    arena = make_arena("atrium")
    disc = load_robot("disc")
    scs = [scenario_from_seed(arena, 3, s) for s in range(7)]
    wide = BatchRunner(scs[0], disc, lanes=64).run(scs, max_steps=80)
    narrow_runner = BatchRunner(scs[0], disc, lanes=3)
    narrow = narrow_runner.run(scs, max_steps=80)
    again = narrow_runner.run(scs[::-1], max_steps=80)[::-1]  # data reused, other order
    assert any(len(np.flatnonzero(r.arrival_steps >= 0)) for r in wide)
    for a, b, c in zip(wide, narrow, again, strict=True):
        np.testing.assert_array_equal(a.positions, b.positions)
        np.testing.assert_array_equal(a.positions, c.positions)
        np.testing.assert_array_equal(a.arrival_steps, c.arrival_steps)
        assert a.robot_contact_steps == c.robot_contact_steps
    assert len(narrow_runner._datas) == 3  # one MjData per lane, kept
    # The model's collision switches are back to "all collidable" after a run.
    m = narrow_runner.world.model
    np.testing.assert_array_equal(m.geom_contype, narrow_runner._contype)


def test_run_social_force_batch_keeps_one_runner_per_world() -> None:
    arena = make_arena("hallway")
    disc = load_robot("disc")
    scs = [scenario_from_seed(arena, 2, s) for s in range(2)]
    first = run_social_force_batch(scs, disc, max_steps=10)
    runner = batch_runner(scs[0], disc)
    assert batch_runner(scs[1], disc) is runner
    second = run_social_force_batch(scs, disc, max_steps=10)
    for a, b in zip(first, second, strict=True):
        np.testing.assert_array_equal(a.positions, b.positions)


def test_replay_of_recorded_controls_reproduces_the_episode() -> None:
    arena = make_arena("atrium")
    disc = load_robot("disc")
    scs = [scenario_from_seed(arena, 4, s) for s in range(3)]
    runner = BatchRunner(scs[0], disc, lanes=2)
    plain = runner.run(scs)
    recorded = runner.run(scs, record_controls=True)
    for sc, p, r in zip(scs, plain, recorded, strict=True):
        np.testing.assert_array_equal(p.positions, r.positions)
        assert p.controls is None and r.controls.shape == (r.n_steps, runner.world.model.nu)
        assert r.switch_keys[0] == 0 and r.switch_keys[-1] > 0  # someone arrived before the end
        np.testing.assert_array_equal(runner.replay(sc, r), r.positions[-1])

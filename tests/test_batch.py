"""BatchRunner: reused MjData, shared model with per-episode collision switches, lanes,
exploration."""

from __future__ import annotations

import numpy as np
import pytest

from scn_mujoco.arenas import make_arena
from scn_mujoco.batch import BatchRunner, batch_runner, run_social_force_batch
from scn_mujoco.constants import ACTION_SPEED, DT, T_F
from scn_mujoco.controllers.scn import action_offsets
from scn_mujoco.errors import ConfigError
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


def test_exploration_commands_the_planner_candidates_and_does_not_depend_on_lanes() -> None:
    arena = make_arena("atrium")
    disc = load_robot("disc")
    scs = [scenario_from_seed(arena, 4, s) for s in range(6)]
    plain = BatchRunner(scs[0], disc).run(scs, max_steps=60)
    zero = BatchRunner(scs[0], disc).run(scs, max_steps=60, explore=0.0)
    wide = BatchRunner(scs[0], disc, lanes=64).run(scs, max_steps=60, explore=0.2)
    narrow = BatchRunner(scs[0], disc, lanes=2).run(scs, max_steps=60, explore=0.2)
    headings, _ = action_offsets()
    errors = []
    for p, z, w, nr, s in zip(plain, zero, wide, narrow, scs, strict=True):
        assert p.explore_starts is None and z.explore_starts is None
        np.testing.assert_array_equal(p.positions, z.positions)  # explore 0: plain social force
        np.testing.assert_array_equal(w.positions, nr.positions)
        np.testing.assert_array_equal(w.explore_starts, nr.explore_starts)
        assert w.explore_starts.shape == (w.n_steps, 4)
        for k, a in zip(*np.nonzero(w.explore_starts), strict=True):
            assert not w.explore_starts[k + 1 : k + T_F, a].any()  # one exploration at a time
            assert not 0 <= w.arrival_steps[a] <= k  # arrived agents never explore
            if k + T_F > w.n_steps or k < w.arrival_steps[a] <= k + T_F:
                continue
            # After the first step (the velocity step-change), the commanded velocity holds.
            d = w.positions[k + T_F, a] - w.positions[k + 1, a]
            to_goal = s.goals[a] - w.positions[k, a]
            rel = np.arctan2(d[1], d[0]) - np.arctan2(to_goal[1], to_goal[0])
            rel = (rel + np.pi) % (2 * np.pi) - np.pi
            speed = min(ACTION_SPEED, s.sf_params[a].v_max)
            errors.append((np.min(np.abs(rel - headings)),
                           abs(np.linalg.norm(d) / ((T_F - 1) * DT) - speed)))
    assert len(errors) > 50
    errors = np.array(errors)
    # Contacts may push an exploring disc; nearly all hold their command within 0.01 rad and
    # 0.01 m/s.
    assert np.mean((errors[:, 0] < 1e-2) & (errors[:, 1] < 1e-2)) > 0.9
    assert any(not np.array_equal(p.positions, w.positions)
               for p, w in zip(plain, wide, strict=True))


def test_exploration_probability_is_checked() -> None:
    arena = make_arena("atrium")
    sc = scenario_from_seed(arena, 2, 0)
    for bad in (-0.1, 1.5, float("nan")):
        with pytest.raises(ConfigError, match="exploration probability"):
            run_social_force_batch([sc], load_robot("disc"), max_steps=2, explore=bad)


def test_forced_branches_share_the_past_and_execute_their_candidate() -> None:
    arena = make_arena("atrium")
    disc = load_robot("disc")
    sc = scenario_from_seed(arena, 4, 3)
    plain = run_social_force_batch([sc], disc, max_steps=40)[0]
    k, a = 12, 2
    forced = [(k, a, j) for j in (0, 15, 30)]
    runs = BatchRunner(sc, disc, lanes=2).run([sc] * 3, max_steps=40, forced=forced)
    headings, _ = action_offsets()
    ends = []
    for (_, _, j), r in zip(forced, runs, strict=True):
        np.testing.assert_array_equal(r.positions[: k + 1], plain.positions[: k + 1])
        assert r.explore_starts.sum() == 1 and r.explore_starts[k, a]
        d = r.positions[k + T_F, a] - r.positions[k + 1, a]
        to_goal = sc.goals[a] - r.positions[k, a]
        rel = np.arctan2(d[1], d[0]) - np.arctan2(to_goal[1], to_goal[0])
        assert abs((rel - headings[j] + np.pi) % (2 * np.pi) - np.pi) < 1e-2
        ends.append(r.positions[k + T_F, a])
    assert np.linalg.norm(ends[0] - ends[2]) > 0.5  # right and left of the goal direction
    with pytest.raises(ConfigError, match="not both"):
        run_social_force_batch([sc], disc, max_steps=5, explore=0.1, forced=[(1, 0, 0)])
    with pytest.raises(ConfigError, match="outside"):
        run_social_force_batch([sc], disc, max_steps=5, forced=[(1, 0, 31)])
    with pytest.raises(ConfigError, match="forced actions for"):
        run_social_force_batch([sc], disc, max_steps=5, forced=[(1, 0, 0)] * 2)

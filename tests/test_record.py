"""Rerun recordings: entities written, braid counts, planner diagnostics, atomic output."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import rerun as rr

from scn_mujoco.arenas import make_arena
from scn_mujoco.errors import ScnError
from scn_mujoco.record import _braid_words, write_recording
from scn_mujoco.trajectory import Trajectory

T = 20


def crossing_trajectory(extras: dict | None = None) -> Trajectory:
    """Agent 0 walks up x = 0 while agent 1 walks from x = 2.1 to x = -1.9 along y = -1.

    In agent 0's frame (y-axis up, x-axis = world x) agent 1's strand starts on the right and
    crosses agent 0's between steps 10 and 11, where agent 0 (the left strand) has the larger
    y: sigma_1.
    """
    s = np.linspace(0.0, 1.0, T + 1)
    a0 = np.stack([np.zeros_like(s), -3.0 + 6.0 * s], axis=1)
    a1 = np.stack([2.1 - 4.0 * s, np.full_like(s, -1.0)], axis=1)
    positions = np.stack([a0, a1], axis=1)
    return Trajectory(
        positions=positions,
        velocities=np.gradient(positions, 0.2, axis=0),
        starts=positions[0].copy(),
        goals=positions[-1].copy(),
        dt=0.2,
        arrival_steps=np.array([T, T]),
        policies=["scn", "sf"],
        contacts=np.array([[10.0, 0.0, 1.0, 0.004], [12.0, 1.0, -1.0, 0.001]]),
        arena="atrium",
        goal_radius=0.3,
        radii=np.array([0.25, 0.3]),
        outline=make_arena("atrium").outline(),
        seed=0,
        robots=["disc", "disc"],
        extras=extras or {},
    )


def scn_like_extras(traj: Trajectory) -> dict[str, np.ndarray]:
    """Per-step arrays shaped like the SCN planner's ``last_info`` (NaN during warm-up)."""
    rng = np.random.default_rng(0)
    warm = 5
    entropy = np.r_[np.full(warm, np.nan), rng.random(T - warm)]
    chosen = np.r_[np.full(warm, np.nan), rng.integers(0, 31, T - warm)]
    cost = rng.random((T, 31))
    cost[:warm] = np.nan
    free = (rng.random((T, 31)) > 0.3).astype(float)
    paths = traj.positions[:T, 0, None, None, :] + rng.normal(size=(T, 31, 3, 2))
    paths[:warm] = np.nan
    return {"entropy": entropy, "chosen_action": chosen, "cost_E": cost, "cost_H": cost,
            "collision_free": free, "candidate_paths": paths}


def read_entities(path: Path) -> dict[str, list]:
    """Entity path -> its chunks' record batches, read back with rerun's RRD reader."""
    out: dict[str, list] = {}
    for chunk in rr.chunk.RrdReader(path).stream():
        out.setdefault(chunk.entity_path, []).append(chunk.to_record_batch())
    return out


def series_values(batches: list, column: str = "Scalars:scalars") -> tuple[list, list]:
    steps, values = [], []
    for b in batches:
        if column in b.schema.names:
            steps += b.column("step").to_pylist()
            values += [v[0] for v in b.column(column).to_pylist()]
    order = np.argsort(steps)
    return list(np.array(steps)[order]), list(np.array(values)[order])


def test_recording_has_agents_goals_trails_contacts_and_braids(tmp_path: Path) -> None:
    traj = crossing_trajectory()
    path = tmp_path / "deep" / "run.rrd"
    write_recording(traj, path)
    assert path.stat().st_size > 0
    assert sorted(p.name for p in path.parent.iterdir()) == ["run.rrd"]  # temp renamed away
    ents = read_entities(path)
    for name in ("/agents", "/agents/0/trail", "/agents/1/speed", "/arena/goals",
                 "/arena/walls", "/arena/starts", "/contacts", "/contacts/log",
                 "/braid/0/crossings", "/braid/0/word", "/braid/1/crossings"):
        assert name in ents, f"{name} missing from {sorted(ents)}"
    steps, counts = series_values(ents["/braid/0/crossings"])
    assert steps == list(range(T + 1))
    assert counts[:11] == [0.0] * 11 and counts[11:] == [1.0] * (T - 10)
    texts = [t for b in ents["/braid/0/word"] if "TextLog:text" in b.schema.names
             for t in b.column("TextLog:text").to_pylist()]
    assert texts == [["e"], ["s1"]] or texts == ["e", "s1"]


def test_braid_words_per_prefix() -> None:
    words = _braid_words(crossing_trajectory(), 0)
    assert len(words) == T + 1
    assert words[10] == () and words[11] == (1,) and words[-1] == (1,)


def test_coincident_projection_steps_are_skipped() -> None:
    traj = crossing_trajectory()
    traj.positions[3, 1, 0] = 0.0  # agent 1 on agent 0's x at sample 3: braid undefined there
    words = _braid_words(traj, 0)
    assert words[2] == () and words[3] is None and words[-1] is None


def test_planner_diagnostics_are_logged_when_present(tmp_path: Path) -> None:
    traj = crossing_trajectory()
    traj.extras = scn_like_extras(traj)
    path = tmp_path / "scn.rrd"
    write_recording(traj, path)
    ents = read_entities(path)
    for name in ("/planner/entropy", "/planner/chosen_action", "/planner/cost_E",
                 "/planner/cost_H", "/planner/collision_free", "/planner/candidates"):
        assert name in ents, f"{name} missing from {sorted(ents)}"
    steps, values = series_values(ents["/planner/entropy"])
    assert steps == list(range(5, T))  # NaN warm-up steps skipped
    np.testing.assert_allclose(values, traj.extras["entropy"][5:])


def test_missing_extras_are_skipped(tmp_path: Path) -> None:
    path = tmp_path / "sf.rrd"
    write_recording(crossing_trajectory(), path)
    assert not any(e.startswith("/planner") for e in read_entities(path))


def test_unwritable_path_raises_and_leaves_nothing(tmp_path: Path) -> None:
    blocker = tmp_path / "file"
    blocker.write_text("not a folder")
    with pytest.raises(ScnError, match="cannot write recording"):
        write_recording(crossing_trajectory(), blocker / "run.rrd")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["file"]

"""Offscreen rendering: frame timing, replay poses, mp4 output, GL checks, renderer lifetime."""

from __future__ import annotations

import dataclasses
import os
import subprocess
import sys
from pathlib import Path

import imageio.v2 as iio
import mujoco
import numpy as np
import pytest

from scn_mujoco import render
from scn_mujoco.arenas import make_arena
from scn_mujoco.errors import RenderError
from scn_mujoco.offscreen import OffscreenRenderer
from scn_mujoco.policies import make_policies
from scn_mujoco.render import Replay, check_gl, frame_times, interpolate_positions, write_video
from scn_mujoco.robots import load_robot
from scn_mujoco.scenarios import scenario_from_seed
from scn_mujoco.sim import Simulator
from scn_mujoco.trajectory import Trajectory
from scn_mujoco.world import World

STEPS = 10
W, H = 160, 120


@pytest.fixture(scope="module")
def hallway_run() -> tuple[Trajectory, World]:
    """A 2-agent hallway run of 10 control steps (2 s), social force."""
    arena = make_arena("hallway")
    scenario = scenario_from_seed(arena, 2, 3)
    robots = [load_robot("disc")] * 2
    world = World(arena, robots, scenario.starts, scenario.goals)
    policies = make_policies(["sf", "sf"], scenario, robots)
    traj = Simulator(world, policies, scenario, max_steps=STEPS).run()
    assert traj.n_steps == STEPS
    return traj, world


def test_frame_times_real_time_by_default() -> None:
    t = frame_times(10, 0.2, 25.0)
    assert len(t) == 51  # 2 s at 25 fps, both ends included
    assert t[0] == 0.0 and t[-1] == pytest.approx(2.0)
    assert len(frame_times(10, 0.2, 25.0, speed=2.0)) == 26
    assert len(frame_times(10, 0.2, 7.0)) == 15  # floor(14) + 1
    with pytest.raises(RenderError):
        frame_times(10, 0.2, 0.0)


def test_interpolation_between_control_steps() -> None:
    pos = np.array([[[0.0, 0.0]], [[1.0, 2.0]], [[3.0, 2.0]]])
    np.testing.assert_allclose(interpolate_positions(pos, 0.2, 0.1), [[0.5, 1.0]])
    np.testing.assert_allclose(interpolate_positions(pos, 0.2, 0.3), [[2.0, 2.0]])
    np.testing.assert_allclose(interpolate_positions(pos, 0.2, 9.0), [[3.0, 2.0]])  # clamped


def test_replay_poses_bases_at_recorded_positions(hallway_run) -> None:
    traj, world = hallway_run
    with Replay(traj, world, width=W, height=H) as replay:
        for k in (0, 4, STEPS):
            replay.pose(k * traj.dt)
            np.testing.assert_allclose(replay.data.xpos[world.index.body, :2], traj.positions[k],
                                       atol=1e-9)
        assert not replay.closed
    assert replay.closed
    with pytest.raises(RenderError, match="closed"):
        replay.render(0.0)


def test_video_frame_count_content_and_colours(hallway_run, tmp_path: Path) -> None:
    traj, world = hallway_run
    path = tmp_path / "sub" / "run.mp4"
    stats = write_video(traj, world, path, width=W, height=H)
    expected = int(STEPS * traj.dt * render.DEFAULT_FPS) + 1
    assert stats["frames"] == expected and stats["fps"] == render.DEFAULT_FPS
    assert (stats["width"], stats["height"]) == (W, H) and stats["render_fps"] > 0
    assert sorted(p.name for p in path.parent.iterdir()) == ["run.mp4"]  # no temp left
    reader = iio.get_reader(path)
    try:
        frames = [f for f in reader]
        assert reader.get_meta_data()["fps"] == pytest.approx(render.DEFAULT_FPS)
    finally:
        reader.close()
    assert len(frames) == expected
    first = frames[0]
    assert first.shape == (H, W, 3)
    assert first.mean() > 60  # lit floor, not a black frame
    # Every agent's colour appears (its top face), within H.264's colour error.
    for colour in world.colours[:, :3] * 255:
        close = np.abs(first.astype(float) - colour).max(axis=2) < 40
        assert close.sum() >= 5, f"agent colour {colour} not found"
    # The agents move: the last frame differs from the first.
    assert np.abs(frames[-1].astype(float) - first).mean() > 0.5


def test_odd_size_and_perspective_camera(hallway_run, tmp_path: Path) -> None:
    traj, world = hallway_run
    short = dataclasses.replace(traj, positions=traj.positions[:2],
                                velocities=traj.velocities[:2])
    path = tmp_path / "odd.mp4"
    stats = write_video(short, world, path, width=81, height=61, camera="perspective", fps=5)
    assert stats["frames"] == 2
    reader = iio.get_reader(path)
    try:
        frame = reader.get_data(0)
    finally:
        reader.close()
    assert frame.shape == (62, 82, 3)  # padded to even for yuv420p
    with Replay(short, world, width=81, height=61, camera="perspective") as replay:
        upright = replay.render(0.0).astype(float)
    # Upright (ffmpeg flipped the bottom-up frames), padded at the bottom and the right edge.
    err = np.abs(frame[:61, :81].astype(float) - upright).mean()
    assert err < 4.0 < np.abs(frame[:61, :81].astype(float) - upright[::-1]).mean()
    np.testing.assert_allclose(frame[61].astype(float), frame[60].astype(float), atol=12)


def test_video_frames_are_upright_and_match_the_replay(hallway_run, tmp_path: Path) -> None:
    traj, world = hallway_run
    path = tmp_path / "v.mp4"
    write_video(traj, world, path, width=W, height=H, fps=5, labels=False, trail_steps=0)
    reader = iio.get_reader(path)
    try:
        frames = [f.astype(float) for f in reader]
    finally:
        reader.close()
    moved = 0.0
    with Replay(traj, world, width=W, height=H, labels=False, trail_steps=0) as replay:
        for j in (0, len(frames) - 1):
            want = replay.render(j / 5.0).astype(float)
            assert np.abs(frames[j] - want).mean() < 3.0
            for colour in world.colours[:, :3] * 255:  # each agent where the replay drew it
                ys, _ = np.nonzero(np.abs(want - colour).max(axis=2) < 30)
                yv, _ = np.nonzero(np.abs(frames[j] - colour).max(axis=2) < 40)
                assert ys.size >= 5 and yv.size >= 5
                assert abs(yv.mean() - ys.mean()) < 1.5
                moved = max(moved, abs((H - 1 - ys.mean()) - ys.mean()))
    assert moved > 6.0  # some agent is off the middle row, so a flipped video would fail above


def test_unknown_camera_is_rejected(hallway_run) -> None:
    traj, world = hallway_run
    with pytest.raises(RenderError, match="top, perspective"):
        Replay(traj, world, camera="side")


def test_renderer_is_closed_after_write_and_after_errors(hallway_run, tmp_path: Path,
                                                         monkeypatch) -> None:
    traj, world = hallway_run
    made: list[OffscreenRenderer] = []
    closed: list[OffscreenRenderer] = []

    class Tracking(OffscreenRenderer):
        def __init__(self, *args, **kwargs) -> None:
            super().__init__(*args, **kwargs)
            made.append(self)

        def close(self) -> None:
            if self not in closed:
                closed.append(self)
            super().close()

    monkeypatch.setattr(render, "OffscreenRenderer", Tracking)
    write_video(traj, world, tmp_path / "ok.mp4", width=W, height=H, fps=5)
    assert len(made) == 1 and closed == made

    def failing_overlay(scene: mujoco.MjvScene, t: float) -> None:
        if t > 0.5:
            raise RenderError("overlay failed")

    target = tmp_path / "bad.mp4"
    with pytest.raises(RenderError, match="overlay failed"):
        write_video(traj, world, target, width=W, height=H, fps=5, overlay=failing_overlay)
    assert len(made) == 2 and closed == made
    assert not target.exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["ok.mp4"]  # no half-written file


def test_check_gl_ok() -> None:
    assert check_gl() == render.gl_platform()


def test_check_gl_names_packages_when_context_fails(monkeypatch) -> None:
    def broken(*args, **kwargs):
        raise ImportError("libEGL.so.1: cannot open shared object file")

    monkeypatch.setenv("MUJOCO_GL", "egl")
    monkeypatch.setattr(render.mujoco, "Renderer", broken)
    with pytest.raises(RenderError) as info:
        check_gl()
    msg = str(info.value)
    assert "MUJOCO_GL=egl" in msg and "libEGL.so.1" in msg
    assert "apt-get install libegl1 libopengl0 libegl-mesa0 libgl1-mesa-dri" in msg
    assert "libosmesa6" in msg  # the alternative
    assert "\n" not in msg


def test_check_gl_rejects_unknown_platform(monkeypatch) -> None:
    monkeypatch.setenv("MUJOCO_GL", "bogus")
    with pytest.raises(RenderError, match="MUJOCO_GL='bogus' is not an offscreen GL platform"):
        check_gl()


def test_cli_video_without_gl_exits_2_and_writes_nothing(tmp_path: Path) -> None:
    out = tmp_path / "out"
    env = {**os.environ, "MUJOCO_GL": "disable"}
    env.pop("PYOPENGL_PLATFORM", None)
    proc = subprocess.run(
        [sys.executable, "-m", "scn_mujoco.cli", "run", "--arena", "hallway", "--agents", "2",
         "--max-steps", "2", "--video", str(out / "v.mp4"), "--out", str(out)],
        capture_output=True, text=True, env=env, timeout=120,
    )
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("scn-mujoco: error:")
    assert "MUJOCO_GL" in lines[0] and "libegl1" in lines[0]
    assert not out.exists()


def test_demo_writes_video_recording_metrics_and_trajectory(tmp_path: Path, capsys) -> None:
    from scn_mujoco.cli import main

    out = tmp_path / "demo"
    code = main(["demo", "--out", str(out), "--policy", "sf", "--size", "160x120", "--fps", "5",
                 "--seed", "1"])
    assert code == 0
    names = sorted(p.name for p in out.iterdir())
    assert names == ["metrics.json", "run.rrd", "trajectory.npz", "video.mp4"]
    traj = Trajectory.load(out / "trajectory.npz")
    assert traj.arena == "atrium" and traj.n_agents == 4
    reader = iio.get_reader(out / "video.mp4")
    try:
        assert reader.count_frames() == int(traj.n_steps * traj.dt * 5 + 1e-9) + 1
    finally:
        reader.close()
    assert str(out / "run.rrd") in capsys.readouterr().out


def test_robot_with_only_hidden_group_geoms_is_drawn(tmp_path: Path) -> None:
    xml = tmp_path / "ghost.xml"
    xml.write_text("""
<mujoco model="ghost"><worldbody><body name="b" pos="0 0 0.15">
  <joint name="x" type="slide" axis="1 0 0"/><joint name="y" type="slide" axis="0 1 0"/>
  <joint name="z" type="hinge" axis="0 0 1"/>
  <geom name="c" type="cylinder" size="0.3 0.1" mass="10" group="3" rgba="0.9 0.1 0.9 1"/>
</body></worldbody>
<actuator><motor joint="x"/><motor joint="y"/></actuator></mujoco>""")
    arena = make_arena("hallway")
    robot = load_robot(xml)
    world = World(arena, [robot], np.array([[0.0, 0.0]]), np.array([[3.0, 0.0]]))
    scenario = dataclasses.replace(scenario_from_seed(arena, 1, 0), starts=world.starts,
                                   goals=world.goals)
    traj = Simulator(world, make_policies(["sf"], scenario, [robot]), scenario,
                     max_steps=1).run()
    with Replay(traj, world, width=W, height=H, labels=False) as replay:
        frame = replay.render(0.0).astype(float)
    magenta = np.abs(frame - [230, 25, 230]).max(axis=2) < 50
    assert magenta.sum() >= 5

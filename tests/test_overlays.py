"""Scene overlays: built-ins and user overlays through one list; trails, labels, dimming drawn."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import mujoco
import numpy as np
import pytest

from scn_mujoco.arenas import make_arena
from scn_mujoco.errors import RenderError
from scn_mujoco.overlays import ArrivedDimming, Labels, Trails, add_geom
from scn_mujoco.policies import make_policies
from scn_mujoco.render import Replay
from scn_mujoco.robots import load_robot
from scn_mujoco.scenarios import scenario_from_seed
from scn_mujoco.sim import Simulator
from scn_mujoco.trajectory import Trajectory
from scn_mujoco.world import World

STEPS = 10
W, H = 320, 240  # wide enough for labels (MIN_LABEL_WIDTH)
NONE = {"trail_steps": 0, "labels": False, "dim_arrived": False}


@pytest.fixture(scope="module")
def run() -> tuple[Trajectory, World]:
    """A 2-agent hallway run of 10 control steps (2 s), social force."""
    arena = make_arena("hallway")
    scenario = scenario_from_seed(arena, 2, 3)
    robots = [load_robot("disc")] * 2
    world = World(arena, robots, scenario.starts, scenario.goals)
    traj = Simulator(world, make_policies(["sf", "sf"], scenario, robots), scenario,
                     max_steps=STEPS).run()
    return traj, world


def frame(traj: Trajectory, world: World, t: float, **kwargs) -> np.ndarray:
    with Replay(traj, world, width=W, height=H, **kwargs) as replay:
        return replay.render(t).astype(float)


def near(img: np.ndarray, rgb: np.ndarray, tol: float = 30.0) -> np.ndarray:
    return np.abs(img - np.asarray(rgb)[:3] * 255).max(axis=2) < tol


class Square:
    """A user overlay: a flat magenta box at (x, y) on the floor; records its calls."""

    def __init__(self, xy: tuple[float, float], calls: list) -> None:
        self.xy, self.calls = xy, calls

    def __call__(self, scene: mujoco.MjvScene, t: float) -> None:
        self.calls.append(("square", t, scene.ngeom))
        geom = add_geom(scene)
        mujoco.mjv_initGeom(geom, int(mujoco.mjtGeom.mjGEOM_BOX), np.array([0.4, 0.4, 0.01]),
                            np.array([*self.xy, 0.02]), np.eye(3).ravel(),
                            np.array([1.0, 0.0, 1.0, 1.0], dtype=np.float32))


def test_builtins_and_user_overlays_share_one_ordered_list(run) -> None:
    traj, world = run
    calls: list = []
    user = Square((0.0, 1.0), calls)
    with Replay(traj, world, width=W, height=H, overlay=user) as replay:
        assert [type(o) for o in replay.overlays] == [ArrivedDimming, Trails, Labels, Square]
    with Replay(traj, world, width=W, height=H, overlay=[user, user], **NONE) as replay:
        assert replay.overlays == [user, user]  # built-ins off: only the user's, in order
        replay.render(1.0)
        n0 = calls[0][2]
        assert calls == [("square", 1.0, n0), ("square", 1.0, n0 + 1)]
    with pytest.raises(RenderError, match="callable"):
        Replay(traj, world, width=W, height=H, overlay=[user, 3])


def test_user_overlay_pixels_change_only_where_it_draws(run) -> None:
    traj, world = run
    bare = frame(traj, world, 1.0, **NONE)
    with Replay(traj, world, width=W, height=H, overlay=Square((0.0, 1.0), []),
                **NONE) as replay:
        drawn = replay.render(1.0).astype(float)
        mujoco.mj_forward(replay.model, replay.data)
    changed = np.abs(drawn - bare).max(axis=2) > 30
    magenta = near(drawn, np.array([1.0, 0.0, 1.0]), 60)
    assert magenta.sum() >= 50 and not near(bare, np.array([1.0, 0.0, 1.0]), 60).any()
    # Every changed pixel belongs to the square (or its anti-aliased-free edge): the built-ins
    # are off, so the user overlay is the only thing added.
    ys, xs = np.nonzero(changed)
    my, mx = np.nonzero(magenta)
    assert ys.min() >= my.min() - 1 and ys.max() <= my.max() + 1
    assert xs.min() >= mx.min() - 1 and xs.max() <= mx.max() + 1


def test_trails_are_drawn_in_each_agents_colours(run) -> None:
    traj, world = run
    t = STEPS * traj.dt
    with_trails = frame(traj, world, t, labels=False, dim_arrived=False)
    without = frame(traj, world, t, **NONE)
    for colour in world.colours:
        extra = near(with_trails, colour, 40).sum() - near(without, colour, 40).sum()
        assert extra >= 5, f"no trail pixels of colour {colour}"


def test_trail_lines_join_the_recorded_positions(run) -> None:
    traj, world = run
    t = 6.5 * traj.dt  # between control steps 6 and 7
    with Replay(traj, world, width=W, height=H, **NONE) as replay:
        trails = Trails(replay, 4)
        replay.pose(t)
        r = replay.renderer
        r.update_scene(replay.data, replay.camera_id, scene_option=replay.option)
        n0 = r.scene.ngeom
        trails(r.scene, t)
        geoms = [r.scene.geoms[g] for g in range(n0, r.scene.ngeom)]
        xy = replay.xy.copy()
    n = traj.n_agents
    assert len(geoms) == n * 5  # segments 2-5 whole, then 6 -> 6.5
    for g in geoms:
        assert g.type == int(mujoco.mjtGeom.mjGEOM_LINE)
    for i in range(n):
        ends = [traj.positions[k, i] for k in range(2, 7)] + [xy[i]]
        for s, g in enumerate(geoms[5 * i : 5 * (i + 1)]):
            start = np.asarray(g.pos[:2], float)
            end = start + g.size[2] * np.asarray(g.mat, float).reshape(3, 3)[:2, 2]
            np.testing.assert_allclose(start, ends[s], atol=1e-5)
            np.testing.assert_allclose(end, ends[s + 1], atol=1e-5)
            np.testing.assert_allclose(g.rgba, trails.rgba[i, s], atol=1e-6)
    # The newest segment has the agent's own colour, the oldest a quarter of it.
    np.testing.assert_allclose(trails.rgba[:, -1], world.colours, atol=1e-6)


def test_labels_are_drawn(run) -> None:
    traj, world = run
    with_labels = frame(traj, world, 1.0, trail_steps=0, dim_arrived=False)
    without = frame(traj, world, 1.0, **NONE)
    dark = np.array([0.05, 0.05, 0.05])
    # Text pixels (the labels' near-black glyphs) appear away from the dark walls.
    assert near(with_labels, dark, 25).sum() - near(without, dark, 25).sum() >= 30
    with Replay(traj, world, width=W - 1, height=H) as replay:  # narrower than MIN_LABEL_WIDTH
        assert not any(isinstance(o, Labels) for o in replay.overlays)


class MujocoLabels:
    """The old way: the same strings as label geoms at the same anchors, drawn by MuJoCo."""

    def __init__(self, labels: Labels) -> None:
        self.labels = labels

    def __call__(self, scene: mujoco.MjvScene, t: float) -> None:
        for anchor, text in zip(self.labels.anchors.copy(), self.labels.text(t), strict=True):
            geom = add_geom(scene)
            mujoco.mjv_initGeom(geom, int(mujoco.mjtGeom.mjGEOM_LABEL), np.zeros(3), anchor,
                                np.eye(3).ravel(), np.ones(4, dtype=np.float32))
            geom.label = text


@pytest.mark.parametrize("camera", ["top", "perspective"])
def test_painted_labels_match_mujocos_own_label_text(run, camera: str) -> None:
    traj, world = run
    for t in (0.0, 1.0, STEPS * traj.dt):
        with Replay(traj, world, width=W, height=H, camera=camera, trail_steps=0,
                    dim_arrived=False) as replay:
            labels = replay.overlays[0]
            assert isinstance(labels, Labels)
            painted = replay.render(t)
            bottom_up = replay.render_bottom_up(t)[::-1].copy()
            # The same frame drawn by MuJoCo: the label geoms at this frame's anchors.
            replay.overlays = [MujocoLabels(labels)]
            drawn = replay.render(t)
            replay.overlays = []
            bare = replay.render(t)
        text = np.any(drawn != bare, axis=2)
        assert text.sum() >= 100  # every string drawn, outline and glyphs
        wrong = np.any(painted != drawn, axis=2)
        assert wrong.sum() <= 0.01 * text.sum(), (t, wrong.sum(), text.sum())
        np.testing.assert_array_equal(bottom_up, painted)


def test_arrived_agents_are_dimmed(run) -> None:
    traj, world = run
    arrived = dataclasses.replace(traj, arrival_steps=np.array([0, -1]))  # agent 0 at t = 0
    lit = frame(arrived, world, 0.4, trail_steps=0, labels=False, dim_arrived=False)
    dim = frame(arrived, world, 0.4, trail_steps=0, labels=False)
    c0, c1 = world.colours[0], world.colours[1]
    assert near(lit, c0).sum() >= 20 and near(dim, c0).sum() == 0
    assert near(dim, c1).sum() == near(lit, c1).sum()  # agent 1 has not arrived
    faded = 0.45 * np.asarray(c0[:3]) + 0.55 * np.array([0.9, 0.9, 0.87])
    assert near(dim, faded, 40).sum() > near(lit, faded, 40).sum()


def test_readme_overlay_snippet_runs() -> None:
    """The README's user overlay, executed as written there: its ring is in the frame."""
    text = (Path(__file__).resolve().parents[1] / "README.md").read_text()
    start = text.index("```python\n# my_overlay_readme.py")
    code = text[start + len("```python\n"): text.index("```", start + 10)]
    namespace: dict = {"__name__": "readme_overlay"}
    exec(compile(code, "README.md", "exec"), namespace)  # noqa: S102  (the README's own code)
    frame = namespace["frame"].astype(float)
    assert frame.shape == (480, 640, 3)
    assert near(frame, np.array([1.0, 0.0, 1.0]), 60).sum() >= 100

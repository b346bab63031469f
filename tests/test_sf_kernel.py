"""The compiled single-scene social force equals the numpy reference bit for bit."""

from __future__ import annotations

import numpy as np
import pytest

from scn_mujoco.arenas import make_arena
from scn_mujoco.controllers.base import Observation
from scn_mujoco.controllers.social_force import (
    SocialForce,
    SocialForceParams,
    capped_velocity,
    scene_kernel,
    social_accelerations,
    stack_params,
)


def _bits(a: np.ndarray) -> np.ndarray:
    """The float64 bit patterns (so that -0.0 and 0.0 differ)."""
    return np.ascontiguousarray(a, dtype=np.float64).view(np.int64)


def _scene(rng: np.random.Generator, arena_name: str, n: int, trial: int):  # noqa: ANN202
    arena = make_arena(arena_name)
    if arena_name == "atrium":
        ang = rng.uniform(0, 2 * np.pi, n)
        rad = rng.uniform(0, arena.radius - 0.05, n)
        pos = np.stack([rad * np.cos(ang), rad * np.sin(ang)], axis=1)
    else:
        pos = np.stack([rng.uniform(-arena.length / 2 + 0.05, arena.length / 2 - 0.05, n),
                        rng.uniform(-arena.width / 2 + 0.05, arena.width / 2 - 0.05, n)], axis=1)
    vel = rng.normal(0.0, 1.0, (n, 2)) * (rng.random((n, 1)) < 0.8)  # some at rest
    goals = -pos + rng.normal(0.0, 0.2, (n, 2))
    if trial % 4 == 0:
        pos[0] = goals[0]  # an agent exactly on its goal (to_goal = 0)
    if trial % 7 == 0 and n > 1:
        pos[1] = pos[0] + rng.normal(0.0, 1e-3, 2)  # two nearly coincident agents
    params = stack_params([SocialForceParams().perturbed(rng, 0.15) for _ in range(n)])
    ignore = (rng.random(n) < 0.4) if trial % 2 else np.zeros(n, dtype=bool)
    return arena, pos, vel, goals, params, ignore


@pytest.mark.parametrize("arena_name", ["atrium", "hallway"])
@pytest.mark.parametrize("n", [1, 2, 3, 4, 5, 6, 8, 9, 13])
def test_kernel_equals_numpy_bit_for_bit(arena_name: str, n: int) -> None:
    rng = np.random.default_rng(1000 * n + len(arena_name))
    dt = 0.2
    for trial in range(60):
        arena, pos, vel, goals, params, ignore = _scene(rng, arena_name, n, trial)
        kernel = scene_kernel(arena, params)
        assert kernel is not None
        agents = np.flatnonzero(rng.random(n) < 0.75).astype(np.int64)
        masses = rng.uniform(5.0, 40.0, n)
        out = kernel.step(pos, vel, goals, ignore, agents, masses, dt)
        acc = social_accelerations(pos, vel, goals, params, arena, ignore=ignore)
        v_next = capped_velocity(vel[agents], acc[agents], dt, params["v_max"][agents])
        force = masses[agents, None] * (v_next - vel[agents]) / dt
        assert np.array_equal(kernel.acc, acc)
        assert np.array_equal(_bits(kernel.acc), _bits(acc)), (arena_name, n, trial)
        assert np.array_equal(_bits(out[0]), _bits(v_next)), (arena_name, n, trial)
        assert np.array_equal(_bits(out[1]), _bits(force)), (arena_name, n, trial)


@pytest.mark.parametrize("arena_name", ["atrium", "hallway"])
def test_policy_uses_the_kernel_and_matches_the_reference(arena_name: str) -> None:
    rng = np.random.default_rng(7)
    n = 4
    arena, pos, vel, goals, _, ignore = _scene(rng, arena_name, n, 1)
    plist = [SocialForceParams().perturbed(rng, 0.1) for _ in range(n)]
    obs = Observation(step=0, dt=0.2, positions=pos, velocities=vel, starts=pos, goals=goals,
                      history=pos[None], arrived=ignore, masses=np.full(n, 20.0),
                      radii=np.full(n, 0.25))
    agents = np.array([0, 2, 3])
    sf = SocialForce(arena, plist)
    assert sf._kernel is not None  # the compiled path is the one taken
    got = sf.act(obs, agents).force
    arrays = stack_params(plist)
    acc = social_accelerations(pos, vel, goals, arrays, arena, ignore=ignore)[agents]
    v_next = capped_velocity(vel[agents], acc, 0.2, arrays["v_max"][agents])
    want = obs.masses[agents, None] * (v_next - vel[agents]) / 0.2
    assert np.array_equal(_bits(got), _bits(want))
    assert np.array_equal(_bits(sf.velocity_targets(obs, agents)), _bits(v_next))


def test_anisotropic_field_of_view_uses_the_reference() -> None:
    arena = make_arena("atrium")
    rng = np.random.default_rng(3)
    n = 3
    _, pos, vel, goals, _, ignore = _scene(rng, "atrium", n, 1)
    plist = [SocialForceParams(c=0.5)] * n
    sf = SocialForce(arena, plist)
    assert sf._kernel is None  # c != 1: the numpy path (complex products with fused adds)
    obs = Observation(step=0, dt=0.2, positions=pos, velocities=vel, starts=pos, goals=goals,
                      history=pos[None], arrived=ignore, masses=np.full(n, 20.0),
                      radii=np.full(n, 0.25))
    agents = np.arange(n)
    arrays = stack_params(plist)
    acc = social_accelerations(pos, vel, goals, arrays, arena, ignore=ignore)
    v_next = capped_velocity(vel, acc, 0.2, arrays["v_max"])
    assert np.array_equal(sf.velocity_targets(obs, agents), v_next)
    iso = social_accelerations(pos, vel, goals, stack_params([SocialForceParams()] * n), arena,
                               ignore=ignore)
    assert not np.array_equal(acc, iso)  # the weighting is really applied


class _ObservationOnly(SocialForce):
    """The same policy without the array entry point (the loop builds an Observation)."""

    scene_forces = None


@pytest.mark.parametrize("arrival", ["leave", "stay"])
def test_loop_without_observations_gives_the_same_episode(arrival: str) -> None:
    from scn_mujoco.robots import load_robot
    from scn_mujoco.scenarios import scenario_from_seed
    from scn_mujoco.sim import Simulator
    from scn_mujoco.world import World

    arena = make_arena("hallway")
    n = 3
    sc = scenario_from_seed(arena, n, 5)
    world = World(arena, [load_robot("disc")] * n, sc.starts, sc.goals)
    fast = SocialForce(arena, list(sc.sf_params))
    slow = _ObservationOnly(arena, list(sc.sf_params))
    a = Simulator(world, [fast] * n, sc, arrival=arrival).run()
    b = Simulator(world, [slow] * n, sc, arrival=arrival).run()
    assert (a.arrival_steps >= 0).any()  # arrivals happened (brakes, arrival rule)
    for field in ("positions", "velocities", "contacts", "arrival_steps"):
        assert np.array_equal(_bits(getattr(a, field)), _bits(getattr(b, field))), field

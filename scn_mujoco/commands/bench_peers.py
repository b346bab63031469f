"""``scn-mujoco bench peers``: agent-seconds per wall second, ours beside crowd simulators.

The same seeded scenarios (starts, goals, desired speeds, episode lengths) run through our episode
loop (social force driving rigid discs in MuJoCo: contacts, actuators, 0.01 s physics) and
through PySocialForce and JuPedSim (social force model and collision-free speed model), which
move points without rigid-body physics. Each peer simulates exactly the duration our episode
took, with the arena's walls as obstacles and every agent heading for its goal (JuPedSim removes
an agent at its goal, as our loop takes arrived agents out of the scene). Timesteps: PySocialForce
steps at our control step (0.2 s), JuPedSim at its recommended 0.01 s. Each figure's wall time
includes setting up the episode. Runs are interleaved (ours, then each peer) over the repeats;
ratios are ours / peer per repeat. Needs the optional extra ``[peers]``.
"""

from __future__ import annotations

import argparse
import contextlib
import logging
import tempfile
import time
from collections.abc import Callable

import numpy as np

from scn_mujoco.arenas import ARENAS, Arena, Atrium, make_arena
from scn_mujoco.commands.bench_sim import run_episode
from scn_mujoco.commands.bench_timing import interleaved, spread, write_report
from scn_mujoco.errors import ConfigError
from scn_mujoco.robots import load_robot
from scn_mujoco.scenarios import Scenario, scenario_from_seed
from scn_mujoco.world import World

#: JuPedSim's recommended iteration step [s].
JPS_DT = 0.01


def outline(arena: Arena, segments: int = 64) -> np.ndarray:
    """The walls' inner surface as a closed polygon (k + 1, 2) [m], first point repeated."""
    if isinstance(arena, Atrium):
        a = np.linspace(0.0, 2.0 * np.pi, segments + 1)
        return arena.radius * np.stack([np.cos(a), np.sin(a)], axis=1)
    hx, hy = arena.length / 2, arena.width / 2
    return np.array([[-hx, -hy], [hx, -hy], [hx, hy], [-hx, hy], [-hx, -hy]])


def _import_peers() -> None:
    """Import the peers, undoing PySocialForce's import-time logging set-up.

    PySocialForce 1.1.2 sets the root logger to DEBUG, adds a console handler, and opens
    ``file.log`` in the working directory when imported: it is imported from a temporary
    directory, and the root logger's level and handlers are restored afterwards.
    """
    root = logging.getLogger()
    level, handlers = root.level, list(root.handlers)
    try:
        import jupedsim  # noqa: F401
        import matplotlib.pyplot  # noqa: F401 - pysocialforce imports it: before its set-up
        import numba  # noqa: F401

        with tempfile.TemporaryDirectory() as tmp, contextlib.chdir(tmp):
            import pysocialforce  # noqa: F401
    except ImportError as exc:
        raise ConfigError(f"bench peers needs the optional extra: pip install 'scn-mujoco[peers]'"
                          f" ({exc.name} is missing)") from None
    finally:
        for h in list(root.handlers):
            if h not in handlers:
                root.removeHandler(h)
                h.close()
        root.setLevel(level)


def run_pysocialforce(sc: Scenario, duration: float, dt: float, radius: float) -> None:
    """PySocialForce (its default forces) for ``duration`` [s] at step ``dt``."""
    import pysocialforce as psf

    n = sc.n_agents
    state = np.zeros((n, 7))
    state[:, 0:2] = sc.starts
    state[:, 4:6] = sc.goals
    state[:, 6] = [p.tau_a for p in sc.sf_params]
    poly = outline(sc.arena)
    obstacles = [[a[0], b[0], a[1], b[1]] for a, b in zip(poly[:-1], poly[1:], strict=True)]
    sim = psf.Simulator(state, obstacles=obstacles)
    sim.peds.step_width = dt
    sim.peds.agent_radius = radius
    sim.step(int(round(duration / dt)))


def run_jupedsim(sc: Scenario, duration: float, model: str, radius: float) -> None:
    """JuPedSim with its social force or collision-free speed model for ``duration`` [s]."""
    import jupedsim as jps
    import shapely

    poly = outline(sc.arena)[:-1]
    if model == "social_force":
        sim = jps.Simulation(model=jps.SocialForceModel(), geometry=[tuple(p) for p in poly],
                             dt=JPS_DT)
    else:
        sim = jps.Simulation(model=jps.CollisionFreeSpeedModel(),
                             geometry=[tuple(p) for p in poly], dt=JPS_DT)
    for start, goal, p in zip(sc.starts, sc.goals, sc.sf_params, strict=True):
        goal_area = shapely.Point(*goal).buffer(sc.goal_radius, quad_segs=4)
        exit_id = sim.add_exit_stage(list(goal_area.exterior.coords)[:-1])
        journey = sim.add_journey(jps.JourneyDescription([exit_id]))
        if model == "social_force":
            e = (goal - start) / np.linalg.norm(goal - start)
            params = jps.SocialForceModelAgentParameters(
                position=tuple(start), orientation=tuple(e), journey_id=journey,
                stage_id=exit_id, desired_speed=p.v0, reaction_time=p.tau_a, radius=radius)
        else:
            params = jps.CollisionFreeSpeedModelAgentParameters(
                position=tuple(start), journey_id=journey, stage_id=exit_id,
                desired_speed=p.v0, radius=radius)
        sim.add_agent(params)
    sim.iterate(int(round(duration / JPS_DT)))


def add_parser(bsub: argparse._SubParsersAction) -> None:
    p = bsub.add_parser("peers", help="agent-seconds per wall second vs PySocialForce, JuPedSim")
    p.add_argument("--arena", default="atrium", choices=tuple(ARENAS))
    p.add_argument("--agents", type=int, default=4)
    p.add_argument("--episodes", type=int, default=100)
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--json", default="reports/bench_peers.json",
                   help="report file (default reports/bench_peers.json; '' for none)")
    p.set_defaults(func=bench_peers)


def bench_peers(args: argparse.Namespace) -> int:
    n = args.agents
    if not 2 <= n <= 16 or args.episodes < 1:
        raise ConfigError(f"need 2 <= --agents <= 16 and --episodes >= 1, got {n},"
                          f" {args.episodes}")
    _import_peers()
    arena = make_arena(args.arena)
    disc = load_robot("disc")
    scenarios = [scenario_from_seed(arena, n, s) for s in range(args.episodes)]
    world = World(arena, [disc] * n, scenarios[0].starts, scenarios[0].goals)
    radius = float(np.max(world.footprint_radii))
    durations = [run_episode(world, sc, n).n_steps * world.dt for sc in scenarios]
    agent_seconds = n * float(np.sum(durations))

    def timed(one: Callable[[Scenario, float], None]) -> Callable[[], float]:
        def run() -> float:
            t0 = time.perf_counter()
            for sc, dur in zip(scenarios, durations, strict=True):
                one(sc, dur)
            return agent_seconds / (time.perf_counter() - t0)
        return run

    runs = {
        "ours": timed(lambda sc, dur: run_episode(world, sc, n)),
        "pysocialforce": timed(lambda sc, dur: run_pysocialforce(sc, dur, world.dt, radius)),
        "jupedsim_social_force": timed(lambda sc, dur: run_jupedsim(sc, dur, "social_force",
                                                                    radius)),
        "jupedsim_collision_free_speed": timed(lambda sc, dur: run_jupedsim(sc, dur, "cfsm",
                                                                            radius)),
    }
    for sc, dur in zip(scenarios[:2], durations[:2], strict=True):  # warm up (numba, caches)
        run_pysocialforce(sc, dur, world.dt, radius)
        run_jupedsim(sc, dur, "social_force", radius)
    rates = interleaved(runs, args.repeats)
    out: dict = {"arena": args.arena, "agents": n, "episodes": len(scenarios),
                 "repeats": args.repeats, "simulated_agent_seconds": agent_seconds,
                 "pysocialforce_step_s": world.dt, "jupedsim_dt_s": JPS_DT,
                 "agent_seconds_per_wall_second": {k: spread(v) for k, v in rates.items()},
                 "ours_over_peer": {}}
    print(f"{args.arena}, {n} agents, {len(scenarios)} seeded scenarios ({agent_seconds:.0f}"
          f" agent-seconds), interleaved x {args.repeats}; agent-seconds per wall second:")
    ours = spread(rates["ours"])["median"]
    print(f"  ours (episode loop, rigid-body physics): median {ours:,.0f}")
    for peer in list(runs)[1:]:
        ratio = spread([o / p for o, p in zip(rates["ours"], rates[peer], strict=True)])
        out["ours_over_peer"][peer] = ratio
        print(f"  {peer:30s} median {spread(rates[peer])['median']:8,.0f}; ours / it:"
              f" {ratio['min']:.2f} / {ratio['median']:.2f} / {ratio['max']:.2f}"
              " (min / median / max)")
    write_report(args.json or None, out)
    return 0

"""``scn-mujoco bench planner``: the SCN decision against a plain ``nn.LSTM`` model call.

1. **Episodes**: 1 SCN + (n-1) SF on seeded atrium scenarios, with the outcomes as before
   (arrival, robot-robot contact events of the SCN agent, all-colliding fallbacks). Every
   planning decision (not the social-force warm-up) is recorded: its observation, its planner
   and the decision taken.
2. **Replay, interleaved**: over ``repeats`` rounds, on one torch thread, the recorded decisions
   are timed in turn as
   - *limit*: the model call of a plain implementation, the same prefix tree scored with the
     model's own ``torch.nn.LSTM`` encoder and decoder
     (:func:`~scn_mujoco.training.plain_tree.plain_tree_distribution`), on exactly the inputs
     the planner builds for its collision-free actions (built before timing);
   - *subject*: the whole decision, ``SCNPlanner.act`` (collision query, context, model call,
     entropies, cost, command);
   - and, for the profile, the planner's model call alone (the fast scorer, same inputs) and
     its collision query alone.
   The ratio of a round is the limit's time over the subject's (decisions/s over plain model
   calls/s): above 1, a whole decision takes less than the plain model call alone. The replayed
   decisions are checked to equal the episodes' (same chosen actions). Each decision's wall
   time gives the median and p95; its thread CPU time is reported beside them (on a loaded
   machine wall time includes the time other processes hold the core, CPU time does not).
"""

from __future__ import annotations

import argparse
import dataclasses
import time
from typing import Any

import numpy as np

from scn_mujoco.arenas import make_arena
from scn_mujoco.commands.bench_timing import (
    MIN_REPEATS,
    interleaved,
    ratio_figures,
    ratio_line,
    spread,
    write_report,
)
from scn_mujoco.controllers.base import Observation, PlanarVelocity
from scn_mujoco.controllers.scn import SCNPlanner
from scn_mujoco.controllers.social_force import SocialForce
from scn_mujoco.errors import ConfigError, SimulationError
from scn_mujoco.robots import load_robot
from scn_mujoco.scenarios import scenario_from_seed
from scn_mujoco.sim import simulate
from scn_mujoco.validation import check_count, check_output_file, positive_int

#: Most episodes one planner benchmark runs.
MAX_EPISODES = 10_000

#: The issue's aim on a quiet machine, one thread, n = 4 [ms].
AIM_MEDIAN_MS, AIM_P95_MS = 2.5, 4.0


@dataclasses.dataclass(frozen=True)
class Decision:
    """One recorded planning decision: the planner, a frozen copy of its observation, the
    action it chose (-1 for a stop) and its model inputs (None when every action collided)."""

    planner: SCNPlanner
    obs: Observation
    chosen: int
    inputs: np.ndarray | None


class _Recorder:
    """Wraps a planner; records every planning decision (not the warm-up)."""

    def __init__(self, planner: SCNPlanner) -> None:
        self.planner = planner
        self.name = planner.name
        self.decisions: list[Decision] = []
        self.last_info: dict[str, Any] | None = None

    def act(self, obs: Observation, agents: np.ndarray) -> PlanarVelocity:
        p = self.planner
        cmd = p.act(obs, agents)
        self.last_info = p.last_info
        if obs.step >= p.warmup:
            frozen = _freeze(obs)
            info = p.last_info or {}
            free = np.asarray(info["collision_free"], dtype=bool)
            inputs = None
            if free.any():
                paths = info["candidate_paths"][free]
                inputs = p.model_inputs(p.context(frozen.history), paths)
            self.decisions.append(Decision(p, frozen, int(info["chosen_action"]), inputs))
        return cmd


def _freeze(obs: Observation) -> Observation:
    """A copy of an observation whose arrays the simulator will not change later."""
    return dataclasses.replace(
        obs, **{f.name: np.array(getattr(obs, f.name)) for f in dataclasses.fields(obs)
                if isinstance(getattr(obs, f.name), np.ndarray)})


def planner_episodes(n: int, episodes: int, checkpoint: str | None = None,
                     seed0: int = 1000) -> tuple[dict[str, Any], list[Decision]]:
    """Run 1 SCN + (n-1) SF on seeded atrium scenarios: outcomes and the recorded decisions."""
    from scn_mujoco.metrics import contact_events

    arena = make_arena("atrium")
    disc = load_robot("disc")
    decisions: list[Decision] = []
    arrived = scn_contacts = fallbacks = 0
    for k in range(episodes):
        sc = scenario_from_seed(arena, n, seed0 + k)
        rec = _Recorder(SCNPlanner.for_scenario(sc, 0, [disc] * n, checkpoint=checkpoint))
        sf = SocialForce(arena, list(sc.sf_params))
        traj = simulate(sc, [rec] + [sf] * (n - 1), [disc] * n)
        decisions.extend(rec.decisions)
        arrived += bool(traj.arrival_steps[0] >= 0)
        rr = traj.robot_robot_contacts()
        scn_contacts += contact_events(rr[(rr[:, 1] == 0) | (rr[:, 2] == 0)])
        fb = traj.extras.get("fallback")
        fallbacks += int(np.nansum(fb)) if fb is not None else 0
    outcomes = {"agents": n, "episodes": episodes, "decisions": len(decisions),
                "scn_arrived_share": arrived / episodes,
                "scn_robot_robot_contact_events": scn_contacts, "fallback_decisions": fallbacks}
    return outcomes, decisions


def _time_decisions(decisions: list[Decision], times: list[float],
                    cpu: list[float]) -> float:
    """Decisions/s of ``SCNPlanner.act`` over the recorded decisions; each decision's wall
    time and thread CPU time [s] are appended to ``times`` and ``cpu``."""
    agent = np.array([0])
    total = 0.0
    for d in decisions:
        c0 = time.thread_time()
        t0 = time.perf_counter()
        d.planner.act(d.obs, agent)
        dt = time.perf_counter() - t0
        cpu.append(time.thread_time() - c0)
        times.append(dt)
        total += dt
        if d.planner.last_info is None or d.planner.last_info["chosen_action"] != d.chosen:
            raise SimulationError("a replayed SCN decision differs from the episode's")
    return len(decisions) / total


def _time_model(decisions: list[Decision], call: Any, cpu: list[float]) -> float:
    """Decisions/s of ``call(planner, inputs)`` (0 time for all-colliding decisions); the
    pass's thread CPU time [s] is appended to ``cpu``."""
    total = used = 0.0
    for d in decisions:
        if d.inputs is None:
            continue
        c0 = time.thread_time()
        t0 = time.perf_counter()
        call(d.planner, d.inputs)
        total += time.perf_counter() - t0
        used += time.thread_time() - c0
    cpu.append(used)
    return len(decisions) / max(total, 1e-12)


def _time_collisions(decisions: list[Decision], cpu: list[float]) -> float:
    """Decisions/s of the planner's collision query alone (pass CPU time [s] to ``cpu``)."""
    total = used = 0.0
    for d in decisions:
        paths = d.planner.candidate_paths(d.obs.positions[0])
        c0 = time.thread_time()
        t0 = time.perf_counter()
        d.planner.collisions(d.obs, paths)
        total += time.perf_counter() - t0
        used += time.thread_time() - c0
    cpu.append(used)
    return len(decisions) / total


def bench_decisions(decisions: list[Decision], repeats: int) -> dict[str, Any]:
    """Interleaved replay (see the module docstring): ratio figures, latency and profile."""
    from scn_mujoco.training.plain_tree import plain_tree_distribution

    def plain(p: SCNPlanner, x: np.ndarray) -> None:
        plain_tree_distribution(p.model, x, p.topologies)

    def fast(p: SCNPlanner, x: np.ndarray) -> None:
        p.model.topology_distribution(x, p.topologies)

    rounds: list[list[float]] = []
    cpu_rounds: list[list[float]] = []

    def subject() -> float:
        rounds.append([])
        cpu_rounds.append([])
        return _time_decisions(decisions, rounds[-1], cpu_rounds[-1])

    passes: dict[str, list[float]] = {"model_call": [], "collision_query": []}
    _time_decisions(decisions[:50], [], [])  # warm-up: plans, caches
    _time_model(decisions[:50], plain, [])
    rates = interleaved({"plain_model_call": lambda: _time_model(decisions, plain, []),
                         "decision": subject,
                         "model_call": lambda: _time_model(decisions, fast,
                                                           passes["model_call"]),
                         "collision_query": lambda: _time_collisions(
                             decisions, passes["collision_query"])}, repeats)
    fig = ratio_figures(rates, "plain_model_call")
    ms = [np.array(r) * 1e3 for r in rounds]
    medians = [float(np.median(m)) for m in ms]
    p95s = [float(np.percentile(m, 95)) for m in ms]
    cpu_ms = [np.array(r) * 1e3 for r in cpu_rounds]
    cpu = {"median_ms": spread([float(np.median(m)) for m in cpu_ms]),
           "p95_ms": spread([float(np.percentile(m, 95)) for m in cpu_ms])}
    decision_cpu = [float(np.sum(r)) for r in cpu_rounds]  # shares from CPU time: the passes
    shares = {name: [p / d for p, d in zip(passes[name], decision_cpu, strict=True)]
              for name in passes}  # run at different moments, and load varies between them
    return {"repeats": repeats, "threads": 1,
            "limit": "model call of the same prefix tree with the model's torch.nn.LSTM modules",
            "figures": fig, "median_ms": spread(medians), "p95_ms": spread(p95s),
            "median_ms_rounds": medians, "p95_ms_rounds": p95s, "cpu_time": cpu,
            "share_of_decision": {k: spread(v) for k, v in shares.items()}}


def add_parser(bsub: argparse._SubParsersAction) -> None:
    """The ``bench planner`` subcommand."""
    pl = bsub.add_parser(
        "planner",
        help="SCN decision time against a plain nn.LSTM model call of the same prefix tree",
        description="Runs 1 SCN + (n-1) SF seeded atrium episodes (outcomes as before), records"
        " every planning decision, then replays them on one torch thread, interleaved over"
        " --repeats rounds: the limit is the model call alone of a plain implementation (the"
        " same prefix tree of braid words scored with the model's own torch.nn.LSTM encoder and"
        " decoder, on the inputs the planner builds for its collision-free actions), the subject"
        " the whole decision (SCNPlanner.act: collision query, context, model call, entropies,"
        " cost). Prints the ratio (limit time / decision time; above 1 a whole decision is"
        " faster than the plain model call alone), min / median / max over the rounds, the"
        " decision's median and p95 [ms] and its profile (model call and collision query"
        " shares).")
    pl.add_argument("--agents", type=int, default=None, choices=(2, 3, 4),
                    help="2, 3 or 4 (a shipped model each; default: 3 and 4)")
    pl.add_argument("--episodes", type=positive_int, default=10,
                    help="seeded 1 SCN + (n-1) SF atrium scenarios per agent count (default 10)")
    pl.add_argument("--repeats", type=int, default=3,
                    help="interleaved replay rounds, >= 3 (default 3)")
    pl.add_argument("--checkpoint", default=None,
                    help="action model checkpoint (default: the shipped one for the count)")
    pl.add_argument("--json", default="reports/bench_planner.json",
                    help="report file (default reports/bench_planner.json; '' for none)")
    pl.set_defaults(func=bench_planner)


def bench_planner(args: argparse.Namespace) -> int:
    """Episodes, then the interleaved replay, per agent count; prints and writes the report."""
    import torch

    check_count(args.episodes, "--episodes", high=MAX_EPISODES)
    check_count(args.repeats, "--repeats", low=MIN_REPEATS, high=100)
    if args.checkpoint is not None and args.agents is None:
        raise ConfigError("--checkpoint needs --agents (one checkpoint is for one agent count)")
    if args.json:
        check_output_file(args.json, "--json")

    counts = [args.agents] if args.agents else [3, 4]
    report: dict[str, Any] = {"episodes": args.episodes, "repeats": args.repeats,
                              "aim_n4": {"median_ms": AIM_MEDIAN_MS, "p95_ms": AIM_P95_MS},
                              "agents": {}}
    prev = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        for n in counts:
            outcomes, decisions = planner_episodes(n, args.episodes, args.checkpoint)
            r = {**outcomes, **bench_decisions(decisions, args.repeats)}
            report["agents"][str(n)] = r
            _print(n, r)
    finally:
        torch.set_num_threads(prev)
    write_report(args.json or None, report)
    return 0


def _print(n: int, r: dict[str, Any]) -> None:
    med, p95, share = r["median_ms"], r["p95_ms"], r["share_of_decision"]
    print(f"SCN planner, {n} agents (1 SCN + {n - 1} SF, {r['episodes']} atrium scenarios,"
          f" {r['decisions']} decisions): SCN agent arrived in {r['scn_arrived_share']:.0%},"
          f" robot-robot contact events involving it: {r['scn_robot_robot_contact_events']},"
          f" fallback decisions: {r['fallback_decisions']}; replayed x {r['repeats']}"
          " interleaved, one thread:")
    print(ratio_line("decision", r["figures"]["decision"],
                     "the plain nn.LSTM prefix tree's model call alone"))
    print(f"  decision time: median {med['min']:.2f} / {med['median']:.2f} / {med['max']:.2f} ms,"
          f" p95 {p95['min']:.2f} / {p95['median']:.2f} / {p95['max']:.2f} ms (min / median /"
          f" max of the rounds; aim at n = 4: median <= {AIM_MEDIAN_MS} ms, p95 <="
          f" {AIM_P95_MS} ms; control step 200 ms)")
    cm, cp = r["cpu_time"]["median_ms"], r["cpu_time"]["p95_ms"]
    print(f"  decision CPU time (the thread's, not inflated by time-slicing on a loaded machine):"
          f" median {cm['min']:.2f} / {cm['median']:.2f} / {cm['max']:.2f} ms,"
          f" p95 {cp['min']:.2f} / {cp['median']:.2f} / {cp['max']:.2f} ms")
    print(f"  share of a decision's CPU time (median round): model call"
          f" {share['model_call']['median']:.0%},"
          f" collision query {share['collision_query']['median']:.0%}, the rest"
          f" {1 - share['model_call']['median'] - share['collision_query']['median']:.0%}")

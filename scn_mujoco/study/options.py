"""The study's configuration from ``evaluate``'s parsed options (shared by ``evaluate`` and
``sweep``, so that no module outside :mod:`scn_mujoco.commands` imports from it)."""

from __future__ import annotations

import argparse
from pathlib import Path

from scn_mujoco.constants import DT, TIME_LIMIT


def config_from_args(args: argparse.Namespace):
    """The validated :class:`~scn_mujoco.study.StudyConfig` of the command line."""
    from scn_mujoco.study import StudyConfig, parse_agents, parse_planners
    from scn_mujoco.study.experiments import parse_floats

    lambdas = parse_floats(args.lambdas, "--lambda") if args.lambdas is not None else None
    arrivals = tuple(a.strip() for a in args.arrived.split(","))  # "" items: refused below
    cfg = StudyConfig(
        arena=args.arena,
        agents=tuple(sorted(parse_agents(args.agents))),
        scenarios=args.scenarios,
        seed=args.seed,
        max_steps=args.max_steps if args.max_steps is not None else round(TIME_LIMIT / DT),
        checkpoint_dir=Path(args.checkpoint_dir) if args.checkpoint_dir else None,
        planners=parse_planners(args.planner, lambdas, args.efficiency),
        arrivals=arrivals,
        crowd=args.crowd.strip().lower(),
        variation=args.variation.strip().lower(),
        robot=args.robot,
        crowd_robot=args.crowd_robot,
    )
    cfg.validate()
    return cfg

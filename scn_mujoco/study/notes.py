"""The study's notes about its robots: printed by ``evaluate`` before it runs and kept in its
report (``report.json`` ``notes``, and a "Notes" list in ``report.md``), so that a report read
later says what the console said.

* a robot slower than its agents are asked to go (:func:`scn_mujoco.robots.speed_note`): a
  social-force crowd asks for its desired speeds (read from the study's own first
  :data:`scn_mujoco.robots.SPEED_NOTE_SCENARIOS` scenarios per agent count, variation
  included), every other policy for the planners' 1.2 m/s; agent #1 is a planner, and a
  crowd member in the all-crowd baseline;
* a robot that a model of the study was not trained on
  (:func:`scn_mujoco.training.checkpoint.robot_note`).
"""

from __future__ import annotations

from typing import Any


def study_notes(cfg: Any) -> list[str]:
    """The notes of study ``cfg`` (a validated :class:`~scn_mujoco.study.config.StudyConfig`),
    each one line starting ``scn-mujoco: note:``; empty when there is nothing to say."""
    from scn_mujoco.constants import ACTION_SPEED
    from scn_mujoco.robots import SPEED_NOTE_SCENARIOS, load_robot, speed_note
    from scn_mujoco.training.checkpoint import robot_note

    from .experiments import scenario_seed
    from .runner import study_scenario

    robots = [load_robot(cfg.robot), load_robot(cfg.crowd_robot)]
    crowd = ACTION_SPEED
    if cfg.crowd == "sf":
        first = range(min(cfg.scenarios, SPEED_NOTE_SCENARIOS))
        crowd = max(p.desired_speed for n in cfg.agents for s in first
                    for p in study_scenario(cfg.arena, n, scenario_seed(cfg.seed, n, s),
                                            cfg.variation).sf_params)
    models = [*(cfg.action_checkpoint(n) for n in (cfg.agents if cfg.uses_scn else ())),
              *(cfg.context_checkpoint(m) for m in cfg.context_sizes())]
    notes = [speed_note(robots, [max(ACTION_SPEED, crowd), crowd]),
             robot_note(models, robots, what="the study's SCN and evaluation models",
                        roles=("agent #1", "the crowd"))]
    return [n for n in notes if n]

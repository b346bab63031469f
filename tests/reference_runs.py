"""The seeded runs whose trajectories are committed under ``tests/data/reference_*.npz``.

They were recorded before the run assembly was refactored (RunConfig / build_episode, the shared
Recorder, the policy registry); ``tests/test_reference.py`` checks that the current code still
produces them bit for bit. Regenerate only on purpose (a deliberate change of the physics or a
policy), with ``python tests/reference_runs.py``. The two SCN references were re-recorded
(and only they) when the shipped n = 4 checkpoints were retrained (issue 11): they depend on the
model's weights.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

DATA = Path(__file__).resolve().parent / "data"

#: name -> (arena, policies, seed, max_steps) of the Simulator runs.
EPISODES: dict[str, tuple[str, str, int, int | None]] = {
    "sf_atrium4": ("atrium", "sf,sf,sf,sf", 0, None),
    "straight_sf_hallway3": ("hallway", "straight,sf,sf", 1, None),
    "scn_sf_atrium4": ("atrium", "scn,sf,sf,sf", 0, 40),
    "scn_actionlen_sf_atrium4": ("atrium", "scn,sf,sf,sf", 0, 40),
}
#: Policy options of some runs. ``scn_actionlen``: E in action lengths, the SCN cost when the
#: references were first recorded (``scn_sf_atrium4`` was re-recorded, before the refactor, when
#: the paper's metres became the default).
OPTIONS: dict[str, dict] = {"scn_actionlen_sf_atrium4": {"scn": {"efficiency": "action_lengths"}}}
#: The batch loop (dataset engine): atrium, 3 agents, these seeds (default variation).
BATCH_SEEDS = (0, 1, 2)
#: Planner diagnostics compared bit for bit (the small ones).
EXTRA_KEYS = ("chosen_action", "entropy", "fallback")


def run_episode_arrays(name: str) -> dict[str, np.ndarray]:
    """The arrays of one reference episode, computed by the current code."""
    from scn_mujoco.config import RunConfig
    from scn_mujoco.episode import run_episode

    arena, policies, seed, max_steps = EPISODES[name]
    names = tuple(policies.split(","))
    cfg = RunConfig(arena=arena, n_agents=len(names), policies=names, seed=seed,
                    max_steps=max_steps, options=OPTIONS.get(name, {}))
    traj = run_episode(cfg)
    out = {
        "positions": traj.positions,
        "velocities": traj.velocities,
        "arrival_steps": traj.arrival_steps,
        "contacts": traj.contacts,
    }
    for key in EXTRA_KEYS:
        if key in traj.extras:
            out[f"extra_{key}"] = traj.extras[key]
    return out


def run_batch_arrays() -> dict[str, np.ndarray]:
    """The batch loop's results for :data:`BATCH_SEEDS`, stacked with per-episode prefixes."""
    from scn_mujoco.arenas import make_arena
    from scn_mujoco.batch import run_social_force_batch
    from scn_mujoco.robots import load_robot
    from scn_mujoco.scenarios import scenario_from_seed

    arena = make_arena("atrium")
    scenarios = [scenario_from_seed(arena, 3, s) for s in BATCH_SEEDS]
    results = run_social_force_batch(scenarios, load_robot("disc"), max_steps=120)
    out: dict[str, np.ndarray] = {}
    for s, r in zip(BATCH_SEEDS, results, strict=True):
        out[f"{s}.positions"] = r.positions
        out[f"{s}.arrival_steps"] = r.arrival_steps
        out[f"{s}.robot_contact_steps"] = np.int64(r.robot_contact_steps)
    return out


def main() -> None:
    DATA.mkdir(exist_ok=True)
    for name in EPISODES:
        np.savez_compressed(DATA / f"reference_{name}.npz", **run_episode_arrays(name))
    np.savez_compressed(DATA / "reference_batch_atrium3.npz", **run_batch_arrays())


if __name__ == "__main__":
    main()

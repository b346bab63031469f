"""The seeded runs whose trajectories are committed under ``tests/data/reference_*.npz``.

They were recorded before the run assembly was refactored (RunConfig / build_episode, the shared
Recorder, the policy registry); ``tests/test_reference.py`` checks that the current code still
produces them bit for bit. Regenerate only on purpose (a deliberate change of the physics or a
policy), with ``python tests/reference_runs.py``. Bit for bit holds on one platform only (see
:func:`platform_key`): ``python tests/reference_runs.py --platform`` records a machine's own
references beside them, from a commit whose code gave the originals. The two SCN references
were re-recorded
(and only they) when the shipped n = 4 checkpoints were retrained (issue 11): they depend on the
model's weights.
"""

from __future__ import annotations

import hashlib
import sys
from pathlib import Path

import numpy as np

DATA = Path(__file__).resolve().parent / "data"
#: References recorded on other platforms: ``PLATFORMS / platform_key() / reference_*.npz``.
PLATFORMS = DATA / "platforms"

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


def platform_key() -> str:
    """12 hex digits naming how this machine rounds the floating-point primitives the runs use.

    numpy's ``exp`` (and the other elementwise functions) take CPU-specific SIMD paths (e.g.
    AVX-512 against AVX2) and may change between numpy versions, and numba compiles for the host
    CPU, so the same code gives trajectories that agree to ~1e-15 at first and then drift apart
    chaotically. Two machines with the same key computed these primitives bit for bit alike.
    """
    from scn_mujoco.training._lstm_kernel import tanh_array

    x = np.linspace(-60.0, 8.0, 200_003)
    z = x[::-1] * 0.37 + 1j * np.sin(x * 1.3)
    h = hashlib.sha256()
    for part in (np.exp(x), np.exp(z), np.abs(z), np.sin(x), np.cos(x), np.arctan2(x, x[::-1]),
                 np.hypot(x, 3.0), np.log1p(np.abs(x))):
        h.update(np.ascontiguousarray(part).tobytes())
    f32 = (x / 7.0).astype(np.float32)
    out = np.empty_like(f32)
    tanh_array(f32, out)
    h.update(out.tobytes())
    return h.hexdigest()[:12]


def write_references(folder: Path) -> None:
    folder.mkdir(parents=True, exist_ok=True)
    for name in EPISODES:
        np.savez_compressed(folder / f"reference_{name}.npz", **run_episode_arrays(name))
    np.savez_compressed(folder / "reference_batch_atrium3.npz", **run_batch_arrays())


def main(argv: list[str]) -> None:
    """``python tests/reference_runs.py``: re-record the references (on purpose only);
    ``--platform``: record this machine's own under ``data/platforms/<platform_key()>``."""
    if argv == ["--platform"]:
        write_references(PLATFORMS / platform_key())
    elif not argv:
        write_references(DATA)
    else:
        raise SystemExit("usage: python tests/reference_runs.py [--platform]")


if __name__ == "__main__":
    main(sys.argv[1:])

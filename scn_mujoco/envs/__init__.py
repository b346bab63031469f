"""Reinforcement-learning environments on the MuJoCo scenes (optional extra ``[rl]``).

Importing this package registers the gymnasium ids

* ``scn_mujoco/Atrium-v0``: the robot under test among 3 social-force agents in the atrium;
* ``scn_mujoco/Hallway-v0``: the same in the hallway;

(any keyword of :class:`CrowdNavEnv` overrides the defaults: ``gymnasium.make(
"scn_mujoco/Atrium-v0", crowd="orca", n_agents=3)``), and offers :func:`parallel_env`, the
PettingZoo ``ParallelEnv`` in which every agent learns.

Example::

    import gymnasium
    import scn_mujoco.envs  # registers the ids

    env = gymnasium.make("scn_mujoco/Atrium-v0")
    obs, info = env.reset(seed=0)
"""

from __future__ import annotations

from typing import Any

try:
    import gymnasium
except ImportError as exc:  # pragma: no cover - the [rl] extra is missing
    raise ImportError(
        f"scn_mujoco.envs needs gymnasium ({exc}); install it with: pip install 'scn-mujoco[rl]'"
    ) from None

from scn_mujoco.envs.crowd_env import CrowdNavEnv
from scn_mujoco.envs.observe import ObservationLayout
from scn_mujoco.envs.reward import RewardConfig

#: The registered gymnasium ids and their arena.
ENV_IDS = {"scn_mujoco/Atrium-v0": "atrium", "scn_mujoco/Hallway-v0": "hallway"}

for _id, _arena in ENV_IDS.items():
    if _id not in gymnasium.registry:
        gymnasium.register(id=_id, entry_point="scn_mujoco.envs.crowd_env:CrowdNavEnv",
                           kwargs={"arena": _arena})


def parallel_env(**kwargs: Any):  # -> CrowdParallelEnv
    """The PettingZoo ``ParallelEnv`` (needs pettingzoo); keywords as for ``CrowdParallelEnv``."""
    try:
        from scn_mujoco.envs.parallel import CrowdParallelEnv
    except ImportError as exc:
        raise ImportError(f"the parallel environment needs pettingzoo ({exc}); install it"
                          " with: pip install 'scn-mujoco[rl]'") from None
    return CrowdParallelEnv(**kwargs)


__all__ = ["ENV_IDS", "CrowdNavEnv", "ObservationLayout", "RewardConfig", "parallel_env"]

"""scn-mujoco: socially competent navigation (braid-topology planning) on MuJoCo physics.

Importing the package picks a headless OpenGL platform for MuJoCo when none is chosen
(``MUJOCO_GL=egl``; set ``MUJOCO_GL=osmesa`` to use OSMesa instead). Without it dm_control
would try GLFW, which needs a display, and warn on every import.
"""

import os as _os

_os.environ.setdefault("MUJOCO_GL", "egl")
_os.environ.setdefault("PYOPENGL_PLATFORM", _os.environ["MUJOCO_GL"])

__version__ = "0.1.0"

#: The public Python API, imported on first use (``import scn_mujoco`` itself stays light, so
#: the command line can report an unusable MUJOCO_GL in one line).
_API = {
    "RunConfig": "scn_mujoco.config",
    "default_config": "scn_mujoco.config",
    "demo_config": "scn_mujoco.config",
    "build_episode": "scn_mujoco.episode",
    "run_episode": "scn_mujoco.episode",
    "Episode": "scn_mujoco.episode",
    "Trajectory": "scn_mujoco.trajectory",
    "Scenario": "scn_mujoco.scenarios",
    "Variation": "scn_mujoco.scenarios",
    "Policy": "scn_mujoco.controllers.base",
    "PolicySpec": "scn_mujoco.controllers.base",
    "Observation": "scn_mujoco.controllers.base",
    "PlanarVelocity": "scn_mujoco.controllers.base",
    "PlanarForce": "scn_mujoco.controllers.base",
    "register_policy": "scn_mujoco.policies",
    "policy_names": "scn_mujoco.policies",
    "ScnError": "scn_mujoco.errors",
}
__all__ = sorted(_API)


def __getattr__(name: str):
    module = _API.get(name)
    if module is None:
        raise AttributeError(f"module 'scn_mujoco' has no attribute {name!r}")
    import importlib

    obj = getattr(importlib.import_module(module), "register" if name == "register_policy"
                  else name)
    globals()[name] = obj
    return obj


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_API))

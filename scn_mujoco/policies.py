"""Policy registry: names on the command line -> policy objects for a scenario.

A policy is known by a :class:`~scn_mujoco.controllers.base.PolicySpec` (its factory and
metadata: role, colour, whether it needs a checkpoint, whether one instance drives several
agents, help text). Three ways to name one:

* a built-in: ``sf`` (social force; all social-force agents of a scene share one vectorised
  instance), ``straight`` (straight to the goal through the velocity controller), ``scn`` (the
  SCN planner, one instance per agent, needs a trained checkpoint for the scene's agent count).
  Adding a built-in is one module with a factory plus one entry in :data:`BUILTINS`;
* a plug-in installed by a package that declares the entry-point group ``scn_mujoco.policies``
  (``name = "package.module:attribute"``): it shows up in ``--help`` and by its name;
* an import path ``package.module:attribute`` given directly (the current folder is importable,
  so ``examples.my_planner:make`` works from a checkout).

The attribute is a ``PolicySpec`` or a factory ``factory(scenario, agents, robots, options) ->
Policy`` (then: a planner, one instance per agent, no checkpoint). Unknown names, failing imports
and factories that do not return a policy raise :class:`~scn_mujoco.errors.ConfigError` (one
line on the command line).
"""

from __future__ import annotations

import hashlib
import importlib
import importlib.metadata
import inspect
import os
import sys
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from scn_mujoco.controllers.base import Policy, PolicySpec
from scn_mujoco.errors import ConfigError, ScnError, raised_in_user_code
from scn_mujoco.robots import RobotSpec
from scn_mujoco.scenarios import Scenario
from scn_mujoco.validation import brief, split_names

#: Entry-point group of third-party policies.
ENTRY_POINT_GROUP = "scn_mujoco.policies"
#: Colour of SCN agents (RGBA).
SCN_COLOUR = (0.85, 0.1, 0.1, 1.0)

#: The built-in policies, in ``--help`` order.
BUILTINS: dict[str, PolicySpec] = {
    spec.name: spec
    for spec in (
        PolicySpec("sf", "scn_mujoco.controllers.social_force:make_policy", role="crowd",
                   shared_instance=True,
                   help="social force (Helbing & Molnar), the crowd"),
        PolicySpec("orca", "scn_mujoco.controllers.orca:make_policy", role="crowd",
                   shared_instance=True,
                   help="ORCA (reciprocal collision avoidance, RVO2 via pyrvo), a crowd"),
        PolicySpec("straight", "scn_mujoco.controllers.straight:make_policy",
                   help="straight to the goal at 1.2 m/s"),
        PolicySpec("scn", "scn_mujoco.controllers.scn:make_policy", colour=SCN_COLOUR,
                   needs_checkpoint=True,
                   help="the SCN planner (needs the model for the agent count)"),
    )
}
_REGISTERED: dict[str, PolicySpec] = {}
_RESOLVED: dict[str, PolicySpec] = {}


def register(spec: PolicySpec, *, replace: bool = False) -> PolicySpec:
    """Add a policy under ``spec.name`` (this process only); returns the spec."""
    if not isinstance(spec, PolicySpec):
        raise ConfigError(f"register() needs a PolicySpec, got {type(spec).__name__}")
    if spec.name in BUILTINS:  # (replace=True made every "sf" crowd the user's planner)
        raise ConfigError(f"{spec.name!r} is a built-in policy and cannot be replaced; register"
                          " yours under another name")
    if not replace and spec.name in _REGISTERED:
        raise ConfigError(f"a policy named {spec.name!r} exists already (register(spec, "
                          "replace=True) replaces a registered one)")
    _REGISTERED[spec.name] = spec
    _RESOLVED.pop(spec.name, None)
    return spec


def _entry_points() -> dict[str, importlib.metadata.EntryPoint]:
    return {ep.name: ep for ep in importlib.metadata.entry_points(group=ENTRY_POINT_GROUP)}


def policy_names() -> tuple[str, ...]:
    """Every policy known by name: built-ins, registered ones, installed plug-ins."""
    names = list(BUILTINS) + [n for n in _REGISTERED if n not in BUILTINS]
    names += [n for n in sorted(_entry_points()) if n not in names]
    return tuple(names)


def _spec_from_object(name: str, obj: Any, origin: str) -> PolicySpec:
    if isinstance(obj, PolicySpec):
        return obj
    if callable(obj):
        doc = (getattr(obj, "__doc__", None) or "").strip().splitlines()
        return PolicySpec(name, obj, help=doc[0] if doc else f"plug-in {origin}")
    raise ConfigError(f"policy plug-in {origin} is a {type(obj).__name__}, not a factory or a"
                      " PolicySpec")


def _import_attribute(path: str) -> Any:
    """``package.module:attribute`` -> the object (the current folder is importable)."""
    module_name, _, attr = path.partition(":")
    if not module_name or not attr:
        raise ConfigError(f"policy import path {path!r} must look like package.module:factory")
    cwd = os.getcwd()
    if cwd not in sys.path and "" not in sys.path:  # as ``python -m`` does
        sys.path.insert(0, cwd)
    if module_name.startswith("."):
        raise ConfigError(f"policy plug-in {path!r}: a relative module path needs a package to"
                          " be relative to; give the module's full import name")
    if module_name.endswith(".py") or "/" in module_name or os.sep in module_name:
        raise ConfigError(f"policy plug-in {path!r}: give the module's import name, not its file"
                          " (my_planner:make for my_planner.py in the current folder, or add"
                          " its folder to PYTHONPATH)")
    try:
        module = importlib.import_module(module_name)
    except ScnError as exc:  # the module refusing its set-up: bad input (exit 2), as a factory's
        if not _where(exc):
            raise
        raise ConfigError(f"policy plug-in {path!r}: {_first_line(exc)}") from None
    except (Exception, SystemExit) as exc:  # the user's module: any error is theirs, one line
        hint = ""
        if isinstance(exc, ModuleNotFoundError) and exc.name and (
                module_name == exc.name or module_name.startswith(exc.name + ".")):
            hint = " (it must be importable from the current folder or from PYTHONPATH)"
        raise ConfigError(f"cannot import policy plug-in {path!r}: {type(exc).__name__}:"
                          f" {_first_line(exc)}{hint}{_where(exc)}") from None
    obj: Any = module
    for part in attr.split("."):
        try:
            obj = getattr(obj, part)
        except AttributeError:
            raise ConfigError(f"policy plug-in {path!r}: module {module_name!r} has no"
                              f" attribute {attr!r}") from None
    return obj


def _first_line(exc: BaseException) -> str:
    try:
        text = str(exc).strip()
    except Exception:  # noqa: BLE001 - a plug-in's exception may not even print
        return f"<{type(exc).__name__} whose message cannot be shown>"
    return text.splitlines()[0] if text else type(exc).__name__


def _where(exc: BaseException) -> str:
    """`` (at file.py:LINE)``: where in the user's own code ``exc`` was raised, or ""."""
    found = raised_in_user_code(exc)
    return f" (at {Path(found[0]).name}:{found[1]})" if found else ""


def policy_spec(name: str) -> PolicySpec:
    """The spec of a policy name, plug-in name or import path.

    Raises:
        ConfigError: unknown name (listing the known ones), or a plug-in that does not import.
    """
    name = name.strip()
    key = name if ":" in name else name.lower()
    if key in _RESOLVED:
        return _RESOLVED[key]
    if key in _REGISTERED:
        spec = _REGISTERED[key]
    elif key in BUILTINS:
        spec = BUILTINS[key]
    elif ":" in key:
        spec = _spec_from_object(key, _import_attribute(key), repr(key))
        if spec.name != key:  # the CLI name is the import path
            spec = PolicySpec(key, spec.factory, role=spec.role, colour=spec.colour,
                              needs_checkpoint=spec.needs_checkpoint,
                              shared_instance=spec.shared_instance, help=spec.help)
    else:
        ep = _entry_points().get(key)
        if ep is None:
            raise ConfigError(f"unknown policy {name!r}; choose from:"
                              f" {', '.join(policy_names())}, or give package.module:factory")
        try:
            obj = ep.load()
        except (Exception, SystemExit) as exc:
            raise ConfigError(f"cannot load policy plug-in {key!r} ({ep.value}):"
                              f" {type(exc).__name__}: {_first_line(exc)}") from None
        spec = _spec_from_object(key, obj, f"{key!r} ({ep.value})")
    _RESOLVED[key] = spec
    return spec


def policy_source(name: str) -> dict[str, str | None] | None:
    """Where a plug-in's code lives: the module defining its factory and that file's sha256.

    Built-in policies give None (they are this package's code). A factory defined where there is
    no file (an interactive session) gives ``{"module": ..., "sha256": None}``. Only the factory's
    own module is digested, not the modules it imports.

    Raises:
        ConfigError: as :func:`policy_spec`.
    """
    spec = policy_spec(name)
    key = name.strip() if ":" in name else name.strip().lower()
    if key in BUILTINS and key not in _REGISTERED:
        return None
    factory = spec.factory
    module_name = (factory.partition(":")[0] if isinstance(factory, str)
                   else getattr(factory, "__module__", None))
    if isinstance(factory, str):
        _import_attribute(factory)  # imports the module
    module = sys.modules.get(module_name or "")
    file = getattr(module, "__file__", None)
    digest = None
    if file is not None:
        try:
            digest = hashlib.sha256(Path(file).read_bytes()).hexdigest()
        except OSError:
            digest = None
    return {"module": module_name, "sha256": digest}


def policy_help() -> str:
    """One line naming every policy with its help text (for ``--policy``'s help)."""
    parts = []
    for name in policy_names():
        spec = BUILTINS.get(name) or _REGISTERED.get(name)
        parts.append(f"{name} ({spec.help})" if spec is not None and spec.help else name)
    return "; ".join(parts) + "; or a plug-in as package.module:factory"


def parse_policies(text: str | Sequence[str], n_agents: int) -> list[str]:
    """``"scn,sf,sf"`` or ``"sf"`` (one for all) -> one validated policy name per agent."""
    names = [n if ":" in n else n.lower()
             for n in split_names(text, "the policy list", "scn,sf,sf")]
    if not names:
        raise ConfigError("--policy needs at least one policy name")
    for name in names:
        policy_spec(name)
    if len(names) == 1:
        names = names * n_agents
    if len(names) != n_agents:
        raise ConfigError(
            f"{len(names)} policies given for {n_agents} agents (give 1 or {n_agents})"
        )
    return names


def _factory(spec: PolicySpec):
    if isinstance(spec.factory, str):
        obj = _import_attribute(spec.factory)
        if not callable(obj):
            raise ConfigError(f"policy {spec.name!r}: {spec.factory} is not callable")
        return obj
    return spec.factory


def _build(spec: PolicySpec, scenario: Scenario, agents: np.ndarray,
           robots: Sequence[RobotSpec], options: dict[str, Any]) -> Policy:
    factory = _factory(spec)
    try:
        policy = factory(scenario, agents, list(robots), dict(options))
    except ScnError as exc:  # the factory refusing its options or scenario: bad input (exit 2)
        if not _where(exc):
            raise
        raise ConfigError(f"policy {spec.name!r}: {_first_line(exc)}") from None
    except (Exception, SystemExit) as exc:  # a plug-in's own failure (sys.exit too), one line
        raise ConfigError(f"policy {spec.name!r} failed to build: {type(exc).__name__}:"
                          f" {_first_line(exc)}{_where(exc)}") from None
    if isinstance(policy, type):
        raise ConfigError(f"policy {spec.name!r}: its factory returned the class"
                          f" {policy.__name__}, not an instance of it (return"
                          f" {policy.__name__}(...))")
    act = getattr(policy, "act", None)
    name = getattr(policy, "name", None)
    if hasattr(policy, "name") and not (isinstance(name, str) and name.strip()):
        raise ConfigError(f"policy {spec.name!r}: its {type(policy).__name__}.name is"
                          f" {brief(name)}, not a non-empty string")
    if hasattr(policy, "name") and callable(act):
        try:
            inspect.signature(act).bind(None, None)
        except TypeError:
            raise ConfigError(f"policy {spec.name!r}: {type(policy).__name__}.act"
                              f"{inspect.signature(act)} cannot be called as act(obs, agents)"
                              ) from None
        except ValueError:  # (no signature to read: a C callable; it is called as it is)
            pass
    if not isinstance(policy, Policy) or not callable(act):
        missing = [what for what, ok in (("name", hasattr(policy, "name")),
                                         ("act(obs, agents) method", callable(act))) if not ok]
        raise ConfigError(f"policy {spec.name!r}: its factory returned a"
                          f" {type(policy).__name__}, not a Policy (an object with a name and"
                          f" act(obs, agents)): it has no {' and no '.join(missing) or 'name'}")
    return policy


def seed_global_random(seed: int) -> None:
    """Seed the process-wide generators a plug-in may draw from (``random``, ``numpy.random``
    and, where a plug-in has imported it, ``torch``) from a scenario's seed.

    A study runs many scenarios in each worker process: unseeded, a plug-in's global draws
    carried from one scenario into the next, so its results changed with ``--workers`` and
    between two same-seed runs.
    """
    import random

    state = np.random.SeedSequence(int(seed)).generate_state(2)
    random.seed(int(seed))
    np.random.seed(int(state[0]))
    torch = sys.modules.get("torch")
    if torch is not None:
        torch.manual_seed(int(state[0]) << 32 | int(state[1]))


def make_policies(
    names: Sequence[str],
    scenario: Scenario,
    robots: Sequence[RobotSpec],
    *,
    checkpoint: str | Path | None = None,
    options: Mapping[str, Mapping[str, Any]] | None = None,
    dt: float | None = None,
    seed_globals: bool = False,
) -> list[Policy]:
    """One policy object per agent (agents of a ``shared_instance`` policy share one).

    Args:
        names: policy name per agent (see :func:`policy_spec`).
        scenario: the scene.
        robots: every agent's robot.
        checkpoint: model checkpoint for policies that need one (None: the shipped one).
        options: policy name -> the options of its factory.
        dt: control step [s] (default the project's DT), given to every factory as ``dt``.
        seed_globals: where a policy is not a built-in, call :func:`seed_global_random` with
            the scenario's seed before the factories run (``run`` and the study do; the
            environments leave a learner's global generators alone).

    Raises:
        ConfigError: an unknown or broken policy, or bad options.
    """
    from scn_mujoco.constants import DT

    options = options or {}
    specs = [policy_spec(n) for n in names]
    if seed_globals and any(spec is not BUILTINS.get(spec.name) for spec in specs):
        seed_global_random(scenario.seed)
    out: list[Policy | None] = [None] * len(names)
    shared: dict[str, Policy] = {}
    for i, (name, spec) in enumerate(zip(names, specs, strict=True)):
        opts: dict[str, Any] = {**dict(options.get(name, {})), "dt": DT if dt is None else dt}
        if spec.needs_checkpoint:
            opts["checkpoint"] = checkpoint
        if spec.shared_instance:
            if name not in shared:
                agents = np.array([j for j, n in enumerate(names) if n == name])
                shared[name] = _build(spec, scenario, agents, robots, opts)
            out[i] = shared[name]
        else:
            out[i] = _build(spec, scenario, np.array([i]), robots, opts)
    return [p for p in out if p is not None]


def same_policy(a: str, b: str) -> bool:
    """True when two policy names (registry names, plug-in names or import paths) resolve to
    the same factory, e.g. ``sf`` and ``scn_mujoco.controllers.social_force:make_policy``.

    Raises:
        ConfigError: as :func:`policy_spec`.
    """
    return _factory(policy_spec(a)) is _factory(policy_spec(b))


def policy_role(name: str) -> str:
    """``"crowd"`` or ``"planner"`` (unknown names count as planners)."""
    try:
        return policy_spec(name).role
    except ConfigError:
        return "planner"


def agent_colours(policies: Sequence[str]) -> np.ndarray:
    """RGBA per agent in [0, 1], shape (n, 4): the policy's colour, else the index colour."""
    from scn_mujoco.world import agent_colour

    out = []
    for i, name in enumerate(policies):
        try:
            colour = policy_spec(name).colour
        except ConfigError:
            colour = None
        out.append(np.asarray(colour, float) if colour is not None else agent_colour(i))
    return np.array(out, dtype=float).reshape(-1, 4)

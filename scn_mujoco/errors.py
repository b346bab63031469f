"""The project's error hierarchy: every expected failure is a subclass of :class:`ScnError`.

The CLI turns any :class:`ScnError` into one line on stderr and exit code 2.
"""

from __future__ import annotations


class ScnError(Exception):
    """Base class of every error scn-mujoco raises on bad input or a failed run."""


class ConfigError(ScnError, ValueError):
    """An argument or option has an invalid value (unknown arena, n <= 0, ...)."""


class ScenarioError(ScnError, ValueError):
    """A scenario cannot be built (e.g. more agents than the arena can place)."""


class RobotContractError(ScnError, ValueError):
    """A robot MJCF file is missing, malformed, or breaks the robot-model contract."""


class SimulationError(ScnError, RuntimeError):
    """The physics diverged (NaN) or MuJoCo raised a warning during a run."""


class DatasetError(ScnError, ValueError):
    """A dataset file is missing, truncated, corrupt, or of an unexpected layout."""


class CheckpointError(ScnError, ValueError):
    """A model checkpoint is missing, tampered with, or made for another agent count."""


class RenderError(ScnError, RuntimeError):
    """Offscreen rendering is unavailable (no GL platform) or failed."""


class OutputError(ScnError, OSError):
    """An output file or folder cannot be written (full disk, read-only, not a folder, ...)."""


class TrainingError(ScnError, RuntimeError):
    """Training diverged (non-finite loss or weights); no checkpoint of the bad state is written."""


def user_code_frame(frames: list[tuple[str, int]]) -> tuple[str, int] | None:
    """Where the user's own code raised, from ``frames`` ((file, line), outermost first): the
    innermost frame that is neither a library's nor Python's, when it is the user's (a plug-in's
    ``act`` or factory, called by this project), else None.

    A frame is this project's when its file lies in one of the project's package folders; a
    library's when its module belongs to an installed distribution (``importlib.metadata``,
    which also knows ``pip --target`` and editable installs) or its file lies in site-packages /
    dist-packages; Python's when it is frozen or in the standard library; otherwise the user's.
    Frames outer to the project's first one (a script or test calling the project) are never
    it, and neither is a user frame that called into the project where the error was raised: a
    bug of this project reached from a plug-in stays the project's. (A plug-in installed as a
    distribution is not told apart from the libraries.)
    """
    import importlib.metadata
    import importlib.util
    import sys
    import sysconfig
    from pathlib import Path

    ours = [Path(__file__).resolve().parent]
    for sub in ("scn_mujoco.training", "scn_mujoco.controllers"):
        spec = importlib.util.find_spec(sub)
        ours += [Path(p).resolve() for p in (spec.submodule_search_locations or [])] if spec else []
    stdlib = Path(sysconfig.get_paths()["stdlib"]).resolve()
    distributions = importlib.metadata.packages_distributions()
    modules = {}
    for name, module in list(sys.modules.items()):
        file = getattr(module, "__file__", None)
        if isinstance(file, str):
            modules[file] = name

    def kind(file: str) -> str:
        if file.startswith("<"):
            return "python"
        path = Path(file).resolve()
        parents = set(path.parents)
        if any(d in parents for d in ours):
            return "ours"
        if stdlib in parents:
            return "python"
        top = modules.get(file, "").partition(".")[0]
        if (top and top in distributions) or {"site-packages", "dist-packages"} & set(path.parts):
            return "library"
        return "user"

    kinds = [kind(file) for file, _ in frames]
    if "ours" not in kinds:
        return None
    first = kinds.index("ours")  # code that calls this project (a script, a test) is not it
    for frame, k in zip(reversed(frames[first:]), reversed(kinds[first:]), strict=True):
        if k == "user":
            return frame
        if k == "ours":
            return None
    return None


def raised_in_user_code(exc: BaseException) -> tuple[str, int] | None:
    """:func:`user_code_frame` of ``exc``'s own traceback: where the user's code raised it."""
    import traceback

    return user_code_frame([(f.filename, f.lineno or 0)
                            for f in traceback.extract_tb(exc.__traceback__)])


def in_context(exc: BaseException, where: str) -> BaseException:
    """``exc`` marked as raised while doing ``where`` (a sweep's cell), its type and traceback
    kept (an exception of a plug-in's own stays "error in your code"); the CLI's one line
    names ``where`` after its label. Returns ``exc``."""
    try:
        exc.scn_context = where  # type: ignore[attr-defined]
    except AttributeError:  # (an exception type with __slots__)
        pass
    return exc


def prefixed(exc: ScnError, where: str) -> ScnError:
    """``exc`` again, of its type where it can be, with ``where: `` before its message."""
    try:
        return type(exc)(f"{where}: {exc}")
    except TypeError:  # a subclass with another constructor
        return ScnError(f"{where}: {exc}")


class PluginExit(Exception):
    """A ``SystemExit`` raised in a plug-in's code during a simulation, carried on as an
    ``Exception`` (a process pool would lose the worker, and wait for its task for ever);
    reported as the SystemExit it was."""

    shown_as = "SystemExit"


class Terminated(KeyboardInterrupt):
    """SIGTERM, raised where the command is (``scn_mujoco.cli`` installs the handler): it unwinds
    as Ctrl-C does (worker pools stopped, locks released, partial outputs kept resumable or
    removed), where the default action would end the process at once and leave its worker
    processes running without a parent."""

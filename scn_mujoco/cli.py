"""The ``scn-mujoco`` command line: one entry point, one module per subcommand group.

Every subcommand module exposes ``add_parser(subparsers)`` which registers its parser and sets
``func`` (a callable ``(argparse.Namespace) -> int``) as the parser default.

The error boundary (:func:`main`): every failure reaches the user as exactly one line on stderr.

* :class:`~scn_mujoco.errors.ScnError` (our own, typed), ``OSError`` (with the file it names),
  ``MemoryError`` and errors raised inside MuJoCo, dm_control, torch, h5py, safetensors,
  imageio or rerun: one line ``scn-mujoco: error: ...``, exit code 2 (the code argparse uses for
  usage errors).
* An exception raised in the user's own code (a plug-in's ``act``: a frame outside this project,
  Python and installed packages, :func:`~scn_mujoco.errors.user_code_frame`): one line
  ``scn-mujoco: error in your code: ...`` with that file and line, exit code 1.
* Anything else is a bug: one line ``scn-mujoco: internal error: ...`` with the place it was
  raised and a hint to run again with ``--debug``, exit code 1.
* A closed stdout (``scn-mujoco ... | head``): no message, exit code 141, as a program killed by
  SIGPIPE.
* ``--debug`` (accepted anywhere on the command line, or ``SCN_MUJOCO_DEBUG=1``) prints the full
  traceback as well.
"""

from __future__ import annotations

import argparse
import importlib
import os
import re
import signal
import sys
import threading
import traceback
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from scn_mujoco.errors import ScnError, Terminated, user_code_frame

# Subcommand modules, in the order they are listed by ``--help``.
_COMMAND_MODULES = (
    "scn_mujoco.commands.run",
    "scn_mujoco.commands.demo",
    "scn_mujoco.training.cli",
    "scn_mujoco.commands.evaluate",
    "scn_mujoco.commands.sweep",
    "scn_mujoco.commands.bench",
)


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # one line, exit code 2
        self.exit(2, f"{self.prog}: error: {message}\n")


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(
        prog="scn-mujoco",
        description="Socially competent navigation on MuJoCo physics.",
    )
    parser.add_argument("--debug", action="store_true",
                        help="print the full traceback of an error (accepted anywhere)")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)
    for name in _COMMAND_MODULES:
        try:
            module = importlib.import_module(name)
        except ModuleNotFoundError as exc:  # a subcommand group not built in this checkout
            if exc.name != name:
                raise
            continue
        module.add_parser(sub)
    return parser


def _check_mujoco_import() -> str | None:
    """MuJoCo fails at import when MUJOCO_GL names an unusable platform; say so in one line."""
    try:
        import mujoco  # noqa: F401
        from dm_control import mjcf  # noqa: F401
    except Exception as exc:  # PyOpenGL raises AttributeError/ImportError, dm_control RuntimeError
        gl = os.environ.get("MUJOCO_GL", "")
        hint = {
            "egl": "apt-get install libegl1 libopengl0 libegl-mesa0 libgl1-mesa-dri",
            "osmesa": "apt-get install libosmesa6",
        }.get(gl, "set MUJOCO_GL to egl or osmesa")
        return f"cannot load MuJoCo with MUJOCO_GL={gl!r} ({type(exc).__name__}: {exc}); {hint}"
    return None


#: Packages whose exceptions are reported as errors (exit 2) rather than internal errors.
_LIBRARIES = ("mujoco", "dm_control", "torch", "h5py", "safetensors", "imageio", "imageio_ffmpeg",
              "rerun", "mink", "daqp")


def one_line(text: object) -> str:
    """``text`` (or an exception's message) with its lines joined by "; " (MuJoCo's compiler
    reports span several lines); an exception whose ``str()`` itself fails is named by type."""
    try:
        text = str(text)
    except Exception:  # noqa: BLE001 - a plug-in's exception may not even print
        return f"<{type(text).__name__} whose message cannot be shown>"
    parts = [p.strip() for p in text.splitlines() if p.strip()]
    return "; ".join(parts)


def _raised_in(exc: BaseException) -> tuple[str | None, str, str | None]:
    """(library the exception was raised in or None, "file:line" of the innermost frame,
    "file:line" of the innermost frame in the user's own code or None)."""
    frames = [(f.filename, f.lineno or 0) for f in traceback.extract_tb(exc.__traceback__)]
    module = type(exc).__module__.split(".")[0]
    if module in _LIBRARIES:
        lib: str | None = module
    else:
        lib = None
    where = ""
    # An exception re-raised from a worker process (multiprocessing's pool, concurrent.futures)
    # carries the worker's traceback as text in its cause: its innermost frame is the place.
    remote = getattr(exc.__cause__, "tb", None)
    if isinstance(remote, str):
        found = re.findall(r'File "([^"]+)", line (\d+)', remote)
        if found:
            frames = [(f, int(line)) for f, line in found]
    innermost = frames[-1] if frames else None
    user = user_code_frame(frames)
    if innermost is not None:
        where = f"{Path(innermost[0]).name}:{innermost[1]}"
        parts = Path(innermost[0]).parts
        for name in _LIBRARIES:
            if name in parts and ("site-packages" in parts or "dist-packages" in parts):
                lib = lib or name
    return lib, where, (f"{Path(user[0]).name}:{user[1]}" if user else None)


def describe_error(exc: BaseException, debug: bool = False) -> tuple[str, int]:
    """The one line reporting ``exc`` and the exit code (2 for errors, 1 for internal errors
    and for exceptions raised in the user's own code, e.g. a plug-in's ``act``). ``debug``: the
    traceback is printed too, so the line does not suggest ``--debug``. What the exception was
    raised while doing (:func:`scn_mujoco.errors.in_context`) follows the line's label."""
    line, code = _describe(exc, debug)
    context = getattr(exc, "scn_context", None)
    if isinstance(context, str) and context:
        program, _, rest = line.partition(": ")
        label, _, message = rest.partition(": ")
        line = f"{program}: {label}: {context}: {message}"
    return line, code


def _describe(exc: BaseException, debug: bool) -> tuple[str, int]:
    """:func:`describe_error` before the exception's context is added."""
    lib, where, user = _raised_in(exc)
    if isinstance(exc, ScnError) and user is None:  # (one a plug-in's act raises is its error)
        return f"scn-mujoco: error: {one_line(exc)}", 2
    hint = "" if debug else "; run again with --debug for the traceback"
    if user is not None:  # (an OSError or MemoryError of a plug-in's own is the plug-in's)
        name = getattr(type(exc), "shown_as", type(exc).__name__)
        text = one_line(exc) or name
        return (f"scn-mujoco: error in your code: {name}: {text} (at {user})"
                f"{hint}", 1)
    if isinstance(exc, OSError):
        reason = exc.strerror or one_line(exc) or type(exc).__name__
        names = [str(f) for f in (exc.filename, exc.filename2) if f is not None]
        if names:
            return f"scn-mujoco: error: {' -> '.join(names)}: {one_line(reason)}", 2
        return f"scn-mujoco: error: {type(exc).__name__}: {one_line(reason)}", 2
    if isinstance(exc, MemoryError):
        return ("scn-mujoco: error: out of memory; choose smaller sizes (agents, steps,"
                " experiments, batch size)", 2)
    text = one_line(exc) or type(exc).__name__
    if "errno = 28" in text or "No space left on device" in text:  # HDF5 reports ENOSPC so
        return (f"scn-mujoco: error: no space left on device ({type(exc).__name__}:"
                f" {text[:300]})", 2)
    if lib is not None:
        return f"scn-mujoco: error: {lib}: {type(exc).__name__}: {text}", 2
    return f"scn-mujoco: internal error: {type(exc).__name__}: {text} (at {where}){hint}", 1


def _split_debug(argv: Sequence[str] | None) -> tuple[list[str], bool]:
    args = list(sys.argv[1:] if argv is None else argv)
    debug = os.environ.get("SCN_MUJOCO_DEBUG", "") not in ("", "0")
    if "--" in args:  # never look past an explicit end of options
        head, tail = args[: args.index("--")], args[args.index("--"):]
    else:
        head, tail = args, []
    if "--debug" in head:
        debug = True
        head = [a for a in head if a != "--debug"]
    return head + tail, debug


def main(argv: Sequence[str] | None = None) -> int:
    """Run the command line; returns the exit code (0 success, 2 error, 1 internal error)."""
    try:
        return _main(argv)
    except KeyboardInterrupt:  # (while the parser's modules import, say)
        print("scn-mujoco: interrupted", file=sys.stderr)
        return 130


def _main(argv: Sequence[str] | None) -> int:
    if sys.stdout is None:  # started with stdout closed (``>&-``): output goes nowhere
        sys.stdout = open(os.devnull, "w")  # noqa: SIM115 - for the process's life
    argv, debug = _split_debug(argv)
    problem = _check_mujoco_import()
    if problem:
        print(f"scn-mujoco: error: {one_line(problem)}", file=sys.stderr)
        return 2
    for arg in argv:
        if "\x00" in arg:  # (no shell can pass one; main() called from Python can)
            print(f"scn-mujoco: error: argument {arg!r} contains a NUL character",
                  file=sys.stderr)
            return 2
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # usage errors (one line, code 2) and --help (code 0)
        return exc.code if isinstance(exc.code, int) else 2
    main_thread = threading.current_thread() is threading.main_thread()
    previous = signal.signal(signal.SIGTERM, _terminate) if main_thread else None
    try:
        return int(args.func(args) or 0)
    except Terminated:
        print(f"scn-mujoco: terminated (SIGTERM){_resume_hint(args)}", file=sys.stderr)
        return 143
    except KeyboardInterrupt:
        print(f"scn-mujoco: interrupted{_resume_hint(args)}", file=sys.stderr)
        return 130
    except BrokenPipeError:  # the reader of stdout left (``| head``): stop quietly, as SIGPIPE
        try:
            os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        except (OSError, ValueError):
            pass
        return 141
    except SystemExit as exc:  # a plug-in's is its error (one of the parser's stays as it is)
        if _raised_in(exc)[2] is None:
            raise
        return _report(exc, debug)
    except Exception as exc:
        return _report(exc, debug)
    finally:
        if main_thread:
            signal.signal(signal.SIGTERM, previous)


def _terminate(signum: int, frame: Any) -> None:
    raise Terminated


def _resume_hint(args: argparse.Namespace) -> str:
    """How an interrupted command goes on, where it can."""
    command = getattr(args, "command", None)
    if command in ("evaluate", "sweep"):
        return ": what finished is kept; run the same command again to go on"
    if command == "dataset" and getattr(args, "dataset_command", None) == "generate":
        return ": what finished is kept; run it again with --resume to go on"
    out = getattr(args, "out", None)
    if command == "train" and isinstance(out, str) and Path(out).is_file():
        return (": the last checkpoint is kept; continue with `scn-mujoco train --out"
                f" {out} --resume`")
    return ""


def _report(exc: BaseException, debug: bool) -> int:
    """Print ``exc`` as its one line (after the traceback with ``debug``); its exit code."""
    line, code = describe_error(exc, debug)
    if debug:
        traceback.print_exception(exc, file=sys.stderr)
    print(line, file=sys.stderr)
    return code


if __name__ == "__main__":
    sys.exit(main())

"""The ``scn-mujoco`` command line: one entry point, one module per subcommand group.

Every subcommand module exposes ``add_parser(subparsers)`` which registers its parser and sets
``func`` (a callable ``(argparse.Namespace) -> int``) as the parser default. Any
:class:`~scn_mujoco.errors.ScnError` raised by a handler ends the program with one line on
stderr and exit code 2 (the same code argparse uses for usage errors).
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys
from collections.abc import Sequence

from scn_mujoco.errors import ScnError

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


def main(argv: Sequence[str] | None = None) -> int:
    problem = _check_mujoco_import()
    if problem:
        print(f"scn-mujoco: error: {problem}", file=sys.stderr)
        return 2
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except ScnError as exc:
        print(f"scn-mujoco: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("scn-mujoco: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())

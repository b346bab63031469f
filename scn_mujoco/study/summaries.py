"""The command line of the scripts that summarise committed studies (``scripts/*.py``).

``scripts/censored_ttd.py``, ``scripts/underway_entropy.py`` and ``scripts/rerun_agreement.py``
each read study folders and write one markdown table; :func:`study_script` is their shared
command line: the folders, ``--md PATH`` (written atomically; default: stdout).
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable, Sequence
from pathlib import Path

from scn_mujoco.io import write_text_atomic


def refuse(message: str) -> None:
    """End a summary script on bad input: one line on stderr, exit code 2."""
    print(f"{Path(sys.argv[0]).name}: error: {message}", file=sys.stderr)
    raise SystemExit(2)


def study_script(doc: str, argv: Sequence[str] | None,
                 table: Callable[[list[Path], list[str]], str], *,
                 help_folders: str = "study folders (reports/study_*)") -> int:
    """Parse ``argv`` (default ``sys.argv[1:]``), build the markdown with ``table(folders,
    argv)`` (``argv`` for the table's "produced by" line) and write it to ``--md`` or stdout.

    Args:
        doc: the script's docstring (its first line is the ``--help`` description).
        table: the script's markdown from the folders and the arguments as given.
        help_folders: the folders' ``--help`` text.
    """
    argv = list(sys.argv[1:] if argv is None else argv)
    parser = argparse.ArgumentParser(description=doc.splitlines()[0])
    parser.add_argument("studies", nargs="+", type=Path, help=help_folders)
    parser.add_argument("--md", type=Path, help="write the table here (default: stdout)")
    args = parser.parse_args(argv)
    text = table(args.studies, [str(a) for a in argv])
    if args.md:
        write_text_atomic(args.md, text, what="table")
    else:
        print(text)
    return 0

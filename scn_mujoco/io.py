"""One atomic-write helper for every output file: temp file, fsync, verify, rename.

:func:`atomic_write` writes through a temporary file in the target's own folder (so the final
``os.replace`` is atomic on the same file system), flushes and fsyncs it, runs an optional
``verify`` callback on it, gives it the permissions a plain ``open(path, "w")`` would (0666 minus
the umask, i.e. 0644 normally; ``tempfile.mkstemp`` makes 0600 files), and renames it into place.
On any failure the temporary file is removed and the target is untouched: a file that exists
under its final name is complete.

The temporary name is ``.{name}.{random}.tmp{suffix}`` (hidden, and it keeps the target's
suffix, which writers such as ``numpy.savez`` or ffmpeg look at).
"""

from __future__ import annotations

import json
import math
import os
import tempfile
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import numpy as np

from scn_mujoco.errors import OutputError

#: Marker in every temporary file's name (``*.tmp*`` globs find leftovers of killed writers).
TEMP_MARK = ".tmp"


#: The largest JSON file read back (the project's own configs, indexes and checkpoint
#: metadata are kilobytes).
MAX_JSON_BYTES = 16 * 2**20


def read_json(path: str | Path) -> Any:
    """The JSON value in ``path``, the one way this project reads its JSON files back.

    Raises OSError when the file cannot be read and ValueError, with a one-line reason, when
    it is not JSON this project could have written: not UTF-8, truncated, over
    :data:`MAX_JSON_BYTES`, nested past Python's recursion limit, holding NaN or Infinity, or
    holding an integer of more than :data:`MAX_JSON_INT_DIGITS` digits.
    """
    path = Path(path)
    if path.stat().st_size > MAX_JSON_BYTES:
        raise ValueError(f"larger than {MAX_JSON_BYTES // 2**20} MiB")
    text = path.read_text(encoding="utf-8")
    try:
        return json.loads(text, parse_constant=_refuse_constant, parse_int=_parse_int,
                          parse_float=_parse_float)
    except RecursionError:
        raise ValueError("nested too deeply") from None


#: The longest integer read back (the project writes seeds of at most 39 digits, 128 bits).
MAX_JSON_INT_DIGITS = 100


def _parse_int(text: str) -> int:
    if len(text.lstrip("-")) > MAX_JSON_INT_DIGITS:
        raise ValueError(f"holds an integer of {len(text.lstrip('-')):,} digits (at most"
                         f" {MAX_JSON_INT_DIGITS})")
    return int(text)


def _parse_float(text: str) -> float:
    value = float(text)
    if not math.isfinite(value):  # 1e400: Infinity without the word
        raise ValueError(f"holds {text[:40]}, which is beyond a float (Infinity)")
    return value


def _refuse_constant(name: str) -> Any:
    raise ValueError(f"holds {name}, which is not JSON (this project writes no NaN or Infinity)")


def current_umask() -> int:
    """The process umask (read from /proc where possible; ``os.umask`` round trip otherwise)."""
    try:
        with open("/proc/self/status", encoding="ascii") as f:
            for line in f:
                if line.startswith("Umask:"):
                    return int(line.split()[1], 8)
    except (OSError, ValueError):
        pass
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def temp_path_for(path: Path) -> Path:
    """A fresh, empty temporary file beside ``path`` (created, so the name is reserved)."""
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=TEMP_MARK + path.suffix,
                               dir=path.parent)
    os.close(fd)
    return Path(tmp)


def _fsync(path: Path) -> None:
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def _fsync_dir(folder: Path) -> None:
    try:
        fd = os.open(folder, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:  # some file systems refuse fsync on directories
        pass
    finally:
        os.close(fd)


def atomic_write(
    path: str | Path,
    write: Callable[[Path], Any],
    *,
    verify: Callable[[Path], Any] | None = None,
    what: str = "file",
) -> Path:
    """Write ``path`` atomically.

    Args:
        path: the final file (parent folders are created).
        write: ``write(tmp)`` writes the whole content to the temporary file ``tmp`` (it exists,
            empty; the writer may replace it).
        verify: optional ``verify(tmp)`` run after the fsync; raise (any exception) to refuse
            the file, e.g. a video re-opened and its frames counted.
        what: what the file is, for the error message ("trajectory", "video", ...).

    Returns:
        ``path`` as a Path.

    Raises:
        OutputError: the folder or file cannot be written, or ``verify`` refused it (one line
            naming the file); nothing is left behind. Errors of the project's own hierarchy
            raised by ``write`` or ``verify`` pass through unchanged (after the clean-up).
    """
    from scn_mujoco.errors import ScnError

    path = Path(path)
    tmp: Path | None = None
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = temp_path_for(path)
        write(tmp)
        _fsync(tmp)
        if verify is not None:
            verify(tmp)
        os.chmod(tmp, 0o666 & ~current_umask())
        os.replace(tmp, path)
        tmp = None
        _fsync_dir(path.parent)
    except ScnError:
        raise
    except (OSError, ValueError, RuntimeError) as exc:
        reason = exc.strerror if isinstance(exc, OSError) and exc.strerror else str(exc)
        raise OutputError(f"cannot write {what} {path}: {reason}") from None
    finally:
        if tmp is not None:
            tmp.unlink(missing_ok=True)
    return path


def write_text_atomic(path: str | Path, text: str, *, what: str = "file") -> Path:
    """Write UTF-8 text atomically (see :func:`atomic_write`)."""
    return atomic_write(path, lambda tmp: tmp.write_text(text, encoding="utf-8"), what=what)


def write_json_atomic(path: str | Path, obj: Any, *, what: str = "file",
                      allow_nan: bool = True) -> Path:
    """Write ``obj`` as indented JSON (with a final newline) atomically.

    ``allow_nan=False`` for files :func:`read_json` reads back (it refuses NaN and Infinity,
    which are not JSON): a NaN in ``obj`` is then a ValueError before anything is written.
    """
    text = json.dumps(obj, indent=2, allow_nan=allow_nan) + "\n"
    return write_text_atomic(path, text, what=what)


def save_npz_atomic(path: str | Path, arrays: Mapping[str, Any], *,
                    what: str = "arrays") -> Path:
    """Write ``arrays`` as a compressed .npz atomically (no pickled objects)."""

    def write(tmp: Path) -> None:
        with open(tmp, "wb") as f:
            np.savez_compressed(f, **arrays)

    return atomic_write(path, write, what=what)

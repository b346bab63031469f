"""The outputs of one run (``run``, ``demo``): checked before the work, written all or nothing.

:class:`RunOutputs` names the run folder (``--out``, which receives ``trajectory.npz`` and
``metrics.json``) and the optional video and rerun files. :meth:`RunOutputs.check` runs before
anything is simulated and creates nothing: every path must be writable (see
:mod:`scn_mujoco.validation`), no two may coincide, and a folder that already holds a run is
refused unless ``--overwrite`` was given. :meth:`RunOutputs.writing` holds the output lock for
the whole command (a concurrent writer to the same ``--out`` is refused) and, if anything fails
after the first file is in place, removes what this run wrote, so a failed run leaves the
folder as it found it (a run with ``--overwrite`` may have replaced older files by then).
"""

from __future__ import annotations

import contextlib
import dataclasses
from collections.abc import Iterator
from pathlib import Path

from scn_mujoco.errors import ConfigError
from scn_mujoco.locking import output_lock
from scn_mujoco.validation import (
    check_distinct,
    check_output_dir,
    check_output_file,
    check_path_text,
)

#: The files of a run folder (a folder holding either holds a run).
RUN_FILES = ("trajectory.npz", "metrics.json")


@dataclasses.dataclass(frozen=True)
class RunOutputs:
    """Where one run writes: the folder ``out`` and the optional ``video`` and ``rerun`` files."""

    out: Path
    video: Path | None = None
    rerun: Path | None = None
    overwrite: bool = False
    out_option: str = "--out"
    #: How errors name the video and the recording (``demo`` has no such options: it names
    #: them as parts of its --out).
    video_option: str = "--video"
    rerun_option: str = "--rerun"

    @staticmethod
    def of(out: str | Path, video: str | Path | None = None, rerun: str | Path | None = None,
           overwrite: bool = False, out_option: str = "--out", video_option: str = "--video",
           rerun_option: str = "--rerun") -> RunOutputs:
        """From the options as given (None: not asked for; an empty string is refused)."""
        for option, value in ((out_option, out), (video_option, video), (rerun_option, rerun)):
            if isinstance(value, str):
                check_path_text(value, option)
        return RunOutputs(Path(out), Path(video) if video else None,
                          Path(rerun) if rerun else None, overwrite, out_option, video_option,
                          rerun_option)

    def files(self) -> list[Path]:
        """Every file the run writes, in writing order (the metrics last: they name the rest)."""
        extra = [p for p in (self.video, self.rerun) if p is not None]
        return extra + [self.out / "trajectory.npz", self.out / "metrics.json"]

    def check(self) -> None:
        """Raise ConfigError (naming the option) on any output the run could not write."""
        check_output_dir(self.out, self.out_option)
        if self.video is not None:
            check_output_file(self.video, self.video_option, suffixes=(".mp4",))
        if self.rerun is not None:
            check_output_file(self.rerun, self.rerun_option, suffixes=(".rrd",))
        for name in RUN_FILES:
            target = self.out / name
            if target.is_dir():
                raise ConfigError(f"{self.out_option} {self.out}: {target} is a folder")
        check_distinct([(self.video_option, self.video), (self.rerun_option, self.rerun),
                        (f"{self.out_option} trajectory", self.out / "trajectory.npz"),
                        (f"{self.out_option} metrics", self.out / "metrics.json")])
        if not self.overwrite:
            held = [p for p in self.files() if p.exists()]
            if held:
                what = "holds a run" if held[0].parent == self.out else "exists"
                raise ConfigError(
                    f"{held[0]} {what}; pass --overwrite to replace it, or choose another"
                    f" {self.out_option if held[0].parent == self.out else 'path'}")

    @contextlib.contextmanager
    def writing(self) -> Iterator[None]:
        """Hold the output lock; on failure remove the files this run had put in place.

        The check runs again under the lock (another command may have finished meanwhile).
        """
        with output_lock(self.out, self.out_option):
            self.check()
            before = {p: _identity(p) for p in self.files()}
            missing = {d for p in self.files() for d in _missing_folders(p.parent)}
            try:
                yield
            except BaseException:
                for p in self.files():
                    if _identity(p) != before[p]:
                        with contextlib.suppress(OSError):
                            p.unlink()
                for d in sorted(missing, key=lambda d: len(d.parts), reverse=True):
                    with contextlib.suppress(OSError):
                        d.rmdir()  # only the folders this run made, and only when empty
                raise


def _missing_folders(folder: Path) -> list[Path]:
    """``folder`` and its ancestors that do not exist yet (absolute paths)."""
    out = []
    p = folder.absolute()
    while not p.exists() and p != p.parent:
        out.append(p)
        p = p.parent
    return out


def _identity(p: Path) -> tuple[int, int] | None:
    """(inode, mtime) of ``p``, or None when it does not exist: tells a new file from an old."""
    try:
        st = p.stat()
    except OSError:
        return None
    return (st.st_ino, st.st_mtime_ns)

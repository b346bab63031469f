"""A full (and a read-only) filesystem: one clean error line, no half-written file anywhere.

Each test mounts a small tmpfs (root only; skipped with the reason otherwise), fills it to a
chosen level with a filler file, and runs a writing command (``run --video``, ``demo``,
``dataset generate``, ``train``) with its outputs on it. Whatever the level, the command either
succeeds with complete outputs, or ends with exit 2, one stderr line and no new file on the
mount (no temporary, partial or lock file, no output that claims a file that is not there).
"""

from __future__ import annotations

import contextlib
import os
import subprocess
import uuid
from collections.abc import Iterator
from pathlib import Path

import pytest
from test_hostile_inputs import cli, stderr_lines, tree

MIB = 1024 * 1024


@contextlib.contextmanager
def tmpfs(size: int, *, readonly: bool = False) -> Iterator[Path]:
    """A tmpfs of ``size`` bytes mounted on a fresh folder; skips the test when impossible."""
    if os.geteuid() != 0:
        pytest.skip("mounting a tmpfs needs root")
    mnt = Path("/tmp") / f"scn-full-disk-{uuid.uuid4().hex[:8]}"
    mnt.mkdir()
    opts = f"size={size}" + (",ro" if readonly else "")
    proc = subprocess.run(["mount", "-t", "tmpfs", "-o", opts, "tmpfs", str(mnt)],
                          capture_output=True, text=True)
    if proc.returncode != 0:
        mnt.rmdir()
        pytest.skip(f"cannot mount a tmpfs here: {proc.stderr.strip() or proc.returncode}")
    try:
        yield mnt
    finally:
        subprocess.run(["umount", "-l", str(mnt)], capture_output=True)
        with contextlib.suppress(OSError):
            mnt.rmdir()


def fill(mnt: Path, leave: int) -> None:
    """Fill the mount with ``mnt/filler`` until about ``leave`` bytes are free."""
    st = os.statvfs(mnt)
    free = st.f_bavail * st.f_frsize
    with open(mnt / "filler", "wb") as f:
        f.write(b"\0" * max(free - leave, 0))


def check_outcome(proc: subprocess.CompletedProcess, mnt: Path, before: dict[str, str],
                  complete: list[str], progress: bool = False) -> str:
    """Success with every file of ``complete`` present and non-empty, or a clean refusal.

    ``progress``: the command reports progress on stderr (training); then the error is its
    last line and the only error line.
    """
    assert "Traceback" not in proc.stderr, proc.stderr
    after = tree(mnt)
    leftovers = [k for k in after if any(m in Path(k).name for m in (".tmp", ".partial",
                                                                      ".lock"))]
    assert not leftovers, leftovers
    if proc.returncode == 0:
        for rel in complete:
            assert (mnt / rel).is_file() and (mnt / rel).stat().st_size > 0, rel
        return "ok"
    assert proc.returncode == 2, (proc.returncode, proc.stderr)
    lines = stderr_lines(proc)
    if progress:
        errors = [x for x in lines if x.startswith("scn-mujoco: error:")]
        assert errors == lines[-1:], proc.stderr
    else:
        assert len(lines) == 1, proc.stderr
    assert after == before, sorted(set(after) - set(before))
    return "refused"


# free bytes left on a 4 MiB tmpfs: nothing fits, the metrics fit but not the video, all fits
LEVELS = [0, 16 * 1024, 96 * 1024, 3 * MIB]


@pytest.mark.parametrize("leave", LEVELS)
def test_run_with_video_on_a_full_disk(leave: int, tmp_path: Path) -> None:
    with tmpfs(4 * MIB) as mnt:
        fill(mnt, leave)
        before = tree(mnt)
        proc = cli(["run", "--max-steps", "10", "--video", str(mnt / "v.mp4"), "--size",
                    "160x120", "--out", str(mnt / "o")], tmp_path)
        outcome = check_outcome(proc, mnt, before,
                                ["v.mp4", "o/metrics.json", "o/trajectory.npz"])
        if leave == LEVELS[0]:
            assert outcome == "refused"
        if leave == LEVELS[-1]:
            assert outcome == "ok", proc.stderr


def test_demo_on_a_full_disk(tmp_path: Path) -> None:
    with tmpfs(4 * MIB) as mnt:
        fill(mnt, 64 * 1024)
        before = tree(mnt)
        proc = cli(["demo", "--size", "160x120", "--out", str(mnt / "demo")], tmp_path,
                   timeout=600)
        check_outcome(proc, mnt, before, ["demo/video.mp4", "demo/run.rrd",
                                          "demo/metrics.json", "demo/trajectory.npz"])


@pytest.mark.parametrize("extra", [0, 4096, 64 * 1024, 3 * MIB // 2])
def test_dataset_generate_on_a_full_disk(extra: int, tmp_path: Path) -> None:
    """Free space around the preallocated size: refused up front (the check adds HDF5's
    overhead, FILE_OVERHEAD), or a clean failure; with the margin free it is written."""
    from scn_mujoco.training.generate import file_bytes

    need = file_bytes(3, 4)
    with tmpfs(need + 2 * MIB) as mnt:
        fill(mnt, need + extra)
        before = tree(mnt)
        proc = cli(["dataset", "generate", "--arena", "hallway", "--agents", "3",
                    "--experiments", "4", "--workers", "1", "--no-progress",
                    "--out", str(mnt / "d.h5")], tmp_path)
        outcome = check_outcome(proc, mnt, before, ["d.h5"])
        if extra < 1 * MIB:
            assert outcome == "refused" and "free" in proc.stderr, proc.stderr
        else:
            assert outcome == "ok", proc.stderr


def test_train_on_a_full_disk(tmp_path: Path) -> None:
    data = tmp_path / "d.h5"
    made = cli(["dataset", "generate", "--arena", "hallway", "--agents", "3", "--experiments",
                "4", "--workers", "1", "--no-progress", "--out", str(data)], tmp_path)
    assert made.returncode == 0, made.stderr
    with tmpfs(2 * MIB) as mnt:
        fill(mnt, 8 * 1024)  # smaller than the model's weights
        before = tree(mnt)
        proc = cli(["train", "--agents", "3", "--dataset", str(data), "--out",
                    str(mnt / "m.safetensors"), "--epochs", "1", "--batch-size", "64"],
                   tmp_path, timeout=600)
        assert check_outcome(proc, mnt, before, ["m.safetensors"], progress=True) == "refused"
        assert "m.safetensors" in stderr_lines(proc)[-1] or "space" in stderr_lines(proc)[-1]


@pytest.mark.parametrize("command", [
    ["run", "--max-steps", "3", "--out", "MNT/o"],
    ["dataset", "generate", "--arena", "hallway", "--agents", "3", "--experiments", "2",
     "--workers", "1", "--no-progress", "--out", "MNT/d.h5"],
    ["bench", "sim", "--episodes", "1", "--json", "MNT/b.json"],
    ["evaluate", "--scenarios", "1", "--out", "MNT/study"],
], ids=["run", "dataset", "bench", "evaluate"])
def test_read_only_filesystem(command: list[str], tmp_path: Path) -> None:
    with tmpfs(MIB, readonly=True) as mnt:
        args = [a.replace("MNT", str(mnt)) for a in command]
        before = tree(mnt)
        proc = cli(args, tmp_path)
        assert check_outcome(proc, mnt, before, []) == "refused"
        assert "read-only" in proc.stderr.lower()

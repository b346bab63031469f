"""SIGTERM and SIGKILL of a command with worker processes: nothing is left running or locked."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

GENERATE = ["dataset", "generate", "--arena", "atrium", "--agents", "3", "--experiments", "4000",
            "--workers", "2", "--chunk-size", "50", "--no-progress", "--out", "g.h5"]


def _children(pid: int) -> set[int]:
    """The live processes whose parent is ``pid`` (from /proc)."""
    found = set()
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                fields = (entry / "stat").read_text().rsplit(")", 1)[1].split()
            except OSError:
                continue
            if int(fields[1]) == pid:
                found.add(int(entry.name))
    return found


def _cmdline(pid: int) -> bytes:
    """A process's command line (empty once it is gone)."""
    try:
        return Path(f"/proc/{pid}/cmdline").read_bytes()
    except OSError:
        return b""


def _alive(pids: set[int]) -> set[int]:
    alive = set()
    for pid in pids:
        try:
            state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
        except OSError:
            continue
        if state != "Z":
            alive.add(pid)
    return alive


def _start(tmp_path: Path) -> tuple[subprocess.Popen, set[int]]:
    """``dataset generate`` with 2 workers, once its workers are at work."""
    env = {**os.environ, "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")}
    proc = subprocess.Popen([sys.executable, "-m", "scn_mujoco.cli", *GENERATE], cwd=tmp_path,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
    deadline = time.monotonic() + 120
    workers: set[int] = set()
    while time.monotonic() < deadline and proc.poll() is None:
        workers = {p for p in _children(proc.pid) if b"spawn_main" in _cmdline(p)}
        if len(workers) >= 2 and (tmp_path / "g.h5.partial").exists():
            time.sleep(1.0)
            break
        time.sleep(0.2)
    assert proc.poll() is None and len(workers) >= 2, proc.communicate()
    return proc, workers


def _gone(pids: set[int], within: float = 20.0) -> bool:
    deadline = time.monotonic() + within
    while _alive(pids) and time.monotonic() < deadline:
        time.sleep(0.2)
    return not _alive(pids)


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")
def test_sigterm_stops_the_workers_releases_the_lock_and_says_how_to_go_on(tmp_path) -> None:
    proc, workers = _start(tmp_path)
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 143, err
    assert err.strip().splitlines() == [
        "scn-mujoco: terminated (SIGTERM): what finished is kept; run it again with --resume"
        " to go on"], err
    assert _gone(workers), f"workers left running: {_alive(workers)}"
    assert not (tmp_path / "g.h5.lock").exists()
    assert (tmp_path / "g.h5.partial").exists()  # (resumable)


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="PR_SET_PDEATHSIG is Linux's")
def test_a_killed_parent_takes_its_workers_with_it(tmp_path) -> None:
    proc, workers = _start(tmp_path)
    proc.kill()  # SIGKILL: no handler runs in the parent
    proc.communicate(timeout=60)
    assert _gone(workers), f"workers left running: {_alive(workers)}"

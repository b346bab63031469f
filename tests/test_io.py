"""The atomic-write helper: complete files or none, umask permissions, verify, no temp left;
read_json's refusals."""

from __future__ import annotations

import json
import os
import stat
from pathlib import Path

import numpy as np
import pytest

from scn_mujoco.errors import OutputError, ScnError
from scn_mujoco.io import (
    atomic_write,
    read_json,
    save_npz_atomic,
    write_json_atomic,
    write_text_atomic,
)


def _mode(path: Path) -> int:
    return stat.S_IMODE(path.stat().st_mode)


def test_files_get_umask_permissions(tmp_path: Path) -> None:
    old = os.umask(0o022)
    try:
        a = write_text_atomic(tmp_path / "a.txt", "hello")
        b = save_npz_atomic(tmp_path / "sub" / "b.npz", {"x": np.arange(3)})
        os.umask(0o077)
        c = write_json_atomic(tmp_path / "c.json", {"k": 1})
    finally:
        os.umask(old)
    assert _mode(a) == 0o644 and _mode(b) == 0o644
    assert _mode(c) == 0o600
    assert a.read_text() == "hello"
    assert json.loads(c.read_text()) == {"k": 1}
    with np.load(b) as z:
        assert z["x"].tolist() == [0, 1, 2]
    assert sorted(p.name for p in tmp_path.rglob("*")) == ["a.txt", "b.npz", "c.json", "sub"]


def test_failed_write_leaves_target_and_no_temp(tmp_path: Path) -> None:
    target = tmp_path / "out.txt"
    target.write_text("old")

    def broken(tmp: Path) -> None:
        tmp.write_text("half")
        raise OSError(28, "No space left on device")

    with pytest.raises(OutputError, match="No space left on device") as err:
        atomic_write(target, broken, what="report")
    assert str(target) in str(err.value) and "report" in str(err.value)
    assert target.read_text() == "old"
    assert [p.name for p in tmp_path.iterdir()] == ["out.txt"]


def test_verify_refusal_removes_temp(tmp_path: Path) -> None:
    def verify(tmp: Path) -> None:
        if tmp.read_text() != "ok":
            raise ScnError(f"bad content in {tmp.name}")

    with pytest.raises(ScnError, match="bad content"):
        atomic_write(tmp_path / "v.txt", lambda t: t.write_text("nope"), verify=verify)
    assert list(tmp_path.iterdir()) == []
    atomic_write(tmp_path / "v.txt", lambda t: t.write_text("ok"), verify=verify)
    assert (tmp_path / "v.txt").read_text() == "ok"


def test_unwritable_folder_is_one_output_error(tmp_path: Path) -> None:
    blocker = tmp_path / "file"
    blocker.write_text("x")
    with pytest.raises(OutputError, match="cannot write metrics"):
        write_json_atomic(blocker / "metrics.json", {}, what="metrics")


@pytest.mark.parametrize(("text", "reason"), [
    ('{"a": NaN}', "holds NaN"),
    ('{"a": [1, -Infinity]}', "holds -Infinity"),
    ('{"a": 1e400}', "holds 1e400, which is beyond a float"),
    ('{"a": ' * 100_000 + "1" + "}" * 100_000, "nested too deeply"),
    ('{"seed": ' + "9" * 5000 + "}", "holds an integer of 5,000 digits"),
])
def test_read_json_refuses_what_this_project_never_writes(text: str, reason: str,
                                                          tmp_path: Path) -> None:
    path = tmp_path / "x.json"
    path.write_text(text)
    with pytest.raises(ValueError, match=reason):
        read_json(path)


def test_json_written_without_nan_reads_back(tmp_path: Path) -> None:
    data = {"a": [1.5, 2], "b": {"c": None}}
    write_json_atomic(tmp_path / "x.json", data, allow_nan=False)
    assert read_json(tmp_path / "x.json") == data
    with pytest.raises(ValueError):
        write_json_atomic(tmp_path / "y.json", {"a": float("nan")}, allow_nan=False)
    assert not list(tmp_path.glob("*y.json*"))  # refused before anything was written

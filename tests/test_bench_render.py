"""bench render: a tiny real run prints its ratio lines and writes the report keys (no timings)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from scn_mujoco.cli import main


def test_bench_render_report(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    out = tmp_path / "r" / "bench_render.json"
    code = main(["bench", "render", "--size", "320x240", "--max-steps", "3", "--frames", "6",
                 "--block", "3", "--repeats", "3", "--json", str(out)])
    assert code == 0
    rep = json.loads(out.read_text())
    assert rep["overlays"] == ["ArrivedDimming", "Trails", "Labels"]
    assert rep["control_steps"] == 3 and rep["frames"] == 6 and rep["size"] == "320x240"
    for fig in (rep["overlay_renderer"], rep["video"]["write_video"], rep["overlays_off"],
                rep["overlay_share"]["wall"]["overlay_renderer"],
                rep["overlay_share"]["cpu_time"]["overlay_renderer"],
                rep["cpu_time"]["overlay_renderer"], rep["video"]["cpu_time"]["write_video"]):
        r = fig["ratio"]
        assert 0 < r["min"] <= r["median"] <= r["max"] and len(fig["ratios"]) == 3
    assert rep["overlay_geoms_per_frame"] > 3  # trails were added (labels are painted)
    assert rep["video"]["frames"] == 16 and rep["video"]["bytes"] > 0
    fps = rep["video"]["write_video_frames_per_s"]
    assert 0 < fps["min"] <= fps["median"] <= fps["max"]
    text = capsys.readouterr().out
    assert "of the bare renderer (min / median / max" in text and "write_video" in text
    assert "of the same replay with overlays off" in text


@pytest.mark.parametrize("argv", [
    ["--repeats", "2"], ["--size", "big"], ["--size", "8x8"], ["--frames", "0"],
    ["--max-steps", "0"], ["--agents", "0"], ["--seed", "-1"],
])
def test_bench_render_rejects_bad_input(argv: list[str], tmp_path: Path,
                                        capsys: pytest.CaptureFixture) -> None:
    out = tmp_path / "b.json"
    assert main(["bench", "render", *argv, "--json", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("scn-mujoco: error:")
    assert not out.exists()

"""Window protocols (stride, first T, last-T rule): counts and labels on a tiny dataset."""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import pytest

from scn_mujoco.errors import ConfigError
from scn_mujoco.topology import BraidExtractionError, braid_from_positions, to_agent_frame
from scn_mujoco.training.dataset import T_MAX, open_dataset
from scn_mujoco.training.dataset_cli import add_dataset_parser
from scn_mujoco.training.generate import DatasetSpec, generate_dataset
from scn_mujoco.training.windows import WindowSpec


@pytest.fixture(scope="module")
def tiny(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("win") / "atrium3.h5"
    generate_dataset(path, DatasetSpec("atrium", 3, 4, 21), workers=1, chunk_size=2,
                     progress=False)
    return path


def _expected_times(spec: WindowSpec, length: int, longest: int, T_h: int) -> list[int]:
    last = {"inside": length - T_h, "longest": longest - T_h, "padded": T_MAX - 1 - T_h}[spec.last]
    return list(range(spec.first, last + 1, spec.stride))


@pytest.mark.parametrize("spec", [WindowSpec(), WindowSpec(stride=4), WindowSpec(4, last="padded"),
                                  WindowSpec(3, first=5, last="longest")])
def test_window_times_and_labels_equal_a_window_by_window_recomputation(tiny: Path, spec):
    with open_dataset(tiny) as ds:
        pos = ds.positions[()].transpose(3, 0, 2, 1)  # (E, T, n, 2)
        ex = ds.examples("all", with_action=True, windows=spec)
        assert ex.windows == spec
        longest = int(ds.lengths.max())
        want_keys, want_tokens, dropped = [], [], 0
        for e in range(ds.n_experiments):
            for i in range(ds.n_agents):
                for t in _expected_times(spec, int(ds.lengths[e]), longest, ds.T_h):
                    local = to_agent_frame(pos[e, t : t + ds.T_h + 1], ds.starts[e, i],
                                           ds.goals[e, i])
                    try:
                        word = braid_from_positions(local)
                    except BraidExtractionError:
                        dropped += 1
                        continue
                    want_keys.append((e, i, t))
                    want_tokens.append((list(word[: ds.K]) + [0] * ds.K)[: ds.K])
        got = list(zip(ex.experiment.tolist(), ex.agent.tolist(), ex.time.tolist(), strict=True))
        assert got == want_keys
        assert ex.tokens.tolist() == want_tokens
        assert ex.n_dropped == dropped
        c = ds.counts("all", spec)
        assert c["examples"] == len(want_keys)
        assert c["tau1"][0] == sum(1 for w in want_tokens if w[0] == 0)
        if spec.last == "padded":  # windows in the padding exist and are identities
            assert any(t >= ds.lengths[e] for e, _, t in got)
            pairs = zip(got, want_tokens, strict=True)
            assert all(w[0] == 0 for (e, _, t), w in pairs if t >= ds.lengths[e])


def test_stride_divides_the_example_count(tiny: Path):
    with open_dataset(tiny) as ds:
        one = ds.counts("all", WindowSpec())["examples"]
        four = ds.counts("all", WindowSpec(stride=4))["examples"]
    assert 0.2 * one <= four <= 0.3 * one + ds.n_experiments * ds.n_agents


@pytest.mark.parametrize("kw", [{"stride": 0}, {"first": 1}, {"last": "all"}, {"stride": 1.5}])
def test_bad_window_spec_is_refused(kw):
    with pytest.raises(ConfigError):
        WindowSpec(**kw)


def test_window_spec_round_trips_through_a_dict():
    spec = WindowSpec(4, 3, "padded")
    assert WindowSpec.from_dict(spec.to_dict()) == spec
    assert WindowSpec.from_dict(None) == WindowSpec()
    with pytest.raises(ConfigError):
        WindowSpec.from_dict({"stride": 2, "bogus": 1})


def test_info_cli_prints_the_protocol(tiny: Path, capsys: pytest.CaptureFixture):
    p = argparse.ArgumentParser()
    add_dataset_parser(p.add_subparsers())
    args = p.parse_args(["dataset", "info", str(tiny), "--stride", "4", "--windows", "padded"])
    assert args.func(args) == 0
    out = capsys.readouterr().out
    assert "stride 4, first T = 3, last T: padded" in out
    with open_dataset(tiny) as ds:
        total = ds.counts("all", WindowSpec(4, last="padded"))["examples"]
    assert f"| all | 4 | {total:,} |" in out


def test_selected_examples_equal_the_same_rows_of_all_examples(tiny: Path):
    spec = WindowSpec(2, last="padded")
    with open_dataset(tiny) as ds:
        full = ds.examples("all", windows=spec)
        keep = np.array([0, 5, 7, len(full) - 1])
        part = ds.examples("all", windows=spec, select=lambda total: keep)
    np.testing.assert_array_equal(part.inputs, full.inputs[keep])
    np.testing.assert_array_equal(part.tokens, full.tokens[keep])
    np.testing.assert_array_equal(part.time, full.time[keep])

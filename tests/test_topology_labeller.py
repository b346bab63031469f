"""label_windows: agreement with braid_from_positions, invalid windows, shapes."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from scn_mujoco.errors import ConfigError
from scn_mujoco.topology import (
    BraidExtractionError,
    LabelResult,
    SimultaneousCrossingError,
    braid_crossings,
    braid_from_positions,
    label_windows,
    to_agent_frame,
)
from scn_mujoco.topology.labeller import label_agent_frame_windows


def reference(windows: np.ndarray, K: int, angle: float) -> tuple[np.ndarray, np.ndarray]:
    """Per-window braid_from_positions: (tokens (N, K), valid (N,))."""
    tokens = np.zeros((len(windows), K), dtype=np.int64)
    valid = np.ones(len(windows), dtype=bool)
    for i, w in enumerate(windows):
        try:
            word = braid_from_positions(w, angle=angle)
        except (BraidExtractionError, ValueError):
            valid[i] = False
            continue
        head = word[:K]
        tokens[i, : len(head)] = head
    return tokens, valid


def assert_agrees(windows: np.ndarray, K: int, angle: float = 0.0, chunk: int = 2048) -> None:
    result = label_windows(windows, K, angle=angle, chunk=chunk)
    assert isinstance(result, LabelResult)
    assert result.tokens.dtype == np.int8 and result.tokens.shape == (len(windows), K)
    assert result.valid.dtype == bool and result.valid.shape == (len(windows),)
    ref_tokens, ref_valid = reference(windows, K, angle)
    np.testing.assert_array_equal(result.valid, ref_valid)
    np.testing.assert_array_equal(result.tokens.astype(np.int64), ref_tokens)


def random_walks(rng: np.random.Generator, n_win: int, steps: int, n: int) -> np.ndarray:
    start = rng.uniform(-0.5, 0.5, size=(n_win, 1, n, 2))
    moves = rng.normal(0.0, 0.2, size=(n_win, steps - 1, n, 2))
    return np.concatenate([start, start + np.cumsum(moves, axis=1)], axis=1)


def grid_windows(rng: np.random.Generator, n_win: int, steps: int, n: int) -> np.ndarray:
    """Degenerate data: x is a permutation of 0..n-1 at every sample, so many crossings share
    exactly the same interpolated time (commuting or not); y is integer (ties at crossings)."""
    x = np.argsort(rng.random((n_win, steps, n)), axis=-1).astype(float)
    y = rng.integers(0, 3, size=(n_win, steps, n)).astype(float)
    return np.stack([x, y], axis=-1)


@pytest.mark.parametrize("angle", [0.0, 0.3, np.pi / 2])
@pytest.mark.parametrize("n", [2, 3, 4, 5])
def test_agrees_with_braid_from_positions_on_random_walks(n: int, angle: float) -> None:
    rng = np.random.default_rng(100 + n)
    windows = random_walks(rng, 400, 12, n)
    for K in (0, 1, 3, 6):
        assert_agrees(windows, K, angle, chunk=150)


def test_agrees_on_degenerate_simultaneous_crossings() -> None:
    rng = np.random.default_rng(7)
    windows = grid_windows(rng, 1500, 5, 4)
    # The data exercise both kinds of simultaneous crossings.
    kinds = {"commuting": 0, "non-commuting": 0}
    for w in windows:
        try:
            kinds["commuting"] += any(c.simultaneous for c in braid_crossings(w))
        except SimultaneousCrossingError:
            kinds["non-commuting"] += 1
    assert kinds["commuting"] > 50 and kinds["non-commuting"] > 50
    for K in (1, 3, 8):
        assert_agrees(windows, K, chunk=500)
    assert_agrees(grid_windows(rng, 500, 4, 6), 4, chunk=64)


def test_agrees_on_long_windows() -> None:
    rng = np.random.default_rng(8)
    windows = random_walks(rng, 20, 300, 4)  # hundreds of crossings per window
    assert_agrees(windows, 50)


def test_input_layouts() -> None:
    rng = np.random.default_rng(10)
    windows = random_walks(rng, 300, 8, 4)
    expected = label_windows(windows, 3)
    strided = np.repeat(windows, 2, axis=2)[:, :, ::2]  # non-contiguous view of the same data
    np.testing.assert_array_equal(label_windows(strided, 3).tokens, expected.tokens)
    as32 = windows.astype(np.float32)
    np.testing.assert_array_equal(
        label_windows(as32, 3).tokens, label_windows(as32.astype(np.float64), 3).tokens
    )
    tokens, valid = label_windows(windows, np.int64(3), angle=np.float64(0.0))
    np.testing.assert_array_equal(tokens, expected.tokens)


def test_hand_worked_windows() -> None:
    swap_up = [[(0.0, 1.0), (1.0, 0.0)], [(1.0, 1.0), (0.0, 0.0)]]
    swap_down = [[(0.0, 0.0), (1.0, 1.0)], [(1.0, 0.0), (0.0, 1.0)]]
    coincident = [[(0.0, 0.0), (1.0, 1.0)], [(1.0, 0.0), (1.0, 1.0)]]
    tokens, valid = label_windows(np.array([swap_up, swap_down, coincident]), K=2)
    assert tokens.tolist() == [[1, 0], [-1, 0], [0, 0]]
    assert valid.tolist() == [True, True, False]
    four = np.array(
        [
            [(2.0, 1.0), (3.0, 0.0), (0.0, 0.0), (1.0, 1.0)],
            [(3.0, 1.0), (2.0, 0.0), (1.0, 0.0), (0.0, 1.0)],
        ]
    )
    three = np.array([[(0.0, 0.0), (1.0, 1.0), (2.0, 2.0)], [(2.0, 0.0), (1.0, 1.0), (0.0, 2.0)]])
    assert label_windows(four[None], K=3).tokens.tolist() == [[-1, 3, 0]]
    result = label_windows(three[None], K=3)
    assert result.valid.tolist() == [False] and result.tokens.tolist() == [[0, 0, 0]]


def test_non_finite_windows_are_invalid() -> None:
    rng = np.random.default_rng(9)
    windows = random_walks(rng, 50, 6, 3)
    windows[3, 2, 1, 1] = np.nan
    windows[7, 0, 0, 0] = np.inf
    tokens, valid = label_windows(windows, 3)
    assert not valid[3] and not valid[7] and valid.sum() == 48
    assert not tokens[3].any() and not tokens[7].any()
    assert_agrees(np.delete(windows, [3, 7], axis=0), 3)


def test_edge_shapes_and_errors() -> None:
    assert label_windows(np.zeros((0, 5, 3, 2)), 3).tokens.shape == (0, 3)
    one_agent = label_windows(np.random.default_rng(1).normal(size=(4, 5, 1, 2)), 2)
    assert not one_agent.tokens.any() and one_agent.valid.all()
    one_sample = label_windows(np.array([[[(0.0, 0.0), (1.0, 0.0)]]]), 2)
    assert one_sample.valid.tolist() == [True] and not one_sample.tokens.any()
    with pytest.raises(ConfigError):
        label_windows(np.zeros((2, 3, 2)), 3)
    with pytest.raises(ConfigError):
        label_windows(np.zeros((2, 3, 2, 2)), -1)


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    st.integers(2, 4).flatmap(
        lambda n: hnp.arrays(
            np.float64,
            st.tuples(st.integers(1, 8), st.integers(1, 6), st.just(n), st.just(2)),
            elements=st.floats(-2.0, 2.0, width=64),
        )
    ),
    st.integers(0, 4),
    st.sampled_from([0.0, 0.5, np.pi / 2]),
)
def test_agrees_on_hypothesis_windows(windows: np.ndarray, K: int, angle: float) -> None:
    assert_agrees(windows, K, angle, chunk=3)


@pytest.mark.parametrize("n", [2, 4])
def test_agent_frame_windows_equal_label_windows_of_to_agent_frame(n: int) -> None:
    rng = np.random.default_rng(20 + n)
    n_exp, t_max, T_h, K, t_first = 12, 30, 6, 3, 2
    pos = random_walks(rng, n_exp, t_max, n)
    pos[3, 5:9, 0] = pos[3, 5:9, 1]  # coincident agents: dropped windows in every frame
    starts = rng.uniform(-2, 2, size=(n_exp, n, 2))
    goals = rng.uniform(-2, 2, size=(n_exp, n, 2))
    t_last = rng.integers(t_first - 1, t_max - T_h, size=n_exp)  # one experiment may have none
    t_last[0] = t_first - 1
    tokens = np.zeros((n_exp, n, t_max, K), dtype=np.int8)
    status = np.zeros((n_exp, n, t_max), dtype=np.int8)
    label_agent_frame_windows(pos, starts, goals, t_first, t_last, T_h, K, tokens, status)
    want_tok = np.zeros_like(tokens)
    want_st = np.zeros_like(status)
    for e in range(n_exp):
        for i in range(n):
            ts = np.arange(t_first, t_last[e] + 1)
            if ts.size == 0:
                continue
            win = pos[e, ts[:, None] + np.arange(T_h + 1)]
            tok, valid = label_windows(to_agent_frame(win, starts[e, i], goals[e, i]), K)
            want_tok[e, i, ts] = tok
            want_st[e, i, ts] = np.where(valid, 1, 2)
    np.testing.assert_array_equal(tokens, want_tok)
    np.testing.assert_array_equal(status, want_st)
    assert (status == 2).any() and (status == 1).sum() > 100 and tokens.any()
    with pytest.raises(ConfigError):
        label_agent_frame_windows(pos, starts, goals, t_first, t_last + T_h, T_h, K, tokens,
                                  status)


_CACHE_PROBE = """
import numpy as np
from scn_mujoco.topology import _kernel, label_windows
w = np.random.default_rng(0).normal(size=(50, 6, 3, 2))
tok, valid = label_windows(w, 2)
hits = sum(_kernel.label_projected.stats.cache_hits.values())
print(int(valid.sum()), int(np.abs(tok).sum()), hits)
"""


def _probe(root: Path, env: dict[str, str]) -> tuple[int, int, int]:
    out = subprocess.run([sys.executable, "-c", _CACHE_PROBE], env=env, cwd=root, check=True,
                         capture_output=True, text=True).stdout.split()
    return tuple(int(v) for v in out)  # type: ignore[return-value]


def test_kernel_cache_in_a_fresh_copy_and_without_any_writable_cache(tmp_path: Path) -> None:
    """A fresh install compiles once and then loads its on-disk cache; with no writable cache
    location at all (in-tree, NUMBA_CACHE_DIR, user cache) the kernels still compile and run."""
    import scn_mujoco

    w = np.random.default_rng(0).normal(size=(50, 6, 3, 2))
    tok, valid = label_windows(w, 2)
    want = (int(valid.sum()), int(np.abs(tok).sum()))
    src = Path(scn_mujoco.__file__).parent
    blocked = tmp_path / "a-file"
    blocked.write_text("")
    for name, cache_blocked in (("fresh", False), ("read-only", True)):
        root = tmp_path / name
        shutil.copytree(src, root / "scn_mujoco", ignore=shutil.ignore_patterns("__pycache__"))
        env = {k: v for k, v in os.environ.items() if not k.startswith("NUMBA_")}
        env["PYTHONPATH"] = str(root)
        env["XDG_CACHE_HOME"] = str(blocked / "xdg")  # user-wide cache: not creatable
        if cache_blocked:
            (root / "scn_mujoco" / "topology" / "__pycache__").write_text("")  # not a folder
            env["NUMBA_CACHE_DIR"] = str(blocked / "numba")
        assert _probe(root, env) == (*want, 0)  # compiled
        if not cache_blocked:
            hits = _probe(root, env)
            assert hits[:2] == want and hits[2] > 0  # loaded from the on-disk cache

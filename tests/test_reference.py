"""The moved code paths still give the committed reference trajectories, bit for bit.

The references (``tests/data/reference_*.npz``) were recorded before the run assembly was
refactored; see ``tests/reference_runs.py`` for the runs. Bit for bit holds on one platform:
numpy's elementwise functions and numba's kernels round differently on other CPUs, and the
trajectories drift apart chaotically from ~1e-15. A machine whose references are recorded under
``tests/data/platforms/<platform_key()>`` is checked bit for bit against its own; on any other
machine the originals must match bit for bit or, failing that, in every discrete outcome
(arrival steps, contact pairs and steps, the planner's chosen actions and fallbacks) with the
floats within :data:`CLOSE` (a warning then says how to record the machine's own references).
"""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from reference_runs import (
    DATA,
    EPISODES,
    PLATFORMS,
    platform_key,
    run_batch_arrays,
    run_episode_arrays,
)

#: Tolerances of the cross-platform check: positions [m], velocities [m/s], contact depths [m],
#: the planner's entropies [nats]; 5-7x the largest drift measured between the machine that
#: recorded the originals and an AVX2 AMD EPYC one (1.5e-3 m, 3.0e-3 m/s, 1.5e-5 m, 2.1e-3 nats).
CLOSE = {"positions": 1e-2, "velocities": 2e-2, "contacts": 1e-4, "extra_entropy": 1e-2,
         "extra_cost": 1e-2}


def _model_output(key: str) -> bool:
    """The SCN planner's recorded entropies and costs: outputs of the float32 model call, whose
    fused kernels (issue 16) round differently from the recording's (within 2e-5 nats)."""
    return key.startswith("extra_") and ("entropy" in key or "cost" in key)


def _load(path) -> dict[str, np.ndarray]:
    with np.load(path) as z:
        return {k: z[k] for k in z.files}


def _assert_same(got: dict[str, np.ndarray], want: dict[str, np.ndarray]) -> None:
    assert sorted(got) == sorted(want)
    for key, value in want.items():
        assert got[key].shape == value.shape, key
        assert got[key].dtype == value.dtype, key
        if _model_output(key):
            np.testing.assert_allclose(got[key], value, rtol=0, atol=2e-5, err_msg=key)
            continue
        # Bit-identical (trajectories, chosen actions, contacts), NaN (warm-up steps) included.
        assert np.array_equal(got[key], value, equal_nan=value.dtype.kind == "f"), key


def _assert_close(got: dict[str, np.ndarray], want: dict[str, np.ndarray]) -> None:
    """The cross-platform check: discrete outcomes equal, floats within CLOSE."""
    assert sorted(got) == sorted(want)
    for key, value in want.items():
        assert got[key].shape == value.shape, key
        field = key.split(".", 1)[-1]  # the batch's "0.positions" is a positions array
        if field == "contacts":  # (step, a, b, depth): which pairs touched when, exactly
            np.testing.assert_array_equal(got[key][:, :3], value[:, :3], err_msg=key)
            np.testing.assert_allclose(got[key][:, 3], value[:, 3], rtol=0,
                                       atol=CLOSE["contacts"], err_msg=key)
        elif field in CLOSE:
            np.testing.assert_allclose(got[key], value, rtol=0, atol=CLOSE[field],
                                       equal_nan=True, err_msg=key)
        else:  # arrival steps, contact step counts, chosen actions, fallbacks
            assert np.array_equal(got[key], value, equal_nan=value.dtype.kind == "f"), key


def _check(got: dict[str, np.ndarray], file: str) -> None:
    own = PLATFORMS / platform_key() / file
    if own.is_file():
        _assert_same(got, _load(own))
        return
    want = _load(DATA / file)
    try:
        _assert_same(got, want)
    except AssertionError:
        _assert_close(got, want)
        warnings.warn(f"{file}: not bit for bit on this platform ({platform_key()}), within "
                      "the cross-platform tolerances; record its own references with `python "
                      "tests/reference_runs.py --platform` from a commit that gave the originals",
                      stacklevel=2)


@pytest.mark.parametrize("name", sorted(EPISODES))
def test_episode_matches_reference(name: str) -> None:
    _check(run_episode_arrays(name), f"reference_{name}.npz")


def test_batch_loop_matches_reference() -> None:
    _check(run_batch_arrays(), "reference_batch_atrium3.npz")


def test_the_close_check_catches_a_changed_outcome() -> None:
    want = _load(DATA / "reference_scn_sf_atrium4.npz")
    moved = {k: v.copy() for k, v in want.items()}
    moved["positions"][-1, 0, 0] += 0.05  # 5 cm at the last step
    with pytest.raises(AssertionError, match="positions"):
        _assert_close(moved, want)
    other = {k: v.copy() for k, v in want.items()}
    other["extra_chosen_action"][7] += 1  # one other decision
    with pytest.raises(AssertionError, match="extra_chosen_action"):
        _assert_close(other, want)
    _assert_close({k: v.copy() for k, v in want.items()}, want)

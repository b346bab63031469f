"""The moved code paths still give the committed reference trajectories, bit for bit.

The references (``tests/data/reference_*.npz``) were recorded before the run assembly was
refactored; see ``tests/reference_runs.py`` for the runs.
"""

from __future__ import annotations

import numpy as np
import pytest
from reference_runs import DATA, EPISODES, run_batch_arrays, run_episode_arrays


def _model_output(key: str) -> bool:
    """The SCN planner's recorded entropies and costs: outputs of the float32 model call, whose
    fused kernels (issue 16) round differently from the recording's (within 2e-5 nats)."""
    return key.startswith("extra_") and ("entropy" in key or "cost" in key)


def _assert_same(got: dict[str, np.ndarray], path) -> None:
    with np.load(path) as z:
        want = {k: z[k] for k in z.files}
    assert sorted(got) == sorted(want)
    for key, value in want.items():
        assert got[key].shape == value.shape, key
        assert got[key].dtype == value.dtype, key
        if _model_output(key):
            np.testing.assert_allclose(got[key], value, rtol=0, atol=2e-5, err_msg=key)
            continue
        # Bit-identical (trajectories, chosen actions, contacts), NaN (warm-up steps) included.
        assert np.array_equal(got[key], value, equal_nan=value.dtype.kind == "f"), key


@pytest.mark.parametrize("name", sorted(EPISODES))
def test_episode_matches_reference(name: str) -> None:
    _assert_same(run_episode_arrays(name), DATA / f"reference_{name}.npz")


def test_batch_loop_matches_reference() -> None:
    _assert_same(run_batch_arrays(), DATA / "reference_batch_atrium3.npz")

"""Window protocols: which times T of an experiment give learning examples (issue: Table I).

A :class:`WindowSpec` is data, recorded in examples, checkpoints and accuracy reports, so every
figure names the protocol it was computed under. A window at time T has context samples
``T - T_p + 1 .. T``, action samples ``T + 1 .. T + T_f`` and label samples ``T .. T + T_h``
(see :mod:`scn_mujoco.training.examples`). A protocol picks the times

    T = first, first + stride, first + 2 stride, ...   up to the last T allowed by ``last``:

* ``"inside"`` (the project's protocol): ``T + T_h <= length``, every label horizon lies in
  recorded motion;
* ``"longest"``: ``T + T_h <= L``, L the longest experiment of the dataset file; windows of the
  shorter experiments run into their padding (agents parked at their last position);
* ``"padded"``: ``T + T_h <= t_max - 1``, windows over the whole padded tensor X.

Labels of windows inside the experiment are stored in the dataset file; the others are labelled
here from the positions with the same labeller. A window whose samples all lie in the padding
(``T >= length``) shows parked agents only; it equals the window at ``T = length`` of the same
(experiment, agent), which is labelled once and copied.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from scn_mujoco.constants import T_H, T_P
from scn_mujoco.errors import ConfigError
from scn_mujoco.topology import label_windows, to_agent_frame
from scn_mujoco.validation import MAX_STEPS

#: The last-T rules of :class:`WindowSpec`.
LAST_RULES = ("inside", "longest", "padded")


@dataclass(frozen=True)
class WindowSpec:
    """Which window times T are examples (see the module docstring).

    Attributes:
        stride: T advances by this many control steps (1: every step; T_p = 4: the hypothesis
            that fits the paper's Table I).
        first: the first T (T_p - 1: the first full context).
        last: ``"inside"``, ``"longest"`` or ``"padded"``.
    """

    stride: int = 1
    first: int = T_P - 1
    last: str = "inside"

    def __post_init__(self) -> None:
        # no experiment is longer than MAX_STEPS control steps: a larger stride or first T
        # selects nothing (and would overflow the int64 window arithmetic)
        if (not isinstance(self.stride, int) or isinstance(self.stride, bool)
                or not 1 <= self.stride <= MAX_STEPS):
            raise ConfigError(f"--stride (the window stride) must be an integer from 1 to"
                              f" {MAX_STEPS:,}, got {self.stride!r}")
        if not isinstance(self.first, int) or not T_P - 1 <= self.first <= MAX_STEPS:
            raise ConfigError(
                f"first window time must be at least T_p - 1 = {T_P - 1} and at most"
                f" {MAX_STEPS:,}, got {self.first!r}"
            )
        if self.last not in LAST_RULES:
            raise ConfigError(
                f"unknown window rule {self.last!r}; choose one of: {', '.join(LAST_RULES)}"
            )

    @property
    def name(self) -> str:
        """Short label, e.g. ``"stride 4, inside"``."""
        return f"stride {self.stride}, {self.last}"

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready dictionary."""
        return asdict(self)

    @classmethod
    def from_dict(cls, d: Any) -> WindowSpec:
        """Inverse of :meth:`to_dict` (missing keys take the defaults; ConfigError on bad ones)."""
        if d is None:
            return cls()
        if not isinstance(d, dict) or set(d) - {"stride", "first", "last"}:
            raise ConfigError(f"not a window protocol: {d!r}")
        return cls(**d)

    def last_time(
        self, lengths: np.ndarray, t_max: int, T_h: int = T_H, longest: int | None = None
    ) -> np.ndarray:
        """(E,) int64 the last allowed T per experiment (may be < first: no windows).

        Args:
            lengths: (E,) control steps of the experiments.
            t_max: stored samples per experiment.
            T_h: label horizon [steps].
            longest: the dataset's longest experiment (rule "longest"; default lengths.max()).
        """
        lengths = np.asarray(lengths, dtype=np.int64)
        if self.last == "inside":
            return lengths - T_h
        if self.last == "longest":
            top = int(lengths.max(initial=0)) if longest is None else int(longest)
            return np.full_like(lengths, min(top, t_max - 1) - T_h)
        return np.full_like(lengths, t_max - 1 - T_h)

    def mask(
        self, lengths: np.ndarray, t_max: int, T_h: int = T_H, longest: int | None = None
    ) -> np.ndarray:
        """(E, t_max) bool: True where T starts a window of this protocol (see last_time)."""
        t = np.arange(t_max)
        on_grid = (t >= self.first) & ((t - self.first) % self.stride == 0)
        last = self.last_time(lengths, t_max, T_h, longest)
        return on_grid[None, :] & (t[None, :] <= last[:, None])


#: The project's protocol (every step, horizons inside the experiment).
PROJECT_WINDOWS = WindowSpec()


def label_window_set(
    positions: np.ndarray,
    starts: np.ndarray,
    goals: np.ndarray,
    lengths: np.ndarray,
    e: np.ndarray,
    i: np.ndarray,
    t: np.ndarray,
    *,
    T_h: int,
    K: int,
    block: int = 32768,
) -> tuple[np.ndarray, np.ndarray]:
    """Label the windows (e[j], i[j], t[j]) from positions, padding windows included.

    Args:
        positions: (E, t_max, n, 2) world positions [m] (padded: parked after ``lengths``).
        starts, goals: (E, n, 2) [m]; lengths: (E,) control steps.
        e, i, t: (M,) experiment (index into E), agent and window time, ``t + T_h < t_max``.
        T_h, K: label horizon [steps] and tokens kept.

    Returns:
        tokens (M, K) int8 and valid (M,) bool, as :func:`scn_mujoco.topology.label_windows`
        gives for the window samples ``t .. t + T_h`` in agent i's frame.
    """
    e = np.asarray(e, dtype=np.int64)
    i = np.asarray(i, dtype=np.int64)
    t = np.asarray(t, dtype=np.int64)
    # Windows entirely in the padding are copies of the one starting at T = length.
    t_eff = np.minimum(t, np.asarray(lengths, dtype=np.int64)[e])
    key = (e * positions.shape[2] + i) * positions.shape[1] + t_eff
    uniq, inverse = np.unique(key, return_inverse=True)
    tl = uniq % positions.shape[1]
    rest = uniq // positions.shape[1]
    il, el = rest % positions.shape[2], rest // positions.shape[2]
    tokens = np.zeros((uniq.size, K), dtype=np.int8)
    valid = np.zeros(uniq.size, dtype=bool)
    offsets = np.arange(T_h + 1)
    for b0 in range(0, uniq.size, block):
        eb, ib, tb = el[b0 : b0 + block], il[b0 : b0 + block], tl[b0 : b0 + block]
        win = positions[eb[:, None], tb[:, None] + offsets]  # (B, T_h + 1, n, 2)
        s_i, g_i = starts[eb, ib][:, None, None, :], goals[eb, ib][:, None, None, :]
        local = to_agent_frame(win, s_i, g_i)
        tokens[b0 : b0 + block], valid[b0 : b0 + block] = label_windows(local, K)
    return tokens[inverse], valid[inverse]

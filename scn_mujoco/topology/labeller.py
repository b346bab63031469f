"""Batch braid labels: the first K generators of many short windows, by a compiled kernel.

The result agrees exactly with :func:`scn_mujoco.topology.braid_from_positions` (same projection,
interpolation formulas, tolerances and ordering of simultaneous crossings): for every window
``i``, ``valid[i]`` is False exactly when ``braid_from_positions(windows[i], angle=angle)`` would
raise (coincident projection, non-commuting simultaneous crossings, non-adjacent crossing) or the
window holds non-finite values; otherwise ``tokens[i]`` is the first K generators of its word,
0-padded.

Method: a compiled single pass over each window (:mod:`._kernel`): sample by sample, the
coincidence check and the sign changes of every pair, and the crossings of each interval replayed
on the current strand positions as ``braid_crossings`` does. The agent-frame variant
:func:`label_agent_frame_windows` labels every (experiment, agent, T) window of a block of
recorded experiments without building the windows.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from scn_mujoco.errors import ConfigError

#: Windows per kernel call (performance only; the kernel itself holds one window at a time).
CHUNK = 65536


class LabelResult(NamedTuple):
    """Output of :func:`label_windows` (unpacks as ``tokens, valid = label_windows(...)``)."""

    tokens: np.ndarray  #: (N, K) int8 signed tokens: 0 = e / padding, +k, -k.
    valid: np.ndarray  #: (N,) bool: the window's braid is well defined; invalid rows are all 0.


def label_windows(
    windows: np.ndarray, K: int = 3, *, angle: float = 0.0, chunk: int = CHUNK
) -> LabelResult:
    """First K braid generators of each window, 0-padded.

    Args:
        windows: (N, T, n, 2) positions [m]; each window is labelled on its own (strands numbered
            by the window's first sample).
        K: number of generators kept per window (K >= 0).
        angle: projection-axis rotation [rad] (as in ``braid_from_positions``).
        chunk: windows per processing chunk (performance only).

    Returns:
        :class:`LabelResult` ``(tokens (N, K) int8, valid (N,) bool)``. Invalid windows (no
        well-defined braid: see module doc) do not raise; their token rows are 0.
    """
    w = np.asarray(windows, dtype=np.float64)
    if w.ndim != 4 or w.shape[3] != 2 or w.shape[1] < 1 or w.shape[2] < 1:
        raise ConfigError(f"windows must have shape (N, T >= 1, n >= 1, 2), got {w.shape}")
    if int(K) != K or K < 0 or int(chunk) != chunk or chunk < 1:
        raise ConfigError(f"need integers K >= 0 and chunk >= 1, got K={K!r}, chunk={chunk!r}")
    K, chunk = int(K), int(chunk)
    n_win, _, n, _ = w.shape
    if n > 128:
        raise ConfigError(f"int8 tokens support at most 128 agents, got {n}")
    from scn_mujoco.topology import _kernel  # numba: imported (and compiled) on first use

    w = np.ascontiguousarray(w)
    angle = float(angle)
    c, s = float(np.cos(angle)), float(np.sin(angle))
    tokens = np.zeros((n_win, K), dtype=np.int8)
    valid = np.empty(n_win, dtype=bool)
    for c0 in range(0, n_win, chunk):
        c1 = min(c0 + chunk, n_win)
        _kernel.label_projected(w[c0:c1], c, s, angle != 0.0, K, tokens[c0:c1], valid[c0:c1])
    return LabelResult(tokens, valid)


def label_agent_frame_windows(
    positions: np.ndarray,
    starts: np.ndarray,
    goals: np.ndarray,
    t_first: int,
    t_last: np.ndarray,
    T_h: int,
    K: int,
    tokens: np.ndarray,
    status: np.ndarray,
    codes: tuple[int, int] = (1, 2),
) -> None:
    """Label every (experiment e, agent i, T) window in agent i's frame F_i, into given arrays.

    Equal to ``label_windows(to_agent_frame(positions[e, T : T + T_h + 1], starts[e, i],
    goals[e, i]), K)`` for each window (same arithmetic), without building the windows.

    Args:
        positions: (E, t_max, n, 2) world positions [m].
        starts, goals: (E, n, 2) define the frames F_i [m].
        t_first: first window time T (the same for every experiment).
        t_last: (E,) last window time of each experiment (none where below ``t_first``);
            ``t_last[e] + T_h < t_max``.
        T_h: horizon [steps]: a window holds samples T .. T + T_h.
        K: tokens kept per window.
        tokens: (E, n, t_max, K) int8 output, zero outside windows (not touched there).
        status: (E, n, t_max) int8 output: ``codes[0]`` at valid windows, ``codes[1]`` at
            dropped ones, untouched elsewhere.

    Raises:
        ConfigError: bad shapes, a window past ``t_max``, or start == goal.
    """
    from scn_mujoco.topology import _kernel
    from scn_mujoco.topology.frames import _axes

    pos = np.ascontiguousarray(positions, dtype=np.float64)
    if pos.ndim != 4 or pos.shape[3] != 2:
        raise ConfigError(f"positions must have shape (E, t_max, n, 2), got {pos.shape}")
    n_exp, t_max, n, _ = pos.shape
    t_last = np.ascontiguousarray(t_last, dtype=np.int64)
    if (t_last.shape != (n_exp,) or tokens.shape != (n_exp, n, t_max, K)
            or status.shape != (n_exp, n, t_max) or tokens.dtype != np.int8
            or status.dtype != np.int8 or not (tokens.flags.c_contiguous
                                               and status.flags.c_contiguous)):
        raise ConfigError("t_last, tokens or status do not match positions (see docstring)")
    if n_exp and int(t_last.max()) + T_h >= t_max or t_first < 0 or T_h < 0 or K < 0:
        raise ConfigError(f"windows must lie in 0..t_max-1 = {t_max - 1}")
    s, u = _axes(starts, goals)
    if s.shape != (n_exp, n, 2):
        raise ConfigError(f"starts and goals must have shape {(n_exp, n, 2)}, got {s.shape}")
    _kernel.label_agent_frames(
        pos, np.ascontiguousarray(s), np.ascontiguousarray(u[..., 0]),
        np.ascontiguousarray(u[..., 1]), int(t_first), t_last, int(T_h), int(K), tokens, status,
        int(codes[0]), int(codes[1]),
    )

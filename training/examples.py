"""Learning examples from recorded experiments (paper section V-B), vectorised with numpy.

For experiment e, agent i and time step T (``positions[T]`` is the state after T control steps):

* context M_T^i: all agents' positions at samples ``T - T_p + 1 .. T`` (T_p samples ending at T),
  in agent i's frame F_i (origin at its start, y-axis towards its destination);
* action a_T^i: agent i's own positions at samples ``T + 1 .. T + T_f`` in F_i;
* label: the first K generators (0-padded) of the braid word of the x-projection in F_i of all
  agents over samples ``T .. T + T_h`` (the horizon (T, T + T_h], plus sample T so a crossing in
  the first interval is seen), from :func:`scn_mujoco.topology.label_windows` (computed in
  place by its agent-frame variant, without building the windows).

Window range (chosen here): T runs from ``T_p - 1`` (the first full context) to the last T with
``T + T_h <= length`` (the experiment's number of control steps), so every label horizon lies in
recorded motion, never in the padding after the experiment ends. Windows whose braid is not well
defined (coincident projection, non-commuting simultaneous crossings; see the labeller) are
dropped and counted.

Label windows keep the agents in index order (a braid word does not depend on which column holds
which strand); inputs put agent i first, then the others in increasing agent index
(:func:`scn_mujoco.training.features.build_inputs`).
"""

from __future__ import annotations

import numpy as np

from scn_mujoco.errors import ConfigError
from scn_mujoco.topology import to_agent_frame
from scn_mujoco.topology.labeller import label_agent_frame_windows

from .features import build_inputs

#: ``label_status`` codes: no window at (agent, T), labelled window, dropped window.
STATUS_NONE = 0
STATUS_VALID = 1
STATUS_DROPPED = 2

def window_mask(lengths: np.ndarray, t_max: int, T_p: int, T_h: int) -> np.ndarray:
    """Which times T start a window: (E, t_max) bool, ``T_p - 1 <= T`` and ``T + T_h <= length``.

    Args:
        lengths: (E,) number of control steps of each experiment (samples 0..length are real).
        t_max: number of stored samples per experiment.
        T_p: context samples; T_h: label horizon [steps].
    """
    t = np.arange(t_max)
    lengths = np.asarray(lengths, dtype=np.int64)
    return (t[None, :] >= T_p - 1) & (t[None, :] + T_h <= lengths[:, None])


def label_experiments(
    positions: np.ndarray,
    starts: np.ndarray,
    goals: np.ndarray,
    lengths: np.ndarray,
    *,
    T_p: int,
    T_h: int,
    K: int,
) -> tuple[np.ndarray, np.ndarray]:
    """Labels of every (experiment, agent, T) window.

    Args:
        positions: (E, t_max, n, 2) world positions [m], padded after each experiment's end.
        starts, goals: (E, n, 2) the agents' starts and destinations [m] (define the frames F_i).
        lengths: (E,) control steps of each experiment.
        T_p, T_h, K: context samples, label horizon [steps], tokens kept.

    Returns:
        ``tokens`` (E, n, t_max, K) int8 signed tokens (0 where there is no valid window) and
        ``status`` (E, n, t_max) int8 (:data:`STATUS_NONE` / ``_VALID`` / ``_DROPPED``).
    """
    pos = np.asarray(positions, dtype=np.float64)
    if pos.ndim != 4 or pos.shape[3] != 2:
        raise ConfigError(f"positions must have shape (E, t_max, n, 2), got {pos.shape}")
    n_exp, t_max, n, _ = pos.shape
    tokens = np.zeros((n_exp, n, t_max, K), dtype=np.int8)
    status = np.zeros((n_exp, n, t_max), dtype=np.int8)
    lengths = np.asarray(lengths, dtype=np.int64)
    if lengths.shape != (n_exp,):
        raise ConfigError(f"lengths must have shape ({n_exp},), got {lengths.shape}")
    # The windows of window_mask: T = T_p - 1 .. length - T_h (and T + T_h < t_max).
    t_last = np.minimum(lengths - T_h, t_max - 1 - T_h)
    label_agent_frame_windows(pos, starts, goals, T_p - 1, t_last, T_h, K, tokens, status,
                              (STATUS_VALID, STATUS_DROPPED))
    return tokens, status


def self_first_orders(n: int) -> np.ndarray:
    """(n, n) int64: row i lists agent i, then the other agents in increasing index."""
    return np.array([[i] + [j for j in range(n) if j != i] for i in range(n)], dtype=np.int64)


def build_examples(
    positions: np.ndarray,
    starts: np.ndarray,
    goals: np.ndarray,
    experiment: np.ndarray,
    agent: np.ndarray,
    time: np.ndarray,
    *,
    T_p: int,
    T_f: int,
    with_action: bool = True,
) -> np.ndarray:
    """Model inputs of the examples (experiment[j], agent[j], time[j]).

    Args:
        positions: (E, t_max, n, 2) world positions [m] of the experiments the indices refer to.
        starts, goals: (E, n, 2) starts and destinations [m].
        experiment, agent, time: (N,) integer indices into the E axis, the agents and the samples;
            each needs ``time - T_p + 1 >= 0`` and ``time + T_f < t_max``.
        T_p, T_f: context and action samples.
        with_action: append agent i's action (the action-conditioned model) or not.

    Returns:
        float32 (N, T_p + T_f, 2n + 1) (or (N, T_p, 2n + 1) without action), see ``build_inputs``.
    """
    pos = np.asarray(positions, dtype=np.float64)
    n = pos.shape[2]
    e = np.asarray(experiment, dtype=np.int64)
    i = np.asarray(agent, dtype=np.int64)
    t = np.asarray(time, dtype=np.int64)
    steps = np.arange(-T_p + 1, (T_f if with_action else 0) + 1)
    order = self_first_orders(n)[i]  # (N, n)
    # (N, S, n, 2): sample t + s of agent order[j, k] of experiment e[j].
    win = pos[e[:, None, None], t[:, None, None] + steps[None, :, None], order[:, None, :]]
    local = to_agent_frame(win, starts[e, i][:, None, None, :], goals[e, i][:, None, None, :])
    context = local[:, :T_p]
    action = local[:, T_p:, 0] if with_action else None
    return build_inputs(context, action)

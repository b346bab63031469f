"""Entropy of the evaluation model's topology distribution P(tau | M_T^i) (paper Fig. 10).

For agent i of an experiment's scene (m agents) and time step T (``positions[T]``, the state
after T control steps), the context M_T^i is every agent's position at samples
``T - T_p + 1 .. T`` in agent i's frame F_i (origin at its start, y-axis towards its
destination), agent i first and the others in increasing index: the layout of the training
examples and of the SCN planner's context. The evaluation model for m agents (context-only,
``scn_n{m}_context``) gives P(tau | M_T^i) over every braid word of length <= K
(``topologies(m, K)``); its Shannon entropy [nats] is the sample at (i, T).

Window range: T runs from ``T_p - 1`` (the first full context) while the agent is under way,
i.e. up to ``arrival_step - 1`` for an agent that arrives and up to the last recorded sample for
one that never does. The entropy at step T is measured on the state after T steps, so the x-axis
of Fig. 10 is the control step T.

**Arrival rule of the entropy (every condition alike)**: an agent that has arrived has entropy 0
from its arrival step to the end of the time axis (the paper: once the agents quiesce at their
goals "all entropies converge to zero"). So every measured agent of every condition has a sample
at every step from ``T_p - 1`` to the time limit, and a profile at step T averages the same
agents #2..#n of the same scenarios in every condition (:func:`entropy_with_arrivals`).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from scn_mujoco.constants import T_P
from scn_mujoco.errors import ConfigError
from scn_mujoco.topology import to_agent_frame, topologies
from scn_mujoco.trajectory import Trajectory

#: Windows per model call (bounds the decoder's prefix-tree batch; all windows of one
#: experiment trajectory normally fit in one call).
MAX_BATCH = 4096


def window_steps(traj: Trajectory, agent: int, T_p: int = T_P) -> np.ndarray:
    """Time steps T of agent ``agent``'s entropy windows (see module docstring), (W,) int64."""
    a = int(traj.arrival_steps[agent])
    last = a - 1 if a >= 0 else traj.n_steps
    return np.arange(T_p - 1, last + 1, dtype=np.int64)


def contexts(traj: Trajectory, agent: int, steps: np.ndarray, T_p: int = T_P) -> np.ndarray:
    """Contexts M_T^i of one agent, (W, T_p, m, 2) [m] in F_i, agent first.

    Args:
        traj: the experiment's trajectory (m agents).
        agent: the observing agent i.
        steps: (W,) time steps T >= T_p - 1.
    """
    m = traj.n_agents
    order = np.array([agent] + [j for j in range(m) if j != agent])
    idx = steps[:, None] + np.arange(-T_p + 1, 1)[None, :]  # (W, T_p)
    window = traj.positions[idx][:, :, order]  # (W, T_p, m, 2)
    return to_agent_frame(window, traj.starts[agent], traj.goals[agent])


def entropy_samples(
    traj: Trajectory, agents: np.ndarray, model: Any, t_max: int | None = None
) -> np.ndarray:
    """Entropy of P(tau | M_T^i) for each agent and step, NaN where there is no window.

    Args:
        traj: the experiment's trajectory (m agents).
        agents: (A,) observing agents i (indices into the scene).
        model: a context-only TopologyPredictor for m agents.
        t_max: length of the time axis (default ``traj.n_steps + 1``).

    Returns:
        (A, t_max) entropies [nats]; one batched model call for all windows (split in blocks of
        :data:`MAX_BATCH`).

    Raises:
        ConfigError: the model is for another agent count or needs an action.
    """
    from scn_mujoco.training.features import build_inputs
    from scn_mujoco.training.model import entropy

    m = traj.n_agents
    cfg = model.config
    if cfg.n != m or cfg.with_action:
        raise ConfigError(
            f"the entropy of a {m}-agent experiment needs a context-only model for n={m}, got"
            f" n={cfg.n} (with_action={cfg.with_action})"
        )
    T_p = cfg.T_p
    t_len = traj.n_steps + 1 if t_max is None else int(t_max)
    out = np.full((len(agents), t_len), np.nan)
    steps = [window_steps(traj, int(i), T_p) for i in agents]
    steps = [s[s < t_len] for s in steps]
    total = sum(len(s) for s in steps)
    if total == 0:
        return out
    ctx = np.concatenate(
        [contexts(traj, int(i), s, T_p) for i, s in zip(agents, steps, strict=True) if len(s)]
    )
    inputs = build_inputs(ctx)
    words = topologies(m, cfg.K)
    h = np.empty(total)
    for lo in range(0, total, MAX_BATCH):
        probs = model.topology_distribution(inputs[lo: lo + MAX_BATCH], words)
        h[lo: lo + MAX_BATCH] = entropy(probs.astype(np.float64))
    pos = 0
    for row, s in enumerate(steps):
        out[row, s] = h[pos: pos + len(s)]
        pos += len(s)
    return out


def entropy_with_arrivals(
    traj: Trajectory, agents: np.ndarray, model: Any, t_max: int
) -> np.ndarray:
    """:func:`entropy_samples` with the arrival rule: 0 from each agent's arrival step on.

    Args:
        traj: the experiment's trajectory (m agents).
        agents: (A,) observing agents.
        model: a context-only TopologyPredictor for m agents.
        t_max: length of the time axis (time limit + 1).

    Returns:
        (A, t_max) entropies [nats]: NaN before step ``T_p - 1``, the model's entropy while the
        agent is under way, 0 from its arrival step to ``t_max - 1``. An agent that never
        arrives has samples up to the trajectory's last step (the time limit).
    """
    out = entropy_samples(traj, agents, model, t_max)
    T_p = model.config.T_p
    for row, i in enumerate(agents):
        a = int(traj.arrival_steps[int(i)])
        if a >= 0:
            out[row, max(a, T_p - 1):] = 0.0
    return out


def profile(samples: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Mean entropy per time step over every (scenario, agent) sample, and the sample counts.

    Args:
        samples: (N, t_max) entropies [nats], NaN where there is no window.

    Returns:
        ``mean`` (t_max,) [nats] (NaN where the count is 0) and ``count`` (t_max,) int64.
    """
    valid = np.isfinite(samples)
    count = valid.sum(axis=0)
    total = np.where(valid, samples, 0.0).sum(axis=0)
    with np.errstate(invalid="ignore", divide="ignore"):
        mean = np.where(count > 0, total / np.maximum(count, 1), np.nan)
    return mean, count.astype(np.int64)

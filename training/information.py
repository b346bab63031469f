"""How much the action tells the model: information gain and the planner's entropy spread.

* **Information gain** of the action [nats]: mean log P(true tau | M, a) of the action model
  minus mean log P(true tau | M) of the context model, over the same windows (the test split).
  Zero when the action carries nothing the context does not; positive when it sharpens the
  prediction of what actually happened.
* **Entropy spread** [nats]: for a window's context, the planner's 31 candidate actions (its
  action set around the direction to the goal, from the agent's position at T, every action
  whether collision-free or not) each get H(a), the entropy of P(tau | M, a); the spread is
  max H - min H. The median over windows says how much room the cost's H term has to steer.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from scn_mujoco.errors import DatasetError

from .features import POSITION_SCALE, build_inputs
from .model import TopologyPredictor, entropy

#: Called with the number of windows just done (a progress bar's ``update``).
Progress = Callable[[int], object] | None


def mean_log_prob(model: TopologyPredictor, inputs: np.ndarray, tokens: np.ndarray,
                  batch_size: int = 50_000, progress: Progress = None) -> float:
    """Mean log P(tokens | inputs) [nats] over examples (N, T, F) / (N, K), float64 sum."""
    if len(inputs) != len(tokens) or len(inputs) == 0:
        raise DatasetError(f"{len(inputs)} inputs and {len(tokens)} token rows (need N > 0)")
    total = 0.0
    for s in range(0, len(inputs), batch_size):
        total += float(model.log_prob(inputs[s : s + batch_size],
                                      tokens[s : s + batch_size]).astype(np.float64).sum())
        if progress is not None:
            progress(min(batch_size, len(inputs) - s))
    return total / len(inputs)


def info_gain_nats(action_model: TopologyPredictor, context_model: TopologyPredictor,
                   action_inputs: np.ndarray, context_inputs: np.ndarray, tokens: np.ndarray,
                   batch_size: int = 50_000, progress: Progress = None) -> float:
    """Mean log P(tau | M, a) - mean log P(tau | M) [nats] on the same N windows.

    Args:
        action_inputs: (N, T_p + T_f, 2n+1); context_inputs: (N, T_p, 2n+1), the same windows.
        tokens: (N, K) the true words.
        progress: called with each batch's window count, twice per window (both models).
    """
    if len(action_inputs) != len(context_inputs):
        raise DatasetError(f"{len(action_inputs)} action windows but {len(context_inputs)} "
                           "context windows")
    return (mean_log_prob(action_model, action_inputs, tokens, batch_size, progress)
            - mean_log_prob(context_model, context_inputs, tokens, batch_size, progress))


def candidate_actions_local(position: np.ndarray, goal_distance: np.ndarray) -> np.ndarray:
    """The planner's action set in the agent frame F_i: (N, A, T_f, 2) waypoints [m].

    Args:
        position: (N, 2) the agent's position at T in F_i [m].
        goal_distance: (N,) |destination - start| [m]: the destination is (0, D) in F_i.
    """
    from scn_mujoco.controllers.scn import action_offsets

    _, offsets = action_offsets()  # (A, W, 2) around heading 0 = towards the goal
    to_goal = np.stack([-position[:, 0], goal_distance - position[:, 1]], axis=1)
    theta = np.arctan2(to_goal[:, 1], to_goal[:, 0])
    c, s = np.cos(theta), np.sin(theta)
    rot = np.stack([np.stack([c, -s], -1), np.stack([s, c], -1)], -2)  # (N, 2, 2)
    return position[:, None, None, :] + np.einsum("awj,nij->nawi", offsets, rot)


def entropy_spreads(model: TopologyPredictor, context_inputs: np.ndarray,
                    goal_distance: np.ndarray, words: list,
                    progress: Progress = None) -> np.ndarray:
    """(N,) max - min over the planner's candidate actions of H(P(tau | M, a)) [nats].

    Args:
        model: an action-conditioned model.
        context_inputs: (N, T_p, 2n+1) context features (as built by ``build_inputs``).
        goal_distance: (N,) [m] distance from each window's agent start to its destination.
        words: every braid word of length <= K (``topologies(n, K)``).
        progress: called with 1 after each window.
    """
    N, T_p, F = context_inputs.shape
    n = (F - 1) // 2
    context = context_inputs[:, :, : 2 * n].reshape(N, T_p, n, 2).astype(np.float64)
    context = context * POSITION_SCALE
    actions = candidate_actions_local(context[:, -1, 0], np.asarray(goal_distance, float))
    A = actions.shape[1]
    out = np.empty(N)
    for j in range(N):
        ctx = np.broadcast_to(context[j], (A, T_p, n, 2))
        H = entropy(model.topology_distribution(build_inputs(ctx, actions[j]), words))
        out[j] = float(np.max(H) - np.min(H))
        if progress is not None:
            progress(1)
    return out

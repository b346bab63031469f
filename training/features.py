"""Input features of the topology predictor (paper section V-B).

One example is the context M_T (the system path over the last ``T_p`` steps) followed, for the
action-conditioned model, by the planning agent's action a_T (its own path over the next ``T_f``
steps), all expressed in the planning agent's frame F_i (DESIGN.md: origin at the agent's start,
y-axis towards its destination).

Layout of one time step (``2 n + 1`` features)::

    [x_0, y_0, x_1, y_1, ..., x_{n-1}, y_{n-1}, is_action]

Agent 0 is the planning agent, then the other agents in increasing agent index
(``"self-first-then-increasing-index"``). Positions are divided by :data:`POSITION_SCALE`.
On context steps every agent's xy is filled and ``is_action = 0``; on action steps only the
planning agent's xy is filled (the others are 0) and ``is_action = 1``.

Action features (a model option, :data:`ACTION_FEATURES`, recorded in its checkpoint):

* ``"positions"`` (the paper's, the default): the layout above;
* ``"relative"`` (chosen here): the model fills the empty slots of action step s = 1..T_f with
  the planning agent's offset from each other agent's constant-velocity extrapolation,
  ``a_s - (x_j(T) + s (x_j(T) - x_j(T - 1)))`` for j = 1..n-1 (same scale). It is a fixed linear
  map of the inputs above (:func:`relative_action`), applied inside the model, so every caller
  still builds the same inputs; it hands the encoder the quantity a braid turns on (who passes
  whose x, and on which side) instead of leaving the subtraction to be learned. A context
  model with this option reads, after its context, T_f steps of the planning agent's own
  constant-velocity extrapolation in the same layout (:func:`constant_velocity_steps`): the
  relative model's architecture without the action's information, the fair baseline for its
  information gain.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from scn_mujoco.constants import T_F, T_P
from scn_mujoco.errors import ConfigError

#: Positions [m] are divided by this [m] so that features of the 4 m atrium lie near [-2, 2].
POSITION_SCALE = 4.0

#: Name of the agent ordering used in the feature vector.
AGENT_ORDER = "self-first-then-increasing-index"

#: How a model reads its action steps (module docstring); the first is the default.
ACTION_FEATURES = ("positions", "relative")


@dataclass(frozen=True)
class FeatureLayout:
    """Description of the feature tensor, stored in checkpoint metadata.

    Attributes:
        n: number of agents.
        T_p: context steps.
        T_f: action steps (0 for the context-only model).
        position_scale: divisor applied to positions [m].
        order: agent ordering inside a step.
        action_features: how the model reads the action steps (:data:`ACTION_FEATURES`).
    """

    n: int
    T_p: int = T_P
    T_f: int = T_F
    position_scale: float = POSITION_SCALE
    order: str = AGENT_ORDER
    action_features: str = ACTION_FEATURES[0]

    @property
    def n_features(self) -> int:
        """Features per time step: ``2 n + 1``."""
        return n_features(self.n)

    @property
    def n_steps(self) -> int:
        """Time steps per example: ``T_p + T_f``."""
        return self.T_p + self.T_f

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready dictionary (adds ``n_features``)."""
        d = asdict(self)
        d["n_features"] = self.n_features
        return d


def n_features(n: int) -> int:
    """Number of features per time step for ``n`` agents: ``2 n + 1``."""
    if n < 2:
        raise ConfigError(f"the topology predictor needs n >= 2 agents, got n={n}")
    return 2 * n + 1


def feature_layout(n: int, with_action: bool = True) -> FeatureLayout:
    """The layout used by :func:`build_inputs` for ``n`` agents (T_f = 0 without action)."""
    n_features(n)
    return FeatureLayout(n=n, T_p=T_P, T_f=T_F if with_action else 0)


def build_inputs(context: np.ndarray, action: np.ndarray | None = None) -> np.ndarray:
    """Build model inputs from contexts and (optionally) actions.

    Args:
        context: (B, T_p, n, 2) positions [m] of all agents in the planning agent's frame F_i,
            planning agent first, then the others in increasing agent index.
        action: (B, T_f, 2) the planning agent's own future positions [m] in F_i, or None.

    Returns:
        float32 array (B, T_p + T_f, 2 n + 1) (or (B, T_p, 2 n + 1) without action): per step the
        flattened xy of the n agents divided by :data:`POSITION_SCALE`, last feature 1.0 on
        action steps else 0.0; on action steps only the first agent's xy is filled.

    Raises:
        ConfigError: on arrays of the wrong rank or mismatched batch sizes.
    """
    context = np.asarray(context)
    if context.ndim != 4 or context.shape[-1] != 2:
        raise ConfigError(f"context must have shape (B, T_p, n, 2), got {context.shape}")
    b, t_p, n, _ = context.shape
    f = n_features(n)
    t_f = 0
    if action is not None:
        action = np.asarray(action)
        if action.ndim != 3 or action.shape[-1] != 2 or action.shape[0] != b:
            raise ConfigError(f"action must have shape (B={b}, T_f, 2), got {action.shape}")
        t_f = action.shape[1]
    out = np.zeros((b, t_p + t_f, f), dtype=np.float32)
    out[:, :t_p, : 2 * n] = context.reshape(b, t_p, 2 * n) / POSITION_SCALE
    if action is not None:
        out[:, t_p:, 0:2] = action / POSITION_SCALE
        out[:, t_p:, -1] = 1.0
    return out


def check_action_features(name: str) -> str:
    """``name`` if it is one of :data:`ACTION_FEATURES`, else ConfigError."""
    if name not in ACTION_FEATURES:
        raise ConfigError(f"action features must be one of {', '.join(ACTION_FEATURES)}, "
                          f"got {name!r}")
    return name


def relative_action(inputs: Any, n: int, T_p: int = T_P) -> Any:
    """The ``"relative"`` action features: a copy of inputs (B, T_p + T_f, 2n+1), numpy or torch,
    whose action step s (1-based) holds in slots 2j, 2j+1 (j = 1..n-1) the planning agent's
    position minus agent j's constant-velocity extrapolation s steps past the last context step.

    Slots 0-1 and the flag are kept; applying it twice gives the same result.
    """
    out = inputs.copy() if isinstance(inputs, np.ndarray) else inputs.clone()
    others = _extrapolate(inputs[:, : T_p], inputs.shape[1] - T_p, slice(2, 2 * n))
    own = inputs[:, T_p:, 0:2]  # (B, T_f, 2)
    tiled = np.tile(own, (1, 1, n - 1)) if isinstance(own, np.ndarray) else own.repeat(1, 1, n - 1)
    out[:, T_p:, 2 : 2 * n] = tiled - others
    return out


def constant_velocity_steps(inputs: Any, T_f: int = T_F, T_p: int = T_P) -> Any:
    """Context inputs (B, T_p, 2n+1), numpy or torch, followed by T_f action steps holding the
    planning agent's constant-velocity extrapolation (slots 0-1, flag 1, other slots 0)."""
    context = inputs[:, :T_p]
    shape = (inputs.shape[0], T_f, inputs.shape[2])
    if isinstance(inputs, np.ndarray):
        extra, cat = np.zeros(shape, dtype=inputs.dtype), np.concatenate
    else:
        import torch

        extra, cat = inputs.new_zeros(shape), torch.cat
    extra[:, :, 0:2] = _extrapolate(context, T_f, slice(0, 2))
    extra[:, :, -1] = 1.0
    return cat([context, extra], 1)


def _extrapolate(context: Any, steps: int, slots: slice) -> Any:
    """(B, steps, width): the feature slots of context (B, T_p, F) carried on at their last
    step's velocity, 1..steps steps past the last context step (numpy or torch, as given)."""
    last = context[:, -1, slots]
    velocity = last - context[:, -2, slots]  # per step
    if isinstance(context, np.ndarray):
        s = np.arange(1, steps + 1, dtype=context.dtype)
    else:
        import torch

        s = torch.arange(1, steps + 1, dtype=context.dtype, device=context.device)
    return last[:, None, :] + s[None, :, None] * velocity[:, None, :]

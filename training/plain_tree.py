"""The prefix tree scored with plain ``torch.nn.LSTM`` calls: the reference and a limit.

:func:`plain_tree_distribution` computes what
:meth:`~scn_mujoco.training.scorer.PrefixTreeScorer.topology_distribution` computes, the way a
straightforward PyTorch implementation would: the model's own ``nn.LSTM`` encoder over all
B rows and T steps, then per tree level one ``nn.LSTM`` decoder step on every prefix row (the
parents' states repeated for their children), the model's embedding and head, ``log_softmax``,
and the words' log-probabilities gathered from the per-level tables. No fused weights, no
shared-context shortcut, no buffers. Tests compare the fast scorer with it (and with
:meth:`~scn_mujoco.training.model.TopologyPredictor.log_prob`, the teacher-forced forward);
``scn-mujoco bench planner`` times it as the model call of a plain implementation.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
import torch

from .model import ArrayLike, TopologyPredictor


def plain_tree_distribution(model: TopologyPredictor, inputs: ArrayLike,
                            topologies: Sequence[Any]) -> np.ndarray:
    """(B, W) float32 probabilities of the W words for (B, T, 2n+1) inputs, via nn.LSTM.

    The model is put in eval mode for the call (no dropout) and restored.
    """
    x = model._as_inputs(inputs)
    scorer = model.__dict__.get("_scorer")
    if scorer is None:
        from .scorer import PrefixTreeScorer

        scorer = model.__dict__["_scorer"] = PrefixTreeScorer(model)
    gather = scorer._row_gather_index(topologies)  # per-row table of the same levels
    B, V, C, K = x.shape[0], model.V, model.V - 1, model.K
    W = gather.numel() // K
    if B == 0:
        return np.zeros((0, W), dtype=np.float32)
    was_training = model.training
    model.eval()
    try:
        with torch.inference_mode():
            _, (h, c) = model.encoder(model.encoder_inputs(x))  # (L, B, H) each
            parts = []
            tokens = torch.full((B,), model.start_index, dtype=torch.int64)
            for j in range(K):
                out, (h, c) = model.decoder(model.embedding(tokens)[:, None], (h, c))
                parts.append(torch.log_softmax(model.head(out[:, 0]), dim=-1).view(B, -1))
                if j + 1 < K:  # every non-e token after every row: children prefix-major
                    h = h.repeat_interleave(C, dim=1)
                    c = c.repeat_interleave(C, dim=1)
                    tokens = torch.arange(1, V).repeat(h.shape[1] // C)
            table = torch.cat(parts + [torch.zeros(B, 1)], dim=1)
            lp = table.index_select(1, gather).view(B, W, K).sum(-1)
            return lp.exp_().numpy()
    finally:
        model.train(was_training)

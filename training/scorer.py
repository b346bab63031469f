"""Fast inference of the topology predictor: every word's probability via a prefix tree.

The planner scores all braid words of length <= K for its candidate actions in one call
(:meth:`PrefixTreeScorer.topology_distribution`). Decoder states are shared between words with a
common prefix: step 1 runs on B rows, step 2 on B (V-1) rows (each non-e first token), step j on
B (V-1)^(j-1) rows. The decoder's LSTM cells are evaluated directly from the weights (recurrent
products once per parent state, one sigmoid per gate block, the weights transposed and reordered
once and cached until a parameter changes); word probabilities are then gathered from the tree.
When every row shares one context (the planner's case), the encoder runs the context once.

The training path and the plain inference (``log_prob``, greedy decoding) stay in
:mod:`scn_mujoco.training.model`; :meth:`TopologyPredictor.topology_distribution` delegates here.
"""

from __future__ import annotations

from collections import OrderedDict
from collections.abc import Sequence
from typing import Any

import numpy as np
import torch
from torch import Tensor

from scn_mujoco.errors import ConfigError

from .model import ArrayLike, TopologyPredictor, _word_of, token_index_lut


class PrefixTreeScorer:
    """Prefix-tree scorer bound to one model (reads its weights; never trains).

    Args:
        model: the topology predictor whose probabilities are computed.
    """

    def __init__(self, model: TopologyPredictor) -> None:
        self.model = model
        self._gather_cache: OrderedDict[tuple[Any, ...], Tensor] = OrderedDict()
        self._fast: dict[str, list[Tensor]] = {}
        self._fast_key: tuple[tuple[int, int], ...] | None = None

    def topology_distribution(self, inputs: ArrayLike, topologies: Sequence[Any]) -> np.ndarray:
        """Probabilities of every word of a list, for a batch of inputs (no dropout, no grad).

        Decoder states are shared between words with a common prefix: step 1 runs on B rows,
        step 2 on B (V-1) rows (each non-e first token), step j on B (V-1)^(j-1) rows. The LSTM
        cells are evaluated directly from the weights (recurrent products once per parent state,
        one sigmoid per gate block); word probabilities are then gathered from the prefix tree.

        Args:
            inputs: (B, T, 2n+1) features.
            topologies: W items, each a Topology (with ``.word``) or a sequence of non-zero
                signed tokens of length <= K (e.g. ``topologies(n, K)``).

        Returns:
            (B, W) float32 probabilities, not renormalised: they sum to 1 over the list of all
            words of length <= K.
        """
        x = self.model._as_inputs(inputs)
        gather = self._gather_index(topologies)
        B, W = x.shape[0], gather.numel() // self.model.K
        if B == 0:
            return np.zeros((0, W), dtype=np.float32)
        with torch.inference_mode():
            table = self._prefix_tree_logp(x)
            table = torch.cat([table, table.new_zeros(B, 1)], dim=1)
            lp = table.index_select(1, gather).view(B, W, self.model.K).sum(-1)
            return lp.exp_().numpy()

    def _gather_index(self, topologies: Sequence[Any]) -> Tensor:
        """(W K,) column indices into the prefix-tree log-prob table for a list of words.

        Table layout per input row (see :meth:`_prefix_tree_logp`): step j (0-based) holds
        C^j prefixes of non-e tokens (C = V-1, row-major over the prefix tokens' indices - 1),
        each with V log-probs; one extra zero column (index M) pads words shorter than K-1.
        Results are cached per list of words (LRU of 32).
        """
        try:
            key: tuple[Any, ...] = tuple(getattr(t, "word", t) for t in topologies)
            cached = self._gather_cache.get(key)
        except TypeError:  # unhashable items (lists, arrays): normalise first
            key = tuple(_word_of(t) for t in topologies)
            cached = self._gather_cache.get(key)
        if cached is not None:
            self._gather_cache.move_to_end(key)
            return cached
        V, C, K, n = self.model.V, self.model.V - 1, self.model.K, self.model.n
        offsets = [0]
        for j in range(K):
            offsets.append(offsets[-1] + C**j * V)
        lut = token_index_lut(n)
        index = np.full((len(key), K), offsets[-1], dtype=np.int64)
        for w_i, item in enumerate(key):
            w = _word_of(item)
            if len(w) > K:
                raise ConfigError(f"braid word {w} is longer than K={K}")
            if any(abs(t) > n - 1 for t in w):
                raise ConfigError(f"braid word {w} has a token out of range for n={n}")
            ids = [int(lut[t + n - 1]) for t in w]
            prefix = 0
            for j in range(min(len(w) + 1, K)):
                tok = ids[j] if j < len(w) else 0
                index[w_i, j] = offsets[j] + prefix * V + tok
                if j < len(w):
                    prefix = prefix * C + (ids[j] - 1)
        result = torch.from_numpy(index.reshape(-1))
        self._gather_cache[key] = result
        if len(self._gather_cache) > 32:
            self._gather_cache.popitem(last=False)
        return result

    def _fast_weights(self) -> dict[str, list[Tensor]]:
        """Decoder LSTM weights transposed, gates reordered (i, f, o, g), g rows scaled by -2.

        With that layout one sigmoid covers all gates: tanh(g) = 1 - 2 sigmoid(-2 g). Cached
        until a parameter changes (tracked by data pointer and in-place version counter).
        """
        m = self.model
        params = [*m.decoder.parameters(), *m.embedding.parameters(), *m.head.parameters()]
        key = tuple((p.data_ptr(), p._version) for p in params)
        if self._fast_key == key:
            return self._fast
        H, L = self.model.config.hidden, self.model.config.layers
        perm = torch.cat(
            [torch.arange(0, 2 * H), torch.arange(3 * H, 4 * H), torch.arange(2 * H, 3 * H)]
        )
        scale = torch.ones(4 * H)
        scale[3 * H :] = -2.0
        out: dict[str, list[Tensor]] = {}
        with torch.no_grad():
            dec = self.model.decoder
            w_ih, w_hh, bias = [], [], []
            for i in range(L):
                wi = getattr(dec, f"weight_ih_l{i}")[perm] * scale[:, None]
                wh = getattr(dec, f"weight_hh_l{i}")[perm] * scale[:, None]
                b = (getattr(dec, f"bias_ih_l{i}") + getattr(dec, f"bias_hh_l{i}"))[perm]
                w_ih.append(wi.t().contiguous())
                w_hh.append(wh.t().contiguous())
                bias.append((b * scale).contiguous())
            out["dec_ih"], out["dec_hh"], out["dec_b"] = w_ih, w_hh, bias
            tok = torch.addmm(out["dec_b"][0], self.model.embedding.weight, out["dec_ih"][0])
            out["dec_tok"] = [tok.contiguous()]  # (V+1, 4H) layer-0 input part incl. bias
            out["head_w"] = [self.model.head.weight.t().contiguous()]
            out["head_b"] = [self.model.head.bias.detach().clone()]
        self._fast, self._fast_key = out, key
        return out

    @staticmethod
    def _cell(gates: Tensor, c_prev: Tensor | None, H: int) -> tuple[Tensor, Tensor]:
        """LSTM cell from gate pre-activations laid out (i, f, o, -2 g) (overwritten).

        Args:
            gates: (..., 4H) pre-activations.
            c_prev: previous cell state broadcastable to (..., H), or None for zeros.
            H: hidden size.

        Returns:
            (h, c), each (..., H).
        """
        s = torch.sigmoid_(gates)
        i, f, o, sg = s[..., :H], s[..., H : 2 * H], s[..., 2 * H : 3 * H], s[..., 3 * H :]
        c = torch.addcmul(i, i, sg, value=-2.0)  # i tanh(g)
        if c_prev is not None:
            c = torch.addcmul(c, f, c_prev)
        sc = torch.sigmoid_(torch.mul(c, -2.0))
        return torch.addcmul(o, o, sc, value=-2.0), c  # o tanh(c)

    def _encode_shared_context(self, x: Tensor) -> tuple[Tensor, Tensor]:
        """Encoder final (h, c), each (L, B, H).

        When every row has the same context (the planner scoring candidate actions in one
        scene), the T_p context steps run once on one row and only the action steps on B rows.
        """
        B, tp = x.shape[0], self.model.config.T_p
        if (
            self.model.config.with_action
            and B > 1
            and torch.equal(x[:, :tp], x[:1, :tp].expand_as(x[:, :tp]))
        ):
            _, (h, c) = self.model.encoder(x[:1, :tp])
            state = (h.expand(-1, B, -1).contiguous(), c.expand(-1, B, -1).contiguous())
            _, (h, c) = self.model.encoder(x[:, tp:], state)
            return h, c
        _, (h, c) = self.model.encoder(x)
        return h, c

    def _prefix_tree_logp(self, x: Tensor) -> Tensor:
        """(B, M) log-probs of every token after every non-e prefix of length < K,
        M = sum_j (V-1)^j V, prefix-major per row (see :meth:`_gather_index`)."""
        w = self._fast_weights()
        H, L, V, B = self.model.config.hidden, self.model.config.layers, self.model.V, x.shape[0]
        was_training = self.model.encoder.training
        self.model.encoder.eval()  # no dropout between the encoder's layers at inference
        try:
            h0, c0 = self._encode_shared_context(x)
        finally:
            self.model.encoder.train(was_training)
        hs, cs = list(h0.unbind(0)), list(c0.unbind(0))
        tok = w["dec_tok"][0]
        parts = []
        for j in range(self.model.K):
            child = tok[V : V + 1] if j == 0 else tok[1:V]  # start token, then non-e tokens
            n_child = child.shape[0]
            inp = x  # replaced by layer 0's output
            for i in range(L):
                if i == 0:  # child holds the input part and the bias
                    rec = torch.mm(hs[i], w["dec_hh"][i]).unsqueeze(1)  # (P, 1, 4H) shared
                    gates = rec + child.unsqueeze(0)
                else:  # bias added on the P parent rows, not on the P C child rows
                    rec = torch.addmm(w["dec_b"][i], hs[i], w["dec_hh"][i]).unsqueeze(1)
                    gates = torch.mm(inp, w["dec_ih"][i]).view(-1, n_child, 4 * H).add_(rec)
                h, c = self._cell(gates, cs[i].unsqueeze(1), H)
                hs[i], cs[i] = h.reshape(-1, H), c.reshape(-1, H)
                inp = hs[i]
            logits = torch.addmm(w["head_b"][0], inp, w["head_w"][0])
            parts.append(torch.log_softmax(logits, dim=-1).view(B, -1))
        return torch.cat(parts, dim=1)

"""Hand-fused LSTM inference for the prefix-tree scorer: fused weights and kernel plans.

``torch.nn.LSTM`` pays a fixed cost per call and allocates fresh outputs; at the planner's sizes
(1 to 64 rows, hidden 80) that cost is most of the work, and unfused elementwise kernels pass
over the gates five to seven times. Here the weights are transposed once (:class:`FusedLSTM`),
every product is one ``torch.mm`` into a buffer, and a whole cell (gate sums,
nonlinearities, state update) is one compiled pass (:func:`~._lstm_kernel.lstm_cells`). A
computation is laid out once per batch shape as a *plan*: a list of zero-argument calls on
fixed views of preallocated buffers (:class:`EncoderPlan`; the decoder tree in
:mod:`~scn_mujoco.training.scorer`), so a call only runs kernels: no allocation, no view
building, no shape logic.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import torch
from torch import Tensor, nn

from ._lstm_kernel import lstm_cells, lstm_row_sequence

#: A planned kernel call: no arguments, writes into its buffers.
Op = Callable[[], object]


@dataclass(frozen=True)
class FusedLSTM:
    """One ``nn.LSTM``'s float32 weights for the plans, per layer l (gates i, f, g, o).

    Attributes:
        w_ih: per layer, (in_l, 4H) input weights, transposed.
        w_hh: per layer, (H, 4H) recurrent weights, transposed.
        bias: per layer, (4H,) b_ih + b_hh.
        hidden: H.
    """

    w_ih: tuple[Tensor, ...]
    w_hh: tuple[Tensor, ...]
    bias: tuple[Tensor, ...]
    hidden: int

    @classmethod
    def from_module(cls, lstm: nn.LSTM) -> FusedLSTM:
        """Copy the weights of a unidirectional ``nn.LSTM``."""
        w_ih, w_hh, bias = [], [], []
        with torch.no_grad():
            for i in range(lstm.num_layers):
                # (CPU copies: the fused kernels run on the CPU whatever the model's device)
                w_ih.append(getattr(lstm, f"weight_ih_l{i}").detach().cpu().float().t()
                            .contiguous())
                w_hh.append(getattr(lstm, f"weight_hh_l{i}").detach().cpu().float().t()
                            .contiguous())
                b = getattr(lstm, f"bias_ih_l{i}").detach() + getattr(lstm, f"bias_hh_l{i}")
                bias.append(b.cpu().float().contiguous())
        return cls(tuple(w_ih), tuple(w_hh), tuple(bias), lstm.hidden_size)

    @property
    def layers(self) -> int:
        """Number of stacked layers L."""
        return len(self.w_ih)


class BufferPool:
    """Named float32 storage that plans of different batch shapes share.

    Plans run one at a time and write every buffer before reading it, so a plan for B rows and
    one for B' rows may use the same storage for the same role: memory stays that of the
    largest plan, not the sum over shapes. A request larger than the storage grows it (to at
    least twice its size) and bumps :attr:`generation`; plans built before hold the old storage
    and are rebuilt by their owner.
    """

    def __init__(self) -> None:
        self._store: dict[str, Tensor] = {}
        self.generation = 0

    def take(self, name: str, *shape: int) -> Tensor:
        """A zero-initialised-once (shape) view of the storage ``name``."""
        n = int(np.prod(shape))
        t = self._store.get(name)
        if t is None or t.numel() < n:
            t = torch.zeros(max(n, 2 * (0 if t is None else t.numel())))
            self._store[name] = t
            self.generation += 1
        return t[:n].view(*shape)


@dataclass(frozen=True)
class CellState:
    """Rows of cell states inside a 2-D buffer: row p is ``array[p * stride + offset]``."""

    array: np.ndarray
    stride: int
    offset: int


def cell_op(pre: np.ndarray, pre_p: int, pre_c: int, pre_off: int, rec: np.ndarray,
            rec_p: int, bias: np.ndarray, c_prev: CellState, c_out: np.ndarray,
            h_out: np.ndarray, out_p: int, out_off: int, P: int, nc: int) -> Op:
    """The call of :func:`~._lstm_kernel.lstm_cells` with these arguments (see there)."""
    a = (pre, pre_p, pre_c, pre_off, rec, rec_p, bias, c_prev.array, c_prev.stride,
         c_prev.offset, c_out, h_out, out_p, out_off, P, nc)
    return lambda: lstm_cells(*a)


class EncoderPlan:
    """The encoder over (B, T, F) inputs as a kernel plan on its own buffers.

    With ``shared`` (every row has the same first ``context_steps`` steps: the planner scoring
    its candidate actions in one scene) the context runs once on one row and only the remaining
    steps run on the B rows; otherwise all T steps run on B rows. Layers run one after the
    other over all steps (layer-major), so each layer's input product is one ``addmm``.

    Args:
        w: the encoder's fused weights.
        rows: B.
        steps: T.
        features: F.
        context_steps: T_p, the steps shared when ``shared``.
        shared: see above.
        pool: where the buffers come from.

    Attributes:
        h: per layer, (B, H) final hidden states (views of the buffers, valid after :meth:`run`).
        c: per layer, the final cell states of the B rows.
    """

    def __init__(self, w: FusedLSTM, rows: int, steps: int, features: int, context_steps: int,
                 shared: bool, pool: BufferPool) -> None:
        H = w.hidden
        tp = context_steps if shared and 0 < context_steps < steps else 0
        phases = [(1, tp), (rows, steps - tp)] if tp else [(rows, steps)]
        self.shared_steps = tp
        self.inputs = [pool.take(f"enc.in{k}", r * t, features)  # filled by run()
                       for k, (r, t) in enumerate(phases)]
        self._inputs_np = [v.numpy().reshape(r, t, features)
                           for v, (r, t) in zip(self.inputs, phases, strict=True)]
        zero_c = CellState(np.zeros((1, H), dtype=np.float32), 0, 0)
        zero_rec = np.zeros((1, 4 * H), dtype=np.float32)
        self.ops: list[Op] = []
        self.h: list[Tensor] = []
        self.c: list[CellState] = []
        inputs = self.inputs
        for layer in range(w.layers):
            outs = []
            h: Tensor | None = None  # (rows or 1, H) state before the step
            c = zero_c
            for k, ((r, t), inp) in enumerate(zip(phases, inputs, strict=True)):
                name = f"enc.{layer}.{k}."
                seq, cell = pool.take(name + "h", r * t, H), pool.take(name + "c", r * t, H)
                xw = pool.take(name + "xw", r * t, 4 * H)
                self.ops.append(_mm(inp, w.w_ih[layer], xw))
                if r == 1 and h is None:  # one row from a zero state: one compiled call
                    a = (xw.numpy(), w.w_hh[layer].numpy(), w.bias[layer].numpy(), seq.numpy(),
                         cell.numpy(), np.zeros(4 * H, dtype=np.float32))
                    self.ops.append(lambda a=a: lstm_row_sequence(*a))
                    h = seq.view(1, t, H)[:, t - 1]
                    c = CellState(cell.numpy(), 0, t - 1)
                    outs.append(seq)
                    continue
                for s in range(t):
                    if h is None:
                        rec, rec_p = zero_rec, 0
                    else:
                        rec_t = pool.take(name + "rec", h.shape[0], 4 * H)
                        self.ops.append(_mm(h, w.w_hh[layer], rec_t))
                        rec, rec_p = rec_t.numpy(), int(h.shape[0] == r)
                    self.ops.append(cell_op(xw.numpy(), t, 0, s, rec, rec_p,
                                            w.bias[layer].numpy(), c, cell.numpy(), seq.numpy(),
                                            t, s, r, 1))
                    h = seq.view(r, t, H)[:, s]
                    c = CellState(cell.numpy(), t if r > 1 else 0, s)
                outs.append(seq)
            assert h is not None  # every phase has at least one step
            self.h.append(h)  # the last phase runs on all B rows
            self.c.append(c)
            inputs = outs

    def run(self, x: np.ndarray) -> None:
        """Encode float32 x (B, T, F); the final states land in :attr:`h` and :attr:`c`."""
        tp = self.shared_steps
        if tp:
            np.copyto(self._inputs_np[0], x[:1, :tp])
            np.copyto(self._inputs_np[1], x[:, tp:])
        else:
            np.copyto(self._inputs_np[0], x)
        for op in self.ops:
            op()


def _mm(a: Tensor, b: Tensor, out: Tensor) -> Op:
    return lambda: torch.mm(a, b, out=out)

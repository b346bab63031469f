"""Compiled LSTM cell kernel (numba): gate sums, nonlinearities and state update in one pass.

One call updates ``P x nc`` rows: row (p, c) reads its pre-activations from two sources, a row
of ``pre`` (an input product, or a token's row of the embedding table) and a row of ``rec``
(a recurrent product, shared by the nc children of parent p), and its previous cell state from a
row of ``cprev``; it writes c and h. Row indices are affine in (p, c) so that every array is a
C-contiguous 2-D buffer (vectorised inner loop) while the caller maps rows to tree children,
shared contexts or time steps. Gates are in PyTorch's order (i, f, g, o).

tanh is Eigen's float32 rational approximation (13/6, argument clamped to +-7.9053, where
float32 tanh rounds to +-1), max abs error 3e-7 against float64 tanh; sigmoid(x) =
0.5 + 0.5 tanh(x / 2). Division by zero cannot occur (the denominator is >= 4.9e-3), so numba's
numpy error model is used, which lets LLVM vectorise the loop.

Compilation is cached on disk (``cache=True``) where numba finds a writable cache directory;
elsewhere it compiles in memory on first use.
"""

from __future__ import annotations

import math

import numpy as np

from scn_mujoco._numba import jit

_A1, _A3, _A5 = 4.89352455891786e-03, 6.37261928875436e-04, 1.48572235717979e-05
_A7, _A9 = 5.12229709037114e-08, -8.60467152213735e-11
_A11, _A13 = 2.00018790482477e-13, -2.76076847742355e-16
_B0, _B2 = 4.89352518554385e-03, 2.26843463243900e-03
_B4, _B6 = 1.18534705686654e-04, 1.19825839466702e-06
_CLAMP = 7.90531110763549805


def _jit(**options):  # noqa: ANN003, ANN202 - decorator factory
    """The project's :func:`~scn_mujoco._numba.jit` with fastmath and numpy's error model (the
    planner's float32 cells need neither IEEE order nor exceptions)."""
    return jit(fastmath=True, error_model="numpy", **options)


@_jit(inline="always")
def _tanh(x):  # noqa: ANN001, ANN202
    cl = np.float32(_CLAMP)
    x = cl if x > cl else x
    x = -cl if x < -cl else x
    x2 = x * x
    p = np.float32(_A13)
    p = p * x2 + np.float32(_A11)
    p = p * x2 + np.float32(_A9)
    p = p * x2 + np.float32(_A7)
    p = p * x2 + np.float32(_A5)
    p = p * x2 + np.float32(_A3)
    p = p * x2 + np.float32(_A1)
    q = np.float32(_B6)
    q = q * x2 + np.float32(_B4)
    q = q * x2 + np.float32(_B2)
    q = q * x2 + np.float32(_B0)
    return x * p / q


@_jit()
def tanh_array(x, out):  # noqa: ANN001, ANN201
    """out[i] = tanh(x[i]) for 1-D float32 arrays (the kernel's tanh, for tests)."""
    for i in range(x.shape[0]):
        out[i] = _tanh(x[i])


@_jit()
def lstm_cells(pre, pre_p, pre_c, pre_off, rec, rec_p, bias, cprev, c_p,  # noqa: ANN001, ANN201
               c_off, c_out, h_out, out_p, out_off, P, nc):
    """LSTM cells for rows (p, c), p < P, c < nc (float32, C-contiguous, 2-D except bias).

    Row (p, c) uses pre[p pre_p + c pre_c + pre_off] + rec[p rec_p] + bias as its (4H,) gate
    pre-activations (i, f, g, o), cprev[p c_p + c_off] as its (H,) previous cell state, and
    writes c_out and h_out at row p out_p + c + out_off.
    """
    H = c_out.shape[1]
    half = np.float32(0.5)
    for p in range(P):
        b = p * rec_p
        cc = p * c_p + c_off
        for c in range(nc):
            a = p * pre_p + c * pre_c + pre_off
            row = p * out_p + c + out_off
            for k in range(H):
                i = half * _tanh(half * (pre[a, k] + rec[b, k] + bias[k])) + half
                f = half * _tanh(half * (pre[a, H + k] + rec[b, H + k] + bias[H + k])) + half
                g = _tanh(pre[a, 2 * H + k] + rec[b, 2 * H + k] + bias[2 * H + k])
                o = half * _tanh(half * (pre[a, 3 * H + k] + rec[b, 3 * H + k] + bias[3 * H + k]))
                o += half
                cell = f * cprev[cc, k] + i * g
                c_out[row, k] = cell
                h_out[row, k] = o * _tanh(cell)


@_jit()
def log_softmax_columns(logits, bias, out, offset):  # noqa: ANN001, ANN201
    """Token-major log-softmax: out[offset + v N + r] = log_softmax(logits[r] + bias)[v].

    Args:
        logits: (N, V) float32 head products of N rows.
        bias: (V,) float32 head bias.
        out: 1-D float32 table (written at offset .. offset + V N - 1).
        offset: first index written.
    """
    N, V = logits.shape
    for r in range(N):
        m = logits[r, 0] + bias[0]
        for v in range(1, V):
            m = max(m, logits[r, v] + bias[v])
        total = 0.0
        for v in range(V):
            total += math.exp(logits[r, v] + bias[v] - m)
        lse = m + math.log(total)
        for v in range(V):
            out[offset + v * N + r] = logits[r, v] + bias[v] - lse


@_jit()
def gather_words(flat, codes, B, C, offsets, out):  # noqa: ANN001, ANN201
    """out[b, w] = exp(sum_j table(b, codes[w, j])) for the flat table of a B-row tree.

    Args:
        flat: 1-D float32 table: level j's (V, B C^j) block starts at offsets[j]; token v
            after prefix p of row b sits at offsets[j] + v B C^j + b C^j + p.
        codes: (W, K, 3) int64 (level j, prefix p, token v) per word position; j < 0 pads.
        B: rows; C: non-e tokens (V - 1).
        offsets: (K,) int64 level starts.
        out: (B, W) float32 probabilities (output).
    """
    W, K = codes.shape[0], codes.shape[1]
    for b in range(B):
        for w in range(W):
            s = 0.0
            for j in range(K):
                lev = codes[w, j, 0]
                if lev >= 0:
                    span = C**lev
                    s += flat[offsets[lev] + codes[w, j, 2] * B * span + b * span
                              + codes[w, j, 1]]
            out[b, w] = math.exp(s)


@_jit()
def lstm_row_sequence(xw, w_hh, bias, seq, cell, gates):  # noqa: ANN001, ANN201
    """One row through T steps of an LSTM layer from a zero state (a shared context).

    Args:
        xw: (T, 4H) float32 input products of the steps (without bias).
        w_hh: (H, 4H) float32 transposed recurrent weights (gates i, f, g, o).
        bias: (4H,) float32 b_ih + b_hh.
        seq, cell: (T, H) float32 h and c of every step (outputs).
        gates: (4H,) float32 scratch.
    """
    T, H = seq.shape
    G = 4 * H
    half = np.float32(0.5)
    for t in range(T):
        for j in range(G):
            gates[j] = xw[t, j] + bias[j]
        if t > 0:
            for k in range(H):
                hk = seq[t - 1, k]
                for j in range(G):
                    gates[j] += hk * w_hh[k, j]
        for k in range(H):
            i = half * _tanh(half * gates[k]) + half
            f = half * _tanh(half * gates[H + k]) + half
            g = _tanh(gates[2 * H + k])
            o = half * _tanh(half * gates[3 * H + k]) + half
            c = i * g
            if t > 0:
                c += f * cell[t - 1, k]
            cell[t, k] = c
            seq[t, k] = o * _tanh(c)

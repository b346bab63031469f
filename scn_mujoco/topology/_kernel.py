"""Compiled single-pass braid labelling kernels (numba), used by :mod:`.labeller`.

One window is read once, sample by sample: the projected separations of every pair at sample
t + 1 are compared with those at t (coincidence check and sign change in the same pass), and the
crossings of each interval are replayed on the current strand positions exactly as
:func:`scn_mujoco.topology.braid_crossings` does (same arithmetic: d = x'_a - x'_b,
s = d0 / (d0 - d1), y' = y0 + s (y1 - y0); stable ordering by s, chained simultaneity groups,
disjoint strands and adjacency checked, groups emitted in increasing position k).

Compilation is cached on disk (``cache=True``) where numba finds a writable cache directory
(next to this file, else the user cache, else ``NUMBA_CACHE_DIR``); where none is writable the
kernels are compiled in memory on first use instead.
"""

from __future__ import annotations

import numpy as np

from scn_mujoco._numba import jit as _jit
from scn_mujoco.topology._crossings import COINCIDENCE_TOL, SIMULTANEITY_TOL


@_jit
def _label_xy(xy, K, out, pos, d, cp, cf, cl, cr, cpos, ck):  # noqa: ANN001, ANN202
    """Label one projected window; return True when its braid is well defined.

    xy: (T, n, 2) C-contiguous float64 projected coordinates (x', y'); out: (K,) int8 row
    (written from 0, caller zeroes it); scratch: pos (n,), cp/cl/cr/ck (P,) int64, d/cf (P,)
    float64, cpos (P,) bool. Non-finite values make the window invalid (v - v != 0 for inf and NaN).
    On an invalid window ``out`` may hold partial tokens (the caller clears it).
    """
    n_t, n, _ = xy.shape
    # Sample 0: coincidence, finiteness and initial positions (rank of x'; no ties once
    # non-coincident). d holds x'_a - x'_b of every pair at the current sample.
    for a in range(n):
        pos[a] = 0
        u = xy[0, a, 0]
        v = xy[0, a, 1]
        if not (u - u == 0.0 and v - v == 0.0):  # not finite
            return False
    p = 0
    for a in range(n):
        for b in range(a + 1, n):
            d0 = xy[0, a, 0] - xy[0, b, 0]
            if not abs(d0) >= COINCIDENCE_TOL:
                return False
            if d0 < 0:
                pos[b] += 1
            else:
                pos[a] += 1
            d[p] = d0
            p += 1
    emitted = 0
    for t in range(n_t - 1):
        for a in range(n):
            u = xy[t + 1, a, 0]
            v = xy[t + 1, a, 1]
            if not (u - u == 0.0 and v - v == 0.0):
                return False
        m = 0
        p = 0
        for a in range(n):
            xa = xy[t + 1, a, 0]
            for b in range(a + 1, n):
                d1 = xa - xy[t + 1, b, 0]
                if not abs(d1) >= COINCIDENCE_TOL:
                    return False
                d0 = d[p]
                d[p] = d1
                if (d0 < 0) != (d1 < 0):
                    s = d0 / (d0 - d1)
                    # stable insertion by fraction (ties keep pair order)
                    j = m
                    while j > 0 and s < cf[j - 1]:
                        cp[j] = cp[j - 1]
                        cf[j] = cf[j - 1]
                        cl[j] = cl[j - 1]
                        cr[j] = cr[j - 1]
                        j -= 1
                    cp[j] = p
                    cf[j] = s
                    if d0 < 0:
                        cl[j] = a
                        cr[j] = b
                    else:
                        cl[j] = b
                        cr[j] = a
                    m += 1
                p += 1
        if m == 0:
            continue
        g0 = 0
        while g0 < m:
            g1 = g0 + 1
            while g1 < m and cf[g1] - cf[g1 - 1] < SIMULTANEITY_TOL:
                g1 += 1
            if g1 - g0 > 1:  # simultaneous: strands must be disjoint
                for i in range(g0, g1):
                    for j in range(i + 1, g1):
                        if (cl[i] == cl[j] or cl[i] == cr[j] or cr[i] == cl[j]
                                or cr[i] == cr[j]):
                            return False
            for i in range(g0, g1):
                k = pos[cl[i]] + 1
                if pos[cr[i]] != k:
                    return False
                ck[i] = k
                if emitted < K:
                    s = cf[i]
                    a = cl[i]
                    b = cr[i]
                    ya = xy[t, a, 1] + s * (xy[t + 1, a, 1] - xy[t, a, 1])
                    yb = xy[t, b, 1] + s * (xy[t + 1, b, 1] - xy[t, b, 1])
                    cpos[i] = ya - yb > 0  # left strand a has the larger y'
            # emit in increasing k (insertion sort of the group's indices by k)
            for i in range(g0, g1):
                cp[i] = i
            for i in range(g0 + 1, g1):
                v = cp[i]
                j = i
                while j > g0 and ck[cp[j - 1]] > ck[v]:
                    cp[j] = cp[j - 1]
                    j -= 1
                cp[j] = v
            for i in range(g0, g1):
                e = cp[i]
                if emitted < K:
                    out[emitted] = ck[e] if cpos[e] else -ck[e]
                    emitted += 1
            for i in range(g0, g1):
                k = ck[i]
                pos[cl[i]] = k
                pos[cr[i]] = k - 1
            g0 = g1
    return True


@_jit
def label_projected(w, c, s, rotate, K, tokens, valid):  # noqa: ANN001, ANN202
    """Label windows w (N, T, n, 2) float64 into tokens (N, K) int8 (zeroed) and valid (N,).

    ``rotate``: project with x' = c x + s y, y' = -s x + c y; else read x, y directly.
    """
    n_win, n_t, n, _ = w.shape
    P = n * (n - 1) // 2
    xy = np.empty((n_t, n, 2))
    pos = np.empty(n, np.int64)
    cp = np.empty(P, np.int64)
    cl = np.empty(P, np.int64)
    cr = np.empty(P, np.int64)
    ck = np.empty(P, np.int64)
    cf = np.empty(P)
    cpos = np.empty(P, np.bool_)
    d = np.empty(P)
    for i in range(n_win):
        if rotate:
            ok = True
            for t in range(n_t):
                for a in range(n):
                    px = w[i, t, a, 0]
                    py = w[i, t, a, 1]
                    ok = ok and px - px == 0.0 and py - py == 0.0  # finite input
                    xy[t, a, 0] = c * px + s * py
                    xy[t, a, 1] = -s * px + c * py
            ok = ok and _label_xy(xy, K, tokens[i], pos, d, cp, cf, cl, cr, cpos, ck)
        else:
            ok = _label_xy(w[i], K, tokens[i], pos, d, cp, cf, cl, cr, cpos, ck)
        if not ok:
            tokens[i, :] = 0
        valid[i] = ok
    return 0


@_jit
def label_agent_frames(pos, starts, ux, uy, t_first, t_last, T_h, K, tokens, status, st_valid,
                       st_dropped):  # noqa: ANN001, ANN202
    """Label every (experiment e, agent i, time T) window in agent i's frame, in place.

    pos (E, t_max, n, 2) world positions [m]; starts (E, n, 2); ux, uy (E, n) unit y-axis of
    F_i (as :func:`scn_mujoco.topology.to_agent_frame` computes it); windows T = t_first ..
    t_last[e] (inclusive; none where t_last[e] < t_first) cover samples T .. T + T_h.
    Writes tokens (E, n, t_max, K) int8 and status (E, n, t_max) int8 (zeroed by the caller):
    ``st_valid`` or ``st_dropped`` at every window. Local coordinates use to_agent_frame's
    arithmetic: p - start, then x = u_y p_x - u_x p_y, y = u_x p_x + u_y p_y.
    """
    n_exp, t_max, n, _ = pos.shape
    n_t = T_h + 1
    P = n * (n - 1) // 2
    xy = np.empty((n_t, n, 2))
    pp = np.empty(n, np.int64)
    cp = np.empty(P, np.int64)
    cl = np.empty(P, np.int64)
    cr = np.empty(P, np.int64)
    ck = np.empty(P, np.int64)
    cf = np.empty(P)
    cpos = np.empty(P, np.bool_)
    d = np.empty(P)
    for e in range(n_exp):
        for i in range(n):
            sx = starts[e, i, 0]
            sy = starts[e, i, 1]
            ax = ux[e, i]
            ay = uy[e, i]
            for T in range(t_first, t_last[e] + 1):
                for t in range(n_t):
                    for a in range(n):
                        px = pos[e, T + t, a, 0] - sx
                        py = pos[e, T + t, a, 1] - sy
                        xy[t, a, 0] = ay * px - ax * py
                        xy[t, a, 1] = ax * px + ay * py
                row = tokens[e, i, T]
                ok = _label_xy(xy, K, row, pp, d, cp, cf, cl, cr, cpos, ck)
                if ok:
                    status[e, i, T] = st_valid
                else:
                    row[:] = 0
                    status[e, i, T] = st_dropped
    return 0

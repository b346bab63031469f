"""Compiled social force for one scene (numba), bit for bit equal to ``social_accelerations``.

:func:`scn_mujoco.controllers.social_force.social_accelerations` stays the reference (the batch
loop uses it); :class:`SceneSocialForce` computes the same accelerations, capped velocities and
forces for one scene of a few agents without numpy's per-call overhead. Bit identity is kept by
doing exactly the floating-point operations numpy does, in the same order:

* planar vectors are complex numbers in the reference; a real operand of a complex operation is
  promoted to ``x + 0i``, so a real times a complex is ``(x br - 0 bi, x bi + 0 br)`` and a
  complex divided by a real is numpy's Smith division, ``rat = 0 / x``,
  ``scl = 1 / (x + 0 rat)``, ``((ar + ai rat) scl, (ai - ar rat) scl)`` (not ``a / x``); the
  zero terms are kept, so signed zeros come out as in numpy (numpy's fused multiply-adds give
  the same results here because every product they fuse with is exact);
* ``.sum(axis=-1)`` of complex numbers is numpy's reduction: ``+0`` plus the pairwise sum
  (sequential from ``-0`` below 4 terms, else 8 accumulators over (re, im) pairs, combined as
  ``(r0 + r2) + (r4 + r6)``, then the remainder);
* ``np.abs`` of complex numbers and ``np.exp`` are not compiled: numpy picks SIMD code for them
  (an FMA-based hypot, an AVX-512 or SVML exp) whose results can differ by an ulp from libm's.
  The kernels write their arguments into one contiguous buffer each and numpy's own ufuncs
  evaluate them (contiguous arrays take the same per-element code path as in the reference).

So one call is three kernels and two ufunc calls on preallocated buffers. The anisotropic
field-of-view weighting (some c != 1; a complex times a complex, where numpy's fused
multiply-add matters), other arenas and more than 64 agents use the numpy reference instead.

Compilation is cached on disk (``cache=True``) where numba finds a writable cache directory.
"""

from __future__ import annotations

import numpy as np

from scn_mujoco._numba import jit as _jit

_EPS = 1e-9
#: Most agents the kernels handle (numpy's pairwise sum has one block up to 128 doubles).
MAX_AGENTS = 64


# Packed layout (few arguments: numba's dispatch costs per argument).
#   pmat (8, n): v0, tau_a, V0, sigma, U0, R, step_time, v_max per agent;
#   geo (5,): atrium (1.0 / 0.0), atrium radius, hallway half length, half width, walls W;
#   cbuf complex: [to_goal (n) | r (n n) | q (n n) | z (n) | wall normals (W), hallway];
#   fbuf float64: [moduli (L) | exp arguments (X) | exponentials (X) | b (n n) | total (n n)
#                  | zv (4 n) | row (2 max(n, W)) | acc (2 n)], L = 2 n + 2 n n, X = n n + n W.
_V0, _TAU, _VV0, _SIGMA, _U0, _R, _STEP, _VMAX = range(8)


def layout(n: int, W: int) -> dict[str, tuple[int, int]]:
    """(start, stop) of each part of ``fbuf`` for n agents and W walls."""
    L = 2 * n + 2 * n * n
    X = n * n + n * W
    parts = {}
    at = 0
    for name, size in (("moduli", L), ("xbuf", X), ("ex", X), ("b", n * n), ("total", n * n),
                       ("zv", 4 * n), ("row", 2 * max(n, W)), ("acc", 2 * n)):
        parts[name] = (at, at + size)
        at += size
    return parts


@_jit
def _offsets(n, W):  # noqa: ANN001, ANN202
    L = 2 * n + 2 * n * n
    X = n * n + n * W
    xb = L
    ex = xb + X
    bo = ex + X
    to = bo + n * n
    zv = to + n * n
    row = zv + 4 * n
    acc = row + 2 * max(n, W)
    return xb, ex, bo, to, zv, row, acc


@_jit
def _step_vector(pmat, fbuf, zv, n, b):  # noqa: ANN001, ANN202
    """step_b = v_b * step_time_b as numpy computes it (complex times promoted real): (re, im)."""
    st = pmat[_STEP, b]
    vr = fbuf[zv + 2 * n + b]
    vi = fbuf[zv + 3 * n + b]
    return vr * st - vi * 0.0, vr * 0.0 + vi * st


@_jit
def _complex_inputs(pos, vel, goals, pmat, geo, cbuf, fbuf):  # noqa: ANN001, ANN202
    """Stage 1: the complex numbers whose moduli numpy takes, into ``cbuf``; z and v as
    (re, im) rows into ``fbuf``'s zv. pos, vel, goals: (n, 2) float64. r[a, b] = z_a - z_b,
    q[a, b] = r[a, b] - v_b step_time_b."""
    n = pos.shape[0]
    W = int(geo[4])
    zv = _offsets(n, W)[4]
    for a in range(n):
        # x + 1j * y: 1j * y = (0 y - 1 0, 0 0 + 1 y), then x + (0 + ...) component-wise.
        y = pos[a, 1]
        fbuf[zv + a] = pos[a, 0] + (0.0 * y - 0.0)
        fbuf[zv + n + a] = 0.0 + (0.0 + y)
        y = vel[a, 1]
        fbuf[zv + 2 * n + a] = vel[a, 0] + (0.0 * y - 0.0)
        fbuf[zv + 3 * n + a] = 0.0 + (0.0 + y)
        y = goals[a, 1]
        gr = goals[a, 0] + (0.0 * y - 0.0)
        gi = 0.0 + (0.0 + y)
        cbuf[a] = complex(gr - fbuf[zv + a], gi - fbuf[zv + n + a])
        cbuf[n + 2 * n * n + a] = complex(fbuf[zv + a], fbuf[zv + n + a])
    for b in range(n):
        sr, si = _step_vector(pmat, fbuf, zv, n, b)
        for a in range(n):
            rr = fbuf[zv + a] - fbuf[zv + b]
            ri = fbuf[zv + n + a] - fbuf[zv + n + b]
            cbuf[n + a * n + b] = complex(rr, ri)
            cbuf[n + n * n + a * n + b] = complex(rr - sr, ri - si)


@_jit
def _exp_arguments(pmat, geo, fbuf):  # noqa: ANN001, ANN202
    """Stage 2: from the moduli of stage 1, b, total = |r| + |q| (each + eps) and the
    arguments of every exponential: [-b / sigma (n n) | -d / R (n W)]."""
    n = pmat.shape[1]
    W = int(geo[4])
    xb, _, bo, to, zv, _, _ = _offsets(n, W)
    for b in range(n):
        sr, si = _step_vector(pmat, fbuf, zv, n, b)
        s2 = sr * sr + si * si
        for a in range(n):
            k = a * n + b
            rn = fbuf[n + k] + _EPS
            qn = fbuf[n + n * n + k] + _EPS
            total = rn + qn
            t = total * total - s2
            if not t >= _EPS and t == t:  # np.maximum(t, eps), NaN propagating
                t = _EPS
            bb = 0.5 * np.sqrt(t)
            fbuf[bo + k] = bb
            fbuf[to + k] = total
            fbuf[xb + k] = -bb / pmat[_SIGMA, a]
    base = xb + n * n
    if geo[0] != 0.0:
        radius = geo[1]
        for a in range(n):
            d = radius - (fbuf[n + 2 * n * n + a] + 1e-12)
            fbuf[base + a] = -d / pmat[_R, a]
    else:
        hx = geo[2]
        hy = geo[3]
        for a in range(n):
            zr = fbuf[zv + a]
            zi = fbuf[zv + n + a]
            R = pmat[_R, a]
            fbuf[base + 4 * a] = -(zr + hx) / R
            fbuf[base + 4 * a + 1] = -(hx - zr) / R
            fbuf[base + 4 * a + 2] = -(zi + hy) / R
            fbuf[base + 4 * a + 3] = -(hy - zi) / R


@_jit
def _smith_re(ar, ai, x):  # noqa: ANN001, ANN202
    """numpy's complex division of ar + i ai by the real x (promoted to x + 0i)."""
    rat = 0.0 / x
    scl = 1.0 / (x + 0.0 * rat)
    return (ar + ai * rat) * scl, (ai - ar * rat) * scl


@_jit
def _pairwise(fbuf, re, im, m):  # noqa: ANN001, ANN202
    """numpy's complex reduction of fbuf[re:re+m] + i fbuf[im:im+m] (m <= 64): +0 plus the
    pairwise sum."""
    N = 2 * m
    if N < 8:
        sr = -0.0
        si = -0.0
        for j in range(m):
            sr += fbuf[re + j]
            si += fbuf[im + j]
    else:
        r0 = fbuf[re]
        r1 = fbuf[im]
        r2 = fbuf[re + 1]
        r3 = fbuf[im + 1]
        r4 = fbuf[re + 2]
        r5 = fbuf[im + 2]
        r6 = fbuf[re + 3]
        r7 = fbuf[im + 3]
        i = 8
        while i < N - (N % 8):
            j = i // 2
            r0 += fbuf[re + j]
            r1 += fbuf[im + j]
            r2 += fbuf[re + j + 1]
            r3 += fbuf[im + j + 1]
            r4 += fbuf[re + j + 2]
            r5 += fbuf[im + j + 2]
            r6 += fbuf[re + j + 3]
            r7 += fbuf[im + j + 3]
            i += 8
        sr = (r0 + r2) + (r4 + r6)
        si = (r1 + r3) + (r5 + r7)
        while i < N:
            sr += fbuf[re + i // 2]
            si += fbuf[im + i // 2]
            i += 2
    return 0.0 + sr, 0.0 + si


@_jit
def _forces(vel, ignore, agents, masses, dt, pmat, geo, cbuf, fbuf, out):  # noqa: ANN001, ANN202
    """Stage 3: accelerations (n, 2) of every agent into fbuf's acc; then, for ``agents``
    (m,), the capped velocities out[0] (m, 2) and planar forces out[1] (m, 2) [N]."""
    n = pmat.shape[1]
    W = int(geo[4])
    atrium = geo[0] != 0.0
    _, ex, bo, to, zv, row, acc = _offsets(n, W)
    fr = row
    fi = row + max(n, W)
    L = 2 * n + 2 * n * n
    for a in range(n):
        # Driving term (v0 e - v) / tau_a with e = to_goal / (|to_goal| + eps).
        er, ei = _smith_re(cbuf[a].real, cbuf[a].imag, fbuf[a] + _EPS)
        v0 = pmat[_V0, a]
        pr = v0 * er - 0.0 * ei - fbuf[zv + 2 * n + a]
        pi = v0 * ei + 0.0 * er - fbuf[zv + 3 * n + a]
        dr, di = _smith_re(pr, pi, pmat[_TAU, a])
        c = pmat[_VV0, a] / pmat[_SIGMA, a]
        for b in range(n):
            k = a * n + b
            mag = c * fbuf[ex + k] * fbuf[to + k] / (4.0 * fbuf[bo + k] + _EPS)
            r = cbuf[n + k]
            q = cbuf[n + n * n + k]
            g1r, g1i = _smith_re(r.real, r.imag, fbuf[n + k] + _EPS)
            g2r, g2i = _smith_re(q.real, q.imag, fbuf[n + n * n + k] + _EPS)
            gr = g1r + g2r
            gi = g1i + g2i
            xr = mag * gr - 0.0 * gi
            xi = mag * gi + 0.0 * gr
            m = 0.0 if (a == b or ignore[b]) else 1.0
            fbuf[fr + b] = xr * m - xi * 0.0
            fbuf[fi + b] = xr * 0.0 + xi * m
        sr, si = _pairwise(fbuf, fr, fi, n)
        ar = dr + sr
        ai = di + si
        # Walls: (U0 / R) exp(-d / R) times each wall's unit normal.
        w = pmat[_U0, a] / pmat[_R, a]
        base = ex + n * n + a * W
        for j in range(W):
            x = w * fbuf[base + j]
            if atrium:
                z = cbuf[n + 2 * n * n + a]
                nr, ni = _smith_re(-z.real, -z.imag, fbuf[n + 2 * n * n + a] + 1e-12)
            else:
                nrm = cbuf[L + j]
                nr = nrm.real
                ni = nrm.imag
            fbuf[fr + j] = x * nr - 0.0 * ni
            fbuf[fi + j] = x * ni + 0.0 * nr
        sr, si = _pairwise(fbuf, fr, fi, W)
        fbuf[acc + 2 * a] = ar + sr
        fbuf[acc + 2 * a + 1] = ai + si
    # capped_velocity and the policy's force, for the commanded agents.
    for j in range(agents.shape[0]):
        a = agents[j]
        vx = vel[a, 0]
        vy = vel[a, 1]
        nx = vx + fbuf[acc + 2 * a] * dt
        ny = vy + fbuf[acc + 2 * a + 1] * dt
        speed = np.sqrt(nx * nx + ny * ny) + _EPS
        s = pmat[_VMAX, a] / speed
        if not s <= 1.0 and s == s:  # np.minimum(1.0, s), NaN propagating
            s = 1.0
        nx = nx * s
        ny = ny * s
        out[0, j, 0] = nx
        out[0, j, 1] = ny
        out[1, j, 0] = masses[a] * (nx - vx) / dt
        out[1, j, 1] = masses[a] * (ny - vy) / dt


_PARAM_ROWS = ("v0", "tau_a", "V0", "sigma", "U0", "R", "step_time", "v_max")


class SceneSocialForce:
    """Social force of one scene of ``n`` agents in an atrium or a hallway, compiled.

    Equal bit for bit to ``social_accelerations`` (then ``capped_velocity`` and the policy's
    force) on a single scene; buffers are allocated once. ``scene_kernel_for`` in
    :mod:`scn_mujoco.controllers.social_force` builds one where it applies.

    Args:
        params: per-agent parameters, arrays of shape (n,) (``stack_params``), n <= 64.
        atrium: True for an :class:`~scn_mujoco.arenas.Atrium`, False for a hallway.
        radius: the atrium's wall radius [m] (atrium only).
        half_sizes: the hallway's half length and half width [m] (hallway only).
        normals: the hallway's wall normals as complex numbers, shape (W,) (hallway only).
    """

    def __init__(self, params: dict, *, atrium: bool, radius: float = 0.0,
                 half_sizes: tuple[float, float] = (0.0, 0.0),
                 normals: np.ndarray | None = None) -> None:
        self.pmat = np.ascontiguousarray(np.stack([np.asarray(params[k], dtype=np.float64)
                                                   for k in _PARAM_ROWS]))
        n = self.n = self.pmat.shape[1]
        self.shape = (n, 2)  #: of the positions, velocities and goals it takes
        if not 1 <= n <= MAX_AGENTS:
            raise ValueError(f"the compiled social force takes 1 to {MAX_AGENTS} agents, got {n}")
        nrm = np.zeros(0, np.complex128) if atrium else np.asarray(normals, np.complex128)
        W = 1 if atrium else len(nrm)
        self.geo = np.array([1.0 if atrium else 0.0, radius, half_sizes[0], half_sizes[1], W],
                            dtype=np.float64)
        L = 2 * n + 2 * n * n
        self._cbuf = np.zeros(L + len(nrm), np.complex128)
        self._cbuf[L:] = nrm
        parts = layout(n, W)
        self._fbuf = np.zeros(parts["acc"][1])
        self._cin = self._cbuf[:L]
        self._moduli = self._fbuf[slice(*parts["moduli"])]
        self._xbuf = self._fbuf[slice(*parts["xbuf"])]
        self._ex = self._fbuf[slice(*parts["ex"])]
        #: accelerations of every agent after :meth:`step`, shape (n, 2) [m/s^2]
        self.acc = self._fbuf[slice(*parts["acc"])].reshape(n, 2)
        self._none = np.zeros(n, dtype=np.bool_)

    def step(self, positions: np.ndarray, velocities: np.ndarray, goals: np.ndarray,
             ignore: np.ndarray | None, agents: np.ndarray, masses: np.ndarray, dt: float
             ) -> np.ndarray:
        """Capped velocities and planar forces of ``agents``: shape (2, m, 2), [0] the
        velocities [m/s], [1] the forces [N].

        positions, velocities, goals: (n, 2) float64; ignore: (n,) bool or None; agents: (m,)
        int64; masses (n,) float64 [kg]; dt [s] (other dtypes would compile other kernels).
        The accelerations of every agent are left in :attr:`acc`.
        """
        pm, geo, cbuf, fbuf = self.pmat, self.geo, self._cbuf, self._fbuf
        _complex_inputs(positions, velocities, goals, pm, geo, cbuf, fbuf)
        np.abs(self._cin, out=self._moduli)
        _exp_arguments(pm, geo, fbuf)
        np.exp(self._xbuf, out=self._ex)
        out = np.empty((2, len(agents), 2))
        _forces(velocities, self._none if ignore is None else ignore, agents, masses, dt, pm, geo,
                cbuf, fbuf, out)
        return out

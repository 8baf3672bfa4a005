"""Compiled (numba) kernels of the hot decoders.

This module imports :mod:`numba` at import time; :mod:`motionreg.stretchpivot`
imports it lazily, at the first decode that uses the ``"numba"`` backend, so
``import motionreg`` never loads numba.

The kernels reproduce the numpy reference implementations operation by
operation (same expression order, numpy's NaN-propagating ``maximum`` /
``minimum`` / ``clip``, numpy's pairwise summation of link lengths, IEEE
division by zero) so that both backends agree to rounding level: the chain
decoder bit for bit, the trajectory decoder to about one ulp (its ``arctan2``,
``cos``, ``sin``, ``arccos`` come from libm here, from numpy's own SIMD code
there). No fast-math: floating point contraction (FMA) is not enabled.

The fused row kernel :func:`predict_rows` (below) is the fast path of
``MotionModel.predict_positions``; it is allowed shorter arithmetic (FMA
contraction, reciprocals of per-row constants, its own vectorised ``exp``, the
hand-path angle by normalisation rather than ``arctan2``/``cos``/``sin``), so it
equals the reference decoders to rounding rather than bit for bit.

Layout of the chain decoder: frames in blocks of ``_BLOCK``, nodes outside,
frames inside, on structure-of-arrays scratch, so the regular case of every
node vectorises (AVX); frames that need a special case (folded sub-chain,
zero distance, zero or axis-parallel normal) are flagged and redone by scalar
code. Length-only quantities (reach ranges, ``c``, ``lam_p``, ``lam_d``) are
computed once per distinct row of link lengths.

Whole-body program
------------------
A fitted :class:`~motionreg.model.MotionModel`'s decode steps (anchor,
trajectories, Cartesian markers, attachments, chains, open chains) are
compiled into integer tables by ``MotionModel._compile_program`` (columns
``PROG_*``, codes ``OP_*``). :func:`predict_rows` runs a whole prediction from
the design rows, one row at a time (coefficients, curves, the program);
:func:`decode_rows` runs the program from curves computed in Python (for
models whose coefficients come from Python). Both decode a row by
:func:`_decode_row`, with the shorter arithmetic described above, so their
results equal the step-by-step numpy path's to rounding.

Node table
----------
A :class:`~motionreg.stretchpivot.Chain` is encoded once as an int64 array of
shape ``(n_nodes, 7)`` whose columns are ``NODE_*`` below (nodes in the
chain's pre-order, parents before children).
"""

from __future__ import annotations

from typing import Any

import numba
import numpy as np
from llvmlite import ir
from numba import types
from numba.extending import intrinsic
from numpy.typing import NDArray

__all__ = [
    "KIND_PIVOT",
    "KIND_STRETCH",
    "KIND_STRETCH_PIVOT",
    "decode_chain",
    "decode_paths",
    "decode_rows",
    "predict_rows",
]

KIND_PIVOT = 0
KIND_STRETCH = 1
KIND_STRETCH_PIVOT = 2

# columns of the node table
NODE_KIND = 0
NODE_PROXIMAL = 1
NODE_MEDIAL = 2
NODE_DISTAL = 3
NODE_OFFSET = 4
NODE_N_STRETCH = 5
NODE_VAR_DISTAL = 6  # stretch node: 1 if the distal side's span varies

#: Frames decoded together, node by node (X of a block stays in the L1/L2 cache).
_BLOCK = 64
#: Normals shorter than this count as zero: their squared norm would underflow (as in
#: motionreg.stretchpivot._NORMAL_MIN).
_NORMAL_MIN = 1e-150

# columns of the per-row geometry table
_LO_P, _M_P, _LO_D, _M_D, _LO_ALL, _HI_ALL = 0, 1, 2, 3, 4, 5
# length-only quotients of a stretch pivot polygon: c, lam_p, lam_d
_C, _LAM_P, _LAM_D = 6, 7, 8
_N_GEO = 9


# ----------------------------------------------------------------- numpy semantics


@numba.njit(cache=True, nogil=True, error_model="numpy", inline="always")
def _mx(a: float, b: float) -> float:
    """``np.maximum`` of two floats (NaN propagates, ties keep ``a``)."""
    return a if (a >= b or a != a) else b


@numba.njit(cache=True, nogil=True, error_model="numpy", inline="always")
def _mn(a: float, b: float) -> float:
    """``np.minimum`` of two floats."""
    return a if (a <= b or a != a) else b


@numba.njit(cache=True, nogil=True, error_model="numpy", inline="always")
def _clip(x: float, lo: float, hi: float) -> float:
    """``np.clip`` of a float: ``MIN(MAX(x, lo), hi)`` with NaN propagation."""
    if x != x:
        t = x
    else:
        t = x if x > lo else lo
    if t != t:
        return t
    return t if t < hi else hi


@numba.njit(cache=True, nogil=True, error_model="numpy")
def _pairwise_sum(a: NDArray[np.float64], i0: int, n: int) -> float:
    """numpy's pairwise summation of ``a[i0:i0 + n]``, ``n <= 128`` (``a.sum()`` bit for bit).

    Longer chains are decoded by the numpy backend (numpy splits blocks above 128).
    """
    if n < 8:
        res = 0.0
        for i in range(n):
            res += a[i0 + i]
        return float(res)
    r0 = a[i0]
    r1 = a[i0 + 1]
    r2 = a[i0 + 2]
    r3 = a[i0 + 3]
    r4 = a[i0 + 4]
    r5 = a[i0 + 5]
    r6 = a[i0 + 6]
    r7 = a[i0 + 7]
    i = 8
    stop = n - (n % 8)
    while i < stop:
        r0 += a[i0 + i]
        r1 += a[i0 + i + 1]
        r2 += a[i0 + i + 2]
        r3 += a[i0 + i + 3]
        r4 += a[i0 + i + 4]
        r5 += a[i0 + i + 5]
        r6 += a[i0 + i + 6]
        r7 += a[i0 + i + 7]
        i += 8
    res = ((r0 + r1) + (r2 + r3)) + ((r4 + r5) + (r6 + r7))
    while i < n:
        res += a[i0 + i]
        i += 1
    return float(res)


@numba.njit(cache=True, nogil=True, error_model="numpy", inline="always")
def _reach(a: NDArray[np.float64], i: int, j: int) -> tuple[float, float]:
    """``reach_range(a[i:j])``: ``(max(0, 2 max a - sum a), sum a)``."""
    hi = _pairwise_sum(a, i, j - i)
    mxa = a[i]
    for k in range(i + 1, j):
        mxa = _mx(mxa, a[k])
    return _mx(0.0, 2.0 * mxa - hi), hi


@numba.njit(cache=True, nogil=True, error_model="numpy")
def _geometry(lengths: NDArray[np.float64], nodes: NDArray[np.int64]) -> NDArray[np.float64]:
    """Per row and node ``(lo_p, m_p, lo_d, m_d, lo_all, hi_all, c, lam_p, lam_d)``.

    Shape (R, n_nodes, 9); ``c = (m_p - m_d) / (m_p + m_d)``, ``lam_p = lo_p / m_p``,
    ``lam_d = lo_d / m_d`` as in ``stretchpivot._polygon`` (the same divisions, once
    per row instead of once per frame).
    """
    n_rows = lengths.shape[0]
    n_nodes = nodes.shape[0]
    geo = np.empty((n_rows, n_nodes, _N_GEO))
    for r in range(n_rows):
        a = lengths[r]
        for k in range(n_nodes):
            p = nodes[k, NODE_PROXIMAL]
            m = nodes[k, NODE_MEDIAL]
            d = nodes[k, NODE_DISTAL]
            geo[r, k, _LO_P], geo[r, k, _M_P] = _reach(a, p, m)
            geo[r, k, _LO_D], geo[r, k, _M_D] = _reach(a, m, d)
            geo[r, k, _LO_ALL], geo[r, k, _HI_ALL] = _reach(a, p, d)
            m_p = geo[r, k, _M_P]
            m_d = geo[r, k, _M_D]
            geo[r, k, _C] = (m_p - m_d) / (m_p + m_d)
            geo[r, k, _LAM_P] = geo[r, k, _LO_P] / m_p
            geo[r, k, _LAM_D] = geo[r, k, _LO_D] / m_d
    return geo


# ----------------------------------------------------------------- polygon ranges


@numba.njit(cache=True, nogil=True, error_model="numpy", inline="always")
def _ordered(lo: float, hi: float) -> tuple[float, float]:
    if lo > hi:
        mid = 0.5 * (lo + hi)
        return mid, mid
    return lo, hi


@numba.njit(cache=True, nogil=True, error_model="numpy", inline="always")
def _s_range(c: float, g: float, lp: float, ld: float) -> tuple[float, float]:
    """``stretchpivot._s_range`` for one frame."""
    e = -c
    ep = _mx(e, 0.0)
    en = _mn(e, 0.0)
    # the branch picks operands, then one division each (as numpy's where, bit for bit)
    pos = e >= 0
    b4 = (g + 2.0 * ep * lp if pos else g + 2.0 * en) / (1.0 + ep if pos else 1.0 + en)
    b5 = (g - 2.0 * ep if pos else g - 2.0 * en * ld) / (1.0 - ep if pos else 1.0 - en)
    b6 = g / (1.0 + ep if pos else 1.0 - en)
    lower = lp + ld
    lower = _mx(lower, (2.0 * ld - g) / (1.0 + c))
    lower = _mx(lower, (2.0 * lp - g) / (1.0 - c))
    lower = _mx(lower, b4)
    lower = _mx(lower, b5)
    lower = _mx(lower, b6)
    lower = _mx(lower, 0.0)
    upper = 2.0
    upper = _mn(upper, (2.0 + g) / (1.0 - c))
    upper = _mn(upper, (2.0 + g) / (1.0 + c))
    return _ordered(lower, upper)


@numba.njit(cache=True, nogil=True, error_model="numpy", inline="always")
def _d_range(c: float, g: float, lp: float, ld: float, s: float) -> tuple[float, float]:
    """``stretchpivot._d_range`` for one frame."""
    cs = c * s
    lo0 = _mx(_mx(s - 2.0, 2.0 * ld - s), cs - g)
    hi0 = _mn(_mn(s - 2.0 * lp, 2.0 - s), cs + g)
    lo0, hi0 = _ordered(lo0, hi0)
    eps = -c
    rhs = g - s
    b5 = rhs / (eps if eps != 0 else 1.0)
    lo = _mn(_mx(lo0, b5), hi0) if eps > 0 else lo0
    hi = _mx(_mn(hi0, b5), lo0) if eps < 0 else hi0
    return lo, hi


# ----------------------------------------------------------------- placement


@numba.njit(cache=True, nogil=True, error_model="numpy", inline="always")
def _perp_fallback(e0: float, e1: float, e2: float) -> tuple[float, float, float]:
    """``stretchpivot._perp_fallback``: ``e x w`` normalised, ``w`` least aligned world axis."""
    # np.argmin: first minimum, first NaN wins
    a0, a1, a2 = abs(e0), abs(e1), abs(e2)
    idx = 0
    best = a0
    if best == best:
        if a1 < best or a1 != a1:
            idx, best = 1, a1
        if best == best and (a2 < best or a2 != a2):
            idx = 2
    w0 = 1.0 if idx == 0 else 0.0
    w1 = 1.0 if idx == 1 else 0.0
    w2 = 1.0 if idx == 2 else 0.0
    c0 = e1 * w2 - e2 * w1
    c1 = e2 * w0 - e0 * w2
    c2 = e0 * w1 - e1 * w0
    nc = _mx(np.sqrt(c0 * c0 + c1 * c1 + c2 * c2), 1e-300)
    return c0 / nc, c1 / nc, c2 / nc


@numba.njit(cache=True, nogil=True, error_model="numpy", inline="always")
def _place_values(
    p0: float,
    p1: float,
    p2: float,
    e0: float,
    e1: float,
    e2: float,
    m_pd: float,
    l_p: float,
    l_d: float,
    n0: float,
    n1: float,
    n2: float,
    fold: bool,
) -> tuple[float, float, float]:
    """``stretchpivot._place`` for one frame, as values (branch-light, for vectorising)."""
    ok = m_pd > 0
    inv2m = 0.5 / (m_pd if ok else 1.0)
    a = (l_p * l_p - l_d * l_d + m_pd * m_pd) * inv2m
    a = _clip(a if ok else 0.0, -l_p, l_p)
    f1 = _mx(l_p + l_d - m_pd, 0.0)
    f2 = _mx(m_pd + l_d - l_p, 0.0)
    f3 = _mx(m_pd + l_p - l_d, 0.0)
    h = _mn(np.sqrt(f1 * f2 * f3 * (l_p + l_d + m_pd)) * inv2m, l_p)
    h = h if ok else np.sqrt(_mx(l_p * l_p - a * a, 0.0))
    r = np.sqrt(a * a + h * h)
    rs = l_p / _mx(r, 1e-300)
    nn = np.sqrt(n0 * n0 + n1 * n1 + n2 * n2)
    dne = n0 * e0 + n1 * e1 + n2 * e2
    q0 = n0 - dne * e0
    q1 = n1 - dne * e1
    q2 = n2 - dne * e2
    npn = np.sqrt(q0 * q0 + q1 * q1 + q2 * q2)
    if not (npn > 1e-12 * nn and npn > _NORMAL_MIN):
        q0, q1, q2 = _perp_fallback(e0, e1, e2)
        npn = 1.0
    if fold or not ok:
        # folded sub-chain: the normal slot is the direction from P to M
        if np.isfinite(nn) and nn > _NORMAL_MIN:
            u0, u1, u2 = n0 / nn, n1 / nn, n2 / nn
        else:
            u0, u1, u2 = q0 / npn, q1 / npn, q2 / npn
        return p0 + l_p * u0, p1 + l_p * u1, p2 + l_p * u2
    ca = a * rs
    ch = h * rs / npn
    c0 = e1 * q2 - e2 * q1
    c1 = e2 * q0 - e0 * q2
    c2 = e0 * q1 - e1 * q0
    return p0 + ca * e0 + ch * c0, p1 + ca * e1 + ch * c1, p2 + ca * e2 + ch * c2


# ----------------------------------------------------------------- the decoder


@numba.njit(cache=True, nogil=True, error_model="numpy")
def decode_chain(
    params: NDArray[np.float64],
    proximal: NDArray[np.float64],
    distal: NDArray[np.float64],
    lengths: NDArray[np.float64],
    row: NDArray[np.int64],
    nodes: NDArray[np.int64],
    n_markers: int,
    reach_rtol: float,
    fold_rtol: float,
) -> tuple[NDArray[np.float64], NDArray[np.bool_]]:
    """``Chain.decode_full`` over flat frames, with ``on_unreachable="clamp"`` semantics.

    Parameters
    ----------
    params : ndarray, shape (N, n_params)
        Stretch values and normals, per frame.
    proximal, distal : ndarray, shape (N, 3)
        End marker positions (m).
    lengths : ndarray, shape (R, n_links)
        Distinct link length rows (m); frame ``f`` uses ``lengths[row[f]]``.
    row : ndarray of int64, shape (N,)
        Row of ``lengths`` for each frame.
    nodes : ndarray of int64, shape (n_nodes, 7)
        The node table (module docstring).
    n_markers : int
    reach_rtol, fold_rtol : float
        ``REACH_RTOL`` and ``FOLD_RTOL`` of :mod:`motionreg.stretchpivot`.

    Returns
    -------
    positions : ndarray, shape (N, n_markers, 3)
        Decoded markers (m); the distal of an unreachable frame is moved onto
        the reachable range along the axis.
    bad : ndarray of bool, shape (N,)
        Frames whose distal was out of reach (or non-finite).
    """
    n = params.shape[0]
    n_nodes = nodes.shape[0]
    geo = _geometry(lengths, nodes)
    X = np.empty((n, n_markers, 3))
    bad = np.zeros(n, dtype=np.bool_)
    last = n_markers - 1
    for f in range(n):
        r = row[f]
        p0, p1, p2 = proximal[f, 0], proximal[f, 1], proximal[f, 2]
        d0, d1, d2 = distal[f, 0], distal[f, 1], distal[f, 2]
        # reachability of the whole chain
        v0, v1, v2 = d0 - p0, d1 - p1, d2 - p2
        m_pd = np.sqrt(v0 * v0 + v1 * v1 + v2 * v2)
        lo = geo[r, 0, _LO_ALL]
        hi = geo[r, 0, _HI_ALL]
        tol = reach_rtol * hi
        if (m_pd > hi + tol) or (m_pd < lo - tol) or not np.isfinite(m_pd):
            bad[f] = True
            if m_pd > 0:
                e0, e1, e2 = v0 / m_pd, v1 / m_pd, v2 / m_pd
            else:
                e0, e1, e2 = 0.0, 0.0, 1.0
            t = _clip(m_pd, lo, hi)
            d0, d1, d2 = p0 + t * e0, p1 + t * e1, p2 + t * e2
        X[f, 0, 0], X[f, 0, 1], X[f, 0, 2] = p0, p1, p2
        X[f, last, 0], X[f, last, 1], X[f, last, 2] = d0, d1, d2
    # nodes outside, frames inside, in blocks of structure-of-arrays scratch that stay
    # in cache: the frames of one node are independent and the inner loops vectorise
    xs = np.empty((n_markers, 3, _BLOCK))
    gk = np.empty((_N_GEO, _BLOCK))
    slow = np.empty(_BLOCK, dtype=np.bool_)
    qk = np.empty((5, _BLOCK))
    xm = np.empty((3, _BLOCK))
    for b0 in range(0, n, _BLOCK):
        nb = min(n, b0 + _BLOCK) - b0
        for j in range(nb):
            for c in range(3):
                xs[0, c, j] = X[b0 + j, 0, c]
                xs[last, c, j] = X[b0 + j, last, c]
        for k in range(n_nodes):
            kind = nodes[k, NODE_KIND]
            ip = nodes[k, NODE_PROXIMAL]
            im = nodes[k, NODE_MEDIAL]
            idd = nodes[k, NODE_DISTAL]
            o = nodes[k, NODE_OFFSET]
            ns = nodes[k, NODE_N_STRETCH]
            for j in range(nb):
                f = b0 + j
                for c in range(_N_GEO):
                    gk[c, j] = geo[row[f], k, c]
                qk[0, j] = params[f, o] if ns > 0 else 0.0
                qk[1, j] = params[f, o + 1] if ns > 1 else 0.0
                qk[2, j] = params[f, o + ns]
                qk[3, j] = params[f, o + ns + 1]
                qk[4, j] = params[f, o + ns + 2]
            _node_block(
                xs[ip], xs[idd], gk, qk, xm, slow, nb, kind, nodes[k, NODE_VAR_DISTAL], fold_rtol
            )
            for c in range(3):
                for j in range(nb):
                    xs[im, c, j] = xm[c, j]
        for j in range(nb):
            for m in range(1, last):
                for c in range(3):
                    X[b0 + j, m, c] = xs[m, c, j]
    return X, bad


@numba.njit(cache=True, nogil=True, error_model="numpy", inline="always")
def _node_lengths(
    m_pd: float,
    lo_p: float,
    m_p: float,
    lo_d: float,
    m_d: float,
    lo_all: float,
    hi_all: float,
    cc: float,
    lam_p: float,
    lam_d: float,
    q0: float,
    q1: float,
    kind: int,
    var_distal: int,
) -> tuple[float, float]:
    """Medial distances ``l_p, l_d`` of one node at end-to-end distance ``m_pd``
    (the reference arithmetic of ``stretchpivot``'s decoder)."""
    if kind == KIND_PIVOT:
        return m_p, m_d
    if kind == KIND_STRETCH:
        vd = var_distal == 1
        c = m_p if vd else m_d
        slo = lo_d if vd else lo_p
        shi = m_d if vd else m_p
        Dc = _clip(m_pd, lo_all, hi_all)
        rlo = _mx(slo, abs(Dc - c))
        rhi = _mn(shi, Dc + c)
        rlo, rhi = _ordered(rlo, rhi)
        span = rlo + _clip(q0, 0.0, 1.0) * (rhi - rlo)
        return (c, span) if vd else (span, c)
    mpd_c = _clip(m_pd, lo_all, hi_all)
    g = 2.0 * mpd_c / (m_p + m_d)
    s_lo, s_hi = _s_range(cc, g, lam_p, lam_d)
    s = s_lo + _clip(q0, 0.0, 1.0) * (s_hi - s_lo)
    d_lo, d_hi = _d_range(cc, g, lam_p, lam_d, s)
    d = d_lo + _clip(q1, 0.0, 1.0) * (d_hi - d_lo)
    return _clip(0.5 * (s - d) * m_p, lo_p, m_p), _clip(0.5 * (s + d) * m_d, lo_d, m_d)


@numba.njit(cache=True, nogil=True, error_model="numpy", inline="always")
def _node_setup(
    xp: NDArray[np.float64],
    xd: NDArray[np.float64],
    gk: NDArray[np.float64],
    qk: NDArray[np.float64],
    j: int,
    kind: int,
    var_distal: int,
    fold_rtol: float,
) -> tuple[float, float, float, float, float, float, float, float, float, bool]:
    """Axis and medial distances of one node in block frame ``j``.

    Returns ``P (3), e (3), m_pd, l_p, l_d, fold``.
    """
    P0, P1, P2 = xp[0, j], xp[1, j], xp[2, j]
    v0 = xd[0, j] - P0
    v1 = xd[1, j] - P1
    v2 = xd[2, j] - P2
    m_pd = np.sqrt(v0 * v0 + v1 * v1 + v2 * v2)
    pos = m_pd > 0
    e0 = v0 / m_pd if pos else 0.0
    e1 = v1 / m_pd if pos else 0.0
    e2 = v2 / m_pd if pos else 1.0
    l_p, l_d = _node_lengths(m_pd, gk[_LO_P, j], gk[_M_P, j], gk[_LO_D, j], gk[_M_D, j],
                             gk[_LO_ALL, j], gk[_HI_ALL, j], gk[_C, j], gk[_LAM_P, j],
                             gk[_LAM_D, j], qk[0, j], qk[1, j], kind, var_distal)
    fold = m_pd <= fold_rtol * gk[_HI_ALL, j]
    return P0, P1, P2, e0, e1, e2, m_pd, l_p, l_d, fold


@numba.njit(cache=True, nogil=True, error_model="numpy")
def _node_block(
    xp: NDArray[np.float64],
    xd: NDArray[np.float64],
    gk: NDArray[np.float64],
    qk: NDArray[np.float64],
    xm: NDArray[np.float64],
    slow: NDArray[np.bool_],
    nb: int,
    kind: int,
    var_distal: int,
    fold_rtol: float,
) -> None:
    """Medials of one node for ``nb`` frames (structure of arrays, shape (k, B)).

    A first, vectorisable loop places every medial by the regular formula and
    flags the frames that need a special case (zero distance, folded sub-chain,
    zero or axis-parallel normal); a second loop redoes those frames in full.
    """
    for j in range(nb):
        P0, P1, P2, e0, e1, e2, m_pd, l_p, l_d, fold = _node_setup(
            xp, xd, gk, qk, j, kind, var_distal, fold_rtol
        )
        n0, n1, n2 = qk[2, j], qk[3, j], qk[4, j]
        ok = m_pd > 0
        inv2m = 0.5 / m_pd
        a = _clip((l_p * l_p - l_d * l_d + m_pd * m_pd) * inv2m, -l_p, l_p)
        f1 = _mx(l_p + l_d - m_pd, 0.0)
        f2 = _mx(m_pd + l_d - l_p, 0.0)
        f3 = _mx(m_pd + l_p - l_d, 0.0)
        h = _mn(np.sqrt(f1 * f2 * f3 * (l_p + l_d + m_pd)) * inv2m, l_p)
        r = np.sqrt(a * a + h * h)
        rs = l_p / _mx(r, 1e-300)
        nn = np.sqrt(n0 * n0 + n1 * n1 + n2 * n2)
        dne = n0 * e0 + n1 * e1 + n2 * e2
        q0 = n0 - dne * e0
        q1 = n1 - dne * e1
        q2 = n2 - dne * e2
        npn = np.sqrt(q0 * q0 + q1 * q1 + q2 * q2)
        good = npn > 1e-12 * nn and npn > _NORMAL_MIN
        slow[j] = fold or not ok or not good
        ca = a * rs
        ch = h * rs / npn
        xm[0, j] = P0 + ca * e0 + ch * (e1 * q2 - e2 * q1)
        xm[1, j] = P1 + ca * e1 + ch * (e2 * q0 - e0 * q2)
        xm[2, j] = P2 + ca * e2 + ch * (e0 * q1 - e1 * q0)
    for j in range(nb):
        if slow[j]:
            P0, P1, P2, e0, e1, e2, m_pd, l_p, l_d, fold = _node_setup(
                xp, xd, gk, qk, j, kind, var_distal, fold_rtol
            )
            xm[0, j], xm[1, j], xm[2, j] = _place_values(
                P0, P1, P2, e0, e1, e2, m_pd, l_p, l_d, qk[2, j], qk[3, j], qk[4, j], fold
            )


# ----------------------------------------------------------------- hand trajectories


@numba.njit(cache=True, nogil=True, error_model="numpy", inline="always")
def _path_frame(
    S0: float,
    S1: float,
    S2: float,
    E0: float,
    E1: float,
    E2: float,
    u00: float,
    u01: float,
    u02: float,
    f00: float,
    f01: float,
    f02: float,
    blend_lo: float,
    blend_hi: float,
    min_reach: float,
) -> tuple[float, float, float, float, float, float, float, float, float, float]:
    """``trajectory.reach_frame`` of one path: ``L``, the axis ``e`` and the references
    ``a1``, ``a2`` across it (``L, e0, e1, e2, a10, a11, a12, a20, a21, a22``)."""
    v0, v1, v2 = E0 - S0, E1 - S1, E2 - S2
    L = np.sqrt(v0 * v0 + v1 * v1 + v2 * v2)
    if L >= min_reach:
        e0, e1, e2 = v0 / L, v1 / L, v2 / L
    else:
        e0, e1, e2 = f00, f01, f02
    cu = _clip(e0 * u00 + e1 * u01 + e2 * u02, -1.0, 1.0)
    pu0, pu1, pu2 = u00 - cu * e0, u01 - cu * e1, u02 - cu * e2
    npu = np.sqrt(pu0 * pu0 + pu1 * pu1 + pu2 * pu2)
    pu_ok = npu > 1e-12
    dv = npu if pu_ok else 1.0
    pu0, pu1, pu2 = pu0 / dv, pu1 / dv, pu2 / dv
    c = e0 * f00 + e1 * f01 + e2 * f02
    k0 = f01 * e2 - f02 * e1
    k1 = f02 * e0 - f00 * e2
    k2 = f00 * e1 - f01 * e0
    den = 1.0 + c
    tr_ok = den > 1e-9
    if tr_ok:
        kk = (k0 * u00 + k1 * u01 + k2 * u02) / den
        t0 = u00 * c + (k1 * u02 - k2 * u01) + k0 * kk
        t1 = u01 * c + (k2 * u00 - k0 * u02) + k1 * kk
        t2 = u02 * c + (k0 * u01 - k1 * u00) + k2 * kk
    else:
        t0, t1, t2 = pu0, pu1, pu2
    theta = np.degrees(np.arccos(abs(cu)))
    x = _clip((theta - blend_lo) / (blend_hi - blend_lo), 0.0, 1.0)
    w = x * x * (3.0 - 2.0 * x) if pu_ok else 0.0
    r0 = (1.0 - w) * t0 + w * pu0
    r1 = (1.0 - w) * t1 + w * pu1
    r2 = (1.0 - w) * t2 + w * pu2
    dre = r0 * e0 + r1 * e1 + r2 * e2
    r0, r1, r2 = r0 - dre * e0, r1 - dre * e1, r2 - dre * e2
    nr = np.sqrt(r0 * r0 + r1 * r1 + r2 * r2)
    if nr > 1e-9:
        a10, a11, a12 = r0 / nr, r1 / nr, r2 / nr
    else:
        dte = t0 * e0 + t1 * e1 + t2 * e2
        p0, p1, p2 = t0 - dte * e0, t1 - dte * e1, t2 - dte * e2
        np_ = _mx(np.sqrt(p0 * p0 + p1 * p1 + p2 * p2), 1e-300)
        a10, a11, a12 = p0 / np_, p1 / np_, p2 / np_
    a20 = e1 * a12 - e2 * a11
    a21 = e2 * a10 - e0 * a12
    a22 = e0 * a11 - e1 * a10
    return L, e0, e1, e2, a10, a11, a12, a20, a21, a22


@numba.njit(cache=True, nogil=True, error_model="numpy")
def decode_paths(
    curves: NDArray[np.float64],
    start: NDArray[np.float64],
    end: NDArray[np.float64],
    tau: NDArray[np.float64],
    u0: NDArray[np.float64],
    f0: NDArray[np.float64],
    blend_lo: float,
    blend_hi: float,
    min_reach: float,
) -> NDArray[np.float64]:
    """``trajectory.decode`` over flat paths (``reach_frame`` included).

    Parameters
    ----------
    curves : ndarray, shape (N, 4, n_t)
        Rows ``v``, ``r`` (m), ``cos phi``, ``sin phi``.
    start, end : ndarray, shape (N, 3)
        Ends of each path (m).
    tau : ndarray, shape (n_t,)
        Normalised sample times (0 to 1).
    u0, f0 : ndarray, shape (3,)
        Unit up and unit horizontal forward.
    blend_lo, blend_hi : float
        ``VERTICAL_BLEND_DEG``.
    min_reach : float
        ``trajectory._MIN_REACH`` (m).

    Returns
    -------
    path : ndarray, shape (N, n_t, 3)
    """
    n_paths = curves.shape[0]
    n = curves.shape[2]
    H = np.empty((n_paths, n, 3))
    cum = np.empty(n)
    R = np.empty((n, 3))
    u00, u01, u02 = u0[0], u0[1], u0[2]
    f00, f01, f02 = f0[0], f0[1], f0[2]
    for q in range(n_paths):
        S0, S1, S2 = start[q, 0], start[q, 1], start[q, 2]
        E0, E1, E2 = end[q, 0], end[q, 1], end[q, 2]
        # ---- reach_frame
        L, e0, e1, e2, a10, a11, a12, a20, a21, a22 = _path_frame(
            S0, S1, S2, E0, E1, E2, u00, u01, u02, f00, f01, f02, blend_lo, blend_hi, min_reach
        )
        # ---- progress: cumulative trapezoid of v, normalised to end at 1
        cum[0] = 0.0
        acc = 0.0
        for i in range(n - 1):
            dt = tau[i + 1] - tau[i]
            acc += 0.5 * (curves[q, 0, i + 1] + curves[q, 0, i]) * dt
            cum[i + 1] = acc
        # np.sum of the absolute increments (pairwise below 8 terms is sequential)
        absint = _abs_trapezoid_sum(curves[q, 0], tau)
        total = acc
        ok = np.isfinite(total) and total > 1e-9 * absint and total > 1e-300
        # ---- radial offsets
        for i in range(n):
            phi = np.arctan2(curves[q, 3, i], curves[q, 2, i])
            cp = np.cos(phi)
            sp = np.sin(phi)
            r = curves[q, 1, i]
            R[i, 0] = r * (cp * a10 + sp * a20)
            R[i, 1] = r * (cp * a11 + sp * a21)
            R[i, 2] = r * (cp * a12 + sp * a22)
        for i in range(n):
            p = cum[i] / total if ok else tau[i]
            pl = p * L
            ti = tau[i]
            H[q, i, 0] = S0 + pl * e0 + (R[i, 0] - (1.0 - ti) * R[0, 0] - ti * R[n - 1, 0])
            H[q, i, 1] = S1 + pl * e1 + (R[i, 1] - (1.0 - ti) * R[0, 1] - ti * R[n - 1, 1])
            H[q, i, 2] = S2 + pl * e2 + (R[i, 2] - (1.0 - ti) * R[0, 2] - ti * R[n - 1, 2])
        H[q, 0, 0], H[q, 0, 1], H[q, 0, 2] = S0, S1, S2
        H[q, n - 1, 0], H[q, n - 1, 1], H[q, n - 1, 2] = E0, E1, E2
    return H


@numba.njit(cache=True, nogil=True, error_model="numpy")
def _abs_trapezoid_sum(v: NDArray[np.float64], tau: NDArray[np.float64]) -> float:
    """``sum(0.5 * (|v[1:]| + |v[:-1]|) * diff(tau))`` in numpy's pairwise order."""
    m = v.shape[0] - 1
    terms = np.empty(m)
    for i in range(m):
        terms[i] = 0.5 * (abs(v[i + 1]) + abs(v[i])) * (tau[i + 1] - tau[i])
    return float(_pairwise_long(terms, 0, m))


# numpy's pairwise summation of any length: halves (multiples of 8) down to blocks of
# <= 128 terms. numba cannot cache recursive functions, so the levels are spelled out.


@numba.njit(cache=True, nogil=True, error_model="numpy")
def _pw0(a: NDArray[np.float64], i0: int, n: int) -> float:
    # deepest level: blocks of <= 128 (numpy's split of more than 32768 terms is not
    # reproduced; only sums of that many terms differ, at rounding level)
    if n <= 128:
        return float(_pairwise_sum(a, i0, n))
    res = 0.0
    for i in range(n):
        res += a[i0 + i]
    return res


@numba.njit(cache=True, nogil=True, error_model="numpy")
def _pw1(a: NDArray[np.float64], i0: int, n: int) -> float:
    if n <= 128:
        return float(_pairwise_sum(a, i0, n))
    n2 = n // 2
    n2 -= n2 % 8
    return float(_pw0(a, i0, n2) + _pw0(a, i0 + n2, n - n2))


@numba.njit(cache=True, nogil=True, error_model="numpy")
def _pw2(a: NDArray[np.float64], i0: int, n: int) -> float:
    if n <= 128:
        return float(_pairwise_sum(a, i0, n))
    n2 = n // 2
    n2 -= n2 % 8
    return float(_pw1(a, i0, n2) + _pw1(a, i0 + n2, n - n2))


@numba.njit(cache=True, nogil=True, error_model="numpy")
def _pw3(a: NDArray[np.float64], i0: int, n: int) -> float:
    if n <= 128:
        return float(_pairwise_sum(a, i0, n))
    n2 = n // 2
    n2 -= n2 % 8
    return float(_pw2(a, i0, n2) + _pw2(a, i0 + n2, n - n2))


@numba.njit(cache=True, nogil=True, error_model="numpy")
def _pw4(a: NDArray[np.float64], i0: int, n: int) -> float:
    if n <= 128:
        return float(_pairwise_sum(a, i0, n))
    n2 = n // 2
    n2 -= n2 % 8
    return float(_pw3(a, i0, n2) + _pw3(a, i0 + n2, n - n2))


@numba.njit(cache=True, nogil=True, error_model="numpy")
def _pw5(a: NDArray[np.float64], i0: int, n: int) -> float:
    if n <= 128:
        return float(_pairwise_sum(a, i0, n))
    n2 = n // 2
    n2 -= n2 % 8
    return float(_pw4(a, i0, n2) + _pw4(a, i0 + n2, n - n2))


@numba.njit(cache=True, nogil=True, error_model="numpy")
def _pw6(a: NDArray[np.float64], i0: int, n: int) -> float:
    if n <= 128:
        return float(_pairwise_sum(a, i0, n))
    n2 = n // 2
    n2 -= n2 % 8
    return float(_pw5(a, i0, n2) + _pw5(a, i0 + n2, n - n2))


@numba.njit(cache=True, nogil=True, error_model="numpy")
def _pw7(a: NDArray[np.float64], i0: int, n: int) -> float:
    if n <= 128:
        return float(_pairwise_sum(a, i0, n))
    n2 = n // 2
    n2 -= n2 % 8
    return float(_pw6(a, i0, n2) + _pw6(a, i0 + n2, n - n2))


@numba.njit(cache=True, nogil=True, error_model="numpy")
def _pw8(a: NDArray[np.float64], i0: int, n: int) -> float:
    if n <= 128:
        return float(_pairwise_sum(a, i0, n))
    n2 = n // 2
    n2 -= n2 % 8
    return float(_pw7(a, i0, n2) + _pw7(a, i0 + n2, n - n2))


_pairwise_long = _pw8


# ----------------------------------------------------------------- whole-body program
# A fitted MotionModel's decoding steps, compiled once into a table (one row per
# step, columns PROG_* below) that :func:`_decode_row` executes for every row. Step
# kinds:

OP_ANCHOR_FIXED = 0
OP_ANCHOR_CARTESIAN = 1
OP_PRIMARY = 2
OP_TRAJECTORY = 3
OP_CARTESIAN = 4
OP_ATTACHMENT = 5
OP_CHAIN = 6
OP_OPEN = 7

PROG_OP = 0
PROG_STEP = 1  # liveness column (one per body step; an open chain has several rows)
PROG_MARKER = 2  # marker written (chain: -1)
PROG_REF = 3  # reference marker (relative_to / to / previous marker of an open link)
PROG_C0 = 4  # curve slots in c_all: PROG_C0 .. PROG_C0 + 3
PROG_S0 = 8  # scalar slots in s_all: PROG_S0 .. PROG_S0 + 5 (trajectory offsets, length)
PROG_LEN = 14  # link-length column (open link) or -1
PROG_EXTRA = 15  # column of ``extra`` (attachment length column) or -1
PROG_GIVEN = 16  # trajectory: index j of ``given[:, 2 j]`` (start), ``2 j + 1`` (target)
PROG_CHAIN = 17  # chain index into the chain tables
PROG_CLAMP = 18  # chain: 1 if its distal may be clamped, 0 if out of reach is an error
N_PROG = 19


# ----------------------------------------------------------------- fused row program
# :func:`predict_rows` does all of a prediction after the design matrix, one row at a
# time on structure-of-arrays scratch that stays in the L1/L2 cache: the row's B-spline
# coefficients (design row x coefficients), its curves on the time grid, the logistic of
# the stretch curves, the plane hand curves' r, cos, sin, and the decode program
# (:func:`_decode_row`), and writes the row's positions once. Frames are the inner,
# vectorised axis everywhere; the geometry of a chain (reach ranges, ``c``, ``lam``) is
# computed once per row.


@numba.njit(cache=True, nogil=True, error_model="numpy")
def _path_row(
    cur: NDArray[np.float64],
    cv: int,
    cr: int,
    cc: int,
    cs: int,
    S0: float,
    S1: float,
    S2: float,
    E0: float,
    E1: float,
    E2: float,
    tau: NDArray[np.float64],
    u0: NDArray[np.float64],
    f0: NDArray[np.float64],
    blend_lo: float,
    blend_hi: float,
    min_reach: float,
    out: NDArray[np.float64],
    R: NDArray[np.float64],
) -> None:
    """:func:`decode_paths` of one path, curves ``cur[cv]`` (v), ``cur[cr]`` (r),
    ``cur[cc]``, ``cur[cs]`` (cos, sin), into ``out`` (3, n_t).

    The direction ``(cos phi, sin phi)`` is the curves' pair normalised by its length
    (``(1, 0)`` for a zero pair), which equals ``cos``/``sin`` of ``arctan2`` to rounding.
    """
    n = tau.shape[0]
    u00, u01, u02 = u0[0], u0[1], u0[2]
    f00, f01, f02 = f0[0], f0[1], f0[2]
    L, e0, e1, e2, a10, a11, a12, a20, a21, a22 = _path_frame(
        S0, S1, S2, E0, E1, E2, u00, u01, u02, f00, f01, f02, blend_lo, blend_hi, min_reach
    )
    # progress: cumulative trapezoid of v (in R[2]), normalised to end at 1
    v = cur[cv]
    acc = 0.0
    R[2, 0] = 0.0
    for i in range(n - 1):
        acc += 0.5 * (v[i + 1] + v[i]) * (tau[i + 1] - tau[i])
        R[2, i + 1] = acc
    absint = _abs_trapezoid_sum(v, tau)
    total = acc
    ok = np.isfinite(total) and total > 1e-9 * absint and total > 1e-300
    # radial offsets: R[0], R[1] hold the two components along a1 and a2
    rr = cur[cr]
    ca = cur[cc]
    sa = cur[cs]
    for i in range(n):
        h = np.sqrt(ca[i] * ca[i] + sa[i] * sa[i])
        pos = h > 0
        hh = h if pos else 1.0
        cp = ca[i] / hh if pos else 1.0
        sp = sa[i] / hh if pos else 0.0
        R[0, i] = rr[i] * cp
        R[1, i] = rr[i] * sp
    inv = 1.0 / total if ok else 0.0
    b00 = R[0, 0] * a10 + R[1, 0] * a20
    b01 = R[0, 0] * a11 + R[1, 0] * a21
    b02 = R[0, 0] * a12 + R[1, 0] * a22
    m = n - 1
    b10 = R[0, m] * a10 + R[1, m] * a20
    b11 = R[0, m] * a11 + R[1, m] * a21
    b12 = R[0, m] * a12 + R[1, m] * a22
    for i in range(n):
        p = R[2, i] * inv if ok else tau[i]
        pl = p * L
        ti = tau[i]
        x0 = R[0, i] * a10 + R[1, i] * a20
        x1 = R[0, i] * a11 + R[1, i] * a21
        x2 = R[0, i] * a12 + R[1, i] * a22
        out[0, i] = S0 + pl * e0 + (x0 - (1.0 - ti) * b00 - ti * b10)
        out[1, i] = S1 + pl * e1 + (x1 - (1.0 - ti) * b01 - ti * b11)
        out[2, i] = S2 + pl * e2 + (x2 - (1.0 - ti) * b02 - ti * b12)
    out[0, 0], out[1, 0], out[2, 0] = S0, S1, S2
    out[0, m], out[1, m], out[2, m] = E0, E1, E2


@numba.njit(cache=True, nogil=True, error_model="numpy", inline="always")
def _fmx(a: float, b: float) -> float:
    """``max`` of two floats that are not NaN (one vector instruction)."""
    return a if a > b else b


@numba.njit(cache=True, nogil=True, error_model="numpy", inline="always")
def _fmn(a: float, b: float) -> float:
    """``min`` of two floats that are not NaN."""
    return a if a < b else b


@numba.njit(cache=True, nogil=True, error_model="numpy", inline="always")
def _place_fast(
    xp: NDArray[np.float64],
    e0: float,
    e1: float,
    e2: float,
    m_pd: float,
    inv2m: float,
    l_p: float,
    l_d: float,
    n0: float,
    n1: float,
    n2: float,
    xm: NDArray[np.float64],
    j: int,
) -> bool:
    """The regular case of :func:`_place_values`; False if frame ``j`` needs the full
    treatment (zero or axis-parallel normal).

    ``m_pd`` is finite and positive here (other frames are redone), so plain
    ``max``/``min`` do. ``a**2 + h**2 = l_p**2`` to rounding for every ``m_pd``
    (``a`` is clipped to ``[-l_p, l_p]`` where ``h`` is 0), so ``|PM| = l_p``
    without the reference's renormalisation by ``r = hypot(a, h)``.
    """
    a = (l_p * l_p - l_d * l_d + m_pd * m_pd) * inv2m
    a = _fmn(_fmx(a, -l_p), l_p)
    f1 = _fmx(l_p + l_d - m_pd, 0.0)
    f2 = _fmx(m_pd + l_d - l_p, 0.0)
    f3 = _fmx(m_pd + l_p - l_d, 0.0)
    # h = min(sqrt(f1 f2 f3 (l_p + l_d + m_pd)) / (2 m_pd), l_p), and ch = h / |w| as one root
    h2 = _fmn(f1 * f2 * f3 * (l_p + l_d + m_pd) * (inv2m * inv2m), l_p * l_p)
    dne = n0 * e0 + n1 * e1 + n2 * e2
    w0 = n0 - dne * e0
    w1 = n1 - dne * e1
    w2 = n2 - dne * e2
    npn2 = w0 * w0 + w1 * w1 + w2 * w2
    ch = np.sqrt(h2 / npn2)
    xm[0, j] = xp[0, j] + a * e0 + ch * (e1 * w2 - e2 * w1)
    xm[1, j] = xp[1, j] + a * e1 + ch * (e2 * w0 - e0 * w2)
    xm[2, j] = xp[2, j] + a * e2 + ch * (e0 * w1 - e1 * w0)
    return npn2 > 1e-24 * (n0 * n0 + n1 * n1 + n2 * n2) and npn2 > _NORMAL_MIN * _NORMAL_MIN


@numba.njit(cache=True, nogil=True, error_model="numpy", inline="always")
def _axis(
    xp: NDArray[np.float64], xd: NDArray[np.float64], j: int
) -> tuple[float, float, float, float, float, bool]:
    """Unit axis ``e`` from P to D in frame ``j``, ``|PD|``, ``0.5 / |PD|``, and ``|PD| > 0``."""
    v0 = xd[0, j] - xp[0, j]
    v1 = xd[1, j] - xp[1, j]
    v2 = xd[2, j] - xp[2, j]
    m_pd = np.sqrt(v0 * v0 + v1 * v1 + v2 * v2)
    ok = m_pd > 0
    inv = 1.0 / m_pd
    e0 = v0 * inv if ok else 0.0
    e1 = v1 * inv if ok else 0.0
    e2 = v2 * inv if ok else 1.0
    return e0, e1, e2, m_pd, 0.5 * inv, ok


@numba.njit(cache=True, nogil=True, error_model="numpy", fastmath={"contract"}, inline="always")
def _node_row(
    xp: NDArray[np.float64],
    xd: NDArray[np.float64],
    q0: NDArray[np.float64],
    q1: NDArray[np.float64],
    nx: NDArray[np.float64],
    ny: NDArray[np.float64],
    nz: NDArray[np.float64],
    geo: NDArray[np.float64],
    xm: NDArray[np.float64],
    slow: NDArray[np.bool_],
    n: int,
    kind: int,
    var_distal: int,
    fold_rtol: float,
) -> None:
    """Medials of one node for the ``n`` frames of one row (the decoder of
    :func:`_node_block`, with the row's geometry ``geo`` (9,) as scalars).

    One loop per node kind, and the quotients of length-only quantities as
    reciprocals computed once per row, so that the loops are a few vector
    divisions and square roots per frame; results equal :func:`_node_block`'s to
    rounding. Frames that need a special case are redone by :func:`_place_values`.
    """
    lo_p = geo[_LO_P]
    m_p = geo[_M_P]
    lo_d = geo[_LO_D]
    m_d = geo[_M_D]
    lo_all = geo[_LO_ALL]
    hi_all = geo[_HI_ALL]
    cc = geo[_C]
    lam_p = geo[_LAM_P]
    lam_d = geo[_LAM_D]
    vd = var_distal == 1
    st_c = m_p if vd else m_d
    st_lo = lo_d if vd else lo_p
    st_hi = m_d if vd else m_p
    fold_at = fold_rtol * hi_all
    n_slow = 0
    if kind == KIND_PIVOT:
        for j in range(n):
            e0, e1, e2, m_pd, inv2m, ok = _axis(xp, xd, j)
            good = _place_fast(xp, e0, e1, e2, m_pd, inv2m, m_p, m_d, nx[j], ny[j], nz[j], xm, j)
            bad = (m_pd <= fold_at) or not ok or not good
            slow[j] = bad
            n_slow += 1 if bad else 0
    elif kind == KIND_STRETCH:
        for j in range(n):
            e0, e1, e2, m_pd, inv2m, ok = _axis(xp, xd, j)
            Dc = _fmn(_fmx(m_pd, lo_all), hi_all)
            rlo = _fmx(st_lo, abs(Dc - st_c))
            rhi = _fmn(st_hi, Dc + st_c)
            lo_gt = rlo > rhi
            mid = 0.5 * (rlo + rhi)
            rlo = mid if lo_gt else rlo
            rhi = mid if lo_gt else rhi
            span = rlo + _clip(q0[j], 0.0, 1.0) * (rhi - rlo)
            l_p = st_c if vd else span
            l_d = span if vd else st_c
            good = _place_fast(xp, e0, e1, e2, m_pd, inv2m, l_p, l_d, nx[j], ny[j], nz[j], xm, j)
            bad = (m_pd <= fold_at) or not ok or not good
            slow[j] = bad
            n_slow += 1 if bad else 0
    else:
        # stretchpivot._s_range and _d_range with the row's reciprocals
        g_k = 2.0 / (m_p + m_d)
        ee = -cc
        ep = _mx(ee, 0.0)
        en = _mn(ee, 0.0)
        pos = ee >= 0
        k4 = 2.0 * ep * lam_p if pos else 2.0 * en
        r4 = 1.0 / (1.0 + ep if pos else 1.0 + en)
        k5 = 2.0 * ep if pos else 2.0 * en * lam_d
        r5 = 1.0 / (1.0 - ep if pos else 1.0 - en)
        r6 = 1.0 / (1.0 + ep if pos else 1.0 - en)
        r_pc = 1.0 / (1.0 + cc)
        r_mc = 1.0 / (1.0 - cc)
        r_e = 1.0 / (ee if ee != 0 else 1.0)
        lo_sum = lam_p + lam_d
        for j in range(n):
            e0, e1, e2, m_pd, inv2m, ok = _axis(xp, xd, j)
            g = _fmn(_fmx(m_pd, lo_all), hi_all) * g_k
            lower = _fmx(lo_sum, (2.0 * lam_d - g) * r_pc)
            lower = _fmx(lower, (2.0 * lam_p - g) * r_mc)
            lower = _fmx(lower, (g + k4) * r4)
            lower = _fmx(lower, (g - k5) * r5)
            lower = _fmx(lower, g * r6)
            lower = _fmx(lower, 0.0)
            upper = _fmn(2.0, (2.0 + g) * r_mc)
            upper = _fmn(upper, (2.0 + g) * r_pc)
            lo_gt = lower > upper
            mid = 0.5 * (lower + upper)
            s_lo = mid if lo_gt else lower
            s_hi = mid if lo_gt else upper
            s = s_lo + _clip(q0[j], 0.0, 1.0) * (s_hi - s_lo)
            cs = cc * s
            dlo0 = _fmx(_fmx(s - 2.0, 2.0 * lam_d - s), cs - g)
            dhi0 = _fmn(_fmn(s - 2.0 * lam_p, 2.0 - s), cs + g)
            d_gt = dlo0 > dhi0
            dmid = 0.5 * (dlo0 + dhi0)
            dlo0, dhi0 = (dmid if d_gt else dlo0), (dmid if d_gt else dhi0)
            b5 = (g - s) * r_e
            d_lo = _fmn(_fmx(dlo0, b5), dhi0) if ee > 0 else dlo0
            d_hi = _fmx(_fmn(dhi0, b5), dlo0) if ee < 0 else dhi0
            d = d_lo + _clip(q1[j], 0.0, 1.0) * (d_hi - d_lo)
            l_p = _clip(0.5 * (s - d) * m_p, lo_p, m_p)
            l_d = _clip(0.5 * (s + d) * m_d, lo_d, m_d)
            good = _place_fast(xp, e0, e1, e2, m_pd, inv2m, l_p, l_d, nx[j], ny[j], nz[j], xm, j)
            bad = (m_pd <= fold_at) or not ok or not good
            slow[j] = bad
            n_slow += 1 if bad else 0
    for j in range(n if n_slow > 0 else 0):
        if slow[j]:
            # the reference arithmetic of _node_setup and _place_values
            P0, P1, P2 = xp[0, j], xp[1, j], xp[2, j]
            v0 = xd[0, j] - P0
            v1 = xd[1, j] - P1
            v2 = xd[2, j] - P2
            m_pd = np.sqrt(v0 * v0 + v1 * v1 + v2 * v2)
            ok = m_pd > 0
            e0 = v0 / m_pd if ok else 0.0
            e1 = v1 / m_pd if ok else 0.0
            e2 = v2 / m_pd if ok else 1.0
            l_p, l_d = _node_lengths(m_pd, lo_p, m_p, lo_d, m_d, lo_all, hi_all, cc, lam_p,
                                     lam_d, q0[j], q1[j], kind, var_distal)
            fold = m_pd <= fold_at
            xm[0, j], xm[1, j], xm[2, j] = _place_values(
                P0, P1, P2, e0, e1, e2, m_pd, l_p, l_d, nx[j], ny[j], nz[j], fold
            )


@numba.njit(cache=True, nogil=True, error_model="numpy", inline="always")
def _reach1(a: NDArray[np.float64], i: int, j: int) -> tuple[float, float]:
    """:func:`_reach` in one pass (a sequential sum: the same below 8 links)."""
    hi = 0.0
    mxa = a[i]
    for k in range(i, j):
        hi += a[k]
        mxa = _mx(mxa, a[k])
    return _mx(0.0, 2.0 * mxa - hi), hi


@numba.njit(cache=True, nogil=True, error_model="numpy", fastmath={"contract"})
def _chain_row(
    xs: NDArray[np.float64],
    cur: NDArray[np.float64],
    nodes: NDArray[np.int64],
    cm: NDArray[np.int64],
    cp: NDArray[np.int64],
    lens: NDArray[np.float64],
    zero: int,
    reach_rtol: float,
    fold_rtol: float,
    geo: NDArray[np.float64],
    xm: NDArray[np.float64],
    slow: NDArray[np.bool_],
) -> int:
    """Decode one chain for the frames of one row on ``xs`` (n_markers, 3, n_t), in place.

    ``cm``: body marker of each chain marker; ``cp``: curve slot of each parameter
    (stretch slots already hold the logistic); ``zero``: a slot of zeros. The distal of
    an out-of-reach frame is moved onto the reachable range (as :func:`decode_chain`).
    Returns the number of such frames.
    """
    n = xs.shape[2]
    n_nodes = nodes.shape[0]
    for k in range(n_nodes):
        p = nodes[k, NODE_PROXIMAL]
        m = nodes[k, NODE_MEDIAL]
        d = nodes[k, NODE_DISTAL]
        geo[k, _LO_P], geo[k, _M_P] = _reach1(lens, p, m)
        geo[k, _LO_D], geo[k, _M_D] = _reach1(lens, m, d)
        geo[k, _LO_ALL], geo[k, _HI_ALL] = _reach1(lens, p, d)
        m_p = geo[k, _M_P]
        m_d = geo[k, _M_D]
        geo[k, _C] = (m_p - m_d) / (m_p + m_d)
        geo[k, _LAM_P] = geo[k, _LO_P] / m_p
        geo[k, _LAM_D] = geo[k, _LO_D] / m_d
    ip = cm[0]
    idist = cm[cm.shape[0] - 1]
    lo = geo[0, _LO_ALL]
    hi = geo[0, _HI_ALL]
    tol = reach_rtol * hi
    # frames out of reach (or not finite), flagged in a vectorised pass
    xp = xs[ip]
    xd = xs[idist]
    n_bad = 0
    for f in range(n):
        v0 = xd[0, f] - xp[0, f]
        v1 = xd[1, f] - xp[1, f]
        v2 = xd[2, f] - xp[2, f]
        m_pd = np.sqrt(v0 * v0 + v1 * v1 + v2 * v2)
        b = not (m_pd <= hi + tol and m_pd >= lo - tol and m_pd < np.inf)
        slow[f] = b
        n_bad += 1 if b else 0
    for f in range(n if n_bad > 0 else 0):
        if slow[f]:
            p0, p1, p2 = xs[ip, 0, f], xs[ip, 1, f], xs[ip, 2, f]
            v0 = xs[idist, 0, f] - p0
            v1 = xs[idist, 1, f] - p1
            v2 = xs[idist, 2, f] - p2
            m_pd = np.sqrt(v0 * v0 + v1 * v1 + v2 * v2)
            if m_pd > 0:
                e0, e1, e2 = v0 / m_pd, v1 / m_pd, v2 / m_pd
            else:
                e0, e1, e2 = 0.0, 0.0, 1.0
            t = _clip(m_pd, lo, hi)
            xs[idist, 0, f] = p0 + t * e0
            xs[idist, 1, f] = p1 + t * e1
            xs[idist, 2, f] = p2 + t * e2
    for k in range(n_nodes):
        o = nodes[k, NODE_OFFSET]
        ns = nodes[k, NODE_N_STRETCH]
        s0 = cp[o] if ns > 0 else zero
        s1 = cp[o + 1] if ns > 1 else zero
        # the medial is written in place: it is neither the node's proximal nor its distal
        _node_row(
            xs[cm[nodes[k, NODE_PROXIMAL]]], xs[cm[nodes[k, NODE_DISTAL]]], cur[s0], cur[s1],
            cur[cp[o + ns]], cur[cp[o + ns + 1]], cur[cp[o + ns + 2]], geo[k],
            xs[cm[nodes[k, NODE_MEDIAL]]], slow, n, nodes[k, NODE_KIND],
            nodes[k, NODE_VAR_DISTAL], fold_rtol,
        )
    return n_bad


# exp(x) = 2**k exp(r), k = round(x / ln 2), r = x - k ln 2 in two parts (fdlibm's
# constants), exp(r) by its Taylor polynomial to degree 13 (|r| <= ln(2) / 2: the
# remainder is below 5e-18 relative)
_LN2_HI = 6.93147180369123816490e-01
_LN2_LO = 1.90821492927058770002e-10
_INV_LN2 = 1.44269504088896338700e00
_EXP_TAYLOR = tuple(1.0 / float(np.prod(np.arange(1, k + 1))) for k in range(14))


@numba.njit(cache=True, nogil=True, error_model="numpy", fastmath={"contract"}, inline="always")
def _expit_inplace(c: NDArray[np.float64], p: NDArray[np.float64],
                   bits: NDArray[np.int64]) -> None:
    """``c[:] = expit(c)`` (``stretchpivot.expit``) in two vectorised loops.

    ``exp(-|x|)`` is computed here (range reduction, polynomial, and the power
    of two built from its exponent bits in ``bits``), within a few ulp of libm's;
    ``p`` and ``bits`` are scratch of ``c``'s size. Arguments below -708 give 0
    for ``exp(-|x|)`` (libm: a subnormal below 3.31e-308).
    """
    n = c.shape[0]
    t0, t1, t2, t3, t4, t5, t6 = _EXP_TAYLOR[0:7]
    t7, t8, t9, t10, t11, t12, t13 = _EXP_TAYLOR[7:14]
    for f in range(n):
        x = -abs(c[f])
        x = x if x > -708.0 else -708.0
        k = np.floor(x * _INV_LN2 + 0.5)
        r = (x - k * _LN2_HI) - k * _LN2_LO
        q = t13
        q = q * r + t12
        q = q * r + t11
        q = q * r + t10
        q = q * r + t9
        q = q * r + t8
        q = q * r + t7
        q = q * r + t6
        q = q * r + t5
        q = q * r + t4
        q = q * r + t3
        q = q * r + t2
        q = q * r + t1
        q = q * r + t0
        p[f] = q
        bits[f] = (np.int64(k) + 1023) << 52
    scale = bits.view(np.float64)
    for f in range(n):
        x = c[f]
        z = p[f] * scale[f]
        z = z if x >= -708.0 and x <= 708.0 else 0.0
        v = 1.0 / (1.0 + z) if x >= 0 else z / (1.0 + z)
        c[f] = v if x == x else x


@numba.njit(cache=True, nogil=True, error_model="numpy", fastmath={"contract"})
def _expit_slots(cur: NDArray[np.float64], slots: NDArray[np.int64], p: NDArray[np.float64],
                 bits: NDArray[np.int64]) -> None:
    """:func:`_expit_inplace` on the rows ``cur[k]`` of ``slots`` (up to a -1)."""
    for e in range(slots.shape[0]):
        k = slots[e]
        if k < 0:
            break
        _expit_inplace(cur[k], p, bits)


@numba.njit(cache=True, nogil=True, error_model="numpy", fastmath={"contract"})
def _coef_row(z: NDArray[np.float64], coef: NDArray[np.float64], a: NDArray[np.float64]) -> None:
    """``a[:n_coef] = z @ coef`` for one row (``coef`` (q, n_coef)); zeros of ``z`` skipped."""
    n_coef = coef.shape[1]
    for c in range(n_coef):
        a[c] = 0.0
    for j in range(z.shape[0]):
        zj = z[j]
        if zj != 0.0:
            cj = coef[j]
            for c in range(n_coef):
                a[c] += zj * cj[c]


@numba.njit(cache=True, nogil=True, error_model="numpy", fastmath={"contract"})
def _curves_row(a: NDArray[np.float64], tab: NDArray[np.int64], psi_t: NDArray[np.float64],
                cur: NDArray[np.float64]) -> None:
    """Curves of one row on the time grid: ``cur[slot] = a[c0:c0 + m] @ psi_t[basis]``
    for every ``(slot, basis, c0)`` of ``tab`` (n_entries, 3) up to a slot of -1.

    ``psi_t`` (n_bases, m_max, n_t) is zero-padded to a multiple of 8 basis functions
    (eight are summed per pass over the frames); ``a`` has ``m_max`` zeros at its end.
    """
    n_t = psi_t.shape[2]
    m_max = psi_t.shape[1]
    for e in range(tab.shape[0]):
        k = tab[e, 0]
        if k < 0:
            break
        b = tab[e, 1]
        c0 = tab[e, 2]
        ck = cur[k]
        for j in range(0, m_max, 8):
            a0, a1, a2, a3 = a[c0 + j], a[c0 + j + 1], a[c0 + j + 2], a[c0 + j + 3]
            a4, a5, a6, a7 = a[c0 + j + 4], a[c0 + j + 5], a[c0 + j + 6], a[c0 + j + 7]
            p0 = psi_t[b, j]
            p1 = psi_t[b, j + 1]
            p2 = psi_t[b, j + 2]
            p3 = psi_t[b, j + 3]
            p4 = psi_t[b, j + 4]
            p5 = psi_t[b, j + 5]
            p6 = psi_t[b, j + 6]
            p7 = psi_t[b, j + 7]
            first = j == 0
            for f in range(n_t):
                acc = ((a0 * p0[f] + a1 * p1[f]) + (a2 * p2[f] + a3 * p3[f])) + (
                    (a4 * p4[f] + a5 * p5[f]) + (a6 * p6[f] + a7 * p7[f]))
                ck[f] = acc if first else ck[f] + acc


def _stream2_typer(typingctx: Any, arr: Any, idx: Any, a: Any, b: Any) -> Any:
    """Store ``a, b`` at ``arr[idx], arr[idx + 1]`` (a 16-byte aligned pair) with a
    non-temporal hint: the output rows of a large batch go to memory without being
    read into the cache first."""
    sig = types.void(arr, idx, a, b)

    def codegen(context: Any, builder: Any, signature: Any, args: Any) -> None:
        arrv, idxv, av, bv = args
        ary = context.make_array(signature.args[0])(context, builder, arrv)
        ptr = builder.gep(ary.data, [idxv])
        vty = ir.VectorType(ir.DoubleType(), 2)
        vec = ir.Constant(vty, ir.Undefined)
        vec = builder.insert_element(vec, av, ir.Constant(ir.IntType(32), 0))
        vec = builder.insert_element(vec, bv, ir.Constant(ir.IntType(32), 1))
        st = builder.store(vec, builder.bitcast(ptr, vty.as_pointer()), align=16)
        st.set_metadata("nontemporal", builder.module.add_metadata(
            [ir.Constant(ir.IntType(32), 1)]))

    return sig, codegen


_stream2: Any = intrinsic(_stream2_typer)


def _fence_typer(typingctx: Any) -> Any:
    """A sequentially consistent fence (orders the non-temporal stores before returning)."""
    sig = types.void()

    def codegen(context: Any, builder: Any, signature: Any, args: Any) -> None:
        builder.fence("seq_cst")

    return sig, codegen


_fence: Any = intrinsic(_fence_typer)


@numba.njit(cache=True, nogil=True, error_model="numpy")
def _write_row(xs: NDArray[np.float64], buf: NDArray[np.float64], out: NDArray[np.float64],
               start: int, odd: bool) -> None:
    """Row positions ``xs`` (n_markers, 3, n_t) into ``out[start:start + size]`` in the
    output's (n_t, n_markers, 3) order, through ``buf``; ``odd``: ``out[start]`` is not
    16-byte aligned (written alone, then aligned pairs)."""
    n_mk = xs.shape[0]
    n_t = xs.shape[2]
    w = 0
    for f in range(n_t):
        for mj in range(n_mk):
            buf[w] = xs[mj, 0, f]
            buf[w + 1] = xs[mj, 1, f]
            buf[w + 2] = xs[mj, 2, f]
            w += 3
    k = 0
    if odd:
        out[start] = buf[0]
        k = 1
    while k + 1 < w:
        _stream2(out, start + k, buf[k], buf[k + 1])
        k += 2
    if k < w:
        out[start + k] = buf[k]


@numba.njit(cache=True, nogil=True, error_model="numpy")
def _decode_row(
    i: int,
    g: int,
    prog: NDArray[np.int64],
    group_live: NDArray[np.bool_],
    cur: NDArray[np.float64],
    zero: int,
    srow: NDArray[np.float64],
    lengths: NDArray[np.float64],
    anchor: NDArray[np.float64],
    start: NDArray[np.float64],
    target: NDArray[np.float64],
    given: NDArray[np.float64],
    extra: NDArray[np.float64],
    chain_nodes: NDArray[np.int64],
    chain_node_off: NDArray[np.int64],
    chain_markers: NDArray[np.int64],
    chain_marker_off: NDArray[np.int64],
    chain_links: NDArray[np.int64],
    chain_link_off: NDArray[np.int64],
    chain_params: NDArray[np.int64],
    chain_param_off: NDArray[np.int64],
    tau: NDArray[np.float64],
    u0: NDArray[np.float64],
    f0: NDArray[np.float64],
    blend_lo: float,
    blend_hi: float,
    min_reach: float,
    reach_rtol: float,
    fold_rtol: float,
    xs: NDArray[np.float64],
    R: NDArray[np.float64],
    xm: NDArray[np.float64],
    slow: NDArray[np.bool_],
    geo: NDArray[np.float64],
    lens: NDArray[np.float64],
) -> tuple[int, int]:
    """The decode program of row ``i`` (group ``g``) on ``xs`` (n_markers, 3, n_t).

    ``cur`` (n_slots + 1, n_t) holds the row's curves (the logistic already in
    the stretch slots; slot ``zero`` is zeros), ``srow`` its scalars; the other
    inputs as for :func:`predict_rows`; ``R``, ``xm``, ``slow``, ``geo``,
    ``lens`` are scratch. Returns ``(bad_op, n_clamped)``: ``bad_op`` is -1, or
    the operation of the first chain that must not clamp whose start or target
    lies out of reach (the row is decoded up to that chain); ``n_clamped``
    counts the clamped frames.
    """
    n_t = tau.shape[0]
    last = n_t - 1
    n_ops = prog.shape[0]
    n_cl = 0
    for k in range(n_ops):
        if not group_live[g, prog[k, PROG_STEP]]:
            continue
        op = prog[k, PROG_OP]
        mk = prog[k, PROG_MARKER]
        ref = prog[k, PROG_REF]
        c0 = prog[k, PROG_C0]
        c1 = prog[k, PROG_C0 + 1]
        c2 = prog[k, PROG_C0 + 2]
        if op == OP_ANCHOR_FIXED:
            for ax in range(3):
                av = anchor[i, ax]
                for f in range(n_t):
                    xs[mk, ax, f] = av
        elif op == OP_ANCHOR_CARTESIAN:
            for ax in range(3):
                cx = cur[prog[k, PROG_C0 + ax]]
                av = anchor[i, ax]
                d0 = cx[0]
                for f in range(n_t):
                    xs[mk, ax, f] = av + cx[f] - d0
        elif op == OP_PRIMARY or op == OP_TRAJECTORY:
            if op == OP_PRIMARY:
                S0, S1, S2 = start[i, 0], start[i, 1], start[i, 2]
                E0, E1, E2 = target[i, 0], target[i, 1], target[i, 2]
            else:
                gj = prog[k, PROG_GIVEN]
                so = PROG_S0
                b0 = xs[ref, 0, 0] + srow[prog[k, so]]
                b1 = xs[ref, 1, 0] + srow[prog[k, so + 1]]
                b2 = xs[ref, 2, 0] + srow[prog[k, so + 2]]
                d0 = xs[ref, 0, last] + srow[prog[k, so + 3]]
                d1 = xs[ref, 1, last] + srow[prog[k, so + 4]]
                d2 = xs[ref, 2, last] + srow[prog[k, so + 5]]
                g0, g1, g2 = given[i, 2 * gj, 0], given[i, 2 * gj, 1], given[i, 2 * gj, 2]
                h0 = given[i, 2 * gj + 1, 0]
                h1 = given[i, 2 * gj + 1, 1]
                h2 = given[i, 2 * gj + 1, 2]
                S0 = g0 if np.isfinite(g0) else b0
                S1 = g1 if np.isfinite(g1) else b1
                S2 = g2 if np.isfinite(g2) else b2
                E0 = h0 if np.isfinite(h0) else d0
                E1 = h1 if np.isfinite(h1) else d1
                E2 = h2 if np.isfinite(h2) else d2
            _path_row(cur, c0, c1, c2, prog[k, PROG_C0 + 3], S0, S1, S2, E0, E1, E2, tau,
                      u0, f0, blend_lo, blend_hi, min_reach, xs[mk], R)
        elif op == OP_CARTESIAN:
            for ax in range(3):
                cx = cur[prog[k, PROG_C0 + ax]]
                for f in range(n_t):
                    xs[mk, ax, f] = xs[ref, ax, f] + cx[f]
        elif op == OP_ATTACHMENT or op == OP_OPEN:
            if op == OP_OPEN:
                ln = lengths[i, prog[k, PROG_LEN]]
            elif prog[k, PROG_EXTRA] >= 0:
                ln = extra[i, prog[k, PROG_EXTRA]]
            else:
                ln = srow[prog[k, PROG_S0]]
            for f in range(n_t):
                x0 = cur[c0, f]
                x1 = cur[c1, f]
                x2 = cur[c2, f]
                nr = np.sqrt(x0 * x0 + x1 * x1 + x2 * x2)
                xs[mk, 0, f] = xs[ref, 0, f] + ln * (x0 / nr)
                xs[mk, 1, f] = xs[ref, 1, f] + ln * (x1 / nr)
                xs[mk, 2, f] = xs[ref, 2, f] + ln * (x2 / nr)
        elif op == OP_CHAIN:
            ci = prog[k, PROG_CHAIN]
            nodes = chain_nodes[chain_node_off[ci]:chain_node_off[ci + 1]]
            cm = chain_markers[chain_marker_off[ci]:chain_marker_off[ci + 1]]
            cp = chain_params[chain_param_off[ci]:chain_param_off[ci + 1]]
            lo_l = chain_link_off[ci]
            n_l = chain_link_off[ci + 1] - lo_l
            ln_row = lens[:n_l]
            for j in range(n_l):
                ln_row[j] = lengths[i, chain_links[lo_l + j]]
            if prog[k, PROG_CLAMP] == 0:
                # MotionModel._check_reach: the given start and target must be in reach
                rlo, rhi = _reach(ln_row, 0, n_l)
                ip = cm[0]
                idist = cm[cm.shape[0] - 1]
                out = False
                for f in (0, last):
                    v0 = xs[idist, 0, f] - xs[ip, 0, f]
                    v1 = xs[idist, 1, f] - xs[ip, 1, f]
                    v2 = xs[idist, 2, f] - xs[ip, 2, f]
                    dd = np.sqrt(v0 * v0 + v1 * v1 + v2 * v2)
                    if dd > rhi * (1 + 1e-12) or dd < rlo * (1 - 1e-12):
                        out = True
                if out:
                    return k, n_cl
            n_cl += _chain_row(xs, cur, nodes, cm, cp, ln_row, zero, reach_rtol, fold_rtol,
                               geo, xm, slow)
    return -1, n_cl


@numba.njit(cache=True, nogil=True, error_model="numpy")
def _copy_row(xs: NDArray[np.float64], out: NDArray[np.float64]) -> None:
    """``out[f, m, a] = xs[m, a, f]``: a row's positions in the output's order."""
    for f in range(xs.shape[2]):
        for mj in range(xs.shape[0]):
            for ax in range(3):
                out[f, mj, ax] = xs[mj, ax, f]


@numba.njit(cache=True, nogil=True, error_model="numpy")
def predict_rows(
    prog: NDArray[np.int64],
    group_live: NDArray[np.bool_],
    gidx: NDArray[np.int64],
    z: NDArray[np.float64],
    coef: NDArray[np.float64],
    curve_tab: NDArray[np.int64],
    psi_t: NDArray[np.float64],
    plane_tab: NDArray[np.int64],
    stretch_tab: NDArray[np.int64],
    unwritten: NDArray[np.bool_],
    scoef: NDArray[np.float64],
    dur_slot: int,
    lengths: NDArray[np.float64],
    anchor: NDArray[np.float64],
    start: NDArray[np.float64],
    target: NDArray[np.float64],
    given: NDArray[np.float64],
    extra: NDArray[np.float64],
    chain_nodes: NDArray[np.int64],
    chain_node_off: NDArray[np.int64],
    chain_markers: NDArray[np.int64],
    chain_marker_off: NDArray[np.int64],
    chain_links: NDArray[np.int64],
    chain_link_off: NDArray[np.int64],
    chain_params: NDArray[np.int64],
    chain_param_off: NDArray[np.int64],
    n_slots: int,
    tau: NDArray[np.float64],
    u0: NDArray[np.float64],
    f0: NDArray[np.float64],
    blend_lo: float,
    blend_hi: float,
    min_reach: float,
    reach_rtol: float,
    fold_rtol: float,
    row0: int,
    row1: int,
    pos: NDArray[np.float64],
    odd0: int,
    duration: NDArray[np.float64],
    n_clamped: NDArray[np.int64],
) -> tuple[int, int]:
    """A whole prediction of rows ``row0:row1``, from design rows to positions.

    Parameters
    ----------
    prog, group_live : ndarray of int64 / bool
        The decode program, shape (n_ops, N_PROG): one row per operation,
        columns ``PROG_*``, executed in order; and per fitted group, which of
        its steps run, shape (n_groups, n_steps).
    gidx : ndarray of int64, shape (n,)
        Group of each row (an index into the group tables).
    z : ndarray, shape (n, q)
        Design row of each row (for local models, the design row times each
        sub-model's weight, concatenated).
    coef : ndarray, shape (n_groups, q, n_coef)
        B-spline coefficients of every curve, stacked like ``z``'s columns.
    curve_tab : ndarray of int64, shape (n_groups, n_entries, 3)
        Per group, its curves as ``(slot, basis, first coefficient column)``;
        a slot of -1 ends the list.
    psi_t : ndarray, shape (n_bases, n_basis_max, n_t)
        B-spline basis functions on the time grid (zero-padded).
    plane_tab : ndarray of int64, shape (n_groups, n_plane, 5)
        ``(x1, x2, r, cos, sin)`` slots of "plane" hand curves (-1 ends).
    stretch_tab : ndarray of int64, shape (n_groups, n_stretch)
        Slots that take the logistic (stretch parameters of chains; -1 ends).
    unwritten : ndarray of bool, shape (n_groups, n_markers)
        Markers that no step of the group writes (NaN in the output).
    scoef : ndarray, shape (n_groups, q, n_scalars)
        Coefficients of every scalar (stacked like ``z``'s columns, each in its
        slot's column; ``z @ scoef[g]`` is the row's scalars).
    dur_slot : int
        The scalar slot of the log duration.
    lengths : ndarray, shape (n, n_link_columns)
        Predicted segment lengths (m).
    anchor, start, target : ndarray, shape (n, 3)
        The anchor's first position and the primary's start and target (m).
    given : ndarray, shape (n, 2 n_traj, 3)
        Given starts and targets of secondary trajectories (NaN: predicted).
    extra : ndarray, shape (n, n_extra)
        Given attachment lengths (m).
    chain_* : ndarray
        Chains concatenated: node tables (rows ``chain_node_off[c]:[c + 1]``),
        marker indices, link-length columns and curve slots of the parameters
        (``*_off`` delimit chain ``c``).
    n_slots : int
        Number of curve slots.
    tau : ndarray, shape (n_t,)
        Normalised times.
    u0, f0 : ndarray, shape (3,)
        Unit up and horizontal forward of the body.
    blend_lo, blend_hi, min_reach, reach_rtol, fold_rtol : float
        As for :func:`decode_paths` and :func:`decode_chain`.
    row0, row1 : int
        The rows to predict.
    pos : ndarray, shape (n, n_t, n_markers, 3)
        Output positions (m), C-contiguous; rows ``row0:row1`` are written (with
        non-temporal stores: a large output does not pass through the cache).
    odd0 : int
        1 if ``pos``'s data is 8 but not 16-byte aligned, else 0.
    duration : ndarray, shape (n,)
        Predicted durations (s), ``exp`` of the log-duration scalar (set).
    n_clamped : ndarray of int64, shape (n,)
        Clamped frames of every row (incremented).

    Returns
    -------
    bad_row, bad_op : int
        ``-1, -1``, or the first row whose start or target lies outside the
        reach of a chain that must not clamp, and that chain's operation; the
        row is written up to that chain and the later rows are not.
    """
    n_t = tau.shape[0]
    n_mk = pos.shape[2]
    n_coef = coef.shape[2]
    a = np.zeros(n_coef + psi_t.shape[1])  # zeros past the coefficients (_curves_row)
    srow = np.zeros(max(1, scoef.shape[2]))
    cur = np.zeros((n_slots + 1, n_t))  # the last slot stays zero
    zero = n_slots
    xs = np.empty((n_mk, 3, n_t))
    R = np.empty((3, n_t))
    xm = np.empty((3, n_t))
    slow = np.empty(n_t, dtype=np.bool_)
    ebits = np.empty(n_t, dtype=np.int64)
    row_size = n_t * n_mk * 3
    rowbuf = np.empty(row_size)
    flat = pos.reshape(pos.size)
    max_nodes = 1
    for ci in range(chain_node_off.shape[0] - 1):
        max_nodes = max(max_nodes, chain_node_off[ci + 1] - chain_node_off[ci])
    geo = np.empty((max_nodes, _N_GEO))
    lens = np.empty(max(1, chain_links.shape[0]))
    for i in range(row0, row1):
        g = gidx[i]
        for mj in range(n_mk):
            if unwritten[g, mj]:
                xs[mj] = np.nan  # a marker no step of the group writes
        # coefficients: design row x stacked coefficients; the same for the scalars
        _coef_row(z[i], coef[g], a)
        _coef_row(z[i], scoef[g], srow)
        duration[i] = np.exp(srow[dur_slot])
        # curves on the time grid
        _curves_row(a, curve_tab[g], psi_t, cur)
        for e in range(plane_tab.shape[1]):
            x1 = plane_tab[g, e, 0]
            if x1 < 0:
                break
            x2 = plane_tab[g, e, 1]
            for f in range(n_t):
                u = cur[x1, f]
                v = cur[x2, f]
                cur[plane_tab[g, e, 3], f] = u
                cur[plane_tab[g, e, 4], f] = v
                cur[plane_tab[g, e, 2], f] = np.sqrt(u * u + v * v)
        _expit_slots(cur, stretch_tab[g], xm[0], ebits)
        # the decode program
        bad_op, n_cl = _decode_row(
            i, g, prog, group_live, cur, zero, srow, lengths, anchor, start, target, given,
            extra, chain_nodes, chain_node_off, chain_markers, chain_marker_off, chain_links,
            chain_link_off, chain_params, chain_param_off, tau, u0, f0, blend_lo, blend_hi,
            min_reach, reach_rtol, fold_rtol, xs, R, xm, slow, geo, lens,
        )
        n_clamped[i] += n_cl
        if bad_op >= 0:
            _fence()
            _copy_row(xs, pos[i])
            return i, bad_op
        _write_row(xs, rowbuf, flat, i * row_size, (i * row_size + odd0) % 2 == 1)
    _fence()
    return -1, -1


@numba.njit(cache=True, nogil=True, error_model="numpy")
def decode_rows(
    prog: NDArray[np.int64],
    group_live: NDArray[np.bool_],
    gidx: NDArray[np.int64],
    c_all: NDArray[np.float64],
    s_all: NDArray[np.float64],
    unwritten: NDArray[np.bool_],
    lengths: NDArray[np.float64],
    anchor: NDArray[np.float64],
    start: NDArray[np.float64],
    target: NDArray[np.float64],
    given: NDArray[np.float64],
    extra: NDArray[np.float64],
    chain_nodes: NDArray[np.int64],
    chain_node_off: NDArray[np.int64],
    chain_markers: NDArray[np.int64],
    chain_marker_off: NDArray[np.int64],
    chain_links: NDArray[np.int64],
    chain_link_off: NDArray[np.int64],
    chain_params: NDArray[np.int64],
    chain_param_off: NDArray[np.int64],
    tau: NDArray[np.float64],
    u0: NDArray[np.float64],
    f0: NDArray[np.float64],
    blend_lo: float,
    blend_hi: float,
    min_reach: float,
    reach_rtol: float,
    fold_rtol: float,
    pos: NDArray[np.float64],
    n_clamped: NDArray[np.int64],
) -> tuple[int, int]:
    """The decode program of every row of a chunk from its curves (``MotionModel``
    prediction when the coefficients come from Python, e.g. a subclass's).

    Parameters
    ----------
    c_all : ndarray, shape (n, n_slots, n_t)
        Every predicted curve on ``tau``; in the slots of chain stretch
        parameters, already the logistic of the curve.
    s_all : ndarray, shape (n, n_scalars)
        Every predicted scalar.
    prog, group_live, gidx, unwritten, lengths, anchor, start, target, given, extra, chain_*
        As for :func:`predict_rows`.
    tau, u0, f0, blend_lo, blend_hi, min_reach, reach_rtol, fold_rtol
        As for :func:`predict_rows`.
    pos : ndarray, shape (n, n_t, n_markers, 3)
        Output positions (m), written.
    n_clamped : ndarray of int64, shape (n,)
        Clamped frames of every row (incremented).

    Returns
    -------
    bad_row, bad_op : int
        As for :func:`predict_rows`.
    """
    n = c_all.shape[0]
    n_slots = c_all.shape[1]
    n_t = tau.shape[0]
    n_mk = pos.shape[2]
    cur = np.zeros((n_slots + 1, n_t))  # the last slot stays zero
    xs = np.empty((n_mk, 3, n_t))
    R = np.empty((3, n_t))
    xm = np.empty((3, n_t))
    slow = np.empty(n_t, dtype=np.bool_)
    max_nodes = 1
    for ci in range(chain_node_off.shape[0] - 1):
        max_nodes = max(max_nodes, chain_node_off[ci + 1] - chain_node_off[ci])
    geo = np.empty((max_nodes, _N_GEO))
    lens = np.empty(max(1, chain_links.shape[0]))
    for i in range(n):
        g = gidx[i]
        for mj in range(n_mk):
            if unwritten[g, mj]:
                xs[mj] = np.nan
        for k in range(n_slots):
            for f in range(n_t):
                cur[k, f] = c_all[i, k, f]
        bad_op, n_cl = _decode_row(
            i, g, prog, group_live, cur, n_slots, s_all[i], lengths, anchor, start, target,
            given, extra, chain_nodes, chain_node_off, chain_markers, chain_marker_off,
            chain_links, chain_link_off, chain_params, chain_param_off, tau, u0, f0, blend_lo,
            blend_hi, min_reach, reach_rtol, fold_rtol, xs, R, xm, slow, geo, lens,
        )
        n_clamped[i] += n_cl
        _copy_row(xs, pos[i])
        if bad_op >= 0:
            return i, bad_op
    return -1, -1

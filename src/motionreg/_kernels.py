"""Compiled (numba) kernels of the hot decoders.

This module imports :mod:`numba` at import time; :mod:`motionreg.stretchpivot`
imports it lazily, at the first decode that uses the ``"numba"`` backend, so
``import motionreg`` never loads numba.

The kernels reproduce the numpy reference implementations operation by
operation (same expression order, numpy's NaN-propagating ``maximum`` /
``minimum`` / ``clip``, numpy's pairwise summation of link lengths, IEEE
division by zero) so that both backends agree to rounding level, in practice
bit for bit. No fast-math: floating point contraction (FMA) is not enabled.

Node table
----------
A :class:`~motionreg.stretchpivot.Chain` is encoded once as an int64 array of
shape ``(n_nodes, 7)`` whose columns are ``NODE_*`` below (nodes in the
chain's pre-order, parents before children).
"""

from __future__ import annotations

import numba
import numpy as np
from numpy.typing import NDArray

__all__ = [
    "KIND_PIVOT",
    "KIND_STRETCH",
    "KIND_STRETCH_PIVOT",
    "decode_chain",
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

# columns of the per-row geometry table
_LO_P, _M_P, _LO_D, _M_D, _LO_ALL, _HI_ALL = 0, 1, 2, 3, 4, 5

_JIT = {"cache": True, "nogil": True, "error_model": "numpy", "boundscheck": False}


# ----------------------------------------------------------------- numpy semantics


@numba.njit(inline="always", **_JIT)  # type: ignore[untyped-decorator]
def _mx(a: float, b: float) -> float:
    """``np.maximum`` of two floats (NaN propagates, ties keep ``a``)."""
    return a if (a >= b or a != a) else b


@numba.njit(inline="always", **_JIT)  # type: ignore[untyped-decorator]
def _mn(a: float, b: float) -> float:
    """``np.minimum`` of two floats."""
    return a if (a <= b or a != a) else b


@numba.njit(inline="always", **_JIT)  # type: ignore[untyped-decorator]
def _clip(x: float, lo: float, hi: float) -> float:
    """``np.clip`` of a float: ``MIN(MAX(x, lo), hi)`` with NaN propagation."""
    if x != x:
        t = x
    else:
        t = x if x > lo else lo
    if t != t:
        return t
    return t if t < hi else hi


@numba.njit(**_JIT)  # type: ignore[untyped-decorator]
def _pairwise_sum(a: NDArray[np.float64], i0: int, n: int) -> float:
    """numpy's pairwise summation of ``a[i0:i0 + n]``, ``n <= 128`` (``a.sum()`` bit for bit).

    Longer chains are decoded by the numpy backend (numpy splits blocks above 128).
    """
    if n < 8:
        res = 0.0
        for i in range(n):
            res += a[i0 + i]
        return res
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
    return res


@numba.njit(inline="always", **_JIT)  # type: ignore[untyped-decorator]
def _reach(a: NDArray[np.float64], i: int, j: int) -> tuple[float, float]:
    """``reach_range(a[i:j])``: ``(max(0, 2 max a - sum a), sum a)``."""
    hi = _pairwise_sum(a, i, j - i)
    mxa = a[i]
    for k in range(i + 1, j):
        mxa = _mx(mxa, a[k])
    return _mx(0.0, 2.0 * mxa - hi), hi


@numba.njit(**_JIT)  # type: ignore[untyped-decorator]
def _geometry(lengths: NDArray[np.float64], nodes: NDArray[np.int64]) -> NDArray[np.float64]:
    """Per row and node ``(lo_p, m_p, lo_d, m_d, lo_all, hi_all)``, shape (R, n_nodes, 6)."""
    n_rows = lengths.shape[0]
    n_nodes = nodes.shape[0]
    geo = np.empty((n_rows, n_nodes, 6))
    for r in range(n_rows):
        a = lengths[r]
        for k in range(n_nodes):
            p = nodes[k, NODE_PROXIMAL]
            m = nodes[k, NODE_MEDIAL]
            d = nodes[k, NODE_DISTAL]
            geo[r, k, _LO_P], geo[r, k, _M_P] = _reach(a, p, m)
            geo[r, k, _LO_D], geo[r, k, _M_D] = _reach(a, m, d)
            geo[r, k, _LO_ALL], geo[r, k, _HI_ALL] = _reach(a, p, d)
    return geo


# ----------------------------------------------------------------- polygon ranges


@numba.njit(inline="always", **_JIT)  # type: ignore[untyped-decorator]
def _ordered(lo: float, hi: float) -> tuple[float, float]:
    if lo > hi:
        mid = 0.5 * (lo + hi)
        return mid, mid
    return lo, hi


@numba.njit(inline="always", **_JIT)  # type: ignore[untyped-decorator]
def _s_range(c: float, g: float, lp: float, ld: float) -> tuple[float, float]:
    """``stretchpivot._s_range`` for one frame."""
    e = -c
    ep = _mx(e, 0.0)
    en = _mn(e, 0.0)
    if e >= 0:
        b4 = (g + 2.0 * ep * lp) / (1.0 + ep)
        b5 = (g - 2.0 * ep) / (1.0 - ep)
        b6 = g / (1.0 + ep)
    else:
        b4 = (g + 2.0 * en) / (1.0 + en)
        b5 = (g - 2.0 * en * ld) / (1.0 - en)
        b6 = g / (1.0 - en)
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


@numba.njit(inline="always", **_JIT)  # type: ignore[untyped-decorator]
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


@numba.njit(inline="always", **_JIT)  # type: ignore[untyped-decorator]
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


@numba.njit(inline="always", **_JIT)  # type: ignore[untyped-decorator]
def _place(
    X: NDArray[np.float64],
    f: int,
    med: int,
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
) -> None:
    """``stretchpivot._place`` for one frame; writes ``X[f, med]``."""
    ok = m_pd > 0
    inv2m = 0.5 / (m_pd if ok else 1.0)
    a = (l_p * l_p - l_d * l_d + m_pd * m_pd) * inv2m
    if not ok:
        a = 0.0
    a = _clip(a, -l_p, l_p)
    f1 = _mx(l_p + l_d - m_pd, 0.0)
    f2 = _mx(m_pd + l_d - l_p, 0.0)
    f3 = _mx(m_pd + l_p - l_d, 0.0)
    h = _mn(np.sqrt(f1 * f2 * f3 * (l_p + l_d + m_pd)) * inv2m, l_p)
    if not ok:
        h = np.sqrt(_mx(l_p * l_p - a * a, 0.0))
    r = np.sqrt(a * a + h * h)
    rs = l_p / _mx(r, 1e-300)
    nn = np.sqrt(n0 * n0 + n1 * n1 + n2 * n2)
    dne = n0 * e0 + n1 * e1 + n2 * e2
    q0 = n0 - dne * e0
    q1 = n1 - dne * e1
    q2 = n2 - dne * e2
    npn = np.sqrt(q0 * q0 + q1 * q1 + q2 * q2)
    if not npn > 1e-12 * nn:
        q0, q1, q2 = _perp_fallback(e0, e1, e2)
        npn = 1.0
    if fold or not ok:
        # folded sub-chain: the normal slot is the direction from P to M
        if np.isfinite(nn) and nn > 0:
            u0, u1, u2 = n0 / nn, n1 / nn, n2 / nn
        else:
            u0, u1, u2 = q0 / npn, q1 / npn, q2 / npn
        X[f, med, 0] = p0 + l_p * u0
        X[f, med, 1] = p1 + l_p * u1
        X[f, med, 2] = p2 + l_p * u2
        return
    ca = a * rs
    ch = h * rs / npn
    c0 = e1 * q2 - e2 * q1
    c1 = e2 * q0 - e0 * q2
    c2 = e0 * q1 - e1 * q0
    X[f, med, 0] = p0 + ca * e0 + ch * c0
    X[f, med, 1] = p1 + ca * e1 + ch * c1
    X[f, med, 2] = p2 + ca * e2 + ch * c2


# ----------------------------------------------------------------- the decoder


@numba.njit(**_JIT)  # type: ignore[untyped-decorator]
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
        gr = geo[row[f]]
        p0, p1, p2 = proximal[f, 0], proximal[f, 1], proximal[f, 2]
        d0, d1, d2 = distal[f, 0], distal[f, 1], distal[f, 2]
        # reachability of the whole chain
        v0, v1, v2 = d0 - p0, d1 - p1, d2 - p2
        m_pd = np.sqrt(v0 * v0 + v1 * v1 + v2 * v2)
        lo = gr[0, _LO_ALL]
        hi = gr[0, _HI_ALL]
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
        for k in range(n_nodes):
            kind = nodes[k, NODE_KIND]
            ip = nodes[k, NODE_PROXIMAL]
            im = nodes[k, NODE_MEDIAL]
            idd = nodes[k, NODE_DISTAL]
            o = nodes[k, NODE_OFFSET]
            ns = nodes[k, NODE_N_STRETCH]
            P0, P1, P2 = X[f, ip, 0], X[f, ip, 1], X[f, ip, 2]
            v0 = X[f, idd, 0] - P0
            v1 = X[f, idd, 1] - P1
            v2 = X[f, idd, 2] - P2
            m_pd = np.sqrt(v0 * v0 + v1 * v1 + v2 * v2)
            if m_pd > 0:
                e0, e1, e2 = v0 / m_pd, v1 / m_pd, v2 / m_pd
            else:
                e0, e1, e2 = 0.0, 0.0, 1.0
            lo_p = gr[k, _LO_P]
            m_p = gr[k, _M_P]
            lo_d = gr[k, _LO_D]
            m_d = gr[k, _M_D]
            lo_all = gr[k, _LO_ALL]
            hi_all = gr[k, _HI_ALL]
            if kind == KIND_PIVOT:
                l_p, l_d = m_p, m_d
            elif kind == KIND_STRETCH:
                if nodes[k, NODE_VAR_DISTAL] == 1:
                    c, slo, shi = m_p, lo_d, m_d
                else:
                    c, slo, shi = m_d, lo_p, m_p
                Dc = _clip(m_pd, lo_all, hi_all)
                rlo = _mx(slo, abs(Dc - c))
                rhi = _mn(shi, Dc + c)
                rlo, rhi = _ordered(rlo, rhi)
                span = rlo + _clip(params[f, o], 0.0, 1.0) * (rhi - rlo)
                if nodes[k, NODE_VAR_DISTAL] == 1:
                    l_p, l_d = c, span
                else:
                    l_p, l_d = span, c
            else:
                mpd_c = _clip(m_pd, lo_all, hi_all)
                Mt = m_p + m_d
                cc = (m_p - m_d) / Mt
                g = 2.0 * mpd_c / Mt
                lam_p = lo_p / m_p
                lam_d = lo_d / m_d
                s_lo, s_hi = _s_range(cc, g, lam_p, lam_d)
                s = s_lo + _clip(params[f, o], 0.0, 1.0) * (s_hi - s_lo)
                d_lo, d_hi = _d_range(cc, g, lam_p, lam_d, s)
                d = d_lo + _clip(params[f, o + 1], 0.0, 1.0) * (d_hi - d_lo)
                l_p = _clip(0.5 * (s - d) * m_p, lo_p, m_p)
                l_d = _clip(0.5 * (s + d) * m_d, lo_d, m_d)
            fold = m_pd <= fold_rtol * hi_all
            _place(
                X, f, im, P0, P1, P2, e0, e1, e2, m_pd, l_p, l_d,
                params[f, o + ns], params[f, o + ns + 1], params[f, o + ns + 2], fold,
            )
    return X, bad

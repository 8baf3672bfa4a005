"""The compiled chain decoder: one chain's markers for the frames of one row.

:func:`chain_row` is the one compiled implementation of
:meth:`motionreg.stretchpivot.Chain.decode_full` (the numpy reference); the
whole-body program calls it per row, and :func:`decode_chain` runs it over
flat frames for ``Chain.decode_full(..., backend="numba")``.

Layout: nodes outside, frames inside, on structure-of-arrays scratch
``(n_markers, 3, n_t)``, so that the regular case of every node vectorises
(AVX). The quotients of length-only quantities are reciprocals computed once
per row (FMA contraction allowed), so results equal the reference's to rounding
rather than bit for bit. Frames that need a special case (folded sub-chain,
zero distance, zero or axis-parallel normal) are flagged and redone by
:func:`place_values`, the reference arithmetic for one frame.

Node table columns and kinds: :mod:`motionreg.codes`.
"""

from __future__ import annotations

import numba
import numpy as np
from numpy.typing import NDArray

from ..codes import (
    KIND_PIVOT,
    KIND_STRETCH,
    NODE_DISTAL,
    NODE_KIND,
    NODE_MEDIAL,
    NODE_N_STRETCH,
    NODE_OFFSET,
    NODE_PROXIMAL,
    NODE_VAR_DISTAL,
)
from .scalar import clip, mn, mx

__all__ = ["N_GEO", "chain_row", "decode_chain", "place_values"]

#: Normals shorter than this count as zero: their squared norm would underflow (as
#: ``motionreg.stretchpivot.NORMAL_MIN``).
_NORMAL_MIN = 1e-150
# columns of the per-row geometry table of a node
_LO_P, _M_P, _LO_D, _M_D, _LO_ALL, _HI_ALL = 0, 1, 2, 3, 4, 5
# length-only quotients of a stretch pivot polygon: c, lam_p, lam_d
_C, _LAM_P, _LAM_D = 6, 7, 8
#: Columns of the geometry scratch (one row per node).
N_GEO = 9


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
    ep = mx(e, 0.0)
    en = mn(e, 0.0)
    # the branch picks operands, then one division each (as numpy's where, bit for bit)
    pos = e >= 0
    b4 = (g + 2.0 * ep * lp if pos else g + 2.0 * en) / (1.0 + ep if pos else 1.0 + en)
    b5 = (g - 2.0 * ep if pos else g - 2.0 * en * ld) / (1.0 - ep if pos else 1.0 - en)
    b6 = g / (1.0 + ep if pos else 1.0 - en)
    lower = lp + ld
    lower = mx(lower, (2.0 * ld - g) / (1.0 + c))
    lower = mx(lower, (2.0 * lp - g) / (1.0 - c))
    lower = mx(lower, b4)
    lower = mx(lower, b5)
    lower = mx(lower, b6)
    lower = mx(lower, 0.0)
    upper = 2.0
    upper = mn(upper, (2.0 + g) / (1.0 - c))
    upper = mn(upper, (2.0 + g) / (1.0 + c))
    return _ordered(lower, upper)


@numba.njit(cache=True, nogil=True, error_model="numpy", inline="always")
def _d_range(c: float, g: float, lp: float, ld: float, s: float) -> tuple[float, float]:
    """``stretchpivot._d_range`` for one frame."""
    cs = c * s
    lo0 = mx(mx(s - 2.0, 2.0 * ld - s), cs - g)
    hi0 = mn(mn(s - 2.0 * lp, 2.0 - s), cs + g)
    lo0, hi0 = _ordered(lo0, hi0)
    eps = -c
    rhs = g - s
    b5 = rhs / (eps if eps != 0 else 1.0)
    lo = mn(mx(lo0, b5), hi0) if eps > 0 else lo0
    hi = mx(mn(hi0, b5), lo0) if eps < 0 else hi0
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
    nc = mx(np.sqrt(c0 * c0 + c1 * c1 + c2 * c2), 1e-300)
    return c0 / nc, c1 / nc, c2 / nc


@numba.njit(cache=True, nogil=True, error_model="numpy", inline="always")
def place_values(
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
    a = clip(a if ok else 0.0, -l_p, l_p)
    f1 = mx(l_p + l_d - m_pd, 0.0)
    f2 = mx(m_pd + l_d - l_p, 0.0)
    f3 = mx(m_pd + l_p - l_d, 0.0)
    h = mn(np.sqrt(f1 * f2 * f3 * (l_p + l_d + m_pd)) * inv2m, l_p)
    h = h if ok else np.sqrt(mx(l_p * l_p - a * a, 0.0))
    r = np.sqrt(a * a + h * h)
    rs = l_p / mx(r, 1e-300)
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
        Dc = clip(m_pd, lo_all, hi_all)
        rlo = mx(slo, abs(Dc - c))
        rhi = mn(shi, Dc + c)
        rlo, rhi = _ordered(rlo, rhi)
        span = rlo + clip(q0, 0.0, 1.0) * (rhi - rlo)
        return (c, span) if vd else (span, c)
    mpd_c = clip(m_pd, lo_all, hi_all)
    g = 2.0 * mpd_c / (m_p + m_d)
    s_lo, s_hi = _s_range(cc, g, lam_p, lam_d)
    s = s_lo + clip(q0, 0.0, 1.0) * (s_hi - s_lo)
    d_lo, d_hi = _d_range(cc, g, lam_p, lam_d, s)
    d = d_lo + clip(q1, 0.0, 1.0) * (d_hi - d_lo)
    return clip(0.5 * (s - d) * m_p, lo_p, m_p), clip(0.5 * (s + d) * m_d, lo_d, m_d)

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
    """The regular case of :func:`place_values`; False if frame ``j`` needs the full
    treatment (zero or axis-parallel normal).

    ``m_pd`` is finite and positive here (other frames are redone), so plain
    ``max``/``min`` do. As in the reference, ``a`` and ``h`` are scaled by
    ``l_p / hypot(a, h)`` so that ``|PM| = l_p`` to rounding: without it, when
    ``m_pd`` is much shorter than ``l_p`` the rounding of ``a``, divided by
    ``2 m_pd``, leaves ``a**2 + h**2`` visibly off ``l_p**2`` (found by the
    searched tests of tests/kernels/test_chain.py: links 1e-6 m too long near a
    fold), and a fully stretched node after it magnifies that through a root.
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
    r = np.sqrt(a * a + h2)
    rs = l_p / (r if r > 1e-300 else 1e-300)
    a = a * rs
    ch = np.sqrt(h2 / npn2) * rs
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
    rounding. Frames that need a special case are redone by :func:`place_values`.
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
            span = rlo + clip(q0[j], 0.0, 1.0) * (rhi - rlo)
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
        ep = mx(ee, 0.0)
        en = mn(ee, 0.0)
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
            s = s_lo + clip(q0[j], 0.0, 1.0) * (s_hi - s_lo)
            cs = cc * s
            dlo0 = _fmx(_fmx(s - 2.0, 2.0 * lam_d - s), cs - g)
            dhi0 = _fmn(_fmn(s - 2.0 * lam_p, 2.0 - s), cs + g)
            d_gt = dlo0 > dhi0
            dmid = 0.5 * (dlo0 + dhi0)
            dlo0, dhi0 = (dmid if d_gt else dlo0), (dmid if d_gt else dhi0)
            b5 = (g - s) * r_e
            d_lo = _fmn(_fmx(dlo0, b5), dhi0) if ee > 0 else dlo0
            d_hi = _fmx(_fmn(dhi0, b5), dlo0) if ee < 0 else dhi0
            d = d_lo + clip(q1[j], 0.0, 1.0) * (d_hi - d_lo)
            l_p = clip(0.5 * (s - d) * m_p, lo_p, m_p)
            l_d = clip(0.5 * (s + d) * m_d, lo_d, m_d)
            good = _place_fast(xp, e0, e1, e2, m_pd, inv2m, l_p, l_d, nx[j], ny[j], nz[j], xm, j)
            bad = (m_pd <= fold_at) or not ok or not good
            slow[j] = bad
            n_slow += 1 if bad else 0
    for j in range(n if n_slow > 0 else 0):
        if slow[j]:
            # the reference arithmetic of _node_setup and place_values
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
            xm[0, j], xm[1, j], xm[2, j] = place_values(
                P0, P1, P2, e0, e1, e2, m_pd, l_p, l_d, nx[j], ny[j], nz[j], fold
            )


@numba.njit(cache=True, nogil=True, error_model="numpy", inline="always")
def _reach1(a: NDArray[np.float64], i: int, j: int) -> tuple[float, float]:
    """:func:`reach` in one pass (a sequential sum: the same below 8 links)."""
    hi = 0.0
    mxa = a[i]
    for k in range(i, j):
        hi += a[k]
        mxa = mx(mxa, a[k])
    return mx(0.0, 2.0 * mxa - hi), hi


@numba.njit(cache=True, nogil=True, error_model="numpy", fastmath={"contract"})
def chain_row(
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
    clamped: NDArray[np.bool_],
) -> int:
    """Decode one chain for the frames of one row on ``xs`` (n_markers, 3, n_t), in place.

    ``cm``: body marker of each chain marker; ``cp``: curve slot of each parameter
    (stretch slots already hold the logistic); ``zero``: a slot of zeros. The distal of
    an out-of-reach frame is moved onto the reachable range along the axis, and
    flagged in ``clamped`` (n_t,). ``geo`` (n_nodes, N_GEO), ``xm`` (3, n_t) and
    ``slow`` (n_t,) are scratch. Returns the number of out-of-reach frames.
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
        clamped[f] = b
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
            t = clip(m_pd, lo, hi)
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


#: Frames decoded together by :func:`decode_chain` (its scratch stays in the L1/L2 cache).
_BLOCK = 64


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
    """``Chain.decode_full`` over flat frames (``on_unreachable="clamp"``) by :func:`chain_row`.

    Parameters
    ----------
    params : ndarray, shape (N, n_params)
        Stretch values (already in ``[0, 1]`` space) and normals, per frame.
    proximal, distal : ndarray, shape (N, 3)
        End marker positions (m).
    lengths : ndarray, shape (R, n_links)
        Distinct link length rows (m); frame ``f`` uses ``lengths[row[f]]``.
    row : ndarray of int64, shape (N,)
        Row of ``lengths`` for each frame (runs of equal rows are decoded together).
    nodes : ndarray of int64, shape (n_nodes, N_NODE)
        The chain's node table (:mod:`motionreg.codes`).
    n_markers : int
    reach_rtol, fold_rtol : float
        ``REACH_RTOL`` and ``FOLD_RTOL`` of :mod:`motionreg.stretchpivot`.

    Returns
    -------
    positions : ndarray, shape (N, n_markers, 3)
        Decoded markers (m); the distal of an unreachable frame is moved onto
        the reachable range along the axis.
    bad : ndarray of bool, shape (N,)
        Frames whose distal was out of reach (or not finite).
    """
    n = params.shape[0]
    n_par = params.shape[1]
    last = n_markers - 1
    X = np.empty((n, n_markers, 3))
    bad = np.zeros(n, dtype=np.bool_)
    cm = np.arange(n_markers)
    cp = np.arange(n_par)
    geo = np.empty((max(1, nodes.shape[0]), N_GEO))
    f0 = 0
    while f0 < n:
        r = row[f0]
        f1 = f0 + 1
        while f1 < n and f1 - f0 < _BLOCK and row[f1] == r:
            f1 += 1
        nb = f1 - f0
        xs = np.empty((n_markers, 3, nb))
        cur = np.zeros((n_par + 1, nb))  # the last slot stays zero
        for j in range(nb):
            for c in range(3):
                xs[0, c, j] = proximal[f0 + j, c]
                xs[last, c, j] = distal[f0 + j, c]
            for k in range(n_par):
                cur[k, j] = params[f0 + j, k]
        xm = np.empty((3, nb))
        slow = np.empty(nb, dtype=np.bool_)
        cl = np.empty(nb, dtype=np.bool_)
        chain_row(xs, cur, nodes, cm, cp, lengths[r], n_par, reach_rtol, fold_rtol, geo, xm,
                  slow, cl)
        for j in range(nb):
            bad[f0 + j] = cl[j]
            for m in range(n_markers):
                for c in range(3):
                    X[f0 + j, m, c] = xs[m, c, j]
        f0 = f1
    return X, bad

"""The compiled hand-path decoder: one path from its curves ``v, r, cos, sin``.

:func:`path_row` is the one compiled implementation of
:func:`motionreg.trajectory.decode` (the numpy reference); the whole-body
program calls it per trajectory step, and :func:`decode_paths` runs it over
many paths for ``trajectory.decode(..., backend="numba")``. The direction
``(cos phi, sin phi)`` is the curves' pair normalised (not ``arctan2`` then
``cos``/``sin``), equal to the reference's to rounding.
"""

from __future__ import annotations

import numba
import numpy as np
from numpy.typing import NDArray

from .scalar import clip, mx, pairwise_sum

__all__ = ["abs_trapezoid_sum", "decode_paths", "path_frame", "path_row"]


@numba.njit(cache=True, nogil=True, error_model="numpy", inline="always")
def path_frame(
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
    cu = clip(e0 * u00 + e1 * u01 + e2 * u02, -1.0, 1.0)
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
    x = clip((theta - blend_lo) / (blend_hi - blend_lo), 0.0, 1.0)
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
        np_ = mx(np.sqrt(p0 * p0 + p1 * p1 + p2 * p2), 1e-300)
        a10, a11, a12 = p0 / np_, p1 / np_, p2 / np_
    a20 = e1 * a12 - e2 * a11
    a21 = e2 * a10 - e0 * a12
    a22 = e0 * a11 - e1 * a10
    return L, e0, e1, e2, a10, a11, a12, a20, a21, a22

@numba.njit(cache=True, nogil=True, error_model="numpy")
def abs_trapezoid_sum(v: NDArray[np.float64], tau: NDArray[np.float64]) -> float:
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
        return float(pairwise_sum(a, i0, n))
    res = 0.0
    for i in range(n):
        res += a[i0 + i]
    return res


@numba.njit(cache=True, nogil=True, error_model="numpy")
def _pw1(a: NDArray[np.float64], i0: int, n: int) -> float:
    if n <= 128:
        return float(pairwise_sum(a, i0, n))
    n2 = n // 2
    n2 -= n2 % 8
    return float(_pw0(a, i0, n2) + _pw0(a, i0 + n2, n - n2))


@numba.njit(cache=True, nogil=True, error_model="numpy")
def _pw2(a: NDArray[np.float64], i0: int, n: int) -> float:
    if n <= 128:
        return float(pairwise_sum(a, i0, n))
    n2 = n // 2
    n2 -= n2 % 8
    return float(_pw1(a, i0, n2) + _pw1(a, i0 + n2, n - n2))


@numba.njit(cache=True, nogil=True, error_model="numpy")
def _pw3(a: NDArray[np.float64], i0: int, n: int) -> float:
    if n <= 128:
        return float(pairwise_sum(a, i0, n))
    n2 = n // 2
    n2 -= n2 % 8
    return float(_pw2(a, i0, n2) + _pw2(a, i0 + n2, n - n2))


@numba.njit(cache=True, nogil=True, error_model="numpy")
def _pw4(a: NDArray[np.float64], i0: int, n: int) -> float:
    if n <= 128:
        return float(pairwise_sum(a, i0, n))
    n2 = n // 2
    n2 -= n2 % 8
    return float(_pw3(a, i0, n2) + _pw3(a, i0 + n2, n - n2))


@numba.njit(cache=True, nogil=True, error_model="numpy")
def _pw5(a: NDArray[np.float64], i0: int, n: int) -> float:
    if n <= 128:
        return float(pairwise_sum(a, i0, n))
    n2 = n // 2
    n2 -= n2 % 8
    return float(_pw4(a, i0, n2) + _pw4(a, i0 + n2, n - n2))


@numba.njit(cache=True, nogil=True, error_model="numpy")
def _pw6(a: NDArray[np.float64], i0: int, n: int) -> float:
    if n <= 128:
        return float(pairwise_sum(a, i0, n))
    n2 = n // 2
    n2 -= n2 % 8
    return float(_pw5(a, i0, n2) + _pw5(a, i0 + n2, n - n2))


@numba.njit(cache=True, nogil=True, error_model="numpy")
def _pw7(a: NDArray[np.float64], i0: int, n: int) -> float:
    if n <= 128:
        return float(pairwise_sum(a, i0, n))
    n2 = n // 2
    n2 -= n2 % 8
    return float(_pw6(a, i0, n2) + _pw6(a, i0 + n2, n - n2))


@numba.njit(cache=True, nogil=True, error_model="numpy")
def _pw8(a: NDArray[np.float64], i0: int, n: int) -> float:
    if n <= 128:
        return float(pairwise_sum(a, i0, n))
    n2 = n // 2
    n2 -= n2 % 8
    return float(_pw7(a, i0, n2) + _pw7(a, i0 + n2, n - n2))


_pairwise_long = _pw8


@numba.njit(cache=True, nogil=True, error_model="numpy")
def path_row(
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
    L, e0, e1, e2, a10, a11, a12, a20, a21, a22 = path_frame(
        S0, S1, S2, E0, E1, E2, u00, u01, u02, f00, f01, f02, blend_lo, blend_hi, min_reach
    )
    # progress: cumulative trapezoid of v (in R[2]), normalised to end at 1
    v = cur[cv]
    acc = 0.0
    R[2, 0] = 0.0
    for i in range(n - 1):
        acc += 0.5 * (v[i + 1] + v[i]) * (tau[i + 1] - tau[i])
        R[2, i + 1] = acc
    absint = abs_trapezoid_sum(v, tau)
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
    """``trajectory.decode`` over flat paths, by :func:`path_row`.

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
        ``trajectory.VERTICAL_BLEND_DEG``.
    min_reach : float
        ``trajectory.MIN_REACH`` (m).

    Returns
    -------
    path : ndarray, shape (N, n_t, 3)
    """
    n_paths = curves.shape[0]
    n = curves.shape[2]
    H = np.empty((n_paths, n, 3))
    out = np.empty((3, n))
    R = np.empty((3, n))
    for q in range(n_paths):
        path_row(curves[q], 0, 1, 2, 3, start[q, 0], start[q, 1], start[q, 2], end[q, 0],
                 end[q, 1], end[q, 2], tau, u0, f0, blend_lo, blend_hi, min_reach, out, R)
        for i in range(n):
            H[q, i, 0] = out[0, i]
            H[q, i, 1] = out[1, i]
            H[q, i, 2] = out[2, i]
    return H

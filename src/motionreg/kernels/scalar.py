"""Scalar helpers of the compiled kernels with numpy's semantics (NaN-propagating
``maximum``/``minimum``/``clip``, numpy's pairwise summation, the reach range).
"""

from __future__ import annotations

import numba
import numpy as np
from numpy.typing import NDArray

__all__ = ["clip", "mn", "mx", "pairwise_sum", "reach"]

# ----------------------------------------------------------------- numpy semantics


@numba.njit(cache=True, nogil=True, error_model="numpy", inline="always")
def mx(a: float, b: float) -> float:
    """``np.maximum`` of two floats (NaN propagates, ties keep ``a``)."""
    return a if (a >= b or a != a) else b


@numba.njit(cache=True, nogil=True, error_model="numpy", inline="always")
def mn(a: float, b: float) -> float:
    """``np.minimum`` of two floats."""
    return a if (a <= b or a != a) else b


@numba.njit(cache=True, nogil=True, error_model="numpy", inline="always")
def clip(x: float, lo: float, hi: float) -> float:
    """``np.clip`` of a float: ``MIN(MAX(x, lo), hi)`` with NaN propagation."""
    if x != x:
        t = x
    else:
        t = x if x > lo else lo
    if t != t:
        return t
    return t if t < hi else hi


@numba.njit(cache=True, nogil=True, error_model="numpy")
def pairwise_sum(a: NDArray[np.float64], i0: int, n: int) -> float:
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
def reach(a: NDArray[np.float64], i: int, j: int) -> tuple[float, float]:
    """``reach_range(a[i:j])``: ``(max(0, 2 max a - sum a), sum a)``."""
    hi = pairwise_sum(a, i, j - i)
    mxa = a[i]
    for k in range(i + 1, j):
        mxa = mx(mxa, a[k])
    return mx(0.0, 2.0 * mxa - hi), hi


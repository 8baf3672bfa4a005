"""Compiled (numba) kernels of the analysis layer; the numpy code in
:mod:`motionreg.analysis.angles` and :mod:`motionreg.analysis.backload` is the
reference they are tested against (tests/analysis)."""

from __future__ import annotations

import math
from typing import Any

import numba as nb
import numpy as np

__all__ = ["angles_kernel", "backload_kernel"]

_DEG = 180.0 / math.pi


# atan(t) / t as a polynomial in t^2 on [0, 1] (least squares on Chebyshev nodes;
# |error| < 1.2e-12 rad, 6.4e-11 degrees): branch-free, so loops over frames vectorise.
_ATAN_C = (0.999999999998446, -0.3333333327068405, 0.19999995789115416, -0.1428560207168948,
           0.1110953709316069, -0.09077527386566922, 0.07617388290179522,
           -0.06375160922803866, 0.05063511696506763, -0.03551191401300624,
           0.02016179461023416, -0.008374935852888156, 0.0022087558492737136,
           -0.0002736293679149529)
_HALF_PI = 0.5 * math.pi

_FM = {"contract", "arcp"}  # no "nnan": gaps (NaN) must stay NaN


@nb.njit(cache=True, fastmath=_FM, nogil=True, inline="always")
def _atan2d(y: float, x: float) -> float:
    """atan2(y, x) in degrees, branch-free (polynomial); NaN in, NaN out."""
    ax = abs(x)
    ay = abs(y)
    big = ay > ax
    mx = ay if big else ax
    mn = ax if big else ay
    t = mn / (mx if mx > 0.0 else 1.0)
    s = t * t
    c = _ATAN_C
    p = c[13]
    p = p * s + c[12]
    p = p * s + c[11]
    p = p * s + c[10]
    p = p * s + c[9]
    p = p * s + c[8]
    p = p * s + c[7]
    p = p * s + c[6]
    p = p * s + c[5]
    p = p * s + c[4]
    p = p * s + c[3]
    p = p * s + c[2]
    p = p * s + c[1]
    p = p * s + c[0]
    r = p * t
    r = _HALF_PI - r if big else r
    r = math.pi - r if x < 0.0 else r
    r = -r if y < 0.0 else r
    r = r if (x == x and y == y) else math.nan
    return r * _DEG


_BLOCK = 256


@nb.njit(cache=True, fastmath=_FM, nogil=True, inline="always")
def _signed(vx: float, vy: float, vz: float, rx: float, ry: float, rz: float,
            nx: float, ny: float, nz: float) -> float:
    """Signed angle (deg) from r to v about n, of their projections normal to n."""
    nn = 1.0 / math.sqrt(nx * nx + ny * ny + nz * nz)
    nx *= nn
    ny *= nn
    nz *= nn
    cx = ry * vz - rz * vy
    cy = rz * vx - rx * vz
    cz = rx * vy - ry * vx
    y = nx * cx + ny * cy + nz * cz
    x = (rx * vx + ry * vy + rz * vz) - (rx * nx + ry * ny + rz * nz) * (
        vx * nx + vy * ny + vz * nz)
    return _atan2d(y, x)


@nb.njit(cache=True, fastmath=_FM, nogil=True)
def _op_between(m: int, a0x: Any, a0y: Any, a0z: Any, a1x: Any, a1y: Any, a1z: Any,
                b0x: Any, b0y: Any, b0z: Any, b1x: Any, b1y: Any, b1z: Any, off: float,
                sg: float, res: Any) -> None:  # pragma: no cover
    for j in range(m):
        vx = a1x[j] - a0x[j]
        vy = a1y[j] - a0y[j]
        vz = a1z[j] - a0z[j]
        wx = b1x[j] - b0x[j]
        wy = b1y[j] - b0y[j]
        wz = b1z[j] - b0z[j]
        cx = vy * wz - vz * wy
        cy = vz * wx - vx * wz
        cz = vx * wy - vy * wx
        res[j] = off + sg * _atan2d(math.sqrt(cx * cx + cy * cy + cz * cz),
                                    vx * wx + vy * wy + vz * wz)


@nb.njit(cache=True, fastmath=_FM, nogil=True)
def _op_signed(m: int, a0x: Any, a0y: Any, a0z: Any, a1x: Any, a1y: Any, a1z: Any,
               b0x: Any, b0y: Any, b0z: Any, b1x: Any, b1y: Any, b1z: Any,
               c0x: Any, c0y: Any, c0z: Any, c1x: Any, c1y: Any, c1z: Any,
               res: Any) -> None:  # pragma: no cover
    for j in range(m):
        res[j] = _signed(a1x[j] - a0x[j], a1y[j] - a0y[j], a1z[j] - a0z[j],
                         b1x[j] - b0x[j], b1y[j] - b0y[j], b1z[j] - b0z[j],
                         c1x[j] - c0x[j], c1y[j] - c0y[j], c1z[j] - c0z[j])


@nb.njit(cache=True, fastmath=_FM, nogil=True)
def _op_signed_up(m: int, a0x: Any, a0y: Any, a0z: Any, a1x: Any, a1y: Any, a1z: Any,
                  b0x: Any, b0y: Any, b0z: Any, b1x: Any, b1y: Any, b1z: Any,
                  ux: float, uy: float, uz: float, res: Any) -> None:  # pragma: no cover
    for j in range(m):
        res[j] = _signed(a1x[j] - a0x[j], a1y[j] - a0y[j], a1z[j] - a0z[j], ux, uy, uz,
                         b1x[j] - b0x[j], b1y[j] - b0y[j], b1z[j] - b0z[j])


@nb.njit(cache=True, fastmath=_FM, nogil=True)
def _op_from_down(m: int, a0x: Any, a0y: Any, a0z: Any, a1x: Any, a1y: Any, a1z: Any,
                  ux: float, uy: float, uz: float, res: Any) -> None:  # pragma: no cover
    for j in range(m):
        vx = a1x[j] - a0x[j]
        vy = a1y[j] - a0y[j]
        vz = a1z[j] - a0z[j]
        cx = vy * uz - vz * uy
        cy = vz * ux - vx * uz
        cz = vx * uy - vy * ux
        res[j] = _atan2d(math.sqrt(cx * cx + cy * cy + cz * cz), -(vx * ux + vy * uy + vz * uz))


@nb.njit(cache=True, fastmath=_FM, nogil=True)
def _op_out_of_plane(m: int, a0x: Any, a0y: Any, a0z: Any, a1x: Any, a1y: Any, a1z: Any,
                     b0x: Any, b0y: Any, b0z: Any, b1x: Any, b1y: Any, b1z: Any,
                     ux: float, uy: float, uz: float, res: Any) -> None:  # pragma: no cover
    for j in range(m):
        vx = a1x[j] - a0x[j]
        vy = a1y[j] - a0y[j]
        vz = a1z[j] - a0z[j]
        wx = b1x[j] - b0x[j]
        wy = b1y[j] - b0y[j]
        wz = b1z[j] - b0z[j]
        d = wx * ux + wy * uy + wz * uz
        wx -= d * ux
        wy -= d * uy
        wz -= d * uz
        sn = (vx * wx + vy * wy + vz * wz) / math.sqrt(
            (wx * wx + wy * wy + wz * wz) * (vx * vx + vy * vy + vz * vz))
        sn = 1.0 if sn > 1.0 else sn
        sn = -1.0 if sn < -1.0 else sn
        cs = 1.0 - sn * sn
        res[j] = _atan2d(sn, math.sqrt(cs if cs > 0.0 else 0.0))


@nb.njit(cache=True, fastmath=_FM, nogil=True)
def angles_kernel(pos: Any, prog: Any, up: Any, out: Any) -> None:  # pragma: no cover
    """Angles of every frame: ``pos`` (n, markers, 3), ``prog`` (k, 7), ``out`` (n, k).

    Frames are processed in blocks of 256, transposed to flat (marker, xyz, frame)
    scratch so that each angle's loop over frames is contiguous and vectorises
    (one small function per primitive).
    """
    n = pos.shape[0]
    nm = pos.shape[1]
    k = prog.shape[0]
    ux, uy, uz = up[0], up[1], up[2]
    B = _BLOCK
    S = np.empty(nm * 3 * B)
    O = np.empty(k * B)
    for b0 in range(0, n, B):
        m = min(B, n - b0)
        for j in range(m):
            for q in range(nm):
                S[(3 * q) * B + j] = pos[b0 + j, q, 0]
                S[(3 * q + 1) * B + j] = pos[b0 + j, q, 1]
                S[(3 * q + 2) * B + j] = pos[b0 + j, q, 2]
        for a in range(k):
            op = prog[a, 0]
            res = O[a * B:(a + 1) * B]
            p0 = 3 * B * prog[a, 1]
            p1 = 3 * B * prog[a, 2]
            a0x, a0y, a0z = S[p0:p0 + B], S[p0 + B:p0 + 2 * B], S[p0 + 2 * B:p0 + 3 * B]
            a1x, a1y, a1z = S[p1:p1 + B], S[p1 + B:p1 + 2 * B], S[p1 + 2 * B:p1 + 3 * B]
            if op == 2:
                _op_from_down(m, a0x, a0y, a0z, a1x, a1y, a1z, ux, uy, uz, res)
                continue
            p2 = 3 * B * prog[a, 3]
            p3 = 3 * B * prog[a, 4]
            b0x, b0y, b0z = S[p2:p2 + B], S[p2 + B:p2 + 2 * B], S[p2 + 2 * B:p2 + 3 * B]
            b1x, b1y, b1z = S[p3:p3 + B], S[p3 + B:p3 + 2 * B], S[p3 + 2 * B:p3 + 3 * B]
            if op == 0:
                _op_between(m, a0x, a0y, a0z, a1x, a1y, a1z, b0x, b0y, b0z, b1x, b1y, b1z,
                            0.0, 1.0, res)
            elif op == 1:
                _op_between(m, a0x, a0y, a0z, a1x, a1y, a1z, b0x, b0y, b0z, b1x, b1y, b1z,
                            90.0, -1.0, res)
            elif op == 4:
                _op_signed_up(m, a0x, a0y, a0z, a1x, a1y, a1z, b0x, b0y, b0z, b1x, b1y, b1z,
                              ux, uy, uz, res)
            elif op == 5:
                _op_out_of_plane(m, a0x, a0y, a0z, a1x, a1y, a1z, b0x, b0y, b0z, b1x, b1y,
                                 b1z, ux, uy, uz, res)
            else:
                p4 = 3 * B * prog[a, 5]
                p5 = 3 * B * prog[a, 6]
                _op_signed(m, a0x, a0y, a0z, a1x, a1y, a1z, b0x, b0y, b0z, b1x, b1y, b1z,
                           S[p4:p4 + B], S[p4 + B:p4 + 2 * B], S[p4 + 2 * B:p4 + 3 * B],
                           S[p5:p5 + B], S[p5 + B:p5 + 2 * B], S[p5 + 2 * B:p5 + 3 * B], res)
        for j in range(m):
            for a in range(k):
                out[b0 + j, a] = O[a * B + j]


@nb.njit(cache=True, nogil=True)
def backload_kernel(pos: Any, seg: Any, masses: Any, body: Any, load: Any, pts: Any,
                    up: Any, g: float, arm: float, out: Any) -> None:  # pragma: no cover
    """Static L5/S1 load per frame (see :func:`motionreg.analysis.backload.back_load`).

    ``seg`` (s, 2): proximal and distal index; ``masses`` (s, 2): mass fraction of
    body mass, centre-of-mass fraction; ``body`` (n,): body mass kg per frame.
    ``pts``: L5S1, C7T1, LHIP, RHIP, grip a, grip b (grip b may equal a).
    ``load`` (n,): hand load kg per frame. ``out`` (n, 7): moment x, y, z (N m),
    sagittal moment, compression, shear (N), trunk inclination (deg).
    """
    n = pos.shape[0]
    s = seg.shape[0]
    ux, uy, uz = up[0], up[1], up[2]
    l5, c7, lh, rh, ga, gb = pts[0], pts[1], pts[2], pts[3], pts[4], pts[5]
    for i in range(n):
        p = pos[i]
        ox, oy, oz = p[l5, 0], p[l5, 1], p[l5, 2]
        mx = 0.0
        my = 0.0
        mz = 0.0
        w = 0.0
        bm = body[i]
        for j in range(s):
            a = seg[j, 0]
            b = seg[j, 1]
            f = masses[j, 1]
            m = masses[j, 0] * bm
            cx = p[a, 0] + f * (p[b, 0] - p[a, 0]) - ox
            cy = p[a, 1] + f * (p[b, 1] - p[a, 1]) - oy
            cz = p[a, 2] + f * (p[b, 2] - p[a, 2]) - oz
            fw = -m * g
            # r x (fw * up)
            mx += fw * (cy * uz - cz * uy)
            my += fw * (cz * ux - cx * uz)
            mz += fw * (cx * uy - cy * ux)
            w += m * g
        lm = load[i]
        if lm != 0.0:
            cx = 0.5 * (p[ga, 0] + p[gb, 0]) - ox
            cy = 0.5 * (p[ga, 1] + p[gb, 1]) - oy
            cz = 0.5 * (p[ga, 2] + p[gb, 2]) - oz
            fw = -lm * g
            mx += fw * (cy * uz - cz * uy)
            my += fw * (cz * ux - cx * uz)
            mz += fw * (cx * uy - cy * ux)
            w += lm * g
        # sagittal moment: about the pelvis left axis (RHIP -> LHIP) made normal to up
        lx = p[lh, 0] - p[rh, 0]
        ly = p[lh, 1] - p[rh, 1]
        lz = p[lh, 2] - p[rh, 2]
        d = lx * ux + ly * uy + lz * uz
        lx -= d * ux
        ly -= d * uy
        lz -= d * uz
        nl = math.sqrt(lx * lx + ly * ly + lz * lz)
        lx /= nl
        ly /= nl
        lz /= nl
        # the loads' moment about the left axis: positive when it bends the trunk
        # forward (weight in front of L5/S1), which the extensors must balance
        sag = mx * lx + my * ly + mz * lz
        tx = p[c7, 0] - ox
        ty = p[c7, 1] - oy
        tz = p[c7, 2] - oz
        nt = math.sqrt(tx * tx + ty * ty + tz * tz)
        cosb = (tx * ux + ty * uy + tz * uz) / nt
        if cosb > 1.0:
            cosb = 1.0
        elif cosb < -1.0:
            cosb = -1.0
        sinb = math.sqrt(1.0 - cosb * cosb)
        muscle = sag / arm if sag > 0.0 else 0.0
        out[i, 0] = mx
        out[i, 1] = my
        out[i, 2] = mz
        out[i, 3] = sag
        out[i, 4] = muscle + w * cosb
        out[i, 5] = w * sinb
        out[i, 6] = math.acos(cosb) * _DEG


def _warm() -> None:  # pragma: no cover - used by benchmarks only
    pos = np.zeros((1, 2, 3))
    angles_kernel(pos, np.zeros((1, 7), dtype=np.int64), np.array([0.0, 0.0, 1.0]),
                  np.zeros((1, 1)))

"""Compiled (numba) kernels of the analysis layer: joint angles and static back load.

The numpy code in :mod:`motionreg.analysis.angles` and
:mod:`motionreg.analysis.backload` is the reference they are tested against
(tests/analysis); they are loaded and chosen like the decoders
(:func:`motionreg.kernels.load`, :func:`motionreg.backend.resolve`).
"""

from __future__ import annotations

import math
from typing import Any

import numba as nb
import numpy as np

__all__ = ["analysis_kernel", "angles_kernel", "backload_kernel"]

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


@nb.njit(cache=True, fastmath=_FM, nogil=True, inline="always", error_model="numpy")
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
# row stride of the scratch arrays: rows _BLOCK doubles (2 KiB) apart would all fall in
# the same few L1 sets (4 KiB aliasing), so the transposition would thrash; 8 more
# doubles of padding spread them
_LD = _BLOCK + 8


@nb.njit(cache=True, fastmath=_FM, nogil=True, inline="always", error_model="numpy")
def _signed(vx: float, vy: float, vz: float, rx: float, ry: float, rz: float,
            nx: float, ny: float, nz: float) -> float:
    """Signed angle (deg) from r to v about n, of their projections normal to n.

    With the unit axis ``e = n / |n|``: ``atan2(e . (r x v), r . v - (r . e)(v . e))``;
    both arguments are multiplied by ``|n|^2`` (atan2 is unchanged by a positive
    scale), which saves a division. A zero axis gives NaN, as in the reference.
    """
    q = nx * nx + ny * ny + nz * nz
    cx = ry * vz - rz * vy
    cy = rz * vx - rx * vz
    cz = rx * vy - ry * vx
    y = math.sqrt(q) * (nx * cx + ny * cy + nz * cz)
    x = q * (rx * vx + ry * vy + rz * vz) - (rx * nx + ry * ny + rz * nz) * (
        vx * nx + vy * ny + vz * nz)
    y = y if q > 0.0 else math.nan
    return _atan2d(y, x)


@nb.njit(cache=True, fastmath=_FM, nogil=True, error_model="numpy")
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


@nb.njit(cache=True, fastmath=_FM, nogil=True, error_model="numpy")
def _op_signed(m: int, a0x: Any, a0y: Any, a0z: Any, a1x: Any, a1y: Any, a1z: Any,
               b0x: Any, b0y: Any, b0z: Any, b1x: Any, b1y: Any, b1z: Any,
               c0x: Any, c0y: Any, c0z: Any, c1x: Any, c1y: Any, c1z: Any,
               res: Any) -> None:  # pragma: no cover
    for j in range(m):
        res[j] = _signed(a1x[j] - a0x[j], a1y[j] - a0y[j], a1z[j] - a0z[j],
                         b1x[j] - b0x[j], b1y[j] - b0y[j], b1z[j] - b0z[j],
                         c1x[j] - c0x[j], c1y[j] - c0y[j], c1z[j] - c0z[j])


@nb.njit(cache=True, fastmath=_FM, nogil=True, error_model="numpy")
def _op_signed_up(m: int, a0x: Any, a0y: Any, a0z: Any, a1x: Any, a1y: Any, a1z: Any,
                  b0x: Any, b0y: Any, b0z: Any, b1x: Any, b1y: Any, b1z: Any,
                  ux: float, uy: float, uz: float, res: Any) -> None:  # pragma: no cover
    for j in range(m):
        res[j] = _signed(a1x[j] - a0x[j], a1y[j] - a0y[j], a1z[j] - a0z[j], ux, uy, uz,
                         b1x[j] - b0x[j], b1y[j] - b0y[j], b1z[j] - b0z[j])


@nb.njit(cache=True, fastmath=_FM, nogil=True, error_model="numpy")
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


@nb.njit(cache=True, fastmath=_FM, nogil=True, error_model="numpy")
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


@nb.njit(cache=True, fastmath=_FM, nogil=True, error_model="numpy")
def _transpose(pos: Any, b0: int, m: int, S: Any) -> None:  # pragma: no cover
    L = _LD
    for j in range(m):
        for q in range(pos.shape[1]):
            S[(3 * q) * L + j] = pos[b0 + j, q, 0]
            S[(3 * q + 1) * L + j] = pos[b0 + j, q, 1]
            S[(3 * q + 2) * L + j] = pos[b0 + j, q, 2]


@nb.njit(cache=True, fastmath=_FM, nogil=True, error_model="numpy")
def _angles_block(S: Any, m: int, prog: Any, ux: float, uy: float, uz: float,
                  O: Any) -> None:  # pragma: no cover
    B = _BLOCK
    L = _LD
    for a in range(prog.shape[0]):
        op = prog[a, 0]
        res = O[a * L:a * L + B]
        p0 = 3 * L * prog[a, 1]
        p1 = 3 * L * prog[a, 2]
        a0x, a0y, a0z = S[p0:p0 + B], S[p0 + L:p0 + L + B], S[p0 + 2 * L:p0 + 2 * L + B]
        a1x, a1y, a1z = S[p1:p1 + B], S[p1 + L:p1 + L + B], S[p1 + 2 * L:p1 + 2 * L + B]
        if op == 2:
            _op_from_down(m, a0x, a0y, a0z, a1x, a1y, a1z, ux, uy, uz, res)
            continue
        p2 = 3 * L * prog[a, 3]
        p3 = 3 * L * prog[a, 4]
        b0x, b0y, b0z = S[p2:p2 + B], S[p2 + L:p2 + L + B], S[p2 + 2 * L:p2 + 2 * L + B]
        b1x, b1y, b1z = S[p3:p3 + B], S[p3 + L:p3 + L + B], S[p3 + 2 * L:p3 + 2 * L + B]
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
            p4 = 3 * L * prog[a, 5]
            p5 = 3 * L * prog[a, 6]
            _op_signed(m, a0x, a0y, a0z, a1x, a1y, a1z, b0x, b0y, b0z, b1x, b1y, b1z,
                       S[p4:p4 + B], S[p4 + L:p4 + L + B], S[p4 + 2 * L:p4 + 2 * L + B],
                       S[p5:p5 + B], S[p5 + L:p5 + L + B], S[p5 + 2 * L:p5 + 2 * L + B], res)


@nb.njit(cache=True, fastmath=_FM, nogil=True, error_model="numpy")
def angles_kernel(pos: Any, prog: Any, up: Any, out: Any) -> None:  # pragma: no cover
    """Angles of every frame: ``pos`` (n, markers, 3), ``prog`` (k, 7), ``out`` (n, k).

    Frames are processed in blocks of 256, transposed to flat (marker, xyz, frame)
    scratch so that each angle's loop over frames is contiguous and vectorises
    (one small function per primitive).
    """
    n = pos.shape[0]
    k = prog.shape[0]
    B = _BLOCK
    L = _LD
    S = np.empty(pos.shape[1] * 3 * L)
    O = np.empty(k * L)
    for b0 in range(0, n, B):
        m = min(B, n - b0)
        _transpose(pos, b0, m, S)
        _angles_block(S, m, prog, up[0], up[1], up[2], O)
        for j in range(m):
            for a in range(k):
                out[b0 + j, a] = O[a * L + j]


@nb.njit(cache=True, fastmath=_FM, nogil=True, error_model="numpy")
def _backload_block(S: Any, m: int, b0: int, seg: Any, frac: Any, body: Any, load: Any,
                    pts: Any, ux: float, uy: float, uz: float, g: float, arm: float,
                    acc: Any, out: Any) -> None:  # pragma: no cover
    B = _BLOCK
    L = _LD
    o = 3 * L * pts[0]
    ox, oy, oz = S[o:o + B], S[o + L:o + L + B], S[o + 2 * L:o + 2 * L + B]
    mx, my, mz, w = acc[0], acc[1], acc[2], acc[3]
    for j in range(m):
        mx[j] = 0.0
        my[j] = 0.0
        mz[j] = 0.0
        w[j] = 0.0
    bm = body[b0:b0 + m]
    lm = load[b0:b0 + m]
    for q in range(seg.shape[0]):
        pa = 3 * L * seg[q, 0]
        pb = 3 * L * seg[q, 1]
        ax, ay, az = S[pa:pa + B], S[pa + L:pa + L + B], S[pa + 2 * L:pa + 2 * L + B]
        bx, by, bz = S[pb:pb + B], S[pb + L:pb + L + B], S[pb + 2 * L:pb + 2 * L + B]
        mf = frac[q, 0] * g
        f = frac[q, 1]
        for j in range(m):
            cx = ax[j] + f * (bx[j] - ax[j]) - ox[j]
            cy = ay[j] + f * (by[j] - ay[j]) - oy[j]
            cz = az[j] + f * (bz[j] - az[j]) - oz[j]
            fw = -mf * bm[j]
            mx[j] += fw * (cy * uz - cz * uy)
            my[j] += fw * (cz * ux - cx * uz)
            mz[j] += fw * (cx * uy - cy * ux)
            w[j] -= fw
    ga = 3 * L * pts[4]
    gb = 3 * L * pts[5]
    gax, gay, gaz = S[ga:ga + B], S[ga + L:ga + L + B], S[ga + 2 * L:ga + 2 * L + B]
    gbx, gby, gbz = S[gb:gb + B], S[gb + L:gb + L + B], S[gb + 2 * L:gb + 2 * L + B]
    pl = 3 * L * pts[2]
    pr = 3 * L * pts[3]
    lx_, ly_, lz_ = S[pl:pl + B], S[pl + L:pl + L + B], S[pl + 2 * L:pl + 2 * L + B]
    rx_, ry_, rz_ = S[pr:pr + B], S[pr + L:pr + L + B], S[pr + 2 * L:pr + 2 * L + B]
    pc = 3 * L * pts[1]
    cx_, cy_, cz_ = S[pc:pc + B], S[pc + L:pc + L + B], S[pc + 2 * L:pc + 2 * L + B]
    for j in range(m):
        cx = 0.5 * (gax[j] + gbx[j]) - ox[j]
        cy = 0.5 * (gay[j] + gby[j]) - oy[j]
        cz = 0.5 * (gaz[j] + gbz[j]) - oz[j]
        fw = -lm[j] * g
        tmx = mx[j] + fw * (cy * uz - cz * uy)
        tmy = my[j] + fw * (cz * ux - cx * uz)
        tmz = mz[j] + fw * (cx * uy - cy * ux)
        tw = w[j] - fw
        lx = lx_[j] - rx_[j]
        ly = ly_[j] - ry_[j]
        lz = lz_[j] - rz_[j]
        d = lx * ux + ly * uy + lz * uz
        lx -= d * ux
        ly -= d * uy
        lz -= d * uz
        nl = 1.0 / math.sqrt(lx * lx + ly * ly + lz * lz)
        sag = (tmx * lx + tmy * ly + tmz * lz) * nl
        tx = cx_[j] - ox[j]
        ty = cy_[j] - oy[j]
        tz = cz_[j] - oz[j]
        nt = math.sqrt(tx * tx + ty * ty + tz * tz)
        cosb = (tx * ux + ty * uy + tz * uz) / nt
        cosb = 1.0 if cosb > 1.0 else cosb
        cosb = -1.0 if cosb < -1.0 else cosb
        s2 = 1.0 - cosb * cosb
        sinb = math.sqrt(s2 if s2 > 0.0 else 0.0)
        muscle = sag / arm if sag > 0.0 else 0.0
        r = out[b0 + j]
        r[0] = tmx
        r[1] = tmy
        r[2] = tmz
        r[3] = sag
        r[4] = muscle + tw * cosb
        r[5] = tw * sinb
        r[6] = _atan2d(sinb, cosb)


@nb.njit(cache=True, fastmath=_FM, nogil=True, error_model="numpy")
def analysis_kernel(pos: Any, prog: Any, up: Any, seg: Any, frac: Any, body: Any,
                    load: Any, pts: Any, g: float, arm: float, out_angles: Any,
                    out_back: Any) -> None:  # pragma: no cover
    """Angles and back load in one pass over the positions (one read of the batch)."""
    n = pos.shape[0]
    k = prog.shape[0]
    B = _BLOCK
    L = _LD
    S = np.empty(pos.shape[1] * 3 * L)
    O = np.empty(k * L)
    acc = np.empty((4, B))
    for b0 in range(0, n, B):
        m = min(B, n - b0)
        _transpose(pos, b0, m, S)
        _angles_block(S, m, prog, up[0], up[1], up[2], O)
        for j in range(m):
            for a in range(k):
                out_angles[b0 + j, a] = O[a * L + j]
        _backload_block(S, m, b0, seg, frac, body, load, pts, up[0], up[1], up[2], g, arm,
                        acc, out_back)


@nb.njit(cache=True, nogil=True, error_model="numpy")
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

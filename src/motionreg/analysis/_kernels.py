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


@nb.njit(cache=True, fastmath=False, nogil=True)
def _ang(ax: float, ay: float, az: float, bx: float, by: float, bz: float) -> float:
    cx = ay * bz - az * by
    cy = az * bx - ax * bz
    cz = ax * by - ay * bx
    return math.atan2(math.sqrt(cx * cx + cy * cy + cz * cz), ax * bx + ay * by + az * bz) * _DEG


@nb.njit(cache=True, fastmath=False, nogil=True)
def _sgn(vx: float, vy: float, vz: float, rx: float, ry: float, rz: float,
         nx: float, ny: float, nz: float) -> float:
    nn = math.sqrt(nx * nx + ny * ny + nz * nz)
    nx /= nn
    ny /= nn
    nz /= nn
    cx = ry * vz - rz * vy
    cy = rz * vx - rx * vz
    cz = rx * vy - ry * vx
    y = nx * cx + ny * cy + nz * cz
    x = (rx * vx + ry * vy + rz * vz) - (rx * nx + ry * ny + rz * nz) * (
        vx * nx + vy * ny + vz * nz)
    return math.atan2(y, x) * _DEG


@nb.njit(cache=True, nogil=True)
def angles_kernel(pos: Any, prog: Any, up: Any, out: Any) -> None:  # pragma: no cover
    """Angles of every frame: ``pos`` (n, markers, 3), ``prog`` (k, 7), ``out`` (n, k)."""
    n = pos.shape[0]
    k = prog.shape[0]
    ux, uy, uz = up[0], up[1], up[2]
    for i in range(n):
        p = pos[i]
        for a in range(k):
            op = prog[a, 0]
            i0, i1 = prog[a, 1], prog[a, 2]
            vx = p[i1, 0] - p[i0, 0]
            vy = p[i1, 1] - p[i0, 1]
            vz = p[i1, 2] - p[i0, 2]
            if op == 2:
                out[i, a] = _ang(vx, vy, vz, -ux, -uy, -uz)
                continue
            i2, i3 = prog[a, 3], prog[a, 4]
            wx = p[i3, 0] - p[i2, 0]
            wy = p[i3, 1] - p[i2, 1]
            wz = p[i3, 2] - p[i2, 2]
            if op == 0:
                out[i, a] = _ang(vx, vy, vz, wx, wy, wz)
            elif op == 1:
                out[i, a] = 90.0 - _ang(vx, vy, vz, wx, wy, wz)
            elif op == 4:
                out[i, a] = _sgn(vx, vy, vz, ux, uy, uz, wx, wy, wz)
            elif op == 5:
                d = wx * ux + wy * uy + wz * uz
                wx -= d * ux
                wy -= d * uy
                wz -= d * uz
                nn = math.sqrt((wx * wx + wy * wy + wz * wz) * (vx * vx + vy * vy + vz * vz))
                c = (vx * wx + vy * wy + vz * wz) / nn
                c = min(1.0, max(-1.0, c))
                out[i, a] = math.asin(c) * _DEG
            else:
                i4, i5 = prog[a, 5], prog[a, 6]
                out[i, a] = _sgn(vx, vy, vz, wx, wy, wz, p[i5, 0] - p[i4, 0],
                                 p[i5, 1] - p[i4, 1], p[i5, 2] - p[i4, 2])


@nb.njit(cache=True, nogil=True)
def backload_kernel(pos: Any, seg: Any, masses: Any, load: Any, pts: Any, up: Any,
                    g: float, arm: float, out: Any) -> None:  # pragma: no cover
    """Static L5/S1 load per frame (see :func:`motionreg.analysis.backload.back_load`).

    ``seg`` (s, 3): proximal index, distal index, and (as float, in ``masses``
    column 1) the centre-of-mass fraction; ``masses`` (s, 2): mass kg, fraction.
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
        for j in range(s):
            a = seg[j, 0]
            b = seg[j, 1]
            f = masses[j, 1]
            m = masses[j, 0]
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

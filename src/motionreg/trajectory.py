"""Hand trajectory model: axial velocity, radial deviation and angle around the reach axis.

Faraway (2003), "Trajectory Prediction". A path ``H(t)`` from its start ``S``
to its end ``E`` becomes four curves on normalised time ``t`` in ``[0, 1]``:

* ``v(t) = dp/dt``, with ``p(t) = (H - S) . e / |E - S|`` the progress along the
  unit axis ``e = (E - S) / |E - S|`` (``p = 0`` at the start, 1 at the end);
* ``r(t)``, the distance of ``H`` from the axis;
* ``cos(phi(t))`` and ``sin(phi(t))``, ``phi`` the angle around the axis
  measured from a reference direction ``a1`` (perpendicular to ``e``), towards
  ``a2 = e x a1``.

Reference direction (:func:`reach_frame`)
-----------------------------------------
The paper puts ``phi = 0`` at the projection of the vertical onto the circle
around the axis. That projection is undefined for a vertical axis and swings
wildly near it. Rule used here, with ``theta`` the angle between the axis and
the vertical line (up or down) and ``f0`` the horizontal part of ``forward``:

* ``theta >= 30 deg``: ``a1`` is the projection of ``up`` (the paper's rule);
* ``theta <= 10 deg``: ``a1`` is ``up`` transported from ``f0`` to ``e`` by the
  minimal rotation taking ``f0`` onto ``e`` (equal to ``-forward`` for a reach
  straight up and ``+forward`` straight down, and continuous around them);
* in between, a smoothstep blend of the two, re-orthogonalised.

Both ingredients equal each other for reaches in the sagittal (up, forward)
plane, and the rule is continuous in ``e`` everywhere except at two isolated
directions (a consequence of the hairy ball theorem: no continuous rule can
avoid them all): inside the blend band, about 20 deg from the vertical, tilted
*backwards* (up-and-behind and down-and-behind), where the two ingredients are
opposite. Reaches rarely go there; at exactly those axes the transported
direction is used.

Encoding and decoding
---------------------
``encode`` differentiates ``p`` with second-order finite differences
(:func:`numpy.gradient`, smooth curves suitable for regression); ``decode``
integrates ``v`` with the cumulative trapezoid rule and divides by the
integral so ``p(1) = 1`` exactly. The round trip is therefore exact up to the
discretisation error of these two schemes, ``O(dt^2)`` (about 1e-7 of the
reach for 2001 samples of a smooth path).

``decode`` meets ``H(0) = S`` and ``H(1) = E`` whatever the curves are:

* when ``v`` integrates to a non-positive or negligible total
  (``<= 1e-9`` of the integral of ``|v|``), progress falls back to ``p = t``;
* the radial offset vector ``R(t)`` has ``(1 - t) R(0) + t R(1)`` removed,
  which changes nothing when ``r(0) = r(1) = 0`` (as the model guarantees)
  and otherwise bends the path continuously onto its ends;
* the first and last points are then set to ``S`` and ``E`` exactly.

A reach with ``|E - S| < 1e-12`` m has no axis: ``e`` falls back to ``f0``
and ``p`` to ``t``, so only the part of such a path perpendicular to ``f0`` is
represented (its forward component is lost). At points on the axis (``r`` = 0), where ``phi`` is
undefined, ``encode`` holds the angle of the nearest frame off the axis (or
``phi = 0`` when the whole path lies on the axis).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from . import kernels
from .backend import Backend, resolve
from .errors import ShapeError, SpecError

__all__ = ["decode", "encode", "reach_frame"]

FloatArray = NDArray[np.float64]

#: Angles (deg) from the vertical between which the reference blends.
VERTICAL_BLEND_DEG = (10.0, 30.0)
#: Start-target distances below this (m) count as no move: the axis is then ``forward``.
MIN_REACH = 1e-12


def _dot(a: FloatArray, b: FloatArray) -> FloatArray:
    return np.asarray(np.einsum("...i,...i->...", a, b), dtype=np.float64)


def _unit3(x: ArrayLike, name: str) -> FloatArray:
    v = np.asarray(x, dtype=np.float64)
    if v.shape != (3,):
        raise ShapeError(f"Expected {name} with shape (3,), got shape {v.shape}")
    n = float(np.linalg.norm(v))
    if not np.isfinite(n) or n == 0:
        raise SpecError(f"{name} must be a finite non-zero vector, got {v.tolist()}")
    return v / n


def up_forward(up: ArrayLike, forward: ArrayLike) -> tuple[FloatArray, FloatArray]:
    """Unit ``up`` and the unit horizontal part of ``forward`` (perpendicular to ``up``).

    Examples
    --------
    >>> u, f = up_forward([0, 0, 2], [0, 1, 1])
    >>> u.tolist(), f.tolist()
    ([0.0, 0.0, 1.0], [0.0, 1.0, 0.0])
    """
    u0 = _unit3(up, "up")
    f = _unit3(forward, "forward")
    f0 = f - float(f @ u0) * u0
    nf = float(np.linalg.norm(f0))
    if nf < 1e-6:
        raise SpecError(
            f"forward must not be parallel to up; got up={u0.tolist()}, forward={f.tolist()}"
        )
    return u0, f0 / nf


def time_grid(t: ArrayLike | None, n: int) -> FloatArray:
    """Sample times rescaled to ``[0, 1]`` (uniform when ``t`` is None), shape (n,).

    Examples
    --------
    >>> time_grid([2.0, 3.0, 6.0], 3).tolist()
    [0.0, 0.25, 1.0]
    """
    if t is None:
        return np.linspace(0.0, 1.0, n)
    tt = np.asarray(t, dtype=np.float64)
    if tt.shape != (n,):
        raise ShapeError(f"Expected t with shape ({n},) (one time per sample), got {tt.shape}")
    dt = np.diff(tt)
    if not np.all(np.isfinite(tt)) or np.any(dt <= 0):
        k = int(np.argmax(~(dt > 0))) if dt.size else 0
        raise SpecError(f"t must be finite and strictly increasing; fails at sample {k + 1}")
    return np.asarray((tt - tt[0]) / (tt[-1] - tt[0]), dtype=np.float64)


def reach_frame(
    start: ArrayLike,
    end: ArrayLike,
    *,
    up: ArrayLike = (0.0, 0.0, 1.0),
    forward: ArrayLike = (0.0, 1.0, 0.0),
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    """Axis and reference directions of reaches.

    Parameters
    ----------
    start, end : array_like, shape (..., 3)
        Start and end points (m).
    up, forward : array_like, shape (3,)
        World vertical and the body's forward direction (not parallel to up).

    Returns
    -------
    e : ndarray, shape (..., 3)
        Unit axis (``f0`` for a zero-length reach).
    length : ndarray, shape (...)
        ``|end - start|`` (m).
    a1, a2 : ndarray, shape (..., 3)
        Orthonormal reference directions perpendicular to ``e``
        (``phi = 0`` along ``a1``; ``a2 = e x a1``), see the module docstring.

    Examples
    --------
    A reach along the forward axis: its reference direction ``a1`` is "up":

    >>> import numpy as np
    >>> from motionreg.trajectory import reach_frame
    >>> e, length, a1, a2 = reach_frame([0.0, 0.0, 1.0], [0.0, 0.5, 1.0])
    >>> e.tolist(), float(length), a1.tolist()
    ([0.0, 1.0, 0.0], 0.5, [0.0, 0.0, 1.0])
    >>> float(np.dot(e, a1)), float(np.dot(e, a2)), float(np.dot(a1, a2))
    (0.0, 0.0, 0.0)
    """
    u0, f0 = up_forward(up, forward)
    S = np.asarray(start, dtype=np.float64)
    E = np.asarray(end, dtype=np.float64)
    if S.shape[-1:] != (3,) or E.shape[-1:] != (3,):
        raise ShapeError(f"Expected start and end with shape (..., 3), got {S.shape}, {E.shape}")
    v = E - S
    length = np.sqrt(_dot(v, v))
    ok = length >= MIN_REACH
    e = np.where(ok[..., None], v / np.where(ok, length, 1.0)[..., None], f0)
    cu = np.clip(_dot(e, np.broadcast_to(u0, e.shape)), -1.0, 1.0)
    # paper's reference: projection of up
    pu = u0 - cu[..., None] * e
    npu = np.sqrt(_dot(pu, pu))
    pu_ok = npu > 1e-12
    pu = pu / np.where(pu_ok, npu, 1.0)[..., None]
    # up transported from f0 to e by the minimal rotation (Rodrigues, unnormalised axis)
    c = _dot(e, np.broadcast_to(f0, e.shape))
    k = np.cross(f0, e)
    den = 1.0 + c
    tr_ok = den > 1e-9
    tr = (
        u0 * c[..., None]
        + np.cross(k, u0)
        + k * (_dot(k, np.broadcast_to(u0, k.shape)) / np.where(tr_ok, den, 1.0))[..., None]
    )
    tr = np.where(tr_ok[..., None], tr, pu)
    theta = np.degrees(np.arccos(np.abs(cu)))
    lo, hi = VERTICAL_BLEND_DEG
    x = np.clip((theta - lo) / (hi - lo), 0.0, 1.0)
    w = x * x * (3.0 - 2.0 * x)
    w = np.where(pu_ok, w, 0.0)
    ref = (1.0 - w)[..., None] * tr + w[..., None] * pu
    ref = ref - _dot(ref, e)[..., None] * e
    nr = np.sqrt(_dot(ref, ref))
    good = nr > 1e-9
    trp = tr - _dot(tr, e)[..., None] * e
    trp = trp / np.maximum(np.sqrt(_dot(trp, trp)), 1e-300)[..., None]
    a1 = np.where(good[..., None], ref / np.where(good, nr, 1.0)[..., None], trp)
    a2 = np.cross(e, a1)
    return e, length, a1, a2


def _hold_nearest(valid: NDArray[np.bool_], x: FloatArray, fill: float) -> FloatArray:
    """Replace ``x`` where not ``valid`` (last axis) by its nearest valid neighbour."""
    n = x.shape[-1]
    idx = np.arange(n)
    prev = np.maximum.accumulate(np.where(valid, idx, -1), axis=-1)
    nxt = np.flip(
        np.minimum.accumulate(np.flip(np.where(valid, idx, n), axis=-1), axis=-1), axis=-1
    )
    use_prev = (prev >= 0) & ((nxt >= n) | (idx - prev <= nxt - idx))
    src = np.where(use_prev, prev, nxt)
    anyv = valid.any(axis=-1, keepdims=True)
    src = np.clip(src, 0, n - 1)
    held = np.take_along_axis(x, src, axis=-1)
    return np.asarray(np.where(anyv, held, fill), dtype=np.float64)


def encode(
    path: ArrayLike,
    *,
    t: ArrayLike | None = None,
    up: ArrayLike = (0.0, 0.0, 1.0),
    forward: ArrayLike = (0.0, 1.0, 0.0),
) -> FloatArray:
    """Curves ``(v, r, cos phi, sin phi)`` of paths.

    Parameters
    ----------
    path : array_like, shape (..., n_frames, 3)
        Positions (m); the first and last frames are the start and the end.
    t : array_like, shape (n_frames,), optional
        Sample times (any unit, strictly increasing), rescaled to ``[0, 1]``;
        default uniform.
    up, forward : array_like, shape (3,)
        World vertical and body forward direction (see :func:`reach_frame`).

    Returns
    -------
    curves : ndarray, shape (..., 4, n_frames)
        Rows ``v`` (1/normalised time), ``r`` (m), ``cos(phi)``, ``sin(phi)``.
        A missing (NaN) interior frame gives NaN in every row at that frame
        (and, through the finite difference, in ``v`` at its neighbours); the
        first and last frames must be observed.

    Examples
    --------
    A straight reach at constant speed: ``v = 1`` (the whole reach per unit of normalised
    time), no radial deviation:

    >>> import numpy as np
    >>> from motionreg.trajectory import encode
    >>> t = np.linspace(0.0, 1.0, 11)
    >>> path = np.array([0.0, 0.0, 1.0]) + t[:, None] * np.array([0.3, 0.4, 0.0])
    >>> curves = encode(path)
    >>> curves.shape
    (4, 11)
    >>> bool(np.allclose(curves[0], 1.0)), bool(np.allclose(curves[1], 0.0))
    (True, True)
    """
    H = np.asarray(path, dtype=np.float64)
    if H.ndim < 2 or H.shape[-1] != 3 or H.shape[-2] < 2:
        raise ShapeError(f"Expected path with shape (..., n_frames >= 2, 3), got {H.shape}")
    n = H.shape[-2]
    tau = time_grid(t, n)
    S, E = H[..., 0, :], H[..., -1, :]
    e, L, a1, a2 = reach_frame(S, E, up=up, forward=forward)
    rel = H - S[..., None, :]
    ok = L >= MIN_REACH
    along = _dot(rel, e[..., None, :])
    p = np.where(ok[..., None], along / np.where(ok, L, 1.0)[..., None], tau)
    radial = rel - along[..., None] * e[..., None, :]
    r = np.sqrt(_dot(radial, radial))
    x1 = _dot(radial, a1[..., None, :])
    x2 = _dot(radial, a2[..., None, :])
    scale = np.maximum(L, np.max(r, axis=-1))[..., None]
    valid = r > 1e-12 * np.maximum(scale, 1e-300)
    rs = np.where(valid, r, 1.0)
    cphi = _hold_nearest(valid, x1 / rs, 1.0)
    sphi = _hold_nearest(valid, x2 / rs, 0.0)
    gap = ~np.isfinite(r)
    cphi = np.where(gap, np.nan, cphi)
    sphi = np.where(gap, np.nan, sphi)
    v = np.gradient(p, tau, axis=-1, edge_order=2 if n >= 3 else 1)
    return np.stack([v, r, cphi, sphi], axis=-2)


def decode(
    curves: ArrayLike,
    start: ArrayLike,
    end: ArrayLike,
    *,
    t: ArrayLike | None = None,
    up: ArrayLike = (0.0, 0.0, 1.0),
    forward: ArrayLike = (0.0, 1.0, 0.0),
    backend: Backend | None = None,
) -> FloatArray:
    """Paths from curves ``(v, r, cos phi, sin phi)``.

    Parameters
    ----------
    curves : array_like, shape (..., 4, n_t)
        Rows ``v``, ``r`` (m), ``cos(phi)``, ``sin(phi)`` sampled on ``t``
        (``cos`` and ``sin`` need not be normalised: ``phi = atan2(sin, cos)``).
    start, end : array_like, shape (..., 3)
        Start and end of each path (m); leading shapes broadcast.
    t : array_like, shape (n_t,), optional
        Sample times, strictly increasing (rescaled to ``[0, 1]``); default uniform.
    up, forward : array_like, shape (3,)
        As in :func:`encode`.
    backend : {"auto", "numpy", "numba"}, optional
        Compiled numba kernel or the numpy reference, as in
        :meth:`motionreg.stretchpivot.Chain.decode` (default: the backend of
        the current context, :func:`motionreg.backend.use_backend`). The two
        agree to about 1e-15 of the reach (the kernel normalises ``(cos, sin)``
        where the reference takes ``arctan2`` then ``cos`` and ``sin``).

    Returns
    -------
    path : ndarray, shape (..., n_t, 3)
        ``path[..., 0, :] == start`` and ``path[..., -1, :] == end`` exactly.

    Examples
    --------
    Encoding then decoding gives the path back, and the ends are exact:

    >>> import numpy as np
    >>> from motionreg.trajectory import decode, encode
    >>> t = np.linspace(0.0, 1.0, 101)
    >>> path = np.stack([0.3 * t, 0.4 * t, 1.0 + 0.1 * np.sin(np.pi * t)], axis=1)
    >>> back = decode(encode(path), path[0], path[-1], backend="numpy")
    >>> back.shape
    (101, 3)
    >>> float(np.max(np.abs(back - path))) < 1e-12
    True
    >>> bool(np.array_equal(back[-1], path[-1]))
    True
    """
    C = np.asarray(curves, dtype=np.float64)
    if C.ndim < 2 or C.shape[-2] != 4 or C.shape[-1] < 2:
        raise ShapeError(f"Expected curves with shape (..., 4, n_t >= 2), got {C.shape}")
    n = C.shape[-1]
    tau = time_grid(t, n)
    S = np.asarray(start, dtype=np.float64)
    E = np.asarray(end, dtype=np.float64)
    lead = np.broadcast_shapes(C.shape[:-2], S.shape[:-1], E.shape[:-1])
    m = int(np.prod(lead, dtype=np.int64))
    if resolve(backend, module="path", function="decode_paths", frames=m * n) is not None:
        if S.shape[-1:] != (3,) or E.shape[-1:] != (3,):
            raise ShapeError(
                f"Expected start and end with shape (..., 3), got {S.shape}, {E.shape}"
            )
        u0, f0 = up_forward(up, forward)
        Hk = kernels.run(
            "path", "decode_paths",
            kernels.as_rows(C, lead, m, (4, n)),
            kernels.as_rows(S, lead, m, (3,)),
            kernels.as_rows(E, lead, m, (3,)),
            np.require(tau, np.float64, ("C", "W")),
            u0,
            f0,
            float(VERTICAL_BLEND_DEG[0]),
            float(VERTICAL_BLEND_DEG[1]),
            MIN_REACH,
        )
        return np.asarray(Hk.reshape(*lead, n, 3), dtype=np.float64)
    C = np.broadcast_to(C, (*lead, 4, n))
    S = np.broadcast_to(S, (*lead, 3))
    E = np.broadcast_to(E, (*lead, 3))
    e, L, a1, a2 = reach_frame(S, E, up=up, forward=forward)
    v, r, c, s = C[..., 0, :], C[..., 1, :], C[..., 2, :], C[..., 3, :]
    dt = np.diff(tau)
    inc = 0.5 * (v[..., 1:] + v[..., :-1]) * dt
    cum = np.concatenate([np.zeros((*lead, 1)), np.cumsum(inc, axis=-1)], axis=-1)
    total = cum[..., -1]
    absint = np.sum(0.5 * (np.abs(v[..., 1:]) + np.abs(v[..., :-1])) * dt, axis=-1)
    ok = np.isfinite(total) & (total > 1e-9 * absint) & (total > 1e-300)
    p = np.where(ok[..., None], cum / np.where(ok, total, 1.0)[..., None], tau)
    phi = np.arctan2(s, c)
    R = r[..., None] * (
        np.cos(phi)[..., None] * a1[..., None, :] + np.sin(phi)[..., None] * a2[..., None, :]
    )
    R = R - (1.0 - tau)[:, None] * R[..., :1, :] - tau[:, None] * R[..., -1:, :]
    H = S[..., None, :] + (p * L[..., None])[..., None] * e[..., None, :] + R
    H[..., 0, :] = S
    H[..., -1, :] = E
    return np.asarray(H, dtype=np.float64)

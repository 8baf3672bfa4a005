"""The methods that stretch pivot coordinates replace (baselines for comparison).

* :func:`forward_kinematics`: build the chain from one end with predicted
  segment directions; the other end misses its target (the paper reports a
  median miss of about 25 cm).
* :func:`fabrik`: FABRIK inverse kinematics (Aristidou & Lasenby 2011),
  vectorised over frames (numpy over the leading axes; Python loops only over
  links and iterations), converged frames leave the working set.
* :func:`closest_constrained`: the optimisation fix of Faraway, Zhang &
  Chaffin (1999): the posture closest (sum of squared marker displacements)
  to a forward-kinematics prediction that has the exact link lengths and
  both endpoints, solved by SLSQP frame by frame.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.optimize import minimize

from .errors import ShapeError, SpecError

__all__ = [
    "ClosestResult",
    "FabrikResult",
    "closest_constrained",
    "fabrik",
    "forward_kinematics",
]

FloatArray = NDArray[np.float64]


def _norm(a: FloatArray) -> FloatArray:
    return np.asarray(
        np.sqrt(a[..., 0] * a[..., 0] + a[..., 1] * a[..., 1] + a[..., 2] * a[..., 2]),
        dtype=np.float64,
    )


def _check(x: ArrayLike, name: str, trailing: tuple[int | None, ...]) -> FloatArray:
    a = np.asarray(x, dtype=np.float64)
    tail = a.shape[a.ndim - len(trailing) :]
    ok = a.ndim >= len(trailing) and all(
        t is None or s == t for s, t in zip(tail, trailing, strict=True)
    )
    if not ok:
        shp = ", ".join("n" if t is None else str(t) for t in trailing)
        raise ShapeError(f"Expected {name} with shape (..., {shp}), got shape {a.shape}")
    return a


def _check_lengths(lengths: ArrayLike, n_links: int) -> FloatArray:
    a = _check(lengths, "lengths", (n_links,))
    if not np.all(np.isfinite(a) & (a > 0)):
        raise SpecError(f"link lengths must be finite and positive, got {a.ravel()[:10]}...")
    return a


def _unit(v: FloatArray) -> FloatArray:
    """Normalise; a zero vector becomes world +z (arbitrary choice for coincident joints)."""
    n = _norm(v)
    ok = n > 0
    if ok.all():
        return np.asarray(v / n[..., None], dtype=np.float64)
    return np.asarray(
        np.where(ok[..., None], v / np.where(ok, n, 1.0)[..., None], np.array([0.0, 0.0, 1.0])),
        dtype=np.float64,
    )


def forward_kinematics(
    proximal: ArrayLike, directions: ArrayLike, lengths: ArrayLike
) -> FloatArray:
    """Chain positions from segment directions.

    Parameters
    ----------
    proximal : array_like, shape (..., 3)
        First marker (m).
    directions : array_like, shape (..., n_links, 3)
        Direction of each link (any non-zero length; normalised here).
    lengths : array_like, shape (..., n_links)
        Link lengths (m). Leading shapes broadcast.

    Returns
    -------
    positions : ndarray, shape (..., n_links + 1, 3)

    Examples
    --------
    Two links of 0.3 m, forward then up; the directions need not be unit vectors:

    >>> from motionreg.baselines import forward_kinematics
    >>> forward_kinematics([0.0, 0.0, 0.0], [[2.0, 0.0, 0.0], [0.0, 0.0, 1.0]], [0.3, 0.3]).tolist()
    [[0.0, 0.0, 0.0], [0.3, 0.0, 0.0], [0.3, 0.0, 0.3]]
    """
    Dr = _check(directions, "directions", (None, 3))
    n_links = Dr.shape[-2]
    P = _check(proximal, "proximal", (3,))
    a = _check_lengths(lengths, n_links)
    nrm = _norm(Dr)
    if not np.all(np.isfinite(nrm) & (nrm > 0)):
        k = int(np.argwhere(~(nrm > 0))[0][-1])
        raise SpecError(f"direction of link {k} is zero or not finite")
    steps = Dr / nrm[..., None] * a[..., None]
    lead = np.broadcast_shapes(P.shape[:-1], steps.shape[:-2])
    X = np.empty((*lead, n_links + 1, 3))
    X[..., 0, :] = P
    X[..., 1:, :] = P[..., None, :] + np.cumsum(np.broadcast_to(steps, (*lead, n_links, 3)), -2)
    return X


@dataclass(frozen=True)
class FabrikResult:
    """Result of :func:`fabrik`.

    Attributes
    ----------
    positions : ndarray, shape (..., n_markers, 3)
    n_iter : ndarray of int, shape (...)
        Forward-backward iterations used (0 when the initial posture already met ``tol``).
    converged : ndarray of bool, shape (...)
        Endpoint within ``tol`` of the target.

    Examples
    --------
    >>> import numpy as np
    >>> from motionreg.baselines import fabrik
    >>> straight = np.array([[0.0, 0.0, 0.0], [0.3, 0.0, 0.0], [0.6, 0.0, 0.0]])
    >>> result = fabrik(np.stack([straight, straight]), [0.3, 0.3],
    ...                 [[0.3, 0.0, 0.3], [1.0, 0.0, 0.0]])    # two frames
    >>> result.positions.shape, result.converged.tolist()      # the second is out of reach
    ((2, 3, 3), [True, False])
    """

    positions: FloatArray
    n_iter: NDArray[np.int64]
    converged: NDArray[np.bool_]


def fabrik(
    initial: ArrayLike,
    lengths: ArrayLike,
    target: ArrayLike,
    *,
    tol: float = 1e-3,
    max_iter: int = 100,
) -> FabrikResult:
    """FABRIK inverse kinematics (Aristidou & Lasenby 2011), vectorised over frames.

    The first marker stays at ``initial[..., 0, :]``; the last is pulled to
    ``target``. Each iteration is a forward pass (end placed on the target,
    links re-stretched towards the root) and a backward pass (root restored,
    links re-stretched towards the end); link lengths are exact after every
    backward pass. A target beyond the sum of the lengths gets the straight
    chain pointing at it (not converged).

    Parameters
    ----------
    initial : array_like, shape (..., n_markers, 3)
        Starting posture (m), e.g. a forward-kinematics prediction.
    lengths : array_like, shape (..., n_links)
        Link lengths (m).
    target : array_like, shape (..., 3)
        Target of the last marker (m).
    tol : float, default 1e-3
        Endpoint tolerance (m).
    max_iter : int, default 100

    Returns
    -------
    FabrikResult

    Examples
    --------
    A straight arm bent to a target at 0.42 m: the end reaches it within ``tol`` and
    both links keep their length:

    >>> import numpy as np
    >>> from motionreg.baselines import fabrik
    >>> straight = np.array([[0.0, 0.0, 0.0], [0.3, 0.0, 0.0], [0.6, 0.0, 0.0]])
    >>> result = fabrik(straight, [0.3, 0.3], [0.3, 0.0, 0.3], tol=1e-6)
    >>> bool(result.converged), float(np.linalg.norm(result.positions[-1] - [0.3, 0.0, 0.3])) < 1e-6
    (True, True)
    >>> np.linalg.norm(np.diff(result.positions, axis=0), axis=1).round(12).tolist()
    [0.3, 0.3]
    """
    X0 = _check(initial, "initial", (None, 3))
    nm = X0.shape[-2]
    a = _check_lengths(lengths, nm - 1)
    T = _check(target, "target", (3,))
    lead = np.broadcast_shapes(X0.shape[:-2], a.shape[:-1], T.shape[:-1])
    N = int(np.prod(lead, dtype=np.int64))
    X = np.array(np.broadcast_to(X0, (*lead, nm, 3)).reshape(N, nm, 3))
    A = np.broadcast_to(a, (*lead, nm - 1)).reshape(N, nm - 1)
    Tg = np.broadcast_to(T, (*lead, 3)).reshape(N, 3)
    n_iter = np.zeros(N, dtype=np.int64)
    root = X[:, 0, :].copy()
    reach = A.sum(-1)
    far = _norm(Tg - root) > reach
    if far.any():
        Xf = X[far]
        for i in range(nm - 1):
            Xf[:, i + 1] = Xf[:, i] + A[far, i, None] * _unit(Tg[far] - Xf[:, i])
        X[far] = Xf
        n_iter[far] = 1
    conv = _norm(X[:, -1] - Tg) <= tol
    act = np.flatnonzero(~conv & ~far)
    for it in range(1, max_iter + 1):
        if act.size == 0:
            break
        Y = X[act]
        Aa = A[act]
        Y[:, -1] = Tg[act]
        for i in range(nm - 2, -1, -1):
            Y[:, i] = Y[:, i + 1] + Aa[:, i, None] * _unit(Y[:, i] - Y[:, i + 1])
        Y[:, 0] = root[act]
        for i in range(nm - 1):
            Y[:, i + 1] = Y[:, i] + Aa[:, i, None] * _unit(Y[:, i + 1] - Y[:, i])
        X[act] = Y
        n_iter[act] = it
        done = _norm(Y[:, -1] - Tg[act]) <= tol
        conv[act[done]] = True
        act = act[~done]
    return FabrikResult(X.reshape(*lead, nm, 3), n_iter.reshape(lead), conv.reshape(lead))


@dataclass(frozen=True)
class ClosestResult:
    """Result of :func:`closest_constrained`.

    Attributes
    ----------
    positions : ndarray, shape (..., n_markers, 3)
    success : ndarray of bool, shape (...)
        SLSQP reported success.
    n_iter : ndarray of int, shape (...)
        SLSQP iterations.

    Examples
    --------
    >>> import numpy as np
    >>> from motionreg.baselines import closest_constrained
    >>> guess = np.array([[0.0, 0.0, 0.0], [0.25, 0.0, 0.1], [0.35, 0.0, 0.3]])
    >>> result = closest_constrained(guess, [0.3, 0.3], [0.0, 0.0, 0.0], [0.3, 0.0, 0.3])
    >>> bool(result.success), result.positions.shape
    (True, (3, 3))
    """

    positions: FloatArray
    success: NDArray[np.bool_]
    n_iter: NDArray[np.int64]


def closest_constrained(
    fk_positions: ArrayLike,
    lengths: ArrayLike,
    proximal: ArrayLike,
    distal: ArrayLike,
    *,
    ftol: float = 1e-12,
    max_iter: int = 500,
) -> ClosestResult:
    """Posture closest to a prediction with exact link lengths and endpoints (SLSQP).

    Minimises the sum over interior markers of ``|x_i - y_i|^2`` (``y`` the
    prediction) subject to ``|x_{i+1} - x_i|^2 / a_i^2 = 1`` for every link, with
    ``x_0 = proximal`` and ``x_n = distal``; Faraway, Zhang & Chaffin (1999).
    Solved independently per frame with ``scipy.optimize.minimize(method="SLSQP")``
    and analytic gradients, started from the prediction.

    Parameters
    ----------
    fk_positions : array_like, shape (..., n_markers, 3)
        The unconstrained prediction (m).
    lengths : array_like, shape (..., n_links)
    proximal, distal : array_like, shape (..., 3)
        Endpoint constraints (m).
    ftol : float, default 1e-12
        SLSQP objective tolerance.
    max_iter : int, default 500

    Returns
    -------
    ClosestResult

    Examples
    --------
    A prediction whose links are too short and whose end misses: the closest posture
    with links of exactly 0.3 m and both ends where required:

    >>> import numpy as np
    >>> from motionreg.baselines import closest_constrained
    >>> guess = np.array([[0.0, 0.0, 0.0], [0.25, 0.0, 0.1], [0.35, 0.0, 0.3]])
    >>> result = closest_constrained(guess, [0.3, 0.3], [0.0, 0.0, 0.0], [0.3, 0.0, 0.3])
    >>> fixed = result.positions
    >>> np.linalg.norm(np.diff(fixed, axis=0), axis=1).round(9).tolist()
    [0.3, 0.3]
    >>> (fixed[-1].round(12) + 0.0).tolist(), (fixed[1].round(4) + 0.0).tolist()
    ([0.3, 0.0, 0.3], [0.3, 0.0, 0.0])
    """
    Y0 = _check(fk_positions, "fk_positions", (None, 3))
    nm = Y0.shape[-2]
    if nm < 3:
        raise SpecError(f"closest_constrained needs at least 3 markers, got {nm}")
    a = _check_lengths(lengths, nm - 1)
    P0 = _check(proximal, "proximal", (3,))
    D0 = _check(distal, "distal", (3,))
    lead = np.broadcast_shapes(Y0.shape[:-2], a.shape[:-1], P0.shape[:-1], D0.shape[:-1])
    N = int(np.prod(lead, dtype=np.int64))
    Y = np.broadcast_to(Y0, (*lead, nm, 3)).reshape(N, nm, 3)
    A = np.broadcast_to(a, (*lead, nm - 1)).reshape(N, nm - 1)
    P = np.broadcast_to(P0, (*lead, 3)).reshape(N, 3)
    D = np.broadcast_to(D0, (*lead, 3)).reshape(N, 3)
    out = np.empty((N, nm, 3))
    success = np.zeros(N, dtype=bool)
    n_iter = np.zeros(N, dtype=np.int64)
    ni = nm - 2
    for f in range(N):
        y = Y[f, 1:-1].ravel()
        inv2 = 1.0 / A[f] ** 2
        p, d = P[f], D[f]

        def full(x: FloatArray, p: FloatArray = p, d: FloatArray = d) -> FloatArray:
            return np.concatenate([p[None], x.reshape(ni, 3), d[None]], 0)

        def obj(x: FloatArray, y: FloatArray = y) -> float:
            r = x - y
            return float(r @ r)

        def obj_jac(x: FloatArray, y: FloatArray = y) -> FloatArray:
            return 2.0 * (x - y)

        def cons(x: FloatArray, inv2: FloatArray = inv2) -> FloatArray:
            Z = full(x)
            dz = np.diff(Z, axis=0)
            return np.asarray(np.einsum("ij,ij->i", dz, dz) * inv2 - 1.0, dtype=np.float64)

        def cons_jac(x: FloatArray, inv2: FloatArray = inv2) -> FloatArray:
            Z = full(x)
            dz = np.diff(Z, axis=0)  # link k: Z[k+1] - Z[k]
            J = np.zeros((nm - 1, nm, 3))
            k = np.arange(nm - 1)
            J[k, k + 1] = 2.0 * dz * inv2[:, None]
            J[k, k] = -2.0 * dz * inv2[:, None]
            return np.asarray(J[:, 1:-1].reshape(nm - 1, 3 * ni), dtype=np.float64)

        res = minimize(
            obj,
            y,
            jac=obj_jac,
            method="SLSQP",
            constraints=[{"type": "eq", "fun": cons, "jac": cons_jac}],
            options={"ftol": ftol, "maxiter": max_iter},
        )
        out[f] = full(np.asarray(res.x, dtype=np.float64))
        success[f] = bool(res.success)
        n_iter[f] = int(res.nit)
    return ClosestResult(out.reshape(*lead, nm, 3), success.reshape(lead), n_iter.reshape(lead))

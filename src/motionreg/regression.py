"""Functional linear regression of motion curves on predictors (Faraway 2003).

Each response function k (an angle, a stretch value, the radial deviation of
the hand...) of motion i is reduced to B-spline coefficients y_ik (length
m_k); all response functions are stacked into one n x (sum m_k) matrix Y and
regressed on the design matrix X (n x p): Y = X B + E. One solve serves all
columns; the paper's Huber fit is iteratively reweighted least squares,
vectorised across the columns (:func:`huber_irls`).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np
import pandas as pd
from numpy.typing import ArrayLike, NDArray
from scipy import stats

from .basis import BSplineBasis
from .design import Design
from .errors import InsufficientDataError, NotFittedError, ShapeError, SpecError

__all__ = [
    "FunctionalRegression",
    "HuberResult",
    "fit_huber",
    "fit_least_squares",
    "huber_irls",
    "ridge_penalty",
]

FloatArray = NDArray[np.float64]

#: statsmodels' normalisation of the MAD: scipy.stats.norm.ppf(3/4)
_MAD_C = 0.6744897501960817


# ---------------------------------------------------------------- helpers
def _check_xy(
    X: ArrayLike, Y: ArrayLike, sample_weight: ArrayLike | None
) -> tuple[FloatArray, FloatArray, FloatArray | None, bool]:
    x = np.asarray(X, dtype=np.float64)
    y = np.asarray(Y, dtype=np.float64)
    if x.ndim != 2:
        raise ShapeError(f"Expected X with shape (n, p), got shape {x.shape}")
    vector = y.ndim == 1
    if vector:
        y = y[:, None]
    if y.ndim != 2 or y.shape[0] != x.shape[0]:
        raise ShapeError(f"Expected Y with shape ({x.shape[0]}, q) or ({x.shape[0]},), got "
                         f"shape {np.shape(Y)}")
    if not (np.all(np.isfinite(x)) and np.all(np.isfinite(y))):
        raise ShapeError("X and Y must be finite (no NaN or inf)")
    if x.shape[0] <= x.shape[1]:
        raise InsufficientDataError(
            f"{x.shape[0]} rows for {x.shape[1]} predictors: need more rows than predictors"
        )
    sw = None
    if sample_weight is not None:
        sw = np.asarray(sample_weight, dtype=np.float64)
        if sw.shape != (x.shape[0],):
            raise ShapeError(f"Expected sample_weight with shape ({x.shape[0]},), got shape "
                             f"{sw.shape}")
        if not np.all(np.isfinite(sw)) or np.any(sw < 0) or sw.sum() <= x.shape[1]:
            raise SpecError("sample_weight must be finite, >= 0 and sum to more than p")
    return x, y, sw, vector


def _solve_spd(g: FloatArray, b: FloatArray, what: str) -> FloatArray:
    try:
        return np.asarray(np.linalg.solve(g, b), dtype=np.float64)
    except np.linalg.LinAlgError as exc:
        raise InsufficientDataError(
            f"{what}: the design matrix is rank deficient (collinear predictors or a level "
            "with no rows)"
        ) from exc


def fit_least_squares(
    X: ArrayLike,
    Y: ArrayLike,
    *,
    sample_weight: ArrayLike | None = None,
    penalty: ArrayLike | None = None,
) -> FloatArray:
    """(Weighted, optionally ridge-penalised) least squares for all response columns at once.

    Parameters
    ----------
    X : array_like, shape (n, p)
    Y : array_like, shape (n, q) or (n,)
    sample_weight : array_like, shape (n,), optional
        Frequency-like weights (integer weights equal duplicated rows).
    penalty : array_like, shape (p,) or (q, p), optional
        Diagonal ridge penalty: minimises ``sum w r^2 + sum_j penalty_j b_j^2``
        (see :func:`ridge_penalty`), the same for every response column or one
        row per column; None or zeros: plain least squares.

    Returns
    -------
    ndarray, shape (p, q) (or (p,) for a 1-D Y)

    Examples
    --------
    Exact data give the exact coefficients, one column per response:

    >>> import numpy as np
    >>> from motionreg.regression import fit_least_squares
    >>> X = np.column_stack([np.ones(5), np.arange(5.0)])
    >>> Y = np.column_stack([1.0 + 2.0 * X[:, 1], -X[:, 1]])
    >>> fit_least_squares(X, Y).round(12).tolist()
    [[1.0, 0.0], [2.0, -1.0]]

    A ridge penalty shrinks the slope, never the intercept column:

    >>> from motionreg.regression import ridge_penalty
    >>> b = fit_least_squares(X, Y[:, 0], penalty=ridge_penalty(X, 1.0))
    >>> bool(0.0 < b[1] < 2.0)
    True
    """
    x, y, sw, vector = _check_xy(X, Y, sample_weight)
    if penalty is not None and np.any(np.asarray(penalty) > 0):
        pen = np.asarray(penalty, dtype=np.float64)
        p_, q_ = x.shape[1], y.shape[1]
        if pen.shape not in ((p_,), (q_, p_)):
            raise ShapeError(f"Expected penalty with shape ({p_},) or ({q_}, {p_}), got "
                             f"{pen.shape}")
        xw = x if sw is None else x * sw[:, None]
        xtx = xw.T @ x
        xty = xw.T @ y
        if pen.ndim == 1:
            b: FloatArray = _solve_spd((xtx + np.diag(pen))[None], xty[None],
                                       "ridge least squares")[0]
        else:
            g = np.repeat(xtx[None], q_, axis=0)
            g[:, np.arange(p_), np.arange(p_)] += pen
            b = _solve_spd(g, xty.T[:, :, None], "ridge least squares")[:, :, 0].T
        return b[:, 0] if vector else b
    if sw is None:
        coef, _, rank, _ = np.linalg.lstsq(x, y, rcond=None)
    else:
        r = np.sqrt(sw)
        coef, _, rank, _ = np.linalg.lstsq(x * r[:, None], y * r[:, None], rcond=None)
    if rank < x.shape[1]:
        raise InsufficientDataError(
            f"least squares: the design matrix has rank {rank} < p = {x.shape[1]} "
            "(collinear predictors or a level with no rows)"
        )
    out: FloatArray = np.asarray(coef, dtype=np.float64)
    return out[:, 0] if vector else out


def ridge_penalty(
    X: ArrayLike, alpha: float, *, sample_weight: ArrayLike | None = None
) -> FloatArray:
    """Scale-free diagonal ridge penalty for the columns of a design matrix.

    ``penalty_j = alpha * sum_i w_i (x_ij - mean_j)^2`` for a non-constant
    column and 0 for a constant one (the intercept is never shrunk). With
    ``alpha = 1`` each slope is penalised as much as its own spread, whatever
    the column's units; ``alpha -> inf`` gives the intercept-only fit.

    Returns
    -------
    ndarray, shape (p,)

    Examples
    --------
    The intercept is never penalised; a slope column is penalised by ``alpha`` times its
    spread (sum of squared deviations):

    >>> import numpy as np
    >>> from motionreg.regression import ridge_penalty
    >>> X = np.column_stack([np.ones(4), [0.0, 1.0, 2.0, 3.0]])
    >>> ridge_penalty(X, 0.5).tolist()
    [0.0, 2.5]
    """
    x = np.asarray(X, dtype=np.float64)
    w = np.ones(x.shape[0]) if sample_weight is None else np.asarray(sample_weight, float)
    mean = (w[:, None] * x).sum(0) / w.sum()
    ss = (w[:, None] * (x - mean) ** 2).sum(0)
    const = np.ptp(x, axis=0) <= 1e-12 * np.maximum(np.abs(x).max(axis=0), 1e-300)
    return np.asarray(np.where(const, 0.0, float(alpha) * ss), dtype=np.float64)


def _huber_psi(z: FloatArray, t: float) -> FloatArray:
    return np.clip(z, -t, t)


def _median_abs(r: FloatArray, sw: FloatArray | None) -> FloatArray:
    """Column medians of |r|; weighted so that integer weights equal repeated rows."""
    a = np.abs(r)
    if sw is None:
        return np.asarray(np.median(a, axis=0), dtype=np.float64)
    order = np.argsort(a, axis=0)
    srt = np.take_along_axis(a, order, axis=0)
    cw = np.cumsum(sw[order], axis=0)
    total = cw[-1]
    k_lo = np.floor((total - 1.0) / 2.0 + 1e-9)
    k_hi = np.floor(total / 2.0 + 1e-9)
    i_lo = np.argmax(cw > k_lo[None, :] + 1e-9, axis=0)
    i_hi = np.argmax(cw > k_hi[None, :] + 1e-9, axis=0)
    cols = np.arange(a.shape[1])
    return np.asarray(0.5 * (srt[i_lo, cols] + srt[i_hi, cols]), dtype=np.float64)


@dataclass(frozen=True)
class HuberResult:
    """Result of :func:`huber_irls`.

    Attributes
    ----------
    coef : ndarray, shape (p, q)
        Coefficients, one column per response column.
    scale : ndarray, shape (q,)
        Final robust scale of each column: MAD of the residuals / 0.6745.
    weights : ndarray, shape (n, q)
        Robust weights used in the last weighted least-squares solve.
    n_iter : ndarray of int, shape (q,)
        Iterations per column, counted as statsmodels does (the initial least
        squares fit is iteration 1).
    converged : ndarray of bool, shape (q,)
        Whether the change in deviance fell to ``tol`` before ``max_iter``.
    resid : ndarray, shape (n, q)
        Residuals Y - X coef.

    Examples
    --------
    >>> import numpy as np
    >>> from motionreg.regression import huber_irls
    >>> X = np.column_stack([np.ones(20), np.linspace(0.0, 1.0, 20)])
    >>> res = huber_irls(X, 2.0 * X[:, 1:] + 0.01 * np.sin(np.arange(20.0))[:, None])
    >>> res.coef.shape, res.weights.shape, bool(res.converged.all())
    ((2, 1), (20, 1), True)
    """

    coef: FloatArray
    scale: FloatArray
    weights: FloatArray
    n_iter: NDArray[np.int_]
    converged: NDArray[np.bool_]
    resid: FloatArray


def huber_irls(
    X: ArrayLike,
    Y: ArrayLike,
    *,
    t: float = 1.345,
    max_iter: int = 100,
    tol: float = 1e-8,
    sample_weight: ArrayLike | None = None,
    unit: Literal["column", "row"] = "column",
    groups: Sequence[slice] | None = None,
    penalty: ArrayLike | None = None,
) -> HuberResult:
    """Huber M-estimation by IRLS, vectorised across the response columns.

    Column by column this computes what statsmodels computes with
    ``RLM(y, X, M=HuberT(t)).fit(maxiter=max_iter, tol=tol)``: start from
    least squares; scale = median(|resid|) / 0.6745 re-estimated after every
    weighted solve; weights w = min(1, t / |resid / scale|); stop when the
    deviance ``sum(rho(resid / s2))`` changes by at most ``tol``, where s2 is
    the weighted residual variance ``sum(w resid**2) / (n - p)`` of that solve
    (statsmodels' exact criterion), or when ``max_iter`` iterations (the
    initial fit counting as one) are done. Converged columns leave the active
    set; each iteration forms all X' W_j X with one matrix product and solves
    them as one batch.

    Parameters
    ----------
    X : array_like, shape (n, p)
    Y : array_like, shape (n, q)
    t : float
        Huber threshold in units of the scale (1.345: 95 % efficiency).
    max_iter : int
    tol : float
    sample_weight : array_like, shape (n,), optional
        Multiplies the robust weights; the scale is then a weighted median,
        so integer weights equal duplicated rows.
    unit : {"column", "row"}
        "column": each response column gets its own weights (statsmodels'
        definition). "row": one weight per row and group of columns (see
        ``groups``), a motion being the outlying unit: with standardised
        residuals z_ij = r_ij / scale_j and d_i = sqrt(sum_{j in group} z_ij^2),
        w_i = min(1, c_g / d_i) where c_g = sqrt(chi2_{q_g}.ppf(P(|N(0,1)| <= t))),
        so a group of one column is exactly column-wise Huber.
    groups : sequence of slice, optional
        Column groups for ``unit="row"`` (default: all columns form one group).
    penalty : array_like, shape (p,) or (q, p), optional
        Diagonal ridge penalty added to every weighted normal equation, shared
        or one row per response column (see :func:`ridge_penalty`); None:
        unpenalised (statsmodels' estimator).

    Returns
    -------
    HuberResult

    Examples
    --------
    One gross outlier pulls least squares away; the Huber fit stays near the true line
    and gives the outlier a small weight:

    >>> import numpy as np
    >>> from motionreg.regression import fit_least_squares, huber_irls
    >>> x = np.linspace(0.0, 1.0, 21)
    >>> X = np.column_stack([np.ones_like(x), x])
    >>> y = 1.0 + 2.0 * x + 0.01 * np.sin(7.0 * x)
    >>> y[10] += 5.0
    >>> res = huber_irls(X, y[:, None])
    >>> res.coef[:, 0].round(2).tolist(), fit_least_squares(X, y).round(2).tolist()
    ([1.0, 2.0], [1.24, 2.0])
    >>> bool(res.weights[10, 0] < 0.05), bool(res.converged[0])
    (True, True)
    """
    x, y, sw, _ = _check_xy(X, Y, sample_weight)
    if not t > 0:
        raise SpecError(f"t must be > 0, got {t}")
    if max_iter < 1:
        raise SpecError(f"max_iter must be >= 1, got {max_iter}")
    if unit not in ("column", "row"):
        raise SpecError(f"unit must be 'column' or 'row', got {unit!r}")
    n, p = x.shape
    q = y.shape[1]
    pen = None if penalty is None else np.asarray(penalty, dtype=np.float64)
    if pen is not None and not np.any(pen > 0):
        pen = None
    if pen is not None:
        if pen.shape not in ((p,), (q, p)):
            raise ShapeError(f"Expected penalty with shape ({p},) or ({q}, {p}), got "
                             f"{pen.shape}")
        pen = np.ascontiguousarray(np.broadcast_to(pen, (q, p)))
    # group index of each column (row unit)
    if unit == "row":
        glist = list(groups) if groups is not None else [slice(0, q)]
        gid = np.full(q, -1, dtype=np.intp)
        for g, s in enumerate(glist):
            gid[s] = g
        if np.any(gid < 0):
            raise SpecError("groups must cover every column of Y")
        n_groups = len(glist)
        gsize = np.bincount(gid, minlength=n_groups)
        p0 = stats.norm.cdf(t) - stats.norm.cdf(-t)
        cthr = np.sqrt(stats.chi2.ppf(p0, gsize))
    else:
        gid = np.arange(q)
        n_groups = q
        cthr = np.array([])
    sw_ = np.ones(n) if sw is None else sw
    df_resid = sw_.sum() - p
    iu, ju = np.triu_indices(p)
    xx = np.ascontiguousarray(x[:, iu] * x[:, ju])  # (n, p(p+1)/2): X'WX needs only these
    unweighted = sw is None
    # transposed layout (columns of Y as rows); the active set is kept compacted
    yt = np.ascontiguousarray(y.T)

    def wls(wt: FloatArray, yy: FloatArray, pa: FloatArray | None) -> FloatArray:
        """Coefficients (a, p) of weighted least squares, weights wt (a, n), responses (a, n)."""
        a = wt.shape[0]
        g = np.empty((a, p, p))
        gu = wt @ xx
        g[:, iu, ju] = gu
        g[:, ju, iu] = gu
        if pa is not None:
            g[:, np.arange(p), np.arange(p)] += pa
        rhs = ((wt * yy) @ x)[:, :, None]
        return _solve_spd(g, rhs, "Huber IRLS")[:, :, 0]

    buf_a = np.empty((q, n))
    buf_c = np.empty((q, n))
    half = (n - 1) // 2, n // 2

    def deviance(rt: FloatArray, wt: FloatArray) -> FloatArray:
        na = rt.shape[0]
        a = np.multiply(wt, rt, out=buf_a[:na])
        s2 = np.einsum("an,an->a", a, rt) / df_resid
        with np.errstate(divide="ignore", invalid="ignore"):
            np.multiply(rt, (1.0 / s2)[:, None], out=a)
        np.abs(a, out=a)
        c = np.minimum(a, t, out=buf_c[:na])
        if unweighted:
            # sum of Huber rho = sum c^2 / 2 + t (sum a - sum c), with c = min(|z|, t)
            sc2 = np.einsum("an,an->a", c, c)
            return np.asarray(0.5 * sc2 + t * (a.sum(axis=1) - c.sum(axis=1)), dtype=np.float64)
        a -= 0.5 * c
        a *= c  # Huber rho: a^2/2 for a <= t, t a - t^2/2 beyond
        return np.asarray(a @ sw_, dtype=np.float64)

    def mad_scale(rt: FloatArray) -> FloatArray:
        if sw is not None:
            return _median_abs(rt.T, sw) / _MAD_C
        a = np.abs(rt, out=buf_a[: rt.shape[0]])
        a.partition(half, axis=1)
        return np.asarray(0.5 * (a[:, half[0]] + a[:, half[1]]) / _MAD_C, dtype=np.float64)

    coef_t = np.ascontiguousarray(fit_least_squares(x, y, sample_weight=sw, penalty=pen).T)
    resid_t = yt - coef_t @ x.T
    scale = mad_scale(resid_t)
    w_used = np.repeat(sw_[None, :], q, axis=0)
    dev = deviance(resid_t, w_used)
    n_iter = np.ones(q, dtype=np.intp)
    converged = np.zeros(q, dtype=bool)
    # statsmodels checks convergence only after the first reweighting
    active = np.arange(q) if max_iter > 1 else np.arange(0)
    ya = yt[active]
    ra = resid_t[active]
    sa = scale[active]
    da = dev[active]
    wa = w_used[active]
    ca = coef_t[active]

    def flush(sel: NDArray[np.bool_]) -> None:
        idx = active[sel]
        coef_t[idx] = ca[sel]
        resid_t[idx] = ra[sel]
        w_used[idx] = wa[sel]
        scale[idx] = sa[sel]
        dev[idx] = da[sel]

    while active.size:
        zs = sa == 0.0
        if zs.any():  # perfect fit: statsmodels stops there too
            flush(zs)
            converged[active[zs]] = True
            keep = ~zs
            active, ya, ra, sa, da, wa, ca = (
                active[keep], ya[keep], ra[keep], sa[keep], da[keep], wa[keep], ca[keep]
            )
            if not active.size:
                break
        z = np.abs(ra * (1.0 / sa)[:, None])
        if unit == "column":
            np.maximum(z, t, out=z)
            wa = np.divide(t, z, out=z)  # Huber weights min(1, t / |z|)
        else:
            ga = gid[active]
            ug, inv = np.unique(ga, return_inverse=True)
            d2 = np.zeros((ug.size, n))
            np.add.at(d2, inv, z * z)
            dn = np.sqrt(d2) / cthr[ug][:, None]
            wa = (1.0 / np.maximum(dn, 1.0))[inv]
        if not unweighted:
            wa = wa * sw_[None, :]
        ca = wls(wa, ya, None if pen is None else pen[active])
        ra = ya - ca @ x.T
        sa = mad_scale(ra)
        dprev = da
        da = deviance(ra, wa)
        n_iter[active] += 1
        ok = ~(np.abs(da - dprev) > tol)
        stop = ok | (n_iter[active] >= max_iter)
        if unit == "row":
            # a group stops only when all its columns do (they share weights)
            ga = gid[active]
            g_go = np.zeros(n_groups, dtype=bool)
            g_go[ga[~stop]] = True
            stop = ~g_go[ga]
        if stop.any():
            flush(stop)
            converged[active[stop]] = ok[stop]
            keep = ~stop
            active, ya, ra, sa, da, wa, ca = (
                active[keep], ya[keep], ra[keep], sa[keep], da[keep], wa[keep], ca[keep]
            )
    coef = np.ascontiguousarray(coef_t.T)
    resid = np.ascontiguousarray(resid_t.T)
    if sw is None:
        weights = np.ascontiguousarray(w_used.T)
    else:
        den = np.broadcast_to(sw_[:, None], (n, q))
        weights = np.divide(w_used.T, den, out=np.zeros((n, q)), where=den > 0)
    return HuberResult(
        coef=coef,
        scale=scale,
        weights=weights,
        n_iter=n_iter,
        converged=converged,
        resid=resid,
    )


def fit_huber(
    X: ArrayLike,
    Y: ArrayLike,
    *,
    t: float = 1.345,
    max_iter: int = 100,
    tol: float = 1e-8,
    sample_weight: ArrayLike | None = None,
    penalty: ArrayLike | None = None,
) -> FloatArray:
    """Huber-robust coefficients of every response column (see :func:`huber_irls`).

    Parameters
    ----------
    X : array_like, shape (n, p)
    Y : array_like, shape (n, q)
    t, max_iter, tol, sample_weight, penalty
        As in :func:`huber_irls`.

    Returns
    -------
    ndarray, shape (p, q)

    Examples
    --------
    >>> import numpy as np
    >>> from motionreg.regression import fit_huber
    >>> x = np.linspace(0.0, 1.0, 21)
    >>> X = np.column_stack([np.ones_like(x), x])
    >>> Y = np.column_stack([1.0 + 2.0 * x, 3.0 - x]) + 0.01 * np.cos(9.0 * x)[:, None]
    >>> Y[4, 1] = 50.0                                       # an outlier in column 1
    >>> fit_huber(X, Y).round(1).tolist()
    [[1.0, 3.0], [2.0, -1.0]]
    """
    return huber_irls(X, Y, t=t, max_iter=max_iter, tol=tol, sample_weight=sample_weight,
                      penalty=penalty).coef


def _huber_cov_root(
    resid: FloatArray, scale: FloatArray, t: float, n: float, p: int, sw: FloatArray
) -> FloatArray:
    """A root ``A`` (n x q) of the Huber fit's ``S = A' A``, Cov(vec B) = S kron (X'WX)^-1.

    Multivariate extension of statsmodels' H1 covariance (Huber 1973):
    S_jk = k_j k_k s_j s_k sum_i psi(z_ij) psi(z_ik) / (n - p) / (m_j m_k) with
    z = resid / s, m_j = mean psi'(z_ij), k_j = 1 + p / n var(psi') / m_j^2. Its
    diagonal equals statsmodels' ``RLMResults.bse ** 2 / diag((X'X)^-1)``. The
    root has one row per motion, so it is what model files store (rank <= n).
    """
    safe = np.where(scale > 0, scale, 1.0)
    z = resid / safe
    psi = _huber_psi(z, t)
    dpsi = (np.abs(z) <= t).astype(np.float64)
    wsum = sw.sum()
    m = (sw[:, None] * dpsi).sum(axis=0) / wsum
    var_d = (sw[:, None] * (dpsi - m) ** 2).sum(axis=0) / wsum
    m = np.where(m > 0, m, 1.0)
    k = 1.0 + p / n * var_d / m**2
    f = k * safe / m
    return np.asarray(np.sqrt(sw / (wsum - p))[:, None] * psi * f[None, :], dtype=np.float64)


# ---------------------------------------------------------------- estimator
def _as_bool_list(drop_ends: bool | Sequence[bool], k: int) -> list[bool]:
    if isinstance(drop_ends, bool | np.bool_):
        return [bool(drop_ends)] * k
    vals = list(drop_ends)
    if len(vals) != k:
        raise SpecError(f"drop_ends has {len(vals)} entries, expected one per response function "
                        f"({k})")
    return [bool(v) for v in vals]


class FunctionalRegression:
    """Functional linear model y_ik(t) = x_i' beta_k(t) + e_ik(t) for K response functions.

    Parameters
    ----------
    formula : str
        Right-hand side model formula (see :mod:`motionreg.design`).
    n_basis : int
        B-splines per response function before dropping ends (8 in the paper).
    order : int
        Spline order (4 = cubic).
    drop_ends : bool or sequence of bool
        Per response function (or for all): drop the two end B-splines so the
        curve is exactly 0 at t = 0 and t = 1 (hand v(t) and r(t)).
    robust : {"huber", None}
        Huber IRLS (the paper's choice) or plain least squares.
    unit : {"column", "row"}
        Robust weights per coefficient column, or one per motion and response
        function (the motion is the outlying unit; see :func:`huber_irls`).
    huber_t : float
        Huber threshold.
    alpha : float or sequence of float (one per response function), default 0
        Ridge shrinkage of the slopes toward the intercept-only fit (scale-free,
        see :func:`ridge_penalty`); 0 is the paper's unpenalised estimator. With
        alpha > 0 the standard errors and bands use (X'WX + P)^-1, P the mean
        penalty over the columns, in place of (X'WX)^-1 and are approximate.

    Attributes
    ----------
    design_ : Design
    bases_ : list of BSplineBasis, length K
    coef_ : ndarray, shape (p, total)
        B, all response functions' coefficients side by side.
    coef_slices_ : list of slice, length K
        Columns of coef_ belonging to each response function.
    residual_cov_ : ndarray, shape (total, total)
        Covariance of the coefficient residual vectors, E'WE / (sum w - p),
        with W the sample weights; use it to simulate realistic variability.
        Computed from ``residual_root_`` (n, total), ``residual_cov_ =
        residual_root_' residual_root_``, which is what model files store.
    coef_cov_factor_ : ndarray, shape (total, total)
        S with Cov(vec B) = S kron (X'WX)^-1 (Johnson and Wichern). Least
        squares: S = residual_cov_. Huber: the multivariate H1 sandwich of
        :func:`_huber_cov_root` (its diagonal equals statsmodels' RLM H1 bse);
        ``S = coef_cov_root_' coef_cov_root_``.
    xtx_inv_ : ndarray, shape (p, p)
        (X'WX)^-1.
    scale_ : ndarray, shape (total,)
        Robust (MAD) scale per column for Huber, residual standard deviation
        for least squares.
    n_iter_ : int
        Largest IRLS iteration count over the columns (1 for least squares).
    weights_ : ndarray, shape (n, total)
        Final robust weights (ones for least squares).
    df_resid_ : float
        sum of sample weights - p.

    Examples
    --------
    Curves that depend linearly on a predictor: the fitted model predicts a new row's
    curve, and the coefficient function of the predictor is the curve it adds per unit:

    >>> import numpy as np
    >>> import pandas as pd
    >>> from motionreg.regression import FunctionalRegression
    >>> t = np.linspace(0.0, 1.0, 40)
    >>> table = pd.DataFrame({"height_m": [1.5, 1.6, 1.7, 1.8, 1.9, 1.65]})
    >>> shape = np.sin(np.pi * t)                          # one response function, K = 1
    >>> curves = (table["height_m"].to_numpy()[:, None] * shape)[:, None, :]
    >>> model = FunctionalRegression("height_m", robust=None).fit(table, curves, t)
    >>> model.coef_.shape                                   # (intercept + slope, 8 B-splines)
    (2, 8)
    >>> pred = model.predict(pd.DataFrame({"height_m": [1.75]}), t)
    >>> pred.shape
    (1, 1, 40)
    >>> float(np.max(np.abs(pred[0, 0] - 1.75 * shape))) < 1e-3
    True
    >>> beta = model.beta(t)                                # (2, K, n_t): intercept, slope
    >>> float(np.max(np.abs(beta[1, 0] - shape))) < 1e-3
    True
    """

    def __init__(
        self,
        formula: str,
        *,
        n_basis: int = 8,
        order: int = 4,
        drop_ends: bool | Sequence[bool] = False,
        robust: Literal["huber"] | None = "huber",
        unit: Literal["column", "row"] = "column",
        huber_t: float = 1.345,
        alpha: float | Sequence[float] = 0.0,
    ) -> None:
        self.alpha = alpha
        self.formula = formula
        self.n_basis = n_basis
        self.order = order
        self.drop_ends = drop_ends
        self.robust = robust
        self.unit = unit
        self.huber_t = huber_t

    # ------------------------------------------------------------ fitting
    def curve_coefficients(
        self, curves: Any, t: Any, n: int
    ) -> tuple[FloatArray, list[BSplineBasis], list[slice]]:
        """Basis coefficients (n, total) of the response curves."""
        if isinstance(curves, np.ndarray):
            arr = np.asarray(curves, dtype=np.float64)
            if arr.ndim != 3 or arr.shape[0] != n:
                raise ShapeError(
                    f"Expected curves with shape ({n}, K, n_t) (one row per table row), got "
                    f"shape {arr.shape}"
                )
            k = arr.shape[1]
            n_t = arr.shape[2]
            if t is None:
                tt = np.linspace(0.0, 1.0, n_t)
            else:
                tt = np.asarray(t, dtype=np.float64)
                if tt.shape != (n_t,):
                    raise ShapeError(f"Expected t with shape ({n_t},), got shape {tt.shape}")
            yk = arr
            tk: FloatArray = tt
        else:
            seq = list(curves)
            if len(seq) != n:
                raise ShapeError(f"Expected {n} curve arrays (one per table row), got {len(seq)}")
            mats = [np.asarray(c, dtype=np.float64) for c in seq]
            if not mats or mats[0].ndim != 2:
                raise ShapeError("Expected each motion's curves with shape (K, n_i)")
            k = mats[0].shape[0]
            for i, c in enumerate(mats):
                if c.ndim != 2 or c.shape[0] != k:
                    raise ShapeError(
                        f"motion {i}: expected curves with shape ({k}, n_i), got shape {c.shape}"
                    )
            if t is None:
                times = [np.linspace(0.0, 1.0, c.shape[1]) for c in mats]
            else:
                times = [np.asarray(ti, dtype=np.float64) for ti in t]
                if len(times) != n:
                    raise ShapeError(f"Expected {n} time arrays, got {len(times)}")
            n_max = max(c.shape[1] for c in mats)
            yk = np.full((n, k, n_max), np.nan)
            tpad = np.full((n, n_max), np.nan)
            for i, (c, ti) in enumerate(zip(mats, times, strict=True)):
                if ti.shape != (c.shape[1],):
                    raise ShapeError(
                        f"motion {i}: expected t with shape ({c.shape[1]},), got {ti.shape}"
                    )
                yk[i, :, : c.shape[1]] = c
                tpad[i, : c.shape[1]] = ti
            tk = np.broadcast_to(tpad[:, None, :], yk.shape)
        drops = _as_bool_list(self.drop_ends, k)
        bases = [BSplineBasis(self.n_basis, self.order, (0.0, 1.0), d) for d in drops]
        slices: list[slice] = []
        start = 0
        for b in bases:
            slices.append(slice(start, start + b.n_functions))
            start += b.n_functions
        coef = np.empty((n, start))
        for drop in (False, True):
            ks = [j for j, d in enumerate(drops) if d == drop]
            if not ks:
                continue
            b = bases[ks[0]]
            tsel = tk if tk.ndim == 1 else tk[:, ks, :]
            try:
                c = b.fit(tsel, yk[:, ks, :])
            except InsufficientDataError as exc:
                raise InsufficientDataError(
                    f"{exc} [index = (motion, position among the response functions with "
                    f"drop_ends={drop}: {ks})]"
                ) from exc
            for pos, j in enumerate(ks):
                coef[:, slices[j]] = c[:, pos, :]
        return coef, bases, slices

    def fit(
        self,
        table: pd.DataFrame,
        curves: Any,
        t: Any = None,
        sample_weight: ArrayLike | None = None,
    ) -> FunctionalRegression:
        """Fit the model.

        Parameters
        ----------
        table : pandas.DataFrame, shape (n, n_columns)
            Predictors of each motion.
        curves : ndarray, shape (n, K, n_t), or sequence of n arrays (K, n_i)
            Response curves in normalised time, NaN for gaps.
        t : array_like, shape (n_t,), or sequence of n arrays (n_i,), optional
            Normalised sample times (default: uniform on [0, 1]).
        sample_weight : array_like, shape (n,), optional

        Returns
        -------
        self
        """
        if self.robust not in ("huber", None):
            raise SpecError(f"robust must be 'huber' or None, got {self.robust!r}")
        if self.unit not in ("column", "row"):
            raise SpecError(f"unit must be 'column' or 'row', got {self.unit!r}")
        design = Design.from_formula(self.formula, table)
        x = design.transform_rows(
            {v: table[v].to_numpy() for v in design.variables}, n_rows=len(table)
        )
        n, p = x.shape
        ycoef, bases, slices = self.curve_coefficients(curves, t, n)
        sw = None if sample_weight is None else np.asarray(sample_weight, dtype=np.float64)
        sw_ = np.ones(n) if sw is None else sw
        alphas = np.broadcast_to(np.asarray(self.alpha, dtype=np.float64), (len(bases),))
        if not (np.all(alphas >= 0) and np.all(np.isfinite(alphas))):
            raise SpecError(f"alpha must be finite numbers >= 0 (one, or one per response "
                            f"function: {len(bases)}), got {self.alpha!r}")
        pen: FloatArray | None = None
        if np.any(alphas > 0):
            unit_pen = ridge_penalty(x, 1.0, sample_weight=sw)
            pen = np.zeros((ycoef.shape[1], p))
            for a_k, sl in zip(alphas, slices, strict=True):
                pen[sl] = a_k * unit_pen
        self.penalty_ = np.zeros(p) if pen is None else pen.mean(axis=0)
        if self.robust == "huber":
            res = huber_irls(
                x, ycoef, t=self.huber_t, sample_weight=sw, unit=self.unit, groups=slices,
                penalty=pen,
            )
            coef = res.coef
            resid = res.resid
            self.scale_ = res.scale
            self.n_iter_ = int(res.n_iter.max())
            self.weights_ = res.weights
            self.converged_ = bool(res.converged.all())
        else:
            coef = fit_least_squares(x, ycoef, sample_weight=sw, penalty=pen)
            resid = ycoef - x @ coef
            self.n_iter_ = 1
            self.weights_ = np.ones_like(ycoef)
            self.converged_ = True
        df = float(sw_.sum() - p)
        self.residual_root_ = np.sqrt(sw_ / df)[:, None] * resid
        xtx = (x * sw_[:, None]).T @ x + np.diag(self.penalty_)
        self.xtx_inv_ = np.linalg.inv(xtx)
        if self.robust == "huber":
            self.coef_cov_root_ = _huber_cov_root(resid, self.scale_, self.huber_t,
                                                  float(sw_.sum()), p, sw_)
        else:
            self.scale_ = np.sqrt((self.residual_root_**2).sum(axis=0))
            self.coef_cov_root_ = self.residual_root_
        self._full_cov: dict[str, FloatArray] = {}
        self.design_ = design
        self.bases_ = bases
        self.coef_ = coef
        self.coef_slices_ = slices
        self.df_resid_ = df
        self.n_features_in_ = p
        self._cache: dict[bytes, FloatArray] = {}
        self._last_t: object = None
        return self

    # ------------------------------------------------------------ prediction
    def _check_fitted(self) -> None:
        if not hasattr(self, "coef_"):
            raise NotFittedError(
                "this FunctionalRegression is not fitted yet: call fit first"
            )

    def _psi(self, t: ArrayLike) -> list[FloatArray]:
        tt = np.asarray(t, dtype=np.float64)
        if tt.ndim != 1:
            raise ShapeError(f"Expected t with shape (n_t,), got shape {tt.shape}")
        return [b.evaluate(tt) for b in self.bases_]

    def _beta_flat(self, t: ArrayLike) -> FloatArray:
        """beta(t) flattened to (p, K * n_t), cached for the last few grids."""
        last = self._cache.get(b"__last__")
        if last is not None and t is self._last_t:
            return last
        tt = np.ascontiguousarray(t, dtype=np.float64)
        key = tt.tobytes()
        cached = self._cache.get(key)
        if cached is None:
            cached = np.ascontiguousarray(self.beta(tt).reshape(self.coef_.shape[0], -1))
            if len(self._cache) > 8:
                self._cache.clear()
            self._cache[key] = cached
        if isinstance(t, np.ndarray) and not t.flags.writeable:
            # identity shortcut only for read-only grids (cannot change behind our back)
            self._last_t = t
            self._cache[b"__last__"] = cached
        return cached

    @property
    def n_functions(self) -> int:
        """K, the number of response functions."""
        self._check_fitted()
        return len(self.bases_)

    def predict_coefficients(self, table: pd.DataFrame) -> FloatArray:
        """Predicted basis coefficients X0 B, shape (n_rows, total)."""
        self._check_fitted()
        return np.asarray(self.design_.transform(table) @ self.coef_, dtype=np.float64)

    def predict(self, table: pd.DataFrame, t: ArrayLike) -> FloatArray:
        """Predicted mean curves (formulaic design path).

        Parameters
        ----------
        table : pandas.DataFrame, shape (n_rows, n_columns)
        t : array_like, shape (n_t,)
            Normalised times.

        Returns
        -------
        ndarray, shape (n_rows, K, n_t)
        """
        self._check_fitted()
        return self.predict_from_design(self.design_.transform(table), t)

    def predict_rows(self, rows: Mapping[str, ArrayLike], t: ArrayLike) -> FloatArray:
        """Predicted mean curves from a mapping of columns (fast design path).

        Parameters
        ----------
        rows : mapping of str to scalar or array_like, shape (n_rows,)
        t : array_like, shape (n_t,)

        Returns
        -------
        ndarray, shape (n_rows, K, n_t)
        """
        self._check_fitted()
        return self.predict_from_design(self.design_.transform_rows(rows), t)

    def predict_from_design(self, X: ArrayLike, t: ArrayLike) -> FloatArray:
        """Predicted mean curves from a ready design matrix X (n_rows, p)."""
        self._check_fitted()
        x = np.asarray(X, dtype=np.float64)
        bf = self._beta_flat(t)
        if x.ndim != 2 or x.shape[1] != bf.shape[0]:
            raise ShapeError(f"Expected X with shape (n_rows, {bf.shape[0]}), got {x.shape}")
        return np.asarray((x @ bf).reshape(x.shape[0], len(self.bases_), -1), dtype=np.float64)

    def beta(self, t: ArrayLike) -> FloatArray:
        """Coefficient functions beta_jk(t), shape (p, K, n_t)."""
        self._check_fitted()
        psis = self._psi(t)
        return np.stack(
            [self.coef_[:, s] @ psi.T for s, psi in zip(self.coef_slices_, psis, strict=True)],
            axis=1,
        )

    def _cov(self, which: str) -> FloatArray:
        cache = self.__dict__.setdefault("_full_cov", {})
        if which not in cache:
            root = self.residual_root_ if which == "residual" else self.coef_cov_root_
            cache[which] = np.asarray(root.T @ root, dtype=np.float64)
        out: FloatArray = cache[which]
        return out

    @property
    def residual_cov_(self) -> FloatArray:
        """Covariance of the coefficient residual vectors (total, total); see the class."""
        self._check_fitted()
        return self._cov("residual")

    @property
    def coef_cov_factor_(self) -> FloatArray:
        """S of Cov(vec B) = S kron (X'WX)^-1, (total, total); see the class."""
        self._check_fitted()
        return self._cov("coef")

    def _curve_var(self, t: ArrayLike, which: str) -> FloatArray:
        """psi_k(t)' S_kk psi_k(t) for each response function, shape (K, n_t).

        ``which``: ``"residual"`` (S = residual_cov_) or ``"coef"`` (coef_cov_factor_);
        only the diagonal blocks S_kk are formed (from the roots, or the full
        matrix of an old model file).
        """
        psis = self._psi(t)
        full: FloatArray | None = self.__dict__.get("_full_cov", {}).get(which)
        if full is None:
            root = self.residual_root_ if which == "residual" else self.coef_cov_root_
            blocks = [root[:, s].T @ root[:, s] for s in self.coef_slices_]
        else:
            blocks = [full[s, s] for s in self.coef_slices_]
        out = [np.einsum("ti,ij,tj->t", psi, blk, psi)
               for blk, psi in zip(blocks, psis, strict=True)]
        res: FloatArray = np.maximum(np.stack(out), 0.0)
        return res

    def beta_se(self, t: ArrayLike) -> FloatArray:
        """Pointwise standard errors of beta_jk(t), shape (p, K, n_t).

        Var(beta_jk(t)) = [(X'X)^-1]_jj psi_k(t)' S_kk psi_k(t) from
        Cov(vec B) = S kron (X'X)^-1.
        """
        self._check_fitted()
        v = self._curve_var(t, "coef")
        return np.sqrt(np.diag(self.xtx_inv_)[:, None, None] * v[None])

    def _crit(self, alpha: float) -> float:
        if not 0.0 < alpha < 1.0:
            raise SpecError(f"alpha must be in (0, 1), got {alpha}")
        return float(stats.t.ppf(1.0 - alpha / 2.0, self.df_resid_))

    def beta_band(self, t: ArrayLike, alpha: float = 0.05) -> tuple[FloatArray, FloatArray]:
        """Pointwise (1 - alpha) confidence band of beta(t): (lower, upper), each (p, K, n_t).

        Student t quantile with n - p degrees of freedom.
        """
        self._check_fitted()
        c = self._crit(alpha)
        b = self.beta(t)
        se = self.beta_se(t)
        return b - c * se, b + c * se

    def _x0_quad(self, table: pd.DataFrame) -> tuple[FloatArray, FloatArray]:
        x0 = self.design_.transform(table)
        h = np.einsum("ni,ij,nj->n", x0, self.xtx_inv_, x0)
        return x0, h

    def mean_band(
        self, table: pd.DataFrame, t: ArrayLike, alpha: float = 0.05
    ) -> tuple[FloatArray, FloatArray]:
        """Pointwise band for the mean curve x0' B psi(t): (lower, upper), each (n_rows, K, n_t)."""
        self._check_fitted()
        c = self._crit(alpha)
        x0, h = self._x0_quad(table)
        mean = self.predict_from_design(x0, t)
        se = np.sqrt(h[:, None, None] * self._curve_var(t, "coef")[None])
        return mean - c * se, mean + c * se

    def prediction_band(
        self, table: pd.DataFrame, t: ArrayLike, alpha: float = 0.05
    ) -> tuple[FloatArray, FloatArray]:
        """Pointwise band for a new curve: mean variance plus residual curve variance.

        The residual curve variance is psi_k(t)' residual_cov_kk psi_k(t)
        (the variability of the smoothed curves; measurement noise around the
        spline is not included). Returns (lower, upper), each (n_rows, K, n_t).
        """
        self._check_fitted()
        c = self._crit(alpha)
        x0, h = self._x0_quad(table)
        mean = self.predict_from_design(x0, t)
        var = h[:, None, None] * self._curve_var(t, "coef")[None] + (
            self._curve_var(t, "residual")[None]
        )
        se = np.sqrt(var)
        return mean - c * se, mean + c * se

    # ------------------------------------------------------------ state
    def get_state(self) -> tuple[dict[str, Any], dict[str, FloatArray]]:
        """(JSON-able dict, arrays) to save as JSON + npz; see :meth:`from_state`."""
        self._check_fitted()
        js: dict[str, Any] = {
            "type": "FunctionalRegression",
            "version": 1,
            "params": {
                "formula": self.formula,
                "n_basis": int(self.n_basis),
                "order": int(self.order),
                "drop_ends": [b.drop_ends for b in self.bases_],
                "robust": self.robust,
                "unit": self.unit,
                "huber_t": float(self.huber_t),
                "alpha": np.broadcast_to(np.asarray(self.alpha, float),
                                         (len(self.bases_),)).tolist(),
            },
            "design": self.design_.to_dict(),
            "bases": [b.to_dict() for b in self.bases_],
            "coef_slices": [[s.start, s.stop] for s in self.coef_slices_],
            "n_iter": int(self.n_iter_),
            "df_resid": float(self.df_resid_),
            "converged": bool(self.converged_),
        }
        arrays = {
            "coef": self.coef_,
            "residual_root": self.residual_root_,
            "coef_cov_root": self.coef_cov_root_,
            "xtx_inv": self.xtx_inv_,
            "scale": self.scale_,
        }
        return js, {k: np.array(v, dtype=np.float64) for k, v in arrays.items()}

    @classmethod
    def from_state(
        cls, state: Mapping[str, Any], arrays: Mapping[str, ArrayLike]
    ) -> FunctionalRegression:
        """Rebuild a fitted model from :meth:`get_state` output."""
        if state.get("type") != "FunctionalRegression":
            raise SpecError(
                f"Expected a state with type 'FunctionalRegression', got {state.get('type')!r}"
            )
        try:
            prm = state["params"]
            model = cls(
                prm["formula"],
                n_basis=int(prm["n_basis"]),
                order=int(prm["order"]),
                drop_ends=[bool(v) for v in prm["drop_ends"]],
                robust=prm["robust"],
                unit=prm["unit"],
                huber_t=float(prm["huber_t"]),
                alpha=[float(a) for a in prm.get("alpha", [0.0])],
            )
            model.design_ = Design.from_dict(state["design"])
            model.bases_ = [BSplineBasis.from_dict(b) for b in state["bases"]]
            model.coef_slices_ = [slice(int(a), int(b)) for a, b in state["coef_slices"]]
            model.n_iter_ = int(state["n_iter"])
            model.df_resid_ = float(state["df_resid"])
            model.converged_ = bool(state["converged"])
            model.coef_ = np.asarray(arrays["coef"], dtype=np.float64)
            model._full_cov = {}
            if "residual_root" in arrays:
                model.residual_root_ = np.asarray(arrays["residual_root"], dtype=np.float64)
                model.coef_cov_root_ = np.asarray(arrays["coef_cov_root"], dtype=np.float64)
            else:  # model files before version 3 hold the full matrices
                model._full_cov = {
                    "residual": np.asarray(arrays["residual_cov"], dtype=np.float64),
                    "coef": np.asarray(arrays["coef_cov_factor"], dtype=np.float64)}
            model.xtx_inv_ = np.asarray(arrays["xtx_inv"], dtype=np.float64)
            model.scale_ = np.asarray(arrays["scale"], dtype=np.float64)
        except KeyError as exc:
            raise SpecError(f"FunctionalRegression state lacks {exc}") from exc
        p = model.design_.n_columns
        total = model.coef_slices_[-1].stop if model.coef_slices_ else 0
        if model.coef_.shape != (p, total):
            raise ShapeError(f"Expected coef with shape ({p}, {total}), got {model.coef_.shape}")
        if len(model.bases_) != len(model.coef_slices_):
            raise ShapeError("bases and coef_slices differ in length")
        model.n_features_in_ = p
        model._cache = {}
        model._last_t = None
        return model

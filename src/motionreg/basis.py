"""Clamped uniform B-spline bases: evaluate, integrate and fit many curves at once.

Each response curve y_i(t), t in the basis domain (normalised time [0, 1] by
default), is represented by the least-squares coefficients of ``n_functions``
B-splines (Faraway 2003, "Functional Regression Analysis").
"""

from __future__ import annotations

import functools
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.interpolate import BSpline

from .errors import InsufficientDataError, ShapeError, SpecError

__all__ = ["BSplineBasis"]

FloatArray = NDArray[np.float64]

#: curves handled per batched QR in :meth:`BSplineBasis.fit` (bounds memory)
_CHUNK = 16384
#: relative size of an R diagonal below which a curve's system is rank deficient
_RANK_TOL = 1e-9


@functools.lru_cache(maxsize=64)
def _splines(
    n_basis: int, order: int, lo: float, hi: float
) -> tuple[BSpline, dict[int, BSpline], BSpline]:
    """The vector-valued spline whose j-th component is basis function j, plus derivatives."""
    n_interior = n_basis - order
    inner = np.linspace(lo, hi, n_interior + 2)
    knots = np.concatenate([np.full(order - 1, lo), inner, np.full(order - 1, hi)])
    spline = BSpline(knots, np.eye(n_basis), order - 1, extrapolate=True)
    return spline, {}, spline.antiderivative()


@dataclass(frozen=True)
class BSplineBasis:
    """Clamped B-spline basis with uniform interior knots.

    Parameters
    ----------
    n_basis : int
        Number of B-splines before dropping ends (m = 8 in the paper).
    order : int
        Spline order (degree + 1); 4 is cubic.
    domain : tuple of float
        (start, end) of the domain, normalised time by default.
    drop_ends : bool
        Drop the first and last B-spline (the only ones non-zero at the domain
        ends), so every curve of the basis is exactly 0 at both ends. Used for
        the axial velocity v(t) and radial deviation r(t) of a hand path.

    Notes
    -----
    Knots: ``order`` repeated knots at each end and ``n_basis - order``
    uniformly spaced interior knots. Outside the domain the end polynomial
    pieces are extended (no error), so callers should stay inside it.

    Examples
    --------
    A cubic basis of 8 functions reproduces a cubic exactly, and the coefficients of
    many curves are fitted at once:

    >>> import numpy as np
    >>> from motionreg.basis import BSplineBasis
    >>> basis = BSplineBasis(8)
    >>> t = np.linspace(0.0, 1.0, 50)
    >>> y = np.stack([t**3, np.sin(np.pi * t)])          # two curves, shape (2, 50)
    >>> coef = basis.fit(t, y)
    >>> coef.shape
    (2, 8)
    >>> bool(np.allclose(basis.curves(coef, t)[0], t**3))
    True

    With ``drop_ends`` every curve of the basis is 0 at both ends:

    >>> inner = BSplineBasis(8, drop_ends=True)
    >>> inner.n_functions, inner.curves(np.ones(6), [0.0, 1.0]).tolist()
    (6, [0.0, 0.0])
    """

    n_basis: int = 8
    order: int = 4
    domain: tuple[float, float] = (0.0, 1.0)
    drop_ends: bool = False

    def __post_init__(self) -> None:
        if isinstance(self.n_basis, bool) or not isinstance(self.n_basis, int | np.integer):
            raise SpecError(f"n_basis must be an int, got {self.n_basis!r}")
        if isinstance(self.order, bool) or not isinstance(self.order, int | np.integer):
            raise SpecError(f"order must be an int, got {self.order!r}")
        if self.order < 1:
            raise SpecError(f"order must be >= 1, got {self.order}")
        if self.n_basis < self.order:
            raise SpecError(
                f"n_basis must be >= order ({self.order}) for a clamped basis, got {self.n_basis}"
            )
        dom = tuple(float(v) for v in self.domain)
        if len(dom) != 2 or not (np.isfinite(dom).all() and dom[0] < dom[1]):
            raise SpecError(f"domain must be (start, end) with start < end, got {self.domain!r}")
        if self.drop_ends and self.n_basis < 3:
            raise SpecError(f"drop_ends needs n_basis >= 3, got {self.n_basis}")
        object.__setattr__(self, "n_basis", int(self.n_basis))
        object.__setattr__(self, "order", int(self.order))
        object.__setattr__(self, "domain", (dom[0], dom[1]))
        object.__setattr__(self, "drop_ends", bool(self.drop_ends))

    # ------------------------------------------------------------------ basics
    @property
    def n_functions(self) -> int:
        """Number of basis functions actually used (n_basis - 2 when drop_ends)."""
        return self.n_basis - 2 if self.drop_ends else self.n_basis

    @property
    def knots(self) -> FloatArray:
        """Full knot vector, shape (n_basis + order,)."""
        return np.asarray(self._spline()[0].t, dtype=np.float64)

    def _spline(self) -> tuple[BSpline, dict[int, BSpline], BSpline]:
        return _splines(self.n_basis, self.order, self.domain[0], self.domain[1])

    def _cols(self, full: FloatArray) -> FloatArray:
        return full[..., 1:-1] if self.drop_ends else full

    def _check_t(self, t: ArrayLike) -> FloatArray:
        arr = np.asarray(t, dtype=np.float64)
        if arr.ndim != 1:
            raise ShapeError(f"Expected t with shape (n_points,), got shape {arr.shape}")
        return arr

    def evaluate(self, t: ArrayLike, derivative: int = 0) -> FloatArray:
        """Basis functions (or a derivative of them) at the points t.

        Parameters
        ----------
        t : array_like, shape (n_points,)
            Points in the domain.
        derivative : int
            Order of the derivative (0 = values).

        Returns
        -------
        ndarray, shape (n_points, n_functions)
        """
        tt = self._check_t(t)
        if derivative < 0:
            raise SpecError(f"derivative must be >= 0, got {derivative}")
        spline, derivs, _ = self._spline()
        if derivative == 0:
            values = spline(tt)
        else:
            if derivative not in derivs:
                derivs[derivative] = spline.derivative(derivative)
            values = derivs[derivative](tt)
        return self._cols(np.asarray(values, dtype=np.float64))

    def integral(self, t: ArrayLike) -> FloatArray:
        """Antiderivatives of the basis functions from the domain start.

        Parameters
        ----------
        t : array_like, shape (n_points,)

        Returns
        -------
        ndarray, shape (n_points, n_functions)
            ``[j-th column] = integral from domain[0] to t of Psi_j(s) ds``.
        """
        tt = self._check_t(t)
        anti = self._spline()[2]
        vals = np.asarray(anti(tt), dtype=np.float64) - np.asarray(
            anti(np.array([self.domain[0]])), dtype=np.float64
        )
        return self._cols(vals)

    def curves(self, coef: ArrayLike, t: ArrayLike) -> FloatArray:
        """Curves from coefficients.

        Parameters
        ----------
        coef : array_like, shape (..., n_functions)
        t : array_like, shape (n_points,)

        Returns
        -------
        ndarray, shape (..., n_points)
        """
        c = np.asarray(coef, dtype=np.float64)
        if c.ndim < 1 or c.shape[-1] != self.n_functions:
            raise ShapeError(
                f"Expected coef with shape (..., {self.n_functions}), got shape {c.shape}"
            )
        return np.asarray(c @ self.evaluate(t).T, dtype=np.float64)

    # --------------------------------------------------------------------- fit
    def fit(self, t: ArrayLike, y: ArrayLike) -> FloatArray:
        """Least-squares coefficients of many curves at once.

        Parameters
        ----------
        t : array_like, shape (n_points,) or the shape of y
            Sample times: shared by all curves, or one row per curve. NaN in t
            marks an unobserved sample.
        y : array_like, shape (..., n_points)
            Sampled curves; NaN marks an unobserved sample (gap).

        Returns
        -------
        ndarray, shape (..., n_functions)

        Raises
        ------
        InsufficientDataError
            A curve has fewer observed samples than basis functions, or its
            observed samples leave some basis function undetermined.
        """
        yy = np.asarray(y, dtype=np.float64)
        tt = np.asarray(t, dtype=np.float64)
        if yy.ndim < 1:
            raise ShapeError(f"Expected y with shape (..., n_points), got shape {yy.shape}")
        n_pts = yy.shape[-1]
        batch = yy.shape[:-1]
        shared = tt.ndim == 1
        if shared and tt.shape != (n_pts,):
            raise ShapeError(
                f"Expected t with shape ({n_pts},) or {yy.shape} (one row per curve), "
                f"got shape {tt.shape}"
            )
        if not shared and tt.shape != yy.shape:
            raise ShapeError(
                f"Expected t with shape ({n_pts},) or {yy.shape} (one row per curve), "
                f"got shape {tt.shape}"
            )
        m = self.n_functions
        y2 = yy.reshape(-1, n_pts)
        n_curves = y2.shape[0]
        out = np.empty((n_curves, m), dtype=np.float64)
        if n_curves == 0:
            return out.reshape((*batch, m))
        if shared:
            t_ok = np.isfinite(tt)
            psi = self.evaluate(np.where(t_ok, tt, self.domain[0]))
            psi[~t_ok] = 0.0
            observed = np.isfinite(y2) & t_ok[None, :]
            if observed.all():
                q, r = np.linalg.qr(psi)
                self._check_rank(r[None], np.array([0]), batch, n_pts)
                out[:] = np.linalg.solve(r, q.T @ y2.T).T
                return out.reshape((*batch, m))
            t2 = None
        else:
            t2 = tt.reshape(-1, n_pts)
            observed = np.isfinite(y2) & np.isfinite(t2)
        counts = observed.sum(axis=1)
        few = np.flatnonzero(counts < m)
        if few.size:
            i = int(few[0])
            raise InsufficientDataError(
                f"curve {self._index(i, batch)} has {int(counts[i])} observed samples, "
                f"expected at least {m} (the number of basis functions); "
                f"{few.size} curve(s) have too few"
            )
        todo = np.arange(n_curves)
        if t2 is not None and len(batch) >= 2 and batch[-1] > 1:
            # Curves of one motion (the last batch axis) usually share their times and
            # gaps: one QR per motion serves them all.
            k = batch[-1]
            obs3 = observed.reshape(-1, k, n_pts)
            t3 = t2.reshape(-1, k, n_pts)
            t_first = np.where(obs3[:, :1], t3[:, :1], 0.0)
            same = ((obs3 == obs3[:, :1]).all(axis=(1, 2))
                    & (np.where(obs3, t3, 0.0) == t_first).all(axis=(1, 2)))
            groups = np.flatnonzero(same)
            y3 = y2.reshape(-1, k, n_pts)
            for start in range(0, groups.size, _CHUNK):
                g = groups[start:start + _CHUNK]
                obs = obs3[g, 0]
                tc = np.where(obs, t3[g, 0], self.domain[0])
                a = self.evaluate(tc.ravel()).reshape(g.size, n_pts, m)
                a *= obs[:, :, None]
                b = np.where(obs[:, None, :], y3[g], 0.0)  # (g, k, n_pts)
                q, r = np.linalg.qr(a)
                self._check_rank(r, g * k, batch, n_pts)
                qtb = np.einsum("cnm,ckn->cmk", q, b)
                out.reshape(-1, k, m)[g] = np.linalg.solve(r, qtb).transpose(0, 2, 1)
            todo = (np.flatnonzero(~same)[:, None] * k + np.arange(k)[None, :]).ravel()
        for start in range(0, todo.size, _CHUNK):
            sl = todo[start:start + _CHUNK]
            obs = observed[sl]
            if t2 is None:
                a = psi[None, :, :] * obs[:, :, None]
            else:
                tc = np.where(obs, t2[sl], self.domain[0])
                a = self.evaluate(tc.ravel()).reshape(tc.shape[0], n_pts, m)
                a *= obs[:, :, None]
            b = np.where(obs, y2[sl], 0.0)
            q, r = np.linalg.qr(a)
            self._check_rank(r, sl, batch, n_pts)
            qtb = np.einsum("cnm,cn->cm", q, b)
            out[sl] = np.linalg.solve(r, qtb[:, :, None])[:, :, 0]
        return out.reshape((*batch, m))

    @staticmethod
    def _index(i: int, batch: tuple[int, ...]) -> str:
        if len(batch) == 0:
            return "0"
        idx = np.unravel_index(i, batch)
        return str(tuple(int(v) for v in idx)) if len(batch) > 1 else str(int(idx[0]))

    def _check_rank(
        self, r: FloatArray, ids: NDArray[np.int_], batch: tuple[int, ...], n_pts: int
    ) -> None:
        diag = np.abs(np.diagonal(r, axis1=-2, axis2=-1))
        scale = diag.max(axis=-1, keepdims=True)
        bad = (diag <= _RANK_TOL * np.maximum(scale, 1e-300)).any(axis=-1)
        if bad.any():
            k = int(np.flatnonzero(bad)[0])
            j = int(np.flatnonzero(diag[k] <= _RANK_TOL * max(float(scale[k, 0]), 1e-300))[0])
            raise InsufficientDataError(
                f"curve {self._index(int(ids[k]), batch)}: its observed samples do not "
                f"determine all {self.n_functions} basis functions (rank deficient near "
                f"basis function {j}; a gap covers its support?)"
            )

    # ------------------------------------------------------------- serialise
    def to_dict(self) -> dict[str, Any]:
        """JSON-able description; :meth:`from_dict` inverts it."""
        return {
            "type": "BSplineBasis",
            "n_basis": self.n_basis,
            "order": self.order,
            "domain": [self.domain[0], self.domain[1]],
            "drop_ends": self.drop_ends,
        }

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> BSplineBasis:
        """Rebuild a basis from :meth:`to_dict` output."""
        if d.get("type") != "BSplineBasis":
            raise SpecError(f"Expected a dict with type 'BSplineBasis', got type {d.get('type')!r}")
        try:
            dom = d["domain"]
            return cls(
                n_basis=int(d["n_basis"]),
                order=int(d["order"]),
                domain=(float(dom[0]), float(dom[1])),
                drop_ends=bool(d["drop_ends"]),
            )
        except (KeyError, TypeError, IndexError) as exc:
            raise SpecError(f"invalid BSplineBasis dict {dict(d)!r}: {exc}") from exc

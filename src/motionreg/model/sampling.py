"""Plausible motions of a row: whole coefficient vectors drawn from the fitted variation.

The functional regression of a group (:class:`~motionreg.regression.FunctionalRegression`)
holds two covariance roots over **all** B-spline coefficients of the group at
once (every curve of the motion: hand path, stretch pivot coordinates of
every chain, Cartesian offsets, whatever the body has):

- ``residual_root_`` ``A`` (n_train, total): ``A' A`` is the covariance of a
  training motion's coefficient vector about its fitted mean; the motions come
  from many subjects, so this is the between-subject and the within-subject
  (trial to trial) variation together;
- ``coef_cov_root_`` ``C``: ``Cov(x0' B) = (x0' (X'WX)^-1 x0) C' C``, the
  uncertainty of the fitted mean at the row's predictors.

A sample of a row with design row ``x0`` is one coherent person's motion::

    b = x0' B + c * (z1' A + sqrt(x0' (X'WX)^-1 x0) * z2' C),   z1, z2 ~ N(0, I)

a whole coefficient vector (the curves are correlated as the training
motions' were, not independent noise per curve), with ``c`` the ``scale``
argument (1: the fitted covariance, unchanged). The vector is decoded by the
model's own decoder (it is handed to
:meth:`~motionreg.model.MotionModel.predict_positions` as a
:class:`~motionreg.model.CoefficientSource`), so every sample starts and ends
exactly at the row's start and target and keeps the row's predicted segment
lengths: the variation lives in the stretch pivot coordinates and the hand
path's shape, never in the constraints. Scalar responses (log duration,
secondary end offsets, attachment lengths) have no stored covariance and stay
at their predicted values.

Random numbers: ``seed`` gives a :class:`numpy.random.SeedSequence`; rows are
drawn in blocks of :data:`BLOCK` expanded rows (row ``i``, sample ``j`` is
expanded row ``i * n + j``), block ``k`` from the ``k``-th spawned stream, so a
result does not depend on how the caller splits its work into calls of at
least a block (the study engine gives every partition its own stream).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
import pandas as pd
from numpy.typing import NDArray

from .._resources import check_memory
from ..backend import Backend
from ..errors import PredictorError
from ..regression import FunctionalRegression
from .inputs import input_table, prepare
from .local import group_coefficients

if TYPE_CHECKING:
    from .estimator import MotionModel

__all__ = ["BLOCK", "Samples", "band_coverage", "covariance_roots", "draw_coefficients",
           "sample_positions"]

FloatArray = NDArray[np.float64]

#: expanded rows (row x sample) decoded per call of the decoder, each block its own stream
BLOCK = 512


@dataclass
class Samples:
    """Sampled motions of ``n_rows`` rows, ``n`` each.

    Attributes
    ----------
    positions : ndarray, shape (n_rows, n, n_frames, n_markers, 3)
        Metres, in the inputs' frame.
    durations : ndarray, shape (n_rows, n)
        Seconds (the predicted duration of the row: durations are not sampled).
    n_clamped : ndarray of int64, shape (n_rows, n)
        Frames where a clamped chain end was moved into reach.
    markers : list of str
    scale : float
        The factor ``c`` the covariance roots were multiplied by.

    Examples
    --------
    >>> s = Samples(np.zeros((1, 2, 3, 4, 3)), np.ones((1, 2)), np.zeros((1, 2), np.int64),
    ...             ["a", "b", "c", "d"], 1.0)
    >>> s.n_rows, s.n, s.n_frames
    (1, 2, 3)
    """

    positions: FloatArray
    durations: FloatArray
    n_clamped: NDArray[np.int64]
    markers: list[str]
    scale: float

    @property
    def n_rows(self) -> int:
        """Rows sampled."""
        return int(self.positions.shape[0])

    @property
    def n(self) -> int:
        """Samples per row."""
        return int(self.positions.shape[1])

    @property
    def n_frames(self) -> int:
        """Frames per sample."""
        return int(self.positions.shape[2])


def covariance_roots(reg: FunctionalRegression) -> tuple[FloatArray, FloatArray]:
    """The residual and coefficient covariance roots of a fitted regression, (r, total) each.

    Version-3 model files store the roots; older files (full matrices) get a
    root by eigendecomposition (negative rounding eigenvalues dropped).

    Examples
    --------
    >>> import warnings; warnings.simplefilter("ignore")
    >>> from motionreg.model import MotionModel
    >>> from motionreg.synth import make_box_lifts
    >>> data = make_box_lifts(3, 3, seed=0, progress=False)
    >>> model = MotionModel("box-lift-23", formula="stature_m + target_z", shrinkage=0.0,
    ...                     hand_curves="polar").fit(data, progress=False)
    >>> reg = model.submodels_["to_shelf"][0].reg
    >>> a, c = covariance_roots(reg)
    >>> bool(np.allclose(a.T @ a, reg.residual_cov_))
    True
    """
    out = []
    for attr, which in (("residual_root_", "residual_cov_"), ("coef_cov_root_",
                                                               "coef_cov_factor_")):
        root = getattr(reg, attr, None)
        if root is None:
            cov = np.asarray(getattr(reg, which), dtype=np.float64)
            w, v = np.linalg.eigh((cov + cov.T) / 2)
            keep = w > w.max() * 1e-12
            root = (v[:, keep] * np.sqrt(w[keep])).T
        out.append(np.ascontiguousarray(root, dtype=np.float64))
    return out[0], out[1]


def draw_coefficients(reg: FunctionalRegression, x: FloatArray, z: FloatArray,
                      scale: float = 1.0, parameter: bool = True,
                      roots: tuple[FloatArray, FloatArray] | None = None) -> FloatArray:
    """Deviations of whole coefficient vectors from their mean, one per row of ``x``.

    ``scale * (z[:, :r] A + sqrt(x' (X'WX)^-1 x) z[:, r:r + r'] C)`` with ``A``
    (r, total) and ``C`` (r', total) the regression's covariance roots
    (:func:`covariance_roots`): their covariance is ``scale**2 (A'A + h C'C)``.

    Parameters
    ----------
    reg : FunctionalRegression
    x : ndarray, shape (n, p)
        Design rows.
    z : ndarray, shape (n, >= r + r')
        Standard normal draws (only the first ``r`` are used without ``parameter``).
    scale : float, default 1.0
    parameter : bool, default True
    roots : (ndarray, ndarray), optional
        ``covariance_roots(reg)``, when the caller has them already.

    Returns
    -------
    ndarray, shape (n, total)

    Examples
    --------
    >>> import warnings; warnings.simplefilter("ignore")
    >>> from motionreg.model import MotionModel
    >>> from motionreg.synth import make_box_lifts
    >>> data = make_box_lifts(3, 3, seed=0, progress=False)
    >>> model = MotionModel("box-lift-23", formula="stature_m + target_z", shrinkage=0.0,
    ...                     hand_curves="polar").fit(data, progress=False)
    >>> reg = model.submodels_["to_shelf"][0].reg
    >>> x = np.ones((1, 3)) * [1.0, 1.7, 1.2]
    >>> a, c = covariance_roots(reg)
    >>> d = draw_coefficients(reg, x, np.zeros((1, a.shape[0] + c.shape[0])))
    >>> d.shape == (1, reg.coef_.shape[1]), float(abs(d).max())
    (True, 0.0)
    """
    a, c = covariance_roots(reg) if roots is None else roots
    noise = z[:, :a.shape[0]] @ a
    if parameter:
        h = np.einsum("ni,ij,nj->n", x, reg.xtx_inv_, x)
        off = a.shape[0]
        noise += np.sqrt(np.maximum(h, 0.0))[:, None] * (z[:, off:off + c.shape[0]] @ c)
    return np.asarray(scale * noise, dtype=np.float64)


class _DrawSource:
    """A CoefficientSource for one block: the mean coefficients plus this block's draws."""

    def __init__(self, model: MotionModel, rows_of: Mapping[str, NDArray[np.intp]],
                 z: FloatArray, scale: float, parameter: bool,
                 roots: Mapping[str, tuple[FloatArray, FloatArray]]) -> None:
        self.model = model
        self.roots = roots
        self.rows_of = rows_of
        self.z = z
        self.scale = scale
        self.parameter = parameter

    def __call__(self, group: str, inputs: Mapping[str, NDArray[Any]]
                 ) -> tuple[FloatArray, FloatArray]:
        m = self.model
        subs = m.submodels_[group]
        design = subs[0].reg.design_
        n_g = len(next(iter(inputs.values())))
        rows = self.rows_of[group]
        if rows.size != n_g:  # pragma: no cover - the chunk is the whole block
            raise AssertionError(f"group {group!r}: {n_g} rows asked, {rows.size} drawn")
        x = design.transform_rows({v: inputs[v] for v in design.variables}, n_rows=n_g)
        coefs, scal = group_coefficients(subs, m.local, x, inputs, m.centres_.get(group),
                                         m.bandwidth_.get(group, 0.0))
        return coefs + draw_coefficients(subs[0].reg, x, self.z[rows], self.scale,
                                         self.parameter, self.roots[group]), scal


def _seed_sequence(seed: int | np.random.SeedSequence | None) -> np.random.SeedSequence:
    if isinstance(seed, np.random.SeedSequence):
        return seed
    if seed is not None and (isinstance(seed, bool) or not isinstance(seed, int | np.integer)
                             or seed < 0):
        raise PredictorError(f"seed must be a non-negative integer, a SeedSequence or None, "
                             f"got {seed!r}")
    return np.random.SeedSequence(None if seed is None else int(seed))


def sample_positions(model: MotionModel, rows: Any, n: int, *,
                     seed: int | np.random.SeedSequence | None = None, n_frames: int = 50,
                     scale: float = 1.0, parameter: bool = True,
                     backend: Backend | None = None,
                     lengths: Mapping[str, Any] | None = None) -> Samples:
    """Draw ``n`` plausible motions for every row of ``rows`` (see the module docstring).

    Parameters
    ----------
    model : MotionModel
        Fitted, global (no local fits).
    rows : DataFrame, mapping or sequence of mappings
        The inputs, as for :meth:`~motionreg.model.MotionModel.predict`.
    n : int
        Samples per row (at least 1).
    seed : int, SeedSequence or None
        The random stream (None: fresh entropy).
    n_frames : int, default 50
    scale : float, default 1.0
        Factor ``c`` on both covariance roots (1: the fitted variation).
    parameter : bool, default True
        Include the uncertainty of the fitted mean (``coef_cov_root_``).
    backend : {"auto", "numpy", "numba"}, optional
        The decoder (the compiled one decodes chunks of :data:`BLOCK` rows).
    lengths : mapping of str to float or array of shape (n_rows,), optional
        Known segment lengths (m) per row, as for
        :meth:`~motionreg.model.MotionModel.predict_positions`: every sample
        of a row has them.

    Returns
    -------
    Samples

    Raises
    ------
    PredictorError
        ``n`` or ``scale`` out of range, a local model, or the inputs' errors.
    UnreachableTargetError
        A sampled motion whose (sampled) chain ends a fixed-length chain cannot span.

    Examples
    --------
    >>> import warnings; warnings.simplefilter("ignore")
    >>> from motionreg.model import MotionModel
    >>> from motionreg.synth import make_box_lifts
    >>> data = make_box_lifts(3, 3, seed=0, progress=False)
    >>> model = MotionModel("box-lift-23", formula="stature_m + target_z", shrinkage=0.0,
    ...                     hand_curves="polar").fit(data, progress=False)
    >>> row = model.inputs_from_dataset(data).iloc[:1]
    >>> s = sample_positions(model, row, 8, seed=1, n_frames=20, backend="numpy")
    >>> s.positions.shape  # rows, samples, frames, markers, xyz
    (1, 8, 20, 23, 3)
    >>> hand = s.markers.index(model.body_.primary)  # every sample ends at the target
    >>> bool(np.allclose(s.positions[0, :, -1, hand], row[["target_x", "target_y",
    ...                                                   "target_z"]].to_numpy()))
    True
    >>> float(s.positions[0, :, 10, hand].std(axis=0).max()) > 0  # but the paths differ
    True
    """
    model._check_fitted()
    if isinstance(n, bool) or not isinstance(n, int | np.integer) or n < 1:
        raise PredictorError(f"n (samples per row) must be a positive integer, got {n!r}")
    if not (isinstance(scale, int | float | np.floating) and np.isfinite(scale)
            and 0 <= scale <= 100):
        raise PredictorError(f"scale must be a number between 0 and 100, got {scale!r}")
    if model.local is not None:
        raise PredictorError("sampling needs a global model (local=None): the covariance "
                             f"roots of local fits ({type(model.local).__name__}) are not "
                             "combined yet")
    n = int(n)
    table = input_table(rows, {}) if not isinstance(rows, pd.DataFrame) else \
        rows.reset_index(drop=True)
    n_rows = len(table)
    if n_rows == 0:
        raise PredictorError("no rows to sample")
    expanded = table.iloc[np.repeat(np.arange(n_rows), n)].reset_index(drop=True)
    known: dict[str, NDArray[np.float64]] | None = None
    if lengths is not None:
        if not isinstance(lengths, Mapping):
            raise PredictorError("lengths must be a mapping of link names to metres, got "
                                 f"{type(lengths).__name__}")
        known = {}
        for link, value in lengths.items():
            arr = np.asarray(value, dtype=float)
            if arr.ndim == 0:
                arr = np.full(n_rows, float(arr))
            if arr.shape != (n_rows,):
                raise PredictorError(f"lengths[{link!r}] must be a number or one value per row "
                                     f"({n_rows}), got shape {arr.shape}")
            known[str(link)] = np.repeat(arr, n)
    checked = prepare(expanded, body=model.body_, layout=model.layout_,
                      bounds={b.column: b for b in model.body_.predictors},
                      ranges=model.ranges_)
    # the roots once per group (older model files derive them by eigendecomposition)
    roots = {gk: covariance_roots(subs[0].reg) for gk, subs in model.submodels_.items()}
    width = 2 * max(max(r.shape[0] for r in rc) for rc in roots.values())
    ss = _seed_sequence(seed)
    total = n_rows * n
    n_blocks = -(-total // BLOCK)
    streams = ss.spawn(n_blocks)
    n_m = len(model.body_.markers)
    if isinstance(n_frames, bool) or not isinstance(n_frames, int | np.integer) or n_frames < 2:
        raise PredictorError(f"n_frames must be an integer of at least 2, got {n_frames!r}")
    check_memory(total * n_frames * n_m * 3 * 8 * 1.1,
                 f"sampling {n_rows} row(s) x {n} of {n_frames} frames",
                 "sample fewer rows or samples at a time, or fewer frames")
    pos = np.empty((total, n_frames, n_m, 3))
    dur = np.empty(total)
    clamped = np.zeros(total, dtype=np.int64)
    for k in range(n_blocks):
        sl = slice(k * BLOCK, min(total, (k + 1) * BLOCK))
        gidx = checked.gidx[sl]
        rows_of = {checked.groups[int(g)]: np.flatnonzero(gidx == g) for g in np.unique(gidx)}
        z = np.random.default_rng(streams[k]).standard_normal((sl.stop - sl.start, width))
        src = _DrawSource(model, rows_of, z, float(scale), parameter, roots)
        _, d, info = model.predict_positions(expanded.iloc[sl], n_frames=n_frames,
                                             chunk_size=BLOCK, out=pos[sl], backend=backend,
                                             coefficients=src,
                                             lengths=None if known is None else
                                             {lk: lv[sl] for lk, lv in known.items()})
        dur[sl] = d
        clamped[sl] = info["n_clamped"]
    return Samples(pos.reshape(n_rows, n, n_frames, n_m, 3), dur.reshape(n_rows, n),
                   clamped.reshape(n_rows, n), list(model.body_.markers), float(scale))


def band_coverage(samples: FloatArray, observed: FloatArray, level: float = 0.9,
                  tol: float = 1e-9) -> tuple[FloatArray, NDArray[np.int64]]:
    """Share of observed points inside the pointwise ``level`` region of their samples.

    The region of a point (row, frame, marker) is the ball around the samples'
    mean holding the share ``level`` of the samples (its radius the
    ``level`` quantile of the samples' distances to the mean). Points the
    samples do not vary (a radius below ``tol``: the anchor, the primary's
    exact start and target) are constrained, not predicted, and are left out.

    Parameters
    ----------
    samples : ndarray, shape (n_rows, n, n_frames, n_markers, 3)
    observed : ndarray, shape (n_rows, n_frames, n_markers, 3)
        The real motions on the same normalised-time grid (NaN: not counted).
    level : float, default 0.9
    tol : float, default 1e-9
        Metres.

    Returns
    -------
    coverage : ndarray, shape (n_markers,)
        Share inside, per marker (NaN where no point counts).
    counted : ndarray of int64, shape (n_markers,)
        Points counted per marker.

    Examples
    --------
    >>> rng = np.random.default_rng(0)
    >>> s = rng.normal(size=(200, 400, 1, 2, 3))   # standard normal samples
    >>> obs = rng.normal(size=(200, 1, 2, 3))      # observed from the same law
    >>> cov, n = band_coverage(s, obs)
    >>> bool(np.all(np.abs(cov - 0.9) < 0.05)), n.tolist()
    (True, [200, 200])
    """
    s = np.asarray(samples, dtype=np.float64)
    o = np.asarray(observed, dtype=np.float64)
    if s.ndim != 5 or o.shape != (s.shape[0], *s.shape[2:]):
        raise PredictorError(f"samples (n_rows, n, n_frames, n_markers, 3) and observed "
                             f"(n_rows, n_frames, n_markers, 3) must agree, got {s.shape} "
                             f"and {o.shape}")
    if not 0 < level < 1:
        raise PredictorError(f"level must be in (0, 1), got {level!r}")
    mean = s.mean(axis=1)
    radius = np.quantile(np.linalg.norm(s - mean[:, None], axis=-1), level, axis=1)
    dist = np.linalg.norm(o - mean, axis=-1)
    ok = (radius > tol) & np.isfinite(dist)
    inside = (dist <= radius) & ok
    counted = ok.sum(axis=(0, 1))
    with np.errstate(invalid="ignore", divide="ignore"):
        cov = np.where(counted > 0, inside.sum(axis=(0, 1)) / np.maximum(counted, 1), np.nan)
    return np.asarray(cov, dtype=np.float64), np.asarray(counted, dtype=np.int64)

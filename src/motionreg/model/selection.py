"""Inner model selection: ridge shrinkage and the hand-path curves, by cross-validation.

Two named selection steps run inside :meth:`MotionModel.fit
<motionreg.model.MotionModel.fit>`, on the training data only, leaving one
subject out at a time:

- :func:`select_shrinkage` (``shrinkage="cv"`` or ``"cv-each"``): the ridge
  alpha of every regression of a group (one shared by all its curves, or one
  per curve), from :data:`SHRINKAGE_GRID`, by the held-out error of ridge least
  squares on the standardised B-spline coefficients;
- :func:`select_hand_curves` (``hand_curves="cv"``): ``"polar"`` (the paper's
  ``r, cos, sin``) or ``"plane"`` (``x1, x2``), by the held-out hand paths
  decoded from their own ends.

Each returns a record (:class:`ShrinkageSelection`, :class:`HandCurveSelection`)
with the candidates' scores and the choice; a fitted model keeps them in
``selection_``.

Examples
--------
>>> import numpy as np
>>> from motionreg.model.selection import loso_ridge_alpha
>>> rng = np.random.default_rng(0)
>>> x = np.column_stack([np.ones(40), rng.normal(size=40)])
>>> y = (x @ [[1.0], [2.0]]) + 0.01 * rng.normal(size=(40, 1))
>>> loso_ridge_alpha(x, y, np.repeat(np.arange(8), 5), [slice(0, 1)])  # strong signal
[0.0]
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import pandas as pd
from numpy.typing import NDArray

from .. import trajectory
from ..body import BodySpec
from ..design import Design
from ..errors import InsufficientDataError, PredictorError
from ..regression import FunctionalRegression, fit_least_squares, huber_irls, ridge_penalty
from .encoding import HAND_CURVES

__all__ = ["SHRINKAGE_CV", "SHRINKAGE_GRID", "HandCurveSelection", "ShrinkageSelection",
           "cv_alphas", "loso_ridge_alpha", "select_hand_curves", "select_shrinkage"]

FloatArray = NDArray[np.float64]

#: The ``shrinkage`` values that choose alphas by inner cross-validation.
SHRINKAGE_CV = ("cv", "cv-each")
#: Ridge alphas tried by ``shrinkage="cv"`` (see :func:`motionreg.regression.ridge_penalty`).
SHRINKAGE_GRID = (0.0, 0.01, 0.03, 0.1, 0.3, 1.0, 3.0, 10.0, 30.0, 100.0, 1e3, 1e4)


@dataclass(frozen=True)
class ShrinkageSelection:
    """The ridge alphas of one sub-model (a group, or a region or centre of it).

    Attributes
    ----------
    where : str
        The sub-model, e.g. ``"group to_shelf"``.
    method : {"fixed", "cv", "cv-each", "too few subjects"}
        How they were set (cross-validation needs at least 3 subjects).
    alphas : dict of str to float
        The alpha of every curve and scalar response.

    Examples
    --------
    >>> ShrinkageSelection("group to_shelf", "fixed", {"RGRIP.v": 0.0}).alphas
    {'RGRIP.v': 0.0}
    """

    where: str
    method: str
    alphas: dict[str, float] = field(default_factory=dict)


@dataclass(frozen=True)
class HandCurveSelection:
    """The hand-path curves of one group and how they were chosen.

    Attributes
    ----------
    where : str
    chosen : {"polar", "plane"}
    scores : dict of str to float
        Median over held-out motions of the time-averaged hand distance (m)
        of each candidate; empty when not cross-validated (fixed by the
        user, fewer than 3 subjects, or a held-out subject takes a predictor
        level with it).
    reason : str
        Why ``chosen`` was chosen.

    Examples
    --------
    >>> h = HandCurveSelection("group g", "plane", {"polar": 0.03, "plane": 0.02})
    >>> h.chosen == min(h.scores, key=h.scores.get)
    True
    """

    where: str
    chosen: str
    scores: dict[str, float] = field(default_factory=dict)
    reason: str = ""


def loso_ridge_alpha(x: FloatArray, y: FloatArray, subjects: NDArray[Any],
                     blocks: Sequence[slice]) -> list[float]:
    """Per block of columns, the alpha of :data:`SHRINKAGE_GRID` with least held-out error.

    Ridge least squares on the coefficient matrix ``y`` (n, q), each column
    standardised by its spread; the rows of one subject are held out
    together; a block's error is the sum over its columns (a block is one
    response function's B-spline coefficients). Ties go to the smaller alpha.

    Parameters
    ----------
    x : ndarray, shape (n, p)
        Design matrix.
    y : ndarray, shape (n, q)
        Responses (rows with a non-finite value are left out).
    subjects : ndarray, shape (n,)
        Subject of every row.
    blocks : sequence of slice
        Column blocks of ``y``, one alpha each.

    Returns
    -------
    list of float
        One alpha per block.

    Examples
    --------
    >>> import numpy as np
    >>> rng = np.random.default_rng(1)
    >>> x = np.column_stack([np.ones(40), rng.normal(size=40)])
    >>> subjects = np.repeat(np.arange(8), 5)
    >>> loso_ridge_alpha(x, (x @ [[1.0], [2.0]]) + 0.01 * rng.normal(size=(40, 1)), subjects,
    ...                  [slice(0, 1)])  # a strong slope: no shrinkage
    [0.0]
    >>> loso_ridge_alpha(x, rng.normal(size=(40, 1)), subjects, [slice(0, 1)])[0] > 1  # noise
    True
    """
    ok = np.isfinite(y).all(axis=1)
    x, y, subjects = x[ok], y[ok], subjects[ok]
    sd = y.std(axis=0)
    ys = (y - y.mean(axis=0)) / np.where(sd > 0, sd, 1.0)
    uniq = np.unique(subjects)
    pens = [ridge_penalty(x, a) for a in SHRINKAGE_GRID]
    xtx = x.T @ x
    xty = x.T @ ys
    errs = np.zeros((len(SHRINKAGE_GRID), y.shape[1]))
    for s in uniq:
        held = subjects == s
        xh, yh = x[held], ys[held]
        g = xtx - xh.T @ xh
        r = xty - xh.T @ yh
        for k, pen in enumerate(pens):
            try:
                b = np.linalg.solve(g + np.diag(pen), r)
            except np.linalg.LinAlgError:
                errs[k] = np.inf
                continue
            errs[k] += ((yh - xh @ b) ** 2).sum(axis=0)
    out = []
    for sl in blocks:
        e = errs[:, sl].sum(axis=1)
        out.append(float(SHRINKAGE_GRID[int(np.argmin(np.where(np.isfinite(e), e, np.inf)))]))
    return out


def cv_alphas(x: FloatArray, y: FloatArray, subjects: NDArray[Any], blocks: Sequence[slice],
              mode: str) -> list[float]:
    """One alpha per block: shared by all blocks (``"cv"``) or per block (``"cv-each"``).

    Parameters and returns as for :func:`loso_ridge_alpha`; ``mode`` is
    ``"cv"`` or ``"cv-each"``.

    Examples
    --------
    >>> import numpy as np
    >>> rng = np.random.default_rng(0)
    >>> x = np.column_stack([np.ones(40), rng.normal(size=40)])
    >>> y = np.column_stack([x @ [1.0, 2.0], rng.normal(size=40)])  # signal, then pure noise
    >>> subjects = np.repeat(np.arange(8), 5)
    >>> each = cv_alphas(x, y, subjects, [slice(0, 1), slice(1, 2)], "cv-each")
    >>> each[0] < each[1]  # the noise column is shrunk harder
    True
    >>> len(set(cv_alphas(x, y, subjects, [slice(0, 1), slice(1, 2)], "cv")))  # one shared
    1
    """
    if mode == "cv":
        return loso_ridge_alpha(x, y, subjects, [slice(0, y.shape[1])]) * len(blocks)
    return loso_ridge_alpha(x, y, subjects, blocks)


def _fixed_alpha(shrinkage: float | str) -> float:
    """A fixed ``shrinkage`` as a float >= 0, else a PredictorError naming the value."""
    try:
        alpha = float(shrinkage)
    except (TypeError, ValueError):
        raise PredictorError(f"shrinkage must be a number >= 0, 'cv' or 'cv-each', got "
                             f"{shrinkage!r}") from None
    if not alpha >= 0:
        raise PredictorError(f"shrinkage must be a number >= 0, 'cv' or 'cv-each', got "
                             f"{shrinkage!r}")
    return alpha


def select_shrinkage(tab: pd.DataFrame, names: list[str], drop: list[bool], scalars: list[str],
                     curves: list[FloatArray], ts: list[FloatArray], scal: FloatArray,
                     where: str, *, formula: str, n_basis: int,
                     shrinkage: float | str) -> ShrinkageSelection:
    """Ridge alphas of one sub-model, one per curve response and per scalar response.

    Fixed (``shrinkage`` a number), or chosen by leave-one-subject-out
    cross-validation within the training rows (``"cv"``, ``"cv-each"``; with
    fewer than 3 subjects, 0).

    Parameters
    ----------
    tab : DataFrame
        The sub-model's training rows (with a ``subject`` column).
    names, drop : list
        Curve responses and their drop-ends flags.
    scalars : list of str
        Scalar responses.
    curves, ts : list of ndarray
        Per motion, its curves (K, n_i) and normalised times (n_i,).
    scal : ndarray, shape (n, n_scalars)
        Scalar responses (NaN where missing).
    where : str
        The sub-model's name, for messages.
    formula, n_basis, shrinkage
        The model's options.

    Returns
    -------
    ShrinkageSelection

    Examples
    --------
    >>> import numpy as np, pandas as pd
    >>> rng = np.random.default_rng(0)
    >>> tab = pd.DataFrame({"subject": np.repeat(["a", "b", "c", "d"], 6),
    ...                     "x": rng.normal(size=24)})
    >>> curves = [np.vstack([np.sin(np.pi * np.linspace(0, 1, 20)) * (1 + 0.3 * x)])
    ...           for x in tab["x"]]
    >>> ts = [np.linspace(0, 1, 20)] * 24
    >>> sel = select_shrinkage(tab, ["y"], [False], [], curves, ts, np.zeros((24, 0)),
    ...                        "group g", formula="x", n_basis=6, shrinkage="cv")
    >>> sel.method, sel.alphas["y"] in SHRINKAGE_GRID
    ('cv', True)
    >>> select_shrinkage(tab, ["y"], [False], [], curves, ts, np.zeros((24, 0)), "g",
    ...                  formula="x", n_basis=6, shrinkage=0.5).alphas
    {'y': 0.5}
    """
    n_s = scal.shape[1]
    if shrinkage not in SHRINKAGE_CV:
        alpha = _fixed_alpha(shrinkage)
        return ShrinkageSelection(where, "fixed", dict.fromkeys(names + scalars, alpha))
    subjects = tab["subject"].astype(str).to_numpy()
    if np.unique(subjects).size < 3:
        return ShrinkageSelection(where, "too few subjects", dict.fromkeys(names + scalars, 0.0))
    probe = FunctionalRegression(formula, n_basis=n_basis, drop_ends=drop)
    x = Design.from_formula(formula, tab).transform(tab)
    try:
        y, _, slices = probe.curve_coefficients(curves, ts, len(tab))
    except InsufficientDataError as exc:
        raise InsufficientDataError(f"{where}: {exc}") from None
    curve_alpha = cv_alphas(x, y, subjects, slices, str(shrinkage))
    scalar_alpha = [
        loso_ridge_alpha(x[np.isfinite(scal[:, j])], scal[np.isfinite(scal[:, j]), j:j + 1],
                         subjects[np.isfinite(scal[:, j])], [slice(0, 1)])[0]
        if np.isfinite(scal[:, j]).sum() > x.shape[1] + 2 else 0.0
        for j in range(n_s)]
    return ShrinkageSelection(where, str(shrinkage),
                              dict(zip(names + scalars, curve_alpha + scalar_alpha, strict=True)))


def select_hand_curves(tab: pd.DataFrame, curves: Sequence[Mapping[str, FloatArray]],
                       ts: Sequence[FloatArray], paths: Sequence[FloatArray], where: str, *,
                       body: BodySpec, formula: str, n_basis: int, shrinkage: float | str,
                       robust: str | None, unit: str) -> HandCurveSelection:
    """``"plane"`` or ``"polar"``: the better hand model by inner leave-one-subject-out.

    For each choice, the primary hand's curves are fitted (the model's
    formula, robustness and, for ``shrinkage="cv"`` or ``"cv-each"``, ridge
    alphas chosen on the training rows) without each subject in turn; the
    held-out paths are decoded from their own start and target (numpy
    reference) and scored by the time-averaged distance to the observed path.
    The median over motions decides; ties (and fewer than 3 subjects) go to
    "polar", the paper's.

    Parameters
    ----------
    tab : DataFrame
        The group's training rows.
    curves : sequence of mapping
        Per motion, its encoded curves by name (both hand forms).
    ts : sequence of ndarray
        Per motion, its normalised times.
    paths : sequence of ndarray, shape (n_i, 3)
        Per motion, the observed primary path (m).
    where : str
        The group's name, for messages.
    body, formula, n_basis, shrinkage, robust, unit
        The model's body and options.

    Returns
    -------
    HandCurveSelection

    Examples
    --------
    >>> import warnings; warnings.simplefilter("ignore")
    >>> from motionreg.model import MotionModel
    >>> from motionreg.synth import make_box_lifts
    >>> data = make_box_lifts(3, 3, seed=0, progress=False)
    >>> model = MotionModel("box-lift-23", formula="stature_m + target_z", shrinkage=0.0,
    ...                     hand_curves="polar").fit(data, progress=False)
    >>> ts = model.encode_training(data, progress=False)
    >>> gd = ts.groups["to_shelf"]
    >>> sel = select_hand_curves(gd.table, gd.curves, gd.t, gd.paths, "group to_shelf",
    ...                          body=model.body_, formula="stature_m + target_z", n_basis=8,
    ...                          shrinkage=0.0, robust="huber", unit="column")
    >>> sel.chosen in ("polar", "plane"), sorted(sel.scores)
    (True, ['plane', 'polar'])
    """
    subjects = tab["subject"].astype(str).to_numpy()
    uniq = np.unique(subjects)
    if uniq.size < 3:
        return HandCurveSelection(where, "polar", reason="fewer than 3 subjects: the paper's")
    m = body.primary
    x = Design.from_formula(formula, tab).transform(tab)
    nf = np.array([t.size for t in ts])
    score: dict[str, float] = {}
    for mode in ("polar", "plane"):
        hand_names, hand_drop = HAND_CURVES[mode]
        cs = [np.stack([c[f"{m}.{k}"] for k in hand_names]) for c in curves]
        probe = FunctionalRegression(formula, n_basis=n_basis, drop_ends=list(hand_drop))
        try:
            y, bases, slices = probe.curve_coefficients(cs, list(ts), len(tab))
        except InsufficientDataError as exc:
            raise InsufficientDataError(f"{where}: {exc}") from None
        alphas = (cv_alphas(x, y, subjects, slices, str(shrinkage))
                  if shrinkage in SHRINKAGE_CV else [float(shrinkage)] * len(slices))
        errs: list[FloatArray] = []
        for sj in uniq:
            tr, te = subjects != sj, subjects == sj
            if tr.sum() <= x.shape[1] + 1:
                return HandCurveSelection(where, "polar", reason="too few motions without a "
                                          "subject: the paper's")
            pen = np.zeros((y.shape[1], x.shape[1]))
            unit_pen = ridge_penalty(x[tr], 1.0)
            for a_k, sl in zip(alphas, slices, strict=True):
                pen[sl] = a_k * unit_pen
            try:
                coef = (huber_irls(x[tr], y[tr], unit=unit,  # type: ignore[arg-type]
                                   groups=slices, penalty=pen).coef
                        if robust == "huber"
                        else fit_least_squares(x[tr], y[tr], penalty=pen))
            except InsufficientDataError:
                # a held-out subject takes a level with it (e.g. the oracle's
                # C(subject)): no leave-one-subject-out score; the paper's choice
                return HandCurveSelection(where, "polar", reason="a held-out subject takes a "
                                          "predictor level with it: the paper's")
            yhat = x[te] @ coef
            rows_te = np.flatnonzero(te)
            for n_fr in np.unique(nf[rows_te]):
                sel = rows_te[nf[rows_te] == n_fr]
                tt = ts[int(sel[0])]
                yk = yhat[np.searchsorted(rows_te, sel)]
                c = np.stack([yk[:, sl] @ b.evaluate(tt).T
                              for sl, b in zip(slices, bases, strict=True)], axis=1)
                if mode == "plane":
                    c = np.stack([c[:, 0], np.hypot(c[:, 1], c[:, 2]), c[:, 1], c[:, 2]],
                                 axis=1)
                obs = np.stack([paths[int(i)] for i in sel])  # (b, n_fr, 3)
                pred = trajectory.decode(c, obs[:, 0], obs[:, -1], t=tt, up=body.up,
                                         forward=body.forward, backend="numpy")
                d = np.linalg.norm(pred - obs, axis=-1)
                errs.append(np.nanmean(d, axis=1))
        score[mode] = float(np.nanmedian(np.concatenate(errs)))
    chosen = "plane" if score["plane"] < score["polar"] else "polar"
    return HandCurveSelection(where, chosen, score, "lower held-out hand error"
                              if score["plane"] != score["polar"] else "tie: the paper's")

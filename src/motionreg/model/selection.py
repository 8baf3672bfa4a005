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
from ..body import BodySpec, Step
from ..design import Design
from ..errors import InsufficientDataError, PredictorError
from ..regression import FunctionalRegression, fit_least_squares, huber_irls, ridge_penalty
from ..stretchpivot import Chain, expit
from .encoding import HAND_CURVES, PER_FRAME, GroupData, chain_ratio_links, ratio_name

__all__ = ["LINK_CV_MARGIN", "SHRINKAGE_CV", "SHRINKAGE_GRID", "HandCurveSelection",
           "LinkSelection", "ShrinkageSelection", "cv_alphas", "loso_ridge_alpha",
           "select_hand_curves", "select_links", "select_shrinkage", "training_names"]

FloatArray = NDArray[np.float64]

#: The ``shrinkage`` values that choose alphas by inner cross-validation.
SHRINKAGE_CV = ("cv", "cv-each")
#: ``links="cv"`` takes link curves only when their inner cross-validated chain error is
#: at least this fraction below the rigid links' (parsimony: on true joint centres the two
#: are level to 0.3 %, on UE-ADL's cluster-carried centres curves are 5-11 % better).
LINK_CV_MARGIN = 0.02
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
    folds : dict
        Per candidate and held-out subject, the ridge alphas chosen inside
        that fold (nested: from the fold's training subjects only); not saved
        in model files, not compared.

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
    folds: dict[str, dict[str, list[float]]] = field(default_factory=dict, compare=False)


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
    diag = np.stack([np.diag(pen) for pen in pens])  # (n_alpha, p, p)
    for s in uniq:
        held = subjects == s
        xh, yh = x[held], ys[held]
        g = xtx - xh.T @ xh
        r = xty - xh.T @ yh
        try:  # every alpha in one batched solve (the same LAPACK solve per matrix)
            bs = np.linalg.solve(g[None] + diag, np.broadcast_to(r, (len(pens), *r.shape)))
        except np.linalg.LinAlgError:
            bs = None
        for k, pen in enumerate(pens):
            if bs is not None:
                b = bs[k]
            else:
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
    nf = np.array([t.size for t in ts])
    score: dict[str, float] = {}
    folds: dict[str, dict[str, list[float]]] = {}
    designs: dict[str, Any] = {}
    for mode in ("polar", "plane"):
        hand_names, hand_drop = HAND_CURVES[mode]
        cs = [np.stack([c[f"{m}.{k}"] for k in hand_names]) for c in curves]
        probe = FunctionalRegression(formula, n_basis=n_basis, drop_ends=list(hand_drop))
        try:
            # each motion's own B-spline fit (no other motion enters it)
            y, bases, slices = probe.curve_coefficients(cs, list(ts), len(tab))
        except InsufficientDataError as exc:
            raise InsufficientDataError(f"{where}: {exc}") from None
        errs: list[FloatArray] = []
        folds[mode] = {}
        for sj in uniq:
            tr, te = subjects != sj, subjects == sj
            fit = _fold_fit(tab, tr, y, subjects, slices, formula=formula, shrinkage=shrinkage,
                            robust=robust, unit=unit, designs=designs, key=str(sj))
            if isinstance(fit, str):
                return HandCurveSelection(where, "polar", reason=fit)
            x, coef, alphas = fit
            folds[mode][str(sj)] = alphas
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
                              if score["plane"] != score["polar"] else "tie: the paper's",
                              folds=folds)


def _fold_fit(tab: pd.DataFrame, tr: NDArray[np.bool_], y: FloatArray, subjects: NDArray[Any],
              slices: Sequence[slice], *, formula: str, shrinkage: float | str,
              robust: str | None, unit: str, designs: dict[str, Any] | None = None,
              key: str = ""
              ) -> tuple[FloatArray, FloatArray, list[float]] | str:
    """One outer fold of an inner selection, nested: everything from the training rows ``tr``.

    The design (its centring, scaling and levels) is built from the fold's
    training rows, the ridge alphas are chosen by leave-one-subject-out among
    the fold's training subjects only (:func:`cv_alphas` on those rows: their
    standardisation too), and the regression is fitted on them. Returns the
    design matrix of every row (n, p), the coefficients (p, q) and the alphas,
    or the reason why the fold cannot be fitted. ``designs`` caches the fold's
    design matrix by ``key`` (the held-out subject) across the candidates.
    """
    n_tr = int(tr.sum())
    if designs is not None and key in designs:
        x = designs[key]
    else:
        try:
            x = Design.from_formula(formula, tab[tr]).transform(tab)
        except (InsufficientDataError, PredictorError):
            return "a held-out subject takes a predictor level with it: the paper's"
        if designs is not None:
            designs[key] = x
    if n_tr <= x.shape[1] + 1:
        return "too few motions without a subject: the paper's"
    if shrinkage in SHRINKAGE_CV:
        if np.unique(subjects[tr]).size >= 3:
            alphas = cv_alphas(x[tr], y[tr], subjects[tr], slices, str(shrinkage))
        else:
            alphas = [0.0] * len(slices)
    else:
        alphas = [_fixed_alpha(shrinkage)] * len(slices)
    pen = np.zeros((y.shape[1], x.shape[1]))
    unit_pen = ridge_penalty(x[tr], 1.0)
    for a_k, sl in zip(alphas, slices, strict=True):
        pen[sl] = a_k * unit_pen
    try:
        coef = (huber_irls(x[tr], y[tr], unit=unit,  # type: ignore[arg-type]
                           groups=list(slices), penalty=pen).coef
                if robust == "huber"
                else fit_least_squares(x[tr], y[tr], penalty=pen))
    except InsufficientDataError:
        # a held-out subject takes a level with it (e.g. the oracle's C(subject))
        return "a held-out subject takes a predictor level with it: the paper's"
    return x, np.asarray(coef, dtype=np.float64), alphas


def training_names(names: Sequence[str], steps: Sequence[Step], chains: Mapping[str, Chain],
                   links: str) -> list[str]:
    """The training curves each response of ``names`` is fitted to.

    With ``links="curves"`` a chain's parameters come from the per-frame
    encoding (``<chain>:<param>`` + :data:`~.encoding.PER_FRAME`); every other
    response is its own name.

    Examples
    --------
    >>> from motionreg.body import load_body
    >>> from motionreg.stretchpivot import Chain
    >>> body = load_body("upper-limb")
    >>> chains = {c.name: Chain(list(c.markers), list(c.pivots)) for c in body.chains}
    >>> training_names(["FTP.v", "arm:EJC.q_s"], body.plan({"task": "forward", "hand": "R"}),
    ...                chains, "curves")
    ['FTP.v', 'arm:EJC.q_s@frames']
    """
    if links != "curves":
        return list(names)
    params = {f"{s.spec.name}:{p}" for s in steps if s.kind == "chain"
              for p in chains[s.spec.name].param_names}
    return [f"{n}{PER_FRAME}" if n in params else n for n in names]


@dataclass(frozen=True)
class LinkSelection:
    """The link model of one group ("rigid" or "curves") and how it was chosen.

    Attributes
    ----------
    where : str
    chosen : {"rigid", "curves"}
    scores : dict of str to float
        Median over held-out motions of the time-averaged distance (m) of the
        chains' inner markers, decoded between their observed ends; empty
        when not cross-validated.
    reason : str
    folds : dict
        Per candidate and held-out subject, the ridge alphas chosen inside
        that fold (from its training subjects only); not saved in model
        files, not compared.

    Examples
    --------
    >>> LinkSelection("group g", "curves", {"rigid": 0.02, "curves": 0.01}).chosen
    'curves'
    """

    where: str
    chosen: str
    scores: dict[str, float] = field(default_factory=dict)
    reason: str = ""
    folds: dict[str, dict[str, list[float]]] = field(default_factory=dict, compare=False)


def select_links(tab: pd.DataFrame, gd: GroupData, steps: Sequence[Step], where: str, *,
                 body: BodySpec, chains: Mapping[str, Chain], formula: str, n_basis: int,
                 shrinkage: float | str, robust: str | None, unit: str) -> LinkSelection:
    """``"rigid"`` or ``"curves"``: the better link model of a group by inner leave-one-subject-out.

    For each candidate the chains' curves (their parameters, and with
    ``"curves"`` the link ratio curves) are fitted without each subject in
    turn, nested (:func:`_fold_fit`: design, alphas and fit from the fold's
    training subjects only); the held-out motions' chains are decoded between
    their observed end markers with their own nominal lengths (times the
    predicted ratios, clipped to the fold's observed range) and scored by the
    time-averaged distance of the chains' inner markers to the observed ones.
    The median over motions decides: "curves" only when lower than the rigid
    links' by more than :data:`LINK_CV_MARGIN` (2 %); otherwise (and with
    fewer than 3 subjects) "rigid", the paper's.

    Parameters
    ----------
    tab : DataFrame
        The group's training rows.
    gd : GroupData
        The group's encoded motions (both encodings, the observed markers and
        the nominal lengths: :meth:`MotionModel.encode_training` with
        ``links="cv"``).
    steps : sequence of Step
        The group's plan.
    where : str
    body, chains, formula, n_basis, shrinkage, robust, unit
        The model's body, chains and options.

    Returns
    -------
    LinkSelection

    Examples
    --------
    >>> import warnings; warnings.simplefilter("ignore")
    >>> from motionreg.model import MotionModel
    >>> from motionreg.synth import make_box_lifts
    >>> data = make_box_lifts(3, 3, seed=0, progress=False)
    >>> model = MotionModel("box-lift-23", formula="stature_m", shrinkage=0.0,
    ...                     hand_curves="polar", links="cv")
    >>> ts = model.encode_training(data, progress=False)
    >>> gd = ts.groups["to_shelf"]
    >>> sel = select_links(gd.table, gd, ts.body.plan({"phase": "to_shelf"}), "group to_shelf",
    ...                    body=ts.body, chains=ts.chains, formula="stature_m", n_basis=8,
    ...                    shrinkage=0.0, robust="huber", unit="column")
    >>> sel.chosen in ("rigid", "curves"), sorted(sel.scores)
    (True, ['curves', 'rigid'])
    """
    subjects = tab["subject"].astype(str).to_numpy()
    uniq = np.unique(subjects)
    chain_steps = [s for s in steps if s.kind == "chain"]
    if uniq.size < 3 or not chain_steps:
        return LinkSelection(where, "rigid", reason="fewer than 3 subjects or no chain: the "
                             "paper's")
    if not gd.positions:
        raise PredictorError(f"{where}: select_links needs the observed markers (encode with "
                             "links='cv')")
    from .encoding import link_key

    link_keys = [link_key(lk) for lk in _all_links(body)]
    midx = {mk: j for j, mk in enumerate(body.markers)}
    score: dict[str, float] = {}
    folds: dict[str, dict[str, list[float]]] = {}
    designs: dict[str, Any] = {}
    for mode in ("rigid", "curves"):
        names: list[str] = []
        for st in chain_steps:
            names += [f"{st.spec.name}:{p}" for p in chains[st.spec.name].param_names]
        if mode == "curves":
            names += [ratio_name(k) for k in chain_ratio_links(steps)]
        source = training_names(names, steps, chains, mode)
        cs = [np.stack([c[n] for n in source]) for c in gd.curves]
        probe = FunctionalRegression(formula, n_basis=n_basis, drop_ends=[False] * len(names))
        try:
            y, bases, slices = probe.curve_coefficients(cs, list(gd.t), len(tab))
        except InsufficientDataError as exc:
            raise InsufficientDataError(f"{where}: {exc}") from None
        col = {n: j for j, n in enumerate(names)}
        errs: list[float] = []
        folds[mode] = {}
        for sj in uniq:
            tr, te = subjects != sj, subjects == sj
            fit = _fold_fit(tab, tr, y, subjects, slices, formula=formula, shrinkage=shrinkage,
                            robust=robust, unit=unit, designs=designs, key=str(sj))
            if isinstance(fit, str):
                return LinkSelection(where, "rigid", reason=fit)
            x, coef, alphas = fit
            folds[mode][str(sj)] = alphas
            bounds = {}
            if mode == "curves":
                for n in names[len(names) - len(chain_ratio_links(steps)):]:
                    v = np.concatenate([gd.curves[i][n] for i in np.flatnonzero(tr)])
                    v = v[np.isfinite(v)]
                    bounds[n] = (float(v.min()), float(v.max())) if v.size else (1.0, 1.0)
            for i in np.flatnonzero(te):
                tt = gd.t[int(i)]
                yk = x[i] @ coef
                c = np.stack([yk[sl] @ b.evaluate(tt).T for sl, b in zip(slices, bases,
                                                                          strict=True)])
                obs = gd.positions[int(i)]
                d_all = []
                for st in chain_steps:
                    ch = chains[st.spec.name]
                    prm = np.stack([c[col[f"{st.spec.name}:{p}"]] for p in ch.param_names], -1)
                    mask = np.asarray(ch.stretch_mask)
                    prm[:, mask] = expit(prm[:, mask])
                    keys = [link_key(lk) for lk in st.spec.links]
                    nom = np.array([gd.nominal[i, link_keys.index(k)] for k in keys])
                    if mode == "curves":
                        ratio = np.stack([np.clip(c[col[ratio_name(k)]], *bounds[ratio_name(k)])
                                          for k in keys], -1)
                        lens = nom * ratio
                    else:
                        lens = np.broadcast_to(nom, (tt.size, nom.size))
                    mk = [midx[m] for m in st.spec.markers]
                    res = ch.decode_full(prm, obs[:, mk[0]], obs[:, mk[-1]], lens,
                                         on_unreachable="clamp", backend="numpy")
                    d_all.append(np.linalg.norm(res.positions[:, 1:-1] - obs[:, mk[1:-1]],
                                                axis=-1))
                errs.append(float(np.nanmean(np.concatenate(d_all, axis=1))))
        score[mode] = float(np.nanmedian(errs))
    chosen = "curves" if score["curves"] < (1.0 - LINK_CV_MARGIN) * score["rigid"] else "rigid"
    reason = ("held-out chain error lower by more than the margin" if chosen == "curves" else
              "curves not better by the margin: the paper's rigid links")
    return LinkSelection(where, chosen, score, reason, folds=folds)


def _all_links(body: BodySpec) -> list[tuple[str, str]]:
    """The model's links (as :func:`motionreg.model.estimator.all_links`)."""
    links = list(body.links)
    for a in body.attachments:
        if frozenset((a.marker, a.to)) not in {frozenset(lk) for lk in links}:
            links.append((a.marker, a.to))
    return links

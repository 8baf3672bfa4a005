"""The whole-body motion model: fit on a dataset, predict endpoint-exact motions.

:class:`MotionModel` is where geometry meets regression. Fitting encodes
every motion of a dataset into curves, following the body specification
(:mod:`motionreg.body`):

- the primary end effector's path as axial velocity and its radial
  deviation around the start-target axis (:mod:`motionreg.trajectory`),
  the deviation either as its two components ``x1 = r cos(phi)``,
  ``x2 = r sin(phi)`` in the plane across the axis (``hand_curves="plane"``,
  the default) or, as in the paper, as ``r`` and the cosine and sine of the
  angle ``phi`` (``hand_curves="polar"``);
- every closed chain in stretch pivot coordinates, stretch values as
  ``logit(q)`` and pivot normals as three numbers (:mod:`motionreg.stretchpivot`);
- Cartesian offsets, attachment directions, secondary paths and open-chain
  segment directions;

and regresses the B-spline coefficients of all of them on the predictors
at once (:class:`motionreg.regression.FunctionalRegression`, Huber by
default), separately for each group of the body's ``group_by`` columns
(e.g. each lift phase) and, if asked, each local region of target space.
Segment lengths are regressed on stature at the subject level; the real
duration of a motion is a scalar response (its logarithm).

Prediction takes what a user knows (the person's predictors, the group,
the anchor position and the hand's start and target), predicts every curve
and decodes them in the body's order: the hand meets its start and target
exactly and every link has its predicted length exactly.

Derived predictors
------------------
For both fitting and prediction the model adds these columns to the
predictor table, overriding columns of the same name: ``start_x``,
``start_y``, ``start_z``, ``target_x``, ``target_y``, ``target_z`` (the
primary end effector's start and target minus the anchor's start, metres)
and ``reach_distance`` (``|target - start|``, metres). Formulas may use
them, and every subject and trial column.
"""

from __future__ import annotations

import dataclasses
import hashlib
import io as _io
import json
import math
import os
import warnings
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass
from dataclasses import field as dataclass_field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
from numpy.typing import NDArray

from . import stretchpivot as _sp
from . import trajectory
from ._progress import track
from .basis import BSplineBasis
from .body import BodySpec, ChainSpec, Step, body_from_dict, builtin_bodies, load_body
from .design import Design
from .errors import (
    DatasetError,
    InsufficientDataError,
    ModelFileError,
    MotionRegError,
    NotFittedError,
    OutOfRangeWarning,
    PredictorError,
    UnreachableTargetError,
)
from .io import atomic_path
from .motion import Motion, MotionDataset
from .regression import (
    FunctionalRegression,
    fit_huber,
    fit_least_squares,
    huber_irls,
    ridge_penalty,
)
from .stretchpivot import Chain, expit, logit

__all__ = ["FORMAT_NAME", "FORMAT_VERSION", "KernelLocal", "MotionModel", "Partition"]

FloatArray = NDArray[np.float64]

#: Name and version written into every saved model file.
FORMAT_NAME = "motionreg-model"
FORMAT_VERSION = 2
#: Versions this release reads (1: before "plane" hand curves; its models are "polar").
READABLE_VERSIONS = (1, 2)

DEFAULT_FORMULA = (
    "stature_m + start_x + start_y + start_z + target_x + target_y + target_z"
)
#: Ridge alphas tried by ``shrinkage="cv"`` (see :func:`motionreg.regression.ridge_penalty`).
#: The ``shrinkage`` values that choose alphas by inner cross-validation.
SHRINKAGE_CV = ("cv", "cv-each")
SHRINKAGE_GRID = (0.0, 0.01, 0.03, 0.1, 0.3, 1.0, 3.0, 10.0, 30.0, 100.0, 1e3, 1e4)

DERIVED = ("start_x", "start_y", "start_z", "target_x", "target_y", "target_z", "reach_distance")
_TRAJ = ("v", "r", "cos", "sin")
#: Regressed hand-path curves of each ``hand_curves`` choice (the decoder always reads _TRAJ).
_HAND_CURVES = {"polar": (("v", "r", "cos", "sin"), (True, True, False, False)),
                "plane": (("v", "x1", "x2"), (True, True, True))}
#: Decode predictions with the compiled whole-body program (one numba kernel per
#: chunk) when the decode backend (``stretchpivot.DECODE_BACKEND``) allows numba;
#: False: always the step-by-step numpy path (the reference).
_USE_PROGRAM = True
#: With the program: predict whole tables by the fused row kernel
#: (:func:`motionreg._kernels.predict_rows`: coefficients, curves and decoding of one
#: row at a time); False: the chunked path (curves in numpy, then
#: :func:`motionreg._kernels.decode_rows` per chunk).
_USE_FUSED = True
# operation codes and table columns of the program: the values of motionreg._kernels'
# OP_* and PROG_* (repeated here so that building a program does not import numba;
# tests/test_model_kernel.py checks that they agree)
_OP = {"anchor_fixed": 0, "anchor_cartesian": 1, "primary": 2, "trajectory": 3,
       "cartesian": 4, "attachment": 5, "chain": 6, "open": 7}
_OP_COL, _PROG_STEP, _PROG_MARKER, _PROG_C0, _PROG_S0, _PROG_EXTRA, _PROG_CHAIN, _N_PROG = (
    0, 1, 2, 4, 8, 15, 17, 19)
_XYZ = ("x", "y", "z")


# ----------------------------------------------------------------- local fits
@dataclass(frozen=True)
class Partition:
    """Separate models for regions of one predictor (e.g. shelf height).

    Region ``k`` holds rows with ``edges[k-1] <= table[column] < edges[k]``
    (open-ended at both extremes).
    """

    column: str
    edges: tuple[float, ...]

    def regions(self, values: FloatArray) -> NDArray[np.int64]:
        return np.searchsorted(np.asarray(self.edges, dtype=float), values, side="right")

    @property
    def n_regions(self) -> int:
        return len(self.edges) + 1

    def to_dict(self) -> dict[str, Any]:
        return {"kind": "partition", "column": self.column, "edges": list(self.edges)}


@dataclass(frozen=True)
class KernelLocal:
    """Kernel-weighted local fits blended smoothly over target space.

    Models are fitted at ``n_centres`` centres in the space of ``columns``
    (k-means of the training rows), each with Gaussian weights
    ``exp(-d^2 / (2 h^2))`` of the distance ``d`` to its centre. A
    prediction blends the centres' coefficients with the same normalised
    weights at its own point, so predictions vary continuously with the
    target (no border effects). ``bandwidth`` ``h`` in the columns' units
    (metres for targets); default the median distance from a centre to its
    nearest other centre.
    """

    columns: tuple[str, ...] = ("target_x", "target_y", "target_z")
    n_centres: int = 6
    bandwidth: float | None = None
    seed: int = 0

    def to_dict(self) -> dict[str, Any]:
        return {"kind": "kernel", "columns": list(self.columns), "n_centres": self.n_centres,
                "bandwidth": self.bandwidth, "seed": self.seed}


def _local_from_dict(d: Mapping[str, Any] | None) -> Partition | KernelLocal | None:
    if d is None:
        return None
    if d.get("kind") == "partition":
        return Partition(str(d["column"]), tuple(float(e) for e in d["edges"]))
    if d.get("kind") == "kernel":
        bw = d.get("bandwidth")
        return KernelLocal(tuple(d["columns"]), int(d["n_centres"]),
                           None if bw is None else float(bw), int(d.get("seed", 0)))
    raise PredictorError(f"unknown local model kind {d.get('kind')!r}; expected 'partition' "
                         "or 'kernel'")


def _loso_ridge_alpha(x: FloatArray, y: FloatArray, subjects: NDArray[Any],
                      blocks: Sequence[slice]) -> list[float]:
    """Per block of columns, the alpha of :data:`SHRINKAGE_GRID` with least held-out error.

    Ridge least squares on the coefficient matrix ``y`` (n, q), each column
    standardised by its spread; the rows of one subject are held out
    together; a block's error is the sum over its columns (a block is one
    response function's B-spline coefficients). Ties go to the smaller alpha.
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


def _cv_alphas(x: FloatArray, y: FloatArray, subjects: NDArray[Any], blocks: Sequence[slice],
               mode: str) -> list[float]:
    """One alpha per block: shared by all blocks (``"cv"``) or per block (``"cv-each"``)."""
    if mode == "cv":
        return _loso_ridge_alpha(x, y, subjects, [slice(0, y.shape[1])]) * len(blocks)
    return _loso_ridge_alpha(x, y, subjects, blocks)


def _kernel_weights(points: FloatArray, centres: FloatArray, h: float) -> FloatArray:
    d2 = ((points[:, None, :] - centres[None, :, :]) ** 2).sum(-1)
    logw = -d2 / (2.0 * h * h)
    logw -= logw.max(axis=1, keepdims=True)
    w = np.exp(logw)
    return np.asarray(w / w.sum(axis=1, keepdims=True), dtype=np.float64)


# ----------------------------------------------------------------- helpers
def _key(link: tuple[str, str]) -> str:
    a, b = sorted(link)
    return f"{a}-{b}"


def _unit(v: FloatArray) -> FloatArray:
    n = np.linalg.norm(v, axis=-1, keepdims=True)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.asarray(v / n, dtype=np.float64)


def _group_key(body: BodySpec, row: Mapping[str, Any]) -> tuple[str, ...]:
    return tuple(str(row[c]) for c in body.group_by)


def _response_names(body: BodySpec, steps: Sequence[Step], chains: Mapping[str, Chain],
                    hand_curves: str = "polar") -> tuple[list[str], list[bool], list[str]]:
    """Curve responses (with drop_ends flags) and scalar responses of one plan."""
    hand_names, hand_drop = _HAND_CURVES[hand_curves]
    curves: list[str] = []
    drop: list[bool] = []
    scalars: list[str] = ["log_duration"]
    for s in steps:
        if s.kind == "anchor":
            if body.anchor_motion == "cartesian":
                curves += [f"{body.anchor}.d{a}" for a in _XYZ]
                drop += [False] * 3
        elif s.kind in ("primary", "trajectory"):
            m = body.primary if s.kind == "primary" else s.spec.marker
            curves += [f"{m}.{c}" for c in hand_names]
            drop += list(hand_drop)
            if s.kind == "trajectory":
                scalars += [f"{m}.{end}_d{a}" for end in ("start", "end") for a in _XYZ]
        elif s.kind == "cartesian":
            curves += [f"{s.spec.marker}.{a}" for a in _XYZ]
            drop += [False] * 3
        elif s.kind == "attachment":
            curves += [f"{s.spec.marker}.u{a}" for a in _XYZ]
            drop += [False] * 3
            if s.spec.length_column is None:
                scalars.append(f"{s.spec.marker}.length")
        elif s.kind == "chain":
            ch = chains[s.spec.name]
            curves += [f"{s.spec.name}:{p}" for p in ch.param_names]
            drop += [False] * ch.n_params
        elif s.kind == "open":
            for b in s.spec.markers[1:]:
                curves += [f"{b}.d{a}" for a in _XYZ]
                drop += [False] * 3
    return curves, drop, scalars


# ----------------------------------------------------------------- sub-models
@dataclass
class _SubModel:
    """The regressions of one group (and region): curves and scalars."""

    curve_names: list[str]
    scalar_names: list[str]
    reg: FunctionalRegression
    scalar_coef: FloatArray  # (p, n_scalars)
    n_motions: int


class MotionModel:
    """Regression model of motion with exact endpoint constraints (Faraway 2003).

    Parameters
    ----------
    body : str, path or BodySpec, default "box-lift-23"
        A built-in body name, a TOML file or a :class:`~motionreg.body.BodySpec`.
    formula : str, optional
        Model formula of the curve and duration regressions, on subject and
        trial columns and the derived predictors (see the module docstring).
        Default ``"stature_m + start_x + start_y + start_z + target_x +
        target_y + target_z"``.
    n_basis : int, default 8
        Cubic B-spline basis functions per curve.
    robust : {"huber", None}, default "huber"
        Huber IRLS (t = 1.345, MAD scale) or least squares.
    unit : {"column", "row"}, default "column"
        Robust weights per coefficient column or per whole motion.
    local : Partition, KernelLocal or None
        Local fits in target space (within each group).
    length_formula : str, default "stature_m"
        Subject-level regression of every segment length.
    eps : float, default 1e-4
        Observed stretch values are clipped to ``[eps, 1 - eps]`` before the logit.
    shrinkage : float, "cv" or "cv-each", default "cv"
        Ridge shrinkage of every regression's slopes toward the intercept-only
        fit (:func:`motionreg.regression.ridge_penalty`). 0 is the paper's
        unpenalised estimator. ``"cv"`` chooses one alpha for all the curves
        of a group (and region), ``"cv-each"`` one per response function;
        both also one per scalar response (log duration, ...). The choice is
        by leave-one-subject-out cross-validation *within the training data*
        (ridge least squares on the B-spline coefficients, each standardised
        by its spread, over the grid :data:`SHRINKAGE_GRID`); the alphas are in
        ``shrinkage_``. One alpha per group is one noisy choice instead of
        one per curve, and predicts better on both data sets of
        docs/results.md; with few subjects the chosen shrinkage is strong.
    max_gap : float or None, default 0.1
        Gaps (NaN runs) in the body's markers up to this long (s) are filled
        by cubic spline before fitting; motions with longer gaps are dropped
        (listed in ``dropped_``, each logged). None: no filling (motions
        must then have enough observed frames for every curve).
    hand_curves : {"cv", "plane", "polar"}, default "cv"
        How the radial deviation of each modelled hand path is regressed
        (the axial velocity ``v`` is regressed in both). ``"polar"`` (the
        paper): ``r`` (zero at the ends), ``cos(phi)`` and ``sin(phi)``, each
        regressed on its own. ``"plane"``: its two components
        ``x1 = r cos(phi)`` and ``x2 = r sin(phi)`` across the start-target
        axis, both zero at the ends. The two describe the same path; they
        differ in what a regression averages: "plane" averages offset
        vectors (the least-squares prediction of the offset, pulled towards
        the straight line where the angle scatters, as it does where ``r``
        is small and at the ends, where ``phi`` is undefined), "polar"
        averages radius and angle apart (keeps the bulge of a path whose
        angle varies systematically). ``"cv"``: per group (and region), the
        one whose hand paths predict better in leave-one-subject-out
        cross-validation within the training data (median over motions of
        the time-averaged hand distance; ties to "polar"); the choices are in
        ``hand_curves_``.

    Attributes (after fit)
    ----------------------
    body_ : BodySpec
    groups_ : list of tuple
        The group keys (values of ``body.group_by``) that have a model.
    n_clipped_ : int
        Stretch values clipped when encoding the training data.
    ranges_ : dict
        Training range (min, max) of every numeric predictor used.
    dropped_ : list of (trial, reason)
        Motions left out of the fit because of long gaps.
    """

    def __init__(
        self,
        body: str | os.PathLike[str] | BodySpec = "box-lift-23",
        *,
        formula: str | None = None,
        n_basis: int = 8,
        robust: str | None = "huber",
        unit: str = "column",
        local: Partition | KernelLocal | None = None,
        length_formula: str = "stature_m",
        eps: float = 1e-4,
        shrinkage: float | str = "cv",
        max_gap: float | None = 0.1,
        hand_curves: str = "cv",
    ) -> None:
        self.hand_curves = hand_curves
        self.body = body
        self.formula = formula
        self.n_basis = n_basis
        self.robust = robust
        self.unit = unit
        self.local = local
        self.length_formula = length_formula
        self.eps = eps
        self.max_gap = max_gap
        self.shrinkage = shrinkage

    # ------------------------------------------------------------------ fit
    def _resolve_body(self) -> BodySpec:
        if isinstance(self.body, BodySpec):
            return self.body
        return load_body(self.body)

    def _chains(self) -> dict[str, Chain]:
        return {c.name: Chain(list(c.markers), list(c.pivots)) for c in self.body_.chains}

    def fit(self, dataset: MotionDataset, *, progress: bool = True) -> MotionModel:
        """Fit every regression of the model on ``dataset``; returns ``self``.

        Raises
        ------
        DatasetError
            A marker of the body missing from a motion, or a group column
            missing from the table.
        InsufficientDataError
            A group (or region) with too few motions for its predictors.
        """
        body = self._resolve_body()
        if self.shrinkage not in SHRINKAGE_CV:
            try:
                bad = not float(self.shrinkage) >= 0
            except (TypeError, ValueError):
                bad = True
            if bad:
                raise PredictorError(f"shrinkage must be a number >= 0, 'cv' or 'cv-each', "
                                     f"got {self.shrinkage!r}")
        if self.hand_curves not in (*_HAND_CURVES, "cv"):
            raise PredictorError(f"hand_curves must be one of {sorted(_HAND_CURVES)} or 'cv', "
                                 f"got {self.hand_curves!r}")
        self.body_ = body
        self.formula_ = self.formula or DEFAULT_FORMULA
        chains = self._chains()
        self.chains_ = chains
        idx = _marker_index(body, dataset)
        self.dropped_: list[tuple[str, str]] = []
        if self.max_gap is not None:
            from .preprocess import fill_gaps_dataset

            dataset, self.dropped_ = fill_gaps_dataset(dataset, max_gap=self.max_gap,
                                                       markers=list(body.markers))
            if len(dataset) == 0:
                raise InsufficientDataError("every motion has gaps longer than max_gap="
                                            f"{self.max_gap} s; nothing left to fit")
        table = dataset.table()
        for col in body.group_by:
            if col not in table.columns:
                raise DatasetError(f"the body groups by column {col!r}, which the dataset "
                                   f"does not have; columns: {list(table.columns)}")
        idx = _marker_index(body, dataset)
        links = self._all_links()
        # Nominal segment lengths per subject (median over its motions and frames).
        lengths_m = _link_lengths(dataset, idx, links)  # (n_motions, n_links) per-motion medians
        subj = table["subject"].to_numpy()
        subjects = list(pd.unique(subj))
        nominal = np.stack([np.nanmedian(lengths_m[subj == s], axis=0) for s in subjects])
        self.link_keys_ = [_key(lk) for lk in links]
        sub_table = dataset.subjects.set_index("subject").loc[subjects].reset_index()
        self.length_design_ = Design.from_formula(self.length_formula, sub_table)
        xl = self.length_design_.transform(sub_table)
        if xl.shape[0] < xl.shape[1]:
            raise InsufficientDataError(
                f"segment lengths: {xl.shape[0]} subjects for {xl.shape[1]} predictors "
                f"({self.length_formula!r}); need at least as many subjects as predictors")
        # As many subjects as predictors (e.g. "C(subject)"): the exact fit; robust
        # weights need residual degrees of freedom.
        self.length_coef_ = (fit_huber(xl, nominal)
                             if self.robust == "huber" and xl.shape[0] > xl.shape[1]
                             else np.linalg.lstsq(xl, nominal, rcond=None)[0])
        pos_of = {s: k for k, s in enumerate(subjects)}
        per_motion_nominal = nominal[[pos_of[s] for s in subj]]
        # Encode every motion.
        enc = _encode_dataset(body, chains, dataset, idx, links, per_motion_nominal, self.eps,
                              progress=progress, hand_curves="both")
        self.n_clipped_ = enc.n_clipped
        predictors = _with_derived(table, enc.anchor0, enc.start, enc.end)
        # Group by the body's group columns.
        keys = [tuple(str(v) for v in r) for r in predictors[list(body.group_by)].to_numpy()] \
            if body.group_by else [()] * len(predictors)
        self.groups_ = sorted(set(keys))
        self.shrinkage_: dict[str, dict[str, float]] = {}
        self.hand_curves_: dict[str, str] = {}
        self.submodels_: dict[str, list[_SubModel]] = {}
        self.centres_: dict[str, FloatArray] = {}
        self.bandwidth_: dict[str, float] = {}
        numeric_ranges: dict[str, tuple[float, float]] = {}
        for g in track(self.groups_, "Fitting groups", enabled=progress):
            rows = np.flatnonzero([k == g for k in keys])
            plan = body.plan(dict(zip(body.group_by, g, strict=True)))
            t_list = [enc.t[i] for i in rows]
            tab = predictors.iloc[rows].reset_index(drop=True)
            gk = "|".join(g)
            mode = self.hand_curves
            if mode == "cv":
                paths = [dataset.motions[i].positions[:, idx[i][list(body.markers).index(
                    body.primary)]] for i in rows]
                mode = self._choose_hand_curves(tab, [enc.curves[i] for i in rows], t_list,
                                                paths, f"group {gk or '(all)'}")
            self.hand_curves_[gk] = mode
            names, drop, scalars = _response_names(body, plan, chains, mode)
            curves_list = [np.stack([enc.curves[i][n] for n in names]) for i in rows]
            scal = np.array([[enc.scalars[i].get(n, np.nan) for n in scalars] for i in rows])
            subs, centres, h = self._fit_group(tab, names, drop, scalars, curves_list, t_list,
                                               scal, gk)
            self.submodels_[gk] = subs
            if centres is not None:
                self.centres_[gk] = centres
                self.bandwidth_[gk] = h
            for v in subs[0].reg.design_.variables:
                if v in tab.columns and pd.api.types.is_numeric_dtype(tab[v]):
                    lo, hi = float(tab[v].min()), float(tab[v].max())
                    old = numeric_ranges.get(v, (lo, hi))
                    numeric_ranges[v] = (min(lo, old[0]), max(hi, old[1]))
        self.ranges_ = numeric_ranges
        self.n_motions_ = len(dataset)
        self._compile()
        return self

    def _all_links(self) -> list[tuple[str, str]]:
        body = self.body_
        links = list(body.links)
        for a in body.attachments:
            if frozenset((a.marker, a.to)) not in {frozenset(lk) for lk in links}:
                links.append((a.marker, a.to))
        return links

    def _fit_one(self, tab: pd.DataFrame, names: list[str], drop: list[bool],
                 scalars: list[str], curves: list[FloatArray], ts: list[FloatArray],
                 scal: FloatArray, weights: FloatArray | None, where: str) -> _SubModel:
        n = len(tab)
        alpha, scalar_alpha = self._choose_shrinkage(tab, names, drop, curves, ts, scal, where)
        self.shrinkage_[where] = dict(zip(names + scalars, alpha + scalar_alpha, strict=True))
        reg = FunctionalRegression(self.formula_, n_basis=self.n_basis, drop_ends=drop,
                                   robust=self.robust,  # type: ignore[arg-type]
                                   unit=self.unit,  # type: ignore[arg-type]
                                   alpha=alpha)
        try:
            reg.fit(tab, curves, t=ts, sample_weight=weights)
        except InsufficientDataError as exc:
            raise InsufficientDataError(f"{where}: {exc}") from None
        x = reg.design_.transform(tab)
        if x.shape[0] <= x.shape[1]:
            raise InsufficientDataError(
                f"{where}: {x.shape[0]} motions for {x.shape[1]} predictors; need more motions "
                "or a smaller formula")
        coef = np.zeros((x.shape[1], len(scalars)))
        for j in range(len(scalars)):
            ok = np.isfinite(scal[:, j])
            if ok.sum() <= x.shape[1]:
                coef[:, j] = np.nan
                continue
            sw = None if weights is None else weights[ok]
            pen = (ridge_penalty(x[ok], scalar_alpha[j], sample_weight=sw)
                   if scalar_alpha[j] > 0 else None)
            if self.robust == "huber":
                coef[:, j] = fit_huber(x[ok], scal[ok, j][:, None], sample_weight=sw,
                                       penalty=pen)[:, 0]
            else:
                coef[:, j] = fit_least_squares(x[ok], scal[ok, j], sample_weight=sw,
                                               penalty=pen)
        return _SubModel(names, scalars, reg, coef, n)

    def _choose_shrinkage(self, tab: pd.DataFrame, names: list[str], drop: list[bool],
                          curves: list[FloatArray], ts: list[FloatArray], scal: FloatArray,
                          where: str) -> tuple[list[float], list[float]]:
        """Ridge alphas of one sub-model, one per curve response and per scalar response.

        Fixed (``shrinkage`` a number), or chosen by leave-one-subject-out
        cross-validation within the training rows (``"cv"``, ``"cv-each"``).
        """
        n_s = scal.shape[1]
        if self.shrinkage not in SHRINKAGE_CV:
            try:
                alpha = float(self.shrinkage)
            except (TypeError, ValueError):
                raise PredictorError(f"shrinkage must be a number >= 0 or 'cv', got "
                                     f"{self.shrinkage!r}") from None
            if not alpha >= 0:
                raise PredictorError(f"shrinkage must be >= 0, got {alpha}")
            return [alpha] * len(names), [alpha] * n_s
        subjects = tab["subject"].astype(str).to_numpy()
        if np.unique(subjects).size < 3:
            return [0.0] * len(names), [0.0] * n_s
        probe = FunctionalRegression(self.formula_, n_basis=self.n_basis, drop_ends=drop)
        x = Design.from_formula(self.formula_, tab).transform(tab)
        try:
            y, _, slices = probe._coefficients(curves, ts, len(tab))
        except InsufficientDataError as exc:
            raise InsufficientDataError(f"{where}: {exc}") from None
        curve_alpha = _cv_alphas(x, y, subjects, slices, str(self.shrinkage))
        scalar_alpha = [
            _loso_ridge_alpha(x[np.isfinite(scal[:, j])], scal[np.isfinite(scal[:, j]), j:j + 1],
                              subjects[np.isfinite(scal[:, j])], [slice(0, 1)])[0]
            if np.isfinite(scal[:, j]).sum() > x.shape[1] + 2 else 0.0
            for j in range(n_s)]
        return curve_alpha, scalar_alpha

    def _choose_hand_curves(self, tab: pd.DataFrame, curves: Sequence[Mapping[str, FloatArray]],
                            ts: Sequence[FloatArray], paths: Sequence[FloatArray],
                            where: str) -> str:
        """``"plane"`` or ``"polar"``: the better hand model by inner leave-one-subject-out.

        For each choice, the primary hand's curves are fitted (the model's
        formula, robustness and, for ``shrinkage="cv"`` or ``"cv-each"``, ridge alphas chosen
        on the training rows) without each subject in turn; the held-out
        paths are decoded from their own start and target and scored by the
        time-averaged distance to the observed path. The median over motions
        decides; ties (and fewer than 3 subjects) go to "polar", the paper's.
        """
        subjects = tab["subject"].astype(str).to_numpy()
        uniq = np.unique(subjects)
        if uniq.size < 3:
            return "polar"
        body = self.body_
        m = body.primary
        x = Design.from_formula(self.formula_, tab).transform(tab)
        # held-out motions decoded in batches of one frame count (shared normalised times)
        nf = np.array([t.size for t in ts])
        score: dict[str, float] = {}
        for mode in ("polar", "plane"):
            hand_names, hand_drop = _HAND_CURVES[mode]
            cs = [np.stack([c[f"{m}.{k}"] for k in hand_names]) for c in curves]
            probe = FunctionalRegression(self.formula_, n_basis=self.n_basis,
                                         drop_ends=list(hand_drop))
            try:
                y, bases, slices = probe._coefficients(cs, list(ts), len(tab))
            except InsufficientDataError as exc:
                raise InsufficientDataError(f"{where}: {exc}") from None
            alphas = (_cv_alphas(x, y, subjects, slices, str(self.shrinkage))
                      if self.shrinkage in SHRINKAGE_CV
                      else [float(self.shrinkage)] * len(slices))
            errs: list[FloatArray] = []
            for sj in uniq:
                tr, te = subjects != sj, subjects == sj
                if tr.sum() <= x.shape[1] + 1:
                    return "polar"
                pen = np.zeros((y.shape[1], x.shape[1]))
                unit_pen = ridge_penalty(x[tr], 1.0)
                for a_k, sl in zip(alphas, slices, strict=True):
                    pen[sl] = a_k * unit_pen
                try:
                    coef = (huber_irls(x[tr], y[tr], unit=self.unit,  # type: ignore[arg-type]
                                       groups=slices, penalty=pen).coef
                            if self.robust == "huber"
                            else fit_least_squares(x[tr], y[tr], penalty=pen))
                except InsufficientDataError:
                    # a held-out subject takes a level with it (e.g. the oracle's
                    # C(subject)): no leave-one-subject-out score; the paper's choice
                    return "polar"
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
        return "plane" if score["plane"] < score["polar"] else "polar"

    def _fit_group(self, tab: pd.DataFrame, names: list[str], drop: list[bool],
                   scalars: list[str], curves: list[FloatArray], ts: list[FloatArray],
                   scal: FloatArray, gk: str
                   ) -> tuple[list[_SubModel], FloatArray | None, float]:
        where = f"group {gk or '(all)'}"
        local = self.local
        if local is None:
            return [self._fit_one(tab, names, drop, scalars, curves, ts, scal, None, where)], \
                None, 0.0
        if isinstance(local, Partition):
            if local.column not in tab.columns:
                raise PredictorError(f"local partition column {local.column!r} is not a "
                                     f"predictor; columns: {list(tab.columns)}")
            reg_of = local.regions(tab[local.column].to_numpy(dtype=float))
            subs = []
            for k in range(local.n_regions):
                sel = np.flatnonzero(reg_of == k)
                if sel.size == 0:
                    raise InsufficientDataError(f"{where}: region {k} of {local.column} (edges "
                                                f"{list(local.edges)}) has no motions")
                subs.append(self._fit_one(tab.iloc[sel].reset_index(drop=True), names, drop,
                                          scalars, [curves[i] for i in sel], [ts[i] for i in sel],
                                          scal[sel], None, f"{where}, region {k}"))
            return subs, None, 0.0
        # Kernel-weighted local fits at centres.
        for c in local.columns:
            if c not in tab.columns:
                raise PredictorError(f"kernel column {c!r} is not a predictor; columns: "
                                     f"{list(tab.columns)}")
        pts = tab[list(local.columns)].to_numpy(dtype=float)
        centres = _kmeans(pts, min(local.n_centres, len(np.unique(pts, axis=0))), local.seed)
        if local.bandwidth is not None:
            h = float(local.bandwidth)
        elif len(centres) > 1:
            d = np.linalg.norm(centres[:, None] - centres[None], axis=-1)
            np.fill_diagonal(d, np.inf)
            h = float(np.median(d.min(axis=1)))
        else:
            h = 1.0
        w = np.exp(-((pts[:, None, :] - centres[None]) ** 2).sum(-1) / (2 * h * h))
        n_pred = Design.from_formula(self.formula_, tab).n_columns
        subs = []
        for ci in range(len(centres)):
            wc = np.maximum(w[:, ci], 1e-12)
            n_eff = float(wc.sum() ** 2 / (wc**2).sum())
            if n_eff <= 2 * n_pred:
                raise InsufficientDataError(
                    f"{where}, kernel centre {ci} at {np.round(centres[ci], 3).tolist()}: its "
                    f"weights amount to {n_eff:.1f} effective motions for {n_pred} "
                    f"predictors (bandwidth {h:.3g}); use fewer centres, a wider bandwidth "
                    "or a smaller formula")
            try:
                subs.append(self._fit_one(tab, names, drop, scalars, curves, ts, scal, wc,
                                          f"{where}, kernel centre {ci}"))
            except (InsufficientDataError, ValueError) as exc:
                raise InsufficientDataError(
                    f"{exc}; use fewer centres, a wider bandwidth or a smaller formula"
                ) from None
        return subs, centres, h

    # ------------------------------------------------------------- compile
    def _compile(self) -> None:
        """Precompute what predict needs: per group coefficient blocks and basis matrices."""
        self._bases: dict[tuple[int, bool], BSplineBasis] = {}
        self._plans = {("|".join(g)): self.body_.plan(dict(zip(self.body_.group_by, g,
                                                                strict=True)))
                       for g in self.groups_}
        self._order = _global_order(self._plans)
        self._midx = {m: j for j, m in enumerate(self.body_.markers)}
        # per group: coefficient columns of the curves sharing one basis, as (K_b, m_b) blocks
        self._curve_blocks: dict[str, list[tuple[BSplineBasis, NDArray[np.intp],
                                                 NDArray[np.intp]]]] = {}
        self._curve_index: dict[str, int] = {}
        self._scalar_index: dict[str, int] = {}
        self._scalar_slots: dict[str, NDArray[np.intp]] = {}
        for gk, subs in self.submodels_.items():
            reg = subs[0].reg
            by_basis: dict[BSplineBasis, list[int]] = {}
            for k, b in enumerate(reg.bases_):
                by_basis.setdefault(b, []).append(k)
            blocks = []
            for b, ks in by_basis.items():
                sel = np.array([np.arange(reg.coef_slices_[k].start, reg.coef_slices_[k].stop)
                                for k in ks], dtype=np.intp)
                slots = np.array([self._curve_index.setdefault(subs[0].curve_names[k],
                                                               len(self._curve_index))
                                  for k in ks], dtype=np.intp)
                blocks.append((b, sel, slots))
            self._curve_blocks[gk] = blocks
            self._scalar_slots[gk] = np.array(
                [self._scalar_index.setdefault(nm, len(self._scalar_index))
                 for nm in subs[0].scalar_names], dtype=np.intp)
        # groups with "plane" hand curves: the decoder's r, cos, sin slots, from x1, x2
        self._plane_slots: dict[str, list[tuple[int, int, int, int, int]]] = {}
        ci = self._curve_index
        for gk, subs in self.submodels_.items():
            for m in [self.body_.primary, *(t.marker for t in self.body_.trajectories)]:
                if f"{m}.x1" in subs[0].curve_names:
                    r, c, s_ = (ci.setdefault(f"{m}.{k}", len(ci)) for k in ("r", "cos", "sin"))
                    self._plane_slots.setdefault(gk, []).append(
                        (ci[f"{m}.x1"], ci[f"{m}.x2"], r, c, s_))
        self.__dict__.pop("_psi_cache", None)
        self.__dict__.pop("_map_cache", None)
        self.__dict__.pop("_fused_cache", None)
        # every group with the same design: one design matrix per prediction chunk
        designs = {json.dumps(subs[0].reg.design_.to_dict(), sort_keys=True, default=str)
                   for subs in self.submodels_.values()}
        self._shared_design = len(designs) == 1
        self._program = self._compile_program()
        # the input columns prediction reads (others in a table are ignored)
        wanted = {f"{p}_{a}" for p in ("anchor", "start", "target") for a in _XYZ}
        wanted |= set(self.body_.group_by) | set(self.length_design_.variables)
        wanted |= {f"{t.marker}_{e}_{a}" for t in self.body_.trajectories
                   for e in ("start", "target") for a in _XYZ}
        wanted |= {a.length_column for a in self.body_.attachments if a.length_column}
        for subs in self.submodels_.values():
            wanted |= set(subs[0].reg.design_.variables)
        if isinstance(self.local, Partition):
            wanted.add(self.local.column)
        elif isinstance(self.local, KernelLocal):
            wanted |= set(self.local.columns)
        self._input_columns = wanted
        # the inputs read as numbers (checked finite, within the body's bounds)
        numeric = {c for c in wanted if c.split("_")[-1] in _XYZ and (
            c.startswith(("anchor_", "start_", "target_")) or "_start_" in c
            or "_target_" in c)}
        numeric |= {a.length_column for a in self.body_.attachments if a.length_column}
        if isinstance(self.local, Partition):
            numeric.add(self.local.column)
        elif isinstance(self.local, KernelLocal):
            numeric |= set(self.local.columns)
        all_designs = [self.length_design_, *(subs[0].reg.design_
                                              for subs in self.submodels_.values())]
        for d in all_designs:
            for cf in d._compiled.values():
                if cf.levels is None:
                    numeric |= set(cf.names)
        self._numeric_inputs = sorted(numeric - set(self.body_.group_by))
        # may be NaN in a row: secondary ends (then predicted) and box widths (checked per
        # group in _check_lengths)
        self._optional_inputs = {c for c in numeric if "_start_" in c or "_target_" in c}
        self._optional_inputs |= {a.length_column for a in self.body_.attachments
                                  if a.length_column}
        self._bounds = {b.column: b for b in self.body_.predictors}

    def inputs_from_dataset(self, dataset: MotionDataset) -> pd.DataFrame:
        """The prediction inputs of every motion of ``dataset``, as :meth:`predict` takes them.

        One row per motion: the subject and trial columns, the anchor's
        position at the first frame, the primary end effector's first and last
        positions (``start_*``, ``target_*``) and, for secondary trajectories,
        their first and last positions (``<marker>_start_*``, ``<marker>_target_*``),
        all in metres in the dataset's frame. This is what a user would know
        about a motion before it happens; evaluation predicts from it.
        """
        body = self.body_ if hasattr(self, "body_") else self._resolve_body()
        table = dataset.table()
        n = len(dataset)
        cols: dict[str, FloatArray] = {}
        names = [("anchor", body.anchor, 0), ("start", body.primary, 0),
                 ("target", body.primary, -1)]
        names += [(f"{t.marker}_{e}", t.marker, fr) for t in body.trajectories
                  for e, fr in (("start", 0), ("target", -1))]
        for prefix, marker, frame in names:
            arr = np.empty((n, 3))
            for i, m in enumerate(dataset.motions):
                arr[i] = m.positions[frame, m.index(marker)]
            for j, a in enumerate(_XYZ):
                cols[f"{prefix}_{a}"] = arr[:, j]
        out = table.drop(columns=[c for c in cols if c in table.columns])
        return pd.concat([out.reset_index(drop=True), pd.DataFrame(cols)], axis=1)

    @property
    def input_columns(self) -> list[str]:
        """The prediction input columns this model reads (others are ignored), sorted."""
        self._check_fitted()
        return sorted(self._input_columns)

    def _check_inputs(self, cols: Mapping[str, NDArray[Any]]) -> dict[str, NDArray[Any]]:
        """Numeric inputs as float arrays, finite and within the body's bounds.

        Raises PredictorError naming the column and the (1-based) row.
        """
        out = dict(cols)
        for c in self._numeric_inputs:
            a = cols.get(c)
            if a is None:
                continue
            if a.dtype.kind not in "biuf":
                num = pd.to_numeric(pd.Series(a, dtype=object), errors="coerce").to_numpy(
                    dtype=np.float64)
                bad = np.flatnonzero(np.isnan(num) & ~pd.isna(pd.Series(a, dtype=object))
                                     .to_numpy())
                if bad.size:
                    raise PredictorError(f"column {c!r}, row {int(bad[0]) + 1}: expected a "
                                         f"number, found {a[bad[0]]!r}")
                a = num
            elif a.dtype.kind == "b":
                a = a.astype(np.float64)
            if a.shape == (1,):  # one row: plain Python is ~20x quicker than numpy here
                x = float(a[0])
                b = self._bounds.get(c)
                if not math.isfinite(x) and not (x != x and c in self._optional_inputs):
                    raise PredictorError(f"column {c!r}, row 1: expected a finite number, "
                                         f"found {x}")
                if b is not None and math.isfinite(x) and b.violation(x) is not None:
                    raise PredictorError(f"row 1: {b.violation(x)}")
                out[c] = a
                continue
            fin = np.isfinite(a) | (np.isnan(a) & (c in self._optional_inputs))
            if not fin.all():
                i = int(np.flatnonzero(~fin)[0])
                raise PredictorError(f"column {c!r}, row {i + 1}: expected a finite number, "
                                     f"found {a[i]}")
            b = self._bounds.get(c)
            if b is not None:
                with np.errstate(invalid="ignore"):
                    low = (a < b.min) if b.min is not None else np.zeros(a.shape, bool)
                    if b.positive:
                        low |= a <= 0
                    if b.max is not None:
                        low |= a > b.max
                if low.any():
                    i = int(np.flatnonzero(low)[0])
                    raise PredictorError(f"row {i + 1}: {b.violation(float(a[i]))}")
            out[c] = a
        return out

    def _check_names(self, names: Sequence[str]) -> None:
        """Unknown input names are errors listing the known ones."""
        known = self._input_columns | {"start", "target", "anchor"}
        unknown = sorted(str(k) for k in names if k not in known)
        if unknown:
            raise PredictorError(f"unknown prediction input(s) {unknown}; this model reads "
                                 f"{sorted(self._input_columns)}")

    def _check_fitted(self) -> None:
        if not hasattr(self, "submodels_"):
            raise NotFittedError("this MotionModel is not fitted yet; call fit first")

    # ------------------------------------------------------------- predict
    def predict(
        self,
        rows: pd.DataFrame | Mapping[str, Any] | Sequence[Mapping[str, Any]] | None = None,
        *,
        n_frames: int = 50,
        **values: Any,
    ) -> list[Motion]:
        """Predict motions, one per row of inputs.

        Parameters
        ----------
        rows : DataFrame, mapping or sequence of mappings, optional
            One row per motion to predict. Columns: the formula's subject and
            trial predictors (e.g. ``stature_m``, ``age``, ``sex``), the
            group columns (e.g. ``phase``), the anchor position
            ``anchor_x, anchor_y, anchor_z`` (metres), the primary end
            effector's ``start_x, start_y, start_z`` and ``target_x,
            target_y, target_z`` (metres, world frame), columns named in the
            body (e.g. ``box_width_m``) and, optionally, the start and target
            of secondary end effectors (``LGRIP_start_x``, ...; predicted
            when absent).
        n_frames : int, default 50
            Frames of each predicted motion, evenly spaced over its
            predicted duration.
        **values
            Instead of ``rows``: one motion's inputs as keyword arguments.
            ``start`` / ``target`` / ``anchor`` may be given as 3-sequences.

        Returns
        -------
        list of Motion
            Positions in metres; times from 0 to the predicted duration (s).
            ``metadata`` holds ``duration_s``, the inputs and ``n_clamped``.

        Raises
        ------
        UnreachableTargetError
            A start or target out of the predicted person's reach.
        PredictorError
            A missing input column or an unknown categorical level.
        """
        self._check_fitted()
        if values:
            self._check_names(list(values))
        elif isinstance(rows, Mapping):
            self._check_names(list(rows))
        table = self._input_table(rows, values)
        from ._resources import check_memory

        if isinstance(n_frames, int) and len(table):
            # positions, then one Motion (a copy) per row
            check_memory(2.3 * len(table) * n_frames * len(self.body_.markers) * 3 * 8,
                         f"predicting {len(table)} motion(s) of {n_frames} frames",
                         "predict fewer rows at a time (or use predict_positions with a "
                         "reused out= array), or fewer frames")
        pos, dur, info = self.predict_positions(table, n_frames=n_frames)
        out = []
        markers = list(self.body_.markers)
        records = table.to_dict("records")
        for i in range(len(table)):
            times = np.linspace(0.0, float(dur[i]), n_frames)
            meta = {"duration_s": float(dur[i]), "inputs": records[i],
                    "n_clamped": int(info["n_clamped"][i]), "predicted_by": "motionreg"}
            out.append(Motion(pos[i], markers, times=times, metadata=meta,
                              name=f"predicted_{i}"))
        return out

    @staticmethod
    def _input_table(rows: Any, values: Mapping[str, Any]) -> pd.DataFrame:
        if rows is None:
            rows = dict(values)
        elif values:
            raise PredictorError("give either a table of rows or keyword arguments, not both")
        if isinstance(rows, pd.DataFrame):
            table = rows.reset_index(drop=True).copy()
        elif isinstance(rows, Mapping):
            flat: dict[str, Any] = {}
            for k, v in rows.items():
                if k in ("start", "target", "anchor") and np.ndim(v) == 1 and len(v) == 3:
                    for a, x in zip(_XYZ, v, strict=True):
                        flat[f"{k}_{a}"] = float(x)
                else:
                    flat[k] = v
            table = pd.DataFrame([flat])
        else:
            table = pd.DataFrame(list(rows))
        return table

    def predict_positions(
        self, table: pd.DataFrame, *, n_frames: int = 50, chunk_size: int = 64,
        n_jobs: int = 1, out: FloatArray | None = None,
    ) -> tuple[FloatArray, FloatArray, dict[str, NDArray[Any]]]:
        """Vectorised prediction: positions (n_rows, n_frames, n_markers, 3), durations (n_rows,).

        The fast path under :meth:`predict` (no Motion objects). ``table``
        as for :meth:`predict`. Rows are processed in chunks of
        ``chunk_size`` so the working set stays in cache. The third value
        holds ``n_clamped`` per row (frames where a predicted, clamped chain
        end was moved into reach).

        When numba is available (and ``motionreg.stretchpivot.DECODE_BACKEND``
        is not ``"numpy"``), the design matrix, scalars and segment lengths of
        the whole table are computed in numpy and one compiled kernel
        (:func:`motionreg._kernels.predict_rows`) does the rest row by row:
        B-spline coefficients, curves on the time grid, and the body's whole
        decode program, on scratch that stays in cache (``chunk_size`` is then
        unused). Without numba, or for a subclass that replaces the
        coefficients, chunks are decoded step by step in numpy (or by
        :func:`motionreg._kernels.decode_rows`). All give the same positions to
        rounding level (tests/test_model_kernel.py).

        ``n_jobs`` threads (``-1``: one per CPU) share the rows of a large
        table; the compiled kernel releases the GIL, and the result is the
        same as with one thread.

        ``out``: a C-contiguous float64 array of shape (n_rows, n_frames,
        n_markers, 3) to write the positions into (and return) instead of a
        new one; for repeated large batches, reusing it saves allocating and
        first touching gigabytes of memory each time.
        """
        self._check_fitted()
        if not isinstance(n_jobs, int) or n_jobs == 0 or n_jobs < -1:
            raise PredictorError(f"n_jobs must be a positive integer or -1, got {n_jobs!r}")
        body = self.body_
        n = len(table)
        if n == 0:
            raise PredictorError("no rows to predict")
        if isinstance(n_frames, bool) or not isinstance(n_frames, int | np.integer) or (
                n_frames < 2):
            raise PredictorError(f"n_frames must be an integer of at least 2, got {n_frames!r}")
        shape = (n, n_frames, len(body.markers), 3)
        if out is None:
            from ._resources import check_memory

            per_row = n_frames * len(body.markers) * 3 * 8
            check_memory(n * per_row * 1.25 + 64 * n * 8 * len(self._input_columns),
                         f"predicting {n} row(s) of {n_frames} frames",
                         "predict in smaller batches of rows, fewer frames, or into a reused "
                         "out= array")
        if out is not None and not (isinstance(out, np.ndarray) and out.shape == shape
                                    and out.dtype == np.float64
                                    and out.flags.c_contiguous and out.flags.writeable):
            found = (f"{type(out).__name__} {getattr(out, 'dtype', '')} of shape "
                     f"{getattr(out, 'shape', '?')}" + (
                         "" if not isinstance(out, np.ndarray) or
                         (out.flags.c_contiguous and out.flags.writeable)
                         else " (not C-contiguous and writeable)"))
            raise PredictorError(f"out must be a writeable C-contiguous float64 array of shape "
                                 f"{shape} (rows, frames, markers, xyz), got {found}")
        cols = self._check_inputs(_columns(table, self._input_columns))
        need = ["anchor_x", "anchor_y", "anchor_z", "start_x", "start_y", "start_z",
                "target_x", "target_y", "target_z"]
        missing = [c for c in need if c not in cols]
        missing += [c for c in body.group_by if c not in cols]
        if missing:
            raise PredictorError(f"prediction inputs lack column(s) {missing}; each row needs "
                                 f"the group {list(body.group_by)}, the anchor position, and "
                                 "the hand's start and target (metres)")
        anchor = np.stack([cols[f"anchor_{a}"] for a in _XYZ], -1).astype(float)
        start = np.stack([cols[f"start_{a}"] for a in _XYZ], -1).astype(float)
        target = np.stack([cols[f"target_{a}"] for a in _XYZ], -1).astype(float)
        derived = dict(cols)
        for j, a in enumerate(_XYZ):
            derived[f"start_{a}"] = start[:, j] - anchor[:, j]
            derived[f"target_{a}"] = target[:, j] - anchor[:, j]
        derived["reach_distance"] = np.linalg.norm(target - start, axis=1)
        self._warn_out_of_range(derived)
        # group index of every row
        if body.group_by and n < 64:
            keys: Any = np.asarray(["|".join(str(v) for v in row) for row in
                                    zip(*(cols[c] for c in body.group_by), strict=True)],
                                   dtype=object)
        elif body.group_by:
            # vectorised: codes of each column by hashing (pandas' factorize), combined;
            # the text key ("|".join of str() of the values) only for each distinct row
            code = np.zeros(n, dtype=np.int64)
            labels: list[Any] = []
            for c in body.group_by:
                cc, uc = pd.factorize(np.asarray(cols[c], dtype=object), use_na_sentinel=False)
                code = code * len(uc) + cc
                labels.append(uc)
            ucode, inv = np.unique(code, return_inverse=True)
            texts = []
            for u in ucode.tolist():
                vals = []
                for uc in reversed(labels):
                    u, d = divmod(u, len(uc))
                    vals.append(str(uc[d]))
                texts.append("|".join(reversed(vals)))
            order = np.argsort(np.asarray(texts, dtype=object))
            rank = np.empty(len(texts), dtype=np.intp)
            rank[order] = np.arange(len(texts))
            keys = None
            uniq, gidx = np.asarray(texts, dtype=object)[order], rank[inv.reshape(-1)]
        else:
            keys = np.full(n, "", dtype=object)
        if keys is not None:
            uniq, gidx = np.unique(keys, return_inverse=True)
        for gi, gk in enumerate(uniq):
            if gk not in self.submodels_:
                raise PredictorError(f"no model for group {gk!r} of {list(body.group_by)}; "
                                     f"fitted groups: {sorted(self.submodels_)}")
            for st in self._plans[str(gk)]:
                col = st.spec.length_column if st.kind == "attachment" else None
                if col is not None and col in cols:
                    miss = np.flatnonzero((gidx == gi) & ~np.isfinite(
                        np.asarray(cols[col], dtype=np.float64)))
                    if miss.size:
                        raise PredictorError(
                            f"column {col!r}, row {int(miss[0]) + 1}: expected a finite "
                            f"number (group {gk!r} attaches {st.spec.marker} at that "
                            "distance)")
        psis = self._basis_matrices(n_frames)
        t = np.linspace(0.0, 1.0, n_frames)
        if self._fused_ok():
            return self._predict_fused(derived, cols, [str(g) for g in uniq], gidx, anchor,
                                       start, target, t, psis, n_jobs, out)
        pos = np.empty(shape) if out is None else out
        duration = np.empty(n)
        n_clamped = np.zeros(n, dtype=np.int64)
        step = max(1, chunk_size)
        names = [str(g) for g in uniq]
        dcols = {k: np.asarray(v) for k, v in derived.items()}
        icols = {k: np.asarray(v) for k, v in cols.items()}

        def run(starts: range) -> None:
            for c0 in starts:
                sl = slice(c0, min(n, c0 + step))
                self._predict_chunk(
                    {k: v[sl] for k, v in dcols.items()}, {k: v[sl] for k, v in icols.items()},
                    names, gidx[sl], anchor[sl], start[sl], target[sl], t, psis,
                    pos[sl], duration[sl], n_clamped[sl], row0=c0)

        starts = range(0, n, step)
        workers = min(len(starts), (os.cpu_count() or 1) if n_jobs == -1 else n_jobs)
        if workers <= 1:
            run(starts)
        else:
            from concurrent.futures import ThreadPoolExecutor

            self._curve_maps(n_frames, psis)  # fill the caches before the threads share them
            per = -(-len(starts) // workers)
            with ThreadPoolExecutor(max_workers=workers) as pool:
                futures = [pool.submit(run, starts[k * per:(k + 1) * per])
                           for k in range(workers)]
                for f in futures:
                    f.result()  # re-raises a worker's error (e.g. an unreachable target)
        return pos, duration, {"n_clamped": n_clamped}

    def _basis_matrices(self, n_frames: int) -> dict[BSplineBasis, FloatArray]:
        cache = self.__dict__.setdefault("_psi_cache", {})
        if n_frames not in cache:
            t = np.linspace(0.0, 1.0, n_frames)
            mats: dict[BSplineBasis, FloatArray] = {}
            for subs in self.submodels_.values():
                for b in subs[0].reg.bases_:
                    if b not in mats:
                        mats[b] = np.ascontiguousarray(b.evaluate(t).T)  # (m, n_t)
            if len(cache) > 16:
                cache.clear()
            cache[n_frames] = mats
        out: dict[BSplineBasis, FloatArray] = cache[n_frames]
        return out

    # ------------------------------------------------- fused row kernel
    def _fused_ok(self) -> bool:
        """Whether :meth:`_predict_fused` applies: numba, the program, linear coefficients."""
        if not (_USE_PROGRAM and _USE_FUSED and self._program.ok):
            return False
        # a subclass that replaces the coefficients (e.g. nearest-neighbour retrieval)
        # takes the chunked path
        if type(self)._group_coefficients is not MotionModel._group_coefficients:
            return False
        return _sp._resolve_backend(None, self._program.max_links) is not None

    def _fused_tables(self, n_t: int, psis: Mapping[BSplineBasis, FloatArray]) -> _Fused:
        """The coefficient, curve and basis tables of :func:`_kernels.predict_rows`, per n_t."""
        cache = self.__dict__.setdefault("_fused_cache", {})
        if n_t in cache:
            out: _Fused = cache[n_t]
            return out
        prog = self._program
        names = prog.group_names
        cidx = self._curve_index
        bases = list(psis)
        b_of = {b: j for j, b in enumerate(bases)}
        nb_max = -(-max(psis[b].shape[0] for b in bases) // 8) * 8  # multiple of 8
        psi_t = np.zeros((len(bases), nb_max, n_t))
        for b, j in b_of.items():
            psi_t[j, :psis[b].shape[0]] = psis[b]
        stacks = [np.vstack([sm.reg.coef_ for sm in self.submodels_[gk]]) for gk in names]
        q = max(c.shape[0] for c in stacks)
        n_coef = max(c.shape[1] for c in stacks)
        coef = np.zeros((len(names), q, n_coef))
        # scalars: each in its slot's column (kernel-local fits weight NaN-free coefficients,
        # as _group_coefficients does)
        scoef = np.zeros((len(names), q, len(self._scalar_index)))
        kernel_local = isinstance(self.local, KernelLocal)
        for g, gk in enumerate(names):
            sc = np.vstack([np.nan_to_num(sm.scalar_coef) if kernel_local else sm.scalar_coef
                            for sm in self.submodels_[gk]])
            scoef[g, :sc.shape[0], self._scalar_slots[gk]] = sc.T
        curves: list[list[tuple[int, int, int]]] = []
        stretch = set(int(k) for k in prog.stretch_slots)
        for g, gk in enumerate(names):
            coef[g, :stacks[g].shape[0], :stacks[g].shape[1]] = stacks[g]
            reg = self.submodels_[gk][0].reg
            names_g = self.submodels_[gk][0].curve_names
            curves.append([(cidx[names_g[k]], b_of[b], reg.coef_slices_[k].start)
                           for k, b in enumerate(reg.bases_)])
        n_e = max(len(c) for c in curves) + 1
        curve_tab = np.full((len(names), n_e, 3), -1, dtype=np.int64)
        n_pl = max([len(self._plane_slots.get(gk, ())) for gk in names]) + 1
        plane_tab = np.full((len(names), n_pl, 5), -1, dtype=np.int64)
        stretch_rows = []
        for g, gk in enumerate(names):
            curve_tab[g, :len(curves[g])] = curves[g]
            for e, sl in enumerate(self._plane_slots.get(gk, ())):
                plane_tab[g, e] = sl
            stretch_rows.append(sorted({c[0] for c in curves[g]} & stretch))
        stretch_tab = np.full((len(names), max(len(r) for r in stretch_rows) + 1), -1,
                              dtype=np.int64)
        for g, r in enumerate(stretch_rows):
            stretch_tab[g, :len(r)] = r
        fused = _Fused(coef=coef, curve_tab=curve_tab, psi_t=psi_t, plane_tab=plane_tab,
                       stretch_tab=stretch_tab, scoef=scoef, n_slots=len(cidx))
        if len(cache) > 4:
            cache.clear()
        cache[n_t] = fused
        return fused

    def _local_design(self, gk: str, cols: Mapping[str, NDArray[Any]]
                      ) -> tuple[FloatArray, FloatArray]:
        """Rows of ``z`` (the design row times each sub-model's weight) and the scalars.

        ``z @ vstack(coefficients of the sub-models)`` equals the coefficients of
        :meth:`_group_coefficients` (global: ``z = x``; a partition: ``x`` in
        its region's block; kernel-local: ``w_c x`` in block ``c``).
        """
        subs = self.submodels_[gk]
        x = self._design_rows(gk, cols)
        local = self.local
        if local is None:
            return x, x @ subs[0].scalar_coef
        n, p = x.shape
        z = np.zeros((n, len(subs) * p))
        scal = np.empty((n, subs[0].scalar_coef.shape[1]))
        if isinstance(local, Partition):
            region = local.regions(np.asarray(cols[local.column], dtype=float))
            for k, sm in enumerate(subs):
                r = region == k
                if r.any():
                    z[r, k * p:(k + 1) * p] = x[r]
                    scal[r] = x[r] @ sm.scalar_coef
            return z, scal
        pts = np.stack([np.asarray(cols[c], dtype=float) for c in local.columns], -1)
        w = _kernel_weights(pts, self.centres_[gk], self.bandwidth_[gk])  # (n, C)
        scal[:] = 0.0
        for c, sm in enumerate(subs):
            z[:, c * p:(c + 1) * p] = w[:, c:c + 1] * x
            scal += w[:, c:c + 1] * (x @ np.nan_to_num(sm.scalar_coef))
        return z, scal

    def _predict_fused(self, derived: Mapping[str, NDArray[Any]],
                       cols: Mapping[str, NDArray[Any]], groups: Sequence[str],
                       gidx: NDArray[np.intp], anchor: FloatArray, start: FloatArray,
                       target: FloatArray, t: FloatArray,
                       psis: Mapping[BSplineBasis, FloatArray], n_jobs: int,
                       out: FloatArray | None = None,
                       ) -> tuple[FloatArray, FloatArray, dict[str, NDArray[Any]]]:
        """:meth:`predict_positions` by :func:`_kernels.predict_rows` (all rows in one call).

        The design rows, scalars and segment lengths are computed for the whole
        table in numpy; the kernel does the rest one row at a time.
        """
        kern: Any = _sp._resolve_backend(None, self._program.max_links)
        prog = self._program
        n, n_t = len(gidx), t.size
        fused = self._fused_tables(n_t, psis)
        gpos = {gk: j for j, gk in enumerate(prog.group_names)}
        gmap = np.array([gpos[gk] for gk in groups], dtype=np.int64)
        grow = gmap[gidx]
        q = fused.coef.shape[1]
        if self.local is None and self._shared_design:
            z = np.ascontiguousarray(self._design_rows(groups[0], derived))  # every row
        else:
            z = np.zeros((n, q))
            for g, gk in enumerate(groups):
                if len(groups) > 1:
                    rows = np.flatnonzero(gidx == g)
                    zg = self._local_design(gk, {k: v[rows] for k, v in derived.items()})[0]
                    z[rows, :zg.shape[1]] = zg
                else:
                    zg = self._local_design(gk, derived)[0]
                    z[:, :zg.shape[1]] = zg
        xl = self.length_design_.transform_rows({v: derived[v] for v in
                                                 self.length_design_.variables}, n_rows=n)
        lengths = np.ascontiguousarray(xl @ self.length_coef_)
        duration = np.empty(n)
        used = np.asarray(prog.group_live[gmap].any(axis=0), dtype=np.bool_)
        extra, given = self._given_extra(prog, cols, n, used)
        ops = prog.ops
        tau = trajectory._time_grid(t, n_t)
        pos = np.empty((n, n_t, len(self.body_.markers), 3)) if out is None else out
        odd0 = (pos.ctypes.data // 8) % 2  # the kernel streams 16-byte aligned pairs
        n_clamped = np.zeros(n, dtype=np.int64)
        args: tuple[Any, ...] = (
                ops, prog.group_live, grow, z, fused.coef, fused.curve_tab, fused.psi_t,
                fused.plane_tab, fused.stretch_tab, prog.unwritten, fused.scoef,
                self._scalar_index["log_duration"], lengths,
                np.ascontiguousarray(anchor), np.ascontiguousarray(start),
                np.ascontiguousarray(target), given, extra, prog.nodes, prog.node_off,
                prog.markers, prog.marker_off, prog.links, prog.link_off, prog.params,
                prog.param_off, fused.n_slots, tau, prog.u0, prog.f0,
                float(trajectory.VERTICAL_BLEND_DEG[0]),
                float(trajectory.VERTICAL_BLEND_DEG[1]), trajectory._MIN_REACH,
                _sp.REACH_RTOL, _sp.FOLD_RTOL)
        workers = max(1, min(n // 64, (os.cpu_count() or 1) if n_jobs == -1 else n_jobs))
        if workers <= 1:
            bad = [kern.predict_rows(*args, 0, n, pos, odd0, duration, n_clamped)]
        else:
            from concurrent.futures import ThreadPoolExecutor

            edges = np.linspace(0, n, workers + 1).astype(int)
            with ThreadPoolExecutor(max_workers=workers) as pool:
                def part(w: int) -> tuple[int, int]:
                    out: tuple[int, int] = kern.predict_rows(
                        *args, int(edges[w]), int(edges[w + 1]), pos, odd0, duration,
                        n_clamped)
                    return out

                futures = [pool.submit(part, w) for w in range(workers)]
                bad = [f.result() for f in futures]
        hit = [b for b in bad if b[0] >= 0]
        if hit:
            i, k = min(hit)
            self._raise_unreachable(int(i), int(k), lengths, pos, 0)
        return pos, duration, {"n_clamped": n_clamped}

    def _predict_chunk(self, derived: Mapping[str, NDArray[Any]],
                       cols: Mapping[str, NDArray[Any]], groups: Sequence[str],
                       gidx: NDArray[np.intp], anchor: FloatArray, start: FloatArray,
                       target: FloatArray, t: FloatArray,
                       psis: Mapping[BSplineBasis, FloatArray], pos: FloatArray,
                       duration: FloatArray, n_clamped: NDArray[np.int64],
                       row0: int = 0) -> None:
        n = len(gidx)
        n_t = t.size
        # every curve of every group in one array; rows of a group fill their curves' slots
        cidx, sidx = self._curve_index, self._scalar_index
        c_all = np.empty((n, len(cidx), n_t))
        s_all = np.empty((n, len(sidx)))
        rows_of: dict[str, NDArray[np.intp]] = {}
        present = np.unique(gidx)
        # the fast path needs the linear coefficients of _group_coefficients (a subclass
        # such as the nearest-neighbour retrieval replaces them)
        linear = (self.local is None
                  and type(self)._group_coefficients is MotionModel._group_coefficients)
        maps = self._curve_maps(n_t, psis) if linear else None
        x_shared: FloatArray | None = None
        for g in present:
            gk = groups[int(g)]
            rows = np.flatnonzero(gidx == g)
            rows_of[gk] = rows
            whole = rows.size == n
            if maps is not None:
                # one product per group: design rows x (coefficients . basis) in c_all's slots
                if self._shared_design and x_shared is None:
                    x_shared = self._design_rows(gk, derived)
                x = (x_shared if whole else x_shared[rows]) if x_shared is not None else \
                    self._design_rows(gk, derived if whole else
                                      {k: v[rows] for k, v in derived.items()})
                block = (x @ maps[gk]).reshape(rows.size, len(cidx), n_t)
                if whole:
                    c_all[:] = block
                else:
                    c_all[rows] = block
                scal = x @ self.submodels_[gk][0].scalar_coef
            else:
                sub_cols = derived if whole else {k: v[rows] for k, v in derived.items()}
                coefs, scal = self._group_coefficients(gk, sub_cols)
                for (basis, sel_cols, slots) in self._curve_blocks[gk]:
                    block = coefs[:, sel_cols] @ psis[basis]  # (n_g, K_b, n_t)
                    if whole:
                        c_all[:, slots] = block
                    else:
                        c_all[rows[:, None], slots[None, :]] = block
            for x1, x2, r, c, s_ in self._plane_slots.get(gk, ()):
                # phi = atan2(x2, x1), r = hypot: the decoder's radial offset is x1 a1 + x2 a2
                rs: Any = slice(None) if whole else rows
                c_all[rs, c] = c_all[rs, x1]
                c_all[rs, s_] = c_all[rs, x2]
                c_all[rs, r] = np.hypot(c_all[rs, x1], c_all[rs, x2])
            slots_s = self._scalar_slots[gk]
            if whole:
                s_all[:, slots_s] = scal
            else:
                s_all[rows[:, None], slots_s[None, :]] = scal
        curves = _Columns(c_all, cidx)
        scalars = _Columns(s_all, sidx)
        xl = self.length_design_.transform_rows({v: derived[v] for v in
                                                 self.length_design_.variables}, n_rows=n)
        lengths = xl @ self.length_coef_  # (n, n_links)
        length_of = {k: lengths[:, j] for j, k in enumerate(self.link_keys_)}
        duration[:] = np.exp(scalars["log_duration"])
        prog = self._program
        kern = (_sp._resolve_backend(None, prog.max_links)
                if _USE_PROGRAM and prog.ok else None)
        if kern is not None:
            self._run_program(kern, prog, groups, gidx, c_all, s_all, lengths, cols, anchor,
                              start, target, t, pos, n_clamped, row0)
            return
        midx = self._midx
        live: dict[tuple[str, str], list[NDArray[np.intp]]] = {}
        for gk, rows in rows_of.items():
            for st in self._plans[gk]:
                live.setdefault(_step_id(st), []).append(rows)
        for st in self._order:
            sid = _step_id(st)
            if sid not in live:
                continue
            parts = live[sid]
            rows = parts[0] if len(parts) == 1 else np.sort(np.concatenate(parts))
            sel: Any = slice(None) if rows.size == n else rows
            self._decode_step(st, sel, pos, midx, curves, scalars, length_of, cols, anchor,
                              start, target, t, n_clamped, row0)

    def _curve_maps(self, n_t: int, psis: Mapping[BSplineBasis, FloatArray]
                    ) -> dict[str, FloatArray]:
        """Per group, coefficients times basis: (p, n_curve_slots * n_t), cached per n_t.

        ``design_rows @ map`` gives every curve of the group on the time grid,
        in the slots of ``_curve_index`` (other groups' slots zero).
        """
        cache = self.__dict__.setdefault("_map_cache", {})
        if n_t not in cache:
            n_slots = len(self._curve_index)
            maps: dict[str, FloatArray] = {}
            for gk, subs in self.submodels_.items():
                coef = subs[0].reg.coef_
                m3 = np.zeros((coef.shape[0], n_slots, n_t))
                for (basis, sel_cols, slots) in self._curve_blocks[gk]:
                    m3[:, slots] = coef[:, sel_cols] @ psis[basis]  # (p, K_b, n_t)
                maps[gk] = np.ascontiguousarray(m3.reshape(coef.shape[0], -1))
            if len(cache) > 4:
                cache.clear()
            cache[n_t] = maps
        out: dict[str, FloatArray] = cache[n_t]
        return out

    def _design_rows(self, gk: str, cols: Mapping[str, NDArray[Any]]) -> FloatArray:
        """Design matrix (n_rows, p) of group ``gk`` for the rows of ``cols``."""
        design = self.submodels_[gk][0].reg.design_
        n_rows = len(next(iter(cols.values())))
        return design.transform_rows({v: cols[v] for v in design.variables if v in cols}
                                     if all(v in cols for v in design.variables)
                                     else _missing(design.variables, cols), n_rows=n_rows)

    def _group_coefficients(self, gk: str, cols: Mapping[str, NDArray[Any]]
                            ) -> tuple[FloatArray, FloatArray]:
        subs = self.submodels_[gk]
        x = self._design_rows(gk, cols)
        local = self.local
        if local is None:
            return x @ subs[0].reg.coef_, x @ subs[0].scalar_coef
        if isinstance(local, Partition):
            region = local.regions(np.asarray(cols[local.column], dtype=float))
            coefs = np.empty((x.shape[0], subs[0].reg.coef_.shape[1]))
            scal = np.empty((x.shape[0], subs[0].scalar_coef.shape[1]))
            for k, sm in enumerate(subs):
                r = region == k
                if r.any():
                    coefs[r] = x[r] @ sm.reg.coef_
                    scal[r] = x[r] @ sm.scalar_coef
            return coefs, scal
        pts = np.stack([np.asarray(cols[c], dtype=float) for c in local.columns], -1)
        w = _kernel_weights(pts, self.centres_[gk], self.bandwidth_[gk])  # (n, C)
        coefs = np.zeros((x.shape[0], subs[0].reg.coef_.shape[1]))
        scal = np.zeros((x.shape[0], subs[0].scalar_coef.shape[1]))
        for c, sm in enumerate(subs):
            coefs += w[:, c:c + 1] * (x @ sm.reg.coef_)
            scal += w[:, c:c + 1] * (x @ np.nan_to_num(sm.scalar_coef))
        return coefs, scal

    def _warn_out_of_range(self, cols: Mapping[str, NDArray[Any]]) -> None:
        for v, (lo, hi) in self.ranges_.items():
            if v not in cols:
                continue
            x = np.asarray(cols[v], dtype=float)
            span = hi - lo
            tol = 1e-9 + 0.02 * span
            bad = (x < lo - tol) | (x > hi + tol)
            if bad.any():
                warnings.warn(
                    f"predictor {v!r} = {x[bad][0]:.4g} is outside the training range "
                    f"[{lo:.4g}, {hi:.4g}] ({int(bad.sum())} row(s)); the prediction "
                    "extrapolates", OutOfRangeWarning, stacklevel=3)

    def _decode_step(self, s: Step, sel: Any, pos: FloatArray, midx: Mapping[str, int],
                     curves: Mapping[str, FloatArray], scalars: Mapping[str, FloatArray],
                     length_of: Mapping[str, FloatArray], cols: Mapping[str, NDArray[Any]],
                     anchor: FloatArray, start: FloatArray, target: FloatArray, t: FloatArray,
                     n_clamped: NDArray[np.int64], row0: int = 0) -> None:
        body = self.body_
        if s.kind == "anchor":
            a0 = anchor[sel][:, None, :]
            if body.anchor_motion == "cartesian":
                d = np.stack([curves[f"{body.anchor}.d{a}"][sel] for a in _XYZ], -1)
                pos[sel, :, midx[body.anchor]] = a0 + d - d[:, :1]
            else:
                pos[sel, :, midx[body.anchor]] = a0
        elif s.kind in ("primary", "trajectory"):
            m = body.primary if s.kind == "primary" else s.spec.marker
            c = np.stack([curves[f"{m}.{k}"][sel] for k in _TRAJ], axis=1)  # (n, 4, n_t)
            if s.kind == "primary":
                st, en = start[sel], target[sel]
            else:
                ref = s.spec.relative_to
                st, en = [], []
                for end, frame in (("start", 0), ("end", -1)):
                    off = np.stack([scalars[f"{m}.{end}_d{a}"][sel] for a in _XYZ], -1)
                    given = [f"{m}_{'start' if end == 'start' else 'target'}_{a}" for a in _XYZ]
                    base = pos[sel, frame, midx[ref]] + off
                    if all(g in cols for g in given):
                        giv = np.stack([np.asarray(cols[g], dtype=float)[sel] for g in given], -1)
                        base = np.where(np.isfinite(giv), giv, base)
                    (st if end == "start" else en).append(base)
                st, en = st[0], en[0]
            pos[sel, :, midx[m]] = trajectory.decode(c, st, en, t=t, up=body.up,
                                                     forward=body.forward)
        elif s.kind == "cartesian":
            rel = np.stack([curves[f"{s.spec.marker}.{a}"][sel] for a in _XYZ], -1)
            pos[sel, :, midx[s.spec.marker]] = pos[sel, :, midx[s.spec.relative_to]] + rel
        elif s.kind == "attachment":
            u = _unit(np.stack([curves[f"{s.spec.marker}.u{a}"][sel] for a in _XYZ], -1))
            if s.spec.length_column is not None:
                if s.spec.length_column not in cols:
                    raise PredictorError(f"prediction inputs lack column "
                                         f"{s.spec.length_column!r} (the length of attachment "
                                         f"{s.spec.marker} to {s.spec.to})")
                ln = np.asarray(cols[s.spec.length_column], dtype=float)[sel]
            else:
                ln = scalars[f"{s.spec.marker}.length"][sel]
            pos[sel, :, midx[s.spec.marker]] = pos[sel, :, midx[s.spec.to]] + ln[:, None,
                                                                                  None] * u
        elif s.kind == "chain":
            spec: ChainSpec = s.spec
            ch = self.chains_[spec.name]
            params = np.stack([curves[f"{spec.name}:{p}"][sel] for p in ch.param_names], -1)
            mask = np.asarray(ch.stretch_mask)
            params[..., mask] = expit(params[..., mask])
            lens = np.stack([length_of[_key(lk)][sel] for lk in spec.links], -1)[:, None, :]
            prox = pos[sel, :, midx[spec.markers[0]]]
            dist = pos[sel, :, midx[spec.markers[-1]]]
            if not spec.clamp:
                _check_reach(spec, prox, dist, lens, rows=row0 + np.arange(pos.shape[0])[sel])
            res = ch.decode_full(params, prox, dist, lens, on_unreachable="clamp")
            out = res.positions
            if res.n_clamped:
                # frames whose distal end fell out of reach were moved onto the reachable
                # range along the axis (for the primary path only between its exact ends)
                idx_rows = np.arange(pos.shape[0])[sel]
                np.add.at(n_clamped, idx_rows, res.clamped.sum(axis=1))
            cidx = [midx[m] for m in spec.markers[1:]]
            if isinstance(sel, slice):
                pos[:, :, cidx] = out[..., 1:, :]
            else:
                sub = pos[sel]
                sub[:, :, cidx] = out[..., 1:, :]
                pos[sel] = sub
        elif s.kind == "open":
            for a_m, b_m in s.spec.links:
                u = _unit(np.stack([curves[f"{b_m}.d{a}"][sel] for a in _XYZ], -1))
                ln = length_of[_key((a_m, b_m))][sel]
                pos[sel, :, midx[b_m]] = pos[sel, :, midx[a_m]] + ln[:, None, None] * u

    # ------------------------------------------------- compiled decode program
    def _compile_program(self) -> _Program:
        """Translate the decode order of the fitted groups into integer tables.

        One row per operation (columns ``_kernels.PROG_*``, the values set here
        without importing numba), the chains' node tables concatenated, and the
        liveness of every step per fitted group; see :func:`_kernels.predict_rows`.
        """
        body = self.body_
        midx = self._midx
        cidx, sidx = self._curve_index, self._scalar_index
        link_col = {k: j for j, k in enumerate(self.link_keys_)}
        step_ids = [_step_id(st) for st in self._order]
        step_of = {sid: j for j, sid in enumerate(step_ids)}
        group_names = list(self.submodels_)
        group_live = np.zeros((len(group_names), len(step_ids)), dtype=np.bool_)
        for g, gk in enumerate(group_names):
            for st in self._plans[gk]:
                group_live[g, step_of[_step_id(st)]] = True
        ops: list[list[int]] = []
        extra_cols: list[str] = []
        given_cols: list[tuple[str, ...]] = []
        traj_markers: list[str] = []
        nodes: list[NDArray[np.int64]] = []
        markers: list[int] = []
        links: list[int] = []
        params: list[int] = []
        stretch: list[bool] = []
        offs: dict[str, list[int]] = {"node": [0], "marker": [0], "link": [0], "param": [0]}
        max_links = 0

        def row(op: int, step: int, marker: int = -1, ref: int = -1,
                curves: Sequence[str] = (), scal: Sequence[str] = (), length: int = -1,
                extra: int = -1, given: int = -1, chain: int = -1, clamp: int = 0) -> None:
            r = [op, step, marker, ref] + [-1] * 4 + [-1] * 6 + [length, extra, given, chain,
                                                                  clamp]
            for j, nm in enumerate(curves):
                r[_PROG_C0 + j] = cidx[nm]
            for j, nm in enumerate(scal):
                r[_PROG_S0 + j] = sidx[nm]
            ops.append(r)

        for k, st in enumerate(self._order):
            if st.kind == "anchor":
                if body.anchor_motion == "cartesian":
                    row(_OP["anchor_cartesian"], k, midx[body.anchor],
                        curves=[f"{body.anchor}.d{a}" for a in _XYZ])
                else:
                    row(_OP["anchor_fixed"], k, midx[body.anchor])
            elif st.kind == "primary":
                row(_OP["primary"], k, midx[body.primary],
                    curves=[f"{body.primary}.{c}" for c in _TRAJ])
            elif st.kind == "trajectory":
                m = st.spec.marker
                if m not in traj_markers:
                    traj_markers.append(m)
                    given_cols += [tuple(f"{m}_{e}_{a}" for a in _XYZ)
                                   for e in ("start", "target")]
                row(_OP["trajectory"], k, midx[m], midx[st.spec.relative_to],
                    curves=[f"{m}.{c}" for c in _TRAJ],
                    scal=[f"{m}.{end}_d{a}" for end in ("start", "end") for a in _XYZ],
                    given=traj_markers.index(m))
            elif st.kind == "cartesian":
                row(_OP["cartesian"], k, midx[st.spec.marker], midx[st.spec.relative_to],
                    curves=[f"{st.spec.marker}.{a}" for a in _XYZ])
            elif st.kind == "attachment":
                m = st.spec.marker
                if st.spec.length_column is not None:
                    if st.spec.length_column not in extra_cols:
                        extra_cols.append(st.spec.length_column)
                    row(_OP["attachment"], k, midx[m], midx[st.spec.to],
                        curves=[f"{m}.u{a}" for a in _XYZ],
                        extra=extra_cols.index(st.spec.length_column))
                else:
                    row(_OP["attachment"], k, midx[m], midx[st.spec.to],
                        curves=[f"{m}.u{a}" for a in _XYZ], scal=[f"{m}.length"])
            elif st.kind == "chain":
                spec: ChainSpec = st.spec
                ch = self.chains_[spec.name]
                nodes.append(np.asarray(ch._node_table, dtype=np.int64))
                markers.extend(midx[mk] for mk in spec.markers)
                links.extend(link_col[_key(lk)] for lk in spec.links)
                params.extend(cidx[f"{spec.name}:{p}"] for p in ch.param_names)
                stretch.extend(bool(x) for x in np.asarray(ch.stretch_mask))
                offs["node"].append(offs["node"][-1] + len(ch._node_table))
                offs["marker"].append(len(markers))
                offs["link"].append(len(links))
                offs["param"].append(len(params))
                max_links = max(max_links, len(spec.links))
                row(_OP["chain"], k, chain=len(nodes) - 1, clamp=int(spec.clamp))
            elif st.kind == "open":
                for a_m, b_m in st.spec.links:
                    row(_OP["open"], k, midx[b_m], midx[a_m], curves=[f"{b_m}.d{a}" for a in _XYZ],
                        length=link_col[_key((a_m, b_m))])
        u0, f0 = trajectory._up_forward(body.up, body.forward)
        i64 = np.int64
        ops_arr = np.array(ops, dtype=i64).reshape(-1, _N_PROG)
        # markers that no step of a group writes (NaN, as the step path leaves them unset)
        unwritten = np.ones((len(group_names), len(body.markers)), dtype=np.bool_)
        for g in range(len(group_names)):
            for r in ops_arr[group_live[g, ops_arr[:, _PROG_STEP]]]:
                if r[_OP_COL] == _OP["chain"]:
                    chain_spec = self._order[int(r[_PROG_STEP])].spec
                    unwritten[g, [midx[m] for m in chain_spec.markers]] = False
                else:
                    unwritten[g, int(r[_PROG_MARKER])] = False
        return _Program(
            ok=True, ops=ops_arr, unwritten=unwritten,
            group_names=group_names, group_live=group_live, extra_cols=extra_cols,
            given_cols=given_cols,
            nodes=(np.concatenate(nodes) if nodes else np.zeros((0, 7), dtype=i64)),
            node_off=np.array(offs["node"], dtype=i64),
            markers=np.array(markers, dtype=i64), marker_off=np.array(offs["marker"], dtype=i64),
            links=np.array(links, dtype=i64), link_off=np.array(offs["link"], dtype=i64),
            params=np.array(params, dtype=i64),
            stretch_slots=np.unique(np.array(params, dtype=np.intp)[np.array(stretch, bool)]
                                    if params else np.zeros(0, np.intp)),
            param_off=np.array(offs["param"], dtype=i64), u0=u0, f0=f0, max_links=max_links)

    def _given_extra(self, prog: _Program, cols: Mapping[str, NDArray[Any]], n: int,
                     used: NDArray[np.bool_]) -> tuple[FloatArray, FloatArray]:
        """The program's given attachment lengths (n, n_extra) and secondary ends (n, 2 T, 3).

        A length column that a step of the rows (``used``) needs and the table
        lacks is an error; secondary ends without columns are NaN (predicted).
        """
        extra = np.full((n, max(1, len(prog.extra_cols))), np.nan)
        ops = prog.ops
        for j, c in enumerate(prog.extra_cols):
            if c in cols:
                extra[:, j] = np.asarray(cols[c], dtype=float)
            else:
                for r in ops[(ops[:, _PROG_EXTRA] == j) & used[ops[:, _PROG_STEP]]]:
                    s = self._order[int(r[_PROG_STEP])]
                    raise PredictorError(f"prediction inputs lack column {c!r} (the length "
                                         f"of attachment {s.spec.marker} to {s.spec.to})")
        given = np.full((n, max(1, len(prog.given_cols)), 3), np.nan)
        for j, names in enumerate(prog.given_cols):
            if all(c in cols for c in names):
                for a, c in enumerate(names):
                    given[:, j, a] = np.asarray(cols[c], dtype=float)
        return extra, given

    def _run_program(self, kern: Any, prog: _Program, groups: Sequence[str],
                     gidx: NDArray[np.intp], c_all: FloatArray, s_all: FloatArray,
                     lengths: FloatArray, cols: Mapping[str, NDArray[Any]],
                     anchor: FloatArray, start: FloatArray, target: FloatArray, t: FloatArray,
                     pos: FloatArray, n_clamped: NDArray[np.int64], row0: int = 0) -> None:
        """Decode a chunk from its curves by :func:`_kernels.decode_rows` (the compiled
        counterpart of the step loop of :meth:`_predict_chunk`)."""
        n = len(gidx)
        gpos = {gk: j for j, gk in enumerate(prog.group_names)}
        gmap = np.array([gpos.get(gk, 0) for gk in groups], dtype=np.int64)
        used = np.asarray(prog.group_live[gmap].any(axis=0), dtype=np.bool_)
        extra, given = self._given_extra(prog, cols, n, used)
        if prog.stretch_slots.size:
            c_all[:, prog.stretch_slots] = expit(c_all[:, prog.stretch_slots])
        tau = trajectory._time_grid(t, t.size)
        out = pos if pos.flags.c_contiguous else np.empty_like(pos)
        counts = np.zeros(n, dtype=np.int64)
        bad_row, bad_op = kern.decode_rows(
            prog.ops, prog.group_live, gmap[gidx], np.ascontiguousarray(c_all),
            np.ascontiguousarray(s_all), prog.unwritten,
            np.ascontiguousarray(lengths, dtype=np.float64), np.ascontiguousarray(anchor),
            np.ascontiguousarray(start), np.ascontiguousarray(target), given, extra,
            prog.nodes, prog.node_off, prog.markers, prog.marker_off, prog.links,
            prog.link_off, prog.params, prog.param_off, tau, prog.u0, prog.f0,
            float(trajectory.VERTICAL_BLEND_DEG[0]), float(trajectory.VERTICAL_BLEND_DEG[1]),
            trajectory._MIN_REACH, _sp.REACH_RTOL, _sp.FOLD_RTOL, out, counts)
        if out is not pos:
            pos[...] = out
        n_clamped += counts
        if bad_row >= 0:
            self._raise_unreachable(int(bad_row), int(bad_op), lengths, pos, row0)

    def _raise_unreachable(self, i: int, k: int, lengths: FloatArray, pos: FloatArray,
                           row0: int) -> None:
        """The reference's error for row ``i``, whose start or target a non-clamp chain
        (operation ``k``) cannot reach; ``pos[i]`` is decoded up to that chain."""
        spec: ChainSpec = self._order[int(self._program.ops[k, _PROG_STEP])].spec
        midx = self._midx
        lens = np.array([lengths[i, self.link_keys_.index(_key(lk))]
                         for lk in spec.links])[None, None, :]
        _check_reach(spec, pos[i:i + 1, :, midx[spec.markers[0]]],
                     pos[i:i + 1, :, midx[spec.markers[-1]]], lens, rows=np.array([row0 + i]))
        raise AssertionError("the compiled program found a row out of reach that "
                             "_check_reach accepts")  # pragma: no cover

    # ------------------------------------------------------------ save/load
    def save(self, path: str | os.PathLike[str]) -> Path:
        """Save the fitted model (npz + JSON, no pickle); see ``docs/model-format.md``."""
        self._check_fitted()
        arrays: dict[str, FloatArray] = {"length_coef": np.asarray(self.length_coef_)}
        groups: dict[str, Any] = {}
        for gk, subs in self.submodels_.items():
            entries = []
            for k, sm in enumerate(subs):
                state, arrs = sm.reg.get_state()
                prefix = f"g{len(groups)}_{k}_"
                for name, arr in arrs.items():
                    arrays[prefix + name] = np.asarray(arr)
                arrays[prefix + "scalar_coef"] = sm.scalar_coef
                entries.append({"prefix": prefix, "reg": state, "curve_names": sm.curve_names,
                                "scalar_names": sm.scalar_names, "n_motions": sm.n_motions,
                                "arrays": sorted(arrs)})
            if gk in self.centres_:
                arrays[f"g{len(groups)}_centres"] = self.centres_[gk]
            groups[gk] = {"index": len(groups), "submodels": entries,
                          "bandwidth": self.bandwidth_.get(gk)}
        header = {
            "format": FORMAT_NAME,
            "version": FORMAT_VERSION,
            "body": self.body_.to_dict(),
            "options": {"formula": self.formula_, "n_basis": self.n_basis,
                        "robust": self.robust, "unit": self.unit,
                        "local": None if self.local is None else self.local.to_dict(),
                        "length_formula": self.length_formula, "eps": self.eps,
                        "max_gap": self.max_gap, "shrinkage": self.shrinkage,
                        "hand_curves": self.hand_curves},
            "length_design": self.length_design_.to_dict(),
            "link_keys": self.link_keys_,
            "groups": groups,
            "group_keys": [list(g) for g in self.groups_],
            "ranges": self.ranges_,
            "n_motions": self.n_motions_,
            "n_clipped": self.n_clipped_,
            "hand_curves": self.hand_curves_,
            "shrinkage_chosen": self.shrinkage_,
            "checksums": {k: _digest(v) for k, v in arrays.items()},
        }
        buf = _io.BytesIO()
        members: dict[str, Any] = {
            "__header__": np.frombuffer(json.dumps(header).encode(), np.uint8), **arrays}
        np.savez_compressed(buf, **members)
        p = Path(path)
        with atomic_path(p) as tmp:
            tmp.write_bytes(buf.getvalue())
        return p

    @classmethod
    def load(cls, path: str | os.PathLike[str]) -> MotionModel:
        """Load a model written by :meth:`save`.

        Raises
        ------
        ModelFileError
            Not a motionreg model, an unknown version, a truncated file or an
            array whose checksum does not match (tampered).
        """
        from .modelfile import read_model_file

        p = Path(path)
        if not p.exists():
            raise FileNotFoundError(f"no such model file: {p}")
        header, files = read_model_file(p)
        sums = header["checksums"]
        if set(sums) != set(files):
            raise ModelFileError(f"arrays {sorted(set(sums) ^ set(files))[:5]} missing or "
                                 "unexpected; the file was altered", path=p)
        for k, v in files.items():
            if _digest(v) != sums[k]:
                raise ModelFileError(f"array {k!r} does not match its checksum; the file was "
                                     "altered", path=p, field=k)
        try:
            opts = header["options"]
            body = body_from_dict(header["body"], source=str(p))
            if not body.predictors and body.name in builtin_bodies():
                ref = load_body(body.name)  # files written before bodies declared bounds
                if ref.markers == body.markers:
                    body = dataclasses.replace(body, predictors=ref.predictors)
            model = cls(body, formula=opts["formula"], n_basis=int(opts["n_basis"]),
                        robust=opts["robust"], unit=opts["unit"],
                        local=_local_from_dict(opts["local"]),
                        length_formula=opts["length_formula"], eps=float(opts["eps"]),
                        max_gap=opts.get("max_gap"), shrinkage=opts.get("shrinkage", 0.0),
                        hand_curves=opts.get("hand_curves", "polar"))
            model.body_ = body
            model.formula_ = opts["formula"]
            model.chains_ = model._chains()
            model.length_design_ = Design.from_dict(header["length_design"])
            model.length_coef_ = files["length_coef"]
            model.link_keys_ = list(header["link_keys"])
            model.groups_ = [tuple(g) for g in header["group_keys"]]
            model.ranges_ = {k: (float(v[0]), float(v[1])) for k, v in header["ranges"].items()}
            model.n_motions_ = int(header["n_motions"])
            model.n_clipped_ = int(header["n_clipped"])
            model.hand_curves_ = {str(k): str(v) for k, v in
                                  header.get("hand_curves", {}).items()}
            model.shrinkage_ = {str(k): {str(r): float(a) for r, a in v.items()}
                                for k, v in header.get("shrinkage_chosen", {}).items()}
            model.submodels_, model.centres_, model.bandwidth_ = {}, {}, {}
            for gk, g in header["groups"].items():
                subs = []
                for e in g["submodels"]:
                    arrs = {name: files[e["prefix"] + name] for name in e["arrays"]}
                    reg = FunctionalRegression.from_state(e["reg"], arrs)
                    subs.append(_SubModel(list(e["curve_names"]), list(e["scalar_names"]), reg,
                                          files[e["prefix"] + "scalar_coef"],
                                          int(e["n_motions"])))
                model.submodels_[gk] = subs
                if f"g{g['index']}_centres" in files:
                    model.centres_[gk] = files[f"g{g['index']}_centres"]
                    model.bandwidth_[gk] = float(g["bandwidth"])
            _check_loaded(model)
            model._compile()
        except (KeyError, TypeError, ValueError, IndexError, AttributeError, ArithmeticError,
                MotionRegError) as exc:
            raise ModelFileError(f"inconsistent model file ({type(exc).__name__}: {exc})",
                                 path=p) from None
        return model

    def __repr__(self) -> str:
        body = self.body if not isinstance(self.body, BodySpec) else self.body.name
        state = (f", fitted on {self.n_motions_} motions in {len(self.groups_)} groups"
                 if hasattr(self, "submodels_") else "")
        return f"MotionModel(body={str(body)!r}, formula={self.formula!r}{state})"


# ----------------------------------------------------------------- internals
@dataclass
class _Program:
    """A fitted model's decode steps as tables for :mod:`motionreg._kernels`' row decoder."""

    ok: bool
    ops: NDArray[np.int64] = dataclass_field(
        default_factory=lambda: np.zeros((0, _N_PROG), np.int64))
    group_names: list[str] = dataclass_field(default_factory=list)
    group_live: NDArray[np.bool_] = dataclass_field(default_factory=lambda: np.zeros((0, 0), bool))
    unwritten: NDArray[np.bool_] = dataclass_field(default_factory=lambda: np.zeros((0, 0), bool))
    extra_cols: list[str] = dataclass_field(default_factory=list)
    given_cols: list[tuple[str, ...]] = dataclass_field(default_factory=list)
    nodes: NDArray[np.int64] = dataclass_field(default_factory=lambda: np.zeros((0, 7), np.int64))
    node_off: NDArray[np.int64] = dataclass_field(default_factory=lambda: np.zeros(1, np.int64))
    markers: NDArray[np.int64] = dataclass_field(default_factory=lambda: np.zeros(0, np.int64))
    marker_off: NDArray[np.int64] = dataclass_field(default_factory=lambda: np.zeros(1, np.int64))
    links: NDArray[np.int64] = dataclass_field(default_factory=lambda: np.zeros(0, np.int64))
    link_off: NDArray[np.int64] = dataclass_field(default_factory=lambda: np.zeros(1, np.int64))
    params: NDArray[np.int64] = dataclass_field(default_factory=lambda: np.zeros(0, np.int64))
    stretch_slots: NDArray[np.intp] = dataclass_field(
        default_factory=lambda: np.zeros(0, np.intp))
    param_off: NDArray[np.int64] = dataclass_field(default_factory=lambda: np.zeros(1, np.int64))
    u0: FloatArray = dataclass_field(default_factory=lambda: np.zeros(3))
    f0: FloatArray = dataclass_field(default_factory=lambda: np.zeros(3))
    max_links: int = 0


@dataclass
class _Fused:
    """Tables of :func:`motionreg._kernels.predict_rows` for one number of frames."""

    coef: FloatArray  # (n_groups, q, n_coef)
    curve_tab: NDArray[np.int64]  # (n_groups, n_entries, 3): slot, basis, first column
    psi_t: FloatArray  # (n_bases, n_basis_max, n_t)
    plane_tab: NDArray[np.int64]  # (n_groups, n_plane, 5)
    stretch_tab: NDArray[np.int64]  # (n_groups, n_stretch)
    scoef: FloatArray  # (n_groups, q, n_scalars)
    n_slots: int


def _columns(table: pd.DataFrame, wanted: set[str]) -> dict[str, NDArray[Any]]:
    """The ``wanted`` columns of ``table`` as arrays (the fast path of small predictions).

    Columns come straight from pandas' column storage (about 10x quicker
    than ``table[c].to_numpy()`` for a one-row table); extension arrays
    (e.g. strings) are converted with ``np.asarray``, as ``to_numpy`` does.
    """
    out: dict[str, NDArray[Any]] = {}
    get = getattr(table, "_get_column_array", None)  # pandas' own accessor; fallback below
    if get is None or not table.columns.is_unique:
        return {c: table[c].to_numpy() for c in table.columns if c in wanted}
    for i, c in enumerate(table.columns):
        if c in wanted:
            arr = get(i)
            out[c] = arr if isinstance(arr, np.ndarray) else np.asarray(arr)
    return out


class _Columns(Mapping[str, FloatArray]):
    """Name -> column view of a stacked array (curves (n, K, n_t) or scalars (n, K))."""

    __slots__ = ("_a", "_index")

    def __init__(self, a: FloatArray, index: Mapping[str, int]) -> None:
        self._a = a
        self._index = index

    def __getitem__(self, name: str) -> FloatArray:
        out: FloatArray = self._a[:, self._index[name]]
        return out

    def __iter__(self) -> Iterator[str]:
        return iter(self._index)

    def __len__(self) -> int:
        return len(self._index)


def _check_loaded(model: MotionModel) -> None:
    """Shapes and values of a loaded model agree with its header (the compiled kernels
    index these arrays without bounds checks). Raises ValueError on the first mismatch."""

    def need(ok: bool, what: str) -> None:
        if not ok:
            raise ValueError(what)

    links = [_key(lk) for lk in model._all_links()]
    need(sorted(model.link_keys_) == sorted(links) and len(set(model.link_keys_)) == len(links),
         f"link_keys {model.link_keys_[:4]}... are not the links of body {model.body_.name!r}")
    need(model.length_coef_.shape == (model.length_design_.n_columns, len(model.link_keys_)),
         f"length_coef has shape {model.length_coef_.shape}, expected "
         f"({model.length_design_.n_columns}, {len(model.link_keys_)})")
    need(len(model.groups_) == len(model.submodels_) and all(
        "|".join(g) in model.submodels_ and len(g) == len(model.body_.group_by)
        for g in model.groups_), "group_keys and groups disagree")
    arrays: list[NDArray[Any]] = [model.length_coef_]
    for gk, subs in model.submodels_.items():
        need(len(subs) > 0, f"group {gk!r} has no submodel")
        for sm in subs:
            reg = sm.reg
            p = reg.design_.n_columns
            widths = [sl.stop - sl.start for sl in reg.coef_slices_]
            starts = [sl.start for sl in reg.coef_slices_]
            total = sum(widths)
            need(starts == list(np.cumsum([0, *widths[:-1]])) and
                 widths == [b.n_functions for b in reg.bases_],
                 f"group {gk!r}: coef_slices do not match the bases")
            need(len(sm.curve_names) == len(reg.bases_),
                 f"group {gk!r}: {len(sm.curve_names)} curve names for {len(reg.bases_)} bases")
            for name, arr, shape in (("coef", reg.coef_, (p, total)),
                                     ("residual_cov", reg.residual_cov_, (total, total)),
                                     ("coef_cov_factor", reg.coef_cov_factor_, (total, total)),
                                     ("xtx_inv", reg.xtx_inv_, (p, p)),
                                     ("scalar_coef", sm.scalar_coef,
                                      (p, len(sm.scalar_names)))):
                need(arr.shape == shape, f"group {gk!r}: {name} has shape {arr.shape}, "
                                         f"expected {shape}")
            need(reg.scale_.shape in ((total,), (len(reg.bases_),), ()),
                 f"group {gk!r}: scale has shape {reg.scale_.shape}")
            arrays += [reg.coef_, sm.scalar_coef]
        if gk in model.centres_:
            c = model.centres_[gk]
            ncol = len(model.local.columns) if isinstance(model.local, KernelLocal) else -1
            need(c.ndim == 2 and c.shape == (len(subs), ncol),
                 f"group {gk!r}: centres have shape {c.shape}, expected ({len(subs)}, {ncol})")
            arrays.append(c)
    for a in arrays:
        need(a.dtype == np.float64 and bool(np.all(np.isfinite(a))),
             "a coefficient array holds non-finite values")


def _digest(a: NDArray[Any]) -> str:
    h = hashlib.sha256()
    h.update(str(a.dtype).encode())
    h.update(str(a.shape).encode())
    h.update(np.ascontiguousarray(a).tobytes())
    return h.hexdigest()


def _missing(variables: Sequence[str], cols: Mapping[str, Any]) -> dict[str, Any]:
    miss = [v for v in variables if v not in cols]
    raise PredictorError(f"prediction inputs lack predictor column(s) {miss} used by the "
                         "model's formula")


def _step_id(s: Step) -> tuple[str, str]:
    if s.kind in ("anchor", "primary"):
        return (s.kind, "")
    spec = s.spec
    return (str(s.kind), str(getattr(spec, "name", None) or getattr(spec, "marker", "")))


def _global_order(plans: Mapping[str, list[Step]]) -> list[Step]:
    """Steps of all plans in one order that respects every plan's dependencies."""
    level: dict[tuple[str, str], int] = {}
    first: dict[tuple[str, str], tuple[int, Step]] = {}
    counter = 0
    for steps in plans.values():
        for i, s in enumerate(steps):
            sid = _step_id(s)
            level[sid] = max(level.get(sid, 0), i)
            if sid not in first:
                first[sid] = (counter, s)
                counter += 1
    return [first[sid][1] for sid in sorted(first, key=lambda k: (level[k], first[k][0]))]


def _check_reach(spec: ChainSpec, prox: FloatArray, dist: FloatArray, lens: FloatArray,
                 rows: NDArray[np.intp] | None = None) -> None:
    """Endpoints a chain cannot span are the user's error: raise naming the chain.

    ``rows``: the table row of each of the ``n`` rows (named in the message).
    """
    d = np.linalg.norm(dist - prox, axis=-1)  # (n, n_t)
    total = lens.sum(-1)  # (n, 1)
    lo = np.maximum(0.0, 2 * lens.max(-1) - total)
    for frame, label in ((0, "start"), (-1, "target")):
        bad = (d[:, frame] > total[:, 0] * (1 + 1e-12)) | (d[:, frame] < lo[:, 0] * (1 - 1e-12))
        if bad.any():
            i = int(np.flatnonzero(bad)[0])
            raise UnreachableTargetError(
                f"the {label} of {spec.markers[-1]} is {d[i, frame]:.3f} m from "
                f"{spec.markers[0]}, but chain {spec.name!r} of this person spans "
                f"[{lo[i, 0]:.3f}, {total[i, 0]:.3f}] m (row {i if rows is None else rows[i]} "
                "of the prediction table)")


def _kmeans(points: FloatArray, k: int, seed: int) -> FloatArray:
    from scipy.cluster.vq import kmeans2

    if k <= 1:
        return np.asarray(points.mean(axis=0, keepdims=True))
    centres, _ = kmeans2(points, k, seed=seed, minit="++")
    return np.asarray(centres, dtype=np.float64)


def _marker_index(body: BodySpec, dataset: MotionDataset) -> list[list[int]]:
    out = []
    for i, m in enumerate(dataset.motions):
        missing = [b for b in body.markers if b not in m]
        if missing:
            raise DatasetError(f"motion {i} ({m.name}) lacks marker(s) {missing} of body "
                               f"{body.name!r}; it has {list(m.markers)}")
        out.append(m.indices(body.markers))
    return out


def _link_lengths(dataset: MotionDataset, idx: Sequence[Sequence[int]],
                  links: Sequence[tuple[str, str]]) -> FloatArray:
    """Median length of every link in every motion, (n_motions, n_links); batched by frame count."""
    out = np.full((len(dataset), len(links)), np.nan)
    by_len: dict[int, list[int]] = {}
    for i, m in enumerate(dataset.motions):
        by_len.setdefault(m.n_frames, []).append(i)
    for rows in by_len.values():
        a_idx = np.array([[dataset.motions[i].index(a) for a, _ in links] for i in rows])
        b_idx = np.array([[dataset.motions[i].index(b) for _, b in links] for i in rows])
        p = np.stack([dataset.motions[i].positions for i in rows])  # (r, nf, M, 3)
        r = np.arange(len(rows))[:, None]
        pa = p[r, :, a_idx]  # (r, L, nf, 3)
        pb = p[r, :, b_idx]
        d = np.linalg.norm(pa - pb, axis=-1)  # (r, L, nf)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)  # all-NaN links stay NaN
            out[rows] = np.nanmedian(d, axis=-1)
    return out


@dataclass
class _Encoded:
    curves: list[dict[str, FloatArray]]
    scalars: list[dict[str, float]]
    t: list[FloatArray]
    anchor0: FloatArray
    start: FloatArray
    end: FloatArray
    n_clipped: int


def _encode_dataset(body: BodySpec, chains: Mapping[str, Chain], dataset: MotionDataset,
                    idx: Sequence[Sequence[int]], links: Sequence[tuple[str, str]],
                    nominal: FloatArray, eps: float, *, progress: bool,
                    hand_curves: str = "polar") -> _Encoded:
    """Encode every motion into named curves, batched by frame count (no loop over frames)."""
    n = len(dataset)
    table = dataset.table()
    group_cols = list(body.group_by)
    link_col = {_key(lk): j for j, lk in enumerate(links)}
    curves: list[dict[str, FloatArray]] = [{} for _ in range(n)]
    scalars: list[dict[str, float]] = [{} for _ in range(n)]
    ts: list[FloatArray] = [np.empty(0)] * n
    anchor0 = np.empty((n, 3))
    start = np.empty((n, 3))
    end = np.empty((n, 3))
    n_clipped = 0
    # batch key: (n_frames, group) -- the plan depends on the group
    batches: dict[tuple[Any, ...], list[int]] = {}
    for i, m in enumerate(dataset.motions):
        g = tuple(str(table[c].iloc[i]) for c in group_cols)
        batches.setdefault((m.n_frames, g), []).append(i)
    midx = {mk: j for j, mk in enumerate(body.markers)}
    for (nf, g), rows in track(list(batches.items()), "Encoding motions", enabled=progress):
        if nf < 4:
            raise InsufficientDataError(f"motion {dataset.motions[rows[0]].name} has {nf} "
                                        "frames; at least 4 are needed")
        plan = body.plan(dict(zip(group_cols, g, strict=True)))
        p = np.stack([dataset.motions[i].positions[:, idx[i]] for i in rows])  # (b, nf, M, 3)
        tt = np.stack([dataset.motions[i].times for i in rows])
        tt = (tt - tt[:, :1]) / (tt[:, -1:] - tt[:, :1])
        lens = nominal[rows]  # (b, n_links)
        a0 = p[:, 0, midx[body.anchor]]
        pr = p[:, :, midx[body.primary]]
        anchor0[rows], start[rows], end[rows] = a0, pr[:, 0], pr[:, -1]
        dur = np.array([dataset.motions[i].duration for i in rows])
        out: dict[str, FloatArray] = {}
        sc: dict[str, FloatArray] = {"log_duration": np.log(dur)}
        for s in plan:
            if s.kind == "anchor" and body.anchor_motion == "cartesian":
                d = p[:, :, midx[body.anchor]] - a0[:, None]
                for j, a in enumerate(_XYZ):
                    out[f"{body.anchor}.d{a}"] = d[..., j]
            elif s.kind in ("primary", "trajectory"):
                mk = body.primary if s.kind == "primary" else s.spec.marker
                path = p[:, :, midx[mk]]
                c = _traj_encode(path, tt, body)
                if hand_curves != "plane":
                    for j, k in enumerate(_TRAJ):
                        out[f"{mk}.{k}"] = c[:, j]
                if hand_curves != "polar":
                    out[f"{mk}.v"] = c[:, 0]
                    out[f"{mk}.x1"] = c[:, 1] * c[:, 2]
                    out[f"{mk}.x2"] = c[:, 1] * c[:, 3]
                if s.kind == "trajectory":
                    ref = p[:, :, midx[s.spec.relative_to]]
                    for end_name, fr in (("start", 0), ("end", -1)):
                        off = path[:, fr] - ref[:, fr]
                        for j, a in enumerate(_XYZ):
                            sc[f"{mk}.{end_name}_d{a}"] = off[:, j]
            elif s.kind == "cartesian":
                rel = p[:, :, midx[s.spec.marker]] - p[:, :, midx[s.spec.relative_to]]
                for j, a in enumerate(_XYZ):
                    out[f"{s.spec.marker}.{a}"] = rel[..., j]
            elif s.kind == "attachment":
                d = p[:, :, midx[s.spec.marker]] - p[:, :, midx[s.spec.to]]
                u = _unit(d)
                for j, a in enumerate(_XYZ):
                    out[f"{s.spec.marker}.u{a}"] = u[..., j]
                if s.spec.length_column is None:
                    sc[f"{s.spec.marker}.length"] = np.nanmedian(np.linalg.norm(d, axis=-1), 1)
            elif s.kind == "chain":
                spec: ChainSpec = s.spec
                ch = chains[spec.name]
                cl = lens[:, [link_col[_key(lk)] for lk in spec.links]][:, None, :]
                res = ch.encode(p[:, :, [midx[mk] for mk in spec.markers]], cl, eps=eps)
                prm = np.array(res.params, dtype=float)
                n_clipped += int(res.n_clipped)
                mask = np.asarray(ch.stretch_mask)
                prm[..., mask] = logit(prm[..., mask])
                for j, name in enumerate(ch.param_names):
                    out[f"{spec.name}:{name}"] = prm[..., j]
            elif s.kind == "open":
                for a_m, b_m in s.spec.links:
                    u = _unit(p[:, :, midx[b_m]] - p[:, :, midx[a_m]])
                    for j, a in enumerate(_XYZ):
                        out[f"{b_m}.d{a}"] = u[..., j]
        for pos_in_batch, i in enumerate(rows):
            curves[i] = {name: arr[pos_in_batch] for name, arr in out.items()}
            scalars[i] = {name: float(v[pos_in_batch]) for name, v in sc.items()}
            ts[i] = tt[pos_in_batch]
    return _Encoded(curves, scalars, ts, anchor0, start, end, n_clipped)


def _traj_encode(path: FloatArray, tt: FloatArray, body: BodySpec) -> FloatArray:
    """Trajectory curves (b, 4, nf); motions in a batch share the frame count."""
    if np.allclose(tt, tt[:1]):
        return np.asarray(trajectory.encode(path, t=tt[0], up=body.up, forward=body.forward))
    return np.stack([trajectory.encode(path[k], t=tt[k], up=body.up, forward=body.forward)
                     for k in range(path.shape[0])])


def _with_derived(table: pd.DataFrame, anchor0: FloatArray, start: FloatArray,
                  end: FloatArray) -> pd.DataFrame:
    out = table.copy()
    for j, a in enumerate(_XYZ):
        out[f"start_{a}"] = start[:, j] - anchor0[:, j]
        out[f"target_{a}"] = end[:, j] - anchor0[:, j]
    out["reach_distance"] = np.linalg.norm(end - start, axis=1)
    return out


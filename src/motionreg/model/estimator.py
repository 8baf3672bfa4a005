"""The estimator: :class:`MotionModel`, a thin layer over the model package's modules.

Fitting: :meth:`MotionModel.encode_training` (gaps filled, nominal lengths,
every motion encoded into curves: :mod:`.encoding`), then
:meth:`MotionModel.fit_training` (segment lengths on stature, per group the
selection steps of :mod:`.selection` and the regressions of :mod:`.local`),
then the fitted groups are laid out once for decoding (:mod:`.layout`,
:mod:`.program`).

Prediction (:meth:`MotionModel.predict_positions`): inputs checked, derived
predictors added, then either the fused compiled kernel does everything per
row (:func:`motionreg.kernels.program.predict_rows`), or chunks of rows get
their curves in numpy and are decoded by the compiled program or by the
numpy reference (:mod:`.reference`). Which one is the ``backend`` argument's
business (:mod:`motionreg.backend`); coefficients may come from another
:class:`CoefficientSource` than the regression (the nearest-neighbour
alternative's retrieval).
"""

from __future__ import annotations

import inspect
import math
import os
import warnings
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any, Protocol

import numpy as np
import pandas as pd
from numpy.typing import NDArray

from .. import kernels, trajectory
from .._progress import track
from .._resources import check_memory
from ..backend import Backend, resolve
from ..basis import BSplineBasis
from ..body import BodySpec, ChainSpec, load_body
from ..design import Design
from ..errors import (
    DatasetError,
    InsufficientDataError,
    NotFittedError,
    OutOfRangeWarning,
    PredictorError,
)
from ..motion import Motion, MotionDataset
from ..regression import fit_huber
from ..stretchpivot import Chain, expit
from . import fileformat
from .encoding import (
    HAND_CURVES,
    XYZ,
    GroupData,
    TrainingSet,
    encode_dataset,
    link_key,
    link_lengths,
    marker_index,
    response_names,
    with_derived,
)
from .layout import Layout, build_layout
from .local import (
    FitSettings,
    KernelLocal,
    Partition,
    SubModel,
    fit_group,
    group_coefficients,
    local_design,
)
from .program import Program, RowInputs, compile_program, curve_tables, given_extra
from .reference import Columns, check_reach, decode_steps
from .selection import SHRINKAGE_CV, HandCurveSelection, select_hand_curves

__all__ = ["DEFAULT_FORMULA", "CoefficientSource", "MotionModel", "all_links"]

FloatArray = NDArray[np.float64]

DEFAULT_FORMULA = (
    "stature_m + start_x + start_y + start_z + target_x + target_y + target_z"
)


class CoefficientSource(Protocol):
    """Supplies the B-spline coefficients and scalars of prediction rows, per group.

    :meth:`MotionModel.predict_positions` calls it (``coefficients=``) instead
    of evaluating the fitted regression; everything after the coefficients
    (curves, decoding, exact endpoints and lengths) stays the model's.

    Parameters
    ----------
    group : str
        The group key (``"|".join`` of the group values; ``""`` without groups).
    inputs : mapping of str to ndarray
        The rows' input columns, derived predictors included.

    Returns
    -------
    coefficients : ndarray, shape (n_rows, total)
        In the layout of the group's fitted regression (``reg.coef_slices_``).
    scalars : ndarray, shape (n_rows, n_scalars)
        In the order of the group's ``scalar_names`` (log duration first).
    """

    def __call__(self, group: str, inputs: Mapping[str, NDArray[Any]]
                 ) -> tuple[FloatArray, FloatArray]: ...  # pragma: no cover


class MotionModel:
    """Regression model of motion with exact endpoint constraints (Faraway 2003).

    Parameters
    ----------
    body : str, path or BodySpec, default "box-lift-23"
        A built-in body name, a TOML file or a :class:`~motionreg.body.BodySpec`.
    formula : str, optional
        Model formula of the curve and duration regressions, on subject and
        trial columns and the derived predictors ``start_x, start_y, start_z,
        target_x, target_y, target_z`` (the primary end effector's start and
        target minus the anchor's start, m) and ``reach_distance`` (m).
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
        both also one per scalar response (log duration, ...), by
        leave-one-subject-out cross-validation within the training data
        (:func:`motionreg.model.selection.select_shrinkage`).
    max_gap : float or None, default 0.1
        Gaps (NaN runs) in the body's markers up to this long (s) are filled
        by cubic spline before fitting; motions with longer gaps are dropped
        (listed in ``dropped_``). None: no filling.
    hand_curves : {"cv", "plane", "polar"}, default "cv"
        How the radial deviation of each modelled hand path is regressed:
        ``"polar"`` (the paper: ``r``, ``cos(phi)``, ``sin(phi)``), ``"plane"``
        (its components ``x1 = r cos(phi)``, ``x2 = r sin(phi)``), or per
        group the one that predicts held-out subjects' hand paths better
        (:func:`motionreg.model.selection.select_hand_curves`).

    Attributes
    ----------
    body_ : BodySpec
    groups_ : list of tuple
        The group keys (values of ``body.group_by``) that have a model.
    submodels_ : dict of str to list of SubModel
        The regressions of every group (one per region or kernel centre).
    selection_ : dict
        The inner selection steps' records: ``"shrinkage"`` (by sub-model,
        :class:`~motionreg.model.selection.ShrinkageSelection`) and
        ``"hand_curves"`` (by group,
        :class:`~motionreg.model.selection.HandCurveSelection`).
    shrinkage_ : dict of str to dict
        The ridge alpha of every response, by sub-model.
    hand_curves_ : dict of str to str
        The hand-curve form of every group.
    n_clipped_ : int
        Stretch values clipped when encoding the training data.
    ranges_ : dict
        Training range (min, max) of every numeric predictor used.
    dropped_ : list of (trial, reason)
        Motions left out of the fit because of long gaps.

    Examples
    --------
    >>> from motionreg.model import MotionModel
    >>> from motionreg.synth import make_box_lifts
    >>> data = make_box_lifts(4, 3, seed=0, progress=False)
    >>> model = MotionModel("box-lift-23", shrinkage=0.0, hand_curves="polar")
    >>> model = model.fit(data, progress=False)
    >>> sorted(model.hand_curves_.values())
    ['polar', 'polar', 'polar', 'polar']
    >>> row = model.inputs_from_dataset(data).iloc[:1]
    >>> pos, duration, info = model.predict_positions(row, n_frames=20)
    >>> pos.shape  # (rows, frames, markers, xyz), metres
    (1, 20, 23, 3)
    >>> hand = model.body_.markers.index(model.body_.primary)
    >>> bool(np.allclose(pos[0, -1, hand], row[["target_x", "target_y", "target_z"]]))
    True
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
        self.body = body
        self.formula = formula
        self.n_basis = n_basis
        self.robust = robust
        self.unit = unit
        self.local = local
        self.length_formula = length_formula
        self.eps = eps
        self.shrinkage = shrinkage
        self.max_gap = max_gap
        self.hand_curves = hand_curves

    # ------------------------------------------------------- scikit-learn API
    @classmethod
    def _param_names(cls) -> list[str]:
        sig = inspect.signature(cls.__init__)
        return [p.name for p in sig.parameters.values()
                if p.name != "self" and p.kind != p.VAR_KEYWORD]

    def get_params(self, deep: bool = True) -> dict[str, Any]:
        """The constructor parameters (scikit-learn's estimator convention).

        Parameters
        ----------
        deep : bool, default True
            Unused (no parameter is itself an estimator); kept for scikit-learn.

        Returns
        -------
        dict of str to object

        Examples
        --------
        >>> MotionModel("upper-limb", n_basis=6).get_params()["n_basis"]
        6
        """
        return {k: getattr(self, k) for k in self._param_names()}

    def set_params(self, **params: Any) -> MotionModel:
        """Set constructor parameters; returns ``self`` (scikit-learn's convention).

        Raises
        ------
        PredictorError
            A name that is not a parameter (the valid ones are listed).

        Examples
        --------
        >>> MotionModel("upper-limb").set_params(shrinkage=0.0).shrinkage
        0.0
        """
        names = self._param_names()
        for k, v in params.items():
            if k not in names:
                raise PredictorError(f"{type(self).__name__} has no parameter {k!r}; "
                                     f"parameters: {names}")
            setattr(self, k, v)
        return self

    # ------------------------------------------------------------------ fit
    def _resolve_body(self) -> BodySpec:
        if isinstance(self.body, BodySpec):
            return self.body
        return load_body(self.body)

    def _check_options(self) -> None:
        if self.shrinkage not in SHRINKAGE_CV:
            try:
                bad = not float(self.shrinkage) >= 0
            except (TypeError, ValueError):
                bad = True
            if bad:
                raise PredictorError(f"shrinkage must be a number >= 0, 'cv' or 'cv-each', "
                                     f"got {self.shrinkage!r}")
        if self.hand_curves not in (*HAND_CURVES, "cv"):
            raise PredictorError(f"hand_curves must be one of {sorted(HAND_CURVES)} or 'cv', "
                                 f"got {self.hand_curves!r}")

    def fit(self, dataset: MotionDataset, *, progress: bool = True) -> MotionModel:
        """Fit every regression of the model on ``dataset``; returns ``self``.

        The same as ``fit_training(encode_training(dataset))``.

        Parameters
        ----------
        dataset : MotionDataset
        progress : bool, default True
            Show progress bars (on a terminal).

        Raises
        ------
        DatasetError
            A marker of the body missing from a motion, or a group column
            missing from the table.
        InsufficientDataError
            A group (or region) with too few motions for its predictors.
        """
        return self.fit_training(self.encode_training(dataset, progress=progress),
                                 progress=progress)

    def encode_training(self, dataset: MotionDataset, *, progress: bool = True) -> TrainingSet:
        """Encode ``dataset`` for fitting (gaps filled, nominal lengths, curves per motion).

        Parameters
        ----------
        dataset : MotionDataset
        progress : bool, default True

        Returns
        -------
        TrainingSet
            What :meth:`fit_training` regresses (see :mod:`motionreg.model.encoding`).
        """
        self._check_options()
        body = self._resolve_body()
        chains = {c.name: Chain(list(c.markers), list(c.pivots)) for c in body.chains}
        marker_index(body, dataset)
        dropped: list[tuple[str, str]] = []
        if self.max_gap is not None:
            from ..preprocess import fill_gaps_dataset

            dataset, dropped = fill_gaps_dataset(dataset, max_gap=self.max_gap,
                                                 markers=list(body.markers))
            if len(dataset) == 0:
                raise InsufficientDataError("every motion has gaps longer than max_gap="
                                            f"{self.max_gap} s; nothing left to fit")
        table = dataset.table()
        for col in body.group_by:
            if col not in table.columns:
                raise DatasetError(f"the body groups by column {col!r}, which the dataset "
                                   f"does not have; columns: {list(table.columns)}")
        idx = marker_index(body, dataset)
        links = all_links(body)
        # nominal segment lengths per subject (median over its motions and frames)
        lengths_m = link_lengths(dataset, idx, links)
        subj = table["subject"].to_numpy()
        subjects = list(pd.unique(subj))
        nominal = np.stack([np.nanmedian(lengths_m[subj == s], axis=0) for s in subjects])
        sub_table = dataset.subjects.set_index("subject").loc[subjects].reset_index()
        pos_of = {s: k for k, s in enumerate(subjects)}
        per_motion_nominal = nominal[[pos_of[s] for s in subj]]
        enc = encode_dataset(body, chains, dataset, idx, links, per_motion_nominal, self.eps,
                             progress=progress, hand_curves="both")
        predictors = with_derived(table, enc.anchor0, enc.start, enc.end)
        keys = [tuple(str(v) for v in r) for r in predictors[list(body.group_by)].to_numpy()] \
            if body.group_by else [()] * len(predictors)
        primary = list(body.markers).index(body.primary)
        groups: dict[str, GroupData] = {}
        for g in sorted(set(keys)):
            rows = np.flatnonzero([k == g for k in keys])
            groups["|".join(g)] = GroupData(
                key=g, table=predictors.iloc[rows].reset_index(drop=True),
                curves=[enc.curves[i] for i in rows], scalars=[enc.scalars[i] for i in rows],
                t=[enc.t[i] for i in rows],
                paths=[dataset.motions[i].positions[:, idx[i][primary]] for i in rows])
        return TrainingSet(body=body, chains=chains, links=links, subjects=sub_table,
                           nominal=nominal, groups=groups, dropped=dropped,
                           n_clipped=enc.n_clipped, n_motions=len(dataset))

    def fit_training(self, training: TrainingSet, *, progress: bool = True) -> MotionModel:
        """Fit the regressions on an encoded training set; returns ``self``.

        Parameters
        ----------
        training : TrainingSet
            From :meth:`encode_training` (with this model's options).
        progress : bool, default True
        """
        self._check_options()
        body = training.body
        self.body_ = body
        self.formula_ = self.formula or DEFAULT_FORMULA
        self.chains_ = training.chains
        self.dropped_ = list(training.dropped)
        self.link_keys_ = [link_key(lk) for lk in training.links]
        self.length_design_ = Design.from_formula(self.length_formula, training.subjects)
        xl = self.length_design_.transform(training.subjects)
        if xl.shape[0] < xl.shape[1]:
            raise InsufficientDataError(
                f"segment lengths: {xl.shape[0]} subjects for {xl.shape[1]} predictors "
                f"({self.length_formula!r}); need at least as many subjects as predictors")
        # As many subjects as predictors (e.g. "C(subject)"): the exact fit; robust
        # weights need residual degrees of freedom.
        self.length_coef_ = (fit_huber(xl, training.nominal)
                             if self.robust == "huber" and xl.shape[0] > xl.shape[1]
                             else np.linalg.lstsq(xl, training.nominal, rcond=None)[0])
        self.n_clipped_ = training.n_clipped
        self.groups_ = [gd.key for gd in training.groups.values()]
        self.shrinkage_: dict[str, dict[str, float]] = {}
        self.hand_curves_: dict[str, str] = {}
        self.selection_: dict[str, dict[str, Any]] = {"shrinkage": {}, "hand_curves": {}}
        self.submodels_: dict[str, list[SubModel]] = {}
        self.centres_: dict[str, FloatArray] = {}
        self.bandwidth_: dict[str, float] = {}
        settings = FitSettings(self.formula_, self.n_basis, self.robust, self.unit,
                               self.shrinkage)
        numeric_ranges: dict[str, tuple[float, float]] = {}
        for gk, gd in track(list(training.groups.items()), "Fitting groups", enabled=progress):
            plan = body.plan(dict(zip(body.group_by, gd.key, strict=True)))
            tab = gd.table
            where = f"group {gk or '(all)'}"
            if self.hand_curves == "cv":
                hsel = select_hand_curves(tab, gd.curves, gd.t, gd.paths, where, body=body,
                                          formula=self.formula_, n_basis=self.n_basis,
                                          shrinkage=self.shrinkage, robust=self.robust,
                                          unit=self.unit)
            else:
                hsel = HandCurveSelection(where, self.hand_curves, reason="fixed by the user")
            self.hand_curves_[gk] = hsel.chosen
            self.selection_["hand_curves"][gk] = hsel
            names, drop, scalars = response_names(body, plan, training.chains, hsel.chosen)
            curves_list = [np.stack([c[n] for n in names]) for c in gd.curves]
            scal = np.array([[s.get(n, np.nan) for n in scalars] for s in gd.scalars])
            gf = fit_group(tab, names, drop, scalars, curves_list, list(gd.t), scal, gk,
                           self.local, settings)
            self.submodels_[gk] = gf.submodels
            for ssel in gf.shrinkage:
                self.shrinkage_[ssel.where] = ssel.alphas
                self.selection_["shrinkage"][ssel.where] = ssel
            if gf.centres is not None:
                self.centres_[gk] = gf.centres
                self.bandwidth_[gk] = gf.bandwidth
            for v in gf.submodels[0].reg.design_.variables:
                if v in tab.columns and pd.api.types.is_numeric_dtype(tab[v]):
                    lo, hi = float(tab[v].min()), float(tab[v].max())
                    old = numeric_ranges.get(v, (lo, hi))
                    numeric_ranges[v] = (min(lo, old[0]), max(hi, old[1]))
        self.ranges_ = numeric_ranges
        self.n_motions_ = training.n_motions
        self._compile()
        return self

    def _compile(self) -> None:
        """Lay the fitted groups out for decoding (both decoders) and compile the program."""
        self.layout_: Layout = build_layout(self.body_, self.groups_, self.submodels_,
                                            self.length_design_, self.local)
        self.program_: Program = compile_program(self.body_, self.chains_, self.link_keys_,
                                                 self.layout_, list(self.submodels_))
        self._cache: dict[str, dict[int, Any]] = {"psi": {}, "maps": {}, "tables": {}}
        self._bounds = {b.column: b for b in self.body_.predictors}

    # ------------------------------------------------------------- inputs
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
            for j, a in enumerate(XYZ):
                cols[f"{prefix}_{a}"] = arr[:, j]
        out = table.drop(columns=[c for c in cols if c in table.columns])
        return pd.concat([out.reset_index(drop=True), pd.DataFrame(cols)], axis=1)

    @property
    def input_columns(self) -> list[str]:
        """The prediction input columns this model reads (others are ignored), sorted."""
        self._check_fitted()
        return sorted(self.layout_.input_columns)

    def _check_inputs(self, cols: Mapping[str, NDArray[Any]]) -> dict[str, NDArray[Any]]:
        """Numeric inputs as float arrays, finite and within the body's bounds.

        Raises PredictorError naming the column and the (1-based) row.
        """
        out = dict(cols)
        optional = self.layout_.optional_inputs
        for c in self.layout_.numeric_inputs:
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
                if not math.isfinite(x) and not (x != x and c in optional):
                    raise PredictorError(f"column {c!r}, row 1: expected a finite number, "
                                         f"found {x}")
                if b is not None and math.isfinite(x) and b.violation(x) is not None:
                    raise PredictorError(f"row 1: {b.violation(x)}")
                out[c] = a
                continue
            if a.shape[0] <= 16:  # a few rows: Python floats (numpy's calls cost more here)
                b = self._bounds.get(c)
                xs = a.tolist()
                for i, x in enumerate(xs):
                    if not math.isfinite(x) and not (x != x and c in optional):
                        raise PredictorError(f"column {c!r}, row {i + 1}: expected a finite "
                                             f"number, found {a[i]}")
                if b is not None:
                    for i, x in enumerate(xs):
                        why = b.violation(float(x)) if math.isfinite(x) else None
                        if why is not None:
                            raise PredictorError(f"row {i + 1}: {why}")
                out[c] = a
                continue
            fin = np.isfinite(a) | (np.isnan(a) & (c in optional))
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
        known = self.layout_.input_columns | {"start", "target", "anchor"}
        unknown = sorted(str(k) for k in names if k not in known)
        if unknown:
            raise PredictorError(f"unknown prediction input(s) {unknown}; this model reads "
                                 f"{sorted(self.layout_.input_columns)}")

    def _check_fitted(self) -> None:
        if not hasattr(self, "submodels_"):
            raise NotFittedError("this MotionModel is not fitted yet; call fit first")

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

    # ------------------------------------------------------------- predict
    def predict(
        self,
        rows: pd.DataFrame | Mapping[str, Any] | Sequence[Mapping[str, Any]] | None = None,
        *,
        n_frames: int = 50,
        backend: Backend | None = None,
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
        backend : {"auto", "numpy", "numba"}, optional
            As for :meth:`predict_positions`.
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
        table = _input_table(rows, values)
        if isinstance(n_frames, int) and len(table):
            # positions, then one Motion (a copy) per row
            check_memory(2.3 * len(table) * n_frames * len(self.body_.markers) * 3 * 8,
                         f"predicting {len(table)} motion(s) of {n_frames} frames",
                         "predict fewer rows at a time (or use predict_positions with a "
                         "reused out= array), or fewer frames")
        pos, dur, info = self.predict_positions(table, n_frames=n_frames, backend=backend)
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

    def predict_positions(
        self, table: pd.DataFrame, *, n_frames: int = 50, chunk_size: int = 64,
        n_jobs: int = 1, out: FloatArray | None = None, backend: Backend | None = None,
        coefficients: CoefficientSource | None = None,
    ) -> tuple[FloatArray, FloatArray, dict[str, NDArray[Any]]]:
        """Vectorised prediction: positions (n_rows, n_frames, n_markers, 3), durations (n_rows,).

        The fast path under :meth:`predict` (no Motion objects).

        Parameters
        ----------
        table : DataFrame
            The inputs, as for :meth:`predict`.
        n_frames : int, default 50
            Frames per motion (at least 2).
        chunk_size : int, default 64
            Rows per chunk of the chunked paths (the fused kernel takes all rows).
        n_jobs : int, default 1
            Threads sharing the rows of a large table (``-1``: one per CPU); the
            compiled kernels release the GIL, and the result is the same as
            with one thread.
        out : ndarray, optional
            A C-contiguous float64 array of shape (n_rows, n_frames,
            n_markers, 3) to write the positions into (and return); for
            repeated large batches, reusing it saves allocating and first
            touching gigabytes of memory each time.
        backend : {"auto", "numpy", "numba"}, optional
            ``"numba"``: the compiled program (with regression coefficients,
            the fused row kernel: coefficients, curves and decoding of one row
            at a time); ``"numpy"``: curves in numpy, decoded step by step by
            the numpy reference; ``"auto"`` (None: the context's,
            :func:`motionreg.backend.use_backend`): compiled when compiled
            already or when the request is large, so that a first small
            prediction on a fresh installation does not wait for numba. All
            give the same positions to rounding.
        coefficients : CoefficientSource, optional
            Supplies every row's coefficients instead of the fitted regression
            (e.g. the nearest-neighbour alternative's retrieval).

        Returns
        -------
        positions : ndarray, shape (n_rows, n_frames, n_markers, 3)
            Metres, in the inputs' frame.
        durations : ndarray, shape (n_rows,)
            Predicted durations (s).
        info : dict
            ``n_clamped`` per row (frames where a predicted, clamped chain end
            was moved into reach).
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
        n_frames = int(n_frames)
        shape = (n, n_frames, len(body.markers), 3)
        if out is None:
            per_row = n_frames * len(body.markers) * 3 * 8
            check_memory(n * per_row * 1.25 + 64 * n * 8 * len(self.layout_.input_columns),
                         f"predicting {n} row(s) of {n_frames} frames",
                         "predict in smaller batches of rows, fewer frames, or into a reused "
                         "out= array")
        elif not (isinstance(out, np.ndarray) and out.shape == shape
                  and out.dtype == np.float64 and out.flags.c_contiguous
                  and out.flags.writeable):
            found = (f"{type(out).__name__} {getattr(out, 'dtype', '')} of shape "
                     f"{getattr(out, 'shape', '?')}" + (
                         "" if not isinstance(out, np.ndarray) or
                         (out.flags.c_contiguous and out.flags.writeable)
                         else " (not C-contiguous and writeable)"))
            raise PredictorError(f"out must be a writeable C-contiguous float64 array of shape "
                                 f"{shape} (rows, frames, markers, xyz), got {found}")
        cols = self._check_inputs(_columns(table, self.layout_.input_columns))
        need = ["anchor_x", "anchor_y", "anchor_z", "start_x", "start_y", "start_z",
                "target_x", "target_y", "target_z"]
        missing = [c for c in need if c not in cols]
        missing += [c for c in body.group_by if c not in cols]
        if missing:
            raise PredictorError(f"prediction inputs lack column(s) {missing}; each row needs "
                                 f"the group {list(body.group_by)}, the anchor position, and "
                                 "the hand's start and target (metres)")
        anchor = np.stack([cols[f"anchor_{a}"] for a in XYZ], -1).astype(float)
        start = np.stack([cols[f"start_{a}"] for a in XYZ], -1).astype(float)
        target = np.stack([cols[f"target_{a}"] for a in XYZ], -1).astype(float)
        derived = dict(cols)
        for j, a in enumerate(XYZ):
            derived[f"start_{a}"] = start[:, j] - anchor[:, j]
            derived[f"target_{a}"] = target[:, j] - anchor[:, j]
        derived["reach_distance"] = np.linalg.norm(target - start, axis=1)
        self._warn_out_of_range(derived)
        names, gidx = self._group_index(cols, n)
        psis = self._basis_matrices(n_frames)
        t = np.linspace(0.0, 1.0, n_frames)
        kern = resolve(backend, module="program",
                       function="predict_rows" if coefficients is None else "decode_rows",
                       frames=n * n_frames)
        if kern is not None and coefficients is None:
            return self._predict_fused(derived, cols, names, gidx, anchor, start, target, t,
                                       psis, n_jobs, out)
        pos = np.empty(shape) if out is None else out
        duration = np.empty(n)
        n_clamped = np.zeros(n, dtype=np.int64)
        step = max(1, chunk_size)
        dcols = {k: np.asarray(v) for k, v in derived.items()}
        icols = {k: np.asarray(v) for k, v in cols.items()}

        def run(starts: range) -> None:
            for c0 in starts:
                sl = slice(c0, min(n, c0 + step))
                self._predict_chunk(
                    {k: v[sl] for k, v in dcols.items()}, {k: v[sl] for k, v in icols.items()},
                    names, gidx[sl], anchor[sl], start[sl], target[sl], t, psis,
                    pos[sl], duration[sl], n_clamped[sl], c0, kern is not None, coefficients)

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

    def _group_index(self, cols: Mapping[str, NDArray[Any]], n: int
                     ) -> tuple[list[str], NDArray[np.intp]]:
        """The distinct group keys of the rows (sorted) and each row's index into them.

        Raises PredictorError for a group without a model, or a row lacking an
        attachment length its group needs.
        """
        body = self.body_
        keys: Any
        if body.group_by and n < 64:
            # a few rows: plain Python (np.unique of strings costs ~50 us); the same
            # sorted keys and indices as np.unique(..., return_inverse=True)
            texts = ["|".join(str(v) for v in row) for row in
                     zip(*(cols[c] for c in body.group_by), strict=True)]
            uniq_l = sorted(set(texts))
            pos_of = {k: j for j, k in enumerate(uniq_l)}
            keys = None
            uniq = np.asarray(uniq_l, dtype=object)
            gidx = np.fromiter((pos_of[k] for k in texts), dtype=np.intp, count=n)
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
            for st in self.layout_.plans[str(gk)]:
                col = st.spec.length_column if st.kind == "attachment" else None
                if col is not None and col in cols:
                    miss = np.flatnonzero((gidx == gi) & ~np.isfinite(
                        np.asarray(cols[col], dtype=np.float64)))
                    if miss.size:
                        raise PredictorError(
                            f"column {col!r}, row {int(miss[0]) + 1}: expected a finite "
                            f"number (group {gk!r} attaches {st.spec.marker} at that "
                            "distance)")
        return [str(g) for g in uniq], np.asarray(gidx, dtype=np.intp)

    def _basis_matrices(self, n_frames: int) -> dict[BSplineBasis, FloatArray]:
        cache = self._cache["psi"]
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

    def _design_rows(self, gk: str, cols: Mapping[str, NDArray[Any]]) -> FloatArray:
        """Design matrix (n_rows, p) of group ``gk`` for the rows of ``cols``."""
        design = self.submodels_[gk][0].reg.design_
        n_rows = len(next(iter(cols.values())))
        miss = [v for v in design.variables if v not in cols]
        if miss:
            raise PredictorError(f"prediction inputs lack predictor column(s) {miss} used by "
                                 "the model's formula")
        return design.transform_rows({v: cols[v] for v in design.variables}, n_rows=n_rows)

    def _lengths(self, derived: Mapping[str, NDArray[Any]], n: int) -> FloatArray:
        """Predicted segment lengths (n, n_links), m."""
        xl = self.length_design_.transform_rows({v: derived[v] for v in
                                                 self.length_design_.variables}, n_rows=n)
        return np.asarray(xl @ self.length_coef_, dtype=np.float64)

    # ------------------------------------------------- the fused row kernel
    def _predict_fused(self, derived: Mapping[str, NDArray[Any]],
                       cols: Mapping[str, NDArray[Any]], groups: Sequence[str],
                       gidx: NDArray[np.intp], anchor: FloatArray, start: FloatArray,
                       target: FloatArray, t: FloatArray,
                       psis: Mapping[BSplineBasis, FloatArray], n_jobs: int,
                       out: FloatArray | None = None,
                       ) -> tuple[FloatArray, FloatArray, dict[str, NDArray[Any]]]:
        """All rows by :func:`motionreg.kernels.program.predict_rows`.

        The design rows, scalars and segment lengths are computed for the whole
        table in numpy; the kernel does the rest one row at a time.
        """
        prog = self.program_
        n, n_t = len(gidx), t.size
        cache = self._cache["tables"]
        if n_t not in cache:
            if len(cache) > 4:
                cache.clear()
            cache[n_t] = curve_tables(prog, self.layout_, self.submodels_, self.local, psis)
        tables = cache[n_t]
        gmap = np.array([prog.group_pos[gk] for gk in groups], dtype=np.int64)
        q = tables.coef.shape[1]
        if self.local is None and self.layout_.shared_design:
            z = np.ascontiguousarray(self._design_rows(groups[0], derived))  # every row
        else:
            z = np.zeros((n, q))
            for g, gk in enumerate(groups):
                rows = np.flatnonzero(gidx == g) if len(groups) > 1 else slice(None)
                sub = {k: v[rows] for k, v in derived.items()} if len(groups) > 1 else derived
                zg = local_design(self.submodels_[gk], self.local, self._design_rows(gk, sub),
                                  sub, self.centres_.get(gk), self.bandwidth_.get(gk, 0.0))[0]
                z[rows, :zg.shape[1]] = zg
        lengths = np.ascontiguousarray(self._lengths(derived, n))
        used = np.asarray(prog.tables.group_live[gmap].any(axis=0), dtype=np.bool_)
        extra, given = given_extra(prog, self.layout_, cols, n, used)
        rows_in = RowInputs(gidx=np.ascontiguousarray(gmap[gidx]), lengths=lengths,
                            anchor=np.ascontiguousarray(anchor),
                            start=np.ascontiguousarray(start),
                            target=np.ascontiguousarray(target), given=given, extra=extra,
                            tau=trajectory.time_grid(t, n_t))
        pos = np.empty((n, n_t, len(self.body_.markers), 3)) if out is None else out
        odd0 = (pos.ctypes.data // 8) % 2  # the kernel streams 16-byte aligned pairs
        duration = np.empty(n)
        n_clamped = np.zeros(n, dtype=np.int64)
        args = (prog.tables, tables, rows_in, z)
        workers = max(1, min(n // 64, (os.cpu_count() or 1) if n_jobs == -1 else n_jobs))
        if workers <= 1:
            bad = [kernels.run("program", "predict_rows", *args, 0, n, pos, odd0, duration,
                               n_clamped)]
        else:
            from concurrent.futures import ThreadPoolExecutor

            edges = np.linspace(0, n, workers + 1).astype(int)
            with ThreadPoolExecutor(max_workers=workers) as pool:
                def part(w: int) -> tuple[int, int]:
                    res: tuple[int, int] = kernels.run(
                        "program", "predict_rows", *args, int(edges[w]), int(edges[w + 1]),
                        pos, odd0, duration, n_clamped)
                    return res

                futures = [pool.submit(part, w) for w in range(workers)]
                bad = [f.result() for f in futures]
        hit = [b for b in bad if b[0] >= 0]
        if hit:
            i, k = min(hit)
            self._raise_unreachable(int(i), int(k), lengths, pos, 0)
        return pos, duration, {"n_clamped": n_clamped}

    # ------------------------------------------------- the chunked paths
    def _predict_chunk(self, derived: Mapping[str, NDArray[Any]],
                       cols: Mapping[str, NDArray[Any]], groups: Sequence[str],
                       gidx: NDArray[np.intp], anchor: FloatArray, start: FloatArray,
                       target: FloatArray, t: FloatArray,
                       psis: Mapping[BSplineBasis, FloatArray], pos: FloatArray,
                       duration: FloatArray, n_clamped: NDArray[np.int64], row0: int,
                       compiled: bool, coefficients: CoefficientSource | None) -> None:
        """One chunk: every curve in numpy, then the compiled program or the reference."""
        n = len(gidx)
        n_t = t.size
        lay = self.layout_
        cidx, sidx = lay.curve_index, lay.scalar_index
        c_all = np.empty((n, len(cidx), n_t))
        s_all = np.empty((n, len(sidx)))
        rows_of: dict[str, NDArray[np.intp]] = {}
        # the linear regression without local fits: one product per group with the
        # coefficients times the basis (cached per frame count)
        maps = self._curve_maps(n_t, psis) if (coefficients is None and self.local is None) \
            else None
        x_shared: FloatArray | None = None
        for g in np.unique(gidx):
            gk = groups[int(g)]
            rows = np.flatnonzero(gidx == g)
            rows_of[gk] = rows
            whole = rows.size == n
            sub_cols = derived if whole else {k: v[rows] for k, v in derived.items()}
            if maps is not None:
                if lay.shared_design and x_shared is None:
                    x_shared = self._design_rows(gk, derived)
                x = (x_shared if whole else x_shared[rows]) if x_shared is not None else \
                    self._design_rows(gk, sub_cols)
                block = (x @ maps[gk]).reshape(rows.size, len(cidx), n_t)
                if whole:
                    c_all[:] = block
                else:
                    c_all[rows] = block
                scal = x @ self.submodels_[gk][0].scalar_coef
            else:
                if coefficients is not None:
                    coefs, scal = coefficients(gk, sub_cols)
                else:
                    coefs, scal = group_coefficients(
                        self.submodels_[gk], self.local, self._design_rows(gk, sub_cols),
                        sub_cols, self.centres_.get(gk), self.bandwidth_.get(gk, 0.0))
                for (basis, sel_cols, slots) in lay.curve_blocks[gk]:
                    block = coefs[:, sel_cols] @ psis[basis]  # (n_g, K_b, n_t)
                    if whole:
                        c_all[:, slots] = block
                    else:
                        c_all[rows[:, None], slots[None, :]] = block
            for x1, x2, r, c, s_ in lay.plane_slots.get(gk, ()):
                # phi = atan2(x2, x1), r = hypot: the decoder's radial offset is x1 a1 + x2 a2
                rs: Any = slice(None) if whole else rows
                c_all[rs, c] = c_all[rs, x1]
                c_all[rs, s_] = c_all[rs, x2]
                c_all[rs, r] = np.hypot(c_all[rs, x1], c_all[rs, x2])
            slots_s = lay.scalar_slots[gk]
            if whole:
                s_all[:, slots_s] = scal
            else:
                s_all[rows[:, None], slots_s[None, :]] = scal
        lengths = self._lengths(derived, n)
        duration[:] = np.exp(s_all[:, sidx["log_duration"]])
        if compiled:
            self._decode_compiled(groups, gidx, c_all, s_all, lengths, cols, anchor, start,
                                  target, t, pos, n_clamped, row0)
            return
        length_of = {k: lengths[:, j] for j, k in enumerate(self.link_keys_)}
        decode_steps(self.body_, self.chains_, lay, rows_of, Columns(c_all, cidx),
                     Columns(s_all, sidx), length_of, cols, anchor, start, target, t, pos,
                     n_clamped, row0)

    def _curve_maps(self, n_t: int, psis: Mapping[BSplineBasis, FloatArray]
                    ) -> dict[str, FloatArray]:
        """Per group, coefficients times basis: (p, n_curve_slots * n_t), cached per n_t.

        ``design_rows @ map`` gives every curve of the group on the time grid,
        in the layout's curve slots (other groups' slots zero).
        """
        cache = self._cache["maps"]
        if n_t not in cache:
            n_slots = len(self.layout_.curve_index)
            maps: dict[str, FloatArray] = {}
            for gk, subs in self.submodels_.items():
                coef = subs[0].reg.coef_
                m3 = np.zeros((coef.shape[0], n_slots, n_t))
                for (basis, sel_cols, slots) in self.layout_.curve_blocks[gk]:
                    m3[:, slots] = coef[:, sel_cols] @ psis[basis]  # (p, K_b, n_t)
                maps[gk] = np.ascontiguousarray(m3.reshape(coef.shape[0], -1))
            if len(cache) > 4:
                cache.clear()
            cache[n_t] = maps
        out: dict[str, FloatArray] = cache[n_t]
        return out

    def _decode_compiled(self, groups: Sequence[str], gidx: NDArray[np.intp],
                         c_all: FloatArray, s_all: FloatArray, lengths: FloatArray,
                         cols: Mapping[str, NDArray[Any]], anchor: FloatArray,
                         start: FloatArray, target: FloatArray, t: FloatArray,
                         pos: FloatArray, n_clamped: NDArray[np.int64], row0: int) -> None:
        """Decode a chunk from its curves by :func:`motionreg.kernels.program.decode_rows`."""
        prog = self.program_
        n = len(gidx)
        gpos = {gk: j for j, gk in enumerate(prog.group_names)}
        gmap = np.array([gpos.get(gk, 0) for gk in groups], dtype=np.int64)
        used = np.asarray(prog.tables.group_live[gmap].any(axis=0), dtype=np.bool_)
        extra, given = given_extra(prog, self.layout_, cols, n, used)
        if prog.stretch_slots.size:
            c_all[:, prog.stretch_slots] = expit(c_all[:, prog.stretch_slots])
        rows_in = RowInputs(gidx=np.ascontiguousarray(gmap[gidx]),
                            lengths=np.ascontiguousarray(lengths, dtype=np.float64),
                            anchor=np.ascontiguousarray(anchor),
                            start=np.ascontiguousarray(start),
                            target=np.ascontiguousarray(target), given=given, extra=extra,
                            tau=trajectory.time_grid(t, t.size))
        out = pos if pos.flags.c_contiguous else np.empty_like(pos)
        counts = np.zeros(n, dtype=np.int64)
        bad_row, bad_op = kernels.run("program", "decode_rows", prog.tables, rows_in,
                                      np.ascontiguousarray(c_all), np.ascontiguousarray(s_all),
                                      out, counts)
        if out is not pos:
            pos[...] = out
        n_clamped += counts
        if bad_row >= 0:
            self._raise_unreachable(int(bad_row), int(bad_op), lengths, pos, row0)

    def _raise_unreachable(self, i: int, k: int, lengths: FloatArray, pos: FloatArray,
                           row0: int) -> None:
        """The reference's error for row ``i``, whose start or target a non-clamp chain
        (operation ``k``) cannot reach; ``pos[i]`` is decoded up to that chain."""
        from ..codes import PROG_STEP

        spec: ChainSpec = self.layout_.order[int(self.program_.tables.ops[k, PROG_STEP])].spec
        midx = self.layout_.midx
        lens = np.array([lengths[i, self.link_keys_.index(link_key(lk))]
                         for lk in spec.links])[None, None, :]
        check_reach(spec, pos[i:i + 1, :, midx[spec.markers[0]]],
                    pos[i:i + 1, :, midx[spec.markers[-1]]], lens, rows=np.array([row0 + i]))
        raise AssertionError("the compiled program found a row out of reach that "
                             "check_reach accepts")  # pragma: no cover

    # ------------------------------------------------------------ save/load
    def save(self, path: str | os.PathLike[str]) -> Path:
        """Save the fitted model (npz + JSON, no pickle); see ``docs/model-format.md``.

        Parameters
        ----------
        path : path-like
            The file to write (atomically: a temporary file, then renamed).

        Returns
        -------
        Path
        """
        self._check_fitted()
        return fileformat.save_model(self, Path(path))

    @classmethod
    def load(cls, path: str | os.PathLike[str]) -> MotionModel:
        """Load a model written by :meth:`save` (any readable format version).

        Raises
        ------
        ModelFileError
            Not a motionreg model, an unknown version, a truncated file or an
            array whose checksum does not match (tampered).
        """
        model: MotionModel = fileformat.load_model(Path(path), cls)
        return model

    def __repr__(self) -> str:
        body = self.body if not isinstance(self.body, BodySpec) else self.body.name
        state = (f", fitted on {self.n_motions_} motions in {len(self.groups_)} groups"
                 if hasattr(self, "submodels_") else "")
        return f"MotionModel(body={str(body)!r}, formula={self.formula!r}{state})"


def all_links(body: BodySpec) -> list[tuple[str, str]]:
    """Every link of ``body`` the model gives a length: its links and attachment links."""
    links = list(body.links)
    for a in body.attachments:
        if frozenset((a.marker, a.to)) not in {frozenset(lk) for lk in links}:
            links.append((a.marker, a.to))
    return links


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
                for a, x in zip(XYZ, v, strict=True):
                    flat[f"{k}_{a}"] = float(x)
            else:
                flat[k] = v
        table = pd.DataFrame([flat])
    else:
        table = pd.DataFrame(list(rows))
    return table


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


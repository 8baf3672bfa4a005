"""Honest, comparable accuracy figures for motion models (Faraway 2003, "Results").

The metric
----------
The error of one motion at one marker is the distance between the
predicted and the observed position averaged over normalised time
(:func:`motion_errors`). Observed frames are taken as they are: a motion of
``n_i`` frames is predicted with ``n_frames = n_i`` (rows are grouped by frame
count), so both are sampled at ``linspace(0, 1, n_i)``; a motion whose frames
are not evenly spaced in time is predicted on that grid and linearly
interpolated to its normalised frame times. Frames where the observation has
a gap (NaN) are left out of the average. :func:`summarise` reports per marker
the median (the paper's figure), the mean and the 90th percentile over
motions; the row ``"all"`` uses each motion's mean over its markers.

Constraint checks
-----------------
- *Endpoint error*: the largest, over motions, distance between the
  predicted primary end effector and its required start (first frame) and
  target (last frame), and between the predicted anchor and its given
  position (every frame for a fixed anchor, the first frame for a moving
  one). Markers a method does not predict (NaN) are not counted.
- *Link-length error*: the largest, over motions, frames and rigid links of
  the body, ``|predicted link length - reference|``. The reference is the
  length the model itself used when it has a length model
  (:class:`~motionreg.model.MotionModel`, or any model with a
  ``predicted_link_lengths(table)`` method); otherwise (alternatives without
  rigid links) the subject's nominal length, the median over the evaluated
  motions of that subject of the per-motion median observed distance.
  ``EvaluationResult.extra["link_length_reference"]`` says which.

Protocols
---------
:func:`evaluate_fitted` scores a fitted model on a dataset;
:func:`fit_and_evaluate` fits and scores on the same data (the paper's
protocol, which flatters); :func:`cross_validate` holds out each value of a
column in turn (``by="subject"``: leave-one-subject-out, the honest figure;
``by="target"`` where a ``target`` column exists, e.g. the synthetic box
lifts; any other column, e.g. ``"repetition"``, works the same way). Folds run
in parallel processes (fork) when ``n_jobs > 1``.

Any model works that has ``fit(dataset)``, ``predict_positions(table,
n_frames=...)`` returning positions ``(n, n_frames, n_markers, 3)`` and a
``body_`` (:class:`~motionreg.body.BodySpec`) after fitting; its inputs come
from ``model.inputs_from_dataset(dataset)`` when it has that method, and from
:meth:`motionreg.model.MotionModel.inputs_from_dataset` otherwise.
"""

from __future__ import annotations

import json
import multiprocessing
import os
import warnings
from collections.abc import Callable, Mapping, Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol

import numpy as np
import pandas as pd
from numpy.typing import NDArray

from ._progress import track
from .errors import (
    DatasetError,
    MotionRegError,
    OutOfRangeWarning,
    ShapeError,
    SpecError,
    UnreachableTargetError,
)
from .io import atomic_path
from .motion import MotionDataset

__all__ = [
    "EvaluationResult",
    "MotionPredictor",
    "cross_validate",
    "evaluate_fitted",
    "fit_and_evaluate",
    "folds",
    "motion_errors",
    "oracle_ratios",
    "predict_dataset",
    "results_table",
    "summarise",
    "write_report",
]

FloatArray = NDArray[np.float64]


class MotionPredictor(Protocol):
    """What the evaluation needs of a model (MotionModel and the alternatives).

    Examples
    --------
    :class:`~motionreg.model.MotionModel` is one (so are the alternatives); anything with
    these methods can be scored by :func:`evaluate_fitted` and :func:`cross_validate`:

    >>> from motionreg.model import MotionModel
    >>> [name for name in ("fit", "predict_positions", "inputs_from_dataset")
    ...  if callable(getattr(MotionModel, name, None))]
    ['fit', 'predict_positions', 'inputs_from_dataset']
    """

    def fit(self, dataset: MotionDataset, *, progress: bool = ...) -> Any: ...

    def predict_positions(
        self, table: pd.DataFrame, *, n_frames: int = ...
    ) -> tuple[FloatArray, FloatArray, dict[str, Any]]: ...


# ------------------------------------------------------------------ metric
def _as_list(arrs: Sequence[FloatArray] | FloatArray, what: str) -> list[FloatArray]:
    if isinstance(arrs, np.ndarray):
        if arrs.ndim != 4 or arrs.shape[-1] != 3:
            raise ShapeError(f"Expected {what} with shape (n_motions, n_frames, n_markers, 3), "
                             f"got shape {arrs.shape}")
        return [np.asarray(a, dtype=np.float64) for a in arrs]
    out = [np.asarray(a, dtype=np.float64) for a in arrs]
    for i, a in enumerate(out):
        if a.ndim != 3 or a.shape[-1] != 3:
            raise ShapeError(f"Expected {what}[{i}] with shape (n_frames, n_markers, 3), got "
                             f"shape {a.shape}")
    return out


def motion_errors(
    predicted: Sequence[FloatArray] | FloatArray,
    observed: Sequence[FloatArray] | FloatArray,
    markers: Sequence[str],
    *,
    motion_ids: Sequence[Any] | None = None,
) -> pd.DataFrame:
    """Time-averaged distance between predicted and observed markers, per motion and marker.

    Parameters
    ----------
    predicted, observed : sequence of ndarray or ndarray
        Per motion an array of shape (n_i, n_markers, 3), or one array of
        shape (n_motions, n_frames, n_markers, 3). Positions in metres,
        both sampled at the same normalised times (``linspace(0, 1, n_i)``
        for evenly spaced frames).
    markers : sequence of str, length n_markers
    motion_ids : sequence, optional
        Label of each motion (default ``0 .. n_motions - 1``).

    Returns
    -------
    DataFrame
        Long table with columns ``motion``, ``marker``, ``error_m``:
        ``mean_k |p_k - o_k|`` over the frames where both are finite (NaN
        when there is none, e.g. a marker the method does not predict).

    Examples
    --------
    Two motions of one marker: the first predicted 1 cm off all along, the second exactly:

    >>> import numpy as np
    >>> from motionreg.evaluate import motion_errors
    >>> observed = np.zeros((2, 5, 1, 3))                     # 2 motions, 5 frames, 1 marker
    >>> predicted = observed.copy()
    >>> predicted[0, :, 0, 2] += 0.01
    >>> motion_errors(predicted, observed, ["RGRIP"], motion_ids=["lift1", "lift2"])
      motion marker  error_m
    0  lift1  RGRIP     0.01
    1  lift2  RGRIP     0.00
    """
    pred = _as_list(predicted, "predicted")
    obs = _as_list(observed, "observed")
    if len(pred) != len(obs):
        raise ShapeError(f"{len(pred)} predicted motions but {len(obs)} observed ones")
    names = [str(m) for m in markers]
    ids = list(range(len(pred))) if motion_ids is None else list(motion_ids)
    if len(ids) != len(pred):
        raise ShapeError(f"{len(ids)} motion ids for {len(pred)} motions")
    err = np.full((len(pred), len(names)), np.nan)
    for i, (p, o) in enumerate(zip(pred, obs, strict=True)):
        if p.shape != o.shape or p.shape[1] != len(names):
            raise ShapeError(f"motion {ids[i]!r}: predicted shape {p.shape} and observed shape "
                             f"{o.shape} must agree and have {len(names)} markers")
        d = np.linalg.norm(p - o, axis=-1)  # (n_i, M)
        ok = np.isfinite(d)
        cnt = ok.sum(axis=0)
        with np.errstate(invalid="ignore"):
            err[i] = np.where(cnt > 0, np.where(ok, d, 0.0).sum(axis=0) / cnt, np.nan)
    return pd.DataFrame({
        "motion": np.repeat(np.asarray(ids, dtype=object), len(names)),
        "marker": np.tile(np.asarray(names, dtype=object), len(pred)),
        "error_m": err.ravel(),
    })


def summarise(errors: pd.DataFrame) -> pd.DataFrame:
    """Per-marker median, mean and 90th percentile of the motion errors.

    Parameters
    ----------
    errors : DataFrame
        As returned by :func:`motion_errors` (columns ``motion``, ``marker``,
        ``error_m``); NaN errors are left out.

    Returns
    -------
    DataFrame
        Indexed by marker (first-appearance order) plus ``"all"`` (each
        motion's mean over its markers with a finite error), columns
        ``median_error_m``, ``mean_error_m``, ``p90_error_m`` (linear
        interpolation, as ``numpy.percentile``) and ``n`` (motions counted).

    Examples
    --------
    >>> import pandas as pd
    >>> from motionreg.evaluate import summarise
    >>> errors = pd.DataFrame({"motion": [0, 0, 1, 1, 2, 2],
    ...                        "marker": ["RGRIP", "C7T1"] * 3,
    ...                        "error_m": [0.02, 0.04, 0.03, 0.05, 0.10, 0.06]})
    >>> summarise(errors)[["median_error_m", "n"]]
            median_error_m  n
    marker
    RGRIP             0.03  3
    C7T1              0.05  3
    all               0.04  3
    """
    for c in ("motion", "marker", "error_m"):
        if c not in errors.columns:
            raise ShapeError(f"errors table needs a {c!r} column; it has "
                             f"{list(errors.columns)}")
    ok = errors[np.isfinite(errors["error_m"].to_numpy(dtype=float))]
    rows: dict[str, dict[str, float]] = {}

    def stats(v: FloatArray) -> dict[str, float]:
        return {"median_error_m": float(np.median(v)), "mean_error_m": float(np.mean(v)),
                "p90_error_m": float(np.percentile(v, 90)), "n": float(v.size)}

    for m in pd.unique(ok["marker"]):
        rows[str(m)] = stats(ok.loc[ok["marker"] == m, "error_m"].to_numpy(dtype=float))
    if len(ok):
        per_motion = ok.groupby("motion", sort=False)["error_m"].mean().to_numpy(dtype=float)
        rows["all"] = stats(per_motion)
    out = pd.DataFrame.from_dict(rows, orient="index",
                                 columns=["median_error_m", "mean_error_m", "p90_error_m", "n"])
    out["n"] = out["n"].astype(int)
    out.index.name = "marker"
    return out


# ------------------------------------------------------------------ result
@dataclass
class EvaluationResult:
    """Errors and constraint checks of one method under one protocol.

    Attributes
    ----------
    errors : DataFrame
        Long table: ``motion`` (row of the dataset), ``trial``, ``subject``,
        ``marker``, ``error_m`` (and ``fold`` for cross-validation).
    summary : DataFrame
        :func:`summarise` of ``errors``.
    endpoint_error_max_m : float
    link_length_error_max_m : float
    motions : DataFrame
        One row per motion: ``motion``, ``trial``, ``subject``, the group
        columns, ``stature_m`` when known, ``endpoint_error_m``,
        ``link_length_error_m`` (and ``fold``).
    method, protocol : str
    extra : dict
        JSON-able extras (link-length reference, out-of-range warnings, ...).
    predicted_paths, observed_paths : list of ndarray, shape (n_i, 3)
        The primary end effector's predicted and observed path of every
        motion (for figures; not in the JSON).
    primary : str

    Examples
    --------
    Usually made by :func:`evaluate_fitted` or :func:`cross_validate`; here from two
    motions' errors by hand:

    >>> import pandas as pd
    >>> from motionreg.evaluate import EvaluationResult, summarise
    >>> def scored(method, errors_m):
    ...     errors = pd.DataFrame({"motion": [0, 0, 1, 1], "marker": ["RGRIP", "C7T1"] * 2,
    ...                            "error_m": errors_m})
    ...     return EvaluationResult(errors, summarise(errors), 0.0, 0.0,
    ...                             pd.DataFrame({"motion": [0, 1]}), method=method)
    >>> result = scored("model", [0.02, 0.04, 0.04, 0.06])
    >>> result.n_motions, result.median("RGRIP"), result.median("all")
    (2, 0.03, 0.04)
    >>> result.to_dict()["markers"]["C7T1"]["median_error_m"]
    0.05
    """

    errors: pd.DataFrame
    summary: pd.DataFrame
    endpoint_error_max_m: float
    link_length_error_max_m: float
    motions: pd.DataFrame
    method: str = ""
    protocol: str = ""
    extra: dict[str, Any] = field(default_factory=dict)
    predicted_paths: list[FloatArray] = field(default_factory=list, repr=False)
    observed_paths: list[FloatArray] = field(default_factory=list, repr=False)
    primary: str = ""

    @property
    def n_motions(self) -> int:
        """Number of motions scored."""
        return int(self.motions.shape[0])

    def median(self, marker: str) -> float:
        """Median error (m) at ``marker`` (or ``"all"``); NaN if not predicted."""
        if marker not in self.summary.index:
            return float("nan")
        col = self.summary["median_error_m"].to_numpy(dtype=float)
        return float(col[list(self.summary.index).index(marker)])

    def to_dict(self) -> dict[str, Any]:
        """The JSON document (see :meth:`to_json`) as a dict."""
        keys = ("median_error_m", "mean_error_m", "p90_error_m")
        rows: dict[str, dict[str, Any]] = self.summary.to_dict(orient="index")  # type: ignore[assignment]
        markers = {str(m): {k: float(r[k]) for k in keys} for m, r in rows.items() if m != "all"}
        out: dict[str, Any] = {
            "n_motions": self.n_motions,
            "markers": markers,
            "endpoint_error_max_m": _jsonfloat(self.endpoint_error_max_m),
            "link_length_error_max_m": _jsonfloat(self.link_length_error_max_m),
            "method": self.method,
            "protocol": self.protocol,
        }
        if "all" in rows:
            out["all"] = {k: float(rows["all"][k]) for k in keys}
        out["extra"] = self.extra
        return out

    def to_json(self, path: str | os.PathLike[str] | None = None, *, indent: int = 2) -> str:
        """JSON text ``{"n_motions", "markers": {name: {"median_error_m", "mean_error_m",
        "p90_error_m"}}, "endpoint_error_max_m", "link_length_error_max_m"}`` plus the extra
        keys ``method``, ``protocol``, ``all`` and ``extra``; written atomically to ``path``
        when given. Non-finite numbers become ``null``."""
        text = json.dumps(self.to_dict(), indent=indent)
        if path is not None:
            with atomic_path(Path(path)) as tmp:
                Path(tmp).write_text(text + "\n")
        return text


def _jsonfloat(x: float) -> float | None:
    return float(x) if np.isfinite(x) else None


# ------------------------------------------------------------------ prediction
def _inputs(model: Any, dataset: MotionDataset) -> pd.DataFrame:
    if hasattr(model, "inputs_from_dataset"):
        return model.inputs_from_dataset(dataset)  # type: ignore[no-any-return]
    from .model import MotionModel

    return MotionModel(model.body_).inputs_from_dataset(dataset)


def _uniform(times: FloatArray) -> bool:
    dt = np.diff(times)
    return bool(dt.size == 0 or np.allclose(dt, dt.mean(), rtol=1e-6, atol=1e-9))


def predict_dataset(model: Any, dataset: MotionDataset, *, inputs: pd.DataFrame | None = None
                    ) -> tuple[list[FloatArray], dict[str, Any]]:
    """Predict every motion of ``dataset`` at its own normalised frame times.

    Parameters
    ----------
    model : fitted model (see the module docstring)
    dataset : MotionDataset
    inputs : DataFrame, optional
        Prediction inputs (default ``model.inputs_from_dataset(dataset)``).

    Returns
    -------
    predictions : list of ndarray, shape (n_i, n_markers, 3)
        In ``model.body_.markers`` order, metres.
    info : dict
        ``n_out_of_range_warnings``: OutOfRangeWarnings raised while predicting;
        ``unreachable``: (row, message) of motions whose start or target was
        out of the predicted person's reach (:class:`UnreachableTargetError`);
        their predictions are NaN, so they drop out of the error summary.

    Examples
    --------
    Every motion predicted with its own number of frames, in the body's marker order:

    >>> from motionreg.model import MotionModel
    >>> from motionreg.synth import make_box_lifts
    >>> lifts = make_box_lifts(4, 1, gap_fraction=0.0, outlier_fraction=0.0, progress=False)
    >>> from motionreg.evaluate import predict_dataset
    >>> model = MotionModel("box-lift-23", formula="stature_m").fit(lifts, progress=False)
    >>> predictions, info = predict_dataset(model, lifts)
    >>> len(predictions), predictions[0].shape == lifts.motions[0].positions.shape
    (16, True)
    >>> info["n_out_of_range_warnings"], info["unreachable"]
    (0, [])
    """
    table = _inputs(model, dataset) if inputs is None else inputs
    nfs = np.array([m.n_frames for m in dataset.motions])
    out: list[FloatArray] = [np.empty(0)] * len(dataset)
    n_warn = 0
    n_markers = len(model.body_.markers)
    unreachable: list[tuple[int, str]] = []
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", OutOfRangeWarning)
        for nf in np.unique(nfs):
            rows = np.flatnonzero(nfs == nf)
            try:
                pos, _, _ = model.predict_positions(table.iloc[rows].reset_index(drop=True),
                                                    n_frames=int(nf))
            except UnreachableTargetError:
                # one row out of the predicted person's reach: predict row by row, NaN for
                # the rows that fail (counted, left out of the error summary)
                pos = np.full((rows.size, int(nf), n_markers, 3), np.nan)
                for k, i in enumerate(rows):
                    try:
                        one = table.iloc[[int(i)]].reset_index(drop=True)
                        pos[k] = model.predict_positions(one, n_frames=int(nf))[0][0]
                    except UnreachableTargetError as exc:
                        unreachable.append((int(i), str(exc)))
            grid = np.linspace(0.0, 1.0, int(nf))
            for k, i in enumerate(rows):
                tt = dataset.motions[i].times
                if _uniform(tt):
                    out[i] = np.asarray(pos[k], dtype=np.float64)
                else:
                    tn = (tt - tt[0]) / (tt[-1] - tt[0])
                    flat = pos[k].reshape(int(nf), -1)
                    res = np.stack([np.interp(tn, grid, flat[:, j])
                                    for j in range(flat.shape[1])], -1)
                    out[i] = res.reshape(pos[k].shape)
        n_warn = sum(1 for w in caught if issubclass(w.category, OutOfRangeWarning))
        for w in caught:
            if not issubclass(w.category, OutOfRangeWarning):
                warnings.warn_explicit(w.message, w.category, w.filename, w.lineno)
    return out, {"n_out_of_range_warnings": n_warn, "unreachable": unreachable}


def _link_key(a: str, b: str) -> str:
    x, y = sorted((a, b))
    return f"{x}-{y}"


def _model_link_lengths(model: Any, table: pd.DataFrame,
                        links: Sequence[tuple[str, str]]) -> FloatArray | None:
    """Lengths (n, n_links) the model used, or None if it has no length model."""
    if hasattr(model, "predicted_link_lengths"):
        return np.asarray(model.predicted_link_lengths(table), dtype=np.float64)
    if all(hasattr(model, a) for a in ("length_design_", "length_coef_", "link_keys_")):
        design = model.length_design_
        xl = design.transform_rows({v: table[v].to_numpy() for v in design.variables})
        lens = xl @ model.length_coef_
        col = {k: j for j, k in enumerate(model.link_keys_)}
        return np.stack([lens[:, col[_link_key(a, b)]] for a, b in links], -1)
    return None


def _nominal_link_lengths(dataset: MotionDataset, links: Sequence[tuple[str, str]]
                          ) -> FloatArray:
    """Per motion, the subject's nominal lengths (n, n_links) from the observed data."""
    per = np.empty((len(dataset), len(links)))
    for i, m in enumerate(dataset.motions):
        for j, (a, b) in enumerate(links):
            d = np.linalg.norm(m.marker(a) - m.marker(b), axis=-1)
            per[i, j] = np.nanmedian(d) if np.isfinite(d).any() else np.nan
    subj = dataset.trials["subject"].to_numpy()
    out = np.empty_like(per)
    for s in pd.unique(subj):
        sel = subj == s
        out[sel] = np.nanmedian(per[sel], axis=0)
    return out


def _score(model: Any, dataset: MotionDataset, *, method: str = "",
           protocol: str = "") -> EvaluationResult:
    """Predict ``dataset`` with a fitted model and score it (no fold column)."""
    body = model.body_
    markers = list(body.markers)
    table = _inputs(model, dataset)
    preds, info = predict_dataset(model, dataset, inputs=table)
    obs = [m.positions[:, m.indices(markers)] for m in dataset.motions]
    trials = dataset.trials["trial"].astype(str).to_numpy()
    err = motion_errors(preds, obs, markers, motion_ids=list(range(len(dataset))))
    err.insert(1, "trial", np.repeat(trials, len(markers)))
    err.insert(2, "subject", np.repeat(dataset.trials["subject"].astype(str).to_numpy(),
                                       len(markers)))
    # endpoint errors
    ia, ip = markers.index(body.anchor), markers.index(body.primary)
    xyz = ("x", "y", "z")
    anchor = table[[f"anchor_{a}" for a in xyz]].to_numpy(dtype=float)
    start = table[[f"start_{a}" for a in xyz]].to_numpy(dtype=float)
    target = table[[f"target_{a}" for a in xyz]].to_numpy(dtype=float)
    fixed = getattr(body, "anchor_motion", "fixed") == "fixed"
    ep = np.full(len(dataset), np.nan)
    for i, p in enumerate(preds):
        d = [np.linalg.norm(p[0, ip] - start[i]), np.linalg.norm(p[-1, ip] - target[i])]
        da = np.linalg.norm(p[:, ia] - anchor[i], axis=-1) if fixed else \
            np.linalg.norm(p[:1, ia] - anchor[i], axis=-1)
        vals = np.array([*d, *da])
        vals = vals[np.isfinite(vals)]
        ep[i] = vals.max() if vals.size else np.nan
    # link-length errors
    links = [(a, b) for a, b in body.links]
    ref = _model_link_lengths(model, table, links) if links else None
    ref_kind = "model"
    if ref is None and links:
        ref = _nominal_link_lengths(dataset, links)
        ref_kind = "subject_nominal"
    ll = np.full(len(dataset), np.nan)
    spread = np.full(len(dataset), np.nan)
    if links and ref is not None:
        ja = [markers.index(a) for a, _ in links]
        jb = [markers.index(b) for _, b in links]
        for i, p in enumerate(preds):
            lens = np.linalg.norm(p[:, ja] - p[:, jb], axis=-1)  # (n_i, n_links)
            dev = np.abs(lens - ref[i][None, :])
            if np.isfinite(dev).any():
                ll[i] = np.nanmax(dev)
                spread[i] = np.nanmax(np.nanmax(lens, 0) - np.nanmin(lens, 0))
    mot = pd.DataFrame({"motion": np.arange(len(dataset)), "trial": trials,
                        "subject": dataset.trials["subject"].astype(str).to_numpy()})
    tab = dataset.table()
    for c in (*getattr(body, "group_by", ()), "target", "stature_m"):
        if c in tab.columns and c not in mot.columns:
            mot[c] = tab[c].to_numpy()
    mot["endpoint_error_m"] = ep
    mot["link_length_error_m"] = ll
    mot["link_length_spread_m"] = spread
    extra: dict[str, Any] = {
        "link_length_reference": ref_kind,
        "link_length_spread_max_m": _nanmax(spread),
        "endpoint_error_median_m": _nanmedian(ep),
        "link_length_error_median_m": _nanmedian(ll),
        "n_out_of_range_warnings": int(info["n_out_of_range_warnings"]),
        "n_unreachable": len(info["unreachable"]),
        "unreachable_trials": [str(trials[i]) for i, _ in info["unreachable"]],
        "metric": "time-averaged distance at the observed frames (n_frames = n_i), median "
                  "over motions",
    }
    return EvaluationResult(
        errors=err, summary=summarise(err), endpoint_error_max_m=_nanmax(ep),
        link_length_error_max_m=_nanmax(ll), motions=mot, method=method, protocol=protocol,
        extra=extra, predicted_paths=[p[:, ip].copy() for p in preds],
        observed_paths=[o[:, ip].copy() for o in obs], primary=body.primary)


def _nanmedian(a: FloatArray) -> float:
    a = np.asarray(a, dtype=float)
    return float(np.nanmedian(a)) if np.isfinite(a).any() else float("nan")


def _nanmax(a: FloatArray) -> float:
    a = np.asarray(a, dtype=float)
    return float(np.nanmax(a)) if np.isfinite(a).any() else float("nan")


def evaluate_fitted(model: Any, dataset: MotionDataset, *, method: str = "",
                    protocol: str = "fitted") -> EvaluationResult:
    """Score a fitted model on ``dataset`` (see the module docstring for the metric).

    Parameters
    ----------
    model : fitted model with ``body_`` and ``predict_positions``
    dataset : MotionDataset
        Motions with every marker of ``model.body_``.
    method, protocol : str
        Labels stored in the result.

    Returns
    -------
    EvaluationResult

    Examples
    --------
    The endpoints are exact and the link lengths are those of the model, whatever the
    error elsewhere:

    >>> from motionreg.model import MotionModel
    >>> from motionreg.synth import make_box_lifts
    >>> lifts = make_box_lifts(4, 1, gap_fraction=0.0, outlier_fraction=0.0, progress=False)
    >>> from motionreg.evaluate import evaluate_fitted
    >>> model = MotionModel("box-lift-23", formula="stature_m").fit(lifts, progress=False)
    >>> result = evaluate_fitted(model, lifts)
    >>> result.endpoint_error_max_m, result.link_length_error_max_m < 1e-12
    (0.0, True)
    >>> bool(0.0 < result.median("all") < 0.2)                  # metres, time-averaged
    True
    """
    if not hasattr(model, "body_"):
        raise DatasetError("the model is not fitted (it has no body_); call fit first")
    return _score(model, dataset, method=method or type(model).__name__, protocol=protocol)


def fit_and_evaluate(make_model: Callable[[], Any], dataset: MotionDataset, *,
                     method: str = "", progress: bool = True) -> EvaluationResult:
    """Fit ``make_model()`` on ``dataset`` and score it on the same data (the paper's protocol).

    This flatters the model (it has seen every motion it predicts); see
    :func:`cross_validate` for the honest figure.

    Examples
    --------
    >>> from motionreg.model import MotionModel
    >>> from motionreg.synth import make_box_lifts
    >>> lifts = make_box_lifts(4, 1, gap_fraction=0.0, outlier_fraction=0.0, progress=False)
    >>> from motionreg.evaluate import fit_and_evaluate
    >>> result = fit_and_evaluate(lambda: MotionModel("box-lift-23", formula="stature_m"), lifts,
    ...                           method="stature only", progress=False)
    >>> result.protocol, result.n_motions, result.endpoint_error_max_m
    ('same-data', 16, 0.0)
    """
    model = make_model()
    model.fit(dataset, progress=progress)
    return _score(model, dataset, method=method or type(model).__name__, protocol="same-data")


# ------------------------------------------------------------------ cross-validation
def folds(dataset: MotionDataset, by: str = "subject") -> list[tuple[str, NDArray[np.int64]]]:
    """Held-out rows of each fold: one fold per value of column ``by``.

    Parameters
    ----------
    dataset : MotionDataset
    by : str, default "subject"
        A column of ``dataset.table()``: ``"subject"`` (leave-one-subject-out),
        ``"target"`` (leave-one-target-out; only where such a column exists,
        e.g. the synthetic box lifts -- UE-ADL has none) or any other column.

    Returns
    -------
    list of (value, indices)
        Value held out and the dataset rows of the fold, in order of first
        appearance.

    Examples
    --------
    >>> from motionreg.model import MotionModel
    >>> from motionreg.synth import make_box_lifts
    >>> lifts = make_box_lifts(4, 1, gap_fraction=0.0, outlier_fraction=0.0, progress=False)
    >>> from motionreg.evaluate import folds
    >>> [(subject, rows.tolist()) for subject, rows in folds(lifts, "subject")][:2]
    [('S01', [0, 1, 2, 3]), ('S02', [4, 5, 6, 7])]
    """
    table = dataset.table()
    if by not in table.columns:
        hint = (" (leave-one-target-out needs a 'target' trial column, e.g. the synthetic box "
                "lifts; UE-ADL reaches have none)" if by == "target" else "")
        raise DatasetError(f"cannot make folds by {by!r}: no such column{hint}; columns: "
                           f"{list(table.columns)}")
    vals = table[by].astype(str).to_numpy()
    out = [(str(v), np.flatnonzero(vals == v)) for v in pd.unique(vals)]
    if len(out) < 2:
        raise DatasetError(f"cannot cross-validate by {by!r}: it has a single value {out[0][0]!r}")
    return out


_CV_STATE: dict[str, Any] = {}


def _run_fold(k: int) -> tuple[str, Any]:
    """One fold, in a worker (state inherited through fork) or in-process."""
    make_model = _CV_STATE["make_model"]
    dataset: MotionDataset = _CV_STATE["dataset"]
    name, test = _CV_STATE["folds"][k]
    train = np.setdiff1d(np.arange(len(dataset)), test)
    try:
        model = make_model()
        model.fit(dataset.subset(train), progress=False)
        res = _score(model, dataset.subset(test))
    except MotionRegError as exc:
        return "error", (type(exc).__name__, f"fold {name!r}: {exc}")
    return "ok", res


def _merge(parts: Sequence[tuple[str, NDArray[np.int64], EvaluationResult]],
           dataset: MotionDataset, method: str, protocol: str) -> EvaluationResult:
    errs, mots = [], []
    pred_paths: list[FloatArray] = [np.empty((0, 3))] * len(dataset)
    obs_paths: list[FloatArray] = [np.empty((0, 3))] * len(dataset)
    n_warn = 0
    unreach: list[str] = []
    ref_kind = ""
    spreads = []
    for name, test, r in parts:
        e = r.errors.copy()
        e["motion"] = test[e["motion"].to_numpy(dtype=int)]
        e["fold"] = name
        errs.append(e)
        m = r.motions.copy()
        m["motion"] = test[m["motion"].to_numpy(dtype=int)]
        m["fold"] = name
        mots.append(m)
        for j, i in enumerate(test):
            pred_paths[i] = r.predicted_paths[j]
            obs_paths[i] = r.observed_paths[j]
        n_warn += int(r.extra.get("n_out_of_range_warnings", 0))
        unreach += list(r.extra.get("unreachable_trials", []))
        ref_kind = str(r.extra.get("link_length_reference", ""))
        spreads.append(r.extra.get("link_length_spread_max_m", float("nan")))
    err = pd.concat(errs, ignore_index=True).sort_values(["motion"], kind="stable")
    err = err.reset_index(drop=True)
    mot = pd.concat(mots, ignore_index=True).sort_values("motion").reset_index(drop=True)
    return EvaluationResult(
        errors=err, summary=summarise(err),
        endpoint_error_max_m=_nanmax(mot["endpoint_error_m"].to_numpy(dtype=float)),
        link_length_error_max_m=_nanmax(mot["link_length_error_m"].to_numpy(dtype=float)),
        motions=mot, method=method, protocol=protocol,
        extra={"link_length_reference": ref_kind, "n_folds": len(parts),
               "link_length_spread_max_m": _nanmax(np.asarray(spreads, dtype=float)),
               "endpoint_error_median_m": _nanmedian(mot["endpoint_error_m"].to_numpy(float)),
               "link_length_error_median_m": _nanmedian(
                   mot["link_length_error_m"].to_numpy(float)),
               "n_out_of_range_warnings": n_warn,
               "n_unreachable": len(unreach), "unreachable_trials": unreach,
               "metric": "time-averaged distance at the observed frames (n_frames = n_i), "
                         "median over motions"},
        predicted_paths=pred_paths, observed_paths=obs_paths, primary=parts[0][2].primary)


def cross_validate(
    make_model: Callable[[], Any],
    dataset: MotionDataset,
    *,
    by: str = "subject",
    n_jobs: int | None = None,
    progress: bool = True,
    method: str = "",
) -> EvaluationResult:
    """Leave-one-out cross-validation over the values of column ``by``.

    Each fold fits ``make_model()`` on every motion whose ``by`` value
    differs from the held-out one and predicts the held-out motions from
    their inputs (:func:`evaluate_fitted`); the errors of all folds are pooled.

    Parameters
    ----------
    make_model : callable returning an unfitted model
    dataset : MotionDataset
    by : str, default "subject"
        See :func:`folds`.
    n_jobs : int, optional
        Worker processes (default ``min(2, os.cpu_count())``); 1 runs in
        this process. Workers are forked and inherit ``make_model`` and the
        dataset; only fold numbers and results cross process boundaries.
    progress : bool, default True
        Progress bar over folds.
    method : str
        Label stored in the result.

    Returns
    -------
    EvaluationResult
        With a ``fold`` column in ``errors`` and ``motions``.

    Raises
    ------
    DatasetError
        No column ``by``, or a single value in it.
    MotionRegError
        A fold that cannot be fitted or predicted (e.g. an indicator model
        meeting an unseen subject), re-raised naming the fold.

    Examples
    --------
    Leave-one-subject-out: every motion is predicted by the model of the fold that
    left its subject out:

    >>> from motionreg.model import MotionModel
    >>> from motionreg.synth import make_box_lifts
    >>> lifts = make_box_lifts(4, 1, gap_fraction=0.0, outlier_fraction=0.0, progress=False)
    >>> from motionreg.evaluate import cross_validate
    >>> def make():
    ...     return MotionModel("box-lift-23", formula="stature_m")
    >>> held_out = cross_validate(make, lifts, by="subject", n_jobs=1, progress=False)
    >>> sorted(held_out.errors["fold"].unique())
    ['S01', 'S02', 'S03', 'S04']
    >>> bool((held_out.errors["fold"] == held_out.errors["subject"]).all())
    True
    >>> held_out.n_motions, held_out.endpoint_error_max_m
    (16, 0.0)
    """
    fl = folds(dataset, by)
    jobs = min(2, os.cpu_count() or 1) if n_jobs is None else int(n_jobs)
    jobs = max(1, min(jobs, len(fl)))
    _CV_STATE.update(make_model=make_model, dataset=dataset, folds=fl)
    results: list[tuple[str, Any]] = []
    try:
        if jobs == 1 or "fork" not in multiprocessing.get_all_start_methods():
            for k in track(range(len(fl)), f"Cross-validating by {by}", total=len(fl),
                           enabled=progress):
                results.append(_run_fold(k))
        else:
            ctx = multiprocessing.get_context("fork")
            with ProcessPoolExecutor(max_workers=jobs, mp_context=ctx) as ex:
                results = list(track(ex.map(_run_fold, range(len(fl))),
                                     f"Cross-validating by {by}", total=len(fl),
                                     enabled=progress))
    finally:
        _CV_STATE.clear()
    parts = []
    for (name, test), (status, payload) in zip(fl, results, strict=True):
        if status == "error":
            import motionreg.errors as errs

            cls = getattr(errs, payload[0], MotionRegError)
            try:
                exc = cls(payload[1])
            except TypeError:
                exc = MotionRegError(payload[1])
            raise exc
        parts.append((name, test, payload))
    label = method or type(make_model()).__name__
    return _merge(parts, dataset, label, f"leave-one-{by}-out")


# ------------------------------------------------------------------ report
def _fmt_cm(x: float) -> str:
    return "-" if not np.isfinite(x) else f"{100 * x:.2f}"


def _fmt_m(x: float) -> str:
    return "-" if not np.isfinite(x) else f"{x:.1e}"


def oracle_ratios(model: EvaluationResult, oracles: Sequence[EvaluationResult]
                  ) -> dict[str, float]:
    """Median error of ``model`` over the best oracle's, per marker and ``"all"``.

    The paper's comparison (fit and evaluated on the same data): a ratio of
    1.10 means the model's median error is 10 % above the floor. With several
    oracle fits (e.g. both hand-curve choices), each marker takes the
    smallest oracle median.

    Parameters
    ----------
    model : EvaluationResult
    oracles : sequence of EvaluationResult
        At least one, scored on the same motions.

    Returns
    -------
    dict
        Marker name (and ``"all"``) to the ratio, for markers every result has.

    Raises
    ------
    SpecError
        No oracle given.

    Examples
    --------
    A model 20 % above the oracle at the hand and 25 % above it at the neck:

    >>> import pandas as pd
    >>> from motionreg.evaluate import EvaluationResult, summarise
    >>> def scored(method, errors_m):
    ...     errors = pd.DataFrame({"motion": [0, 0, 1, 1], "marker": ["RGRIP", "C7T1"] * 2,
    ...                            "error_m": errors_m})
    ...     return EvaluationResult(errors, summarise(errors), 0.0, 0.0,
    ...                             pd.DataFrame({"motion": [0, 1]}), method=method)
    >>> from motionreg.evaluate import oracle_ratios
    >>> model = scored("model", [0.06, 0.10, 0.06, 0.10])
    >>> oracle = scored("oracle", [0.05, 0.08, 0.05, 0.08])
    >>> {marker: round(ratio, 3) for marker, ratio in oracle_ratios(model, [oracle]).items()}
    {'RGRIP': 1.2, 'C7T1': 1.25, 'all': 1.231}
    """
    if not oracles:
        raise SpecError("oracle_ratios needs at least one oracle result, got none")
    markers = [m for m in model.summary.index
               if m != "all" and all(m in o.summary.index for o in oracles)] + ["all"]
    return {str(m): model.median(str(m)) / min(o.median(str(m)) for o in oracles)
            for m in markers}


def results_table(results: Mapping[str, EvaluationResult]) -> str:
    """Markdown table: median error (cm) per marker, endpoint and link-length errors (m).

    Examples
    --------
    >>> import pandas as pd
    >>> from motionreg.evaluate import EvaluationResult, summarise
    >>> def scored(method, errors_m):
    ...     errors = pd.DataFrame({"motion": [0, 0, 1, 1], "marker": ["RGRIP", "C7T1"] * 2,
    ...                            "error_m": errors_m})
    ...     return EvaluationResult(errors, summarise(errors), 0.0, 0.0,
    ...                             pd.DataFrame({"motion": [0, 1]}), method=method)
    >>> from motionreg.evaluate import results_table
    >>> print(results_table({"model": scored("model", [0.06, 0.10, 0.06, 0.10]),
    ...                      "oracle": scored("oracle", [0.05, 0.08, 0.05, 0.08])}))
    | method | RGRIP | C7T1 | all | endpoint max (m) | link max (m) | n |
    |---|---|---|---|---|---|---|
    | model | 6.00 | 10.00 | 8.00 | 0.0e+00 | 0.0e+00 | 2 |
    | oracle | 5.00 | 8.00 | 6.50 | 0.0e+00 | 0.0e+00 | 2 |
    """
    markers: list[str] = []
    for r in results.values():
        for m in r.summary.index:
            if m not in markers and m != "all":
                markers.append(str(m))
    head = ["method", *markers, "all", "endpoint max (m)", "link max (m)", "n"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for name, r in results.items():
        cells = [name, *[_fmt_cm(r.median(m)) for m in markers], _fmt_cm(r.median("all")),
                 _fmt_m(r.endpoint_error_max_m), _fmt_m(r.link_length_error_max_m),
                 str(r.n_motions)]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def _figures(results: Mapping[str, EvaluationResult], folder: Path, stem: str) -> list[str]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = list(results)
    files: list[str] = []
    markers: list[str] = []
    for r in results.values():
        for m in r.summary.index:
            if m not in markers and m != "all":
                markers.append(str(m))
    # 1. error by marker
    fig, ax = plt.subplots(figsize=(max(6.0, 0.9 * len(markers) + 2), 4))
    w = 0.8 / max(1, len(names))
    x = np.arange(len(markers))
    for k, n in enumerate(names):
        vals = [100 * results[n].median(m) for m in markers]
        ax.bar(x + (k - (len(names) - 1) / 2) * w, vals, w, label=n)
    ax.set_xticks(x, markers, rotation=45 if len(markers) > 8 else 0, ha="right"
                  if len(markers) > 8 else "center")
    ax.set_ylabel("median time-averaged error (cm)")
    ax.set_title("Error by marker")
    ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0), frameon=False)
    f1 = f"{stem}_by_marker.png"
    fig.savefig(folder / f1, dpi=110, bbox_inches="tight")
    plt.close(fig)
    files.append(f1)
    # 2. predicted against observed paths (side view: forward y against up z)
    first = results[names[0]]
    n_show = min(4, first.n_motions)
    if n_show:
        rng = np.random.default_rng(0)
        pick = np.sort(rng.choice(first.n_motions, n_show, replace=False))
        fig, axes = plt.subplots(1, n_show, figsize=(3.2 * n_show, 3.2), squeeze=False)
        for ax, i in zip(axes[0], pick, strict=True):
            o = first.observed_paths[i]
            ax.plot(o[:, 1], o[:, 2], "k-", lw=2.5, label="observed")
            for n in names:
                p = results[n].predicted_paths[i] if i < len(results[n].predicted_paths) \
                    else np.empty((0, 3))
                if p.size and np.isfinite(p).any():
                    ax.plot(p[:, 1], p[:, 2], lw=1, label=n)
            ax.set_title(str(first.motions["trial"].iloc[i]), fontsize=8)
            ax.set_xlabel("y forward (m)")
            ax.set_ylabel("z up (m)")
            ax.set_aspect("equal", adjustable="datalim")
        handles, labels = axes[0][0].get_legend_handles_labels()
        fig.suptitle(f"{first.primary} path, predicted against observed (side view)")
        fig.tight_layout()
        fig.legend(handles, labels, fontsize=7, ncol=3, loc="upper center",
                   bbox_to_anchor=(0.5, 0.0), frameon=False)
        f2 = f"{stem}_paths.png"
        fig.savefig(folder / f2, dpi=110, bbox_inches="tight")
        plt.close(fig)
        files.append(f2)
    # 3. error against stature: per-subject median of the primary's error (log scale)
    if "stature_m" in first.motions.columns:
        fig, ax = plt.subplots(figsize=(6, 4))
        for k, n in enumerate(names):
            r = results[n]
            e = r.errors[r.errors["marker"] == r.primary][["motion", "error_m"]]
            e = e.merge(r.motions[["motion", "subject", "stature_m"]], on="motion")
            e = e[np.isfinite(e["error_m"].to_numpy(dtype=float))]
            if not len(e):
                continue
            g = e.groupby("subject").agg(stature_m=("stature_m", "first"),
                                         error_m=("error_m", "median"))
            jitter = (k - (len(names) - 1) / 2) * 0.002
            ax.plot(g["stature_m"] + jitter, 100 * g["error_m"], "o", ms=4, alpha=0.8, label=n)
        ax.set_yscale("log")
        ax.set_xlabel("stature (m)")
        ax.set_ylabel(f"{first.primary} error, median per subject (cm)")
        ax.set_title(f"{first.primary} error against stature")
        ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0), frameon=False)
        f3 = f"{stem}_stature.png"
        fig.savefig(folder / f3, dpi=110, bbox_inches="tight")
        plt.close(fig)
        files.append(f3)
    return files


def write_report(results: Mapping[str, EvaluationResult], path: str | os.PathLike[str], *,
                 title: str, command: str | None = None, notes: str = "") -> Path:
    """Write a markdown report with a results table and PNG figures beside it.

    Parameters
    ----------
    results : mapping of method name to EvaluationResult
        Scored under the same protocol on the same dataset, so that rows
        compare.
    path : path-like
        The markdown file; figures ``<stem>_by_marker.png``,
        ``<stem>_paths.png`` and ``<stem>_stature.png`` go in its folder.
    title : str
    command : str, optional
        The command that reproduces the report (printed in it).
    notes : str
        Extra markdown appended after the table.

    Returns
    -------
    Path of the markdown file.

    Examples
    --------
    The report and its three figures, in a temporary folder:

    >>> from motionreg.model import MotionModel
    >>> from motionreg.synth import make_box_lifts
    >>> lifts = make_box_lifts(4, 1, gap_fraction=0.0, outlier_fraction=0.0, progress=False)
    >>> import tempfile
    >>> from pathlib import Path
    >>> from motionreg.evaluate import fit_and_evaluate, write_report
    >>> result = fit_and_evaluate(lambda: MotionModel("box-lift-23", formula="stature_m"), lifts,
    ...                           progress=False)
    >>> folder = tempfile.TemporaryDirectory()
    >>> report = write_report({"stature only": result}, Path(folder.name) / "report.md",
    ...                       title="Synthetic lifts")
    >>> sorted(p.name for p in Path(folder.name).iterdir())
    ['report.md', 'report_by_marker.png', 'report_paths.png', 'report_stature.png']
    >>> report.read_text().splitlines()[0]
    '# Synthetic lifts'
    >>> folder.cleanup()
    """
    if not results:
        raise DatasetError("write_report needs at least one result")
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    files = _figures(results, p.parent, p.stem)
    first = next(iter(results.values()))
    lines = [f"# {title}", ""]
    if command:
        lines += ["Reproduce with:", "", "```", command, "```", ""]
    lines += [f"Protocol: {first.protocol}; {first.n_motions} motions. Median over motions of "
              "the time-averaged distance (cm) per marker; `all` is each motion's mean over "
              "its markers. Endpoint and link-length columns are maxima over motions (m).", "",
              results_table(results), ""]
    if notes:
        lines += [notes, ""]
    for f in files:
        lines += [f"![{f}]({f})", ""]
    with atomic_path(p) as tmp:
        Path(tmp).write_text("\n".join(lines))
    return p

"""Prediction inputs: a table of rows checked, completed and grouped for the decoders.

:func:`prepare` takes the user's table (one row per motion to predict) and
returns :class:`Rows`: the columns the model reads as arrays, numbers checked
finite and within the body's physical bounds (errors name the column and the
1-based row), the derived predictors ``start_*``, ``target_*`` (relative to
the anchor) and ``reach_distance``, the anchor, start and target as (n, 3)
arrays, and each row's group. Predictors outside the training range warn.

Examples
--------
>>> from motionreg.model.inputs import input_table
>>> input_table({"start": (0, 0.1, 0.9), "stature_m": 1.7}, {}).columns.tolist()
['start_x', 'start_y', 'start_z', 'stature_m']
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import pandas as pd
from numpy.typing import NDArray

from ..body import BodySpec, PredictorBounds
from ..errors import OutOfRangeWarning, PredictorError
from .encoding import XYZ
from .layout import Layout

__all__ = ["Rows", "check_names", "input_table", "prepare"]

FloatArray = NDArray[np.float64]


@dataclass
class Rows:
    """Checked prediction inputs of ``n`` rows.

    Attributes
    ----------
    n : int
    cols : dict of str to ndarray
        The input columns the model reads (numbers as float64).
    derived : dict of str to ndarray
        ``cols`` with the derived predictors.
    anchor, start, target : ndarray, shape (n, 3)
        The anchor's first position, the primary's start and target (m).
    groups : list of str
        The distinct group keys of the rows, sorted.
    gidx : ndarray of intp, shape (n,)
        Each row's index into ``groups``.

    Examples
    --------
    >>> import warnings; warnings.simplefilter("ignore")
    >>> from motionreg.model import MotionModel
    >>> from motionreg.synth import make_box_lifts
    >>> data = make_box_lifts(3, 3, seed=0, progress=False)
    >>> model = MotionModel("box-lift-23", formula="stature_m + target_z", shrinkage=0.0,
    ...                     hand_curves="polar").fit(data, progress=False)
    >>> table = model.inputs_from_dataset(data).iloc[:2]
    >>> rows = prepare(table, body=model.body_, layout=model.layout_,
    ...                bounds={b.column: b for b in model.body_.predictors}, ranges=model.ranges_)
    >>> rows.n, rows.anchor.shape, set(rows.groups) <= set(model.submodels_)
    (2, (2, 3), True)
    >>> [rows.groups[g] for g in rows.gidx] == table["phase"].tolist()
    True
    """

    n: int
    cols: dict[str, NDArray[Any]]
    derived: dict[str, NDArray[Any]]
    anchor: FloatArray
    start: FloatArray
    target: FloatArray
    groups: list[str]
    gidx: NDArray[np.intp]


def prepare(table: pd.DataFrame, *, body: BodySpec, layout: Layout,
            bounds: Mapping[str, PredictorBounds],
            ranges: Mapping[str, tuple[float, float]]) -> Rows:
    """Check and complete the prediction table (see the module docstring).

    Raises
    ------
    PredictorError
        A missing column, a value that is not a finite number or is
        physically impossible, a group without a model.

    Examples
    --------
    >>> import warnings; warnings.simplefilter("ignore")
    >>> from motionreg.model import MotionModel
    >>> from motionreg.synth import make_box_lifts
    >>> data = make_box_lifts(3, 3, seed=0, progress=False)
    >>> model = MotionModel("box-lift-23", formula="stature_m + target_z", shrinkage=0.0,
    ...                     hand_curves="polar").fit(data, progress=False)
    >>> table = model.inputs_from_dataset(data).iloc[:1].assign(stature_m=160.0)
    >>> prepare(table, body=model.body_, layout=model.layout_,
    ...         bounds={b.column: b for b in model.body_.predictors}, ranges=model.ranges_)
    Traceback (most recent call last):
    ...
    motionreg.errors.PredictorError: row 1: stature_m = 160 is physically impossible; ...
    """
    n = len(table)
    cols = _check_inputs(_table_columns(table, layout.input_columns), layout, bounds)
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
    _warn_out_of_range(ranges, derived)
    groups, gidx = _group_index(cols, n, body, layout)
    return Rows(n, cols, derived, anchor, start, target, groups, gidx)


def _check_inputs(cols: Mapping[str, NDArray[Any]], layout: Layout,
                 bounds: Mapping[str, PredictorBounds]) -> dict[str, NDArray[Any]]:
    """Numeric inputs as float arrays, finite and within the body's bounds.

    Raises PredictorError naming the column and the (1-based) row.
    """
    out = dict(cols)
    optional = layout.optional_inputs
    for c in layout.numeric_inputs:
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
            b = bounds.get(c)
            if not math.isfinite(x) and not (x != x and c in optional):
                raise PredictorError(f"column {c!r}, row 1: expected a finite number, "
                                     f"found {x}")
            if b is not None and math.isfinite(x) and b.violation(x) is not None:
                raise PredictorError(f"row 1: {b.violation(x)}")
            out[c] = a
            continue
        if a.shape[0] <= 16:  # a few rows: Python floats (numpy's calls cost more here)
            b = bounds.get(c)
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
        b = bounds.get(c)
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



def check_names(names: Sequence[str], layout: Layout) -> None:
    """Unknown input names are errors listing the known ones.

    Examples
    --------
    >>> import warnings; warnings.simplefilter("ignore")
    >>> from motionreg.model import MotionModel
    >>> from motionreg.synth import make_box_lifts
    >>> data = make_box_lifts(3, 3, seed=0, progress=False)
    >>> model = MotionModel("box-lift-23", formula="stature_m + target_z", shrinkage=0.0,
    ...                     hand_curves="polar").fit(data, progress=False)
    >>> check_names(["stature_m", "target"], model.layout_)  # known: passes
    >>> check_names(["statue_m"], model.layout_)
    Traceback (most recent call last):
    ...
    motionreg.errors.PredictorError: unknown prediction input(s) ['statue_m']; ...
    """
    known = layout.input_columns | {"start", "target", "anchor"}
    unknown = sorted(str(k) for k in names if k not in known)
    if unknown:
        raise PredictorError(f"unknown prediction input(s) {unknown}; this model reads "
                             f"{sorted(layout.input_columns)}")



def _warn_out_of_range(ranges: Mapping[str, tuple[float, float]],
                      cols: Mapping[str, NDArray[Any]]) -> None:
    """An OutOfRangeWarning for each predictor outside its training range (by 2%)."""
    for v, (lo, hi) in ranges.items():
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
                "extrapolates", OutOfRangeWarning, stacklevel=4)



def _group_index(cols: Mapping[str, NDArray[Any]], n: int, body: BodySpec, layout: Layout
                ) -> tuple[list[str], NDArray[np.intp]]:
    """The distinct group keys of the rows (sorted) and each row's index into them.

    Raises PredictorError for a group without a model, or a row lacking an
    attachment length its group needs.
    """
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
        if gk not in layout.plans:
            raise PredictorError(f"no model for group {gk!r} of {list(body.group_by)}; "
                                 f"fitted groups: {sorted(layout.plans)}")
        for st in layout.plans[str(gk)]:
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



def input_table(rows: Any, values: Mapping[str, Any]) -> pd.DataFrame:
    """The rows of :meth:`MotionModel.predict` as a table (``start=(x, y, z)`` spread).

    Examples
    --------
    >>> input_table([{"a": 1}, {"a": 2}], {})["a"].tolist()
    [1, 2]
    """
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



def _table_columns(table: pd.DataFrame, wanted: set[str]) -> dict[str, NDArray[Any]]:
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

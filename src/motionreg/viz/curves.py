"""Curve figures: hand-path curves of many motions, beta(t) and mean curves with bands.

- :func:`path_curves` / :func:`plot_path_curves`: the axial velocity, radial
  deviation or angle of one marker's path around its start-target axis
  (:mod:`motionreg.trajectory`) for many motions against normalised time,
  one colour per subject -- Faraway (2003), Figure 1.
- :func:`plot_beta`: a coefficient function beta_j(t) of a fitted
  :class:`~motionreg.model.MotionModel` with its pointwise confidence band
  (:meth:`motionreg.regression.FunctionalRegression.beta_band`).
- :func:`plot_mean_band`: predicted mean curves with pointwise confidence
  (and optionally prediction) bands for rows of inputs.

matplotlib is imported only inside the plotting functions; each returns the
:class:`matplotlib.figure.Figure` (and saves it when ``path`` is given).
"""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from typing import TYPE_CHECKING, Any

import numpy as np
import pandas as pd
from numpy.typing import NDArray

from .. import trajectory
from ..errors import DatasetError, PredictorError, SpecError, UnknownMarkerError
from ..motion import MotionDataset

if TYPE_CHECKING:
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

    from ..model import MotionModel
    from ..regression import FunctionalRegression

__all__ = [
    "PATH_PARAMS",
    "beta_curves",
    "mean_band_curves",
    "path_curves",
    "plot_beta",
    "plot_mean_band",
    "plot_path_curves",
]

FloatArray = NDArray[np.float64]

#: Path parameters of :func:`path_curves`: name -> (row of trajectory.encode or "phi", label).
PATH_PARAMS: dict[str, tuple[str, str]] = {
    "axial": ("v", "axial velocity dp/dt (1 / normalised time)"),
    "radial": ("r", "radial deviation from the axis (cm)"),
    "angle": ("phi", "angle around the axis (degrees)"),
}
_ALIASES = {"v": "axial", "r": "radial", "phi": "angle", "velocity": "axial"}


def _param(name: str) -> str:
    key = _ALIASES.get(name, name)
    if key not in PATH_PARAMS:
        raise SpecError(
            f"unknown path parameter {name!r}; expected one of {sorted(PATH_PARAMS)} "
            f"(or {sorted(_ALIASES)})"
        )
    return key


def _select(dataset: MotionDataset, select: Mapping[str, Any] | None) -> MotionDataset:
    if not select:
        return dataset
    table = dataset.table()
    mask = np.ones(len(dataset), dtype=bool)
    for col, val in select.items():
        if col not in table.columns:
            raise DatasetError(f"cannot select on {col!r}: no such column; columns: "
                               f"{list(table.columns)}")
        mask &= table[col].astype(str).to_numpy() == str(val)
    if not mask.any():
        raise DatasetError(f"no motion has {dict(select)}")
    return dataset.subset(np.flatnonzero(mask).tolist())


def path_curves(
    dataset: MotionDataset,
    marker: str,
    param: str = "radial",
    *,
    up: Sequence[float] = (0.0, 0.0, 1.0),
    forward: Sequence[float] = (0.0, 1.0, 0.0),
    select: Mapping[str, Any] | None = None,
) -> tuple[list[FloatArray], list[FloatArray], pd.DataFrame]:
    """One path parameter of ``marker`` for every motion, on normalised time.

    Parameters
    ----------
    dataset : MotionDataset
    marker : str
        The marker whose path is analysed (e.g. the hand, ``"RGRIP"``).
    param : {"axial", "radial", "angle"}
        Axial velocity ``v(t)``, radial deviation ``r(t)`` (m) or the angle
        ``phi(t) = atan2(sin, cos)`` (radians) around the start-target axis.
    up, forward : sequence of 3 floats
        World vertical and body forward direction (Z up by default).
    select : mapping, optional
        Keep only motions whose table column equals the value (compared as
        strings), e.g. ``{"target": 5, "phase": "to_shelf"}``.

    Returns
    -------
    t : list of ndarray, shape (n_frames_i,)
        Normalised times in [0, 1].
    values : list of ndarray, shape (n_frames_i,)
    table : DataFrame
        The rows (trial and subject columns) of the motions kept. Motions
        with a gap (NaN) in ``marker`` are left out.

    Examples
    --------
    The radial deviation of the right hand's path in the four synthetic lifts to the
    shelf: zero at both ends (the start-target axis passes through them):

    >>> from motionreg.synth import make_box_lifts
    >>> lifts = make_box_lifts(4, 1, gap_fraction=0.0, outlier_fraction=0.0, progress=False)
    >>> from motionreg.viz.curves import path_curves
    >>> t, r, table = path_curves(lifts, "RGRIP", "radial", select={"phase": "to_shelf"})
    >>> len(r), table["subject"].tolist()
    (4, ['S01', 'S02', 'S03', 'S04'])
    >>> all(abs(c[0]) < 1e-12 and abs(c[-1]) < 1e-12 and c.max() > 0.05 for c in r)
    True
    """
    key = _param(param)
    ds = _select(dataset, select)
    ts: list[FloatArray] = []
    vals: list[FloatArray] = []
    keep: list[int] = []
    for i, m in enumerate(ds.motions):
        if marker not in m:
            raise UnknownMarkerError(f"motion {m.name or i} has no marker {marker!r}; "
                                     f"markers: {list(m.markers)}")
        path = m.marker(marker)
        if m.n_frames < 3 or not np.all(np.isfinite(path)):
            continue
        tt = (m.times - m.times[0]) / max(float(m.times[-1] - m.times[0]), 1e-12)
        c = trajectory.encode(path, t=tt, up=up, forward=forward)
        row = PATH_PARAMS[key][0]
        if row == "phi":
            v = np.arctan2(c[3], c[2])
        else:
            v = c[{"v": 0, "r": 1}[row]]
        ts.append(np.asarray(tt, dtype=np.float64))
        vals.append(np.asarray(v, dtype=np.float64))
        keep.append(i)
    if not keep:
        raise DatasetError(f"no motion with a complete path of {marker!r} to plot")
    return ts, vals, ds.table().iloc[keep].reset_index(drop=True)


def _figure(ax: Axes | None, figsize: tuple[float, float]) -> tuple[Figure, Axes]:
    if ax is not None:
        fig = ax.figure
        return fig, ax  # type: ignore[return-value]
    from matplotlib.figure import Figure as _Figure

    fig = _Figure(figsize=figsize, layout="constrained")
    return fig, fig.add_subplot()


def _save(fig: Figure, path: str | os.PathLike[str] | None, dpi: int = 120) -> None:
    if path is None:
        return
    from ..io import atomic_path

    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=dpi, format=os.fspath(path).rsplit(".", 1)[-1].lower() or "png")


def plot_path_curves(
    dataset: MotionDataset,
    marker: str,
    param: str = "radial",
    *,
    select: Mapping[str, Any] | None = None,
    color_by: str = "subject",
    up: Sequence[float] = (0.0, 0.0, 1.0),
    forward: Sequence[float] = (0.0, 1.0, 0.0),
    title: str | None = None,
    ax: Axes | None = None,
    path: str | os.PathLike[str] | None = None,
) -> Figure:
    """Plot a path parameter of many motions against normalised time (paper Figure 1).

    Parameters
    ----------
    dataset, marker, param, select, up, forward
        As for :func:`path_curves`. Radial deviation is drawn in cm, the
        angle in degrees.
    color_by : str, default "subject"
        Table column giving each motion's colour (one legend entry per value
        when there are at most 20).
    title : str, optional
    ax : matplotlib Axes, optional
        Draw into these axes instead of a new figure.
    path : path-like, optional
        Save the figure there (format from the extension), atomically.

    Returns
    -------
    matplotlib.figure.Figure

    Examples
    --------
    >>> from motionreg.synth import make_box_lifts
    >>> lifts = make_box_lifts(4, 1, gap_fraction=0.0, outlier_fraction=0.0, progress=False)
    >>> import matplotlib.pyplot as plt
    >>> from motionreg.viz.curves import plot_path_curves
    >>> fig = plot_path_curves(lifts, "RGRIP", "radial", select={"phase": "to_shelf"})
    >>> ax = fig.axes[0]
    >>> len(ax.lines), ax.get_ylabel()                        # one line per motion
    (4, 'RGRIP radial deviation from the axis (cm)')
    >>> plt.close(fig)
    """
    key = _param(param)
    ts, vals, table = path_curves(dataset, marker, key, up=up, forward=forward, select=select)
    if color_by not in table.columns:
        raise DatasetError(f"cannot colour by {color_by!r}: no such column; columns: "
                           f"{list(table.columns)}")
    fig, axes = _figure(ax, (7.0, 4.5))
    groups = list(pd.unique(table[color_by].astype(str)))
    import matplotlib as mpl

    cmap = mpl.colormaps["tab20" if len(groups) > 10 else "tab10"]
    scale = {"axial": 1.0, "radial": 100.0, "angle": 180.0 / np.pi}[key]
    seen: set[str] = set()
    for t, v, g in zip(ts, vals, table[color_by].astype(str), strict=True):
        k = groups.index(g)
        label = g if (g not in seen and len(groups) <= 20) else None
        seen.add(g)
        axes.plot(t, v * scale, color=cmap(k % cmap.N), lw=1.0, alpha=0.8, label=label)
    axes.set_xlabel("normalised time t")
    axes.set_ylabel(f"{marker} {PATH_PARAMS[key][1]}")
    where = "" if not select else " (" + ", ".join(f"{k}={v}" for k, v in select.items()) + ")"
    axes.set_title(title or f"{marker} {PATH_PARAMS[key][1].split(' (')[0]}, {len(ts)} "
                   f"motions{where}", fontsize="medium")
    axes.set_xlim(0.0, 1.0)
    if len(groups) <= 20:
        axes.legend(fontsize="small", ncols=2 if len(groups) > 8 else 1, title=color_by)
    axes.grid(alpha=0.3)
    _save(fig, path)
    return fig


# ------------------------------------------------------------------ model curves
def _group_key(model: MotionModel, group: str | Sequence[str] | None) -> str:
    model._check_fitted()
    keys = sorted(model.submodels_)
    if group is None:
        return keys[0]
    gk = group if isinstance(group, str) else "|".join(str(g) for g in group)
    if gk not in model.submodels_:
        raise PredictorError(f"no model for group {gk!r} of {list(model.body_.group_by)}; "
                             f"fitted groups: {keys}")
    return gk


def _regression(model: MotionModel, gk: str, region: int = 0) -> FunctionalRegression:
    subs = model.submodels_[gk]
    if not 0 <= region < len(subs):
        raise SpecError(f"group {gk!r} has {len(subs)} local model(s); region {region} "
                        "does not exist")
    return subs[region].reg


def _curve_index(model: MotionModel, gk: str, curve: str | None) -> tuple[int, str]:
    names = model.submodels_[gk][0].curve_names
    if curve is None:
        # the primary's radial deviation: r ("polar" hand curves) or its first component x1
        m = model.body_.primary
        curve = f"{m}.r" if f"{m}.r" in names else f"{m}.x1"
    if curve not in names:
        raise SpecError(f"group {gk!r} has no curve {curve!r}; curves: {names}")
    return names.index(curve), curve


def beta_curves(
    model: MotionModel,
    param: str,
    *,
    curve: str | None = None,
    group: str | Sequence[str] | None = None,
    region: int = 0,
    alpha: float = 0.05,
    n_t: int = 101,
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    """One coefficient function beta_j(t) of a fitted model with its confidence band.

    Parameters
    ----------
    model : MotionModel
        Fitted.
    param : str
        A design column name (e.g. ``"stature_m"``, ``"Intercept"``,
        ``"sex[T.M]"``) of the group's regression.
    curve : str, optional
        A response curve of the group (e.g. ``"RGRIP.r"``, ``"main:C7T1.q"``);
        default the primary end effector's radial deviation.
    group : str or sequence of str, optional
        The group key (values of ``body.group_by`` joined by ``"|"``);
        default the first fitted group.
    region : int, default 0
        Local model (partition region or kernel centre) of the group.
    alpha : float, default 0.05
        1 - confidence level of the pointwise band (Student t).
    n_t : int, default 101
        Points of normalised time.

    Returns
    -------
    t, beta, lower, upper : ndarray, shape (n_t,)
        Units: the curve's unit per unit of the predictor.

    Examples
    --------
    The coefficient of stature in the hand's radial deviation, with its 95 % band; like
    the curve itself it is 0 at both ends:

    >>> from motionreg.model import MotionModel
    >>> from motionreg.synth import make_box_lifts
    >>> lifts = make_box_lifts(4, 1, gap_fraction=0.0, outlier_fraction=0.0, progress=False)
    >>> model = MotionModel("box-lift-23", formula="stature_m").fit(lifts, progress=False)
    >>> from motionreg.viz.curves import beta_curves
    >>> t, beta, lower, upper = beta_curves(model, "stature_m", group="to_shelf")
    >>> t.shape, bool((lower <= beta).all() and (beta <= upper).all())
    ((101,), True)
    >>> float(beta[0]), float(beta[-1])
    (0.0, 0.0)
    """
    gk = _group_key(model, group)
    reg = _regression(model, gk, region)
    cols = list(reg.design_.column_names)
    if param not in cols:
        raise PredictorError(f"the regression of group {gk!r} has no term {param!r}; "
                             f"terms: {cols}")
    j = cols.index(param)
    k, _ = _curve_index(model, gk, curve)
    t = np.linspace(0.0, 1.0, int(n_t))
    b = reg.beta(t)[j, k]
    lo, hi = reg.beta_band(t, alpha=alpha)
    return t, np.asarray(b), np.asarray(lo[j, k]), np.asarray(hi[j, k])


def plot_beta(
    model: MotionModel,
    params: str | Sequence[str],
    *,
    curve: str | None = None,
    group: str | Sequence[str] | None = None,
    region: int = 0,
    alpha: float = 0.05,
    ax: Axes | None = None,
    path: str | os.PathLike[str] | None = None,
) -> Figure:
    """Plot beta_j(t) with its pointwise (1 - alpha) confidence band, one panel per term.

    Parameters as for :func:`beta_curves`; ``params`` may name several
    terms (one panel each; ``ax`` only with a single term).

    Returns
    -------
    matplotlib.figure.Figure

    Examples
    --------
    >>> from motionreg.model import MotionModel
    >>> from motionreg.synth import make_box_lifts
    >>> lifts = make_box_lifts(4, 1, gap_fraction=0.0, outlier_fraction=0.0, progress=False)
    >>> model = MotionModel("box-lift-23", formula="stature_m").fit(lifts, progress=False)
    >>> import matplotlib.pyplot as plt
    >>> from motionreg.viz.curves import plot_beta
    >>> fig = plot_beta(model, ["Intercept", "stature_m"], group="to_shelf")
    >>> [ax.get_title() for ax in fig.axes]
    ['RGRIP.r, group to_shelf: coefficient of Intercept', 'RGRIP.r, group to_shelf:
    coefficient of stature_m']
    >>> plt.close(fig)
    """
    names = [params] if isinstance(params, str) else list(params)
    if not names:
        raise SpecError("params is empty: name at least one term of the design")
    gk = _group_key(model, group)
    _, cname = _curve_index(model, gk, curve)
    data = [beta_curves(model, p, curve=cname, group=gk, region=region, alpha=alpha)
            for p in names]
    if ax is not None and len(names) > 1:
        raise SpecError("ax can only be given for a single term")
    if ax is not None:
        fig, axes_list = ax.figure, [ax]
    else:
        from matplotlib.figure import Figure as _Figure

        fig = _Figure(figsize=(6.5, 3.2 * len(names)), layout="constrained")
        axes_list = list(np.atleast_1d(fig.subplots(len(names), 1, squeeze=False)[:, 0]))
    for a, p, (t, b, lo, hi) in zip(axes_list, names, data, strict=True):
        a.fill_between(t, lo, hi, color="#1f77b4", alpha=0.25,
                       label=f"{100 * (1 - alpha):.0f}% pointwise band")
        a.plot(t, b, color="#1f77b4", lw=1.8, label=f"beta(t) of {p}")
        a.axhline(0.0, color="k", lw=0.7)
        a.set_xlim(0.0, 1.0)
        a.set_xlabel("normalised time t")
        a.set_ylabel(f"effect on {cname}")
        a.set_title(f"{cname}, group {gk}: coefficient of {p}")
        a.legend(fontsize="small")
        a.grid(alpha=0.3)
    _save(fig, path)  # type: ignore[arg-type]
    return fig  # type: ignore[return-value]


def _design_table(model: MotionModel, rows: pd.DataFrame) -> pd.DataFrame:
    """Rows of prediction inputs with the derived predictors the regressions use."""
    tab = rows.reset_index(drop=True).copy()
    need = [f"{p}_{a}" for p in ("anchor", "start", "target") for a in "xyz"]
    missing = [c for c in need if c not in tab.columns]
    if missing:
        raise PredictorError(f"rows lack column(s) {missing}: give the anchor, start and "
                             "target positions (metres)")
    start = tab[[f"start_{a}" for a in "xyz"]].to_numpy(dtype=float)
    target = tab[[f"target_{a}" for a in "xyz"]].to_numpy(dtype=float)
    anchor = tab[[f"anchor_{a}" for a in "xyz"]].to_numpy(dtype=float)
    for j, a in enumerate("xyz"):
        tab[f"start_{a}"] = start[:, j] - anchor[:, j]
        tab[f"target_{a}"] = target[:, j] - anchor[:, j]
    tab["reach_distance"] = np.linalg.norm(target - start, axis=1)
    return tab


def mean_band_curves(
    model: MotionModel,
    rows: pd.DataFrame,
    *,
    curve: str | None = None,
    region: int = 0,
    alpha: float = 0.05,
    prediction: bool = False,
    n_t: int = 101,
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    """Predicted mean curves of rows of inputs with pointwise bands.

    Parameters
    ----------
    model : MotionModel
        Fitted.
    rows : DataFrame
        Prediction inputs as for :meth:`MotionModel.predict` (all rows of one
        group: the group columns must be equal).
    curve : str, optional
        Response curve; default the primary end effector's radial deviation.
    prediction : bool, default False
        Band for a new curve (mean plus residual variance) instead of the
        confidence band of the mean.

    Returns
    -------
    t : ndarray, shape (n_t,)
    mean, lower, upper : ndarray, shape (n_rows, n_t)

    Examples
    --------
    The band for a new motion is wider than the band of the mean:

    >>> from motionreg.model import MotionModel
    >>> from motionreg.synth import make_box_lifts
    >>> lifts = make_box_lifts(4, 1, gap_fraction=0.0, outlier_fraction=0.0, progress=False)
    >>> model = MotionModel("box-lift-23", formula="stature_m").fit(lifts, progress=False)
    >>> import numpy as np
    >>> from motionreg.viz.curves import mean_band_curves
    >>> inputs = model.inputs_from_dataset(lifts)
    >>> rows = inputs[inputs["phase"] == "to_shelf"].iloc[:2]
    >>> t, mean, lower, upper = mean_band_curves(model, rows)
    >>> mean.shape, bool((lower <= mean).all() and (mean <= upper).all())
    ((2, 101), True)
    >>> _, _, lower_new, upper_new = mean_band_curves(model, rows, prediction=True)
    >>> bool(np.all(upper_new - lower_new >= upper - lower))
    True
    """
    group_by = list(model.body_.group_by)
    missing = [c for c in group_by if c not in rows.columns]
    if missing:
        raise PredictorError(f"rows lack the group column(s) {missing}")
    keys = {"|".join(str(r[c]) for c in group_by) for _, r in rows.iterrows()}
    if len(keys) != 1:
        raise PredictorError(f"rows span several groups {sorted(keys)}; give one group")
    gk = _group_key(model, keys.pop())
    reg = _regression(model, gk, region)
    k, _ = _curve_index(model, gk, curve)
    tab = _design_table(model, rows)
    t = np.linspace(0.0, 1.0, int(n_t))
    mean = reg.predict(tab, t)[:, k]
    band = reg.prediction_band if prediction else reg.mean_band
    lo, hi = band(tab, t, alpha=alpha)
    return t, np.asarray(mean), np.asarray(lo[:, k]), np.asarray(hi[:, k])


def plot_mean_band(
    model: MotionModel,
    rows: pd.DataFrame,
    *,
    curve: str | None = None,
    labels: Sequence[str] | None = None,
    region: int = 0,
    alpha: float = 0.05,
    prediction: bool = False,
    ax: Axes | None = None,
    path: str | os.PathLike[str] | None = None,
) -> Figure:
    """Plot predicted mean curves with their pointwise bands, one colour per row.

    Parameters as for :func:`mean_band_curves`; ``labels`` one per row.

    Returns
    -------
    matplotlib.figure.Figure

    Examples
    --------
    >>> from motionreg.model import MotionModel
    >>> from motionreg.synth import make_box_lifts
    >>> lifts = make_box_lifts(4, 1, gap_fraction=0.0, outlier_fraction=0.0, progress=False)
    >>> model = MotionModel("box-lift-23", formula="stature_m").fit(lifts, progress=False)
    >>> import matplotlib.pyplot as plt
    >>> from motionreg.viz.curves import plot_mean_band
    >>> inputs = model.inputs_from_dataset(lifts)
    >>> rows = inputs[inputs["phase"] == "to_shelf"].iloc[:2]
    >>> fig = plot_mean_band(model, rows, labels=["S01", "S02"])
    >>> fig.axes[0].get_legend_handles_labels()[1]
    ['S01', 'S02']
    >>> plt.close(fig)
    """
    t, mean, lo, hi = mean_band_curves(model, rows, curve=curve, region=region, alpha=alpha,
                                       prediction=prediction)
    names = list(labels) if labels is not None else [f"row {i}" for i in range(len(mean))]
    if len(names) != len(mean):
        raise SpecError(f"labels has {len(names)} entries for {len(mean)} rows")
    _, cname = _curve_index(model, _group_key(model, "|".join(
        str(rows.iloc[0][c]) for c in model.body_.group_by)), curve)
    fig, a = _figure(ax, (6.5, 4.0))
    from .viewer import PALETTE

    kind = "prediction" if prediction else "confidence"
    for i, name in enumerate(names):
        c = PALETTE[i % len(PALETTE)]
        a.fill_between(t, lo[i], hi[i], color=c, alpha=0.2)
        a.plot(t, mean[i], color=c, lw=1.8, label=name)
    a.set_xlim(0.0, 1.0)
    a.set_xlabel("normalised time t")
    a.set_ylabel(cname)
    a.set_title(f"predicted mean of {cname} with {100 * (1 - alpha):.0f}% {kind} bands")
    a.legend(fontsize="small")
    a.grid(alpha=0.3)
    _save(fig, path)
    return fig

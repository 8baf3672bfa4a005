"""Known segment lengths at prediction, and a calibration from anthropometric measurements.

:meth:`MotionModel.predict_positions <motionreg.model.MotionModel.predict_positions>`
takes ``lengths=``: a mapping from link key (``"EJC-WJC"``, see
:func:`motionreg.model.encoding.link_key`) to metres (a scalar or one value
per row, NaN meaning unknown), which replaces the stature regression's
nominal length of those links. :func:`known_lengths` checks such a mapping.

What the model needs are **distances between its joint centres** (the
markers of the body), e.g. measured on the person's static trial. Tape
measurements of anthropometric segments (acromion to radiale, radiale to
stylion, ...) are not those distances: the landmarks differ from the joint
centres by a person-dependent offset. :class:`LengthCalibration` maps them by
a linear calibration per link, ``length = a + b * measurement``, fitted by
least squares on people for whom both are known (e.g. static trials and the
participants table); its residual spread is reported, and it is what the
mapped lengths are worth. Nothing else is assumed.

Examples
--------
>>> import numpy as np
>>> known_lengths({"EJC-WJC": 0.27, "SJC-EJC": [0.30, np.nan]}, ["EJC-SJC", "EJC-WJC"], 2)
array([[0.3 , 0.27],
       [ nan, 0.27]])
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import pandas as pd
from numpy.typing import NDArray

from ..errors import PredictorError

__all__ = ["MAX_LENGTH_M", "LengthCalibration", "known_lengths"]

FloatArray = NDArray[np.float64]

#: Longest physically sensible segment (m); a known length above it is an error (a unit).
MAX_LENGTH_M = 3.0


def _resolve_key(key: str, link_keys: Sequence[str]) -> str | None:
    if key in link_keys:
        return key
    parts = key.split("-")
    if len(parts) == 2:
        alt = "-".join(sorted(parts))
        if alt in link_keys:
            return alt
    return None


def known_lengths(lengths: Mapping[str, Any], link_keys: Sequence[str], n: int) -> FloatArray:
    """Known segment lengths as an array (n, n_links), NaN where unknown.

    Parameters
    ----------
    lengths : mapping of str to float or array
        Link key (either marker order: ``"WJC-EJC"`` is ``"EJC-WJC"``) to
        metres, a scalar or an array of shape (n,); NaN: unknown.
    link_keys : sequence of str
        The model's links (``MotionModel.link_keys_``), the columns.
    n : int
        Rows of the prediction.

    Raises
    ------
    PredictorError
        A link the model does not have (the valid ones listed), a value of
        the wrong shape, or a length that is not a number in (0, 3] m.

    Examples
    --------
    >>> known_lengths({"WJC-EJC": 0.27}, ["EJC-WJC"], 1)
    array([[0.27]])
    >>> known_lengths({"EJC-WJC": 27.0}, ["EJC-WJC"], 1)
    Traceback (most recent call last):
    ...
    motionreg.errors.PredictorError: known length of link 'EJC-WJC' must be in (0, 3.0] m ...
    """
    if not isinstance(lengths, Mapping):
        raise PredictorError(f"lengths must be a mapping of link key to metres, got "
                             f"{type(lengths).__name__}")
    out = np.full((n, len(link_keys)), np.nan)
    unknown = [k for k in lengths if _resolve_key(str(k), link_keys) is None]
    if unknown:
        raise PredictorError(f"lengths names unknown link(s) {unknown}; the model's links "
                             f"are {list(link_keys)}")
    for k, v in lengths.items():
        key = _resolve_key(str(k), link_keys)
        assert key is not None
        try:
            a = np.asarray(v, dtype=np.float64)
        except (TypeError, ValueError):
            raise PredictorError(f"known length of link {key!r} must be a number or an array "
                                 f"of numbers (m), got {v!r}") from None
        if a.ndim == 0:
            a = np.full(n, float(a))
        if a.shape != (n,):
            raise PredictorError(f"known length of link {key!r}: expected a scalar or shape "
                                 f"({n},) (one per row), got shape {a.shape}")
        fin = ~np.isnan(a)
        bad = fin & ~((a > 0) & (a <= MAX_LENGTH_M))
        if bad.any():
            i = int(np.flatnonzero(bad)[0])
            raise PredictorError(f"known length of link {key!r} must be in (0, {MAX_LENGTH_M}] "
                                 f"m (NaN: unknown), got {a[i]!r} in row {i + 1}")
        out[:, list(link_keys).index(key)] = a
    return out


@dataclass
class LengthCalibration:
    """Joint-centre distances from anthropometric measurements, one linear map per link.

    ``length[link] = a + b * measurement[column]``, fitted by least squares on
    people for whom both are known. Use it only for the measurements it was
    fitted on (same landmarks, same protocol); ``residual_sd_`` (m) is how far
    a mapped length is from the joint-centre distance on the fitting people.

    Parameters
    ----------
    columns : mapping of str to str
        Link key (e.g. ``"EJC-WJC"``) to the measurement column that
        calibrates it (e.g. ``"forearm_length_m"``).

    Attributes
    ----------
    coef_ : dict of str to (float, float)
        ``(a, b)`` of every link.
    residual_sd_ : dict of str to float
        Residual standard deviation of every link's fit (m).
    n_ : int
        People the calibration was fitted on.

    Examples
    --------
    >>> import numpy as np, pandas as pd
    >>> rng = np.random.default_rng(0)
    >>> tape = pd.DataFrame({"forearm_m": rng.uniform(0.22, 0.30, 20)})
    >>> jc = pd.DataFrame({"EJC-WJC": 0.01 + 0.95 * tape["forearm_m"]
    ...                    + rng.normal(0, 0.002, 20)})
    >>> cal = LengthCalibration({"EJC-WJC": "forearm_m"}).fit(tape, jc)
    >>> a, b = cal.coef_["EJC-WJC"]
    >>> round(b, 1), cal.residual_sd_["EJC-WJC"] < 0.003
    (0.9, True)
    >>> cal.transform(pd.DataFrame({"forearm_m": [0.25]}))["EJC-WJC"].round(2).tolist()
    [0.25]
    """

    columns: Mapping[str, str]
    coef_: dict[str, tuple[float, float]] = field(default_factory=dict)
    residual_sd_: dict[str, float] = field(default_factory=dict)
    n_: int = 0

    def fit(self, measurements: pd.DataFrame, lengths: pd.DataFrame) -> LengthCalibration:
        """Fit every link's line on people with both (rows aligned); returns ``self``.

        Parameters
        ----------
        measurements : DataFrame
            One row per person, the measurement columns (m).
        lengths : DataFrame
            The same people in the same order, one column per link key: the
            joint-centre distances (m), e.g. from static trials.

        Raises
        ------
        PredictorError
            A missing column, different row counts, or fewer than 3 people
            with both values for a link.
        """
        if len(measurements) != len(lengths):
            raise PredictorError(f"measurements have {len(measurements)} rows and lengths "
                                 f"{len(lengths)}; expected the same people in the same order")
        for key, col in self.columns.items():
            if col not in measurements.columns:
                raise PredictorError(f"calibration of {key!r}: no measurement column {col!r}; "
                                     f"columns: {list(measurements.columns)}")
            if key not in lengths.columns:
                raise PredictorError(f"calibration of {key!r}: the lengths table has no "
                                     f"column {key!r}; columns: {list(lengths.columns)}")
            x = measurements[col].to_numpy(dtype=float)
            y = lengths[key].to_numpy(dtype=float)
            ok = np.isfinite(x) & np.isfinite(y)
            if ok.sum() < 3:
                raise PredictorError(f"calibration of {key!r}: {int(ok.sum())} people with "
                                     "both a measurement and a length; need at least 3")
            xd = np.column_stack([np.ones(int(ok.sum())), x[ok]])
            coef, *_ = np.linalg.lstsq(xd, y[ok], rcond=None)
            res = y[ok] - xd @ coef
            self.coef_[key] = (float(coef[0]), float(coef[1]))
            self.residual_sd_[key] = float(np.sqrt((res**2).sum() / max(1, ok.sum() - 2)))
            self.n_ = max(self.n_, int(ok.sum()))
        return self

    def transform(self, measurements: pd.DataFrame) -> dict[str, FloatArray]:
        """The calibrated lengths (m) of every row, by link key: ``predict(lengths=...)``'s input.

        A missing measurement (NaN) gives NaN (unknown: the stature regression's).
        """
        if not self.coef_:
            raise PredictorError("this LengthCalibration is not fitted; call fit first")
        out = {}
        for key, (a, b) in self.coef_.items():
            col = self.columns[key]
            if col not in measurements.columns:
                raise PredictorError(f"no measurement column {col!r} (for {key!r}); columns: "
                                     f"{list(measurements.columns)}")
            out[key] = a + b * measurements[col].to_numpy(dtype=float)
        return out

"""OpenSim motion files (``.mot``) of joint angles: writing.

The layout OpenSim's ``Storage`` and ``STOFileAdapter`` read (version 1)::

    lift_angles
    version=1
    nRows=50
    nColumns=17
    inDegrees=yes
    endheader
    time	trunk_flexion	...
    0.000000000	12.5	...

Tab-separated, one row per frame, ``time`` in seconds, the angles in
degrees (``inDegrees=yes``). The column names are motionreg's angle names
(:mod:`motionreg.analysis.angles`), not the coordinates of an OpenSim model:
to drive a model, map them onto its coordinates (OpenSim reads the file
either way).
"""

from __future__ import annotations

import io as _io
import math
import os
from collections.abc import Sequence

import numpy as np
import pandas as pd
from numpy.typing import ArrayLike

from ..errors import FileFormatError, ShapeError
from . import atomic_path

__all__ = ["angles_wide", "write_mot"]


def angles_wide(table: pd.DataFrame, motion: int = 0) -> tuple[list[str], np.ndarray,
                                                               np.ndarray]:
    """One motion of a tidy :func:`~motionreg.analysis.angles.angles` table, wide.

    Returns
    -------
    names : list of str
    times : ndarray, shape (n_frames,)
    values : ndarray, shape (n_frames, n_angles)

    Examples
    --------
    >>> t = pd.DataFrame({"motion": 0, "frame": [0, 0, 1, 1], "time_s": [0, 0, .1, .1],
    ...                   "angle": ["a", "b", "a", "b"], "value": [1., 2., 3., 4.]})
    >>> names, times, vals = angles_wide(t)
    >>> names, times.tolist(), vals.tolist()
    (['a', 'b'], [0.0, 0.1], [[1.0, 2.0], [3.0, 4.0]])
    """
    sub = table[table["motion"] == motion]
    if sub.empty:
        raise ShapeError(f"the table has no motion {motion}")
    wide = sub.pivot(index="frame", columns="angle", values="value")
    names = list(dict.fromkeys(sub["angle"]))
    times = sub.groupby("frame")["time_s"].first().to_numpy(dtype=np.float64)
    return names, times, wide[names].to_numpy(dtype=np.float64)


def write_mot(path: str | os.PathLike[str], times: ArrayLike, names: Sequence[str],
              values: ArrayLike, *, precision: int = 10, in_degrees: bool = True) -> None:
    """Write joint angles as an OpenSim ``.mot`` file (atomically).

    Parameters
    ----------
    path : path-like
    times : array_like, shape (n_frames,)
        Seconds, strictly increasing.
    names : sequence of str, length n_columns
        Column labels (no tabs, line breaks or white space at the ends).
    values : array_like, shape (n_frames, n_columns)
        Degrees (or radians with ``in_degrees=False``); NaN is written ``NaN``.
    precision : int, default 10
        Significant digits.

    Examples
    --------
    >>> import tempfile, pathlib
    >>> p = pathlib.Path(tempfile.mkdtemp()) / "a.mot"
    >>> write_mot(p, [0.0, 0.1], ["elbow_flexion"], [[10.0], [12.5]])
    >>> p.read_text().splitlines()[:6]
    ['a', 'version=1', 'nRows=2', 'nColumns=2', 'inDegrees=yes', 'endheader']
    >>> p.read_text().splitlines()[6].split()
    ['time', 'elbow_flexion']
    """
    p = os.fspath(path)
    tt = np.asarray(times, dtype=np.float64).reshape(-1)
    vals = np.asarray(values, dtype=np.float64)
    if vals.ndim != 2 or vals.shape != (len(tt), len(names)):
        raise ShapeError(f"values must have shape (n_frames, n_columns) = ({len(tt)}, "
                         f"{len(names)}), got {vals.shape}")
    if len(tt) == 0:
        raise ShapeError("no frames to write")
    if not np.all(np.isfinite(tt)) or (len(tt) > 1 and not np.all(np.diff(tt) > 0)):
        raise ShapeError("times must be finite and strictly increasing (seconds)")
    for n in names:
        if not n or n != n.strip() or any(c in n for c in "\t\r\n") or n == "time":
            raise FileFormatError(f"column name {n!r} cannot be written in a .mot file "
                                  "(empty, white space at the ends, a tab or line break, or "
                                  "'time')", path=p, field=str(n))
    stem = os.path.splitext(os.path.basename(p))[0]
    header = [stem, "version=1", f"nRows={len(tt)}", f"nColumns={len(names) + 1}",
              f"inDegrees={'yes' if in_degrees else 'no'}", "endheader",
              "\t".join(["time", *names])]
    buf = _io.StringIO()
    np.savetxt(buf, np.column_stack([tt, vals]), delimiter="\t",
               fmt=f"%.{int(precision)}g")
    text = "\n".join(header) + "\n" + buf.getvalue().replace("nan", "NaN")
    with atomic_path(p) as tmp:
        tmp.write_text(text, encoding="utf-8")
        check = tmp.read_text(encoding="utf-8").splitlines()
        if len(check) != 7 + len(tt) or not math.isclose(float(check[7].split("\t")[0]),
                                                         float(tt[0]), rel_tol=1e-8,
                                                         abs_tol=1e-12):
            raise FileFormatError("the written .mot file does not read back", path=p)

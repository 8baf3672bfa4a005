"""TRC files (OpenSim / Motion Analysis marker trajectories; read and write).

The layout (tab-separated as written by OpenSim; comma-separated files exist
in the wild and are read too, the separator being sniffed from line 1)::

    PathFileType  4  (X/Y/Z)  walk.trc
    DataRate  CameraRate  NumFrames  NumMarkers  Units  OrigDataRate  OrigDataStartFrame ...
    100       100         652        51          mm     100           1                  ...
    Frame#  Time  ASISl        ASISr  ...
                  X1  Y1  Z1   X2  Y2  Z2 ...
    <blank line, optional>
    1       0.00  733.7  80.98  191.9  651.7 ...

Reading
    Line 2 names the values of line 3; ``DataRate`` (Hz) and ``Units``
    (``mm``, ``m``, ``cm``, ``in``) are required and lengths are converted to
    metres (empty cells of lines 2-3 are skipped: some writers use double
    tabs). ``NumMarkers``, when present, must equal the number of markers of
    line 4. Line 4 holds ``Frame#``, ``Time`` and the marker names, taken in
    order as OpenSim does (normally each followed by two empty cells; Mokka
    exports shift them by a column); line 5 the coordinate labels (three per
    marker). Every
    later non-blank line is a frame: frame number, time in seconds, then
    ``X Y Z`` per marker; an empty (or missing trailing) cell and ``NaN``
    (OpenSim's own way of writing a gap) are gaps, read silently; ``inf``
    cells are gaps too, counted in one warning (as in Vicon CSV and BVH,
    which have no gap word, so that ``nan`` there warns as well).
    The rate is ``DataRate``: frame times are the first row's time plus the
    frame numbers over ``DataRate`` whenever the (usually rounded) ``Time``
    column agrees with that to within half a frame; a ``Time`` column at
    another rate is followed, with a warning (from the frame numbers and
    ``DataRate`` if that column is empty). When ``NumFrames`` disagrees with
    the number of data rows, a :class:`UserWarning` gives both numbers and
    the rows are kept as found.

    ``metadata``: ``source``, ``format`` (``"trc"``), ``units``, and the
    header values ``DataRate``, ``CameraRate``, ``NumFrames``, ... as found
    (numbers converted).

Writing
    The standard tab-separated OpenSim layout above, lengths in ``units``
    (default ``"mm"``), ``precision`` significant digits (default 10),
    frames numbered from 1, times from the motion, gaps as ``NaN`` (as
    OpenSim writes them: its reader drops empty cells at the end of a row).
    ``DataRate`` is the motion's rate (or the mean rate of its frame times).
"""

from __future__ import annotations

import io as _io
import math
import warnings
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from ..errors import FileFormatError
from ..motion import Motion
from . import atomic_path, length_scale, sanitise_positions

__all__ = ["read", "write"]

_HEADER_KEYS = (
    "DataRate", "CameraRate", "NumFrames", "NumMarkers", "Units",
    "OrigDataRate", "OrigDataStartFrame", "OrigNumFrames",
)


def _cells(line: str, delim: str) -> list[str]:
    """Cells of a header line, trailing empty cells dropped."""
    cells = [c.strip() for c in line.rstrip("\r\n").split(delim)]
    while cells and cells[-1] == "":
        cells.pop()
    return cells


def _number(text: str) -> float | None:
    try:
        return float(text)
    except ValueError:
        return None


def read(path: Path, *, units: str | None = None, **_: Any) -> Motion:
    """Read a TRC file (see the module docstring).

    Parameters
    ----------
    path : Path
    units : str, optional
        Override the ``Units`` of the header.

    Returns
    -------
    Motion
        ``positions`` shape (n_rows, n_markers, 3), metres; NaN gaps.

    Raises
    ------
    FileFormatError
        A broken header (naming the line) or a non-numeric cell (naming the
        line and the marker).

    Examples
    --------
    >>> import tempfile
    >>> from pathlib import Path
    >>> import numpy as np
    >>> from motionreg import Motion
    >>> from motionreg.io import trc
    >>> folder = tempfile.TemporaryDirectory()
    >>> path = Path(folder.name) / "walk.trc"
    >>> walk = Motion(np.arange(24.0).reshape(4, 2, 3) / 100, ["HIP", "KNEE"], rate=100.0)
    >>> trc.write(walk, path)
    >>> back = trc.read(path)
    >>> back.markers, back.n_frames, back.rate, back.allclose(walk, atol=1e-9)
    (('HIP', 'KNEE'), 4, 100.0, True)
    >>> folder.cleanup()
    """
    path = Path(path)
    raw = path.read_bytes()
    try:
        text = raw.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise FileFormatError(
            f"not UTF-8 text ({exc.reason}: byte 0x{raw[exc.start]:02x} at offset "
            f"{exc.start}); save the file as UTF-8", path=path,
            line=raw.count(b"\n", 0, exc.start) + 1) from None
    lines = text.splitlines()
    if len(lines) < 5:
        raise FileFormatError(
            f"expected at least 5 header lines (PathFileType, keys, values, markers, "
            f"coordinates), found {len(lines)} lines", path=path,
        )
    first = lines[0]
    delim = "\t" if "\t" in first else ","
    if not first.strip().lower().startswith("pathfiletype"):
        raise FileFormatError(
            f"expected line 1 to start with 'PathFileType', found {first[:40]!r}",
            path=path, line=1,
        )
    # empty cells dropped: some writers separate the header values by double tabs
    keys = [c for c in _cells(lines[1], delim) if c]
    values = [c for c in _cells(lines[2], delim) if c]
    if "DataRate" not in keys:
        raise FileFormatError(
            f"expected the header keys {', '.join(_HEADER_KEYS)} on line 2, found "
            f"{', '.join(keys)[:120]!r} (no 'DataRate')", path=path, line=2, field="DataRate",
        )
    if len(values) < len(keys):
        raise FileFormatError(
            f"line 2 names {len(keys)} header values but line 3 has {len(values)}",
            path=path, line=3,
        )
    header: dict[str, Any] = {}
    for k, v in zip(keys, values, strict=False):
        num = _number(v)
        header[k] = v if num is None else (int(num) if num.is_integer() and k != "DataRate"
                                            else num)
    rate = _number(values[keys.index("DataRate")])
    if rate is None or not (rate > 0 and math.isfinite(rate)):
        raise FileFormatError(
            f"expected a positive DataRate in Hz, found {values[keys.index('DataRate')]!r}",
            path=path, line=3, field="DataRate",
        )
    if units is None:
        if "Units" not in keys:
            raise FileFormatError(
                "expected a 'Units' header value (mm, m, ...), found none; pass units=...",
                path=path, line=2, field="Units",
            )
        unit = values[keys.index("Units")]
    else:
        unit = units
    scale = length_scale(unit, path=path)

    # line 4: Frame#, Time, then the marker names in the order of the data columns
    # (each normally followed by two empty cells; OpenSim, like Mokka's exports and
    # files written by hand, only takes the names in order)
    name_cells = [c.strip() for c in lines[3].rstrip("\r\n").split(delim)]
    if len(name_cells) < 2 or name_cells[0].lower().rstrip("#") != "frame":
        raise FileFormatError(
            f"expected line 4 to start with 'Frame#' and 'Time', found "
            f"{lines[3][:40]!r}", path=path, line=4,
        )
    markers = [cell for cell in name_cells[2:] if cell]
    n_markers = len(markers)
    if n_markers == 0:
        raise FileFormatError("expected marker names on line 4, found none", path=path, line=4)
    declared = header.get("NumMarkers")
    if isinstance(declared, int) and declared != n_markers:
        raise FileFormatError(
            f"the header says NumMarkers = {declared} but line 4 names {n_markers} markers",
            path=path, line=4, field="NumMarkers",
        )
    coords = [c for c in _cells(lines[4], delim) if c]
    if len(coords) != 3 * n_markers:
        raise FileFormatError(
            f"expected {3 * n_markers} coordinate labels (X1, Y1, Z1, ... for {n_markers} "
            f"markers), found {len(coords)}", path=path, line=5,
        )

    # data rows
    data_idx = [i for i in range(5, len(lines)) if lines[i].strip(delim + " \t\r\n")]
    width = 2 + 3 * n_markers
    if not data_idx:
        raise FileFormatError("no data rows after the header", path=path, line=6)
    body = "\n".join(lines[i] for i in data_idx)
    max_cells = max(lines[i].count(delim) for i in data_idx) + 1
    data = _fast_numbers(body, delim, max(max_cells, width), width)
    if data is None:  # a text cell or a value past the last column: find it and say where
        data = _slow_numbers(path, body, delim, max(max_cells, width), width, markers,
                             data_idx)
    n_rows = data.shape[0]
    num_frames = header.get("NumFrames")
    if isinstance(num_frames, int) and num_frames != n_rows:
        warnings.warn(
            f"{path}: the header (line 3) says NumFrames = {num_frames} but {n_rows} data "
            f"rows follow; keeping the {n_rows} rows found",
            UserWarning, stacklevel=2,
        )
    times, even = _times(path, data, rate, [i + 1 for i in data_idx])
    # NaN is TRC's gap word (OpenSim writes it): only inf is counted in the warning
    positions = sanitise_positions(data[:, 2:].reshape(n_rows, n_markers, 3) * scale, path)
    metadata = {"source": str(path), "format": "trc", "units": unit, **header}
    try:
        if even:
            return Motion(positions, markers, rate=rate, start_time=float(times[0]),
                          metadata=metadata, name=path.stem)
        return Motion(positions, markers, times=times, metadata=metadata, name=path.stem)
    except ValueError as exc:  # e.g. repeated marker names
        raise FileFormatError(str(exc), path=path, line=4) from None


_NA_CELLS = ["", "nan", "NaN", "NAN", "-nan", "-NaN"]


def _fast_numbers(body: str, delim: str, n_cols: int, width: int) -> np.ndarray | None:
    """The data rows as floats in one pass (empty and NaN cells NaN), or ``None``."""
    try:
        table = pd.read_csv(
            _io.StringIO(body), sep=delim, header=None, names=range(n_cols),
            dtype=np.float64, keep_default_na=False, na_values=_NA_CELLS,
            skipinitialspace=True, engine="c", quoting=3,
        )
    except (ValueError, TypeError):
        return None
    data = table.to_numpy(dtype=np.float64)
    if data.shape[1] > width and not np.all(np.isnan(data[:, width:])):
        return None
    return np.ascontiguousarray(data[:, :width])


def _slow_numbers(path: Path, body: str, delim: str, n_cols: int, width: int,
                  markers: list[str], data_idx: list[int]) -> np.ndarray:
    """Cell by cell, raising a FileFormatError at the first cell that is not a number."""
    n_markers = len(markers)
    table = pd.read_csv(
        _io.StringIO(body), sep=delim, header=None, names=range(n_cols),
        dtype=str, keep_default_na=False, na_filter=False, engine="c", quoting=3,
    )
    cells = table.to_numpy(dtype=object)
    cells = np.where(pd.isna(cells), "", cells).astype(str)
    cells = np.char.strip(cells)
    if cells.shape[1] > width:
        extra = cells[:, width:] != ""
        if extra.any():
            r, c = np.argwhere(extra)[0]
            raise FileFormatError(
                f"expected {width} cells (Frame#, Time and 3 x {n_markers} coordinates), "
                f"found a value in column {width + c + 1}",
                path=path, line=data_idx[r] + 1,
            )
        cells = cells[:, :width]
    flat = pd.Series(cells.ravel())
    numbers = pd.to_numeric(flat.where(flat != "", None), errors="coerce").to_numpy(
        dtype=np.float64
    )
    bad = np.isnan(numbers) & (flat.to_numpy() != "") & (
        ~flat.str.lower().isin(["nan", "-nan"]).to_numpy()
    )
    if bad.any():
        first_bad = int(np.flatnonzero(bad)[0])
        r, c = divmod(first_bad, width)
        where = (("Frame#", "Time")[c] if c < 2
                 else f"{markers[(c - 2) // 3]} {'XYZ'[(c - 2) % 3]}")
        raise FileFormatError(
            f"expected a number, found {cells[r, c]!r}",
            path=path, line=data_idx[r] + 1, field=f"marker {where}" if c >= 2 else where,
        )
    return numbers.reshape(cells.shape)


def _times(path: Path, data: np.ndarray, rate: float,
           lines: list[int]) -> tuple[np.ndarray, bool]:
    """Frame times (s) and whether they are evenly spaced at ``rate``.

    The rate is the header's ``DataRate`` and the times follow it, from the
    first row's time and the frame numbers (the Time column is usually
    rounded), as long as the Time column agrees with that to within half a
    frame. Uneven times whose mean rate is DataRate (as motionreg writes
    them) are kept as written. A Time column that disagrees otherwise (e.g.
    an export of every 10th frame that kept the original DataRate) is
    followed, with a warning.
    """
    times = data[:, 1]
    frames = data[:, 0]
    n = len(times)
    frames_ok = bool(np.all(np.isfinite(frames)))
    if not np.all(np.isfinite(times)):
        if not frames_ok:
            r = int(np.flatnonzero(~np.isfinite(times))[0])
            raise FileFormatError(
                "expected a Time (or at least a Frame#) on every row, found neither",
                path=path, line=lines[r], field="Time",
            )
        return (frames - frames[0]) / rate, bool(np.all(np.diff(frames) == 1))
    if n > 1 and not np.all(np.diff(times) > 0):
        r = int(np.flatnonzero(np.diff(times) <= 0)[0]) + 1
        raise FileFormatError(
            f"expected strictly increasing times, found {times[r - 1]!r} then {times[r]!r}",
            path=path, line=lines[r], field="Time",
        )
    steps = frames - frames[0] if frames_ok else np.arange(n, dtype=np.float64)
    from_rate = times[0] + steps / rate
    if np.all(np.abs(times - from_rate) <= 0.5 / rate):
        even = not frames_ok or bool(np.all(np.diff(frames) == 1))
        return from_rate, even
    step = float(np.median(np.diff(times)))
    mean_rate = (n - 1) / float(times[-1] - times[0])
    if math.isclose(mean_rate, rate, rel_tol=1e-6):
        return times, False  # uneven times, DataRate their mean rate: followed as written
    warnings.warn(
        f"{path}: the Time column (median step {step:.6g} s) disagrees with DataRate = "
        f"{rate:g} Hz; following the Time column", UserWarning, stacklevel=3)
    return times, False


#: Axis conventions of written TRC files: a map from motionreg's (X right, Y forward,
#: Z up) to the file's axes. "y-up" is OpenSim's: X forward, Y up, Z to the right
#: (a proper rotation: file = (y, z, x)).
AXES = {"z-up": (0, 1, 2), "y-up": (1, 2, 0)}


def write(
    motion: Motion, path: Path, *, units: str = "mm", precision: int = 10,
    axes: str = "z-up", **_: Any
) -> None:
    """Write ``motion`` as a tab-separated OpenSim TRC file (atomically).

    Parameters
    ----------
    motion : Motion
        Positions in metres.
    path : Path
    units : str, default "mm"
        Length unit of the file.
    precision : int, default 10
        Significant digits of positions and times.
    axes : {"z-up", "y-up"}, default "z-up"
        ``"z-up"``: motionreg's axes as they are. ``"y-up"``: OpenSim's
        convention (X forward, Y up, Z to the subject's right), the file's
        (X, Y, Z) being motionreg's (Y, Z, X); reading such a file back gives
        those axes (the reader does not turn them back).

    Examples
    --------
    >>> import tempfile
    >>> from pathlib import Path
    >>> import numpy as np
    >>> from motionreg import Motion
    >>> from motionreg.io import trc
    >>> folder = tempfile.TemporaryDirectory()
    >>> path = Path(folder.name) / "walk.trc"
    >>> walk = Motion(np.arange(24.0).reshape(4, 2, 3) / 100, ["HIP", "KNEE"], rate=100.0)
    >>> trc.write(walk, path)
    >>> for line in path.read_text().splitlines()[:7]:
    ...     print(line.replace("\\t", " | "))
    PathFileType | 4 | (X/Y/Z) | walk.trc
    DataRate | CameraRate | NumFrames | NumMarkers | Units | OrigDataRate |
    OrigDataStartFrame | OrigNumFrames
    100 | 100 | 4 | 2 | mm | 100 | 1 | 4
    Frame# | Time | HIP |  |  | KNEE
     |  | X1 | Y1 | Z1 | X2 | Y2 | Z2
    <BLANKLINE>
    1 | 0 | 0 | 10 | 20 | 30 | 40 | 50
    >>> folder.cleanup()
    """
    path = Path(path)
    scale = length_scale(units, path=path)
    if axes not in AXES:
        raise FileFormatError(f"axes must be one of {sorted(AXES)}, got {axes!r}", path=path)
    order = list(AXES[axes])
    for m in motion.markers:
        if "\t" in m or "\n" in m:
            raise FileFormatError(
                f"marker names in a TRC file cannot hold tabs or newlines, found {m!r}",
                path=path, field=m,
            )
    n, k = motion.n_frames, motion.n_markers
    rate = motion.rate
    if rate is None:
        rate = float((n - 1) / (motion.times[-1] - motion.times[0])) if n > 1 else 1.0
    rate_text = f"{rate:.10g}"
    lines = [
        f"PathFileType\t4\t(X/Y/Z)\t{path.name}",
        "\t".join(_HEADER_KEYS),
        "\t".join([rate_text, rate_text, str(n), str(k), units, rate_text, "1", str(n)]),
        "\t".join(["Frame#", "Time", *(f"{m}\t\t" for m in motion.markers)]).rstrip("\t"),
        "\t".join(["", "", *(f"{a}{j + 1}" for j in range(k) for a in "XYZ")]),
        "",
    ]
    data = np.concatenate(
        [
            np.arange(1, n + 1, dtype=np.float64)[:, None],
            motion.times[:, None],
            motion.positions[:, :, order].reshape(n, 3 * k) / scale,
        ],
        axis=1,
    )
    buf = _io.StringIO()
    np.savetxt(buf, data, delimiter="\t", fmt=["%d", f"%.{precision}g"]
               + [f"%.{precision}g"] * (3 * k))
    body = buf.getvalue().replace("nan", "NaN")  # OpenSim's gap (empty trailing cells it drops)
    with atomic_path(path) as tmp:
        tmp.write_text("\n".join(lines) + "\n" + body, encoding="utf-8")

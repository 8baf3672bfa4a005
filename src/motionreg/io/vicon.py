"""Vicon Nexus "Trajectories" CSV export (read and write).

The layout (one file per trial; a UTF-8 byte-order mark may start it)::

    Trajectories
    100
    ,,SUBJ:RSHO1,,,SUBJ:RSHO2,,,...
    Frame,Sub Frame,X,Y,Z,X,Y,Z,...
    ,,mm,mm,mm,mm,mm,mm,...
    1,0,129.567566,-277.534943,354.296478,150.184998,...
    2,0,...

- line 1: the word ``Trajectories`` (trailing commas allowed);
- line 2: the frame rate in Hz (first cell);
- line 3: marker labels ``SUBJECT:LABEL`` in columns 3, 6, 9, ... (1-based);
  the other cells are empty;
- line 4: ``Frame,Sub Frame`` then ``X,Y,Z`` per marker;
- line 5: the length unit of each coordinate column (``mm`` in Nexus);
- then one row per frame: frame number, sub-frame, three coordinates per
  marker. An empty cell is a gap (NaN).

Frame ``f`` is at time ``(f - 1) / rate`` seconds, so frame 1 is at 0 s.
Lengths are converted to metres on reading and from metres on writing.

The numeric block is parsed with :func:`pandas.read_csv` (C engine). Only
when that fails is the block scanned cell by cell, to report the line and
the marker of the first bad cell.
"""

from __future__ import annotations

import io as _io
import os
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from ..errors import FileFormatError
from ..motion import Motion
from . import atomic_path, count_nonfinite_words, length_scale, sanitise_positions

__all__ = ["read", "write"]

_N_HEADER = 5
_AXES = ("X", "Y", "Z")


def _cells(line: str) -> list[str]:
    return [c.strip() for c in line.split(",")]


def _locate_bad_cell(
    lines: list[str], first_lineno: int, markers: list[str], n_cols: int, path: Path
) -> FileFormatError:
    """Scan the data lines (slow path) and describe the first unparsable cell."""
    for k, line in enumerate(lines):
        if not line.strip():
            continue
        cells = _cells(line)
        lineno = first_lineno + k
        if len(cells) > n_cols + 1 or any(cells[n_cols:]):
            return FileFormatError(
                f"expected {n_cols} cells (2 + 3 per marker), found {len(cells)}",
                path=path,
                line=lineno,
            )
        for c, cell in enumerate(cells[:n_cols]):
            if cell == "":
                continue
            try:
                float(cell)
            except ValueError:
                if c < 2:
                    field = "Frame" if c == 0 else "Sub Frame"
                else:
                    field = f"{markers[(c - 2) // 3]}.{_AXES[(c - 2) % 3]}"
                return FileFormatError(
                    f"expected a number, found {cell!r} (column {c + 1})",
                    path=path,
                    line=lineno,
                    field=field,
                )
    return FileFormatError("the data rows could not be parsed as numbers", path=path)


def read(
    path: Path,
    *,
    strip_subject: bool = True,
    units: str | None = None,
    **_: Any,
) -> Motion:
    """Read a Vicon Nexus "Trajectories" CSV export.

    Parameters
    ----------
    path : Path
        The ``.csv`` file.
    strip_subject : bool, default True
        Remove the ``SUBJECT:`` prefix of the labels (the subject goes to
        ``metadata["subject"]``). False keeps the labels as written.
    units : str, optional
        Override the length unit of line 5 (e.g. ``"mm"``).

    Returns
    -------
    Motion
        Positions in metres, shape (n_frames, n_markers, 3); times in
        seconds from the frame numbers, ``(frame - 1) / rate``; metadata
        ``source``, ``format`` (``"vicon"``), ``subject``, ``units``,
        ``first_frame``.

    Raises
    ------
    FileFormatError
        The header does not follow the layout, or a cell is not a number
        (the message names the file, the 1-based line and the marker).

    Examples
    --------
    >>> import tempfile
    >>> from pathlib import Path
    >>> import numpy as np
    >>> from motionreg import Motion
    >>> from motionreg.io import vicon
    >>> folder = tempfile.TemporaryDirectory()
    >>> path = Path(folder.name) / "walk.csv"
    >>> walk = Motion(np.arange(24.0).reshape(4, 2, 3) / 100, ["HIP", "KNEE"], rate=100.0)
    >>> vicon.write(walk, path)
    >>> back = vicon.read(path)
    >>> back.markers, back.n_frames, back.rate, back.allclose(walk, atol=1e-9)
    (('HIP', 'KNEE'), 4, 100.0, True)
    >>> folder.cleanup()
    """
    path = Path(path)
    raw = path.read_bytes()
    try:
        text = raw.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise FileFormatError(f"not UTF-8 text ({exc.reason} at byte {exc.start})",
                              path=path) from None
    # Header: the first five lines.
    head: list[str] = []
    pos = 0
    for _k in range(_N_HEADER):
        nl = text.find("\n", pos)
        if nl < 0:
            head.append(text[pos:].rstrip("\r"))
            pos = len(text)
            break
        head.append(text[pos:nl].rstrip("\r"))
        pos = nl + 1
    if len(head) < _N_HEADER:
        raise FileFormatError(
            f"expected 5 header lines (Trajectories, rate, labels, Frame/X/Y/Z, units), "
            f"found {len(head)}",
            path=path,
        )
    first = _cells(head[0])
    if first[0].lower() == "devices":
        raise FileFormatError(
            "a Vicon Nexus 'Devices' export (analog devices only, no 'Trajectories' "
            "section): it holds no marker trajectories", path=path, line=1)
    if first[0].lower() != "trajectories" or any(first[1:]):
        raise FileFormatError(
            f"expected 'Trajectories' on line 1, found {head[0][:40]!r}", path=path, line=1
        )
    try:
        rate = float(_cells(head[1])[0])
    except ValueError:
        raise FileFormatError(
            f"expected the frame rate in Hz on line 2, found {head[1][:40]!r}",
            path=path, line=2, field="rate",
        ) from None
    if not (np.isfinite(rate) and rate > 0):
        raise FileFormatError(f"expected a positive frame rate, found {rate}",
                              path=path, line=2, field="rate")
    labels = _cells(head[2])
    names: list[str] = []
    for c, lab in enumerate(labels):
        if not lab:
            continue
        if c < 2 or (c - 2) % 3:
            raise FileFormatError(
                f"expected marker labels in columns 3, 6, 9, ...; found {lab!r} in column {c + 1}",
                path=path, line=3, field=lab,
            )
        expected = 2 + 3 * len(names)
        if c != expected:
            raise FileFormatError(
                f"expected a label in column {expected + 1}, found none (next label {lab!r} "
                f"in column {c + 1})",
                path=path, line=3,
            )
        names.append(lab)
    if not names:
        raise FileFormatError("no marker labels on line 3", path=path, line=3)
    n_cols = 2 + 3 * len(names)
    cols = _cells(head[3])
    want = ["Frame", "Sub Frame", *(_AXES * len(names))]
    if [c.lower() for c in cols[:n_cols]] != [w.lower() for w in want] or any(cols[n_cols:]):
        raise FileFormatError(
            f"expected 'Frame,Sub Frame' then 'X,Y,Z' for each of the {len(names)} markers, "
            f"found {head[3][:60]!r}...",
            path=path, line=4,
        )
    unit_cells = _cells(head[4])[2:n_cols]
    if units is not None:
        scales = np.full(3 * len(names), length_scale(units, path=path))
        unit = units
    else:
        if len(unit_cells) != 3 * len(names) or not all(unit_cells):
            raise FileFormatError(
                f"expected a length unit for each of the {3 * len(names)} coordinate columns",
                path=path, line=5, field="units",
            )
        table = {u: length_scale(u, path=path) for u in set(unit_cells)}
        scales = np.array([table[u] for u in unit_cells])
        unit = unit_cells[0] if len(table) == 1 else ",".join(sorted(table))

    # Subjects and stripped labels.
    subjects = {n.split(":", 1)[0] for n in names if ":" in n}
    subject: str | None = next(iter(subjects)) if len(subjects) == 1 else None
    if strip_subject:
        markers = [n.split(":", 1)[1] if ":" in n else n for n in names]
        if len(set(markers)) != len(markers):
            dup = sorted({m for m in markers if markers.count(m) > 1})
            raise FileFormatError(
                f"labels {dup} repeat once the subject prefix is removed "
                f"(subjects {sorted(subjects)}); read with strip_subject=False",
                path=path, line=3,
            )
    else:
        markers = list(names)
        if len(set(markers)) != len(markers):
            dup = sorted({m for m in markers if markers.count(m) > 1})
            raise FileFormatError(f"repeated marker labels {dup}", path=path, line=3)

    # Numeric block (fast path).
    body = text[pos:]
    # Some exports end every row with a comma (one empty extra cell).
    first_row = body.lstrip("\r\n").split("\n", 1)[0]
    n_fields = n_cols + 1 if first_row.count(",") == n_cols else n_cols
    try:
        frame = pd.read_csv(
            _io.StringIO(body),
            header=None,
            names=list(range(n_fields)),
            dtype=np.float64,
            engine="c",
            skip_blank_lines=True,
            na_filter=True,
        )
        data = frame.to_numpy(dtype=np.float64)
        if n_fields > n_cols:
            if not np.isnan(data[:, n_cols:]).all():
                raise ValueError("cells beyond the last marker")
            data = data[:, :n_cols]
    except (ValueError, pd.errors.ParserError):
        raise _locate_bad_cell(
            body.splitlines(), _N_HEADER + 1, markers, n_cols, path
        ) from None
    except pd.errors.EmptyDataError:
        data = np.empty((0, n_cols))
    if data.shape[0] == 0:
        raise FileFormatError("no data rows after the 5 header lines", path=path)
    # Short rows would be silently padded with NaN by the parser. Longer rows
    # make it fail, so the total comma count proves every row has n_cols cells;
    # only when it does not are the lines counted one by one.
    if body.count(",") != data.shape[0] * (n_fields - 1):
        lines = [ln for ln in body.splitlines() if ln.strip()]
        counts = np.fromiter((ln.count(",") for ln in lines), dtype=np.int64, count=len(lines))
        short = np.flatnonzero(counts != n_fields - 1)
        if short.size:
            k = int(short[0])
            raise FileFormatError(
                f"expected {n_cols} cells (2 + 3 per marker), found {counts[k] + 1}",
                path=path, line=_line_of_nonblank(body, k) + _N_HEADER + 1,
            )
    frames = data[:, 0]
    if not np.all(np.isfinite(frames)):
        k = int(np.flatnonzero(~np.isfinite(frames))[0])
        raise FileFormatError("every row needs a frame number", path=path,
                              line=_line_of_nonblank(body, k) + _N_HEADER + 1, field="Frame")
    if frames.size > 1 and not np.all(np.diff(frames) > 0):
        k = int(np.flatnonzero(np.diff(frames) <= 0)[0]) + 1
        raise FileFormatError(
            f"frame numbers must increase; frame {frames[k]:g} follows {frames[k - 1]:g}",
            path=path, line=_line_of_nonblank(body, k) + _N_HEADER + 1, field="Frame",
        )
    positions = sanitise_positions(
        (data[:, 2:] * scales).reshape(data.shape[0], len(markers), 3), path,
        n_written=count_nonfinite_words(body))
    times = (frames - 1.0) / rate
    contiguous = bool(np.all(np.diff(frames) == 1))
    return Motion(
        positions,
        markers,
        times=times,
        rate=rate if contiguous else None,
        name=path.stem,
        metadata={
            "source": os.fspath(path),
            "format": "vicon",
            "subject": subject,
            "units": unit,
            "first_frame": int(frames[0]),
        },
    )


def _line_of_nonblank(body: str, k: int) -> int:
    """0-based index, in ``body``, of the ``k``-th non-blank line."""
    seen = -1
    for i, ln in enumerate(body.splitlines()):
        if ln.strip():
            seen += 1
            if seen == k:
                return i
    return k


def write(
    motion: Motion,
    path: Path,
    *,
    subject: str | None = None,
    units: str = "mm",
    precision: int = 6,
    **_: Any,
) -> None:
    """Write ``motion`` as a Vicon Nexus "Trajectories" CSV (atomically).

    Parameters
    ----------
    motion : Motion
        Evenly spaced frames (``motion.rate`` set). Frame numbers are
        ``round(time * rate) + 1``, the inverse of :func:`read`.
    path : Path
    subject : str, optional
        Prefix written as ``SUBJECT:LABEL``; default ``metadata["subject"]``;
        no prefix when neither is set or a label already has one.
    units : str, default "mm"
        Length unit of the file.
    precision : int, default 6
        Decimals of the coordinates, in ``units``.

    Raises
    ------
    FileFormatError
        The motion has no constant frame rate.

    Examples
    --------
    >>> import tempfile
    >>> from pathlib import Path
    >>> import numpy as np
    >>> from motionreg import Motion
    >>> from motionreg.io import vicon
    >>> folder = tempfile.TemporaryDirectory()
    >>> path = Path(folder.name) / "walk.csv"
    >>> walk = Motion(np.arange(24.0).reshape(4, 2, 3) / 100, ["HIP", "KNEE"], rate=100.0)
    >>> vicon.write(walk, path)
    >>> for line in path.read_text().splitlines()[:6]:
    ...     print(line)
    Trajectories
    100
    ,,HIP,,,KNEE,,
    Frame,Sub Frame,X,Y,Z,X,Y,Z
    ,,mm,mm,mm,mm,mm,mm
    1,0,0.000000,10.000000,20.000000,30.000000,40.000000,50.000000
    >>> folder.cleanup()
    """
    path = Path(path)
    if motion.rate is None:
        raise FileFormatError(
            "a Vicon Trajectories file needs evenly spaced frames; the motion has none "
            "(resample it first)",
            path=path,
        )
    scale = length_scale(units, path=path)
    subj = subject if subject is not None else motion.metadata.get("subject")
    labels = [
        f"{subj}:{m}" if subj and ":" not in m else m for m in motion.markers
    ]
    n = motion.n_markers
    frames = np.rint(motion.times * motion.rate).astype(np.int64) + 1
    lines = [
        "Trajectories",
        f"{motion.rate:g}",
        ",," + ",".join(f"{lab},," for lab in labels),
        "Frame,Sub Frame," + ",".join(["X,Y,Z"] * n),
        ",," + ",".join([units] * (3 * n)),
    ]
    block = pd.DataFrame(motion.positions.reshape(motion.n_frames, 3 * n) / scale)
    block.insert(0, "sub", 0)
    block.insert(0, "frame", frames)
    body = block.to_csv(
        header=False, index=False, float_format=f"%.{precision}f", na_rep="", lineterminator="\n"
    )
    with atomic_path(path) as tmp:
        tmp.write_text("\n".join(lines) + "\n" + body, encoding="utf-8")

"""motionreg's plain CSV layout (read and write).

The layout, one file per motion::

    # motionreg-csv 1
    # units: m
    time,HIP.x,HIP.y,HIP.z,KNEE.x,KNEE.y,KNEE.z
    0.00,0.10,0.20,0.90,0.12,0.21,0.50
    0.05,...

- Optional comment lines start with ``#``; ``# units: U`` (``m``, ``mm``,
  ``cm``, ``in``) gives the length unit (default metres).
- The header row is ``time`` followed by three columns per marker named
  ``MARKER.x``, ``MARKER.y``, ``MARKER.z`` in that order.
- One row per frame; ``time`` in seconds, strictly increasing. An empty cell
  (or ``nan``) is a gap.
"""

from __future__ import annotations

import io as _io
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import FileFormatError
from ..motion import Motion
from . import atomic_path, length_scale, sanitise_positions

__all__ = ["read", "write"]

_AXES = ("x", "y", "z")


def read(path: Path, *, units: str | None = None, **_: Any) -> Motion:
    """Read a plain-layout CSV; see the module docstring for the layout.

    Examples
    --------
    >>> import tempfile
    >>> from pathlib import Path
    >>> import numpy as np
    >>> from motionreg import Motion
    >>> from motionreg.io import csv
    >>> folder = tempfile.TemporaryDirectory()
    >>> path = Path(folder.name) / "walk.csv"
    >>> walk = Motion(np.arange(24.0).reshape(4, 2, 3) / 100, ["HIP", "KNEE"], rate=100.0)
    >>> csv.write(walk, path)
    >>> back = csv.read(path)
    >>> back.markers, back.n_frames, back.rate, back.allclose(walk, atol=1e-9)
    (('HIP', 'KNEE'), 4, 100.0, True)
    >>> folder.cleanup()
    """
    text = path.read_text(encoding="utf-8-sig")
    lines = text.splitlines()
    unit = "m"
    header_line = None
    for i, line in enumerate(lines):
        s = line.strip()
        if not s:
            continue
        if s.startswith("#"):
            body = s.lstrip("#").strip()
            if body.lower().startswith("units:"):
                unit = body.split(":", 1)[1].strip()
            continue
        header_line = i
        break
    if header_line is None:
        raise FileFormatError("no header row found (expected 'time,M.x,M.y,M.z,...')", path=path)
    header = [h.strip() for h in lines[header_line].split(",")]
    if not header or header[0].lower() not in ("time", "time_s"):
        numeric = bool(header) and header[0].replace(".", "", 1).lstrip("-").isdigit()
        hint = (": the file starts with numbers, no header line (a motionreg CSV starts "
                "'time,M.x,M.y,M.z,...', a Vicon Nexus export with 'Trajectories' and "
                "4 more header lines)") if numeric else ""
        raise FileFormatError(
            f"first column must be 'time', found {header[0] if header else ''!r}{hint}",
            path=path,
            line=header_line + 1,
        )
    cols = header[1:]
    if len(cols) % 3:
        raise FileFormatError(
            f"expected three columns per marker after 'time', found {len(cols)} columns",
            path=path,
            line=header_line + 1,
        )
    markers: list[str] = []
    for j in range(0, len(cols), 3):
        base = [c.rsplit(".", 1) for c in cols[j : j + 3]]
        if any(len(b) != 2 for b in base) or [b[1].lower() for b in base] != list(_AXES) or len(
            {b[0] for b in base}
        ) != 1:
            raise FileFormatError(
                f"expected columns 'M.x,M.y,M.z', found {','.join(cols[j:j + 3])!r}",
                path=path,
                line=header_line + 1,
                field=f"column {j + 2}",
            )
        markers.append(base[0][0])
    scale = length_scale(units or unit, path=path)
    body_lines = [ln for ln in lines[header_line + 1 :]]
    n_expected = 1 + len(cols)
    rows: list[list[float]] = []
    for k, line in enumerate(body_lines):
        if not line.strip():
            continue
        cells = line.split(",")
        lineno = header_line + 2 + k
        if len(cells) != n_expected:
            raise FileFormatError(
                f"expected {n_expected} cells, found {len(cells)}", path=path, line=lineno
            )
        row: list[float] = []
        for c, cell in enumerate(cells):
            cell = cell.strip()
            if cell == "" and c > 0:
                row.append(np.nan)
                continue
            try:
                row.append(float(cell))
            except ValueError:
                raise FileFormatError(
                    f"expected a number, found {cell!r}",
                    path=path,
                    line=lineno,
                    field=header[c],
                ) from None
        rows.append(row)
    if not rows:
        raise FileFormatError("no data rows after the header", path=path)
    data = np.asarray(rows, dtype=np.float64)
    times = data[:, 0]
    if not np.all(np.isfinite(times)):
        raise FileFormatError("every row needs a finite time", path=path, field="time")
    pos = sanitise_positions(data[:, 1:].reshape(len(rows), len(markers), 3) * scale, path,
                             whole_marker=False)  # nan is this layout's documented gap
    try:
        return Motion(
            pos, markers, times=times, name=path.stem,
            metadata={"source": str(path), "format": "csv", "units": unit},
        )
    except ValueError as exc:
        raise FileFormatError(str(exc), path=path) from None


def write(motion: Motion, path: Path, *, units: str = "m", precision: int = 12, **_: Any) -> None:
    """Write ``motion`` in the plain layout (atomically).

    Examples
    --------
    >>> import tempfile
    >>> from pathlib import Path
    >>> import numpy as np
    >>> from motionreg import Motion
    >>> from motionreg.io import csv
    >>> folder = tempfile.TemporaryDirectory()
    >>> path = Path(folder.name) / "walk.csv"
    >>> walk = Motion(np.arange(24.0).reshape(4, 2, 3) / 100, ["HIP", "KNEE"], rate=100.0)
    >>> csv.write(walk, path)
    >>> for line in path.read_text().splitlines()[:4]:
    ...     print(line)
    # motionreg-csv 1
    # units: m
    time,HIP.x,HIP.y,HIP.z,KNEE.x,KNEE.y,KNEE.z
    0,0,0.01,0.02,0.03,0.04,0.05
    >>> folder.cleanup()
    """
    scale = length_scale(units, path=path)
    header = ["time"] + [f"{m}.{a}" for m in motion.markers for a in _AXES]
    data = np.concatenate(
        [motion.times[:, None], motion.positions.reshape(motion.n_frames, -1) / scale], axis=1
    )
    buf = _io.StringIO()
    np.savetxt(buf, data, delimiter=",", fmt=f"%.{precision}g")
    body = buf.getvalue().replace("nan", "")
    text = f"# motionreg-csv 1\n# units: {units}\n" + ",".join(header) + "\n" + body
    with atomic_path(path) as tmp:
        tmp.write_text(text, encoding="utf-8")

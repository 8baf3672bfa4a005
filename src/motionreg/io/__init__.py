"""Reading and writing motion files.

:func:`read_motion` and :func:`write_motion` pick the format from the file
extension unless ``format`` is given. Formats (one module each):

========  ============  ==============================================
format    extensions    module
========  ============  ==============================================
c3d       .c3d          :mod:`motionreg.io.c3d` (ezc3d, or our own parser)
trc       .trc          :mod:`motionreg.io.trc` (OpenSim / Motion Analysis)
vicon     .csv          :mod:`motionreg.io.vicon` (Nexus "Trajectories" export)
bvh       .bvh          :mod:`motionreg.io.bvh` (read only; forward kinematics)
csv       .csv          :mod:`motionreg.io.csv` (motionreg's plain layout)
========  ============  ==============================================

A ``.csv`` file whose first line is ``Trajectories`` (or ``Devices``, which
the Vicon reader refuses: no trajectories) is read as Vicon,
otherwise as the plain layout. Lengths are converted to metres on reading
and from metres on writing. Writers are atomic: see :func:`atomic_path`.
"""

from __future__ import annotations

import contextlib
import errno
import importlib
import inspect
import os
import re
import stat
import tempfile
import warnings
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol, cast

import numpy as np
from numpy.typing import NDArray

from ..errors import FileFormatError, WriteError
from ..motion import Motion

__all__ = [
    "FORMATS",
    "LENGTH_UNITS",
    "MAX_ABS_METRES",
    "atomic_path",
    "check_marker_names",
    "check_output",
    "count_nonfinite_words",
    "format_for",
    "length_scale",
    "read_motion",
    "sanitise_positions",
    "write_motion",
]

#: Length units understood in files, as metres per unit.
LENGTH_UNITS: dict[str, float] = {
    "m": 1.0,
    "cm": 0.01,
    "mm": 0.001,
    "in": 0.0254,
    "inch": 0.0254,
    "ft": 0.3048,
}


def length_scale(unit: str, *, path: str | os.PathLike[str] | None = None) -> float:
    """Metres per ``unit`` (``"mm"`` gives 0.001); :class:`FileFormatError` if unknown.

    Examples
    --------
    >>> from motionreg.io import length_scale
    >>> length_scale("mm"), length_scale(" IN ")
    (0.001, 0.0254)
    >>> length_scale("furlong")
    Traceback (most recent call last):
        ...
    motionreg.errors.FileFormatError: units: unknown length unit 'furlong'; expected one of
    ['cm', 'ft', 'in', 'inch', 'm', 'mm']
    """
    key = unit.strip().lower()
    try:
        return LENGTH_UNITS[key]
    except KeyError:
        raise FileFormatError(
            f"unknown length unit {unit!r}; expected one of {sorted(LENGTH_UNITS)}",
            path=path,
            field="units",
        ) from None


class _FormatModule(Protocol):
    def read(self, path: Path, **options: Any) -> Motion: ...


@dataclass(frozen=True)
class _Format:
    name: str
    extensions: tuple[str, ...]
    module: str
    writable: bool

    def load(self) -> Any:
        return importlib.import_module(self.module)


#: The registered formats, by name.
FORMATS: dict[str, _Format] = {
    f.name: f
    for f in (
        _Format("c3d", (".c3d",), "motionreg.io.c3d", True),
        _Format("trc", (".trc",), "motionreg.io.trc", True),
        _Format("vicon", (".csv",), "motionreg.io.vicon", True),
        _Format("bvh", (".bvh",), "motionreg.io.bvh", False),
        _Format("csv", (".csv",), "motionreg.io.csv", True),
    )
}


def _sniff_csv(path: Path) -> str:
    try:
        with open(path, encoding="utf-8-sig", errors="replace") as fh:
            first = fh.readline().strip().strip(",")
    except OSError:
        return "csv"
    return "vicon" if first.lower() in ("trajectories", "devices") else "csv"


def format_for(path: str | os.PathLike[str], format: str | None = None, *, reading: bool) -> str:
    """The format name for ``path`` (from ``format`` or the extension).

    Examples
    --------
    From the extension; a ``.csv`` being read is sniffed (Vicon exports start with
    ``Trajectories``), a ``.csv`` being written is the plain layout:

    >>> from motionreg.io import format_for
    >>> format_for("walk.c3d", reading=True), format_for("walk.csv", reading=False)
    ('c3d', 'csv')
    >>> format_for("walk.csv", "vicon", reading=False)
    'vicon'
    """
    p = Path(path)
    if format is not None:
        if format not in FORMATS:
            raise FileFormatError(
                f"unknown motion format {format!r}; expected one of {sorted(FORMATS)}", path=p
            )
        owners = [f.name for f in FORMATS.values() if p.suffix.lower() in f.extensions]
        if not reading and owners and format not in owners and FORMATS[format].writable:
            raise FileFormatError(
                f"asked to write {format!r} into a name ending in {p.suffix!r}, the extension "
                f"of {owners[0]!r} files: a reader would take it for one; name it "
                f"*{FORMATS[format].extensions[0]}", path=p)
        return format
    ext = p.suffix.lower()
    if ext == ".csv":
        return _sniff_csv(p) if reading else "csv"
    for f in FORMATS.values():
        if ext in f.extensions:
            return f.name
    known = sorted({e for f in FORMATS.values() for e in f.extensions})
    raise FileFormatError(
        f"cannot tell the motion format from extension {ext or '(none)'!r}; "
        f"expected one of {known} or an explicit format (format=; on the command line "
        f"--from, --to or --format)",
        path=p,
    )


def read_motion(
    path: str | os.PathLike[str], format: str | None = None, **options: Any
) -> Motion:
    """Read a motion file into a :class:`~motionreg.Motion` (metres, seconds).

    Parameters
    ----------
    path : path-like
    format : {"c3d", "trc", "vicon", "bvh", "csv"}, optional
        Default: from the extension (``.csv`` sniffed for Vicon).
    **options
        Passed to the format's reader (e.g. ``length_unit`` for BVH).

    Raises
    ------
    FileFormatError
        The file does not follow its format; the message names the file and
        the line, field or marker.
    FileNotFoundError
        There is no such file.

    Examples
    --------
    A file written in one format and read back (millimetres in the file, metres in
    memory):

    >>> import tempfile
    >>> from pathlib import Path
    >>> import numpy as np
    >>> from motionreg import Motion
    >>> from motionreg.io import read_motion, write_motion
    >>> folder = tempfile.TemporaryDirectory()
    >>> walk = Motion(np.random.default_rng(0).uniform(-1, 1, (5, 2, 3)), ["HIP", "KNEE"],
    ...               rate=100.0)
    >>> write_motion(walk, Path(folder.name) / "walk.trc")
    >>> back = read_motion(Path(folder.name) / "walk.trc")
    >>> back.markers, back.rate, back.allclose(walk, atol=1e-9)
    (('HIP', 'KNEE'), 100.0, True)
    >>> folder.cleanup()
    """
    p = Path(path)
    name = format_for(p, format, reading=True)
    if not p.exists():
        raise FileNotFoundError(f"no such motion file: {p}")
    module = cast(_FormatModule, FORMATS[name].load())
    _check_options(module.read, options, name, "read", p)
    return module.read(p, **options)


def write_motion(
    motion: Motion, path: str | os.PathLike[str], format: str | None = None, **options: Any
) -> None:
    """Write a motion file atomically (a failure leaves any existing file intact).

    Parameters
    ----------
    motion : Motion
    path : path-like
    format : {"c3d", "trc", "vicon", "csv"}, optional
        Default: from the extension (``.csv`` is the plain layout).
    **options
        Passed to the format's writer (e.g. ``units="mm"``).

    Examples
    --------
    The format follows the extension; options go to the format's writer:

    >>> import tempfile
    >>> from pathlib import Path
    >>> import numpy as np
    >>> from motionreg import Motion
    >>> from motionreg.io import read_motion, write_motion
    >>> folder = tempfile.TemporaryDirectory()
    >>> walk = Motion(np.full((3, 1, 3), 0.5), ["HIP"], rate=50.0)
    >>> write_motion(walk, Path(folder.name) / "walk.csv", units="cm")
    >>> print((Path(folder.name) / "walk.csv").read_text().splitlines()[1:4])
    ['# units: cm', 'time,HIP.x,HIP.y,HIP.z', '0,50,50,50']
    >>> read_motion(Path(folder.name) / "walk.csv").allclose(walk)
    True
    >>> write_motion(walk, Path(folder.name) / "walk.bvh")
    Traceback (most recent call last):
        ...
    motionreg.errors.FileFormatError: ...walk.bvh: format 'bvh' can be read but not written;
    writable formats: ['c3d', 'csv', 'trc', 'vicon']
    >>> folder.cleanup()
    """
    p = Path(path)
    name = format_for(p, format, reading=False)
    fmt = FORMATS[name]
    if not fmt.writable:
        raise FileFormatError(
            f"format {name!r} can be read but not written; "
            f"writable formats: {sorted(n for n, f in FORMATS.items() if f.writable)}",
            path=p,
        )
    module = fmt.load()
    _check_options(module.write, options, name, "write", p)
    check_marker_names(motion.markers, name, path=p)
    module.write(motion, p, **options)


def _check_options(func: Any, options: dict[str, Any], fmt: str, verb: str, path: Path) -> None:
    """Unknown keyword options are errors listing the valid ones (readers and writers
    swallow ``**_``; a misspelling would otherwise be ignored)."""
    params = inspect.signature(func).parameters
    valid = sorted(n for n, prm in params.items()
                   if prm.kind == prm.KEYWORD_ONLY)
    unknown = sorted(k for k in options if k not in valid)
    if unknown:
        raise FileFormatError(
            f"unknown option(s) {unknown} to {verb} a {fmt} file; valid options: "
            f"{valid or 'none'}", path=path)


#: Characters a marker name may not hold in any written file: line and paragraph
#: separators (str.splitlines splits on them) and other control characters.
_LINE_BREAKS = frozenset("\n\r\v\f\x1c\x1d\x1e\x85\u2028\u2029")
#: Per format, further characters that would not read back (the cell separator).
_FORMAT_FORBIDDEN = {"csv": ",", "vicon": ",", "trc": "\t"}


def check_marker_names(markers: Any, format: str, *, path: str | os.PathLike[str] | None = None
                       ) -> None:
    """Refuse marker names that the ``format``'s reader could not read back unchanged.

    Every format: empty names, surrounding white space (readers strip cells),
    line breaks (including U+2028/U+2029) and other control characters. CSV
    and Vicon: commas; TRC: tabs; C3D: non-ASCII characters.

    Raises
    ------
    FileFormatError
        Naming the marker and the character.

    Examples
    --------
    >>> from motionreg.io import check_marker_names
    >>> check_marker_names(["HIP", "KNEE"], "trc")              # fine: returns None
    >>> check_marker_names(["HIP,L"], "csv")
    Traceback (most recent call last):
        ...
    motionreg.errors.FileFormatError: HIP,L: marker name 'HIP,L' holds ',', the cell
    separator of csv files; it could not be read back from a csv file; rename the marker
    """
    for m in markers:
        why = None
        if not isinstance(m, str) or not m:
            why = "is empty"
        elif m != m.strip():
            why = "has leading or trailing white space"
        elif any(ch in _LINE_BREAKS or not (ch.isprintable() or ch == "\t") for ch in m):
            bad = next(ch for ch in m if ch in _LINE_BREAKS or not ch.isprintable())
            why = f"holds the control or line-break character {bad!r}"
        elif format in _FORMAT_FORBIDDEN and _FORMAT_FORBIDDEN[format] in m:
            why = f"holds {_FORMAT_FORBIDDEN[format]!r}, the cell separator of {format} files"
        elif "\t" in m:
            why = "holds a tab"
        elif format == "c3d" and not m.isascii():
            why = "holds non-ASCII characters (C3D labels are ASCII)"
        if why:
            raise FileFormatError(f"marker name {m!r} {why}; it could not be read back from a "
                                  f"{format} file; rename the marker", path=path, field=str(m))


_NONFINITE_WORD = re.compile(r"(?<![\w.])[-+]?(?:nan|inf(?:inity)?)(?![\w.])", re.IGNORECASE)


def count_nonfinite_words(text: str) -> int:
    """Cells of a text data block holding ``nan`` or ``inf`` words (for the gap warning).

    Examples
    --------
    Words, not substrings: ``nano`` or ``info`` are not counted:

    >>> from motionreg.io import count_nonfinite_words
    >>> count_nonfinite_words("1.0,nan,NaN;-inf,nano,info,2")
    3
    """
    return len(_NONFINITE_WORD.findall(text))


#: Coordinates beyond this magnitude (metres) are refused as absurd (a wrong unit, a
#: corrupt file); motion capture volumes are tens of metres.
MAX_ABS_METRES = 1e5


def sanitise_positions(positions: NDArray[np.float64], path: str | os.PathLike[str],
                       *, n_written: int = 0, whole_marker: bool = True
                       ) -> NDArray[np.float64]:
    """The shared last step of every reader: one rule for odd numbers.

    A marker-frame with any non-finite coordinate (``nan``, ``inf`` written in
    the file, or an overflow) becomes a NaN gap in all three coordinates;
    ``n_written`` (the reader's count of cells holding such words) and the
    infinite values found are reported in one warning. A finite coordinate
    beyond :data:`MAX_ABS_METRES` is an error.

    Parameters
    ----------
    positions : ndarray, shape (n_frames, n_markers, 3)
        Metres; modified in place.
    path : path-like
        The file, for messages.
    n_written : int, default 0
        Cells of the file that hold ``nan``/``inf`` words (0 when unknown).
    whole_marker : bool, default True
        A non-finite coordinate makes the whole marker-frame a gap; False
        (motionreg's plain CSV, which documents per-cell gaps): only the cell.

    Returns
    -------
    ndarray
        ``positions``.

    Raises
    ------
    FileFormatError
        A coordinate of absurd magnitude, naming the frame and the marker index.

    Examples
    --------
    A marker-frame with one NaN coordinate becomes a gap in all three; a coordinate
    of absurd magnitude is an error:

    >>> import warnings
    >>> import numpy as np
    >>> from motionreg.io import sanitise_positions
    >>> pos = np.zeros((2, 1, 3))
    >>> pos[1, 0, 2] = np.nan
    >>> with warnings.catch_warnings():
    ...     warnings.simplefilter("ignore")
    ...     sanitise_positions(pos, "walk.trc")[1].tolist()
    [[nan, nan, nan]]
    >>> sanitise_positions(np.full((1, 1, 3), 3e6), "walk.trc")
    Traceback (most recent call last):
        ...
    motionreg.errors.FileFormatError: walk.trc: coordinate of 3e+06 m (frame 1, marker 1,
    axis x) is beyond 100000 m: not a plausible position; is the length unit right?
    """
    finite = np.isfinite(positions)
    n_inf = int(np.isinf(positions).sum())
    big = finite & (np.abs(np.where(finite, positions, 0.0)) > MAX_ABS_METRES)
    if big.any():
        f, m, a = (int(v) for v in np.argwhere(big)[0])
        raise FileFormatError(
            f"coordinate of {positions[f, m, a]:.3g} m (frame {f + 1}, marker {m + 1}, axis "
            f"{'xyz'[a]}) is beyond {MAX_ABS_METRES:g} m: not a plausible position; is the "
            "length unit right?", path=path)
    bad = ~finite.all(axis=-1) if whole_marker else ~finite
    if bad.any():
        positions[bad] = np.nan
    n = n_written or n_inf
    if n:
        warnings.warn(f"{path}: {n} cell(s) hold nan or inf; read as gaps "
                      f"({int(bad.sum())} marker-frame(s))", UserWarning, stacklevel=3)
    return positions


#: errno values of a full or failing device.
_DISK_FULL = {errno.ENOSPC, errno.EFBIG, errno.EDQUOT, errno.EIO}


def check_output(path: str | os.PathLike[str]) -> Path:
    """Check that ``path`` can be written as a new or replaced file; returns it.

    Raises
    ------
    WriteError
        The parent folder is missing or is a file, the target is a folder or a
        read-only file (never silently replaced).

    Examples
    --------
    >>> import tempfile
    >>> from pathlib import Path
    >>> from motionreg.io import check_output
    >>> folder = tempfile.TemporaryDirectory()
    >>> check_output(Path(folder.name) / "new.trc").name
    'new.trc'
    >>> check_output(Path(folder.name))
    Traceback (most recent call last):
        ...
    motionreg.errors.WriteError: cannot write ...: it is a folder
    >>> folder.cleanup()
    """
    target = Path(path)
    parent = target.parent
    if not parent.exists():
        raise WriteError(f"cannot write {target}: the folder {parent} does not exist")
    if not parent.is_dir():
        raise WriteError(f"cannot write {target}: {parent} is a file, not a folder")
    if target.is_dir():
        raise WriteError(f"cannot write {target}: it is a folder")
    if target.exists() and not target.stat().st_mode & (stat.S_IWUSR | stat.S_IWGRP
                                                       | stat.S_IWOTH):
        raise WriteError(f"{target} is read-only; not replacing it (make it writable or "
                         "choose another name)")
    return target


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike[str]) -> Iterator[Path]:
    """A temporary path beside ``path``, renamed onto it only on success.

    Use for every writer: the caller writes the whole file to the yielded
    path (and checks it); if the block raises, or a signal that Python can
    catch interrupts it, the temporary file is removed and ``path`` (if it
    existed) is untouched. The parent folder must exist (it is not created)
    and a read-only ``path`` is refused (:func:`check_output`). A full disk
    (or any other failing write) is a :class:`~motionreg.errors.WriteError`
    that says so.

    Examples
    --------
    >>> import tempfile
    >>> from pathlib import Path
    >>> from motionreg.io import atomic_path
    >>> folder = tempfile.TemporaryDirectory()
    >>> out = Path(folder.name) / "out.txt"
    >>> with atomic_path(out) as tmp:
    ...     _ = tmp.write_text("complete")
    >>> out.read_text()
    'complete'

    A write that fails half way leaves the old file as it was, and no temporary file:

    >>> try:
    ...     with atomic_path(out) as tmp:
    ...         _ = tmp.write_text("half")
    ...         raise RuntimeError("interrupted")
    ... except RuntimeError:
    ...     pass
    >>> out.read_text(), sorted(p.name for p in Path(folder.name).iterdir())
    ('complete', ['out.txt'])
    >>> folder.cleanup()
    """
    target = check_output(path)
    try:
        fd, tmp_name = tempfile.mkstemp(prefix=f".{target.name}.", suffix=".tmp",
                                        dir=target.parent)
    except OSError as exc:
        raise WriteError(f"cannot write {target}: {exc.strerror}") from None
    os.close(fd)
    tmp = Path(tmp_name)
    try:
        yield tmp
        # mkstemp makes the file 0600; give it the permissions a plain open() would.
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)
        os.replace(tmp, target)
    except BaseException as exc:
        with contextlib.suppress(OSError):
            tmp.unlink()
        if isinstance(exc, OSError) and not isinstance(exc, WriteError) and (
                exc.errno in _DISK_FULL):
            raise WriteError(f"cannot write {target}: {exc.strerror or exc} (disk full?); "
                             "the existing file, if any, is unchanged") from None
        raise

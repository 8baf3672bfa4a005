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
import importlib
import os
import tempfile
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol, cast

from ..errors import FileFormatError
from ..motion import Motion

__all__ = [
    "FORMATS",
    "LENGTH_UNITS",
    "atomic_path",
    "format_for",
    "length_scale",
    "read_motion",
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
    """Metres per ``unit`` (``"mm"`` gives 0.001); :class:`FileFormatError` if unknown."""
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
    """The format name for ``path`` (from ``format`` or the extension)."""
    p = Path(path)
    if format is not None:
        if format not in FORMATS:
            raise FileFormatError(
                f"unknown motion format {format!r}; expected one of {sorted(FORMATS)}", path=p
            )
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
        f"expected one of {known} or an explicit format=",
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
    """
    p = Path(path)
    name = format_for(p, format, reading=True)
    if not p.exists():
        raise FileNotFoundError(f"no such motion file: {p}")
    module = cast(_FormatModule, FORMATS[name].load())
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
    fmt.load().write(motion, p, **options)


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike[str]) -> Iterator[Path]:
    """A temporary path beside ``path``, renamed onto it only on success.

    Use for every writer: the caller writes the whole file to the yielded
    path; if the block raises, the temporary file is removed and ``path``
    (if it existed) is untouched.

    >>> with atomic_path("out.trc") as tmp:  # doctest: +SKIP
    ...     tmp.write_text(...)
    """
    target = Path(path)
    target.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp_name = tempfile.mkstemp(
        prefix=f".{target.name}.", suffix=".tmp", dir=target.parent
    )
    os.close(fd)
    tmp = Path(tmp_name)
    try:
        yield tmp
        # mkstemp makes the file 0600; give it the permissions a plain open() would.
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)
        os.replace(tmp, target)
    except BaseException:
        with contextlib.suppress(OSError):
            tmp.unlink()
        raise

"""One exception hierarchy for motionreg.

Every error says what was expected, what was found and where (file, line,
marker, parameter). Catch :class:`MotionRegError` to handle all of them.
"""

from __future__ import annotations

import os

__all__ = [
    "DatasetError",
    "FileFormatError",
    "InsufficientDataError",
    "ModelFileError",
    "MotionRegError",
    "NotFittedError",
    "OutOfRangeWarning",
    "PredictorError",
    "ResourceError",
    "ShapeError",
    "SpecError",
    "UnknownMarkerError",
    "UnreachableTargetError",
    "WriteError",
]


class MotionRegError(Exception):
    """Base class of every error raised by motionreg on bad input or state."""


def _where(
    path: str | os.PathLike[str] | None,
    line: int | None = None,
    field: str | None = None,
) -> str:
    parts: list[str] = []
    if path is not None:
        loc = os.fspath(path)
        if line is not None:
            loc += f":{line}"
        parts.append(loc)
    elif line is not None:
        parts.append(f"line {line}")
    if field is not None:
        parts.append(field)
    return ": ".join(parts)


class FileFormatError(MotionRegError, ValueError):
    """A motion, dataset or model file that does not follow its format.

    Parameters
    ----------
    message : str
        What was expected and what was found.
    path : path-like, optional
        The file.
    line : int, optional
        1-based line number (text formats) where the problem is.
    field : str, optional
        The field, column, marker or parameter concerned.
    """

    def __init__(
        self,
        message: str,
        *,
        path: str | os.PathLike[str] | None = None,
        line: int | None = None,
        field: str | None = None,
    ) -> None:
        self.path = None if path is None else os.fspath(path)
        self.line = line
        self.field = field
        self.message = message
        where = _where(path, line, field)
        super().__init__(f"{where}: {message}" if where else message)


class ModelFileError(FileFormatError):
    """A saved model file that is truncated, tampered with or of an unknown version."""


class DatasetError(FileFormatError):
    """A dataset folder or table that is inconsistent (e.g. unknown subject)."""


class ShapeError(MotionRegError, ValueError):
    """An array whose shape is not the one expected."""


class UnknownMarkerError(MotionRegError, KeyError):
    """A marker name that the motion, chain or body does not have."""

    def __str__(self) -> str:  # KeyError quotes its argument; we want plain text
        return str(self.args[0]) if self.args else ""


class SpecError(MotionRegError, ValueError):
    """An invalid body specification or chain definition."""


class PredictorError(MotionRegError, ValueError):
    """A predictor table or formula that cannot be used (missing column, unknown level)."""


class InsufficientDataError(MotionRegError, ValueError):
    """Too few observations to fit what was asked (e.g. fewer samples than basis functions)."""


class NotFittedError(MotionRegError, RuntimeError):
    """An estimator used before ``fit`` was called."""


class UnreachableTargetError(MotionRegError, ValueError):
    """An endpoint that the chain's link lengths cannot span."""


class WriteError(MotionRegError, OSError):
    """An output that could not be written (disk full, read-only target, missing folder,
    an output that is one of the inputs); any existing file is left as it was."""


class ResourceError(MotionRegError, MemoryError):
    """A request that cannot fit in memory, refused before allocating (with the estimate)."""


class OutOfRangeWarning(UserWarning):
    """A predictor value outside the range seen in training (extrapolation)."""

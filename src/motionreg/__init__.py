"""motionreg: regression models of human motion with exact endpoint constraints.

Faraway (2003): motion curves become B-spline coefficients regressed on who
moves and what they do; postures are parameterised in stretch pivot
coordinates so every prediction decodes to a body with exact segment
lengths that reaches exactly the required endpoints.
"""

from __future__ import annotations

from typing import Any

from .datasets import load_dataset, load_ue_adl, save_dataset
from .errors import MotionRegError
from .io import read_motion, write_motion
from .motion import Motion, MotionDataset

__version__ = "0.1.0"


def study(spec: Any, **options: Any) -> Any:
    """Run a design study (:func:`motionreg.studies.run_study`; see ``docs/study.md``).

    Parameters
    ----------
    spec : path or StudySpec
        A study spec TOML file, or a checked :class:`motionreg.studies.StudySpec`.
    **options
        As for :func:`motionreg.studies.run_study` (``workers=``, ``client=``,
        ``scheduler=``, ``overwrite=``, ``progress=``).

    Returns
    -------
    StudyResult

    Examples
    --------
    >>> import motionreg
    >>> motionreg.study("no-such-spec.toml")
    Traceback (most recent call last):
    ...
    motionreg.errors.SpecError: study spec no-such-spec.toml does not exist
    """
    from .studies import run_study

    return run_study(spec, **options)


__all__ = [
    "Motion",
    "MotionDataset",
    "MotionRegError",
    "__version__",
    "load_dataset",
    "load_ue_adl",
    "read_motion",
    "save_dataset",
    "study",
    "write_motion",
]

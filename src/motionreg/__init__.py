"""motionreg: regression models of human motion with exact endpoint constraints.

Faraway (2003): motion curves become B-spline coefficients regressed on who
moves and what they do; postures are parameterised in stretch pivot
coordinates so every prediction decodes to a body with exact segment
lengths that reaches exactly the required endpoints.
"""

from __future__ import annotations

from .datasets import load_dataset, load_ue_adl, save_dataset
from .errors import MotionRegError
from .io import read_motion, write_motion
from .motion import Motion, MotionDataset

__version__ = "0.1.0"

__all__ = [
    "Motion",
    "MotionDataset",
    "MotionRegError",
    "__version__",
    "load_dataset",
    "load_ue_adl",
    "read_motion",
    "save_dataset",
    "write_motion",
]

"""Loader of the UE-ADL seated-reach database (being written; see issue 2)."""

from __future__ import annotations

import os

from ..motion import MotionDataset

__all__ = ["load_ue_adl"]


def load_ue_adl(path: str | os.PathLike[str]) -> MotionDataset:
    """Load the UE-ADL reaches (not yet implemented)."""
    raise NotImplementedError("load_ue_adl is being written")

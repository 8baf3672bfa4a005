"""Datasets: the folder convention and loaders of public data sets."""

from __future__ import annotations

from .folder import load_dataset, save_dataset
from .ue_adl import load_ue_adl

__all__ = ["load_dataset", "load_ue_adl", "save_dataset"]

"""Shared fixtures: the real data in ../shared/data, skipped when absent."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SHARED_DATA = Path(os.environ.get("MOTIONREG_SHARED_DATA", ROOT.parent / "shared" / "data"))


def shared_path(*parts: str) -> Path:
    """A path under ../shared/data; the test is skipped with a reason when absent."""
    p = SHARED_DATA.joinpath(*parts)
    if not p.exists():
        pytest.skip(f"real data not available: {p} is absent (a fresh clone has no ../shared)")
    return p


@pytest.fixture
def ue_adl_dir() -> Path:
    return shared_path("ue_adl")


@pytest.fixture
def pyomeca_dir() -> Path:
    return shared_path("pyomeca_boxlift")


@pytest.fixture
def cmu_dir() -> Path:
    return shared_path("cmu_boxlift")

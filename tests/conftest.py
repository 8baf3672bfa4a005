"""Shared fixtures: the real data in ../shared/data, skipped when absent."""

from __future__ import annotations

import os
from collections.abc import Iterator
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


def _global_state() -> dict[str, object]:
    """Process-wide settings a test might change and forget to put back."""
    import logging
    import warnings

    from motionreg import backend

    return {
        "motionreg.preprocess log level": logging.getLogger("motionreg.preprocess").level,
        "motionreg log level": logging.getLogger("motionreg").level,
        "warnings.showwarning": warnings.showwarning,
        "motionreg.backend.current()": backend.current(),
    }


@pytest.fixture(autouse=True)
def _no_leaked_globals() -> Iterator[None]:
    """Every test leaves the global settings as it found them (else it errors, named)."""
    before = _global_state()
    yield
    after = _global_state()
    changed = {k: (before[k], after[k]) for k in before if after[k] != before[k]}
    assert not changed, f"the test changed global state and did not restore it: {changed}"

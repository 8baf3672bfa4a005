"""The UE-ADL loader's onset and offset against the database's own processed files.

Each ``ADLxxxTHnangles.csv`` starts at the database's onset and ends at its offset;
its ``Finger Velocity`` column (own units and smoothing) is located in the raw
fingertip speed by :func:`motionreg.preprocess.match_offset`. The measured
differences (docs/results.md, "Onset and offset", ``examples/ue_adl_onset.py``):
onset median -2 frames (the database starts 20 ms earlier), offset median 0, 82 % and
76 % of the reaches within 5 frames, none beyond 25 frames.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from conftest import shared_path
from motionreg.datasets import load_ue_adl
from motionreg.io import vicon
from motionreg.preprocess import fill_gaps, lowpass, match_offset, speed


@pytest.fixture(scope="module")
def differences() -> pd.DataFrame:
    root: Path = shared_path("ue_adl")
    ds = load_ue_adl(root, progress=False)
    rows = []
    for m, trial, hand in zip(ds.motions, ds.trials["trial"], ds.trials["hand"], strict=True):
        sub = root / trial[:6]
        fv = pd.read_csv(sub / f"{trial}angles.csv")["Finger Velocity"].to_numpy(float)
        raw = vicon.read(sub / f"{trial}.csv").select([f"{hand}FTP"])
        smooth = lowpass(fill_gaps(raw, max_gap=1.0), 6.0, order=2)
        on_db, _, rms = match_offset(speed(smooth, f"{hand}FTP", smooth=1), fv)
        off_db = on_db + fv.size - 1
        rows.append({"trial": trial, "fit": rms, "end": fv[-1] / fv.max(),
                     "d_on": on_db - m.metadata["onset_frame"],
                     "d_off": off_db - m.metadata["offset_frame"],
                     "d_len": fv.size - m.n_frames})
    return pd.DataFrame(rows)


def test_every_loaded_reach_has_a_processed_file_that_aligns(differences: pd.DataFrame) -> None:
    assert len(differences) >= 235
    # the processed velocity is the raw fingertip speed, rescaled: a close fit everywhere
    assert differences["fit"].median() < 0.06 and differences["fit"].max() < 0.2


def test_onset_and_offset_agree_with_the_database_within_bounds(
        differences: pd.DataFrame) -> None:
    d_on, d_off = differences["d_on"].to_numpy(), differences["d_off"].to_numpy()
    assert -3 <= np.median(d_on) <= 0          # the database starts ~2 frames earlier
    assert -1 <= np.median(d_off) <= 1
    assert np.mean(np.abs(d_on) <= 5) >= 0.75
    assert np.mean(np.abs(d_off) <= 5) >= 0.70
    assert np.abs(d_on).max() <= 20 and np.abs(d_off).max() <= 30
    # the length difference needs no alignment: (db offset - onset) - (loader's)
    assert np.abs(np.median(differences["d_len"])) <= 2


def test_the_database_cuts_where_its_own_velocity_is_near_five_percent(
        differences: pd.DataFrame) -> None:
    """Its smoothed velocity ends at about 5 % of its peak (3 % of a rougher one): the
    two speed signals cross a threshold at different frames where a reach ends slowly
    or with a corrective sub-movement, hence the tails of the differences."""
    assert 0.045 <= differences["end"].median() <= 0.06

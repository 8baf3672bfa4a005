"""moving_arm: side-neutral names for the moving arm of each reach."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from motionreg import Motion, MotionDataset
from motionreg.datasets.ue_adl import ARM_MARKERS, JOINT_CENTRES, moving_arm
from motionreg.errors import DatasetError


def _dataset(hands: list[str]) -> MotionDataset:
    rng = np.random.default_rng(0)
    motions = [Motion(rng.normal(size=(6, len(JOINT_CENTRES), 3)), JOINT_CENTRES, rate=100.0)
               for _ in hands]
    trials = pd.DataFrame({"trial": [f"t{i}" for i in range(len(hands))],
                           "subject": "s", "hand": hands})
    return MotionDataset(motions, trials)


def test_moving_arm_picks_the_moving_side() -> None:
    ds = _dataset(["R", "L"])
    arm = moving_arm(ds)
    assert all(m.markers == ARM_MARKERS for m in arm)
    for m, src, side in zip(arm, ds, ["R", "L"], strict=True):
        np.testing.assert_array_equal(m.marker("SJC"), src.marker(f"{side}SJC"))
        np.testing.assert_array_equal(m.marker("FTP"), src.marker(f"{side}FTP"))
        np.testing.assert_array_equal(m.marker("STRN"), src.marker("STRN"))


def test_moving_arm_rejects_unknown_hand() -> None:
    with pytest.raises(DatasetError, match="'X'"):
        moving_arm(_dataset(["X"]))

"""UE-ADL loader: the functional shoulder centre (``shoulder_centre="functional"``)."""

from __future__ import annotations

import numpy as np
import pytest

from conftest import shared_path
from motionreg.datasets import load_ue_adl
from motionreg.errors import SpecError


def _sd_mm(ds: object, side: str) -> float:
    """Median over reaches of the within-reach SD of |SJC - EJC|, mm."""
    return float(np.median([1000 * np.linalg.norm(m[f"{side}SJC"] - m[f"{side}EJC"], axis=1).std()
                            for m in ds]))  # type: ignore[attr-defined]


def test_functional_centre_keeps_the_upper_arm_rigid() -> None:
    # the glenohumeral centre of rotation is fixed in the humerus, so the upper arm
    # (SJC to the epicondyle midpoint, carried by the upper-arm cluster) keeps its length;
    # the greater-tuberosity marker carried by the shoulder cluster does not
    root = shared_path("ue_adl")
    subjects = ["ADL001", "ADL004"]
    marker = load_ue_adl(root, subjects=subjects, progress=False)
    func = load_ue_adl(root, subjects=subjects, progress=False, shoulder_centre="functional")
    assert list(func.trials["trial"]) == list(marker.trials["trial"])
    for side in "RL":
        assert _sd_mm(func, side) < 0.5 * _sd_mm(marker, side)
        assert _sd_mm(func, side) < 1.5
        # the centre lies inside the shoulder: 2 to 12 cm from the marker
        gap = np.array([np.linalg.norm(a[f"{side}SJC"] - b[f"{side}SJC"], axis=1).mean()
                        for a, b in zip(func, marker, strict=True)])
        assert np.all((gap > 0.02) & (gap < 0.12))
        # only the shoulder point moves
        for a, b in zip(func, marker, strict=True):
            for name in (f"{side}EJC", f"{side}WJC", f"{side}FTP", "STRN"):
                np.testing.assert_array_equal(a[name], b[name])


def test_shoulder_centre_refuses_unknown_values(tmp_path: object) -> None:
    with pytest.raises(SpecError, match="shoulder_centre"):
        load_ue_adl(str(tmp_path), shoulder_centre="acromion")  # type: ignore[call-overload]

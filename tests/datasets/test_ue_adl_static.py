"""Per-subject, per-limb static-trial segment lengths of UE-ADL, and their calibration."""

from __future__ import annotations

from functools import partial

import numpy as np
import pytest

from conftest import shared_path
from motionreg.datasets import load_ue_adl
from motionreg.datasets.ue_adl import (
    ARM_LINKS,
    calibrated_static_lengths,
    lengths_by_motion,
    moving_arm,
    static_lengths,
)
from motionreg.io import vicon
from motionreg.preprocess import static_reference


def test_static_lengths_are_the_static_landmark_distances() -> None:
    root = shared_path("ue_adl")
    table = static_lengths(root, subjects=["ADL001", "ADL002"])
    assert table.columns.tolist() == ["subject", "limb", *ARM_LINKS]
    assert len(table) == 4 and set(table["limb"]) == {"L", "R"}
    # an independent reference: the mean static positions of the landmarks
    raw = vicon.read(root / "ADL002" / "ADL002_static.csv")
    for side in "LR":
        ref = {n: static_reference(raw, [n])[0] for n in
               (f"{side}GTH", f"{side}LEP", f"{side}MEP", f"{side}SPR", f"{side}SPU",
                f"{side}FTP", "STRN")}
        ejc = 0.5 * (ref[f"{side}LEP"] + ref[f"{side}MEP"])
        wjc = 0.5 * (ref[f"{side}SPR"] + ref[f"{side}SPU"])
        row = table[(table["subject"] == "ADL002") & (table["limb"] == side)].iloc[0]
        assert row["SJC-STRN"] == pytest.approx(np.linalg.norm(ref[f"{side}GTH"] - ref["STRN"]))
        assert row["EJC-SJC"] == pytest.approx(np.linalg.norm(ejc - ref[f"{side}GTH"]))
        assert row["EJC-WJC"] == pytest.approx(np.linalg.norm(ejc - wjc))
        assert row["FTP-WJC"] == pytest.approx(np.linalg.norm(ref[f"{side}FTP"] - wjc))
    # physically sensible arm segments
    vals = table[list(ARM_LINKS)].to_numpy()
    assert ((vals > 0.1) & (vals < 0.4)).all()


def test_lengths_by_motion_follow_the_moving_limb_and_calibrate_on_training_only() -> None:
    root = shared_path("ue_adl")
    subjects = ["ADL001", "ADL002", "ADL003"]
    ds = moving_arm(load_ue_adl(root, subjects=subjects, progress=False))
    table = static_lengths(root, subjects=subjects)
    known = lengths_by_motion(ds, table)
    for i in (0, len(ds) - 1):
        s, h = ds.trials["subject"].iloc[i], ds.trials["hand"].iloc[i]
        row = table[(table["subject"] == s) & (table["limb"] == h)].iloc[0]
        assert all(known[k][i] == row[k] for k in ARM_LINKS)
    train = ds.subset(np.flatnonzero(ds.trials["subject"] != "ADL003"))
    test = ds.subset(np.flatnonzero(ds.trials["subject"] == "ADL003"))
    cal = partial(calibrated_static_lengths, table)(train, test)
    raw = lengths_by_motion(test, table)
    for k in ARM_LINKS:
        off = cal[k] - raw[k]
        assert np.allclose(off, off[0])  # one offset per link
    # changing the held-out subject's reaches does not change its calibrated lengths
    moved = test.subset(np.arange(len(test))[::-1])
    np.testing.assert_allclose(calibrated_static_lengths(table, train, moved)["EJC-WJC"],
                               cal["EJC-WJC"][::-1])

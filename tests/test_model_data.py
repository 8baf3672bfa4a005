"""MotionModel on the real UE-ADL reaches and on the synthetic box lifts."""

from __future__ import annotations

import logging
import warnings
from pathlib import Path

import numpy as np
import pytest

import motionreg
from motionreg.datasets.ue_adl import moving_arm
from motionreg.errors import OutOfRangeWarning
from motionreg.model import MotionModel, Partition
from motionreg.synth import PHASES, make_box_lifts


def _check_exact(model: MotionModel, dataset: motionreg.MotionDataset) -> None:
    inputs = model.inputs_from_dataset(dataset)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", OutOfRangeWarning)
        pos, dur, _ = model.predict_positions(inputs, n_frames=30)
    body = model.body_
    idx = {m: j for j, m in enumerate(body.markers)}
    for col, frame in (("start", 0), ("target", -1)):
        want = inputs[[f"{col}_x", f"{col}_y", f"{col}_z"]].to_numpy()
        np.testing.assert_allclose(pos[:, frame, idx[body.primary]], want, atol=1e-9, rtol=0)
    want = inputs[["anchor_x", "anchor_y", "anchor_z"]].to_numpy()
    np.testing.assert_allclose(pos[:, 0, idx[body.anchor]], want, atol=1e-9, rtol=0)
    for a, b in body.links:
        d = np.linalg.norm(pos[:, :, idx[a]] - pos[:, :, idx[b]], axis=-1)
        np.testing.assert_allclose(d, np.broadcast_to(d[:, :1], d.shape), rtol=1e-9)
    assert np.all(np.isfinite(pos)) and np.all((dur > 0.2) & (dur < 5.0))


def test_upper_limb_on_real_reaches(ue_adl_dir: Path) -> None:
    ds = moving_arm(motionreg.load_ue_adl(ue_adl_dir, progress=False,
                                          subjects=["ADL001", "ADL002", "ADL003", "ADL004",
                                                    "ADL005"]))
    model = MotionModel("upper-limb", shrinkage="cv").fit(ds, progress=False)
    assert {tuple(g) for g in model.groups_} == {("across", "L"), ("across", "R"),
                                                  ("forward", "L"), ("forward", "R")}
    _check_exact(model, ds)


def test_box_lift_on_synthetic_lifts(tmp_path: Path, caplog: pytest.LogCaptureFixture) -> None:
    # quiet the gap-filling log of the synthetic gaps; caplog restores the level afterwards
    caplog.set_level(logging.ERROR, logger="motionreg.preprocess")
    ds = make_box_lifts(n_subjects=5, n_targets=6, seed=2, progress=False)
    model = MotionModel("box-lift-23", local=Partition("shelf_z", (0.8,))).fit(
        ds, progress=False)
    assert sorted(g[0] for g in model.groups_) == sorted(PHASES)
    _check_exact(model, ds)
    # the box stays in both hands while it is carried
    inputs = model.inputs_from_dataset(ds)
    carry = inputs[inputs["phase"].isin(["to_shelf", "return_with_box"])]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", OutOfRangeWarning)
        pos, _, info = model.predict_positions(carry, n_frames=20)
    idx = {m: j for j, m in enumerate(model.body_.markers)}
    grip = np.linalg.norm(pos[:, :, idx["LGRIP"]] - pos[:, :, idx["RGRIP"]], axis=-1)
    ok = info["n_clamped"] == 0  # a clamped left arm may pull the grip off the box
    np.testing.assert_allclose(grip[ok], carry["box_width_m"].to_numpy()[ok, None]
                               * np.ones((1, 20)), rtol=1e-9)
    again = MotionModel.load(model.save(tmp_path / "lift.npz"))
    np.testing.assert_array_equal(again.predict_positions(carry.iloc[:3])[0],
                                  model.predict_positions(carry.iloc[:3])[0])

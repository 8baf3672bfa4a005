"""Predictions equal those of the engine before the redesign (issue 15), to 1e-12.

``engine_fixture.npz`` was written by ``make_engine_fixture.py`` with the code
of commit e121e46: the same data (stored in the fixture, positions rounded to
float32 before that code fitted them), the same model options, the predictions
of that code's default path (the compiled program with the fused row kernel
where it applied) and the texts of the errors of a few bad inputs. Here the
same models are refitted with the current code and every backend must give
the old positions, durations and clamp counts to 1e-12 relative to the
positions' size, and the same errors.
The one deliberate change: the unreachable-target error now numbers rows from
1, as every other prediction error does (it said "row 3" for the fourth row).
"""

from __future__ import annotations

import json
import re
import warnings
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import pytest

from motionreg import Motion, MotionDataset
from motionreg.alternatives import NearestNeighbourModel
from motionreg.backend import use_backend
from motionreg.model import MotionModel
from motionreg.model.local import local_from_dict

FIXTURE = Path(__file__).with_name("engine_fixture.npz")


def _dataset(z: Any, prefix: str) -> MotionDataset:
    meta = json.loads(z[prefix + "meta"].tobytes())
    motions = [Motion(z[f"{prefix}pos{i}"].astype(np.float64), meta["markers"][i],
                      times=z[f"{prefix}t{i}"],
                      name=name) for i, name in enumerate(meta["names"])]
    return MotionDataset(motions, pd.DataFrame(meta["trials"]), pd.DataFrame(meta["subjects"]))


@pytest.fixture(scope="module")
def fixture() -> dict[str, Any]:
    z = np.load(FIXTURE)
    return {"z": z, "cases": json.loads(z["cases"].tobytes()),
            "arms": _dataset(z, "arms_"), "lifts": _dataset(z, "lifts_")}


CASES = ["arm_default", "arm_polar_fixed", "arm_plane_each", "arm_partition", "arm_kernel",
         "arm_nn", "lift_default"]


@pytest.mark.parametrize("name", CASES)
def test_predictions_equal_the_old_engine(fixture: dict[str, Any], name: str) -> None:
    case = fixture["cases"][name]
    z = fixture["z"]
    opts = dict(case["options"])
    if case["local"] is not None:
        opts["local"] = local_from_dict(case["local"])
    cls = NearestNeighbourModel if case["class"] == "NearestNeighbourModel" else MotionModel
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        model = cls(**opts).fit(fixture[case["data"]], progress=False)
    assert model.hand_curves_ == case["chosen"]["hand_curves"]
    assert model.shrinkage_ == case["chosen"]["shrinkage"]  # the grid's values, exactly
    table = pd.DataFrame(case["table"])
    for n_frames, old_paths in ((2, ("fused",)), (23, ("fused",))):
        for old in old_paths:
            key = f"{name}_{old}_{n_frames}"
            ref_pos, ref_dur, ref_ncl = (z[key + "_pos"], z[key + "_dur"], z[key + "_ncl"])
            scale = float(np.nanmax(np.abs(ref_pos)))
            for backend in ("numba", "numpy"):
                with warnings.catch_warnings():
                    warnings.simplefilter("ignore")
                    pos, dur, info = model.predict_positions(table, n_frames=n_frames,
                                                             backend=backend)
                assert np.array_equal(np.isnan(pos), np.isnan(ref_pos)), (key, backend)
                np.testing.assert_allclose(pos, ref_pos, rtol=0, atol=1e-12 * scale,
                                           err_msg=f"{key} by {backend}")
                np.testing.assert_allclose(dur, ref_dur, rtol=1e-12)
                np.testing.assert_array_equal(info["n_clamped"], ref_ncl)
    bad_tables = {"unreachable": table.copy(), "text": table.assign(stature_m=["x"] * len(table)),
                  "absurd": table.assign(stature_m=160.0),
                  "missing": table.drop(columns=["target_y"])}
    bad_tables["unreachable"].loc[3, "target_x"] += 5.0
    for label, tab in bad_tables.items():
        expected = case["errors"][label]
        if label == "unreachable":  # rows are now numbered from 1 (see the module docstring)
            expected = re.sub(r"\(row (\d+) of", lambda m: f"(row {int(m[1]) + 1} of", expected)
        for backend in ("numba", "numpy"):
            with warnings.catch_warnings(), use_backend(backend):  # type: ignore[arg-type]
                warnings.simplefilter("ignore")
                with pytest.raises(Exception) as err:
                    model.predict_positions(tab, n_frames=5)
            assert f"{type(err.value).__name__}: {err.value}" == expected, (label, backend)

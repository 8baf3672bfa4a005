"""Curve figures: path parameters against closed forms, beta(t) and mean bands of a model."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from scipy import stats

from helpers.arm_data import make_arm_reaches
from motionreg import Motion, MotionDataset, trajectory
from motionreg.errors import DatasetError, PredictorError, SpecError, UnknownMarkerError
from motionreg.model import MotionModel
from motionreg.viz.curves import (
    beta_curves,
    mean_band_curves,
    path_curves,
    plot_beta,
    plot_mean_band,
    plot_path_curves,
)

FORMULA = "stature_m + target_x + target_y + target_z"


def _reach(amp: float, side: float, n: int = 201, shift: float = 0.0) -> np.ndarray:
    """Min-jerk progress along +Y (0.5 m), bowed by sin(pi t): amp up, side to the right."""
    t = np.linspace(0, 1, n)
    p = 10 * t**3 - 15 * t**4 + 6 * t**5
    bow = np.sin(np.pi * t)
    path = np.zeros((n, 3))
    path[:, 1] = 0.5 * p
    path[:, 2] = 1.0 + amp * bow
    path[:, 0] = shift + side * bow
    return path


@pytest.fixture
def reaches() -> MotionDataset:
    """Four reaches of two subjects; the hand bows up (a), to the right (b) or both."""
    motions, rows = [], []
    specs = [("S1", 0.05, 0.0), ("S1", 0.08, 0.0), ("S2", 0.0, 0.04), ("S2", 0.03, 0.03)]
    for i, (s, a, b) in enumerate(specs):
        hand = _reach(a, b)
        pos = np.stack([hand, hand - [0.0, 0.1, 0.0]], axis=1)
        motions.append(Motion(pos, ["HAND", "ELBOW"], rate=100.0, name=f"m{i}"))
        rows.append({"trial": f"m{i}", "subject": s, "target": 1 + i % 2})
    gap = motions[0].positions.copy()
    gap[50:55, 0] = np.nan  # a gap in HAND: left out of the curves
    motions.append(Motion(gap, ["HAND", "ELBOW"], rate=100.0, name="gap"))
    rows.append({"trial": "gap", "subject": "S2", "target": 1})
    subjects = pd.DataFrame({"subject": ["S1", "S2"], "stature_m": [1.7, 1.8]})
    return MotionDataset(motions, pd.DataFrame(rows), subjects)


def test_path_curves_match_closed_forms(reaches: MotionDataset) -> None:
    t, r, table = path_curves(reaches, "HAND", "radial")
    assert list(table["trial"]) == ["m0", "m1", "m2", "m3"]  # the gappy motion is left out
    amps = [0.05, 0.08, 0.04, np.hypot(0.03, 0.03)]
    for tt, rr, a in zip(t, r, amps, strict=True):
        np.testing.assert_allclose(tt, np.linspace(0, 1, 201))
        np.testing.assert_allclose(rr, a * np.sin(np.pi * tt), atol=1e-12)
    # angle: 0 for a bow straight up (projection of the vertical), +90 deg towards e x up = +X
    _, phi, _ = path_curves(reaches, "HAND", "angle")
    inner = slice(1, -1)
    np.testing.assert_allclose(phi[0][inner], 0.0, atol=1e-12)
    np.testing.assert_allclose(phi[2][inner], np.pi / 2, atol=1e-12)
    np.testing.assert_allclose(phi[3][inner], np.pi / 4, atol=1e-12)
    # axial velocity: the derivative of the min-jerk progress (2nd-order differences)
    _, v, _ = path_curves(reaches, "HAND", "v")
    tt = t[0]
    np.testing.assert_allclose(v[0], 30 * tt**2 - 60 * tt**3 + 30 * tt**4, atol=2e-3)
    # the same numbers as the trajectory module
    ref = trajectory.encode(reaches[1].marker("HAND"))
    np.testing.assert_allclose(r[1], ref[1], atol=0)


def test_path_curves_select_and_errors(reaches: MotionDataset) -> None:
    _, _, table = path_curves(reaches, "HAND", select={"target": 2})
    assert list(table["trial"]) == ["m1", "m3"]
    _, _, table = path_curves(reaches, "HAND", select={"subject": "S2", "target": "1"})
    assert list(table["trial"]) == ["m2"]
    with pytest.raises(SpecError, match="unknown path parameter 'curl'"):
        path_curves(reaches, "HAND", "curl")
    with pytest.raises(UnknownMarkerError, match="FOOT"):
        path_curves(reaches, "FOOT")
    with pytest.raises(DatasetError, match="no motion has"):
        path_curves(reaches, "HAND", select={"target": 7})
    with pytest.raises(DatasetError, match="no such column"):
        path_curves(reaches, "HAND", select={"shelf": 1})


def test_plot_path_curves_draws_one_line_per_motion(reaches: MotionDataset,
                                                    tmp_path: Path) -> None:
    out = tmp_path / "fig1.png"
    fig = plot_path_curves(reaches, "HAND", "radial", path=out)
    (ax,) = fig.axes
    lines = ax.get_lines()
    assert len(lines) == 4
    _, r, _ = path_curves(reaches, "HAND")
    for line, rr in zip(lines, r, strict=True):
        np.testing.assert_allclose(line.get_ydata(), 100 * rr)  # centimetres
    # one colour and one legend entry per subject
    assert lines[0].get_color() == lines[1].get_color() != lines[2].get_color()
    assert [t.get_text() for t in ax.get_legend().get_texts()] == ["S1", "S2"]
    assert out.read_bytes()[:4] == b"\x89PNG"
    with pytest.raises(DatasetError, match="cannot colour by"):
        plot_path_curves(reaches, "HAND", color_by="colour")


# ------------------------------------------------------------------ model curves
@pytest.fixture(scope="module")
def arm_model() -> tuple[MotionModel, MotionDataset]:
    ds = make_arm_reaches(n_subjects=6, n_targets=4, n_reps=2, seed=3)
    return MotionModel("upper-limb", formula=FORMULA, hand_curves="polar").fit(
        ds, progress=False), ds


def test_beta_curves_are_the_regression_beta_with_t_bands(
        arm_model: tuple[MotionModel, MotionDataset]) -> None:
    model, _ = arm_model
    (gk,) = list(model.submodels_)
    reg = model.submodels_[gk][0].reg
    names = model.submodels_[gk][0].curve_names
    t, b, lo, hi = beta_curves(model, "stature_m", curve="FTP.r", n_t=51)
    j, k = reg.design_.column_names.index("stature_m"), names.index("FTP.r")
    np.testing.assert_allclose(b, reg.beta(t)[j, k], atol=1e-14)
    crit = stats.t.ppf(0.975, reg.df_resid_)
    se = reg.beta_se(t)[j, k]
    np.testing.assert_allclose(hi - b, crit * se, rtol=1e-10, atol=1e-15)
    np.testing.assert_allclose(b - lo, crit * se, rtol=1e-10, atol=1e-15)
    # r(t) has its end basis functions dropped: beta and band vanish at t = 0 and 1
    assert abs(b[0]) < 1e-12 and abs(b[-1]) < 1e-12 and abs(hi[0] - lo[0]) < 1e-12
    # a wider band at a lower level
    _, _, lo99, hi99 = beta_curves(model, "stature_m", curve="FTP.r", n_t=51, alpha=0.01)
    assert np.all(hi99 - lo99 >= hi - lo - 1e-15) and np.any(hi99 - lo99 > hi - lo)
    with pytest.raises(PredictorError, match="no term 'age'"):
        beta_curves(model, "age")
    with pytest.raises(SpecError, match=r"no curve 'FTP\.z'"):
        beta_curves(model, "stature_m", curve="FTP.z")
    with pytest.raises(PredictorError, match="no model for group"):
        beta_curves(model, "stature_m", group="across|L")


def test_mean_band_is_the_predicted_motions_radial_deviation(
        arm_model: tuple[MotionModel, MotionDataset]) -> None:
    """Independent check: encode the predicted fingertip path and compare its r(t)."""
    model, ds = arm_model
    rows = model.inputs_from_dataset(ds).iloc[[0, 5, 9]].reset_index(drop=True)
    _t, mean, lo, hi = mean_band_curves(model, rows, curve="FTP.r", n_t=201)
    pos, _, _ = model.predict_positions(rows, n_frames=201)
    ftp = model.body_.markers.index("FTP")
    r_path = trajectory.encode(pos[:, :, ftp])[:, 1]
    np.testing.assert_allclose(r_path, np.abs(mean), atol=1e-9)
    assert np.all(lo <= mean + 1e-15) and np.all(mean <= hi + 1e-15)
    _, _, plo, phi = mean_band_curves(model, rows, curve="FTP.r", n_t=201, prediction=True)
    assert np.all(plo <= lo + 1e-15) and np.all(phi >= hi - 1e-15)
    with pytest.raises(PredictorError, match="lack"):
        mean_band_curves(model, rows.drop(columns=["target_x"]))


def test_plot_beta_and_mean_band(arm_model: tuple[MotionModel, MotionDataset],
                                 tmp_path: Path) -> None:
    model, ds = arm_model
    fig = plot_beta(model, ["Intercept", "stature_m"], path=tmp_path / "beta.png")
    assert len(fig.axes) == 2
    _t, b, _, _ = beta_curves(model, "stature_m")
    line = next(ln for ln in fig.axes[1].get_lines() if ln.get_label().startswith("beta"))
    np.testing.assert_allclose(line.get_ydata(), b)
    assert (tmp_path / "beta.png").read_bytes()[:4] == b"\x89PNG"
    rows = model.inputs_from_dataset(ds).iloc[[0, 3]]
    fig = plot_mean_band(model, rows, labels=["a", "b"], path=tmp_path / "mean.svg")
    assert [ln.get_label() for ln in fig.axes[0].get_lines()] == ["a", "b"]
    assert b"<svg" in (tmp_path / "mean.svg").read_bytes()[:2000]
    with pytest.raises(SpecError, match="labels"):
        plot_mean_band(model, rows, labels=["only one"])

"""Tests of motionreg.evaluate: the metric, summaries, JSON, protocols and the report."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import pytest

from helpers.arm_data import make_arm_reaches
from helpers.images import assert_figure
from motionreg import alternatives as alt
from motionreg.body import load_body
from motionreg.errors import DatasetError, PredictorError
from motionreg.evaluate import (
    EvaluationResult,
    cross_validate,
    evaluate_fitted,
    fit_and_evaluate,
    folds,
    motion_errors,
    summarise,
    write_report,
)
from motionreg.model import MotionModel
from motionreg.motion import MotionDataset

BODY = "upper-limb"


@pytest.fixture(scope="module")
def reaches() -> MotionDataset:
    return make_arm_reaches(5, 4, 2, rate=40.0, seed=3, noise=0.001)


@pytest.fixture(scope="module")
def model_same(reaches: MotionDataset) -> EvaluationResult:
    return fit_and_evaluate(lambda: MotionModel(BODY), reaches, progress=False)


# ------------------------------------------------------------------ metric
def test_constant_offset_gives_its_length() -> None:
    rng = np.random.default_rng(0)
    obs = [rng.normal(size=(n, 2, 3)) for n in (5, 17, 40)]
    d = np.array([0.3, -0.4, 1.2])  # |d| = 1.3
    err = motion_errors([o + d for o in obs], obs, ["A", "B"])
    assert list(err.columns) == ["motion", "marker", "error_m"]
    assert len(err) == 6
    np.testing.assert_allclose(err["error_m"], 1.3, rtol=1e-12)


def test_linear_drift_gives_half() -> None:
    """Error growing linearly from 0 to d over evenly spaced frames averages d / 2."""
    n, d = 33, 0.08
    t = np.linspace(0, 1, n)
    obs = np.zeros((1, n, 1, 3))
    pred = obs.copy()
    pred[0, :, 0, 2] = d * t
    err = motion_errors(pred, obs, ["FTP"])
    assert err["error_m"].iloc[0] == pytest.approx(d / 2, rel=1e-12)


def test_gaps_are_left_out_and_unpredicted_markers_are_nan() -> None:
    obs = np.zeros((1, 10, 2, 3))
    obs[0, 3:5, 0] = np.nan  # a gap in the observation
    pred = np.zeros_like(obs)
    pred[0, :, 0, 0] = np.arange(10.0)  # error k at frame k
    pred[0, :, 1] = np.nan  # a marker the method does not predict
    err = motion_errors(pred, obs, ["A", "B"])
    expected = np.mean([k for k in range(10) if k not in (3, 4)])
    assert err["error_m"].iloc[0] == pytest.approx(expected)
    assert np.isnan(err["error_m"].iloc[1])
    s = summarise(err)
    assert "B" not in s.index and s.loc["A", "n"] == 1


def test_shape_mismatch_raises() -> None:
    from motionreg.errors import ShapeError

    with pytest.raises(ShapeError, match="must agree"):
        motion_errors([np.zeros((4, 2, 3))], [np.zeros((5, 2, 3))], ["A", "B"])


def test_summarise_matches_numpy() -> None:
    rng = np.random.default_rng(1)
    e = rng.gamma(2.0, 0.01, size=(101, 3))
    err = pd.DataFrame({"motion": np.repeat(np.arange(101), 3),
                        "marker": np.tile(["A", "B", "C"], 101), "error_m": e.ravel()})
    s = summarise(err)
    assert list(s.index) == ["A", "B", "C", "all"]
    for j, m in enumerate("ABC"):
        assert s.loc[m, "median_error_m"] == pytest.approx(np.median(e[:, j]))
        assert s.loc[m, "mean_error_m"] == pytest.approx(np.mean(e[:, j]))
        assert s.loc[m, "p90_error_m"] == pytest.approx(np.percentile(e[:, j], 90))
        assert s.loc[m, "n"] == 101
    assert s.loc["all", "median_error_m"] == pytest.approx(np.median(e.mean(axis=1)))


# ------------------------------------------------------------------ results and JSON
def test_json_schema_and_constraints_of_the_model(reaches: MotionDataset, tmp_path: Path,
                                                  model_same: EvaluationResult) -> None:
    res = model_same
    doc = json.loads(res.to_json(tmp_path / "r.json"))
    assert json.loads((tmp_path / "r.json").read_text()) == doc
    assert isinstance(doc["n_motions"], int) and doc["n_motions"] == len(reaches)
    assert set(doc["markers"]) == set(load_body(BODY).markers)
    for v in doc["markers"].values():
        assert set(v) == {"median_error_m", "mean_error_m", "p90_error_m"}
        assert all(isinstance(x, float) and x >= 0 for x in v.values())
    assert isinstance(doc["endpoint_error_max_m"], float)
    assert isinstance(doc["link_length_error_max_m"], float)
    # the model meets its endpoints and keeps the lengths it used
    assert doc["endpoint_error_max_m"] <= 1e-9
    assert doc["link_length_error_max_m"] <= 1e-9
    assert res.extra["link_length_reference"] == "model"
    assert res.protocol == "same-data"


def test_evaluate_fitted_equals_fit_and_evaluate(reaches: MotionDataset,
                                                 model_same: EvaluationResult) -> None:
    m = MotionModel(BODY).fit(reaches, progress=False)
    a = evaluate_fitted(m, reaches)
    pd.testing.assert_frame_equal(a.summary, model_same.summary)


def test_nonuniform_frames_are_interpolated(reaches: MotionDataset) -> None:
    """A motion with uneven frame times is scored at its own normalised times."""
    m = MotionModel(BODY).fit(reaches, progress=False)
    mo = reaches.motions[0]
    keep = np.r_[0:5, 6:mo.n_frames:2]
    if keep[-1] != mo.n_frames - 1:
        keep = np.r_[keep, mo.n_frames - 1]
    sub = mo.replace(positions=mo.positions[keep], times=mo.times[keep])
    ds = MotionDataset([sub], reaches.trials.iloc[[0]], reaches.subjects)
    full = evaluate_fitted(m, reaches.subset([0]))
    part = evaluate_fitted(m, ds)
    # same motion, fewer frames: close to the full-frame error, endpoints still exact
    assert part.median("FTP") == pytest.approx(full.median("FTP"), rel=0.25, abs=2e-3)
    assert part.endpoint_error_max_m <= 1e-9


# ------------------------------------------------------------------ protocols
class SpyModel:
    """Records its training subjects; refuses to predict any of them."""

    def __init__(self, column: str = "subject") -> None:
        self.column = column

    def fit(self, dataset: MotionDataset, *, progress: bool = True) -> SpyModel:
        self.body_ = load_body(BODY)
        self.seen_ = set(dataset.table()[self.column].astype(str))
        return self

    def predict_positions(self, table: pd.DataFrame, *, n_frames: int = 50
                          ) -> tuple[Any, Any, dict[str, Any]]:
        leaked = set(table[self.column].astype(str)) & self.seen_
        if leaked:
            raise PredictorError(f"held-out {self.column} {sorted(leaked)} was in training")
        n = len(table)
        pos = np.zeros((n, n_frames, len(self.body_.markers), 3))
        pos[:] = float(len(self.seen_))  # encodes the number of training values
        return pos, np.ones(n), {}


@pytest.mark.parametrize("n_jobs", [1, 2])
@pytest.mark.parametrize("by", ["subject", "target"])
def test_cv_never_trains_on_the_held_out_value(reaches: MotionDataset, by: str,
                                               n_jobs: int) -> None:
    res = cross_validate(lambda: SpyModel(by), reaches, by=by, n_jobs=n_jobs, progress=False)
    n_values = reaches.table()[by].nunique()
    assert res.extra["n_folds"] == n_values
    assert res.protocol == f"leave-one-{by}-out"
    # every motion scored exactly once, in the fold of its own value
    mot = res.motions
    assert sorted(mot["motion"]) == list(range(len(reaches)))
    assert (mot["fold"].to_numpy() == reaches.table()[by].astype(str).to_numpy()).all()
    assert set(res.errors["motion"]) == set(range(len(reaches)))


def test_spy_catches_a_leak(reaches: MotionDataset) -> None:
    """The spy really detects training on the predicted subject (fit on everything)."""
    with pytest.raises(PredictorError, match="was in training"):
        fit_and_evaluate(lambda: SpyModel("subject"), reaches, progress=False)


def test_leave_one_target_out_needs_a_target_column(reaches: MotionDataset) -> None:
    ds = MotionDataset(reaches.motions, reaches.trials.drop(columns=["target"]),
                       reaches.subjects)
    with pytest.raises(DatasetError, match="UE-ADL reaches have none"):
        folds(ds, "target")
    names = [n for n, _ in folds(reaches, "subject")]
    assert names == list(pd.unique(reaches.trials["subject"]))


def test_cv_oracle_on_new_subject_fails_naming_the_fold(reaches: MotionDataset) -> None:
    with pytest.raises(PredictorError, match="fold"):
        cross_validate(lambda: alt.oracle_model(BODY, reaches), reaches, n_jobs=1,
                       progress=False)


def test_cv_is_worse_than_same_data_and_parallel_equals_serial(reaches: MotionDataset) -> None:
    def mk() -> MotionModel:
        return MotionModel(BODY, formula="stature_m + target_x + target_y + target_z")
    ds = reaches.select(subject=["S00", "S01", "S02", "S03"])
    same = fit_and_evaluate(mk, ds, progress=False)
    cv1 = cross_validate(mk, ds, n_jobs=1, progress=False)
    cv2 = cross_validate(mk, ds, n_jobs=2, progress=False)
    pd.testing.assert_frame_equal(cv1.summary, cv2.summary)
    assert cv1.median("all") > same.median("all")
    assert cv1.endpoint_error_max_m <= 1e-9 and cv1.link_length_error_max_m <= 1e-9


# ------------------------------------------------------------------ report
def test_write_report(reaches: MotionDataset, tmp_path: Path,
                      model_same: EvaluationResult) -> None:
    res = {"model": model_same,
           "min-jerk": fit_and_evaluate(lambda: alt.MinimumJerkModel(BODY), reaches,
                                        progress=False)}
    p = write_report(res, tmp_path / "rep.md", title="Test report", command="python x.py")
    text = p.read_text()
    assert text.startswith("# Test report")
    assert "| model |" in text and "| min-jerk |" in text and "python x.py" in text
    for f in ("rep_by_marker.png", "rep_paths.png", "rep_stature.png"):
        assert_figure(tmp_path / f)  # a decodable, drawn figure
        assert f"]({f})" in text
    # the report's table holds the results' own figures, in cm
    for name, r in res.items():
        row = next(ln for ln in text.splitlines() if ln.startswith(f"| {name} |"))
        assert f"{100 * r.median('all'):.2f}" in row, (row, r.median("all"))


def test_unreachable_target_is_counted_not_fatal(reaches: MotionDataset) -> None:
    """A target out of the predicted person's reach: that motion is NaN and counted."""
    m = MotionModel(BODY).fit(reaches, progress=False)
    bad = reaches.motions[2]
    pos = bad.positions.copy()
    pos[-1, bad.index("FTP")] += np.array([0.0, 3.0, 0.0])  # 3 m further forward
    motions = list(reaches.motions)
    motions[2] = bad.replace(positions=pos)
    ds = MotionDataset(motions, reaches.trials, reaches.subjects)
    res = evaluate_fitted(m, ds)
    assert res.extra["n_unreachable"] == 1
    assert res.extra["unreachable_trials"] == [str(reaches.trials["trial"].iloc[2])]
    assert res.errors.loc[res.errors["motion"] == 2, "error_m"].isna().all()
    assert res.summary.loc["FTP", "n"] == len(reaches) - 1
    assert res.endpoint_error_max_m <= 1e-9


def test_oracle_ratios(reaches: MotionDataset, model_same: EvaluationResult) -> None:
    """Per marker: model median / the smaller oracle median; 1 against itself."""
    from motionreg import alternatives as alt
    from motionreg.errors import SpecError
    from motionreg.evaluate import oracle_ratios

    polar = fit_and_evaluate(lambda: alt.oracle_model(BODY, reaches, hand_curves="polar"),
                             reaches, progress=False)
    plane = fit_and_evaluate(lambda: alt.oracle_model(BODY, reaches, hand_curves="plane"),
                             reaches, progress=False)
    r = oracle_ratios(model_same, [polar, plane])
    assert list(r) == [*(m for m in model_same.summary.index if m != "all"), "all"]
    for m, v in r.items():
        assert v == pytest.approx(model_same.median(m) / min(polar.median(m), plane.median(m)),
                                  rel=1e-15)
    assert all(v == 1.0 for v in oracle_ratios(polar, [polar]).values())
    with pytest.raises(SpecError, match="at least one oracle"):
        oracle_ratios(model_same, [])

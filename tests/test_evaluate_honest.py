"""Tests of the honest comparisons of motionreg.evaluate: the subject-level bootstrap,
the real-time error and the predicted duration, the common link-length reference."""

from __future__ import annotations

import itertools

import numpy as np
import pandas as pd
import pytest

from helpers.arm_data import make_arm_reaches
from motionreg import alternatives as alt
from motionreg.errors import SpecError
from motionreg.evaluate import (
    EvaluationResult,
    clock_errors,
    compare_results,
    comparison_table,
    cross_validate,
    fit_and_evaluate,
    motion_errors,
    paired_bootstrap,
    summarise,
)
from motionreg.model import MotionModel
from motionreg.motion import MotionDataset

BODY = "upper-limb"


@pytest.fixture(scope="module")
def reaches() -> MotionDataset:
    return make_arm_reaches(5, 4, 2, rate=40.0, seed=3, noise=0.001)


# ------------------------------------------------------------------ bootstrap
def _data(n_subjects: int, per: int, seed: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    sizes = rng.integers(1, per + 1, n_subjects)
    cl = np.repeat([f"s{k}" for k in range(n_subjects)], sizes)
    eff = rng.normal(0, 0.01, n_subjects)[np.repeat(np.arange(n_subjects), sizes)]
    y = rng.uniform(0.01, 0.05, cl.size)
    x = y + eff + rng.normal(0, 0.003, cl.size)
    return x, y, cl


@pytest.mark.parametrize("stat", ["median", "mean"])
def test_every_replicate_equals_the_brute_force_resample(stat: str) -> None:
    """Each replicate is stat(x) - stat(y) over the explicitly expanded resample."""
    x, y, cl = _data(5, 4, 0)
    iv = paired_bootstrap(x, y, cl, stat=stat, n_boot=300, seed=4)
    f = np.median if stat == "median" else np.mean
    labels = np.array(iv.clusters)
    for r in range(iv.n_boot):
        # each drawn cluster's rows appear as often as the cluster is drawn
        take = np.concatenate([np.tile(np.flatnonzero(cl == lab), c)
                               for lab, c in zip(labels, iv.counts[r], strict=True)])
        assert iv.draws[r] == pytest.approx(f(x[take]) - f(y[take]), abs=1e-15)
    assert iv.counts.sum(axis=1).tolist() == [5] * iv.n_boot
    assert iv.estimate == pytest.approx(f(x) - f(y), abs=1e-15)


def test_bootstrap_distribution_matches_exhaustive_enumeration() -> None:
    """4 subjects: the 4^4 equally likely ordered draws give the exact bootstrap
    distribution; the sampled replicates match its mean, sd and quantiles."""
    x, y, cl = _data(4, 3, 1)
    labels = sorted(set(cl))
    exact = []
    for draw in itertools.product(range(4), repeat=4):
        take = np.concatenate([np.flatnonzero(cl == labels[k]) for k in draw])
        exact.append(np.median(x[take]) - np.median(y[take]))
    exact_a = np.array(exact)
    iv = paired_bootstrap(x, y, cl, n_boot=40000, seed=2)
    assert iv.draws.mean() == pytest.approx(exact_a.mean(), abs=3 * exact_a.std() / 200 + 1e-12)
    assert iv.draws.std() == pytest.approx(exact_a.std(), rel=0.03)
    # the percentile interval: within one step of the exact discrete quantiles
    lo, hi = np.quantile(exact_a, [0.025, 0.975])
    srt = np.sort(np.unique(exact_a))
    step = np.max(np.diff(srt))
    assert abs(iv.low - lo) <= step and abs(iv.high - hi) <= step


def test_mean_bootstrap_sd_has_the_closed_form() -> None:
    """Equal cluster sizes, stat mean: the bootstrap variance of the mean difference is
    the population variance of the cluster mean differences over the number of clusters."""
    rng = np.random.default_rng(5)
    n_c, per = 10, 6
    cl = np.repeat(np.arange(n_c), per)
    d_c = rng.normal(0, 0.01, n_c)
    y = rng.uniform(0.01, 0.05, n_c * per)
    x = y + d_c[cl] + rng.normal(0, 0.002, n_c * per)
    iv = paired_bootstrap(x, y, cl, stat="mean", n_boot=40000, seed=0)
    means = (x - y).reshape(n_c, per).mean(axis=1)
    sd = np.sqrt(means.var() / n_c)
    assert iv.draws.std() == pytest.approx(sd, rel=0.02)
    assert iv.draws.mean() == pytest.approx((x - y).mean(), abs=3 * sd / 200)


def test_cluster_bootstrap_is_wider_than_a_motion_bootstrap() -> None:
    """Correlated errors within subjects: resampling subjects (the honest interval) is
    wider than pretending each motion is its own subject."""
    x, y, cl = _data(8, 10, 3)
    by_subject = paired_bootstrap(x, y, cl, n_boot=3000)
    by_motion = paired_bootstrap(x, y, np.arange(x.size), n_boot=3000)
    assert by_subject.high - by_subject.low > 1.5 * (by_motion.high - by_motion.low)


def test_bootstrap_is_reproducible_and_checks_its_input() -> None:
    x, y, cl = _data(6, 4, 2)
    a, b = paired_bootstrap(x, y, cl, seed=7), paired_bootstrap(x, y, cl, seed=7)
    assert (a.low, a.high) == (b.low, b.high)
    xn = x.copy()
    xn[0] = np.nan  # a NaN pair is left out
    assert paired_bootstrap(xn, y, cl).estimate == pytest.approx(
        np.median(x[1:]) - np.median(y[1:]))
    with pytest.raises(SpecError, match="stat"):
        paired_bootstrap(x, y, cl, stat="max")
    with pytest.raises(SpecError, match="same length"):
        paired_bootstrap(x[:-1], y, cl)
    with pytest.raises(SpecError, match="at least 2 clusters"):
        paired_bootstrap(x, y, np.zeros(x.size))
    with pytest.raises(SpecError, match="level"):
        paired_bootstrap(x, y, cl, level=95)


def _scored(errors_m: np.ndarray, subjects: np.ndarray, method: str) -> EvaluationResult:
    n = errors_m.size
    e = pd.DataFrame({"motion": np.arange(n), "marker": "FTP", "subject": subjects,
                      "error_m": errors_m})
    return EvaluationResult(e, summarise(e), 0.0, 0.0, pd.DataFrame({"motion": np.arange(n)}),
                            method=method)


def test_compare_results_reports_a_tie_as_a_tie() -> None:
    _, y, cl = _data(8, 6, 4)
    same = compare_results(_scored(y + 1e-4 * np.sin(np.arange(y.size)), cl, "a"),
                           _scored(y, cl, "b"))
    assert same.loc["FTP", "verdict"] == "tie"
    assert same.loc["FTP", "low_m"] < 0 < same.loc["FTP", "high_m"]
    worse = compare_results(_scored(y + 0.01, cl, "a"), _scored(y, cl, "b"))
    assert worse.loc["FTP", "verdict"] == "higher"
    assert list(worse.index) == ["FTP", "all"]
    table = comparison_table({"a": _scored(y + 0.01, cl, "a"), "b": _scored(y, cl, "b")}, "b")
    assert "**+1.00 [1.00, 1.00]**" in table
    with pytest.raises(SpecError, match="reference"):
        comparison_table({"a": _scored(y, cl, "a")}, "c")
    other = _scored(y, np.array(["z"] * y.size), "c")
    with pytest.raises(SpecError, match="different subjects"):
        compare_results(_scored(y, cl, "a"), other)


# ------------------------------------------------------------------ real time
def test_clock_error_of_a_right_path_at_the_right_speed_is_the_normalised_one() -> None:
    rng = np.random.default_rng(0)
    obs = [rng.normal(size=(n, 2, 3)) for n in (5, 17)]
    pred = [o + np.array([0.0, 0.0, 0.01]) for o in obs]
    c = clock_errors(pred, [0.4, 1.6], obs, [0.4, 1.6], ["A", "B"])
    n = motion_errors(pred, obs, ["A", "B"])
    np.testing.assert_allclose(c["error_m"], n["error_m"], rtol=1e-12)


def test_clock_error_holds_the_last_posture() -> None:
    """A reach predicted at twice the observed duration: closed form of the mean distance
    over the clock, the observation holding its end for the second half."""
    n = 201
    t = np.linspace(0.0, 1.0, n)
    obs = np.zeros((1, n, 1, 3))
    obs[0, :, 0, 0] = t            # 1 m in 1 s
    e = clock_errors(obs, [2.0], obs, [1.0], ["FTP"])["error_m"].iloc[0]
    clock = np.arange(401) * 0.005
    ref = np.abs(np.minimum(clock, 1.0) - clock / 2).mean()
    assert e == pytest.approx(ref, rel=1e-12)
    # predicted shorter: the prediction holds its end while the observation goes on
    e2 = clock_errors(obs, [0.5], obs, [1.0], ["FTP"])["error_m"].iloc[0]
    clock = np.arange(201) * 0.005
    assert e2 == pytest.approx(np.abs(np.minimum(clock / 0.5, 1.0) - clock).mean(), rel=1e-12)
    # no duration: NaN, left out of the summary
    assert np.isnan(clock_errors(obs, [np.nan], obs, [1.0], ["FTP"])["error_m"].iloc[0])


def test_duration_and_real_time_error_are_scored(reaches: MotionDataset) -> None:
    res = cross_validate(lambda: MotionModel(BODY), reaches, by="subject", n_jobs=1,
                         progress=False)
    mot = res.motions
    obs = np.array([m.duration for m in reaches.motions])
    np.testing.assert_allclose(mot["duration_s"], obs)
    np.testing.assert_allclose(mot["duration_error_s"], mot["duration_pred_s"] - obs)
    assert np.isfinite(mot["duration_pred_s"]).all() and (mot["duration_pred_s"] > 0).all()
    assert res.extra["duration_abs_error_median_s"] == pytest.approx(
        np.median(np.abs(mot["duration_error_s"])))
    # the real-time error is never below the normalised one by much and is in the JSON
    clock = res.median("FTP", metric="error_clock_m")
    assert np.isfinite(clock) and clock >= 0.5 * res.median("FTP")
    doc = res.to_dict()
    assert set(doc["markers_clock"]) >= {"FTP", "all"}
    # every baseline predicts a duration too (its group's training mean)
    mj = cross_validate(lambda: alt.MinimumJerkModel(BODY), reaches, by="subject", n_jobs=1,
                        progress=False)
    assert np.isfinite(mj.motions["duration_pred_s"]).all()
    assert np.isfinite(mj.median("all", metric="error_clock_m"))


# ------------------------------------------------------------------ link lengths
def test_one_observed_reference_for_every_method(reaches: MotionDataset) -> None:
    """The link check against the observed lengths uses the same reference for every
    method: the observed data themselves (a method predicting the observations exactly
    scores the observed variation of the lengths around the nominal ones)."""
    model = fit_and_evaluate(lambda: MotionModel(BODY), reaches, progress=False)
    cart = fit_and_evaluate(lambda: alt.CartesianModel(BODY), reaches, progress=False)
    assert model.extra["link_length_reference"] == "model"
    assert model.link_length_error_max_m < 1e-9           # exact against its own lengths
    for r in (model, cart):
        v = r.motions["link_length_vs_observed_m"].to_numpy()
        assert np.isfinite(v).all() and (v >= 0).all()
        assert r.extra["link_length_vs_observed_max_m"] == pytest.approx(v.max())
    # the reference is per subject and hand: pooled over hands it would differ
    assert cart.extra["link_length_reference"] == "subject_nominal"


# ------------------------------------------------------------------ post-hoc columns
def test_a_formula_on_a_post_hoc_column_is_refused(reaches: MotionDataset) -> None:
    """duration_s is always post hoc; a dataset declares its own (e.g. the repetition)."""
    from motionreg.errors import PredictorError

    with pytest.raises(PredictorError, match="duration_s"):
        MotionModel(BODY, formula="stature_m + duration_s").fit(reaches, progress=False)
    with pytest.raises(PredictorError, match="duration_s"):
        alt.CartesianModel(BODY, formula="duration_s").fit(reaches, progress=False)
    declared = MotionDataset(reaches.motions, reaches.trials, reaches.subjects,
                             posthoc=["repetition"])
    assert declared.posthoc_columns == ("duration_s", "repetition")
    # kept through subsets (the folds of cross-validation) and gap filling
    from motionreg.preprocess import fill_gaps_dataset

    assert declared.subset([0, 1]).posthoc_columns == declared.posthoc_columns
    assert fill_gaps_dataset(declared)[0].posthoc_columns == declared.posthoc_columns
    with pytest.raises(PredictorError, match="repetition"):
        cross_validate(lambda: MotionModel(BODY, formula="stature_m + repetition"), declared,
                       n_jobs=1, progress=False)
    # undeclared, the same column is an ordinary predictor
    MotionModel(BODY, formula="stature_m + repetition").fit(reaches, progress=False)


def test_one_max_gap_default_for_the_library_and_the_cli() -> None:
    import inspect

    from motionreg import cli
    from motionreg.datasets import load_ue_adl
    from motionreg.preprocess import DEFAULT_MAX_GAP_S, fill_gaps, fill_gaps_dataset

    for f in (load_ue_adl, fill_gaps, fill_gaps_dataset, MotionModel, alt.CartesianModel):
        assert inspect.signature(f).parameters["max_gap"].default == DEFAULT_MAX_GAP_S, f
    parser = cli._parser()  # the real parser, as main() builds it
    for cmd in (["fit", "data", "-o", "m.model"], ["evaluate", "data"]):
        assert parser.parse_args(cmd).max_gap == DEFAULT_MAX_GAP_S, cmd


def test_link_check_uses_the_predicted_curves(reaches: MotionDataset) -> None:
    """With link-length curves the lengths change over a motion, and the check is against
    exactly those predicted curves (the decoded links have them to rounding)."""
    res = fit_and_evaluate(lambda: MotionModel(BODY, links="curves"), reaches, progress=False)
    assert res.extra["link_length_reference"] == "model"
    assert res.link_length_error_max_m < 1e-9
    assert res.extra["link_length_spread_max_m"] > 1e-4


def test_known_lengths_reach_the_prediction(reaches: MotionDataset) -> None:
    """The personalised protocol's lengths are the predicted lengths (rigid links); the
    callable form gets each fold's training and held-out data."""
    from motionreg.evaluate import predict_dataset

    model = MotionModel(BODY).fit(reaches, progress=False)
    known = {"EJC-WJC": np.full(len(reaches), 0.3)}
    preds, _ = predict_dataset(model, reaches, lengths=known)
    ie, iw = model.body_.markers.index("EJC"), model.body_.markers.index("WJC")
    for p in preds:
        np.testing.assert_allclose(np.linalg.norm(p[:, ie] - p[:, iw], axis=-1), 0.3,
                                   rtol=1e-9)
    seen: list[tuple[set[str], set[str]]] = []

    def fold_lengths(training: MotionDataset, held_out: MotionDataset) -> dict[str, np.ndarray]:
        seen.append((set(training.trials["subject"]), set(held_out.trials["subject"])))
        return {"EJC-WJC": np.full(len(held_out), 0.3)}

    res = cross_validate(lambda: MotionModel(BODY), reaches, n_jobs=1, progress=False,
                         lengths=fold_lengths)
    assert len(seen) == reaches.subjects.shape[0]
    assert all(not (tr & te) and len(te) == 1 for tr, te in seen)
    fixed = cross_validate(lambda: MotionModel(BODY), reaches, n_jobs=1, progress=False,
                           lengths=known)
    pd.testing.assert_frame_equal(res.errors, fixed.errors)


def test_real_time_table_and_json(reaches: MotionDataset) -> None:
    import json

    from motionreg.evaluate import results_table

    res = fit_and_evaluate(lambda: MotionModel(BODY), reaches, progress=False)
    mj = fit_and_evaluate(lambda: alt.MinimumJerkModel(BODY), reaches, progress=False)
    table = results_table({"model": res, "line": mj}, metric="error_clock_m")
    head = table.splitlines()[0]
    assert "duration abs. error (s)" in head
    row = table.splitlines()[2].split(" | ")
    assert row[head.split(" | ").index("FTP")] == f"{100 * res.median('FTP', 'error_clock_m'):.2f}"
    doc = json.loads(mj.to_json())  # strict JSON: NaN extras become null
    assert set(doc["markers_clock"]) == {"FTP", "all"}  # the line predicts only the hand
    assert doc["extra"]["link_length_vs_observed_max_m"] is None

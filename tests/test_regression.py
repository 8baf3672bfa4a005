"""Huber IRLS against statsmodels, weights, limits, and the FunctionalRegression estimator."""

from __future__ import annotations

import io
import json

import numpy as np
import pandas as pd
import pytest
import statsmodels.api as sm

from motionreg.basis import BSplineBasis
from motionreg.errors import InsufficientDataError, NotFittedError, PredictorError, SpecError
from motionreg.regression import (
    FunctionalRegression,
    fit_huber,
    fit_least_squares,
    huber_irls,
)


def _data_with_outliers(seed: int, n: int = 150, p: int = 4, q: int = 8):
    rng = np.random.default_rng(seed)
    x = np.column_stack([np.ones(n), rng.normal(size=(n, p - 1))])
    y = x @ rng.normal(size=(p, q)) + rng.standard_t(5, size=(n, q))
    for j in range(q):  # a different outlier pattern in every column
        rows = rng.choice(n, size=2 + 3 * j, replace=False)
        y[rows, j] += rng.normal(0, 15 + 5 * j, rows.size)
    return x, y


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_huber_matches_statsmodels_rlm_column_by_column(seed: int) -> None:
    x, y = _data_with_outliers(seed)
    res = huber_irls(x, y)
    assert res.converged.all()
    for j in range(y.shape[1]):
        ref = sm.RLM(y[:, j], x, M=sm.robust.norms.HuberT(t=1.345)).fit(maxiter=100, tol=1e-8)
        np.testing.assert_allclose(res.coef[:, j], ref.params, rtol=1e-6, atol=1e-9)
        np.testing.assert_allclose(res.scale[j], ref.scale, rtol=1e-6)
        np.testing.assert_allclose(res.weights[:, j], ref.weights, rtol=1e-6, atol=1e-9)
        assert res.n_iter[j] == ref.fit_history["iteration"]
    np.testing.assert_array_equal(fit_huber(x, y), res.coef)


def test_huber_covariance_diagonal_equals_statsmodels_h1_bse() -> None:
    x, y = _data_with_outliers(5, q=3)
    df = pd.DataFrame({"a": x[:, 1], "b": x[:, 2], "c": x[:, 3]})
    t = np.linspace(0, 1, 8)
    basis = BSplineBasis(8)
    # curves whose basis coefficients are exactly the 8 columns of a design fit
    y8 = np.column_stack([y, y[:, :2] * 0.5, y[:, ::-1]])[:, :8]
    curves = basis.curves(y8, t)[:, None, :]
    model = FunctionalRegression("a + b + c").fit(df, curves, t)
    np.testing.assert_allclose(model.coef_, fit_huber(x, y8), rtol=1e-8, atol=1e-10)
    se = np.sqrt(np.outer(np.diag(model.xtx_inv_), np.diag(model.coef_cov_factor_)))
    for j in range(8):
        ref = sm.RLM(y8[:, j], x, M=sm.robust.norms.HuberT()).fit(maxiter=100)
        np.testing.assert_allclose(se[:, j], ref.bse, rtol=1e-6)


def test_integer_sample_weights_equal_duplicated_rows() -> None:
    x, y = _data_with_outliers(7, n=60, q=3)
    w = np.random.default_rng(0).integers(0, 4, size=60)
    w[:5] = 1
    xd, yd = np.repeat(x, w, axis=0), np.repeat(y, w, axis=0)
    np.testing.assert_allclose(fit_least_squares(x, y, sample_weight=w),
                               fit_least_squares(xd, yd), rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(fit_huber(x, y, sample_weight=w), fit_huber(xd, yd),
                               rtol=1e-8, atol=1e-10)


def test_huge_threshold_is_least_squares() -> None:
    x, y = _data_with_outliers(11)
    np.testing.assert_allclose(fit_huber(x, y, t=1e9), fit_least_squares(x, y), rtol=1e-10,
                               atol=1e-12)


def test_row_unit_one_column_is_column_huber_and_downweights_whole_motions() -> None:
    x, y = _data_with_outliers(4)
    one = huber_irls(x, y[:, :1], unit="row")
    np.testing.assert_allclose(one.coef, huber_irls(x, y[:, :1]).coef, rtol=1e-12)
    rng = np.random.default_rng(1)
    n = 200
    xx = np.column_stack([np.ones(n), rng.normal(size=n)])
    yy = xx @ rng.normal(size=(2, 6)) + rng.normal(size=(n, 6))
    bad = [3, 50, 120]
    yy[bad] += rng.normal(0, 8, size=(3, 6))  # whole motions off in every column
    res = huber_irls(xx, yy, unit="row", groups=[slice(0, 3), slice(3, 6)])
    # one weight per row within each group
    np.testing.assert_array_equal(res.weights[:, 0], res.weights[:, 2])
    np.testing.assert_array_equal(res.weights[:, 3], res.weights[:, 5])
    assert np.all(res.weights[bad, 0] < 0.5) and np.median(res.weights[:, 0]) == 1.0
    clean = np.setdiff1d(np.arange(n), bad)
    ols_clean = fit_least_squares(xx[clean], yy[clean])
    err_row = np.abs(res.coef - ols_clean).max()
    err_ols = np.abs(fit_least_squares(xx, yy) - ols_clean).max()
    assert err_row < err_ols / 3


def test_input_errors() -> None:
    x, y = _data_with_outliers(0)
    with pytest.raises(SpecError, match="unit"):
        huber_irls(x, y, unit="motion")  # type: ignore[arg-type]
    with pytest.raises(InsufficientDataError):
        fit_least_squares(x[:3], y[:3])
    with pytest.raises(InsufficientDataError, match="rank"):
        fit_least_squares(np.column_stack([x, x[:, 1]]), y)


# --------------------------------------------------------------------- estimator
def _motion_data(seed: int, n: int = 120, n_t: int = 30, noise: float = 0.05):
    rng = np.random.default_rng(seed)
    table = pd.DataFrame({"stature": rng.normal(1.7, 0.1, n),
                          "target": rng.choice(["low", "mid", "high"], n)})
    t = np.linspace(0, 1, n_t)
    bases = [BSplineBasis(8, drop_ends=True), BSplineBasis(8)]
    design_true = np.column_stack([np.ones(n), table.stature - 1.7,
                                   table.target == "low", table.target == "mid"]).astype(float)
    b_true = [rng.normal(size=(4, b.n_functions)) for b in bases]
    curves = np.stack([b.curves(design_true @ bt + rng.normal(0, 0.3, (n, b.n_functions)), t)
                       for b, bt in zip(bases, b_true, strict=True)], axis=1)
    curves += rng.normal(0, noise, curves.shape)
    return table, curves, t, b_true


def test_not_fitted() -> None:
    with pytest.raises(NotFittedError, match="call fit first"):
        FunctionalRegression("stature").predict(pd.DataFrame({"stature": [1.0]}), [0.5])


def test_constructor_only_stores() -> None:
    m = FunctionalRegression("x", robust="nonsense", unit="weird")  # type: ignore[arg-type]
    assert m.robust == "nonsense" and not hasattr(m, "coef_")
    with pytest.raises(SpecError, match="robust"):
        m.fit(pd.DataFrame({"x": np.arange(20.0)}), np.zeros((20, 1, 12)))


@pytest.mark.parametrize("robust", [None, "huber"])
def test_fit_predict_and_end_constraints(robust: str | None) -> None:
    table, curves, t, _ = _motion_data(0)
    m = FunctionalRegression("stature + C(target)", drop_ends=[True, False], robust=robust)
    assert m.fit(table, curves, t) is m
    assert m.coef_.shape == (4, 6 + 8) and m.coef_slices_ == [slice(0, 6), slice(6, 14)]
    pred = m.predict(table.iloc[:5], np.linspace(0, 1, 11))
    assert pred.shape == (5, 2, 11)
    np.testing.assert_array_equal(pred[:, 0, [0, -1]], 0.0)  # v(t), r(t) vanish at the ends
    # predictions equal X0 B Psi(t), and the fast row path equals the formula path
    coefs = m.predict_coefficients(table.iloc[:5])
    np.testing.assert_allclose(pred[:, 1], m.bases_[1].curves(coefs[:, 6:], np.linspace(0, 1, 11)))
    rows = {c: table[c].to_numpy()[:5] for c in ("stature", "target")}
    np.testing.assert_allclose(m.predict_rows(rows, np.linspace(0, 1, 11)), pred, atol=1e-13)
    # the coefficient residual covariance is the covariance of the residual vectors
    x = m.design_.transform(table)
    from motionreg.regression import FunctionalRegression as FR
    y = FR("stature", robust=None, drop_ends=[True, False]).curve_coefficients(
        curves, t, len(table))[0]
    e = y - x @ m.coef_
    np.testing.assert_allclose(m.residual_cov_, e.T @ e / (len(table) - 4), rtol=1e-10)


def test_huber_fit_equals_fit_huber_on_coefficients() -> None:
    table, curves, t, _ = _motion_data(1)
    curves[[4, 9], 1] += 3.0  # two outlying motions
    m = FunctionalRegression("stature + C(target)").fit(table, curves, t)
    y = np.concatenate([BSplineBasis(8).fit(t, curves[:, 0]), BSplineBasis(8).fit(t, curves[:, 1])],
                       axis=1)
    np.testing.assert_allclose(m.coef_, fit_huber(m.design_.transform(table), y), rtol=1e-10,
                               atol=1e-12)
    assert m.n_iter_ > 1 and m.weights_[[4, 9], 8:].max() < 1.0


def test_irregular_sampling_sequences_equal_the_grid_case() -> None:
    table, curves, t, _ = _motion_data(2)
    kw = {"robust": None, "drop_ends": [True, False]}
    m_grid = FunctionalRegression("stature + C(target)", **kw).fit(table, curves, t)
    seq = [curves[i] for i in range(len(table))]
    m_seq = FunctionalRegression("stature + C(target)", **kw).fit(table, seq, [t] * len(table))
    np.testing.assert_allclose(m_seq.coef_, m_grid.coef_, rtol=1e-10, atol=1e-12)
    # each motion its own (irregular) times and length, with a gap
    rng = np.random.default_rng(0)
    seq2, times = [], []
    for i in range(len(table)):
        n_i = int(rng.integers(15, 40))
        ti = np.sort(np.r_[0.0, rng.uniform(0, 1, n_i - 2), 1.0])
        ci = np.stack([BSplineBasis(8, drop_ends=True).curves(m_grid.predict_coefficients(
            table.iloc[[i]])[0, :6], ti), m_grid.bases_[1].curves(
            m_grid.predict_coefficients(table.iloc[[i]])[0, 6:], ti)])
        ci[1, 3] = np.nan
        seq2.append(ci)
        times.append(ti)
    m_irr = FunctionalRegression("stature + C(target)", robust=None, drop_ends=[True, False])
    m_irr.fit(table, seq2, times)
    np.testing.assert_allclose(m_irr.predict(table, t), m_grid.predict(table, t), atol=1e-8)


def test_too_few_samples_is_insufficient_data() -> None:
    table, curves, t, _ = _motion_data(3)
    curves[7, 1, 4:] = np.nan
    with pytest.raises(InsufficientDataError, match=r"curve \(7, 1\)"):
        FunctionalRegression("stature").fit(table, curves, t)


def test_state_round_trip_through_json_and_npz() -> None:
    table, curves, t, _ = _motion_data(4)
    m = FunctionalRegression("scale(stature) * C(target)", drop_ends=[True, False]).fit(
        table, curves, t)
    js, arrays = m.get_state()
    buf = io.BytesIO()
    np.savez(buf, **arrays)
    buf.seek(0)
    loaded = dict(np.load(buf))
    m2 = FunctionalRegression.from_state(json.loads(json.dumps(js)), loaded)
    tt = np.linspace(0, 1, 17)
    new = table.iloc[:9]
    np.testing.assert_array_equal(m2.predict(new, tt), m.predict(new, tt))
    np.testing.assert_array_equal(m2.beta_se(tt), m.beta_se(tt))
    np.testing.assert_array_equal(m2.prediction_band(new, tt)[1], m.prediction_band(new, tt)[1])
    with pytest.raises(PredictorError, match="known levels"):
        m2.predict(pd.DataFrame({"stature": [1.7], "target": ["roof"]}), tt)


def test_beta_se_equals_statsmodels_ols_at_each_time() -> None:
    table, curves, t, _ = _motion_data(5, n=80)
    m = FunctionalRegression("stature + C(target)", robust=None, drop_ends=[True, False])
    m.fit(table, curves, t)
    x = m.design_.transform(table)
    coefs = np.concatenate([m.bases_[0].fit(t, curves[:, 0]), m.bases_[1].fit(t, curves[:, 1])],
                           axis=1)
    t0 = np.array([0.13, 0.5, 0.77])
    se = m.beta_se(t0)
    lo, hi = m.beta_band(t0, alpha=0.1)
    for k, s in enumerate(m.coef_slices_):
        smooth = coefs[:, s] @ m.bases_[k].evaluate(t0).T  # (n, 3): smoothed curve values
        for i in range(3):
            ref = sm.OLS(smooth[:, i], x).fit()
            np.testing.assert_allclose(m.beta(t0)[:, k, i], ref.params, rtol=1e-9)
            np.testing.assert_allclose(se[:, k, i], ref.bse, rtol=1e-9)
            ci = ref.conf_int(alpha=0.1)
            np.testing.assert_allclose(lo[:, k, i], ci[:, 0], rtol=1e-9, atol=1e-12)
            np.testing.assert_allclose(hi[:, k, i], ci[:, 1], rtol=1e-9, atol=1e-12)
        # mean band of one row: the OLS confidence interval of its prediction
        lo_m, _hi_m = m.mean_band(table.iloc[:2], t0, alpha=0.05)
        pr = sm.OLS(smooth[:, 1], x).fit().get_prediction(x[:2]).summary_frame(alpha=0.05)
        np.testing.assert_allclose(lo_m[:, k, 1], pr["mean_ci_lower"], rtol=1e-9)
        _lo_p, hi_p = m.prediction_band(table.iloc[:2], t0, alpha=0.05)
        np.testing.assert_allclose(hi_p[:, k, 1], pr["obs_ci_upper"], rtol=1e-9)


def test_band_coverage_simulation() -> None:
    """Seeded simulation: 95 % pointwise bands cover the truth 95 % +- 2.5 %.

    400 fits x 2 predictors x 5 times: binomial sd of the mean indicator < 0.5 %,
    correlated within a fit, so a 2.5 % tolerance is about 5 sd.
    """
    rng = np.random.default_rng(2024)
    n, n_t = 40, 20
    t = np.linspace(0, 1, n_t)
    t0 = np.array([0.1, 0.3, 0.5, 0.7, 0.9])
    basis = BSplineBasis(8)
    table = pd.DataFrame({"a": rng.normal(size=n)})
    x = np.column_stack([np.ones(n), table.a])
    b_true = rng.normal(size=(2, 8))
    chol = np.linalg.cholesky(0.2 * np.eye(8) + 0.1)
    beta_true = b_true @ basis.evaluate(t0).T
    x_new = pd.DataFrame({"a": [0.7]})
    mean_true = np.array([1.0, 0.7]) @ beta_true
    cover_beta, cover_mean, cover_pred = [], [], []
    for _ in range(400):
        coef = x @ b_true + rng.normal(size=(n, 8)) @ chol.T
        m = FunctionalRegression("a", robust=None).fit(table, basis.curves(coef, t)[:, None], t)
        lo, hi = m.beta_band(t0)
        cover_beta.append((lo[:, 0] <= beta_true) & (beta_true <= hi[:, 0]))
        lo, hi = m.mean_band(x_new, t0)
        cover_mean.append((lo[0, 0] <= mean_true) & (mean_true <= hi[0, 0]))
        y_new = (np.array([1.0, 0.7]) @ b_true + chol @ rng.normal(size=8)) @ basis.evaluate(t0).T
        lo, hi = m.prediction_band(x_new, t0)
        cover_pred.append((lo[0, 0] <= y_new) & (y_new <= hi[0, 0]))
    for cover in (cover_beta, cover_mean, cover_pred):
        assert abs(np.mean(cover) - 0.95) < 0.025


# ---------------------------------------------------------------- ridge shrinkage
def test_ridge_limits_and_closed_form() -> None:
    """alpha = 0 is least squares, alpha -> inf the intercept-only fit; the solve is the
    closed form (X'X + P)^-1 X'Y, for least squares and (as the huge-t limit) for Huber."""
    from motionreg.regression import fit_huber, fit_least_squares, ridge_penalty

    rng = np.random.default_rng(3)
    n = 60
    X = np.column_stack([np.ones(n), rng.normal(size=n) * 10, rng.normal(size=n)])
    Y = X @ rng.normal(size=(3, 4)) + rng.normal(size=(n, 4))
    pen = ridge_penalty(X, 0.7)
    assert pen[0] == 0 and np.all(pen[1:] > 0)
    closed = np.linalg.solve(X.T @ X + np.diag(pen), X.T @ Y)
    np.testing.assert_allclose(fit_least_squares(X, Y, penalty=pen), closed, rtol=1e-10)
    np.testing.assert_allclose(fit_huber(X, Y, t=1e9, penalty=pen), closed, rtol=1e-8)
    np.testing.assert_allclose(fit_least_squares(X, Y, penalty=np.zeros(3)),
                               np.linalg.lstsq(X, Y, rcond=None)[0], rtol=1e-10)
    huge = fit_least_squares(X, Y, penalty=ridge_penalty(X, 1e12))
    np.testing.assert_allclose(huge[0], Y.mean(axis=0), rtol=1e-6, atol=1e-6)
    np.testing.assert_allclose(huge[1:], 0.0, atol=1e-8)
    # scale-free: rescaling a column rescales its coefficient and nothing else
    X2 = X.copy()
    X2[:, 1] *= 1000.0
    b2 = fit_least_squares(X2, Y, penalty=ridge_penalty(X2, 0.7))
    np.testing.assert_allclose(b2[1] * 1000.0, closed[1], rtol=1e-8)
    np.testing.assert_allclose(b2[[0, 2]], closed[[0, 2]], rtol=1e-8)

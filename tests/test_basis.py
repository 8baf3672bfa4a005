"""BSplineBasis: clamped uniform knots, evaluation, integrals and batched least squares."""

from __future__ import annotations

import json

import numpy as np
import pytest
from scipy.integrate import quad

from motionreg.basis import BSplineBasis
from motionreg.errors import InsufficientDataError, ShapeError, SpecError


def test_immutable_eq_hash_repr_and_dict_round_trip() -> None:
    b = BSplineBasis(n_basis=8, order=4, domain=(0.0, 1.0), drop_ends=True)
    assert b == BSplineBasis(8, 4, (0, 1), True)
    assert hash(b) == hash(BSplineBasis(8, 4, (0, 1), True))
    assert b != BSplineBasis(8, 4, (0, 1), False)
    assert "n_basis=8" in repr(b) and "drop_ends=True" in repr(b)
    with pytest.raises(AttributeError):
        b.n_basis = 9  # type: ignore[misc]
    d = json.loads(json.dumps(b.to_dict()))
    assert BSplineBasis.from_dict(d) == b
    assert b.n_functions == 6 and BSplineBasis(8).n_functions == 8


def test_invalid_parameters_raise() -> None:
    with pytest.raises(SpecError):
        BSplineBasis(n_basis=3, order=4)
    with pytest.raises(SpecError):
        BSplineBasis(domain=(1.0, 0.0))
    with pytest.raises(SpecError):
        BSplineBasis.from_dict({"type": "other"})


def test_knots_clamped_and_uniform() -> None:
    b = BSplineBasis(n_basis=9, order=4, domain=(-1.0, 2.0))
    k = b.knots
    assert k.size == 9 + 4
    np.testing.assert_array_equal(k[:4], -1.0)
    np.testing.assert_array_equal(k[-4:], 2.0)
    np.testing.assert_allclose(np.diff(k[3:-3]), 3.0 / 6)


def test_partition_of_unity_and_end_values() -> None:
    t = np.linspace(0, 1, 101)
    psi = BSplineBasis(8).evaluate(t)
    assert psi.shape == (101, 8)
    np.testing.assert_allclose(psi.sum(axis=1), 1.0, atol=1e-14)
    assert np.all(psi >= -1e-15)
    # only the first (last) function is non-zero at the start (end)
    np.testing.assert_allclose(psi[0], np.eye(8)[0], atol=1e-15)
    np.testing.assert_allclose(psi[-1], np.eye(8)[-1], atol=1e-15)


def test_drop_ends_curves_vanish_at_both_ends() -> None:
    rng = np.random.default_rng(3)
    b = BSplineBasis(8, drop_ends=True)
    coef = rng.normal(scale=10, size=(50, b.n_functions))
    y = b.curves(coef, np.array([0.0, 1.0]))
    assert y.shape == (50, 2)
    np.testing.assert_array_equal(y, 0.0)


def test_derivative_matches_finite_difference() -> None:
    b = BSplineBasis(8, drop_ends=True)
    t = np.linspace(0.05, 0.95, 37)
    h = 1e-6
    fd = (b.evaluate(t + h) - b.evaluate(t - h)) / (2 * h)
    np.testing.assert_allclose(b.evaluate(t, derivative=1), fd, atol=1e-6)


def test_integral_matches_quadrature_and_differentiates_back() -> None:
    b = BSplineBasis(10, order=4, domain=(0.0, 2.0))
    t = np.array([0.0, 0.3, 1.1, 2.0])
    got = b.integral(t)
    ref = np.array(
        [[quad(lambda s, j=j: float(b.evaluate([s])[0, j]), 0.0, tt, limit=200)[0]
          for j in range(b.n_functions)] for tt in t]
    )
    np.testing.assert_allclose(got, ref, atol=1e-9)
    # the integral of every basis function over the domain (knot span sum / order)
    k = b.knots
    np.testing.assert_allclose(got[-1], (k[4:] - k[:-4]) / 4, atol=1e-14)
    tt = np.linspace(0.1, 1.9, 11)
    fd = (b.integral(tt + 1e-6) - b.integral(tt - 1e-6)) / 2e-6
    np.testing.assert_allclose(fd, b.evaluate(tt), atol=1e-7)


def _lstsq_reference(b: BSplineBasis, t: np.ndarray, y: np.ndarray) -> np.ndarray:
    ok = np.isfinite(t) & np.isfinite(y)
    return np.linalg.lstsq(b.evaluate(t[ok]), y[ok], rcond=None)[0]


@pytest.mark.parametrize("drop_ends", [False, True])
def test_fit_recovers_exact_splines_and_matches_lstsq(drop_ends: bool) -> None:
    rng = np.random.default_rng(0)
    b = BSplineBasis(8, drop_ends=drop_ends)
    t = np.linspace(0, 1, 23)
    coef = rng.normal(size=(4, 5, b.n_functions))
    y = b.curves(coef, t)
    np.testing.assert_allclose(b.fit(t, y), coef, atol=1e-10)
    # noisy, with gaps in a shared grid, against a per-curve lstsq reference
    yn = y + rng.normal(size=y.shape)
    yn[rng.random(y.shape) < 0.15] = np.nan
    got = b.fit(t, yn)
    assert got.shape == (4, 5, b.n_functions)
    for i in range(4):
        for j in range(5):
            np.testing.assert_allclose(got[i, j], _lstsq_reference(b, t, yn[i, j]), atol=1e-10)


def test_fit_per_curve_times_with_nan_in_t() -> None:
    rng = np.random.default_rng(1)
    b = BSplineBasis(8)
    n_c, n_p = 30, 20
    t = np.sort(rng.uniform(0, 1, (n_c, n_p)), axis=1)
    t[:, 0], t[:, -1] = 0.0, 1.0
    y = np.sin(3 * t) + rng.normal(scale=0.1, size=t.shape)
    t[3, 5] = np.nan
    y[7, 2] = np.nan
    got = b.fit(t, y)
    for i in range(n_c):
        np.testing.assert_allclose(got[i], _lstsq_reference(b, t[i], y[i]), atol=1e-9)


def test_fit_all_observed_many_curves_is_one_solve() -> None:
    rng = np.random.default_rng(2)
    b = BSplineBasis(8)
    t = np.linspace(0, 1, 20)
    y = rng.normal(size=(20000, 20))
    got = b.fit(t, y)
    np.testing.assert_allclose(got, np.linalg.lstsq(b.evaluate(t), y.T, rcond=None)[0].T,
                               atol=1e-10)


def test_insufficient_samples_names_the_curve() -> None:
    b = BSplineBasis(8)
    t = np.linspace(0, 1, 12)
    y = np.zeros((3, 2, 12))
    y[1, 1, :5] = np.nan  # 7 observed < 8
    with pytest.raises(InsufficientDataError, match=r"curve \(1, 1\) has 7 observed"):
        b.fit(t, y)


def test_gap_over_a_basis_support_is_rank_deficient() -> None:
    b = BSplineBasis(8)
    t = np.linspace(0, 1, 60)
    y = np.zeros((4, 60))
    y[2, t > 0.45] = np.nan  # 27 samples left, none where the last two B-splines live
    with pytest.raises(InsufficientDataError, match="curve 2"):
        b.fit(t, y)


def test_shape_errors() -> None:
    b = BSplineBasis(8)
    with pytest.raises(ShapeError):
        b.fit(np.linspace(0, 1, 10), np.zeros((2, 11)))
    with pytest.raises(ShapeError):
        b.curves(np.zeros((2, 7)), np.linspace(0, 1, 5))

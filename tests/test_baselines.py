"""Baselines: forward kinematics, FABRIK and the SLSQP closest posture keep their promises."""

from __future__ import annotations

import numpy as np
import pytest

from motionreg.baselines import closest_constrained, fabrik, forward_kinematics
from motionreg.errors import ShapeError, SpecError
from motionreg.stretchpivot import Chain, reach_range

LENGTHS = np.array([0.15, 0.42, 0.45, 0.12, 0.50, 0.20, 0.18, 0.30, 0.27, 0.08])


def random_postures(
    rng: np.random.Generator, n: int, lengths: np.ndarray = LENGTHS
) -> tuple[np.ndarray, np.ndarray]:
    d = rng.normal(size=(n, len(lengths), 3))
    d[..., 2] += 1.5  # mostly upright
    d /= np.linalg.norm(d, axis=-1, keepdims=True)
    P = rng.normal(size=(n, 3))
    X = np.concatenate([P[:, None], P[:, None] + np.cumsum(d * lengths[:, None], 1)], 1)
    return X, d


def link_lengths(X: np.ndarray) -> np.ndarray:
    return np.linalg.norm(np.diff(X, axis=-2), axis=-1)


def test_forward_kinematics_reproduces_exact_positions() -> None:
    rng = np.random.default_rng(0)
    X, _ = random_postures(rng, 50)
    dirs = np.diff(X, axis=-2) * rng.uniform(0.5, 3.0, size=(50, 10, 1))  # any scale
    Y = forward_kinematics(X[:, 0], dirs, LENGTHS)
    np.testing.assert_allclose(Y, X, atol=1e-14)
    # broadcasting: one proximal for all frames
    Y = forward_kinematics(np.zeros(3), dirs, LENGTHS)
    assert Y.shape == X.shape


def test_forward_kinematics_misses_the_endpoint_with_noisy_directions() -> None:
    rng = np.random.default_rng(1)
    X, d = random_postures(rng, 200)
    noisy = d + 0.15 * rng.normal(size=d.shape)
    Y = forward_kinematics(X[:, 0], noisy, LENGTHS)
    np.testing.assert_allclose(link_lengths(Y), np.broadcast_to(LENGTHS, (200, 10)), rtol=1e-14)
    miss = np.linalg.norm(Y[:, -1] - X[:, -1], axis=-1)
    assert np.median(miss) > 0.05  # error accumulates along 10 links


def test_fabrik_meets_tolerance_with_exact_lengths() -> None:
    rng = np.random.default_rng(2)
    X, d = random_postures(rng, 300)
    init = forward_kinematics(X[:, 0], d + 0.2 * rng.normal(size=d.shape), LENGTHS)
    res = fabrik(init, LENGTHS, X[:, -1], tol=1e-3, max_iter=200)
    assert res.converged.mean() > 0.99
    ok = res.converged
    miss = np.linalg.norm(res.positions[:, -1] - X[:, -1], axis=-1)
    assert miss[ok].max() <= 1e-3
    np.testing.assert_array_equal(res.positions[:, 0], X[:, 0])  # root fixed
    np.testing.assert_allclose(
        link_lengths(res.positions), np.broadcast_to(LENGTHS, (300, 10)), rtol=1e-12
    )
    assert res.n_iter[ok].min() >= 1 and res.n_iter.max() <= 200
    # vectorised = frame by frame
    for f in range(0, 300, 50):
        r1 = fabrik(init[f], LENGTHS, X[f, -1], tol=1e-3, max_iter=200)
        np.testing.assert_allclose(r1.positions, res.positions[f], atol=1e-13)
        assert int(r1.n_iter) == res.n_iter[f]
    # tighter tolerance, more iterations
    res2 = fabrik(init, LENGTHS, X[:, -1], tol=1e-6, max_iter=2000)
    assert res2.n_iter.mean() > res.n_iter.mean()


def test_fabrik_unreachable_target_straightens() -> None:
    root = np.zeros(3)
    init = forward_kinematics(root, np.tile([0.0, 0.0, 1.0], (10, 1)) + 0.1, LENGTHS)
    target = np.array([10.0, 0.0, 0.0])
    res = fabrik(init, LENGTHS, target)
    assert not res.converged
    np.testing.assert_allclose(res.positions[-1], [LENGTHS.sum(), 0, 0], atol=1e-12)


def test_fabrik_initial_already_at_target() -> None:
    rng = np.random.default_rng(3)
    X, _ = random_postures(rng, 5)
    res = fabrik(X, LENGTHS, X[:, -1])
    assert res.converged.all() and (res.n_iter == 0).all()
    np.testing.assert_array_equal(res.positions, X)


def test_closest_constrained_meets_constraints_and_is_closest() -> None:
    rng = np.random.default_rng(4)
    n = 8
    X, d = random_postures(rng, n)
    fk = forward_kinematics(X[:, 0], d + 0.15 * rng.normal(size=d.shape), LENGTHS)
    res = closest_constrained(fk, LENGTHS, X[:, 0], X[:, -1])
    assert res.success.all()
    np.testing.assert_array_equal(res.positions[:, 0], X[:, 0])
    np.testing.assert_array_equal(res.positions[:, -1], X[:, -1])
    err = np.abs(link_lengths(res.positions) - LENGTHS)
    assert err.max() < 1e-8
    # closer to the prediction than other feasible postures (FABRIK, the truth, stretch pivot)
    fab = fabrik(fk, LENGTHS, X[:, -1], tol=1e-9, max_iter=5000).positions
    ch = Chain([f"m{i}" for i in range(11)], ["m5"])
    sp = ch.decode(ch.encode(fk, LENGTHS).params, X[:, 0], X[:, -1], LENGTHS)

    def cost(Y: np.ndarray) -> np.ndarray:
        return np.sum((Y - fk)[:, 1:-1] ** 2, axis=(1, 2))

    c = cost(res.positions)
    assert np.all(c <= cost(X) + 1e-9) and np.all(c <= cost(sp) + 1e-9)
    assert np.all(c <= cost(fab) + 1e-6)


def test_closest_constrained_keeps_a_feasible_prediction() -> None:
    rng = np.random.default_rng(5)
    X, _ = random_postures(rng, 3)
    res = closest_constrained(X, LENGTHS, X[:, 0], X[:, -1])
    np.testing.assert_allclose(res.positions, X, atol=1e-8)


def test_baseline_input_errors() -> None:
    with pytest.raises(ShapeError, match="directions"):
        forward_kinematics(np.zeros(3), np.zeros((10, 2)), LENGTHS)
    with pytest.raises(SpecError, match="link 0"):
        forward_kinematics(np.zeros(3), np.zeros((10, 3)), LENGTHS)
    with pytest.raises(ShapeError, match="lengths"):
        fabrik(np.zeros((11, 3)), LENGTHS[:5], np.zeros(3))
    with pytest.raises(SpecError, match="positive"):
        fabrik(np.zeros((11, 3)), -LENGTHS, np.zeros(3))
    with pytest.raises(SpecError, match="at least 3"):
        closest_constrained(np.zeros((2, 3)), [1.0], np.zeros(3), np.ones(3))
    assert reach_range(LENGTHS)[1] == pytest.approx(LENGTHS.sum())

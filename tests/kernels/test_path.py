"""The compiled hand-path decoder (:mod:`motionreg.kernels.path`) against the numpy reference.

``decode_paths`` and ``path_row`` are driven directly on paths drawn by
hypothesis, and ``trajectory.decode(..., backend="numba")`` for broadcasting;
the reference is ``trajectory.decode(..., backend="numpy")``.

Exact: the first and last frames are the start and the end, bit for bit.
Compared: every frame to ``1e-14 * scale`` (``scale`` = the largest of the
reach, the radial offsets and the start's coordinates). Each coordinate is a
sum of about ten products of well-conditioned factors (the unit axis, the two
reference directions, the progress and the radial offset); the kernel
normalises the ``(cos, sin)`` pair where the reference takes ``arctan2`` then
``cos`` and ``sin`` (each within 1 ulp), and sums in its own order, so the
two differ by a few tens of ulp of ``scale`` (``20 eps = 4.4e-15``).
The degenerate cases are drawn on purpose: start on end (no axis: the body's
forward), axes straight up and down (the transported reference) and in the
10-30 degree blend band, axis along and against forward, ``(cos, sin) = (0, 0)``,
and speeds whose integral is not positive (progress falls back to time).
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from helpers.strategies import finite, search, unit_vectors
from motionreg import kernels, trajectory
from motionreg.errors import ShapeError

K = kernels.load()
pytestmark = pytest.mark.skipif(K is None, reason=f"numba cannot be used ({kernels.error()})")

#: Relative to the size of the path (module docstring).
PATH_RTOL = 1e-14
SEARCH = search(300)
UP = np.array([0.0, 0.0, 1.0])
FORWARD = np.array([0.0, 1.0, 0.0])


def _direction(draw: st.DrawFn) -> np.ndarray:
    kind = draw(st.sampled_from(["any", "up", "down", "band", "forward", "backward"]))
    if kind == "any":
        return draw(unit_vectors())
    if kind in ("up", "down"):
        return UP if kind == "up" else -UP
    if kind in ("forward", "backward"):
        return FORWARD if kind == "forward" else -FORWARD
    # 10-30 degrees from the vertical (either way), any azimuth: the blend of the references
    a = np.radians(draw(finite(10.0, 30.0)))
    b = draw(finite(0.0, 2.0 * np.pi))
    s = draw(st.sampled_from([-1.0, 1.0]))
    return np.array([np.sin(a) * np.cos(b), np.sin(a) * np.sin(b), s * np.cos(a)])


@st.composite
def paths(draw: st.DrawFn) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """``curves (4, n_t), start (3,), end (3,), tau (n_t,)``."""
    n_t = draw(st.sampled_from([2, 3, 4, 7, 50, 131]))
    scale = 10.0 ** draw(finite(-3.0, 2.0))
    S = np.array([draw(finite(-1.0, 1.0)) for _ in range(3)]) * scale
    dist = draw(st.one_of(st.sampled_from([0.0, 1e-13, 1e-11]), finite(1e-3, 2.0))) * scale
    E = S + dist * _direction(draw)
    if draw(st.booleans()):
        tau = np.linspace(0.0, 1.0, n_t)
    else:
        steps = np.array([draw(finite(0.01, 1.0)) for _ in range(n_t - 1)])
        tau = np.concatenate([[0.0], np.cumsum(steps)])
        tau /= tau[-1]
        tau[-1] = 1.0
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))  # fills the frames only
    C = rng.normal(size=(4, n_t))
    C[0] += draw(st.sampled_from([1.0, 1.0, 0.0, -1.0]))  # total progress > 0, ~0 or < 0
    if draw(st.integers(0, 5)) == 0:
        C[0] = 0.0
    C[1] *= 0.1 * scale
    zero_pairs = draw(st.sampled_from([0.0, 0.1, 1.0]))
    C[2:, rng.uniform(size=n_t) < zero_pairs] = 0.0
    return C, S, E, tau


def reference(C: np.ndarray, S: np.ndarray, E: np.ndarray, tau: np.ndarray) -> np.ndarray:
    return trajectory.decode(C, S, E, t=tau, backend="numpy")


def size(ref: np.ndarray, S: np.ndarray, E: np.ndarray) -> float:
    return float(max(np.abs(ref - S).max(), np.linalg.norm(E - S), np.abs(S).max(), 1e-300))


def kernel_args(tau: np.ndarray) -> tuple[Any, ...]:
    u0, f0 = trajectory.up_forward(UP, FORWARD)
    return (np.ascontiguousarray(tau), u0, f0, float(trajectory.VERTICAL_BLEND_DEG[0]),
            float(trajectory.VERTICAL_BLEND_DEG[1]), trajectory.MIN_REACH)


@given(paths())
@SEARCH
def test_decode_paths_equals_reference(drawn: tuple[np.ndarray, ...]) -> None:
    assert K is not None
    C, S, E, tau = drawn
    got = K.path.decode_paths(C[None], S[None], E[None], *kernel_args(tau))[0]
    ref = reference(C, S, E, tau)
    assert np.all(np.isfinite(got))
    np.testing.assert_array_equal(got[0], S)
    np.testing.assert_array_equal(got[-1], E)
    np.testing.assert_allclose(got, ref, rtol=0, atol=PATH_RTOL * size(ref, S, E))


@given(paths(), st.permutations(range(6)))
@SEARCH
def test_path_row_reads_its_curve_slots(drawn: tuple[np.ndarray, ...],
                                        order: list[int]) -> None:
    """``path_row`` as the program calls it: the four curves at any slots of the row's
    curve table (others hold garbage), written into the row's output."""
    assert K is not None
    C, S, E, tau = drawn
    n_t = tau.size
    cur = np.full((6, n_t), 1e300)
    cv, cr, cc, cs = order[:4]
    cur[[cv, cr, cc, cs]] = C
    out = np.full((3, n_t), np.nan)
    K.path.path_row(cur, cv, cr, cc, cs, *S, *E, *kernel_args(tau), out, np.empty((3, n_t)))
    ref = reference(C, S, E, tau)
    np.testing.assert_array_equal(out.T[[0, -1]], [S, E])
    np.testing.assert_allclose(out.T, ref, rtol=0, atol=PATH_RTOL * size(ref, S, E))


@pytest.mark.parametrize("n_t", [2, 3, 50, 130, 301])
def test_trajectory_decode_numba_equals_numpy(n_t: int) -> None:
    rng = np.random.default_rng(n_t)
    n = 60
    S = rng.normal(size=(n, 3))
    u = rng.normal(size=(n, 3))
    u[:8] = [0.0, 0.0, 1.0]  # straight up / down: the transported reference
    u[8:12] = [0.0, 0.0, -1.0]
    u[12:16] = [0.0, -np.sin(np.radians(20.0)), np.cos(np.radians(20.0))]  # blend band, behind
    u[16:20] *= 1e-14  # no axis
    E = S + u * rng.uniform(0.2, 1.0, size=(n, 1))
    tau = np.sort(rng.uniform(size=n_t))
    tau[0], tau[-1] = 0.0, 1.0
    C = rng.normal(size=(n, 4, n_t))
    C[:, 0] += 1.0
    C[20:24, 0] = -np.abs(C[20:24, 0])  # non-positive total: progress falls back to t
    C[24:26, 0] = 0.0
    C[26:28, 2:] = 0.0  # phi = atan2(0, 0)
    for t in (None, tau):
        ref = trajectory.decode(C, S, E, t=t, backend="numpy")
        got = trajectory.decode(C, S, E, t=t, backend="numba")
        np.testing.assert_allclose(got, ref, rtol=0, atol=PATH_RTOL * np.abs(ref).max())
        np.testing.assert_array_equal(got[:, 0], S)
        np.testing.assert_array_equal(got[:, -1], E)


def test_trajectory_decode_broadcasting_and_round_trip() -> None:
    rng = np.random.default_rng(23)
    t = np.linspace(0.0, 1.0, 201)
    S = rng.normal(size=(2, 3, 3))
    E = S + rng.normal(size=(2, 3, 3))
    bump = np.sin(np.pi * t)[:, None] * rng.normal(size=(2, 3, 1, 3)) * 0.1
    path = S[..., None, :] + t[:, None] * (E - S)[..., None, :] + bump
    C = trajectory.encode(path)
    got = trajectory.decode(C, S, E, backend="numba")
    scale = float(np.abs(path).max())
    np.testing.assert_allclose(got, trajectory.decode(C, S, E, backend="numpy"), rtol=0,
                               atol=PATH_RTOL * scale)
    np.testing.assert_allclose(got, path, atol=1e-5)  # O(dt^2) round trip
    # one set of curves for several ends
    one = trajectory.decode(C[0, 0], S, E, backend="numba")
    np.testing.assert_allclose(one, trajectory.decode(C[0, 0], S, E, backend="numpy"), rtol=0,
                               atol=PATH_RTOL * scale)
    assert one.shape == (2, 3, 201, 3)
    with pytest.raises(ShapeError):
        trajectory.decode(C[0, 0], np.zeros(4), np.ones(4), backend="numba")

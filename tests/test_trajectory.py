"""Hand trajectory (v, r, cos phi, sin phi): round trips, exact endpoints, vertical reaches."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from helpers.strategies import search
from motionreg.errors import ShapeError, SpecError
from motionreg.trajectory import VERTICAL_BLEND_DEG, decode, encode, reach_frame

UP = np.array([0.0, 0.0, 1.0])
FWD = np.array([0.0, 1.0, 0.0])


def smooth_path(S: np.ndarray, E: np.ndarray, t: np.ndarray, bow: np.ndarray) -> np.ndarray:
    """Minimum-jerk progress plus a sinusoidal bow (vanishing at both ends)."""
    p = 10 * t**3 - 15 * t**4 + 6 * t**5
    return (
        S
        + (E - S) * p[:, None]
        + np.sin(np.pi * t)[:, None] * bow
        + 0.3 * np.sin(2 * np.pi * t)[:, None] * np.cross(bow, E - S)
    )


def tilted(theta_deg: float, azimuth_deg: float, down: bool = False) -> np.ndarray:
    th, az = np.radians(theta_deg), np.radians(azimuth_deg)
    v = np.array([np.sin(th) * np.cos(az), np.sin(th) * np.sin(az), np.cos(th)])
    return -v if down else v


def angle_deg(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.degrees(np.arccos(np.clip(np.sum(a * b, -1), -1.0, 1.0)))


# ----------------------------------------------------------------------------- round trips


def test_round_trip_fine_grid_and_second_order_convergence() -> None:
    rng = np.random.default_rng(0)
    S, E = rng.normal(size=3), rng.normal(size=3)
    bow = 0.2 * rng.normal(size=3)
    errs = []
    for n in (201, 401, 2001):
        t = np.linspace(0, 1, n)
        H = smooth_path(S, E, t, bow)
        C = encode(H, t=t)
        assert C.shape == (4, n)
        H2 = decode(C, S, E, t=t)
        errs.append(np.abs(H2 - H).max() / np.linalg.norm(E - S))
    assert errs[2] < 1e-6
    # gradient + trapezoid: the round-trip error is discretisation error, O(dt^2)
    assert 3.0 < errs[0] / errs[1] < 5.0


def test_round_trip_nonuniform_time_in_seconds() -> None:
    rng = np.random.default_rng(1)
    u = np.sort(np.concatenate([[0, 1], rng.uniform(size=1500)]))
    t_sec = 0.3 + 1.7 * u  # seconds, irregular
    S, E = np.array([0.1, 0.2, 0.9]), np.array([0.5, 0.6, 1.2])
    H = smooth_path(S, E, u, np.array([0.0, 0.05, 0.1]))
    H2 = decode(encode(H, t=t_sec), S, E, t=t_sec)
    assert np.abs(H2 - H).max() < 1e-5


def test_known_curves_for_simple_paths() -> None:
    t = np.linspace(0, 1, 101)
    S, E = np.array([0.0, 0.0, 1.0]), np.array([0.0, 0.8, 1.0])  # forward, horizontal
    H = S + (E - S) * t[:, None]
    C = encode(H, t=t)
    np.testing.assert_allclose(C[0], 1.0, atol=1e-12)  # constant progress speed
    np.testing.assert_allclose(C[1], 0.0, atol=1e-15)
    # a bow straight up: phi = 0 (the projection of up), r the bow height
    H = H + 0.1 * np.sin(np.pi * t)[:, None] * UP
    C = encode(H, t=t)
    np.testing.assert_allclose(C[1], 0.1 * np.sin(np.pi * t), atol=1e-15)
    np.testing.assert_allclose(C[2], 1.0, atol=1e-12)  # held at the on-axis end points too
    np.testing.assert_allclose(C[3], 0.0, atol=1e-12)
    # a bow to the right (+x): a2 = e x a1 = y x z = +x, so phi = +90 deg
    H2 = S + (E - S) * t[:, None] + 0.1 * np.sin(np.pi * t)[:, None] * np.array([1.0, 0, 0])
    C = encode(H2, t=t)
    np.testing.assert_allclose(C[2], 0.0, atol=1e-12)
    np.testing.assert_allclose(C[3], 1.0, atol=1e-12)


@given(st.integers(0, 2**32 - 1), st.sampled_from(["random", "zero_v", "negative_v", "big_r"]))
@settings(max_examples=60, deadline=None)
def test_decode_meets_endpoints_whatever_the_curves(seed: int, kind: str) -> None:
    rng = np.random.default_rng(seed)
    n = int(rng.integers(2, 60))
    t = np.sort(rng.uniform(size=n))
    t[0], t[-1] = 0.0, 1.0
    if np.any(np.diff(t) <= 0):
        t = np.linspace(0, 1, n)
    C = rng.normal(size=(3, 4, n))
    if kind == "zero_v":
        C[:, 0] = 0.0
    elif kind == "negative_v":
        C[:, 0] = -np.abs(C[:, 0])
    elif kind == "big_r":
        C[:, 1] = 1e3 * np.abs(C[:, 1])
    S, E = rng.normal(size=(3, 3)), rng.normal(size=(3, 3))
    E[0] = S[0]  # a zero-length reach too
    H = decode(C, S, E, t=t)
    assert H.shape == (3, n, 3) and np.all(np.isfinite(H))
    np.testing.assert_array_equal(H[:, 0], S)
    np.testing.assert_array_equal(H[:, -1], E)


def test_progress_normalisation_and_fallback() -> None:
    t = np.linspace(0, 1, 51)
    S, E = np.zeros(3), np.array([1.0, 0.0, 0.0])
    C = np.zeros((4, 51))
    C[0] = 7.0 * t * (1 - t)  # any positive scale: p(1) = 1 after division
    C[2] = 1.0
    H = decode(C, S, E, t=t)
    p = H[:, 0]
    assert p[-1] == 1.0 and np.all(np.diff(p) > 0)
    np.testing.assert_allclose(p, 3 * t**2 - 2 * t**3, atol=1e-3)
    C[0] = 0.0  # v integrating to zero: documented fallback p = t
    np.testing.assert_allclose(decode(C, S, E, t=t)[:, 0], t, atol=1e-15)


def test_broadcast_over_motions_and_frames() -> None:
    rng = np.random.default_rng(3)
    t = np.linspace(0, 1, 301)
    S, E = rng.normal(size=(2, 3, 3)), rng.normal(size=(2, 3, 3))
    H = np.stack(
        [
            np.stack([smooth_path(S[i, j], E[i, j], t, 0.1 * rng.normal(size=3)) for j in range(3)])
            for i in range(2)
        ]
    )
    C = encode(H, t=t)
    assert C.shape == (2, 3, 4, 301)
    H2 = decode(C, S, E, t=t)
    for i in range(2):
        for j in range(3):
            np.testing.assert_allclose(encode(H[i, j], t=t), C[i, j], atol=1e-13)
    assert np.abs(H2 - H).max() < 1e-4


# ----------------------------------------------------------------------------- reference


def test_straight_up_and_straight_down() -> None:
    z = np.zeros(3)
    _, _, a1, _ = reach_frame(z, UP)
    np.testing.assert_allclose(a1, -FWD, atol=1e-15)
    _, _, a1, _ = reach_frame(z, -UP)
    np.testing.assert_allclose(a1, FWD, atol=1e-15)
    for E in (UP, -UP, 0.7 * UP):
        t = np.linspace(0, 1, 1001)
        H = smooth_path(z, E, t, np.array([0.05, 0.1, 0.0]))
        C = encode(H, t=t)
        assert np.all(np.isfinite(C))
        assert np.abs(decode(C, z, E, t=t) - H).max() < 1e-5


@pytest.mark.parametrize("down", [False, True])
def test_reaches_at_a_tenth_of_a_degree_from_vertical(down: bool) -> None:
    """The reference barely moves; the paper's projection of up would spin round."""
    E = np.stack([tilted(0.1, az, down) for az in range(0, 360, 15)])
    _, _, a1, _ = reach_frame(np.zeros(3), E)
    _, _, a1_v, _ = reach_frame(np.zeros(3), -UP if down else UP)
    assert angle_deg(a1, a1_v).max() < 0.2
    proj = UP - (E @ UP)[:, None] * E
    proj /= np.linalg.norm(proj, axis=1, keepdims=True)
    assert angle_deg(proj, proj[:1]).max() > 170  # the instability this rule removes
    # the same path leaning by 0.1 deg in any direction has nearly the same curves
    t = np.linspace(0, 1, 201)
    bow = np.array([0.1, 0.0, 0.0])
    base = encode(smooth_path(np.zeros(3), -UP if down else UP, t, bow), t=t)
    for Ei in E[::4]:
        C = encode(smooth_path(np.zeros(3), Ei, t, bow), t=t)
        assert np.abs(C[2:] - base[2:]).max() < 0.02


def test_paper_reference_away_from_vertical() -> None:
    rng = np.random.default_rng(5)
    E = rng.normal(size=(5000, 3))
    E /= np.linalg.norm(E, axis=1, keepdims=True)
    theta = np.degrees(np.arccos(np.abs(E @ UP)))
    far = E[theta >= VERTICAL_BLEND_DEG[1]]
    e, _L, a1, a2 = reach_frame(np.zeros(3), far)
    proj = UP - (far @ UP)[:, None] * far
    proj /= np.linalg.norm(proj, axis=1, keepdims=True)
    np.testing.assert_allclose(a1, proj, atol=1e-12)
    np.testing.assert_allclose(np.sum(a1 * e, -1), 0, atol=1e-15)
    np.testing.assert_allclose(a2, np.cross(e, a1), atol=1e-15)
    # in the sagittal plane the near-vertical rule agrees with the paper's definition too
    for th in (1.0, 5.0, 15.0, 25.0):
        for Ev in (tilted(th, 90.0), tilted(th, 270.0, down=True)):  # up / down, tilted forward
            _, _, b1, _ = reach_frame(np.zeros(3), Ev)
            p = UP - (Ev @ UP) * Ev
            np.testing.assert_allclose(b1, p / np.linalg.norm(p), atol=1e-12)


def test_reference_is_continuous_except_two_backward_directions() -> None:
    rng = np.random.default_rng(7)
    E = rng.normal(size=(100000, 3))
    E /= np.linalg.norm(E, axis=1, keepdims=True)
    E2 = E + 1e-6 * rng.normal(size=E.shape)
    E2 /= np.linalg.norm(E2, axis=1, keepdims=True)
    _, _, a, _ = reach_frame(np.zeros(3), E)
    _, _, b, _ = reach_frame(np.zeros(3), E2)
    ratio = np.linalg.norm(a - b, axis=1) / np.linalg.norm(E - E2, axis=1)
    # the two singular directions of the rule: mid-band, tilted backwards (-forward)
    mid = np.radians(np.mean(VERTICAL_BLEND_DEG))
    sing = np.array([[0.0, -np.sin(mid), np.cos(mid)], [0.0, -np.sin(mid), -np.cos(mid)]])
    dist = np.radians(angle_deg(E[:, None], sing[None]).min(axis=1))
    # Lipschitz away from the singular points, growing only like 1/distance near them
    assert ratio[dist > np.radians(30)].max() < 6.0
    assert (ratio * dist).max() < 5.0
    assert ratio[dist < np.radians(5)].max() > 20.0  # the hairy ball theorem, where documented


def test_zero_length_reach() -> None:
    """No axis: e falls back to forward; the part of the path across it round-trips."""
    t = np.linspace(0, 1, 501)
    S = np.array([0.2, 0.3, 1.0])
    loop = np.sin(np.pi * t)[:, None] * np.array([0.1, 0.0, 0.05])  # perpendicular to forward
    H = S + loop
    C = encode(H, t=t)
    assert np.all(np.isfinite(C))
    np.testing.assert_allclose(C[0], 1.0, atol=1e-12)  # p falls back to t
    np.testing.assert_allclose(decode(C, S, S, t=t), H, atol=1e-12)
    H2 = H + np.sin(np.pi * t)[:, None] * 0.05 * FWD  # the forward part is lost (documented)
    H3 = decode(encode(H2, t=t), S, S, t=t)
    np.testing.assert_allclose(H3, H, atol=1e-12)


def test_missing_frames_stay_missing() -> None:
    t = np.linspace(0, 1, 101)
    H = smooth_path(np.zeros(3), np.array([0.3, 0.4, 0.2]), t, np.array([0.0, 0.0, 0.1]))
    H[50] = np.nan
    C = encode(H, t=t)
    assert np.isnan(C[:, 50]).all()
    assert np.isfinite(np.delete(C[1:], 50, axis=1)).all()


def test_bad_inputs() -> None:
    with pytest.raises(ShapeError, match="path"):
        encode(np.zeros((5, 2)))
    with pytest.raises(ShapeError, match="curves"):
        decode(np.zeros((3, 10)), np.zeros(3), np.ones(3))
    with pytest.raises(SpecError, match="increasing"):
        encode(np.zeros((3, 3)), t=[0.0, 0.5, 0.5])
    with pytest.raises(ShapeError, match=r"t with shape \(3,\)"):
        encode(np.zeros((3, 3)), t=[0.0, 1.0])
    with pytest.raises(SpecError, match="parallel"):
        encode(np.zeros((3, 3)), forward=(0, 0, 2))


# ------------------------------------------------------------- searched single cases
@st.composite
def path_cases(draw: st.DrawFn) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Curves (4, n_t), start, end, t: every number drawn, over orders of magnitude."""
    def num(lo: float, hi: float) -> st.SearchStrategy[float]:
        return st.floats(lo, hi, allow_nan=False, allow_infinity=False)

    n = draw(st.integers(2, 40))
    steps = np.array([10.0 ** draw(num(-6.0, 0.0)) for _ in range(n - 1)])
    t = np.concatenate([[0.0], np.cumsum(steps)])
    scale = 10.0 ** draw(num(-3.0, 3.0))
    v = np.array([draw(st.one_of(st.just(0.0), num(-1e3, 1e3))) for _ in range(n)])
    r = np.array([draw(st.one_of(st.just(0.0), num(0.0, 10.0))) for _ in range(n)]) * scale
    cs = np.array([[draw(st.one_of(st.just(0.0), num(-1.0, 1.0))) for _ in range(n)]
                   for _ in range(2)])
    S = np.array([draw(num(-1.0, 1.0)) for _ in range(3)]) * scale
    if draw(st.booleans()):
        E = S.copy()  # a zero-length reach
    else:
        E = S + np.array([draw(num(-1.0, 1.0)) for _ in range(3)]) * scale
    if draw(st.booleans()):
        E[:2] = S[:2]  # straight up or down: the vertical blend of the frame
    return np.vstack([v, r, cs]), S, E, t


@given(path_cases())
@search(200)
def test_searched_paths_meet_their_endpoints(case: tuple[np.ndarray, ...]) -> None:
    C, S, E, t = case
    H = decode(C, S, E, t=t)
    assert H.shape == (t.size, 3) and np.all(np.isfinite(H))
    np.testing.assert_array_equal(H[0], S)
    np.testing.assert_array_equal(H[-1], E)

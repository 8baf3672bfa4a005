"""Stretch pivot coordinates: structure, exact decoding, round trips, ranges, degenerate cases."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from helpers.strategies import ChainCase, chain_cases, search
from motionreg import stretchpivot
from motionreg.errors import OutOfRangeWarning, ShapeError, SpecError, UnreachableTargetError
from motionreg.stretchpivot import (
    Chain,
    expit,
    logit,
    reach_range,
    stretch_pivot_ranges,
)

BODY = ["LBALL", "LANK", "LKNEE", "LHIP", "L5S1", "C7T1", "SS", "RSHO", "RELB", "RWRI", "RGRIP"]
BODY_PIVOTS = ["C7T1", "LHIP", "RSHO", "RELB", "LKNEE"]
BODY_LENGTHS = np.array([0.15, 0.42, 0.45, 0.12, 0.50, 0.20, 0.18, 0.30, 0.27, 0.08])
SETTINGS = settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])


# ----------------------------------------------------------------------------- helpers


def link_lengths(X: np.ndarray) -> np.ndarray:
    return np.linalg.norm(np.diff(X, axis=-2), axis=-1)


def random_params(
    chain: Chain,
    rng: np.random.Generator,
    n: int,
    *,
    corners: bool = True,
    q_range: tuple[float, float] = (0.0, 1.0),
) -> np.ndarray:
    Q = rng.normal(size=(n, chain.n_params))
    nq = int(chain.stretch_mask.sum())
    q = rng.uniform(*q_range, size=(n, nq))
    if corners and nq:
        pick = rng.uniform(size=q.shape) < 0.25
        q = np.where(pick, rng.integers(0, 2, size=q.shape).astype(float), q)
    Q[:, chain.stretch_mask] = q
    return Q


def random_targets(
    lengths: np.ndarray, rng: np.random.Generator, n: int, *, ends: bool = True, margin: float = 0.0
) -> tuple[np.ndarray, np.ndarray]:
    lo, hi = reach_range(lengths)
    f = rng.uniform(margin, 1.0 - margin, size=n)
    if ends:
        f[: n // 8] = 0.0
        f[n // 8 : n // 4] = 1.0
    dist = lo + f * (hi - lo)
    u = rng.normal(size=(n, 3))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    P = rng.normal(size=(n, 3))
    return P, P + dist[:, None] * u


@st.composite
def chains(draw: st.DrawFn) -> tuple[Chain, np.ndarray, int]:
    n_links = draw(st.integers(2, 12))
    markers = [f"M{i}" for i in range(n_links + 1)]
    interior = markers[1:-1]
    pivots = draw(st.permutations(interior))
    k = draw(st.integers(0, len(interior)))
    # the lengths drawn by hypothesis (two orders of magnitude), so that a failure shrinks
    # them; the seed only fills the batch of postures each example decodes
    exps = draw(st.lists(st.floats(-2.0, 0.0), min_size=n_links, max_size=n_links))
    lengths = 10.0 ** np.array(exps)
    seed = draw(st.integers(0, 2**32 - 1))
    return Chain(markers, pivots[:k]), lengths, seed


def assert_valid(X: np.ndarray, P: np.ndarray, D: np.ndarray, lengths: np.ndarray) -> None:
    assert np.all(np.isfinite(X))
    np.testing.assert_array_equal(X[..., 0, :], P)
    np.testing.assert_array_equal(X[..., -1, :], D)
    rel = np.abs(link_lengths(X) - lengths) / lengths
    assert rel.max() <= 1e-9, f"link length error {rel.max():.3g}"


def node_dof(chain: Chain) -> int:
    return sum({"stretch_pivot": 3, "stretch": 2, "pivot": 1}[nd.kind] for nd in chain._nodes)


# ----------------------------------------------------------------------------- structure


def test_body_chain_structure_matches_paper() -> None:
    ch = Chain(BODY, BODY_PIVOTS)
    assert ch.n_links == 10 and ch.n_dof == 17 and node_dof(ch) == 17
    # every interior marker is placed exactly once
    assert sorted(nd.medial for nd in ch._nodes) == list(range(1, 10))
    kinds = {BODY[nd.medial]: nd.kind for nd in ch._nodes}
    assert kinds["C7T1"] == kinds["LHIP"] == kinds["RSHO"] == "stretch_pivot"
    assert kinds["RELB"] == kinds["LKNEE"] == "stretch"
    assert {kinds[m] for m in ("LANK", "L5S1", "SS", "RWRI")} == {"pivot"}
    assert ch.param_names[:5] == ("C7T1.q_s", "C7T1.q_d", "C7T1.n_x", "C7T1.n_y", "C7T1.n_z")
    assert "RELB.q" in ch.param_names and "LANK.q" not in ch.param_names
    assert ch.n_params == len(ch.param_names) == len(ch.stretch_mask)
    assert [n for n, m in zip(ch.param_names, ch.stretch_mask, strict=True) if m] == [
        "C7T1.q_s",
        "C7T1.q_d",
        "LHIP.q_s",
        "LHIP.q_d",
        "LKNEE.q",
        "RSHO.q_s",
        "RSHO.q_d",
        "RELB.q",
    ]
    text = ch.describe()
    for m in BODY[1:-1]:
        assert m in text
    assert "17 dof" in repr(ch) and "C7T1" in repr(ch)


@given(chains())
@SETTINGS
def test_dof_count_is_2l_minus_3(c: tuple[Chain, np.ndarray, int]) -> None:
    ch, _, _ = c
    assert ch.n_dof == 2 * ch.n_links - 3 == node_dof(ch)
    assert sorted(nd.medial for nd in ch._nodes) == list(range(1, ch.n_links))
    assert ch.n_params == ch.n_dof + 2 * len(ch._nodes)


def test_decode_jacobian_rank_equals_dof() -> None:
    """The parameters are independent: the decode map has rank exactly 2l - 3."""
    rng = np.random.default_rng(3)
    for markers, pivots in [(BODY, BODY_PIVOTS), ([f"m{i}" for i in range(8)], [])]:
        ch = Chain(markers, pivots)
        L = BODY_LENGTHS[: ch.n_links]
        Q = random_params(ch, rng, 1, corners=False, q_range=(0.2, 0.8))[0]
        P, D = np.zeros(3), np.array([0.1, 0.3, 0.5]) * reach_range(L)[1] / 0.6
        h = 1e-6
        base = ch.decode(Q, P, D, L).ravel()
        J = np.stack(
            [
                (ch.decode(Q + h * np.eye(ch.n_params)[k], P, D, L).ravel() - base) / h
                for k in range(ch.n_params)
            ],
            axis=1,
        )
        sv = np.linalg.svd(J, compute_uv=False)
        rank = int((sv > 1e-6 * sv[0]).sum())
        assert rank == ch.n_dof


@pytest.mark.parametrize(
    ("markers", "pivots", "match"),
    [
        (["A", "B"], [], "at least 2 links"),
        (["A", "B", "C"], ["X"], "X"),
        (["A", "B", "C"], ["A"], "endpoint"),
        (["A", "B", "C", "D"], ["B", "B"], "more than once"),
        (["A", "B", "A"], [], "unique"),
    ],
)
def test_bad_chain_specs(markers: list[str], pivots: list[str], match: str) -> None:
    with pytest.raises(SpecError, match=match):
        Chain(markers, pivots)


def test_three_link_default_and_precedence() -> None:
    ch = Chain(["A", "B", "C", "D"])
    assert [(nd.kind, nd.medial) for nd in ch._nodes] == [("stretch", 1), ("pivot", 2)]
    ch = Chain(["A", "B", "C", "D"], ["C"])
    assert [(nd.kind, nd.medial) for nd in ch._nodes] == [("stretch", 2), ("pivot", 1)]
    ch = Chain(list("ABCDEFG"))  # 6 links, no pivots: middle marker D
    assert ch._nodes[0].medial == 3 and ch._nodes[0].kind == "stretch_pivot"
    ch = Chain(list("ABCDEFG"), ["B"])  # one link on the proximal side: stretch only
    assert ch._nodes[0].kind == "stretch" and ch._nodes[0].medial == 1


# ----------------------------------------------------------------------------- properties


@given(chains())
@SETTINGS
def test_any_params_decode_to_an_exact_chain(c: tuple[Chain, np.ndarray, int]) -> None:
    ch, L, seed = c
    rng = np.random.default_rng(seed)
    n = 64
    Q = random_params(ch, rng, n)
    # some normals parallel to their axis or zero: must stay finite
    Q[:4, ~ch.stretch_mask] = 0.0
    P, D = random_targets(L, rng, n)
    X = ch.decode(Q, P, D, L)
    assert_valid(X, P, D, L)


@given(chains())
@SETTINGS
def test_encode_decode_params_round_trip(c: tuple[Chain, np.ndarray, int]) -> None:
    ch, L, seed = c
    rng = np.random.default_rng(seed)
    n = 32
    Q = random_params(ch, rng, n, corners=False, q_range=(0.05, 0.95))
    P, D = random_targets(L, rng, n, ends=False, margin=0.05)
    X = ch.decode(Q, P, D, L)
    enc = ch.encode(X, L)
    assert enc.n_clipped == 0
    m = ch.stretch_mask
    np.testing.assert_allclose(enc.params[:, m], Q[:, m], atol=1e-6)
    for nd in ch._nodes:
        o = nd.offset + nd.n_stretch
        e = X[:, nd.distal] - X[:, nd.proximal]
        e /= np.linalg.norm(e, axis=1, keepdims=True)
        n_in = Q[:, o : o + 3]
        n_in = n_in - np.sum(n_in * e, 1, keepdims=True) * e
        n_in /= np.linalg.norm(n_in, axis=1, keepdims=True)
        np.testing.assert_allclose(enc.params[:, o : o + 3], n_in, atol=1e-6)


@given(chains())
@SETTINGS
def test_decode_encode_posture_round_trip(c: tuple[Chain, np.ndarray, int]) -> None:
    """Any valid posture comes back: generic ones to 1e-9, degenerate ones to ~sqrt(eps)."""
    ch, L, seed = c
    rng = np.random.default_rng(seed)
    n = 32
    scale = L.sum()
    # generic postures: forward kinematics with random directions (lengths exact)
    dirs = rng.normal(size=(n, ch.n_links, 3))
    dirs /= np.linalg.norm(dirs, axis=-1, keepdims=True)
    X = np.concatenate([np.zeros((n, 1, 3)), np.cumsum(dirs * L[:, None], axis=1)], axis=1)
    enc = ch.encode(X, L, eps=0.0)
    X2 = ch.decode(enc.params, X[:, 0], X[:, -1], L)
    np.testing.assert_allclose(X2, X, atol=1e-9 * scale)
    # degenerate postures: fully stretched ones, and ones decoded from corner parameters
    # (sub-chains at full reach or folded). A (nearly) collinear medial sits at
    # sqrt(rounding of |D - P|) from its axis, so positions agree to ~sqrt(eps) only;
    # link lengths and endpoints stay exact to rounding.
    dirs[:4] = dirs[:4, :1]
    Xs = np.concatenate([np.zeros((n, 1, 3)), np.cumsum(dirs * L[:, None], axis=1)], axis=1)
    Q = random_params(ch, rng, n)
    P, D = random_targets(L, rng, n)
    X = np.concatenate([Xs[:4], ch.decode(Q, P, D, L)])
    enc = ch.encode(X, L, eps=0.0)
    X2 = ch.decode(enc.params, X[:, 0], X[:, -1], L)
    np.testing.assert_allclose(X2, X, atol=1e-6 * scale)
    assert_valid(X2, X[:, 0], X[:, -1], L)


def test_broadcasting_over_motions_and_frames() -> None:
    rng = np.random.default_rng(5)
    ch = Chain(BODY, BODY_PIVOTS)
    Q = random_params(ch, rng, 12).reshape(3, 4, ch.n_params)
    P0, D0 = random_targets(BODY_LENGTHS, rng, 12)
    D0 = D0 - P0
    X = ch.decode(Q, np.zeros(3), D0.reshape(3, 4, 3), BODY_LENGTHS)
    assert X.shape == (3, 4, 11, 3)
    for i in range(3):
        for j in range(4):
            Xij = ch.decode(Q[i, j], np.zeros(3), D0.reshape(3, 4, 3)[i, j], BODY_LENGTHS)
            np.testing.assert_allclose(X[i, j], Xij, rtol=0, atol=1e-14)
    enc = ch.encode(X, BODY_LENGTHS[None, None])
    assert enc.params.shape == (3, 4, ch.n_params)
    # lengths per motion (e.g. per subject), broadcast over frames
    L3 = BODY_LENGTHS * np.array([0.9, 1.0, 1.1])[:, None, None]
    X3 = ch.decode(Q, np.zeros(3), 0.8 * D0.reshape(3, 4, 3), L3)
    np.testing.assert_allclose(link_lengths(X3), np.broadcast_to(L3, (3, 4, 10)), rtol=1e-12)
    np.testing.assert_allclose(ch.encode(X3, L3).params[1], ch.encode(X3[1], BODY_LENGTHS).params)


def test_nonrigid_data_is_clipped_and_counted() -> None:
    """Observed spans beyond the nominal lengths clip q to [eps, 1 - eps] and are counted."""
    rng = np.random.default_rng(8)
    ch = Chain(BODY, BODY_PIVOTS)
    Q = random_params(ch, rng, 50, corners=False, q_range=(0.9, 0.999))
    P, D = random_targets(BODY_LENGTHS, rng, 50, ends=False, margin=0.3)
    X = ch.decode(Q, P, D, BODY_LENGTHS * 1.05)  # subject longer than nominal
    enc = ch.encode(X, BODY_LENGTHS, eps=1e-4)
    q = enc.params[:, ch.stretch_mask]
    assert enc.n_clipped > 0 and enc.n_clipped == int(enc.clipped.sum())
    assert q.min() >= 1e-4 and q.max() <= 1 - 1e-4
    assert np.all(np.isfinite(logit(q)))
    X2 = ch.decode(enc.params, P, D, BODY_LENGTHS, on_unreachable="clamp")
    assert np.all(np.isfinite(X2))
    assert np.abs(link_lengths(X2) - BODY_LENGTHS).max() < 1e-12


# ----------------------------------------------------------------------------- ranges


def test_true_reachable_range_ankle_knee_hip() -> None:
    """Shank != thigh: the chain cannot fold to 0, the paper's [0, sum] is wrong."""
    shank, thigh = 0.42, 0.46
    lo, hi = reach_range([shank, thigh])
    assert lo == pytest.approx(0.04) and hi == pytest.approx(0.88)
    rng = np.random.default_rng(0)
    u = rng.normal(size=(100000, 2, 3))
    u /= np.linalg.norm(u, axis=-1, keepdims=True)
    span = np.linalg.norm(u[:, 0] * shank + u[:, 1] * thigh, axis=-1)
    assert span.min() >= lo - 1e-12 and span.min() < lo + 0.01  # brute force agrees
    ch = Chain(["ANK", "KNEE", "HIP"])
    X = ch.decode(np.array([1.0, 0.0, 0.0]), np.zeros(3), [0.0, 0.0, lo], [shank, thigh])
    assert_valid(X, np.zeros(3), np.array([0.0, 0.0, lo]), np.array([shank, thigh]))
    with pytest.raises(UnreachableTargetError, match=r"ANK->HIP.*0\.01 m.*\[0\.04, 0\.88\]"):
        ch.decode(np.array([1.0, 0.0, 0.0]), np.zeros(3), [0.0, 0.0, 0.01], [shank, thigh])


def test_true_lower_bound_matters_inside_a_stretch_pivot_node() -> None:
    """With the paper's lo = 0, q_s = 0 folds foot + shank (0.10, 0.45 m) below their reach."""
    ch = Chain(["BALL", "ANK", "KNEE", "HIP", "L5"], ["KNEE"])
    L = np.array([0.10, 0.45, 0.46, 0.45])
    m_p, m_d = 0.55, 0.91
    lo_p, lo_d = 0.35, 0.01
    D = 0.50
    s_lo, _, d_lo, d_hi = stretch_pivot_ranges(m_p, m_d, D)  # paper: lo = 0
    for q in (0.0, 1.0):
        d = d_lo + q * (d_hi - d_lo)
        assert (s_lo - d) / 2 * m_p < lo_p - 0.1  # the ball-knee span cannot be this short
    s_lo, _s_hi, d_lo, d_hi = stretch_pivot_ranges(m_p, m_d, D, lo_p=lo_p, lo_d=lo_d)
    for q in (0.0, 1.0):
        d = d_lo + q * (d_hi - d_lo)
        assert (s_lo - d) / 2 * m_p >= lo_p - 1e-12 and (s_lo + d) / 2 * m_d >= lo_d - 1e-12
    for qs, qd in [(0.0, 0.0), (0.0, 1.0), (1.0, 0.0), (1.0, 1.0)]:
        Q = np.ones(ch.n_params)
        Q[ch.stretch_mask] = 0.0
        Q[:2] = qs, qd
        X = ch.decode(Q, np.zeros(3), [D, 0.0, 0.0], L)
        assert_valid(X, np.zeros(3), np.array([D, 0.0, 0.0]), L)


def _appendix(mp: float, md: float, mpd: float, x: float, *, slip: bool) -> tuple[float, ...]:
    """The paper's appendix formulas, as printed (slip=True) or corrected (max for q_dmin)."""
    q_smax = 2.0
    if md - mp >= mpd:
        q_smax = (mpd + mp + md) / md
    if mp - md >= mpd:
        q_smax = (mpd + mp + md) / mp
    a = mpd / md if mpd < md else (mpd - md + mp) / mp
    b = mpd / mp if mpd < mp else (mpd - mp + md) / md
    q_smin = min(a, b)
    a = 2 * (mpd + x * mp) / (mp + md) - x
    b = x - 2 * (mpd - x * md) / (mp - md) if mp > md else 2.0
    q_dmax = min(x, 2 - x, a, b)
    a = x - 2 * (mpd + x * md) / (mp + md)
    b = x - 2 * (mpd - x * md) / (mp - md) if mp < md else -2.0
    q_dmin = (min if slip else max)(-x, x - 2, a, b)
    return q_smin, q_smax, q_dmin, q_dmax


def _feasible(mp: float, md: float, mpd: float, pp: float, pd: float, tol: float = 1e-9) -> bool:
    lp, ld = pp * mp, pd * md
    return bool(
        -tol <= pp <= 1 + tol
        and -tol <= pd <= 1 + tol
        and lp + ld >= mpd - tol
        and abs(lp - ld) <= mpd + tol
    )


def test_appendix_q_dmin_slip() -> None:
    """min(-x, x - 2, a, b) gives infeasible (p_p, p_d); max(...) equals our clipped range."""
    rng = np.random.default_rng(11)
    n_infeasible = 0
    for _ in range(300):
        mp, md = rng.uniform(0.1, 2.0, 2)
        mpd = rng.uniform(0.0, mp + md)
        s_lo, s_hi, _, _ = stretch_pivot_ranges(mp, md, mpd)
        x = float(s_lo + rng.uniform() * (s_hi - s_lo))
        _, _, d_lo, d_hi = stretch_pivot_ranges(mp, md, mpd, s=x)
        q_smin, q_smax, dmin_slip, dmax = _appendix(mp, md, mpd, x, slip=True)
        _, _, dmin_fixed, _ = _appendix(mp, md, mpd, x, slip=False)
        # the corrected appendix is an independent closed form for our ranges
        assert s_lo == pytest.approx(q_smin, abs=1e-12)
        assert s_hi == pytest.approx(q_smax, abs=1e-12)
        assert d_lo == pytest.approx(dmin_fixed, abs=1e-12)
        assert d_hi == pytest.approx(dmax, abs=1e-12)
        assert _feasible(mp, md, mpd, (x - d_lo) / 2, (x + d_lo) / 2)
        assert _feasible(mp, md, mpd, (x - d_hi) / 2, (x + d_hi) / 2)
        n_infeasible += not _feasible(mp, md, mpd, (x - dmin_slip) / 2, (x + dmin_slip) / 2)
    assert n_infeasible > 250  # the slip breaks (nearly) every chain at q_d = 0


def test_polygon_ranges_match_brute_force_grid() -> None:
    """s and d ranges with true lower bounds against a dense feasibility grid."""
    rng = np.random.default_rng(2)
    g = np.linspace(0, 1, 1201)
    PP, PD = np.meshgrid(g, g, indexing="ij")
    for _ in range(20):
        mp, md = rng.uniform(0.1, 2.0, 2)
        lo_p, lo_d = rng.uniform(0, 0.5) * mp, rng.uniform(0, 0.5) * md
        lo = max(0.0, lo_p - md, lo_d - mp)
        mpd = rng.uniform(lo, mp + md)
        lp, ld = PP * mp, PD * md
        ok = (lp >= lo_p) & (ld >= lo_d) & (lp + ld >= mpd) & (np.abs(lp - ld) <= mpd)
        if ok.sum() < 50:
            continue
        s = (PP + PD)[ok]
        s_lo, s_hi, _, _ = stretch_pivot_ranges(mp, md, mpd, lo_p=lo_p, lo_d=lo_d)
        assert s_lo <= s.min() + 1e-12 and s.min() - s_lo < 5e-3
        assert s_hi >= s.max() - 1e-12 and s_hi - s.max() < 5e-3


# ----------------------------------------------------------------------------- degenerate


def test_missing_markers_give_nan_parameters() -> None:
    rng = np.random.default_rng(9)
    ch = Chain(BODY, BODY_PIVOTS)
    P, D = random_targets(BODY_LENGTHS, rng, 4, ends=False, margin=0.1)
    X = ch.decode(random_params(ch, rng, 4, corners=False), P, D, BODY_LENGTHS)
    X[1, BODY.index("RWRI")] = np.nan
    enc = ch.encode(X, BODY_LENGTHS)
    names = np.array(ch.param_names)
    nan = np.isnan(enc.params[1])
    # RWRI is the medial of its own pivot node and an endpoint of no node
    assert set(names[nan]) == {"RWRI.n_x", "RWRI.n_y", "RWRI.n_z"}
    assert np.isfinite(enc.params[[0, 2, 3]]).all() and enc.n_clipped == 0


def test_fully_stretched_chain() -> None:
    ch = Chain(BODY, BODY_PIVOTS)
    u = np.array([0.3, -0.2, 0.9]) / np.linalg.norm([0.3, -0.2, 0.9])
    X = np.concatenate([[0.0], np.cumsum(BODY_LENGTHS)])[:, None] * u
    enc = ch.encode(X, BODY_LENGTHS)
    assert np.all(np.isfinite(enc.params))
    X2 = ch.decode(enc.params, X[0], X[-1], BODY_LENGTHS)
    np.testing.assert_allclose(X2, X, atol=1e-12)
    # full reach exactly, with arbitrary parameters
    rng = np.random.default_rng(0)
    Q = random_params(ch, rng, 20)
    X3 = ch.decode(Q, X[0], X[-1], BODY_LENGTHS)
    assert_valid(X3, np.broadcast_to(X[0], (20, 3)), np.broadcast_to(X[-1], (20, 3)), BODY_LENGTHS)
    np.testing.assert_allclose(X3, np.broadcast_to(X, X3.shape), atol=1e-6)


def test_folded_chain_proximal_equals_distal() -> None:
    rng = np.random.default_rng(1)
    for markers, L in [
        (list("ABC"), np.array([0.3, 0.3])),
        (list("ABCDE"), np.array([0.3, 0.2, 0.25, 0.35])),
        (BODY, BODY_LENGTHS),
    ]:
        ch = Chain(markers, [m for m in BODY_PIVOTS if m in markers])
        assert reach_range(L)[0] == 0.0
        Q = random_params(ch, rng, 16)
        P = np.array([0.1, 0.2, 0.3])
        X = ch.decode(Q, P, P, L)
        assert_valid(X, np.broadcast_to(P, (16, 3)), np.broadcast_to(P, (16, 3)), L)
        enc = ch.encode(X, L)
        assert np.all(np.isfinite(enc.params))


def test_zero_normal_and_axis_parallel_normal() -> None:
    ch = Chain(list("ABC"))
    P, D = np.zeros(3), np.array([0.0, 0.0, 0.5])
    for n in ([0.0, 0.0, 0.0], [0.0, 0.0, 2.0], [np.nan, 0.0, 1.0]):
        X = ch.decode(np.array(n), P, D, [0.4, 0.3])
        assert_valid(X, P, D, np.array([0.4, 0.3]))


def test_unreachable_raise_and_clamp() -> None:
    ch = Chain(BODY, BODY_PIVOTS)
    _lo, hi = reach_range(BODY_LENGTHS)
    rng = np.random.default_rng(4)
    Q = random_params(ch, rng, 6)
    P = np.zeros((6, 3))
    D = np.zeros((6, 3))
    D[:, 2] = [0.5, 1.0, hi * 1.1, 2.0, hi + 1e-3, 0.7]
    with pytest.raises(UnreachableTargetError, match=r"LBALL->RGRIP.*frame index \(2,\).*2 frame"):
        ch.decode(Q, P, D, BODY_LENGTHS)
    res = ch.decode_full(Q, P, D, BODY_LENGTHS, on_unreachable="clamp")
    assert res.clamped.tolist() == [False, False, True, False, True, False] and res.n_clamped == 2
    assert np.allclose(res.positions[res.clamped, -1, 2], hi, rtol=1e-15)
    assert np.abs(link_lengths(res.positions) - BODY_LENGTHS).max() < 1e-12
    with pytest.warns(OutOfRangeWarning, match="2 frame"):
        ch.decode(Q, P, D, BODY_LENGTHS, on_unreachable="clamp")
    # rounding-level excess is accepted silently
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        ch.decode(Q[0], np.zeros(3), [0, 0, hi * (1 + 1e-14)], BODY_LENGTHS)
    # too close for a chain that cannot fold, clamped outwards
    ch3 = Chain(["A", "B", "C"])
    res = ch3.decode_full(
        [1.0, 0, 0], np.zeros(3), [0, 0, 0.01], [0.5, 0.3], on_unreachable="clamp"
    )
    assert res.n_clamped == 1 and res.positions[-1, 2] == pytest.approx(0.2)


def test_bad_shapes_and_lengths() -> None:
    ch = Chain(list("ABCD"))
    with pytest.raises(ShapeError, match=r"\(\.\.\., 3\)"):
        ch.decode(np.zeros(ch.n_params), np.zeros(3), np.ones(3), [1.0, 1.0])
    with pytest.raises(ShapeError, match="params"):
        ch.decode(np.zeros(3), np.zeros(3), np.ones(3), [1.0, 1.0, 1.0])
    with pytest.raises(SpecError, match="link 1"):
        ch.decode(np.zeros(ch.n_params), np.zeros(3), np.ones(3), [1.0, 0.0, 1.0])
    with pytest.raises(ShapeError, match="positions"):
        ch.encode(np.zeros((5, 3)), [1.0, 1.0, 1.0])
    with pytest.raises(SpecError, match="on_unreachable"):
        ch.decode(
            np.zeros(ch.n_params), np.zeros(3), np.ones(3), [1.0, 1.0, 1.0], on_unreachable="ignore"
        )  # type: ignore[arg-type]


def test_logit_expit() -> None:
    q = np.linspace(1e-9, 1 - 1e-9, 101)
    np.testing.assert_allclose(expit(logit(q)), q, rtol=1e-9)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        x = expit(np.array([-1000.0, 0.0, 1000.0]))
    np.testing.assert_array_equal(x, [0.0, 0.5, 1.0])
    assert logit(0.0) == -np.inf and logit(1.0) == np.inf


# ------------------------------------------------------------- searched single cases
# One posture per example, every number drawn by hypothesis (tests/helpers/strategies.py):
# lengths over six orders of magnitude, near-degenerate chains, targets at the ends of the
# reach. Many examples, each a few milliseconds; a failure shrinks to a minimal chain.
SEARCH = search(300)


def assert_searched_valid(X: np.ndarray, case: ChainCase) -> None:
    """Endpoints exact; each link exact to 1e-9 of itself or 1e-11 of the whole chain.

    The second term is rounding at the chain's scale: near a fold a medial sits at the
    square root of a difference of nearly equal squares, so an error of eps x (chain
    length) grows ~10^4-fold there, which matters for a link 10^-3 of the chain (found by
    the search: 2e-12 m on a 1.7 mm link of a 2 m chain folded to 2e-12 m).
    """
    L = case.lengths
    assert np.all(np.isfinite(X))
    np.testing.assert_array_equal(X[..., 0, :], case.proximal)
    np.testing.assert_array_equal(X[..., -1, :], case.distal)
    err = np.abs(link_lengths(X) - L)
    assert np.all(err <= 1e-9 * L + 1e-11 * L.sum()), (err / L).max()


@pytest.mark.parametrize("backend", ["numpy", "numba"])
@given(case=chain_cases())
@SEARCH
def test_searched_postures_decode_exactly(backend: str, case: ChainCase) -> None:
    if backend == "numba" and not stretchpivot.numba_available():
        pytest.skip("numba is not installed")
    X = case.chain.decode(case.params, case.proximal, case.distal, case.lengths,
                          backend=backend)  # type: ignore[arg-type]
    assert_searched_valid(X, case)


@given(chain_cases(corners=False, margin=0.02))
@SEARCH
def test_searched_stretches_round_trip(case: ChainCase) -> None:
    """Inside the ranges, encode(decode(q)) = q: the stretch coordinates lose nothing."""
    ch = case.chain
    X = ch.decode(case.params, case.proximal, case.distal, case.lengths)
    enc = ch.encode(X, case.lengths)
    assert enc.n_clipped == 0
    m = ch.stretch_mask
    np.testing.assert_allclose(enc.params[m], case.params[m], atol=1e-6)
    X2 = ch.decode(enc.params, case.proximal, case.distal, case.lengths)
    np.testing.assert_allclose(X2, X, atol=1e-6 * case.scale)


@pytest.mark.parametrize("backend", ["numpy", "numba"])
@given(case=chain_cases(outside=True))
@SEARCH
def test_searched_unreachable_targets_raise_or_clamp(backend: str, case: ChainCase) -> None:
    """Out of the reach: an error by default; with clamping, a valid chain on the reach."""
    if backend == "numba" and not stretchpivot.numba_available():
        pytest.skip("numba is not installed")
    ch, L, P, D = case.chain, case.lengths, case.proximal, case.distal
    lo, hi = reach_range(L)
    dist = float(np.linalg.norm(D - P))
    res = ch.decode_full(case.params, P, D, L, on_unreachable="clamp",
                         backend=backend)  # type: ignore[arg-type]
    X = res.positions
    np.testing.assert_array_equal(X[0], P)
    err = np.abs(link_lengths(X) - L)
    assert np.all(err <= 1e-9 * L + 1e-11 * L.sum())  # as in assert_searched_valid
    if lo * (1 + 1e-9) <= dist <= hi * (1 - 1e-9):
        assert res.n_clamped == 0
        np.testing.assert_array_equal(X[-1], D)
    if dist > hi * (1 + 1e-9) or dist < lo * (1 - 1e-9) - 1e-12 * hi:
        assert res.n_clamped == 1
        # the distal end moved onto the nearest reachable distance, along the same line
        reached = float(np.linalg.norm(X[-1] - P))
        assert reached == pytest.approx(min(max(dist, lo), hi), rel=1e-9, abs=1e-12 * hi)
        with pytest.raises(UnreachableTargetError):
            ch.decode(case.params, P, D, L, backend=backend)  # type: ignore[arg-type]


@pytest.mark.parametrize("backend", ["numpy", "numba"])
def test_vanishing_normal_counts_as_zero(backend: str) -> None:
    """Found by the search: a normal of length 4e-162 (nonzero, but its squared norm
    underflows to a subnormal) was normalised to a vector 1.7% short, and the decoded
    links came out 1.7% short. Below 1e-150 a normal now takes the zero-normal fallback,
    on both backends."""
    if backend == "numba" and not stretchpivot.numba_available():
        pytest.skip("numba is not installed")
    ch = Chain(["M0", "M1", "M2"])
    L = np.array([1.0, 1.0])
    P, D = np.zeros(3), np.array([0.0, 0.0, 0.04])
    for tiny in (4.36925856e-162, 1e-200, 5e-324):
        Q = np.array([0.0, tiny, 0.0])
        X = ch.decode_full(Q, P, D, L, backend=backend).positions  # type: ignore[arg-type]
        np.testing.assert_allclose(link_lengths(X), L, rtol=1e-12)
        zero = ch.decode_full(np.zeros(3), P, D, L, backend=backend).positions  # type: ignore[arg-type]
        np.testing.assert_array_equal(X, zero)

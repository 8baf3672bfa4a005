"""The compiled chain decoder (:mod:`motionreg.kernels.chain`) against the numpy reference.

The kernels are driven directly (``decode_chain``, and ``chain_row`` with the
whole-body program's marker and slot maps) on chains drawn by hypothesis
(``tests/helpers/strategies.py``), and through ``Chain.decode_full(...,
backend="numba")`` for broadcasting, validation and errors. The reference is
``Chain.decode_full(..., backend="numpy")``.

What is compared, and to what tolerance (``scale`` = sum of the links plus the
largest proximal coordinate, so that a tolerance is relative to the size of
the numbers in play):

* **Exact properties, on every chain** (degenerate ones included): the proximal
  is returned bit for bit, the distal bit for bit unless clamped, every link
  within ``1e-9`` of itself plus ``1e-11`` of the chain (the bound the numpy
  reference meets, ``tests/test_stretchpivot.py::assert_searched_valid``), and
  the clamp flags are exactly the reference's.
* **Well-conditioned chains** (stretches in [0.02, 0.98], target in the middle
  96% of the reach): positions equal the reference's to ``1e-11 * scale``. The
  kernel takes reciprocals once per row and allows FMA contraction, so each
  operation may round differently (a few ulp); with every triangle of the
  decode 2% away from degenerate, the rounding is amplified by a bounded
  factor through at most 11 nested nodes (measured: at most 1.1e-12 in 3,000
  cases).
* **Fully stretched chains** (distance = sum of the links): every medial
  height is ``h = sqrt(f1 f2 f3 f4) / (2 m)`` with one factor a rounding
  residual of a few ulp of the chain, so each implementation's ``h`` is an
  arbitrary value below ``sqrt(16 eps) * L ~ 6e-8 L``; a marker carries the
  offsets of every node above it in the node tree, so positions agree to
  ``n_nodes * 6e-8 * scale`` and no better (measured: up to 1.1e-8 of the scale).
* **Folded chains** (distal on proximal, one link as long as all the others):
  the top node folds (the medial goes along the normal, exactly), and the
  sides below it are fully stretched: the same bound (measured: up to 1.7e-7 of
  the scale, on a 10-link chain; bound 5.4e-7).
* **Zero normals**: the documented fallback plane is a continuous function of
  the axis, so the well-conditioned tolerance holds. **Normals parallel to a
  node's axis** are treated as no normal: the posture is the zero-normal
  posture, bit for bit, on each implementation.
* **Out of reach**: clamp flags, the clamped distal's distance and direction
  (to ``1e-12`` relative) and the exact properties; the clamped chain is at full
  stretch or at its minimum reach (degenerate), so positions are not compared
  beyond that.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from helpers.strategies import (
    ChainCase,
    chain_cases,
    chain_params,
    chain_shapes,
    finite,
    link_lengths,
    search,
    unit_vectors,
)
from motionreg import kernels
from motionreg.errors import UnreachableTargetError
from motionreg.stretchpivot import (
    FOLD_RTOL,
    NORMAL_MIN,
    REACH_RTOL,
    Chain,
    DecodeResult,
    reach_range,
)

K = kernels.load()
pytestmark = pytest.mark.skipif(K is None, reason=f"numba cannot be used ({kernels.error()})")

EPS = float(np.finfo(float).eps)
#: Well-conditioned chains: positions vs the reference (module docstring).
WELL_RTOL = 1e-11
#: One degenerate triangle (fully stretched node): sqrt(16 eps) of the chain; a marker
#: carries the errors of all the nodes above it (at most all nodes of the chain).
DEGENERATE_RTOL = 6e-8

BODY = ["LBALL", "LANK", "LKNEE", "LHIP", "L5S1", "C7T1", "SS", "RSHO", "RELB", "RWRI", "RGRIP"]
BODY_PIVOTS = ["C7T1", "LHIP", "RSHO", "RELB", "LKNEE"]
BODY_LENGTHS = np.array([0.15, 0.42, 0.45, 0.12, 0.50, 0.20, 0.18, 0.30, 0.27, 0.08])
SEARCH = search(200)


# ----------------------------------------------------------------------------- helpers
def kernel(chain: Chain, Q: np.ndarray, P: np.ndarray, D: np.ndarray,
           lengths: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``kernels.chain.decode_chain`` on frames (N, ...) with one length row per frame."""
    assert K is not None
    n = Q.shape[0]
    X, bad = K.chain.decode_chain(
        np.ascontiguousarray(Q, dtype=np.float64), np.ascontiguousarray(P, dtype=np.float64),
        np.ascontiguousarray(D, dtype=np.float64),
        np.ascontiguousarray(np.broadcast_to(lengths, (n, chain.n_links)), dtype=np.float64),
        np.arange(n, dtype=np.int64), chain.node_table, chain.n_markers, REACH_RTOL, FOLD_RTOL)
    return X, bad


def reference(chain: Chain, Q: np.ndarray, P: np.ndarray, D: np.ndarray,
              lengths: np.ndarray) -> DecodeResult:
    return chain.decode_full(Q, P, D, lengths, on_unreachable="clamp", backend="numpy")


def link_lengths_of(X: np.ndarray) -> np.ndarray:
    return np.asarray(np.linalg.norm(np.diff(X, axis=-2), axis=-1))


def assert_exact(X: np.ndarray, bad: np.ndarray, ref: DecodeResult, P: np.ndarray,
                 D: np.ndarray, lengths: np.ndarray) -> None:
    """The exact properties (module docstring) of kernel output ``X`` (N, n_markers, 3)."""
    assert np.all(np.isfinite(X))
    np.testing.assert_array_equal(bad, ref.clamped)
    np.testing.assert_array_equal(X[:, 0], P)
    np.testing.assert_array_equal(X[~bad, -1], D[~bad])
    err = np.abs(link_lengths_of(X) - lengths)
    tol = 1e-9 * lengths + 1e-11 * lengths.sum()
    assert np.all(err <= tol), f"link length error {(err / lengths).max():.3g} of the link"


def normal_slices(chain: Chain) -> list[slice]:
    return [slice(nd.offset + nd.n_stretch, nd.offset + nd.n_stretch + 3) for nd in chain._nodes]


@st.composite
def special_cases(draw: st.DrawFn, kind: str) -> ChainCase:
    """Chains in a degenerate configuration: "stretched" (distance = sum of the links),
    "folded" (distal on proximal; one link as long as all the others, so that the
    minimum reach is 0), "zero" (every normal zero); the other parameters
    well-conditioned (stretches in [0.02, 0.98])."""
    chain = draw(chain_shapes())
    lengths = draw(link_lengths(chain.n_links))
    Q = draw(chain_params(chain, corners=False, margin=0.02))
    P = np.array([draw(finite(-1.0, 1.0)) for _ in range(3)]) * float(lengths.sum())
    u = draw(unit_vectors())
    if kind == "folded":
        j = draw(st.integers(0, chain.n_links - 1))
        lengths[j] = np.delete(lengths, j).sum()  # (not sum - L[j]: that cancels)
        return ChainCase(chain, lengths, Q, P, P.copy(), 0.0)
    lo, hi = reach_range(lengths)
    f = 1.0 if kind == "stretched" else draw(finite(0.02, 0.98))
    if kind == "zero":
        for sl in normal_slices(chain):
            Q[sl] = 0.0
    return ChainCase(chain, lengths, Q, P, P + float(lo + f * (hi - lo)) * u, f)


def one(case: ChainCase) -> tuple[np.ndarray, ...]:
    return case.params[None], case.proximal[None], case.distal[None]


# ----------------------------------------------------------------------------- properties
@given(chain_cases(outside=True))
@SEARCH
def test_kernel_is_exact_on_any_chain(case: ChainCase) -> None:
    """Random chains with stretches at 0 and 1, zero normals and targets at, inside and
    beyond the ends of the reach: the exact properties and the reference's clamp flags."""
    Q, P, D = one(case)
    X, bad = kernel(case.chain, Q, P, D, case.lengths)
    ref = reference(case.chain, Q, P, D, case.lengths)
    assert_exact(X, bad, ref, P, D, case.lengths)


@pytest.mark.parametrize("backend", ["numpy", "numba"])
def test_medial_distances_stay_exact_near_a_fold(backend: str) -> None:
    """Found by the search (issue 15): the distal 1e-7 m from the proximal of a 200 m
    chain whose minimum reach is 1e-7 m. The first medial's ``a`` (along the axis) is
    ``(l_p^2 - l_d^2 + m^2) / 2m`` with ``m = 1e-7``: its rounding error (~1e-6 m) is
    not matched by the height ``h``, so ``|PM|`` is not ``l_p`` unless the placement
    rescales by ``l_p / hypot(a, h)`` (as the reference's ``_place`` does). An error in
    a link's length then moves the next, fully stretched node's medial by 1.5 cm."""
    chain = Chain(["M0", "M1", "M2", "M3"])
    lengths = np.array([49.99999995, 100.0, 49.99999995])
    Q = np.array([0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0])
    P, D = np.zeros(3), np.array([0.0, 0.0, 1.00000022e-07])
    res = chain.decode_full(Q, P, D, lengths, backend=backend)  # type: ignore[arg-type]
    assert res.n_clamped == 0
    X = res.positions
    np.testing.assert_array_equal(X[[0, -1]], [P, D])
    err = np.abs(link_lengths_of(X) - lengths)
    assert np.all(err <= 1e-9 * lengths + 1e-11 * lengths.sum()), err
    ref = reference(chain, Q[None], P[None], D[None], lengths).positions[0]
    tol = DEGENERATE_RTOL * 200.0 * len(chain._nodes)
    np.testing.assert_allclose(X, ref, rtol=0, atol=tol)


@given(chain_cases(corners=False, margin=0.02))
@SEARCH
def test_kernel_equals_reference_when_well_conditioned(case: ChainCase) -> None:
    Q, P, D = one(case)
    X, bad = kernel(case.chain, Q, P, D, case.lengths)
    ref = reference(case.chain, Q, P, D, case.lengths)
    assert_exact(X, bad, ref, P, D, case.lengths)
    assert not bad.any()
    np.testing.assert_allclose(X, ref.positions, rtol=0, atol=WELL_RTOL * case.scale)


@given(special_cases("stretched"))
@SEARCH
def test_fully_stretched_chain(case: ChainCase) -> None:
    Q, P, D = one(case)
    X, bad = kernel(case.chain, Q, P, D, case.lengths)
    ref = reference(case.chain, Q, P, D, case.lengths)
    assert_exact(X, bad, ref, P, D, case.lengths)
    assert not bad.any()  # exactly at the maximum reach is reachable
    tol = DEGENERATE_RTOL * case.scale * max(1, len(case.chain._nodes))
    np.testing.assert_allclose(X, ref.positions, rtol=0, atol=tol)
    # every marker on the segment from P to D, in order (to the same tolerance)
    e = (D[0] - P[0]) / np.linalg.norm(D[0] - P[0])
    along = (X[0] - P[0]) @ e
    off = X[0] - P[0] - along[:, None] * e
    assert np.abs(off).max() <= tol
    np.testing.assert_allclose(along, np.concatenate([[0.0], np.cumsum(case.lengths)]),
                               rtol=0, atol=tol)


@given(special_cases("folded"))
@SEARCH
def test_folded_chain(case: ChainCase) -> None:
    """Distal on proximal: the top node's medial lies at its distance from P along the
    normal (the documented reading of the normal of a folded node), on both."""
    chain = case.chain
    Q, P, D = one(case)
    X, bad = kernel(chain, Q, P, D, case.lengths)
    ref = reference(chain, Q, P, D, case.lengths)
    assert_exact(X, bad, ref, P, D, case.lengths)
    assert not bad.any()
    tol = DEGENERATE_RTOL * case.scale * max(1, len(chain._nodes))
    np.testing.assert_allclose(X, ref.positions, rtol=0, atol=tol)
    top = chain._nodes[0]
    n = case.params[normal_slices(chain)[0]]
    if not np.linalg.norm(n) > NORMAL_MIN:
        return  # no normal: the fallback plane (test_zero_and_axis_parallel_normals)
    for Y in (X[0], ref.positions[0]):
        v = Y[top.medial] - Y[top.proximal]
        nv = float(np.linalg.norm(v))
        # rounding of the coordinates (eps of the scale) relative to the medial's distance
        np.testing.assert_allclose(v / nv, n / np.linalg.norm(n), rtol=0,
                                   atol=1e-12 + 4.0 * EPS * case.scale / nv)


@given(special_cases("zero"))
@SEARCH
def test_zero_and_axis_parallel_normals(case: ChainCase) -> None:
    chain = case.chain
    Q, P, D = one(case)
    X, bad = kernel(chain, Q, P, D, case.lengths)
    ref = reference(chain, Q, P, D, case.lengths)
    assert_exact(X, bad, ref, P, D, case.lengths)
    np.testing.assert_allclose(X, ref.positions, rtol=0, atol=WELL_RTOL * case.scale)
    # a normal along its node's own axis (any length, either sign) is no normal at all:
    # every axis of the zero-normal posture kept, the posture is the same, bit for bit
    for Y, decode in ((X, lambda q: kernel(chain, q, P, D, case.lengths)[0]),
                      (ref.positions, lambda q: reference(chain, q, P, D, case.lengths).positions)):
        Qp = Q.copy()
        for k, (nd, sl) in enumerate(zip(chain._nodes, normal_slices(chain), strict=True)):
            Qp[0, sl] = (-3.0, 1e-3, 1.0, 1e3)[k % 4] * (Y[0, nd.distal] - Y[0, nd.proximal])
        np.testing.assert_array_equal(decode(Qp), Y)


@given(chain_cases(outside=True), st.sampled_from([1e-9, 1e-3, 0.5, 2.0]),
       st.sampled_from(["far", "near"]))
@SEARCH
def test_out_of_reach_is_clamped_onto_the_range(case: ChainCase, by: float,
                                                side: str) -> None:
    """A distal beyond the maximum reach (or nearer than the minimum) is flagged and moved
    along the proximal-distal line onto the range."""
    lo, hi = reach_range(case.lengths)
    if side == "near" and lo <= 0:
        side = "far"
    dist = hi * (1.0 + by) if side == "far" else lo * (1.0 - min(by, 1.0))
    u = case.distal - case.proximal
    nu = np.linalg.norm(u)
    u = u / nu if nu > 0 else np.array([0.0, 0.0, 1.0])
    D = (case.proximal + dist * u)[None]
    Q, P = case.params[None], case.proximal[None]
    X, bad = kernel(case.chain, Q, P, D, case.lengths)
    ref = reference(case.chain, Q, P, D, case.lengths)
    expect_bad = bool(np.linalg.norm(D[0] - P[0]) > hi + REACH_RTOL * hi
                      or np.linalg.norm(D[0] - P[0]) < lo - REACH_RTOL * hi)
    assert bool(bad[0]) == expect_bad
    assert_exact(X, bad, ref, P, D, case.lengths)
    if expect_bad:
        moved = X[0, -1] - P[0]
        reached = float(np.linalg.norm(moved))
        assert reached == pytest.approx(min(max(dist, lo), hi), rel=1e-12, abs=1e-12 * hi)
        if dist > 0:  # (a distal on the proximal has no direction: the kernel's is +z)
            # rounding of the coordinates (eps of the scale) relative to the distance
            np.testing.assert_allclose(moved / reached, u, rtol=0,
                                       atol=1e-12 + 4.0 * EPS * case.scale / reached)
        np.testing.assert_allclose(X[0, -1], ref.positions[0, -1], rtol=0,
                                   atol=1e-12 * case.scale)


@st.composite
def body_rows(draw: st.DrawFn) -> tuple[ChainCase, list[np.ndarray], list[np.ndarray], int]:
    """A well-conditioned chain, several frames (different params and distals), and the
    number of extra body markers around it."""
    case = draw(chain_cases(corners=False, margin=0.02))
    n_t = draw(st.integers(1, 9))
    Qs, Ds = [case.params], [case.distal]
    lo, hi = reach_range(case.lengths)
    for _ in range(n_t - 1):
        Qs.append(draw(chain_params(case.chain, corners=False, margin=0.02)))
        f = draw(finite(0.02, 0.98))
        Ds.append(case.proximal + float(lo + f * (hi - lo)) * draw(unit_vectors()))
    return case, Qs, Ds, draw(st.integers(0, 4))


@given(body_rows(), st.randoms(use_true_random=False))
@SEARCH
def test_chain_row_with_body_marker_and_slot_maps(
        drawn: tuple[ChainCase, list[np.ndarray], list[np.ndarray], int], rnd: Any) -> None:
    """``chain_row`` as the whole-body program calls it: the chain's markers scattered among
    other body markers (``cm``), its parameters among other curve slots (``cp``), a slot
    of zeros. It writes only the chain's interior markers, and equals the reference."""
    assert K is not None
    case, Qs, Ds, extra = drawn
    chain = case.chain
    Q, D = np.array(Qs), np.array(Ds)
    n_t = Q.shape[0]
    P = np.broadcast_to(case.proximal, D.shape).copy()
    n_body = chain.n_markers + extra
    cm = np.array(rnd.sample(range(n_body), chain.n_markers), dtype=np.int64)
    n_slots = chain.n_params + 3
    cp = np.array(rnd.sample(range(n_slots - 1), chain.n_params), dtype=np.int64)
    zero = n_slots - 1
    xs = np.full((n_body, 3, n_t), 7.25)  # sentinel in every marker not written
    xs[cm[0]] = P.T
    xs[cm[-1]] = D.T
    cur = np.full((n_slots, n_t), -99.0)
    cur[cp] = Q.T
    cur[zero] = 0.0
    nn = max(1, chain.node_table.shape[0])
    slow = np.empty(n_t, dtype=np.bool_)
    clamped = np.empty(n_t, dtype=np.bool_)
    n_bad = K.chain.chain_row(xs, cur, chain.node_table, cm, cp, case.lengths, zero, REACH_RTOL,
                              FOLD_RTOL, np.empty((nn, K.chain.N_GEO)), np.empty((3, n_t)),
                              slow, clamped)
    ref = reference(chain, Q, P, D, case.lengths)
    assert n_bad == int(clamped.sum()) == ref.n_clamped == 0
    others = np.setdiff1d(np.arange(n_body), cm)
    assert np.all(xs[others] == 7.25)
    X = xs[cm].transpose(2, 0, 1)
    assert_exact(X, clamped, ref, P, D, case.lengths)
    np.testing.assert_allclose(X, ref.positions, rtol=0, atol=WELL_RTOL * case.scale)


# ----------------------------------------------------------------------------- via Chain
def soft_params(chain: Chain, rng: np.random.Generator, n: int) -> np.ndarray:
    """Parameters of well-conditioned postures: stretches in [0.05, 0.95], random normals."""
    Q = rng.normal(size=(n, chain.n_params))
    Q[:, chain.stretch_mask] = rng.uniform(0.05, 0.95, size=(n, int(chain.stretch_mask.sum())))
    return Q


def soft_targets(lengths: np.ndarray, rng: np.random.Generator, n: int,
                 lead: tuple[int, ...] = ()) -> tuple[np.ndarray, np.ndarray]:
    lo, hi = reach_range(lengths)
    f = rng.uniform(0.05, 0.95, size=(*lead, n))
    u = rng.normal(size=(*lead, n, 3))
    u /= np.linalg.norm(u, axis=-1, keepdims=True)
    P = rng.normal(size=(*lead, n, 3))
    return P, P + (lo + f * (hi - lo))[..., None] * u


def both(chain: Chain, *args: Any, **kw: Any) -> tuple[DecodeResult, DecodeResult]:
    return (chain.decode_full(*args, backend="numpy", **kw),
            chain.decode_full(*args, backend="numba", **kw))


def assert_close(ref: DecodeResult, got: DecodeResult, scale: float) -> None:
    assert got.positions.shape == ref.positions.shape
    np.testing.assert_array_equal(got.clamped, ref.clamped)
    assert got.n_clamped == ref.n_clamped
    np.testing.assert_allclose(got.positions, ref.positions, rtol=0, atol=WELL_RTOL * scale)


@pytest.mark.parametrize(
    ("q_shape", "p_shape", "l_shape"),
    [
        ((4, 50), (4, 50), (4, 1)),  # the model's layout: lengths per row
        ((4, 50), (4, 50), ()),  # one set of lengths
        ((4, 50), (4, 50), (4, 50)),  # lengths per frame
        ((2, 70), (2, 70), (2, 1)),  # more frames than decode_chain's block (64)
        ((), (3, 7), (3, 1)),  # one parameter vector for all frames
        ((7,), (3, 7), (3, 1)),
        ((2, 1, 5), (1, 3, 5), (2, 3, 1)),
        ((), (), ()),  # a single frame
        ((0, 5), (0, 5), (0, 1)),  # no frames
    ],
)
def test_broadcasting_matches_numpy(q_shape: tuple[int, ...], p_shape: tuple[int, ...],
                                    l_shape: tuple[int, ...]) -> None:
    chain = Chain(BODY, BODY_PIVOTS)
    rng = np.random.default_rng(11)
    nq, nl = (int(np.prod(s)) for s in (q_shape, l_shape))
    Q = soft_params(chain, rng, nq).reshape(*q_shape, chain.n_params)
    lengths = (BODY_LENGTHS * rng.uniform(0.8, 1.2, size=(nl, 1))).reshape(*l_shape,
                                                                            chain.n_links)
    lead = np.broadcast_shapes(q_shape, p_shape, l_shape)
    P = rng.normal(size=(*p_shape, 3))
    D = P + 0.5 * lengths.sum(-1, keepdims=True) * np.array([0.0, 0.6, 0.8])
    ref, got = both(chain, Q, P, D, lengths)
    assert got.positions.shape == (*lead, chain.n_markers, 3)
    assert got.clamped.shape == lead
    assert_close(ref, got, 3.0)


def test_noncontiguous_and_readonly_inputs() -> None:
    chain = Chain(BODY, BODY_PIVOTS)
    rng = np.random.default_rng(13)
    Qt = np.asfortranarray(soft_params(chain, rng, 30))
    P, D = soft_targets(BODY_LENGTHS, rng, 30)
    Pv = np.broadcast_to(P, P.shape)  # read-only view
    Dv = np.stack([D, D])[1]
    ref, got = both(chain, Qt, Pv, Dv, BODY_LENGTHS[::-1][::-1])
    assert_close(ref, got, 3.0)


def test_nonfinite_inputs_match() -> None:
    """NaN or infinite parameters and a NaN distal: the same frames flagged and NaN."""
    chain = Chain(BODY, BODY_PIVOTS)
    rng = np.random.default_rng(7)
    Q = soft_params(chain, rng, 40)
    Q[3, 4] = np.nan
    Q[4, 0] = np.nan
    Q[5, 2:5] = np.inf
    P, D = soft_targets(BODY_LENGTHS, rng, 40)
    D[6] = np.nan
    with np.errstate(invalid="ignore"):  # the numpy path warns on NaN arithmetic
        ref, got = both(chain, Q, P, D, BODY_LENGTHS, on_unreachable="clamp")
    np.testing.assert_array_equal(got.clamped, ref.clamped)
    assert got.clamped[6] and got.n_clamped == 1
    np.testing.assert_array_equal(np.isnan(got.positions), np.isnan(ref.positions))
    ok = np.isfinite(ref.positions)
    assert ok[:3].all() and ok[7:].all()
    np.testing.assert_allclose(got.positions[ok], ref.positions[ok], rtol=0,
                               atol=WELL_RTOL * 3.0)


def test_unreachable_raise_has_the_same_message() -> None:
    chain = Chain(BODY, BODY_PIVOTS)
    rng = np.random.default_rng(17)
    Q = soft_params(chain, rng, 24).reshape(2, 12, -1)
    P = np.zeros((2, 12, 3))
    D = np.zeros((2, 12, 3))
    D[..., 2] = 1.0
    D[1, 5, 2] = 3.0
    D[1, 7, 2] = 4.0
    msgs = []
    for be in ("numpy", "numba"):
        with pytest.raises(UnreachableTargetError) as ei:
            chain.decode_full(Q, P, D, BODY_LENGTHS[None, None], backend=be)  # type: ignore[arg-type]
        msgs.append(str(ei.value))
    assert msgs[0] == msgs[1]
    assert "(1, 5)" in msgs[1] and "2 frame(s)" in msgs[1]


@pytest.mark.parametrize("n_links", [2, 3, 40])
def test_any_number_of_links(n_links: int) -> None:
    """No limit on the length of a compiled chain (the old kernel had one)."""
    chain = Chain([f"M{i}" for i in range(n_links + 1)],
                  [f"M{i}" for i in range(1, n_links, 3)])
    lengths = np.full(n_links, 0.01) * (1.0 + 0.1 * np.sin(np.arange(n_links)))
    rng = np.random.default_rng(19)
    Q = soft_params(chain, rng, 5)
    P, D = soft_targets(lengths, rng, 5)
    ref, got = both(chain, Q, P, D, lengths)
    assert_close(ref, got, 2.0)
    err = np.abs(link_lengths_of(got.positions) - lengths)
    assert err.max() <= 1e-9 * lengths.min()
    np.testing.assert_array_equal(got.positions[:, -1], D)

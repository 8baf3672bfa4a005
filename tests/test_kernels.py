"""Compiled (numba) decode backend: equality with numpy, exact constraints, dispatch."""

from __future__ import annotations

import subprocess
import sys
from collections.abc import Iterator
from types import ModuleType

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from helpers.strategies import ChainCase, chain_cases, search
from motionreg import stretchpivot
from motionreg.errors import ShapeError, SpecError, UnreachableTargetError
from motionreg.stretchpivot import Chain, DecodeResult, reach_range
from motionreg.trajectory import decode as decode_path

HAVE_NUMBA = stretchpivot.numba_available()
needs_numba = pytest.mark.skipif(
    not HAVE_NUMBA,
    reason=f"numba cannot be imported ({stretchpivot._kernels_error}); "
    "the compiled backend is not used, decode falls back to numpy",
)

BODY = ["LBALL", "LANK", "LKNEE", "LHIP", "L5S1", "C7T1", "SS", "RSHO", "RELB", "RWRI", "RGRIP"]
BODY_PIVOTS = ["C7T1", "LHIP", "RSHO", "RELB", "LKNEE"]
BODY_LENGTHS = np.array([0.15, 0.42, 0.45, 0.12, 0.50, 0.20, 0.18, 0.30, 0.27, 0.08])
SETTINGS = settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
RTOL = 1e-12
Case = tuple[Chain, np.ndarray, np.random.Generator]


# ----------------------------------------------------------------------------- helpers


@st.composite
def chains(draw: st.DrawFn) -> Case:
    n_links = draw(st.integers(2, 12))
    markers = [f"M{i}" for i in range(n_links + 1)]
    interior = markers[1:-1]
    pivots = draw(st.permutations(interior))
    k = draw(st.integers(0, len(interior)))
    # the lengths drawn by hypothesis (two orders of magnitude), so that a failure shrinks
    # them; the generator only fills the batch of postures each example decodes
    exps = draw(st.lists(st.floats(-2.0, 0.0), min_size=n_links, max_size=n_links))
    lengths = 10.0 ** np.array(exps)
    if draw(st.booleans()):
        # one dominant link: the minimum reach is positive (true lower bounds matter)
        lengths[draw(st.integers(0, n_links - 1))] = lengths.sum()
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    return Chain(markers, pivots[:k]), lengths, rng


def hard_params(chain: Chain, rng: np.random.Generator, n: int) -> np.ndarray:
    """Random parameters: q in [0, 1] with corners 0/1 and beyond, normals random or zero."""
    Q = rng.normal(size=(n, chain.n_params))
    nq = int(chain.stretch_mask.sum())
    q = rng.uniform(size=(n, nq))
    pick = rng.uniform(size=q.shape)
    q = np.where(pick < 0.3, rng.integers(0, 2, size=q.shape).astype(float), q)
    q = np.where(pick > 0.95, rng.uniform(-0.5, 1.5, size=q.shape), q)  # clipped to [0, 1]
    Q[:, chain.stretch_mask] = q
    # zero normals in some frames
    normal_cols = np.flatnonzero(~chain.stretch_mask).reshape(-1, 3)
    for cols in normal_cols:
        zero = rng.uniform(size=n) < 0.1
        Q[np.ix_(zero, cols)] = 0.0
    return Q


def hard_targets(
    lengths: np.ndarray, rng: np.random.Generator, n: int
) -> tuple[np.ndarray, np.ndarray]:
    """Targets inside the reach, at both ends of it (folded when lo = 0), and outside."""
    lo, hi = reach_range(lengths)
    f = rng.uniform(0.0, 1.0, size=n)
    f[: n // 8] = 0.0
    f[n // 8 : n // 4] = 1.0
    f[n // 4 : n // 4 + n // 16] = rng.uniform(1.001, 1.5, size=n // 16)  # too far
    dist = lo + f * (hi - lo)
    k = n // 4 + n // 16
    dist[k : k + n // 16] = lo * rng.uniform(0.0, 0.999, size=n // 16)  # too close (if lo > 0)
    u = rng.normal(size=(n, 3))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    u[: n // 32] = np.eye(3)[rng.integers(0, 3, size=n // 32)]  # world-axis aligned
    P = rng.normal(size=(n, 3))
    return P, P + dist[:, None] * u


def axis_parallel_params(chain: Chain, Q: np.ndarray, X: np.ndarray) -> np.ndarray:
    """Replace every node's normal by its own proximal-distal axis (decoded posture ``X``)."""
    Q = Q.copy()
    for nd in chain._nodes:
        o = nd.offset + nd.n_stretch
        Q[..., o : o + 3] = 2.5 * (X[..., nd.distal, :] - X[..., nd.proximal, :])
    return Q


def both(chain: Chain, *args: np.ndarray, **kw: object) -> tuple[DecodeResult, DecodeResult]:
    ref = chain.decode_full(*args, backend="numpy", **kw)  # type: ignore[arg-type]
    got = chain.decode_full(*args, backend="numba", **kw)  # type: ignore[arg-type]
    return ref, got


def assert_same(ref: DecodeResult, got: DecodeResult, scale: float) -> None:
    assert got.positions.shape == ref.positions.shape
    np.testing.assert_array_equal(got.clamped, ref.clamped)
    assert got.n_clamped == ref.n_clamped
    np.testing.assert_allclose(got.positions, ref.positions, rtol=RTOL, atol=RTOL * scale)


def assert_exact(X: np.ndarray, P: np.ndarray, D: np.ndarray, lengths: np.ndarray) -> None:
    assert np.all(np.isfinite(X))
    np.testing.assert_array_equal(X[..., 0, :], P)
    rel_end = np.linalg.norm(X[..., -1, :] - D, axis=-1) / lengths.sum()
    assert rel_end.max() <= 1e-9, f"distal error {rel_end.max():.3g}"
    rel = np.abs(np.linalg.norm(np.diff(X, axis=-2), axis=-1) - lengths) / lengths
    assert rel.max() <= 1e-9, f"link length error {rel.max():.3g}"


@pytest.fixture
def restore_backend() -> Iterator[None]:
    saved = (stretchpivot.DECODE_BACKEND, stretchpivot._kernels_module, stretchpivot._kernels_error)
    yield
    stretchpivot.DECODE_BACKEND = saved[0]
    stretchpivot._kernels_module, stretchpivot._kernels_error = saved[1], saved[2]


# ----------------------------------------------------------------------------- equality


@needs_numba
@SETTINGS
@given(chains())
def test_numba_equals_numpy_on_random_chains(
    c: tuple[Chain, np.ndarray, np.random.Generator],
) -> None:
    chain, lengths, rng = c
    n = 96
    Q = hard_params(chain, rng, n)
    P, D = hard_targets(lengths, rng, n)
    scale = lengths.sum() + np.abs(P).max()
    ref, got = both(chain, Q, P, D, lengths, on_unreachable="clamp")
    assert_same(ref, got, scale)
    # the flagged frames are exactly those out of the reachable range
    lo, hi = reach_range(lengths)
    dist = np.linalg.norm(D - P, axis=-1)
    outside = (dist > hi * (1 + 2e-12)) | (dist < lo - 2e-12 * hi)
    assert np.all(got.clamped[outside])
    # normals parallel to every node's axis: the documented fallback, on both paths
    Qp = axis_parallel_params(chain, Q, ref.positions)
    ref_p, got_p = both(chain, Qp, P, D, lengths, on_unreachable="clamp")
    assert_same(ref_p, got_p, scale)


@needs_numba
@SETTINGS
@given(chains())
def test_numba_decode_is_exact(c: Case) -> None:
    chain, lengths, rng = c
    n = 64
    Q = hard_params(chain, rng, n)
    lo, hi = reach_range(lengths)
    f = rng.uniform(0.0, 1.0, size=n)
    f[:8], f[8:16] = 0.0, 1.0  # minimum reach (folded when lo = 0) and fully stretched
    u = rng.normal(size=(n, 3))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    P = rng.normal(size=(n, 3))
    D = P + (lo + f * (hi - lo))[:, None] * u
    res = chain.decode_full(Q, P, D, lengths, backend="numba")
    assert res.n_clamped == 0
    assert_exact(res.positions, P, D, lengths)
    np.testing.assert_array_equal(res.positions[:, -1], D)
    res_p = chain.decode_full(
        axis_parallel_params(chain, Q, res.positions), P, D, lengths, backend="numba"
    )
    assert_exact(res_p.positions, P, D, lengths)


@needs_numba
def test_clamped_distal_moves_onto_the_reachable_range() -> None:
    chain = Chain(BODY, BODY_PIVOTS)
    rng = np.random.default_rng(3)
    n = 200
    Q = hard_params(chain, rng, n)
    P = rng.normal(size=(n, 3))
    u = rng.normal(size=(n, 3))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    hi = BODY_LENGTHS.sum()
    dist = hi * rng.uniform(0.5, 2.0, size=n)
    D = P + dist[:, None] * u
    res = chain.decode_full(Q, P, D, BODY_LENGTHS, on_unreachable="clamp", backend="numba")
    far = dist > hi
    np.testing.assert_array_equal(res.clamped, far)
    assert res.n_clamped == int(far.sum())
    np.testing.assert_allclose(res.positions[far, -1], (P + hi * u)[far], rtol=0, atol=1e-12)
    assert_exact(res.positions, P, res.positions[:, -1], BODY_LENGTHS)


@needs_numba
def test_folded_chain_and_coincident_ends() -> None:
    # equal halves: P == D is reachable and every sub-chain may fold
    chain = Chain(["A", "B", "C", "D", "E"], ["C"])
    lengths = np.array([0.3, 0.2, 0.25, 0.25])
    rng = np.random.default_rng(5)
    n = 50
    Q = hard_params(chain, rng, n)
    P = rng.normal(size=(n, 3))
    ref, got = both(chain, Q, P, P.copy(), lengths)
    assert_same(ref, got, 2.0)
    assert_exact(got.positions, P, P, lengths)


@needs_numba
def test_nonfinite_inputs_match() -> None:
    chain = Chain(BODY, BODY_PIVOTS)
    rng = np.random.default_rng(7)
    n = 40
    Q = hard_params(chain, rng, n)
    Q[3, 4] = np.nan
    Q[4, 0] = np.nan
    Q[5, 2:5] = np.inf
    P, D = hard_targets(BODY_LENGTHS, rng, n)
    D[6] = np.nan
    with np.errstate(invalid="ignore"):  # the numpy path warns on NaN arithmetic
        ref, got = both(chain, Q, P, D, BODY_LENGTHS, on_unreachable="clamp")
    np.testing.assert_array_equal(got.clamped, ref.clamped)
    assert got.clamped[6]
    np.testing.assert_array_equal(np.isnan(got.positions), np.isnan(ref.positions))
    ok = np.isfinite(ref.positions)
    np.testing.assert_allclose(got.positions[ok], ref.positions[ok], rtol=RTOL, atol=1e-12)


# ----------------------------------------------------------------------------- broadcasting


@needs_numba
@pytest.mark.parametrize(
    ("q_shape", "p_shape", "l_shape"),
    [
        ((4, 50), (4, 50), (4, 1)),  # the model's layout: lengths per row
        ((4, 50), (4, 50), ()),  # one set of lengths
        ((4, 50), (4, 50), (4, 50)),  # lengths per frame
        ((), (3, 7), (3, 1)),  # one parameter vector for all frames
        ((7,), (3, 7), (3, 1)),
        ((2, 1, 5), (1, 3, 5), (2, 3, 1)),
        ((), (), ()),  # a single frame
        ((0, 5), (0, 5), (0, 1)),  # no frames
    ],
)
def test_broadcasting_matches_numpy(
    q_shape: tuple[int, ...], p_shape: tuple[int, ...], l_shape: tuple[int, ...]
) -> None:
    chain = Chain(BODY, BODY_PIVOTS)
    rng = np.random.default_rng(11)
    nq, nl = (int(np.prod(s)) for s in (q_shape, l_shape))
    Q = hard_params(chain, rng, nq).reshape(*q_shape, chain.n_params)
    scale = rng.uniform(0.8, 1.2, size=(nl, 1))
    lengths = (BODY_LENGTHS * scale).reshape(*l_shape, chain.n_links)
    lead = np.broadcast_shapes(q_shape, p_shape, l_shape)
    P = rng.normal(size=(*p_shape, 3))
    D = P + 0.5 * lengths.sum(-1, keepdims=True) * np.array([0.0, 0.6, 0.8])
    ref, got = both(chain, Q, P, D, lengths)
    assert got.positions.shape == (*lead, chain.n_markers, 3)
    assert got.clamped.shape == lead
    assert_same(ref, got, 3.0)


@needs_numba
def test_noncontiguous_and_readonly_inputs() -> None:
    chain = Chain(BODY, BODY_PIVOTS)
    rng = np.random.default_rng(13)
    n = 30
    Qt = np.asfortranarray(hard_params(chain, rng, n))
    P, D = hard_targets(BODY_LENGTHS, rng, n)
    P = P[:, [2, 0, 1]][:, [1, 2, 0]]  # a copy with the same values
    Pv = np.broadcast_to(P, P.shape)  # read-only view
    Dv = np.stack([D, D])[1]
    ref, got = both(chain, Qt, Pv, Dv, BODY_LENGTHS[::-1][::-1], on_unreachable="clamp")
    assert_same(ref, got, 3.0)


# ----------------------------------------------------------------------------- errors, dispatch


@needs_numba
def test_unreachable_raise_has_the_same_message() -> None:
    chain = Chain(BODY, BODY_PIVOTS)
    rng = np.random.default_rng(17)
    Q = hard_params(chain, rng, 24).reshape(2, 12, -1)
    P = np.zeros((2, 12, 3))
    D = np.zeros((2, 12, 3))
    D[..., 2] = 1.0
    D[1, 5, 2] = 3.0
    D[1, 7, 2] = 4.0
    msgs = []
    for be in ("numpy", "numba"):
        with pytest.raises(UnreachableTargetError) as ei:
            chain.decode_full(Q, P, D, BODY_LENGTHS[None, None], backend=be)
        msgs.append(str(ei.value))
    assert msgs[0] == msgs[1]
    assert "(1, 5)" in msgs[1] and "2 frame(s)" in msgs[1]


def test_backend_selection(restore_backend: None, monkeypatch: pytest.MonkeyPatch) -> None:
    chain = Chain(["A", "B", "C", "D"])
    lengths = np.array([1.0, 1.0, 1.0])
    Q = np.array([0.5, 0.0, 1.0, 0.0, 0.0, 1.0, 0.0])
    P, D = np.zeros(3), np.array([2.0, 0.0, 0.0])
    with pytest.raises(SpecError, match="backend must be"):
        chain.decode(Q, P, D, lengths, backend="fortran")  # type: ignore[arg-type]
    ref = chain.decode(Q, P, D, lengths, backend="numpy")
    # numba unavailable: "auto" falls back to numpy, "numba" is refused with the reason
    monkeypatch.setattr(stretchpivot, "_kernels_module", None)
    monkeypatch.setattr(stretchpivot, "_kernels_error", "ImportError: No module named 'numba'")
    np.testing.assert_array_equal(chain.decode(Q, P, D, lengths), ref)
    with pytest.raises(SpecError, match=r"numba cannot be used.*No module named"):
        chain.decode(Q, P, D, lengths, backend="numba")
    # the module setting selects the default backend
    calls: list[int] = []

    class Spy(ModuleType):
        @staticmethod
        def decode_chain(*args: object) -> object:
            calls.append(1)
            raise RuntimeError("kernel called")

    monkeypatch.setattr(stretchpivot, "_kernels_module", Spy("spy"))
    monkeypatch.setattr(stretchpivot, "DECODE_BACKEND", "numpy")
    np.testing.assert_array_equal(chain.decode(Q, P, D, lengths), ref)
    assert not calls
    monkeypatch.setattr(stretchpivot, "DECODE_BACKEND", "auto")
    with pytest.raises(RuntimeError, match="kernel called"):
        chain.decode(Q, P, D, lengths)
    assert calls


@needs_numba
def test_very_long_chain_falls_back_to_numpy() -> None:
    n_links = stretchpivot._KERNEL_MAX_LINKS + 2
    chain = Chain([f"M{i}" for i in range(n_links + 1)])
    lengths = np.full(n_links, 0.01)
    rng = np.random.default_rng(19)
    Q = hard_params(chain, rng, 3)
    P = np.zeros((3, 3))
    D = P + np.array([0.3, 0.4, 0.5])
    X = chain.decode(Q, P, D, lengths, backend="numba")
    assert_exact(X, P, D, lengths)


def test_import_motionreg_does_not_import_numba() -> None:
    code = (
        "import sys, motionreg, motionreg.stretchpivot, motionreg.model, motionreg.trajectory;"
        "print('numba' in sys.modules)"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"


# ----------------------------------------------------------------------------- the model


@needs_numba
def test_model_predictions_equal_on_both_backends(restore_backend: None) -> None:
    from helpers.arm_data import make_arm_reaches
    from motionreg.model import MotionModel

    arms = make_arm_reaches(n_subjects=4, n_targets=3, n_reps=1, seed=2)
    model = MotionModel("upper-limb", formula="stature_m + target_x + target_y + target_z")
    model.fit(arms, progress=False)
    inputs = model.inputs_from_dataset(arms)
    stretchpivot.DECODE_BACKEND = "numpy"
    ref, _, _ = model.predict_positions(inputs, n_frames=30)
    stretchpivot.DECODE_BACKEND = "numba"
    got, _, _ = model.predict_positions(inputs, n_frames=30)
    np.testing.assert_allclose(got, ref, rtol=RTOL, atol=1e-12)


# ----------------------------------------------------------------------------- trajectories


@needs_numba
@pytest.mark.parametrize("n_t", [2, 3, 50, 130, 301])
def test_trajectory_decode_numba_equals_numpy(n_t: int) -> None:
    from motionreg import trajectory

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
        # arctan2 / cos / sin / arccos come from different libraries: ~1 ulp apart
        scale = np.abs(ref).max()
        np.testing.assert_allclose(got, ref, rtol=RTOL, atol=1e-14 * scale)
        np.testing.assert_array_equal(got[:, 0], S)
        np.testing.assert_array_equal(got[:, -1], E)


@needs_numba
def test_trajectory_decode_broadcasting_and_round_trip() -> None:
    from motionreg import trajectory

    rng = np.random.default_rng(23)
    t = np.linspace(0.0, 1.0, 201)
    S = rng.normal(size=(2, 3, 3))
    E = S + rng.normal(size=(2, 3, 3))
    bump = np.sin(np.pi * t)[:, None] * rng.normal(size=(2, 3, 1, 3)) * 0.1
    path = S[..., None, :] + t[:, None] * (E - S)[..., None, :] + bump
    C = trajectory.encode(path)
    got = trajectory.decode(C, S, E, backend="numba")
    np.testing.assert_allclose(got, trajectory.decode(C, S, E, backend="numpy"), atol=1e-14)
    np.testing.assert_allclose(got, path, atol=1e-5)  # O(dt^2) round trip
    # one set of curves for several ends
    one = trajectory.decode(C[0, 0], S, E, backend="numba")
    np.testing.assert_allclose(
        one, trajectory.decode(C[0, 0], S, E, backend="numpy"), rtol=RTOL, atol=1e-14
    )
    assert one.shape == (2, 3, 201, 3)
    with pytest.raises(ShapeError):
        trajectory.decode(C[0, 0], np.zeros(4), np.ones(4), backend="numba")


# ------------------------------------------------------------- searched single cases
SEARCH = search(300)


@needs_numba
@given(chain_cases(outside=True))
@SEARCH
def test_searched_numba_equals_numpy(case: ChainCase) -> None:
    """Every number drawn by hypothesis (lengths over six orders of magnitude,
    near-degenerate chains, targets at and beyond the ends of the reach): the compiled
    decoder gives the reference's posture and flags the same clamped frames."""
    args = (case.params, case.proximal, case.distal, case.lengths)
    ref, got = both(case.chain, *args, on_unreachable="clamp")
    assert_same(ref, got, case.scale)
    # the trajectory kernel too: a hand path between the same two points
    t = np.linspace(0.0, 1.0, 7)
    curves = np.stack([np.sin(np.pi * t), 0.05 * case.lengths.sum() * t * (1 - t),
                       np.full_like(t, case.params[-1]), np.full_like(t, case.params[-2])])
    a = decode_path(curves, case.proximal, case.distal, t=t, backend="numpy")
    b = decode_path(curves, case.proximal, case.distal, t=t, backend="numba")
    np.testing.assert_allclose(b, a, rtol=0, atol=1e-14 * case.scale)
    np.testing.assert_array_equal(b[[0, -1]], [case.proximal, case.distal])

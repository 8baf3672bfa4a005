"""Hypothesis strategies that generate the numbers of chains, postures and hand paths.

Every number a property test uses is drawn here (no seed handed to numpy), so a
failure shrinks to a small case: few links, round lengths, a target at the end of
the reach. The strategies reach for the edges on purpose:

* link lengths over six orders of magnitude (a chain drawn in millimetres or in
  kilometres), with up to four orders between the links of one chain;
* near-degenerate chains: one link as long as all the others together (the
  minimum reach is zero, or just above), equal links (folds exactly), one link a
  millionth of the others;
* targets at exactly the minimum and maximum reach, a relative 1e-12 inside them,
  and anywhere between; stretch parameters at 0 and 1 exactly; normals of zero
  length or along an axis.
"""

from __future__ import annotations

import os
from dataclasses import dataclass

import numpy as np
from hypothesis import HealthCheck, settings
from hypothesis import strategies as st

from motionreg.stretchpivot import Chain, reach_range

#: Scales every searched test's number of examples: ``MOTIONREG_SEARCH_FACTOR=10 python -m
#: pytest -k searched`` searches ten times longer (the default keeps the suite quick).
SEARCH_FACTOR = float(os.environ.get("MOTIONREG_SEARCH_FACTOR", "1"))


def search(max_examples: int) -> settings:
    """Settings of a searched property test: ``max_examples`` (x SEARCH_FACTOR), no deadline
    (the first call may compile numba)."""
    return settings(max_examples=max(1, round(max_examples * SEARCH_FACTOR)), deadline=None,
                    suppress_health_check=[HealthCheck.too_slow])


#: Exponents of the overall length scale (10 ** e metres) and of the spread inside a chain.
SCALE_EXP = (-3.0, 3.0)
SPREAD_EXP = (-4.0, 0.0)


def finite(lo: float, hi: float) -> st.SearchStrategy[float]:
    return st.floats(lo, hi, allow_nan=False, allow_infinity=False)


@st.composite
def link_lengths(draw: st.DrawFn, n_links: int) -> np.ndarray:
    """Positive link lengths, shape (n_links,), metres."""
    scale = 10.0 ** draw(finite(*SCALE_EXP))
    shape = draw(st.sampled_from(["spread", "equal", "dominant", "dominant+", "tiny"]))
    rel = np.array([10.0 ** draw(finite(*SPREAD_EXP)) for _ in range(n_links)])
    if shape == "equal":
        rel[:] = 1.0
    elif shape in ("dominant", "dominant+"):
        # one link as long as the rest together: minimum reach 0 (or 1e-9 of it, above)
        k = draw(st.integers(0, n_links - 1))
        rest = rel.sum() - rel[k]
        rel[k] = rest * (1.0 + (1e-9 if shape == "dominant+" else 0.0))
    elif shape == "tiny":
        rel[draw(st.integers(0, n_links - 1))] = 1e-6 * rel.max()
    return np.asarray(scale * rel / rel.max(), dtype=np.float64)


@st.composite
def chain_shapes(draw: st.DrawFn, max_links: int = 12) -> Chain:
    """A chain of 2..max_links links with any precedence of its pivots."""
    n_links = draw(st.integers(2, max_links))
    markers = [f"M{i}" for i in range(n_links + 1)]
    interior = markers[1:-1]
    pivots = draw(st.permutations(interior))
    k = draw(st.integers(0, len(interior)))
    return Chain(markers, pivots[:k])


@st.composite
def unit_vectors(draw: st.DrawFn) -> np.ndarray:
    """A unit 3-vector: a world axis (either sign) or any direction."""
    if draw(st.booleans()):
        v = np.zeros(3)
        v[draw(st.integers(0, 2))] = draw(st.sampled_from([-1.0, 1.0]))
        return v
    v = np.array([draw(finite(-1.0, 1.0)) for _ in range(3)])
    n = float(np.linalg.norm(v))
    if n < 1e-3:
        return np.array([0.0, 0.0, 1.0])
    return np.asarray(v / n, dtype=np.float64)


def reach_fractions(*, outside: bool = False) -> st.SearchStrategy[float]:
    """Where the target lies in the reachable range [lo, hi]: 0 = lo, 1 = hi."""
    inside = st.one_of(st.sampled_from([0.0, 1.0, 1e-12, 1.0 - 1e-12, 0.5]), finite(0.0, 1.0))
    if not outside:
        return inside
    return st.one_of(inside, finite(1.0 + 1e-9, 3.0), finite(-1.0, -1e-9))


@st.composite
def chain_params(draw: st.DrawFn, chain: Chain, *, corners: bool = True,
                 margin: float = 0.0) -> np.ndarray:
    """One parameter vector, shape (n_params,): stretches in [0, 1], normals any 3-vector."""
    q: st.SearchStrategy[float] = finite(margin, 1.0 - margin)
    if corners:
        q = st.one_of(st.sampled_from([0.0, 1.0]), q)
    Q = np.empty(chain.n_params)
    for nd in chain._nodes:
        o = nd.offset
        for j in range(nd.n_stretch):
            Q[o + j] = draw(q)
        normal = np.array([draw(finite(-10.0, 10.0)) for _ in range(3)])
        if corners and draw(st.integers(0, 9)) == 0:
            normal[:] = 0.0  # no direction given: the documented fallback
        Q[o + nd.n_stretch : o + nd.n_stretch + 3] = normal
    return Q


@dataclass(frozen=True)
class ChainCase:
    """One decoding problem: a chain, its lengths, parameters and both end points."""

    chain: Chain
    lengths: np.ndarray  # (n_links,)
    params: np.ndarray  # (n_params,)
    proximal: np.ndarray  # (3,)
    distal: np.ndarray  # (3,)
    fraction: float  # where |distal - proximal| lies in the reach: 0 = min, 1 = max

    @property
    def scale(self) -> float:
        return float(self.lengths.sum() + np.abs(self.proximal).max())


@st.composite
def chain_cases(draw: st.DrawFn, *, outside: bool = False, corners: bool = True,
                margin: float = 0.0, max_links: int = 12) -> ChainCase:
    chain = draw(chain_shapes(max_links))
    lengths = draw(link_lengths(chain.n_links))
    Q = draw(chain_params(chain, corners=corners, margin=margin))
    f = draw(reach_fractions(outside=outside))
    if margin:
        f = margin + (1.0 - 2.0 * margin) * min(max(f, 0.0), 1.0)
    lo, hi = reach_range(lengths)
    dist = max(0.0, float(lo + f * (hi - lo)))
    P = np.array([draw(finite(-1.0, 1.0)) for _ in range(3)]) * float(lengths.sum())
    D = P + dist * draw(unit_vectors())
    return ChainCase(chain, lengths, Q, P, D, f)

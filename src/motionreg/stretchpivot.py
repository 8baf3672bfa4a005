"""Stretch pivot coordinates of a closed kinematic chain (Faraway 2003).

A chain of ``l`` links whose two end markers are known has ``2 l - 3``
degrees of freedom. Stretch pivot coordinates describe it with exactly that
many independent quantities, each free in its own domain: every value of
the parameters decodes to a chain with exact link lengths that joins the
given endpoints exactly (the paper's *crucial property*).

Recursive decomposition
-----------------------
A sub-chain from a proximal marker ``P`` to a distal marker ``D`` with ``k``
links is split at a *medial* marker ``M``:

* the medial is the first marker of ``pivots`` (precedence order) that is
  interior to the sub-chain; if none is, the default medial is the middle
  marker (index ``i + k // 2``) when ``k >= 4`` and the first interior marker
  (the one next to the proximal end) when ``k == 3``;
* ``k == 2``: *pivot* node, the medial lies on a circle around the axis
  ``PD``; parameter: the plane normal ``n`` (3 numbers, 1 degree of freedom);
* medial with ``>= 2`` links on each side: *stretch pivot* node, parameters
  ``q_s``, ``q_d`` (stretch, in ``[0, 1]``) and ``n`` (3 dof);
* medial with exactly one link on one side (always the case for ``k == 3``):
  *stretch* node, the one-link side has a fixed length and only the other
  side's span varies; parameters ``q`` and ``n`` (2 dof).

Both halves are then decomposed in turn. Counting gives ``2 k - 3`` for every
node type, so a chain has ``n_dof = 2 n_links - 3`` degrees of freedom and
``n_params = n_dof + 2 * (number of nodes)`` numbers (each normal is modelled
as 3 numbers).

Ranges
------
A sub-chain with link lengths ``a_1..a_k`` spans any distance in
``[max(0, 2 max a - sum a), sum a]`` (not ``[0, sum a]`` as the paper
assumes). For a stretch pivot node the feasible ``(p_p, p_d)`` set is the
convex polygon of the two reachable ranges and the three triangle
inequalities with ``m_pd``. With ``s = p_p + p_d`` and ``d = p_d - p_p`` every
constraint is a half-plane in ``(s, d)``; the range of ``s`` is found by
Fourier-Motzkin elimination (every pair of a lower and an upper bound on
``d`` gives a bound on ``s``), the range of ``d`` by clipping the line
``s = const`` against the half-planes. The lower bound of ``d`` is the
*largest* lower bound (the paper's appendix writes ``min``: a slip).

``q_s = (s - s_min) / (s_max - s_min)`` and
``q_d = (d - d_min(s)) / (d_max(s) - d_min(s))``; a range of zero width
encodes to ``q = 0.5`` (any value decodes to the same posture).

Degenerate geometry
-------------------
* Collinear medial (zero normal at encoding): the normal falls back to
  ``e x w`` normalised, ``w`` the world axis least aligned with ``e``
  (documented, discontinuous; the decoded medial does not depend on it since
  its distance from the axis is zero).
* A decoded normal parallel to the axis or zero uses the same fallback.
* A folded sub-chain, ``|D - P| <= FOLD_RTOL * (sum of its links)``
  (``FOLD_RTOL = 1e-11``): the axis is then rounding noise and the medial may be
  anywhere on a sphere; the normal slot holds the unit direction from ``P`` to
  ``M`` (encode) and is read as such (decode), so folded postures round-trip
  exactly and link lengths stay exact to ``2 FOLD_RTOL``. Just above the
  threshold the axis direction has relative precision ``eps * l / |D - P|``,
  which bounds how well such near-folded postures round-trip.
"""

from __future__ import annotations

import warnings
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from . import codes, kernels
from .backend import Backend, resolve
from .errors import OutOfRangeWarning, ShapeError, SpecError, UnreachableTargetError

__all__ = [
    "Chain",
    "DecodeResult",
    "EncodeResult",
    "expit",
    "logit",
    "numba_available",
    "reach_range",
    "stretch_pivot_ranges",
]

FloatArray = NDArray[np.float64]
NodeKind = Literal["stretch_pivot", "stretch", "pivot"]

#: Relative tolerance on the root span before a target counts as unreachable.
REACH_RTOL = 1e-12
#: A sub-chain whose ends are closer than this (relative to its length) counts as folded.
FOLD_RTOL = 1e-11
_TINY = 1e-300
#: Normals shorter than this count as zero: their squared norm would underflow.
NORMAL_MIN = 1e-150



def numba_available() -> bool:
    """Whether the compiled (numba) decode backend can be used (imports numba).

    Examples
    --------
    >>> from motionreg.stretchpivot import numba_available
    >>> isinstance(numba_available(), bool)
    True
    """
    return kernels.load() is not None


# ----------------------------------------------------------------------------- helpers


def logit(q: ArrayLike) -> FloatArray:
    """``log(q / (1 - q))``, elementwise; ``q`` in ``(0, 1)``.

    Examples
    --------
    >>> logit([0.5, 0.9]).round(4).tolist()
    [0.0, 2.1972]
    """
    q = np.asarray(q, dtype=np.float64)
    with np.errstate(divide="ignore"):
        return np.asarray(np.log(q) - np.log1p(-q), dtype=np.float64)


def expit(x: ArrayLike) -> FloatArray:
    """The logistic function ``1 / (1 + exp(-x))``, stable for any ``x``.

    Examples
    --------
    >>> bool(np.allclose(expit(logit([0.1, 0.5, 0.9])), [0.1, 0.5, 0.9]))
    True
    """
    x = np.asarray(x, dtype=np.float64)
    z = np.exp(-np.abs(x))
    return np.asarray(np.where(x >= 0, 1.0 / (1.0 + z), z / (1.0 + z)), dtype=np.float64)


def reach_range(lengths: ArrayLike) -> tuple[FloatArray, FloatArray]:
    """Reachable end-to-end distance range of a chain.

    Parameters
    ----------
    lengths : array_like, shape (..., k)
        Link lengths (m).

    Returns
    -------
    lo, hi : ndarray, shape (...)
        ``max(0, 2 max a - sum a)`` and ``sum a`` (m).

    Examples
    --------
    >>> lo, hi = reach_range([0.3, 0.25, 0.1])  # upper arm, forearm, hand (m)
    >>> round(float(lo), 3), round(float(hi), 3)  # the tip reaches from 0 to 0.65 m
    (0.0, 0.65)
    >>> [round(float(x), 3) for x in reach_range([0.5, 0.1])]  # a long link keeps the tip away
    [0.4, 0.6]
    """
    a = np.asarray(lengths, dtype=np.float64)
    hi = a.sum(axis=-1)
    lo = np.maximum(0.0, 2.0 * a.max(axis=-1) - hi)
    return lo, hi


def _dot(a: FloatArray, b: FloatArray) -> FloatArray:
    return np.asarray(
        a[..., 0] * b[..., 0] + a[..., 1] * b[..., 1] + a[..., 2] * b[..., 2], dtype=np.float64
    )


def _norm(a: FloatArray) -> FloatArray:
    return np.asarray(np.sqrt(_dot(a, a)), dtype=np.float64)


def _perp_fallback(e: FloatArray) -> FloatArray:
    """A unit vector perpendicular to ``e``: ``e x w`` with ``w`` the world axis least aligned."""
    idx = np.argmin(np.abs(e), axis=-1)
    w = np.eye(3)[idx]
    c = np.cross(e, w)
    return np.asarray(c / np.maximum(_norm(c), _TINY)[..., None], dtype=np.float64)


def _safe_axis(v: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Unit vector along ``v`` (world +z where ``v`` is zero) and ``|v|``."""
    n = _norm(v)
    ok = n > 0
    if ok.all():
        return v / n[..., None], n
    e = np.where(ok[..., None], v / np.where(ok, n, 1.0)[..., None], np.array([0.0, 0.0, 1.0]))
    return e, n


def _to_q(x: FloatArray, lo: FloatArray, hi: FloatArray) -> FloatArray:
    """Scale ``x`` within ``[lo, hi]``; a zero-width range gives 0.5."""
    w = hi - lo
    scale = np.maximum(np.abs(hi), np.abs(lo))
    ok = w > 1e-14 * np.maximum(scale, _TINY)
    return np.asarray(np.where(ok, (x - lo) / np.where(ok, w, 1.0), 0.5), dtype=np.float64)


def _ordered(lo: FloatArray, hi: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Collapse an (numerically) inverted interval onto its midpoint."""
    bad = lo > hi
    mid = 0.5 * (lo + hi)
    return np.where(bad, mid, lo), np.where(bad, mid, hi)


# ------------------------------------------------------------- stretch pivot polygon


@dataclass(frozen=True)
class _Polygon:
    """The feasible (s, d) polygon of one stretch pivot node.

    With ``M = m_p + m_d``, ``c = (m_p - m_d) / M``, ``g = 2 m_pd / M``,
    ``lam_p = lo_p / m_p``, ``lam_d = lo_d / m_d``, the half-planes are

    * lower bounds on d: ``s - 2`` (p_p <= 1), ``2 lam_d - s`` (p_d >= lam_d),
      ``c s - g`` (m_p p_p - m_d p_d <= m_pd);
    * upper bounds on d: ``s - 2 lam_p`` (p_p >= lam_p), ``2 - s`` (p_d <= 1),
      ``c s + g`` (m_d p_d - m_p p_p <= m_pd);
    * ``-c d >= g - s`` (m_p p_p + m_d p_d >= m_pd), a lower bound on d if
      ``m_d > m_p``, an upper one if ``m_d < m_p``, a bound on s alone if equal.
    """

    c: FloatArray
    g: FloatArray
    lam_p: FloatArray
    lam_d: FloatArray


def _polygon(
    m_p: FloatArray, m_d: FloatArray, lo_p: FloatArray, lo_d: FloatArray, m_pd: FloatArray
) -> _Polygon:
    M = m_p + m_d
    return _Polygon((m_p - m_d) / M, 2.0 * m_pd / M, lo_p / m_p, lo_d / m_d)


def _s_range(poly: _Polygon) -> tuple[FloatArray, FloatArray]:
    """Range of s over the polygon, by Fourier-Motzkin elimination of d.

    Every pair (lower bound L, upper bound U) on d gives ``L(s) <= U(s)``, a bound
    on s (pairs with parallel lines give none); constraint 5 (``eps d >= g - s``,
    ``eps = -c``) paired with the upper bounds (``eps >= 0``) or the lower bounds
    (``eps < 0``) gives lower bounds on s. All denominators are positive.
    """
    c, g, lp, ld = poly.c, poly.g, poly.lam_p, poly.lam_d
    e = -c
    ep = np.maximum(e, 0.0)
    en = np.minimum(e, 0.0)
    lower = np.maximum.reduce(
        [
            np.broadcast_to(lp + ld, np.shape(g)),  # (p_d >= lam_d) vs (p_p >= lam_p)
            (2.0 * ld - g) / (1.0 + c),
            (2.0 * lp - g) / (1.0 - c),
            # constraint 5 against U1, U4, U7 (eps >= 0) or L2, L3, L6 (eps < 0)
            np.where(e >= 0, (g + 2.0 * ep * lp) / (1.0 + ep), (g + 2.0 * en) / (1.0 + en)),
            np.where(e >= 0, (g - 2.0 * ep) / (1.0 - ep), (g - 2.0 * en * ld) / (1.0 - en)),
            np.where(e >= 0, g / (1.0 + ep), g / (1.0 - en)),
            np.zeros(np.shape(g)),
        ]
    )
    upper = np.minimum.reduce(
        [np.full(np.shape(g), 2.0), (2.0 + g) / (1.0 - c), (2.0 + g) / (1.0 + c)]
    )
    return _ordered(np.asarray(lower, dtype=np.float64), np.asarray(upper, dtype=np.float64))


def _d_range(poly: _Polygon, s: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Range of d on the line ``p_p + p_d = s`` clipped against the half-planes."""
    c, g, lp, ld = poly.c, poly.g, poly.lam_p, poly.lam_d
    cs = c * s
    lo0 = np.maximum(np.maximum(s - 2.0, 2.0 * ld - s), cs - g)
    hi0 = np.minimum(np.minimum(s - 2.0 * lp, 2.0 - s), cs + g)
    lo0, hi0 = _ordered(lo0, hi0)
    eps = -c
    rhs = g - s
    nz = eps != 0
    b5 = rhs / np.where(nz, eps, 1.0)
    # the (possibly ill-conditioned) constraint 5 never pushes outside the others
    lo = np.where(eps > 0, np.minimum(np.maximum(lo0, b5), hi0), lo0)
    hi = np.where(eps < 0, np.maximum(np.minimum(hi0, b5), lo0), hi0)
    return lo, hi


def stretch_pivot_ranges(
    m_p: ArrayLike,
    m_d: ArrayLike,
    m_pd: ArrayLike,
    *,
    lo_p: ArrayLike = 0.0,
    lo_d: ArrayLike = 0.0,
    s: ArrayLike | None = None,
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    """Ranges of ``s = p_p + p_d`` and, at a given ``s``, of ``d = p_d - p_p``.

    Parameters
    ----------
    m_p, m_d : array_like, shape (...)
        Total link length of the proximal and distal halves (m).
    m_pd : array_like, shape (...)
        Proximal-distal distance (m).
    lo_p, lo_d : array_like, shape (...), default 0
        Minimum reach of each half (m); 0 reproduces the paper's assumption.
    s : array_like, shape (...), optional
        The sum at which the range of ``d`` is wanted; default ``s_min``.

    Returns
    -------
    s_min, s_max, d_min, d_max : ndarray, shape (...)

    Examples
    --------
    >>> [float(x) for x in stretch_pivot_ranges(0.6, 0.6, 0.6)]  # s_min, s_max, d_min, d_max
    [1.0, 2.0, -1.0, 1.0]
    >>> [float(x) for x in stretch_pivot_ranges(0.6, 0.6, 1.2)]  # fully stretched: one posture
    [2.0, 2.0, 0.0, 0.0]
    """
    arrs = np.broadcast_arrays(
        *(np.asarray(x, dtype=np.float64) for x in (m_p, m_d, lo_p, lo_d, m_pd))
    )
    poly = _polygon(*arrs)
    s_lo, s_hi = _s_range(poly)
    s_at = s_lo if s is None else np.broadcast_to(np.asarray(s, dtype=np.float64), s_lo.shape)
    d_lo, d_hi = _d_range(poly, s_at)
    return s_lo, s_hi, d_lo, d_hi


# ------------------------------------------------------------------------ chain model


@dataclass(frozen=True)
class _Node:
    kind: NodeKind
    proximal: int
    medial: int
    distal: int
    offset: int  # index of this node's first parameter
    depth: int

    @property
    def n_params(self) -> int:
        return {"stretch_pivot": 5, "stretch": 4, "pivot": 3}[self.kind]

    @property
    def n_stretch(self) -> int:
        return {"stretch_pivot": 2, "stretch": 1, "pivot": 0}[self.kind]

    @property
    def variable_side(self) -> Literal["proximal", "distal"]:
        """For a stretch node: the side whose span varies (the other is one link)."""
        return "distal" if self.medial - self.proximal == 1 else "proximal"


@dataclass(frozen=True)
class _Geo:
    """Length-derived quantities of one node (shapes broadcast against the frames)."""

    lo_p: FloatArray
    m_p: FloatArray
    lo_d: FloatArray
    m_d: FloatArray
    lo_all: FloatArray
    hi_all: FloatArray


@dataclass(frozen=True)
class EncodeResult:
    """Result of :meth:`Chain.encode`.

    Attributes
    ----------
    params : ndarray, shape (..., n_params)
        Stretch values ``q`` in ``[eps, 1 - eps]`` and unit normals.
    clipped : ndarray of bool, shape (..., n_params)
        True where an observed stretch value fell outside ``[eps, 1 - eps]``.
    n_clipped : int
        Number of clipped stretch values.

    Examples
    --------
    >>> ch = Chain(["P", "M", "D"])
    >>> res = ch.encode(np.array([[0.0, 0, 0], [0.3, 0.3, 0], [0.6, 0, 0]]), [0.3 * 2**0.5] * 2)
    >>> res.params.shape, res.n_clipped  # a pivot node: its normal only
    ((3,), 0)
    """

    params: FloatArray
    clipped: NDArray[np.bool_]
    n_clipped: int


@dataclass(frozen=True)
class DecodeResult:
    """Result of :meth:`Chain.decode_full`.

    Attributes
    ----------
    positions : ndarray, shape (..., n_markers, 3)
        Decoded marker positions (m).
    clamped : ndarray of bool, shape (...)
        True where the distal was out of reach and moved onto the reachable
        range along the proximal-distal axis (``on_unreachable="clamp"``).
    n_clamped : int
        Number of clamped frames.

    Examples
    --------
    >>> ch = Chain(["P", "M", "D"])
    >>> res = ch.decode_full([0.0, 0.0, 1.0], [0, 0, 0], [2.0, 0, 0], [0.5, 0.5],
    ...                      on_unreachable="clamp")  # the distal is 2 m away, the arm 1 m
    >>> res.n_clamped, res.positions[-1].tolist()  # moved onto the reachable range
    (1, [1.0, 0.0, 0.0])
    """

    positions: FloatArray
    clamped: NDArray[np.bool_]
    n_clamped: int


class Chain:
    """A kinematic chain described in stretch pivot coordinates.

    Parameters
    ----------
    markers : sequence of str
        Marker names from the proximal end to the distal end (at least 3).
    pivots : sequence of str, default ()
        Interior markers used as medials, in order of precedence. The other
        interior markers are placed by defaults (see the module docstring).

    Raises
    ------
    SpecError
        Fewer than 2 links, duplicate marker names, or pivot names that are
        unknown, duplicated or not interior.

    Examples
    --------
    >>> ch = Chain(["A", "B", "C", "D"], pivots=["C"])
    >>> ch.n_dof, ch.param_names[:2]
    (3, ('C.q', 'C.n_x'))
    """

    def __init__(self, markers: Sequence[str], pivots: Sequence[str] = ()) -> None:
        markers = tuple(str(m) for m in markers)
        pivots = tuple(str(p) for p in pivots)
        if len(markers) < 3:
            raise SpecError(
                f"a chain needs at least 2 links (3 markers) to be closed; got {len(markers)} "
                f"marker(s): {list(markers)}"
            )
        dup = sorted({m for m in markers if markers.count(m) > 1})
        if dup:
            raise SpecError(f"chain markers must be unique; duplicated: {dup}")
        unknown = [p for p in pivots if p not in markers]
        if unknown:
            raise SpecError(f"pivot(s) {unknown} are not markers of the chain {list(markers)}")
        ends = [p for p in pivots if p in (markers[0], markers[-1])]
        if ends:
            raise SpecError(
                f"pivot(s) {ends} are chain endpoints; pivots must be interior markers "
                f"(one of {list(markers[1:-1])})"
            )
        dupp = sorted({p for p in pivots if pivots.count(p) > 1})
        if dupp:
            raise SpecError(f"pivot(s) {dupp} listed more than once in {list(pivots)}")
        self.markers: tuple[str, ...] = markers
        self.pivots: tuple[str, ...] = pivots
        rank = {markers.index(p): r for r, p in enumerate(pivots)}
        nodes: list[_Node] = []
        offset = 0

        def build(i: int, j: int, depth: int) -> None:
            nonlocal offset
            k = j - i
            if k < 2:
                return
            inner = [m for m in range(i + 1, j) if m in rank]
            if inner:
                m = min(inner, key=lambda x: rank[x])
            elif k == 3:
                m = i + 1
            else:
                m = i + k // 2
            if k == 2:
                kind: NodeKind = "pivot"
            elif m - i >= 2 and j - m >= 2:
                kind = "stretch_pivot"
            else:
                kind = "stretch"
            node = _Node(kind, i, m, j, offset, depth)
            nodes.append(node)
            offset += node.n_params
            build(i, m, depth + 1)
            build(m, j, depth + 1)

        build(0, len(markers) - 1, 0)
        self._nodes: tuple[_Node, ...] = tuple(nodes)
        # the node tree as an int table for the compiled kernel (columns: codes.NODE_*)
        kind_code = {"pivot": codes.KIND_PIVOT, "stretch": codes.KIND_STRETCH,
                     "stretch_pivot": codes.KIND_STRETCH_PIVOT}
        #: The node tree as an int64 table (n_nodes, codes.N_NODE), pre-order.
        self.node_table: NDArray[np.int64] = np.array(
            [
                [
                    kind_code[nd.kind],
                    nd.proximal,
                    nd.medial,
                    nd.distal,
                    nd.offset,
                    nd.n_stretch,
                    int(nd.variable_side == "distal"),
                ]
                for nd in nodes
            ],
            dtype=np.int64,
        ).reshape(-1, codes.N_NODE)
        self.node_table.setflags(write=False)
        names: list[str] = []
        mask: list[bool] = []
        for nd in self._nodes:
            med = markers[nd.medial]
            q = {"stretch_pivot": ["q_s", "q_d"], "stretch": ["q"], "pivot": []}[nd.kind]
            names += [f"{med}.{x}" for x in q] + [f"{med}.n_{c}" for c in "xyz"]
            mask += [True] * len(q) + [False] * 3
        self.param_names: tuple[str, ...] = tuple(names)
        self.stretch_mask: NDArray[np.bool_] = np.array(mask, dtype=bool)
        self.stretch_mask.setflags(write=False)

    # ------------------------------------------------------------------ properties
    @property
    def n_markers(self) -> int:
        """Number of markers (``n_links + 1``)."""
        return len(self.markers)

    @property
    def n_links(self) -> int:
        """Number of links."""
        return len(self.markers) - 1

    @property
    def n_dof(self) -> int:
        """Degrees of freedom with both ends fixed: ``2 n_links - 3``."""
        return 2 * self.n_links - 3

    @property
    def n_params(self) -> int:
        """Number of modelled numbers (each normal counts 3)."""
        return len(self.param_names)

    @property
    def proximal(self) -> str:
        return self.markers[0]

    @property
    def distal(self) -> str:
        return self.markers[-1]

    def __repr__(self) -> str:
        return (
            f"Chain(markers={list(self.markers)!r}, pivots={list(self.pivots)!r})"
            f"  # {self.n_links} links, {self.n_dof} dof, {self.n_params} params"
        )

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, Chain):
            return NotImplemented
        return self.markers == other.markers and self.pivots == other.pivots

    def __hash__(self) -> int:
        return hash((self.markers, self.pivots))

    def describe(self) -> str:
        """A readable tree of the decomposition."""
        mk = self.markers
        lines = [
            f"Chain {mk[0]} -> {mk[-1]}: {self.n_links} links, {self.n_dof} dof, "
            f"{self.n_params} params"
        ]
        for nd in self._nodes:
            span = f"[{mk[nd.proximal]} .. {mk[nd.distal]}, {nd.distal - nd.proximal} links]"
            if nd.kind == "stretch_pivot":
                what = "stretch pivot (q_s, q_d, n)"
            elif nd.kind == "stretch":
                side = (
                    f"{mk[nd.medial]}..{mk[nd.distal]}"
                    if nd.variable_side == "distal"
                    else f"{mk[nd.proximal]}..{mk[nd.medial]}"
                )
                what = f"stretch (q of span {side}, n)"
            else:
                what = "pivot (n)"
            lines.append("  " * (nd.depth + 1) + f"{mk[nd.medial]}: {what} {span}")
        return "\n".join(lines)

    # ------------------------------------------------------------------ validation
    def _check_lengths(self, lengths: ArrayLike) -> FloatArray:
        a = np.asarray(lengths, dtype=np.float64)
        if a.ndim < 1 or a.shape[-1] != self.n_links:
            raise ShapeError(
                f"Expected link lengths with shape (..., {self.n_links}) for chain "
                f"{self.proximal}->{self.distal}, got shape {a.shape}"
            )
        bad = ~(np.isfinite(a) & (a > 0))
        if bad.any():
            k = int(np.argwhere(bad)[0][-1])
            raise SpecError(
                f"link lengths must be finite and positive; link {k} "
                f"({self.markers[k]}-{self.markers[k + 1]}) has "
                f"{a[tuple(np.argwhere(bad)[0])]!r}"
            )
        return a

    @staticmethod
    def _check_points(x: ArrayLike, name: str, trailing: tuple[int, ...]) -> FloatArray:
        a = np.asarray(x, dtype=np.float64)
        if a.shape[a.ndim - len(trailing) :] != trailing or a.ndim < len(trailing):
            shp = ", ".join(str(t) for t in trailing)
            raise ShapeError(f"Expected {name} with shape (..., {shp}), got shape {a.shape}")
        return a

    # ------------------------------------------------------------------ encode
    def encode(
        self, positions: ArrayLike, lengths: ArrayLike, *, eps: float = 1e-6
    ) -> EncodeResult:
        """Stretch pivot parameters of observed postures.

        Parameters
        ----------
        positions : array_like, shape (..., n_markers, 3)
            Marker positions (m), in chain order.
        lengths : array_like, shape (..., n_links)
            Nominal link lengths (m), broadcast against the leading shape;
            used for ``m_p``, ``m_d`` and the reachable ranges (observed
            inter-marker distances need not equal them).
        eps : float, default 1e-6
            Stretch values are clipped to ``[eps, 1 - eps]`` (so their logit
            is finite) and the clips counted.

        Non-finite (missing) marker positions make the parameters of every
        node that uses the marker NaN (gaps for the curve fit), not clips.

        Returns
        -------
        EncodeResult
            ``params`` of shape (..., n_params).
        """
        X = self._check_points(positions, "positions", (self.n_markers, 3))
        a = self._check_lengths(lengths)
        lead = np.broadcast_shapes(X.shape[:-2], a.shape[:-1])
        X = np.broadcast_to(X, (*lead, self.n_markers, 3))
        geo = self._geometry(a)
        out = np.empty((*lead, self.n_params))
        for nd, g in zip(self._nodes, geo, strict=True):
            P, M, D = X[..., nd.proximal, :], X[..., nd.medial, :], X[..., nd.distal, :]
            e, m_pd = _safe_axis(D - P)
            n = np.cross(M - P, D - P)
            nn = _norm(n)
            scale = _norm(M - P) * m_pd
            ok = nn > 1e-13 * np.maximum(scale, _TINY)
            n = np.where(ok[..., None], n / np.where(ok, nn, 1.0)[..., None], _perp_fallback(e))
            # folded sub-chain: store the direction from P to M instead
            fold = (m_pd <= FOLD_RTOL * g.hi_all) & (_norm(M - P) > 0)
            n = np.where(fold[..., None], _safe_axis(M - P)[0], n)
            o = nd.offset
            out[..., o + nd.n_stretch : o + nd.n_stretch + 3] = n
            if nd.kind == "pivot":
                continue
            l_p, l_d = _norm(M - P), _norm(D - M)
            if nd.kind == "stretch":
                out[..., o] = self._stretch_q(nd, g, m_pd, l_p, l_d)
            else:
                out[..., o], out[..., o + 1] = self._stretch_pivot_q(g, m_pd, l_p, l_d)
        for nd in self._nodes:
            # a missing (non-finite) marker leaves its node's parameters missing (NaN)
            miss = ~np.isfinite(X[..., [nd.proximal, nd.medial, nd.distal], :]).all(axis=(-2, -1))
            if miss.any():
                out[..., nd.offset : nd.offset + nd.n_params][miss] = np.nan
        q = out[..., self.stretch_mask]
        clipped = np.zeros(out.shape, dtype=bool)
        cl = (q < eps) | (q > 1.0 - eps)
        clipped[..., self.stretch_mask] = cl
        out[..., self.stretch_mask] = np.clip(q, eps, 1.0 - eps)
        return EncodeResult(out, clipped, int(cl.sum()))

    def _geometry(self, a: FloatArray) -> list[_Geo]:
        """Per node reach quantities, computed once on the (un-broadcast) lengths."""
        out = []
        for nd in self._nodes:
            lo_p, m_p = reach_range(a[..., nd.proximal : nd.medial])
            lo_d, m_d = reach_range(a[..., nd.medial : nd.distal])
            lo_all, hi_all = reach_range(a[..., nd.proximal : nd.distal])
            out.append(_Geo(lo_p, m_p, lo_d, m_d, lo_all, hi_all))
        return out

    @staticmethod
    def _range_of_span(
        nd: _Node, g: _Geo, m_pd: FloatArray
    ) -> tuple[FloatArray, FloatArray, FloatArray]:
        """Stretch node: (lo, hi) of the variable span and the fixed link length."""
        if nd.variable_side == "distal":
            c, lo, hi = g.m_p, g.lo_d, g.m_d
        else:
            c, lo, hi = g.m_d, g.lo_p, g.m_p
        D = np.clip(m_pd, g.lo_all, g.hi_all)
        rlo = np.maximum(lo, np.abs(D - c))
        rhi = np.minimum(hi, D + c)
        rlo, rhi = _ordered(rlo, rhi)
        return rlo, rhi, np.broadcast_to(c, rlo.shape)

    def _stretch_q(
        self, nd: _Node, g: _Geo, m_pd: FloatArray, l_p: FloatArray, l_d: FloatArray
    ) -> FloatArray:
        rlo, rhi, _ = self._range_of_span(nd, g, m_pd)
        span = l_d if nd.variable_side == "distal" else l_p
        return _to_q(span, rlo, rhi)

    @staticmethod
    def _poly(g: _Geo, m_pd: FloatArray) -> _Polygon:
        return _polygon(g.m_p, g.m_d, g.lo_p, g.lo_d, np.clip(m_pd, g.lo_all, g.hi_all))

    def _stretch_pivot_q(
        self, g: _Geo, m_pd: FloatArray, l_p: FloatArray, l_d: FloatArray
    ) -> tuple[FloatArray, FloatArray]:
        poly = self._poly(g, m_pd)
        p_p, p_d = l_p / g.m_p, l_d / g.m_d
        s_lo, s_hi = _s_range(poly)
        q_s = _to_q(p_p + p_d, s_lo, s_hi)
        # the d range is taken at the s the decoder will rebuild from the clipped q_s
        s_dec = s_lo + np.clip(q_s, 0.0, 1.0) * (s_hi - s_lo)
        d_lo, d_hi = _d_range(poly, s_dec)
        q_d = _to_q(p_d - p_p, d_lo, d_hi)
        return q_s, q_d

    # ------------------------------------------------------------------ decode
    def decode(
        self,
        params: ArrayLike,
        proximal: ArrayLike,
        distal: ArrayLike,
        lengths: ArrayLike,
        *,
        on_unreachable: Literal["raise", "clamp"] = "raise",
        backend: Backend | None = None,
    ) -> FloatArray:
        """Marker positions from stretch pivot parameters.

        Parameters
        ----------
        params : array_like, shape (..., n_params)
            Stretch values (clipped to ``[0, 1]``) and normals (any vector;
            only its component perpendicular to the axis matters; parallel or
            zero normals use the documented fallback).
        proximal, distal : array_like, shape (..., 3)
            End marker positions (m).
        lengths : array_like, shape (..., n_links)
            Link lengths (m). All leading shapes broadcast.
        on_unreachable : {"raise", "clamp"}, default "raise"
            A distal farther than the sum of the lengths, or closer than the
            minimum reach ``max(0, 2 max a - sum a)``: raise
            :class:`UnreachableTargetError`, or move it along the axis onto the
            reachable range and warn (:class:`OutOfRangeWarning`, with the
            count; :meth:`decode_full` returns the mask).
        backend : {"auto", "numpy", "numba"}, optional
            Implementation: the compiled numba kernel (``"numba"``; numba is
            imported at the first use), the vectorised numpy reference
            (``"numpy"``), or ``"auto"`` (:func:`motionreg.backend.resolve`:
            compiled when already compiled or the request is large). Default:
            the backend of the current context (:func:`motionreg.backend.use_backend`).
            Both give the same results to rounding level.

        Returns
        -------
        positions : ndarray, shape (..., n_markers, 3)
            Exact link lengths; first and last markers equal ``proximal`` and
            ``distal`` (the clamped distal where clamped).
        """
        res = self.decode_full(
            params, proximal, distal, lengths, on_unreachable=on_unreachable, backend=backend
        )
        if res.n_clamped:
            warnings.warn(
                f"{res.n_clamped} frame(s) had a distal out of reach of chain "
                f"{self.proximal}->{self.distal}; moved onto the reachable range",
                OutOfRangeWarning,
                stacklevel=2,
            )
        return res.positions

    def decode_full(
        self,
        params: ArrayLike,
        proximal: ArrayLike,
        distal: ArrayLike,
        lengths: ArrayLike,
        *,
        on_unreachable: Literal["raise", "clamp"] = "raise",
        backend: Backend | None = None,
    ) -> DecodeResult:
        """As :meth:`decode`, returning a :class:`DecodeResult` with the clamp mask (no warning)."""
        if on_unreachable not in ("raise", "clamp"):
            raise SpecError(f"on_unreachable must be 'raise' or 'clamp', got {on_unreachable!r}")
        Q = self._check_points(params, "params", (self.n_params,))
        P0 = self._check_points(proximal, "proximal", (3,))
        D0 = self._check_points(distal, "distal", (3,))
        a = self._check_lengths(lengths)
        lead = np.broadcast_shapes(Q.shape[:-1], P0.shape[:-1], D0.shape[:-1], a.shape[:-1])
        if resolve(backend, module="chain", function="decode_chain",
                   frames=int(np.prod(lead, dtype=np.int64))) is not None:
            return self._decode_kernel(Q, P0, D0, a, lead, on_unreachable)
        Q = np.broadcast_to(Q, (*lead, self.n_params))
        geo = self._geometry(a)
        X = np.empty((*lead, self.n_markers, 3))
        X[..., 0, :] = P0
        X[..., -1, :] = D0
        # reachability of the whole chain
        e, m_pd = _safe_axis(X[..., -1, :] - X[..., 0, :])
        lo, hi = np.broadcast_arrays(geo[0].lo_all, geo[0].hi_all, m_pd)[:2]
        tol = REACH_RTOL * hi
        bad = (m_pd > hi + tol) | (m_pd < lo - tol) | ~np.isfinite(m_pd)
        if bad.any():
            if on_unreachable == "raise":
                idx = tuple(int(i) for i in np.argwhere(bad)[0])
                raise UnreachableTargetError(
                    f"chain {self.proximal}->{self.distal} ({self.n_links} links): distal is "
                    f"{float(m_pd[idx]):.6g} m from proximal at frame index {idx}, reachable "
                    f"range is [{float(lo[idx]):.6g}, {float(hi[idx]):.6g}] m "
                    f"({int(bad.sum())} frame(s) out of reach)"
                )
            target = np.clip(m_pd, lo, hi)
            X[..., -1, :] = np.where(
                bad[..., None], X[..., 0, :] + target[..., None] * e, X[..., -1, :]
            )
        for nd, g in zip(self._nodes, geo, strict=True):
            P, D = X[..., nd.proximal, :], X[..., nd.distal, :]
            e, m_pd = _safe_axis(D - P)
            o = nd.offset
            n = Q[..., o + nd.n_stretch : o + nd.n_stretch + 3]
            if nd.kind == "pivot":
                l_p, l_d = np.broadcast_arrays(g.m_p, g.m_d, m_pd)[:2]
            elif nd.kind == "stretch":
                rlo, rhi, c = self._range_of_span(nd, g, m_pd)
                span = rlo + np.clip(Q[..., o], 0.0, 1.0) * (rhi - rlo)
                if nd.variable_side == "distal":
                    l_p, l_d = c, span
                else:
                    l_p, l_d = span, c
            else:
                poly = self._poly(g, m_pd)
                s_lo, s_hi = _s_range(poly)
                s = s_lo + np.clip(Q[..., o], 0.0, 1.0) * (s_hi - s_lo)
                d_lo, d_hi = _d_range(poly, s)
                d = d_lo + np.clip(Q[..., o + 1], 0.0, 1.0) * (d_hi - d_lo)
                l_p = np.clip(0.5 * (s - d) * g.m_p, g.lo_p, g.m_p)
                l_d = np.clip(0.5 * (s + d) * g.m_d, g.lo_d, g.m_d)
            fold = m_pd <= FOLD_RTOL * g.hi_all
            X[..., nd.medial, :] = _place(P, e, m_pd, l_p, l_d, n, fold)
        return DecodeResult(X, np.asarray(bad, dtype=bool), int(bad.sum()))

    def _decode_kernel(
        self,
        Q: FloatArray,
        P0: FloatArray,
        D0: FloatArray,
        a: FloatArray,
        lead: tuple[int, ...],
        on_unreachable: Literal["raise", "clamp"],
    ) -> DecodeResult:
        """:meth:`decode_full` by the compiled kernel (validated inputs, broadcast ``lead``)."""
        n = int(np.prod(lead, dtype=np.int64))
        Qf = kernels.as_rows(Q, lead, n, (self.n_params,))
        Pf = kernels.as_rows(P0, lead, n, (3,))
        Df = kernels.as_rows(D0, lead, n, (3,))
        # lengths stay un-broadcast: one row per distinct leading index, a row map per frame
        lead_a = a.shape[:-1]
        A = np.require(a.reshape(-1, self.n_links), np.float64, ("C", "W"))
        if lead_a == lead:
            row = np.arange(n, dtype=np.int64)
        else:
            rows = np.arange(A.shape[0], dtype=np.int64).reshape(lead_a)
            row = np.require(np.broadcast_to(rows, lead).reshape(n), np.int64, ("C", "W"))
        X, bad = kernels.run(
            "chain", "decode_chain", Qf, Pf, Df, A, row, self.node_table, self.n_markers,
            REACH_RTOL, FOLD_RTOL
        )
        n_bad = int(np.count_nonzero(bad))
        if n_bad and on_unreachable == "raise":
            f = int(np.argmax(bad))
            idx = tuple(int(i) for i in np.unravel_index(f, lead))
            m_pd = float(_norm(Df[f] - Pf[f]))
            lo, hi = reach_range(A[row[f]])
            raise UnreachableTargetError(
                f"chain {self.proximal}->{self.distal} ({self.n_links} links): distal is "
                f"{m_pd:.6g} m from proximal at frame index {idx}, reachable "
                f"range is [{float(lo):.6g}, {float(hi):.6g}] m "
                f"({n_bad} frame(s) out of reach)"
            )
        return DecodeResult(X.reshape(*lead, self.n_markers, 3), bad.reshape(lead), n_bad)

    def reach_range(self, lengths: ArrayLike) -> tuple[FloatArray, FloatArray]:
        """Reachable proximal-distal distance ``(lo, hi)`` of the whole chain (m)."""
        return reach_range(self._check_lengths(lengths))


def _cross(a: FloatArray, b: FloatArray) -> FloatArray:
    out = np.empty(np.broadcast_shapes(a.shape, b.shape))
    a0, a1, a2 = a[..., 0], a[..., 1], a[..., 2]
    b0, b1, b2 = b[..., 0], b[..., 1], b[..., 2]
    out[..., 0] = a1 * b2 - a2 * b1
    out[..., 1] = a2 * b0 - a0 * b2
    out[..., 2] = a0 * b1 - a1 * b0
    return out


def _place(
    P: FloatArray,
    e: FloatArray,
    m_pd: FloatArray,
    l_p: FloatArray,
    l_d: FloatArray,
    n: FloatArray,
    fold: NDArray[np.bool_],
) -> FloatArray:
    """Medial at distances ``l_p`` from P and ``l_d`` from D, in the plane of normal ``n``."""
    ok = m_pd > 0
    all_ok = bool(ok.all())
    inv2m = 0.5 / (m_pd if all_ok else np.where(ok, m_pd, 1.0))
    a = (l_p * l_p - l_d * l_d + m_pd * m_pd) * inv2m
    if not all_ok:
        a = np.where(ok, a, 0.0)
    a = np.clip(a, -l_p, l_p)
    # height of the triangle by Heron's product (no cancellation in l_p^2 - a^2)
    f1 = np.maximum(l_p + l_d - m_pd, 0.0)
    f2 = np.maximum(m_pd + l_d - l_p, 0.0)
    f3 = np.maximum(m_pd + l_p - l_d, 0.0)
    h = np.minimum(np.sqrt(f1 * f2 * f3 * (l_p + l_d + m_pd)) * inv2m, l_p)
    if not all_ok:
        h = np.where(ok, h, np.sqrt(np.maximum(l_p * l_p - a * a, 0.0)))
    # keep |M - P| = l_p exactly even where a is ill-conditioned (m_pd -> 0, l_p ~ l_d)
    r = np.sqrt(a * a + h * h)
    rs = l_p / np.maximum(r, _TINY)
    n = np.asarray(n, dtype=np.float64)
    nn = _norm(n)
    n_perp = n - _dot(n, e)[..., None] * e
    npn = _norm(n_perp)
    # False for zero, parallel, non-finite or vanishing normals (below NORMAL_MIN the
    # squared norm underflows and the normalised vector is not of unit length)
    good = (npn > 1e-12 * nn) & (npn > NORMAL_MIN)
    if not good.all():
        n_perp = np.where(good[..., None], n_perp, _perp_fallback(e))
        npn = np.where(good, npn, 1.0)
    # |e x n_perp| = |n_perp| since e is perpendicular to n_perp
    M = P + (a * rs)[..., None] * e + (h * rs / npn)[..., None] * _cross(e, n_perp)
    bad = fold if all_ok else (~ok | fold)
    if bad.any():
        # folded sub-chain (|D - P| ~ 0): the medial may be anywhere on the sphere of
        # radius l_p = l_d; the "normal" is then read as the direction from P to M
        nd_ok = np.isfinite(nn) & (nn > NORMAL_MIN)
        unit_perp = n_perp / npn[..., None]
        dirn = np.where(nd_ok[..., None], n / np.where(nd_ok, nn, 1.0)[..., None], unit_perp)
        M = np.where(bad[..., None], P + l_p[..., None] * dirn, M)
    return np.asarray(M, dtype=np.float64)

"""The compiled whole-body program: coefficients, curves and decoding of one row at a time.

A fitted :class:`~motionreg.model.MotionModel`'s decode steps (anchor,
trajectories, Cartesian markers, attachments, chains, open chains) are
translated once into integer tables (:class:`motionreg.model.program.Program`;
op codes and columns in :mod:`motionreg.codes`). :func:`predict_rows` runs a
whole prediction from the design rows, one row at a time on
structure-of-arrays scratch that stays in the L1/L2 cache: the row's B-spline
coefficients (design row x coefficients), its curves on the time grid, the
logistic of the stretch curves, the "plane" hand curves' ``r, cos, sin``, and
the decode program (:func:`_decode_row`, which calls the one compiled chain and
path decoders of :mod:`.chain` and :mod:`.path`), and writes the row's
positions once. :func:`decode_rows` runs the program from curves computed in
Python (coefficients supplied by a source other than the regression).

The tables arrive as three named tuples (program, curve tables, row inputs)
whose fields numba reads by name; the arithmetic is allowed FMA contraction and
its own vectorised ``exp`` (:func:`_expit_inplace`), so results equal the numpy
reference's to rounding.
"""

from __future__ import annotations

from typing import Any

import numba
import numpy as np
from llvmlite import ir
from numba import types
from numba.extending import intrinsic
from numpy.typing import NDArray

from ..codes import (
    OP_ANCHOR_CARTESIAN,
    OP_ANCHOR_FIXED,
    OP_ATTACHMENT,
    OP_CARTESIAN,
    OP_CHAIN,
    OP_OPEN,
    OP_PRIMARY,
    OP_TRAJECTORY,
    PROG_C0,
    PROG_CHAIN,
    PROG_CLAMP,
    PROG_EXTRA,
    PROG_GIVEN,
    PROG_LEN,
    PROG_MARKER,
    PROG_OP,
    PROG_REF,
    PROG_S0,
    PROG_STEP,
)
from .chain import N_GEO, chain_row
from .path import path_row
from .scalar import reach

__all__ = ["decode_rows", "predict_rows"]


# exp(x) = 2**k exp(r), k = round(x / ln 2), r = x - k ln 2 in two parts (fdlibm's
# constants), exp(r) by its Taylor polynomial to degree 13 (|r| <= ln(2) / 2: the
# remainder is below 5e-18 relative)
_LN2_HI = 6.93147180369123816490e-01
_LN2_LO = 1.90821492927058770002e-10
_INV_LN2 = 1.44269504088896338700e00
_EXP_TAYLOR = tuple(1.0 / float(np.prod(np.arange(1, k + 1))) for k in range(14))


@numba.njit(cache=True, nogil=True, error_model="numpy", fastmath={"contract"}, inline="always")
def _expit_inplace(c: NDArray[np.float64], p: NDArray[np.float64],
                   bits: NDArray[np.int64]) -> None:
    """``c[:] = expit(c)`` (``stretchpivot.expit``) in two vectorised loops.

    ``exp(-|x|)`` is computed here (range reduction, polynomial, and the power
    of two built from its exponent bits in ``bits``), within a few ulp of libm's;
    ``p`` and ``bits`` are scratch of ``c``'s size. Arguments below -708 give 0
    for ``exp(-|x|)`` (libm: a subnormal below 3.31e-308).
    """
    n = c.shape[0]
    t0, t1, t2, t3, t4, t5, t6 = _EXP_TAYLOR[0:7]
    t7, t8, t9, t10, t11, t12, t13 = _EXP_TAYLOR[7:14]
    for f in range(n):
        x = -abs(c[f])
        x = x if x > -708.0 else -708.0
        k = np.floor(x * _INV_LN2 + 0.5)
        r = (x - k * _LN2_HI) - k * _LN2_LO
        q = t13
        q = q * r + t12
        q = q * r + t11
        q = q * r + t10
        q = q * r + t9
        q = q * r + t8
        q = q * r + t7
        q = q * r + t6
        q = q * r + t5
        q = q * r + t4
        q = q * r + t3
        q = q * r + t2
        q = q * r + t1
        q = q * r + t0
        p[f] = q
        bits[f] = (np.int64(k) + 1023) << 52
    scale = bits.view(np.float64)
    for f in range(n):
        x = c[f]
        z = p[f] * scale[f]
        z = z if x >= -708.0 and x <= 708.0 else 0.0
        v = 1.0 / (1.0 + z) if x >= 0 else z / (1.0 + z)
        c[f] = v if x == x else x


@numba.njit(cache=True, nogil=True, error_model="numpy", fastmath={"contract"})
def _expit_slots(cur: NDArray[np.float64], slots: NDArray[np.int64], p: NDArray[np.float64],
                 bits: NDArray[np.int64]) -> None:
    """:func:`_expit_inplace` on the rows ``cur[k]`` of ``slots`` (up to a -1)."""
    for e in range(slots.shape[0]):
        k = slots[e]
        if k < 0:
            break
        _expit_inplace(cur[k], p, bits)


@numba.njit(cache=True, nogil=True, error_model="numpy", fastmath={"contract"})
def _coef_row(z: NDArray[np.float64], coef: NDArray[np.float64], a: NDArray[np.float64]) -> None:
    """``a[:n_coef] = z @ coef`` for one row (``coef`` (q, n_coef)); zeros of ``z`` skipped."""
    n_coef = coef.shape[1]
    for c in range(n_coef):
        a[c] = 0.0
    for j in range(z.shape[0]):
        zj = z[j]
        if zj != 0.0:
            cj = coef[j]
            for c in range(n_coef):
                a[c] += zj * cj[c]


@numba.njit(cache=True, nogil=True, error_model="numpy", fastmath={"contract"})
def _curves_row(a: NDArray[np.float64], tab: NDArray[np.int64], psi_t: NDArray[np.float64],
                cur: NDArray[np.float64]) -> None:
    """Curves of one row on the time grid: ``cur[slot] = a[c0:c0 + m] @ psi_t[basis]``
    for every ``(slot, basis, c0)`` of ``tab`` (n_entries, 3) up to a slot of -1.

    ``psi_t`` (n_bases, m_max, n_t) is zero-padded to a multiple of 8 basis functions
    (eight are summed per pass over the frames); ``a`` has ``m_max`` zeros at its end.
    """
    n_t = psi_t.shape[2]
    m_max = psi_t.shape[1]
    for e in range(tab.shape[0]):
        k = tab[e, 0]
        if k < 0:
            break
        b = tab[e, 1]
        c0 = tab[e, 2]
        ck = cur[k]
        for j in range(0, m_max, 8):
            a0, a1, a2, a3 = a[c0 + j], a[c0 + j + 1], a[c0 + j + 2], a[c0 + j + 3]
            a4, a5, a6, a7 = a[c0 + j + 4], a[c0 + j + 5], a[c0 + j + 6], a[c0 + j + 7]
            p0 = psi_t[b, j]
            p1 = psi_t[b, j + 1]
            p2 = psi_t[b, j + 2]
            p3 = psi_t[b, j + 3]
            p4 = psi_t[b, j + 4]
            p5 = psi_t[b, j + 5]
            p6 = psi_t[b, j + 6]
            p7 = psi_t[b, j + 7]
            first = j == 0
            for f in range(n_t):
                acc = ((a0 * p0[f] + a1 * p1[f]) + (a2 * p2[f] + a3 * p3[f])) + (
                    (a4 * p4[f] + a5 * p5[f]) + (a6 * p6[f] + a7 * p7[f]))
                ck[f] = acc if first else ck[f] + acc


def _stream2_typer(typingctx: Any, arr: Any, idx: Any, a: Any, b: Any) -> Any:
    """Store ``a, b`` at ``arr[idx], arr[idx + 1]`` (a 16-byte aligned pair) with a
    non-temporal hint: the output rows of a large batch go to memory without being
    read into the cache first."""
    sig = types.void(arr, idx, a, b)

    def codegen(context: Any, builder: Any, signature: Any, args: Any) -> None:
        arrv, idxv, av, bv = args
        ary = context.make_array(signature.args[0])(context, builder, arrv)
        ptr = builder.gep(ary.data, [idxv])
        vty = ir.VectorType(ir.DoubleType(), 2)
        vec = ir.Constant(vty, ir.Undefined)
        vec = builder.insert_element(vec, av, ir.Constant(ir.IntType(32), 0))
        vec = builder.insert_element(vec, bv, ir.Constant(ir.IntType(32), 1))
        st = builder.store(vec, builder.bitcast(ptr, vty.as_pointer()), align=16)
        st.set_metadata("nontemporal", builder.module.add_metadata(
            [ir.Constant(ir.IntType(32), 1)]))

    return sig, codegen


_stream2: Any = intrinsic(_stream2_typer)


def _fence_typer(typingctx: Any) -> Any:
    """A sequentially consistent fence (orders the non-temporal stores before returning)."""
    sig = types.void()

    def codegen(context: Any, builder: Any, signature: Any, args: Any) -> None:
        builder.fence("seq_cst")

    return sig, codegen


_fence: Any = intrinsic(_fence_typer)


@numba.njit(cache=True, nogil=True, error_model="numpy")
def _write_row(xs: NDArray[np.float64], buf: NDArray[np.float64], out: NDArray[np.float64],
               start: int, odd: bool) -> None:
    """Row positions ``xs`` (n_markers, 3, n_t) into ``out[start:start + size]`` in the
    output's (n_t, n_markers, 3) order, through ``buf``; ``odd``: ``out[start]`` is not
    16-byte aligned (written alone, then aligned pairs)."""
    n_mk = xs.shape[0]
    n_t = xs.shape[2]
    w = 0
    for f in range(n_t):
        for mj in range(n_mk):
            buf[w] = xs[mj, 0, f]
            buf[w + 1] = xs[mj, 1, f]
            buf[w + 2] = xs[mj, 2, f]
            w += 3
    k = 0
    if odd:
        out[start] = buf[0]
        k = 1
    while k + 1 < w:
        _stream2(out, start + k, buf[k], buf[k + 1])
        k += 2
    if k < w:
        out[start + k] = buf[k]


@numba.njit(cache=True, nogil=True, error_model="numpy")
def _frame_lengths(P: Any, X: Any, cur: NDArray[np.float64], g: int, i: int, lo_l: int,
                   n_l: int, f: int, ln_row: NDArray[np.float64]) -> None:
    """``ln_row[j]``: link ``j`` of a chain at frame ``f`` of row ``i`` (group ``g``): its
    nominal length times its ratio curve clipped to the training range (rigid: nominal)."""
    for j in range(n_l):
        ln = X.lengths[i, P.chain_links[lo_l + j]]
        slot = P.chain_ratio[g, lo_l + j]
        if slot >= 0:
            r = cur[slot, f]
            lo = P.ratio_lo[g, lo_l + j]
            hi = P.ratio_hi[g, lo_l + j]
            r = lo if r < lo else (hi if r > hi else r)
            ln = ln * r
        ln_row[j] = ln


@numba.njit(cache=True, nogil=True, error_model="numpy")
def _chain_frames(P: Any, X: Any, xs: NDArray[np.float64], cur: NDArray[np.float64], g: int,
                  i: int, nodes: NDArray[np.int64], cm: NDArray[np.int64],
                  cp: NDArray[np.int64], lo_l: int, n_l: int, zero: int,
                  ln_row: NDArray[np.float64], geo: NDArray[np.float64]) -> int:
    """A chain with per-frame link lengths, one frame at a time by :func:`chain_row` on
    one-frame copies of its markers and parameter curves; returns the clamped frames."""
    n_t = xs.shape[2]
    n_mk = xs.shape[0]
    xs1 = np.zeros((n_mk, 3, 1))
    cur1 = np.zeros((cur.shape[0], 1))
    xm1 = np.empty((3, 1))
    slow1 = np.empty(1, dtype=np.bool_)
    cl1 = np.empty(1, dtype=np.bool_)
    n_cl = 0
    for f in range(n_t):
        _frame_lengths(P, X, cur, g, i, lo_l, n_l, f, ln_row)
        for m in range(cm.shape[0]):
            for ax in range(3):
                xs1[cm[m], ax, 0] = xs[cm[m], ax, f]
        for e in range(cp.shape[0]):
            cur1[cp[e], 0] = cur[cp[e], f]
        n_cl += chain_row(xs1, cur1, nodes, cm, cp, ln_row, zero, P.reach_rtol, P.fold_rtol,
                          geo, xm1, slow1, cl1)
        for m in range(1, cm.shape[0]):
            for ax in range(3):
                xs[cm[m], ax, f] = xs1[cm[m], ax, 0]
    return n_cl


@numba.njit(cache=True, nogil=True, error_model="numpy")
def _decode_row(i: int, g: int, P: Any, X: Any, cur: NDArray[np.float64], zero: int,
                srow: NDArray[np.float64], scratch: Any) -> tuple[int, int]:
    """The decode program ``P`` of row ``i`` (group ``g``) of the inputs ``X``, on scratch.

    ``cur`` (n_slots + 1, n_t) holds the row's curves (the logistic already in
    the stretch slots; slot ``zero`` is zeros), ``srow`` its scalars;
    ``scratch`` is ``(xs, R, xm, slow, clamped, geo, lens)`` from
    :func:`_scratch`, the positions decoded into ``xs`` (n_markers, 3, n_t).
    Returns ``(bad_op, n_clamped)``: ``bad_op`` is -1, or the operation of the
    first chain that must not clamp whose start or target lies out of reach
    (the row is decoded up to that chain); ``n_clamped`` counts the clamped
    frames.
    """
    n_t = X.tau.shape[0]
    ops = P.ops
    xs, R, xm, slow, clamped, geo, lens = scratch
    last = n_t - 1
    n_ops = P.ops.shape[0]
    n_cl = 0
    for k in range(n_ops):
        if not P.group_live[g, P.ops[k, PROG_STEP]]:
            continue
        op = ops[k, PROG_OP]
        mk = ops[k, PROG_MARKER]
        ref = ops[k, PROG_REF]
        c0 = ops[k, PROG_C0]
        c1 = ops[k, PROG_C0 + 1]
        c2 = ops[k, PROG_C0 + 2]
        if op == OP_ANCHOR_FIXED:
            for ax in range(3):
                av = X.anchor[i, ax]
                for f in range(n_t):
                    xs[mk, ax, f] = av
        elif op == OP_ANCHOR_CARTESIAN:
            for ax in range(3):
                cx = cur[ops[k, PROG_C0 + ax]]
                av = X.anchor[i, ax]
                d0 = cx[0]
                for f in range(n_t):
                    xs[mk, ax, f] = av + cx[f] - d0
        elif op == OP_PRIMARY or op == OP_TRAJECTORY:
            if op == OP_PRIMARY:
                S0, S1, S2 = X.start[i, 0], X.start[i, 1], X.start[i, 2]
                E0, E1, E2 = X.target[i, 0], X.target[i, 1], X.target[i, 2]
            else:
                gj = ops[k, PROG_GIVEN]
                so = PROG_S0
                b0 = xs[ref, 0, 0] + srow[ops[k, so]]
                b1 = xs[ref, 1, 0] + srow[ops[k, so + 1]]
                b2 = xs[ref, 2, 0] + srow[ops[k, so + 2]]
                d0 = xs[ref, 0, last] + srow[ops[k, so + 3]]
                d1 = xs[ref, 1, last] + srow[ops[k, so + 4]]
                d2 = xs[ref, 2, last] + srow[ops[k, so + 5]]
                g0, g1, g2 = X.given[i, 2 * gj, 0], X.given[i, 2 * gj, 1], X.given[i, 2 * gj, 2]
                h0 = X.given[i, 2 * gj + 1, 0]
                h1 = X.given[i, 2 * gj + 1, 1]
                h2 = X.given[i, 2 * gj + 1, 2]
                S0 = g0 if np.isfinite(g0) else b0
                S1 = g1 if np.isfinite(g1) else b1
                S2 = g2 if np.isfinite(g2) else b2
                E0 = h0 if np.isfinite(h0) else d0
                E1 = h1 if np.isfinite(h1) else d1
                E2 = h2 if np.isfinite(h2) else d2
            path_row(cur, c0, c1, c2, ops[k, PROG_C0 + 3], S0, S1, S2, E0, E1, E2,
                     X.tau, P.u0, P.f0, P.blend_lo, P.blend_hi, P.min_reach, xs[mk], R)
        elif op == OP_CARTESIAN:
            for ax in range(3):
                cx = cur[ops[k, PROG_C0 + ax]]
                for f in range(n_t):
                    xs[mk, ax, f] = xs[ref, ax, f] + cx[f]
        elif op == OP_ATTACHMENT or op == OP_OPEN:
            if op == OP_OPEN:
                ln = X.lengths[i, ops[k, PROG_LEN]]
            elif ops[k, PROG_EXTRA] >= 0:
                ln = X.extra[i, ops[k, PROG_EXTRA]]
            else:
                ln = srow[ops[k, PROG_S0]]
            for f in range(n_t):
                x0 = cur[c0, f]
                x1 = cur[c1, f]
                x2 = cur[c2, f]
                nr = np.sqrt(x0 * x0 + x1 * x1 + x2 * x2)
                xs[mk, 0, f] = xs[ref, 0, f] + ln * (x0 / nr)
                xs[mk, 1, f] = xs[ref, 1, f] + ln * (x1 / nr)
                xs[mk, 2, f] = xs[ref, 2, f] + ln * (x2 / nr)
        elif op == OP_CHAIN:
            ci = ops[k, PROG_CHAIN]
            nodes = P.chain_nodes[P.chain_node_off[ci]:P.chain_node_off[ci + 1]]
            cm = P.chain_markers[P.chain_marker_off[ci]:P.chain_marker_off[ci + 1]]
            cp = P.chain_params[P.chain_param_off[ci]:P.chain_param_off[ci + 1]]
            lo_l = P.chain_link_off[ci]
            n_l = P.chain_link_off[ci + 1] - lo_l
            ln_row = lens[:n_l]
            per_frame = False
            for j in range(n_l):
                ln_row[j] = X.lengths[i, P.chain_links[lo_l + j]]
                if P.chain_ratio[g, lo_l + j] >= 0:
                    per_frame = True
            if ops[k, PROG_CLAMP] == 0:
                # MotionModel._check_reach: the given start and target must be in reach
                ip = cm[0]
                idist = cm[cm.shape[0] - 1]
                out = False
                for f in (0, last):
                    if per_frame:
                        _frame_lengths(P, X, cur, g, i, lo_l, n_l, f, ln_row)
                    rlo, rhi = reach(ln_row, 0, n_l)
                    v0 = xs[idist, 0, f] - xs[ip, 0, f]
                    v1 = xs[idist, 1, f] - xs[ip, 1, f]
                    v2 = xs[idist, 2, f] - xs[ip, 2, f]
                    dd = np.sqrt(v0 * v0 + v1 * v1 + v2 * v2)
                    if dd > rhi * (1 + 1e-12) or dd < rlo * (1 - 1e-12):
                        out = True
                if out:
                    return k, n_cl
            if not per_frame:
                n_cl += chain_row(xs, cur, nodes, cm, cp, ln_row, zero, P.reach_rtol,
                                  P.fold_rtol, geo, xm, slow, clamped)
            else:
                # link lengths that change from frame to frame (nominal x ratio curve):
                # the chain is decoded one frame at a time, on one-frame copies
                n_cl += _chain_frames(P, X, xs, cur, g, i, nodes, cm, cp, lo_l, n_l, zero,
                                      ln_row, geo)
    return -1, n_cl


@numba.njit(cache=True, nogil=True, error_model="numpy")
def _copy_row(xs: NDArray[np.float64], out: NDArray[np.float64]) -> None:
    """``out[f, m, a] = xs[m, a, f]``: a row's positions in the output's order."""
    for f in range(xs.shape[2]):
        for mj in range(xs.shape[0]):
            for ax in range(3):
                out[f, mj, ax] = xs[mj, ax, f]


@numba.njit(cache=True, nogil=True, error_model="numpy")
def _scratch(P: Any, n_mk: int, n_t: int) -> Any:
    """Per-call scratch of :func:`_decode_row` for ``n_mk`` markers and ``n_t`` frames."""
    max_nodes = 1
    for ci in range(P.chain_node_off.shape[0] - 1):
        max_nodes = max(max_nodes, P.chain_node_off[ci + 1] - P.chain_node_off[ci])
    return (np.empty((n_mk, 3, n_t)), np.empty((3, n_t)), np.empty((3, n_t)),
            np.empty(n_t, dtype=np.bool_), np.empty(n_t, dtype=np.bool_),
            np.empty((max_nodes, N_GEO)), np.empty(max(1, P.chain_links.shape[0])))


@numba.njit(cache=True, nogil=True, error_model="numpy")
def predict_rows(P: Any, C: Any, X: Any, z: NDArray[np.float64], row0: int, row1: int,
                 pos: NDArray[np.float64], odd0: int, duration: NDArray[np.float64],
                 n_clamped: NDArray[np.int64]) -> tuple[int, int]:
    """A whole prediction of rows ``row0:row1``, from design rows to positions.

    Parameters
    ----------
    P : ProgramTables
        The decode program (:class:`motionreg.model.program.ProgramTables`).
    C : CurveTables
        Coefficients, curve slots and basis of one frame count
        (:class:`motionreg.model.program.CurveTables`).
    X : RowInputs
        Group, segment lengths, anchor, start, target, given ends and lengths
        of every row, and the normalised times
        (:class:`motionreg.model.program.RowInputs`).
    z : ndarray, shape (n, q)
        Design row of each row (for local models, the design row times each
        sub-model's weight, concatenated).
    row0, row1 : int
        The rows to predict.
    pos : ndarray, shape (n, n_t, n_markers, 3)
        Output positions (m), C-contiguous; rows ``row0:row1`` are written (with
        non-temporal stores: a large output does not pass through the cache).
    odd0 : int
        1 if ``pos``'s data is 8 but not 16-byte aligned, else 0.
    duration : ndarray, shape (n,)
        Predicted durations (s), ``exp`` of the log-duration scalar (set).
    n_clamped : ndarray of int64, shape (n,)
        Clamped frames of every row (incremented).

    Returns
    -------
    bad_row, bad_op : int
        ``-1, -1``, or the first row whose start or target lies outside the
        reach of a chain that must not clamp, and that chain's operation; the
        row is written up to that chain and the later rows are not.
    """
    n_t = X.tau.shape[0]
    n_mk = pos.shape[2]
    n_coef = C.coef.shape[2]
    a = np.zeros(n_coef + C.psi_t.shape[1])  # zeros past the coefficients (_curves_row)
    srow = np.zeros(max(1, C.scoef.shape[2]))
    cur = np.zeros((C.n_slots + 1, n_t))  # the last slot stays zero
    zero = C.n_slots
    scratch = _scratch(P, n_mk, n_t)
    xs = scratch[0]
    xm = scratch[2]
    ebits = np.empty(n_t, dtype=np.int64)
    row_size = n_t * n_mk * 3
    rowbuf = np.empty(row_size)
    flat = pos.reshape(pos.size)
    for i in range(row0, row1):
        g = X.gidx[i]
        for mj in range(n_mk):
            if P.unwritten[g, mj]:
                xs[mj] = np.nan  # a marker no step of the group writes
        # coefficients: design row x stacked coefficients; the same for the scalars
        _coef_row(z[i], C.coef[g], a)
        _coef_row(z[i], C.scoef[g], srow)
        for e in range(C.slo.shape[1]):
            # every scalar within its training range (MotionModel.scalar_range_)
            v = srow[e]
            lo = C.slo[g, e]
            hi = C.shi[g, e]
            srow[e] = lo if v < lo else (hi if v > hi else v)
        duration[i] = np.exp(srow[C.dur_slot])
        # curves on the time grid
        _curves_row(a, C.curve_tab[g], C.psi_t, cur)
        for e in range(C.plane_tab.shape[1]):
            x1 = C.plane_tab[g, e, 0]
            if x1 < 0:
                break
            x2 = C.plane_tab[g, e, 1]
            for f in range(n_t):
                u = cur[x1, f]
                v = cur[x2, f]
                cur[C.plane_tab[g, e, 3], f] = u
                cur[C.plane_tab[g, e, 4], f] = v
                cur[C.plane_tab[g, e, 2], f] = np.sqrt(u * u + v * v)
        _expit_slots(cur, C.stretch_tab[g], xm[0], ebits)
        bad_op, n_cl = _decode_row(i, g, P, X, cur, zero, srow, scratch)
        n_clamped[i] += n_cl
        if bad_op >= 0:
            _fence()
            _copy_row(xs, pos[i])
            return i, bad_op
        _write_row(xs, rowbuf, flat, i * row_size, (i * row_size + odd0) % 2 == 1)
    _fence()
    return -1, -1


@numba.njit(cache=True, nogil=True, error_model="numpy")
def decode_rows(P: Any, X: Any, c_all: NDArray[np.float64], s_all: NDArray[np.float64],
                pos: NDArray[np.float64], n_clamped: NDArray[np.int64]) -> tuple[int, int]:
    """The decode program of every row from curves computed in Python (coefficients
    from a :class:`motionreg.model.CoefficientSource` other than the regression).

    Parameters
    ----------
    P, X
        As for :func:`predict_rows`.
    c_all : ndarray, shape (n, n_slots, n_t)
        Every predicted curve on ``X.tau``; in the slots of chain stretch
        parameters, already the logistic of the curve.
    s_all : ndarray, shape (n, n_scalars)
        Every predicted scalar.
    pos : ndarray, shape (n, n_t, n_markers, 3)
        Output positions (m), written.
    n_clamped : ndarray of int64, shape (n,)
        Clamped frames of every row (incremented).

    Returns
    -------
    bad_row, bad_op : int
        As for :func:`predict_rows`.
    """
    n = c_all.shape[0]
    n_slots = c_all.shape[1]
    n_t = X.tau.shape[0]
    n_mk = pos.shape[2]
    cur = np.zeros((n_slots + 1, n_t))  # the last slot stays zero
    scratch = _scratch(P, n_mk, n_t)
    xs = scratch[0]
    for i in range(n):
        g = X.gidx[i]
        for mj in range(n_mk):
            if P.unwritten[g, mj]:
                xs[mj] = np.nan
        for k in range(n_slots):
            for f in range(n_t):
                cur[k, f] = c_all[i, k, f]
        bad_op, n_cl = _decode_row(i, g, P, X, cur, n_slots, s_all[i], scratch)
        n_clamped[i] += n_cl
        _copy_row(xs, pos[i])
        if bad_op >= 0:
            return i, bad_op
    return -1, -1

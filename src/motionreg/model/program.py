"""The compiled program: a fitted model's decoding as tables for the numba kernels.

:func:`compile_program` translates the decode order of a :class:`~.layout.Layout`
into integer tables, one row per operation (codes and columns in
:mod:`motionreg.codes`), the chains' node tables concatenated, and which steps
each group runs (:class:`ProgramTables`). :func:`curve_tables` adds, per number
of frames, what the fused row kernel needs to make curves from design rows
(:class:`CurveTables`); :class:`RowInputs` carries a prediction's rows. The
three named tuples are what :func:`motionreg.kernels.program.predict_rows` and
``decode_rows`` take (numba reads their fields by name).

Nothing here imports numba: the tables are built by numpy.

Examples
--------
>>> from motionreg import codes
>>> from motionreg.model.program import ProgramTables
>>> "ops" in ProgramTables._fields and codes.N_PROG == 19
True
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any, NamedTuple

import numpy as np
from numpy.typing import NDArray

from .. import codes, trajectory
from ..basis import BSplineBasis
from ..body import BodySpec, ChainSpec
from ..errors import PredictorError
from ..stretchpivot import FOLD_RTOL, REACH_RTOL, Chain
from .encoding import TRAJ_CURVES, XYZ, link_key, ratio_name
from .layout import Layout, step_id
from .local import KernelLocal, Partition, SubModel

__all__ = ["CurveTables", "Program", "ProgramTables", "RowInputs", "compile_program",
           "curve_tables", "given_extra", "scalar_bounds"]

FloatArray = NDArray[np.float64]
I64 = NDArray[np.int64]


class ProgramTables(NamedTuple):
    """The decode program as the kernels read it.

    Attributes
    ----------
    ops : ndarray of int64, shape (n_ops, codes.N_PROG)
        One row per operation, columns ``codes.PROG_*``, executed in order.
    group_live : ndarray of bool, shape (n_groups, n_steps)
        Which steps each fitted group runs.
    unwritten : ndarray of bool, shape (n_groups, n_markers)
        Markers no step of the group writes (NaN in the output).
    chain_nodes, chain_node_off, chain_markers, chain_marker_off, chain_links, chain_link_off,
    chain_params, chain_param_off : ndarray of int64
        The chains concatenated: node tables (rows ``chain_node_off[c]:[c + 1]``),
        body marker of every chain marker, link-length column of every link,
        curve slot of every parameter (``*_off`` delimit chain ``c``).
    u0, f0 : ndarray, shape (3,)
        Unit up and horizontal forward of the body.
    blend_lo, blend_hi : float
        ``trajectory.VERTICAL_BLEND_DEG`` (deg).
    min_reach : float
        ``trajectory.MIN_REACH`` (m).
    reach_rtol, fold_rtol : float
        ``stretchpivot.REACH_RTOL`` and ``FOLD_RTOL``.
    chain_ratio : ndarray of int64, shape (n_groups, n_chain_links)
        Per group, the curve slot of the length ratio of every chain link (in
        ``chain_links`` order), or -1: a constant (rigid) link.
    ratio_lo, ratio_hi : ndarray, shape (n_groups, n_chain_links)
        The bounds every predicted ratio is clipped to (the training range).

    Examples
    --------
    >>> import warnings; warnings.simplefilter("ignore")
    >>> from motionreg.model import MotionModel
    >>> from motionreg.synth import make_box_lifts
    >>> data = make_box_lifts(3, 3, seed=0, progress=False)
    >>> model = MotionModel("box-lift-23", formula="stature_m + target_z", shrinkage=0.0,
    ...                     hand_curves="polar").fit(data, progress=False)
    >>> P = model.program_.tables
    >>> P.ops.shape[1] == codes.N_PROG, P.group_live.shape[0]  # 4 lift phases
    (True, 4)
    """

    ops: I64
    group_live: NDArray[np.bool_]
    unwritten: NDArray[np.bool_]
    chain_nodes: I64
    chain_node_off: I64
    chain_markers: I64
    chain_marker_off: I64
    chain_links: I64
    chain_link_off: I64
    chain_params: I64
    chain_param_off: I64
    u0: FloatArray
    f0: FloatArray
    blend_lo: float
    blend_hi: float
    min_reach: float
    reach_rtol: float
    fold_rtol: float
    chain_ratio: I64
    ratio_lo: FloatArray
    ratio_hi: FloatArray


class CurveTables(NamedTuple):
    """What the fused row kernel needs to make a row's curves, for one number of frames.

    Attributes
    ----------
    coef : ndarray, shape (n_groups, q, n_coef)
        B-spline coefficients of every curve, sub-models stacked like the design rows.
    curve_tab : ndarray of int64, shape (n_groups, n_entries, 3)
        Per group, its curves as ``(slot, basis, first coefficient column)``; -1 ends.
    psi_t : ndarray, shape (n_bases, n_basis_max, n_t)
        B-spline basis functions on the time grid (zero-padded to a multiple of 8).
    plane_tab : ndarray of int64, shape (n_groups, n_plane, 5)
        ``(x1, x2, r, cos, sin)`` slots of "plane" hand curves (-1 ends).
    stretch_tab : ndarray of int64, shape (n_groups, n_stretch)
        Slots that take the logistic (chain stretch parameters; -1 ends).
    scoef : ndarray, shape (n_groups, q, n_scalars)
        Coefficients of every scalar, each in its slot's column.
    dur_slot : int
        The scalar slot of the log duration.
    n_slots : int
        Number of curve slots.
    slo, shi : ndarray, shape (n_groups, n_scalars)
        The bounds every predicted scalar is clipped to (the group's training
        range; infinite: none).

    Examples
    --------
    >>> import warnings; warnings.simplefilter("ignore")
    >>> from motionreg.model import MotionModel
    >>> from motionreg.synth import make_box_lifts
    >>> data = make_box_lifts(3, 3, seed=0, progress=False)
    >>> model = MotionModel("box-lift-23", formula="stature_m + target_z", shrinkage=0.0,
    ...                     hand_curves="polar").fit(data, progress=False)
    >>> C = model.prediction_cache_.curve_tables(20)
    >>> C.psi_t.shape[2], C.psi_t.shape[1] % 8  # frames; basis padded to a multiple of 8
    (20, 0)
    """

    coef: FloatArray
    curve_tab: I64
    psi_t: FloatArray
    plane_tab: I64
    stretch_tab: I64
    scoef: FloatArray
    dur_slot: int
    n_slots: int
    slo: FloatArray
    shi: FloatArray


class RowInputs(NamedTuple):
    """The rows of one prediction as the kernels read them.

    Attributes
    ----------
    gidx : ndarray of int64, shape (n,)
        Group of each row (an index into the program's groups).
    lengths : ndarray, shape (n, n_link_columns)
        Predicted segment lengths (m).
    anchor, start, target : ndarray, shape (n, 3)
        The anchor's first position and the primary's start and target (m).
    given : ndarray, shape (n, 2 n_traj, 3)
        Given starts and targets of secondary trajectories (NaN: predicted).
    extra : ndarray, shape (n, n_extra)
        Given attachment lengths (m).
    tau : ndarray, shape (n_t,)
        Normalised times.

    Examples
    --------
    >>> RowInputs._fields[:3]
    ('gidx', 'lengths', 'anchor')
    """

    gidx: I64
    lengths: FloatArray
    anchor: FloatArray
    start: FloatArray
    target: FloatArray
    given: FloatArray
    extra: FloatArray
    tau: FloatArray


@dataclass
class Program:
    """A compiled program and what Python needs around it.

    Attributes
    ----------
    tables : ProgramTables
    group_names : list of str
        The fitted groups, in the order of the tables' group rows.
    extra_cols : list of str
        Input columns of given attachment lengths (``RowInputs.extra``).
    given_cols : list of tuple of str
        Input columns of secondary trajectory ends (``RowInputs.given``).
    stretch_slots : ndarray of intp
        Curve slots of all chains' stretch parameters.
    group_pos : dict of str to int
        The row of every group in the tables.

    Examples
    --------
    >>> import warnings; warnings.simplefilter("ignore")
    >>> from motionreg.model import MotionModel
    >>> from motionreg.synth import make_box_lifts
    >>> data = make_box_lifts(3, 3, seed=0, progress=False)
    >>> model = MotionModel("box-lift-23", formula="stature_m + target_z", shrinkage=0.0,
    ...                     hand_curves="polar").fit(data, progress=False)
    >>> prog = model.program_
    >>> prog.group_names == list(model.submodels_), prog.group_pos["to_shelf"]
    (True, 3)
    """

    tables: ProgramTables
    group_names: list[str]
    extra_cols: list[str]
    given_cols: list[tuple[str, ...]]
    stretch_slots: NDArray[np.intp]
    group_pos: dict[str, int]


def compile_program(body: BodySpec, chains: Mapping[str, Chain], link_keys: Sequence[str],
                    layout: Layout, group_names: Sequence[str],
                    ratio_range: Mapping[str, Mapping[str, tuple[float, float]]] | None = None
                    ) -> Program:
    """Translate the decode order of the fitted groups into integer tables.

    Parameters
    ----------
    body : BodySpec
    chains : mapping of str to Chain
        The body's chains by name.
    link_keys : sequence of str
        Column of every link in the predicted lengths.
    layout : Layout
    group_names : sequence of str
        The fitted groups.
    ratio_range : mapping, optional
        Per group, the (min, max) of every link ratio curve it predicts
        (``MotionModel.ratio_range_``); links without one are rigid.

    Returns
    -------
    Program

    Examples
    --------
    >>> import warnings; warnings.simplefilter("ignore")
    >>> from motionreg.model import MotionModel
    >>> from motionreg.synth import make_box_lifts
    >>> data = make_box_lifts(3, 3, seed=0, progress=False)
    >>> model = MotionModel("box-lift-23", formula="stature_m + target_z", shrinkage=0.0,
    ...                     hand_curves="polar").fit(data, progress=False)
    >>> prog = compile_program(model.body_, model.chains_, model.link_keys_, model.layout_,
    ...                        list(model.submodels_))
    >>> ops = prog.tables.ops
    >>> int((ops[:, codes.PROG_OP] == codes.OP_CHAIN).sum()) == sum(
    ...     s.kind == "chain" for s in model.layout_.order)  # one operation per chain step
    True
    """
    midx = layout.midx
    cidx, sidx = layout.curve_index, layout.scalar_index
    link_col = {k: j for j, k in enumerate(link_keys)}
    step_ids = [step_id(st) for st in layout.order]
    step_of = {sid: j for j, sid in enumerate(step_ids)}
    group_live = np.zeros((len(group_names), len(step_ids)), dtype=np.bool_)
    for g, gk in enumerate(group_names):
        for st in layout.plans[gk]:
            group_live[g, step_of[step_id(st)]] = True
    ops: list[list[int]] = []
    extra_cols: list[str] = []
    given_cols: list[tuple[str, ...]] = []
    traj_markers: list[str] = []
    nodes: list[I64] = []
    markers: list[int] = []
    links: list[int] = []
    params: list[int] = []
    stretch: list[bool] = []
    offs: dict[str, list[int]] = {"node": [0], "marker": [0], "link": [0], "param": [0]}

    def row(op: int, step: int, marker: int = -1, ref: int = -1,
            curves: Sequence[str] = (), scal: Sequence[str] = (), length: int = -1,
            extra: int = -1, given: int = -1, chain: int = -1, clamp: int = 0) -> None:
        r = [-1] * codes.N_PROG
        r[codes.PROG_OP], r[codes.PROG_STEP], r[codes.PROG_MARKER], r[codes.PROG_REF] = (
            op, step, marker, ref)
        r[codes.PROG_LEN], r[codes.PROG_EXTRA], r[codes.PROG_GIVEN] = length, extra, given
        r[codes.PROG_CHAIN], r[codes.PROG_CLAMP] = chain, clamp
        for j, nm in enumerate(curves):
            r[codes.PROG_C0 + j] = cidx[nm]
        for j, nm in enumerate(scal):
            r[codes.PROG_S0 + j] = sidx[nm]
        ops.append(r)

    for k, st in enumerate(layout.order):
        if st.kind == "anchor":
            if body.anchor_motion == "cartesian":
                row(codes.OP_ANCHOR_CARTESIAN, k, midx[body.anchor],
                    curves=[f"{body.anchor}.d{a}" for a in XYZ])
            else:
                row(codes.OP_ANCHOR_FIXED, k, midx[body.anchor])
        elif st.kind == "primary":
            row(codes.OP_PRIMARY, k, midx[body.primary],
                curves=[f"{body.primary}.{c}" for c in TRAJ_CURVES])
        elif st.kind == "trajectory":
            m = st.spec.marker
            if m not in traj_markers:
                traj_markers.append(m)
                given_cols += [tuple(f"{m}_{e}_{a}" for a in XYZ) for e in ("start", "target")]
            row(codes.OP_TRAJECTORY, k, midx[m], midx[st.spec.relative_to],
                curves=[f"{m}.{c}" for c in TRAJ_CURVES],
                scal=[f"{m}.{end}_d{a}" for end in ("start", "end") for a in XYZ],
                given=traj_markers.index(m))
        elif st.kind == "cartesian":
            row(codes.OP_CARTESIAN, k, midx[st.spec.marker], midx[st.spec.relative_to],
                curves=[f"{st.spec.marker}.{a}" for a in XYZ])
        elif st.kind == "attachment":
            m = st.spec.marker
            if st.spec.length_column is not None:
                if st.spec.length_column not in extra_cols:
                    extra_cols.append(st.spec.length_column)
                row(codes.OP_ATTACHMENT, k, midx[m], midx[st.spec.to],
                    curves=[f"{m}.u{a}" for a in XYZ],
                    extra=extra_cols.index(st.spec.length_column))
            else:
                row(codes.OP_ATTACHMENT, k, midx[m], midx[st.spec.to],
                    curves=[f"{m}.u{a}" for a in XYZ], scal=[f"{m}.length"])
        elif st.kind == "chain":
            spec: ChainSpec = st.spec
            ch = chains[spec.name]
            nodes.append(np.asarray(ch.node_table, dtype=np.int64))
            markers.extend(midx[mk] for mk in spec.markers)
            links.extend(link_col[link_key(lk)] for lk in spec.links)
            params.extend(cidx[f"{spec.name}:{p}"] for p in ch.param_names)
            stretch.extend(bool(x) for x in np.asarray(ch.stretch_mask))
            offs["node"].append(offs["node"][-1] + len(ch.node_table))
            offs["marker"].append(len(markers))
            offs["link"].append(len(links))
            offs["param"].append(len(params))
            row(codes.OP_CHAIN, k, chain=len(nodes) - 1, clamp=int(spec.clamp))
        elif st.kind == "open":
            for a_m, b_m in st.spec.links:
                row(codes.OP_OPEN, k, midx[b_m], midx[a_m], curves=[f"{b_m}.d{a}" for a in XYZ],
                    length=link_col[link_key((a_m, b_m))])
    u0, f0 = trajectory.up_forward(body.up, body.forward)
    i64 = np.int64
    ops_arr = np.array(ops, dtype=i64).reshape(-1, codes.N_PROG)
    # markers that no step of a group writes (NaN, as the step path leaves them unset)
    unwritten = np.ones((len(group_names), len(body.markers)), dtype=np.bool_)
    for g in range(len(group_names)):
        for r in ops_arr[group_live[g, ops_arr[:, codes.PROG_STEP]]]:
            if r[codes.PROG_OP] == codes.OP_CHAIN:
                chain_spec = layout.order[int(r[codes.PROG_STEP])].spec
                unwritten[g, [midx[m] for m in chain_spec.markers]] = False
            else:
                unwritten[g, int(r[codes.PROG_MARKER])] = False
    tables = ProgramTables(
        ops=ops_arr, group_live=group_live, unwritten=unwritten,
        chain_nodes=(np.concatenate(nodes) if nodes else np.zeros((0, codes.N_NODE), dtype=i64)),
        chain_node_off=np.array(offs["node"], dtype=i64),
        chain_markers=np.array(markers, dtype=i64),
        chain_marker_off=np.array(offs["marker"], dtype=i64),
        chain_links=np.array(links, dtype=i64), chain_link_off=np.array(offs["link"], dtype=i64),
        chain_params=np.array(params, dtype=i64),
        chain_param_off=np.array(offs["param"], dtype=i64), u0=u0, f0=f0,
        blend_lo=float(trajectory.VERTICAL_BLEND_DEG[0]),
        blend_hi=float(trajectory.VERTICAL_BLEND_DEG[1]), min_reach=trajectory.MIN_REACH,
        reach_rtol=REACH_RTOL, fold_rtol=FOLD_RTOL,
        chain_ratio=np.zeros((0, 0), dtype=i64), ratio_lo=np.zeros((0, 0)),
        ratio_hi=np.zeros((0, 0)))
    # per group, the ratio curve slot and bounds of every chain link (-1: rigid)
    ratio_range = ratio_range or {}
    chain_ratio = np.full((len(group_names), max(1, len(links))), -1, dtype=i64)
    ratio_lo = np.ones((len(group_names), max(1, len(links))))
    ratio_hi = np.ones((len(group_names), max(1, len(links))))
    key_of = list(link_keys)
    for g, gk in enumerate(group_names):
        for j, col in enumerate(links):
            nm = ratio_name(key_of[col])
            if nm in ratio_range.get(gk, {}):
                chain_ratio[g, j] = cidx[nm]
                ratio_lo[g, j], ratio_hi[g, j] = ratio_range[gk][nm]
    tables = tables._replace(chain_ratio=chain_ratio, ratio_lo=ratio_lo, ratio_hi=ratio_hi)
    stretch_slots = np.unique(np.array(params, dtype=np.intp)[np.array(stretch, bool)]
                              if params else np.zeros(0, np.intp))
    return Program(tables, list(group_names), extra_cols, given_cols, stretch_slots,
                   {gk: j for j, gk in enumerate(group_names)})


def curve_tables(program: Program, layout: Layout, submodels: Mapping[str, list[SubModel]],
                 local: Partition | KernelLocal | None,
                 psis: Mapping[BSplineBasis, FloatArray],
                 scalar_range: Mapping[str, Mapping[str, tuple[float, float]]] | None = None
                 ) -> CurveTables:
    """The coefficient, curve and basis tables of the fused kernel for one frame count.

    ``psis``: every basis evaluated on the time grid, (m_b, n_t);
    ``scalar_range``: per group, the bounds of its scalars (none: unbounded).

    Examples
    --------
    >>> import warnings; warnings.simplefilter("ignore")
    >>> from motionreg.model import MotionModel
    >>> from motionreg.synth import make_box_lifts
    >>> data = make_box_lifts(3, 3, seed=0, progress=False)
    >>> model = MotionModel("box-lift-23", formula="stature_m + target_z", shrinkage=0.0,
    ...                     hand_curves="polar").fit(data, progress=False)
    >>> C = curve_tables(model.program_, model.layout_, model.submodels_, None,
    ...                  model.prediction_cache_.basis(10))
    >>> C.coef.shape[0], C.dur_slot == model.layout_.scalar_index["log_duration"]
    (4, True)
    """
    names = program.group_names
    cidx = layout.curve_index
    bases = list(psis)
    b_of = {b: j for j, b in enumerate(bases)}
    n_t = next(iter(psis.values())).shape[1]
    nb_max = -(-max(psis[b].shape[0] for b in bases) // 8) * 8  # multiple of 8
    psi_t = np.zeros((len(bases), nb_max, n_t))
    for b, j in b_of.items():
        psi_t[j, :psis[b].shape[0]] = psis[b]
    stacks = [np.vstack([sm.reg.coef_ for sm in submodels[gk]]) for gk in names]
    q = max(c.shape[0] for c in stacks)
    n_coef = max(c.shape[1] for c in stacks)
    coef = np.zeros((len(names), q, n_coef))
    # scalars: each in its slot's column (kernel-local fits weight NaN-free coefficients,
    # as group_coefficients does)
    scoef = np.zeros((len(names), q, len(layout.scalar_index)))
    kernel_local = isinstance(local, KernelLocal)
    for g, gk in enumerate(names):
        sc = np.vstack([np.nan_to_num(sm.scalar_coef) if kernel_local else sm.scalar_coef
                        for sm in submodels[gk]])
        scoef[g, :sc.shape[0], layout.scalar_slots[gk]] = sc.T
    curves: list[list[tuple[int, int, int]]] = []
    stretch = {int(k) for k in program.stretch_slots}
    for g, gk in enumerate(names):
        coef[g, :stacks[g].shape[0], :stacks[g].shape[1]] = stacks[g]
        reg = submodels[gk][0].reg
        names_g = submodels[gk][0].curve_names
        curves.append([(cidx[names_g[k]], b_of[b], reg.coef_slices_[k].start)
                       for k, b in enumerate(reg.bases_)])
    n_e = max(len(c) for c in curves) + 1
    curve_tab = np.full((len(names), n_e, 3), -1, dtype=np.int64)
    n_pl = max([len(layout.plane_slots.get(gk, ())) for gk in names]) + 1
    plane_tab = np.full((len(names), n_pl, 5), -1, dtype=np.int64)
    stretch_rows = []
    for g, gk in enumerate(names):
        curve_tab[g, :len(curves[g])] = curves[g]
        for e, sl in enumerate(layout.plane_slots.get(gk, ())):
            plane_tab[g, e] = sl
        stretch_rows.append(sorted({c[0] for c in curves[g]} & stretch))
    stretch_tab = np.full((len(names), max(len(r) for r in stretch_rows) + 1), -1,
                          dtype=np.int64)
    for g, r in enumerate(stretch_rows):
        stretch_tab[g, :len(r)] = r
    slo, shi = scalar_bounds(layout, names, scalar_range)
    return CurveTables(coef=coef, curve_tab=curve_tab, psi_t=psi_t, plane_tab=plane_tab,
                       stretch_tab=stretch_tab, scoef=scoef,
                       dur_slot=layout.scalar_index["log_duration"], n_slots=len(cidx),
                       slo=slo, shi=shi)


def scalar_bounds(layout: Layout, group_names: Sequence[str],
                  scalar_range: Mapping[str, Mapping[str, tuple[float, float]]] | None
                  ) -> tuple[FloatArray, FloatArray]:
    """Per group and scalar slot, the (lo, hi) every predicted scalar is clipped to.

    Scalars without a recorded range (and models saved before ranges were
    recorded) are unbounded (``-inf, inf``).

    Examples
    --------
    >>> import warnings; warnings.simplefilter("ignore")
    >>> from motionreg.model import MotionModel
    >>> from motionreg.synth import make_box_lifts
    >>> data = make_box_lifts(3, 3, seed=0, progress=False)
    >>> model = MotionModel("box-lift-23", formula="stature_m + target_z", shrinkage=0.0,
    ...                     hand_curves="polar").fit(data, progress=False)
    >>> lo, hi = scalar_bounds(model.layout_, list(model.submodels_), model.scalar_range_)
    >>> d = model.layout_.scalar_index["log_duration"]
    >>> bool((lo[:, d] < hi[:, d]).all() and np.isfinite(lo[:, d]).all())
    True
    """
    n_s = max(1, len(layout.scalar_index))
    slo = np.full((len(group_names), n_s), -np.inf)
    shi = np.full((len(group_names), n_s), np.inf)
    for g, gk in enumerate(group_names):
        for nm, (lo, hi) in (scalar_range or {}).get(gk, {}).items():
            if nm in layout.scalar_index:
                slo[g, layout.scalar_index[nm]] = lo
                shi[g, layout.scalar_index[nm]] = hi
    return slo, shi


def given_extra(program: Program, layout: Layout, cols: Mapping[str, NDArray[Any]], n: int,
                used: NDArray[np.bool_]) -> tuple[FloatArray, FloatArray]:
    """The given attachment lengths (n, n_extra) and secondary ends (n, 2 T, 3) of the rows.

    A length column that a step of the rows (``used``) needs and the table
    lacks is an error; secondary ends without columns are NaN (predicted).

    Examples
    --------
    >>> import warnings; warnings.simplefilter("ignore")
    >>> from motionreg.model import MotionModel
    >>> from motionreg.synth import make_box_lifts
    >>> data = make_box_lifts(3, 3, seed=0, progress=False)
    >>> model = MotionModel("box-lift-23", formula="stature_m + target_z", shrinkage=0.0,
    ...                     hand_curves="polar").fit(data, progress=False)
    >>> cols = {"box_width_m": np.array([0.3, 0.4])}
    >>> used = np.ones(model.program_.tables.group_live.shape[1], dtype=bool)
    >>> extra, given = given_extra(model.program_, model.layout_, cols, 2, used)
    >>> extra[:, 0].tolist(), bool(np.isnan(given).all())  # box widths; no given hand ends
    ([0.3, 0.4], True)
    """
    extra = np.full((n, max(1, len(program.extra_cols))), np.nan)
    ops = program.tables.ops
    for j, c in enumerate(program.extra_cols):
        if c in cols:
            extra[:, j] = np.asarray(cols[c], dtype=float)
        else:
            for r in ops[(ops[:, codes.PROG_EXTRA] == j) & used[ops[:, codes.PROG_STEP]]]:
                s = layout.order[int(r[codes.PROG_STEP])]
                raise PredictorError(f"prediction inputs lack column {c!r} (the length "
                                     f"of attachment {s.spec.marker} to {s.spec.to})")
    given = np.full((n, max(1, len(program.given_cols)), 3), np.nan)
    for j, names in enumerate(program.given_cols):
        if all(c in cols for c in names):
            for a, c in enumerate(names):
                given[:, j, a] = np.asarray(cols[c], dtype=float)
    return extra, given

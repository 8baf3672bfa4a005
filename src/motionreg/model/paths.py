"""The prediction paths: a checked table of rows to positions, fused or in chunks.

- :func:`predict_fused`: with the compiled backend and the regression's own
  coefficients, one kernel call (per thread) does coefficients, curves and
  decoding row by row (:func:`motionreg.kernels.program.predict_rows`);
- :func:`predict_chunked`: chunks of rows get every curve in numpy (from the
  regression, the local fits, or a :class:`~.estimator.CoefficientSource`),
  then are decoded by the compiled program (:func:`_decode_compiled`) or by the
  numpy reference (:func:`motionreg.model.reference.decode_steps`).

All give the same positions to rounding. :class:`PredictionCache` keeps what
depends only on the number of frames (basis matrices, coefficient-times-basis
maps, the fused kernel's tables).

Examples
--------
>>> from motionreg.model.paths import PredictionCache
>>> PredictionCache.__init__.__doc__.split(".")[0]
'An empty cache for one fitted model'
"""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from .. import kernels, trajectory
from ..basis import BSplineBasis
from ..body import ChainSpec
from ..codes import PROG_STEP
from ..errors import PredictorError
from ..stretchpivot import expit
from .encoding import link_key
from .inputs import Rows
from .local import group_coefficients, local_design
from .program import CurveTables, RowInputs, curve_tables, given_extra
from .reference import Columns, check_reach, decode_steps

if TYPE_CHECKING:
    from .estimator import CoefficientSource, MotionModel

__all__ = ["Prediction", "PredictionCache", "predict_chunked", "predict_fused"]

FloatArray = NDArray[np.float64]
#: positions (n, n_t, n_markers, 3) m, durations (n,) s, and the info dict (``n_clamped``,
#: ``n_scalar_clipped`` (n,), ``link_lengths`` (n, n_t, n_links))
Prediction = tuple[FloatArray, FloatArray, dict[str, NDArray[Any]]]


class PredictionCache:
    """What prediction reuses per number of frames, for one fitted model (bounded).

    Parameters
    ----------
    model : MotionModel
        Fitted; the cache reads its sub-models, layout, program and local model.

    Examples
    --------
    >>> import warnings; warnings.simplefilter("ignore")
    >>> from motionreg.model import MotionModel
    >>> from motionreg.synth import make_box_lifts
    >>> data = make_box_lifts(3, 3, seed=0, progress=False)
    >>> model = MotionModel("box-lift-23", formula="stature_m + target_z", shrinkage=0.0,
    ...                     hand_curves="polar").fit(data, progress=False)
    >>> cache = model.prediction_cache_
    >>> cache.basis(20) is cache.basis(20)  # computed once per number of frames
    True
    >>> maps = cache.curve_maps(20)
    >>> sorted(maps) == sorted(model.submodels_)
    True
    """

    def __init__(self, model: MotionModel) -> None:
        """An empty cache for one fitted model."""
        self._model = model
        self._psi: dict[int, dict[BSplineBasis, FloatArray]] = {}
        self._maps: dict[int, dict[str, FloatArray]] = {}
        self._tables: dict[int, CurveTables] = {}

    def basis(self, n_t: int) -> dict[BSplineBasis, FloatArray]:
        """Every basis of the model evaluated on ``n_t`` equally spaced times, (m_b, n_t)."""
        if n_t not in self._psi:
            t = np.linspace(0.0, 1.0, n_t)
            mats: dict[BSplineBasis, FloatArray] = {}
            for subs in self._model.submodels_.values():
                for b in subs[0].reg.bases_:
                    if b not in mats:
                        mats[b] = np.ascontiguousarray(b.evaluate(t).T)  # (m, n_t)
            if len(self._psi) > 16:
                self._psi.clear()
            self._psi[n_t] = mats
        return self._psi[n_t]

    def curve_maps(self, n_t: int) -> dict[str, FloatArray]:
        """Per group, coefficients times basis: (p, n_curve_slots * n_t).

        ``_design_rows @ map`` gives every curve of the group on the time grid,
        in the layout's curve slots (other groups' slots zero).
        """
        if n_t not in self._maps:
            m = self._model
            psis = self.basis(n_t)
            n_slots = len(m.layout_.curve_index)
            maps: dict[str, FloatArray] = {}
            for gk, subs in m.submodels_.items():
                coef = subs[0].reg.coef_
                m3 = np.zeros((coef.shape[0], n_slots, n_t))
                for (basis, sel_cols, slots) in m.layout_.curve_blocks[gk]:
                    m3[:, slots] = coef[:, sel_cols] @ psis[basis]  # (p, K_b, n_t)
                maps[gk] = np.ascontiguousarray(m3.reshape(coef.shape[0], -1))
            if len(self._maps) > 4:
                self._maps.clear()
            self._maps[n_t] = maps
        return self._maps[n_t]

    def curve_tables(self, n_t: int) -> CurveTables:
        """The fused kernel's coefficient, curve and basis tables for ``n_t`` frames."""
        if n_t not in self._tables:
            m = self._model
            if len(self._tables) > 4:
                self._tables.clear()
            self._tables[n_t] = curve_tables(m.program_, m.layout_, m.submodels_, m.local,
                                             self.basis(n_t), m.scalar_range_)
        return self._tables[n_t]


def predict_chunked(model: MotionModel, inp: Rows, t: FloatArray, *, chunk_size: int,
                    n_jobs: int, out: FloatArray | None, compiled: bool,
                    coefficients: CoefficientSource | None,
                    known: FloatArray | None = None) -> Prediction:
    """Every row by :func:`_predict_chunk`, ``chunk_size`` rows at a time, on ``n_jobs`` threads.

    Examples
    --------
    >>> import warnings; warnings.simplefilter("ignore")
    >>> from motionreg.model import MotionModel
    >>> from motionreg.synth import make_box_lifts
    >>> data = make_box_lifts(3, 3, seed=0, progress=False)
    >>> model = MotionModel("box-lift-23", formula="stature_m + target_z", shrinkage=0.0,
    ...                     hand_curves="polar").fit(data, progress=False)
    >>> from motionreg.model.inputs import prepare
    >>> table = model.inputs_from_dataset(data).iloc[:3]
    >>> rows = prepare(table, body=model.body_, layout=model.layout_,
    ...                bounds={b.column: b for b in model.body_.predictors}, ranges=model.ranges_)
    >>> t = np.linspace(0.0, 1.0, 20)
    >>> pos, dur, info = predict_chunked(model, rows, t, chunk_size=2, n_jobs=1, out=None,
    ...                                  compiled=False, coefficients=None)
    >>> ref = model.predict_positions(table, n_frames=20, backend="numpy")[0]
    >>> pos.shape, bool(np.allclose(pos, ref, rtol=0, atol=1e-12))  # chunks of 2 rows
    ((3, 20, 23, 3), True)
    """
    n = inp.n
    n_t = t.size
    pos = np.empty((n, n_t, len(model.body_.markers), 3)) if out is None else out
    duration = np.empty(n)
    n_clamped = np.zeros(n, dtype=np.int64)
    n_sclip = np.zeros(n, dtype=np.int64)
    # per-frame lengths only when some group has link curves (else a broadcast view)
    nominal = np.empty((n, len(model.link_keys_)))
    link_len = np.empty((n, n_t, len(model.link_keys_))) if _any_curves(model) else None
    step = max(1, chunk_size)

    def run(starts: range) -> None:
        for c0 in starts:
            sl = slice(c0, min(n, c0 + step))
            _predict_chunk(model, inp, sl, t, pos[sl], duration[sl], n_clamped[sl], compiled,
                          coefficients, None if known is None else known[sl], n_sclip[sl],
                          nominal[sl], None if link_len is None else link_len[sl])

    starts = range(0, n, step)
    workers = min(len(starts), (os.cpu_count() or 1) if n_jobs == -1 else n_jobs)
    if workers <= 1:
        run(starts)
    else:
        from concurrent.futures import ThreadPoolExecutor

        model.prediction_cache_.curve_maps(n_t)  # fill the caches before threads share them
        per = -(-len(starts) // workers)
        with ThreadPoolExecutor(max_workers=workers) as pool:
            futures = [pool.submit(run, starts[k * per:(k + 1) * per]) for k in range(workers)]
            for f in futures:
                f.result()  # re-raises a worker's error (e.g. an unreachable target)
    return pos, duration, _info(model, n_clamped, n_sclip, nominal, link_len, n_t)


def _any_curves(model: MotionModel) -> bool:
    """Some group of the model has link ratio curves (per-frame lengths)."""
    return any(bool(r) for r in model.ratio_range_.values())


def _info(model: MotionModel, n_clamped: NDArray[np.int64], n_sclip: NDArray[np.int64],
          nominal: FloatArray, link_len: FloatArray | None, n_t: int
          ) -> dict[str, NDArray[Any]]:
    """The info dict of a prediction: clamp counts, clipped scalars, per-frame link lengths
    (the body's links, in ``body.links`` order; without link curves a read-only broadcast
    of the nominal lengths over the frames, no memory)."""
    cols = [model.link_keys_.index(link_key(lk)) for lk in model.body_.links]
    if link_len is None:
        ll = np.broadcast_to(nominal[:, None, cols], (nominal.shape[0], n_t, len(cols)))
    else:
        ll = link_len[..., cols]
    return {"n_clamped": n_clamped, "n_scalar_clipped": n_sclip, "link_lengths": ll}


def predict_fused(model: MotionModel, inp: Rows, t: FloatArray, n_jobs: int,
                  out: FloatArray | None = None, known: FloatArray | None = None) -> Prediction:
    """All rows by :func:`motionreg.kernels.program.predict_rows`.

    The design rows, scalars and segment lengths are computed for the whole
    table in numpy; the kernel does the rest one row at a time.

    Examples
    --------
    >>> import warnings; warnings.simplefilter("ignore")
    >>> from motionreg.model import MotionModel
    >>> from motionreg.synth import make_box_lifts
    >>> data = make_box_lifts(3, 3, seed=0, progress=False)
    >>> model = MotionModel("box-lift-23", formula="stature_m + target_z", shrinkage=0.0,
    ...                     hand_curves="polar").fit(data, progress=False)
    >>> from motionreg.model.inputs import prepare
    >>> table = model.inputs_from_dataset(data).iloc[:3]
    >>> rows = prepare(table, body=model.body_, layout=model.layout_,
    ...                bounds={b.column: b for b in model.body_.predictors}, ranges=model.ranges_)
    >>> t = np.linspace(0.0, 1.0, 20)
    >>> pos, dur, info = predict_fused(model, rows, t, n_jobs=1)  # compiles on first use
    >>> ref = model.predict_positions(table, n_frames=20, backend="numpy")[0]
    >>> bool(np.allclose(pos, ref, rtol=0, atol=1e-12))  # the numpy reference, to rounding
    True
    """
    prog = model.program_
    n, n_t = inp.n, t.size
    tables = model.prediction_cache_.curve_tables(n_t)
    groups, gidx, derived = inp.groups, inp.gidx, inp.derived
    q = tables.coef.shape[1]
    if model.local is None and model.layout_.shared_design:
        z = np.ascontiguousarray(_design_rows(model, groups[0], derived))  # every row
    else:
        z = np.zeros((n, q))
        for g, gk in enumerate(groups):
            sel: Any = np.flatnonzero(gidx == g) if len(groups) > 1 else slice(None)
            sub = {k: v[sel] for k, v in derived.items()} if len(groups) > 1 else derived
            zg = local_design(model.submodels_[gk], model.local, _design_rows(model, gk, sub),
                              sub, model.centres_.get(gk), model.bandwidth_.get(gk, 0.0))[0]
            z[sel, :zg.shape[1]] = zg
    nominal = _predicted_lengths(model, derived, n, known)
    rows_in = _row_inputs(model, groups, gidx, nominal, inp.cols, inp.anchor, inp.start,
                          inp.target, t)
    # what the kernel does not return: the clipped scalars and the per-frame lengths
    n_sclip = np.zeros(n, dtype=np.int64)
    curves = _any_curves(model)
    link_len = np.empty((n, n_t, len(model.link_keys_))) if curves else None
    if link_len is not None:
        link_len[:] = nominal[:, None, :]
    for g, gk in enumerate(groups):
        rows = np.flatnonzero(gidx == g)
        if rows.size == 0:
            continue
        gp = prog.group_pos[gk]
        z_g = z[rows]
        s_g = z_g @ tables.scoef[gp]
        n_sclip[rows] = ((s_g < tables.slo[gp]) | (s_g > tables.shi[gp])).sum(axis=1)
        ratios = model.ratio_range_.get(gk, {})
        if ratios and link_len is not None:
            stacked = np.vstack([sm.reg.coef_ for sm in model.submodels_[gk]])
            z_g = z_g[:, :stacked.shape[0]]
            sm0 = model.submodels_[gk][0]
            psis = model.prediction_cache_.basis(n_t)
            for k, name in enumerate(sm0.curve_names):
                if name in ratios:
                    j = model.link_keys_.index(name[:-len(".ratio")])
                    r = (z_g @ stacked[:, sm0.reg.coef_slices_[k]]) @ psis[sm0.reg.bases_[k]]
                    link_len[rows, :, j] *= np.clip(r, *ratios[name])
    pos = np.empty((n, n_t, len(model.body_.markers), 3)) if out is None else out
    odd0 = (pos.ctypes.data // 8) % 2  # the kernel streams 16-byte aligned pairs
    duration = np.empty(n)
    n_clamped = np.zeros(n, dtype=np.int64)
    args = (prog.tables, tables, rows_in, z)
    workers = max(1, min(n // 64, (os.cpu_count() or 1) if n_jobs == -1 else n_jobs))
    if workers <= 1:
        bad = [kernels.run("program", "predict_rows", *args, 0, n, pos, odd0, duration,
                           n_clamped)]
    else:
        from concurrent.futures import ThreadPoolExecutor

        edges = np.linspace(0, n, workers + 1).astype(int)
        with ThreadPoolExecutor(max_workers=workers) as pool:
            def part(w: int) -> tuple[int, int]:
                res: tuple[int, int] = kernels.run(
                    "program", "predict_rows", *args, int(edges[w]), int(edges[w + 1]),
                    pos, odd0, duration, n_clamped)
                return res

            futures = [pool.submit(part, w) for w in range(workers)]
            bad = [f.result() for f in futures]
    hit = [b for b in bad if b[0] >= 0]
    if hit:
        i, k = min(hit)
        _raise_unreachable(model, int(i), int(k), _frames(nominal, link_len, n_t), pos, 0)
    return pos, duration, _info(model, n_clamped, n_sclip, nominal, link_len, n_t)


def _frames(nominal: FloatArray, link_len: FloatArray | None, n_t: int) -> FloatArray:
    """Per-frame lengths (n, n_t, n_links): ``link_len``, or the nominal ones broadcast."""
    if link_len is not None:
        return link_len
    return np.broadcast_to(nominal[:, None, :], (nominal.shape[0], n_t, nominal.shape[1]))


def _predict_chunk(model: MotionModel, inp: Rows, sl: slice, t: FloatArray, pos: FloatArray,
                  duration: FloatArray, n_clamped: NDArray[np.int64], compiled: bool,
                  coefficients: CoefficientSource | None, known: FloatArray | None,
                  n_sclip: NDArray[np.int64], nominal_out: FloatArray,
                  link_len: FloatArray | None) -> None:
    """One chunk: every curve in numpy, then the compiled program or the reference."""
    derived = {k: v[sl] for k, v in inp.derived.items()}
    cols = {k: v[sl] for k, v in inp.cols.items()}
    groups, gidx = inp.groups, inp.gidx[sl]
    anchor, start, target = inp.anchor[sl], inp.start[sl], inp.target[sl]
    row0 = sl.start or 0
    n = len(gidx)
    n_t = t.size
    psis = model.prediction_cache_.basis(n_t)
    lay = model.layout_
    cidx, sidx = lay.curve_index, lay.scalar_index
    c_all = np.empty((n, len(cidx), n_t))
    s_all = np.empty((n, len(sidx)))
    rows_of: dict[str, NDArray[np.intp]] = {}
    # the linear regression without local fits: one product per group with the
    # coefficients times the basis (cached per frame count)
    linear = coefficients is None and model.local is None
    maps = model.prediction_cache_.curve_maps(n_t) if linear else None
    x_shared: FloatArray | None = None
    for g in np.unique(gidx):
        gk = groups[int(g)]
        rows = np.flatnonzero(gidx == g)
        rows_of[gk] = rows
        whole = rows.size == n
        sub_cols = derived if whole else {k: v[rows] for k, v in derived.items()}
        if maps is not None:
            if lay.shared_design and x_shared is None:
                x_shared = _design_rows(model, gk, derived)
            x = (x_shared if whole else x_shared[rows]) if x_shared is not None else \
                _design_rows(model, gk, sub_cols)
            block = (x @ maps[gk]).reshape(rows.size, len(cidx), n_t)
            if whole:
                c_all[:] = block
            else:
                c_all[rows] = block
            scal = x @ model.submodels_[gk][0].scalar_coef
        else:
            if coefficients is not None:
                coefs, scal = coefficients(gk, sub_cols)
            else:
                coefs, scal = group_coefficients(
                    model.submodels_[gk], model.local, _design_rows(model, gk, sub_cols),
                    sub_cols, model.centres_.get(gk), model.bandwidth_.get(gk, 0.0))
            for (basis, sel_cols, slots) in lay.curve_blocks[gk]:
                block = coefs[:, sel_cols] @ psis[basis]  # (n_g, K_b, n_t)
                if whole:
                    c_all[:, slots] = block
                else:
                    c_all[rows[:, None], slots[None, :]] = block
        for x1, x2, r, c, s_ in lay.plane_slots.get(gk, ()):
            # phi = atan2(x2, x1), r = hypot: the decoder's radial offset is x1 a1 + x2 a2
            rs: Any = slice(None) if whole else rows
            c_all[rs, c] = c_all[rs, x1]
            c_all[rs, s_] = c_all[rs, x2]
            c_all[rs, r] = np.hypot(c_all[rs, x1], c_all[rs, x2])
        slots_s = lay.scalar_slots[gk]
        if whole:
            s_all[:, slots_s] = scal
        else:
            s_all[rows[:, None], slots_s[None, :]] = scal
    lengths = _predicted_lengths(model, derived, n, known)
    nominal_out[:] = lengths
    if link_len is not None:
        link_len[:] = lengths[:, None, :]
    for gk, rows in rows_of.items():
        g_rows: Any = slice(None) if rows.size == n else rows
        # every scalar within the group's training range, counted per row
        bounds = model.scalar_range_.get(gk, {})
        for nm, (lo, hi) in bounds.items():
            k = sidx[nm]
            v = s_all[g_rows, k]
            n_sclip[g_rows] += (v < lo) | (v > hi)
            s_all[g_rows, k] = np.clip(v, lo, hi)
        # link ratio curves within their training range; lengths = nominal x ratio
        for nm, (lo, hi) in model.ratio_range_.get(gk, {}).items():
            k = cidx[nm]
            c_all[g_rows, k] = np.clip(c_all[g_rows, k], lo, hi)
            j = model.link_keys_.index(nm[:-len(".ratio")])
            assert link_len is not None
            link_len[g_rows, :, j] *= c_all[g_rows, k]
    duration[:] = np.exp(s_all[:, sidx["log_duration"]])
    if compiled:
        _decode_compiled(model, groups, gidx, c_all, s_all, lengths,
                         _frames(lengths, link_len, n_t), cols, anchor, start, target, t, pos,
                         n_clamped, row0)
        return
    varying = {nm[:-len(".ratio")] for gk in rows_of for nm in model.ratio_range_.get(gk, {})}
    length_of = {k: link_len[:, :, j] if k in varying and link_len is not None
                 else lengths[:, j]
                 for j, k in enumerate(model.link_keys_)}
    decode_steps(model.body_, model.chains_, lay, rows_of, Columns(c_all, cidx),
                 Columns(s_all, sidx), length_of, cols, anchor, start, target, t, pos,
                 n_clamped, row0)


def _row_inputs(model: MotionModel, groups: Sequence[str], gidx: NDArray[np.intp],
                lengths: FloatArray, cols: Mapping[str, NDArray[Any]], anchor: FloatArray,
                start: FloatArray, target: FloatArray, t: FloatArray) -> RowInputs:
    """The kernels' row inputs: each row's group in the program, its lengths and ends,
    the given attachment lengths and secondary ends (a missing needed column is an error)."""
    prog = model.program_
    gmap = np.array([prog.group_pos[gk] for gk in groups], dtype=np.int64)
    used = np.asarray(prog.tables.group_live[gmap].any(axis=0), dtype=np.bool_)
    extra, given = given_extra(prog, model.layout_, cols, len(gidx), used)
    return RowInputs(gidx=np.ascontiguousarray(gmap[gidx]),
                     lengths=np.ascontiguousarray(lengths, dtype=np.float64),
                     anchor=np.ascontiguousarray(anchor), start=np.ascontiguousarray(start),
                     target=np.ascontiguousarray(target), given=given, extra=extra,
                     tau=trajectory.time_grid(t, t.size))


def _decode_compiled(model: MotionModel, groups: Sequence[str], gidx: NDArray[np.intp],
                     c_all: FloatArray, s_all: FloatArray, lengths: FloatArray,
                     link_len: FloatArray, cols: Mapping[str, NDArray[Any]], anchor: FloatArray,
                     start: FloatArray, target: FloatArray, t: FloatArray,
                     pos: FloatArray, n_clamped: NDArray[np.int64], row0: int) -> None:
    """Decode a chunk from its curves by :func:`motionreg.kernels.program.decode_rows`."""
    prog = model.program_
    n = len(gidx)
    rows_in = _row_inputs(model, groups, gidx, lengths, cols, anchor, start, target, t)
    if prog.stretch_slots.size:
        c_all[:, prog.stretch_slots] = expit(c_all[:, prog.stretch_slots])
    out = pos if pos.flags.c_contiguous else np.empty_like(pos)
    counts = np.zeros(n, dtype=np.int64)
    bad_row, bad_op = kernels.run("program", "decode_rows", prog.tables, rows_in,
                                  np.ascontiguousarray(c_all), np.ascontiguousarray(s_all),
                                  out, counts)
    if out is not pos:
        pos[...] = out
    n_clamped += counts
    if bad_row >= 0:
        _raise_unreachable(model, int(bad_row), int(bad_op), link_len, pos, row0)


def _raise_unreachable(model: MotionModel, i: int, k: int, link_len: FloatArray,
                       pos: FloatArray, row0: int) -> None:
    """The reference's error for row ``i``, whose start or target a non-clamp chain
    (operation ``k``) cannot reach; ``pos[i]`` is decoded up to that chain;
    ``link_len`` (n, n_t, n_links) are the rows' per-frame lengths."""
    spec: ChainSpec = model.layout_.order[int(model.program_.tables.ops[k, PROG_STEP])].spec
    midx = model.layout_.midx
    lens = np.stack([link_len[i, :, model.link_keys_.index(link_key(lk))]
                     for lk in spec.links], -1)[None]
    check_reach(spec, pos[i:i + 1, :, midx[spec.markers[0]]],
                pos[i:i + 1, :, midx[spec.markers[-1]]], lens, rows=np.array([row0 + i]))
    raise AssertionError("the compiled program found a row out of reach that "
                         "check_reach accepts")  # pragma: no cover


def _design_rows(model: MotionModel, gk: str, cols: Mapping[str, NDArray[Any]]) -> FloatArray:
    """Design matrix (n_rows, p) of group ``gk`` for the rows of ``cols``."""
    design = model.submodels_[gk][0].reg.design_
    n_rows = len(next(iter(cols.values())))
    miss = [v for v in design.variables if v not in cols]
    if miss:
        raise PredictorError(f"prediction inputs lack predictor column(s) {miss} used by "
                             "the model's formula")
    return design.transform_rows({v: cols[v] for v in design.variables}, n_rows=n_rows)


def _predicted_lengths(model: MotionModel, derived: Mapping[str, NDArray[Any]],
                      n: int, known: FloatArray | None = None) -> FloatArray:
    """Nominal segment lengths (n, n_links), m: the stature regression's, or the known
    length where ``known`` (n, n_links) is finite."""
    xl = model.length_design_.transform_rows({v: derived[v] for v in
                                             model.length_design_.variables}, n_rows=n)
    out = np.asarray(xl @ model.length_coef_, dtype=np.float64)
    if known is not None:
        out = np.where(np.isfinite(known), known, out)
    return out

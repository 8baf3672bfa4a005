"""Per-phase summaries of a batch of predicted motions, vectorised over phases.

:func:`phase_summaries` reads a ``predict_positions`` batch (phases, frames,
markers, 3) once through :func:`motionreg.analysis.analyse_batch` (angles and
static L5/S1 load) and returns, per phase: the peak trunk flexion, the peak
L5/S1 compression, the hand heights, and the lifting index of the phase
(origin at its first frame, destination at its last, from the same hand
geometry as :func:`motionreg.analysis.niosh.lift_geometry`; the revised
NIOSH equation of :func:`motionreg.analysis.niosh.lifting_index` in metric
units, vectorised here: :func:`lifting_index_array`).
"""

from __future__ import annotations

import warnings
from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..analysis.angles import resolve
from ..analysis.backload import BACKLOAD_COLUMNS
from ..analysis.batch import analyse_batch
from ..analysis.niosh import NioshDomainWarning, coupling_multiplier, frequency_multiplier
from ..errors import PredictorError

__all__ = ["LIFT_MARKERS", "SUMMARY_COLUMNS", "lift_geometry_array", "lifting_index_array",
           "phase_summaries"]

FloatArray = NDArray[np.float64]

#: the markers the lifting equation's hand locations need
LIFT_MARKERS = ("LANKLE", "RANKLE", "LHIP", "RHIP", "LGRIP", "RGRIP")

#: the columns :func:`phase_summaries` returns (NaN where the body lacks the points)
SUMMARY_COLUMNS = ("peak_trunk_flexion_deg", "peak_l5s1_compression_N", "hand_z_start_m",
                   "hand_z_end_m", "hand_z_max_m", "H_origin_cm", "V_origin_cm",
                   "H_destination_cm", "V_destination_cm", "RWL_kg", "lifting_index")


def lift_geometry_array(positions: ArrayLike, markers: Sequence[str], *, floor_z: float = 0.0
                        ) -> tuple[FloatArray, FloatArray, FloatArray]:
    """H, V (cm) and A (deg) of the hands, for every frame of a batch (Z up).

    The definitions of :func:`motionreg.analysis.niosh.lift_geometry`.

    Parameters
    ----------
    positions : array_like, shape (..., n_markers, 3)
    markers : sequence of str
        Must hold :data:`LIFT_MARKERS` (or their accepted aliases).
    floor_z : float, default 0.0

    Returns
    -------
    H, V, A : ndarray, shape (...)

    Examples
    --------
    >>> mk = ["LANKLE", "RANKLE", "LHIP", "RHIP", "LGRIP", "RGRIP"]
    >>> p = np.array([[-.1, 0, .08], [.1, 0, .08], [-.1, 0, .9], [.1, 0, .9],
    ...               [-.15, .4, .7], [.15, .4, .7]])
    >>> [round(float(x), 6) for x in lift_geometry_array(p, mk)]
    [40.0, 70.0, 0.0]
    """
    pos = np.asarray(positions, dtype=np.float64)
    names = {m: i for i, m in enumerate(markers)}
    idx = {m: resolve(m, names) for m in LIFT_MARKERS}
    miss = [m for m, i in idx.items() if i is None]
    if miss:
        raise PredictorError(f"the lifting equation's hand locations need {miss}; the "
                             f"markers are {list(markers)}")

    def p(m: str) -> FloatArray:
        i = idx[m]
        assert i is not None
        return pos[..., int(i), :]

    feet = 0.5 * (p("LANKLE") + p("RANKLE"))
    hands = 0.5 * (p("LGRIP") + p("RGRIP"))
    dv = hands - feet
    horiz = dv[..., :2]
    lat = p("RHIP") - p("LHIP")
    fwd = np.stack([-lat[..., 1], lat[..., 0]], axis=-1)  # up x lat, horizontal
    fwd /= np.linalg.norm(fwd, axis=-1, keepdims=True)
    hn = np.linalg.norm(horiz, axis=-1)
    with np.errstate(invalid="ignore", divide="ignore"):
        cosa = np.clip(np.sum(horiz * fwd, axis=-1) / hn, -1.0, 1.0)
    a = np.where(hn < 1e-9, 0.0, np.degrees(np.arccos(cosa)))
    return 100.0 * hn, 100.0 * (hands[..., 2] - floor_z), a


def lifting_index_array(load_kg: ArrayLike, *, h: tuple[ArrayLike, ArrayLike],
                        v: tuple[ArrayLike, ArrayLike], a: tuple[ArrayLike, ArrayLike],
                        frequency: float, duration: str | float, coupling: str
                        ) -> tuple[FloatArray, FloatArray]:
    """RWL (kg) and lifting index of many lifts: the larger LI of origin and destination.

    Metric units (cm, degrees); D = ``|V_dest - V_origin|``. The multipliers of
    :func:`motionreg.analysis.niosh.multipliers` (0 beyond the equation's
    limits, without its per-lift warnings: the share of such lifts is the
    study's business), FM and CM from the same tables.

    Returns
    -------
    rwl : ndarray
        The recommended weight limit where the LI is the larger.
    li : ndarray

    Examples
    --------
    The scalar function's value, for a batch of one:

    >>> from motionreg.analysis.niosh import lifting_index
    >>> o, d = lifting_index(10, h=(30, 40), v=(40, 120), a=(0, 20), frequency=1,
    ...                      duration="short", coupling="fair")
    >>> rwl, li = lifting_index_array([10.0], h=([30.0], [40.0]), v=([40.0], [120.0]),
    ...                               a=([0.0], [20.0]), frequency=1, duration="short",
    ...                               coupling="fair")
    >>> bool(np.isclose(li[0], max(o.LI, d.LI)))
    True
    """
    load = np.asarray(load_kg, dtype=np.float64)
    hs = [np.asarray(x, dtype=np.float64) for x in h]
    vs = [np.asarray(x, dtype=np.float64) for x in v]
    as_ = [np.asarray(x, dtype=np.float64) for x in a]
    d = np.abs(vs[1] - vs[0])
    dm = np.where(d > 175, 0.0, 0.82 + 4.5 / np.maximum(d, 25.0))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", NioshDomainWarning)
        fm_low = frequency_multiplier(frequency, duration, 0.0)
        fm_high = frequency_multiplier(frequency, duration, 100.0)
    fm = np.where(vs[0] >= 75.0, fm_high, fm_low)
    cm_low, cm_high = coupling_multiplier(coupling, 0.0), coupling_multiplier(coupling, 100.0)
    rwls, lis = [], []
    for hh, vv, aa in zip(hs, vs, as_, strict=True):
        hm = np.where(hh > 63, 0.0, 25.0 / np.maximum(hh, 25.0))
        vm = np.where(vv > 175, 0.0, 1 - 0.003 * np.abs(vv - 75))
        am = np.where(aa > 135, 0.0, 1 - 0.0032 * aa)
        cm = np.where(vv < 75.0, cm_low, cm_high)
        rwl = 23.0 * hm * vm * dm * am * fm * cm
        with np.errstate(divide="ignore", invalid="ignore"):
            li = np.where(rwl > 0, load / np.where(rwl > 0, rwl, 1.0), np.inf)
        rwls.append(rwl)
        lis.append(li)
    dest = lis[1] > lis[0]
    return (np.asarray(np.where(dest, rwls[1], rwls[0]), dtype=np.float64),
            np.asarray(np.where(dest, lis[1], lis[0]), dtype=np.float64))


def phase_summaries(positions: FloatArray, markers: Sequence[str], primary: str, *,
                    body_mass_kg: ArrayLike, load_kg: ArrayLike, sex: ArrayLike,
                    frequency: float = 1.0, duration: str | float = "short",
                    coupling: str = "fair", floor_z: float = 0.0,
                    backend: str = "auto") -> dict[str, FloatArray]:
    """The summaries :data:`SUMMARY_COLUMNS` of each phase of a batch.

    Parameters
    ----------
    positions : ndarray, shape (n, n_frames, n_markers, 3)
    markers : sequence of str
    primary : str
        The hand whose heights are reported.
    body_mass_kg, load_kg : array_like, shape (n,)
        Per phase; ``load_kg`` is the hand load (0 when not carrying), and a
        phase without load has no lifting index (NaN).
    sex : array_like of str, shape (n,)
        ``"M"`` or ``"F"`` (the segment masses of the back load).
    frequency, duration, coupling : lifting-equation task factors
    floor_z : float, default 0.0
    backend : {"auto", "numba", "numpy"}

    Returns
    -------
    dict of str to ndarray, shape (n,)

    Examples
    --------
    >>> from motionreg.body import load_body
    >>> mk = load_body("box-lift-23").markers
    >>> pos = np.random.default_rng(0).normal(size=(2, 5, len(mk), 3)) * 0.1
    >>> pos[..., 2] += 1.0
    >>> s = phase_summaries(pos, mk, "RGRIP", body_mass_kg=[70, 80], load_kg=[0, 5],
    ...                     sex=["M", "F"])
    >>> sorted(s) == sorted(SUMMARY_COLUMNS), bool(np.isnan(s["lifting_index"][0]))
    (True, True)
    """
    pos = np.asarray(positions, dtype=np.float64)
    n = pos.shape[0]
    bm = np.broadcast_to(np.asarray(body_mass_kg, dtype=np.float64), (n,))
    lk = np.broadcast_to(np.asarray(load_kg, dtype=np.float64), (n,))
    sx = np.broadcast_to(np.asarray(sex).astype(str), (n,))
    nan = np.full(n, np.nan)
    out = {c: nan.copy() for c in SUMMARY_COLUMNS}
    comp = BACKLOAD_COLUMNS.index("compression_N")
    for s in np.unique(sx):
        rows = np.flatnonzero(sx == s)
        sub = pos if rows.size == n else pos[rows]
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)  # all-NaN frames (unreachable)
            names, ang, back = analyse_batch(sub, markers, body_mass_kg=bm[rows, None],
                                             load_kg=lk[rows, None], sex=str(s),
                                             backend=backend)
            if "trunk_flexion" in names:
                out["peak_trunk_flexion_deg"][rows] = np.nanmax(
                    ang[..., names.index("trunk_flexion")], axis=1)
            if "L5S1" in markers or back.size:
                out["peak_l5s1_compression_N"][rows] = np.nanmax(back[..., comp], axis=1)
    hand = list(markers).index(primary)
    z = pos[:, :, hand, 2] - floor_z
    out["hand_z_start_m"], out["hand_z_end_m"] = z[:, 0].copy(), z[:, -1].copy()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        out["hand_z_max_m"] = np.nanmax(z, axis=1)
    names_ok = {m: i for i, m in enumerate(markers)}
    if all(resolve(m, names_ok) is not None for m in LIFT_MARKERS):
        h, v, a = lift_geometry_array(pos[:, [0, -1]], markers, floor_z=floor_z)
        out["H_origin_cm"], out["V_origin_cm"] = h[:, 0], v[:, 0]
        out["H_destination_cm"], out["V_destination_cm"] = h[:, 1], v[:, 1]
        rwl, li = lifting_index_array(lk, h=(h[:, 0], h[:, 1]), v=(v[:, 0], v[:, 1]),
                                      a=(a[:, 0], a[:, 1]), frequency=frequency,
                                      duration=duration, coupling=coupling)
        carry = lk > 0
        out["RWL_kg"] = np.where(carry, rwl, np.nan)
        out["lifting_index"] = np.where(carry, li, np.nan)
    return out

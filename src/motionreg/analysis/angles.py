"""Joint angles from joint centres, vectorised over motions and frames.

Every angle is one of a few geometric primitives on joint-centre vectors
(there are no segment-embedded marker clusters, so only angles that the
joint centres determine are given). Degrees throughout.

Conventions (``up`` is the body's vertical, +Z in motionreg's frame; X is
the subject's right, Y forward; the figure is ``docs/figures/analysis_angles.png``)
--------------------------------------------------------------------------
Trunk axis ``T`` = L5S1 -> C7T1; pelvis lateral axis ``l`` = LHIP -> RHIP;
pelvis forward ``f`` = ``up x l`` (horizontal); shoulder line
LSHOULDER -> RSHOULDER.

``trunk_flexion``
    Inclination of ``T`` from the vertical, in the plane normal to ``l``;
    positive bending forward. Relative to gravity, as ergonomic methods
    measure it (no pelvis markers: lumbar and hip flexion are not separable).
``trunk_lateral_bend``
    Angle between ``T`` and the pelvis's sagittal plane (the vertical plane
    normal to ``l``); positive bending to the right. Defined at any flexion.
``trunk_twist``
    Rotation of the shoulder line relative to the hip line about ``T``;
    positive when the shoulders are turned to the subject's left.
``hip_flexion_l`` / ``_r``
    Sagittal angle (about ``l``) from the downward trunk axis ``-T`` to the
    thigh (HIP -> KNEE); 0 standing straight, positive with the thigh
    forward of the trunk line. It is the trunk-thigh angle, so it includes
    lumbar flexion (the joint centres carry no pelvis orientation).
``knee_flexion_l`` / ``_r``
    Angle between thigh (HIP -> KNEE) and shank (KNEE -> ANKLE); 0 straight.
``ankle_dorsiflexion_l`` / ``_r``
    90 degrees minus the angle between the shank (ANKLE -> KNEE) and the
    foot line (ANKLE -> BALL); positive dorsiflexion. The ball of the foot
    lies below the ankle centre, so quiet standing reads about -15 to -25
    degrees, not 0 (no heel marker to define a neutral foot).
``shoulder_elevation_l`` / ``_r``
    Angle between the upper arm (SHOULDER -> ELBOW) and the downward trunk
    axis ``-T``: the ISB humerus-thorax elevation (the second angle of the
    Y-X-Y sequence, Wu et al. 2005, which is this angle between the long
    axes whatever the first and third are).
``shoulder_plane_l`` / ``_r``
    ISB plane of elevation: the direction of the upper arm projected on the
    plane normal to ``T``, 0 for abduction (arm to the side), +90 for
    forward flexion, measured from the shoulder line. Ill-defined when the
    elevation is near 0 (the arm along the trunk), as in the ISB sequence.
``elbow_flexion_l`` / ``_r``
    Angle between upper arm (SHOULDER -> ELBOW) and forearm (ELBOW ->
    WRIST); 0 straight.
``neck_flexion``
    Sagittal angle (about the shoulder line) from ``T`` to C7T1 -> TRAGION;
    positive with the head forward. Upright it reads the forward offset of
    the tragion over C7/T1 (about 10 to 30 degrees), not 0.

Bodies without a trunk (``upper-limb``: STRN, SJC, EJC, WJC, FTP, and the
UE-ADL loader's RSJC, REJC, ...): ``shoulder_elevation`` is measured from
the downward vertical instead of ``-T`` (seated reaches, trunk still), and
``elbow_flexion`` as above. Marker names are matched through aliases
(``RELBOW`` or ``REJC``; side-neutral ``SJC``/``EJC``/``WJC``).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import pandas as pd
from numpy.typing import ArrayLike, NDArray

from .. import kernels
from ..backend import resolve as resolve_backend
from ..errors import ShapeError, SpecError, UnknownMarkerError
from ..motion import Motion

__all__ = [
    "ALIASES",
    "ANGLES",
    "AngleDef",
    "angle_array",
    "angle_names",
    "angles",
    "compile_angles",
    "resolve",
]

FloatArray = NDArray[np.float64]

# primitive opcodes (one numpy function and one branch of the compiled kernel each)
OP_BETWEEN = 0        # angle between (p1 - p0) and (p3 - p2)
OP_90_MINUS = 1       # 90 - OP_BETWEEN
OP_FROM_DOWN = 2      # angle between (p1 - p0) and -up
OP_SIGNED = 3         # signed angle from (p3 - p2) to (p1 - p0) about (p5 - p4)
OP_SIGNED_UP = 4      # signed angle from up to (p1 - p0) about (p5 - p4)
OP_OUT_OF_PLANE = 5   # angle of (p1 - p0) out of the vertical plane normal to (p3 - p2)


@dataclass(frozen=True)
class AngleDef:
    """One joint angle: a primitive on up to six roles (points).

    Attributes
    ----------
    name : str
    op : int
        The primitive (see the module source: ``OP_*``).
    roles : tuple of str
        The points, by role name (resolved to marker names by aliases).
    description : str

    Examples
    --------
    >>> a = ANGLES["elbow_flexion_r"]
    >>> a.op == OP_BETWEEN, a.roles  # between (elbow - shoulder) and (wrist - elbow)
    (True, ('RSHOULDER', 'RELBOW', 'RELBOW', 'RWRIST'))
    """

    name: str
    op: int
    roles: tuple[str, ...]
    description: str


def _side(s: str) -> list[AngleDef]:
    x = s.upper()
    o = "R" if x == "L" else "L"
    sgn_plane = (f"{o}SHOULDER", f"{x}SHOULDER")  # from the other shoulder: lateral
    plane_axis = ("L5S1", "C7T1") if x == "R" else ("C7T1", "L5S1")
    return [
        AngleDef(f"hip_flexion_{s}", OP_SIGNED,
                 (f"{x}HIP", f"{x}KNEE", "C7T1", "L5S1", "LHIP", "RHIP"),
                 "thigh relative to the downward trunk line, about the hip line; + forward"),
        AngleDef(f"knee_flexion_{s}", OP_BETWEEN,
                 (f"{x}HIP", f"{x}KNEE", f"{x}KNEE", f"{x}ANKLE"),
                 "angle between thigh and shank; 0 straight"),
        AngleDef(f"ankle_dorsiflexion_{s}", OP_90_MINUS,
                 (f"{x}ANKLE", f"{x}KNEE", f"{x}ANKLE", f"{x}BALL"),
                 "90 minus the shank-foot angle (foot line ankle to ball); + dorsiflexion"),
        AngleDef(f"shoulder_elevation_{s}", OP_BETWEEN,
                 (f"{x}SHOULDER", f"{x}ELBOW", "C7T1", "L5S1"),
                 "angle between upper arm and the downward trunk line (ISB elevation)"),
        AngleDef(f"shoulder_plane_{s}", OP_SIGNED,
                 (f"{x}SHOULDER", f"{x}ELBOW", *sgn_plane, *plane_axis),
                 "plane of elevation about the trunk line; 0 abduction, +90 forward flexion"),
        AngleDef(f"elbow_flexion_{s}", OP_BETWEEN,
                 (f"{x}SHOULDER", f"{x}ELBOW", f"{x}ELBOW", f"{x}WRIST"),
                 "angle between upper arm and forearm; 0 straight"),
    ]


#: Every angle motionreg computes, by name.
ANGLES: dict[str, AngleDef] = {a.name: a for a in [
    AngleDef("trunk_flexion", OP_SIGNED_UP, ("L5S1", "C7T1", "RHIP", "LHIP"),
             "trunk line (L5S1 to C7T1) from vertical, about the hip line; + forward"),
    AngleDef("trunk_lateral_bend", OP_OUT_OF_PLANE, ("L5S1", "C7T1", "LHIP", "RHIP"),
             "trunk line's angle out of the pelvis's sagittal plane; + to the right"),
    AngleDef("trunk_twist", OP_SIGNED,
             ("LSHOULDER", "RSHOULDER", "LHIP", "RHIP", "L5S1", "C7T1"),
             "shoulder line relative to hip line about the trunk line; + turned left"),
    *[a for pair in zip(_side("l"), _side("r"), strict=True) for a in pair],
    AngleDef("neck_flexion", OP_SIGNED, ("C7T1", "TRAGION", "L5S1", "C7T1", "RSHOULDER",
                                         "LSHOULDER"),
             "C7T1 to tragion relative to the trunk line, about the shoulder line; + forward"),
    # bodies without a trunk (seated reaches)
    AngleDef("shoulder_elevation", OP_FROM_DOWN, ("SJC", "EJC"),
             "angle between upper arm and the downward vertical (no trunk points)"),
    AngleDef("elbow_flexion", OP_BETWEEN, ("SJC", "EJC", "EJC", "WJC"),
             "angle between upper arm and forearm; 0 straight"),
    AngleDef("shoulder_elevation_vertical_l", OP_FROM_DOWN, ("LSHOULDER", "LELBOW"),
             "angle between left upper arm and the downward vertical"),
    AngleDef("shoulder_elevation_vertical_r", OP_FROM_DOWN, ("RSHOULDER", "RELBOW"),
             "angle between right upper arm and the downward vertical"),
]}

_CMU_SIDE = {"L": "Left", "R": "Right"}

#: Other marker names accepted for a role (first match wins): the UE-ADL loader's
#: joint centres, and the joints of the CMU database's BVH skeleton (Hips for L5S1,
#: Neck for C7T1, Head for the tragion, LeftArm for the shoulder, LeftFingerBase for
#: the grip, ...), so that its recorded lifts are analysed like predicted ones.
ALIASES: dict[str, tuple[str, ...]] = {
    "L5S1": ("L5S1", "Hips"),
    "C7T1": ("C7T1", "Neck"),
    "TRAGION": ("TRAGION", "Head"),
    **{f"{x}HIP": (f"{x}HIP", f"{_CMU_SIDE[x]}UpLeg") for x in "LR"},
    **{f"{x}KNEE": (f"{x}KNEE", f"{_CMU_SIDE[x]}Leg") for x in "LR"},
    **{f"{x}ANKLE": (f"{x}ANKLE", f"{_CMU_SIDE[x]}Foot") for x in "LR"},
    **{f"{x}BALL": (f"{x}BALL", f"{_CMU_SIDE[x]}ToeBase") for x in "LR"},
    **{f"{x}SHOULDER": (f"{x}SHOULDER", f"{x}SJC", f"{_CMU_SIDE[x]}Arm") for x in "LR"},
    **{f"{x}ELBOW": (f"{x}ELBOW", f"{x}EJC", f"{_CMU_SIDE[x]}ForeArm") for x in "LR"},
    **{f"{x}WRIST": (f"{x}WRIST", f"{x}WJC", f"{_CMU_SIDE[x]}Hand") for x in "LR"},
    **{f"{x}GRIP": (f"{x}GRIP", f"{_CMU_SIDE[x]}FingerBase") for x in "LR"},
}

_SKIP_WHEN_TRUNK = {"shoulder_elevation_vertical_l", "shoulder_elevation_vertical_r"}


def resolve(role: str, index: dict[str, int]) -> int | None:
    """Column of the marker playing ``role`` (a box-lift-23 name) through :data:`ALIASES`.

    Examples
    --------
    >>> resolve("RELBOW", {"REJC": 3}), resolve("L5S1", {"Hips": 0}), resolve("LKNEE", {})
    (3, 0, None)
    """
    for name in ALIASES.get(role, (role,)):
        if name in index:
            return index[name]
    return None


def angle_names(markers: Sequence[str]) -> list[str]:
    """The angles that ``markers`` determine, in the order of :data:`ANGLES`.

    The vertical-reference shoulder elevations are listed only when the
    trunk points are absent (otherwise the trunk-referenced ones apply).

    Examples
    --------
    >>> angle_names(["SJC", "EJC", "WJC"])
    ['shoulder_elevation', 'elbow_flexion']
    >>> angle_names(["RSJC", "REJC", "RWJC"])
    ['elbow_flexion_r', 'shoulder_elevation_vertical_r']
    """
    index = {m: i for i, m in enumerate(markers)}
    has_trunk = resolve("L5S1", index) is not None and resolve("C7T1", index) is not None
    out = []
    for a in ANGLES.values():
        if has_trunk and a.name in _SKIP_WHEN_TRUNK:
            continue
        if all(resolve(r, index) is not None for r in a.roles):
            out.append(a.name)
    return out


def compile_angles(markers: Sequence[str], which: Sequence[str] | None = None
                   ) -> tuple[list[str], NDArray[np.int64]]:
    """Angle names and their program, shape (n_angles, 7): opcode and six point indices.

    Raises
    ------
    UnknownMarkerError
        An angle asked for whose points the markers lack, naming them.
    KeyError
        An unknown angle name.

    Examples
    --------
    >>> names, prog = compile_angles(["SJC", "EJC", "WJC"], ["elbow_flexion"])
    >>> names, prog.tolist()
    (['elbow_flexion'], [[0, 0, 1, 1, 2, -1, -1]])
    """
    index = {m: i for i, m in enumerate(markers)}
    names = angle_names(markers) if which is None else list(which)
    prog = np.full((len(names), 7), -1, dtype=np.int64)
    for k, n in enumerate(names):
        if n not in ANGLES:
            raise UnknownMarkerError(f"unknown angle {n!r}; known angles: {', '.join(ANGLES)}")
        a = ANGLES[n]
        idx = [resolve(r, index) for r in a.roles]
        missing = [r for r, i in zip(a.roles, idx, strict=True) if i is None]
        if missing:
            alts = sorted({x for r in missing for x in ALIASES.get(r, (r,))})
            raise UnknownMarkerError(
                f"angle {n!r} needs the point(s) {missing} (accepted names: {alts}); the "
                f"motion has {list(markers)}")
        prog[k, 0] = a.op
        prog[k, 1:1 + len(idx)] = [int(i) for i in idx if i is not None]
    return names, prog


# ------------------------------------------------------------------ numpy reference
def _unit(v: FloatArray) -> FloatArray:
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.asarray(v / np.linalg.norm(v, axis=-1, keepdims=True))


def _between(a: FloatArray, b: FloatArray) -> FloatArray:
    c = np.linalg.norm(np.cross(a, b), axis=-1)
    return np.asarray(np.degrees(np.arctan2(c, np.sum(a * b, axis=-1))))


def _signed(v: FloatArray, ref: FloatArray, axis: FloatArray) -> FloatArray:
    n = _unit(axis)
    y = np.sum(n * np.cross(ref, v), axis=-1)
    x = np.sum(ref * v, axis=-1) - np.sum(ref * n, axis=-1) * np.sum(v * n, axis=-1)
    return np.asarray(np.degrees(np.arctan2(y, x)))


def _angles_numpy(pos: FloatArray, prog: NDArray[np.int64], up: FloatArray) -> FloatArray:
    out = np.empty((*pos.shape[:-2], len(prog)), dtype=np.float64)
    for k, row in enumerate(prog):
        op, p = int(row[0]), [int(i) for i in row[1:]]

        def vec(i: int, j: int) -> FloatArray:
            return pos[..., j, :] - pos[..., i, :]

        v = vec(p[0], p[1])
        if op == OP_BETWEEN:
            out[..., k] = _between(v, vec(p[2], p[3]))
        elif op == OP_90_MINUS:
            out[..., k] = 90.0 - _between(v, vec(p[2], p[3]))
        elif op == OP_FROM_DOWN:
            out[..., k] = _between(v, np.broadcast_to(-up, v.shape))
        elif op == OP_SIGNED:
            out[..., k] = _signed(v, vec(p[2], p[3]), vec(p[4], p[5]))
        elif op == OP_SIGNED_UP:
            out[..., k] = _signed(v, np.broadcast_to(up, v.shape), vec(p[2], p[3]))
        else:  # OP_OUT_OF_PLANE
            lat = vec(p[2], p[3])
            lat = _unit(lat - np.sum(lat * up, axis=-1, keepdims=True) * up)
            s = np.clip(np.sum(_unit(v) * lat, axis=-1), -1.0, 1.0)
            out[..., k] = np.degrees(np.arcsin(s))
    return out


# ------------------------------------------------------------------ compiled kernel
def angle_array(positions: ArrayLike, markers: Sequence[str], which: Sequence[str] | None = None,
                *, up: ArrayLike = (0.0, 0.0, 1.0), backend: str = "auto",
                out: FloatArray | None = None) -> tuple[list[str], FloatArray]:
    """Joint angles of a batch, as an array: the fast path under :func:`angles`.

    Parameters
    ----------
    positions : array_like, shape (..., n_markers, 3)
        Joint centres in metres, e.g. ``(n_motions, n_frames, n_markers, 3)``
        from :meth:`MotionModel.predict_positions`.
    markers : sequence of str, length n_markers
    which : sequence of str, optional
        Angle names (default: every angle the markers determine).
    up : array_like, shape (3,), default (0, 0, 1)
        The vertical (unit vector).
    backend : {"auto", "numba", "numpy"}
        ``"auto"``: the compiled kernel for float64 C-contiguous input with
        at least 4096 frames (numba compiles once, cached), numpy otherwise.
    out : ndarray, shape (..., n_angles), optional
        Written into (and returned) instead of a new array.

    Returns
    -------
    names : list of str
    values : ndarray, shape (..., n_angles)
        Degrees; NaN where a point is NaN or a vector has zero length.

    Examples
    --------
    >>> pos = np.array([[[0, 0, 1.0], [0, 0, 0.7], [0.3, 0, 0.7]]])  # shoulder, elbow, wrist
    >>> names, a = angle_array(pos, ["SJC", "EJC", "WJC"])
    >>> names, np.round(a, 6).tolist()
    (['shoulder_elevation', 'elbow_flexion'], [[0.0, 90.0]])
    """
    pos = np.asarray(positions, dtype=np.float64)
    if pos.ndim < 2 or pos.shape[-1] != 3 or pos.shape[-2] != len(markers):
        raise ShapeError(f"positions must have shape (..., {len(markers)}, 3) for "
                         f"{len(markers)} markers, got {pos.shape}")
    upv = np.asarray(up, dtype=np.float64).reshape(3)
    norm = float(np.linalg.norm(upv))
    if not np.isfinite(norm) or norm == 0:
        raise ShapeError(f"up must be a non-zero 3-vector, got {upv.tolist()}")
    upv = upv / norm
    names, prog = compile_angles(markers, which)
    shape = (*pos.shape[:-2], len(names))
    if out is not None and (out.shape != shape or out.dtype != np.float64
                            or not out.flags.c_contiguous):
        raise ShapeError(f"out must be a C-contiguous float64 array of shape {shape}, got "
                         f"{out.dtype} {out.shape}")
    if backend not in ("auto", "numba", "numpy"):
        raise SpecError(f"backend must be 'auto', 'numba' or 'numpy', got {backend!r}")
    n_frames = int(np.prod(pos.shape[:-2], dtype=np.int64))
    compiled = resolve_backend(backend, module="analysis", function="angles_kernel",
                               frames=n_frames) is not None
    if compiled and (backend == "numba" or n_frames >= 4096):
        flat = np.ascontiguousarray(pos).reshape(n_frames, len(markers), 3)
        res = out if out is not None else np.empty(shape, dtype=np.float64)
        kernels.run("analysis", "angles_kernel", flat, prog, upv,
                    res.reshape(n_frames, len(names)))
        return names, res
    res = _angles_numpy(pos, prog, upv)
    if out is not None:
        out[...] = res
        return names, out
    return names, res


def angles(motion: Motion | Sequence[Motion] | FloatArray, markers: Sequence[str] | None = None,
           which: Sequence[str] | None = None, *, times: ArrayLike | None = None,
           up: ArrayLike = (0.0, 0.0, 1.0)) -> pd.DataFrame:
    """Joint angles as a tidy table: one row per motion, frame and angle.

    Parameters
    ----------
    motion : Motion, sequence of Motion, or ndarray
        A motion, several, or a ``predict_positions`` batch of shape
        (n_motions, n_frames, n_markers, 3) (then ``markers`` is required).
    markers : sequence of str, optional
        Marker names of an array batch.
    which : sequence of str, optional
        Angle names (default: every angle the markers determine; see
        :data:`ANGLES` and the module docstring for the conventions).
    times : array_like, shape (n_frames,) or (n_motions, n_frames), optional
        Frame times (s) of an array batch; without them the ``time_s`` column
        is NaN (the normalised time ``t`` is always given).
    up : array_like, shape (3,), default (0, 0, 1)

    Returns
    -------
    DataFrame
        Columns ``motion`` (index in the batch), ``frame``, ``time_s``,
        ``t`` (normalised time, 0 to 1), ``angle``, ``value``, ``unit``
        (``"deg"``).

    Raises
    ------
    UnknownMarkerError
        An angle asked for whose points the motion lacks (naming them).

    Examples
    --------
    >>> m = Motion(np.array([[[0, 0, 1.0], [0, 0, 0.7], [0, 0.3, 0.7]]] * 2),
    ...            ["SJC", "EJC", "WJC"], rate=10.0)
    >>> angles(m, which=["elbow_flexion"])[["frame", "angle", "value", "unit"]]
       frame          angle  value unit
    0      0  elbow_flexion   90.0  deg
    1      1  elbow_flexion   90.0  deg
    """
    if isinstance(motion, Motion):
        motions: list[Motion] | None = [motion]
    elif isinstance(motion, np.ndarray):
        motions = None
    else:
        motions = list(motion)
    if motions is not None:
        if not motions:
            raise ShapeError("no motions given")
        blocks = []
        for i, m in enumerate(motions):
            names, vals = angle_array(m.positions, m.markers, which, up=up)
            blocks.append(_tidy(names, vals[None], m.times[None], offset=i))
        return pd.concat(blocks, ignore_index=True)
    if markers is None:
        raise ShapeError("an array of positions needs its marker names (markers=...)")
    pos = np.asarray(motion, dtype=np.float64)
    if pos.ndim == 3:
        pos = pos[None]
    if pos.ndim != 4:
        raise ShapeError(f"expected positions of shape (n_motions, n_frames, n_markers, 3), "
                         f"got {pos.shape}")
    names, vals = angle_array(pos, markers, which, up=up)
    if times is None:
        tt = np.full(pos.shape[:2], np.nan)
    else:
        tt = np.broadcast_to(np.asarray(times, dtype=np.float64), pos.shape[:2])
    return _tidy(names, vals, tt)


def _tidy(names: list[str], vals: FloatArray, times: FloatArray, offset: int = 0
          ) -> pd.DataFrame:
    n_m, n_f, n_a = vals.shape
    frame = np.arange(n_f)
    t = frame / (n_f - 1) if n_f > 1 else np.zeros(1)
    return pd.DataFrame({
        "motion": np.repeat(np.arange(n_m) + offset, n_f * n_a),
        "frame": np.tile(np.repeat(frame, n_a), n_m),
        "time_s": np.repeat(np.asarray(times, dtype=np.float64).reshape(-1), n_a),
        "t": np.tile(np.repeat(t, n_a), n_m),
        "angle": np.tile(np.array(names, dtype=object), n_m * n_f),
        "value": vals.reshape(-1),
        "unit": "deg",
    })

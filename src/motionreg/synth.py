"""A synthetic whole-body box-lift data set: a stand-in for the HUMOSIM data.

Faraway (2003) used about 3000 motions of 20 subjects moving a small box with
both hands from waist height to 30 shelves and back (four phases per lift),
recorded as 23 joint centres at 20 Hz. That data is not public; this module
generates a reproducible imitation of it with a known ground truth.

Mechanism
---------
A 3D skeleton of rigid segments driven by 27 joint angles (the shoulder
girdles' protraction included) and the right foot's floor placement.
Nothing here uses stretch pivot coordinates.

1. **Subjects.** Stature, age, sex and weight are drawn; segment lengths are
   fractions of stature from Drillis & Contini (1966), as tabulated in
   Winter, *Biomechanics and Motor Control of Human Movement* (4th ed., 2009,
   Fig. 4.1): ankle height 0.039 H, foot length 0.152 H (ball-ankle distance
   taken as half of it), knee height 0.285 H and hip height 0.530 H (so
   shank 0.246 H, thigh 0.245 H), upper arm 0.186 H, forearm 0.146 H, hand
   0.108 H (wrist to palm centre taken as 0.4 of it), shoulder width 0.259 H
   (joint centres taken 0.8 of it apart), hip width 0.191 H (hip joint
   centres taken 0.5 of it apart), shoulder height 0.818 H (L5/S1-C7/T1
   taken as 0.28 H). Offsets that figure does not give (L5/S1 above the hip
   joints, supersternale, tragion, nasion, back of hand) are this module's
   own approximations. Each length gets an individual factor, normal with a
   3 % standard deviation; the factors of the segments stacked from the
   floor to the neck (ankle height, shank, thigh, trunk, neck) are then
   scaled together so that they add up to the same share of stature for
   everybody (proportions vary, the stature is the stature). The shoulder
   joint centres hang on clavicles that turn forward about the
   suprasternale (protraction, up to 20 deg: ``_PROTRACT_MAX``), which is
   how people reach the floor without folding the trunk further.
2. **End postures.** For every subject x target x repeat, five postures
   (rest with box, box on shelf, rest after release, grasping on shelf, rest
   with box) are solved at once by a batched, bound-projected
   Levenberg-Marquardt on the joint angles minimising a weighted sum of the
   hand-on-target error (both grips, a fixed box width apart, when the box
   is held), deviation from a comfortable posture, gaze toward the box,
   floor and body-clearance penalties, and **balance**: the whole-body
   centre of mass (segment masses and centres of de Leva 1996,
   :data:`SEGMENT_INERTIA`; the box, ``box_mass_kg``, at the grips' midpoint
   while held) is pulled over the feet and kept at least 3 cm inside the
   base of support (:func:`support_margin`); standing, the trunk (mid-hip
   to C7/T1) is held upright. Shelf postures whose cost stays far above
   that of the other people at the same shelf with the same strategy (a
   local minimum of the solver: a lunge, a step) are solved again from the
   best of those postures. The few postures left off
   balance are solved again from a start with the hips back, and if still
   off, corrected by a minimum-norm step that may move the right foot (a
   step). Repeats whose perturbed posture falls below 1 cm are replaced by
   the solved one.

   **Strategies.** Each person has a knee-bending preference (standard
   normal scores over the people); with the shelf's lowness and the box
   width it gives a stoop, semi-squat or squat (:func:`strategy_of`): at the
   floor with the default box about 30 % stoop, 35 % semi-squat, 35 % squat
   (the semi-squat is the most common freely chosen technique,
   Burgess-Limerick et al. 1995, Hum. Factors 37:395; many people stoop
   small loads, van Dieen et al. 1999, Clin. Biomech. 14:685), and each
   person switches abruptly at shelf heights of their own, as the paper
   describes. Each strategy has its comfortable posture at the deepest
   reach (stoop: knees 0.6 rad, trunk flexed at the hips and spine;
   semi-squat; squat: knees 2.2 rad, heels up, trunk inclined about 50 deg)
   interpolated toward standing as the shelf rises. Standing postures are
   upright: at the rest postures only the arms, head and shoulder girdles
   carry personal offsets, and a repeat's perturbation of the knees and
   ankles is taken up at the hips.
3. **Motions.** Joint angles move between the phase's start and end postures
   with a velocity profile ``tau^a (1 - tau)^b`` (``a = b = 2`` is minimum
   jerk): at a rest end the exponent is about 2 (each motion its own, so
   profiles are asymmetric), at the shelf end (the grasp, the release) about
   0.7, a steep arrival with no stop; joint-specific lags (proximal joints
   lead, distal joints follow, none at the shelf end; the head makes a quick
   glance) and a smooth mid-motion excursion (tangent to both ends), so hand
   paths curve as a consequence of the joint interpolation. Real pick-ups
   pass the grasp without stopping (under 0.07 s slower than 5 % of the peak
   hand speed): every passage through the shelf is measured so (the right
   grip and the grips' midpoint), and the few slower ones are made steeper
   at the shelf (both phases' shelf-end exponents times 0.6, up to four
   times) and generated again. The right leg is closed onto the right foot
   analytically. While the box is held, both arms' angles are corrected
   (minimum-norm Gauss-Newton) so that the grips are exactly ``box_width_m``
   apart. Frames whose centre of mass comes within 1 cm of the edge of the
   base of support are leaned back with the ankles (smoothly; the end
   postures are kept). Durations follow a Fitts-like law in the hand's
   travel, ``0.35 + 0.22 log2(1 + d / 0.08 m)`` s, times a personal speed
   factor (log-sd 0.15) and trial noise (log-sd 0.07): the paper's about 1 s
   a phase, with floor phases a little longer than mid shelves (see
   docs/results.md for why they are not made faster).
4. **Observation.** White marker noise, gaps (NaN runs, mostly short,
   some too long to fill) and a few outlier motions (a wide, slow detour).

Variation
---------
Four layers, each scaled by one constant of this module, calibrated (issue
19) so that on the default data set (20 x 30, seed 0) fitting and evaluating
on the same data gives the paper's model/oracle ratios (grip 1.10, C7/T1
1.18) and oracle C7/T1 error (6.7 cm), and repeats of a lift differ by
2.5-5 cm in their C7/T1 path (CMU subject 115: about 5 cm); figures and
commands in docs/results.md:

- per person (``_STYLE``): offsets of the comfortable knees, hips, spine,
  arms and head (sd ``_STYLE_SD``), comfort weights, the mid-motion
  excursion, the rest hand position, and the speed factor;
- per person and shelf, shared by the repeats (``_INTERACT``,
  ``_INTERACT_BUMP``): a person's own way with a particular shelf, an
  offset of that shelf's comfortable posture (which the solver still
  balances against the reach and the balance) and of the excursion;
- per repeat (``_REPEAT``): end-posture perturbation (little at the ankles,
  the root of the foot-anchored chain), excursion, lags, duration;
- the strategy preference, which only the shelf height and box modulate.

The shapes of the standard deviations (which joint varies more) are this
module's judgement; their overall sizes are the calibrated part.

World frame: Z up, X to the subject's right, Y forward, origin on the floor
at the left ball of foot, which stays at the origin in every frame.
Targets are given for a 1.75 m person and scaled by stature / 1.75 (so
every subject can reach every shelf; nominal heights 0.12-1.8 m).
"""

from __future__ import annotations

import os
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any, cast

import numpy as np
import pandas as pd
from numpy.typing import NDArray
from scipy.special import betainc, ndtri

from ._progress import track
from .errors import SpecError
from .motion import Motion, MotionDataset

__all__ = [
    "ANGLE_NAMES",
    "LINKS",
    "MARKERS",
    "PHASES",
    "RIGID_PAIRS",
    "SEGMENT_COLUMNS",
    "SEGMENT_INERTIA",
    "STRATEGIES",
    "body_parameters",
    "centre_of_mass",
    "clearances",
    "forward_kinematics",
    "make_box_lifts",
    "nominal_targets",
    "strategy_of",
    "support_margin",
    "support_polygon",
    "write_box_lifts",
]

FloatArray = NDArray[np.float64]

MARKERS: tuple[str, ...] = (
    "LBALL", "LANKLE", "LKNEE", "LHIP", "RBALL", "RANKLE", "RKNEE", "RHIP", "L5S1",
    "C7T1", "SUPERSTERNALE", "LSHOULDER", "LELBOW", "LWRIST", "LGRIP", "LHANDBACK",
    "RSHOULDER", "RELBOW", "RWRIST", "RGRIP", "RHANDBACK", "TRAGION", "NASION",
)
_I = {m: i for i, m in enumerate(MARKERS)}

#: Links drawn in stick figures (the paper's chains, pelvis and hands).
LINKS: tuple[tuple[str, str], ...] = (
    ("LBALL", "LANKLE"), ("LANKLE", "LKNEE"), ("LKNEE", "LHIP"), ("LHIP", "L5S1"),
    ("L5S1", "C7T1"), ("C7T1", "SUPERSTERNALE"), ("SUPERSTERNALE", "RSHOULDER"),
    ("RSHOULDER", "RELBOW"), ("RELBOW", "RWRIST"), ("RWRIST", "RGRIP"),
    ("RBALL", "RANKLE"), ("RANKLE", "RKNEE"), ("RKNEE", "RHIP"), ("RHIP", "LHIP"),
    ("RHIP", "L5S1"), ("SUPERSTERNALE", "LSHOULDER"), ("LSHOULDER", "LELBOW"),
    ("LELBOW", "LWRIST"), ("LWRIST", "LGRIP"), ("LWRIST", "LHANDBACK"),
    ("LGRIP", "LHANDBACK"), ("RWRIST", "RHANDBACK"), ("RGRIP", "RHANDBACK"),
    ("C7T1", "TRAGION"), ("TRAGION", "NASION"),
)
#: Pairs of joint centres at constant distance in the noise-free truth: the
#: links, and L5/S1 to the suprasternale (one rigid trunk). The shoulders
#: move relative to C7/T1 and to each other (the clavicles turn about the
#: suprasternale, see ``r_protraction`` in :data:`ANGLE_NAMES`).
RIGID_PAIRS: tuple[tuple[str, str], ...] = (*LINKS, ("L5S1", "SUPERSTERNALE"))

PHASES: tuple[str, ...] = ("to_shelf", "release_return", "reach_back", "return_with_box")
_CARRY = {"to_shelf": True, "release_return": False, "reach_back": False, "return_with_box": True}

ANGLE_NAMES: tuple[str, ...] = (
    "heel_raise", "shank_lean", "ankle_roll", "knee_flex", "hip_flex", "hip_roll", "hip_yaw",
    "lumbar_flex", "lumbar_lateral", "lumbar_twist",
    "r_shoulder_flex", "r_shoulder_abd", "r_shoulder_rot", "r_elbow_flex", "r_wrist_flex",
    "r_wrist_dev",
    "l_shoulder_flex", "l_shoulder_abd", "l_shoulder_rot", "l_elbow_flex", "l_wrist_flex",
    "l_wrist_dev",
    "neck_flex", "neck_yaw", "rfoot_x", "rfoot_y", "rfoot_yaw",
    "r_protraction", "l_protraction",
)
_A = {n: i for i, n in enumerate(ANGLE_NAMES)}
_NQ = len(ANGLE_NAMES)
#: Largest protraction of the shoulder girdle (radians): the clavicle turned
#: forward about the sternoclavicular joint by up to 20 deg, within its
#: protraction range (about 30 deg forward of the resting position; Inman,
#: Saunders & Abbott 1944, J. Bone Joint Surg. 26:1-30; Ludewig et al. 2009,
#: J. Bone Joint Surg. Am. 91:378-389): the shoulder joint centre comes about
#: 0.04 statures forward, which is how people reach the floor with a less
#: flexed trunk.
_PROTRACT_MAX = 0.35
# Bounds (radians; metres for rfoot_x / rfoot_y). Knee and elbow flexion >= 0:
# no hyperextension.
_LO = np.array([0.0, -0.3, -0.2, 0.0, -0.3, -0.3, -0.5, -0.3, -0.4, -0.5,
                -0.6, -0.3, -0.8, 0.0, -0.9, -0.4,
                -0.6, -0.3, -0.8, 0.0, -0.9, -0.4,
                -0.6, -0.9, 0.12, -0.35, -0.3,
                -0.2, -0.2])
_HI = np.array([0.45, 0.85, 0.2, 2.3, 1.9, 0.3, 0.7, 1.2, 0.4, 0.7,
                3.0, 1.6, 1.3, 2.5, 0.9, 0.4,
                3.0, 1.6, 1.3, 2.5, 0.9, 0.4,
                0.9, 0.9, 0.75, 0.45, 0.9,
                _PROTRACT_MAX, _PROTRACT_MAX])

#: Segment columns of the truth subject table (metres).
SEGMENT_COLUMNS: tuple[str, ...] = (
    "ball_ankle_m", "ankle_height_m", "shank_m", "thigh_m", "hip_width_m", "trunk_m",
    "shoulder_width_m", "upper_arm_m", "forearm_m", "hand_m", "neck_m", "head_m",
)
_FRACTIONS = np.array([0.076, 0.039, 0.246, 0.245, 0.0955, 0.28,
                       0.207, 0.186, 0.146, 0.0432, 0.075, 0.055])
(_BALL, _ANKH, _SHANK, _THIGH, _HIPW, _TRUNK, _SHW, _UARM, _FARM, _HAND, _NECK,
 _HEAD) = range(12)
_STAT = 12  # column of stature in the body-parameter array
_VERTICAL = np.array([_ANKH, _SHANK, _THIGH, _TRUNK, _NECK])  # stacked from floor to tragion


# ------------------------------------------------------------------ rotations
def _rot(axis: int, a: FloatArray) -> FloatArray:
    c, s = np.cos(a), np.sin(a)
    R = np.zeros((*a.shape, 3, 3))
    i, j = [(1, 2), (2, 0), (0, 1)][axis]
    R[..., axis, axis] = 1.0
    R[..., i, i] = c
    R[..., j, j] = c
    R[..., i, j] = -s
    R[..., j, i] = s
    return R


def _post(R: FloatArray, axis: int, a: FloatArray) -> FloatArray:
    """``R @ rot(axis, a)`` by column operations (no full matrix product)."""
    c, s = np.cos(a)[..., None], np.sin(a)[..., None]
    i, j = [(1, 2), (2, 0), (0, 1)][axis]
    out = np.empty(np.broadcast_shapes(R.shape, (*a.shape, 3, 3)))
    ri, rj = R[..., :, i], R[..., :, j]
    out[..., :, axis] = R[..., :, axis]
    np.multiply(c, ri, out=out[..., :, i])
    out[..., :, i] += s * rj
    np.multiply(c, rj, out=out[..., :, j])
    out[..., :, j] -= s * ri
    return out


def _ap(R: FloatArray, v: FloatArray) -> FloatArray:
    return np.asarray(np.matmul(R, v[..., None])[..., 0])


def _vec(x: FloatArray, y: FloatArray, z: FloatArray) -> FloatArray:
    return np.stack(np.broadcast_arrays(x, y, z), axis=-1)


def _arm(
    R_tr: FloatArray, sh: FloatArray, qa: FloatArray, P: FloatArray, side: float
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    """Elbow, wrist, grip, back of hand for arm angles ``qa`` (..., 6)."""
    zero = np.zeros(qa.shape[:-1])
    R_ua = _post(_post(_post(np.broadcast_to(R_tr, (*qa.shape[:-1], 3, 3)), 1,
                             -side * qa[..., 1]), 0, qa[..., 0]), 2, side * qa[..., 2])
    elb = sh + _ap(R_ua, _vec(zero, zero, -P[..., _UARM]))
    R_fa = _post(R_ua, 0, qa[..., 3])
    wr = elb + _ap(R_fa, _vec(zero, zero, -P[..., _FARM]))
    R_h = _post(_post(R_fa, 0, qa[..., 4]), 1, -side * qa[..., 5])
    grip = wr + _ap(R_h, _vec(zero, zero, -P[..., _HAND]))
    hb = wr + _ap(R_h, _vec(side * 0.018 * P[..., _STAT], zero, -0.5 * P[..., _HAND]))
    return elb, wr, grip, hb


def _fk(q: FloatArray, P: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Joint centres (..., 23, 3) and trunk rotation (..., 3, 3)."""
    H = P[..., _STAT]
    zero = np.zeros(q.shape[:-1])
    out = np.empty((*q.shape[:-1], len(MARKERS), 3))
    g = q.__getitem__
    heel = g((..., 0))
    R_foot = _rot(0, -heel)
    out[..., _I["LBALL"], :] = 0.0
    lank = _ap(R_foot, _vec(zero, -P[..., _BALL], P[..., _ANKH]))
    R_sh = _post(_rot(1, g((..., 2))), 0, -g((..., 1)))
    lkn = lank + _ap(R_sh, _vec(zero, zero, P[..., _SHANK]))
    R_th = _post(R_sh, 0, g((..., 3)))
    lhip = lkn + _ap(R_th, _vec(zero, zero, P[..., _THIGH]))
    R_pel = _post(_post(_post(R_th, 0, -g((..., 4))), 1, g((..., 5))), 2, -g((..., 6)))
    rhip = lhip + _ap(R_pel, _vec(P[..., _HIPW], zero, zero))
    l5 = lhip + _ap(R_pel, _vec(0.5 * P[..., _HIPW], -0.02 * H, 0.055 * H))
    R_tr = _post(_post(_post(R_pel, 0, -g((..., 7))), 1, g((..., 8))), 2, -g((..., 9)))
    c7 = l5 + _ap(R_tr, _vec(zero, zero, P[..., _TRUNK]))
    sst = c7 + _ap(R_tr, _vec(zero, 0.075 * H, -0.03 * H))
    # the clavicles (suprasternal notch to shoulder joint centre) turn forward
    # about the sternoclavicular joint by the protraction angles
    cx, cy = 0.5 * P[..., _SHW], -0.045 * H
    cr, sr = np.cos(g((..., 27))), np.sin(g((..., 27)))
    cl_, sl_ = np.cos(g((..., 28))), np.sin(g((..., 28)))
    rsh = sst + _ap(R_tr, _vec(cx * cr - cy * sr, cx * sr + cy * cr, -0.005 * H))
    lsh = sst + _ap(R_tr, _vec(-cx * cl_ + cy * sl_, cx * sl_ + cy * cl_, -0.005 * H))
    relb, rwr, rgr, rhb = _arm(R_tr, rsh, q[..., 10:16], P, 1.0)
    lelb, lwr, lgr, lhb = _arm(R_tr, lsh, q[..., 16:22], P, -1.0)
    R_hd = _post(_post(R_tr, 0, -g((..., 22))), 2, -g((..., 23)))
    trag = c7 + _ap(R_hd, _vec(zero, 0.012 * H, P[..., _NECK]))
    nas = trag + _ap(R_hd, _vec(zero, 0.985 * P[..., _HEAD], 0.17 * P[..., _HEAD]))
    # right foot on the floor (ball at (x, y, 0)), leg closed analytically
    R_rf = _post(_rot(2, -g((..., 26))), 0, -heel)
    rball = _vec(g((..., 24)), g((..., 25)), zero)
    rank = rball + _ap(R_rf, _vec(zero, -P[..., _BALL], P[..., _ANKH]))
    ls, lt = P[..., _SHANK], P[..., _THIGH]
    v = rank - rhip
    d = np.linalg.norm(v, axis=-1)
    dmax = (ls + lt) * (1.0 - 1e-9)
    dmin = np.abs(lt - ls) + 1e-6
    dc = np.clip(d, dmin, dmax)
    e = v / d[..., None]
    shift = (dc - d)[..., None] * e  # foot lifted toward the hip when out of reach
    rank = rank + shift
    rball = rball + shift
    a = (lt**2 - ls**2 + dc**2) / (2.0 * dc)
    h = np.sqrt(np.maximum(lt**2 - a**2, 0.0))
    fwd = _ap(R_pel, _vec(zero, 1.0 + zero, zero)) + _ap(R_rf, _vec(zero, 1.0 + zero, zero))
    fwd = fwd - np.sum(fwd * e, axis=-1, keepdims=True) * e
    fwd = fwd / np.linalg.norm(fwd, axis=-1, keepdims=True)
    rkn = rhip + a[..., None] * e + h[..., None] * fwd
    for name, val in (
        ("LANKLE", lank), ("LKNEE", lkn), ("LHIP", lhip), ("RBALL", rball), ("RANKLE", rank),
        ("RKNEE", rkn), ("RHIP", rhip), ("L5S1", l5), ("C7T1", c7), ("SUPERSTERNALE", sst),
        ("LSHOULDER", lsh), ("LELBOW", lelb), ("LWRIST", lwr), ("LGRIP", lgr),
        ("LHANDBACK", lhb), ("RSHOULDER", rsh), ("RELBOW", relb), ("RWRIST", rwr),
        ("RGRIP", rgr), ("RHANDBACK", rhb), ("TRAGION", trag), ("NASION", nas),
    ):
        out[..., _I[name], :] = val
    return out, R_tr


def forward_kinematics(angles: FloatArray, body: FloatArray) -> FloatArray:
    """Joint centres of the synthetic skeleton.

    Parameters
    ----------
    angles : ndarray, shape (..., 29)
        Joint angles in radians in the order of :data:`ANGLE_NAMES`
        (``rfoot_x``, ``rfoot_y``: the right ball of foot on the floor, in
        metres; ``r_protraction``, ``l_protraction``: the clavicles turned
        forward about the suprasternale).
    body : ndarray, shape (..., 13)
        Segment lengths in the order of :data:`SEGMENT_COLUMNS` followed by
        stature, metres.

    Returns
    -------
    ndarray, shape (..., 23, 3)
        Joint centres in :data:`MARKERS` order, metres.

    Examples
    --------
    >>> import numpy as np
    >>> from motionreg.synth import ANGLE_NAMES, MARKERS, forward_kinematics
    >>> body = np.array([0.133, 0.068, 0.43, 0.429, 0.167, 0.49, 0.362, 0.326,
    ...                  0.256, 0.076, 0.131, 0.096, 1.75])  # a 1.75 m person
    >>> q = np.zeros(len(ANGLE_NAMES))
    >>> for name, value in (("shank_lean", 0.03), ("knee_flex", 0.05), ("rfoot_x", 0.18)):
    ...     q[ANGLE_NAMES.index(name)] = value
    >>> X = forward_kinematics(q, body)  # standing
    >>> X.shape
    (23, 3)
    >>> X[MARKERS.index("C7T1")].round(3).tolist()
    [0.084, -0.175, 1.512]

    Protraction brings the shoulder forward (the clavicle turns about the
    suprasternale, whose distance to the shoulder does not change):

    >>> q[ANGLE_NAMES.index("r_protraction")] = 0.35
    >>> Xp = forward_kinematics(q, body)
    >>> sh, sst = MARKERS.index("RSHOULDER"), MARKERS.index("SUPERSTERNALE")
    >>> round(float(Xp[sh, 1] - X[sh, 1]), 3)
    0.067
    >>> bool(np.isclose(np.linalg.norm(Xp[sh] - Xp[sst]), np.linalg.norm(X[sh] - X[sst])))
    True
    """
    q = np.asarray(angles, dtype=np.float64)
    P = np.asarray(body, dtype=np.float64)
    if q.shape[-1] != _NQ or P.shape[-1] != len(SEGMENT_COLUMNS) + 1:
        raise SpecError(
            f"Expected angles (..., {_NQ}) and body (..., {len(SEGMENT_COLUMNS) + 1}), "
            f"got {q.shape} and {P.shape}"
        )
    P = np.broadcast_to(P, (*q.shape[:-1], P.shape[-1]))
    return _fk(q, P)[0]


# ------------------------------------------------------------------- geometry
def _seg_dist(p: FloatArray, a: FloatArray, b: FloatArray) -> FloatArray:
    ab = b - a
    t = np.clip(np.sum((p - a) * ab, -1) / np.maximum(np.sum(ab * ab, -1), 1e-12), 0.0, 1.0)
    return np.asarray(np.linalg.norm(p - a - t[..., None] * ab, axis=-1))


_FEET = [_I[m] for m in ("LBALL", "LANKLE", "RBALL", "RANKLE")]
_ABOVE = [i for i in range(len(MARKERS)) if i not in _FEET]


def clearances(positions: FloatArray) -> dict[str, FloatArray]:
    """Body-clearance measures of postures (used by the solver and the tests).

    Parameters
    ----------
    positions : ndarray, shape (..., 23, 3)

    Returns
    -------
    dict
        ``grip_spine`` (..., 2): distance of each grip (right, left) to the
        L5S1-C7T1 segment; ``grip_thigh`` (..., 2): smallest distance of each
        grip to either thigh (hip-knee segment); ``min_z`` (...,): lowest
        joint centre height. Metres.

    Examples
    --------
    >>> import numpy as np
    >>> from motionreg.synth import ANGLE_NAMES, clearances, forward_kinematics
    >>> body = np.array([0.133, 0.068, 0.43, 0.429, 0.167, 0.49, 0.362, 0.326,
    ...                  0.256, 0.076, 0.131, 0.096, 1.75])  # a 1.75 m person
    >>> q = np.zeros(len(ANGLE_NAMES))
    >>> for name, value in (("shank_lean", 0.03), ("knee_flex", 0.05), ("rfoot_x", 0.18)):
    ...     q[ANGLE_NAMES.index(name)] = value
    >>> X = forward_kinematics(q, body)  # standing
    >>> cl = clearances(X)  # the hands hang beside the thighs
    >>> cl["grip_spine"].round(3).tolist(), float(cl["min_z"])
    ([0.297, 0.297], 0.0)
    """
    X = positions
    grips = X[..., [_I["RGRIP"], _I["LGRIP"]], :]
    spine = _seg_dist(grips, X[..., None, _I["L5S1"], :], X[..., None, _I["C7T1"], :])
    th_l = _seg_dist(grips, X[..., None, _I["LHIP"], :], X[..., None, _I["LKNEE"], :])
    th_r = _seg_dist(grips, X[..., None, _I["RHIP"], :], X[..., None, _I["RKNEE"], :])
    return {"grip_spine": spine, "grip_thigh": np.minimum(th_l, th_r),
            "min_z": X[..., 2].min(axis=-1)}


# ------------------------------------------------------- balance (COM, support)
#: Segment inertia parameters of de Leva (1996), *Adjustments to
#: Zatsiorsky-Seluyanov's segment inertia parameters*, J. Biomech. 29:1223-1230,
#: Table 4: mass in % of body mass and longitudinal centre of mass in % of the
#: segment from its first end point, (female, male). Head and hand: the centre
#: of mass is placed at a point of this skeleton (head: 0.2 of the way from
#: tragion to nasion, just in front of the ear canal; hand: the grip, the palm
#: centre, where de Leva's 75-79 % of wrist to third knuckle lies). Foot:
#: de Leva's 40-44 % of heel to toe tip falls about 0.4 of the way from the
#: ankle to the ball of foot (heel 0.5 and toe tip 1.55 ankle-ball lengths
#: behind and ahead of the ankle).
SEGMENT_INERTIA: dict[str, tuple[str, str, tuple[float, float], tuple[float, float]]] = {
    "head": ("TRAGION", "NASION", (6.68, 6.94), (20.0, 20.0)),
    "trunk": ("C7T1", "MIDHIP", (42.57, 43.46), (41.51, 44.86)),
    "upper_arm": ("SHOULDER", "ELBOW", (2.55, 2.71), (57.54, 57.72)),
    "forearm": ("ELBOW", "WRIST", (1.38, 1.62), (45.59, 45.74)),
    "hand": ("GRIP", "GRIP", (0.56, 0.61), (0.0, 0.0)),
    "thigh": ("HIP", "KNEE", (14.78, 14.16), (36.12, 40.95)),
    "shank": ("KNEE", "ANKLE", (4.81, 4.33), (44.16, 44.59)),
    "foot": ("ANKLE", "BALL", (1.29, 1.37), (40.0, 40.0)),
}


def _com_points() -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    """Index pairs and weights of the segment centres (female, male rows)."""
    ia, ib, frac, mass = [], [], [], []
    for a, b, m, f in SEGMENT_INERTIA.values():
        sides = ("L", "R") if a in ("SHOULDER", "ELBOW", "GRIP", "HIP", "KNEE", "ANKLE") else ("",)
        for side in sides:
            def name(x: str, side: str = side) -> str:
                return x if x in ("C7T1", "MIDHIP", "TRAGION", "NASION") else side + x
            ia.append(name(a))
            ib.append(name(b))
            frac.append(np.array(f) / 100.0)
            mass.append(np.array(m) / 100.0)
    return (np.array(ia, dtype=object), np.array(ib, dtype=object), np.array(frac).T,
            np.array(mass).T)


_COM_A, _COM_B, _COM_FRAC, _COM_MASS = _com_points()


def centre_of_mass(
    positions: FloatArray, male: bool | NDArray[np.bool_] = True, *,
    box_mass_ratio: float | FloatArray = 0.0,
) -> FloatArray:
    """Whole-body centre of mass of postures, box included.

    Segment masses and centre-of-mass locations from de Leva (1996), see
    :data:`SEGMENT_INERTIA`; a held box is a point mass at the midpoint of
    the two grips.

    Parameters
    ----------
    positions : ndarray, shape (..., 23, 3)
        Joint centres in :data:`MARKERS` order, metres.
    male : bool or ndarray of bool, shape broadcastable to (...)
        Male (True) or female (False) table.
    box_mass_ratio : float or ndarray, shape broadcastable to (...)
        Box mass over body mass; 0 when no box is held.

    Returns
    -------
    ndarray, shape (..., 3)
        Centre of mass, metres.

    Examples
    --------
    >>> import numpy as np
    >>> from motionreg.synth import ANGLE_NAMES, centre_of_mass, forward_kinematics
    >>> body = np.array([0.133, 0.068, 0.43, 0.429, 0.167, 0.49, 0.362, 0.326,
    ...                  0.256, 0.076, 0.131, 0.096, 1.75])  # a 1.75 m person
    >>> q = np.zeros(len(ANGLE_NAMES))
    >>> for name, value in (("shank_lean", 0.03), ("knee_flex", 0.05), ("rfoot_x", 0.18)):
    ...     q[ANGLE_NAMES.index(name)] = value
    >>> X = forward_kinematics(q, body)  # standing
    >>> centre_of_mass(X, male=True).round(3).tolist()  # about 0.58 statures up
    [0.084, -0.137, 1.009]
    >>> centre_of_mass(X, male=True, box_mass_ratio=0.03).round(3).tolist()  # a box at the hands
    [0.084, -0.136, 1.002]
    """
    X = np.asarray(positions, dtype=np.float64)
    pts = {m: X[..., i, :] for m, i in _I.items()}
    pts["MIDHIP"] = 0.5 * (pts["LHIP"] + pts["RHIP"])
    sex = np.asarray(male, dtype=bool).astype(int)
    frac = _COM_FRAC[sex]  # (..., k)
    mass = _COM_MASS[sex]
    A = np.stack([pts[a] for a in _COM_A], axis=-2)  # (..., k, 3)
    B = np.stack([pts[b] for b in _COM_B], axis=-2)
    C = A + frac[..., None] * (B - A)
    box = np.asarray(box_mass_ratio, dtype=np.float64)[..., None]
    com = np.sum(mass[..., None] * C, axis=-2) + box * 0.5 * (pts["LGRIP"] + pts["RGRIP"])
    return np.asarray(com / (np.sum(mass, axis=-1)[..., None] + box))


def support_polygon(positions: FloatArray, lift_m: float = 0.01) -> FloatArray:
    """Corners of the two feet on the floor, the base of support's vertices.

    Each foot is a rectangle on the floor from the heel (half the
    ankle-to-ball distance behind the ankle) to the toe tip (0.55 of it
    beyond the ball: foot length 0.152 H with the ankle-ball distance
    0.076 H, Drillis & Contini), 0.72 ankle-ball lengths wide (foot breadth
    0.055 H). A foot whose ball of foot is more than ``lift_m`` above the
    floor (stepping) gives no support: its corners repeat the other foot's.

    Parameters
    ----------
    positions : ndarray, shape (..., 23, 3)
    lift_m : float, default 0.01
        Height of the ball of foot above which a foot is lifted, metres.

    Returns
    -------
    ndarray, shape (..., 8, 2)
        Floor (x, y) of the corners, metres.

    Examples
    --------
    >>> import numpy as np
    >>> from motionreg.synth import ANGLE_NAMES, forward_kinematics, support_polygon
    >>> body = np.array([0.133, 0.068, 0.43, 0.429, 0.167, 0.49, 0.362, 0.326,
    ...                  0.256, 0.076, 0.131, 0.096, 1.75])  # a 1.75 m person
    >>> q = np.zeros(len(ANGLE_NAMES))
    >>> for name, value in (("shank_lean", 0.03), ("knee_flex", 0.05), ("rfoot_x", 0.18)):
    ...     q[ANGLE_NAMES.index(name)] = value
    >>> X = forward_kinematics(q, body)  # standing
    >>> V = support_polygon(X)
    >>> V.shape
    (8, 2)
    >>> V[:2].round(3).tolist()  # the left heel's corners, behind the ankle
    [[-0.048, -0.2], [0.048, -0.2]]
    """
    X = np.asarray(positions, dtype=np.float64)
    out: list[FloatArray] = []
    for side in ("L", "R"):
        ank = X[..., _I[side + "ANKLE"], :2]
        ball = X[..., _I[side + "BALL"], :2]
        d = ball - ank
        ln = np.linalg.norm(d, axis=-1, keepdims=True)
        f = d / np.maximum(ln, 1e-9)
        lat = np.stack([f[..., 1], -f[..., 0]], axis=-1)
        heel = ank - 0.5 * ln * f
        toe = ball + 0.55 * ln * f
        w = 0.36 * ln * lat
        out += [heel - w, heel + w, toe - w, toe + w]
    V = np.stack(out, axis=-2)
    # a foot whose ball is more than 1 cm off the floor (a step) supports nothing:
    # its corners are replaced by the other foot's
    for me, other in ((slice(0, 4), slice(4, 8)), (slice(4, 8), slice(0, 4))):
        side = "L" if me.start == 0 else "R"
        up = X[..., _I[side + "BALL"], 2] > lift_m
        V[..., me, :] = np.where(up[..., None, None], V[..., other, :], V[..., me, :])
    return V


def _balance_point(X: FloatArray) -> FloatArray:
    """Where a standing person keeps the centre of mass (..., 2): between the
    feet, 0.3 of the ankle-ball distance ahead of the ankles (about 4 cm for a
    1.75 m person; quiet standing, Winter 1995, Gait Posture 3:193-214)."""
    ank = 0.5 * (X[..., _I["LANKLE"], :2] + X[..., _I["RANKLE"], :2])
    ball = 0.5 * (X[..., _I["LBALL"], :2] + X[..., _I["RBALL"], :2])
    return np.asarray(ank + 0.3 * (ball - ank))


_PAIRS = np.array([(i, j) for i in range(8) for j in range(i + 1, 8)])


def support_margin(positions: FloatArray, com: FloatArray, lift_m: float = 0.01) -> FloatArray:
    """Signed distance of the centre of mass's floor projection to the edge of
    the base of support (the convex hull of :func:`support_polygon`): positive
    inside, negative outside, metres.

    Computed from the support function of the hull: ``min over directions n
    of (max_i V_i . n - c . n)``, over the normals of every pair of corners
    (which include the normals of the hull's edges). Inside the hull this is
    exactly the distance to its edge; outside, the sign is exact and the size
    is at most the distance (exact when the nearest point is on an edge
    rather than a corner).

    Parameters
    ----------
    positions : ndarray, shape (..., 23, 3)
    com : ndarray, shape (..., 3)
    lift_m : float, default 0.01
        See :func:`support_polygon`.

    Returns
    -------
    ndarray, shape (...)

    Examples
    --------
    >>> import numpy as np
    >>> from motionreg.synth import (ANGLE_NAMES, centre_of_mass, forward_kinematics,
    ...                              support_margin)
    >>> body = np.array([0.133, 0.068, 0.43, 0.429, 0.167, 0.49, 0.362, 0.326,
    ...                  0.256, 0.076, 0.131, 0.096, 1.75])  # a 1.75 m person
    >>> q = np.zeros(len(ANGLE_NAMES))
    >>> for name, value in (("shank_lean", 0.03), ("knee_flex", 0.05), ("rfoot_x", 0.18)):
    ...     q[ANGLE_NAMES.index(name)] = value
    >>> X = forward_kinematics(q, body)  # standing
    >>> com = centre_of_mass(X)
    >>> round(float(support_margin(X, com)), 3)  # 6 cm inside the feet
    0.063
    >>> round(float(support_margin(X, com + [0.0, 0.5, 0.0])), 3)  # half a metre ahead: outside
    -0.29
    """
    V = support_polygon(positions, lift_m)  # (..., 8, 2)
    e = V[..., _PAIRS[:, 1], :] - V[..., _PAIRS[:, 0], :]  # (..., 28, 2)
    n = np.stack([-e[..., 1], e[..., 0]], axis=-1)
    ln = np.linalg.norm(n, axis=-1, keepdims=True)
    n = n / np.maximum(ln, 1e-12)
    n = np.concatenate([n, -n], axis=-2)  # (..., 56, 2)
    nx, ny = n[..., :, None, 0], n[..., :, None, 1]
    h = np.max(nx * V[..., None, :, 0] + ny * V[..., None, :, 1], axis=-1)  # (..., 56)
    c = np.asarray(com, dtype=np.float64)
    gap = h - nx[..., 0] * c[..., None, 0] - ny[..., 0] * c[..., None, 1]
    degenerate = np.concatenate([ln[..., 0], ln[..., 0]], axis=-1) < 1e-9  # repeated corners
    return np.asarray(np.min(np.where(degenerate, np.inf, gap), axis=-1))


# ------------------------------------------------------------- posture solve
@dataclass
class _Problem:
    P: FloatArray  # (N, 13)
    tr: FloatArray  # (N, 3) right grip target
    tl: FloatArray  # (N, 3) left grip target
    wh: FloatArray  # (N,) hand weight
    c: FloatArray  # (N, NQ) comfortable posture
    w: FloatArray  # (N, NQ) comfort weights
    gaze: FloatArray  # (N, 3) gaze target
    male: NDArray[np.bool_]  # (N,) segment table
    box: FloatArray  # (N,) box mass / body mass (0: no box held)
    upright: FloatArray  # (N,) weight of the trunk's lean from the vertical (standing)
    balance: bool = True  # include the balance residuals


def _residuals(q: FloatArray, pb: _Problem) -> FloatArray:
    """Residuals for postures q (N, k, NQ) of problems broadcast over k."""
    P = pb.P[:, None, :]
    X, _ = _fk(q, np.broadcast_to(P, (*q.shape[:-1], P.shape[-1])))
    wh = pb.wh[:, None, None]
    r_hand = np.concatenate([wh * (X[..., _I["RGRIP"], :] - pb.tr[:, None]),
                             wh * (X[..., _I["LGRIP"], :] - pb.tl[:, None])], axis=-1)
    r_comf = pb.w[:, None] * (q - pb.c[:, None])
    r_floor = 300.0 * np.maximum(0.02 - X[..., _ABOVE, 2], 0.0)
    cl = clearances(X)
    r_clear = np.concatenate([300.0 * np.maximum(0.18 - cl["grip_spine"], 0.0),
                              300.0 * np.maximum(0.13 - cl["grip_thigh"], 0.0)], axis=-1)
    # the commanded right ankle (before the leg closure lifts an unreachable foot)
    zero = np.zeros(q.shape[:-1])
    R_rf = _post(_rot(2, -q[..., 26]), 0, -q[..., 0])
    Pq = np.broadcast_to(P, (*q.shape[:-1], P.shape[-1]))
    rank = _vec(q[..., 24], q[..., 25], zero) + _ap(R_rf, _vec(zero, -Pq[..., _BALL],
                                                              Pq[..., _ANKH]))
    leg = np.linalg.norm(rank - X[..., _I["RHIP"], :], axis=-1)
    r_leg = 300.0 * np.maximum(leg / (pb.P[:, None, _SHANK] + pb.P[:, None, _THIGH]) - 0.995, 0.0)
    look = X[..., _I["NASION"], :] - X[..., _I["TRAGION"], :]
    look = look / np.linalg.norm(look, axis=-1, keepdims=True)
    want = pb.gaze[:, None] - X[..., _I["TRAGION"], :]
    want = want / np.linalg.norm(want, axis=-1, keepdims=True)
    # the face looks about 0.3 rad above the gaze line (eyes look down)
    r_gaze = 0.6 * (look - want - np.array([0.0, 0.0, 0.3]))
    # standing, people hold the trunk (mid-hip to C7/T1) upright whatever the
    # lean of the legs
    tv = X[..., _I["C7T1"], :] - 0.5 * (X[..., _I["LHIP"], :] + X[..., _I["RHIP"], :])
    r_up = pb.upright[:, None, None] * tv[..., :2] / np.linalg.norm(tv, axis=-1, keepdims=True)
    # balance: the centre of mass over the feet (soft), and at
    # least _MARGIN_SOLVE inside the base of support (hard)
    if pb.balance:
        com = centre_of_mass(X, pb.male[:, None], box_mass_ratio=pb.box[:, None])
        r_bal = np.concatenate([
            _BALANCE_W * (com[..., :2] - _balance_point(X)),
            300.0 * np.maximum(_MARGIN_SOLVE - support_margin(X, com), 0.0)[..., None]],
            axis=-1)
    else:
        r_bal = np.zeros((*q.shape[:-1], 0))
    return np.concatenate([r_hand, r_comf, r_floor, r_clear, r_leg[..., None], r_gaze, r_up,
                           r_bal],
                          axis=-1)


def _costs(q: FloatArray, pb: _Problem) -> FloatArray:
    """Solver costs (N,) of postures q (N, NQ) of the problems."""
    r = _residuals(q[:, None], pb)[:, 0]
    return np.asarray(np.sum(r * r, axis=-1))


def _subset(pb: _Problem, idx: NDArray[np.int_]) -> _Problem:
    """The problems ``idx`` of ``pb``."""
    return _Problem(**{f: getattr(pb, f)[idx] for f in pb.__dataclass_fields__
                       if f != "balance"}, balance=pb.balance)


def _restart(pb: _Problem, q: FloatArray, shelf: NDArray[np.bool_], target: NDArray[np.int_],
             strat: NDArray[np.int_], ratio: float = 3.0) -> FloatArray:
    """Solve again the shelf postures whose cost is more than ``ratio`` times the
    median (plus 0.5) of the postures of the same shelf and strategy, starting
    from the lowest-cost one of those; keep the better. Returns postures (N, NQ)."""
    cost = _costs(q, pb)
    key = np.where(shelf, target * len(STRATEGIES) + strat, -1)
    redo, start = [], []
    for k in np.unique(key[key >= 0]):
        rows = np.flatnonzero(key == k)
        med = np.median(cost[rows])
        bad = rows[cost[rows] > ratio * med + 0.5]
        if bad.size and bad.size < rows.size:
            redo.append(bad)
            start.append(np.full(bad.size, rows[np.argmin(cost[rows])]))
    if not redo:
        return q
    ri, si = np.concatenate(redo), np.concatenate(start)
    sub = _subset(pb, ri)
    q2 = _solve(replace(sub, balance=False), q[si], n_iter=15, progress=False)
    q2 = _solve(sub, q2, n_iter=20, progress=False)
    better = _costs(q2, sub) < cost[ri]
    q = q.copy()
    q[ri[better]] = q2[better]
    return q


def _margins(q: FloatArray, pb: _Problem) -> FloatArray:
    """Balance margins (N,) of postures q (N, NQ) of the problems, metres."""
    X = _fk(q, pb.P)[0]
    return support_margin(X, centre_of_mass(X, pb.male, box_mass_ratio=pb.box))


def _solve(pb: _Problem, q0: FloatArray, *, n_iter: int, progress: bool) -> FloatArray:
    """Batched projected Levenberg-Marquardt; returns postures (N, NQ)."""
    n = q0.shape[0]
    q = np.clip(q0, _LO, _HI)
    lam = np.full(n, 1e-2)
    eps = 1e-6
    steps = np.vstack([np.zeros(_NQ), eps * np.eye(_NQ)])  # (NQ+1, NQ)
    r = _residuals(q[:, None], pb)[:, 0]
    cost = np.sum(r * r, axis=-1)
    for _ in track(range(n_iter), "Solving postures", enabled=progress):
        rr = _residuals(q[:, None, :] + steps[None], pb)  # (N, NQ+1, R)
        r = rr[:, 0]
        J = (rr[:, 1:] - r[:, None]) / eps  # (N, NQ, R)
        JtJ = J @ np.swapaxes(J, 1, 2)
        g = J @ r[..., None]
        diag = np.einsum("nii->ni", JtJ)
        A = JtJ + (lam[:, None] * (diag + 1e-6))[..., None] * np.eye(_NQ)
        dq = -np.linalg.solve(A, g)[..., 0]
        qn = np.clip(q + dq, _LO, _HI)
        rn = _residuals(qn[:, None], pb)[:, 0]
        cn = np.sum(rn * rn, axis=-1)
        ok = cn < np.sum(r * r, axis=-1)
        q = np.where(ok[:, None], qn, q)
        cost = np.where(ok, cn, cost)
        lam = np.where(ok, np.maximum(lam * 0.3, 1e-7), np.minimum(lam * 10.0, 1e7))
    return q


def _min_norm_step(
    J: FloatArray, r: FloatArray, q: FloatArray, lo: FloatArray, hi: FloatArray,
    active_set: bool = True,
) -> FloatArray:
    """Minimum-norm Gauss-Newton step ``dq`` (M, D) for J (M, E, D) dq = -r (M, E),
    freezing the coordinates at a bound that the step would push beyond it."""
    free = np.ones(q.shape, dtype=bool)
    dq = np.zeros_like(q)
    for _ in range(3):
        Jf = J * free[:, None, :]
        JJt = Jf @ np.swapaxes(Jf, 1, 2)
        damp = 1e-10 + 1e-6 * np.trace(JJt, axis1=1, axis2=2)
        JJt = JJt + damp[:, None, None] * np.eye(J.shape[1])
        dq = -(np.swapaxes(Jf, 1, 2) @ np.linalg.solve(JJt, r[..., None]))[..., 0]
        big = np.max(np.abs(dq), axis=1, keepdims=True)
        dq = dq * np.minimum(1.0, 0.15 / np.maximum(big, 1e-300))  # trust region
        out = ((q <= lo + 1e-12) & (dq < 0)) | ((q >= hi - 1e-12) & (dq > 0))
        if not active_set or not np.any(out & free):
            break
        free &= ~out
    return dq


def _fix_grip(
    q: FloatArray, P: FloatArray, target: FloatArray, side: float, n_iter: int = 25
) -> tuple[FloatArray, FloatArray]:
    """Correct one arm's angles of postures ``q`` (M, NQ) so its grip meets
    ``target`` (M, 3); minimum-norm Gauss-Newton, the trunk left as it is.

    Returns the corrected postures and the final grip error (M,), metres.
    """
    q = q.copy()
    X, R_tr = _fk(q, P)
    j = 10 if side > 0 else 16
    sh = X[:, _I["RSHOULDER" if side > 0 else "LSHOULDER"]]
    eps = 1e-7
    steps = np.vstack([np.zeros(6), eps * np.eye(6)])
    act = np.arange(q.shape[0])
    for _ in range(n_iter):
        qa = q[act, None, j:j + 6] + steps[None]
        grip = _arm(R_tr[act, None], sh[act, None], qa, P[act, None], side)[2]  # (m, 7, 3)
        r = grip[:, 0] - target[act]
        keep = np.max(np.abs(r), axis=1) > 1e-13
        act, r, grip = act[keep], r[keep], grip[keep]
        if act.size == 0:
            break
        J = np.swapaxes((grip[:, 1:] - grip[:, :1]) / eps, 1, 2)  # (m, 3, 6)
        dq = _min_norm_step(J, r, q[act, j:j + 6], _LO[j:j + 6], _HI[j:j + 6])
        q[act, j:j + 6] = np.clip(q[act, j:j + 6] + dq, _LO[j:j + 6], _HI[j:j + 6])
    grip = _arm(R_tr, sh, q[:, j:j + 6], P, side)[2]
    return q, np.linalg.norm(grip - target, axis=-1)


def _fix_width(
    q: FloatArray, P: FloatArray, width: float, *, both: bool, n_iter: int = 15,
    active_set: bool = True,
) -> tuple[FloatArray, FloatArray]:
    """Correct arm angles so the grips are exactly ``width`` apart.

    One equation, |LGRIP - RGRIP| = width, solved by minimum-norm
    Gauss-Newton on the left arm's 6 angles (and the right arm's when
    ``both``), trunk untouched. Returns the corrected postures (M, NQ) and
    the final width error (M,), metres.
    """
    q = q.copy()
    X, R_tr = _fk(q, P)
    rsh, lsh = X[:, None, _I["RSHOULDER"]], X[:, None, _I["LSHOULDER"]]
    eps = 1e-7
    steps = np.vstack([np.zeros(6), eps * np.eye(6)])
    Rt, Pp = R_tr[:, None], P[:, None]
    act = np.arange(q.shape[0])
    for _ in range(n_iter):
        gr = _arm(Rt[act], rsh[act], q[act, None, 10:16] + steps[None], Pp[act], 1.0)[2]
        gl = _arm(Rt[act], lsh[act], q[act, None, 16:22] + steps[None], Pp[act], -1.0)[2]
        dist = np.linalg.norm(gl[:, 0] - gr[:, 0], axis=-1)
        r = dist - width
        keep = np.abs(r) > 1e-13
        act, r, dist, gr, gl = act[keep], r[keep], dist[keep], gr[keep], gl[keep]
        if act.size == 0:
            break
        jl = (np.linalg.norm(gl[:, 1:] - gr[:, :1], axis=-1) - dist[:, None]) / eps
        jr = (np.linalg.norm(gl[:, :1] - gr[:, 1:], axis=-1) - dist[:, None]) / eps
        if not both:
            jr = np.zeros_like(jr)
        J = np.concatenate([jr, jl], axis=1)  # (M, 12)
        dq = _min_norm_step(J[:, None, :], r[:, None], q[act, 10:22], _LO[10:22], _HI[10:22],
                            active_set=active_set)
        q[act, 10:22] = np.clip(q[act, 10:22] + dq, _LO[10:22], _HI[10:22])
    X = _fk(q, P)[0]
    err = np.abs(np.linalg.norm(X[:, _I["LGRIP"]] - X[:, _I["RGRIP"]], axis=-1) - width)
    return q, err


def _gauss_newton(
    q: FloatArray, P: FloatArray, dofs: NDArray[np.int_], residual: Any, *, eps: float,
    n_iter: int,
) -> tuple[FloatArray, FloatArray]:
    """Minimum-norm Gauss-Newton on the angles ``dofs`` of postures ``q`` (M, NQ)
    toward ``residual(X) = 0``, ``X`` (M, k, 23, 3) the joint centres of k
    postures of each (``residual`` returns (M, k, E)); forward-difference
    Jacobian with step ``eps``, bounds respected. Returns the postures and
    their joint centres (M, 23, 3)."""
    q = q.copy()
    steps = np.zeros((dofs.size + 1, _NQ))
    steps[np.arange(1, dofs.size + 1), dofs] = eps
    Pb = np.broadcast_to(P[:, None], (P.shape[0], dofs.size + 1, P.shape[1]))
    for _ in range(n_iter):
        r = residual(_fk(q[:, None] + steps[None], Pb)[0])
        J = np.swapaxes((r[:, 1:] - r[:, :1]) / eps, 1, 2)  # (M, E, D)
        dq = _min_norm_step(J, r[:, 0], q[:, dofs], _LO[dofs], _HI[dofs])
        q[:, dofs] = np.clip(q[:, dofs] + dq, _LO[dofs], _HI[dofs])
    return q, _fk(q, P)[0]


def _fix_body(
    q: FloatArray, P: FloatArray, target: FloatArray, n_iter: int = 25
) -> tuple[FloatArray, FloatArray]:
    """Put the right grip on ``target`` (M, 3) using every body angle but the
    left arm and the right foot (minimum-norm Gauss-Newton). For the few
    postures where the arm alone cannot reach. Returns the postures and the
    grip errors (M,), metres."""
    def residual(X: FloatArray) -> FloatArray:
        return np.asarray(X[:, :, _I["RGRIP"]] - target[:, None])

    q, X = _gauss_newton(q, P, np.r_[0:16, 22:24, 27], residual, eps=1e-7, n_iter=n_iter)
    return q, np.linalg.norm(X[:, _I["RGRIP"]] - target, axis=-1)


def _fix_balance(
    q: FloatArray, P: FloatArray, target: FloatArray, male: NDArray[np.bool_],
    box: FloatArray, n_iter: int = 20,
) -> tuple[FloatArray, FloatArray]:
    """Bring the centre of mass of postures ``q`` (M, NQ) ``_MARGIN_SOLVE``
    inside the base of support, the right grip kept on ``target`` (M, 3):
    minimum-norm Gauss-Newton on every angle but the left arm's, the right
    foot's floor position included (a step). For the few solved postures the
    posture solver leaves off balance. Returns the postures and their margins.
    """
    def residual(X: FloatArray) -> FloatArray:
        mg = support_margin(X, centre_of_mass(X, male[:, None], box_mass_ratio=box[:, None]))
        return np.concatenate([X[:, :, _I["RGRIP"]] - target[:, None],
                               np.minimum(mg - _MARGIN_SOLVE - 0.005, 0.0)[..., None]], axis=-1)

    q, X = _gauss_newton(q, P, np.r_[0:16, 22:26, 27], residual, eps=1e-6, n_iter=n_iter)
    return q, support_margin(X, centre_of_mass(X, male, box_mass_ratio=box))


def _hands_on(
    q: FloatArray, P: FloatArray, target: FloatArray, width: float
) -> tuple[FloatArray, FloatArray]:
    """Right grip exactly on ``target``, left grip exactly ``width`` away.
    Returns postures and the larger of the two errors (M,), metres."""
    q, e_r = _fix_grip(q, P, target, 1.0)
    bad = e_r > 1e-10
    if np.any(bad):
        q[bad], e_r[bad] = _fix_body(q[bad], P[bad], target[bad])
    q, e_w = _fix_width(q, P, width, both=False)
    return q, np.maximum(e_r, e_w)


# -------------------------------------------------------------- the subjects
def _subjects(n: int, rng: np.random.Generator) -> tuple[pd.DataFrame, FloatArray]:
    u = (rng.permutation(n) + rng.uniform(0.1, 0.9, n)) / n
    stature = 1.50 + 0.45 * u
    sex = np.where(rng.permutation(n) % 2 == 0, "F", "M")
    age = rng.uniform(20.0, 60.0, n).round(0)
    bmi = rng.normal(24.5, 3.0, n).clip(18.5, 34.0)
    weight = (bmi * stature**2).round(1)
    fac = 1.0 + 0.03 * rng.standard_normal((n, 12))
    # the segments stacked from the floor to the neck add up to the same share
    # of stature for everybody (proportions vary, stature is the stature)
    fac[:, _VERTICAL] *= (_FRACTIONS[_VERTICAL].sum()
                          / (fac[:, _VERTICAL] @ _FRACTIONS[_VERTICAL]))[:, None]
    seg = stature[:, None] * _FRACTIONS[None] * fac
    P = np.hstack([seg, stature[:, None]])
    table = pd.DataFrame({
        "subject": [f"S{i + 1:02d}" for i in range(n)],
        "stature_m": stature.round(4), "age": age.astype(int), "sex": sex,
        "weight_kg": weight,
    })
    P[:, _STAT] = table["stature_m"].to_numpy()
    return table, P


def nominal_targets(n_targets: int = 30) -> FloatArray:
    """The shelf targets for a 1.75 m subject (fixed design, seed-independent).

    Heights are stratified over 0.12-1.8 m (target 1 lowest), lateral offset
    0-0.6 m to the right of the left ball of foot, forward distance 0.3-0.8 m
    (nearer at the extremes of height, where reach is shorter; 0.15-0.3 m
    at the floor, where a box sits just ahead of the feet).

    Returns
    -------
    ndarray, shape (n_targets, 3)
        Right-grip positions (x right, y forward, z up), metres.

    Examples
    --------
    >>> from motionreg.synth import nominal_targets
    >>> nominal_targets(3).round(3).tolist()
    [[0.182, 0.448, 0.393], [0.472, 0.35, 1.101], [0.236, 0.525, 1.563]]
    """
    if n_targets < 1:
        raise SpecError(f"n_targets must be a positive integer, got {n_targets}")
    rng = np.random.default_rng(20030101)
    z = 0.12 + 1.68 * (np.arange(n_targets) + rng.uniform(0.2, 0.8, n_targets)) / n_targets
    if n_targets == 1:
        z = np.array([1.0])
    x = rng.uniform(0.0, 0.6, n_targets)
    ymax = 0.8 - 0.38 * np.abs(z - 1.05) / 0.85
    # low shelves come nearer the feet: a box on the floor sits 0.15-0.3 m ahead
    # of the left ball of foot (0.3 m to ymax from 0.45 m up)
    low = np.clip((0.45 - z) / 0.38, 0.0, 1.0)
    ymin = 0.3 - 0.15 * low
    ymax = np.minimum(ymax, 0.3 + (1.0 - low) * (ymax - 0.3))
    y = ymin + rng.uniform(0.0, 1.0, n_targets) * (ymax - ymin)
    return np.column_stack([x, y, z])


# -------------------------------------------------------------- main routine
def _minjerk(s: FloatArray) -> FloatArray:
    s = np.clip(s, 0.0, 1.0)
    return np.asarray(s**3 * (10.0 - 15.0 * s + 6.0 * s * s))


_GROUP_LAG = np.zeros((_NQ, 2))
for _names, _ab in (
    (("heel_raise", "shank_lean", "ankle_roll", "knee_flex", "hip_flex", "hip_roll", "hip_yaw",
      "rfoot_x", "rfoot_y", "rfoot_yaw"), (0.0, 0.12)),
    (("lumbar_flex", "lumbar_lateral", "lumbar_twist"), (0.03, 0.08)),
    (("r_shoulder_flex", "r_shoulder_abd", "r_shoulder_rot", "l_shoulder_flex",
      "l_shoulder_abd", "l_shoulder_rot", "r_protraction", "l_protraction"), (0.06, 0.04)),
    (("r_elbow_flex", "l_elbow_flex"), (0.10, 0.0)),
    (("r_wrist_flex", "r_wrist_dev", "l_wrist_flex", "l_wrist_dev"), (0.12, 0.0)),
):
    for _n in _names:
        _GROUP_LAG[_A[_n]] = _ab
_BUMP_SD = np.zeros(_NQ)
_BUMP_SD[[_A[n] for n in ("knee_flex", "hip_flex", "shank_lean")]] = 0.04
_BUMP_SD[[_A[n] for n in ("lumbar_flex", "lumbar_lateral", "lumbar_twist", "hip_yaw")]] = 0.05
_BUMP_SD[10:13] = 0.12
_BUMP_SD[16:19] = 0.12
_BUMP_SD[[13, 19]] = 0.15
_BUMP_SD[[14, 15, 20, 21]] = 0.08
_BUMP_SD[[22, 23]] = 0.08
_BUMP_SD[[27, 28]] = 0.03
# ---- variation: every standard deviation below was calibrated (issue 19; the
#      figures and the command are in the module docstring and docs/results.md)
#: Per-repeat perturbation of the end postures (radians; metres for the right
#: foot). The leg angles at the root of the foot-anchored chain get little.
_PERTURB_SD = np.zeros(_NQ)
_PERTURB_SD[[_A[n] for n in ("heel_raise", "shank_lean", "ankle_roll", "hip_roll")]] = 0.008
_PERTURB_SD[[_A[n] for n in ("knee_flex", "hip_flex", "hip_yaw")]] = 0.02
_PERTURB_SD[7:10] = 0.02
_PERTURB_SD[10:22] = 0.05
_PERTURB_SD[22:24] = 0.08
_PERTURB_SD[24:26] = 0.01
_PERTURB_SD[26] = 0.04
_PERTURB_SD[27:29] = 0.02
#: Per-person offsets of the comfortable posture (radians): knees, hips, spine,
#: arms and head only; the ankles are left to balance.
_STYLE_SD = np.zeros(_NQ)
_STYLE_SD[[_A[n] for n in ("knee_flex", "hip_flex", "lumbar_flex")]] = 0.05
_STYLE_SD[[_A[n] for n in ("hip_yaw", "lumbar_twist", "lumbar_lateral")]] = 0.02
_STYLE_SD[10:22] = 0.05
_STYLE_SD[22:24] = 0.05
_STYLE_SD[27:29] = 0.05
#: Where the per-person offsets apply at the rest postures (arms and head).
_REST_STYLE = np.zeros(_NQ)
_REST_STYLE[10:24] = 1.0
_REST_STYLE[27:29] = 1.0
_REPEAT = 0.75  # per-repeat noise: times _PERTURB_SD (end postures) and _BUMP_SD (excursion)
_INTERACT = 2.7  # per person and shelf, shared by the repeats: times _PERTURB_SD ...
_INTERACT_BUMP = 1.6  # ... and times _BUMP_SD
_STYLE = 0.5  # scale of the per-person style (_STYLE_SD, _WSTYLE_SD, _BUMP_STYLE)
_WSTYLE_SD = 0.2  # log-sd of the per-person comfort weights
_BUMP_STYLE = 0.5  # per-person share of the mid-motion excursion, times _BUMP_SD
_REST_SD = 0.015  # per-person offset of the rest hand position, metres
_REST_NOISE_M = 0.01  # per-repeat offset of the rest hand position, metres
_SPEED_SD = 0.15  # log-sd of the per-person speed factor
_DUR_A, _DUR_B, _DUR_SD = 0.35, 0.22, 0.07  # duration law (s) and its per-repeat log-sd
_LAG_SD = 0.025  # per-repeat sd of the joint lags (normalised time)
_SHELF_LAG = 0.0  # lags at the shelf end of a phase, relative to a rest end
_REST_EXP, _SHELF_EXP = 2.0, 0.7  # velocity-profile exponents at rest and shelf ends
#: Balance: the solver keeps the centre of mass _MARGIN_SOLVE inside the base of
#: support; a repeat's posture is rejected below _MARGIN_MIN, and motion frames
#: below _MARGIN_MIN are leaned back by the ankles.
_MARGIN_SOLVE, _MARGIN_MIN, _BALANCE_W = 0.03, 0.01, 4.0
_UPRIGHT_W = 3.0  # weight of the trunk's lean in standing postures (per radian, about)

#: Lifting strategies, in the order of the knee-bending score.
STRATEGIES: tuple[str, ...] = ("stoop", "semi-squat", "squat")
#: Comfortable (knee, shank lean, hip, lumbar, heel raise) at the deepest
#: reach of each strategy, and standing; radians.
_DEEP = np.array([[0.60, -0.10, 1.00, 0.60, 0.0],
                  [1.25, 0.45, 1.40, 0.60, 0.05],
                  [2.20, 0.85, 1.75, 0.40, 0.30]])
_STAND = np.array([0.05, 0.03, 0.0, 0.03, 0.0])
#: Comfort weights of (knee, shank lean, hip, lumbar) per strategy, and standing.
_DEEP_W = np.array([[4.0, 4.0, 0.6, 0.8], [2.5, 1.5, 0.8, 1.2], [4.0, 1.5, 1.0, 2.0]])
_STAND_W = np.array([4.0, 1.5, 10.0, 10.0])
_STRATEGY_CUTS = (1.48, 2.385)  # semi-squat and squat above these scores


def _lowness(tz: FloatArray) -> FloatArray:
    """0 for a grip above 0.45 statures, 1 at or below 0.07: how low the reach is."""
    return np.asarray(np.clip((0.45 - tz) / 0.38, 0.0, 1.0))


def strategy_of(preference: FloatArray, shelf_z_over_stature: FloatArray,
                box_width_m: float | FloatArray) -> NDArray[np.int_]:
    """Lifting strategy (index into :data:`STRATEGIES`) of a person at a shelf.

    The knee-bending score is the person's preference (standard normal over
    people) plus twice the lowness of the shelf (0 above 0.45 statures, 1 at
    0.07), less 1 per 0.3 m of box width beyond 0.3 m (a box that does not
    pass between the knees is lifted in front of them, which favours the
    stoop). Scores above 1.48 semi-squat, above 2.385 squat (and only where
    the lowness is above 0.3 and 0.4: nobody squats to a shelf at the hips):
    at the floor with a 0.3 m box, 30 % of people stoop, 35 % semi-squat and
    35 % squat, and each person switches abruptly at heights of their own.

    Parameters
    ----------
    preference : ndarray, shape (n,)
    shelf_z_over_stature : ndarray, shape (n,)
        Grip height on the shelf over stature.
    box_width_m : float or ndarray, shape (n,)

    Returns
    -------
    ndarray of int, shape (n,)

    Examples
    --------
    >>> import numpy as np
    >>> from motionreg.synth import STRATEGIES, strategy_of
    >>> pref = np.array([-1.0, 0.0, 1.0])  # three people, knee-bending preference
    >>> [STRATEGIES[k] for k in strategy_of(pref, np.full(3, 0.05), 0.3)]  # at the floor
    ['stoop', 'semi-squat', 'squat']
    >>> [STRATEGIES[k] for k in strategy_of(pref, np.full(3, 0.6), 0.3)]  # above the knees
    ['stoop', 'stoop', 'stoop']
    """
    lam = _lowness(np.asarray(shelf_z_over_stature))
    score = np.asarray(preference) + 2.0 * lam - (np.asarray(box_width_m) - 0.3) / 0.3
    return np.asarray(((score > _STRATEGY_CUTS[0]) & (lam > 0.3)).astype(int)
                      + ((score > _STRATEGY_CUTS[1]) & (lam > 0.4)))


def _comfort(strat: NDArray[np.int_], tz: FloatArray, shelf: NDArray[np.bool_]
             ) -> tuple[FloatArray, FloatArray]:
    """Comfortable postures (n, NQ) and their weights (n, NQ) (arms, head and
    right foot are set by the caller)."""
    n = strat.size
    lam = np.where(shelf, _lowness(tz), 0.0)
    # a stoop bends the trunk from higher up than the knees bend
    lam_t = np.where(shelf, np.clip((0.62 - tz) / 0.55, 0.0, 1.0), 0.0)
    # once adopted, a knee-bending strategy bends the knees at least half-way:
    # the switch is abrupt
    lk = np.where(strat == 0, lam, 0.5 + 0.5 * lam)
    lt = np.where(strat == 0, lam_t, lk)
    deep = _DEEP[strat]
    legs = _STAND + np.column_stack([lk, lk, lt, lt, lk]) * (deep - _STAND)
    c = np.zeros((n, _NQ))
    cols = [_A[x] for x in ("knee_flex", "shank_lean", "hip_flex", "lumbar_flex", "heel_raise")]
    c[:, cols] = legs
    c[:, _A["heel_raise"]] += 2.0 * np.clip(tz - 0.95, 0.0, None)
    w = np.full((n, _NQ), 0.3)
    w[:, [_A["heel_raise"], _A["ankle_roll"], _A["hip_roll"], _A["lumbar_lateral"]]] = 3.0
    ww = np.where(shelf[:, None], _DEEP_W[strat], _STAND_W[None])
    w[:, cols[:4]] = ww
    w[:, _A["lumbar_twist"]] = 1.0
    w[:, _A["hip_yaw"]] = 1.0
    w[:, [13, 19]] = 1.0
    w[:, 24:26] = 6.0
    w[:, 26] = 1.0
    return c, w


def _normal_scores(n: int, rng: np.random.Generator) -> FloatArray:
    """n standard normal scores, stratified over their quantiles, in random order."""
    return np.asarray(ndtri((rng.permutation(n) + rng.uniform(0.1, 0.9, n)) / n))


def _rebalance(q: FloatArray, P: FloatArray, male: NDArray[np.bool_], box: FloatArray,
               k_in: NDArray[np.int_], nf: NDArray[np.int_]) -> FloatArray:
    """Lean frames (all motions, flat) back over the feet with the ankle.

    Where the centre of mass is less than ``_MARGIN_MIN`` inside the base of
    support, ``shank_lean`` and ``ankle_roll`` are changed (minimum norm,
    linearised) so that it moves ``_MARGIN_MIN`` + 1 cm inside, toward the
    middle of the support, and the change is spread to neighbouring frames;
    first and last frames (solved, balanced postures) are kept. Returns the
    corrected angles.
    """
    q_all = q.copy()
    js = [_A["shank_lean"], _A["ankle_roll"]]
    X = _fk(q_all, P)[0]
    marg = support_margin(X, centre_of_mass(X, male, box_mass_ratio=box))
    # only the motions with a frame to correct are worked on
    motion = np.cumsum(k_in == 0) - 1
    work = np.isin(motion, motion[marg < _MARGIN_MIN])
    if not np.any(work):
        return q_all
    q, P, male, box = q_all[work], P[work], male[work], box[work]
    inner = ((k_in > 0) & (k_in < nf - 1))[work]
    for _ in range(15):
        X = _fk(q, P)[0]
        com = centre_of_mass(X, male, box_mass_ratio=box)
        marg = support_margin(X, com)
        bad = np.flatnonzero((marg < _MARGIN_MIN) & inner)
        if bad.size == 0:
            break
        dc = np.empty((bad.size, 2, 2))
        for c_, j in enumerate(js):
            qe = q[bad].copy()
            qe[:, j] += 1e-4
            Xe = _fk(qe, P[bad])[0]
            dc[:, :, c_] = (centre_of_mass(Xe, male[bad], box_mass_ratio=box[bad])[:, :2]
                            - com[bad, :2]) / 1e-4
        to_mid = support_polygon(X[bad]).mean(axis=-2) - com[bad, :2]
        to_mid /= np.maximum(np.linalg.norm(to_mid, axis=-1, keepdims=True), 1e-9)
        need = (_MARGIN_MIN + 0.01 - marg[bad])[:, None] * to_mid  # wanted COM shift
        JJt = dc @ np.swapaxes(dc, 1, 2) + 1e-9 * np.eye(2)
        dq = (np.swapaxes(dc, 1, 2) @ np.linalg.solve(JJt, need[..., None]))[..., 0]
        dq = np.clip(dq, -0.15, 0.15)
        d = np.zeros((q.shape[0], 2))
        d[bad] = dq
        ii = np.flatnonzero(inner)
        sm = d.copy()
        quiet = np.all(d[ii] == 0, axis=1)
        sm[ii[quiet]] = 0.5 * (d[ii[quiet] - 1] + d[ii[quiet] + 1])  # spread to neighbours
        for c_, j in enumerate(js):
            q[:, j] = np.clip(q[:, j] + np.where(inner, sm[:, c_], 0.0), _LO[j], _HI[j])
    q_all[work] = q
    return q_all


@dataclass
class _Motions:
    """What the frames of each motion (m,) are made from."""
    q0: FloatArray  # (m, NQ) start posture
    q1: FloatArray  # (m, NQ) end posture
    lag: FloatArray  # (m, NQ, 2) joint lags at the start and the end (normalised time)
    alpha: FloatArray  # (m,) velocity-profile exponent at the start
    beta: FloatArray  # (m,) ... at the end
    bump: FloatArray  # (m, NQ) mid-motion excursion
    nf: NDArray[np.int_]  # (m,) frames
    carry: NDArray[np.bool_]  # (m,) box held
    P: FloatArray  # (m, 13) body
    male: NDArray[np.bool_]  # (m,)
    box: FloatArray  # (m,) box mass / body mass
    width: float  # box width, metres


def _frames(mo: _Motions, idx: NDArray[np.int_]) -> FloatArray:
    """Joint angles of every frame of the motions ``idx``, one after the other
    (sum of their frames, NQ): the profile interpolation, the box-width
    correction of the arms and the ankle rebalancing."""
    nf = mo.nf[idx]
    mi = np.repeat(idx, nf)
    first = np.concatenate([[0], np.cumsum(nf)[:-1]])
    k_in = np.arange(mi.size) - np.repeat(first, nf)
    nfm = mo.nf[mi]
    tt = k_in / (nfm - 1.0)
    a, b = mo.lag[mi, :, 0], mo.lag[mi, :, 1]
    tau = np.clip((tt[:, None] - a) / (1.0 - a - b), 0.0, 1.0)
    prof = betainc(mo.alpha[mi, None] + 1.0, mo.beta[mi, None] + 1.0, tau)
    # the excursion leaves and reaches both ends tangentially, so that at the
    # shelf the joints arrive (or leave) together along the main profile and the
    # hand does not creep there while joint motions cancel at it
    shape = 16.0 * tau**2 * (1.0 - tau) ** 2
    qf = mo.q0[mi] + (mo.q1[mi] - mo.q0[mi]) * prof + mo.bump[mi] * shape
    qf = np.clip(qf, _LO, _HI)
    Pf = mo.P[mi]
    # box held: both arms corrected (minimum norm) so the grips are exactly one
    # box width apart (already exact at the ends)
    bf = mo.carry[mi]
    if np.any(bf):
        # minimum-norm correction of both arms per frame; then the correction is
        # smoothed over time (ends kept) and the frames re-corrected from it,
        # which removes most frame-to-frame jumps between solution branches
        q_int = qf[bf]
        qb, _ = _fix_width(q_int, Pf[bf], mo.width, both=True, active_set=False)
        for _ in range(2):
            delta = np.zeros_like(qf)
            delta[bf] = qb - q_int
            inner = (k_in > 0) & (k_in < nfm - 1) & bf
            sm_d = delta.copy()
            ii = np.flatnonzero(inner)
            sm_d[ii] = 0.25 * delta[ii - 1] + 0.5 * delta[ii] + 0.25 * delta[ii + 1]
            qb, err = _fix_width(q_int + sm_d[bf], Pf[bf], mo.width, both=True,
                                 active_set=False)
        # the rare frames left off (an arm at a bound): again, bounds respected
        off = np.flatnonzero(err > 1e-10)
        if off.size:
            qb[off], _ = _fix_width(qb[off], Pf[bf][off], mo.width, both=True, n_iter=30)
        qf[bf] = qb
    # balance at every frame: the ankles lean the body back over the feet where
    # the interpolated posture would put the centre of mass outside them
    fr_box = np.where(bf, mo.box[mi], 0.0)
    return _rebalance(qf, Pf, mo.male[mi], fr_box, k_in, nfm)


#: Longest time the hand may stay slow (under 5 % of its peak speed) where it
#: passes the shelf, seconds (real pick-ups: under 0.07 s, issue 19).
_PAUSE_MAX_S = 0.07


def _pause(X: FloatArray, first: NDArray[np.int_], nf: NDArray[np.int_],
           into: NDArray[np.int_], rate: float) -> FloatArray:
    """Time the hand spends at the shelf between motion ``m`` and ``m + 1`` for
    each ``m`` of ``into`` (p,), seconds: the run of frame intervals next to the
    shelf frame in which the hand moves slower than 5 % of its peak speed over
    the two motions, speeds per interval. The larger of the right grip's and
    the two grips' midpoint's runs. ``X``: every frame (n, 23, 3)."""
    out = np.zeros(into.size)
    for hand in ([_I["RGRIP"]], [_I["RGRIP"], _I["LGRIP"]]):
        h = X[:, hand].mean(axis=1)
        v = np.linalg.norm(np.diff(h, axis=0), axis=1) * rate  # v[f]: frame f to f + 1
        ends = first + nf - 1  # the last frame of each motion: no interval to the next
        peak = np.maximum.reduceat(np.where(np.isin(np.arange(v.size), ends), 0.0, v),
                                   first)[: nf.size] if v.size else np.zeros(nf.size)
        for j, m in enumerate(into):
            top = max(peak[m], peak[m + 1])
            run = 0
            f = first[m] + nf[m] - 2  # back from the last interval of motion m
            while f >= first[m] and v[f] < 0.05 * top:
                run, f = run + 1, f - 1
            f = first[m + 1]  # on from the first interval of motion m + 1
            while f < first[m + 1] + nf[m + 1] - 1 and v[f] < 0.05 * top:
                run, f = run + 1, f + 1
            out[j] = max(out[j], run / rate)
    return out


def make_box_lifts(
    n_subjects: int = 20,
    n_targets: int = 30,
    n_repeats: int = 1,
    seed: int = 0,
    *,
    noise_m: float = 0.005,
    gap_fraction: float = 0.1,
    outlier_fraction: float = 0.01,
    rate: float = 20.0,
    box_width_m: float = 0.30,
    box_mass_kg: float = 2.0,
    progress: bool = True,
    return_truth: bool = False,
) -> MotionDataset | tuple[MotionDataset, MotionDataset]:
    """Generate the synthetic box-lift data set (see the module docstring).

    Parameters
    ----------
    n_subjects, n_targets, n_repeats : int
        Subjects, shelf targets and repeats of each lift; every lift gives
        four motions (:data:`PHASES`), so ``4 * n_subjects * n_targets *
        n_repeats`` motions.
    seed : int
        Seed of everything random; the same seed gives the same data.
    noise_m : float, default 0.005
        Standard deviation of the white marker noise per coordinate, metres.
    gap_fraction : float, default 0.1
        Fraction of motions with one gap (a NaN run of one marker): 80 % of
        gaps last 2-4 frames (fillable), 20 % last 8-14 frames (too long).
    outlier_fraction : float, default 0.01
        Fraction of motions where the subject makes a wide, slow detour.
    rate : float, default 20.0
        Frame rate, Hz.
    box_width_m : float, default 0.30
        Distance between the grips while the box is held, metres; a wider
        box makes knee-bending strategies less likely (:func:`strategy_of`).
    box_mass_kg : float, default 2.0
        Mass of the box, counted in the centre of mass while it is held, kg.
    progress : bool, default True
        Show progress bars.
    return_truth : bool, default False
        Also return the noise-free truth.

    Returns
    -------
    MotionDataset, or (observed, truth)
        Trial table: ``trial, subject, phase, target, repeat, shelf_x,
        shelf_y, shelf_z`` (right grip on the shelf, metres),
        ``box_width_m``, ``carrying`` (box held during the phase),
        ``duration_s``. Subject table: ``subject, stature_m, age, sex,
        weight_kg``. The truth has the same trials (plus ``outlier``,
        ``strategy``) with noise-free motions, whose metadata holds the
        generating ``joint_angles`` (n_frames, 29); its subject table adds
        the true segment lengths (:data:`SEGMENT_COLUMNS`),
        ``knee_preference`` (the strategy preference, see
        :func:`strategy_of`) and ``speed_factor``; ``strategy`` is one of
        :data:`STRATEGIES`.

    Examples
    --------
    >>> from motionreg.synth import make_box_lifts
    >>> lifts, truth = make_box_lifts(1, 1, seed=0, progress=False, return_truth=True)
    >>> len(lifts), lifts.trials["phase"].tolist()  # one lift: four phases
    (4, ['to_shelf', 'release_return', 'reach_back', 'return_with_box'])
    >>> lifts[0].markers[:4], lifts[0].rate
    (('LBALL', 'LANKLE', 'LKNEE', 'LHIP'), 20.0)
    >>> truth[0].metadata["joint_angles"].shape[1]
    29
    """
    for name, val in (("n_subjects", n_subjects), ("n_targets", n_targets),
                      ("n_repeats", n_repeats)):
        if int(val) != val or val < 1:
            raise SpecError(f"{name} must be a positive integer, got {val!r}")
    for name, fval, hi in (("noise_m", noise_m, 1.0), ("gap_fraction", gap_fraction, 1.0),
                           ("outlier_fraction", outlier_fraction, 1.0)):
        if not (0.0 <= fval <= hi):
            raise SpecError(f"{name} must be in [0, {hi}], got {fval!r}")
    if not (rate > 0 and np.isfinite(rate)):
        raise SpecError(f"rate must be a positive number of Hz, got {rate!r}")
    if not (0.1 <= box_width_m <= 0.6):
        raise SpecError(f"box_width_m must be in [0.1, 0.6] metres, got {box_width_m!r}")
    if not (0.0 <= box_mass_kg <= 25.0):
        raise SpecError(f"box_mass_kg must be in [0, 25] kg, got {box_mass_kg!r}")
    rng = np.random.default_rng(seed)
    ns, nt, nr = int(n_subjects), int(n_targets), int(n_repeats)
    subj, Ps = _subjects(ns, rng)
    H = Ps[:, _STAT]
    male = (subj["sex"] == "M").to_numpy()
    box_ratio = box_mass_kg / subj["weight_kg"].to_numpy(dtype=np.float64)
    # per-person style (calibrated, see the module docstring)
    pref = _normal_scores(ns, rng)  # knee-bending preference, stratified
    speed = np.exp(_SPEED_SD * rng.standard_normal(ns)) * (
        1.0 + 0.006 * (subj["age"].to_numpy() - 40))
    style = _STYLE * _STYLE_SD * rng.standard_normal((ns, _NQ))
    wstyle = np.exp(_STYLE * _WSTYLE_SD * rng.standard_normal((ns, _NQ)))
    bump_style = _STYLE * _BUMP_STYLE * _BUMP_SD * rng.standard_normal((ns, _NQ))
    rest_off = _REST_SD * rng.standard_normal((ns, 3))
    T = nominal_targets(nt)

    # ---- postures solved once: kind 0 shelf (subject x target), 1 rest with box,
    #      2 rest after release (subject); repeats perturb them (below)
    s_i = np.concatenate([np.repeat(np.arange(ns), nt), np.arange(ns), np.arange(ns)])
    t_i = np.concatenate([np.tile(np.arange(nt), ns), np.zeros(2 * ns, dtype=int)])
    k_i = np.concatenate([np.zeros(ns * nt, dtype=int), np.ones(ns, dtype=int),
                          np.full(ns, 2)])
    n = s_i.size
    scale = H[s_i] / 1.75
    tgt = T[t_i] * scale[:, None]
    shelf = k_i == 0
    midx = 0.12 * scale
    rest = np.column_stack([midx + 0.5 * box_width_m, 0.17 * H[s_i], 0.575 * H[s_i]])
    rest = rest + rest_off[s_i]
    yaw_t = np.arctan2(tgt[:, 0] - midx, tgt[:, 1] + 0.1)
    yaw_box = np.where(shelf, 0.9 * yaw_t, 0.0) + 0.05 * rng.standard_normal(n)
    u = np.column_stack([-np.cos(yaw_box), np.sin(yaw_box), np.zeros(n)])
    tr = np.where(shelf[:, None], tgt, rest)
    width = np.where(k_i == 2, box_width_m + 0.06 * rng.uniform(-1, 1, n), box_width_m)
    tl = tr + width[:, None] * u
    wh = np.where(k_i == 2, 30.0, 1000.0)
    tz = np.where(shelf, tgt[:, 2], rest[:, 2]) / H[s_i]
    strat = np.where(shelf, strategy_of(pref[s_i], tz, box_width_m), 0)
    c, w = _comfort(strat, tz, shelf)
    turn = np.where(shelf, yaw_t, 0.0)
    c[:, _A["hip_yaw"]] = 0.3 * turn
    c[:, _A["lumbar_twist"]] = 0.3 * turn
    c[:, _A["neck_yaw"]] = 0.25 * turn
    c[:, _A["neck_flex"]] = 0.3
    reach_z = np.where(shelf, tgt[:, 2], rest[:, 2])
    flex = np.arctan2(np.where(shelf, tgt[:, 1], rest[:, 1]) + 0.05, 0.8 * H[s_i] - reach_z)
    # elbow from the shoulder-to-target distance (law of cosines), a good start
    lu, lf = Ps[s_i, _UARM], Ps[s_i, _FARM] + Ps[s_i, _HAND]
    sh_pos = np.column_stack([midx + 0.13 * H[s_i], -0.03 * H[s_i], 0.818 * H[s_i]])
    dd = np.linalg.norm(tr - sh_pos, axis=1)
    cos_e = np.clip((lu**2 + lf**2 - dd**2) / (2 * lu * lf), -1.0, 1.0)
    elbow0 = np.clip(np.pi - np.arccos(cos_e), 0.15, 1.9)
    for off in (10, 16):
        c[:, off] = np.clip(flex, 0.3, 2.8)
        c[:, off + 1] = 0.12
        c[:, off + 2] = 0.25
        c[:, off + 3] = np.where(shelf, elbow0, 1.3)
    c[:, _A["rfoot_x"]] = 0.21 * scale + 0.25 * np.clip(tr[:, 0] - 0.3 * scale, 0, None)
    c[:, _A["rfoot_y"]] = -0.02 * scale
    c[:, _A["rfoot_yaw"]] = 0.15 + 0.3 * turn
    # style: the rest postures stand upright, so only the arms and head carry it there
    c += np.where(shelf[:, None], 1.0, _REST_STYLE[None]) * style[s_i]
    # a person's own way with each shelf, the same in every repeat (subject x
    # target interaction): an offset of that shelf's comfortable posture, so
    # that the solver still balances it against the reach and the balance
    inter = _INTERACT * _PERTURB_SD * rng.standard_normal((ns, nt, _NQ))
    c[shelf] += inter[s_i[shelf], t_i[shelf]]
    c = np.clip(c, _LO, _HI)
    w *= wstyle[s_i]
    gaze = np.where(shelf[:, None], tgt, rest + 0.5 * box_width_m * u)
    pb = _Problem(P=Ps[s_i], tr=tr, tl=tl, wh=wh, c=c, w=w, gaze=gaze, male=male[s_i],
                  box=np.where(k_i == 2, 0.0, box_ratio[s_i]),
                  upright=np.where(shelf, 0.0, _UPRIGHT_W))
    # first without the balance terms (cheap), then with them
    # (the hands pulled gently first, so that the cheap joints take the reach)
    qs = _solve(replace(pb, balance=False, wh=0.05 * pb.wh), c, n_iter=10, progress=progress)
    qs = _solve(replace(pb, balance=False), qs, n_iter=20, progress=progress)
    qs = _solve(pb, qs, n_iter=15, progress=progress)
    # the few shelf postures whose cost stays far above that of the other people
    # at the same shelf with the same strategy (a local minimum of the solver,
    # such as a lunge) are solved again from the best of those people's postures
    qs = _restart(pb, qs, shelf, t_i, strat)
    # the few postures left off balance: solved again from a start with the hips
    # back (knees and hips more bent, shank upright), the better one kept
    bal = _margins(qs, pb)
    redo = np.flatnonzero(bal < _MARGIN_MIN)
    if redo.size:
        start = c[redo].copy()
        start[:, _A["shank_lean"]] = 0.0
        start[:, _A["knee_flex"]] += 0.3
        start[:, _A["hip_flex"]] += 0.3
        sub = _subset(pb, redo)
        q2 = _solve(replace(sub, balance=False), np.clip(start, _LO, _HI), n_iter=25,
                    progress=False)
        q2 = _solve(sub, q2, n_iter=25, progress=False)
        better = _margins(q2, sub) > bal[redo]
        qs[redo[better]] = q2[better]
        bal = _margins(qs, pb)
    redo = np.flatnonzero(bal < _MARGIN_MIN)
    if redo.size:
        qs[redo], _ = _fix_balance(qs[redo], pb.P[redo], tr[redo], pb.male[redo], pb.box[redo])
    box = k_i != 2
    qs[box], _ = _hands_on(qs[box], Ps[s_i[box]], tr[box], box_width_m)
    # ---- per repeat: 5 postures (rest+box, shelf+box, rest free, shelf grasp, rest+box),
    #      each the solved one perturbed, then hands put back exactly on their targets
    S_, T_, _, K_ = np.meshgrid(np.arange(ns), np.arange(nt), np.arange(nr), np.arange(5),
                                indexing="ij")
    ps, pt, pk = S_.ravel(), T_.ravel(), K_.ravel()
    src = np.where((pk == 1) | (pk == 3), ps * nt + pt,
                   np.where(pk == 2, ns * nt + ns + ps, ns * nt + ps))
    # each repeat's own perturbation; standing (the rest postures), the hips
    # take up the legs' part so that the trunk stays upright
    dq = _REPEAT * _PERTURB_SD * rng.standard_normal((src.size, _NQ))
    stand = (pk == 0) | (pk == 2) | (pk == 4)
    hip, knee, shank = _A["hip_flex"], _A["knee_flex"], _A["shank_lean"]
    dq[stand, hip] = dq[stand, knee] - dq[stand, shank] + 0.3 * dq[stand, hip]
    dq[stand, _A["lumbar_flex"]] *= 0.3
    q = qs[src] + dq
    q = np.clip(q, _LO, _HI)
    pbox = pk != 2
    q_tr = tr[src] + np.where((pk == 1) | (pk == 3), 0.0, 1.0)[:, None] * (
        _REST_NOISE_M * rng.standard_normal((src.size, 3)))
    Pq = Ps[ps]
    q[pbox], e_box = _hands_on(q[pbox], Pq[pbox], q_tr[pbox], box_width_m)
    fail = np.zeros(src.size, dtype=bool)
    fail[pbox] = e_box > 1e-9
    Xq = _fk(q, Pq)[0]
    cl = clearances(Xq)
    marg = support_margin(Xq, centre_of_mass(Xq, male[ps], box_mass_ratio=np.where(
        pbox, box_ratio[ps], 0.0)))
    fail |= (np.max(np.abs(q - qs[src]), axis=1) > 0.5) | (cl["min_z"] < 0.0) | (
        cl["grip_spine"].min(axis=1) < 0.15) | (cl["grip_thigh"].min(axis=1) < 0.10) | (
        marg < _MARGIN_MIN)
    q[fail] = qs[src[fail]]  # fall back to the solved posture
    q = q.reshape(ns, nt, nr, 5, _NQ)

    # ---- motions
    trial_rows: list[dict[str, Any]] = []
    starts: list[FloatArray] = []
    ends: list[FloatArray] = []
    subj_of: list[int] = []
    carry: list[bool] = []
    strat_st = strat[: ns * nt].reshape(ns, nt)
    for s in range(ns):
        for t in range(nt):
            for r in range(nr):
                for k, ph in enumerate(PHASES):
                    starts.append(q[s, t, r, k])
                    ends.append(q[s, t, r, k + 1])
                    subj_of.append(s)
                    carry.append(_CARRY[ph])
                    tx, ty, tz_ = T[t] * H[s] / 1.75
                    trial_rows.append({
                        "trial": f"{subj['subject'].iloc[s]}_T{t + 1:02d}_R{r + 1}_{ph}",
                        "subject": subj["subject"].iloc[s], "phase": ph, "target": t + 1,
                        "repeat": r + 1, "shelf_x": tx, "shelf_y": ty, "shelf_z": tz_,
                        "box_width_m": box_width_m, "carrying": _CARRY[ph],
                        "strategy": STRATEGIES[strat_st[s, t]],
                    })
    tg_of = np.array([row["target"] - 1 for row in trial_rows])
    ph_of = np.array([PHASES.index(row["phase"]) for row in trial_rows])
    q0 = np.array(starts)
    q1 = np.array(ends)
    sm = np.array(subj_of)
    cm = np.array(carry)
    nm = q0.shape[0]
    n_out = round(outlier_fraction * nm)
    outl = np.zeros(nm, dtype=bool)
    if n_out:
        outl[rng.choice(nm, n_out, replace=False)] = True
    X0 = _fk(q0, Ps[sm])[0]
    X1 = _fk(q1, Ps[sm])[0]
    dist = np.linalg.norm(X1[:, _I["RGRIP"]] - X0[:, _I["RGRIP"]], axis=-1)
    dur = speed[sm] * (_DUR_A + _DUR_B * np.log2(1.0 + dist / 0.08)) * np.exp(
        _DUR_SD * rng.standard_normal(nm))
    dur = np.where(outl, dur * 1.6, dur)
    nf = np.maximum(np.round(dur * rate).astype(int) + 1, 8)
    phase_of = np.array([row["phase"] for row in trial_rows])
    # the shelf end of each phase: the grasp or the release, passed through
    # without a stop (the lags shrink there, the speed profile ends steeply)
    shelf_end = np.isin(phase_of, ["to_shelf", "reach_back"])
    lag = _GROUP_LAG[None] + _LAG_SD * rng.standard_normal((nm, _NQ, 2))
    lag = np.clip(lag, 0.0, 0.25)
    lag[shelf_end, :, 1] *= _SHELF_LAG
    lag[~shelf_end, :, 0] *= _SHELF_LAG
    glance_on = np.asarray(rng.uniform(0.0, 0.25, nm))
    glance_len = np.asarray(rng.uniform(0.3, 0.45, nm))
    lag[:, 22:24, 0] = glance_on[:, None]
    lag[:, 22:24, 1] = (1.0 - glance_on - glance_len)[:, None]
    # velocity profiles ~ tau^alpha (1 - tau)^beta: 2 at a rest end (minimum jerk),
    # _SHELF_EXP at the shelf; each its own asymmetry
    e_rest = _REST_EXP * np.exp(0.2 * rng.standard_normal(nm))
    e_shelf = _SHELF_EXP * np.exp(0.1 * rng.standard_normal(nm))
    alpha = np.where(shelf_end, e_rest, e_shelf)
    beta = np.where(shelf_end, e_shelf, e_rest)
    bump_inter = _INTERACT_BUMP * _BUMP_SD * rng.standard_normal((ns, nt, len(PHASES), _NQ))
    bump = (bump_style[sm] + bump_inter[sm, tg_of, ph_of]
            + _REPEAT * _BUMP_SD * rng.standard_normal((nm, _NQ)))
    bump[:, [13, 19]] = np.abs(bump[:, [13, 19]])  # elbows flex more mid-motion, never less
    # the two arms of a two-handed lift are coupled: same timing and excursions
    lag[:, 16:22] = lag[:, 10:16]
    lag[:, 28] = lag[:, 27]
    low = np.array([row["strategy"] != "stoop" for row in trial_rows])
    bump[low, 10] += 0.15  # keep the hands in front of the knees when the knees bend
    # rising from a squat: the legs extend with the arms, not ahead of them
    rising = low & np.isin(phase_of, ["release_return", "return_with_box"])
    legs = [_A[x] for x in ("heel_raise", "shank_lean", "ankle_roll", "knee_flex", "hip_flex")]
    ri, legs_a = np.flatnonzero(rising), np.array(legs)
    lag[np.ix_(ri, legs_a)] = lag[np.ix_(ri, np.array([10]))] + 0.02
    lag[ri[:, None], legs_a[None], 0] = np.minimum(lag[ri[:, None], legs_a[None], 0], 0.04)
    bump[:, 16:22] = bump[:, 10:16]
    bump[:, 28] = bump[:, 27]
    bump[outl, 10] += rng.uniform(0.5, 0.8, n_out)  # wide detour forward/up ...
    bump[outl, 11] += rng.uniform(0.3, 0.5, n_out)  # ... and outward
    bump[outl, 7] -= rng.uniform(0.1, 0.2, n_out)
    # the frames of every motion; then the passages through the shelf where the
    # hand would stay slow for more than _PAUSE_MAX_S are made steeper there
    # (the shelf-end exponents of both phases lowered) and generated again
    mo = _Motions(q0=q0, q1=q1, lag=lag, alpha=alpha, beta=beta, bump=bump, nf=nf, carry=cm,
                  P=Ps[sm], male=male[sm], box=box_ratio[sm], width=box_width_m)
    first = np.concatenate([[0], np.cumsum(nf)[:-1]])
    qf = _frames(mo, np.arange(nm))
    Xf = _fk(qf, Ps[sm[np.repeat(np.arange(nm), nf)]])[0]
    into = np.flatnonzero(shelf_end)  # a motion ending at the shelf; the next leaves it
    for _ in range(4):
        slow = into[_pause(Xf, first, nf, into, rate) > _PAUSE_MAX_S]
        if slow.size == 0:
            break
        mo.beta[slow] *= 0.6
        mo.alpha[slow + 1] *= 0.6
        redo = np.sort(np.concatenate([slow, slow + 1]))
        q_new = _frames(mo, redo)
        rows = np.concatenate([first[m] + np.arange(nf[m]) for m in redo])
        qf[rows] = q_new
        Xf[rows] = _fk(q_new, Ps[sm[np.repeat(redo, nf[redo])]])[0]
    mi = np.repeat(np.arange(nm), nf)
    k_in = np.arange(mi.size) - first[mi]
    # ---- observation
    times = k_in / rate
    noise = noise_m * rng.standard_normal(Xf.shape) if noise_m > 0 else np.zeros_like(Xf)
    Yf = Xf + noise
    n_gap = round(gap_fraction * nm)
    gap_m = rng.choice(nm, n_gap, replace=False) if n_gap else np.zeros(0, dtype=int)
    gap_len = np.where(rng.uniform(size=n_gap) < 0.8, rng.integers(2, 5, n_gap),
                       rng.integers(8, 15, n_gap))
    gap_mk = rng.integers(0, len(MARKERS), n_gap)
    gap_u = rng.uniform(size=n_gap)
    for m, ln, mk, uu in zip(gap_m, gap_len, gap_mk, gap_u, strict=True):
        ln = int(min(ln, nf[m] - 2))
        st = 1 + int(uu * (nf[m] - 1 - ln))
        Yf[first[m] + st: first[m] + st + ln, mk] = np.nan
    motions_obs: list[Motion] = []
    motions_true: list[Motion] = []
    for m in track(range(nm), "Building motions", enabled=progress):
        sl = slice(first[m], first[m] + nf[m])
        name = trial_rows[m]["trial"]
        trial_rows[m]["duration_s"] = (nf[m] - 1) / rate
        motions_obs.append(Motion(Yf[sl], MARKERS, rate=rate, name=name))
        if return_truth:
            motions_true.append(Motion(Xf[sl], MARKERS, rate=rate, name=name,
                                       metadata={"joint_angles": qf[sl],
                                                 "angle_names": ANGLE_NAMES}))
    del times
    trials = pd.DataFrame(trial_rows)
    truth_cols = ["strategy"]
    obs = MotionDataset(motions_obs, trials.drop(columns=truth_cols), subj)
    if not return_truth:
        return obs
    ttrials = trials.copy()
    ttrials["outlier"] = outl
    tsubj = subj.copy()
    for j, col in enumerate(SEGMENT_COLUMNS):
        tsubj[col] = Ps[:, j]
    tsubj["knee_preference"] = pref
    tsubj["speed_factor"] = speed
    return obs, MotionDataset(motions_true, ttrials, tsubj)


def body_parameters(subjects: pd.DataFrame) -> FloatArray:
    """Body-parameter rows (n, 13) for :func:`forward_kinematics` from a truth subject table.

    Parameters
    ----------
    subjects : DataFrame
        Subject table with the columns :data:`SEGMENT_COLUMNS` and
        ``stature_m`` (metres), such as the truth subject table of
        :func:`make_box_lifts`.

    Returns
    -------
    ndarray, shape (n, 13)
        Segment lengths and stature, metres.

    Examples
    --------
    >>> import pandas as pd
    >>> from motionreg.synth import SEGMENT_COLUMNS, body_parameters
    >>> lengths = [0.133, 0.068, 0.43, 0.429, 0.167, 0.49, 0.362, 0.326, 0.256, 0.076,
    ...            0.131, 0.096]
    >>> subjects = pd.DataFrame({"subject": ["S01"], "stature_m": [1.75],
    ...                          **{c: [v] for c, v in zip(SEGMENT_COLUMNS, lengths)}})
    >>> body_parameters(subjects).shape
    (1, 13)
    """
    cols = [*SEGMENT_COLUMNS, "stature_m"]
    missing = [c for c in cols if c not in subjects.columns]
    if missing:
        raise SpecError(f"the subject table lacks the truth columns {missing}")
    return np.asarray(subjects[cols].to_numpy(dtype=np.float64))


def write_box_lifts(
    out_dir: str | os.PathLike[str], *, format: str = "csv", overwrite: bool = False,
    **options: Any
) -> Path:
    """Generate the box-lift set with :func:`make_box_lifts` and save it.

    Parameters
    ----------
    out_dir : path-like
        Dataset folder to write (see :func:`motionreg.save_dataset`).
    format : str, default "csv"
        Motion file format.
    overwrite : bool, default False
        Replace an existing dataset folder that motionreg did not write.
    **options
        Passed to :func:`make_box_lifts` (``return_truth`` is not allowed).

    Returns
    -------
    Path
        The folder written.

    Examples
    --------
    >>> import tempfile
    >>> from pathlib import Path
    >>> from motionreg import load_dataset
    >>> from motionreg.synth import write_box_lifts
    >>> with tempfile.TemporaryDirectory() as tmp:
    ...     out = write_box_lifts(Path(tmp) / "lifts", n_subjects=1, n_targets=1,
    ...                           progress=False)
    ...     print(out.name, len(load_dataset(out, progress=False)))
    lifts 4
    """
    from .datasets import save_dataset
    from .datasets.folder import check_dataset_target

    check_dataset_target(out_dir, overwrite=overwrite)  # before the generation
    if options.get("return_truth"):
        raise SpecError("write_box_lifts writes the observed set; return_truth is not allowed")
    options.pop("return_truth", None)
    ds = cast(MotionDataset, make_box_lifts(**options))
    return save_dataset(ds, out_dir, format=format, progress=options.get("progress", True),
                        overwrite=overwrite)

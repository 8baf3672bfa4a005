"""Constructed box-lift-23 postures with known joint angles (for the analysis tests).

Frame: X right, Y forward, Z up (motionreg's). Every angle is set by rotating
body parts by that angle about the joint's axis, so the expected values are
the construction's inputs, independent of the formulas under test.
"""

from __future__ import annotations

import numpy as np

from motionreg.body import load_body

MARKERS: tuple[str, ...] = load_body("box-lift-23").markers


def rot(axis: np.ndarray, deg: float) -> np.ndarray:
    """Rotation matrix about ``axis`` by ``deg`` (right-hand rule)."""
    a = np.asarray(axis, dtype=float) / np.linalg.norm(axis)
    t = np.radians(deg)
    k = np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])
    return np.eye(3) + np.sin(t) * k + (1 - np.cos(t)) * k @ k


def posture(*, trunk_flexion: float = 0.0, trunk_twist: float = 0.0, lateral_bend: float = 0.0,
            knee: float = 0.0, elbow: float = 0.0, elevation: float = 0.0, plane: float = 90.0,
            neck: float = 0.0) -> dict[str, np.ndarray]:
    """Joint centres (m) of a person with these angles (degrees).

    Legs straight and vertical apart from ``knee`` (the shank swings back
    about the knee's lateral axis, the foot kept at right angles to it), the
    trunk line L5S1 -> C7T1 rotated from vertical by ``trunk_flexion`` about the
    left axis (forward), then ``lateral_bend`` about the forward axis, the
    shoulders turned by ``trunk_twist`` about the trunk line, the upper arms at
    ``elevation`` from the trunk line in the plane ``plane`` (90 = forward),
    the forearms flexed by ``elbow`` in the arm's plane, the head at ``neck``.
    """
    p: dict[str, np.ndarray] = {}
    for s, x in (("L", -0.09), ("R", 0.09)):
        hip = np.array([x, 0.0, 0.95])
        kn = hip + np.array([0.0, 0.0, -0.45])
        shank = rot([1, 0, 0], -knee) @ np.array([0, 0, -0.42])  # the shank swings back
        an = kn + shank
        foot = rot([1, 0, 0], -knee) @ np.array([0, 0.15, 0.0])  # 90 degrees to the shank
        p[f"{s}HIP"], p[f"{s}KNEE"], p[f"{s}ANKLE"], p[f"{s}BALL"] = hip, kn, an, an + foot
    l5 = np.array([0.0, -0.05, 1.02])
    p["L5S1"] = l5
    r_trunk = rot([0, 1, 0], lateral_bend) @ rot([-1, 0, 0], trunk_flexion)
    t_axis = r_trunk @ np.array([0, 0, 1.0])
    r_twist = rot(t_axis, trunk_twist)

    def up(v: list[float]) -> np.ndarray:
        return l5 + r_twist @ (r_trunk @ np.asarray(v, dtype=float))

    p["C7T1"] = up([0, 0, 0.50])
    p["SUPERSTERNALE"] = up([0, 0.08, 0.47])
    # head: C7T1 -> TRAGION along the trunk line, rotated forward by `neck`
    head_dir = rot(r_twist @ r_trunk @ np.array([-1.0, 0, 0]), neck) @ t_axis
    p["TRAGION"] = p["C7T1"] + 0.15 * head_dir
    p["NASION"] = p["TRAGION"] + r_twist @ r_trunk @ np.array([0, 0.09, 0.02])
    for s, sign in (("L", -1.0), ("R", 1.0)):
        sh = up([sign * 0.18, 0, 0.47])
        lat = r_twist @ r_trunk @ np.array([sign, 0, 0])
        fwd = r_twist @ r_trunk @ np.array([0, 1.0, 0])
        down = -t_axis
        # direction at `elevation` from -T, in the plane at `plane` from lateral toward forward
        az = np.cos(np.radians(plane)) * lat + np.sin(np.radians(plane)) * fwd
        ua = np.cos(np.radians(elevation)) * down + np.sin(np.radians(elevation)) * az
        el = sh + 0.30 * ua
        # forearm: bend by `elbow` toward the trunk's forward direction (in the arm's plane)
        normal = np.cross(ua, fwd if abs(np.dot(ua, fwd)) < 0.99 else lat)
        fa = rot(normal, -elbow) @ ua
        if np.dot(fa, fwd) < np.dot(ua, fwd) - 1e-12 and elbow > 0:
            fa = rot(normal, elbow) @ ua
        wr = el + 0.27 * fa
        p[f"{s}SHOULDER"], p[f"{s}ELBOW"], p[f"{s}WRIST"] = sh, el, wr
        p[f"{s}GRIP"] = wr + 0.08 * fa
        side = lat - np.dot(lat, fa) * fa  # normal to the forearm: a rigid hand
        p[f"{s}HANDBACK"] = wr + 0.06 * fa + 0.02 * side / np.linalg.norm(side)
    return p


def as_array(p: dict[str, np.ndarray]) -> np.ndarray:
    """Positions (23, 3) in the body's marker order."""
    return np.array([p[m] for m in MARKERS])

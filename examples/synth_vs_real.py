"""Synthetic box lifts beside the real CMU pick-ups: stick figures and a feature table.

Usage (from the project root)::

    python examples/synth_vs_real.py [--out docs] [--cmu ../shared/data/cmu_boxlift]
        [--n-subjects 20] [--n-targets 30] [--seed 0]

Reads the four CMU subject-115 pick-ups (BVH, 1 unit = 0.05644 m, the
T-pose frame skipped), maps their joints onto the 23 joint centres of the
synthetic skeleton, and compares them with the floor pick-ups (phases
``reach_back`` then ``return_with_box`` of the lowest shelf) of the default
synthetic data set (:func:`motionreg.synth.make_box_lifts`, with two repeats
so that within-person spreads exist). Writes ``synth_vs_real.png`` (sagittal
stick figures over a pick-up) and ``synth_vs_real.md`` (the feature table)
to ``--out``.

Features (the same code for both):

- *peak trunk flexion*: largest forward lean of mid-hip -> C7/T1 from the
  vertical (sagittal plane; Y forward);
- *peak knee flexion*: largest 180 deg - hip-knee-ankle angle (mean of both legs);
- *lowest hip*: lowest mid-hip height over its standing (first-frame) value;
- *C7 drop*: standing minus lowest C7/T1 height, metres;
- *duration*: the pick-up, down and up: C7/T1 more than 5 % of its drop below
  its standing height, seconds;
- *grasp pause*: time around the lowest hand point with the hand's speed below
  5 % of its peak in the pick-up, seconds;
- *COM margin*: smallest signed distance of the whole-body centre of mass
  (de Leva 1996; box excluded for CMU, whose box mass is unknown, included
  for the synthetic lifts) to the edge of the feet's base of support over the
  pick-up (:func:`motionreg.synth.support_margin`), metres;
- *standing trunk / C7 ahead of hips*: trunk lean and how far C7/T1 is ahead of
  the mid-hip (negative: behind) in the first frame.

Spreads: *between persons*, the standard deviation over subjects of each
subject's mean (synthetic only: CMU is one subject); *within a person*, the
standard deviation over a subject's repeats of the same lift (CMU: the two
trials of each strategy). *C7 path difference*: the time-averaged distance
between two repeats' C7/T1 paths (feet-anchored frame, normalised time).
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import cast

import numpy as np
import pandas as pd
from numpy.typing import NDArray

from motionreg.io import read_motion
from motionreg.motion import Motion, MotionDataset
from motionreg.synth import LINKS, MARKERS, centre_of_mass, make_box_lifts, support_margin

FloatArray = NDArray[np.float64]
CMU_UNIT = 0.05644
CMU_TRIALS = {"115_02": "waist bend", "115_10": "waist bend", "115_06": "knee bend",
              "115_09": "knee bend"}
#: CMU joint standing in for each of the 23 joint centres (BVH joint origins).
CMU_MAP = {
    "LBALL": "LeftToeBase", "LANKLE": "LeftFoot", "LKNEE": "LeftLeg", "LHIP": "LeftUpLeg",
    "RBALL": "RightToeBase", "RANKLE": "RightFoot", "RKNEE": "RightLeg", "RHIP": "RightUpLeg",
    "L5S1": "LowerBack", "C7T1": "Neck", "SUPERSTERNALE": "Neck", "LSHOULDER": "LeftArm",
    "LELBOW": "LeftForeArm", "LWRIST": "LeftHand", "LGRIP": "LeftHandIndex1",
    "LHANDBACK": "LeftFingerBase", "RSHOULDER": "RightArm", "RELBOW": "RightForeArm",
    "RWRIST": "RightHand", "RGRIP": "RightHandIndex1", "RHANDBACK": "RightFingerBase",
    "TRAGION": "Head", "NASION": "Head_End",
}
_I = {m: i for i, m in enumerate(MARKERS)}


def read_cmu(path: Path) -> Motion:
    """A CMU pick-up as the 23 joint centres, feet-anchored: origin at the
    left ball of foot of the first frame, Y forward (mean foot direction), Z up."""
    m = read_motion(path, length_unit=CMU_UNIT, skip_frames=1, end_sites=True)
    X = np.stack([m[CMU_MAP[k]] for k in MARKERS], axis=1)
    fwd = (X[0, _I["LBALL"]] - X[0, _I["LANKLE"]]) + (X[0, _I["RBALL"]] - X[0, _I["RANKLE"]])
    fwd[2] = 0.0
    fwd /= np.linalg.norm(fwd)
    right = np.cross(fwd, [0.0, 0.0, 1.0])
    R = np.stack([right, fwd, [0.0, 0.0, 1.0]])
    o = X[0, _I["LBALL"]].copy()
    o[2] = 0.0
    Y = (X - o) @ R.T
    Y[..., 2] -= min(Y[0, _I["LBALL"], 2], Y[0, _I["RBALL"], 2]) - 0.03  # ball 3 cm up
    return Motion(Y, MARKERS, rate=m.rate, name=path.stem)


def _flexion(v: FloatArray) -> FloatArray:
    """Forward (+Y) lean of ``v`` (..., 3) from the vertical, degrees (back: negative)."""
    return np.asarray(np.degrees(np.arctan2(v[..., 1], v[..., 2])))


def _knee(X: FloatArray) -> FloatArray:
    out = []
    for s in "LR":
        a = X[:, _I[s + "HIP"]] - X[:, _I[s + "KNEE"]]
        b = X[:, _I[s + "ANKLE"]] - X[:, _I[s + "KNEE"]]
        c = np.sum(a * b, -1) / np.linalg.norm(a, axis=-1) / np.linalg.norm(b, axis=-1)
        out.append(180.0 - np.degrees(np.arccos(np.clip(c, -1, 1))))
    return np.asarray(0.5 * (out[0] + out[1]))


def features(X: FloatArray, rate: float, *, male: bool = True, box_ratio: FloatArray | float = 0.0,
             grasp: int | None = None) -> dict[str, float]:
    """Features of one pick-up ``X`` (frames, 23, 3) sampled at ``rate`` Hz.

    ``grasp``: frame of the grasp (default: the right grip's lowest frame).
    """
    mid = 0.5 * (X[:, _I["LHIP"]] + X[:, _I["RHIP"]])
    c7 = X[:, _I["C7T1"]]
    trunk = _flexion(c7 - mid)
    hand = 0.5 * (X[:, _I["LGRIP"]] + X[:, _I["RGRIP"]])
    v = np.linalg.norm(np.gradient(hand, 1.0 / rate, axis=0), axis=1)
    g = int(np.argmin(hand[:, 2])) if grasp is None else grasp
    on, off = _window(X)
    thr = 0.05 * v[on:off + 1].max()
    # grasp pause: contiguous run of slow frames containing the grasp frame
    lo, hi = g, g
    while lo > on and v[lo - 1] <= thr:
        lo -= 1
    while hi < off and v[hi + 1] <= thr:
        hi += 1
    pause = (hi - lo + 1) / rate if v[g] <= thr else 0.0
    com = centre_of_mass(X, male, box_mass_ratio=box_ratio)
    margin = support_margin(X, com)
    return {
        "peak trunk flexion (deg)": float(trunk.max()),
        "peak knee flexion (deg)": float(_knee(X).max()),
        "lowest hip / standing": float(mid[:, 2].min() / mid[0, 2]),
        "C7 drop (m)": float(c7[0, 2] - c7[:, 2].min()),
        "grasp height (m)": float(hand[g, 2]),
        "duration down+up (s)": float((off - on) / rate),
        "down (s)": float((g - on) / rate),
        "grasp pause (s)": float(pause),
        "COM margin, min (m)": float(margin[on:off + 1].min()),
        "standing trunk (deg)": float(trunk[0]),
        "standing C7 ahead of hips (m)": float((c7 - mid)[0, 1]),
    }


def c7_path_difference(a: FloatArray, b: FloatArray, n: int = 50) -> float:
    """Time-averaged distance between two C7/T1 paths (frames, 3), normalised time."""
    t = np.linspace(0.0, 1.0, n)
    ia = np.column_stack([np.interp(t, np.linspace(0, 1, len(a)), a[:, k]) for k in range(3)])
    ib = np.column_stack([np.interp(t, np.linspace(0, 1, len(b)), b[:, k]) for k in range(3)])
    return float(np.linalg.norm(ia - ib, axis=1).mean())


def _window(X: FloatArray) -> tuple[int, int]:
    """The pick-up: C7/T1 more than 5 % of its drop below its standing height."""
    z = X[:, _I["C7T1"], 2]
    low = int(np.argmin(z))
    down = z < z[0] - 0.05 * (z[0] - z[low])
    on = low - int(np.argmax(~down[low::-1])) + 1
    up = z < z[-1] - 0.05 * (z[-1] - z[low])
    off = low + int(np.argmax(~up[low:])) - 1 if not up[low:].all() else len(z) - 1
    return max(on - 1, 0), min(off + 1, len(z) - 1)


def cmu_features(folder: Path) -> tuple[pd.DataFrame, dict[str, Motion]]:
    rows, motions = [], {}
    for name, strat in CMU_TRIALS.items():
        m = read_cmu(folder / f"{name}.bvh")
        motions[name] = m
        rows.append({"trial": name, "strategy": strat, **features(m.positions, m.rate)})
    tab = pd.DataFrame(rows)
    for strat, g in tab.groupby("strategy"):
        a, b = (motions[t].positions for t in g["trial"])
        wa, wb = _window(a), _window(b)
        d = c7_path_difference(a[wa[0]:wa[1] + 1, _I["C7T1"]], b[wb[0]:wb[1] + 1, _I["C7T1"]])
        tab.loc[g.index, "C7 path difference (m)"] = d
    return tab, motions


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    root = Path(__file__).resolve().parents[1]
    ap.add_argument("--out", default=str(root / "docs"))
    ap.add_argument("--cmu", default=str(root.parent / "shared" / "data" / "cmu_boxlift"))
    ap.add_argument("--n-subjects", type=int, default=20)
    ap.add_argument("--n-targets", type=int, default=30)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    tab, _ = cmu_features(Path(args.cmu))
    with pd.option_context("display.width", 200, "display.max_columns", 30):
        print(tab.round(3).T)


if __name__ == "__main__":
    main()

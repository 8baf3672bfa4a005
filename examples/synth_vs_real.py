"""Synthetic box lifts beside the real CMU pick-ups: stick figures and a feature table.

Usage (from the project root)::

    python examples/synth_vs_real.py [--out docs] [--cmu ../shared/data/cmu_boxlift]
        [--n-subjects 20] [--n-targets 30] [--seed 0] [--calibration]

``--calibration`` prints the calibration figures of docs/results.md instead
(model / oracle ratios on the default data set, repeat-to-repeat C7/T1
path differences).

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
- *grasp pause*: time next to the grasp (the lowest hand point) with the hand's
  speed below 5 % of its peak in the pick-up, speeds per frame interval, seconds;
- *COM margin*: smallest signed distance of the whole-body centre of mass
  (de Leva 1996; box excluded for CMU, whose box mass is unknown, included
  for the synthetic lifts) to the edge of the feet's base of support over the
  pick-up (:func:`motionreg.synth.support_margin`; a foot whose ball is
  more than 1 cm up, 5 cm for CMU, gives no support), metres;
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
from motionreg.synth import MARKERS, centre_of_mass, make_box_lifts, support_margin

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
    left ball of foot of the first frame, Y forward (mean foot direction), Z up,
    the lower ball of foot (BVH toe-base joint) of the first frame on the floor
    (the synthetic skeleton's balls of foot are on it; a ball more than 1 cm up
    counts as a lifted foot in :func:`motionreg.synth.support_polygon`)."""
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
    Y[..., 2] -= min(Y[0, _I["LBALL"], 2], Y[0, _I["RBALL"], 2])  # balls on the floor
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
             grasp: int | None = None, lift_m: float = 0.01) -> dict[str, float]:
    """Features of one pick-up ``X`` (frames, 23, 3) sampled at ``rate`` Hz.

    ``grasp``: frame of the grasp (default: the right grip's lowest frame);
    ``lift_m``: ball-of-foot height above which a foot gives no support.
    """
    mid = 0.5 * (X[:, _I["LHIP"]] + X[:, _I["RHIP"]])
    c7 = X[:, _I["C7T1"]]
    trunk = _flexion(c7 - mid)
    hand = 0.5 * (X[:, _I["LGRIP"]] + X[:, _I["RGRIP"]])
    g = int(np.argmin(hand[:, 2])) if grasp is None else grasp
    on, off = _window(X)
    pause = grasp_pause(hand[on:off + 1], rate, g - on)
    com = centre_of_mass(X, male, box_mass_ratio=box_ratio)
    margin = support_margin(X, com, lift_m)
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


def grasp_pause(hand: FloatArray, rate: float, grasp: int) -> float:
    """Time the hand (frames, 3) spends slower than 5 % of its peak speed in the
    run of slow inter-frame intervals next to the grasp frame, seconds. Speeds
    are per interval (|x[k+1] - x[k]| * rate), so a hand that reverses at the
    grasp without stopping has no pause."""
    v = np.linalg.norm(np.diff(hand, axis=0), axis=1) * rate
    slow = v < 0.05 * v.max()
    n = 0
    k = grasp - 1
    while k >= 0 and slow[k]:
        n, k = n + 1, k - 1
    k = grasp
    while k < len(slow) and slow[k]:
        n, k = n + 1, k + 1
    return n / rate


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
        # BVH toe-base joints move 2-4 cm up and down with the skin markers while
        # the feet stay flat: a CMU foot counts as lifted only above 5 cm
        rows.append({"trial": name, "strategy": strat,
                     **features(m.positions, m.rate, lift_m=0.05)})
    tab = pd.DataFrame(rows)
    for _strat, g in tab.groupby("strategy"):
        a, b = (motions[t].positions for t in g["trial"])
        wa, wb = _window(a), _window(b)
        d = c7_path_difference(a[wa[0]:wa[1] + 1, _I["C7T1"]], b[wb[0]:wb[1] + 1, _I["C7T1"]])
        tab.loc[g.index, "C7 path difference (m)"] = d
    return tab, motions


def synth_features(n_subjects: int, n_targets: int, seed: int
                   ) -> tuple[pd.DataFrame, MotionDataset, dict[tuple[str, int], FloatArray]]:
    """Features of every floor pick-up (lowest shelf; reach_back + return_with_box,
    joined at the grasp) of the noise-free synthetic set, two repeats."""
    out = make_box_lifts(n_subjects, n_targets, 2, seed=seed, progress=False, noise_m=0.0,
                         gap_fraction=0.0, outlier_fraction=0.0, return_truth=True)
    truth = cast(tuple[MotionDataset, MotionDataset], out)[1]
    tab = truth.table()
    low = int(tab.loc[tab["shelf_z"].idxmin(), "target"])
    rows, paths = [], {}
    for (s, r), g in tab[tab["target"] == low].groupby(["subject", "repeat"]):
        i1 = int(g.index[g["phase"] == "reach_back"][0])
        i2 = int(g.index[g["phase"] == "return_with_box"][0])
        a, b = truth[i1].positions, truth[i2].positions
        X = np.concatenate([a, b[1:]])
        ratio = 2.0 / float(g["weight_kg"].iloc[0])  # make_box_lifts' default box, 2 kg
        box = np.r_[np.zeros(len(a)), np.full(len(b) - 1, ratio)]
        f = features(X, truth[i1].rate, male=bool(g["sex"].iloc[0] == "M"), box_ratio=box,
                     grasp=len(a) - 1)
        rows.append({"subject": s, "repeat": r, "strategy": g["strategy"].iloc[0],
                     "stature_m": float(g["stature_m"].iloc[0]), **f})
        paths[(str(s), int(r))] = X
    F = pd.DataFrame(rows)
    d = []
    for s, g in F.groupby("subject"):
        a, b = (paths[(str(s), int(r))] for r in g["repeat"])
        d.append(c7_path_difference(a[:, _I["C7T1"]], b[:, _I["C7T1"]]))
    F["C7 path difference (m)"] = np.repeat(d, 2)
    return F, truth, paths


FEATURES = ("peak trunk flexion (deg)", "peak knee flexion (deg)", "lowest hip / standing",
            "C7 drop (m)", "grasp height (m)", "duration down+up (s)", "down (s)",
            "grasp pause (s)", "COM margin, min (m)", "standing trunk (deg)",
            "standing C7 ahead of hips (m)", "C7 path difference (m)")


def _fmt(v: pd.Series) -> str:
    digits = 0 if v.abs().max() >= 20 else 2
    if len(v) == 1 or v.max() - v.min() < 10 ** -digits / 2:
        return f"{v.mean():.{digits}f}"
    return f"{v.mean():.{digits}f} ({v.min():.{digits}f} to {v.max():.{digits}f})"


def feature_table(F: pd.DataFrame, cmu: pd.DataFrame) -> str:
    """Markdown: mean (range) per strategy, synthetic and CMU, and the spreads."""
    cols = [("synthetic stoop", F[F["strategy"] == "stoop"]),
            ("synthetic semi-squat", F[F["strategy"] == "semi-squat"]),
            ("synthetic squat", F[F["strategy"] == "squat"]),
            ("CMU waist bend", cmu[cmu["strategy"] == "waist bend"]),
            ("CMU knee bend", cmu[cmu["strategy"] == "knee bend"])]
    head = ["feature", *(f"{n} (n={len(g)})" for n, g in cols),
            "synthetic between-person sd", "synthetic within-person sd", "CMU within-person sd"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for f in FEATURES:
        cells = [_fmt(g[f]) if len(g) else "-" for _, g in cols]
        subj_mean = F.groupby("subject")[f].mean()
        within = F.groupby("subject")[f].std(ddof=1)
        cmu_w = cmu.groupby("strategy")[f].std(ddof=1)
        if f == "C7 path difference (m)":  # already a within-person measure
            cells += ["-", "-", "-"]
        else:
            cells += [f"{subj_mean.std(ddof=1):.3g}", f"{np.sqrt(np.mean(within**2)):.3g}",
                      f"{np.sqrt(np.mean(cmu_w**2)):.3g}"]
        lines.append("| " + " | ".join([f, *cells]) + " |")
    return "\n".join(lines)


def stick_figure(panels: list[tuple[str, FloatArray, float]], path: Path) -> None:
    """Sagittal (Y forward, Z up) stick figures over each pick-up, one panel each."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(panels), figsize=(2.3 * len(panels), 4.4), sharey=True)
    chain = [("LBALL", "LANKLE"), ("LANKLE", "LKNEE"), ("LKNEE", "LHIP"), ("LHIP", "L5S1"),
             ("L5S1", "C7T1"), ("C7T1", "TRAGION"), ("TRAGION", "NASION"),
             ("C7T1", "LSHOULDER"), ("LSHOULDER", "LELBOW"), ("LELBOW", "LWRIST"),
             ("LWRIST", "LGRIP")]
    links = [(_I[a], _I[b]) for a, b in chain]
    colours = ("#1b3a6b", "#3f7fbf", "#d62728", "#e6a532", "#7a7a7a")
    for ax, (title, X, rate) in zip(axes, panels, strict=True):
        on, off = _window(X)
        g = on + int(np.argmin(X[on:off + 1, _I["RGRIP"], 2]))
        frames = [on, (on + g) // 2, g, (g + off) // 2, off]
        for fr, col in zip(frames, colours, strict=True):
            for a, b in links:
                ax.plot(X[fr, [a, b], 1], X[fr, [a, b], 2], color=col, lw=1.3)
        ax.plot(X[on:off + 1, _I["C7T1"], 1], X[on:off + 1, _I["C7T1"], 2], "k:", lw=0.8)
        ax.axhline(0.0, color="0.6", lw=0.8)
        ax.set_aspect("equal")
        ax.set_xlim(-0.5, 0.7)
        ax.set_ylim(-0.02, 1.85)
        ax.set_title(f"{title}\n{(off - on) / rate:.2f} s", fontsize=8)
        ax.set_xlabel("forward (m)", fontsize=7)
        ax.tick_params(labelsize=6)
    axes[0].set_ylabel("up (m)", fontsize=7)
    fig.suptitle("Pick-ups seen from the left (left leg, spine, head, left arm): start (dark "
                 "blue), half-way down, grasp (red), half-way up, end (grey); dotted: C7/T1 path",
                 fontsize=8)
    fig.tight_layout(rect=(0.0, 0.0, 1.0, 0.93))
    fig.savefig(path, dpi=100, bbox_inches="tight")
    plt.close(fig)


def calibration(n_subjects: int, n_targets: int, seed: int) -> str:
    """The calibration figures of the generator's variation (docs/results.md):
    model / oracle ratios fitted and evaluated on the same data (the default
    model, the better oracle per marker, as in examples/evaluate_synth.py),
    and the repeat-to-repeat C7/T1 path differences (10 x 10 x 2, seed 1)."""
    import warnings

    from motionreg import alternatives as alt
    from motionreg.evaluate import fit_and_evaluate, oracle_ratios
    from motionreg.model import MotionModel
    from motionreg.preprocess import fill_gaps_dataset

    body = "box-lift-23"
    out = make_box_lifts(min(n_subjects, 10), min(n_targets, 10), 2, seed=seed + 1,
                         progress=False, return_truth=True)
    truth = cast(tuple[MotionDataset, MotionDataset], out)[1]
    d = [c7_path_difference(*(truth[int(i)]["C7T1"] for i in g.index))
         for _, g in truth.trials.groupby(["subject", "target", "phase"])]
    ds = cast(MotionDataset, make_box_lifts(n_subjects, n_targets, seed=seed, progress=False))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        ds, _ = fill_gaps_dataset(ds, max_gap=0.2)
        model = fit_and_evaluate(lambda: MotionModel(body), ds, progress=False)
        paper = fit_and_evaluate(lambda: MotionModel(body, shrinkage=0.0, hand_curves="polar"),
                                 ds, progress=False)
        orc = [fit_and_evaluate(lambda hc=hc: alt.oracle_model(body, ds, hand_curves=hc), ds,
                                progress=False) for hc in ("polar", "plane")]
    lines = [f"repeat-to-repeat C7/T1 path difference: median {np.median(d) * 100:.2f} cm, "
             f"mean {np.mean(d) * 100:.2f} cm"]
    for name, r in (("default model", model), ("paper's estimator", paper)):
        rat = oracle_ratios(r, orc)
        lines.append(f"{name}: RGRIP {r.median('RGRIP') * 100:.2f} cm, C7T1 "
                     f"{r.median('C7T1') * 100:.2f} cm; / oracle RGRIP {rat['RGRIP']:.3f}, "
                     f"C7T1 {rat['C7T1']:.3f}")
    lines.append("oracle (better per marker): RGRIP "
                 f"{min(o.median('RGRIP') for o in orc) * 100:.2f} cm, C7T1 "
                 f"{min(o.median('C7T1') for o in orc) * 100:.2f} cm")
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    root = Path(__file__).resolve().parents[1]
    ap.add_argument("--out", default=str(root / "docs"))
    ap.add_argument("--cmu", default=str(root.parent / "shared" / "data" / "cmu_boxlift"))
    ap.add_argument("--n-subjects", type=int, default=20)
    ap.add_argument("--n-targets", type=int, default=30)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--calibration", action="store_true",
                    help="print the calibration figures instead (several minutes)")
    args = ap.parse_args()
    if args.calibration:
        print(calibration(args.n_subjects, args.n_targets, args.seed))
        return
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    cmu, cmu_motions = cmu_features(Path(args.cmu))
    F, _truth, paths = synth_features(args.n_subjects, args.n_targets, args.seed)
    table = feature_table(F, cmu)
    panels: list[tuple[str, FloatArray, float]] = []
    for strat in ("stoop", "squat"):
        g = F[(F["strategy"] == strat) & (F["repeat"] == 1)]
        if len(g):
            med = g["peak knee flexion (deg)"].median()
            row = g.iloc[int(np.argmin(np.abs(g["peak knee flexion (deg)"] - med)))]
            panels.append((f"synthetic {strat} ({row['subject']})",
                           paths[(str(row["subject"]), 1)], 20.0))
    for name, strat in CMU_TRIALS.items():
        panels.append((f"CMU {name} ({strat})", cmu_motions[name].positions, 120.0))
    stick_figure(panels, out / "synth_vs_real.png")
    cmd = (f"python examples/synth_vs_real.py --n-subjects {args.n_subjects} --n-targets "
           f"{args.n_targets} --seed {args.seed}")
    md = (f"# Synthetic floor pick-ups beside the CMU pick-ups\n\n`{cmd}`\n\n"
          f"Synthetic: the lowest shelf of `make_box_lifts({args.n_subjects}, {args.n_targets}, "
          f"2, seed={args.seed})` (noise-free truth), phases reach_back + return_with_box; "
          f"CMU: subject 115, trials {', '.join(CMU_TRIALS)}. Mean (range).\n\n{table}\n")
    (out / "synth_vs_real.md").write_text(md, encoding="utf-8")
    print(md)
    print(f"wrote {out / 'synth_vs_real.png'} and {out / 'synth_vs_real.md'}")


if __name__ == "__main__":
    main()

"""Joint angles from UE-ADL joint centres against the database's own processed angles.

For every reach of every subject (onset to offset, both resampled to 101 points of
normalised time), against the database's ``elbow flexion-extension`` and ``Shoulder
flexion-extension`` (``ADLxxx*angles.csv``, 100 Hz), this prints per subject the median
over reaches of the RMS difference, the mean difference (ours minus the database's)
and the correlation, for:

``anat_marker``
    our elbow flexion (the angle between the shoulder-elbow and elbow-wrist
    joint-centre lines, 0 straight) on the loader's default joint centres (shoulder
    point: the greater-tuberosity marker xGTH);
``anat_func``
    the same angle with the functional glenohumeral centre
    (``load_ue_adl(..., shoulder_centre="functional")``);
``static_zero_marker``
    ``anat_marker`` minus the same angle in the static trial (shoulder point xGTH);
``static_zero``
    ``anat_func`` minus the same angle in the subject's static calibration trial: the
    database's zero (see below), taken from the static trial's joint centres, not
    fitted to the database's angles;
``clusters``
    the database's convention recomputed from the raw marker clusters (not from joint
    centres): the angle between the static-trial forward axis (lab +Y) carried by the
    forearm cluster and by the upper-arm cluster, i.e. the second angle of the Y-X-Y
    sequence of the forearm cluster's rotation relative to the upper-arm cluster,
    both rotations measured from the static trial.

and for the shoulder, our elevation of the upper arm from the downward vertical
(``anat_marker``, ``anat_func``, ``static_zero``) and ``clusters``: the second (X)
angle of the Z-X-Y sequence of the upper-arm cluster's rotation relative to the
shoulder cluster, measured from the static trial.

What the ``clusters`` rows show: every processed angle of the database is a rotation
of a marker cluster relative to its orientation in the static calibration trial, so
its zeros are that posture (arms forward), not full extension.

    python examples/ue_adl_angles.py [../shared/data/ue_adl] [--per-reach out.csv]
    python examples/ue_adl_angles.py --search ADL001 ADL003    # how the convention was found
    python examples/ue_adl_angles.py --centres                 # functional centres, static axes

``--search`` decomposes each cluster's rotation from the static trial (relative to the
laboratory or to the proximal cluster, in either frame) with every Euler/Cardan
sequence and prints, per database column, the four best matches (median over the
given subjects of the median RMS over reaches; ``k`` is the angle's place in the
sequence, ``sign`` its sign). ``--centres`` prints, per subject and side, the
functional glenohumeral centre's offset from xGTH (subject's axes), its fit residual,
the angle of the static trial's upper-arm and forearm joint-centre lines from the
forward axis, the frames of our cut against the database's, and the within-reach SD
of the upper arm's length (SJC to EJC; median over the subject's reaches) with either
shoulder centre.
"""

from __future__ import annotations

import argparse
import logging
from pathlib import Path

import numpy as np
import pandas as pd
from numpy.typing import NDArray

from motionreg import Motion
from motionreg.analysis.angles import angle_array
from motionreg.datasets import load_ue_adl
from motionreg.io import vicon
from motionreg.preprocess import kabsch, static_reference

FloatArray = NDArray[np.float64]
ELBOW, SHOULDER = "elbow flexion-extension", "Shoulder flexion-extension"
VARIANTS = ("anat_marker", "anat_func", "static_zero_marker", "static_zero", "clusters")


def _norm(a: FloatArray, n: int = 101) -> FloatArray:
    a = np.asarray(a, dtype=float)
    x = np.linspace(0, 1, len(a))
    ok = np.isfinite(a)
    return np.interp(np.linspace(0, 1, n), x[ok], a[ok])


def _between(a: FloatArray, b: FloatArray) -> FloatArray:
    c = np.linalg.norm(np.cross(a, b), axis=-1)
    return np.degrees(np.arctan2(c, np.sum(a * b, axis=-1)))


def _cluster(side: str, seg: str) -> list[str]:
    return [f"{side}{seg}{i}" for i in range(1, 5)]


def _rotations(static: Motion, raw: Motion, side: str, seg: str,
               frames: slice) -> tuple[FloatArray, FloatArray]:
    names = _cluster(side, seg)
    return kabsch(static_reference(static, names), raw.positions[frames][:, raw.indices(names)])


def _zxy_x(r: FloatArray) -> FloatArray:
    """Second angle (about X) of the intrinsic Z-X-Y sequence: asin(R[2, 1])."""
    return np.degrees(np.arcsin(np.clip(r[..., 2, 1], -1.0, 1.0)))


def compare(root: Path, subjects: list[str] | None = None) -> pd.DataFrame:
    """One row per reach, joint angle and variant: rms, mean_diff, corr (degrees)."""
    logging.getLogger("motionreg.datasets.ue_adl").setLevel(logging.ERROR)
    marker = load_ue_adl(root, subjects=subjects, progress=False)
    func = load_ue_adl(root, subjects=subjects, progress=False, shoulder_centre="functional")
    statics: dict[str, Motion] = {}
    rows = []
    for (_, row), mm, mf in zip(marker.trials.iterrows(), marker.motions, func.motions,
                                strict=True):
        subj, trial, side = row["subject"], row["trial"], row["hand"]
        f = root / subj / f"{trial}angles.csv"
        if not f.exists():
            continue
        ref = pd.read_csv(f)
        if subj not in statics:
            statics[subj] = vicon.read(root / subj / f"{subj}_static.csv")
        st = statics[subj]
        raw = vicon.read(root / subj / f"{trial}.csv")
        frames = slice(mm.metadata["onset_frame"], mm.metadata["offset_frame"] + 1)
        s = side.lower()
        which = [f"elbow_flexion_{s}", f"shoulder_elevation_vertical_{s}"]
        _, a_marker = angle_array(mm.positions, mm.markers, which)
        _, a_func = angle_array(mf.positions, mf.markers, which)
        # the static trial's joint centres: the functional shoulder centre in the static
        # frame (the loaded SJC carried back by the shoulder cluster), the epicondyle and
        # styloid midpoints
        r_sho, t_sho = _rotations(st, raw, side, "SHO", frames)
        sjc = mf[f"{side}SJC"]
        ok = np.isfinite(r_sho).all(axis=(1, 2))
        sjc0 = np.median(np.einsum("nji,nj->ni", r_sho[ok], sjc[ok] - t_sho[ok]), axis=0)
        ejc0 = static_reference(st, [f"{side}LEP", f"{side}MEP"]).mean(axis=0)
        wjc0 = static_reference(st, [f"{side}SPR", f"{side}SPU"]).mean(axis=0)
        down = np.array([0.0, 0.0, -1.0])
        elbow0 = float(_between(ejc0 - sjc0, wjc0 - ejc0))
        shoulder0 = float(_between(ejc0 - sjc0, down))
        gth0 = static_reference(st, [f"{side}GTH"])[0]
        elbow0_m = float(_between(ejc0 - gth0, wjc0 - ejc0))
        shoulder0_m = float(_between(ejc0 - gth0, down))
        # the database's convention from the clusters
        r_ua, _ = _rotations(st, raw, side, "UAR", frames)
        r_fa, _ = _rotations(st, raw, side, "LAR", frames)
        y_ua, y_fa = r_ua[..., :, 1], r_fa[..., :, 1]           # R @ e_y
        elbow_cl = _between(y_ua, y_fa)
        shoulder_cl = _zxy_x(np.einsum("nji,njk->nik", r_sho, r_ua))
        ours = {
            "elbow": {"anat_marker": a_marker[:, 0], "anat_func": a_func[:, 0],
                      "static_zero_marker": a_marker[:, 0] - elbow0_m,
                      "static_zero": a_func[:, 0] - elbow0, "clusters": elbow_cl},
            "shoulder": {"anat_marker": a_marker[:, 1], "anat_func": a_func[:, 1],
                         "static_zero_marker": a_marker[:, 1] - shoulder0_m,
                         "static_zero": a_func[:, 1] - shoulder0, "clusters": shoulder_cl},
        }
        for angle, col in (("elbow", ELBOW), ("shoulder", SHOULDER)):
            b = _norm(ref[col].to_numpy(dtype=float))
            for variant, v in ours[angle].items():
                a = _norm(v)
                rows.append({"subject": subj, "trial": trial, "task": row["task"],
                             "hand": side, "angle": angle, "variant": variant,
                             "rms": float(np.sqrt(np.mean((a - b) ** 2))),
                             "mean_diff": float(np.mean(a - b)),
                             "corr": float(np.corrcoef(a, b)[0, 1]),
                             "static_deg": elbow0 if angle == "elbow" else shoulder0})
    return pd.DataFrame(rows)


def per_subject(res: pd.DataFrame, angle: str) -> pd.DataFrame:
    """Median over each subject's reaches of rms, mean_diff and corr, per variant."""
    sub = res[res.angle == angle]
    tab = sub.pivot_table(index="subject", columns="variant",
                          values=["rms", "mean_diff", "corr"], aggfunc="median")
    tab = tab.reindex(columns=pd.MultiIndex.from_product([["rms", "mean_diff", "corr"],
                                                          VARIANTS]))
    tab[("static_deg", "")] = sub.groupby("subject")["static_deg"].median()
    tab[("reaches", "")] = sub.groupby("subject")["trial"].nunique()
    return tab


def search(root: Path, subjects: list[str]) -> pd.DataFrame:
    """Every Euler/Cardan decomposition of the cluster rotations against every column."""
    from itertools import permutations

    from scipy.spatial.transform import Rotation

    seqs = ["".join(q) for q in permutations("XYZ")] + [
        a + b + a for a in "XYZ" for b in "XYZ" if a != b]
    ds = load_ue_adl(root, subjects=subjects, progress=False)
    acc: dict[tuple[object, ...], list[float]] = {}
    statics: dict[str, Motion] = {}
    for (_, row), m in zip(ds.trials.iterrows(), ds.motions, strict=True):
        subj, trial, side = row["subject"], row["trial"], row["hand"]
        f = root / subj / f"{trial}angles.csv"
        if not f.exists():
            continue
        ref = pd.read_csv(f)
        st = statics.setdefault(subj, vicon.read(root / subj / f"{subj}_static.csv"))
        raw = vicon.read(root / subj / f"{trial}.csv")
        frames = slice(m.metadata["onset_frame"], m.metadata["offset_frame"] + 1)
        rot = {seg: _rotations(st, raw, side, seg, frames)[0]
               for seg in ("SHO", "UAR", "LAR", "HAN")}
        eye = np.broadcast_to(np.eye(3), rot["UAR"].shape)
        pairs = {"UAR/lab": (eye, rot["UAR"]), "UAR/SHO": (rot["SHO"], rot["UAR"]),
                 "LAR/UAR": (rot["UAR"], rot["LAR"]), "SHO/lab": (eye, rot["SHO"]),
                 "HAN/LAR": (rot["LAR"], rot["HAN"])}
        cols = {c: _norm(ref[c].to_numpy(dtype=float)) for c in ref.columns[1:]}
        for pname, (rp, rd) in pairs.items():
            for frame in ("proximal", "lab"):
                rr = (np.einsum("nji,njk->nik", rp, rd) if frame == "proximal"
                      else np.einsum("nij,nkj->nik", rd, rp))
                ok = np.isfinite(rr).all(axis=(1, 2))
                for seq in seqs:
                    e = np.full((len(rr), 3), np.nan)
                    e[ok] = Rotation.from_matrix(rr[ok]).as_euler(seq, degrees=True)
                    for k in range(3):
                        ek = _norm(e[:, k])
                        for sign in (1, -1):
                            for c, y in cols.items():
                                rms = float(np.sqrt(np.mean((sign * ek - y) ** 2)))
                                acc.setdefault((c, pname, frame, seq, k, sign, subj),
                                               []).append(rms)
    rows = [(*key, float(np.median(v))) for key, v in acc.items()]
    res = pd.DataFrame(rows, columns=["column", "pair", "frame", "seq", "k", "sign",
                                      "subject", "rms"])
    return (res.groupby(["column", "pair", "frame", "seq", "k", "sign"])["rms"].median()
            .reset_index())


def centres(root: Path) -> pd.DataFrame:
    """Functional shoulder centres against xGTH, static axes, frame counts."""
    func = load_ue_adl(root, progress=False, shoulder_centre="functional")
    marker = load_ue_adl(root, progress=False)
    rows = []
    for subj in func.subjects["subject"]:
        st = vicon.read(root / subj / f"{subj}_static.csv")
        strn = static_reference(st, ["STRN"])[0]
        fwd = float(np.sign(np.mean([static_reference(st, [f"{x}FTP"])[0][1] - strn[1]
                                     for x in "RL"])))
        trials = func.trials[func.trials.subject == subj]
        for side in "RL":
            # the loaded SJC carried back to the static frame by the shoulder cluster
            c0, extra = [], []
            for i in trials.index:
                m, row = func.motions[i], func.trials.loc[i]
                raw = vicon.read(root / subj / f"{row['trial']}.csv")
                frames = slice(m.metadata["onset_frame"], m.metadata["offset_frame"] + 1)
                r, t = _rotations(st, raw, side, "SHO", frames)
                ok = np.isfinite(r).all(axis=(1, 2))
                c0.append(np.einsum("nji,nj->ni", r[ok], m[f"{side}SJC"][ok] - t[ok]))
                f = root / subj / f"{row['trial']}angles.csv"
                if row["hand"] == side and f.exists():
                    extra.append(len(pd.read_csv(f)) - m.n_frames)
            c = np.median(np.concatenate(c0), axis=0)
            gth = static_reference(st, [f"{side}GTH"])[0]
            d = c - gth
            lateral = (1.0 if side == "R" else -1.0) * fwd
            ejc0 = static_reference(st, [f"{side}LEP", f"{side}MEP"]).mean(axis=0)
            wjc0 = static_reference(st, [f"{side}SPR", f"{side}SPU"]).mean(axis=0)
            ahead = np.array([0.0, fwd, 0.0])
            sd = {k: float(np.median([1000 * np.linalg.norm(
                ds.motions[i][f"{side}SJC"] - ds.motions[i][f"{side}EJC"], axis=1).std()
                for i in trials.index])) for k, ds in (("marker", marker), ("func", func))}
            rows.append({"subject": subj, "side": side,
                         "offset_cm": 100 * float(np.linalg.norm(d)),
                         "inferior_cm": -100 * d[2], "medial_cm": -100 * d[0] * lateral,
                         "posterior_cm": -100 * d[1] * fwd,
                         "upper_arm_from_forward_deg": float(_between(ejc0 - c, ahead)),
                         "forearm_from_forward_deg": float(_between(wjc0 - ejc0, ahead)),
                         "db_minus_our_frames": float(np.median(extra)) if extra else np.nan,
                         "sd_upper_arm_mm_xGTH": sd["marker"],
                         "sd_upper_arm_mm_functional": sd["func"]})
    return pd.DataFrame(rows)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("root", nargs="?", default="../shared/data/ue_adl")
    ap.add_argument("--per-reach", help="write the per-reach table (CSV) here")
    ap.add_argument("--search", nargs="+", metavar="SUBJECT",
                    help="search the database's convention on these subjects")
    ap.add_argument("--centres", action="store_true",
                    help="functional centres, static axes and frame counts")
    args = ap.parse_args()
    pd.set_option("display.width", 200)
    if args.search:
        res = search(Path(args.root), args.search)
        for col, g in res.groupby("column"):
            print(col)
            print(g.sort_values("rms").head(4).round(2).to_string(index=False))
        return
    if args.centres:
        tab = centres(Path(args.root))
        print(tab.round(1).to_string(index=False))
        print(tab.describe().round(1).loc[["min", "50%", "max"]].to_string())
        print("median over subjects, by side:")
        print(tab.groupby("side")[["sd_upper_arm_mm_xGTH", "sd_upper_arm_mm_functional"]]
              .median().round(1).to_string())
        return
    res = compare(Path(args.root))
    if args.per_reach:
        res.to_csv(args.per_reach, index=False)
    for angle in ("elbow", "shoulder"):
        tab = per_subject(res, angle)
        print(f"\n{angle}: median over each subject's reaches (degrees; mean_diff = ours - "
              "database; static_deg = our angle in the static trial, functional centre)")
        print(tab.round(2).to_string())
        med = tab["rms"].median()
        print(f"{angle}: median over subjects of the per-subject median RMS: "
              + ", ".join(f"{v} {med[v]:.1f}" for v in VARIANTS)
              + f" ({res[res.angle == angle].trial.nunique()} reaches)")


if __name__ == "__main__":
    main()

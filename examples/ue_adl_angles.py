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


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("root", nargs="?", default="../shared/data/ue_adl")
    ap.add_argument("--per-reach", help="write the per-reach table (CSV) here")
    args = ap.parse_args()
    res = compare(Path(args.root))
    if args.per_reach:
        res.to_csv(args.per_reach, index=False)
    pd.set_option("display.width", 200)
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

"""Where the UE-ADL joint-centre error comes from (docs/results.md, "Diagnostics").

Usage (from the project root)::

    python examples/ue_adl_diagnostics.py [--data ../shared/data/ue_adl] [--n-jobs 2]

Prints four tables, all leave-one-subject-out unless said:

1. the natural-variability floor measured without any model (the plain mean
   of the subject's other repetitions, time-normalised, in lab coordinates)
   against the model-based floor (the oracle ``C(subject)`` decoded in stretch
   pivot coordinates, leave-one-repetition-out) with segment lengths from
   stature and with the subject's own lengths;
2. the error of the segment lengths predicted from stature (and from stature
   plus the measured arm lengths of participants.csv), per link;
3. the pivot precedence of the arm chain: the default ``["EJC"]`` against the
   other interior markers, for the model and its floor;
4. fixed ridge shrinkage from 3 to 300 against the inner cross-validated
   choice and the intercept-only model.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from collections.abc import Callable
from functools import partial
from pathlib import Path
from typing import Any

import numpy as np

import motionreg
from motionreg import alternatives as alt
from motionreg.datasets.ue_adl import moving_arm
from motionreg.evaluate import EvaluationResult, cross_validate
from motionreg.model import MotionModel

MARKERS = ["STRN", "SJC", "EJC", "WJC", "FTP", "all"]


def _row(name: str, values: list[float]) -> str:
    return f"| {name} | " + " | ".join(f"{v * 100:.2f}" for v in values) + " |"


def _res(name: str, r: EvaluationResult) -> str:
    return _row(name, [r.median(m) for m in MARKERS])


def _header(first: str, cols: list[str]) -> str:
    return f"| {first} | " + " | ".join(cols) + " |\n|" + "---|" * (len(cols) + 1)


def _resampled(ds: motionreg.MotionDataset, n: int = 50) -> np.ndarray:
    """Every motion at ``n`` evenly spaced normalised times: (n_motions, n, n_markers, 3)."""
    grid = np.linspace(0.0, 1.0, n)
    out = []
    for m in ds.motions:
        tn = (m.times - m.times[0]) / (m.times[-1] - m.times[0])
        flat = m.positions.reshape(m.n_frames, -1)
        out.append(np.stack([np.interp(grid, tn, flat[:, j]) for j in range(flat.shape[1])],
                            -1).reshape(n, m.n_markers, 3))
    return np.array(out)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    root = Path(__file__).resolve().parents[1]
    ap.add_argument("--data", default=str(root.parent / "shared" / "data" / "ue_adl"))
    ap.add_argument("--n-jobs", type=int, default=None)
    args = ap.parse_args()
    t0 = time.time()
    full = motionreg.load_ue_adl(args.data, progress=False)
    ds = moving_arm(full)
    tab = ds.trials
    body_text = (Path(motionreg.__file__).parent / "bodies" / "upper-limb.toml").read_text()
    print(f"{len(ds)} reaches ({time.time() - t0:.0f} s)\n")

    # 1. floors
    p = _resampled(ds)
    names = list(ds.motions[0].markers)
    order = [names.index(m) for m in MARKERS[:-1]]
    subj, task, hand = (tab[c].to_numpy() for c in ("subject", "task", "hand"))
    errs = []
    for i in range(len(p)):
        same = (subj == subj[i]) & (task == task[i]) & (hand == hand[i])
        same[i] = False
        errs.append(np.linalg.norm(p[same].mean(0) - p[i], axis=-1).mean(0)[order])
    raw = np.median(np.array(errs), axis=0)
    raw_all = float(np.median(np.array(errs).mean(axis=1)))
    print("## 1. Floor: the subject's other repetitions (cm, median over reaches)\n")
    print(_header("method", MARKERS))
    print(_row("plain mean of the other repetitions (no model, lab frame)",
               [*raw.tolist(), raw_all]))
    form = alt.oracle_formula(ds, "upper-limb")
    for label, lf in (("stature", "stature_m"), ("the subject's own", "C(subject)")):
        r = cross_validate(partial(MotionModel, "upper-limb", formula=form, shrinkage=0.0,
                                   length_formula=lf),
                           ds, by="repetition", n_jobs=args.n_jobs, progress=False)
        print(_res(f"oracle C(subject), stretch pivot, lengths from {label}", r))

    # 2. segment lengths
    print("\n## 2. Segment lengths predicted for a left-out subject (RMS error, mm)\n")
    links = ["STRN-SJC", "SJC-EJC", "EJC-WJC", "WJC-FTP"]
    print(_header("side, predictors", links))
    seg = np.linalg.norm(np.diff(p[:, :, order], axis=2), axis=-1)  # (n, 50, 4)
    med = np.median(seg, axis=1)
    subjects = sorted(set(subj))
    st = full.subjects.set_index("subject").loc[subjects]
    for side in ("L", "R"):
        nominal = np.array([np.median(med[(subj == s) & (hand == side)], axis=0)
                            for s in subjects])
        ua = st[f"upper_arm_length_{side}_m"].to_numpy()
        fa = st[f"forearm_length_{side}_m"].to_numpy()
        one = np.ones(len(subjects))
        for label, x in (("mean", one[:, None]),
                         ("stature", np.c_[one, st["stature_m"].to_numpy()]),
                         ("stature + measured arm lengths",
                          np.c_[one, st["stature_m"].to_numpy(), ua, fa])):
            res = []
            for k in range(len(subjects)):
                keep = np.arange(len(subjects)) != k
                b = np.linalg.lstsq(x[keep], nominal[keep], rcond=None)[0]
                res.append(x[k] @ b - nominal[k])
            rms = np.sqrt((np.array(res) ** 2).mean(axis=0)) * 1000
            print(f"| {side}, {label} | " + " | ".join(f"{v:.1f}" for v in rms) + " |")

    # 3. pivot precedence
    print("\n## 3. Pivot precedence of the arm chain (cm)\n")
    print(_header("pivots", [f"LOSO {m}" for m in MARKERS] + [f"floor {m}" for m in MARKERS]))
    with tempfile.TemporaryDirectory() as tmp:
        for k, piv in enumerate(('["EJC"]', '["SJC"]', '["WJC"]', '["SJC", "WJC"]',
                                 '["SJC", "EJC"]', '["WJC", "EJC"]')):
            path = Path(tmp) / f"upper-limb-{k}.toml"
            path.write_text(body_text.replace('pivots = ["EJC"]', f"pivots = {piv}"))
            lo = cross_validate(partial(MotionModel, str(path)), ds, by="subject",
                                n_jobs=args.n_jobs, progress=False)
            fl = cross_validate(partial(alt.oracle_model, str(path), ds), ds,
                                by="repetition", n_jobs=args.n_jobs, progress=False)
            print(_row(piv, [lo.median(m) for m in MARKERS] + [fl.median(m) for m in MARKERS]))

    # 4. shrinkage
    print("\n## 4. Ridge shrinkage of the slopes (cm)\n")
    print(_header("shrinkage", MARKERS))
    makers: list[tuple[str, Callable[[], Any]]] = [
        ("inner leave-one-subject-out (default)", partial(MotionModel, "upper-limb")),
        *((f"fixed {a:g}", partial(MotionModel, "upper-limb", shrinkage=a))
          for a in (3.0, 30.0, 300.0)),
        ("intercept only (mean path shape)", partial(alt.mean_shape_model, "upper-limb"))]
    for label, mk in makers:
        print(_res(label, cross_validate(mk, ds, by="subject", n_jobs=args.n_jobs,
                                         progress=False)))
    print(f"\ndone in {time.time() - t0:.0f} s")


if __name__ == "__main__":
    main()

"""Calibration of ``MotionModel.sample``: coverage of held-out motions, leave-one-subject-out.

Usage (from the project root)::

    nice python examples/sample_calibration.py [--data ../shared/data/ue_adl] [--n 100]
        [--synth-subjects 8] [--out build/results/sampling]

For each data set (UE-ADL reaches, body "upper-limb"; the synthetic box lifts,
body "box-lift-23") and each subject: fit on the other subjects, draw ``--n``
samples for each of the held-out subject's motions (its inputs: start, target,
anchor, stature, ...), and count the held-out points (every frame of the
normalised-time grid, every marker) inside the pointwise 90% region of their
samples (:func:`motionreg.model.sampling.band_coverage`).

Two figures per marker:

- ``scale 1``: the fitted covariance roots as they are (nothing chosen);
- ``nested``: the factor ``c`` on the roots chosen inside each outer fold by
  an inner leave-one-subject-out over the training subjects only (the ``c``
  of a grid whose pooled inner coverage is nearest 0.90, linearly
  interpolated), then applied to the held-out subject. The held-out subject
  never influences its own ``c``.
"""

from __future__ import annotations

import argparse
import json
import time
import warnings
from pathlib import Path
from typing import Any

import numpy as np

import motionreg
from motionreg.datasets.ue_adl import moving_arm
from motionreg.evaluate import folds
from motionreg.model import MotionModel
from motionreg.model.sampling import band_coverage
from motionreg.motion import MotionDataset
from motionreg.preprocess import fill_gaps_dataset, resample
from motionreg.synth import make_box_lifts

GRID = (0.6, 0.8, 1.0, 1.25, 1.6)
N_FRAMES = 50


def observed(model: MotionModel, ds: MotionDataset) -> np.ndarray:
    """The motions of ``ds`` on the model's normalised-time grid, in its marker order."""
    markers = list(model.body_.markers)
    out = np.full((len(ds), N_FRAMES, len(markers), 3), np.nan)
    for i, m in enumerate(ds.motions):
        pos, _ = resample(m.select(markers), N_FRAMES)
        out[i] = pos
    return out


def hits(model: MotionModel, ds: MotionDataset, n: int, scales: tuple[float, ...], seed: int
         ) -> dict[float, tuple[np.ndarray, np.ndarray]]:
    """Per scale: (inside counts, counted) per marker for the motions of ``ds``."""
    obs = observed(model, ds)
    rows = model.inputs_from_dataset(ds)
    res = {}
    for c in scales:
        s = model.sample(rows, n, seed=seed, n_frames=N_FRAMES, scale=c)
        cov, cnt = band_coverage(s.positions, obs)
        res[c] = (np.nan_to_num(cov) * cnt, cnt)
    return res


def choose_scale(make: Any, train: MotionDataset, n: int, seed: int, inner: int) -> float:
    """The factor whose pooled inner coverage (training subjects only) is nearest 0.9.

    The inner folds leave out groups of training subjects (``inner`` groups; 0: one
    subject at a time, leave-one-subject-out)."""
    inside = dict.fromkeys(GRID, 0.0)
    total = dict.fromkeys(GRID, 0.0)
    subj = train.table()["subject"].astype(str).to_numpy()
    names = list(dict.fromkeys(subj))
    k = len(names) if inner <= 0 else min(inner, len(names))
    groups = [names[i::k] for i in range(k)]
    for grp in groups:
        idx = np.flatnonzero(np.isin(subj, grp))
        mask = np.ones(len(train), bool)
        mask[idx] = False
        model = make().fit(train.subset(mask), progress=False)
        for c, (h, cnt) in hits(model, train.subset(idx), n, GRID, seed).items():
            inside[c] += float(h.sum())
            total[c] += float(cnt.sum())
    cov = np.array([inside[c] / total[c] for c in GRID])
    # coverage rises with c; interpolate c at 0.9 on the grid (clipped to its ends)
    order = np.argsort(cov)
    return float(np.interp(0.9, cov[order], np.array(GRID)[order]))


def run(name: str, make: Any, ds: MotionDataset, n: int, seed: int, log: Any, inner: int
        ) -> dict[str, Any]:
    markers = None
    acc: dict[str, list[Any]] = {"scale 1": [], "nested": []}
    chosen = {}
    t0 = time.time()
    fl = folds(ds, "subject")
    for k, (subj, idx) in enumerate(fl):
        mask = np.ones(len(ds), bool)
        mask[idx] = False
        train, test = ds.subset(mask), ds.subset(idx)
        c = choose_scale(make, train, n, seed, inner)
        chosen[subj] = c
        model = make().fit(train, progress=False)
        markers = list(model.body_.markers)
        res = hits(model, test, n, (1.0, c), seed + 1)
        acc["scale 1"].append(res[1.0])
        acc["nested"].append(res[c])
        el = time.time() - t0
        c1 = res[1.0][0].sum() / res[1.0][1].sum()
        cn = res[c][0].sum() / res[c][1].sum()
        log(f"{name}: fold {k + 1}/{len(fl)} ({subj}) c = {c:.3f}, scale-1 coverage {c1:.3f}, "
            f"nested {cn:.3f}; {el:.0f} s, about {el / (k + 1) * (len(fl) - k - 1):.0f} s left")
    out: dict[str, Any] = {"dataset": name, "n_samples": n, "grid": GRID, "inner_folds": inner,
                           "chosen_scale": chosen}
    for key, parts in acc.items():
        h = np.sum([p[0] for p in parts], axis=0)
        cnt = np.sum([p[1] for p in parts], axis=0)
        assert markers is not None
        out[key] = {"per_marker": {m: (float(h[j] / cnt[j]) if cnt[j] else None)
                                   for j, m in enumerate(markers)},
                    "pooled": float(h.sum() / cnt.sum()),
                    "points": {m: int(cnt[j]) for j, m in enumerate(markers)}}
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    root = Path(__file__).resolve().parents[1]
    ap.add_argument("--data", default=str(root.parent / "shared" / "data" / "ue_adl"))
    ap.add_argument("--out", default=str(root / "build" / "results" / "sampling"))
    ap.add_argument("--n", type=int, default=100)
    ap.add_argument("--synth-subjects", type=int, default=8)
    ap.add_argument("--only", choices=("ue_adl", "synth"), default=None)
    ap.add_argument("--inner", type=int, default=4,
                    help="inner folds (groups of training subjects) choosing the factor; 0: "
                         "inner leave-one-subject-out (default 4)")
    ap.add_argument("--synth-model", choices=("default", "paper"), default="paper",
                    help="synthetic lifts: the default model, or the paper's estimator "
                         "(shrinkage 0, polar hand curves; faster to fit; default)")
    args = ap.parse_args()
    warnings.simplefilter("ignore")
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)

    def log(msg: str) -> None:
        print(msg, flush=True)

    def save(r: dict[str, Any]) -> None:
        path = out / f"coverage_{r['dataset']}.json"
        path.write_text(json.dumps(r, indent=2))
        log(f"{r['dataset']}: pooled coverage scale 1 {r['scale 1']['pooled']:.3f}, nested "
            f"{r['nested']['pooled']:.3f}; per marker (nested): "
            + ", ".join(f"{m} {v:.3f}" for m, v in r["nested"]["per_marker"].items()
                        if v is not None) + f"; written {path}")

    if args.only in (None, "ue_adl"):
        ue = moving_arm(motionreg.load_ue_adl(args.data, progress=False))
        ue, _ = fill_gaps_dataset(ue, max_gap=0.1)
        log(f"UE-ADL: {len(ue)} reaches of {ue.subjects.shape[0]} subjects")
        save(run("ue_adl", lambda: MotionModel("upper-limb"), ue, args.n, 0, log, args.inner))
    if args.only in (None, "synth"):
        syn = make_box_lifts(args.synth_subjects, 6, seed=3, progress=False)
        syn, _ = fill_gaps_dataset(syn, max_gap=0.1)
        log(f"synthetic lifts: {len(syn)} motions of {syn.subjects.shape[0]} subjects")
        opts: dict[str, Any] = ({} if args.synth_model == "default" else
                                {"shrinkage": 0.0, "hand_curves": "polar"})
        save(run("synth_lifts", lambda: MotionModel("box-lift-23", **opts), syn, args.n, 0, log,
                 args.inner))


if __name__ == "__main__":
    main()

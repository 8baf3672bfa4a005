"""Onset and offset of the UE-ADL loader against the database's own processed files.

Usage (from the project root)::

    python examples/ue_adl_onset.py [--data ../shared/data/ue_adl] [--out docs/figures]

Each reach ``ADLxxxTHn.csv`` has a processed file ``ADLxxxTHnangles.csv`` that
starts at the database's onset and ends at its offset (3 % of peak fingertip
speed, by its documentation); its first column, ``Finger Velocity``, is the
fingertip speed over those frames, in its own units and smoothing. The
database's onset frame in the raw recording is found by fitting that column,
up to a scale, into the fingertip speed of the raw recording
(:func:`motionreg.preprocess.match_offset`; the raw fingertip path low-passed
at 6 Hz, as smooth as the database's curve, for this alignment only); its offset
is the onset plus the processed file's length minus one. The length difference
needs no alignment at all.

Prints the frame differences (database - loader; 100 Hz, so one frame is
10 ms) per subject and per task and hand, and writes ``ue_adl_onset.png``.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import pandas as pd

import motionreg
from motionreg.io import vicon
from motionreg.preprocess import fill_gaps, lowpass, match_offset, speed


def database_bounds(root: Path, trial: str, hand: str) -> tuple[int, int, float, float]:
    """The database's (onset, offset) frames in the raw recording, the fit's relative RMS
    misfit and the processed velocity's last value over its peak."""
    subject = trial[:6]
    fv = pd.read_csv(root / subject / f"{trial}angles.csv")["Finger Velocity"].to_numpy(float)
    raw = vicon.read(root / subject / f"{trial}.csv").select([f"{hand}FTP"])
    smooth = lowpass(fill_gaps(raw, max_gap=1.0), 6.0, order=2)
    k, _, rms = match_offset(speed(smooth, f"{hand}FTP", smooth=1), fv)
    return k, k + fv.size - 1, rms, float(fv[-1] / fv.max())


def compare(root: Path) -> pd.DataFrame:
    """One row per loaded reach: loader and database bounds and their differences."""
    ds = motionreg.load_ue_adl(root, progress=False)
    rows = []
    for m, (_, t) in zip(ds.motions, ds.trials.iterrows(), strict=True):
        on_db, off_db, rms, end = database_bounds(root, str(t["trial"]), str(t["hand"]))
        on, off = int(m.metadata["onset_frame"]), int(m.metadata["offset_frame"])
        rows.append({"trial": t["trial"], "subject": t["subject"], "task": t["task"],
                     "hand": t["hand"], "onset_loader": on, "offset_loader": off,
                     "onset_db": on_db, "offset_db": off_db, "fit_rms": rms,
                     "db_end_fraction": end,
                     "d_onset": on_db - on, "d_offset": off_db - off,
                     "d_frames": (off_db - on_db) - (off - on)})
    return pd.DataFrame(rows)


def _stats(g: pd.DataFrame) -> pd.Series:
    out = {}
    for c in ("d_onset", "d_offset", "d_frames"):
        v = g[c].to_numpy()
        out[f"{c} median"] = float(np.median(v))
        out[f"{c} min"] = int(v.min())
        out[f"{c} max"] = int(v.max())
    out["n"] = len(g)
    return pd.Series(out)


def _markdown(t: pd.DataFrame) -> str:
    """Median / min / max per difference, one row per group."""
    head = ["group", "n", "onset median [min, max]", "offset median [min, max]",
            "length median [min, max]"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for key, r in t.iterrows():
        cells = [" ".join(key) if isinstance(key, tuple) else str(key), str(int(r["n"]))]
        for c in ("d_onset", "d_offset", "d_frames"):
            cells.append(f"{r[c + ' median']:+.1f} [{int(r[c + ' min']):+d}, "
                         f"{int(r[c + ' max']):+d}]")
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    root = Path(__file__).resolve().parents[1]
    ap.add_argument("--data", default=str(root.parent / "shared" / "data" / "ue_adl"))
    ap.add_argument("--out", default=str(root / "docs" / "figures"))
    args = ap.parse_args()
    data = Path(args.data)
    tab = compare(data)
    print(f"{len(tab)} reaches; frame differences database - loader (1 frame = 10 ms)\n")
    q = [5, 25, 50, 75, 95]
    for c in ("d_onset", "d_offset", "d_frames"):
        v = tab[c].to_numpy()
        print(f"{c}: percentiles {q} = {np.percentile(v, q).tolist()}, within 2 frames "
              f"{np.mean(np.abs(v) <= 2):.0%}, within 5 {np.mean(np.abs(v) <= 5):.0%}, "
              f"max |d| {np.abs(v).max()}")
    print(f"alignment misfit (RMS / peak): median {tab['fit_rms'].median():.3f}, "
          f"max {tab['fit_rms'].max():.3f}")
    print(f"database velocity at its offset / its peak: median "
          f"{tab['db_end_fraction'].median():.3f}\n")
    print(_markdown(tab.groupby("subject").apply(_stats, include_groups=False)))
    print()
    print(_markdown(tab.groupby(["task", "hand"]).apply(_stats, include_groups=False)))

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 3, figsize=(13, 3.6))
    bins = np.arange(-30.5, 31.5, 1.0)
    for ax, c, label in zip(axes[:2], ("d_onset", "d_offset"), ("onset", "offset"),
                            strict=True):
        ax.hist(tab[c], bins=bins, color="0.4")
        ax.axvline(0, color="k", lw=0.8)
        ax.set_xlabel(f"{label}: database - loader (frames, 10 ms)")
        ax.set_ylabel("reaches")
        ax.set_title(f"{label}: median {tab[c].median():+.0f}, IQR "
                     f"[{tab[c].quantile(0.25):+.0f}, {tab[c].quantile(0.75):+.0f}]", fontsize=9)
    ax = axes[2]
    worst = tab.loc[tab["d_offset"].abs().idxmax()]
    trial, hand = str(worst["trial"]), str(worst["hand"])
    raw = vicon.read(data / trial[:6] / f"{trial}.csv")
    v = speed(raw, f"{hand}FTP")
    fv = pd.read_csv(data / trial[:6] / f"{trial}angles.csv")["Finger Velocity"].to_numpy()
    t = np.arange(v.size)
    ax.plot(t, v / v.max(), "k-", lw=1, label="loader's fingertip speed / peak")
    ax.plot(np.arange(fv.size) + worst["onset_db"], fv / fv.max(), "C1-", lw=1.5,
            label="database's Finger Velocity / peak")
    ax.axhline(0.03, color="0.5", lw=0.6, ls=":")
    for x, colour, ls in ((worst["onset_loader"], "k", "--"), (worst["offset_loader"], "k", "--"),
                          (worst["onset_db"], "C1", ":"), (worst["offset_db"], "C1", ":")):
        ax.axvline(x, color=colour, ls=ls, lw=0.8)
    ax.set_xlim(max(0, worst["onset_loader"] - 30), worst["offset_db"] + 40)
    ax.set_xlabel("raw frame")
    ax.set_title(f"largest offset difference: {trial} ({worst['d_offset']:+d} frames)",
                 fontsize=9)
    ax.legend(fontsize=7, frameon=False)
    fig.tight_layout()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    fig.savefig(out / "ue_adl_onset.png", dpi=100)
    print(f"\nwrote {out / 'ue_adl_onset.png'}")


if __name__ == "__main__":
    main()

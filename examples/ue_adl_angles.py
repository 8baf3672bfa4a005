"""Joint angles from UE-ADL joint centres against the database's own processed angles.

For every reach of every subject: our elbow flexion (the angle between the
shoulder-elbow and elbow-wrist joint-centre lines) and shoulder elevation (upper arm
from the downward vertical) against the database's ``elbow flexion-extension`` and
``Shoulder flexion-extension`` (``ADLxxx*angles.csv``, onset to offset, 100 Hz),
both resampled to 101 points of normalised time. Prints per subject the median over
reaches of the RMS difference, the mean difference and the correlation.

    python examples/ue_adl_angles.py [../shared/data/ue_adl]
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pandas as pd

from motionreg.analysis.angles import angle_array
from motionreg.datasets import load_ue_adl


def _norm(a: np.ndarray, n: int = 101) -> np.ndarray:
    return np.interp(np.linspace(0, 1, n), np.linspace(0, 1, len(a)), a)


def main() -> None:
    root = Path(sys.argv[1] if len(sys.argv) > 1 else "../shared/data/ue_adl")
    ds = load_ue_adl(root, progress=False)
    rows = []
    for (_, row), m in zip(ds.trials.iterrows(), ds.motions, strict=True):
        f = root / row["subject"] / f"{row['trial']}angles.csv"
        if not f.exists():
            continue
        ref = pd.read_csv(f)
        s = row["hand"].lower()
        _, ours = angle_array(m.positions, m.markers,
                              [f"elbow_flexion_{s}", f"shoulder_elevation_vertical_{s}"])
        for k, (name, col) in enumerate((("elbow", "elbow flexion-extension"),
                                         ("shoulder", "Shoulder flexion-extension"))):
            a = _norm(ours[:, k])
            b = _norm(ref[col].to_numpy(dtype=float))
            rows.append({"subject": row["subject"], "task": row["task"], "angle": name,
                         "rms": float(np.sqrt(np.mean((a - b) ** 2))),
                         "mean_diff": float(np.mean(a - b)),
                         "corr": float(np.corrcoef(a, b)[0, 1]),
                         "frames_ours": m.n_frames, "frames_db": len(ref)})
    res = pd.DataFrame(rows)
    pd.set_option("display.width", 120)
    for name in ("elbow", "shoulder"):
        sub = res[res.angle == name]
        per = sub.groupby("subject")[["rms", "mean_diff", "corr"]].median().round(2)
        per["reaches"] = sub.groupby("subject").size()
        print(f"\n{name}: median over reaches, per subject (degrees)")
        print(per.to_string())
        print(f"{name}: median over subjects of the per-subject median RMS: "
              f"{per['rms'].median():.1f} deg; correlation {per['corr'].median():.3f}; "
              f"{len(sub)} reaches")
        by_task = sub.groupby("task")[["rms", "mean_diff", "corr"]].median().round(2)
        print(by_task.to_string())


if __name__ == "__main__":
    main()

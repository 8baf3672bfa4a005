"""Pictures of the synthetic box-lift data set.

Usage: python examples/synth_gallery.py OUT_DIR

Writes OUT_DIR/contact_sheet.png (stick figures of a short, a middle and a
tall subject lifting to a low, a middle and a high shelf; key frames of each
phase) and OUT_DIR/radial_deviation.png (the paper's Figure 1: radial
deviation of the right grip from its start-end line, 20 subjects, one target).
"""

from __future__ import annotations

import sys
from pathlib import Path
from typing import cast

import numpy as np

from motionreg.motion import MotionDataset
from motionreg.synth import LINKS, PHASES, make_box_lifts
from motionreg.viz.sticks import contact_sheet, plot_radial_deviation


def main(out: Path) -> None:
    out.mkdir(parents=True, exist_ok=True)
    ds = cast(MotionDataset, make_box_lifts(20, 30, 1, seed=0, progress=True, noise_m=0.0,
                                            gap_fraction=0.0))
    tab = ds.table()
    order = tab.drop_duplicates("subject").sort_values("stature_m")["subject"].tolist()
    who = [order[0], order[len(order) // 2], order[-1]]
    z = tab.drop_duplicates("target").set_index("target")["shelf_z"]
    targets = [int(z.idxmin()), int((z - z.median()).abs().idxmin()), int(z.idxmax())]
    picks, titles = [], []
    for s in who:
        for t in targets:
            for ph in PHASES:
                i = np.flatnonzero((tab["subject"] == s) & (tab["target"] == t)
                                   & (tab["phase"] == ph))[0]
                picks.append(ds[int(i)])
                titles.append(f"{s} ({tab['stature_m'].iloc[i]:.2f} m) T{t} "
                              f"z={tab['shelf_z'].iloc[i]:.2f}\n{ph}")
    contact_sheet(picks, LINKS, frames_per_motion=5, titles=titles, ncols=4,
                  path=out / "contact_sheet.png")
    # Figure 1: one mid-height target to the front, 20 subjects, to_shelf phase
    t = int((z - 1.0).abs().idxmin())
    sel = ds.select(target=t, phase="to_shelf")
    plot_radial_deviation(list(sel), "RGRIP", path=out / "radial_deviation.png",
                          title=f"right grip, target {t}, phase to_shelf, 20 subjects")
    print(f"wrote {out / 'contact_sheet.png'} and {out / 'radial_deviation.png'}")


if __name__ == "__main__":
    if len(sys.argv) != 2:
        raise SystemExit("usage: python examples/synth_gallery.py OUT_DIR")
    main(Path(sys.argv[1]))

"""The figures of docs/study.md: a small shelf-height study of the synthetic lifts.

Usage (from the project root)::

    nice python examples/study_figures.py [--out docs/figures]

Fits the box-lift model on synthetic lifts (8 subjects x 8 shelves), runs a study
(2 sexes x 3 age groups x 5 stature percentiles x 8 shelf heights x 3 box masses x
the 4 phases, mean motions) in this process, and draws the median peak trunk flexion
over shelf height and stature percentile, and the share of lifts with a lifting index
over 1 per shelf height and box mass.
"""

from __future__ import annotations

import argparse
import tempfile
import warnings
from pathlib import Path

import numpy as np

from motionreg.model import MotionModel
from motionreg.studies import heatmap, load_results, parse_spec, run_study, share_over
from motionreg.synth import make_box_lifts


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--out", default="docs/figures")
    args = ap.parse_args()
    warnings.simplefilter("ignore")
    out = Path(args.out)
    with tempfile.TemporaryDirectory() as tmp:
        data = make_box_lifts(8, 8, seed=0, progress=False)
        model = MotionModel("box-lift-23").fit(data, progress=False)
        path = model.save(Path(tmp) / "lifts.model")
        spec = parse_spec({
            "model": str(path), "output": str(Path(tmp) / "study"),
            "population": {"percentiles": [5, 25, 50, 75, 95]},
            "task": {"shelf_z": list(np.linspace(0.4, 1.6, 8).round(3)),
                     "box_mass_kg": [6.0, 9.0, 12.0]}})
        res = run_study(spec)
        tab = load_results(res.output)
    lifts = tab[tab["phase"] == "to_shelf"]
    grid = heatmap(lifts, "peak_trunk_flexion_deg", "shelf_z", "percentile",
                   out / "study_heatmap_trunk_flexion.png",
                   title="to_shelf: median peak trunk flexion (deg)")
    print(grid.round(1).to_string())
    share = share_over(tab[tab["phase"] == "to_shelf"], "lifting_index", 1.0, "shelf_z",
                       out / "study_share_li.png", hue="box_mass_kg")
    print((100 * share).round(0).to_string())


if __name__ == "__main__":
    main()

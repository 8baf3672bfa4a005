"""The stretch clipping epsilon on UE-ADL: how many values it clips, what it costs.

Usage (from the project root)::

    python examples/ue_adl_eps.py [--data ../shared/data/ue_adl] [--eps 1e-2 1e-3 1e-4 1e-6]
        [--links rigid curves] [--out build/results/ue_adl_eps]

Observed stretch values (``q`` in [0, 1] of the stretch pivot coordinates) are
clipped to ``[eps, 1 - eps]`` before the logit. At a nearly straight joint (the
wrist, 165 deg median in these reaches) the observed elbow-fingertip distance
can exceed what rigid nominal links allow, and the value is clipped: the
posture is pulled toward ``1 - eps``, whose decoded bend depends on eps, and
the logit of a value near 1 is large (``logit(1 - 1e-6) = 13.8``), so a few
clipped values pull the regressions' means. For each eps and link model this
prints the clipped count over all reaches (a model fitted on every reach), the
model's floor (``C(subject)``, leave-one-repetition-out) and its
leave-one-subject-out error, at every marker (cm, median over reaches).
"""

from __future__ import annotations

import argparse
import json
import time
from functools import partial
from pathlib import Path

import motionreg
from motionreg import alternatives as alt
from motionreg.datasets.ue_adl import moving_arm
from motionreg.evaluate import cross_validate
from motionreg.model import MotionModel

BODY = "upper-limb"
MARKERS = ["STRN", "SJC", "EJC", "WJC", "FTP", "all"]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    root = Path(__file__).resolve().parents[1]
    ap.add_argument("--data", default=str(root.parent / "shared" / "data" / "ue_adl"))
    ap.add_argument("--eps", type=float, nargs="+", default=[1e-2, 1e-3, 1e-4, 1e-6])
    ap.add_argument("--links", nargs="+", default=["rigid", "curves"])
    ap.add_argument("--out", default=str(root / "build" / "results" / "ue_adl_eps"))
    ap.add_argument("--n-jobs", type=int, default=1)
    args = ap.parse_args()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.time()
    ds = moving_arm(motionreg.load_ue_adl(args.data, progress=False))
    n_values = sum(m.n_frames for m in ds.motions) * 2  # two stretch values per frame
    print(f"{len(ds)} reaches, {n_values} stretch values ({time.time() - t0:.0f} s)", flush=True)
    rows = []
    head = "| links | eps | clipped | " + " | ".join(
        f"floor {m}" for m in MARKERS) + " | " + " | ".join(f"LOSO {m}" for m in MARKERS) + " |"
    lines = [head, "|" + "---|" * (3 + 2 * len(MARKERS))]
    for links in args.links:
        for eps in args.eps:
            full = MotionModel(BODY, links=links, eps=eps).fit(ds, progress=False)
            floor = cross_validate(partial(alt.oracle_model, BODY, ds, links=links, eps=eps), ds,
                                   by="repetition", n_jobs=args.n_jobs, progress=False)
            loso = cross_validate(partial(MotionModel, BODY, links=links, eps=eps), ds,
                                  by="subject", n_jobs=args.n_jobs, progress=False)
            row = {"links": links, "eps": eps, "n_clipped": int(full.n_clipped_),
                   "clipped_by_group": full.clipped_,
                   "floor_cm": {m: 100 * floor.median(m) for m in MARKERS},
                   "loso_cm": {m: 100 * loso.median(m) for m in MARKERS}}
            rows.append(row)
            lines.append(f"| {links} | {eps:g} | {row['n_clipped']} "
                         f"({100 * row['n_clipped'] / n_values:.1f} %) | "
                         + " | ".join(f"{v:.2f}" for v in row["floor_cm"].values()) + " | "
                         + " | ".join(f"{v:.2f}" for v in row["loso_cm"].values()) + " |")
            print(lines[-1], f"({time.time() - t0:.0f} s)", flush=True)
            (out / "eps.json").write_text(json.dumps(rows, indent=2) + "\n")
    print("\n" + "\n".join(lines))


if __name__ == "__main__":
    main()

"""Prediction speed of this checkout against an earlier commit, in one run, as ratios.

Issue 15 asked for the redesigned engine to be as fast as the one before it:
the fused batch path within 5%, the single lift no slower. This script puts the
earlier commit in a temporary git worktree, fits one model there on the
synthetic lifts and saves it (a format both versions read), then times both
versions on that same model file and the same inputs, in separate processes,
alternating old and new for several rounds (the machine is shared and noisy:
drifts hit both alike). Each process warms up first (numba's cache is filled
before timing). Printed: medians per version and the ratio new / old.

    python benchmarks/bench_against_commit.py [--commit e121e46] [--rounds 5]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]

FIT = r"""
import sys, warnings
warnings.simplefilter("ignore")
from motionreg.model import MotionModel
from motionreg.synth import make_box_lifts
ds = make_box_lifts(8, 10, seed=0, progress=False)
m = MotionModel("box-lift-23").fit(ds, progress=False)
m.save(sys.argv[1])
m.inputs_from_dataset(ds).to_csv(sys.argv[2], index=False)
"""

TIME = r"""
import json, sys, time, warnings
import numpy as np, pandas as pd
warnings.simplefilter("ignore")
from motionreg.model import MotionModel
m = MotionModel.load(sys.argv[1])
tab = pd.read_csv(sys.argv[2])
lift = tab.groupby("phase").head(1).reset_index(drop=True)  # one row of each of the 4 phases
big = tab.sample(int(sys.argv[3]), replace=True, random_state=0).reset_index(drop=True)
kw = {"backend": "numba"} if "backend" in MotionModel.predict_positions.__code__.co_varnames \
    else {}
m.predict_positions(lift, n_frames=50, **kw)
out = np.empty((len(big), 50, len(m.body_.markers), 3))
m.predict_positions(big, n_frames=50, out=out, **kw)
def med(fn, n):
    ts = []
    for _ in range(n):
        t0 = time.perf_counter(); fn(); ts.append(time.perf_counter() - t0)
    return float(np.median(ts))
single = med(lambda: m.predict_positions(lift, n_frames=50, **kw), 300)
batch = med(lambda: m.predict_positions(big, n_frames=50, out=out, **kw), 5)
print(json.dumps({"single_ms": single * 1e3, "batch_phases_per_s": len(big) / batch}))
"""


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--commit", default="e121e46", help="the earlier commit (default e121e46)")
    ap.add_argument("--rounds", type=int, default=5)
    ap.add_argument("--batch", type=int, default=20_000, help="phases of the batch")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        old = Path(tmp) / "old"
        subprocess.run(["git", "-C", str(ROOT), "worktree", "add", "-q", "--detach", str(old),
                        args.commit], check=True)
        try:
            env_old = {**os.environ, "PYTHONPATH": str(old / "src")}
            env_new = {**os.environ, "PYTHONPATH": str(ROOT / "src")}
            model, table = Path(tmp) / "model.mrm", Path(tmp) / "inputs.csv"
            print(f"fitting with {args.commit} ...", file=sys.stderr)
            subprocess.run([sys.executable, "-c", FIT, str(model), str(table)], env=env_old,
                           check=True)
            res: dict[str, list[dict[str, float]]] = {"old": [], "new": []}
            for r in range(args.rounds):
                for name, env in (("old", env_old), ("new", env_new)):
                    print(f"round {r + 1}/{args.rounds}: {name}", file=sys.stderr)
                    out = subprocess.run([sys.executable, "-c", TIME, str(model), str(table),
                                          str(args.batch)], env=env, check=True,
                                         capture_output=True, text=True).stdout
                    res[name].append(json.loads(out.strip().splitlines()[-1]))
        finally:
            subprocess.run(["git", "-C", str(ROOT), "worktree", "remove", "--force", str(old)],
                           check=False)
    print(f"same model file, same inputs; medians of {args.rounds} alternating rounds")
    print(f"{'case':38s} {args.commit:>12s} {'this checkout':>14s} {'new / old':>10s}")
    for key, label, better in (("single_ms", "one lift, 4 phases x 50 frames (ms)", "lower"),
                               ("batch_phases_per_s", f"batch of {args.batch:,} phases "
                                "(phases/s)", "higher")):
        o = float(np.median([x[key] for x in res["old"]]))
        n = float(np.median([x[key] for x in res["new"]]))
        print(f"{label:38s} {o:12.4g} {n:14.4g} {n / o:10.3f}  ({better} is better)")


if __name__ == "__main__":
    main()

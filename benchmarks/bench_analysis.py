"""Benchmark of the analysis layer (issue 17, item 6): joint angles and the static
back load of a batch of predicted phases, against the prediction itself.

Fits the box-lift model on a small synthetic set, predicts ``--batch`` phases of 50
frames into a reused array (timed: the prediction), then times on one core (one
thread; the kernels are serial):

- every box-lift-23 angle (16 angles) of every frame, compiled kernel, into a reused
  array;
- the back load (moment, compression, shear) of every frame, body mass per phase;
- both together, in two passes and in one (:func:`motionreg.analysis.batch.analyse_batch`),
  the item's figure (target: at least 100,000 phases/s);
- the numpy reference of each on a 5,000-phase slice, as a ratio.

Medians over ``--repeats`` runs of the CPU time of this process (time.process_time: the
machine is shared, and wall time counts the other agents; compare the ratios).

    python benchmarks/bench_analysis.py [--batch 100000] [--repeats 5]
"""

from __future__ import annotations

import argparse
import logging
import time
import warnings

import numpy as np

from motionreg.analysis.angles import angle_array
from motionreg.analysis.backload import back_load_array
from motionreg.analysis.batch import analyse_batch
from motionreg.errors import OutOfRangeWarning
from motionreg.model import MotionModel
from motionreg.synth import make_box_lifts


def _median(fn, repeats: int) -> float:  # type: ignore[no-untyped-def]
    ts = []
    for _ in range(repeats):
        t0 = time.process_time()
        fn()
        ts.append(time.process_time() - t0)
    return float(np.median(ts))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--batch", type=int, default=100_000)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--subjects", type=int, default=8)
    ap.add_argument("--targets", type=int, default=10)
    args = ap.parse_args()
    logging.disable(logging.WARNING)
    warnings.simplefilter("ignore", OutOfRangeWarning)
    ds = make_box_lifts(n_subjects=args.subjects, n_targets=args.targets, seed=0,
                        progress=False)
    model = MotionModel("box-lift-23").fit(ds, progress=False)
    inputs = model.inputs_from_dataset(ds)
    batch = inputs.sample(args.batch, replace=True, random_state=0).reset_index(drop=True)
    markers = list(model.body_.markers)
    n = len(batch)
    out = np.empty((n, 50, len(markers), 3))
    model.predict_positions(batch.iloc[:1000], n_frames=50)
    model.predict_positions(batch, n_frames=50, out=out)
    t_pred = _median(lambda: model.predict_positions(batch, n_frames=50, out=out),
                     args.repeats)
    names, _ = angle_array(out[:10], markers, backend="numba")  # compile / load cache
    ang_out = np.empty((n, 50, len(names)))
    mass = np.full((n, 1), 75.0)
    if "weight_kg" in batch:
        mass = batch["weight_kg"].to_numpy(dtype=float)[:, None]
    carry = batch["phase"].isin(["to_shelf", "return_with_box"]).to_numpy()
    load = np.where(carry, 10.0, 0.0)[:, None]
    back_load_array(out[:10], markers, body_mass_kg=mass[:10], load_kg=load[:10],
                    backend="numba")
    t_ang = _median(lambda: angle_array(out, markers, backend="numba", out=ang_out),
                    args.repeats)
    bl_out = np.empty((n, 50, 7))
    t_back = _median(lambda: back_load_array(out, markers, body_mass_kg=mass, load_kg=load,
                                             backend="numba", out=bl_out), args.repeats)
    analyse_batch(out[:10], markers, body_mass_kg=mass[:10], load_kg=load[:10],
                  backend="numba")
    t_one = _median(lambda: analyse_batch(out, markers, body_mass_kg=mass, load_kg=load,
                                          backend="numba", out=(ang_out, bl_out)),
                    args.repeats)
    k = min(n, 5000)
    t_ang_np = _median(lambda: angle_array(out[:k], markers, backend="numpy"), 3) * n / k
    t_back_np = _median(lambda: back_load_array(out[:k], markers, body_mass_kg=mass[:k],
                                                load_kg=load[:k], backend="numpy"), 3) * n / k
    both = t_ang + t_back
    rows = [
        ("predict_positions (out=)", t_pred),
        (f"angles, {len(names)} per frame (numba)", t_ang),
        ("back load (numba)", t_back),
        ("angles + back load, two passes", both),
        ("angles + back load, one pass (analyse_batch)", t_one),
        ("angles (numpy reference, scaled)", t_ang_np),
        ("back load (numpy reference, scaled)", t_back_np),
    ]
    print(f"{n} phases x 50 frames, one core; medians of {args.repeats}")
    print(f"{'step':46s} {'seconds':>9s} {'phases/s':>12s} {'x prediction':>13s}")
    for name, t in rows:
        print(f"{name:46s} {t:9.3f} {n / t:12,.0f} {t / t_pred:13.2f}")
    best = min(both, t_one)
    print(f"target: angles + back load >= 100,000 phases/s: "
          f"{'met' if n / best >= 100_000 else 'NOT met'} ({n / best:,.0f})")


if __name__ == "__main__":
    main()

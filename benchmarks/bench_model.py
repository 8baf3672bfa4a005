"""Benchmark of MotionModel on the synthetic box lifts (issue 6).

Prints one table: fit on the default synthetic set (20 subjects x 30
targets x 4 phases); a single prediction of all four phases of a lift (50
frames each); a batch of 100,000 phases. Medians over repeated runs; the
targets are shown beside each figure as ratios (this machine is shared and
noisy, so compare ratios rather than absolute times).

    python benchmarks/bench_model.py [--subjects 20] [--targets 30] [--batch 100000]
"""

from __future__ import annotations

import argparse
import logging
import os
import time
import warnings

import numpy as np

from motionreg.errors import OutOfRangeWarning
from motionreg.model import MotionModel
from motionreg.synth import PHASES, make_box_lifts


def _times(fn, repeats: int) -> list[float]:  # type: ignore[no-untyped-def]
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return times


def _median_time(fn, repeats: int) -> float:  # type: ignore[no-untyped-def]
    return float(np.median(_times(fn, repeats)))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--subjects", type=int, default=20)
    ap.add_argument("--targets", type=int, default=30)
    ap.add_argument("--batch", type=int, default=100_000)
    ap.add_argument("--fit-repeats", type=int, default=3)
    args = ap.parse_args()
    logging.disable(logging.WARNING)
    warnings.simplefilter("ignore", OutOfRangeWarning)

    ds = make_box_lifts(n_subjects=args.subjects, n_targets=args.targets, seed=0, progress=False)
    fit_s = _median_time(lambda: MotionModel("box-lift-23").fit(ds, progress=False),
                         args.fit_repeats)
    model = MotionModel("box-lift-23").fit(ds, progress=False)
    inputs = model.inputs_from_dataset(ds)
    first = inputs.groupby("target").filter(lambda g: set(g["phase"]) == set(PHASES))
    four = first[first["subject"] == first["subject"].iloc[0]]
    four = four[four["target"] == four["target"].iloc[0]].drop_duplicates("phase")
    four = four.set_index("phase").loc[list(PHASES)].reset_index()
    model.predict_positions(four, n_frames=50)  # warm up (compilation, caches)
    single_times = _times(lambda: model.predict_positions(four, n_frames=50), 200)
    single, single_min = float(np.median(single_times)), float(np.min(single_times))
    batch = inputs.sample(args.batch, replace=True, random_state=0).reset_index(drop=True)
    model.predict_positions(batch.iloc[:1000], n_frames=50)
    batch_s = _median_time(lambda: model.predict_positions(batch, n_frames=50), 3)
    rate = args.batch / batch_s
    cores = os.cpu_count() or 1
    par_s = _median_time(lambda: model.predict_positions(batch, n_frames=50, n_jobs=-1), 3)
    par_rate = args.batch / par_s

    rows = [
        ("fit, default synthetic set", f"{len(ds)} motions", f"{fit_s:.2f} s", "< 10 s",
         f"{fit_s / 10:.2f}x target"),
        ("predict one lift, 4 phases x 50 frames", "", f"{single * 1e3:.3f} ms", "< 1 ms",
         f"{single / 1e-3:.2f}x target"),
        (f"predict batch of {args.batch:,} phases", "50 frames each", f"{rate:,.0f} phases/s",
         ">= 50,000 /s", f"{50_000 / rate:.2f}x target"),
        (f"  the same batch, n_jobs=-1 ({cores} threads)", "50 frames each",
         f"{par_rate:,.0f} phases/s", "(not a target)", f"{par_rate / rate:.2f}x one core"),
    ]
    w = [max(len(r[i]) for r in rows) for i in range(5)]
    head = ("case", "size", "median", "target", "time / target")
    w = [max(wi, len(h)) for wi, h in zip(w, head, strict=True)]
    print(" | ".join(h.ljust(wi) for h, wi in zip(head, w, strict=True)))
    print("-|-".join("-" * wi for wi in w))
    for r in rows:
        print(" | ".join(c.ljust(wi) for c, wi in zip(r, w, strict=True)))
    print(f"\n(one core; paper: 10 ms for all four phases in C on an 850 MHz Pentium III; "
          f"fit median of {args.fit_repeats}, single median of 200 (fastest "
          f"{single_min * 1e3:.3f} ms: the machine's noise shows as the gap), batch median "
          "of 3)")


if __name__ == "__main__":
    main()

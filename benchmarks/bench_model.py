"""Benchmark of MotionModel on the synthetic box lifts (issue 6).

Prints one table: fit on the default synthetic set (20 subjects x 30
targets x 4 phases); a single prediction of all four phases of a lift (50
frames each); a batch of 100,000 phases, into a new output array each time
and into a reused one (``out=``); the batch on all cores. Then the same
smaller batch by each prediction path in one run, as ratios: the fused row
kernel (the default), the chunked path (curves in numpy from coefficients
supplied through the ``coefficients=`` interface, one compiled decode program
per chunk) and the step-by-step numpy reference. Medians over
repeated runs; the targets are shown beside each figure as ratios (this
machine is shared and noisy, so compare ratios rather than absolute times).

The first full-size batch of a process is timed apart ("cold"): it includes
numba's compilation check and, on this virtual machine, the host's first
touch of 2.8 GB of output memory, which alone can cost 4 to 90 us a row.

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
from motionreg.model.local import group_coefficients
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
    ap.add_argument("--repeats", type=int, default=5, help="batch repeats (median)")
    ap.add_argument("--compare", type=int, default=5000,
                    help="phases for the comparison of prediction paths")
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
    model.predict_positions(four, n_frames=50, backend="numba")  # warm up (compilation, caches)
    single_times = _times(lambda: model.predict_positions(four, n_frames=50, backend="numba"), 200)
    single, single_min = float(np.median(single_times)), float(np.min(single_times))
    batch = inputs.sample(args.batch, replace=True, random_state=0).reset_index(drop=True)
    model.predict_positions(batch.iloc[:1000], n_frames=50, backend="numba")
    t0 = time.perf_counter()
    out = model.predict_positions(batch, n_frames=50, backend="numba")[0]
    cold_s = time.perf_counter() - t0
    shape = out.shape

    def fresh() -> None:
        model.predict_positions(batch, n_frames=50, backend="numba")

    def reuse() -> None:
        model.predict_positions(batch, n_frames=50, out=out, backend="numba")

    def threads() -> None:
        model.predict_positions(batch, n_frames=50, n_jobs=-1, out=out, backend="numba")

    def alloc_fill() -> None:  # the memory floor of a fresh output, without any model
        a = np.empty(shape)
        a.fill(0.0)

    # interleaved rounds, so that the machine's drifts hit every case alike
    cases = {"fresh": fresh, "reuse": reuse, "threads": threads, "alloc": alloc_fill}
    times: dict[str, list[float]] = {k: [] for k in cases}
    for _ in range(args.repeats):
        for k, fn in cases.items():
            times[k] += _times(fn, 1)
    batch_s, reuse_s, par_s, alloc_s = (float(np.median(times[k])) for k in cases)
    rate, reuse_rate, par_rate = args.batch / batch_s, args.batch / reuse_s, args.batch / par_s
    cores = os.cpu_count() or 1
    # the prediction paths on one smaller batch, in the same run
    small = batch.iloc[:args.compare]
    paths = {}

    def regression(group, inputs):  # type: ignore[no-untyped-def]
        # the fitted regression's own coefficients, through the CoefficientSource interface
        x = model.submodels_[group][0].reg.design_.transform_rows(inputs)
        return group_coefficients(model.submodels_[group], None, x, inputs, None, 0.0)

    for name, kw in (("fused row kernel (default)", {"backend": "numba"}),
                     ("chunked: numpy curves + decode_rows",
                      {"backend": "numba", "coefficients": regression}),
                     ("step path, numpy decoders", {"backend": "numpy"})):
        model.predict_positions(small.iloc[:200], n_frames=50, **kw)
        paths[name] = _median_time(lambda kw=kw: model.predict_positions(small, n_frames=50,
                                                                         **kw), args.repeats)

    rows = [
        ("fit, default synthetic set", f"{len(ds)} motions", f"{fit_s:.2f} s", "< 10 s",
         f"{fit_s / 10:.2f}x target"),
        ("predict one lift, 4 phases x 50 frames", "", f"{single * 1e3:.3f} ms", "< 1 ms",
         f"{single / 1e-3:.2f}x target"),
        (f"predict batch of {args.batch:,} phases", "50 frames each", f"{rate:,.0f} phases/s",
         ">= 50,000 /s", f"{50_000 / rate:.2f}x target"),
        ("  (no model: np.empty + fill of the output)", f"{out.nbytes / 1e9:.2f} GB",
         f"{args.batch / alloc_s:,.0f} phases/s", "(memory floor)",
         f"{alloc_s / batch_s:.2f} of the batch time"),
        ("  the same, into a reused out= array", "50 frames each",
         f"{reuse_rate:,.0f} phases/s", ">= 50,000 /s", f"{50_000 / reuse_rate:.2f}x target"),
        (f"  the same, out=, n_jobs=-1 ({cores} threads)", "50 frames each",
         f"{par_rate:,.0f} phases/s", "(not a target)",
         f"{par_rate / reuse_rate:.2f}x one core"),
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
          f"{single_min * 1e3:.3f} ms: the machine's noise shows as the gap), batch medians "
          f"of {args.repeats} interleaved rounds after a cold first batch of "
          f"{args.batch / cold_s:,.0f} phases/s)")
    print(f"\nprediction paths on the same {len(small):,} phases (one core, median of "
          f"{args.repeats}):")
    base = paths["fused row kernel (default)"]
    for name, sec in paths.items():
        print(f"  {name:38s} {len(small) / sec:>9,.0f} phases/s   {sec / base:6.2f}x the time "
              "of the fused kernel")


if __name__ == "__main__":
    main()

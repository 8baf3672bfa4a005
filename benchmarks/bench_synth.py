"""Time the default synthetic box-lift set (20 x 30 x 4 = 2400 motions).

Usage: python benchmarks/bench_synth.py [--repeats 3]

Prints the median generation time over the repeats, the save and load times
of the dataset folder (CSV motions), and the between-trial variability floor
(median over motions of the time-averaged distance of the right grip and
C7/T1 from their subject x target mean path, from a 3-repeat set).
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from pathlib import Path
from typing import cast

import numpy as np

from motionreg import load_dataset, save_dataset
from motionreg.motion import MotionDataset
from motionreg.synth import make_box_lifts


def _resample(p: np.ndarray, n: int = 21) -> np.ndarray:
    t0 = np.linspace(0, 1, len(p))
    t = np.linspace(0, 1, n)
    return np.column_stack([np.interp(t, t0, p[:, k]) for k in range(3)])


def variability(ds: MotionDataset, marker: str) -> float:
    tab = ds.trials
    errs = []
    for _, g in tab.groupby(["subject", "target", "phase"]):
        paths = np.array([_resample(ds[int(i)][marker]) for i in g.index])
        mean = np.nanmean(paths, axis=0)
        errs.extend(np.nanmean(np.linalg.norm(paths - mean, axis=2), axis=1))
    return float(np.median(errs))


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args()
    times, cpu = [], []
    ds: MotionDataset | None = None
    for _ in range(args.repeats):
        t, c = time.perf_counter(), time.process_time()
        ds = cast(MotionDataset, make_box_lifts(progress=False))
        times.append(time.perf_counter() - t)
        cpu.append(time.process_time() - c)
    if ds is None:
        raise SystemExit("--repeats must be at least 1")
    print(f"generate 20x30x4 = {len(ds)} motions: median {statistics.median(times):.2f} s "
          f"(runs {', '.join(f'{x:.2f}' for x in times)}; CPU median "
          f"{statistics.median(cpu):.2f} s)")
    with tempfile.TemporaryDirectory() as tmp:
        t = time.perf_counter()
        save_dataset(ds, Path(tmp) / "lifts", progress=False)
        t_save = time.perf_counter() - t
        t = time.perf_counter()
        back = load_dataset(Path(tmp) / "lifts", progress=False)
        t_load = time.perf_counter() - t
    same = all(a.allclose(b, atol=1e-9) for a, b in zip(ds, back, strict=True))
    print(f"save {t_save:.2f} s, load {t_load:.2f} s, loaded equals written: {same}")
    obs, truth = cast(tuple[MotionDataset, MotionDataset],
                      make_box_lifts(20, 30, 3, seed=0, progress=False, return_truth=True))
    for name, d in (("truth", truth), ("observed", obs)):
        print(f"between-repeat floor ({name}, 3 repeats): RGRIP "
              f"{100 * variability(d, 'RGRIP'):.1f} cm, C7T1 {100 * variability(d, 'C7T1'):.1f} cm")


if __name__ == "__main__":
    main()

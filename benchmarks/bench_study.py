"""Benchmark of design studies at scale (issue 18, item 3).

Fits the box-lift model on a small synthetic set and saves it, then runs one study spec
(population percentiles x shelves x box masses x the 4 phases, 50 frames, mean motions)
in the same run:

1. the compiled batch path alone: ``predict_positions`` of one partition (fused kernel);
2. **in-process**: the study's partitions run serially in this process (predict,
   summaries, Parquet), ``--phases-rate`` phases;
3. **Dask, 1 worker** and **2 workers** (a ``LocalCluster`` of worker processes, one
   thread each; warmed up on a small study first), the same phases;
4. optionally (``--big N``), a study of N phases on 2 workers with the peak memory of
   this process and all its children (resident set, sampled every 0.2 s from /proc).

Rates are phases per second of wall time and of the partitions' own CPU time (thread
time in the worker): the machine is shared, so the ratio "Dask rate per core / in-process
rate" is the figure (target >= 0.8). The load average is printed with the figures.

    nice python benchmarks/bench_study.py [--phases-rate 200000] [--big 10000000]
        [--partition 5000] [--out build/bench_study]
"""

from __future__ import annotations

import argparse
import os
import shutil
import threading
import time
import warnings
from pathlib import Path
from typing import Any

import numpy as np

from motionreg.model import MotionModel
from motionreg.studies import parse_spec, run_study
from motionreg.studies.engine import grid_table, plan_study
from motionreg.synth import make_box_lifts


def _rss_tree(root: int) -> int:
    """Resident bytes of ``root`` and all its descendants (from /proc)."""
    kids: dict[int, list[int]] = {}
    for d in os.listdir("/proc"):
        if d.isdigit():
            try:
                with open(f"/proc/{d}/stat") as f:
                    ppid = int(f.read().rsplit(")", 1)[1].split()[1])
                kids.setdefault(ppid, []).append(int(d))
            except (OSError, ValueError, IndexError):
                pass
    total, todo = 0, [root]
    while todo:
        p = todo.pop()
        try:
            with open(f"/proc/{p}/status") as f:
                for line in f:
                    if line.startswith("VmRSS:"):
                        total += int(line.split()[1]) * 1024
        except OSError:
            pass
        todo.extend(kids.get(p, []))
    return total


class PeakMemory:
    def __init__(self) -> None:
        self.peak = 0
        self._stop = threading.Event()
        self._t = threading.Thread(target=self._run, daemon=True)

    def _run(self) -> None:
        while not self._stop.is_set():
            self.peak = max(self.peak, _rss_tree(os.getpid()))
            time.sleep(0.2)

    def __enter__(self) -> PeakMemory:
        self._t.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        self._t.join()


def _load() -> str:
    return "load average " + " ".join(f"{x:.2f}" for x in os.getloadavg())


def _spec(model: Path, out: Path | None, n_target: int, part: int) -> Any:
    # 2 sexes x 3 age groups x P percentiles x Z shelf heights x 2 masses x 4 phases
    z = 20
    p = max(1, round(n_target / (6 * z * 2 * 4)))
    pct = list(np.linspace(1, 99, p).round(6))
    if len(set(pct)) != len(pct):
        raise SystemExit("too many phases for distinct percentiles")
    raw = {"model": str(model), "n_frames": 50, "partition_rows": part,
           "population": {"percentiles": pct},
           "task": {"shelf_x": [0.3], "shelf_y": [0.45],
                    "shelf_z": list(np.linspace(0.5, 1.6, z).round(4)),
                    "box_mass_kg": [5.0, 15.0]}}
    if out is not None:
        raw["output"] = str(out)
    return parse_spec(raw)


def _rates(res: Any, cpu: float) -> tuple[float, float]:
    n = res.n_rows * res.n_written / res.n_partitions
    return n / res.seconds, n / cpu


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--phases-rate", type=int, default=200_000)
    ap.add_argument("--big", type=int, default=0)
    ap.add_argument("--partition", type=int, default=5000)
    ap.add_argument("--out", default="build/bench_study")
    ap.add_argument("--skip-rates", action="store_true")
    ap.add_argument("--repeats", type=int, default=2, help="interleaved repeats (default 2)")
    args = ap.parse_args()
    warnings.simplefilter("ignore")
    out = Path(args.out)
    shutil.rmtree(out, ignore_errors=True)
    out.mkdir(parents=True)
    data = make_box_lifts(8, 8, seed=0, progress=False)
    model = MotionModel("box-lift-23", shrinkage=0.0, hand_curves="polar").fit(data,
                                                                               progress=False)
    mpath = model.save(out / "lifts.model")
    print(f"model fitted on {len(data)} motions; {_load()}", flush=True)
    from dask.distributed import Client, LocalCluster

    if not args.skip_rates:
        spec = _spec(mpath, None, args.phases_rate, args.partition)
        plan = plan_study(spec)
        print(f"rate study: {plan.n_rows} phases, {plan.n_partitions} partitions of "
              f"{plan.partition_rows}", flush=True)
        table = grid_table(plan, plan.rows(0))
        table["phase"] = table["phase"].astype(str)
        inp = table
        loaded = MotionModel.load(mpath)
        loaded.predict_positions(inp.iloc[:64], n_frames=50, backend="numba")
        ts = []
        for _ in range(5):
            t0 = time.perf_counter()
            loaded.predict_positions(inp, n_frames=50, backend="numba")
            ts.append(time.perf_counter() - t0)
        print(f"compiled batch path alone (predict_positions of one partition, fused): "
              f"{len(inp) / np.median(ts):,.0f} phases/s (median of 5); {_load()}", flush=True)
        figures: dict[str, tuple[float, float]] = {}
        for rep in range(args.repeats):  # interleaved: in-process, 1 worker, 2 workers
            recs: list[dict[str, Any]] = []
            sp = _spec(mpath, out / f"inproc{rep}", args.phases_rate, args.partition)
            res = run_study(sp, progress=False, on_partition=recs.append)
            r = _rates(res, sum(x["cpu_seconds"] for x in recs))
            print(f"[{rep}] in-process: {r[0]:,.0f} phases/s wall, {r[1]:,.0f} per CPU s; "
                  f"{_load()}", flush=True)
            figures[f"in-process {rep}"] = r
            for n_w in (1, 2):
                with LocalCluster(n_workers=n_w, threads_per_worker=1, processes=True,
                                  dashboard_address=None) as cl, Client(cl) as client:
                    warm = _spec(mpath, out / f"warm{rep}{n_w}", 2 * n_w * 480, 480)
                    run_study(warm, client=client, progress=False)
                    recs = []
                    sp = _spec(mpath, out / f"dask{rep}{n_w}", args.phases_rate, args.partition)
                    res = run_study(sp, client=client, progress=False, on_partition=recs.append)
                r = _rates(res, sum(x["cpu_seconds"] for x in recs))
                base = figures[f"in-process {rep}"]
                print(f"[{rep}] Dask, {n_w} worker(s): {r[0]:,.0f} phases/s wall "
                      f"({r[0] / n_w / base[0]:.2f} of in-process per worker), "
                      f"{r[1]:,.0f} per CPU s ({r[1] / base[1]:.2f}); {_load()}", flush=True)
                figures[f"dask {n_w} {rep}"] = r
    if args.big:
        sp = _spec(mpath, out / "big", args.big, args.partition)
        plan = plan_study(sp)
        print(f"big study: {plan.n_rows:,} phases, {plan.n_partitions} partitions of "
              f"{plan.partition_rows}, 2 workers; {_load()}", flush=True)
        t0 = time.perf_counter()
        with PeakMemory() as mem, LocalCluster(n_workers=2, threads_per_worker=1,
                                               processes=True, dashboard_address=None) as cl, \
                Client(cl) as client:
            res = run_study(sp, client=client, progress=True)
        size = sum(f.stat().st_size for f in (out / "big" / "summary").iterdir())
        print(f"big study: {res.n_rows:,} phases in {time.perf_counter() - t0:.0f} s "
              f"({res.rate:,.0f} phases/s), peak resident memory of this process and its "
              f"workers {mem.peak / 2**30:.2f} GiB, Parquet {size / 2**20:.0f} MiB; {_load()}",
              flush=True)


if __name__ == "__main__":
    main()

"""Benchmark: load every UE-ADL reach into a MotionDataset.

Competitors, in the same run, each the median of ``--repeat`` runs:

- ``load_ue_adl``: the whole loader (read, joint centres through the rigid
  clusters, onset/offset cut, gap filling, tables);
- ``vicon.read`` loop: motionreg's reader alone over the same files;
- ``pandas.read_csv`` loop: a plain parse of the numeric block of the same
  files (C engine, float64, no header handling), the best fair chance for a
  raw parse.

Usage::

    python benchmarks/bench_load_ue_adl.py [UE_ADL_DIR] [--repeat 3] [--links]

``--links`` also prints how much each link length varies within motions and
within subjects (median over subjects, mm).
"""

from __future__ import annotations

import argparse
import re
import statistics
import sys
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pandas as pd

from motionreg import MotionDataset
from motionreg.datasets import load_ue_adl
from motionreg.io import vicon

ROOT = Path(__file__).resolve().parents[1]
DEFAULT = ROOT.parent / "shared" / "data" / "ue_adl"
TARGET_S = 10.0


def _files(root: Path) -> list[Path]:
    pattern = re.compile(r"^(.+)(_static|[FA][LR][1-9][0-9]*)\.csv$")
    return sorted(
        f for d in root.iterdir() if d.is_dir() for f in d.iterdir()
        if (m := pattern.match(f.name)) and m[1] == d.name
    )


def _time(fn: Callable[[], object], repeat: int) -> list[float]:
    out = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        out.append(time.perf_counter() - t0)
    return out


def _ptp(x: pd.Series) -> float:
    return float(np.ptp(x.to_numpy()))


def link_table(ds: MotionDataset) -> pd.DataFrame:
    """Within-motion and within-subject variation of link lengths, mm, median over subjects."""
    links = [("STRN", "SJC"), ("SJC", "EJC"), ("EJC", "WJC"), ("WJC", "FTP")]
    subjects = ds.trials["subject"].to_numpy()
    rows = {}
    for side in "RL":
        for a, b in links:
            na = a if a == "STRN" else side + a
            nb = side + b
            lengths = [np.linalg.norm(m[na] - m[nb], axis=1) * 1000.0 for m in ds]
            per = pd.DataFrame({
                "subject": subjects,
                "mean": [x.mean() for x in lengths],
                "sd": [x.std() for x in lengths],
                "range": [np.ptp(x) for x in lengths],
            })
            g = per.groupby("subject")
            within_motion = g[["sd", "range"]].median()
            across = g["mean"].agg(["std", _ptp])
            rows[f"{na}-{nb}"] = {
                "length": g["mean"].mean().median(),
                "motion_sd": within_motion["sd"].median(),
                "motion_range": within_motion["range"].median(),
                "subject_sd": across["std"].median(),
                "subject_range": across.iloc[:, 1].median(),
            }
    return pd.DataFrame(rows).T.round(1)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("path", nargs="?", type=Path, default=DEFAULT)
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--links", action="store_true")
    args = parser.parse_args(argv)
    root: Path = args.path
    if not (root / "participants.csv").exists():
        print(f"UE-ADL data not found at {root}", file=sys.stderr)
        return 2
    files = _files(root)
    n_reach = sum(1 for f in files if not f.stem.endswith("_static"))

    def loader() -> MotionDataset:
        return load_ue_adl(root, progress=False)

    def reader() -> None:
        for f in files:
            vicon.read(f)

    def raw_pandas() -> None:
        for f in files:
            pd.read_csv(f, skiprows=5, header=None, dtype=np.float64, engine="c",
                        encoding="utf-8-sig").to_numpy()

    loader()  # warm the imports and the file cache once for all competitors
    results = {
        "load_ue_adl (full)": _time(loader, args.repeat),
        "vicon.read loop": _time(reader, args.repeat),
        "pandas.read_csv loop": _time(raw_pandas, args.repeat),
    }
    base = statistics.median(results["pandas.read_csv loop"])
    print(f"{len(files)} files ({n_reach} reaches + statics), median of {args.repeat} runs")
    print(f"{'competitor':<24}{'median s':>10}{'min s':>10}{'ms/file':>10}{'x pandas':>10}")
    for name, times in results.items():
        med = statistics.median(times)
        print(f"{name:<24}{med:>10.3f}{min(times):>10.3f}{1000 * med / len(files):>10.2f}"
              f"{med / base:>10.2f}")
    full = statistics.median(results["load_ue_adl (full)"])
    print(f"target: full load under {TARGET_S:g} s -> {'met' if full < TARGET_S else 'MISSED'}"
          f" ({full:.2f} s)")
    if args.links:
        ds = loader()
        print(f"\nlink lengths (mm; {len(ds)} motions, {len(ds.subjects)} subjects; "
              "median over subjects):")
        print(link_table(ds).to_string())
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

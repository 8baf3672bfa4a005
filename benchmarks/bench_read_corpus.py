"""Benchmark: read every file of ../shared/data/io_corpus as its manifest says.

Each file is read with the ``read_options`` of its MANIFEST.tsv row, in one
process; the figure is the median of ``--repeat`` passes over the whole
corpus, with the counts of files read and refused per format and the peak
resident memory. (The corpus test, tests/io/test_corpus.py, also checks the
values against ezc3d, the ``c3d`` package, OpenSim and the ``bvh`` package; it
takes longer because it reads each file in a child process with limits and
runs the reference readers too.)

Usage::

    python benchmarks/bench_read_corpus.py [CORPUS_DIR] [--repeat 3]
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import resource
import statistics
import time
import warnings
from pathlib import Path

from motionreg.errors import MotionRegError
from motionreg.io import read_motion

ROOT = Path(__file__).resolve().parents[1]
DEFAULT = Path(os.environ.get("MOTIONREG_SHARED_DATA", ROOT.parent / "shared" / "data"))


def read_all(corpus: Path, rows: list[dict[str, str]]) -> dict[str, dict[str, int]]:
    """Read every manifest row once; counts of read and refused files per format."""
    counts: dict[str, dict[str, int]] = {}
    for r in rows:
        opts = json.loads(r["read_options"]) if r["read_options"] else {}
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            try:
                read_motion(corpus / r["file"], **opts)
                kind = "read"
            except MotionRegError:
                kind = "refused"
        per = counts.setdefault(r["format"], {})
        per[kind] = per.get(kind, 0) + 1
    return counts


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("corpus", nargs="?", default=str(DEFAULT / "io_corpus"))
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    corpus = Path(args.corpus)
    with open(corpus / "MANIFEST.tsv", newline="", encoding="utf-8") as fh:
        rows = list(csv.DictReader(fh, delimiter="\t"))
    times = []
    counts: dict[str, dict[str, int]] = {}
    for _ in range(args.repeat):
        t = time.perf_counter()
        counts = read_all(corpus, rows)
        times.append(time.perf_counter() - t)
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    print(f"{len(rows)} files: median {statistics.median(times):.2f} s over {args.repeat} "
          f"passes (min {min(times):.2f}, max {max(times):.2f}); peak RSS {peak:.0f} MB")
    for fmt, per in sorted(counts.items()):
        print(f"  {fmt:6s} read {per.get('read', 0):3d}  refused {per.get('refused', 0):3d}")


if __name__ == "__main__":
    main()

"""Every file of ../shared/data/io_corpus read as its MANIFEST.tsv says.

Each file is read in its own forked process under a memory limit (1 GB of
address space beyond the worker's) and a time limit (20 s), so that a
reader crash, hang or runaway allocation fails one file, not the run. For
a ``read`` file the reading must agree with every reference named in its
``refs`` column (see corpus_refs.py: ezc3d, the pure-Python ``c3d``
package, OpenSim's TRC reader, the ``bvh`` package with our own forward
kinematics, a csv-module Vicon parse) and disagree with a reference marked
``!`` (known to misread the file). ``reject`` files must raise a
MotionRegError naming the file; ``either`` files may do either, but a
reading must agree with the references that can read them.

Marked ``corpus``: ``-m "not corpus"`` leaves it out. It takes about 20 s
(the references included); motionreg's own reading of the 142 files is
timed separately and must stay under 60 s.
"""

from __future__ import annotations

import collections
import csv
import hashlib
import json
import os
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import pytest

from conftest import shared_path

pytestmark = pytest.mark.corpus

WORKER = Path(__file__).with_name("corpus_refs.py")
MEMORY_MB = 1024
SECONDS = 20


def _manifest(root: Path) -> list[dict[str, str]]:
    with open(root / "MANIFEST.tsv", newline="", encoding="utf-8") as fh:
        return list(csv.DictReader(fh, delimiter="\t"))


@pytest.fixture(scope="module")
def corpus() -> Path:
    return shared_path("io_corpus")


@pytest.fixture(scope="module")
def results(corpus: Path) -> dict[str, dict[str, Any]]:
    rows = _manifest(corpus)
    for name in ("ezc3d", "c3d", "bvh"):
        pytest.importorskip(name)
    env = {**os.environ, "PYTHONWARNINGS": "ignore"}
    t0 = time.perf_counter()
    proc = subprocess.run(
        [sys.executable, str(WORKER), str(corpus), str(MEMORY_MB), str(SECONDS)],
        input="".join(json.dumps(r) + "\n" for r in rows), capture_output=True, text=True,
        timeout=900, env=env,
    )
    wall = time.perf_counter() - t0
    assert proc.returncode == 0, proc.stderr[-2000:]
    out = {}
    for line in proc.stdout.splitlines():
        if line.startswith("{"):
            r = json.loads(line)
            out[r["file"]] = r
    out["__wall__"] = {"seconds": wall}
    return out


def test_manifest_matches_the_files(corpus: Path) -> None:
    rows = _manifest(corpus)
    assert len(rows) == 142
    for r in rows:
        data = (corpus / r["file"]).read_bytes()
        assert len(data) == int(r["bytes"]), r["file"]
        assert hashlib.sha256(data).hexdigest() == r["sha256"], r["file"]


def test_every_file_as_the_manifest_says(corpus: Path,
                                         results: dict[str, dict[str, Any]]) -> None:
    rows = _manifest(corpus)
    problems = []
    counts: dict[str, collections.Counter[str]] = collections.defaultdict(collections.Counter)
    for r in rows:
        res = results.get(r["file"])
        if res is None:
            problems.append(f"{r['file']}: no result from the worker")
            continue
        counts[r["format"]][res["outcome"]] += 1
        problems += [f"{r['file']} ({r['expect']}): {p}" for p in res["problems"]]
    summary = {f: dict(c) for f, c in sorted(counts.items())}
    print(f"\nio_corpus outcomes per format: {summary}")
    agree: dict[str, collections.Counter[str]] = collections.defaultdict(collections.Counter)
    for r in rows:
        res = results.get(r["file"], {})
        for ref, verdict in res.get("refs", {}).items():
            kind = ("agrees" if verdict == "agrees" else "failed to read"
                    if isinstance(verdict, str) else "differs")
            agree[f"{r['format']}:{ref}"][kind] += 1
        if res.get("outcome") == "read" and not res.get("agreed"):
            agree[f"{r['format']}:unconfirmed"][res.get("plausibility", "?")] += 1
    print(f"reference verdicts on the files read: "
          f"{ {k: dict(v) for k, v in sorted(agree.items())} }")
    assert not problems, "\n".join(problems)


def test_memory_and_time_limits_hold(results: dict[str, dict[str, Any]]) -> None:
    rows = {k: v for k, v in results.items() if not k.startswith("__")}
    worst = max(rows.values(), key=lambda r: r.get("maxrss_mb", 0))
    least = min(r.get("maxrss_mb", 0) for r in rows.values())
    killed = [k for k, r in rows.items() if r["outcome"] in ("killed", "crashed")]
    assert not killed, killed
    print(f"\nlargest resident set of a reading process: {worst['maxrss_mb']:.0f} MB "
          f"({worst['file']}; the smallest, about the worker's own imports: {least:.0f} MB)")
    assert worst["maxrss_mb"] < MEMORY_MB, worst


def test_the_whole_corpus_reads_in_under_60_s(results: dict[str, dict[str, Any]]) -> None:
    rows = [r for k, r in results.items() if not k.startswith("__")]
    total = sum(r.get("read_s", 0.0) for r in rows)
    slowest = max(rows, key=lambda r: r.get("read_s", 0.0))
    print(f"\nmotionreg read the {len(rows)} files in {total:.2f} s (slowest "
          f"{slowest['file']}: {slowest.get('read_s', 0):.2f} s); with the references "
          f"and a process per file: {results['__wall__']['seconds']:.1f} s")
    assert total < 60.0


def test_crosscheck_c3d_against_opensim_exports(corpus: Path) -> None:
    """walking2/5.c3d against OpenSim's TRC exports of every 10th frame (CROSSCHECK.tsv)."""
    import numpy as np

    from motionreg.io import read_motion

    with open(corpus / "CROSSCHECK.tsv", newline="", encoding="utf-8") as fh:
        checks = list(csv.DictReader(fh, delimiter="\t"))
    assert checks
    for c in checks:
        c3d = read_motion(corpus / c["c3d"])
        with pytest.warns(UserWarning, match="Time column"):
            trc = read_motion(corpus / c["trc"])
        tol = float(c["tolerance_m"])
        assert trc.markers == c3d.markers
        # the export holds frames 0, 10, 20, ... and the last of the C3D, at their times
        idx = np.rint((trc.times - c3d.times[0]) * c3d.rate).astype(int)
        assert np.all(idx[:-1] % 10 == 0) and idx[-1] == c3d.n_frames - 1
        a, b = trc.positions, c3d.positions[idx]
        assert np.array_equal(np.isnan(a).any(axis=2), np.isnan(b).any(axis=2))
        ok = ~np.isnan(a)
        assert np.max(np.abs(a[ok] - b[ok])) <= tol

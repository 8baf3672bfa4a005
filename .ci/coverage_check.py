"""Print the coverage of each module of the last test run and check the floor.

Reads the ``.coverage`` data that ``python -m pytest`` wrote (pytest-cov, the CLI
subprocesses combined). Every module of motionreg must reach FLOOR percent of its
lines; the compiled kernel modules (``kernels/chain.py``, ``path.py``,
``program.py``, ``scalar.py``, ``analysis.py``) are omitted by the configuration (numba-compiled,
invisible to coverage; their tests compare them with the numpy reference). Without the real data of
../shared/data the tests that read it skip, so the floor is only reported there.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

import coverage

FLOOR = 85.0
ROOT = Path(__file__).resolve().parents[1]


def main() -> int:
    cov = coverage.Coverage(config_file=str(ROOT / "pyproject.toml"),
                            data_file=str(ROOT / ".coverage"))
    cov.load()
    data = cov.get_data()
    rows = []
    for f in sorted(data.measured_files()):
        if "motionreg" not in f or any(f.endswith(f"kernels/{m}.py")
                                       for m in ("chain", "path", "program", "scalar", "analysis")):
            continue
        _, statements, _, missing, _ = cov.analysis2(f)
        if not statements:
            continue
        name = f[f.rindex("motionreg"):]
        pct = 100.0 * (len(statements) - len(missing)) / len(statements)
        rows.append((name, len(statements), len(missing), pct))
    total_s = sum(r[1] for r in rows)
    total_m = sum(r[2] for r in rows)
    print(f"\ncoverage by module (lines; CLI subprocesses included; floor {FLOOR:g}%)")
    for name, n, miss, pct in rows:
        flag = "  <-- below the floor" if pct < FLOOR else ""
        print(f"  {name:38s} {n:6d} {miss:6d} {pct:6.1f}%{flag}")
    print(f"  {'TOTAL':38s} {total_s:6d} {total_m:6d} {100 * (total_s - total_m) / total_s:6.1f}%")
    low = [r[0] for r in rows if r[3] < FLOOR]
    shared = Path(os.environ.get("MOTIONREG_SHARED_DATA", ROOT.parent / "shared" / "data"))
    if low and not shared.exists():
        print(f"note: {shared} is absent (real-data tests skipped); floor not enforced")
        return 0
    if low:
        print(f"error: {len(low)} module(s) below {FLOOR:g}%: {', '.join(low)}")
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())

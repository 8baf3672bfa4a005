"""Where the time of one predicted row goes in the fused row kernel (issue 6).

Runs :func:`motionreg.kernels.program.predict_rows` on the same 64 rows of a
box-lift model (50 frames, in cache) with parts switched off: the decode
steps (cumulatively, one operation at a time), the logistic of the stretch
curves and the curves themselves. Differences of the best of many rounds are
the parts' costs; rounds are interleaved so that the machine's drifts hit
every variant alike.

    python benchmarks/bench_predict_parts.py [--frames 50] [--rounds 150]
"""

from __future__ import annotations

import argparse
import logging
import time
import warnings
from typing import Any

import numpy as np

from motionreg import codes, kernels
from motionreg.errors import OutOfRangeWarning
from motionreg.model import MotionModel
from motionreg.synth import make_box_lifts

_NAMES = {v: k for k, v in codes.OP_CODES.items()}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=50)
    ap.add_argument("--rounds", type=int, default=150)
    args = ap.parse_args()
    logging.disable(logging.WARNING)
    warnings.simplefilter("ignore", OutOfRangeWarning)
    ds = make_box_lifts(n_subjects=8, n_targets=10, seed=0, progress=False)
    model = MotionModel("box-lift-23").fit(ds, progress=False)
    rows = model.inputs_from_dataset(ds).sample(64, replace=True, random_state=0)
    captured: dict[str, list[Any]] = {}
    k = kernels.load()
    assert k is not None, "numba is needed"
    real = k.program.predict_rows

    def spy(*a: Any) -> Any:
        captured["args"] = list(a)
        return real(*a)

    k.program.predict_rows = spy  # the kernel module's own attribute, put back below
    try:
        model.predict_positions(rows.reset_index(drop=True), n_frames=args.frames,
                                backend="numba")
    finally:
        k.program.predict_rows = real
    a = captured["args"]  # P (program), C (curve tables), X (rows), z, row0, row1, ...
    P, C = a[0], a[1]
    prog, live = P.ops, P.group_live
    n = a[3].shape[0]
    variants: dict[str, list[Any]] = {"whole row": a}
    no_ops = list(a)
    no_ops[0] = P._replace(group_live=np.zeros_like(live))
    variants["coefficients, curves, logistic, copy-out"] = no_ops
    no_expit = list(no_ops)
    no_expit[1] = C._replace(stretch_tab=np.full_like(C.stretch_tab, -1))
    variants["coefficients, curves, copy-out"] = no_expit
    bare = list(no_expit)
    bare[1] = no_expit[1]._replace(curve_tab=np.full_like(C.curve_tab, -1))
    variants["coefficients, copy-out"] = bare
    for j in range(prog.shape[0]):
        upto = np.zeros_like(live)
        for kk in range(j + 1):
            upto[:, prog[kk, codes.PROG_STEP]] = live[:, prog[kk, codes.PROG_STEP]]
        v = list(a)
        v[0] = P._replace(group_live=upto)
        variants[f"... + op {j} ({_NAMES[int(prog[j, codes.PROG_OP])]})"] = v
    best = dict.fromkeys(variants, np.inf)
    for _ in range(args.rounds):
        for name, v in variants.items():
            t0 = time.perf_counter()
            real(*v)
            best[name] = min(best[name], time.perf_counter() - t0)
    print(f"fused row kernel, {n} rows x {args.frames} frames in cache, best of {args.rounds} "
          "rounds (us per row)")
    for name, sec in best.items():
        print(f"  {name:44s} {sec / n * 1e6:7.2f}")


if __name__ == "__main__":
    main()

"""Reproduce the UE-ADL accuracy figures of docs/results.md.

Usage (from the project root)::

    python examples/evaluate_ue_adl.py [--data ../shared/data/ue_adl] [--out build/results/ue_adl]
        [--n-jobs 2] [--skip-variants]

Fits the motion model (body "upper-limb", the moving arm of each reach), the
oracle and every alternative, scores them fit-and-evaluated on the same data
and leave-one-subject-out, compares model choices by leave-one-subject-out,
and writes JSON results, markdown reports and PNG figures to ``--out``.
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import motionreg
from motionreg import alternatives as alt
from motionreg.datasets.ue_adl import moving_arm
from motionreg.evaluate import (
    EvaluationResult,
    comparison_table,
    cross_validate,
    fit_and_evaluate,
    oracle_ratios,
    results_table,
    write_report,
)
from motionreg.model import MotionModel

BODY = "upper-limb"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    root = Path(__file__).resolve().parents[1]
    ap.add_argument("--data", default=str(root.parent / "shared" / "data" / "ue_adl"))
    ap.add_argument("--out", default=str(root / "build" / "results" / "ue_adl"))
    ap.add_argument("--n-jobs", type=int, default=None)
    ap.add_argument("--skip-variants", action="store_true")
    args = ap.parse_args()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.time()
    ds = moving_arm(motionreg.load_ue_adl(args.data, progress=False))
    print(f"{len(ds)} reaches of {ds.subjects.shape[0]} subjects ({time.time() - t0:.0f} s)")

    methods: dict[str, Callable[[], Any]] = {
        "motionreg (default, shrinkage by inner LOSO)": lambda: MotionModel(BODY),
        "motionreg, paper's estimator (unpenalised, polar hand curves)": lambda: MotionModel(
            BODY, shrinkage=0.0, hand_curves="polar"),
        "mean path shape (formula 1)": lambda: alt.mean_shape_model(BODY),
        "nearest neighbour, retargeted": lambda: alt.NearestNeighbourModel(BODY),
        "Cartesian regression": lambda: alt.CartesianModel(BODY),
        "FK from segment directions": lambda: alt.SegmentDirectionModel(BODY),
        "minimum-jerk line": lambda: alt.MinimumJerkModel(BODY),
    }
    # The oracle cannot choose its hand curves by leave-one-subject-out (its C(subject)
    # cannot predict a held-out subject): both are fitted, the floor is the better.
    oracles = {
        "oracle C(subject) per (task, hand), polar hand curves":
            lambda: alt.oracle_model(BODY, ds, hand_curves="polar"),
        "oracle C(subject) per (task, hand), plane hand curves":
            lambda: alt.oracle_model(BODY, ds, hand_curves="plane"),
    }
    oracle = next(iter(oracles.items()))

    same: dict[str, EvaluationResult] = {}
    for name, mk in [*methods.items(), *oracles.items()]:
        same[name] = fit_and_evaluate(mk, ds, method=name, progress=False)
    ratios = oracle_ratios(same[next(iter(methods))], [same[o] for o in oracles])
    print("model / oracle (same data): " + ", ".join(f"{m} {r:.2f}" for m, r in ratios.items()))
    loso: dict[str, EvaluationResult] = {}
    for name, mk in methods.items():
        loso[name] = cross_validate(mk, ds, by="subject", n_jobs=args.n_jobs, progress=False,
                                    method=name)
    # The floor of natural variability: the subject's own other repetitions
    # (indicator model, leave-one-repetition-out).
    floor = "same subject, other repetitions (C(subject), leave-one-repetition-out)"
    loso[floor] = cross_validate(oracle[1], ds, by="repetition", n_jobs=args.n_jobs,
                                 progress=False, method=floor)
    cmd = "python examples/evaluate_ue_adl.py"
    for tag, res in (("same_data", same), ("loso", loso)):
        for i, r in enumerate(res.values()):
            r.to_json(out / f"{tag}_{i}.json")
        write_report(res, out / f"ue_adl_{tag}.md",
                     title=f"UE-ADL, {next(iter(res.values())).protocol}", command=cmd)
        print(f"\n## UE-ADL, {tag}\n")
        print(results_table(res))
        print(f"\n## UE-ADL, {tag}, real time (each method's own predicted duration)\n")
        print(results_table(res, metric="error_clock_m"))
        if "mean path shape (formula 1)" in res:
            print(f"\n## UE-ADL, {tag}: method - mean path shape, paired subject-level "
                  "bootstrap 95 % intervals (cm; bold: the interval excludes 0)\n")
            print(comparison_table({k: v for k, v in res.items() if k in methods},
                                   "mean path shape (formula 1)"))
    if not args.skip_variants:
        variants: dict[str, Callable[[], Any]] = {
            "Huber, column weights (default)": lambda: MotionModel(BODY),
            "unpenalised (shrinkage=0, the paper's estimator)": lambda: MotionModel(
                BODY, shrinkage=0.0),
            "shrinkage cv-each (one alpha per curve)": lambda: MotionModel(
                BODY, shrinkage="cv-each"),
            "hand curves polar (the paper's)": lambda: MotionModel(BODY, hand_curves="polar"),
            "hand curves plane": lambda: MotionModel(BODY, hand_curves="plane"),
            "least squares": lambda: MotionModel(BODY, robust=None),
            "Huber, row weights": lambda: MotionModel(BODY, unit="row"),
            "n_basis 6": lambda: MotionModel(BODY, n_basis=6),
            "n_basis 10": lambda: MotionModel(BODY, n_basis=10),
            "+ C(sex) + age": lambda: MotionModel(
                BODY, formula="stature_m + C(sex) + age + start_x + start_y + start_z + "
                "target_x + target_y + target_z"),
            "targets only": lambda: MotionModel(
                BODY, formula="target_x + target_y + target_z"),
            "stature + reach_distance": lambda: MotionModel(
                BODY, formula="stature_m + reach_distance"),
            "reach_distance only": lambda: MotionModel(BODY, formula="reach_distance"),
            "target_z only": lambda: MotionModel(BODY, formula="target_z"),
            "stature only": lambda: MotionModel(BODY, formula="stature_m"),
            "kernel-local in target (3 centres)": lambda: MotionModel(
                BODY, local=motionreg.model.KernelLocal(n_centres=3)),
        }
        var: dict[str, EvaluationResult] = {}
        for name, mk in variants.items():
            try:
                var[name] = cross_validate(mk, ds, by="subject", n_jobs=args.n_jobs,
                                           progress=False, method=name)
            except motionreg.MotionRegError as exc:
                print(f"variant {name!r} failed: {exc}")
        write_report(var, out / "ue_adl_variants_loso.md",
                     title="UE-ADL, model choices, leave-one-subject-out", command=cmd)
        print("\n## UE-ADL, model choices, leave-one-subject-out\n")
        print(results_table(var))
    print(f"\ndone in {time.time() - t0:.0f} s; reports in {out}")


if __name__ == "__main__":
    main()

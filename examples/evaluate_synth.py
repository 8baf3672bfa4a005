"""Reproduce the synthetic box-lift accuracy figures of docs/results.md.

Usage (from the project root)::

    python examples/evaluate_synth.py [--n-subjects 10] [--n-targets 12] [--seed 0]
        [--out build/results/synth] [--n-jobs 2]

Generates the synthetic lifts (:func:`motionreg.synth.make_box_lifts`, body
"box-lift-23", one model per phase), fits the motion model, the oracle
(``C(subject) + C(target)``) and every alternative, and scores them
fit-and-evaluated on the same data, leave-one-subject-out and (model and
mean shape) leave-one-target-out. Writes JSON results, markdown reports and
PNG figures to ``--out``.
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from motionreg import alternatives as alt
from motionreg.errors import MotionRegError
from motionreg.evaluate import (
    EvaluationResult,
    cross_validate,
    fit_and_evaluate,
    oracle_ratios,
    results_table,
    write_report,
)
from motionreg.model import KernelLocal, MotionModel, Partition
from motionreg.motion import MotionDataset
from motionreg.preprocess import fill_gaps_dataset
from motionreg.synth import make_box_lifts

BODY = "box-lift-23"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    root = Path(__file__).resolve().parents[1]
    ap.add_argument("--n-subjects", type=int, default=10)
    ap.add_argument("--n-targets", type=int, default=12)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", default=str(root / "build" / "results" / "synth"))
    ap.add_argument("--n-jobs", type=int, default=None)
    ap.add_argument("--variants", action="store_true",
                    help="also compare model choices leave-one-subject-out")
    ap.add_argument("--skip-main", action="store_true",
                    help="skip the method comparison (with --variants: only the choices)")
    args = ap.parse_args()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.time()
    ds = make_box_lifts(args.n_subjects, args.n_targets, seed=args.seed, progress=False)
    assert not isinstance(ds, tuple)
    # Short gaps (up to 4 frames at 20 Hz) are filled; motions with longer ones are dropped,
    # as a user would before fitting.
    ds, dropped = fill_gaps_dataset(ds, max_gap=0.2)
    print(f"{len(ds)} motions of {args.n_subjects} subjects, {len(dropped)} dropped for long "
          f"gaps ({time.time() - t0:.0f} s)")
    if not args.skip_main:
        _methods(ds, out, args)
    if args.variants:
        _variants(ds, out, args)
    print(f"\ndone in {time.time() - t0:.0f} s; reports in {out}")


def _variants(ds: MotionDataset, out: Path, args: argparse.Namespace) -> None:
    # Local models by shelf position use the trial's shelf columns: the model's derived
    # target_x/y/z are the hand's end of each phase (the rest position for the return
    # phases). Older versions of make_box_lifts named the shelf target_x/y/z.
    if "shelf_z" not in ds.trials.columns:
        tr = ds.trials.rename(columns={f"target_{a}": f"shelf_{a}" for a in "xyz"})
        ds = MotionDataset(ds.motions, tr, ds.subjects)
    variants: dict[str, Callable[[], Any]] = {
        "Huber, column weights (default)": lambda: MotionModel(BODY),
        "least squares": lambda: MotionModel(BODY, robust=None),
        "unpenalised (shrinkage=0, the paper's estimator)": lambda: MotionModel(
            BODY, shrinkage=0.0),
        "shrinkage cv-each (one alpha per curve)": lambda: MotionModel(
            BODY, shrinkage="cv-each"),
        "hand curves polar (the paper's)": lambda: MotionModel(BODY, hand_curves="polar"),
        "hand curves plane": lambda: MotionModel(BODY, hand_curves="plane"),
        "local: Partition(shelf_z, [0.6, 1.2])": lambda: MotionModel(
            BODY, local=Partition("shelf_z", (0.6, 1.2))),
        "local: KernelLocal(shelf_x/y/z, 3 centres)": lambda: MotionModel(
            BODY, local=KernelLocal(columns=("shelf_x", "shelf_y", "shelf_z"), n_centres=3)),
        "stature + target only": lambda: MotionModel(
            BODY, formula="stature_m + target_x + target_y + target_z"),
    }
    res: dict[str, EvaluationResult] = {}
    for name, mk in variants.items():
        try:
            res[name] = cross_validate(mk, ds, by="subject", n_jobs=args.n_jobs,
                                       progress=False, method=name)
        except MotionRegError as exc:
            print(f"variant {name!r} failed: {exc}")
    cmd = (f"python examples/evaluate_synth.py --n-subjects {args.n_subjects} --n-targets "
           f"{args.n_targets} --seed {args.seed} --variants")
    write_report(res, out / "synth_variants_loso.md",
                 title="Synthetic box lifts, model choices, leave-one-subject-out", command=cmd)
    print("\n## Synthetic box lifts, model choices, leave-one-subject-out\n")
    print(results_table(res))


def _methods(ds: MotionDataset, out: Path, args: argparse.Namespace) -> None:
    t0 = time.time()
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
        "oracle C(subject) + C(target), polar hand curves":
            lambda: alt.oracle_model(BODY, ds, hand_curves="polar"),
        "oracle C(subject) + C(target), plane hand curves":
            lambda: alt.oracle_model(BODY, ds, hand_curves="plane"),
    }
    cmd = (f"python examples/evaluate_synth.py --n-subjects {args.n_subjects} --n-targets "
           f"{args.n_targets} --seed {args.seed}")
    same: dict[str, EvaluationResult] = {}
    for name, mk in [*methods.items(), *oracles.items()]:
        same[name] = fit_and_evaluate(mk, ds, method=name, progress=False)
        print(f"same-data {name}: {time.time() - t0:.0f} s", flush=True)
    ratios = oracle_ratios(same[next(iter(methods))], [same[o] for o in oracles])
    print("model / oracle (same data): " + ", ".join(f"{m} {r:.2f}" for m, r in ratios.items()))
    loso: dict[str, EvaluationResult] = {}
    for name, mk in methods.items():
        loso[name] = cross_validate(mk, ds, by="subject", n_jobs=args.n_jobs, progress=False,
                                    method=name)
        print(f"loso {name}: {time.time() - t0:.0f} s", flush=True)
    loto: dict[str, EvaluationResult] = {}
    for name in ("motionreg (default, shrinkage by inner LOSO)", "mean path shape (formula 1)"):
        loto[name] = cross_validate(methods[name], ds, by="target", n_jobs=args.n_jobs,
                                    progress=False, method=name)
        print(f"loto {name}: {time.time() - t0:.0f} s", flush=True)
    for tag, res in (("same_data", same), ("loso", loso), ("loto", loto)):
        for i, r in enumerate(res.values()):
            r.to_json(out / f"{tag}_{i}.json")
        write_report(res, out / f"synth_{tag}.md",
                     title=f"Synthetic box lifts, {next(iter(res.values())).protocol}",
                     command=cmd)
        print(f"\n## Synthetic box lifts, {tag}\n")
        print(results_table(res))
        for name, r in res.items():
            print(f"  {name}: endpoint median {r.extra.get('endpoint_error_median_m')}, "
                  f"unreachable {r.extra.get('n_unreachable')}, out-of-range warnings "
                  f"{r.extra.get('n_out_of_range_warnings')}")


if __name__ == "__main__":
    main()

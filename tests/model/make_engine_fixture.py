"""Write ``engine_fixture.npz``: predictions of the engine before the redesign of issue 15.

Run once against the code before the change (commit e121e46) with::

    PYTHONPATH=<old>/src:<old>/tests python tests/model/make_engine_fixture.py OUT.npz [V2]

and, with a second argument, also save the default arm model there (format version 2).

It stores the inputs it fitted on (the arm reaches of tests/helpers and a small
synthetic box-lift set, whose generator has changed since; positions rounded to
float32 before fitting, so that storing them as float32 is exact and the file
stays small), every prediction
table and the positions, durations and clamp counts of the old code's default
path (the compiled program, with the fused row kernel where it applied; its numpy
step loop agreed with it to rounding), plus the texts of the errors a few bad
inputs raised. ``test_engine_fixture.py`` refits
the same models with the current code and compares.
"""

from __future__ import annotations

import json
import sys
import warnings
from typing import Any

import numpy as np
import pandas as pd

from helpers.arm_data import make_arm_reaches
from motionreg import model as model_module
from motionreg import stretchpivot
from motionreg.alternatives import NearestNeighbourModel
from motionreg.model import KernelLocal, MotionModel, Partition
from motionreg.synth import make_box_lifts

FORMULA = "stature_m + target_x + target_y + target_z"


def as_float32(ds: Any) -> Any:
    """The dataset with its positions rounded to float32 (and back): what the fixture stores."""
    from motionreg import Motion, MotionDataset

    motions = [Motion(m.positions.astype(np.float32).astype(np.float64), list(m.markers),
                      times=m.times, name=m.name) for m in ds.motions]
    return MotionDataset(motions, ds.trials, ds.subjects)


def dataset_arrays(ds: Any, prefix: str) -> dict[str, Any]:
    out: dict[str, Any] = {}
    meta = {"subjects": ds.subjects.to_dict("list"), "trials": ds.trials.to_dict("list"),
            "names": [m.name for m in ds.motions], "markers": [list(m.markers) for m in ds.motions]}
    out[prefix + "meta"] = np.frombuffer(json.dumps(meta, default=str).encode(), np.uint8)
    for i, m in enumerate(ds.motions):
        out[f"{prefix}pos{i}"] = m.positions.astype(np.float32)  # exact: rounded before fitting
        out[f"{prefix}t{i}"] = m.times
    return out


def run(model: Any, table: pd.DataFrame, n_frames: int, program: bool, fused: bool,
        backend: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    old = (model_module._USE_PROGRAM, model_module._USE_FUSED, stretchpivot.DECODE_BACKEND)
    model_module._USE_PROGRAM, model_module._USE_FUSED = program, fused
    stretchpivot.DECODE_BACKEND = backend  # type: ignore[assignment]
    try:
        pos, dur, info = model.predict_positions(table, n_frames=n_frames)
    finally:
        model_module._USE_PROGRAM, model_module._USE_FUSED, stretchpivot.DECODE_BACKEND = old
    return pos, dur, info["n_clamped"]


def perturbed(model: Any, ds: Any, n: int, seed: int, scale: float) -> pd.DataFrame:
    tab = model.inputs_from_dataset(ds)
    rng = np.random.default_rng(seed)
    tab = tab.iloc[rng.choice(len(tab), n, replace=len(tab) < n)].reset_index(drop=True)
    for c in ("target_x", "target_y", "target_z"):
        tab[c] = tab[c] + rng.normal(0, scale, n)
    tab["stature_m"] = tab["stature_m"] + rng.normal(0, 0.02, n)
    return tab


def main(out_path: str) -> None:
    warnings.simplefilter("ignore")
    arrays: dict[str, Any] = {}
    cases: dict[str, Any] = {}
    arms = as_float32(make_arm_reaches(8, 5, 2, seed=3, noise=0.002))
    lifts = as_float32(make_box_lifts(n_subjects=4, n_targets=5, seed=11, progress=False))
    assert isinstance(lifts, type(arms))
    arrays.update(dataset_arrays(arms, "arms_"))
    arrays.update(dataset_arrays(lifts, "lifts_"))
    specs: dict[str, tuple[str, dict[str, Any]]] = {
        "arm_default": ("arms", {"body": "upper-limb"}),
        "arm_polar_fixed": ("arms", {"body": "upper-limb", "formula": FORMULA,
                                     "hand_curves": "polar", "shrinkage": 0.0}),
        "arm_plane_each": ("arms", {"body": "upper-limb", "hand_curves": "plane",
                                    "shrinkage": "cv-each", "robust": None}),
        "arm_partition": ("arms", {"body": "upper-limb", "formula": FORMULA,
                                   "local": Partition("target_x", (0.05,))}),
        "arm_kernel": ("arms", {"body": "upper-limb", "formula": FORMULA,
                                "local": KernelLocal(n_centres=3)}),
        "arm_nn": ("arms", {"body": "upper-limb", "nn": True}),
        "lift_default": ("lifts", {"body": "box-lift-23"}),
    }
    for name, (data, opts) in specs.items():
        ds = arms if data == "arms" else lifts
        opts = dict(opts)
        cls = NearestNeighbourModel if opts.pop("nn", False) else MotionModel
        if "local" in opts:
            opts["local_spec"] = opts["local"].to_dict()
        local_spec = opts.pop("local_spec", None)
        model = cls(**opts).fit(ds, progress=False)
        table = perturbed(model, ds, 12, seed=len(name), scale=0.02)
        case: dict[str, Any] = {"data": data, "class": cls.__name__,
                                "options": {k: v for k, v in opts.items() if k != "local"},
                                "local": local_spec, "table": table.to_dict("list"),
                                "chosen": {"shrinkage": model.shrinkage_,
                                           "hand_curves": model.hand_curves_}}
        for n_frames, paths in ((2, ("fused",)), (23, ("fused",))):
            for path in paths:
                program, fused, backend = {"fused": (True, True, "auto"),
                                           "numpy": (False, False, "numpy")}[path]
                pos, dur, ncl = run(model, table, n_frames, program, fused, backend)
                key = f"{name}_{path}_{n_frames}"
                arrays[key + "_pos"], arrays[key + "_dur"], arrays[key + "_ncl"] = pos, dur, ncl
        errors: dict[str, str] = {}
        bad = table.copy()
        bad.loc[3, "target_x"] = bad.loc[3, "target_x"] + 5.0
        for label, tab in {"unreachable": bad,
                           "text": table.assign(stature_m=["x"] * len(table)),
                           "absurd": table.assign(stature_m=160.0),
                           "missing": table.drop(columns=["target_y"])}.items():
            try:
                model.predict_positions(tab, n_frames=5)
            except Exception as exc:
                errors[label] = f"{type(exc).__name__}: {exc}"
        case["errors"] = errors
        cases[name] = case
    arrays["cases"] = np.frombuffer(json.dumps(cases, default=str).encode(), np.uint8)
    if len(sys.argv) > 2:
        MotionModel("upper-limb").fit(arms, progress=False).save(sys.argv[2])
    np.savez_compressed(out_path, **arrays)


if __name__ == "__main__":
    main(sys.argv[1])

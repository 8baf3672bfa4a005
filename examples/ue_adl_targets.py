"""The targets of issue #16 on UE-ADL (docs/results.md, "Links as measured, lengths per limb").

Usage (from the project root)::

    python examples/ue_adl_targets.py [--data ../shared/data/ue_adl]
        [--out build/results/ue_adl_16] [--skip-cv-links]

Every figure is the median over reaches of the time-averaged distance (cm);
comparisons carry a paired, subject-level bootstrap 95 % interval
(:func:`motionreg.evaluate.compare_results`). Printed and written to
``--out`` (JSON per method, ``targets.md``, ``targets.png``):

1. leave-one-subject-out: the model with rigid links (the paper's) and with
   link-length curves (``links="curves"``, and ``"cv"`` unless
   ``--skip-cv-links``), against the mean path shape (rigid and with curves; the
   better of the two per marker is the bar to clear);
2. personalised: leave-one-subject-out with the held-out subject's segment
   lengths from their static trial, raw and calibrated on the training
   subjects (:func:`motionreg.datasets.ue_adl.calibrated_static_lengths`);
3. the floor: the plain mean of the subject's other repetitions (no model, at
   the observed frames) against the model's floor (``C(subject)``,
   leave-one-repetition-out) with lengths from stature and the subject's own
   (per limb), rigid and with curves;
4. fit and evaluated on the same data: the paper's estimator
   (``shrinkage=0, hand_curves="polar"``, rigid links) over the oracle;
5. the real-time error and the predicted duration of every method.

``--diagnose`` runs only the experiments behind the missed targets instead:
leave-one-subject-out with the held-out subject's *observed* nominal lengths
per limb (an oracle of the lengths: the most that known lengths could give),
and the model floor with the subject's own lengths at each eps.
"""

from __future__ import annotations

import argparse
import json
import time
from collections.abc import Callable
from functools import partial
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

import motionreg
from motionreg import alternatives as alt
from motionreg.datasets.ue_adl import (
    calibrated_static_lengths,
    lengths_by_motion,
    moving_arm,
    static_lengths,
)
from motionreg.evaluate import (
    EvaluationResult,
    compare_results,
    cross_validate,
    fit_and_evaluate,
    motion_errors,
    oracle_ratios,
    summarise,
)
from motionreg.model import MotionModel

BODY = "upper-limb"
MARKERS = ["STRN", "SJC", "EJC", "WJC", "FTP", "all"]
JOINTS = ["SJC", "EJC", "WJC"]


def plain_mean_floor(ds: motionreg.MotionDataset) -> EvaluationResult:
    """Each reach against the plain mean of the same subject's other repetitions of the
    same task and hand, in normalised time at the reach's own frames (no model)."""
    tab = ds.trials
    keys = (tab["subject"] + "|" + tab["task"] + "|" + tab["hand"]).to_numpy()
    preds, obs = [], []
    markers = list(ds.motions[0].markers)
    for i, m in enumerate(ds.motions):
        u = (m.times - m.times[0]) / (m.times[-1] - m.times[0])
        others = [j for j in np.flatnonzero(keys == keys[i]) if j != i]
        acc = []
        for j in others:
            o = ds.motions[j]
            uo = (o.times - o.times[0]) / (o.times[-1] - o.times[0])
            flat = o.positions.reshape(o.n_frames, -1)
            acc.append(np.stack([np.interp(u, uo, flat[:, c]) for c in range(flat.shape[1])],
                                -1).reshape(m.n_frames, o.n_markers, 3))
        preds.append(np.nanmean(np.stack(acc), axis=0))
        obs.append(m.positions)
    err = motion_errors(preds, obs, markers, motion_ids=list(range(len(ds))))
    err.insert(1, "trial", np.repeat(tab["trial"].to_numpy(), len(markers)))
    err.insert(2, "subject", np.repeat(tab["subject"].to_numpy(), len(markers)))
    mot = pd.DataFrame({"motion": np.arange(len(ds)), "trial": tab["trial"],
                        "subject": tab["subject"]})
    return EvaluationResult(err, summarise(err), float("nan"), float("nan"), mot,
                            method="plain mean of the other repetitions",
                            protocol="leave-one-repetition-out")


def _cm(x: float) -> str:
    return "-" if not np.isfinite(x) else f"{100 * x:.2f}"


def table(results: dict[str, EvaluationResult], metric: str = "error_m") -> str:
    head = ["method", *MARKERS]
    if metric == "error_clock_m":
        head.append("duration, median abs. error (s)")
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for name, r in results.items():
        cells = [name, *(_cm(r.median(m, metric)) for m in MARKERS)]
        if metric == "error_clock_m":
            d = r.extra.get("duration_abs_error_median_s", float("nan"))
            cells.append("-" if d is None or not np.isfinite(d) else f"{d:.3f}")
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def intervals(a: EvaluationResult, b: EvaluationResult, metric: str = "error_m") -> str:
    t = compare_results(a, b, MARKERS, metric=metric)
    cells = []
    for m in MARKERS:
        r = t.loc[m]
        txt = (f"{100 * r['difference_m']:+.2f} [{100 * r['low_m']:+.2f}, "
               f"{100 * r['high_m']:+.2f}]")
        cells.append(f"**{txt}**" if r["verdict"] != "tie" else txt)
    return " | ".join(cells)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    root = Path(__file__).resolve().parents[1]
    ap.add_argument("--data", default=str(root.parent / "shared" / "data" / "ue_adl"))
    ap.add_argument("--out", default=str(root / "build" / "results" / "ue_adl_16"))
    ap.add_argument("--skip-cv-links", action="store_true")
    ap.add_argument("--n-jobs", type=int, default=1)
    ap.add_argument("--diagnose", action="store_true")
    ap.add_argument("--figure", metavar="PNG", help="only redraw the figure from "
                    "--out/targets.json into PNG")
    ap.add_argument("--noise", action="store_true",
                    help="only the same-data ratio of the paper's estimator with 4 extra "
                         "pure-noise subject predictors (as many coefficients as the oracle)")
    ap.add_argument("--same-data", action="store_true",
                    help="only the same-data ratios with link curves and own lengths")
    args = ap.parse_args()
    if args.figure:
        figure_from_json(Path(args.out) / "targets.json", Path(args.figure))
        return
    if args.diagnose:
        diagnose(args)
        return
    if args.same_data:
        same_data_variants(args)
        return
    if args.noise:
        same_data_noise(args)
        return
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.time()
    ds = moving_arm(motionreg.load_ue_adl(args.data, progress=False))
    static = static_lengths(args.data)
    print(f"{len(ds)} reaches of {ds.subjects.shape[0]} subjects ({time.time() - t0:.0f} s)",
          flush=True)
    own = "C(subject):C(limb)"

    def run(name: str, make: Callable[[], Any], by: str = "subject", **kw: Any
            ) -> EvaluationResult:
        r = cross_validate(make, ds, by=by, n_jobs=args.n_jobs, progress=False, method=name,
                           **kw)
        stem = "".join(c if c.isalnum() else "_" for c in name)[:60]
        r.to_json(out / f"{stem}.json")
        r.errors.to_csv(out / f"{stem}_errors.csv", index=False)
        print(f"  {name}: " + ", ".join(f"{m} {_cm(r.median(m))}" for m in MARKERS)
              + f" ({time.time() - t0:.0f} s)", flush=True)
        return r

    loso: dict[str, EvaluationResult] = {}
    loso["mean path shape, rigid links"] = run(
        "mean path shape, rigid links", partial(alt.mean_shape_model, BODY))
    loso["mean path shape, link curves"] = run(
        "mean path shape, link curves", partial(alt.mean_shape_model, BODY, links="curves"))
    loso["model, rigid links (the paper's)"] = run(
        "model, rigid links (the paper's)", partial(MotionModel, BODY))
    loso["model, link curves"] = run("model, link curves",
                                     partial(MotionModel, BODY, links="curves"))
    if not args.skip_cv_links:
        loso["model, links by inner CV"] = run("model, links by inner CV",
                                               partial(MotionModel, BODY, links="cv"))
    pers: dict[str, EvaluationResult] = {}
    pers["personalised, link curves, static lengths as measured"] = run(
        "personalised, link curves, static lengths as measured",
        partial(MotionModel, BODY, links="curves"), lengths=lengths_by_motion(ds, static))
    pers["personalised, link curves, static lengths calibrated"] = run(
        "personalised, link curves, static lengths calibrated",
        partial(MotionModel, BODY, links="curves"),
        lengths=partial(calibrated_static_lengths, static))
    pers["personalised, rigid links, static lengths calibrated"] = run(
        "personalised, rigid links, static lengths calibrated",
        partial(MotionModel, BODY), lengths=partial(calibrated_static_lengths, static))
    floor: dict[str, EvaluationResult] = {"plain mean of the other repetitions (no model)":
                                          plain_mean_floor(ds)}
    for links in ("rigid", "curves"):
        for lab, lf in (("stature", "stature_m"), ("own, per limb", own)):
            name = f"model floor C(subject), {links} links, lengths {lab}"
            floor[name] = run(name, partial(alt.oracle_model, BODY, ds, links=links,
                                            length_formula=lf), by="repetition")
    same: dict[str, EvaluationResult] = {}
    for name, mk in (
            ("paper's estimator (shrinkage 0, polar, rigid)",
             partial(MotionModel, BODY, shrinkage=0.0, hand_curves="polar")),
            ("oracle C(subject), polar", partial(alt.oracle_model, BODY, ds,
                                                 hand_curves="polar")),
            ("oracle C(subject), plane", partial(alt.oracle_model, BODY, ds,
                                                 hand_curves="plane"))):
        same[name] = fit_and_evaluate(mk, ds, method=name, progress=False)
    ratios = oracle_ratios(same["paper's estimator (shrinkage 0, polar, rigid)"],
                           [same["oracle C(subject), polar"], same["oracle C(subject), plane"]])
    print(f"done fitting ({time.time() - t0:.0f} s)", flush=True)

    # ------------------------------------------------------------------ report
    ms_r, ms_c = loso["mean path shape, rigid links"], loso["mean path shape, link curves"]
    best_ms = {m: min(ms_r.median(m), ms_c.median(m)) for m in MARKERS}
    lines = ["## Leave-one-subject-out (cm)", "", table({**loso, **pers}), ""]
    lines += ["Differences from the mean path shape (rigid | link curves), cm, paired "
              "subject-level bootstrap 95 % intervals (bold: the interval excludes 0):", "",
              "| method - mean shape | " + " | ".join(MARKERS) + " |",
              "|" + "---|" * (len(MARKERS) + 1)]
    for name, r in {**loso, **pers}.items():
        if name.startswith("mean path shape"):
            continue
        for ref_name, ref in (("rigid", ms_r), ("curves", ms_c)):
            lines.append(f"| {name} - mean shape ({ref_name}) | " + intervals(r, ref) + " |")
    lines += ["", "Personalised minus the same model without known lengths:", "",
              "| comparison | " + " | ".join(MARKERS) + " |", "|" + "---|" * (len(MARKERS) + 1)]
    for name, r in pers.items():
        base = loso["model, link curves"] if "curves" in name else \
            loso["model, rigid links (the paper's)"]
        lines.append(f"| {name} | " + intervals(r, base) + " |")
    lines += ["", "## Real time (cm) and the predicted duration", "",
              table({**loso, **pers}, "error_clock_m"), ""]
    lines += ["## Floor: the same subject's other repetitions (cm)", "", table(floor), ""]
    plain = floor["plain mean of the other repetitions (no model)"]
    lines += ["| model floor / plain mean | " + " | ".join(MARKERS) + " |",
              "|" + "---|" * (len(MARKERS) + 1)]
    for name, r in floor.items():
        if r is plain:
            continue
        lines.append(f"| {name} | " + " | ".join(
            f"{r.median(m) / plain.median(m):.2f}" for m in MARKERS) + " |")
    lines += ["", "Model floor minus the plain mean, cm (paired bootstrap):", ""]
    lines += ["| floor - plain mean | " + " | ".join(MARKERS) + " |",
              "|" + "---|" * (len(MARKERS) + 1)]
    for name, r in floor.items():
        if r is not plain:
            lines.append(f"| {name} | " + intervals(r, plain) + " |")
    lines += ["", "## Fit and evaluated on the same data (cm)", "", table(same), "",
              "Paper's estimator / oracle (best of polar and plane per marker): "
              + ", ".join(f"{m} {v:.3f}" for m, v in ratios.items()), ""]
    # the targets
    model = loso["model, link curves"]
    chk = []
    chk.append(("LOSO fingertip <= 1.55 cm (link curves)", model.median("FTP") <= 0.0155,
                _cm(model.median("FTP"))))
    for j in JOINTS:
        chk.append((f"LOSO {j} <= 3.0 cm and below the better mean shape ({_cm(best_ms[j])})",
                    model.median(j) <= 0.030 and model.median(j) < best_ms[j],
                    _cm(model.median(j))))
    pc = pers["personalised, link curves, static lengths calibrated"]
    for j in JOINTS:
        chk.append((f"personalised {j} <= 2.6 cm", pc.median(j) <= 0.026, _cm(pc.median(j))))
    fl = floor["model floor C(subject), curves links, lengths own, per limb"]
    for j in JOINTS:
        chk.append((f"floor {j} within 10 % of the plain mean ({_cm(plain.median(j))})",
                    fl.median(j) <= 1.10 * plain.median(j), _cm(fl.median(j))))
    for m in MARKERS[:-1]:
        chk.append((f"same data, paper / oracle at {m} <= 1.15", ratios[m] <= 1.15,
                    f"{ratios[m]:.3f}"))
    lines += ["## Targets", "", "| target | measured | met |", "|---|---|---|"]
    lines += [f"| {t} | {v} | {'yes' if ok else 'NO'} |" for t, ok, v in chk]
    text = "\n".join(lines) + "\n"
    (out / "targets.md").write_text(text)
    doc = {name: r.to_dict() for name, r in {**loso, **pers, **floor, **same}.items()}
    doc["ratios_paper_over_oracle"] = ratios
    (out / "targets.json").write_text(json.dumps(doc, indent=2, default=float) + "\n")
    print(text)
    figure({**loso, **pers}, floor, out / "targets.png")
    print(f"done in {time.time() - t0:.0f} s; {out}")


def observed_lengths(ds: motionreg.MotionDataset) -> pd.DataFrame:
    """Each subject's and limb's observed nominal arm lengths in the reaches (m): the
    median over its reaches of each reach's median distance (a diagnostic, not an input
    a user could know)."""
    keys = ["SJC-STRN", "EJC-SJC", "EJC-WJC", "FTP-WJC"]
    per = pd.DataFrame({"subject": ds.trials["subject"], "limb": ds.trials["hand"]})
    for k in keys:
        a, b = k.split("-")
        per[k] = [float(np.nanmedian(np.linalg.norm(m.marker(a) - m.marker(b), axis=-1)))
                  for m in ds.motions]
    return per.groupby(["subject", "limb"], as_index=False)[keys].median()


def diagnose(args: argparse.Namespace) -> None:
    t0 = time.time()
    ds = moving_arm(motionreg.load_ue_adl(args.data, progress=False))
    obs = observed_lengths(ds)
    for links in ("curves", "rigid"):
        r = cross_validate(partial(MotionModel, BODY, links=links), ds, by="subject",
                           n_jobs=args.n_jobs, progress=False,
                           lengths=lengths_by_motion(ds, obs))
        print(f"LOSO, {links} links, the held-out subject's OBSERVED nominal lengths: "
              + ", ".join(f"{m} {_cm(r.median(m))}" for m in MARKERS)
              + f" ({time.time() - t0:.0f} s)", flush=True)


def same_data_variants(args: argparse.Namespace) -> None:
    """The paper's estimator over the oracle, fit and evaluated on the same data, with
    the same link model and length formula on both sides."""
    ds = moving_arm(motionreg.load_ue_adl(args.data, progress=False))
    for links, lf in (("curves", "stature_m"), ("curves", "C(subject):C(limb)"),
                      ("rigid", "C(subject):C(limb)")):
        opts = {"links": links, "length_formula": lf}
        paper = fit_and_evaluate(partial(MotionModel, BODY, shrinkage=0.0, hand_curves="polar",
                                         **opts), ds, progress=False)
        oracles = [fit_and_evaluate(partial(alt.oracle_model, BODY, ds, hand_curves=h, **opts),
                                    ds, progress=False) for h in ("polar", "plane")]
        ratios = oracle_ratios(paper, oracles)
        print(f"same data, {links} links, lengths {lf}: paper "
              + ", ".join(f"{m} {_cm(paper.median(m))}" for m in MARKERS) + "; oracle "
              + ", ".join(f"{m} {_cm(min(o.median(m) for o in oracles))}" for m in MARKERS)
              + "; ratio " + ", ".join(f"{m} {v:.3f}" for m, v in ratios.items()), flush=True)


def same_data_noise(args: argparse.Namespace) -> None:
    """Is the oracle's same-data advantage its number of coefficients or the subject's
    identity? The paper's estimator with 4 pure-noise subject-level predictors has one
    coefficient per subject per curve, as the oracle has (12)."""
    from motionreg.model import DEFAULT_FORMULA

    ds = moving_arm(motionreg.load_ue_adl(args.data, progress=False))
    rng = np.random.default_rng(0)
    subj = ds.subjects.copy()
    for k in range(4):
        subj[f"noise{k}"] = rng.normal(size=len(subj))
    noisy = motionreg.MotionDataset(ds.motions, ds.trials, subj, posthoc=ds.posthoc_columns)
    formula = DEFAULT_FORMULA + " + noise0 + noise1 + noise2 + noise3"
    paper = fit_and_evaluate(partial(MotionModel, BODY, shrinkage=0.0, hand_curves="polar",
                                     formula=formula), noisy, progress=False)
    oracles = [fit_and_evaluate(partial(alt.oracle_model, BODY, ds, hand_curves=h), ds,
                                progress=False) for h in ("polar", "plane")]
    ratios = oracle_ratios(paper, oracles)
    print(f"same data, rigid, paper's estimator + 4 noise predictors ({formula}): "
          + ", ".join(f"{m} {_cm(paper.median(m))}" for m in MARKERS) + "; ratio "
          + ", ".join(f"{m} {v:.3f}" for m, v in ratios.items()), flush=True)


def figure(loso: dict[str, Any], floor: dict[str, Any], path: Path) -> None:
    """Bars of the medians (cm); values are EvaluationResults or their JSON documents."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    def med(r: Any, m: str) -> float:
        if isinstance(r, EvaluationResult):
            return r.median(m)
        return float(r["markers"][m]["median_error_m"])

    fig, axes = plt.subplots(1, 2, figsize=(13, 5.2), gridspec_kw={"width_ratios": [3, 2]})
    for ax, res, title in ((axes[0], loso, "leave-one-subject-out"),
                           (axes[1], floor, "floor: the subject's other repetitions")):
        names = list(res)
        w = 0.8 / len(names)
        x = np.arange(len(MARKERS) - 1)
        for k, n in enumerate(names):
            vals = [100 * med(res[n], m) for m in MARKERS[:-1]]
            ax.bar(x + (k - (len(names) - 1) / 2) * w, vals, w, label=n)
        ax.set_xticks(x, MARKERS[:-1])
        ax.set_ylabel("median time-averaged error (cm)")
        ax.set_title(title, fontsize=10)
        ax.legend(fontsize=7, loc="upper center", bbox_to_anchor=(0.5, -0.08), ncol=2,
                  frameon=False)
    axes[0].axhline(3.0, color="k", lw=0.6, ls="--")
    axes[0].axhline(2.6, color="k", lw=0.6, ls=":")
    axes[0].text(-0.45, 3.03, "3.0 cm: LOSO joint target", fontsize=7)
    axes[0].text(-0.45, 2.63, "2.6 cm: personalised target", fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=100, bbox_inches="tight")


def figure_from_json(doc: Path, path: Path) -> None:
    """Redraw the figure from ``targets.json``."""
    d = json.loads(doc.read_text())
    loso = {k: v for k, v in d.items() if isinstance(v, dict) and
            v.get("protocol") == "leave-one-subject-out"}
    floor = {k: v for k, v in d.items() if isinstance(v, dict) and
             v.get("protocol") == "leave-one-repetition-out"}
    figure(loso, floor, path)


if __name__ == "__main__":
    main()

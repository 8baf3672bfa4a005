"""Link length curves, lengths per limb, known lengths, bounded scalars, nested inner CV.

- ``links="curves"``: the chains encoded with per-frame lengths are an exact
  round trip; predicted link lengths are exactly ``info["link_lengths"]``
  (nominal x ratio), the ratios inside the training range, and a stretch that
  the data shows is predicted (rigid links cannot);
- ``links="cv"``: the choice per group is recorded and survives a save/load;
- nominal lengths are per subject and limb when the trials have a ``limb``;
- ``lengths=`` replaces the stature regression's nominal lengths (checked);
- every scalar prediction lies in its group's training range, counted;
- the hand-curve and link selections are nested: a held-out subject's data
  cannot change the choices made inside its own fold.
(numpy backend only: no compilation here; the compiled paths are compared in
tests/kernels/test_program.py.)
"""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from helpers.arm_data import make_arm_reaches
from motionreg import Motion, MotionDataset
from motionreg.errors import PredictorError
from motionreg.model import MotionModel
from motionreg.model.encoding import PER_FRAME, link_key
from motionreg.model.lengths import LengthCalibration
from motionreg.model.selection import LINK_CV_MARGIN, select_hand_curves, select_links

FORMULA = "stature_m + target_x + target_y + target_z"


def _stretched(ds: MotionDataset, amount: float = 0.04) -> MotionDataset:
    """The forearm (EJC-WJC) lengthens by ``amount`` mid-reach (1 + amount sin(pi s)):
    WJC and FTP move along the forearm, as a landmark carried by a cluster would."""
    motions = []
    for m in ds.motions:
        p = m.positions.copy()
        e, w = m.index("EJC"), m.index("WJC")
        s = np.linspace(0.0, 1.0, m.n_frames)
        fore = p[:, w] - p[:, e]
        shift = amount * np.sin(np.pi * s)[:, None] * fore
        p[:, w] += shift
        p[:, m.index("FTP")] += shift
        motions.append(m.replace(positions=p))
    return MotionDataset(motions, ds.trials, ds.subjects)


@pytest.fixture(scope="module")
def arms() -> MotionDataset:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return _stretched(make_arm_reaches(6, 4, 2, seed=5, noise=0.0))


@pytest.fixture(scope="module")
def curves_model(arms: MotionDataset) -> MotionModel:
    return MotionModel("upper-limb", formula=FORMULA, shrinkage=0.0, hand_curves="polar",
                       links="curves").fit(arms, progress=False)


def test_per_frame_encoding_is_an_exact_round_trip(arms: MotionDataset) -> None:
    model = MotionModel("upper-limb", formula=FORMULA, links="curves")
    ts = model.encode_training(arms, progress=False)
    ch = ts.chains["arm"]
    gd = next(iter(ts.groups.values()))
    pos = gd.positions[0] if gd.positions else None
    m = arms.motions[0]
    obs = m.positions[:, m.indices(["STRN", "SJC", "EJC", "WJC", "FTP"])]
    assert pos is None or np.array_equal(pos, obs)
    c = gd.curves[0]
    prm = np.stack([c[f"arm:{p}{PER_FRAME}"] for p in ch.param_names], -1)
    mask = np.asarray(ch.stretch_mask)
    prm[:, mask] = 1.0 / (1.0 + np.exp(-prm[:, mask]))
    lens = np.linalg.norm(np.diff(obs, axis=1), axis=-1)  # the observed per-frame lengths
    back = ch.decode(prm, obs[:, 0], obs[:, -1], lens, backend="numpy")
    np.testing.assert_allclose(back, obs, rtol=0, atol=1e-9)
    # the ratio curves are the observed lengths over the nominal ones
    keys = [link_key(lk) for lk in ts.links]
    nom = gd.nominal[0]
    for j, lk in enumerate(ts.body.chains[0].links):
        k = link_key(lk)
        np.testing.assert_allclose(c[f"{k}.ratio"] * nom[keys.index(k)], lens[:, j], rtol=1e-12)
    # per-frame lengths clip (far) fewer stretch values than the nominal ones
    assert gd.clipped["curves"] <= gd.clipped["rigid"]


def test_curves_predict_the_stretch_and_lengths_are_exact(curves_model: MotionModel,
                                                          arms: MotionDataset) -> None:
    rigid = MotionModel("upper-limb", formula=FORMULA, shrinkage=0.0, hand_curves="polar",
                        links="rigid").fit(arms, progress=False)
    table = curves_model.inputs_from_dataset(arms)
    body = curves_model.body_
    j = body.links.index(("EJC", "WJC"))
    mi = {m: k for k, m in enumerate(body.markers)}
    for model, stretch in ((curves_model, True), (rigid, False)):
        pos, _, info = model.predict_positions(table, n_frames=21, backend="numpy")
        ll = info["link_lengths"]
        assert ll.shape == (len(table), 21, len(body.links))
        # every link of the chain has exactly the reported length, in every frame
        for k, (a, b) in enumerate(body.links):
            d = np.linalg.norm(pos[:, :, mi[a]] - pos[:, :, mi[b]], axis=-1)
            np.testing.assert_allclose(d, ll[..., k], rtol=1e-9, atol=1e-12)
        # endpoints stay exact
        np.testing.assert_allclose(pos[:, -1, mi["FTP"]],
                                   table[["target_x", "target_y", "target_z"]], atol=1e-12)
        mid_over_end = ll[:, 10, j] / ll[:, 0, j]
        if stretch:  # the forearm's 4 % mid-reach stretch is predicted
            assert np.median(mid_over_end) == pytest.approx(1.04, abs=0.01)
        else:
            np.testing.assert_allclose(mid_over_end, 1.0, rtol=1e-12)
    # every ratio inside its training range
    for _gk, r in curves_model.ratio_range_.items():
        assert set(r) == {f"{link_key(lk)}.ratio" for lk in body.chains[0].links}
        for lo, hi in r.values():
            assert 0.5 < lo <= hi < 1.5
    lo, hi = next(iter(curves_model.ratio_range_.values()))["EJC-WJC.ratio"]
    assert hi / lo > 1.035  # the stretch is in the data (the nominal is a median)


def test_link_choice_by_inner_cv_is_recorded_and_saved(arms: MotionDataset,
                                                       tmp_path: Path) -> None:
    model = MotionModel("upper-limb", formula=FORMULA, shrinkage="cv", hand_curves="polar",
                        links="cv").fit(arms, progress=False)
    for gk, sel in model.selection_["links"].items():
        assert sel.chosen == model.links_[gk]
        # a 4 % stretch is far above this data's noise: curves win, by more than the margin
        assert sel.chosen == "curves"
        assert sel.scores["curves"] < (1 - LINK_CV_MARGIN) * sel.scores["rigid"]
    back = MotionModel.load(model.save(tmp_path / "m.mrm"))
    assert back.links_ == model.links_ and back.ratio_range_ == model.ratio_range_
    assert back.scalar_range_ == model.scalar_range_
    assert back.selection_["links"].keys() == model.selection_["links"].keys()
    table = model.inputs_from_dataset(arms).iloc[:5]
    a = model.predict_positions(table, n_frames=9, backend="numpy")
    b = back.predict_positions(table, n_frames=9, backend="numpy")
    np.testing.assert_array_equal(a[0], b[0])
    np.testing.assert_array_equal(a[2]["link_lengths"], b[2]["link_lengths"])


def test_rigid_joint_centres_stay_rigid_and_link_selection_is_nested() -> None:
    """Exactly rigid links: the two candidates tie and "cv" keeps rigid links; the held-out
    subject's data does not change the alphas chosen inside its own fold. (With 2 mm of
    marker noise on these nearly straight arms, rigid encoding clips 763 stretch values and
    curves win by 8 %: the clipping, not the lengths, is what they fix.)"""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        rigid_arms = make_arm_reaches(6, 4, 2, seed=5, noise=0.0)
    model = MotionModel("upper-limb", formula=FORMULA, hand_curves="polar", links="cv")
    ts = model.encode_training(rigid_arms, progress=False)
    gd = next(iter(ts.groups.values()))
    plan = ts.body.plan(dict(zip(ts.body.group_by, gd.key, strict=True)))
    kw = dict(body=ts.body, chains=ts.chains, formula=FORMULA, n_basis=8, shrinkage="cv-each",
              robust="huber", unit="column")
    base = select_links(gd.table, gd, plan, "g", **kw)
    assert base.chosen == "rigid"
    assert base.scores["curves"] == pytest.approx(base.scores["rigid"], rel=1e-9)
    held = "S02"
    rng = np.random.default_rng(1)
    noisy = [{k: v + (rng.normal(0, 0.5, v.shape) if s == held else 0.0) for k, v in c.items()}
             for c, s in zip(gd.curves, gd.table["subject"], strict=True)]
    gd2 = type(gd)(**{**gd.__dict__, "curves": noisy})
    pert = select_links(gd.table, gd2, plan, "g", **kw)
    for mode in ("rigid", "curves"):
        assert pert.folds[mode][held] == base.folds[mode][held]
    assert any(pert.folds[m][s] != base.folds[m][s] for m in ("rigid", "curves")
               for s in base.folds[m] if s != held)


def test_nominal_lengths_per_subject_and_limb() -> None:
    """Two arms of one person, of different lengths, get their own nominal lengths."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        ds = make_arm_reaches(4, 3, 2, seed=2)
    motions, trials = [], []
    for m, (_, row) in zip(ds.motions, ds.trials.iterrows(), strict=True):
        for limb, scale in (("R", 1.0), ("L", 1.1)):  # the "left" arm 10 % longer
            p = m.positions.copy()
            p = p[:, :1] + scale * (p - p[:, :1])  # every link scaled about the sternum
            motions.append(Motion(p, m.markers, times=m.times, name=f"{m.name}{limb}"))
            trials.append({**row.to_dict(), "trial": f"{row['trial']}{limb}", "limb": limb})
    two = MotionDataset(motions, pd.DataFrame(trials), ds.subjects)
    ts = MotionModel("upper-limb", formula=FORMULA).encode_training(two, progress=False)
    assert len(ts.subjects) == 2 * len(ds.subjects) and "limb" in ts.subjects
    for s in ds.subjects["subject"]:
        r = ts.nominal[(ts.subjects["subject"] == s).to_numpy()
                       & (ts.subjects["limb"] == "R").to_numpy()][0]
        left = ts.nominal[(ts.subjects["subject"] == s).to_numpy()
                          & (ts.subjects["limb"] == "L").to_numpy()][0]
        np.testing.assert_allclose(left / r, 1.1, rtol=1e-9)
    # without the column, the two arms pool into one median per subject
    pooled = MotionModel("upper-limb", formula=FORMULA).encode_training(
        MotionDataset(motions, pd.DataFrame(trials).drop(columns="limb"), ds.subjects),
        progress=False)
    assert len(pooled.subjects) == len(ds.subjects)


def test_known_lengths_replace_the_stature_regression(curves_model: MotionModel,
                                                      arms: MotionDataset) -> None:
    rigid = MotionModel("upper-limb", formula=FORMULA, shrinkage=0.0,
                        hand_curves="polar").fit(arms, progress=False)
    table = rigid.inputs_from_dataset(arms).iloc[:4]
    j = rigid.body_.links.index(("EJC", "WJC"))
    k = rigid.body_.links.index(("SJC", "EJC"))
    _, _, base = rigid.predict_positions(table, n_frames=7, backend="numpy")
    known = np.array([0.25, np.nan, 0.27, 0.26])  # NaN: unknown for that row
    pos, _, info = rigid.predict_positions(table, n_frames=7, backend="numpy",
                                           lengths={"WJC-EJC": known})
    got = info["link_lengths"][:, :, j]
    np.testing.assert_array_equal(got[[0, 2, 3]], np.repeat(known[[0, 2, 3], None], 7, 1))
    np.testing.assert_array_equal(got[1], base["link_lengths"][1, :, j])
    np.testing.assert_array_equal(info["link_lengths"][..., k], base["link_lengths"][..., k])
    mi = {m: i for i, m in enumerate(rigid.body_.markers)}
    d = np.linalg.norm(pos[:, :, mi["EJC"]] - pos[:, :, mi["WJC"]], axis=-1)
    np.testing.assert_allclose(d[0], 0.25, rtol=1e-9)
    # with ratio curves: known x ratio
    _, _, c0 = curves_model.predict_positions(table, n_frames=7, backend="numpy")
    _, _, c1 = curves_model.predict_positions(table, n_frames=7, backend="numpy",
                                              lengths={"EJC-WJC": 0.3})
    q = c1["link_lengths"][..., j] / c0["link_lengths"][..., j]  # known / nominal, per row
    np.testing.assert_allclose(q, np.broadcast_to(q[:, :1], q.shape), rtol=1e-12)
    lo, hi = next(iter(curves_model.ratio_range_.values()))["EJC-WJC.ratio"]
    r1 = c1["link_lengths"][..., j] / 0.3
    assert (r1 >= lo - 1e-15).all() and (r1 <= hi + 1e-15).all() and r1.max() > r1.min()
    with pytest.raises(PredictorError, match=r"unknown link.*'EJC-XYZ'.*links are"):
        rigid.predict_positions(table, lengths={"EJC-XYZ": 0.3})
    with pytest.raises(PredictorError, match=r"must be in \(0, 3.0\] m"):
        rigid.predict_positions(table, lengths={"EJC-WJC": 27.0})  # centimetres
    with pytest.raises(PredictorError, match="must be in"):
        rigid.predict_positions(table, lengths={"EJC-WJC": -0.2})
    with pytest.raises(PredictorError, match=r"shape \(4,\)"):
        rigid.predict_positions(table, lengths={"EJC-WJC": [0.2, 0.3]})


def test_scalar_predictions_are_bounded_by_the_training_range(arms: MotionDataset) -> None:
    """An extrapolating log-duration regression is clipped to the group's observed range."""
    model = MotionModel("upper-limb", formula=FORMULA, shrinkage=0.0,
                        hand_curves="polar").fit(arms, progress=False)
    gk = next(iter(model.submodels_))
    lo, hi = model.scalar_range_[gk]["log_duration"]
    obs = np.log(arms.trials["duration_s"]) if "duration_s" in arms.trials else None
    if obs is not None:
        assert lo == pytest.approx(float(obs.min())) and hi == pytest.approx(float(obs.max()))
    table = model.inputs_from_dataset(arms).iloc[:6].copy()
    table["stature_m"] = [2.45, 2.3, 2.45, 1.9, 1.7, 1.6]  # partly outside the training range
    sm = model.submodels_[gk][0]
    sm.scalar_coef[1, 0] *= 20  # a steep stature slope (alpha 0.01 in the issue's case)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        from motionreg.model.inputs import prepare
        rows = prepare(table, body=model.body_, layout=model.layout_,
                       bounds={b.column: b for b in model.body_.predictors},
                       ranges=model.ranges_)
        x = sm.reg.design_.transform_rows({v: rows.derived[v] for v in sm.reg.design_.variables},
                                          n_rows=len(table))
        raw = x @ sm.scalar_coef[:, 0]
        _, dur, info = model.predict_positions(table, n_frames=5, backend="numpy")
    np.testing.assert_allclose(np.log(dur), np.clip(raw, lo, hi), rtol=1e-12)
    np.testing.assert_array_equal(info["n_scalar_clipped"], (raw < lo) | (raw > hi))
    assert info["n_scalar_clipped"].sum() >= 2


def test_hand_curve_selection_is_nested(arms: MotionDataset) -> None:
    """Each fold's alphas come from its training subjects only: perturbing the held-out
    subject's curves changes nothing chosen inside its fold (but does change others)."""
    model = MotionModel("upper-limb", formula=FORMULA, hand_curves="polar")
    ts = model.encode_training(arms, progress=False)
    gd = next(iter(ts.groups.values()))
    kw = dict(body=ts.body, formula=FORMULA, n_basis=8, shrinkage="cv-each", robust="huber",
              unit="column")
    base = select_hand_curves(gd.table, gd.curves, gd.t, gd.paths, "g", **kw)
    held = "S01"
    rng = np.random.default_rng(0)
    noisy = [{k: v + (rng.normal(0, 0.5, v.shape) if s == held else 0.0) for k, v in c.items()}
             for c, s in zip(gd.curves, gd.table["subject"], strict=True)]
    pert = select_hand_curves(gd.table, noisy, gd.t, gd.paths, "g", **kw)
    for mode in ("polar", "plane"):
        assert pert.folds[mode][held] == base.folds[mode][held]
    # the perturbation is seen where it is training data
    assert any(pert.folds[m][s] != base.folds[m][s] for m in ("polar", "plane")
               for s in base.folds[m] if s != held)


def test_length_calibration_maps_measurements() -> None:
    rng = np.random.default_rng(3)
    tape = pd.DataFrame({"ua": rng.uniform(0.28, 0.36, 15), "fa": rng.uniform(0.22, 0.3, 15)})
    truth = pd.DataFrame({"EJC-SJC": -0.02 + 1.0 * tape["ua"], "EJC-WJC": 0.01 + 0.9 * tape["fa"]})
    cal = LengthCalibration({"EJC-SJC": "ua", "EJC-WJC": "fa"}).fit(tape, truth)
    out = cal.transform(tape)
    for k in truth:
        np.testing.assert_allclose(out[k], truth[k], atol=1e-12)
    assert cal.coef_["EJC-WJC"] == pytest.approx((0.01, 0.9))
    with pytest.raises(PredictorError, match="need at least 3"):
        LengthCalibration({"EJC-WJC": "fa"}).fit(tape.iloc[:2], truth.iloc[:2])
    with pytest.raises(PredictorError, match="no measurement column 'xx'"):
        LengthCalibration({"EJC-WJC": "xx"}).fit(tape, truth)


@pytest.mark.realdata
def test_issue_case_held_out_durations_are_bounded(ue_adl_dir: Path) -> None:
    """Issue 16's case on the real reaches: held-out ADL009's forward-left reaches, whose
    unbounded log-duration regression predicts about 0.3 ms (observed about 0.7 s), are
    predicted within the training range of their group, and counted. The case is in the
    lab frame (``heading="lab"``), where ADL009 sits facing the other way: turned to face
    forward (the loader's default) its inputs no longer extrapolate."""
    import motionreg
    from motionreg.datasets.ue_adl import moving_arm
    from motionreg.model.inputs import prepare

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        ds = moving_arm(motionreg.load_ue_adl(ue_adl_dir, progress=False, heading="lab"))
        held = (ds.trials["subject"] == "ADL009").to_numpy()
        model = MotionModel("upper-limb").fit(ds.subset(~held), progress=False)
        test = ds.subset(held & (ds.trials["task"] == "forward").to_numpy()
                         & (ds.trials["hand"] == "L").to_numpy())
        table = model.inputs_from_dataset(test)
        _, dur, info = model.predict_positions(table, n_frames=10, backend="numpy")
        # (ADL009's starts and targets lie outside the training range: start_y < 0)
        rows = prepare(table, body=model.body_, layout=model.layout_,
                       bounds={b.column: b for b in model.body_.predictors},
                       ranges=model.ranges_)
    gk = "forward|L"
    sm = model.submodels_[gk][0]
    x = sm.reg.design_.transform_rows({v: rows.derived[v] for v in sm.reg.design_.variables},
                                      n_rows=len(table))
    raw = np.exp(x @ sm.scalar_coef[:, 0])
    lo, hi = model.scalar_range_[gk]["log_duration"]
    train = ds.subset(~held).trials
    seen = train.loc[(train["task"] == "forward") & (train["hand"] == "L"), "duration_s"]
    assert (lo, hi) == pytest.approx((np.log(seen.min()), np.log(seen.max())))
    assert raw.min() < 0.01  # the unbounded regression's absurd durations (< 10 ms)
    assert (dur >= seen.min() * (1 - 1e-12)).all() and (dur <= seen.max() * (1 + 1e-12)).all()
    np.testing.assert_array_equal(info["n_scalar_clipped"], (raw < np.exp(lo)) | (raw > np.exp(hi)))
    obs = test.trials["duration_s"].to_numpy()
    assert np.median(np.abs(np.log(dur / obs))) < np.log(2)

"""Properties of the synthetic box-lift data set (motionreg.synth)."""

from __future__ import annotations

import itertools
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from motionreg import load_dataset
from motionreg.errors import SpecError
from motionreg.motion import MotionDataset
from motionreg.synth import (
    _HI,
    _LO,
    LINKS,
    MARKERS,
    PHASES,
    RIGID_PAIRS,
    SEGMENT_COLUMNS,
    body_parameters,
    clearances,
    forward_kinematics,
    make_box_lifts,
    write_box_lifts,
)
from motionreg.viz.sticks import contact_sheet, plot_radial_deviation, radial_deviation

EXPECTED_MARKERS = (
    "LBALL LANKLE LKNEE LHIP RBALL RANKLE RKNEE RHIP L5S1 C7T1 SUPERSTERNALE LSHOULDER "
    "LELBOW LWRIST LGRIP LHANDBACK RSHOULDER RELBOW RWRIST RGRIP RHANDBACK TRAGION NASION"
).split()


@pytest.fixture(scope="module")
def data() -> tuple[MotionDataset, MotionDataset]:
    out = make_box_lifts(3, 6, 2, seed=1, progress=False, return_truth=True,
                         outlier_fraction=0.02)
    assert isinstance(out, tuple)
    return out


def _idx(m: str) -> int:
    return MARKERS.index(m)


def test_layout_and_tables(data: tuple[MotionDataset, MotionDataset]) -> None:
    obs, truth = data
    assert list(MARKERS) == EXPECTED_MARKERS
    assert len(obs) == len(truth) == 3 * 6 * 2 * 4
    for col in ("trial", "subject", "phase", "target", "repeat", "shelf_x", "shelf_y",
                "shelf_z", "box_width_m"):
        assert col in obs.trials.columns
    assert set(obs.trials["phase"]) == set(PHASES)
    for col in ("subject", "stature_m", "age", "sex", "weight_kg"):
        assert col in obs.subjects.columns
    assert set(SEGMENT_COLUMNS) <= set(truth.subjects.columns)
    assert list(truth.trials["trial"]) == list(obs.trials["trial"])
    st = truth.subjects["stature_m"]
    assert st.between(1.50, 1.95).all() and truth.subjects["age"].between(20, 60).all()
    assert set(truth.subjects["sex"]) <= {"F", "M"}
    for m_obs, m_true in zip(obs, truth, strict=True):
        assert m_obs.markers == tuple(EXPECTED_MARKERS)
        assert m_obs.rate == 20.0 and m_obs.positions.shape == m_true.positions.shape


def test_segments_follow_stature(data: tuple[MotionDataset, MotionDataset]) -> None:
    subj = data[1].subjects
    # Drillis & Contini: shank 0.246 H, thigh 0.245 H, upper arm 0.186 H, forearm 0.146 H
    for col, frac in (("shank_m", 0.246), ("thigh_m", 0.245), ("upper_arm_m", 0.186),
                      ("forearm_m", 0.146)):
        ratio = subj[col] / subj["stature_m"]
        assert np.all(np.abs(ratio / frac - 1.0) < 0.15)


def test_rigid_links_and_fixed_foot(data: tuple[MotionDataset, MotionDataset]) -> None:
    truth = data[1]
    for subject, group in truth.trials.groupby("subject"):
        X = np.concatenate([truth[i].positions for i in group.index])
        for a, b in RIGID_PAIRS:
            d = np.linalg.norm(X[:, _idx(a)] - X[:, _idx(b)], axis=1)
            assert d.max() - d.min() < 1e-9, (subject, a, b)
    allX = np.concatenate([m.positions for m in truth])
    assert np.abs(allX[:, _idx("LBALL")]).max() < 1e-12
    assert allX[..., 2].min() > -1e-9  # nothing below the floor


def test_angles_generate_positions_within_limits(
    data: tuple[MotionDataset, MotionDataset],
) -> None:
    truth = data[1]
    body = body_parameters(truth.subjects).reshape(len(truth.subjects), -1)
    row_of = {s: i for i, s in enumerate(truth.subjects["subject"])}
    for (_, row), m in zip(truth.trials.iterrows(), truth, strict=True):
        q = m.metadata["joint_angles"]
        X = forward_kinematics(q, body[row_of[row["subject"]]])
        np.testing.assert_allclose(X, m.positions, atol=1e-12)
        assert np.all(q >= _LO - 1e-12) and np.all(q <= _HI + 1e-12)
    # knee and elbow flexion never negative: no hyperextension (left and right knee)
    allX = np.concatenate([m.positions for m in truth])
    lat = allX[:, _idx("RHIP")] - allX[:, _idx("LHIP")]
    lat /= np.linalg.norm(lat, axis=1, keepdims=True)
    for hip, knee, ankle in (("LHIP", "LKNEE", "LANKLE"), ("RHIP", "RKNEE", "RANKLE")):
        t = allX[:, _idx(hip)] - allX[:, _idx(knee)]
        s = allX[:, _idx(ankle)] - allX[:, _idx(knee)]
        # flexed knees point forward: (thigh x shank) along +lateral, or straight
        sign = np.sum(np.cross(t, s) * lat, axis=1)
        assert np.all(sign > -1e-3 * np.linalg.norm(t, axis=1) * np.linalg.norm(s, axis=1))


def test_hands_on_box_and_on_target(data: tuple[MotionDataset, MotionDataset]) -> None:
    truth = data[1]
    for (_, row), m in zip(truth.trials.iterrows(), truth, strict=True):
        if row["carrying"]:
            d = np.linalg.norm(m["LGRIP"] - m["RGRIP"], axis=1)
            np.testing.assert_allclose(d, row["box_width_m"], atol=1e-8)
        target = row[["shelf_x", "shelf_y", "shelf_z"]].to_numpy(float)
        if row["phase"] in ("to_shelf", "reach_back"):
            np.testing.assert_allclose(m["RGRIP"][-1], target, atol=1e-8)
        if row["phase"] in ("release_return", "return_with_box"):
            np.testing.assert_allclose(m["RGRIP"][0], target, atol=1e-8)


def test_phases_chain(data: tuple[MotionDataset, MotionDataset]) -> None:
    truth = data[1]
    tab = truth.trials
    for (_s, _t, _r), g in tab.groupby(["subject", "target", "repeat"]):
        order = [g.index[g["phase"] == p][0] for p in PHASES]
        for a, b in itertools.pairwise(order):
            np.testing.assert_allclose(truth[a].positions[-1], truth[b].positions[0],
                                       atol=1e-9)


def test_body_clearance(data: tuple[MotionDataset, MotionDataset]) -> None:
    allX = np.concatenate([m.positions for m in data[1]])
    cl = clearances(allX)
    assert cl["grip_spine"].min() > 0.10
    assert cl["grip_thigh"].min() > 0.05


def test_knee_bending_switch(data: tuple[MotionDataset, MotionDataset]) -> None:
    truth = data[1]
    tab = truth.table()
    knee: dict[bool, list[float]] = {True: [], False: []}
    for i in np.flatnonzero(tab["phase"] == "to_shelf"):
        below = bool(tab["shelf_z"].iloc[i] < tab["knee_threshold_m"].iloc[i])
        knee[below].append(float(truth[int(i)].metadata["joint_angles"][-1, 3]))
    assert knee[True] and knee[False]
    # an abrupt switch: every squat knee is far more bent than every stoop knee
    assert min(knee[True]) > max(knee[False]) + 0.4


def test_variability_and_curved_paths(data: tuple[MotionDataset, MotionDataset]) -> None:
    truth = data[1]
    tab = truth.trials
    dev = [radial_deviation(truth[int(i)]["RGRIP"]).max()
           for i in np.flatnonzero(tab["phase"] == "to_shelf")]
    assert np.median(dev) > 0.02  # hand paths curve (not straight lines)
    # repeats differ, but by centimetres, not decimetres
    spread = []
    for _, g in tab[tab["phase"] == "to_shelf"].groupby(["subject", "target"]):
        a, b = (truth[int(i)]["C7T1"] for i in g.index)
        n = min(len(a), len(b))
        ta, tb = np.linspace(0, 1, len(a)), np.linspace(0, 1, len(b))
        t = np.linspace(0, 1, n)
        ia = np.column_stack([np.interp(t, ta, a[:, k]) for k in range(3)])
        ib = np.column_stack([np.interp(t, tb, b[:, k]) for k in range(3)])
        spread.append(np.linalg.norm(ia - ib, axis=1).mean())
    assert 0.002 < np.median(spread) < 0.15


def test_durations_fitts_like(data: tuple[MotionDataset, MotionDataset]) -> None:
    truth = data[1]
    dur = np.array([m.duration for m in truth])
    dist = np.array([np.linalg.norm(m["RGRIP"][-1] - m["RGRIP"][0]) for m in truth])
    assert 0.6 < dur.mean() < 1.6
    assert np.corrcoef(dur, np.log1p(dist / 0.08))[0, 1] > 0.3


def test_observation_noise_and_gaps(data: tuple[MotionDataset, MotionDataset]) -> None:
    obs, truth = data
    res = np.concatenate([(o.positions - t.positions).ravel() for o, t in zip(obs, truth,
                                                                               strict=True)])
    ok = np.isfinite(res)
    assert 0.004 < np.std(res[ok]) < 0.006
    assert (~ok).sum() > 0
    assert truth.trials["outlier"].sum() >= 1
    clean = make_box_lifts(1, 2, 1, seed=3, noise_m=0.0, gap_fraction=0.0, progress=False,
                           return_truth=True)
    assert isinstance(clean, tuple)
    for o, t in zip(*clean, strict=True):
        assert o.allclose(t, atol=0.0)


def test_determinism() -> None:
    a = make_box_lifts(1, 2, 1, seed=5, progress=False)
    b = make_box_lifts(1, 2, 1, seed=5, progress=False)
    c = make_box_lifts(1, 2, 1, seed=6, progress=False)
    assert isinstance(a, MotionDataset) and isinstance(b, MotionDataset)
    assert isinstance(c, MotionDataset)
    assert all(x.allclose(y, atol=0.0) for x, y in zip(a, b, strict=True))
    pd.testing.assert_frame_equal(a.trials, b.trials)
    assert not all(x.allclose(y) for x, y in zip(a, c, strict=True) if x.n_frames == y.n_frames)


def test_bad_options() -> None:
    with pytest.raises(SpecError, match="n_subjects"):
        make_box_lifts(0)
    with pytest.raises(SpecError, match="noise_m"):
        make_box_lifts(1, 1, noise_m=-1.0)


def test_write_and_load_round_trip(tmp_path: Path) -> None:
    out = write_box_lifts(tmp_path / "lifts", n_subjects=1, n_targets=2, seed=2,
                          progress=False)
    back = load_dataset(out, progress=False)
    ref = make_box_lifts(1, 2, 1, seed=2, progress=False)
    assert isinstance(ref, MotionDataset)
    assert len(back) == len(ref)
    for x, y in zip(back, ref, strict=True):
        assert x.allclose(y, atol=1e-9)
    pd.testing.assert_frame_equal(back.trials[ref.trials.columns].reset_index(drop=True),
                                  ref.trials, check_dtype=False)
    pd.testing.assert_frame_equal(back.subjects, ref.subjects, check_dtype=False)


def test_radial_deviation_closed_form() -> None:
    rng = np.random.default_rng(0)
    s, e = rng.normal(size=3), rng.normal(size=3)
    off = np.cross(e - s, rng.normal(size=3))
    off /= np.linalg.norm(off)
    t = np.linspace(0, 1, 11)
    path = s + np.outer(t, e - s) + np.outer(np.sin(np.pi * t) * 0.1, off)
    np.testing.assert_allclose(radial_deviation(path), 0.1 * np.sin(np.pi * t), atol=1e-12)


def test_pictures(data: tuple[MotionDataset, MotionDataset], tmp_path: Path) -> None:
    truth = data[1]
    fig = contact_sheet(list(truth)[:4], LINKS, frames_per_motion=3, path=tmp_path / "s.png")
    assert len(fig.axes) == 4 and (tmp_path / "s.png").stat().st_size > 1000
    ax = plot_radial_deviation(list(truth)[:4], path=tmp_path / "r.png")
    assert len(ax.lines) == 4
    import matplotlib.pyplot as plt

    plt.close("all")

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
    STRATEGIES,
    body_parameters,
    centre_of_mass,
    clearances,
    forward_kinematics,
    make_box_lifts,
    strategy_of,
    support_margin,
    support_polygon,
    write_box_lifts,
)
from motionreg.viz.sticks import contact_sheet, plot_radial_deviation, radial_deviation

EXPECTED_MARKERS = (
    "LBALL LANKLE LKNEE LHIP RBALL RANKLE RKNEE RHIP L5S1 C7T1 SUPERSTERNALE LSHOULDER "
    "LELBOW LWRIST LGRIP LHANDBACK RSHOULDER RELBOW RWRIST RGRIP RHANDBACK TRAGION NASION"
).split()


@pytest.fixture(scope="module")
def floor() -> tuple[MotionDataset, MotionDataset]:
    """Ten people, the default 30 shelves (the lowest at the floor), noise-free."""
    out = make_box_lifts(10, 30, 1, seed=0, progress=False, return_truth=True, noise_m=0.0,
                         gap_fraction=0.0, outlier_fraction=0.0)
    assert isinstance(out, tuple)
    return out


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


def test_strategy_switch_is_abrupt_within_a_person(
    data: tuple[MotionDataset, MotionDataset],
) -> None:
    truth = data[1]
    tab = truth.table()
    sel = tab[tab["phase"] == "to_shelf"]
    for _subject, g in sel.groupby("subject"):
        g = g.drop_duplicates("target").sort_values("shelf_z")
        rank = g["strategy"].map(STRATEGIES.index).to_numpy()
        # lower shelves never get a shallower strategy than higher ones
        assert np.all(np.diff(rank) <= 0)
        knee = np.array([truth[int(i)].metadata["joint_angles"][-1, 3] for i in g.index])
        for k in np.flatnonzero(np.diff(rank) < 0):
            # each change of strategy is a jump of the knee, not a drift
            assert knee[k] > knee[k + 1] + 0.3


def test_strategy_preference_modulated_by_height_and_box() -> None:
    pref = np.linspace(-2.5, 2.5, 201)
    floor = strategy_of(pref, np.full(201, 0.05), 0.3)
    assert set(floor) == {0, 1, 2}  # at the floor people differ
    high = strategy_of(pref, np.full(201, 0.5), 0.3)
    assert set(high) == {0}  # above the knees everybody stoops
    wide = strategy_of(pref, np.full(201, 0.05), 0.5)
    assert np.all(wide <= floor) and np.any(wide < floor)  # a big box favours the stoop
    z = np.linspace(0.0, 0.6, 61)
    for p in (-1.0, 0.0, 1.0):  # each person: monotone, abrupt steps in height
        st = strategy_of(np.full(61, p), z, 0.3)
        assert np.all(np.diff(st) <= 0)


def _trunk_and_knee(X: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    mid = 0.5 * (X[:, _idx("LHIP")] + X[:, _idx("RHIP")])
    v = X[:, _idx("C7T1")] - mid
    trunk = np.degrees(np.arctan2(v[:, 1], v[:, 2]))
    knees = []
    for s in "LR":
        a = X[:, _idx(s + "HIP")] - X[:, _idx(s + "KNEE")]
        b = X[:, _idx(s + "ANKLE")] - X[:, _idx(s + "KNEE")]
        c = np.sum(a * b, 1) / np.linalg.norm(a, axis=1) / np.linalg.norm(b, axis=1)
        knees.append(180.0 - np.degrees(np.arccos(np.clip(c, -1, 1))))
    return trunk, 0.5 * (knees[0] + knees[1])


def test_floor_pickups_include_real_stoops_and_squats(
    floor: tuple[MotionDataset, MotionDataset],
) -> None:
    truth = floor[1]
    tab = truth.table()
    low = tab["target"] == tab.loc[tab["shelf_z"].idxmin(), "target"]
    found: dict[str, list[bool]] = {s: [] for s in STRATEGIES}
    for i in np.flatnonzero(low & (tab["phase"] == "reach_back")):
        X = truth[int(i)].positions
        trunk, knee = _trunk_and_knee(X)
        mid_z = 0.5 * (X[:, _idx("LHIP"), 2] + X[:, _idx("RHIP"), 2])
        strat = tab["strategy"].iloc[i]
        t, k, hip = trunk.max(), knee.max(), mid_z.min() / mid_z[0]
        if strat == "stoop":  # real stoops: trunk 80-100 deg, knees 10-40 deg
            assert 80.0 <= t <= 100.0 and 10.0 <= k <= 40.0 and hip > 0.85, (t, k, hip)
            found[strat].append(True)
        elif strat == "squat":  # real squats: knees 100-130 deg, hips to 0.55
            assert 100.0 <= k <= 130.0 and hip < 0.6 and 40.0 <= t <= 65.0, (t, k, hip)
            found[strat].append(hip < 0.58)
        else:  # in between
            assert 50.0 < k < 100.0 and 0.6 < hip < 0.9
            found[strat].append(True)
    for strat, ok in found.items():
        assert ok and np.mean(ok) >= 0.5, strat


def test_standing_postures_upright(data: tuple[MotionDataset, MotionDataset]) -> None:
    truth = data[1]
    tab = truth.trials
    for i in np.flatnonzero(tab["phase"].isin(["to_shelf", "reach_back"])):
        X = truth[int(i)].positions[:1]  # rest, with or without the box
        trunk, _ = _trunk_and_knee(X)
        mid = 0.5 * (X[0, _idx("LHIP")] + X[0, _idx("RHIP")])
        assert abs(trunk[0]) <= 5.0
        assert np.linalg.norm((X[0, _idx("C7T1")] - mid)[:2]) <= 0.05


def _box_ratio(tab: pd.DataFrame, i: int) -> float:
    return 2.0 / float(tab["weight_kg"].iloc[i]) if tab["carrying"].iloc[i] else 0.0


@pytest.mark.parametrize("which", ["data", "floor"])
def test_centre_of_mass_inside_the_feet_at_every_frame(
    which: str, request: pytest.FixtureRequest,
) -> None:
    truth = request.getfixturevalue(which)[1]
    tab = truth.table()
    worst = np.inf
    for i, m in enumerate(truth):
        com = centre_of_mass(m.positions, tab["sex"].iloc[i] == "M",
                             box_mass_ratio=_box_ratio(tab, i))
        worst = min(worst, float(support_margin(m.positions, com).min()))
    assert worst > 0.0


DE_LEVA = {  # segment: (proximal, distal, mass % F, M, centre % F, M), de Leva 1996 Table 4
    "trunk": ("C7T1", "MIDHIP", 42.57, 43.46, 41.51, 44.86),
    "upper_arm": ("SHOULDER", "ELBOW", 2.55, 2.71, 57.54, 57.72),
    "forearm": ("ELBOW", "WRIST", 1.38, 1.62, 45.59, 45.74),
    "thigh": ("HIP", "KNEE", 14.78, 14.16, 36.12, 40.95),
    "shank": ("KNEE", "ANKLE", 4.81, 4.33, 44.16, 44.59),
}


def test_centre_of_mass_against_segment_sum() -> None:
    rng = np.random.default_rng(4)
    X = rng.normal(size=(7, 23, 3))
    box = 0.03
    for male in (False, True):
        k = int(male)
        tot = np.zeros(3)
        msum = 0.0
        for x in range(7):
            P = {m: X[x, _idx(m)] for m in MARKERS}
            P["MIDHIP"] = 0.5 * (P["LHIP"] + P["RHIP"])
            tot_x, m_x = np.zeros(3), 0.0
            for a, b, mf, mm, cf, cmm in DE_LEVA.values():
                mass, cm = (mf, cf) if not male else (mm, cmm)
                sides = [""] if a == "C7T1" else ["L", "R"]
                for sd in sides:
                    pa = P[a] if a == "C7T1" else P[sd + a]
                    pb = P[b] if b == "MIDHIP" else P[sd + b]
                    tot_x += mass * (pa + cm / 100 * (pb - pa))
                    m_x += mass
            head = (6.68, 6.94)[k]
            tot_x += head * (P["TRAGION"] + 0.2 * (P["NASION"] - P["TRAGION"]))
            hand, foot = (0.56, 0.61)[k], (1.29, 1.37)[k]
            for sd in "LR":
                tot_x += hand * P[sd + "GRIP"]
                tot_x += foot * (P[sd + "ANKLE"] + 0.4 * (P[sd + "BALL"] - P[sd + "ANKLE"]))
            m_x += head + 2 * hand + 2 * foot
            assert abs(m_x - 100.0) < 0.02  # the table sums to the whole body
            tot_x += 100.0 * box * 0.5 * (P["LGRIP"] + P["RGRIP"])
            got = centre_of_mass(X[x], male, box_mass_ratio=box)
            np.testing.assert_allclose(got, tot_x / (m_x + 100.0 * box), atol=1e-12)
            tot += tot_x
            msum += m_x
        both = centre_of_mass(X, np.full(7, male), box_mass_ratio=np.full(7, box))
        assert both.shape == (7, 3)


def test_support_margin_against_convex_hull() -> None:
    from scipy.spatial import ConvexHull

    rng = np.random.default_rng(5)
    n = 300
    X = np.zeros((n, 23, 3))
    for k, (a, b) in enumerate((("LANKLE", "LBALL"), ("RANKLE", "RBALL"))):
        A = rng.normal(size=(n, 2)) * 0.1 + [0.2 * k, -0.1]
        ang = rng.uniform(-0.6, 0.6, n)
        X[:, _idx(a), :2] = A
        X[:, _idx(b), :2] = A + 0.13 * np.column_stack([np.sin(ang), np.cos(ang)])
    c = np.column_stack([rng.normal(size=(n, 2)) * 0.15, np.ones(n)])
    got = support_margin(X, c)
    V = support_polygon(X)
    for i in range(n):
        hull = ConvexHull(V[i])
        d = -(hull.equations[:, :2] @ c[i, :2] + hull.equations[:, 2])  # >= 0 inside
        if d.min() >= 0:
            assert got[i] == pytest.approx(d.min(), abs=1e-12)
        else:
            P = V[i][hull.vertices]
            dist = min(np.linalg.norm(c[i, :2] - p - np.clip(np.dot(c[i, :2] - p, q - p)
                                                             / np.dot(q - p, q - p), 0, 1)
                                      * (q - p))
                       for p, q in zip(P, np.roll(P, -1, axis=0), strict=True))
            assert -dist - 1e-12 <= got[i] < 0.0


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


def _pause_run(path: np.ndarray, k: int, rate: float) -> float:
    """Seconds of frame intervals next to frame ``k`` of ``path`` (frames, 3)
    in which it moves slower than 5 % of its peak speed (per-interval speeds),
    the measure of examples/synth_vs_real.py."""
    v = np.linalg.norm(np.diff(path, axis=0), axis=1) * rate
    slow = v < 0.05 * v.max()
    run = 0
    j = k - 1
    while j >= 0 and slow[j]:
        run, j = run + 1, j - 1
    j = k
    while j < len(slow) and slow[j]:
        run, j = run + 1, j + 1
    return run / rate


def test_timing_about_one_second_asymmetric(floor: tuple[MotionDataset, MotionDataset]) -> None:
    truth = floor[1]
    tab = truth.table()
    dur = np.array([m.duration for m in truth])
    assert 0.85 < dur.mean() < 1.15  # the paper: about 1 s a phase
    per_person = pd.Series(dur).groupby(tab["subject"]).mean()
    assert per_person.std() / per_person.mean() > 0.08  # people differ in speed
    peak_at = []
    for i in np.flatnonzero(tab["phase"].isin(["to_shelf", "reach_back"])):
        a = truth[int(i)]["RGRIP"]
        va = np.linalg.norm(np.diff(a, axis=0), axis=1)
        peak_at.append((np.argmax(va) + 0.5) / len(va))
    # asymmetric speed profiles: the peak is often well off the middle
    assert np.mean(np.abs(np.array(peak_at) - 0.5) > 0.1) > 0.3


@pytest.mark.parametrize("which", ["data", "floor"])
def test_no_stop_at_the_shelf(which: str, request: pytest.FixtureRequest) -> None:
    """Every passage through the shelf (the grasp, the release) of every lift:
    the hand slower than 5 % of its peak speed for at most 0.07 s (real
    pick-ups), the right grip and the grips' midpoint (the measure of
    docs/synth_vs_real.md), outlier motions included."""
    truth = request.getfixturevalue(which)[1]
    tab = truth.table()
    pauses = []
    for (_s, _t, _r), g in tab.groupby(["subject", "target", "repeat"]):
        for first, second in (("to_shelf", "release_return"), ("reach_back", "return_with_box")):
            a = truth[int(g.index[g["phase"] == first][0])]
            b = truth[int(g.index[g["phase"] == second][0])]
            for hand in (["RGRIP"], ["RGRIP", "LGRIP"]):
                pa = np.mean([a[m] for m in hand], axis=0)
                pb = np.mean([b[m] for m in hand], axis=0)
                pauses.append(_pause_run(np.concatenate([pa, pb[1:]]), len(pa) - 1, a.rate))
    assert len(pauses) == 2 * 2 * len(tab) // 4
    assert max(pauses) <= 0.07


def test_pause_measure_counts_slow_intervals() -> None:
    """The pause measure itself: a reversal through the shelf has none; a hand
    that waits three frame intervals there has 0.15 s."""
    t = np.linspace(-1.0, 1.0, 41)
    through = np.column_stack([t, np.zeros(41), np.abs(t)])
    assert _pause_run(through, 20, 20.0) == 0.0
    wait = np.concatenate([through[:21], np.repeat(through[20:21], 3, axis=0), through[21:]])
    assert _pause_run(wait, 21, 20.0) == pytest.approx(0.15)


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
    assert not a.subjects.equals(c.subjects)
    assert not np.allclose(a[0].positions[0], c[0].positions[0])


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

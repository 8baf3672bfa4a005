"""Preprocessing: onset/offset, time normalisation, gaps, low-pass, Kabsch, joint centres."""

from __future__ import annotations

import logging

import numpy as np
import pandas as pd
import pytest
from scipy.optimize import brentq
from scipy.spatial.transform import Rotation

from motionreg import Motion, MotionDataset
from motionreg.errors import InsufficientDataError, ShapeError, SpecError
from motionreg.preprocess import (
    add_joint_centres,
    apply_rigid,
    carry_from_static,
    carry_landmarks,
    cut_motion,
    fill_gaps,
    fill_gaps_dataset,
    find_gaps,
    joint_centre,
    kabsch,
    lowpass,
    motion_bounds,
    normalised_time,
    resample,
    speed,
)

RATE = 100.0


def _min_jerk_reach(
    rest: float = 0.5, duration: float = 1.0, distance: float = 0.4, noise: float = 0.0,
    seed: int = 0,
) -> tuple[Motion, float, float]:
    """A straight minimum-jerk reach with rest before and after, and its 3 % crossings."""
    n = round((2 * rest + duration) * RATE) + 1
    t = np.arange(n) / RATE
    tau = np.clip((t - rest) / duration, 0.0, 1.0)
    s = 10 * tau**3 - 15 * tau**4 + 6 * tau**5
    direction = np.array([0.3, 0.9, 0.2]) / np.linalg.norm([0.3, 0.9, 0.2])
    path = np.array([0.1, -0.2, 0.8]) + distance * s[:, None] * direction
    rng = np.random.default_rng(seed)
    path = path + noise * rng.standard_normal(path.shape)
    other = np.tile([0.0, 0.0, 1.0], (n, 1))
    m = Motion(np.stack([path, other], axis=1), ["FTP", "STRN"], rate=RATE)
    # speed profile 30 tau^2 (1 - tau)^2 D/T, peak 1.875 D/T
    tau_c = brentq(lambda x: 30 * x**2 * (1 - x) ** 2 - 0.03 * 1.875, 1e-6, 0.5)
    return m, rest + tau_c * duration, rest + (1 - tau_c) * duration


@pytest.mark.parametrize("noise", [0.0, 5e-5])
def test_onset_offset_min_jerk_within_a_frame(noise: float) -> None:
    m, t_on, t_off = _min_jerk_reach(noise=noise)
    start, stop = motion_bounds(m, "FTP", threshold=0.03)
    assert abs(m.times[start] - t_on) <= 1.0 / RATE
    assert abs(m.times[stop - 1] - t_off) <= 1.0 / RATE
    v = speed(m, "FTP")
    level = 0.03 * v.max()
    assert v[start] < level <= v[start + 1]  # the crossing, by the stated rule
    assert v[stop - 1] < level <= v[stop - 2]


def test_onset_robust_to_gaps_and_rest_fidget() -> None:
    m, t_on, t_off = _min_jerk_reach()
    pos = m.positions.copy()
    pos[70:74, 0] = np.nan  # gap during the movement
    pos[10:13, 0] = np.nan  # gap during the rest
    pos[20:23, 0, 0] += 0.004  # a small twitch at rest, before the onset
    g = m.replace(positions=pos)
    start, stop = motion_bounds(g, "FTP")
    assert abs(g.times[start] - t_on) <= 1.0 / RATE
    assert abs(g.times[stop - 1] - t_off) <= 1.0 / RATE


def test_cut_motion_keeps_real_time() -> None:
    m, _, _ = _min_jerk_reach(duration=0.8)
    cut = cut_motion(m, "FTP")
    start, stop = motion_bounds(m, "FTP")
    assert cut.n_frames == stop - start and cut.times[0] == 0.0
    assert cut.duration == pytest.approx(m.times[stop - 1] - m.times[start])
    assert cut.metadata["onset_frame"] == start and cut.metadata["offset_frame"] == stop - 1
    np.testing.assert_array_equal(cut.positions, m.positions[start:stop])


def test_bounds_refuse_motion_without_rest() -> None:
    m, _, _ = _min_jerk_reach()
    with pytest.raises(InsufficientDataError, match="before the peak"):
        motion_bounds(m.slice_frames(60, m.n_frames), "FTP")
    with pytest.raises(InsufficientDataError, match="after the peak"):
        motion_bounds(m.slice_frames(0, 140), "FTP")
    with pytest.raises(SpecError):
        motion_bounds(m, "FTP", threshold=1.5)


def test_normalised_time_and_resample() -> None:
    u = np.sort(np.random.default_rng(1).uniform(0.0, 1.0, 40))
    u[0], u[-1] = 0.0, 1.0
    t = 0.3 + 2.0 * u  # uneven frame times from 0.3 to 2.3 s
    pos = np.stack([np.stack([t, 2 * t, t**3], axis=1)] * 2, axis=1)
    m = Motion(pos, ["A", "B"], times=t)
    u = normalised_time(m)
    assert u[0] == 0.0 and u[-1] == 1.0 and np.all(np.diff(u) > 0)
    grid_pos, duration = resample(m, 11)
    assert duration == pytest.approx(2.0)
    tg = 0.3 + 2.0 * np.linspace(0, 1, 11)
    np.testing.assert_allclose(grid_pos[:, 1], np.stack([tg, 2 * tg, tg**3], axis=1), atol=1e-9)
    gappy = m.replace(positions=np.where(np.arange(40)[:, None, None] == 5, np.nan, pos))
    with pytest.raises(InsufficientDataError, match="gaps"):
        resample(gappy, 11)


def _cubic_motion(n: int = 200) -> tuple[Motion, np.ndarray]:
    t = np.arange(n) / RATE
    coef = np.random.default_rng(2).normal(size=(4, 2, 3))
    pos = coef[0] + coef[1] * t[:, None, None] + coef[2] * t[:, None, None] ** 2 + coef[3] * (
        t[:, None, None] ** 3
    )
    return Motion(pos, ["A", "B"], rate=RATE, name="cubic"), pos


def test_fill_gaps_exact_for_cubic() -> None:
    m, truth = _cubic_motion()
    pos = truth.copy()
    pos[20:30, 0] = np.nan  # 0.10 s: the limit, filled
    pos[100:103, 1, 2] = np.nan  # one coordinate missing counts as the marker missing
    pos[0:4, 1] = np.nan  # leading gap: extrapolated by the end polynomial
    g = m.replace(positions=pos)
    gaps = find_gaps(g)
    assert [(x.marker, x.start, x.stop) for x in gaps] == [("A", 20, 30), ("B", 0, 4),
                                                           ("B", 100, 103)]
    assert gaps[0].duration == pytest.approx(0.1)
    filled = fill_gaps(g, max_gap=0.1)
    np.testing.assert_allclose(filled.positions, truth, atol=1e-9)
    assert np.isnan(g.positions).any()  # input untouched


def test_fill_gaps_refuses_long_gap_with_marker_and_times() -> None:
    m, truth = _cubic_motion()
    pos = truth.copy()
    pos[50:70, 1] = np.nan  # 0.2 s
    with pytest.raises(InsufficientDataError) as info:
        fill_gaps(m.replace(positions=pos), max_gap=0.1)
    msg = str(info.value)
    assert "'B'" in msg and "0.200 s" in msg and "0.500-0.690 s" in msg
    # restricting to the other marker leaves B alone
    only_a = fill_gaps(m.replace(positions=pos), markers=["A"])
    assert np.isnan(only_a["B"][50:70]).all()


def test_fill_gaps_dataset_drops_and_logs(caplog: pytest.LogCaptureFixture) -> None:
    m, truth = _cubic_motion()
    short, long = truth.copy(), truth.copy()
    short[10:15, 0] = np.nan
    long[10:40, 0] = np.nan
    ds = MotionDataset(
        [m.replace(positions=short), m.replace(positions=long), m],
        pd.DataFrame({"trial": ["t1", "t2", "t3"], "subject": ["s1", "s2", "s1"]}),
    )
    with caplog.at_level(logging.INFO, logger="motionreg.preprocess"):
        kept, dropped = fill_gaps_dataset(ds, max_gap=0.1)
    assert list(kept.trials["trial"]) == ["t1", "t3"]
    assert list(kept.subjects["subject"]) == ["s1"]
    assert [d[0] for d in dropped] == ["t2"] and "'A'" in dropped[0][1]
    assert any("t2" in r.getMessage() and r.name == "motionreg.preprocess"
               and r.levelno == logging.INFO for r in caplog.records)
    assert any("dropped 1 of 3" in r.getMessage() and r.levelno == logging.WARNING
               for r in caplog.records)
    np.testing.assert_allclose(kept[0].positions, truth, atol=1e-9)


def test_lowpass_zero_lag_attenuates_high_keeps_low() -> None:
    t = np.arange(600) / RATE
    low = 0.05 * np.sin(2 * np.pi * 1.0 * t)
    high = 0.01 * np.sin(2 * np.pi * 20.0 * t)
    pos = np.zeros((t.size, 1, 3))
    pos[:, 0, 0] = low + high
    pos[:, 0, 1] = low
    out = lowpass(Motion(pos, ["A"], rate=RATE), 6.0, order=4).positions[:, 0]
    mid = slice(100, 500)
    resid_high = out[mid, 0] - low[mid]
    assert np.abs(resid_high).max() < 1e-3 * 0.01 * 100  # 20 Hz: below 1 % of its amplitude
    np.testing.assert_allclose(out[mid, 1], low[mid], atol=0.005 * 0.05)  # 1 Hz kept
    lags = np.arange(-20, 21)
    xc = [np.dot(out[100 + k:500 + k, 1], low[100:500]) for k in lags]
    assert lags[int(np.argmax(xc))] == 0


def test_lowpass_refuses_gaps_and_bad_cutoff() -> None:
    pos = np.zeros((100, 1, 3))
    pos[3, 0] = np.nan
    with pytest.raises(InsufficientDataError, match="gaps"):
        lowpass(Motion(pos, ["A"], rate=RATE), 5.0)
    with pytest.raises(SpecError, match="Nyquist"):
        lowpass(Motion(np.zeros((100, 1, 3)), ["A"], rate=RATE), 60.0)


def _random_frames(n_frames: int, seed: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    ref = rng.normal(scale=0.05, size=(4, 3))
    rot = Rotation.random(n_frames, random_state=seed).as_matrix()
    tr = rng.normal(size=(n_frames, 3))
    return ref, rot, tr


def test_kabsch_recovers_known_transforms_exactly() -> None:
    ref, rot, tr = _random_frames(200, 3)
    moving = np.einsum("fij,kj->fki", rot, ref) + tr[:, None, :]
    r_est, t_est = kabsch(ref, moving)
    np.testing.assert_allclose(r_est, rot, atol=1e-10)
    np.testing.assert_allclose(t_est, tr, atol=1e-10)
    np.testing.assert_allclose(apply_rigid(r_est, t_est, ref), moving, atol=1e-10)


def test_kabsch_with_noise_matches_scipy_align_vectors() -> None:
    ref, rot, tr = _random_frames(30, 4)
    rng = np.random.default_rng(5)
    moving = np.einsum("fij,kj->fki", rot, ref) + tr[:, None, :]
    moving = moving + rng.normal(scale=1e-3, size=moving.shape)
    r_est, _ = kabsch(ref, moving)
    for f in range(30):
        a = moving[f] - moving[f].mean(0)
        b = ref - ref.mean(0)
        r_ref, _ = Rotation.align_vectors(a, b)
        np.testing.assert_allclose(r_est[f], r_ref.as_matrix(), atol=1e-9)
    angle = Rotation.from_matrix(np.einsum("fji,fjk->fik", r_est, rot)).magnitude()
    assert angle.max() < 0.05  # close to the truth (1 mm noise on a 5 cm cluster)


def test_kabsch_reflection_gives_proper_rotation() -> None:
    ref, _, _ = _random_frames(1, 6)
    mirrored = ref * np.array([-1.0, 1.0, 1.0])  # a reflection, not a rotation
    r_est, t_est = kabsch(ref, mirrored[None])
    assert np.linalg.det(r_est[0]) == pytest.approx(1.0)
    b = ref - ref.mean(0)
    r_ref, _ = Rotation.align_vectors(mirrored - mirrored.mean(0), b)
    np.testing.assert_allclose(r_est[0], r_ref.as_matrix(), atol=1e-9)
    # plain SVD without the correction would give the reflection, which fits exactly
    fitted = apply_rigid(r_est, t_est, ref)[0]
    assert np.abs(fitted - mirrored).max() > 1e-3


def test_kabsch_missing_markers() -> None:
    ref, rot, tr = _random_frames(10, 7)
    moving = np.einsum("fij,kj->fki", rot, ref) + tr[:, None, :]
    moving[2, 1] = np.nan  # 3 of 4 visible: still exact
    moving[5, :2] = np.nan  # 2 of 4 visible: NaN
    r_est, t_est = kabsch(ref, moving)
    np.testing.assert_allclose(r_est[2], rot[2], atol=1e-10)
    assert np.isnan(r_est[5]).all() and np.isnan(t_est[5]).all()
    assert np.isfinite(np.delete(r_est, 5, axis=0)).all()
    with pytest.raises(ShapeError):
        kabsch(ref, moving[:, :3])


def test_carry_landmarks_through_cluster() -> None:
    ref, rot, tr = _random_frames(50, 8)
    landmarks = np.array([[0.1, 0.0, -0.02], [0.0, 0.2, 0.05]])
    moving = np.einsum("fij,kj->fki", rot, ref) + tr[:, None, :]
    carried = carry_landmarks(ref, landmarks, moving)
    expected = np.einsum("fij,kj->fki", rot, landmarks) + tr[:, None, :]
    np.testing.assert_allclose(carried, expected, atol=1e-10)
    # the Motion-level helper with a static trial
    static = Motion(np.repeat(np.concatenate([ref, landmarks])[None], 5, axis=0),
                    ["C1", "C2", "C3", "C4", "L1", "L2"], rate=RATE)
    motion = Motion(moving, ["C1", "C2", "C3", "C4"], rate=RATE)
    got = carry_from_static(motion, static, ["C1", "C2", "C3", "C4"], ["L1", "L2"])
    np.testing.assert_allclose(got, expected, atol=1e-10)


def test_joint_centres() -> None:
    rng = np.random.default_rng(9)
    a, b = rng.normal(size=(2, 20, 3))
    np.testing.assert_allclose(joint_centre(a, b), (a + b) / 2)
    np.testing.assert_allclose(joint_centre(a, b, 0.25), a + 0.25 * (b - a))
    m = Motion(np.stack([a, b], axis=1), ["LEP", "MEP"], rate=RATE)
    out = add_joint_centres(m, {"EJC": ("LEP", "MEP"), "Q": ("LEP", "MEP", 1.0)})
    assert out.markers == ("LEP", "MEP", "EJC", "Q")
    np.testing.assert_allclose(out["EJC"], (a + b) / 2)
    np.testing.assert_allclose(out["Q"], b)


def test_match_offset_recovers_a_scaled_noisy_excerpt() -> None:
    from motionreg.errors import ShapeError
    from motionreg.preprocess import match_offset

    rng = np.random.default_rng(0)
    t = np.arange(300.0)
    signal = np.exp(-0.5 * ((t - 140) / 25) ** 2) + 0.3 * np.exp(-0.5 * ((t - 200) / 8) ** 2)
    for start in (0, 37, 90, 180):
        tpl = 19.7 * signal[start:start + 120] + rng.normal(0, 0.05, 120)
        k, scale, rms = match_offset(signal, tpl)
        assert k == start and scale == pytest.approx(19.7, rel=0.02) and rms < 0.01
    with pytest.raises(ShapeError, match="no longer than"):
        match_offset(signal[:10], signal)
    with pytest.raises(ShapeError, match="finite"):
        match_offset(np.r_[signal, np.nan], signal[:5])

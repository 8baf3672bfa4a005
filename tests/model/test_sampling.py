"""MotionModel.sample: coherent draws of whole coefficient vectors, exact constraints."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from motionreg.errors import PredictorError
from motionreg.model import MotionModel, Partition
from motionreg.model.sampling import (
    BLOCK,
    band_coverage,
    covariance_roots,
    draw_coefficients,
    sample_positions,
)
from motionreg.synth import make_box_lifts


@pytest.fixture(scope="module")
def fitted() -> tuple[MotionModel, object]:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        data = make_box_lifts(5, 3, seed=2, progress=False)
        model = MotionModel("box-lift-23", shrinkage=0.0, hand_curves="polar").fit(
            data, progress=False)
    return model, model.inputs_from_dataset(data).iloc[[0, 1, 2, 3, 7]].reset_index(drop=True)


def test_every_sample_meets_its_endpoints_and_segment_lengths(fitted):
    model, rows = fitted
    s = model.sample(rows, 12, seed=3, n_frames=25, backend="numpy")
    mean = model.predict_positions(rows, n_frames=25, backend="numpy")[0]
    mk = s.markers
    hand = mk.index(model.body_.primary)
    start = rows[["start_x", "start_y", "start_z"]].to_numpy()
    target = rows[["target_x", "target_y", "target_z"]].to_numpy()
    assert np.abs(s.positions[:, :, 0, hand] - start[:, None]).max() < 1e-12
    assert np.abs(s.positions[:, :, -1, hand] - target[:, None]).max() < 1e-12
    n_links = 0
    for chain in model.body_.chains:
        for a, b in chain.links:
            ia, ib = mk.index(a), mk.index(b)
            got = np.linalg.norm(s.positions[..., ia, :] - s.positions[..., ib, :], axis=-1)
            want = np.linalg.norm(mean[..., ia, :] - mean[..., ib, :], axis=-1)
            ok = np.isfinite(want)
            # every frame of every sample keeps the row's predicted link length
            assert np.abs(got - want[:, None])[np.broadcast_to(ok[:, None], got.shape)].max() \
                < 1e-9, (a, b)
            n_links += 1
    assert n_links >= 10
    # and the samples do vary (the hand's mid-path, the elbows)
    assert s.positions[:, :, 12].std(axis=1).max() > 0.01


def test_scale_zero_is_the_mean_prediction_and_compiled_equals_numpy(fitted):
    model, rows = fitted
    mean = model.predict_positions(rows, n_frames=20, backend="numpy")[0]
    s0 = model.sample(rows, 3, seed=0, n_frames=20, scale=0.0, backend="numpy")
    assert np.allclose(s0.positions, mean[:, None], rtol=0, atol=1e-12, equal_nan=True)
    a = model.sample(rows, 4, seed=5, n_frames=20, backend="numpy")
    b = model.sample(rows, 4, seed=5, n_frames=20, backend="numba")
    assert np.allclose(a.positions, b.positions, rtol=0, atol=1e-9, equal_nan=True)


def test_seeded_and_independent_of_the_other_rows(fitted):
    model, rows = fitted
    a = model.sample(rows, 6, seed=11, n_frames=15, backend="numpy")
    b = model.sample(rows, 6, seed=11, n_frames=15, backend="numpy")
    c = model.sample(rows.iloc[:2], 6, seed=11, n_frames=15, backend="numpy")
    d = model.sample(rows, 6, seed=12, n_frames=15, backend="numpy")
    assert np.array_equal(a.positions, b.positions, equal_nan=True)
    # the first rows draw from the same stream whatever follows them (within a block)
    assert np.array_equal(a.positions[:2], c.positions, equal_nan=True)
    assert not np.allclose(a.positions, d.positions, equal_nan=True)
    assert 6 * len(rows) <= BLOCK


def test_draws_have_the_fitted_covariance_jointly_over_all_curves(fitted):
    model, rows = fitted
    reg = model.submodels_["to_shelf"][0].reg
    a, c = covariance_roots(reg)
    x = reg.design_.transform_rows({v: rows[v].to_numpy()[:1] for v in reg.design_.variables})
    h = float(x[0] @ reg.xtx_inv_ @ x[0])
    want = reg.residual_cov_ + h * reg.coef_cov_factor_  # the regression's own matrices
    rng = np.random.default_rng(0)
    n = 40_000
    d = draw_coefficients(reg, np.repeat(x, n, axis=0),
                          rng.standard_normal((n, a.shape[0] + c.shape[0])))
    emp = d.T @ d / n
    sd = np.sqrt(np.diag(want))
    keep = sd > 1e-8 * sd.max()
    corr_emp = emp[np.ix_(keep, keep)] / np.outer(sd[keep], sd[keep])
    corr_want = want[np.ix_(keep, keep)] / np.outer(sd[keep], sd[keep])
    # the correlations across curves (off the per-curve blocks) are reproduced: a person,
    # not independent noise per curve
    assert np.abs(corr_emp - corr_want).max() < 0.05
    block = np.zeros(want.shape, dtype=bool)
    for sl in reg.coef_slices_:
        block[sl, sl] = True
    assert np.abs(corr_want[~block[np.ix_(keep, keep)]]).max() > 0.3  # curves correlate
    # scale multiplies the deviations (the covariance by its square)
    z = rng.standard_normal((10, a.shape[0] + c.shape[0]))
    x10 = np.repeat(x, 10, axis=0)
    assert np.allclose(draw_coefficients(reg, x10, z, scale=2.0),
                       2 * draw_coefficients(reg, x10, z), rtol=1e-12, atol=0)


def test_band_coverage_of_a_known_law():
    rng = np.random.default_rng(4)
    s = rng.normal(size=(300, 500, 2, 1, 3)) * [1.0, 2.0, 0.5]
    obs = rng.normal(size=(300, 2, 1, 3)) * [1.0, 2.0, 0.5]
    cov, cnt = band_coverage(s, obs, level=0.8)
    assert np.all(np.abs(cov - 0.8) < 0.04) and cnt.tolist() == [600]
    cov2, _ = band_coverage(s, obs * 3, level=0.8)  # observed wider than the samples
    assert cov2[0] < 0.4
    fixed = np.zeros((1, 5, 2, 1, 3))
    assert np.isnan(band_coverage(fixed, np.zeros((1, 2, 1, 3)))[0][0])  # constrained


def test_bad_input_is_refused(fitted):
    model, rows = fitted
    for bad in (0, -1, 2.5, True):
        with pytest.raises(PredictorError, match=r"n .samples per row"):
            model.sample(rows, bad)
    with pytest.raises(PredictorError, match="scale"):
        model.sample(rows, 2, scale=float("nan"))
    with pytest.raises(PredictorError, match="seed"):
        sample_positions(model, rows, 2, seed=-3)
    local = MotionModel("box-lift-23", local=Partition("target_z", (1.0,)))
    local.__dict__.update({k: v for k, v in model.__dict__.items() if k.endswith("_")})
    with pytest.raises(PredictorError, match="global model"):
        local.sample(rows, 2)


def test_real_reaches_samples_keep_their_ends_and_arm_lengths(ue_adl_dir):
    """UE-ADL (4 subjects): samples of a held-out subject's reach keep start, target, lengths."""
    import motionreg
    from motionreg.datasets.ue_adl import moving_arm

    ds = moving_arm(motionreg.load_ue_adl(ue_adl_dir, subjects=["ADL001", "ADL002", "ADL003",
                                                                "ADL004"], progress=False))
    subj = ds.table()["subject"].to_numpy()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        model = MotionModel("upper-limb").fit(ds.subset(subj != "ADL004"), progress=False)
    rows = model.inputs_from_dataset(ds.subset(subj == "ADL004")).iloc[:3]
    s = model.sample(rows, 30, seed=0, n_frames=30, backend="numpy")
    mean = model.predict_positions(rows, n_frames=30, backend="numpy")[0]
    mk = s.markers
    hand = mk.index(model.body_.primary)
    for end, frame in (("start", 0), ("target", -1)):
        want = rows[[f"{end}_x", f"{end}_y", f"{end}_z"]].to_numpy()[:, None]
        assert np.abs(s.positions[:, :, frame, hand] - want).max() < 1e-12
    for chain in model.body_.chains:
        for a, b in chain.links:
            ia, ib = mk.index(a), mk.index(b)
            got = np.linalg.norm(s.positions[..., ia, :] - s.positions[..., ib, :], axis=-1)
            want = np.linalg.norm(mean[..., ia, :] - mean[..., ib, :], axis=-1)[:, None]
            assert np.abs(got - want).max() < 1e-9
    assert s.positions[:, :, 15, mk.index("EJC")].std(axis=1).max() > 0.005  # the elbow varies


def test_sample_viewer_of_real_samples(fitted, tmp_path):
    from motionreg.viz import write_sample_viewer

    model, rows = fitted
    s = model.sample(rows.iloc[:1], 5, seed=0, n_frames=12, backend="numpy")
    mean = model.predict_positions(rows.iloc[:1], n_frames=12, backend="numpy")[0][0]
    page = write_sample_viewer(s, tmp_path / "b.html", mean=mean, links=model.body_.links)
    text = page.read_text()
    assert text.count('"label":"sample ') == 5 and '"label":"mean"' in text
    with pytest.raises(Exception, match="row 3 is out of range"):
        write_sample_viewer(s, tmp_path / "c.html", row=3)


def test_samples_with_known_lengths_keep_them(fitted):
    """lengths= (a scalar for every row, or one value per row): every frame of every sample
    has exactly the given length for those links, and the others as predicted."""
    model, rows = fitted
    mk = model.body_.markers
    links = [(a, b) for chain in model.body_.chains for a, b in chain.links]
    a, b = links[0]
    c, d = links[1]
    key_ab, key_cd = "-".join(sorted((a, b))), "-".join(sorted((c, d)))
    mean = model.predict_positions(rows, n_frames=15, backend="numpy")[0]
    base = np.linalg.norm(mean[..., mk.index(a), :] - mean[..., mk.index(b), :], axis=-1)
    per_row = 1.05 * np.nanmedian(base, axis=1)
    s = model.sample(rows, 6, seed=1, n_frames=15, backend="numpy",
                     lengths={key_ab: per_row, key_cd: 0.3})
    got = np.linalg.norm(s.positions[..., mk.index(a), :] - s.positions[..., mk.index(b), :],
                         axis=-1)
    assert np.abs(got - per_row[:, None, None]).max() < 1e-9
    got_cd = np.linalg.norm(s.positions[..., mk.index(c), :] - s.positions[..., mk.index(d), :],
                            axis=-1)
    assert np.abs(got_cd - 0.3).max() < 1e-9
    with pytest.raises(PredictorError, match="one value per row"):
        model.sample(rows, 2, seed=1, n_frames=5, backend="numpy", lengths={key_ab: [0.3, 0.3]})

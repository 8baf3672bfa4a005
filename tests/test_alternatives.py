"""Tests of motionreg.alternatives: each alternative's defining property, scored by evaluate."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from conftest import shared_path
from helpers.arm_data import make_arm_reaches
from motionreg import alternatives as alt
from motionreg.errors import NotFittedError, SpecError
from motionreg.evaluate import EvaluationResult, evaluate_fitted, fit_and_evaluate
from motionreg.model import KernelLocal, MotionModel
from motionreg.motion import MotionDataset

BODY = "upper-limb"


@pytest.fixture(scope="module")
def reaches() -> MotionDataset:
    return make_arm_reaches(5, 4, 2, rate=40.0, seed=5, noise=0.001)


def _with_subject_styles(ds: MotionDataset, amplitude: float, seed: int) -> MotionDataset:
    """Add to every motion of a subject the same mid-motion detour (a rigid translation
    ``amplitude * sin(pi t)^2`` in a random direction per subject): links stay rigid and the
    endpoints stay put, and nothing the model knows (stature, start, target) predicts it."""
    rng = np.random.default_rng(seed)
    subj = ds.trials["subject"].to_numpy()
    dirs = {s: rng.normal(size=3) for s in pd.unique(subj)}
    out = []
    for s, m in zip(subj, ds.motions, strict=True):
        t = np.linspace(0, 1, m.n_frames)
        d = dirs[s] / np.linalg.norm(dirs[s])
        shift = amplitude * np.sin(np.pi * t)[:, None] ** 2 * d
        out.append(m.replace(positions=m.positions + shift[:, None, :]))
    return MotionDataset(out, ds.trials, ds.subjects)


@pytest.fixture(scope="module")
def styled(reaches: MotionDataset) -> MotionDataset:
    return _with_subject_styles(reaches, 0.04, seed=9)


@pytest.fixture(scope="module")
def same(styled: MotionDataset) -> dict[str, EvaluationResult]:
    reaches = styled
    makers = {
        "model": lambda: MotionModel(BODY),
        "cartesian": lambda: alt.CartesianModel(BODY),
        "fk": lambda: alt.SegmentDirectionModel(BODY),
        "nn": lambda: alt.NearestNeighbourModel(BODY),
        "mean": lambda: alt.mean_shape_model(BODY),
        "oracle": lambda: alt.oracle_model(BODY, reaches),
    }
    return {k: fit_and_evaluate(f, reaches, progress=False, method=k) for k, f in makers.items()}


# ------------------------------------------------------------------ minimum jerk
def test_minimum_jerk_closed_form() -> None:
    rng = np.random.default_rng(0)
    s, e = rng.normal(size=(4, 3)), rng.normal(size=(4, 3))
    t = np.linspace(0, 1, 201)
    p = alt.minimum_jerk(s, e, t)
    np.testing.assert_allclose(p[:, 0], s, atol=1e-15)
    np.testing.assert_allclose(p[:, -1], e, atol=1e-15)
    np.testing.assert_allclose(p[:, 100], (s + e) / 2, atol=1e-15)  # symmetric profile
    # on the straight line, monotone progress, zero velocity and acceleration at the ends
    lam = ((p - s[:, None]) * (e - s)[:, None]).sum(-1) / ((e - s) ** 2).sum(-1)[:, None]
    np.testing.assert_allclose(p, s[:, None] + lam[..., None] * (e - s)[:, None], atol=1e-12)
    assert (np.diff(lam, axis=1) >= 0).all()
    # the progress is Flash & Hogan's closed form, the same for every reach
    np.testing.assert_allclose(lam, np.broadcast_to(10 * t**3 - 15 * t**4 + 6 * t**5,
                                                    lam.shape), atol=1e-12)
    dt = t[1] - t[0]
    v = np.gradient(lam, dt, axis=1)
    assert np.abs(v[:, 0]).max() < 1e-3 and v[:, 100] == pytest.approx(1.875, rel=1e-3)


def test_minimum_jerk_model_predicts_only_the_hand(reaches: MotionDataset) -> None:
    with pytest.raises(NotFittedError):
        alt.MinimumJerkModel(BODY).predict_positions(pd.DataFrame())
    r = fit_and_evaluate(lambda: alt.MinimumJerkModel(BODY), reaches, progress=False)
    assert list(r.summary.index) == ["FTP", "all"]
    assert r.endpoint_error_max_m <= 1e-12
    assert np.isnan(r.link_length_error_max_m)


# ------------------------------------------------------------------ constraint violations
def test_violations_are_reported(same: dict[str, EvaluationResult]) -> None:
    for k in ("model", "nn", "mean", "oracle"):
        assert same[k].endpoint_error_max_m <= 1e-9, k
        assert same[k].link_length_error_max_m <= 1e-9, k
    # Cartesian: nothing keeps links rigid or the hand on its endpoints
    assert same["cartesian"].link_length_error_max_m > 1e-4
    assert same["cartesian"].extra["link_length_reference"] == "subject_nominal"
    assert same["cartesian"].extra["link_length_spread_max_m"] > 1e-4
    assert same["cartesian"].endpoint_error_max_m > 1e-5
    # FK: exact links, but the fingertip misses
    assert same["fk"].link_length_error_max_m <= 1e-9
    assert same["fk"].extra["link_length_reference"] == "model"
    assert same["fk"].endpoint_error_max_m > 1e-3


def test_oracle_floor_on_same_data(same: dict[str, EvaluationResult]) -> None:
    """Per-subject styles that stature cannot explain: the indicator model fits them better.

    The model (stature, start, target) and the indicator model are not nested,
    so this holds by construction of the data (each subject has its own arm
    style), not for every data set.
    """
    for marker in ("STRN", "SJC", "EJC", "WJC", "FTP", "all"):
        assert same["oracle"].median(marker) < same["model"].median(marker), marker
        assert same["model"].median(marker) <= same["mean"].median(marker) * 1.05, marker


def test_oracle_formula() -> None:
    ds = make_arm_reaches(3, 2, 1, seed=1)
    assert alt.oracle_formula(ds, BODY) == "C(subject) + C(target)"
    no_target = MotionDataset(ds.motions, ds.trials.drop(columns=["target"]), ds.subjects)
    assert alt.oracle_formula(no_target, BODY) == "C(subject)"


# ------------------------------------------------------------------ nearest neighbour
def test_nearest_neighbour_retrieves_itself_on_training_inputs(
        styled: MotionDataset, same: dict[str, EvaluationResult]) -> None:
    m = alt.NearestNeighbourModel(BODY).fit(styled, progress=False)
    m.predict_positions(m.inputs_from_dataset(styled), n_frames=20)
    np.testing.assert_array_equal(m.last_neighbours_, np.arange(len(styled)))
    # decoding its own curves: only the B-spline approximation is lost
    assert same["nn"].median("FTP") < same["mean"].median("FTP")
    assert same["nn"].median("FTP") < 5e-3


def test_nearest_neighbour_retargets_to_new_endpoints(reaches: MotionDataset) -> None:
    m = alt.NearestNeighbourModel(BODY).fit(reaches, progress=False)
    tab = m.inputs_from_dataset(reaches.subset([0, 1]))
    tab["target_x"] += 0.03
    tab["target_z"] -= 0.02
    pos, _, _ = m.predict_positions(tab, n_frames=30)
    tgt = tab[["target_x", "target_y", "target_z"]].to_numpy()
    np.testing.assert_allclose(pos[:, -1, m.body_.markers.index("FTP")], tgt, atol=1e-9)
    with pytest.raises(SpecError):
        alt.NearestNeighbourModel(BODY, local=KernelLocal()).fit(reaches, progress=False)


# ------------------------------------------------------------------ Cartesian, FK
def test_cartesian_and_fk_reproduce_exact_data() -> None:
    """Noise-free, one subject: both regressions fit their own curves closely."""
    ds = make_arm_reaches(3, 3, 2, rate=40.0, seed=2, noise=0.0)
    for cls in (alt.CartesianModel, alt.SegmentDirectionModel):
        m = cls(BODY, formula="C(subject) + C(target)", robust=None, shrinkage=0.0).fit(
            ds, progress=False)
        r = evaluate_fitted(m, ds)
        assert r.median("FTP") < 0.02, cls.__name__
    with pytest.raises(NotFittedError):
        alt.CartesianModel(BODY).predict_positions(pd.DataFrame())


def test_mean_shape_is_intercept_only(reaches: MotionDataset) -> None:
    m = alt.mean_shape_model(BODY).fit(reaches, progress=False)
    design = m.submodels_["forward|R"][0].reg.design_
    x = design.transform(m.inputs_from_dataset(reaches).assign(
        start_x=0.0, start_y=0.0, start_z=0.0, target_x=0.0, target_y=0.0, target_z=0.0))
    np.testing.assert_array_equal(x, np.ones((len(reaches), 1)))


# ------------------------------------------------------------------ real data
def test_minimum_jerk_on_ue_adl_matches_the_data_readme() -> None:
    """data/README.md: a straight minimum-jerk line misses the fingertip by about 3.5 cm."""
    import motionreg
    from motionreg.datasets.ue_adl import moving_arm

    path = shared_path("ue_adl")
    ds = moving_arm(motionreg.load_ue_adl(path, subjects=["ADL001", "ADL002", "ADL003"],
                                    progress=False))
    r = fit_and_evaluate(lambda: alt.MinimumJerkModel(BODY), ds, progress=False)
    assert 0.025 < r.median("FTP") < 0.045

"""MotionModel's hand curves: "plane" (offset components) against "polar" (the paper's)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from helpers.arm_data import make_arm_reaches
from motionreg import MotionDataset, trajectory
from motionreg.errors import PredictorError
from motionreg.model import MotionModel

FORMULA = "stature_m + target_x + target_y + target_z"


@pytest.fixture(scope="module")
def arms() -> MotionDataset:
    return make_arm_reaches(n_subjects=8, n_targets=5, n_reps=2, seed=3)


def _smooth_paths(rng: np.random.Generator, n: int, n_t: int) -> np.ndarray:
    t = np.linspace(0.0, 1.0, n_t)
    s = rng.normal(size=(n, 1, 3))
    e = s + rng.normal(size=(n, 1, 3))
    bump = np.sin(np.pi * t)[None, :, None] * rng.normal(scale=0.3, size=(n, 1, 3))
    wiggle = np.sin(2 * np.pi * t)[None, :, None] * rng.normal(scale=0.1, size=(n, 1, 3))
    prog = (10 * t**3 - 15 * t**4 + 6 * t**5)[None, :, None]
    return np.asarray(s + (e - s) * prog + bump + wiggle)


def test_plane_components_decode_to_the_same_path() -> None:
    """(v, hypot(x1, x2), x1, x2) with x = r (cos, sin) is the polar path, to rounding."""
    rng = np.random.default_rng(0)
    paths = _smooth_paths(rng, 20, 60)
    c = trajectory.encode(paths)
    x1, x2 = c[:, 1] * c[:, 2], c[:, 1] * c[:, 3]
    plane = np.stack([c[:, 0], np.hypot(x1, x2), x1, x2], axis=1)
    a = trajectory.decode(c, paths[:, 0], paths[:, -1], backend="numpy")
    b = trajectory.decode(plane, paths[:, 0], paths[:, -1], backend="numpy")
    scale = np.linalg.norm(paths[:, -1] - paths[:, 0], axis=-1).max()
    np.testing.assert_allclose(a, b, rtol=0, atol=1e-12 * scale)
    # the radial offset is x1 a1 + x2 a2 in the reach frame
    _, _, a1, a2 = trajectory.reach_frame(paths[:, 0], paths[:, -1])
    off = x1[..., None] * a1[:, None] + x2[..., None] * a2[:, None]
    e = paths[:, -1] - paths[:, 0]
    e = e / np.linalg.norm(e, axis=-1, keepdims=True)
    rel = paths - paths[:, :1]
    radial = rel - np.einsum("ntk,nk->nt", rel, e)[..., None] * e[:, None]
    np.testing.assert_allclose(off, radial, rtol=0, atol=1e-12)


@pytest.mark.parametrize("mode", ["plane", "polar"])
def test_each_mode_is_endpoint_exact(arms: MotionDataset, mode: str) -> None:
    model = MotionModel("upper-limb", formula=FORMULA, hand_curves=mode).fit(arms,
                                                                             progress=False)
    assert set(model.hand_curves_.values()) == {mode}
    names = model.submodels_[next(iter(model.submodels_))][0].curve_names
    assert ("FTP.x1" in names) == (mode == "plane") and ("FTP.cos" in names) == (mode == "polar")
    inputs = model.inputs_from_dataset(arms)
    pos, _, _ = model.predict_positions(inputs, n_frames=30)
    j = model.body_.markers.index("FTP")
    np.testing.assert_allclose(pos[:, 0, j], inputs[["start_x", "start_y", "start_z"]],
                               rtol=0, atol=1e-12)
    np.testing.assert_allclose(pos[:, -1, j], inputs[["target_x", "target_y", "target_z"]],
                               rtol=0, atol=1e-12)


def test_cv_choice_is_the_fixed_fit_of_the_chosen_mode(arms: MotionDataset,
                                                       tmp_path: Path) -> None:
    """Each group of a "cv" model predicts exactly as a model fitted with its choice."""
    cv = MotionModel("upper-limb", formula=FORMULA).fit(arms, progress=False)
    assert cv.hand_curves == "cv"
    assert set(cv.hand_curves_) == {"|".join(g) for g in cv.groups_}
    assert set(cv.hand_curves_.values()) <= {"plane", "polar"}
    inputs = cv.inputs_from_dataset(arms)
    got = cv.predict_positions(inputs, n_frames=25)[0]
    key = inputs[list(cv.body_.group_by)].astype(str).agg("|".join, axis=1).to_numpy()
    for mode in set(cv.hand_curves_.values()):
        fixed = MotionModel("upper-limb", formula=FORMULA, hand_curves=mode).fit(
            arms, progress=False)
        rows = np.isin(key, [g for g, m in cv.hand_curves_.items() if m == mode])
        np.testing.assert_allclose(got[rows], fixed.predict_positions(inputs, n_frames=25)[0][rows],
                                   rtol=0, atol=1e-12)
    again = MotionModel.load(cv.save(tmp_path / "cv.npz"))
    assert again.hand_curves_ == cv.hand_curves_
    np.testing.assert_array_equal(again.predict_positions(inputs, n_frames=25)[0], got)


def test_mixed_choices_decode_each_group_its_own_way(arms: MotionDataset) -> None:
    """Groups with different hand curves in one model (forced): each equals its fixed fit."""
    # two groups: the repetitions as two "tasks"
    tr = arms.trials.assign(task=np.where(arms.trials["repetition"] == 1, "forward", "across"))
    arms = MotionDataset(arms.motions, tr, arms.subjects)
    plane = MotionModel("upper-limb", formula=FORMULA, hand_curves="plane").fit(arms,
                                                                                progress=False)
    polar = MotionModel("upper-limb", formula=FORMULA, hand_curves="polar").fit(arms,
                                                                                progress=False)
    groups = sorted(plane.submodels_)
    assert len(groups) == 2
    mixed = MotionModel("upper-limb", formula=FORMULA, hand_curves="polar").fit(arms,
                                                                                progress=False)
    mixed.submodels_[groups[0]] = plane.submodels_[groups[0]]
    mixed.hand_curves_[groups[0]] = "plane"
    mixed._compile()
    inputs = mixed.inputs_from_dataset(arms)
    key = inputs[list(mixed.body_.group_by)].astype(str).agg("|".join, axis=1).to_numpy()
    got = mixed.predict_positions(inputs, n_frames=20)[0]
    first = key == groups[0]
    np.testing.assert_allclose(got[first], plane.predict_positions(inputs, n_frames=20)[0][first],
                               rtol=0, atol=1e-12)
    np.testing.assert_allclose(got[~first],
                               polar.predict_positions(inputs, n_frames=20)[0][~first],
                               rtol=0, atol=1e-12)


def test_bad_hand_curves_is_a_clear_error(arms: MotionDataset) -> None:
    with pytest.raises(PredictorError, match="hand_curves must be one of"):
        MotionModel("upper-limb", hand_curves="spherical").fit(arms, progress=False)


def test_version_1_files_load_as_polar(arms: MotionDataset, tmp_path: Path) -> None:
    """A file written before "plane" hand curves (version 1, no hand_curves fields) loads."""
    import json

    polar = MotionModel("upper-limb", formula=FORMULA, hand_curves="polar").fit(arms,
                                                                                progress=False)
    path = polar.save(tmp_path / "v2.npz")
    with np.load(path, allow_pickle=False) as z:
        arrays = {k: z[k] for k in z.files}
    header = json.loads(arrays["__header__"].tobytes())
    header["version"] = 1
    del header["hand_curves"]
    del header["options"]["hand_curves"]
    arrays["__header__"] = np.frombuffer(json.dumps(header).encode(), np.uint8)
    np.savez(tmp_path / "v1.npz", **arrays)
    old = MotionModel.load(tmp_path / "v1.npz")
    assert old.hand_curves == "polar"
    inputs = polar.inputs_from_dataset(arms)
    np.testing.assert_array_equal(old.predict_positions(inputs)[0],
                                  polar.predict_positions(inputs)[0])

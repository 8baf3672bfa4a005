"""The compiled whole-body decode paths equal the step-by-step numpy decoder.

``MotionModel.predict_positions`` predicts whole tables with the fused row
kernel (:func:`motionreg._kernels.predict_rows`: coefficients, curves and
decoding of one row at a time) when numba is available; for models whose
coefficients come from Python, chunk by chunk with curves in numpy and
:func:`motionreg._kernels.decode_rows` (the same compiled row decoder). The
step loop of ``MotionModel._decode_step`` is the reference. All are run on the
same fitted models and inputs and must agree to 1e-12 (relative to the size of
the positions), in durations and in the clamped-frame counts, for both
built-in bodies, local models, rows of several groups mixed in one table,
chunk boundaries, 2 and 50 frames, clamped chains and unreachable targets.

The compiled row decoder has its own (shorter) arithmetic, equal to the
reference's to rounding; where a chain is clamped to full stretch, the medial
height is a square root of ~0 and rounding-level differences grow to ~1e-9 m,
so clamped rows are compared with a tolerance of 1e-7 m there.
"""

from __future__ import annotations

import dataclasses
import re
import warnings
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import pytest

from helpers.arm_data import make_arm_reaches
from motionreg import MotionDataset, stretchpivot
from motionreg import model as model_module
from motionreg.body import load_body
from motionreg.errors import OutOfRangeWarning, PredictorError, UnreachableTargetError
from motionreg.model import KernelLocal, MotionModel, Partition
from motionreg.synth import make_box_lifts

pytestmark = pytest.mark.skipif(not stretchpivot.numba_available(),
                                reason="numba is not installed: no compiled program")

FORMULA = "stature_m + target_x + target_y + target_z"
Result = tuple[np.ndarray, np.ndarray, dict[str, Any]]


@pytest.fixture(autouse=True)
def _quiet() -> Iterator[None]:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", OutOfRangeWarning)
        yield


def _predict(model: MotionModel, table: pd.DataFrame, *, program: bool, backend: str = "auto",
             fused: bool = True, **kw: Any) -> Result:
    old = (model_module._USE_PROGRAM, model_module._USE_FUSED, stretchpivot.DECODE_BACKEND)
    model_module._USE_PROGRAM = program
    model_module._USE_FUSED = fused
    stretchpivot.DECODE_BACKEND = backend  # type: ignore[assignment]
    try:
        return model.predict_positions(table, **kw)
    finally:
        (model_module._USE_PROGRAM, model_module._USE_FUSED,
         stretchpivot.DECODE_BACKEND) = old


def _assert_same(got: Result, ref: Result, *, clamped_atol: float | None = None) -> None:
    scale = float(np.nanmax(np.abs(ref[0])))
    assert np.array_equal(np.isnan(got[0]), np.isnan(ref[0]))
    np.testing.assert_array_equal(got[2]["n_clamped"], ref[2]["n_clamped"])
    free = ref[2]["n_clamped"] == 0
    if clamped_atol is None:
        free[:] = True
    np.testing.assert_allclose(got[0][free], ref[0][free], rtol=1e-12, atol=1e-12 * scale)
    if not free.all():
        assert clamped_atol is not None
        np.testing.assert_allclose(got[0][~free], ref[0][~free], rtol=0, atol=clamped_atol)
    np.testing.assert_allclose(got[1], ref[1], rtol=1e-12)


def _compare(model: MotionModel, table: pd.DataFrame, *, clamped_vs_numpy: bool = True,
             **kw: Any) -> Result:
    """Fused kernel and chunked program vs the step path (numba chain kernels) vs the
    step path (pure numpy)."""
    got = _predict(model, table, program=True, **kw)
    chunked = _predict(model, table, program=True, fused=False, **kw)
    step = _predict(model, table, program=False, **kw)
    _assert_same(chunked, step, clamped_atol=1e-7)
    _assert_same(got, step, clamped_atol=1e-7)
    ref = _predict(model, table, program=False, backend="numpy", **kw)
    if not clamped_vs_numpy:
        # a chain clamped to full stretch is ill-conditioned (the medial height is a
        # square root of ~0): the rounding-level difference between the numpy and the
        # numba decoders (their arctan2, cos, sin come from different libraries) becomes
        # ~1e-9 m there, between the two step paths alike
        keep = ref[2]["n_clamped"] == 0
        assert keep.any()
        ref = (ref[0][keep], ref[1][keep], {"n_clamped": ref[2]["n_clamped"][keep]})
        got = (got[0][keep], got[1][keep], {"n_clamped": got[2]["n_clamped"][keep]})
        chunked = (chunked[0][keep], chunked[1][keep],
                   {"n_clamped": chunked[2]["n_clamped"][keep]})
    _assert_same(got, ref)
    _assert_same(chunked, ref)
    return got


# ------------------------------------------------------------------ upper limb
@pytest.fixture(scope="module")
def arms() -> MotionDataset:
    return make_arm_reaches(n_subjects=6, n_targets=4, n_reps=2, seed=3)


@pytest.mark.parametrize("local", [None, Partition("target_z", (-0.08,)),
                                   KernelLocal(n_centres=3)])
def test_upper_limb_program_equals_numpy(arms: MotionDataset, local: Any) -> None:
    model = MotionModel("upper-limb", formula=FORMULA, local=local).fit(arms, progress=False)
    assert model._program.ok
    inputs = model.inputs_from_dataset(arms)
    for n_frames in (2, 50):
        for chunk in (64, 7):
            pos, _, _ = _compare(model, inputs, n_frames=n_frames, chunk_size=chunk)
            # the exact constraints hold on the compiled path too
            j = model.body_.markers.index("FTP")
            np.testing.assert_allclose(pos[:, 0, j], inputs[["start_x", "start_y",
                                                            "start_z"]].to_numpy(), atol=1e-12)
            np.testing.assert_allclose(pos[:, -1, j], inputs[["target_x", "target_y",
                                                             "target_z"]].to_numpy(), atol=1e-12)


def test_unreachable_target_same_error(arms: MotionDataset) -> None:
    model = MotionModel("upper-limb", formula=FORMULA).fit(arms, progress=False)
    inputs = model.inputs_from_dataset(arms).iloc[:9].copy()
    inputs.loc[inputs.index[5], "target_y"] = inputs["anchor_y"].iloc[5] + 3.0
    messages = []
    for program, fused in ((True, True), (True, False), (False, False)):
        with pytest.raises(UnreachableTargetError, match="FTP") as err:
            _predict(model, inputs, program=program, fused=fused, chunk_size=4)
        messages.append(str(err.value))
    assert messages[0] == messages[1] == messages[2]
    assert "(row 5 of the prediction table)" in messages[0]  # the table's row, any chunk
    # a start out of reach (frame 0) too
    near = model.inputs_from_dataset(arms).iloc[:3].copy()
    near["start_x"] = near["anchor_x"] - 2.0
    texts = []
    for program, fused in ((True, True), (True, False), (False, False)):
        with pytest.raises(UnreachableTargetError, match="start") as err:
            _predict(model, near, program=program, fused=fused)
        texts.append(str(err.value))
    assert texts[0] == texts[1] == texts[2]


# ------------------------------------------------------------------ box lift
@pytest.fixture(scope="module")
def lifts() -> MotionDataset:
    return make_box_lifts(n_subjects=4, n_targets=5, progress=False)


@pytest.fixture(scope="module")
def box_models(lifts: MotionDataset) -> dict[str, MotionModel]:
    return {
        "global": MotionModel("box-lift-23").fit(lifts, progress=False),
        # local fits have few motions per region: a smaller formula
        "partition": MotionModel("box-lift-23", formula="stature_m + target_z",
                                 local=Partition("shelf_z", (0.8,))).fit(lifts, progress=False),
        "kernel": MotionModel("box-lift-23", formula="stature_m + target_z",
                              local=KernelLocal(n_centres=3)).fit(lifts, progress=False),
    }


@pytest.mark.parametrize("which", ["global", "partition", "kernel"])
def test_box_lift_program_equals_numpy(box_models: dict[str, MotionModel],
                                       lifts: MotionDataset, which: str) -> None:
    model = box_models[which]
    assert model._program.ok
    inputs = model.inputs_from_dataset(lifts)
    # all four phases mixed in one table, in random order, cut by chunk boundaries
    mixed = inputs.sample(frac=1.0, random_state=1).reset_index(drop=True)
    assert mixed["phase"].iloc[:5].nunique() > 1
    for n_frames in (2, 50):
        for chunk in (64, 5):
            _compare(model, mixed, n_frames=n_frames, chunk_size=chunk)


def test_box_lift_given_secondary_ends_and_clamping(box_models: dict[str, MotionModel],
                                                   lifts: MotionDataset) -> None:
    model = box_models["global"]
    inputs = model.inputs_from_dataset(lifts).sample(frac=1.0, random_state=2)
    inputs = inputs.reset_index(drop=True)
    # secondary grip ends: given for some rows, NaN (predicted) for others, and far
    # out of the left arm's reach for a few (the clamped left arm counts frames)
    rng = np.random.default_rng(0)
    nan_rows = rng.random(len(inputs)) < 0.3
    far_rows = rng.random(len(inputs)) < 0.2
    for a in ("x", "y", "z"):
        for end in ("start", "target"):
            col = f"LGRIP_{end}_{a}"
            v = inputs[col].to_numpy().copy()
            v[nan_rows] = np.nan
            inputs[col] = v
        far = inputs["LGRIP_target_x"].to_numpy()
        inputs["LGRIP_target_x"] = np.where(far_rows, far - 1.5, far)
    got = _predict(model, inputs, program=True, n_frames=50, chunk_size=16)
    assert got[2]["n_clamped"].sum() > 0
    _compare(model, inputs, clamped_vs_numpy=False, n_frames=50, chunk_size=16)
    # given secondary starts are met exactly where they are finite
    secondary = inputs["phase"].isin(["release_return", "reach_back"]).to_numpy()
    j = model.body_.markers.index("LGRIP")
    given = inputs[["LGRIP_start_x", "LGRIP_start_y", "LGRIP_start_z"]].to_numpy()
    ok = secondary & ~nan_rows
    np.testing.assert_allclose(got[0][ok, 0, j], given[ok], atol=1e-12)
    # without the columns at all, the secondary ends are predicted (same on both paths)
    bare = inputs.drop(columns=[c for c in inputs.columns if c.startswith("LGRIP_")])
    _compare(model, bare, n_frames=2, chunk_size=64)


def test_attachment_with_predicted_length(lifts: MotionDataset) -> None:
    # the built-in attachment takes its length from a column; a body variant predicts it
    body = load_body("box-lift-23")
    body = dataclasses.replace(body, attachments=tuple(
        dataclasses.replace(a, length_column=None) for a in body.attachments))
    model = MotionModel(body).fit(lifts, progress=False)
    inputs = model.inputs_from_dataset(lifts).drop(columns=["box_width_m"])
    _compare(model, inputs.sample(frac=1.0, random_state=3), n_frames=50, chunk_size=9)


def test_missing_length_column_same_error(box_models: dict[str, MotionModel],
                                          lifts: MotionDataset) -> None:
    model = box_models["global"]
    inputs = model.inputs_from_dataset(lifts).drop(columns=["box_width_m"])
    texts = []
    for program, fused in ((True, True), (True, False), (False, False)):
        with pytest.raises(PredictorError, match="box_width_m") as err:
            _predict(model, inputs, program=program, fused=fused)
        texts.append(str(err.value))
    assert texts[0] == texts[1] == texts[2]
    # rows of phases without the attachment do not need the column
    free = inputs[inputs["phase"].isin(["release_return", "reach_back"])]
    _compare(model, free, n_frames=2)


def test_program_codes_match_the_kernel(box_models: dict[str, MotionModel]) -> None:
    from motionreg import _kernels

    assert model_module._OP == {
        "anchor_fixed": _kernels.OP_ANCHOR_FIXED, "anchor_cartesian": _kernels.OP_ANCHOR_CARTESIAN,
        "primary": _kernels.OP_PRIMARY, "trajectory": _kernels.OP_TRAJECTORY,
        "cartesian": _kernels.OP_CARTESIAN, "attachment": _kernels.OP_ATTACHMENT,
        "chain": _kernels.OP_CHAIN, "open": _kernels.OP_OPEN}
    assert (model_module._OP_COL, model_module._PROG_STEP, model_module._PROG_MARKER,
            model_module._PROG_C0, model_module._PROG_S0, model_module._PROG_EXTRA,
            model_module._PROG_CHAIN, model_module._N_PROG) == (
        _kernels.PROG_OP, _kernels.PROG_STEP, _kernels.PROG_MARKER, _kernels.PROG_C0,
        _kernels.PROG_S0, _kernels.PROG_EXTRA, _kernels.PROG_CHAIN, _kernels.N_PROG)
    model = box_models["global"]
    ops = model._program.ops
    assert ops.shape[1] == _kernels.N_PROG
    # one row per step (an open chain: one per link), chains in the body's order
    kinds = [s.kind for s in model._order]
    assert int((ops[:, _kernels.PROG_OP] == _kernels.OP_CHAIN).sum()) == kinds.count("chain")
    n_open_links = sum(len(s.spec.links) for s in model._order if s.kind == "open")
    assert int((ops[:, _kernels.PROG_OP] == _kernels.OP_OPEN).sum()) == n_open_links
    assert np.all(np.diff(ops[:, _kernels.PROG_STEP]) >= 0)


# ------------------------------------------------------------------ fused kernel parts
def test_fused_expit_matches_reference() -> None:
    from motionreg import _kernels

    rng = np.random.default_rng(0)
    x = np.concatenate([np.linspace(-800.0, 800.0, 100_001), 5.0 * rng.standard_normal(10_000),
                        [0.0, -0.0, np.inf, -np.inf, np.nan, 1e-300, -1e-300,
                         707.9, -707.9, 708.1, -708.1, 36.7, -36.7]])
    got = x.copy()
    _kernels._expit_inplace(got, np.empty_like(x), np.empty(x.size, dtype=np.int64))
    ref = stretchpivot.expit(x)
    assert np.array_equal(np.isnan(got), np.isnan(ref))
    ok = ~np.isnan(ref)
    # within a few ulp for |x| <= 708; beyond, exp(-|x|) < 3.31e-308 is taken as 0
    normal = ok & (np.abs(x) <= 708.0)
    np.testing.assert_allclose(got[normal], ref[normal], rtol=4e-16, atol=0)
    np.testing.assert_array_less(np.abs(got[ok & ~normal] - ref[ok & ~normal]), 3.31e-308)
    assert got[x == np.inf][0] == 1.0 and got[x == -np.inf][0] == 0.0


@pytest.mark.parametrize("n_basis", [5, 9, 12])
def test_fused_any_number_of_basis_functions(lifts: MotionDataset, n_basis: int) -> None:
    # the kernel sums basis functions eight at a time over zero-padded tables
    # (motions with too few observed frames for 12 basis functions left out:
    # the synthetic lifts since issue 19 have some short phases with a gap)
    enough = np.array([np.isfinite(m.positions).all(axis=(1, 2)).sum() > n_basis
                       for m in lifts])
    lifts = lifts.subset(enough)
    model = MotionModel("box-lift-23", formula="stature_m + target_z",
                        n_basis=n_basis).fit(lifts, progress=False)
    inputs = model.inputs_from_dataset(lifts).sample(frac=1.0, random_state=4)
    _compare(model, inputs.reset_index(drop=True), n_frames=33, chunk_size=64)


def test_fused_threads_equal_one_thread(box_models: dict[str, MotionModel],
                                        lifts: MotionDataset) -> None:
    model = box_models["kernel"]
    inputs = model.inputs_from_dataset(lifts)
    table = pd.concat([inputs] * 3, ignore_index=True)  # enough rows for two workers
    one = model.predict_positions(table, n_frames=50)
    two = model.predict_positions(table, n_frames=50, n_jobs=2)
    np.testing.assert_array_equal(one[0], two[0])
    np.testing.assert_array_equal(one[1], two[1])
    np.testing.assert_array_equal(one[2]["n_clamped"], two[2]["n_clamped"])


def test_fused_clamped_rows_close(box_models: dict[str, MotionModel],
                                  lifts: MotionDataset) -> None:
    # the left arm clamped to full stretch: the only place the fused arithmetic's
    # rounding differences grow beyond 1e-12; they stay far below a micrometre
    model = box_models["global"]
    inputs = model.inputs_from_dataset(lifts).reset_index(drop=True)
    inputs["LGRIP_target_x"] = inputs["LGRIP_target_x"] - 1.5
    got = _predict(model, inputs, program=True, n_frames=50)
    step = _predict(model, inputs, program=False, n_frames=50)
    clamped = step[2]["n_clamped"] > 0
    assert clamped.sum() > 10
    np.testing.assert_array_equal(got[2]["n_clamped"], step[2]["n_clamped"])
    assert float(np.abs(got[0] - step[0]).max()) < 1e-7


@pytest.mark.parametrize("program,fused", [(True, True), (True, False), (False, False)])
def test_out_array_is_filled_and_checked(box_models: dict[str, MotionModel],
                                         lifts: MotionDataset, program: bool,
                                         fused: bool) -> None:
    model = box_models["global"]
    inputs = model.inputs_from_dataset(lifts)
    fresh = _predict(model, inputs, program=program, fused=fused, n_frames=20)
    out = np.full(fresh[0].shape, np.nan)
    got = _predict(model, inputs, program=program, fused=fused, n_frames=20, out=out)
    assert got[0] is out
    np.testing.assert_array_equal(out, fresh[0])
    for bad, why in ((np.empty(fresh[0].shape, dtype=np.float32), "float32"),
                     (np.empty((len(inputs), 21, *fresh[0].shape[2:])), r", 21, "),
                     (np.empty(fresh[0].shape, order="F"), "not C-contiguous")):
        with pytest.raises(PredictorError, match=r"out must be a writeable C-contiguous") as err:
            _predict(model, inputs, program=program, fused=fused, n_frames=20, out=bad)
        assert re.search(why, str(err.value))
    # an odd offset (8 but not 16-byte aligned data) is written correctly too
    buf = np.full(out.size + 1, np.nan)
    shifted = buf[1:].reshape(out.shape)
    _predict(model, inputs, program=program, fused=fused, n_frames=20, out=shifted)
    np.testing.assert_array_equal(shifted, fresh[0])
    assert np.isnan(buf[0])


# ------------------------------------------------------------------ threads, files
def test_chunked_path_with_threads_equals_one_thread(box_models: dict[str, MotionModel],
                                                    lifts: MotionDataset) -> None:
    """The chunked path (models whose coefficients come from Python) shared by threads:
    each thread writes its own chunks of the output, so the result is the one-thread
    result bit for bit, equal to the step reference, and a worker's error reaches the
    caller with the same message."""
    model = box_models["kernel"]
    inputs = model.inputs_from_dataset(lifts).sample(frac=1.0, random_state=5)
    inputs = pd.concat([inputs] * 2, ignore_index=True)
    one = _predict(model, inputs, program=True, fused=False, n_frames=20, chunk_size=7)
    for n_jobs in (2, 3, -1):
        many = _predict(model, inputs, program=True, fused=False, n_frames=20, chunk_size=7,
                        n_jobs=n_jobs)
        np.testing.assert_array_equal(many[0], one[0])
        np.testing.assert_array_equal(many[1], one[1])
        np.testing.assert_array_equal(many[2]["n_clamped"], one[2]["n_clamped"])
    step = _predict(model, inputs, program=False, n_frames=20)
    _assert_same(one, step, clamped_atol=1e-7)
    # an unreachable target in a chunk of the second thread
    far = inputs.copy()
    far.loc[len(far) - 3, "target_y"] = far.loc[len(far) - 3, "anchor_y"] + 5.0
    messages = []
    for n_jobs in (1, 2):
        with pytest.raises(UnreachableTargetError) as err:
            _predict(model, far, program=True, fused=False, n_frames=20, chunk_size=7,
                     n_jobs=n_jobs)
        messages.append(str(err.value))
    assert messages[0] == messages[1]
    assert f"(row {len(far) - 3} of the prediction table)" in messages[0]


@pytest.mark.parametrize("which", ["kernel", "partition"])
def test_local_model_saved_and_loaded_predicts_the_same(
        box_models: dict[str, MotionModel], lifts: MotionDataset, which: str,
        tmp_path: Path) -> None:
    """A local model's regions (kernel centres and widths, partition edges) survive the
    file: the loaded model predicts bit for bit what the fitted one does, on every path."""
    model = box_models[which]
    loaded = MotionModel.load(model.save(tmp_path / f"{which}.model"))
    assert loaded.local == model.local
    inputs = model.inputs_from_dataset(lifts)
    for fused in (True, False):
        a = _predict(model, inputs, program=True, fused=fused, n_frames=15)
        b = _predict(loaded, inputs, program=True, fused=fused, n_frames=15)
        for x, y in zip(a[:2], b[:2], strict=True):
            np.testing.assert_array_equal(x, y)
    # and the regions matter: the same rows through a global model differ
    glob = box_models["global"].predict_positions(inputs, n_frames=15)[0]
    assert np.abs(glob - a[0]).max() > 1e-3

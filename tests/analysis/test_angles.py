"""Joint angles: constructed postures with known angles, invariances, the compiled
kernel against numpy, errors naming missing points, and the UE-ADL database's own
elbow angles (real data)."""

from __future__ import annotations

import importlib

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from helpers.postures import MARKERS, as_array, posture, rot
from motionreg import Motion
from motionreg.analysis.angles import angle_array, angle_names, angles
from motionreg.errors import ShapeError, UnknownMarkerError

BOX_ANGLES = ["trunk_flexion", "trunk_lateral_bend", "trunk_twist", "hip_flexion_l",
              "hip_flexion_r", "knee_flexion_l", "knee_flexion_r", "ankle_dorsiflexion_l",
              "ankle_dorsiflexion_r", "shoulder_elevation_l", "shoulder_elevation_r",
              "shoulder_plane_l", "shoulder_plane_r", "elbow_flexion_l", "elbow_flexion_r",
              "neck_flexion"]


def _one(**kw: float) -> dict[str, float]:
    names, vals = angle_array(as_array(posture(**kw)), MARKERS, backend="numpy")
    return dict(zip(names, vals.tolist(), strict=True))


def test_box_lift_has_every_required_angle() -> None:
    assert angle_names(MARKERS) == BOX_ANGLES
    assert angle_names(["STRN", "SJC", "EJC", "WJC", "FTP"]) == ["shoulder_elevation",
                                                                  "elbow_flexion"]


def test_standing_posture() -> None:
    a = _one()
    for k in ("trunk_flexion", "trunk_lateral_bend", "trunk_twist", "hip_flexion_l",
              "knee_flexion_r", "shoulder_elevation_l", "elbow_flexion_r", "neck_flexion"):
        assert a[k] == pytest.approx(0.0, abs=1e-9), k
    # the foot at right angles to the shank: 0 dorsiflexion
    assert a["ankle_dorsiflexion_l"] == pytest.approx(0.0, abs=1e-9)


@pytest.mark.parametrize("theta", [-20.0, 15.0, 45.0, 90.0, 120.0])
def test_trunk_flexion_and_hip(theta: float) -> None:
    a = _one(trunk_flexion=theta)
    assert a["trunk_flexion"] == pytest.approx(theta, abs=1e-9)
    # thighs vertical: the trunk-thigh angle is the trunk's inclination
    assert a["hip_flexion_l"] == pytest.approx(theta, abs=1e-9)
    assert a["hip_flexion_r"] == pytest.approx(theta, abs=1e-9)
    assert a["trunk_lateral_bend"] == pytest.approx(0.0, abs=1e-9)
    assert a["trunk_twist"] == pytest.approx(0.0, abs=1e-9)


@pytest.mark.parametrize("bend", [-30.0, 10.0, 25.0])
def test_lateral_bend(bend: float) -> None:
    assert _one(lateral_bend=bend)["trunk_lateral_bend"] == pytest.approx(bend, abs=1e-9)


@pytest.mark.parametrize(("twist", "flex"), [(30.0, 0.0), (-45.0, 0.0), (20.0, 60.0)])
def test_twist_about_the_trunk_line(twist: float, flex: float) -> None:
    a = _one(trunk_twist=twist, trunk_flexion=flex)
    assert a["trunk_twist"] == pytest.approx(twist, abs=1e-9)
    assert a["trunk_flexion"] == pytest.approx(flex, abs=1e-9)


@pytest.mark.parametrize("knee", [0.0, 35.0, 90.0, 130.0])
def test_knee_and_ankle(knee: float) -> None:
    a = _one(knee=knee)
    assert a["knee_flexion_l"] == pytest.approx(knee, abs=1e-9)
    assert a["knee_flexion_r"] == pytest.approx(knee, abs=1e-9)
    assert a["ankle_dorsiflexion_r"] == pytest.approx(0.0, abs=1e-9)


@pytest.mark.parametrize(("elev", "plane"), [(30.0, 90.0), (90.0, 0.0), (60.0, 45.0),
                                             (120.0, 90.0), (45.0, -30.0)])
def test_shoulder_elevation_and_plane(elev: float, plane: float) -> None:
    a = _one(elevation=elev, plane=plane, trunk_flexion=25.0, trunk_twist=10.0)
    for s in "lr":
        assert a[f"shoulder_elevation_{s}"] == pytest.approx(elev, abs=1e-9)
        assert a[f"shoulder_plane_{s}"] == pytest.approx(plane, abs=1e-9)


@pytest.mark.parametrize("elbow", [10.0, 90.0, 145.0])
def test_elbow(elbow: float) -> None:
    a = _one(elbow=elbow, elevation=40.0)
    assert a["elbow_flexion_l"] == pytest.approx(elbow, abs=1e-9)
    assert a["elbow_flexion_r"] == pytest.approx(elbow, abs=1e-9)


@pytest.mark.parametrize("neck", [-10.0, 20.0, 50.0])
def test_neck(neck: float) -> None:
    assert _one(neck=neck, trunk_flexion=30.0)["neck_flexion"] == pytest.approx(neck, abs=1e-9)


@given(yaw=st.floats(-180, 180), shift=st.tuples(*[st.floats(-5, 5)] * 3),
       flex=st.floats(-20, 100), twist=st.floats(-60, 60), knee=st.floats(0, 120),
       elev=st.floats(10, 150), plane=st.floats(-40, 140), elbow=st.floats(0, 150))
def test_rigid_motion_about_the_vertical_changes_nothing(
        yaw: float, shift: tuple[float, float, float], flex: float, twist: float,
        knee: float, elev: float, plane: float, elbow: float) -> None:
    pos = as_array(posture(trunk_flexion=flex, trunk_twist=twist, knee=knee, elevation=elev,
                           plane=plane, elbow=elbow))
    moved = pos @ rot([0, 0, 1], yaw).T + np.array(shift)
    _, a = angle_array(pos, MARKERS, backend="numpy")
    _, b = angle_array(moved, MARKERS, backend="numpy")
    np.testing.assert_allclose(b, a, atol=1e-7)
    assert a[BOX_ANGLES.index("knee_flexion_l")] == pytest.approx(knee, abs=1e-9)


def test_kernel_matches_numpy() -> None:
    rng = np.random.default_rng(3)
    base = as_array(posture(trunk_flexion=40, elevation=70, elbow=60, knee=30))
    batch = base + rng.normal(scale=0.05, size=(60, 80, len(MARKERS), 3))
    batch[3, 5:9, MARKERS.index("RKNEE")] = np.nan  # gaps stay gaps in the kernel
    batch[7, :, MARKERS.index("LBALL"), 2] = np.nan
    names, ref = angle_array(batch, MARKERS, backend="numpy")
    names2, fast = angle_array(batch, MARKERS, backend="numba")
    assert names == names2
    np.testing.assert_allclose(fast, ref, atol=1e-9)
    assert np.isnan(fast[3, 5:9, names.index("knee_flexion_r")]).all()
    assert np.isnan(fast[7, :, names.index("ankle_dorsiflexion_l")]).all()
    assert np.isfinite(fast[7, :, names.index("knee_flexion_l")]).all()
    out = np.empty_like(ref)
    _, again = angle_array(batch, MARKERS, backend="auto", out=out)
    assert again is out
    np.testing.assert_allclose(out, ref, atol=1e-9)


def test_tidy_table_for_motions_and_batches() -> None:
    pos = np.stack([as_array(posture(elbow=e)) for e in (0.0, 45.0, 90.0)])
    m = Motion(pos, MARKERS, rate=10.0)
    tab = angles(m, which=["elbow_flexion_r"])
    assert list(tab.columns) == ["motion", "frame", "time_s", "t", "angle", "value", "unit"]
    np.testing.assert_allclose(tab["value"], [0.0, 45.0, 90.0], atol=1e-9)
    np.testing.assert_allclose(tab["time_s"], [0.0, 0.1, 0.2])
    assert set(tab["unit"]) == {"deg"}
    batch = angles(np.stack([pos, pos]), MARKERS, which=["elbow_flexion_l", "knee_flexion_l"],
                   times=np.linspace(0, 1, 3))
    assert len(batch) == 2 * 3 * 2
    assert batch.loc[(batch.motion == 1) & (batch.angle == "elbow_flexion_l"), "value"].round(
        9).tolist() == [0.0, 45.0, 90.0]
    two = angles([m, m], which=["knee_flexion_l"])
    assert sorted(set(two["motion"])) == [0, 1]


def test_missing_points_are_named() -> None:
    m = Motion(np.zeros((2, 3, 3)), ["RSHOULDER", "RELBOW", "C7T1"], rate=10.0)
    with pytest.raises(UnknownMarkerError, match=r"RWRIST.*RWJC"):
        angles(m, which=["elbow_flexion_r"])
    with pytest.raises(UnknownMarkerError, match="unknown angle 'elbow'"):
        angles(m, which=["elbow"])
    with pytest.raises(ShapeError, match="markers="):
        angles(np.zeros((1, 2, 3, 3)))
    with pytest.raises(ShapeError, match="shape"):
        angle_array(np.zeros((2, 4, 3)), ["A", "B", "C"])
    with pytest.raises(ShapeError, match="up"):
        angle_array(np.zeros((2, 3, 3)), ["SJC", "EJC", "WJC"], up=(0, 0, 0))


def test_nan_points_give_nan_not_numbers() -> None:
    pos = as_array(posture())
    pos[MARKERS.index("LKNEE")] = np.nan
    names, a = angle_array(pos, MARKERS, backend="numpy")
    vals = dict(zip(names, a, strict=True))
    assert np.isnan(vals["knee_flexion_l"]) and np.isnan(vals["hip_flexion_l"])
    assert np.isfinite(vals["knee_flexion_r"])


# ---------------------------------------------------------------- real data: UE-ADL
def _ue_adl_example() -> object:
    """examples/ue_adl_angles.py, the command that makes the docs' table."""
    import importlib.util
    from pathlib import Path

    path = Path(__file__).resolve().parents[2] / "examples" / "ue_adl_angles.py"
    spec = importlib.util.spec_from_file_location("ue_adl_angles_example", path)
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_ue_adl_angles_against_the_database(ue_adl_dir: object) -> None:
    """Our angles against UE-ADL's processed angles (docs/analysis.md, section 1), on two
    subjects (the docs give all 12, from the same code):

    - the database's angles are rotations of marker clusters from the static
      calibration trial: recomputed that way from the raw clusters they agree to
      about 1 degree (shoulder) and 2-3 degrees (elbow) RMS, so the comparison's
      timing, files and signs are right;
    - our elbow flexion from joint centres (0 = straight) follows the database's in
      shape (r > 0.99) but reads 15 to 30 degrees more: the database's zero is the
      static posture, in which the joint centres give a flexed elbow;
    - with the functional glenohumeral centre the offset drops, and with the static
      posture's angle (from the static trial's joint centres, not fitted) as zero the
      RMS is 5 to 13 degrees: the issue's 5 degree target is not met from joint centres
      (what remains is the database's use of static-trial lab axes as segment axes,
      which joint centres cannot see). The bounds pin these facts so a change shows.
    """
    from pathlib import Path

    ex = _ue_adl_example()
    res = ex.compare(Path(str(ue_adl_dir)), subjects=["ADL001", "ADL002"])  # type: ignore[attr-defined]
    assert res.trial.nunique() >= 38
    med = res.groupby(["angle", "variant", "subject"])[["rms", "mean_diff", "corr"]].median()
    e, s = med.loc["elbow"], med.loc["shoulder"]
    assert (e.loc["clusters", "rms"] < 3.5).all() and (s.loc["clusters", "rms"] < 1.5).all()
    assert (e.loc["anat_marker", "corr"] > 0.99).all()
    assert e.loc["anat_marker", "mean_diff"].between(15, 30).all()
    assert (e.loc["anat_func", "mean_diff"] < e.loc["anat_marker", "mean_diff"] - 3).all()
    assert e.loc["static_zero", "rms"].between(4, 13).all()
    assert (e.loc["static_zero", "rms"] < e.loc["anat_func", "rms"] - 4).all()


def test_module_documents_every_angle() -> None:
    doc = importlib.import_module("motionreg.analysis.angles").__doc__ or ""
    for name in BOX_ANGLES:
        base = name.removesuffix("_l").removesuffix("_r")
        assert f"``{base}" in doc, name


# ---------------------------------------------------------------- real data: CMU lifts
@pytest.mark.parametrize(("stoop", "squat"), [("115_02", "115_06"), ("115_10", "115_09")])
def test_cmu_stoop_and_squat_lifts_differ_as_described(cmu_dir: object, stoop: str,
                                                       squat: str) -> None:
    """The CMU box pick-ups (subject 115; README of the data: 02 and 10 bend from the
    waist, 06 and 09 bend the knees), read through the BVH joint-name aliases: the
    stoop lifts reach far more trunk flexion and far less knee flexion."""
    from pathlib import Path

    from motionreg.io import read_motion

    peaks = {}
    for trial in (stoop, squat):
        m = read_motion(Path(str(cmu_dir)) / f"{trial}.bvh", length_unit=0.05644,
                        skip_frames=1)
        names, a = angle_array(m.positions, m.markers)
        assert names == BOX_ANGLES
        peaks[trial] = dict(zip(names, np.nanmax(a, axis=0), strict=True))
    assert peaks[stoop]["trunk_flexion"] > 80 > peaks[squat]["trunk_flexion"] + 20
    assert peaks[squat]["knee_flexion_l"] > 100 > peaks[stoop]["knee_flexion_l"] + 40


def test_kernel_matches_numpy_on_degenerate_axes() -> None:
    """A zero-length axis (hips at one point, shoulders at one point) gives NaN in the
    compiled kernel as in the numpy reference, in the signed primitives too; the padded
    scratch rows of the kernel (blocks of 256 frames) are exercised by a partial block."""
    rng = np.random.default_rng(11)
    base = as_array(posture(trunk_flexion=20, elevation=40, elbow=30, knee=10))
    batch = base + rng.normal(scale=0.03, size=(1, 300, len(MARKERS), 3))
    batch[0, 10:20, MARKERS.index("LHIP")] = batch[0, 10:20, MARKERS.index("RHIP")]
    batch[0, 30:40, MARKERS.index("LSHOULDER")] = batch[0, 30:40, MARKERS.index("RSHOULDER")]
    names, ref = angle_array(batch, MARKERS, backend="numpy")
    _, fast = angle_array(batch, MARKERS, backend="numba")
    np.testing.assert_array_equal(np.isnan(fast), np.isnan(ref))
    assert np.isnan(ref[0, 10:20, names.index("trunk_flexion")]).all()
    assert np.isnan(ref[0, 30:40, names.index("neck_flexion")]).all()
    ok = np.isfinite(ref)
    np.testing.assert_allclose(fast[ok], ref[ok], atol=1e-9)

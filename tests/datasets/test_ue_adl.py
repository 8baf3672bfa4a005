"""UE-ADL loader: the real folder, a small copy of it, and a synthetic folder."""

from __future__ import annotations

import logging
import re
import shutil
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from scipy.spatial.transform import Rotation

from conftest import shared_path
from motionreg import Motion, MotionDataset
from motionreg.datasets import load_ue_adl
from motionreg.datasets.ue_adl import JOINT_CENTRES
from motionreg.errors import DatasetError
from motionreg.io import vicon
from motionreg.preprocess import speed

REACH = re.compile(r"^ADL\d+[FA][LR]\d\.csv$")


@pytest.fixture(scope="module")
def real() -> tuple[MotionDataset, list[tuple[str, str]], Path]:
    root = shared_path("ue_adl")
    ds, dropped = load_ue_adl(root, progress=False, return_dropped=True)
    return ds, dropped, root


def test_real_counts_and_drops(real: tuple[MotionDataset, list[tuple[str, str]], Path]) -> None:
    ds, dropped, root = real
    files = sorted(p.stem for p in root.glob("ADL*/*.csv") if REACH.match(p.name))
    assert len(ds.subjects) == 12 and set(ds.trials["subject"]) == set(ds.subjects["subject"])
    assert len(ds) + len(dropped) == len(files)
    assert sorted([*ds.trials["trial"], *(d[0] for d in dropped)]) == files
    assert len(dropped) <= 5
    for _trial, reason in dropped:  # each drop has a stated cause
        assert "rest" in reason or "missing for" in reason


def test_real_motions_and_tables(real: tuple[MotionDataset, list[tuple[str, str]], Path]) -> None:
    ds, _, _ = real
    table = ds.table()
    assert set(table["task"]) == {"forward", "across"} and set(table["hand"]) == {"L", "R"}
    assert set(table["repetition"]) == {1, 2, 3, 4, 5}
    assert set(table["sex"]) == {"F", "M"}
    for col in ("stature_m", "age", "weight_kg", "handedness_score", "upper_arm_length_L_m",
                "forearm_length_L_m", "upper_arm_length_R_m", "forearm_length_R_m"):
        assert col in ds.subjects.columns
    assert ds.subjects["stature_m"].between(1.4, 2.1).all()
    for row, m in ds.items():
        assert m.markers == JOINT_CENTRES and np.isfinite(m.positions).all()
        assert m.rate == 100.0 and m.times[0] == 0.0
        assert row["duration_s"] == pytest.approx(m.duration)
        tip = m[f"{row['hand']}FTP"]
        np.testing.assert_allclose(tip[0], row[["start_x", "start_y", "start_z"]].to_numpy(
            dtype=float))
        np.testing.assert_allclose(tip[-1], row[["target_x", "target_y", "target_z"]].to_numpy(
            dtype=float))
        np.testing.assert_allclose(m["STRN"][0], row[["anchor_x", "anchor_y", "anchor_z"]]
                                   .to_numpy(dtype=float))


def test_real_onset_offset_at_three_percent(
    real: tuple[MotionDataset, list[tuple[str, str]], Path],
) -> None:
    ds, _, root = real
    table = ds.table()
    # one reach per subject (different tasks and hands), checked against its raw file
    picks = table.groupby("subject").nth(7).index
    for i in picks:
        row, m = table.iloc[i], ds[i]
        raw = vicon.read(root / row["subject"] / f"{row['trial']}.csv")
        on, off = m.metadata["onset_frame"], m.metadata["offset_frame"]
        v = speed(raw, f"{row['hand']}FTP")
        level = 0.03 * v.max()
        assert v[on] < level <= v[on + 1]
        assert v[off] < level <= v[off - 1]
        assert np.all(v[on + 1 : off] >= level)
        # the recorded markers, turned about lab z by the subject's heading
        turn = Rotation.from_euler("z", -m.metadata["heading_deg"], degrees=True).as_matrix()
        np.testing.assert_allclose(m[f"{row['hand']}FTP"],
                                   raw[f"{row['hand']}FTP"][on:off + 1] @ turn.T, atol=1e-12)
        np.testing.assert_allclose(m["STRN"], raw["STRN"][on:off + 1] @ turn.T, atol=1e-12)


def test_real_link_lengths_plausible(
    real: tuple[MotionDataset, list[tuple[str, str]], Path],
) -> None:
    ds, _, _ = real
    table = ds.table()
    for side in "LR":
        ua = np.array([np.linalg.norm(m[f"{side}SJC"] - m[f"{side}EJC"], axis=1).mean()
                       for m in ds])
        fa = np.array([np.linalg.norm(m[f"{side}EJC"] - m[f"{side}WJC"], axis=1).mean()
                       for m in ds])
        assert np.all((ua > 0.2) & (ua < 0.4)) and np.all((fa > 0.18) & (fa < 0.35))
        # against the anthropometry of participants.csv (an independent measurement)
        per = pd.DataFrame({"subject": table["subject"], "ua": ua, "fa": fa}).groupby("subject")
        means = per.mean().join(ds.subjects.set_index("subject"))
        assert np.all(np.abs(means["ua"] - means[f"upper_arm_length_{side}_m"]) < 0.04)
        assert np.all(np.abs(means["fa"] - means[f"forearm_length_{side}_m"]) < 0.04)


def test_small_copy_of_real_folder(
    real: tuple[MotionDataset, list[tuple[str, str]], Path], tmp_path: Path
) -> None:
    ds, _, root = real
    keep = {"ADL002": ["ADL002FR1", "ADL002AL3"], "ADL009": ["ADL009FL2"]}
    shutil.copy(root / "participants.csv", tmp_path / "participants.csv")
    for subject, trials in keep.items():
        (tmp_path / subject).mkdir()
        for name in [f"{subject}_static", *trials]:
            shutil.copy(root / subject / f"{name}.csv", tmp_path / subject / f"{name}.csv")
    small = load_ue_adl(tmp_path, progress=False)
    assert sorted(small.trials["trial"]) == sorted(t for ts in keep.values() for t in ts)
    assert list(small.subjects["subject"]) == ["ADL002", "ADL009"]
    for row, m in small.items():
        j = int(np.flatnonzero(ds.trials["trial"] == row["trial"])[0])
        assert m.allclose(ds[j], atol=0.0)
        pd.testing.assert_series_equal(
            small.trials.set_index("trial").loc[row["trial"]],
            ds.trials.set_index("trial").loc[row["trial"]],
        )


# --------------------------------------------------------------- synthetic
_SEGMENT_MARKERS = {
    "SHO": [[0.00, -0.05, 0.00], [0.03, -0.03, 0.02], [0.05, -0.06, -0.01], [0.02, -0.08, 0.03]],
    "UAR": [[0.04, 0.00, -0.08], [0.06, 0.02, -0.12], [0.03, 0.04, -0.15], [0.07, -0.01, -0.18]],
    "LAR": [[0.02, 0.30, -0.30], [0.05, 0.33, -0.28], [0.00, 0.36, -0.31], [0.04, 0.38, -0.27]],
}
_LANDMARKS = {  # relative to the shoulder point (GTH)
    "GTH": [0.0, 0.0, 0.0], "LEP": [0.04, 0.02, -0.29], "MEP": [-0.04, 0.0, -0.29],
    "SPR": [0.03, 0.25, -0.30], "SPU": [-0.02, 0.25, -0.31], "FTP": [0.0, 0.45, -0.30],
}


def _write_synthetic(root: Path, subject: str = "SYN01") -> dict[str, np.ndarray]:
    """A subject whose arms swing rigidly about GTH (the whole arm as one body)."""
    folder = root / subject
    folder.mkdir(parents=True)
    names: list[str] = []
    static_pos: list[np.ndarray] = []
    for side, sx in (("R", 1.0), ("L", -1.0)):
        gth = np.array([0.18 * sx, 0.0, 1.2])
        mirror = np.array([sx, 1.0, 1.0])
        for seg, pts in _SEGMENT_MARKERS.items():
            for k, p in enumerate(pts, start=1):
                names.append(f"{side}{seg}{k}")
                static_pos.append(gth + mirror * p)
        for lab, p in _LANDMARKS.items():
            names.append(f"{side}{lab}")
            static_pos.append(gth + mirror * np.array(p))
    names.append("STRN")
    static_pos.append(np.array([0.0, 0.05, 1.15]))
    ref = np.array(static_pos)
    static = Motion(np.repeat(ref[None], 20, axis=0), names, rate=100.0,
                    metadata={"subject": subject})
    vicon.write(static, folder / f"{subject}_static.csv")

    n = 200
    t = np.arange(n) / 100.0
    tau = np.clip((t - 0.5) / 1.0, 0, 1)
    s = 10 * tau**3 - 15 * tau**4 + 6 * tau**5
    truth: dict[str, np.ndarray] = {}
    for trial, hand, axis in (("FR1", "R", [1.0, 0.0, 0.0]), ("AL2", "L", [0.2, 0.0, 1.0]),
                              ("FL3", "L", [1.0, 0.3, 0.0])):
        rots = Rotation.from_rotvec(np.outer(s * np.deg2rad(50.0), axis / np.linalg.norm(axis)))
        pos = np.repeat(ref[None], n, axis=0)
        gth = ref[names.index(f"{hand}GTH")]
        moving = [i for i, nm in enumerate(names) if nm[0] == hand and nm[1:4] in (
            "UAR", "LAR", "LEP", "MEP", "SPR", "SPU", "FTP")]
        rel = ref[moving] - gth
        pos[:, moving] = np.einsum("fij,kj->fki", rots.as_matrix(), rel) + gth
        # anatomical markers are empty in reaches; one cluster marker flickers
        for lab in ("GTH", "LEP", "MEP", "SPR", "SPU"):
            for side in "RL":
                pos[:, names.index(f"{side}{lab}")] = np.nan
        pos[90:93, names.index(f"{hand}UAR2")] = np.nan
        if trial == "FL3":
            pos[80:110, names.index(f"{hand}FTP")] = np.nan  # 0.3 s: must be dropped
        vicon.write(Motion(pos, names, rate=100.0, metadata={"subject": subject}),
                    folder / f"{subject}{trial}.csv")
        i_l = [names.index(f"{hand}{x}") for x in ("LEP", "MEP", "SPR", "SPU")]
        land = np.einsum("fij,kj->fki", rots.as_matrix(), ref[i_l] - gth) + gth
        truth[f"{subject}{trial}"] = np.stack(
            [np.full((n, 3), gth), 0.5 * (land[:, 0] + land[:, 1]),
             0.5 * (land[:, 2] + land[:, 3])], axis=1)
    pd.DataFrame({
        "Participant": [subject, "OTHER"], "Age": [30, 40], "Gender": ["M", "F"],
        "Height": [1.8, 1.6], "Weight": [80.0, 60.0], "HandednessScore": [20, 25],
        "LUA": [300, 280], "LLA": [250, 230], "RUA": [305, 280], "RLA": [255, 230],
    }).to_csv(root / "participants.csv", index=False)
    return truth


def test_synthetic_folder_exact_joint_centres(
    tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    truth = _write_synthetic(tmp_path)
    with caplog.at_level(logging.WARNING, logger="motionreg.datasets.ue_adl"):
        ds, dropped = load_ue_adl(tmp_path, progress=False, return_dropped=True)
    assert [d[0] for d in dropped] == ["SYN01FL3"] and "'LFTP'" in dropped[0][1]
    assert any("SYN01FL3" in r.getMessage() for r in caplog.records)
    assert list(ds.trials["trial"]) == ["SYN01FR1", "SYN01AL2"]
    assert ds.subjects.iloc[0]["upper_arm_length_R_m"] == pytest.approx(0.305)
    assert ds.subjects.iloc[0]["sex"] == "M" and len(ds.subjects) == 1
    for row, m in ds.items():
        hand = row["hand"]
        on, off = m.metadata["onset_frame"], m.metadata["offset_frame"]
        exp = truth[row["trial"]][on:off + 1]
        got = m.positions[:, m.indices([f"{hand}SJC", f"{hand}EJC", f"{hand}WJC"])]
        np.testing.assert_allclose(got, exp, atol=1e-8)  # 6 decimals of mm in the files
        # onset near the analytic 3 % crossing of the minimum-jerk profile (0.545 s)
        assert abs(on / 100.0 - 0.5453) <= 0.011
        assert row["task"] == {"F": "forward", "A": "across"}[row["trial"][5]]


def test_errors_on_bad_folders(tmp_path: Path) -> None:
    with pytest.raises(DatasetError, match=r"participants\.csv"):
        load_ue_adl(tmp_path, progress=False)
    _write_synthetic(tmp_path)
    with pytest.raises(DatasetError, match="no subject folders"):
        load_ue_adl(tmp_path, subjects=["NOPE"], progress=False)
    (tmp_path / "SYN01" / "SYN01_static.csv").unlink()
    with pytest.raises(DatasetError, match="static"):
        load_ue_adl(tmp_path, progress=False)


def _turned_copy(src: Path, dst: Path, degrees: float) -> None:
    """Every file of ``src`` with every marker turned about lab z by ``degrees``."""
    rot = Rotation.from_euler("z", degrees, degrees=True).as_matrix()
    for sub in src.iterdir():
        if sub.is_dir():
            (dst / sub.name).mkdir(parents=True)
            for f in sub.glob("*.csv"):
                m = vicon.read(f)
                vicon.write(Motion(m.positions @ rot.T, m.markers, rate=m.rate,
                                   metadata={"subject": sub.name}), dst / sub.name / f.name)
    shutil.copy(src / "participants.csv", dst / "participants.csv")


def test_heading_turns_a_subject_seated_the_other_way(tmp_path: Path) -> None:
    """A subject recorded facing another way in the lab loads, by default, exactly as if
    facing +y (the static shoulder line onto +x); heading="lab" keeps the lab frame."""
    _write_synthetic(tmp_path / "a")
    _turned_copy(tmp_path / "a", tmp_path / "b", 150.0)
    straight = load_ue_adl(tmp_path / "a", progress=False)
    turned = load_ue_adl(tmp_path / "b", progress=False)
    lab = load_ue_adl(tmp_path / "b", progress=False, heading="lab")
    rot = Rotation.from_euler("z", 150.0, degrees=True).as_matrix()
    assert len(straight) == len(turned) == len(lab) == 2
    for m0, m1, m2 in zip(straight.motions, turned.motions, lab.motions, strict=True):
        assert m0.metadata["heading_deg"] == pytest.approx(0.0, abs=1e-6)
        assert m1.metadata["heading_deg"] == pytest.approx(150.0, abs=1e-6)
        np.testing.assert_allclose(m1.positions, m0.positions, atol=1e-8)
        np.testing.assert_allclose(m2.positions, m0.positions @ rot.T, atol=1e-8)
    cols = [f"{p}_{a}" for p in ("start", "target", "anchor") for a in "xyz"]
    np.testing.assert_allclose(turned.trials[cols].to_numpy(float),
                               straight.trials[cols].to_numpy(float), atol=1e-8)
    with pytest.raises(Exception, match="heading must be 'static' or 'lab'"):
        load_ue_adl(tmp_path / "a", progress=False, heading="north")  # type: ignore[call-overload]


def test_real_subjects_all_face_forward(
        real: tuple[MotionDataset, list[tuple[str, str]], Path]) -> None:
    """ADL009 sat facing lab -y (heading 176 degrees); turned, every subject's right shoulder
    is to the +x side of the left and every forward reach moves the fingertip +y."""
    ds, _, _ = real
    heading = {m.metadata["subject"]: m.metadata["heading_deg"] for m in ds.motions}
    assert abs(heading["ADL009"]) > 170 and all(
        abs(h) < 10 for s, h in heading.items() if s != "ADL009")
    for row, m in ds.items():
        right_of_left = m["RSJC"][0] - m["LSJC"][0]
        assert right_of_left[0] > 0.25 and abs(right_of_left[1]) < 0.1, row["trial"]
        if row["task"] == "forward":
            assert row["target_y"] - row["start_y"] > 0.05, row["trial"]

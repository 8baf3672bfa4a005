"""The dataset folder convention: save_dataset / load_dataset and its errors."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from motionreg import Motion, MotionDataset
from motionreg.datasets.folder import load_dataset, save_dataset
from motionreg.errors import DatasetError
from motionreg.io import write_motion


def _dataset() -> MotionDataset:
    rng = np.random.default_rng(0)
    motions = []
    for k in range(4):
        pos = rng.normal(size=(10 + 3 * k, 2, 3))
        pos[rng.random(pos.shape[:2]) < 0.1] = np.nan
        motions.append(Motion(pos, ["HIP", "HAND"], rate=100.0 + k))
    trials = pd.DataFrame({
        "trial": ["t1", "t2", "t3", "t 4/odd"],
        "subject": ["s1", "s1", "s2", "s2"],
        "task": ["forward", "across", "forward", "across"],
        "target_x": [0.1, 0.2, 0.3, 0.4],
    })
    subjects = pd.DataFrame({
        "subject": ["s1", "s2"], "stature_m": [1.62, 1.81], "age": [25, 61], "sex": ["F", "M"],
    })
    return MotionDataset(motions, trials, subjects)


@pytest.mark.parametrize(("fmt", "atol"), [("csv", 1e-10), ("trc", 1e-8), ("c3d", 1e-6)])
def test_round_trip(tmp_path: Path, fmt: str, atol: float) -> None:
    ds = _dataset()  # (ezc3d is a dependency of motionreg: c3d is never skipped)
    root = save_dataset(ds, tmp_path / "data", format=fmt, progress=False)
    back = load_dataset(root, progress=False)
    pd.testing.assert_frame_equal(back.trials, ds.trials)
    pd.testing.assert_frame_equal(back.subjects, ds.subjects)
    pd.testing.assert_frame_equal(back.table(), ds.table())
    assert len(back) == len(ds)
    for a, b, trial in zip(back, ds, ds.trials["trial"], strict=True):
        assert a.allclose(b, atol=atol)
        assert a.name == trial
    # no temporary file left anywhere in the folder
    assert not [p for p in root.rglob("*") if p.name.endswith(".tmp")]


def _write_folder(root: Path, trials: str, subjects: str = "subject,stature_m\ns1,1.7\n") -> None:
    root.mkdir()
    (root / "motions").mkdir()
    write_motion(Motion(np.zeros((3, 1, 3)), ["A"], rate=10.0), root / "motions" / "a.csv")
    (root / "subjects.csv").write_text(subjects)
    (root / "trials.csv").write_text(trials)


def test_unknown_subject_names_trials_line(tmp_path: Path) -> None:
    root = tmp_path / "d"
    _write_folder(root, "trial,subject,file\nt1,s1,motions/a.csv\nt2,s9,motions/a.csv\n")
    with pytest.raises(DatasetError, match="'s9'") as err:
        load_dataset(root, progress=False)
    assert err.value.line == 3
    assert err.value.path == str(root / "trials.csv")
    assert f"{root / 'trials.csv'}:3" in str(err.value)


def test_missing_column(tmp_path: Path) -> None:
    root = tmp_path / "d"
    _write_folder(root, "trial,file\nt1,motions/a.csv\n")
    with pytest.raises(DatasetError, match=r"missing column\(s\) \['subject'\]") as err:
        load_dataset(root, progress=False)
    assert "trials.csv" in str(err.value)
    root2 = tmp_path / "d2"
    _write_folder(root2, "trial,subject,file\nt1,s1,motions/a.csv\n", subjects="id,age\ns1,3\n")
    with pytest.raises(DatasetError, match=r"subjects\.csv"):
        load_dataset(root2, progress=False)


def test_missing_motion_file(tmp_path: Path) -> None:
    root = tmp_path / "d"
    _write_folder(root, "trial,subject,file\nt1,s1,motions/a.csv\nt2,s1,motions/gone.trc\n")
    with pytest.raises(DatasetError, match=r"gone\.trc") as err:
        load_dataset(root, progress=False)
    assert err.value.line == 3 and err.value.field == "file"


def test_missing_table_and_folder(tmp_path: Path) -> None:
    root = tmp_path / "d"
    _write_folder(root, "trial,subject,file\nt1,s1,motions/a.csv\n")
    (root / "subjects.csv").unlink()
    with pytest.raises(DatasetError, match=r"missing table subjects\.csv"):
        load_dataset(root, progress=False)
    with pytest.raises(DatasetError, match="expected a dataset folder"):
        load_dataset(tmp_path / "nowhere", progress=False)


def test_format_column_overrides_extension(tmp_path: Path) -> None:
    root = tmp_path / "d"
    _write_folder(root, "trial,subject,file,format\nt1,s1,motions/a.dat,csv\n")
    (root / "motions" / "a.csv").rename(root / "motions" / "a.dat")
    ds = load_dataset(root, progress=False)
    assert list(ds.trials.columns) == ["trial", "subject"]
    assert ds[0].n_frames == 3

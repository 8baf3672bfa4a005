# ruff: noqa: F811  (pytest fixtures imported from hostile_helpers and used as arguments)
"""Issue 13, item 2: outputs never destroy inputs or escape the folder asked for."""

from __future__ import annotations

import os
import shutil
from pathlib import Path

import numpy as np
import pytest
from hostile_helpers import lift_dir, lift_model, one_error_line, run, unchanged  # noqa: F401

from motionreg import Motion, write_motion
from motionreg.errors import WriteError

POINT = ["--set", "stature_m=1.6", "--set", "phase=to_shelf", "--set", "box_width_m=0.3",
         "--anchor", "0", "0", "0", "--start", "0.25", "0.3", "0.9",
         "--target", "0.2", "0.5", "1.4"]


@pytest.fixture
def trc(tmp_path: Path) -> Path:
    path = tmp_path / "a.trc"
    write_motion(Motion(np.random.default_rng(0).normal(size=(5, 2, 3)), ["A", "B"],
                        rate=10.0), path)
    return path


def _refused(tmp_path: Path, *argv: str, match: str) -> None:
    with unchanged(tmp_path):
        code, err = run(*argv)
    assert code == 2
    assert match in one_error_line(err)


def test_view_onto_its_input(trc: Path, tmp_path: Path) -> None:
    """`view a.trc -o a.trc` overwrote the motion with HTML (exit 0)."""
    _refused(tmp_path, "view", str(trc), "-o", str(trc), match="one of the inputs")


def test_convert_onto_its_input(trc: Path, tmp_path: Path) -> None:
    _refused(tmp_path, "convert", str(trc), str(trc), match="one of the inputs")


def test_fit_onto_the_dataset_table(lift_dir: Path, tmp_path: Path) -> None:
    """`fit ds -o ds/trials.csv` replaced the dataset's table with a model (exit 0)."""
    with unchanged(lift_dir):
        code, err = run("fit", str(lift_dir), "-o", str(lift_dir / "trials.csv"),
                        "--shrinkage", "0", "--hand-curves", "polar")
    assert code == 2 and "input dataset" in one_error_line(err)


def test_predict_onto_its_rows(lift_model: Path, tmp_path: Path) -> None:
    """`predict --rows r.csv -o r.csv` replaced the rows with a motion (exit 0)."""
    rows = tmp_path / "r.csv"
    rows.write_text("stature_m,phase,box_width_m,anchor_x,anchor_y,anchor_z,start_x,start_y,"
                    "start_z,target_x,target_y,target_z\n"
                    "1.6,to_shelf,0.3,0,0,0,0.25,0.3,0.9,0.2,0.5,1.4\n")
    _refused(tmp_path, "predict", str(lift_model), "--rows", str(rows), "-o", str(rows),
             match="one of the inputs")


def test_predict_onto_the_model(lift_model: Path, tmp_path: Path) -> None:
    copy = tmp_path / "m.csv"
    shutil.copy(lift_model, copy)
    _refused(tmp_path, "predict", str(copy), *POINT, "-o", str(copy), match="one of the inputs")


@pytest.mark.parametrize("name", ["../escaped", "/tmp/absolute", "a/b", ""])
def test_row_names_cannot_leave_the_output_folder(lift_model: Path, tmp_path: Path,
                                                  name: str) -> None:
    rows = tmp_path / "r.csv"
    rows.write_text("name,stature_m,phase,box_width_m,anchor_x,anchor_y,anchor_z,start_x,"
                    "start_y,start_z,target_x,target_y,target_z\n"
                    f"ok,1.6,to_shelf,0.3,0,0,0,0.25,0.3,0.9,0.2,0.5,1.4\n"
                    f"{name},1.6,to_shelf,0.3,0,0,0,0.25,0.3,0.9,0.2,0.5,1.4\n")
    out = tmp_path / "out"
    out.mkdir()
    _refused(tmp_path, "predict", str(lift_model), "--rows", str(rows), "-o", str(out),
             match="row 2")
    assert not (tmp_path / "escaped.trc").exists()


def test_missing_parent_folder(trc: Path, tmp_path: Path) -> None:
    _refused(tmp_path, "convert", str(trc), str(tmp_path / "no" / "such" / "b.c3d"),
             match="does not exist")
    with pytest.raises(WriteError, match="does not exist"):
        write_motion(Motion(np.zeros((2, 1, 3)), ["A"], rate=1.0), tmp_path / "no" / "x.trc")


def test_parent_is_a_file(trc: Path, tmp_path: Path) -> None:
    """Today: a FileExistsError traceback."""
    _refused(tmp_path, "convert", str(trc), str(trc / "b.c3d"), match="is a file")


def test_read_only_target_is_not_replaced(trc: Path, tmp_path: Path) -> None:
    target = tmp_path / "locked.c3d"
    write_motion(Motion(np.zeros((2, 1, 3)), ["A"], rate=1.0), target)
    os.chmod(target, 0o444)
    try:
        _refused(tmp_path, "convert", str(trc), str(target), match="read-only")
    finally:
        os.chmod(target, 0o644)

# ruff: noqa: F811  (pytest fixtures imported from hostile_helpers and used as arguments)
"""Issue 13, item 5: values in the wrong unit or out of sense are refused, with the reason."""

from __future__ import annotations

import shutil
from pathlib import Path
from typing import Any

import pandas as pd
import pytest
from hostile_helpers import lift_dir, lift_model, one_error_line, run, unchanged  # noqa: F401

from motionreg import load_dataset
from motionreg.errors import DatasetError, PredictorError
from motionreg.model import MotionModel

BASE = {"stature_m": "1.6", "phase": "to_shelf", "box_width_m": "0.3"}
POINTS = ["--anchor", "0", "0", "0", "--start", "0.25", "0.3", "0.9",
          "--target", "0.2", "0.5", "1.4"]


def _predict(model: Path, tmp_path: Path, **values: str) -> tuple[int, str]:
    sets = [a for k, v in {**BASE, **values}.items() for a in ("--set", f"{k}={v}")]
    with unchanged(tmp_path):
        return run("predict", str(model), *sets, *POINTS, "-o", str(tmp_path / "p.trc"))


@pytest.fixture(scope="module")
def model(lift_model: Path) -> MotionModel:
    return MotionModel.load(lift_model)


def _kw(**over: Any) -> dict[str, Any]:
    kw: dict[str, Any] = {"stature_m": 1.6, "phase": "to_shelf", "box_width_m": 0.3,
                          "anchor": (0, 0, 0), "start": (0.25, 0.3, 0.9),
                          "target": (0.2, 0.5, 1.4)}
    kw.update(over)
    return kw


def test_stature_in_centimetres(lift_model: Path, model: MotionModel, tmp_path: Path) -> None:
    """stature_m=160 predicted a 90 m tall person with only an extrapolation warning."""
    with pytest.raises(PredictorError, match="centimetres"):
        model.predict(**_kw(stature_m=160))
    code, err = _predict(lift_model, tmp_path, stature_m="160")
    assert code == 2 and "centimetres" in one_error_line(err)


@pytest.mark.parametrize("value", ["nan", "inf", "-0.3", "0"])
def test_box_width_nan_inf_negative(lift_model: Path, model: MotionModel, tmp_path: Path,
                                    value: str) -> None:
    """box_width_m=nan wrote 600 NaN cells with exit 0."""
    with pytest.raises(PredictorError, match="box_width_m"):
        model.predict(**_kw(box_width_m=float(value)))
    code, err = _predict(lift_model, tmp_path, box_width_m=value)
    assert code == 2 and "box_width_m" in one_error_line(err)


def test_unknown_predictor_name(lift_model: Path, model: MotionModel, tmp_path: Path) -> None:
    """A misspelled name (statue_m) was ignored."""
    with pytest.raises(PredictorError, match="stature_m"):
        model.predict(**_kw(statue_m=1.6))
    code, err = _predict(lift_model, tmp_path, statue_m="1.6")
    assert code == 2 and "statue_m" in one_error_line(err) and "stature_m" in err


def test_non_numeric_value_on_the_command_line(lift_model: Path, tmp_path: Path) -> None:
    code, err = _predict(lift_model, tmp_path, stature_m="tall")
    line = one_error_line(err)
    assert code == 2 and "stature_m" in line and "row 1" in line


def test_non_numeric_cell_in_rows(lift_model: Path, tmp_path: Path) -> None:
    rows = tmp_path / "r.csv"
    rows.write_text("stature_m,phase,box_width_m,anchor_x,anchor_y,anchor_z,start_x,start_y,"
                    "start_z,target_x,target_y,target_z\n"
                    "1.6,to_shelf,0.3,0,0,0,0.25,0.3,0.9,0.2,0.5,1.4\n"
                    "1.6,to_shelf,0.3,0,0,0,0.25,abc,0.9,0.2,0.5,1.4\n")
    with unchanged(tmp_path):
        code, err = run("predict", str(lift_model), "--rows", str(rows), "-o",
                        str(tmp_path / "out"))
    line = one_error_line(err)
    assert code == 2 and "start_y" in line and "row 2" in line


def _copy(lift_dir: Path, tmp_path: Path) -> Path:
    dst = tmp_path / "ds"
    shutil.copytree(lift_dir, dst)
    return dst


def _edit(path: Path, fn: Any) -> None:
    t = pd.read_csv(path, dtype=str)
    fn(t)
    t.to_csv(path, index=False)


def _bad_dataset(ds: Path, match: str, line: int | None = None) -> None:
    with pytest.raises(DatasetError, match=match) as info:
        load_dataset(ds, progress=False)
    if line is not None:
        assert info.value.line == line
    with unchanged(ds):
        code, err = run("fit", str(ds), "-o", str(ds.parent / "m.model"))
    assert code == 2 and match.split("|")[0] in one_error_line(err)


def test_non_numeric_cell_in_a_numeric_column(lift_dir: Path, tmp_path: Path) -> None:
    """One `tall` turned stature into a categorical and every later prediction failed."""
    ds = _copy(lift_dir, tmp_path)
    _edit(ds / "subjects.csv", lambda t: t.__setitem__("stature_m", ["tall",
                                                                    *t["stature_m"][1:]]))
    _bad_dataset(ds, "stature_m", line=2)


def test_duplicate_subject(lift_dir: Path, tmp_path: Path) -> None:
    ds = _copy(lift_dir, tmp_path)
    _edit(ds / "subjects.csv", lambda t: t.__setitem__("subject", [t["subject"][0]] * len(t)))
    _bad_dataset(ds, "listed twice", line=3)


def test_nan_predictor_names_the_subject(lift_dir: Path, tmp_path: Path) -> None:
    ds = _copy(lift_dir, tmp_path)
    _edit(ds / "subjects.csv", lambda t: t.__setitem__("stature_m", [None,
                                                                    *t["stature_m"][1:]]))
    _bad_dataset(ds, "no value", line=2)


def test_trials_without_rows(lift_dir: Path, tmp_path: Path) -> None:
    ds = _copy(lift_dir, tmp_path)
    header = (ds / "trials.csv").read_text().splitlines()[0]
    (ds / "trials.csv").write_text(header + "\n")
    _bad_dataset(ds, "no rows")


@pytest.mark.parametrize("file", ["/etc/passwd", "../outside.csv", "motions/../../x.csv"])
def test_trial_paths_stay_inside_the_folder(lift_dir: Path, tmp_path: Path, file: str) -> None:
    """file=/etc/passwd was opened and its first line printed."""
    ds = _copy(lift_dir, tmp_path)
    (tmp_path / "outside.csv").write_text("time,A.x,A.y,A.z\n0,0,0,0\n")
    _edit(ds / "trials.csv", lambda t: t.__setitem__("file", [file, *t["file"][1:]]))
    _bad_dataset(ds, "inside the dataset folder", line=2)

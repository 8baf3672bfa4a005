"""Issue 13, item 6: readers agree on odd numbers; options and marker names checked."""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np
import pytest
from hostile_helpers import one_error_line, run, unchanged

from motionreg import Motion, read_motion, write_motion
from motionreg.errors import FileFormatError

BVH = """HIERARCHY
ROOT Hips
{
  OFFSET 0 0 0
  CHANNELS 3 Xposition Yposition Zposition
  JOINT Knee
  {
    OFFSET 0 -1 0
    CHANNELS 1 Xrotation
    End Site
    {
      OFFSET 0 -1 0
    }
  }
}
MOTION
Frames: 3
Frame Time: 0.1
0 1 0 0
VALUE 1 0 10
0 1 0 20
"""


def _motion() -> Motion:
    return Motion(np.arange(18, dtype=float).reshape(3, 2, 3) / 10, ["A", "B"], rate=10.0)


def _text_file(tmp_path: Path, fmt: str, value: str) -> Path:
    """A TRC / Vicon CSV / BVH file whose second frame holds ``value`` in one cell."""
    if fmt == "bvh":
        path = tmp_path / "x.bvh"
        path.write_text(BVH.replace("VALUE", value))
        return path
    path = tmp_path / ("x.trc" if fmt == "trc" else "x.csv")
    write_motion(_motion(), path, format=fmt)
    lines = path.read_text().splitlines()
    row = next(i for i, ln in enumerate(lines) if ln.split("\t" if fmt == "trc" else ",")[0]
               == "2")
    sep = "\t" if fmt == "trc" else ","
    cells = lines[row].split(sep)
    cells[2] = value
    lines[row] = sep.join(cells)
    path.write_text("\n".join(lines) + "\n")
    return path


@pytest.mark.parametrize("fmt", ["trc", "vicon", "bvh"])
@pytest.mark.parametrize("value", ["inf", "-inf", "nan", "Infinity"])
def test_inf_and_nan_are_one_kind_of_gap(tmp_path: Path, fmt: str, value: str) -> None:
    """Vicon kept inf as a coordinate, TRC made it a silent gap, BVH a silent NaN."""
    path = _text_file(tmp_path, fmt, value)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        m = read_motion(path)
    gap = ~np.isfinite(m.positions).all(axis=-1)
    assert gap[1].any() and not gap[0].any() and not gap[2].any()
    assert np.isnan(m.positions[gap]).all()  # a gap is NaN in x, y and z
    mine = [w for w in caught if "nan or inf" in str(w.message)]
    if fmt == "trc" and value == "nan":
        # NaN is TRC's gap word (OpenSim writes gaps so, and so do we): no warning
        assert not mine
    else:
        assert len(mine) == 1 and "1 cell" in str(mine[0].message)


@pytest.mark.parametrize("fmt", ["trc", "vicon", "bvh"])
def test_absurd_magnitude_is_flagged(tmp_path: Path, fmt: str) -> None:
    path = _text_file(tmp_path, fmt, "1e305")
    with pytest.raises(FileFormatError, match="plausible"):
        read_motion(path)
    with unchanged(tmp_path):
        code, err = run("convert", str(path), str(tmp_path / "y.trc"))
    assert code == 2 and "plausible" in one_error_line(err)


def test_bvh_nested_1000_deep(tmp_path: Path) -> None:
    """Today: RecursionError."""
    n = 1000
    text = ["HIERARCHY", "ROOT J0", "{", "OFFSET 0 0 0", "CHANNELS 3 Xposition Yposition "
            "Zposition"]
    for i in range(1, n):
        text += [f"JOINT J{i}", "{", "OFFSET 0 1 0"]
    text += ["}"] * n + ["MOTION", "Frames: 1", "Frame Time: 0.1", "0 0 0"]
    path = tmp_path / "deep.bvh"
    path.write_text("\n".join(text) + "\n")
    with pytest.raises(FileFormatError, match="nested"):
        read_motion(path)
    with unchanged(tmp_path):
        code, err = run("convert", str(path), str(tmp_path / "deep.trc"))
    assert code == 2 and "nested" in one_error_line(err)


def test_misspelled_read_option(tmp_path: Path) -> None:
    """read_motion(path, unit="mm") was silently ignored (the file read in its own unit)."""
    path = tmp_path / "a.trc"
    write_motion(_motion(), path)
    with pytest.raises(FileFormatError, match=r"unknown option\(s\) \['unit'\].*'units'"):
        read_motion(path, unit="mm")


def test_misspelled_write_option(tmp_path: Path) -> None:
    with unchanged(tmp_path), pytest.raises(FileFormatError, match="'precision'"):
        write_motion(_motion(), tmp_path / "a.trc", precison=3)


@pytest.mark.parametrize("fmt, name", [("csv", "A,B"), ("vicon", "A,B"), ("trc", "A\nB"),
                                       ("c3d", ""), ("trc", "A\u2028B"), ("csv", " A"),
                                       ("trc", "A\tB"), ("c3d", "Ä")])
def test_writers_refuse_names_they_could_not_read_back(tmp_path: Path, fmt: str,
                                                       name: str) -> None:
    m = Motion(np.zeros((2, 2, 3)), ["X", name], rate=10.0)
    ext = {"csv": "csv", "vicon": "csv", "trc": "trc", "c3d": "c3d"}[fmt]
    with unchanged(tmp_path), pytest.raises(FileFormatError, match="marker name"):
        write_motion(m, tmp_path / f"m.{ext}", format=fmt)

"""motionreg's plain CSV layout: round trips, bad cells, broken headers."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest

from motionreg import Motion
from motionreg.errors import FileFormatError
from motionreg.io import read_motion, write_motion


def _motion(seed: int = 0) -> Motion:
    rng = np.random.default_rng(seed)
    pos = rng.normal(0.0, 1.0, size=(25, 3, 3))
    pos[rng.random((25, 3)) < 0.2] = np.nan
    pos[3, 1, 2] = np.nan  # a gap in one coordinate only
    return Motion(pos, ["HIP", "KNEE", "R.ANKLE"], rate=50.0, start_time=0.3)


@pytest.mark.parametrize("units", ["m", "mm", "cm", "in"])
def test_round_trip_with_gaps(tmp_path: Path, units: str) -> None:
    m = _motion()
    out = tmp_path / "m.csv"
    write_motion(m, out, units=units)
    back = read_motion(out)
    assert back.markers == m.markers
    assert np.array_equal(np.isnan(back.positions), np.isnan(m.positions))
    # 12 significant digits: 3 m = 118.11 in keeps 9 decimals, 5e-10 in = 1.3e-11 m
    assert back.allclose(m, atol=1e-10)
    assert back.rate == pytest.approx(50.0)
    assert back.metadata["units"] == units
    assert sorted(os.listdir(tmp_path)) == ["m.csv"]
    # the unit really is the file's: values in the file are metres / scale
    body = out.read_text().splitlines()
    assert body[1] == f"# units: {units}"
    first = [float(c) for c in body[3].split(",")[1:4] if c]
    scale = {"m": 1.0, "mm": 1e-3, "cm": 1e-2, "in": 0.0254}[units]
    ok = ~np.isnan(m.positions[0, 0])
    assert np.allclose(np.array(first) * scale, m.positions[0, 0][ok])


def test_units_option_overrides_the_file(tmp_path: Path) -> None:
    m = _motion(1)
    out = tmp_path / "m.csv"
    write_motion(m, out, units="mm")
    back = read_motion(out, units="m")
    assert np.allclose(back.positions, m.positions * 1000.0, equal_nan=True)


def test_hand_written_file(tmp_path: Path) -> None:
    p = tmp_path / "h.csv"
    p.write_text("# units: mm\ntime,A.x,A.y,A.z\n0,1,2,3\n0.1,,nan,6\n\n0.2,7,8,9\n")
    m = read_motion(p)
    assert m.n_frames == 3
    assert np.allclose(m.positions[0, 0], [0.001, 0.002, 0.003])
    assert np.isnan(m.positions[1, 0, :2]).all() and m.positions[1, 0, 2] == 0.006


def test_non_numeric_cell(tmp_path: Path) -> None:
    p = tmp_path / "bad.csv"
    p.write_text("time,A.x,A.y,A.z,B.x,B.y,B.z\n0,1,2,3,4,5,6\n0.1,1,2,3,4,five,6\n")
    with pytest.raises(FileFormatError, match="five") as err:
        read_motion(p)
    assert err.value.line == 3
    assert err.value.field == "B.y"
    assert f"{p}:3" in str(err.value) and "B.y" in str(err.value)


@pytest.mark.parametrize(
    ("header", "match"),
    [
        ("frame,A.x,A.y,A.z", "first column must be 'time'"),
        ("time,A.x,A.y", "three columns per marker"),
        ("time,A.x,A.z,A.y", "M.x,M.y,M.z"),
        ("time,A.x,B.y,A.z", "M.x,M.y,M.z"),
    ],
)
def test_broken_header(tmp_path: Path, header: str, match: str) -> None:
    p = tmp_path / "h.csv"
    n = len(header.split(",")) - 1
    p.write_text(f"# motionreg-csv 1\n{header}\n" + ",".join(["0"] * (n + 1)) + "\n")
    with pytest.raises(FileFormatError, match=match) as err:
        read_motion(p)
    assert err.value.line == 2 and str(p) in str(err.value)


def test_wrong_cell_count_and_no_rows(tmp_path: Path) -> None:
    p = tmp_path / "c.csv"
    p.write_text("time,A.x,A.y,A.z\n0,1,2\n")
    with pytest.raises(FileFormatError, match="expected 4 cells") as err:
        read_motion(p)
    assert err.value.line == 2
    p.write_text("time,A.x,A.y,A.z\n")
    with pytest.raises(FileFormatError, match="no data rows"):
        read_motion(p)
    p.write_text("# only a comment\n")
    with pytest.raises(FileFormatError, match="no header row"):
        read_motion(p)

"""Vicon Nexus "Trajectories" CSV: real files, synthetic files, round trips, errors."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from motionreg import Motion
from motionreg.errors import FileFormatError
from motionreg.io import read_motion, vicon, write_motion


def _vicon_text(
    labels: list[str], rows: list[list[str]], *, rate: str = "100", bom: bool = False,
    unit: str = "mm",
) -> str:
    n = len(labels)
    lines = [
        "Trajectories",
        rate,
        ",," + ",".join(f"{lab},," for lab in labels),
        "Frame,Sub Frame," + ",".join(["X,Y,Z"] * n),
        ",," + ",".join([unit] * (3 * n)),
        *(",".join(r) for r in rows),
    ]
    return ("\ufeff" if bom else "") + "\r\n".join(lines) + "\r\n"


def _small(tmp_path: Path, *, bom: bool = True, name: str = "small.csv") -> Path:
    rows = [
        ["1", "0", "1000", "2000", "3000", "10", "20", "30"],
        ["2", "0", "1001", "2001", "3001", "", "", ""],
        ["3", "0", "1002", "2002", "3002", "12", "22", "32"],
    ]
    p = tmp_path / name
    p.write_text(_vicon_text(["S01:A", "S01:B"], rows, bom=bom), encoding="utf-8")
    return p


@pytest.mark.parametrize("bom", [True, False])
def test_small_file_values_units_gaps(tmp_path: Path, bom: bool) -> None:
    p = _small(tmp_path, bom=bom)
    m = read_motion(p)  # routed to the Vicon reader by its first line
    assert m.metadata["format"] == "vicon"
    assert m.markers == ("A", "B")
    assert m.metadata["subject"] == "S01"
    assert m.rate == 100.0
    np.testing.assert_allclose(m.times, [0.0, 0.01, 0.02])
    np.testing.assert_allclose(m["A"][0], [1.0, 2.0, 3.0])  # mm -> m
    np.testing.assert_allclose(m["B"][2], [0.012, 0.022, 0.032])
    assert np.isnan(m["B"][1]).all() and np.isfinite(m["A"]).all()


def test_keep_subject_prefix(tmp_path: Path) -> None:
    m = vicon.read(_small(tmp_path), strip_subject=False)
    assert m.markers == ("S01:A", "S01:B")


def test_round_trip_random(tmp_path: Path) -> None:
    rng = np.random.default_rng(0)
    pos = rng.uniform(-2.0, 2.0, size=(50, 4, 3))
    pos[rng.random((50, 4)) < 0.1] = np.nan
    m = Motion(pos, ["RSHO1", "RFTP", "STRN", "LFTP"], rate=120.0, metadata={"subject": "P7"})
    out = tmp_path / "rt.csv"
    write_motion(m, out, format="vicon")
    text = out.read_text(encoding="utf-8")
    assert text.splitlines()[0] == "Trajectories"
    assert "P7:RSHO1" in text.splitlines()[2]
    back = read_motion(out)
    assert back.metadata["subject"] == "P7"
    assert back.allclose(m, atol=1e-9)  # 6 decimals of mm
    assert back.rate == pytest.approx(120.0)


def test_writer_subject_option_and_refuses_uneven_times(tmp_path: Path) -> None:
    m = Motion(np.zeros((3, 1, 3)), ["A"], times=[0.0, 0.1, 0.3])
    target = tmp_path / "keep.csv"
    target.write_text("previous content", encoding="utf-8")
    with pytest.raises(FileFormatError, match="evenly spaced"):
        vicon.write(m, target)
    assert target.read_text(encoding="utf-8") == "previous content"  # atomic
    even = Motion(np.ones((3, 1, 3)), ["A"], rate=50.0)
    vicon.write(even, target, subject="Q1", units="m")
    back = vicon.read(target)
    assert back.metadata["subject"] == "Q1" and back.metadata["units"] == "m"
    assert back.allclose(even)


def test_bad_cell_names_file_line_and_marker(tmp_path: Path) -> None:
    rows = [["1", "0", "1", "2", "3", "4", "5", "6"],
            ["2", "0", "1", "2", "3", "4", "oops", "6"]]
    p = tmp_path / "bad.csv"
    p.write_text(_vicon_text(["S:A", "S:B"], rows), encoding="utf-8")
    with pytest.raises(FileFormatError) as info:
        vicon.read(p)
    err = info.value
    assert err.line == 7 and err.field == "B.Y" and err.path == str(p)
    assert "oops" in str(err) and "bad.csv:7" in str(err)


@pytest.mark.parametrize(
    ("mutate", "line", "match"),
    [
        (lambda ls: ["Trajectorie", *ls[1:]], 1, "Trajectories"),
        (lambda ls: [ls[0], "fast", *ls[2:]], 2, "frame rate"),
        (lambda ls: [*ls[:3], "Frame,Sub Frame,X,Y", *ls[4:]], 4, "X,Y,Z"),
        (lambda ls: [*ls[:4], ",,mm,mm,mm,parsec,mm,mm", *ls[5:]], None, "unit"),
        (lambda ls: [*ls[:6], "2,0,1,2,3", *ls[7:]], 7, "cells"),
        (lambda ls: [*ls[:6], "1,0,1,2,3,4,5,6", *ls[7:]], 7, "increase"),
    ],
)
def test_header_and_row_errors(tmp_path: Path, mutate, line, match) -> None:  # type: ignore[no-untyped-def]
    lines = _small(tmp_path, bom=False).read_text(encoding="utf-8").splitlines()
    p = tmp_path / "broken.csv"
    p.write_text("\n".join(mutate(lines)) + "\n", encoding="utf-8")
    with pytest.raises(FileFormatError, match=match) as info:
        vicon.read(p)
    if line is not None:
        assert info.value.line == line


def test_real_reach(ue_adl_dir: Path) -> None:
    f = ue_adl_dir / "ADL001" / "ADL001FR1.csv"
    m = read_motion(f)
    text = f.read_text(encoding="utf-8-sig").splitlines()
    n_rows = sum(1 for ln in text[5:] if ln.strip())
    assert m.n_frames == n_rows and m.rate == 100.0
    assert m.n_markers == 49 and m.metadata["subject"] == "ADL001"
    assert {"RFTP", "LFTP", "STRN", "RUAR1", "LSHO4"} <= set(m.markers)
    # first coordinate of the first row, mm -> m
    first = float(text[5].split(",")[2])
    assert m.positions[0, 0, 0] == pytest.approx(first / 1000.0)
    # anatomical markers are only in the static trial: all gaps in a reach
    assert np.isnan(m["RLEP"]).all() and np.isfinite(m["RFTP"]).all()


def test_real_static_and_round_trip(ue_adl_dir: Path, tmp_path: Path) -> None:
    s = read_motion(ue_adl_dir / "ADL001" / "ADL001_static.csv")
    assert np.isfinite(s["RLEP"]).all() and np.isfinite(s["LSPU"]).all()
    out = tmp_path / "static.csv"
    vicon.write(s, out)
    back = vicon.read(out)
    assert back.allclose(s, atol=1e-9) and back.metadata["subject"] == "ADL001"


def test_rows_with_trailing_comma(tmp_path: Path) -> None:
    plain = vicon.read(_small(tmp_path, bom=False))
    lines = (tmp_path / "small.csv").read_text(encoding="utf-8").splitlines()
    p = tmp_path / "trailing.csv"
    p.write_text("\n".join([*lines[:5], *(ln + "," for ln in lines[5:])]) + "\n",
                 encoding="utf-8")
    assert vicon.read(p).allclose(plain)
    lines[6] += ",7"  # a value beyond the last marker
    p.write_text("\n".join(lines) + "\n", encoding="utf-8")
    with pytest.raises(FileFormatError) as info:
        vicon.read(p)
    assert info.value.line == 7

"""Vicon "Trajectories" CSV: the error branches a user meets with a damaged export.

Each case is a small file written here that differs from a valid export in one
way; the reader must raise :class:`FileFormatError` naming the file, the line
(where there is one) and what was expected.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from motionreg.errors import FileFormatError
from motionreg.io import read_motion, vicon

HEAD = ["Trajectories", "100"]
COORDS = "Frame,Sub Frame,X,Y,Z,X,Y,Z"
UNITS = ",,mm,mm,mm,mm,mm,mm"
ROWS = ["1,0,1,2,3,4,5,6", "2,0,7,8,9,10,11,12"]


def _write(tmp_path: Path, lines: list[str], name: str = "v.csv") -> Path:
    p = tmp_path / name
    p.write_text("\r\n".join(lines) + "\r\n", encoding="utf-8")
    return p


def _valid(labels: str = ",,S:A,,,S:B,,") -> list[str]:
    return [*HEAD, labels, COORDS, UNITS, *ROWS]


def test_the_valid_file_reads() -> None:
    """The baseline of every case below (so each case fails for its one change)."""
    import tempfile

    with tempfile.TemporaryDirectory() as d:
        m = vicon.read(_write(Path(d), _valid()))
    assert m.markers == ("A", "B") and m.n_frames == 2
    np.testing.assert_allclose(m["B"][1], [0.010, 0.011, 0.012])


def test_not_utf8_names_the_byte(tmp_path: Path) -> None:
    p = tmp_path / "latin1.csv"
    text = "\r\n".join(_valid(",,S:Épaule,,,S:B,,")) + "\r\n"
    p.write_bytes(text.encode("latin-1"))
    at = text.index("É")  # one byte per character before it
    with pytest.raises(FileFormatError, match=rf"not UTF-8 text \(invalid .* at byte {at}\)"
                       ) as e:
        read_motion(p, format="vicon")
    assert e.value.path == str(p) and str(p) in str(e.value)


def test_no_marker_labels(tmp_path: Path) -> None:
    p = _write(tmp_path, _valid(",,,,,,,"))
    with pytest.raises(FileFormatError, match="no marker labels on line 3") as e:
        vicon.read(p)
    assert e.value.line == 3 and f"{p}:3" in str(e.value)


def test_a_missing_label_between_two(tmp_path: Path) -> None:
    """Labels in columns 3 and 9: the marker of column 6 has no name."""
    lines = [*HEAD, ",,S:A,,,,,,S:C,,", COORDS + ",X,Y,Z", UNITS + ",mm,mm,mm",
             "1,0,1,2,3,4,5,6,7,8,9"]
    with pytest.raises(FileFormatError, match=r"expected a label in column 6.*'S:C' in column 9"
                       ) as e:
        vicon.read(_write(tmp_path, lines))
    assert e.value.line == 3


def test_label_off_the_three_column_grid(tmp_path: Path) -> None:
    with pytest.raises(FileFormatError, match=r"columns 3, 6, 9.*'S:B' in column 5") as e:
        vicon.read(_write(tmp_path, _valid(",,S:A,,S:B,,,")))
    assert e.value.line == 3 and e.value.field == "S:B"


def test_repeated_names(tmp_path: Path) -> None:
    # the same label twice
    p = _write(tmp_path, _valid(",,S:A,,,S:A,,"))
    with pytest.raises(FileFormatError, match=r"labels \['A'\] repeat once the subject prefix"):
        vicon.read(p)
    with pytest.raises(FileFormatError, match=r"repeated marker labels \['S:A'\]") as e:
        vicon.read(p, strip_subject=False)
    assert e.value.line == 3
    # two subjects with the same marker: distinct with their prefixes, repeated without
    p2 = _write(tmp_path, _valid(",,P1:A,,,P2:A,,"), "two.csv")
    with pytest.raises(FileFormatError, match=r"subjects \['P1', 'P2'\].*strip_subject=False"):
        vicon.read(p2)
    m = vicon.read(p2, strip_subject=False)
    assert m.markers == ("P1:A", "P2:A") and m.metadata["subject"] is None


@pytest.mark.parametrize("tail", [[], [""], ["", "  ", ""]])
def test_no_rows(tmp_path: Path, tail: list[str]) -> None:
    p = _write(tmp_path, [*HEAD, ",,S:A,,,S:B,,", COORDS, UNITS, *tail])
    with pytest.raises(FileFormatError, match="no data rows after the 5 header lines") as e:
        vicon.read(p)
    assert e.value.path == str(p)


def test_short_header(tmp_path: Path) -> None:
    p = tmp_path / "short.csv"
    p.write_text("Trajectories\r\n100\r\n", encoding="utf-8")
    with pytest.raises(FileFormatError, match=r"expected 5 header lines.*found 3"):
        vicon.read(p)


@pytest.mark.parametrize(("rate", "match"), [("0", "positive frame rate, found 0.0"),
                                             ("-100", "positive frame rate"),
                                             ("nan", "positive frame rate")])
def test_rate_must_be_positive(tmp_path: Path, rate: str, match: str) -> None:
    p = _write(tmp_path, ["Trajectories", rate, *_valid()[2:]])
    with pytest.raises(FileFormatError, match=match) as e:
        vicon.read(p)
    assert e.value.line == 2 and e.value.field == "rate"


def test_missing_units_and_unit_override(tmp_path: Path) -> None:
    lines = _valid()
    lines[4] = ",,mm,mm,mm,,,"
    p = _write(tmp_path, lines)
    with pytest.raises(FileFormatError, match="length unit for each of the 6") as e:
        vicon.read(p)
    assert e.value.line == 5
    # the caller may give the unit instead
    m = vicon.read(p, units="m")
    np.testing.assert_allclose(m["A"][0], [1.0, 2.0, 3.0])
    assert m.metadata["units"] == "m"


def test_frame_numbers(tmp_path: Path) -> None:
    p = _write(tmp_path, [*_valid()[:5], ",0,1,2,3,4,5,6"])
    with pytest.raises(FileFormatError, match="frame number") as e:
        vicon.read(p)
    assert e.value.line == 6 and e.value.field == "Frame"
    # a skipped frame: times from the frame numbers, no single rate
    m = vicon.read(_write(tmp_path, [*_valid()[:5], ROWS[0], "4,0,7,8,9,10,11,12"], "g.csv"))
    np.testing.assert_allclose(m.times, [0.0, 0.03])
    assert m.rate is None and m.metadata["first_frame"] == 1


def test_values_after_the_last_marker(tmp_path: Path) -> None:
    p = _write(tmp_path, [*_valid()[:5], ROWS[0] + ",", ROWS[1] + ",99"])
    with pytest.raises(FileFormatError, match="cells") as e:
        vicon.read(p)
    assert e.value.line == 7

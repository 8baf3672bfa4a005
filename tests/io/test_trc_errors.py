"""TRC: the error branches a user meets with a damaged or foreign file.

Each case is a small tab-separated file written here that differs from a valid
one in one way; the reader must raise :class:`FileFormatError` naming the file,
the line and what was expected (or, for a recoverable difference, read it).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from motionreg.errors import FileFormatError
from motionreg.io import read_motion

KEYS = ("DataRate\tCameraRate\tNumFrames\tNumMarkers\tUnits\tOrigDataRate\t"
        "OrigDataStartFrame\tOrigNumFrames")


def _lines(names: str = "A\t\t\tB", n_markers: str = "2", units: str = "mm",
           rows: tuple[str, ...] = ("1\t0.00\t1\t2\t3\t4\t5\t6",
                                    "2\t0.01\t7\t8\t9\t10\t11\t12")) -> list[str]:
    return [
        "PathFileType\t4\t(X/Y/Z)\tx.trc",
        KEYS,
        f"100\t100\t{len(rows)}\t{n_markers}\t{units}\t100\t1\t{len(rows)}",
        f"Frame#\tTime\t{names}",
        "\t\tX1\tY1\tZ1\tX2\tY2\tZ2",
        "",
        *rows,
    ]


def _write(tmp_path: Path, lines: list[str], name: str = "f.trc") -> Path:
    p = tmp_path / name
    p.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return p


def test_the_valid_file_reads(tmp_path: Path) -> None:
    """The baseline of every case below (so each case fails for its one change)."""
    m = read_motion(_write(tmp_path, _lines()))
    assert m.markers == ("A", "B")
    np.testing.assert_allclose(m.times, [0.0, 0.01])
    np.testing.assert_allclose(m["B"][1], [0.010, 0.011, 0.012])


def test_not_utf8_is_an_error_naming_the_byte(tmp_path: Path) -> None:
    """A Latin-1 marker name is refused (it was read as U+FFFD), naming byte and line."""
    p = tmp_path / "latin1.trc"
    p.write_bytes(("\n".join(_lines(names="Épaule\t\t\tB")) + "\n").encode("latin-1"))
    with pytest.raises(FileFormatError, match=r"UTF-8.*0xc9") as e:
        read_motion(p)
    assert e.value.path == str(p) and e.value.line == 4


@pytest.mark.parametrize("names", ["", "\t\t\t\t\t"])
def test_no_marker_names(tmp_path: Path, names: str) -> None:
    p = _write(tmp_path, _lines(names=names, n_markers="0"))
    with pytest.raises(FileFormatError, match="expected marker names on line 4, found none") as e:
        read_motion(p)
    assert e.value.line == 4 and f"{p}:4" in str(e.value)


def test_missing_name_of_the_second_marker(tmp_path: Path) -> None:
    """Two markers of coordinates but one name: the counts disagree, on line 4 or 5."""
    p = _write(tmp_path, _lines(names="A", n_markers="2"))
    with pytest.raises(FileFormatError, match="NumMarkers = 2 but line 4 names 1") as e:
        read_motion(p)
    assert e.value.line == 4 and e.value.field == "NumMarkers"
    lines = _lines(names="A")
    lines[1] = lines[1].replace("NumMarkers\t", "")  # no NumMarkers to compare with
    lines[2] = lines[2].replace("\t2\tmm", "\tmm")
    with pytest.raises(FileFormatError, match=r"expected 3 coordinate labels.*found 6") as e:
        read_motion(_write(tmp_path, lines, "g.trc"))
    assert e.value.line == 5


def test_repeated_names(tmp_path: Path) -> None:
    p = _write(tmp_path, _lines(names="A\t\t\tA"))
    with pytest.raises(FileFormatError, match=r"repeated: \['A'\]") as e:
        read_motion(p)
    assert e.value.line == 4 and e.value.path == str(p)


@pytest.mark.parametrize("tail", [(), ("",), ("\t\t", "  ")])
def test_no_rows(tmp_path: Path, tail: tuple[str, ...]) -> None:
    lines = [*_lines(rows=()), *tail]
    p = _write(tmp_path, lines)
    with pytest.raises(FileFormatError, match="no data rows after the header") as e:
        read_motion(p)
    assert e.value.line == 6


def test_fewer_than_five_lines(tmp_path: Path) -> None:
    p = _write(tmp_path, _lines()[:3])
    with pytest.raises(FileFormatError, match=r"at least 5 header lines.*found 3"):
        read_motion(p)


def test_line_four_must_start_with_frame(tmp_path: Path) -> None:
    lines = _lines()
    lines[3] = "Time\tFrame#\tA\t\t\tB"
    with pytest.raises(FileFormatError, match="start with 'Frame#' and 'Time'") as e:
        read_motion(_write(tmp_path, lines))
    assert e.value.line == 4


def test_units_missing_or_overridden(tmp_path: Path) -> None:
    lines = _lines()
    lines[1] = KEYS.replace("\tUnits", "")
    lines[2] = "100\t100\t2\t2\t100\t1\t2"
    p = _write(tmp_path, lines)
    with pytest.raises(FileFormatError, match="'Units' header value") as e:
        read_motion(p)
    assert e.value.line == 2 and e.value.field == "Units"
    m = read_motion(p, units="cm")
    np.testing.assert_allclose(m["A"][0], [0.01, 0.02, 0.03])


def test_values_line_shorter_than_keys(tmp_path: Path) -> None:
    lines = _lines()
    lines[2] = "100\t100\t2"
    with pytest.raises(FileFormatError, match="names 8 header values but line 3 has 3") as e:
        read_motion(_write(tmp_path, lines))
    assert e.value.line == 3


def test_times_must_increase_and_frames_stand_in_for_missing_times(tmp_path: Path) -> None:
    rows = ("1\t0.01\t1\t2\t3\t4\t5\t6", "2\t0.01\t7\t8\t9\t10\t11\t12")
    with pytest.raises(FileFormatError, match="strictly increasing times") as e:
        read_motion(_write(tmp_path, _lines(rows=rows)))
    assert e.value.line == 8 and e.value.field == "Time"
    # no Time column values: times from Frame# and the DataRate
    rows = ("3\t\t1\t2\t3\t4\t5\t6", "5\t\t7\t8\t9\t10\t11\t12")
    m = read_motion(_write(tmp_path, _lines(rows=rows), "frames.trc"))
    np.testing.assert_allclose(m.times, [0.0, 0.02])
    # neither: an error on the first such row
    rows = ("\t\t1\t2\t3\t4\t5\t6", "2\t0.01\t7\t8\t9\t10\t11\t12")
    with pytest.raises(FileFormatError, match=r"Time .*or at least a Frame#") as e:
        read_motion(_write(tmp_path, _lines(rows=rows), "neither.trc"))
    assert e.value.line == 7

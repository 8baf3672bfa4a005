"""TRC reading and writing: real comma-separated file, round trips, broken headers."""

from __future__ import annotations

import os
import warnings
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from conftest import shared_path
from motionreg import Motion
from motionreg.errors import FileFormatError
from motionreg.io import read_motion, write_motion


def _motion(rng: np.random.Generator, n_frames: int = 30, n_markers: int = 4) -> Motion:
    pos = rng.normal(0.0, 1.0, size=(n_frames, n_markers, 3))
    pos[rng.random((n_frames, n_markers)) < 0.15] = np.nan
    times = np.cumsum(rng.uniform(0.005, 0.02, size=n_frames))  # uneven times survive too
    return Motion(pos, [f"MK{j}" for j in range(n_markers)], times=times)


def _header(rate: str = "100", names: str = "A\t\t\tB", n_markers: str = "2",
            coords: str = "\t\tX1\tY1\tZ1\tX2\tY2\tZ2") -> list[str]:
    return [
        "PathFileType\t4\t(X/Y/Z)\tx.trc",
        "DataRate\tCameraRate\tNumFrames\tNumMarkers\tUnits\tOrigDataRate\tOrigDataStartFrame"
        "\tOrigNumFrames",
        f"{rate}\t{rate}\t2\t{n_markers}\tmm\t100\t1\t2",
        f"Frame#\tTime\t{names}",
        coords,
        "",
    ]


ROWS = ["1\t0.00\t1\t2\t3\t4\t5\t6", "2\t0.01\t7\t8\t9\t10\t11\t12"]


def _write(tmp_path: Path, lines: list[str], name: str = "f.trc") -> Path:
    p = tmp_path / name
    p.write_text("\n".join(lines) + "\n")
    return p


def test_real_file(pyomeca_dir: Path) -> None:
    path = pyomeca_dir / "markers.trc"
    with pytest.warns(UserWarning) as rec:
        m = read_motion(path)
    msg = str(rec[0].message)
    assert "652" in msg and "93" in msg and str(path) in msg
    assert m.n_frames == 93 and m.n_markers == 51
    assert m.rate == pytest.approx(100.0)
    assert m.markers[0] == "ASISl" and m.markers[-1] == "boite_arriere_gauche"
    assert m.metadata["units"] == "mm"
    # independent reference: the first and last data lines parsed by hand, mm -> m
    lines = path.read_text().splitlines()
    for lineno, frame in ((7, 0), (len(lines), 92)):
        cells = lines[lineno - 1].split(",")
        expect = np.array([float(c) if c else np.nan for c in cells[2 : 2 + 153]]) / 1000
        assert np.allclose(m.positions[frame].ravel(), expect, rtol=0, atol=1e-12,
                           equal_nan=True)
        assert m.times[frame] == pytest.approx(float(cells[1]))


def test_real_round_trip(tmp_path: Path) -> None:
    path = shared_path("pyomeca_boxlift", "markers.trc")
    with pytest.warns(UserWarning):
        m = read_motion(path)
    out = tmp_path / "copy.trc"
    write_motion(m, out)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # our own file is consistent: no warning
        back = read_motion(out)
    assert back.allclose(m, atol=1e-12)


@pytest.mark.parametrize("units", ["mm", "m", "cm", "in"])
def test_round_trip(tmp_path: Path, units: str) -> None:
    m = _motion(np.random.default_rng(0))
    out = tmp_path / "rt.trc"
    write_motion(m, out, units=units)
    back = read_motion(out)
    assert back.metadata["units"] == units
    assert back.markers == m.markers
    assert np.array_equal(np.isnan(back.positions), np.isnan(m.positions))
    # 10 significant digits: |x| < 5 m in inches loses at most 5e-8 in = 1.3e-9 m
    assert back.allclose(m, atol=1e-8)
    assert sorted(os.listdir(tmp_path)) == ["rt.trc"]
    text = out.read_text().splitlines()
    assert text[0].startswith("PathFileType\t4\t(X/Y/Z)\trt.trc")
    assert text[3].split("\t")[:6] == ["Frame#", "Time", "MK0", "", "", "MK1"]


def test_comma_separated_equals_tab_separated(tmp_path: Path) -> None:
    m = _motion(np.random.default_rng(1))
    tab = tmp_path / "tab.trc"
    write_motion(m, tab)
    comma = tmp_path / "comma.trc"
    comma.write_text(tab.read_text().replace("\t", ","))
    assert read_motion(comma).allclose(read_motion(tab), atol=0)


def test_empty_and_missing_cells_are_gaps(tmp_path: Path) -> None:
    p = _write(tmp_path, [*_header(), "1\t0.00\t1\t\t3\t4\t5\t6", "2\t0.01\t7\t8\t9"])
    m = read_motion(p)
    assert np.isnan(m.positions[0, 0]).all()  # one empty coordinate gaps the marker
    assert np.isnan(m.positions[1, 1]).all()  # trailing cells absent
    assert np.allclose(m.positions[0, 1], [0.004, 0.005, 0.006])
    assert np.allclose(m.positions[1, 0], [0.007, 0.008, 0.009])


def test_frame_count_mismatch_warns(tmp_path: Path) -> None:
    p = _write(tmp_path, [*_header(), *ROWS, "3\t0.02\t1\t2\t3\t4\t5\t6"])
    with pytest.warns(UserWarning, match=r"NumFrames = 2 but 3 data rows"):
        m = read_motion(p)
    assert m.n_frames == 3


@pytest.mark.parametrize(
    ("lines", "line", "what"),
    [
        ([_header()[0], *_header()[2:], *ROWS], 2, "DataRate"),  # DataRate line missing
        ([*_header(rate="fast"), *ROWS], 3, "DataRate"),
        ([*_header(rate="-5"), *ROWS], 3, "DataRate"),
        ([*_header(n_markers="3"), *ROWS], 4, "NumMarkers"),
        ([*_header(coords="\t\tX1\tY1\tZ1\tX2"), *ROWS], 5, "coordinate"),
        (["Version 1", *_header()[1:], *ROWS], 1, "PathFileType"),
    ],
)
def test_broken_header(tmp_path: Path, lines: list[str], line: int, what: str) -> None:
    p = _write(tmp_path, lines)
    with pytest.raises(FileFormatError, match=what) as err:
        read_motion(p)
    assert err.value.line == line
    assert f"{p}:{line}" in str(err.value)


@pytest.mark.parametrize("names", ["A\t\tB", "A\tB", "\tA\t\tB\t"])
def test_marker_names_not_every_third_column(tmp_path: Path, names: str) -> None:
    """OpenSim reads the names in order, wherever the cells are (Mokka's exports)."""
    standard = read_motion(_write(tmp_path, [*_header(), *ROWS], "std.trc"))
    other = read_motion(_write(tmp_path, [*_header(names=names), *ROWS], "other.trc"))
    assert other.markers == standard.markers == ("A", "B")
    assert other.allclose(standard, atol=0)


@pytest.mark.parametrize("name", ["osim_std_walking2_markers.trc",
                                  "osim_subject01_synthetic_marker_data.trc",
                                  "osim_futureOrientationInverseKinematics.trc"])
def test_real_files_with_names_off_the_third_columns(name: str) -> None:
    path = shared_path("io_corpus", "trc", name)
    lines = path.read_text().splitlines()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # std_walking2: Time column vs DataRate
        m = read_motion(path)
    expected = [c.strip() for c in lines[3].split("\t")[2:] if c.strip()]
    assert list(m.markers) == expected
    assert m.n_markers == int(lines[2].split("\t")[3])
    # the first data row, parsed by hand: marker j is in columns 3j+2 .. 3j+4
    first = next(ln for ln in lines[5:] if ln.strip())
    cells = [float(c) if c.strip() else np.nan for c in first.split("\t")[2:]]
    unit = {"mm": 1e-3, "m": 1.0}[lines[2].split("\t")[4]]
    row = np.array((cells + [np.nan] * 3 * m.n_markers)[: 3 * m.n_markers]) * unit
    assert np.allclose(m.positions[0].ravel(), row, rtol=0, atol=1e-12, equal_nan=True)


def test_double_tabs_in_the_header_and_datarate_times() -> None:
    """Rajagopal's markers_walk.trc: header values separated by double tabs."""
    m = read_motion(shared_path("io_corpus", "trc", "osim_markers_walk.trc"))
    assert m.rate == 100.0 and m.metadata["units"] == "mm" and m.n_markers == 41
    assert m.n_frames == 238 and m.times[0] == 0.0


def test_rounded_time_column_gives_the_datarate(tmp_path: Path) -> None:
    """Times rounded to 3 decimals at 119.88 Hz: the rate is DataRate, the times follow it."""
    rate = 119.88012
    rows = [f"{k + 1}\t{round(k / rate, 3)}\t1\t2\t3\t4\t5\t6" for k in range(50)]
    with pytest.warns(UserWarning, match="NumFrames = 2 but 50"):
        m = read_motion(_write(tmp_path, [*_header(rate=str(rate)), *rows]))
    assert m.rate == rate
    assert np.allclose(m.times, np.arange(50) / rate, rtol=0, atol=1e-12)


def test_time_column_at_another_rate_is_followed_with_a_warning(tmp_path: Path) -> None:
    rows = [f"{k + 1}\t{k * 0.04:.2f}\t1\t2\t3\t4\t5\t6" for k in range(20)]
    with pytest.warns(UserWarning, match=r"Time column .* disagrees with DataRate = 250"), \
            warnings.catch_warnings():
        warnings.filterwarnings("ignore", message=".*NumFrames")
        m = read_motion(_write(tmp_path, [*_header(rate="250"), *rows]))
    assert np.allclose(m.times, np.arange(20) * 0.04)


def test_crlf_and_e_notation(tmp_path: Path) -> None:
    lines = [*_header(), "1\t0.00\t1E+00\t2.0e0\t3\t4\t5\t6", "2\t0.01\t7\t8\t9\t1e1\t11\t12"]
    p = tmp_path / "crlf.trc"
    p.write_bytes(("\r\n".join(lines) + "\r\n").encode())
    m = read_motion(p)
    assert np.allclose(m.positions[:, 0], [[0.001, 0.002, 0.003], [0.007, 0.008, 0.009]])
    assert m.positions[1, 1, 0] == pytest.approx(0.010)


def test_non_numeric_cell_names_line_and_marker(tmp_path: Path) -> None:
    p = _write(tmp_path, [*_header(), ROWS[0], "2\t0.01\t7\t8\t9\t10\toops\t12"])
    with pytest.raises(FileFormatError, match="oops") as err:
        read_motion(p)
    assert err.value.line == 8
    assert err.value.field is not None and "B" in err.value.field and "Y" in err.value.field
    assert f"{p}:8" in str(err.value)


def test_extra_values_in_a_row(tmp_path: Path) -> None:
    p = _write(tmp_path, [*_header(), ROWS[0] + "\t99", ROWS[1]])
    with pytest.raises(FileFormatError, match="expected 8 cells") as err:
        read_motion(p)
    assert err.value.line == 7


def test_unknown_unit(tmp_path: Path) -> None:
    lines = _header()
    lines[2] = lines[2].replace("mm", "parsec")
    with pytest.raises(FileFormatError, match="unknown length unit"):
        read_motion(_write(tmp_path, [*lines, *ROWS]))


def _read_with_opensim(path: Path, n_markers: int) -> tuple[Any, np.ndarray]:
    opensim = pytest.importorskip("opensim")
    table = opensim.TimeSeriesTableVec3(str(path))
    rows = [table.getRowAtIndex(i) for i in range(table.getNumRows())]
    xyz = np.array([[[row[j][0], row[j][1], row[j][2]] for j in range(n_markers)]
                    for row in rows])
    return table, xyz


def test_our_trc_read_by_opensim(tmp_path: Path) -> None:
    """OpenSim's own TRCFileAdapter (the opensim package) reads what we write."""
    pytest.importorskip("opensim")
    m = _motion(np.random.default_rng(8))
    pos = m.positions.copy()
    pos[:, -1] = np.nan_to_num(pos[:, -1], nan=0.25)  # no gap at the end of a row (below)
    m = Motion(pos, m.markers, rate=120.0, start_time=0.5)
    out = tmp_path / "ours.trc"
    write_motion(m, out, units="mm")
    table, xyz = _read_with_opensim(out, m.n_markers)
    assert list(table.getColumnLabels()) == list(m.markers)
    assert float(table.getTableMetaDataAsString("DataRate")) == pytest.approx(120.0)
    assert table.getTableMetaDataAsString("Units") == "mm"
    assert np.allclose(np.array(table.getIndependentColumn()), m.times, rtol=0, atol=1e-9)
    xyz /= 1000.0
    assert np.isnan(m.positions).any()
    assert np.array_equal(np.isnan(xyz), np.isnan(m.positions))
    # 10 significant digits of mm: 1e-9 m for |x| < 10 m
    assert np.allclose(xyz, m.positions, rtol=0, atol=1e-8, equal_nan=True)


def test_our_trc_with_a_gap_ending_a_row_read_by_opensim(tmp_path: Path) -> None:
    pytest.importorskip("opensim")
    pos = np.ones((3, 2, 3))
    pos[1, 1] = np.nan
    m = Motion(pos, ["A", "B"], rate=100.0)
    out = tmp_path / "gap.trc"
    write_motion(m, out)
    _, xyz = _read_with_opensim(out, 2)
    assert np.isnan(xyz[1, 1]).all()

"""`motionreg info` and the reading side of `motionreg convert` (skip frames, BVH units)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from conftest import shared_path
from motionreg import Motion
from motionreg.cli import main
from motionreg.io import read_motion, write_motion


def _motion() -> Motion:
    rng = np.random.default_rng(3)
    pos = rng.uniform(-1, 1, size=(25, 3, 3))
    pos[2:7, 1] = np.nan  # 5 frames missing for B
    pos[10, 2] = np.nan  # 1 for C
    return Motion(pos, ["A", "B", "C"], rate=50.0, start_time=0.2)


def test_info_json_of_a_written_file(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / "m.c3d"
    write_motion(_motion(), path)
    assert main(["info", str(path), "--json"]) == 0
    info = json.loads(capsys.readouterr().out)
    assert info["frames"] == 25 and info["rate_hz"] == pytest.approx(50.0)
    assert info["start_s"] == pytest.approx(0.2) and info["duration_s"] == pytest.approx(0.48)
    assert info["markers"] == ["A", "B", "C"]
    assert info["gap_frames_per_marker"] == {"A": 0, "B": 5, "C": 1}
    assert info["gap_fraction"] == pytest.approx(6 / 75)
    assert info["units"] == "mm" and info["analog_channels"] == 0


def test_info_text_of_a_real_file(capsys: pytest.CaptureFixture[str]) -> None:
    path = shared_path("pyomeca_boxlift", "markers_analogs.c3d")
    assert main(["info", str(path)]) == 0
    out = capsys.readouterr().out
    assert "580 at 100 Hz" in out and "51, units in file: mm" in out
    assert "38 channels at 2000 Hz" in out
    assert len(out.splitlines()) <= 25  # one screen


def test_convert_warns_what_it_drops(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = shared_path("pyomeca_boxlift", "markers_analogs.c3d")
    out = tmp_path / "copy.c3d"
    assert main(["convert", str(path), str(out)]) == 0
    assert "not converted: 38 analog channels (2000 Hz)" in capsys.readouterr().err
    assert read_motion(out).allclose(read_motion(path), atol=1e-6)


def test_convert_skip_frames(tmp_path: Path) -> None:
    src = tmp_path / "m.trc"
    write_motion(_motion(), src)
    out = tmp_path / "skipped.trc"
    assert main(["convert", str(src), str(out), "--skip-frames", "3"]) == 0
    a, b = read_motion(src), read_motion(out)
    assert b.n_frames == a.n_frames - 3
    assert np.allclose(b.times, a.times[3:])
    assert np.array_equal(b.positions, a.positions[3:], equal_nan=True)
    assert main(["convert", str(src), str(tmp_path / "x.trc"), "--skip-frames", "25"]) == 2


def test_bvh_in_inches_refused_in_metres(tmp_path: Path,
                                         capsys: pytest.CaptureFixture[str]) -> None:
    """CMU 01_01 read in metres is 24 m tall: refused, with the CMU unit suggested."""
    path = shared_path("io_corpus", "bvh", "fairmotion_01_01.bvh")
    out = tmp_path / "o.trc"
    assert main(["convert", str(path), str(out)]) == 2
    err = capsys.readouterr().err
    assert str(path) in err and "--length-unit 0.05644" in err and "24.1 m tall" in err
    assert not out.exists()
    assert main(["convert", str(path), str(out), "--length-unit", "0.05644",
                 "--skip-frames", "1"]) == 0
    m = read_motion(out)
    full = read_motion(path, length_unit=0.05644)
    assert m.n_frames == full.n_frames - 1  # the T-pose frame dropped
    assert np.allclose(m.positions, full.positions[1:], atol=1e-9)
    height = np.nanmedian(np.ptp(m.positions[..., 2], axis=1))
    assert 1.2 < height < 2.0

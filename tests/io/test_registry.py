"""The format registry: detection, unknown formats, read-only formats, atomic writes."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import numpy as np
import pytest

import motionreg.io.csv as csv_io
from motionreg import Motion
from motionreg.errors import FileFormatError
from motionreg.io import FORMATS, atomic_path, format_for, read_motion, write_motion


def _motion() -> Motion:
    rng = np.random.default_rng(0)
    return Motion(rng.normal(size=(12, 2, 3)), ["A", "B"], rate=60.0)


@pytest.mark.parametrize(
    ("name", "fmt"),
    [("a.c3d", "c3d"), ("a.C3D", "c3d"), ("b.trc", "trc"), ("c.bvh", "bvh"),
     ("d.csv", "csv"), ("dir.x/e.TRC", "trc")],
)
def test_format_from_extension(name: str, fmt: str) -> None:
    assert format_for(name, reading=False) == fmt
    assert fmt in FORMATS


def test_vicon_is_sniffed(tmp_path: Path) -> None:
    vicon = tmp_path / "v.csv"
    vicon.write_text("Trajectories\n100\n,,S:A,,,S:B\nFrame,Sub Frame,X,Y,Z\n")
    assert format_for(vicon, reading=True) == "vicon"
    bom = tmp_path / "bom.csv"
    bom.write_bytes("\ufeffTrajectories,,,\n100\n".encode())
    assert format_for(bom, reading=True) == "vicon"
    plain = tmp_path / "p.csv"
    write_motion(_motion(), plain)
    assert format_for(plain, reading=True) == "csv"
    assert format_for(vicon, reading=False) == "csv"  # writing .csv: the plain layout
    assert format_for(vicon, "csv", reading=True) == "csv"  # explicit format wins


def test_unknown_extension_and_format(tmp_path: Path) -> None:
    with pytest.raises(FileFormatError, match=r"extension '\.xyz'") as err:
        read_motion(tmp_path / "m.xyz")
    assert "m.xyz" in str(err.value) and ".c3d" in str(err.value)
    with pytest.raises(FileFormatError, match=r"extension '\(none\)'"):
        format_for(tmp_path / "noext", reading=True)
    with pytest.raises(FileFormatError, match="unknown motion format 'fbx'"):
        read_motion(tmp_path / "m.csv", format="fbx")


def test_missing_file(tmp_path: Path) -> None:
    with pytest.raises(FileNotFoundError, match="no such motion file"):
        read_motion(tmp_path / "absent.trc")


def test_bvh_is_not_writable(tmp_path: Path) -> None:
    with pytest.raises(FileFormatError, match="read but not written") as err:
        write_motion(_motion(), tmp_path / "m.bvh")
    assert "m.bvh" in str(err.value)
    with pytest.raises(FileFormatError, match="read but not written"):
        write_motion(_motion(), tmp_path / "m.csv", format="bvh")
    assert not any(tmp_path.iterdir())


def test_atomic_path_failure_keeps_existing(tmp_path: Path) -> None:
    target = tmp_path / "keep.csv"
    target.write_text("precious")

    def failing_write(motion: Motion, path: Path, **_: Any) -> None:
        with atomic_path(path) as tmp:
            tmp.write_text("half a fi")
            raise RuntimeError("disk on fire")

    mp = pytest.MonkeyPatch()
    with mp.context() as m:
        m.setattr(csv_io, "write", failing_write)
        with pytest.raises(RuntimeError, match="disk on fire"):
            write_motion(_motion(), target)
    assert target.read_text() == "precious"
    assert sorted(os.listdir(tmp_path)) == ["keep.csv"]


@pytest.mark.parametrize("ext", [".csv", ".trc", ".c3d"])
def test_real_writers_fail_atomically(tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                      ext: str) -> None:
    """Make the writer's last step fail after writing part of the file."""
    target = tmp_path / f"keep{ext}"
    target.write_bytes(b"precious")
    if ext == ".c3d":
        import ezc3d  # a dependency of motionreg, not optional

        def partial_c3d(self: Any, path: str, **_: Any) -> None:
            Path(path).write_bytes(b"\x02\x50half")
            raise RuntimeError("disk on fire")

        monkeypatch.setattr(ezc3d.c3d, "write", partial_c3d)
    else:
        def partial_text(self: Path, data: str, *args: Any, **kwargs: Any) -> int:
            with open(self, "w") as fh:
                fh.write(data[: len(data) // 2])
            raise OSError("disk full")

        monkeypatch.setattr(Path, "write_text", partial_text)
    with pytest.raises((RuntimeError, OSError)):
        write_motion(_motion(), target)
    monkeypatch.undo()
    assert target.read_bytes() == b"precious"
    assert sorted(os.listdir(tmp_path)) == [target.name]
    write_motion(_motion(), target)  # and a normal write then replaces it
    assert read_motion(target).allclose(_motion(), atol=1e-6)

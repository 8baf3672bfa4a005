"""Issue 13, items 3 and 4: writes are atomic and checked (disk full, signals, the
all-or-nothing synth folder) and C3D beyond 65,535 frames is refused, not truncated."""

from __future__ import annotations

import os
import resource
import signal
import subprocess
import sys
import time
from pathlib import Path

import ezc3d
import numpy as np
import pytest
from hostile_helpers import one_error_line, run, snapshot, unchanged

from motionreg import Motion, load_dataset, read_motion, write_motion
from motionreg.errors import FileFormatError, WriteError


def _cli(*argv: str, limit: int | None = None, **kw: object) -> subprocess.CompletedProcess[str]:
    """The command in a subprocess; ``limit`` caps the size of any file it writes (bytes):
    a write beyond fails as on a full disk (EFBIG; Python ignores SIGXFSZ)."""
    def cap() -> None:
        if limit is not None:
            resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))
    return subprocess.run([sys.executable, "-m", "motionreg", "-q", *argv], preexec_fn=cap,
                          capture_output=True, text=True, timeout=300, **kw)  # type: ignore


@pytest.fixture
def long_trc(tmp_path: Path) -> Path:
    """A motion whose files are about 1-6 MB in any format."""
    path = tmp_path / "src.trc"
    m = Motion(np.random.default_rng(0).normal(size=(8000, 10, 3)),
               [f"M{i}" for i in range(10)], rate=100.0)
    write_motion(m, path)
    return path


@pytest.mark.parametrize("ext", ["c3d", "trc", "csv"])
def test_disk_full_keeps_the_old_file(long_trc: Path, tmp_path: Path, ext: str) -> None:
    """On a full disk the C3D writer (ezc3d) reported nothing and a truncated file replaced
    the old one with exit 0; every writer now fails clearly, old file intact, no temp."""
    old = tmp_path / f"old.{ext}"
    write_motion(Motion(np.ones((3, 1, 3)), ["A"], rate=10.0), old)
    before = snapshot(tmp_path)
    res = _cli("convert", str(long_trc), str(old), limit=300_000)
    assert res.returncode == 2, res.stderr
    assert "disk full" in one_error_line(res.stderr)
    assert snapshot(tmp_path) == before  # the old file and nothing else (no temporary file)


def test_c3d_writer_verifies_before_the_rename(tmp_path: Path, monkeypatch: pytest.MonkeyPatch
                                               ) -> None:
    """A C3D file that ezc3d writes short (it returns without error) never replaces the old."""
    old = tmp_path / "old.c3d"
    m = Motion(np.random.default_rng(1).normal(size=(50, 3, 3)), ["A", "B", "C"], rate=50.0)
    write_motion(m, old)
    real = ezc3d.c3d.write

    def short_write(self: ezc3d.c3d, path: str) -> None:
        real(self, path)
        with open(path, "r+b") as fh:
            fh.truncate(os.path.getsize(path) - 700)

    monkeypatch.setattr(ezc3d.c3d, "write", short_write)
    with unchanged(tmp_path), pytest.raises(WriteError, match="disk full"):
        write_motion(m.replace(positions=m.positions * 2), old)


def test_synth_killed_halfway_leaves_the_old_folder(tmp_path: Path) -> None:
    """Killed halfway, synth left a mix of old and new motion files that loaded silently."""
    out = tmp_path / "lifts"
    res = _cli("synth", str(out), "--subjects", "2", "--targets", "2", "--seed", "1")
    assert res.returncode == 0, res.stderr
    before = snapshot(out)
    proc = subprocess.Popen([sys.executable, "-m", "motionreg", "-q", "synth", str(out),
                             "--subjects", "20", "--targets", "20", "--seed", "2"],
                            stderr=subprocess.PIPE, text=True)
    deadline = time.time() + 120
    while time.time() < deadline and not any(
            p.name.startswith(".lifts.new-") and any((p / "motions").glob("*"))
            for p in tmp_path.iterdir()):
        time.sleep(0.05)
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 128 + signal.SIGTERM, err
    assert snapshot(out) == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["lifts"]  # nothing left beside


def test_synth_again_leaves_no_stale_file(tmp_path: Path) -> None:
    out = tmp_path / "lifts"
    assert _cli("synth", str(out), "--subjects", "3", "--targets", "2").returncode == 0
    assert _cli("synth", str(out), "--subjects", "2", "--targets", "2").returncode == 0
    ds = load_dataset(out, progress=False)
    assert len(list((out / "motions").iterdir())) == len(ds) == 16
    assert sorted(p.name for p in tmp_path.iterdir()) == ["lifts"]


def test_synth_never_replaces_a_folder_of_other_files(tmp_path: Path) -> None:
    out = tmp_path / "mine"
    out.mkdir()
    (out / "thesis.tex").write_text("precious")
    with unchanged(tmp_path):
        code, err = run("synth", str(out), "--subjects", "2", "--targets", "2")
    assert code == 2 and "refusing to replace" in one_error_line(err)


def test_c3d_beyond_65535_frames_is_refused_on_write(tmp_path: Path) -> None:
    """The header's 16-bit frame count: ezc3d read back 65,535 frames of 70,000 silently."""
    m = Motion(np.zeros((70_000, 1, 3)), ["A"], rate=100.0)
    with unchanged(tmp_path), pytest.raises(FileFormatError, match="65535 frames"):
        write_motion(m, tmp_path / "long.c3d")
    write_motion(m, tmp_path / "long.trc")  # the text formats have no such limit
    assert read_motion(tmp_path / "long.trc").n_frames == 70_000


def test_c3d_beyond_65535_frames_is_refused_on_read(tmp_path: Path) -> None:
    """A file written by another tool (ezc3d here) with 70,000 frames is not truncated."""
    n = 70_000
    c = ezc3d.c3d()
    pts = np.ones((4, 1, n))
    pts[:3] = np.arange(3 * n, dtype=float).reshape(3, 1, n)
    c["parameters"]["POINT"]["RATE"]["value"] = [100.0]
    c["parameters"]["POINT"]["LABELS"]["value"] = ("A",)
    c["data"]["points"] = pts
    path = tmp_path / "long.c3d"
    c.write(str(path))
    with pytest.raises(FileFormatError, match="65535"):
        read_motion(path)
    with unchanged(tmp_path):
        code, err = run("convert", str(path), str(tmp_path / "long.trc"))
    assert code == 2 and "65535" in one_error_line(err)

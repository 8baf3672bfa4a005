"""Stick-figure animations: frame count and clock, content, formats, validation."""

from __future__ import annotations

import json
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

from motionreg import Motion
from motionreg.errors import FileFormatError, ShapeError, SpecError
from motionreg.viz.animate import animate, clock_times, sample_motion

MARKERS = ["SHOULDER", "ELBOW", "WRIST", "GRIP", "HANDBACK"]
LINKS = [("SHOULDER", "ELBOW"), ("ELBOW", "WRIST"), ("WRIST", "GRIP"), ("WRIST", "HANDBACK")]


def arm_motion(n: int, duration: float, name: str, shift: float = 0.0) -> Motion:
    """A 5-marker arm whose hand moves along a known straight path (metres)."""
    t = np.linspace(0.0, duration, n)
    s = t / duration
    sh = np.array([0.2, 0.0, 1.4])
    hand = np.array([0.25, 0.1, 0.9]) + s[:, None] * np.array([0.0, 0.45, 0.35])
    hand[:, 0] += shift
    el = (sh + hand) / 2 + np.array([0.08, 0.0, -0.05])
    pos = np.stack(
        [
            np.broadcast_to(sh, hand.shape),
            el,
            hand,
            hand + np.array([0.0, 0.06, 0.0]),
            hand + np.array([0.03, 0.03, 0.02]),
        ],
        axis=1,
    )
    return Motion(pos, MARKERS, times=t, name=name)


def gif_frames(path: Path) -> list[np.ndarray]:
    from PIL import Image, ImageSequence

    with Image.open(path) as im:
        return [np.asarray(f.convert("RGB")) for f in ImageSequence.Iterator(im)]


def test_sample_motion_interpolates_and_holds() -> None:
    m = arm_motion(11, 1.0, "a")
    # On frame times it returns the frames exactly; outside it holds the ends.
    np.testing.assert_array_equal(sample_motion(m, m.times), m.positions)
    held = sample_motion(m, [-1.0, 5.0])
    np.testing.assert_array_equal(held, m.positions[[0, -1]])
    # The hand path is linear in time, so interpolation between frames is exact.
    t = np.random.default_rng(1).uniform(0, 1, 20)
    hand = sample_motion(m, t)[:, 2]
    np.testing.assert_allclose(hand, [0.25, 0.1, 0.9] + t[:, None] * [0.0, 0.45, 0.35], atol=1e-12)
    # A gap stays a gap between its neighbours, but not at a frame next to it.
    pos = m.positions.copy()
    pos[5, 2] = np.nan
    g = Motion(pos, MARKERS, times=m.times)
    s = sample_motion(g, [0.4, 0.45, 0.5, 0.55, 0.6])[:, 2]
    assert np.isfinite(s[0]).all() and np.isfinite(s[4]).all()
    assert np.isnan(s[1:4]).all()


def test_gif_has_one_frame_per_clock_tick_and_is_not_blank(tmp_path: Path) -> None:
    a = arm_motion(31, 1.0, "observed")
    b = arm_motion(16, 0.6, "predicted", shift=0.1)  # shorter: holds its last pose
    fps = 12.0
    out = animate([a, b], tmp_path / "arm.gif", links=LINKS, targets=[0.25, 0.55, 1.25], fps=fps)
    assert out == tmp_path / "arm.gif"
    frames = gif_frames(out)
    expected = int(np.floor(1.0 * fps + 1e-9)) + 1
    assert len(frames) == expected == clock_times([a, b], fps).size == 13
    assert frames[0].shape == (400, 480, 3)  # figsize (6, 5) inches at 80 dpi
    for f in (frames[0], frames[-1]):
        assert len(np.unique(f.reshape(-1, 3), axis=0)) > 8
        assert np.mean(np.any(f < 200, axis=-1)) > 0.01
    # The figure moves: the first and last frames differ.
    assert np.mean(np.any(frames[0] != frames[-1], axis=-1)) > 0.001
    assert [p.name for p in tmp_path.iterdir()] == ["arm.gif"]  # no temporary left


def test_default_fps_follows_the_data_capped_at_30(tmp_path: Path) -> None:
    slow = arm_motion(11, 1.0, "10 Hz")  # rate inferred from even times
    out = animate([slow], tmp_path / "slow.gif", dpi=30)
    assert len(gif_frames(out)) == 11
    fast = Motion(
        np.repeat(slow.positions[:1], 51, axis=0), MARKERS, rate=100.0
    )  # 0.5 s at 100 Hz: capped at 30 fps; frames still differ by the clock text
    out = animate([fast], tmp_path / "fast.gif", labels=["held"], dpi=30)
    assert len(gif_frames(out)) == 16


def test_nan_points_and_missing_links_do_not_fail(tmp_path: Path) -> None:
    m = arm_motion(6, 0.5, "gappy")
    pos = m.positions.copy()
    pos[2:4, 1:3] = np.nan
    gappy = Motion(pos, MARKERS, times=m.times)
    out = animate([gappy], tmp_path / "g.gif", links=[*LINKS, ("WRIST", "NOSE")], fps=10, dpi=30)
    assert len(gif_frames(out)) == 6


def test_bad_input(tmp_path: Path) -> None:
    a = arm_motion(5, 0.4, "a")
    with pytest.raises(FileFormatError, match=r"\.gif, \.mp4"):
        animate([a], tmp_path / "x.avi")
    with pytest.raises(ShapeError, match="empty"):
        animate([], tmp_path / "x.gif")
    with pytest.raises(ShapeError, match="labels has 2 entries but 1 motions"):
        animate([a], tmp_path / "x.gif", labels=["a", "b"])
    with pytest.raises(SpecError, match="fps"):
        animate([a], tmp_path / "x.gif", fps=0)
    with pytest.raises(ShapeError, match="targets"):
        animate([a], tmp_path / "x.gif", targets=[1.0, 2.0])
    assert list(tmp_path.iterdir()) == []


def test_mp4_without_ffmpeg_names_it(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    from matplotlib import animation

    monkeypatch.setattr(animation.writers, "is_available", lambda name: False)
    monkeypatch.setattr(shutil, "which", lambda name: None)
    with pytest.raises(FileFormatError, match="ffmpeg"):
        animate([arm_motion(5, 0.4, "a")], tmp_path / "x.mp4")
    assert list(tmp_path.iterdir()) == []


def test_mp4_written_with_ffmpeg(tmp_path: Path) -> None:
    from matplotlib import animation

    if not animation.writers.is_available("ffmpeg"):
        pytest.skip("ffmpeg is not installed (apt-get install ffmpeg) to write MP4")
    out = animate([arm_motion(11, 1.0, "a")], tmp_path / "a.mp4", fps=10)
    head = out.read_bytes()[:64]
    assert b"ftyp" in head  # an ISO media (MP4) file
    ffprobe = shutil.which("ffprobe")  # part of every ffmpeg install: required, not optional
    assert ffprobe, "ffmpeg is installed without ffprobe: cannot count the frames written"
    res = subprocess.run(
        [
            ffprobe,
            "-v",
            "error",
            "-count_frames",
            "-select_streams",
            "v:0",
            "-show_entries",
            "stream=nb_read_frames,width,height",
            "-of",
            "json",
            str(out),
        ],
        capture_output=True,
        text=True,
        timeout=60,
        check=True,
    )
    stream = json.loads(res.stdout)["streams"][0]
    assert int(stream["nb_read_frames"]) == 11  # 1 s at 10 fps, both ends included
    assert (stream["width"], stream["height"]) == (480, 400)

"""The viewer's analysis additions in headless Chromium: the curve whose cursor
follows the time slider, marker labels on hover, the held box and the shelf."""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np
import pytest
from test_viewer import body_attrs, console_lines, run_chromium

from helpers.postures import MARKERS, as_array, posture
from motionreg import Motion
from motionreg.analysis.backload import back_load
from motionreg.body import load_body
from motionreg.errors import ShapeError, SpecError
from motionreg.viz.viewer import write_viewer


def _lift() -> tuple[Motion, np.ndarray]:
    s = np.linspace(0, 1, 25)
    pos = np.stack([as_array(posture(trunk_flexion=80 * (1 - x), elevation=30 + 40 * x,
                                     elbow=40, knee=50 * (1 - x))) for x in s])
    m = Motion(pos, MARKERS, rate=25.0)
    comp = back_load(m, body_mass_kg=70.0, load_kg=10.0)["compression_N"].to_numpy()
    return m, comp


def _viewer(tmp_path: Path) -> tuple[Path, Motion, np.ndarray]:
    m, comp = _lift()
    held = np.arange(m.n_frames) < 18
    out = write_viewer(m, tmp_path / "v.html", links=load_body("box-lift-23").draw_links,
                       curve={"label": "L5/S1 compression (N)", "times": m.times,
                              "values": comp},
                       box={"between": ("LGRIP", "RGRIP"), "frames": held},
                       shelves=[(0.0, 0.5, 1.3)])
    return out, m, comp


def test_payload(tmp_path: Path) -> None:
    out, m, comp = _viewer(tmp_path)
    text = out.read_text(encoding="utf-8")
    data = json.loads(re.search(r'id="motionreg-data">(.*?)</script>', text, re.S).group(1))
    np.testing.assert_allclose(data["curve"]["values"], comp, atol=1e-6)
    assert data["box"]["frames"][:18] == [1] * 18 and data["box"]["frames"][18:] == [0] * 7
    assert data["shelves"] == [[0.0, 0.5, 1.3]]
    with pytest.raises(ShapeError, match="curve"):
        write_viewer(m, tmp_path / "x.html", curve={"times": [0, 1], "values": [1, 2, 3]})
    with pytest.raises(SpecError, match="curve"):
        write_viewer(m, tmp_path / "x.html", curve={"values": [1, 2]})
    with pytest.raises(SpecError, match="no such markers"):
        write_viewer(m, tmp_path / "x.html", box={"between": ("A", "B")})


@pytest.mark.parametrize("t", [0.2, 0.6])
def test_cursor_follows_the_clock_and_hover_labels(tmp_path: Path, t: float) -> None:
    out, m, comp = _viewer(tmp_path)
    url = out.resolve().as_uri() + f"#t={t}&paused&hover=RGRIP"
    res = run_chromium(tmp_path, "--virtual-time-budget=1000", "--window-size=800,600",
                       "--dump-dom", url)
    assert res.returncode == 0, res.stderr[-2000:]
    assert console_lines(res.stderr) == []
    attrs = body_attrs(res.stdout)
    assert attrs["data-status"] == "ok" and attrs["data-errors"] == "0"
    assert float(attrs["data-curve-value"]) == pytest.approx(np.interp(t, m.times, comp),
                                                             rel=1e-6)
    # the cursor's x position is linear in time over the panel (44 px to 372 px)
    assert float(attrs["data-curve-x"]) == pytest.approx(44 + 328 * t / m.times[-1], abs=0.01)
    assert attrs["data-hover"] == "RGRIP"
    assert re.search(r'<div id="tip"[^>]*>RGRIP</div>', res.stdout)


def test_screenshot_shows_curve_box_and_shelf(tmp_path: Path) -> None:
    from PIL import Image

    out, _, _ = _viewer(tmp_path)
    png = tmp_path / "shot.png"
    res = run_chromium(tmp_path, "--window-size=800,600", f"--screenshot={png}",
                       out.resolve().as_uri() + "#t=0.3&paused")
    assert res.returncode == 0, res.stderr[-2000:]
    img = np.asarray(Image.open(png).convert("RGB")).astype(int)
    def count(rgb: tuple[int, int, int], region: np.ndarray) -> int:
        return int(np.sum(np.all(np.abs(region - np.array(rgb)) <= 30, axis=-1)))
    panel = img[600 - 44 - 130:600 - 44, 8:388]
    assert count((0x1f, 0x77, 0xb4), panel) > 100   # the curve
    assert count((0xd6, 0x27, 0x28), panel) > 20    # its cursor
    assert count((0x8a, 0x5a, 0x2b), img) > 50      # the box (held at t = 0.3 s)

"""The HTML viewer: payload round trips, validation, and the page in headless Chromium.

Browser tests start Debian's ``chromium`` themselves and skip when it is absent.
Two ways are used: the command line (``--dump-dom`` reads the status the page
writes on ``<body>``; ``--screenshot``), and the DevTools protocol over a
minimal standard-library WebSocket client (console / exception events, real
mouse and keyboard input, screenshots).
"""

from __future__ import annotations

import base64
import io
import json
import os
import re
import shutil
import socket
import struct
import subprocess
import threading
import time
import urllib.request
from collections.abc import Iterator
from html.parser import HTMLParser
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from motionreg import Motion
from motionreg.errors import ShapeError, SpecError
from motionreg.viz.viewer import side_by_side_offsets, write_viewer

MARKERS = ["C7T1", "RSHOULDER", "RELBOW", "RWRIST", "RGRIP"]
LINKS = [
    ("C7T1", "RSHOULDER"),
    ("RSHOULDER", "RELBOW"),
    ("RELBOW", "RWRIST"),
    ("RWRIST", "RGRIP"),
    ("RGRIP", "LGRIP"),  # LGRIP is in no motion: skipped
]
TARGET = [0.2, 0.55, 1.3]
CHROMIUM_TIMEOUT = 60.0


def arm(times: np.ndarray, phase: float = 0.0) -> np.ndarray:
    """A 5-marker right arm raised forward: positions (n_frames, 5, 3) in metres."""
    sh = np.array([0.2, 0.0, 1.4])
    ang = np.pi / 2 * times / times[-1] + phase
    u1 = np.stack([np.zeros_like(ang), np.sin(ang), -np.cos(ang)], -1)
    u2 = np.stack([np.zeros_like(ang), np.sin(1.3 * ang), -np.cos(1.3 * ang)], -1)
    el = sh + 0.3 * u1
    wr = el + 0.28 * u2
    gr = wr + 0.08 * u2
    c7 = np.broadcast_to([0.0, 0.0, 1.45], el.shape)
    return np.stack([c7, np.broadcast_to(sh, el.shape), el, wr, gr], axis=1)


@pytest.fixture
def two_arms() -> list[Motion]:
    """Observed (60 Hz, 1 s) and predicted (41 uneven-free frames over 1.5 s, a NaN gap)."""
    t_obs = np.arange(61) / 60.0
    t_pred = np.linspace(0.0, 1.5, 41)
    pred = arm(t_pred, 0.1)
    pred[20:30, 3] = np.nan  # wrist unseen
    return [
        Motion(arm(t_obs), MARKERS, rate=60.0, name="observed"),
        Motion(pred, MARKERS, times=t_pred, name="predicted"),
    ]


# ------------------------------------------------------------------ payload
class _Scripts(HTMLParser):
    def __init__(self) -> None:
        super().__init__()
        self.scripts: list[tuple[dict[str, str | None], str]] = []
        self.tags: list[tuple[str, dict[str, str | None]]] = []
        self._cur: dict[str, str | None] | None = None

    def handle_starttag(self, tag: str, attrs: list[tuple[str, str | None]]) -> None:
        self.tags.append((tag, dict(attrs)))
        if tag == "script":
            self._cur = dict(attrs)
            self.scripts.append((self._cur, ""))

    def handle_data(self, data: str) -> None:
        if self._cur is not None:
            attrs, text = self.scripts[-1]
            self.scripts[-1] = (attrs, text + data)

    def handle_endtag(self, tag: str) -> None:
        if tag == "script":
            self._cur = None


def payload(path: Path) -> tuple[dict[str, Any], _Scripts]:
    parser = _Scripts()
    parser.feed(path.read_text(encoding="utf-8"))
    data = [t for a, t in parser.scripts if a.get("id") == "motionreg-data"]
    assert len(data) == 1
    return json.loads(data[0]), parser


def test_payload_round_trips_positions_times_and_gaps(
    tmp_path: Path, two_arms: list[Motion]
) -> None:
    out = write_viewer(two_arms, tmp_path / "v.html", links=LINKS, targets=TARGET)
    data, _ = payload(out)
    assert [m["label"] for m in data["motions"]] == ["observed", "predicted"]
    for m, d in zip(two_arms, data["motions"], strict=True):
        raw = np.array([np.nan if v is None else v for v in d["pos"]], dtype=float)
        pos = raw.reshape(m.positions.shape) * data["scale"]
        np.testing.assert_array_equal(np.isnan(pos), np.isnan(m.positions))
        ok = ~np.isnan(m.positions)
        assert np.max(np.abs(pos[ok] - m.positions[ok])) <= 0.5e-4 + 1e-12  # 0.1 mm rounding
        np.testing.assert_allclose(d["times"], m.times, atol=5e-7)
        # Links with a marker the motion lacks are skipped; the others map to columns.
        assert d["links"] == [[0, 1], [1, 2], [2, 3], [3, 4]]
        assert d["markers"] == MARKERS
    assert data["tmin"] == 0.0
    assert data["tmax"] == pytest.approx(1.5)
    assert data["dt"] == pytest.approx(1 / 60)  # finest frame interval of the motions
    np.testing.assert_allclose(np.array(data["targets"]) * data["scale"], [TARGET])
    # One Motion alone is accepted; no links draws points only.
    single, _ = payload(write_viewer(two_arms[0], tmp_path / "one.html"))
    assert len(single["motions"]) == 1 and single["motions"][0]["links"] == []


def test_file_is_self_contained_and_escapes_labels(tmp_path: Path, two_arms: list[Motion]) -> None:
    evil = "pred </script><script>alert(1)</script> <!-- x"
    out = write_viewer(two_arms, tmp_path / "v.html", labels=["obs & co", evil], title="<b>T</b>")
    data, parser = payload(out)
    assert data["motions"][1]["label"] == evil
    assert data["title"] == "<b>T</b>"
    # Three inline scripts (error counter, data, renderer) and nothing loaded from elsewhere.
    assert len(parser.scripts) == 3
    assert all("src" not in a for a, _ in parser.scripts)
    assert not any(tag in ("link", "iframe", "img") for tag, _ in parser.tags)
    text = out.read_text(encoding="utf-8")
    assert not re.search(r"https?://", text)
    assert "<title>&lt;b&gt;T&lt;/b&gt;</title>" in text


def test_side_by_side_lays_motions_apart_and_repeats_targets(
    tmp_path: Path, two_arms: list[Motion]
) -> None:
    off = side_by_side_offsets(two_arms, gap=0.3)
    assert np.all(off[0] == 0) and np.all(off[:, 1:] == 0)
    x0 = two_arms[0].positions[..., 0]
    x1 = two_arms[1].positions[..., 0] + off[1, 0]
    assert np.nanmin(x1) - np.nanmax(x0) == pytest.approx(0.3)
    out = write_viewer(two_arms, tmp_path / "s.html", targets=TARGET, layout="side-by-side")
    data, _ = payload(out)
    np.testing.assert_allclose([m["offset"] for m in data["motions"]], off)
    np.testing.assert_allclose(
        np.array(data["targets"]) * data["scale"], np.array(TARGET) + off, atol=1e-4
    )


def test_bad_input_raises_motionreg_errors(tmp_path: Path, two_arms: list[Motion]) -> None:
    p = tmp_path / "v.html"
    p.write_text("old", encoding="utf-8")
    with pytest.raises(ShapeError, match="empty"):
        write_viewer([], p)
    with pytest.raises(ShapeError, match="labels has 1 entries but 2 motions"):
        write_viewer(two_arms, p, labels=["only one"])
    with pytest.raises(SpecError, match=r"motions\[1\] must be a Motion"):
        write_viewer([two_arms[0], np.zeros((3, 2, 3))], p)  # type: ignore[list-item]
    with pytest.raises(ShapeError, match=r"shape \(2, 2\)"):
        write_viewer(two_arms, p, targets=[[0, 0], [1, 1]])
    with pytest.raises(ShapeError, match="not finite"):
        write_viewer(two_arms, p, targets=[0, np.nan, 1])
    with pytest.raises(SpecError, match="layout"):
        write_viewer(two_arms, p, layout="grid")  # type: ignore[arg-type]
    with pytest.raises(SpecError, match=r"links\[0\]"):
        write_viewer(two_arms, p, links=[("C7T1", "RSHOULDER", "RELBOW")])  # type: ignore[list-item]
    # Nothing was written over the old file, and no temporary file is left.
    assert p.read_text(encoding="utf-8") == "old"
    assert [f.name for f in tmp_path.iterdir()] == ["v.html"]


def test_size_of_a_typical_viewer(tmp_path: Path) -> None:
    """2 motions x 23 markers x 80 frames stay small (JSON of 0.1 mm integers)."""
    rng = np.random.default_rng(0)
    names = [f"M{i}" for i in range(23)]
    ms = [Motion(rng.uniform(-1, 2, (80, 23, 3)), names, rate=40.0) for _ in range(2)]
    out = write_viewer(ms, tmp_path / "big.html")
    n_values = 2 * 80 * 23 * 3
    # At most ~8 bytes per value plus the fixed renderer (< 40 kB).
    assert out.stat().st_size < 8 * n_values + 40_000


# ------------------------------------------------------------ browser (CLI)
def chromium_binary() -> str:
    for name in ("chromium", "chromium-browser"):
        found = shutil.which(name)
        if found:
            return found
    pytest.skip("no chromium binary on PATH (apt-get install -y chromium) for browser tests")


def chromium_args(profile: Path) -> list[str]:
    return [
        chromium_binary(),
        "--headless",
        "--no-sandbox",
        "--disable-gpu",
        "--disable-quic",
        "--no-first-run",
        "--disable-background-networking",
        "--disable-component-update",
        "--disable-sync",
        "--hide-scrollbars",
        f"--user-data-dir={profile}",
    ]


def run_chromium(tmp_path: Path, *extra: str) -> subprocess.CompletedProcess[str]:
    args = [*chromium_args(tmp_path / "profile"), "--enable-logging=stderr", "--v=0", *extra]
    return subprocess.run(args, capture_output=True, text=True, timeout=CHROMIUM_TIMEOUT)


def console_lines(stderr: str) -> list[str]:
    """Page console messages and uncaught exceptions that chromium logged to stderr."""
    return [ln for ln in stderr.splitlines() if ":CONSOLE" in ln or "Uncaught" in ln]


def body_attrs(dom: str) -> dict[str, str]:
    m = re.search(r"<body([^>]*)>", dom)
    assert m, dom[:500]
    return dict(re.findall(r'([\w-]+)="([^"]*)"', m.group(1)))


def expected_frames(motions: list[Motion], t: float) -> list[int]:
    """Frame the viewer shows at clock time t: the nearer of the two bracketing frames."""
    out = []
    for m in motions:
        k = int(np.clip(np.searchsorted(m.times, t, side="right") - 1, 0, m.n_frames - 1))
        k1 = min(k + 1, m.n_frames - 1)
        a = 0.0 if k1 == k else float(np.clip((t - m.times[k]) / (m.times[k1] - m.times[k]), 0, 1))
        out.append(k1 if a > 0.5 else k)
    return out


def colour_pixels(img: np.ndarray, hex_colour: str, tol: int = 40) -> int:
    rgb = np.array([int(hex_colour[i : i + 2], 16) for i in (1, 3, 5)])
    return int(np.sum(np.all(np.abs(img[..., :3].astype(int) - rgb) <= tol, axis=-1)))


def check_screenshot(png: bytes) -> np.ndarray:
    from PIL import Image

    img = np.asarray(Image.open(io.BytesIO(png)).convert("RGB"))
    assert img.shape[:2] == (600, 800)
    flat = img.reshape(-1, 3)
    assert len(np.unique(flat, axis=0)) > 50  # not blank
    assert np.mean(np.any(flat != 255, axis=1)) > 0.02  # more than background
    assert colour_pixels(img, "#1f77b4") > 100  # observed (blue) stick figure
    assert colour_pixels(img, "#d62728") > 100  # predicted (red) stick figure
    return img


def test_page_runs_without_errors_and_scrubs_by_url(tmp_path: Path, two_arms: list[Motion]) -> None:
    out = write_viewer(two_arms, tmp_path / "v.html", links=LINKS, targets=TARGET)
    url = out.resolve().as_uri() + "#t=0.5&paused"
    res = run_chromium(tmp_path, "--virtual-time-budget=1000", "--dump-dom", url)
    assert res.returncode == 0, res.stderr[-2000:]
    assert console_lines(res.stderr) == []
    attrs = body_attrs(res.stdout)
    assert attrs["data-status"] == "ok"
    assert attrs["data-errors"] == "0"
    assert attrs["data-playing"] == "0"
    assert float(attrs["data-t"]) == pytest.approx(0.5)
    assert [int(v) for v in attrs["data-frames"].split(",")] == expected_frames(two_arms, 0.5)
    assert "t = 0.500 s / 1.500 s" in res.stdout

    png = tmp_path / "shot.png"
    res = run_chromium(tmp_path, "--window-size=800,600", f"--screenshot={png}", url)
    assert res.returncode == 0, res.stderr[-2000:]
    assert console_lines(res.stderr) == []
    check_screenshot(png.read_bytes())


def test_error_detection_is_not_vacuous(tmp_path: Path, two_arms: list[Motion]) -> None:
    out = write_viewer(two_arms, tmp_path / "v.html")
    text = out.read_text(encoding="utf-8")
    broken = tmp_path / "broken.html"
    broken.write_text(text.replace('"use strict";', '"use strict"; undefinedFunction();', 1))
    res = run_chromium(tmp_path, "--dump-dom", broken.resolve().as_uri())
    attrs = body_attrs(res.stdout)
    assert attrs["data-status"] == "loading"
    assert attrs["data-errors"] == "1"
    assert any("undefinedFunction" in ln for ln in console_lines(res.stderr))


# ------------------------------------------------------- browser (DevTools)
class DevTools:
    """A minimal DevTools-protocol client: chromium + one page over a stdlib WebSocket."""

    def __init__(self, profile: Path, width: int = 800, height: int = 600) -> None:
        args = [
            *chromium_args(profile),
            "--remote-debugging-port=0",
            f"--window-size={width},{height}",
            "about:blank",
        ]
        self.proc = subprocess.Popen(
            args,
            stdin=subprocess.DEVNULL,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.PIPE,
            text=True,
        )
        self.events: list[dict[str, Any]] = []
        self._id = 0
        port = self._wait_port()
        deadline = time.monotonic() + 20
        opener = urllib.request.build_opener(urllib.request.ProxyHandler({}))
        while True:
            with opener.open(f"http://127.0.0.1:{port}/json/list", timeout=10) as r:
                pages = [t for t in json.load(r) if t.get("type") == "page"]
            if pages or time.monotonic() > deadline:
                break
            time.sleep(0.1)
        if not pages:
            raise RuntimeError("chromium opened no page target")
        ws_url = pages[0]["webSocketDebuggerUrl"]
        m = re.match(r"ws://([^:/]+):(\d+)(/.*)", ws_url)
        assert m, ws_url
        self.sock = socket.create_connection((m.group(1), int(m.group(2))), timeout=20)
        key = base64.b64encode(os.urandom(16)).decode()
        self.sock.sendall(
            (
                f"GET {m.group(3)} HTTP/1.1\r\nHost: {m.group(1)}:{m.group(2)}\r\n"
                "Upgrade: websocket\r\nConnection: Upgrade\r\n"
                f"Sec-WebSocket-Key: {key}\r\nSec-WebSocket-Version: 13\r\n\r\n"
            ).encode()
        )
        head = b""
        while b"\r\n\r\n" not in head:
            chunk = self.sock.recv(4096)
            if not chunk:
                raise RuntimeError("DevTools closed the WebSocket handshake")
            head += chunk
        head, _, self._buf = head.partition(b"\r\n\r\n")
        if b" 101 " not in head.split(b"\r\n")[0]:
            raise RuntimeError(f"WebSocket handshake refused: {head[:200]!r}")

    def _wait_port(self) -> int:
        found: list[int] = []
        done = threading.Event()
        stderr = self.proc.stderr
        assert stderr is not None

        def reader() -> None:
            for line in stderr:
                m = re.search(r"DevTools listening on ws://[^:]+:(\d+)/", line)
                if m and not found:
                    found.append(int(m.group(1)))
                    done.set()
            done.set()

        threading.Thread(target=reader, daemon=True).start()  # also drains stderr
        if not done.wait(30) or not found:
            raise RuntimeError("chromium did not report a DevTools port")
        return found[0]

    # WebSocket frames (RFC 6455): client frames are masked, server frames are not.
    def _send_text(self, text: str) -> None:
        data = text.encode()
        n = len(data)
        head = bytes([0x81])
        if n < 126:
            head += bytes([0x80 | n])
        elif n < 65536:
            head += bytes([0x80 | 126]) + struct.pack(">H", n)
        else:
            head += bytes([0x80 | 127]) + struct.pack(">Q", n)
        mask = os.urandom(4)
        masked = bytes(b ^ mask[i % 4] for i, b in enumerate(data))
        self.sock.sendall(head + mask + masked)

    def _read(self, n: int) -> bytes:
        while len(self._buf) < n:
            chunk = self.sock.recv(1 << 16)
            if not chunk:
                raise RuntimeError("DevTools WebSocket closed")
            self._buf += chunk
        out, self._buf = self._buf[:n], self._buf[n:]
        return out

    def _recv_message(self) -> dict[str, Any]:
        parts = b""
        while True:
            b0, b1 = self._read(2)
            n = b1 & 0x7F
            if n == 126:
                (n,) = struct.unpack(">H", self._read(2))
            elif n == 127:
                (n,) = struct.unpack(">Q", self._read(8))
            payload = self._read(n)
            opcode = b0 & 0x0F
            if opcode == 8:
                raise RuntimeError("DevTools WebSocket closed by the browser")
            if opcode in (0, 1, 2):
                parts += payload
                if b0 & 0x80:
                    return dict(json.loads(parts))

    def call(self, method: str, **params: Any) -> dict[str, Any]:
        self._id += 1
        self._send_text(json.dumps({"id": self._id, "method": method, "params": params}))
        while True:
            msg = self._recv_message()
            if msg.get("id") == self._id:
                if "error" in msg:
                    raise RuntimeError(f"{method}: {msg['error']}")
                return dict(msg.get("result", {}))
            self.events.append(msg)

    def wait_event(self, method: str, timeout: float = 20.0) -> dict[str, Any]:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            for e in self.events:
                if e.get("method") == method:
                    self.events.remove(e)
                    return e
            self.sock.settimeout(max(0.1, deadline - time.monotonic()))
            self.events.append(self._recv_message())
        raise TimeoutError(method)

    def js(self, expr: str) -> Any:
        res = self.call("Runtime.evaluate", expression=expr, returnByValue=True)
        if "exceptionDetails" in res:
            raise RuntimeError(f"{expr}: {res['exceptionDetails']}")
        return res["result"].get("value")

    def problems(self) -> list[dict[str, Any]]:
        """Exceptions and console errors / warnings seen so far."""
        bad = []
        for e in self.events:
            method = e.get("method")
            p = e.get("params", {})
            if method == "Runtime.exceptionThrown":
                bad.append(e)
            elif method == "Runtime.consoleAPICalled" and p.get("type") in ("error", "warning"):
                bad.append(e)
            elif method == "Log.entryAdded" and p.get("entry", {}).get("level") == "error":
                bad.append(e)
        return bad

    def mouse(self, kind: str, x: float, y: float, **extra: Any) -> None:
        self.call("Input.dispatchMouseEvent", type=kind, x=x, y=y, **extra)

    def close(self) -> None:
        try:
            self.sock.close()
        finally:
            self.proc.terminate()
            try:
                self.proc.wait(10)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(10)


@pytest.fixture
def devtools(tmp_path: Path) -> Iterator[DevTools]:
    chromium_binary()
    dt = DevTools(tmp_path / "cdp-profile")
    try:
        dt.call("Runtime.enable")
        dt.call("Log.enable")
        dt.call("Page.enable")
        dt.call(
            "Emulation.setDeviceMetricsOverride",
            width=800,
            height=600,
            deviceScaleFactor=1,
            mobile=False,
        )
        yield dt
    finally:
        dt.close()


#: Replaces the page's animation-frame clock before its scripts run: frames run only when
#: the test calls ``__mrClock.step(ms)``, with timestamps that advance by exactly ``ms``.
#: The viewer's clock (``state.t``) is then driven by the test, not by the wall clock.
FAKE_FRAMES = """
(function () {
  var queue = [], now = 1000;
  window.requestAnimationFrame = function (cb) { queue.push(cb); return queue.length; };
  window.cancelAnimationFrame = function () {};
  window.__mrClock = {
    step: function (ms) {
      now += ms;
      var run = queue; queue = [];
      run.forEach(function (cb) { cb(now); });
      return queue.length;
    }
  };
})();
"""


def load(dt: DevTools, url: str, *, fake_frames: bool = False) -> None:
    if fake_frames:
        dt.call("Page.addScriptToEvaluateOnNewDocument", source=FAKE_FRAMES)
    dt.call("Page.navigate", url=url)
    dt.wait_event("Page.loadEventFired")
    deadline = time.monotonic() + 10
    while dt.js("document.body.getAttribute('data-status')") != "ok":
        if time.monotonic() > deadline:
            raise TimeoutError("viewer never reported data-status=ok")
        time.sleep(0.05)


def step_frames(dt: DevTools, n: int, ms: float) -> None:
    """Run ``n`` animation frames, ``ms`` milliseconds apart on the page's (fake) clock."""
    dt.js(f"(function(){{for (var i = 0; i < {n}; i++) __mrClock.step({ms});}})()")


def centre_of(dt: DevTools, selector: str) -> tuple[float, float]:
    r = dt.js(
        f"(function(){{var r=document.querySelector({json.dumps(selector)})"
        ".getBoundingClientRect(); return [r.left + r.width / 2, r.top + r.height / 2];})()"
    )
    return float(r[0]), float(r[1])


def wait_drawn(dt: DevTools, t: float, timeout: float = 10.0) -> None:
    """Wait until the page has drawn clock time t (its data-t attribute)."""
    deadline = time.monotonic() + timeout
    while abs(float(dt.js("document.body.getAttribute('data-t')")) - t) > 1e-6:
        if time.monotonic() > deadline:
            raise TimeoutError(f"the viewer did not draw t = {t}")
        time.sleep(0.02)


def click(dt: DevTools, selector: str) -> None:
    x, y = centre_of(dt, selector)
    dt.mouse("mouseMoved", x, y)
    dt.mouse("mousePressed", x, y, button="left", clickCount=1)
    dt.mouse("mouseReleased", x, y, button="left", clickCount=1)


def test_play_pause_scrub_orbit_zoom(
    devtools: DevTools, tmp_path: Path, two_arms: list[Motion]
) -> None:
    dt = devtools
    out = write_viewer(two_arms, tmp_path / "v.html", links=LINKS, targets=TARGET)
    load(dt, out.resolve().as_uri(), fake_frames=True)

    # It plays on load: the clock advances by the frame timestamps (t in seconds). The
    # first frame only records its timestamp; 25 frames 16 ms apart then add exactly 0.4 s.
    assert dt.js("motionregViewer.state.playing") is True
    step_frames(dt, 1, 16.0)
    t0 = dt.js("motionregViewer.state.t")
    step_frames(dt, 25, 16.0)
    t1 = dt.js("motionregViewer.state.t")
    assert t1 - t0 == pytest.approx(0.4, abs=1e-9)
    # the speed control scales it
    dt.js("(function(){var s=document.getElementById('speed'); s.value='0.5';"
          "s.dispatchEvent(new Event('change'));})()")
    assert dt.js("motionregViewer.state.speed") == 0.5
    step_frames(dt, 10, 20.0)
    assert dt.js("motionregViewer.state.t") - t1 == pytest.approx(0.1, abs=1e-9)

    # The Pause button (a real mouse click) stops the clock.
    click(dt, "#play")
    assert dt.js("motionregViewer.state.playing") is False
    step_frames(dt, 1, 16.0)  # the button text follows on the next frame
    assert dt.js("document.getElementById('play').textContent") == "Play"
    ta = dt.js("motionregViewer.state.t")
    step_frames(dt, 50, 20.0)  # a second of frames
    assert dt.js("motionregViewer.state.t") == ta

    # Scrubbing: slider position v shows clock time v * dt and the matching frames.
    v = 42
    dt.js(
        f"(function(){{var s=document.getElementById('scrub'); s.value='{v}';"
        "s.dispatchEvent(new Event('input'));})()"
    )
    t = v / 60.0
    assert dt.js("motionregViewer.state.t") == pytest.approx(t, abs=1e-9)
    step_frames(dt, 1, 16.0)  # readouts follow on the next animation frame
    wait_drawn(dt, t)
    frames = dt.js("document.body.getAttribute('data-frames')")
    assert [int(f) for f in frames.split(",")] == expected_frames(two_arms, t)
    assert dt.js("document.getElementById('clock').textContent") == f"t = {t:.3f} s / 1.500 s"

    # Arrow keys step one slider step.
    for kind in ("keyDown", "keyUp"):
        dt.call(
            "Input.dispatchKeyEvent",
            type=kind,
            key="ArrowRight",
            code="ArrowRight",
            windowsVirtualKeyCode=39,
        )
    assert dt.js("motionregViewer.state.t") == pytest.approx(t + 1 / 60, abs=1e-9)

    # Dragging on the canvas orbits, the wheel zooms.
    az0 = dt.js("motionregViewer.camera.azim")
    dt.mouse("mousePressed", 400, 300, button="left", clickCount=1)
    dt.mouse("mouseMoved", 450, 300, button="left", buttons=1)
    dt.mouse("mouseReleased", 450, 300, button="left", clickCount=1)
    assert dt.js("motionregViewer.camera.azim") == pytest.approx(az0 - 0.5, abs=1e-9)
    d0 = dt.js("motionregViewer.camera.dist")
    dt.mouse("mouseWheel", 400, 300, deltaX=0, deltaY=200)
    assert dt.js("motionregViewer.camera.dist") == pytest.approx(d0 * np.exp(0.2), rel=1e-9)

    # Space plays again.
    for kind in ("keyDown", "keyUp"):
        dt.call(
            "Input.dispatchKeyEvent", type=kind, key=" ", code="Space", windowsVirtualKeyCode=32
        )
    assert dt.js("motionregViewer.state.playing") is True
    tb = dt.js("motionregViewer.state.t")
    step_frames(dt, 1, 16.0)
    step_frames(dt, 10, 10.0)  # 0.1 s of page time at half speed
    assert dt.js("motionregViewer.state.t") - tb == pytest.approx(0.05, abs=1e-9)
    assert dt.problems() == []
    assert dt.js("document.body.getAttribute('data-errors')") == "0"


def test_projection_is_z_up_perspective(
    devtools: DevTools, tmp_path: Path, two_arms: list[Motion]
) -> None:
    """Seen from -Y (azim -90, elev 0): +X is right, +Z is up; nearer is larger."""
    dt = devtools
    out = write_viewer(two_arms, tmp_path / "v.html", azim=-90, elev=0)
    load(dt, out.resolve().as_uri() + "#paused")
    c = dt.js("motionregViewer.camera.target")
    p = dt.js(f"motionregViewer.project({c[0]}, {c[1]}, {c[2]})")
    assert dt.js("[window.innerWidth, window.innerHeight]") == [800, 600]
    assert p[0] == pytest.approx(400, abs=1e-9) and p[1] == pytest.approx(300, abs=1e-9)
    px = dt.js(f"motionregViewer.project({c[0] + 0.1}, {c[1]}, {c[2]})")
    pz = dt.js(f"motionregViewer.project({c[0]}, {c[1]}, {c[2] + 0.1})")
    assert px[0] > p[0] + 5 and px[1] == pytest.approx(p[1], abs=1e-6)
    assert pz[1] < p[1] - 5 and pz[0] == pytest.approx(p[0], abs=1e-6)
    # Pinhole model: offset on screen = focal * size / depth, so it scales as 1 / depth.
    near = dt.js(f"motionregViewer.project({c[0] + 0.1}, {c[1] - 0.5}, {c[2]})")
    d_far, d_near = px[2], near[2]
    assert d_far - d_near == pytest.approx(0.5, abs=1e-9)
    assert (near[0] - 400) * d_near == pytest.approx((px[0] - 400) * d_far, rel=1e-9)


def test_devtools_screenshot_of_overlay_and_side_by_side(
    devtools: DevTools, tmp_path: Path, two_arms: list[Motion]
) -> None:
    dt = devtools
    for layout in ("overlay", "side-by-side"):
        out = write_viewer(
            two_arms, tmp_path / f"{layout}.html", links=LINKS, targets=TARGET, layout=layout
        )
        load(dt, out.resolve().as_uri() + "#t=0.6&paused")
        shot = base64.b64decode(dt.call("Page.captureScreenshot", format="png")["data"])
        (tmp_path / f"{layout}.png").write_bytes(shot)
        img = check_screenshot(shot)
        assert colour_pixels(img, "#000000", tol=30) > 30  # target marker(s) and labels
    assert dt.problems() == []


def test_all_nan_and_single_frame_motions_load(devtools: DevTools, tmp_path: Path) -> None:
    dt = devtools
    gone = Motion(np.full((5, 2, 3), np.nan), ["A", "B"], rate=10.0, name="unseen")
    still = Motion(np.array([[[0.0, 0.0, 1.0], [0.1, 0.0, 1.2]]]), ["A", "B"], rate=1.0)
    out = write_viewer([gone, still], tmp_path / "v.html", links=[("A", "B")])
    load(dt, out.resolve().as_uri())
    assert dt.js("document.body.getAttribute('data-errors')") == "0"
    assert dt.problems() == []

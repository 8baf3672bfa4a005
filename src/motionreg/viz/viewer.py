"""A self-contained interactive HTML viewer of stick-figure motions.

:func:`write_viewer` writes one HTML file with the data embedded as JSON and
a small canvas renderer (perspective projection, mouse orbit / pan / zoom)
inlined: it opens offline in any modern browser, with no CDN.
"""

from __future__ import annotations

import html
import json
import math
import os
from collections.abc import Mapping, Sequence
from importlib import resources
from pathlib import Path
from typing import Any, Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..errors import ShapeError, SpecError
from ..io import atomic_path
from ..motion import Motion

__all__ = ["PALETTE", "write_viewer"]

#: Colours given to motions in order (matplotlib's tab10, red second so that
#: "predicted vs observed" reads blue vs red).
PALETTE: tuple[str, ...] = (
    "#1f77b4",
    "#d62728",
    "#2ca02c",
    "#ff7f0e",
    "#9467bd",
    "#8c564b",
    "#e377c2",
    "#17becf",
    "#7f7f7f",
    "#bcbd22",
)

#: Positions are stored as integers in units of 0.1 mm.
_SCALE = 1e-4
#: Gap between motions laid side by side, metres.
_SIDE_GAP = 0.3


def check_motions(motions: Motion | Sequence[Motion]) -> list[Motion]:
    """One motion or a sequence of them, as a non-empty list of motions with frames.

    Raises SpecError (not a Motion) or ShapeError (empty, no frames), naming which.

    Examples
    --------
    >>> import numpy as np
    >>> m = Motion(np.zeros((3, 1, 3)), ["A"], rate=10.0)
    >>> len(check_motions(m)), len(check_motions([m, m]))
    (1, 2)
    """
    if isinstance(motions, Motion):
        return [motions]
    try:
        items = list(motions)
    except TypeError:
        raise SpecError(
            f"motions must be a sequence of Motion, got {type(motions).__name__}"
        ) from None
    if not items:
        raise ShapeError("motions is empty: expected at least one Motion to show")
    for i, m in enumerate(items):
        if not isinstance(m, Motion):
            raise SpecError(f"motions[{i}] must be a Motion, got {type(m).__name__}")
        if m.n_frames == 0:
            raise ShapeError(f"motions[{i}] ({m.name or 'unnamed'}) has no frames")
    return items


def check_labels(labels: Sequence[str] | None, motions: list[Motion]) -> list[str]:
    """One label per motion (default: the motions' names, else "motion 1", ...).

    Examples
    --------
    >>> import numpy as np
    >>> m = Motion(np.zeros((3, 1, 3)), ["A"], rate=10.0)
    >>> check_labels(None, [m, m])
    ['motion 1', 'motion 2']
    """
    if labels is None:
        return [m.name or f"motion {i + 1}" for i, m in enumerate(motions)]
    if isinstance(labels, str):
        labels = [labels]
    out = [str(s) for s in labels]
    if len(out) != len(motions):
        raise ShapeError(
            f"labels has {len(out)} entries but {len(motions)} motions were given; "
            "expected one label per motion"
        )
    return out


def check_targets(targets: ArrayLike | None) -> NDArray[np.float64]:
    """Validate target points and return them with shape ``(n_targets, 3)``.

    Parameters
    ----------
    targets : array_like, shape (3,) or (n_targets, 3), or None
        Target positions in metres; ``None`` gives an empty ``(0, 3)`` array.

    Returns
    -------
    ndarray, shape (n_targets, 3)

    Examples
    --------
    >>> from motionreg.viz.viewer import check_targets
    >>> check_targets([0.2, 0.5, 1.4]).shape, check_targets(None).shape
    ((1, 3), (0, 3))
    >>> check_targets([[0.2, 0.5]])
    Traceback (most recent call last):
        ...
    motionreg.errors.ShapeError: Expected targets with shape (3,) or (n_targets, 3), got
    shape (1, 2)
    """
    if targets is None:
        return np.zeros((0, 3))
    try:
        arr = np.array(targets, dtype=np.float64)
    except (TypeError, ValueError):
        raise ShapeError(
            "Expected targets as 3D points with shape (3,) or (n_targets, 3) in metres, "
            f"got {targets!r:.80}"
        ) from None
    if arr.ndim == 1 and arr.shape == (3,):
        arr = arr[None, :]
    if arr.ndim != 2 or arr.shape[1] != 3:
        raise ShapeError(
            f"Expected targets with shape (3,) or (n_targets, 3), got shape {arr.shape}"
        )
    if not np.all(np.isfinite(arr)):
        bad = int(np.nonzero(~np.all(np.isfinite(arr), axis=1))[0][0])
        raise ShapeError(f"targets[{bad}] = {arr[bad].tolist()} is not finite")
    return arr


def check_links(links: Sequence[tuple[str, str]] | None) -> list[tuple[str, str]]:
    """Validate ``links`` as a list of ``(marker_a, marker_b)`` name pairs.

    Examples
    --------
    >>> from motionreg.viz.viewer import check_links
    >>> check_links([["SJC", "EJC"], ("EJC", "WJC")])
    [('SJC', 'EJC'), ('EJC', 'WJC')]
    >>> check_links([("SJC",)])
    Traceback (most recent call last):
        ...
    motionreg.errors.SpecError: links[0] must be a pair (marker_a, marker_b) of marker
    names, got ('SJC',)
    """
    if links is None:
        return []
    out: list[tuple[str, str]] = []
    for i, pair in enumerate(links):
        if isinstance(pair, str) or len(pair) != 2:
            raise SpecError(
                f"links[{i}] must be a pair (marker_a, marker_b) of marker names, got {pair!r}"
            )
        out.append((str(pair[0]), str(pair[1])))
    return out


def link_indices(motion: Motion, links: Sequence[tuple[str, str]]) -> list[tuple[int, int]]:
    """Marker column pairs of the ``links`` whose two markers ``motion`` has.

    Links naming a marker the motion lacks are skipped, so one link set can
    serve bodies with fewer markers.

    Examples
    --------
    A link to a marker the motion lacks is skipped:

    >>> import numpy as np
    >>> from motionreg import Motion
    >>> t = np.linspace(0.0, 1.0, 11)
    >>> hand = np.stack([0.6 * t, 0.0 * t, 1.0 + 0.1 * np.sin(np.pi * t)], axis=-1)
    >>> arm = Motion(np.stack([np.zeros((11, 3)) + [0.0, 0.0, 1.0], hand], axis=1), ["S", "W"],
    ...              rate=10.0, name="reach")
    >>> from motionreg.viz.viewer import link_indices
    >>> link_indices(arm, [("S", "W"), ("W", "FTP")])
    [(0, 1)]
    """
    return [(motion.index(a), motion.index(b)) for a, b in links if a in motion and b in motion]


def _x_extent(motion: Motion) -> tuple[float, float]:
    x = motion.positions[..., 0]
    x = x[np.isfinite(x)]
    if x.size == 0:
        return 0.0, 0.0
    return float(x.min()), float(x.max())


def side_by_side_offsets(motions: Sequence[Motion], gap: float = _SIDE_GAP) -> NDArray[np.float64]:
    """X translations that lay motions next to each other without overlap.

    The first motion stays in place; motion ``i`` is shifted so that its
    smallest X is ``gap`` metres beyond the largest X of motion ``i - 1``
    (after its own shift).

    Returns
    -------
    ndarray, shape (n_motions, 3)
        Offsets in metres (only the X column is non-zero).

    Examples
    --------
    The second copy of a 0.6 m wide reach is moved 0.6 m plus the gap along X:

    >>> import numpy as np
    >>> from motionreg import Motion
    >>> t = np.linspace(0.0, 1.0, 11)
    >>> hand = np.stack([0.6 * t, 0.0 * t, 1.0 + 0.1 * np.sin(np.pi * t)], axis=-1)
    >>> arm = Motion(np.stack([np.zeros((11, 3)) + [0.0, 0.0, 1.0], hand], axis=1), ["S", "W"],
    ...              rate=10.0, name="reach")
    >>> from motionreg.viz.viewer import side_by_side_offsets
    >>> side_by_side_offsets([arm, arm], gap=0.3).tolist()
    [[0.0, 0.0, 0.0], [0.9, 0.0, 0.0]]
    """
    ext = np.array([_x_extent(m) for m in motions], dtype=np.float64).reshape(-1, 2)
    width = ext[:, 1] - ext[:, 0]
    start = ext[0, 0] + np.concatenate([[0.0], np.cumsum(width[:-1] + gap)])
    off = np.zeros((len(motions), 3))
    off[:, 0] = start - ext[:, 0]
    return off


def _encode_positions(positions: NDArray[np.float64]) -> list[int | None]:
    """Flatten to integers of 0.1 mm; non-finite values become ``None`` (JSON null)."""
    flat = positions.reshape(-1) / _SCALE
    bad = ~np.isfinite(flat)
    ints = np.rint(np.where(bad, 0.0, flat)).astype(np.int64)
    if not bad.any():
        return ints.tolist()  # type: ignore[no-any-return]
    obj = ints.astype(object)
    obj[bad] = None
    return obj.tolist()  # type: ignore[no-any-return]


def _clock(motions: Sequence[Motion]) -> tuple[float, float, float]:
    """Common clock: first time, last time and the slider step (seconds)."""
    tmin = min(float(m.times[0]) for m in motions)
    tmax = max(float(m.times[-1]) for m in motions)
    steps = [float(np.min(np.diff(m.times))) for m in motions if m.n_frames > 1]
    span = tmax - tmin
    dt = min(steps) if steps else (span / 100.0 if span > 0 else 0.01)
    if span > 0:
        dt = max(dt, span / 100_000.0)  # bounded slider resolution
    return tmin, tmax, dt


def viewer_data(
    motions: Motion | Sequence[Motion],
    *,
    links: Sequence[tuple[str, str]] | None = None,
    labels: Sequence[str] | None = None,
    targets: ArrayLike | None = None,
    title: str = "motionreg",
    layout: Literal["overlay", "side-by-side"] = "overlay",
    colors: Sequence[str] | None = None,
    azim: float = -60.0,
    elev: float = 15.0,
    curve: Mapping[str, Any] | None = None,
    box: Mapping[str, Any] | None = None,
    shelves: ArrayLike | None = None,
) -> dict[str, Any]:
    """The JSON-ready payload embedded by :func:`write_viewer` (see there).

    Examples
    --------
    The payload is plain JSON: positions as integers of 0.1 mm, links as marker columns:

    >>> import numpy as np
    >>> from motionreg import Motion
    >>> t = np.linspace(0.0, 1.0, 11)
    >>> hand = np.stack([0.6 * t, 0.0 * t, 1.0 + 0.1 * np.sin(np.pi * t)], axis=-1)
    >>> arm = Motion(np.stack([np.zeros((11, 3)) + [0.0, 0.0, 1.0], hand], axis=1), ["S", "W"],
    ...              rate=10.0, name="reach")
    >>> import json
    >>> from motionreg.viz.viewer import viewer_data
    >>> data = viewer_data(arm, links=[("S", "W")], targets=[0.6, 0.0, 1.0])
    >>> motion = json.loads(json.dumps(data))["motions"][0]
    >>> data["scale"], motion["n_frames"], motion["links"], motion["pos"][3:6]
    (0.0001, 11, [[0, 1]], [0, 0, 10000])
    """
    items = check_motions(motions)
    names = check_labels(labels, items)
    pairs = check_links(links)
    tgt = check_targets(targets)
    if layout == "overlay":
        offsets = np.zeros((len(items), 3))
    elif layout == "side-by-side":
        offsets = side_by_side_offsets(items)
    else:
        raise SpecError(f"layout must be 'overlay' or 'side-by-side', got {layout!r}")
    palette = list(colors) if colors is not None else list(PALETTE)
    if not palette:
        raise SpecError("colors is empty: expected at least one CSS colour")
    for name, val in (("azim", azim), ("elev", elev)):
        if not math.isfinite(val):
            raise SpecError(f"{name} must be a finite angle in degrees, got {val!r}")
    tmin, tmax, dt = _clock(items)
    # Targets are shown once per panel when motions are laid side by side.
    panel_offsets = offsets if layout == "side-by-side" else offsets[:1]
    tgt_all = (tgt[None, :, :] + panel_offsets[:, None, :]).reshape(-1, 3)
    return {
        "version": 1,
        "title": title,
        "layout": layout,
        "scale": _SCALE,
        "tmin": round(tmin, 6),
        "tmax": round(tmax, 6),
        "dt": dt,
        "floor_z": None,
        "view": {"azim": float(azim), "elev": float(elev)},
        "motions": [
            {
                "label": names[i],
                "color": palette[i % len(palette)],
                "n_frames": m.n_frames,
                "n_markers": m.n_markers,
                "markers": list(m.markers),
                "times": [round(t, 6) for t in m.times.tolist()],
                "links": [list(p) for p in link_indices(m, pairs)],
                "offset": offsets[i].tolist(),
                "pos": _encode_positions(m.positions),
            }
            for i, m in enumerate(items)
        ],
        "targets": np.rint(tgt_all / _SCALE).astype(np.int64).tolist(),
        "curve": _check_curve(curve),
        "box": _check_box(box, items[0]),
        "shelves": check_targets(shelves).round(6).tolist() if shelves is not None else [],
    }


def _check_curve(curve: Mapping[str, Any] | None) -> dict[str, Any] | None:
    """A curve under the figure: ``label``, ``times`` (s) and ``values``, same length."""
    if curve is None:
        return None
    try:
        tt = np.asarray(curve["times"], dtype=np.float64).reshape(-1)
        vv = np.asarray(curve["values"], dtype=np.float64).reshape(-1)
        label = str(curve.get("label", ""))
    except (KeyError, TypeError, ValueError) as exc:
        raise SpecError(f"curve must be a mapping with 'times' and 'values' (numbers) and "
                        f"an optional 'label': {exc}") from None
    if tt.shape != vv.shape or len(tt) < 2:
        raise ShapeError(f"curve times {tt.shape} and values {vv.shape} must be of one length "
                         "of at least 2")
    if not np.all(np.isfinite(tt)) or not np.all(np.diff(tt) > 0):
        raise ShapeError("curve times must be finite and strictly increasing")
    return {"label": label, "times": [round(float(t), 6) for t in tt],
            "values": [None if not np.isfinite(v) else round(float(v), 6) for v in vv]}


def _check_box(box: Mapping[str, Any] | None, motion: Motion) -> dict[str, Any] | None:
    """A box held between two markers of the first motion (``between``), on ``frames``
    (a boolean per frame; default all), ``depth`` and ``height`` metres."""
    if box is None:
        return None
    a, b = tuple(box.get("between", ("LGRIP", "RGRIP")))
    if a not in motion or b not in motion:
        raise SpecError(f"box between {a!r} and {b!r}: the motion has no such markers")
    frames = np.ones(motion.n_frames, dtype=bool) if box.get("frames") is None else (
        np.asarray(box["frames"], dtype=bool).reshape(-1))
    if frames.shape != (motion.n_frames,):
        raise ShapeError(f"box frames must be one boolean per frame ({motion.n_frames}), got "
                         f"{frames.shape}")
    depth, height = float(box.get("depth", 0.25)), float(box.get("height", 0.2))
    if not (0 < depth < 3 and 0 < height < 3):
        raise SpecError(f"box depth and height must be between 0 and 3 m, got {depth}, "
                        f"{height}")
    return {"a": motion.index(a), "b": motion.index(b), "frames": frames.astype(int).tolist(),
            "depth": depth, "height": height}


def _asset(name: str) -> str:
    return resources.files("motionreg.viz").joinpath(name).read_text(encoding="utf-8")


def render_viewer(data: dict[str, Any]) -> str:
    """HTML text of the viewer for a payload made by :func:`viewer_data`.

    Examples
    --------
    One self-contained page: no script or style is loaded from the network:

    >>> import numpy as np
    >>> from motionreg import Motion
    >>> t = np.linspace(0.0, 1.0, 11)
    >>> hand = np.stack([0.6 * t, 0.0 * t, 1.0 + 0.1 * np.sin(np.pi * t)], axis=-1)
    >>> arm = Motion(np.stack([np.zeros((11, 3)) + [0.0, 0.0, 1.0], hand], axis=1), ["S", "W"],
    ...              rate=10.0, name="reach")
    >>> from motionreg.viz.viewer import render_viewer, viewer_data
    >>> html = render_viewer(viewer_data(arm, links=[("S", "W")], title="A reach"))
    >>> html.startswith("<!DOCTYPE html>"), "<title>A reach</title>" in html, 'src="http' in html
    (True, True, False)
    """
    payload = json.dumps(data, separators=(",", ":"), allow_nan=False, ensure_ascii=False)
    # Keep the JSON inside its <script> element whatever the labels contain.
    payload = payload.replace("</", "<\\/").replace("<!--", "<\\u0021--")
    script = _asset("viewer.js")
    page = _asset("viewer.html")
    before, sep, after = page.partition("__MOTIONREG_SCRIPT__")
    if not sep:
        raise SpecError("viewer.html template lacks its __MOTIONREG_SCRIPT__ placeholder")
    # Substitute title and data in the template parts only, never inside the script.
    parts = []
    for chunk in (before, after):
        chunk = chunk.replace("__MOTIONREG_TITLE__", html.escape(str(data["title"])))
        chunk = chunk.replace("__MOTIONREG_DATA__", payload)
        parts.append(chunk)
    return parts[0] + script + parts[1]


def write_viewer(
    motions: Motion | Sequence[Motion],
    path: str | os.PathLike[str],
    *,
    links: Sequence[tuple[str, str]] | None = None,
    labels: Sequence[str] | None = None,
    targets: ArrayLike | None = None,
    title: str = "motionreg",
    layout: Literal["overlay", "side-by-side"] = "overlay",
    colors: Sequence[str] | None = None,
    azim: float = -60.0,
    elev: float = 15.0,
    curve: Mapping[str, Any] | None = None,
    box: Mapping[str, Any] | None = None,
    shelves: ArrayLike | None = None,
) -> Path:
    """Write an interactive 3D stick-figure viewer as one self-contained HTML file.

    The page needs no network: data (JSON, positions rounded to 0.1 mm) and
    a small canvas renderer are inlined. It shows every motion as a stick
    figure in its own colour with a legend, the target(s) as circled
    crosses, a floor grid (Z up) with X/Y/Z axes at the origin, and play /
    pause, a time slider, the clock in seconds, the frame of each motion,
    playback speed and loop. Drag to orbit, shift-drag to pan, wheel to zoom.

    All motions play on one clock given by their own frame times (seconds):
    a motion is linearly interpolated between its frames and holds its first
    / last pose outside its time range, so motions of different durations or
    frame rates stay in step. Shift ``Motion.times`` first to align starts.

    Parameters
    ----------
    motions : Motion or sequence of Motion
        The motions to show, e.g. ``[predicted, observed]``. Positions have
        shape ``(n_frames, n_markers, 3)`` in metres; NaN positions are not
        drawn (nor the links touching them).
    path : path-like
        The HTML file to write (atomically).
    links : sequence of (str, str), optional
        Marker pairs joined by a segment. A link is drawn for each motion
        that has both markers and skipped for the others. ``None`` draws the
        markers as points only.
    labels : sequence of str, optional
        Legend labels, one per motion; defaults to ``Motion.name`` or
        ``"motion i"``.
    targets : array_like, shape (3,) or (n_targets, 3), optional
        Target points in metres, drawn as markers.
    title : str, default "motionreg"
        Page title, shown top right.
    layout : {"overlay", "side-by-side"}, default "overlay"
        ``"overlay"`` draws all motions in the same place;
        ``"side-by-side"`` shifts each motion along X next to the previous
        one (0.3 m apart) and repeats the targets for each of them.
    colors : sequence of str, optional
        CSS colours of the motions, cycled; defaults to :data:`PALETTE`.
    azim, elev : float, default -60, 15
        Initial camera azimuth (from +X towards +Y) and elevation, degrees.
    curve : mapping, optional
        ``{"label": str, "times": (n,) s, "values": (n,)}``: a curve drawn in a
        panel under the figure (an angle, the L5/S1 compression) with a cursor
        that follows the time slider and its value at the cursor.
    box : mapping, optional
        ``{"between": ("LGRIP", "RGRIP"), "frames": (n_frames,) bool,
        "depth": 0.25, "height": 0.2}``: a box drawn between two markers of
        the first motion on the frames where it is held.
    shelves : array_like, shape (3,) or (n, 3), optional
        Shelf points (m): a 0.6 x 0.35 m horizontal board is drawn under each.

    Returns
    -------
    Path
        ``path``.

    Raises
    ------
    ShapeError
        No motions, a motion without frames, labels not one per motion,
        targets not of shape ``(3,)`` / ``(n, 3)`` or not finite.
    SpecError
        An item that is not a Motion, a link that is not a pair, an unknown
        layout, an infinite angle.

    Notes
    -----
    The page reads start options from the URL fragment, e.g.
    ``viewer.html#t=0.5&paused&azim=90&elev=5``, and reports its state on
    ``<body>``: ``data-status="ok"`` once the first frame is drawn,
    ``data-errors`` (count of script errors), ``data-t`` and ``data-frames``
    (0-based frame shown for each motion), ``data-curve-value`` (the curve at
    the cursor) and ``data-hover`` (the marker under the pointer, whose name
    is shown beside it).

    Examples
    --------
    >>> import numpy as np
    >>> from motionreg import Motion
    >>> t = np.linspace(0.0, 1.0, 11)
    >>> hand = np.stack([0.6 * t, 0.0 * t, 1.0 + 0.1 * np.sin(np.pi * t)], axis=-1)
    >>> arm = Motion(np.stack([np.zeros((11, 3)) + [0.0, 0.0, 1.0], hand], axis=1), ["S", "W"],
    ...              rate=10.0, name="reach")
    >>> import tempfile
    >>> from pathlib import Path
    >>> from motionreg.viz.viewer import write_viewer
    >>> folder = tempfile.TemporaryDirectory()
    >>> page = write_viewer([arm, arm.replace(name="again")], Path(folder.name) / "reach.html",
    ...                     links=[("S", "W")], layout="side-by-side")
    >>> page.name, '"layout":"side-by-side"' in page.read_text()
    ('reach.html', True)
    >>> folder.cleanup()
    """
    data = viewer_data(
        motions,
        links=links,
        labels=labels,
        targets=targets,
        title=title,
        layout=layout,
        colors=colors,
        azim=azim,
        elev=elev,
        curve=curve,
        box=box,
        shelves=shelves,
    )
    text = render_viewer(data)
    target = Path(path)
    with atomic_path(target) as tmp:
        tmp.write_text(text, encoding="utf-8")
    return target

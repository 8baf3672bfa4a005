"""Static stick figures and curve plots (matplotlib, imported when called).

- :func:`draw_stick_figure`: one posture on a 3D axes.
- :func:`contact_sheet`: key frames of several motions, one panel each.
- :func:`plot_radial_deviation`: the paper's Figure 1, distance of a marker
  from the straight line joining its start and end positions, against
  normalised time.
- :func:`plot_curves`: any family of curves against normalised time.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..errors import ShapeError, UnknownMarkerError
from ..motion import Motion

__all__ = ["contact_sheet", "draw_stick_figure", "plot_curves", "plot_radial_deviation",
           "radial_deviation"]


def _pyplot() -> Any:
    import matplotlib

    if matplotlib.get_backend().lower() not in ("agg", "pdf", "svg", "ps", "cairo"):
        matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def draw_stick_figure(
    ax: Any,
    positions: ArrayLike,
    markers: Sequence[str],
    links: Sequence[tuple[str, str]],
    *,
    color: str = "C0",
    linewidth: float = 1.5,
    marker_size: float = 6.0,
    alpha: float = 1.0,
    **style: Any,
) -> Any:
    """Draw one posture as segments between linked markers.

    Parameters
    ----------
    ax : matplotlib 3D axes
    positions : array_like, shape (n_markers, 3)
        Marker positions, metres (Z up). NaN markers and their links are
        skipped.
    markers : sequence of str, length n_markers
    links : sequence of (str, str)
        Pairs of marker names to join.
    color, linewidth, marker_size, alpha
        Line style; other keywords go to ``ax.plot``.

    Returns
    -------
    ax

    Examples
    --------
    One segment per link; a link touching an unseen (NaN) marker is not drawn:

    >>> import matplotlib.pyplot as plt
    >>> import numpy as np
    >>> from motionreg.viz.sticks import draw_stick_figure
    >>> arm = np.array([[0.0, 0.0, 1.0], [0.3, 0.0, 1.0], [0.6, 0.0, 1.0]])
    >>> links = [("S", "E"), ("E", "W")]
    >>> fig = plt.figure()
    >>> ax = draw_stick_figure(fig.add_subplot(projection="3d"), arm, ["S", "E", "W"], links)
    >>> [line.get_xdata().tolist() for line in ax.lines]
    [[0.0, 0.3], [0.3, 0.6]]
    >>> arm[2] = np.nan
    >>> ax = draw_stick_figure(fig.add_subplot(projection="3d"), arm, ["S", "E", "W"], links)
    >>> [line.get_xdata().tolist() for line in ax.lines]
    [[0.0, 0.3]]
    >>> plt.close(fig)
    """
    pos = np.asarray(positions, dtype=np.float64)
    names = list(markers)
    if pos.shape != (len(names), 3):
        raise ShapeError(
            f"Expected positions with shape ({len(names)}, 3), got shape {pos.shape}"
        )
    index = {m: i for i, m in enumerate(names)}
    for a, b in links:
        for m in (a, b):
            if m not in index:
                raise UnknownMarkerError(f"link ({a}, {b}) names unknown marker {m!r}")
        seg = pos[[index[a], index[b]]]
        if np.all(np.isfinite(seg)):
            ax.plot(seg[:, 0], seg[:, 1], seg[:, 2], color=color, linewidth=linewidth,
                    alpha=alpha, **style)
    ok = np.all(np.isfinite(pos), axis=1)
    ax.scatter(pos[ok, 0], pos[ok, 1], pos[ok, 2], color=color, s=marker_size, alpha=alpha,
               depthshade=False)
    return ax


def contact_sheet(
    motions: Sequence[Motion],
    links: Sequence[tuple[str, str]],
    *,
    frames_per_motion: int = 5,
    titles: Sequence[str] | None = None,
    path: str | os.PathLike[str] | None = None,
    trace: str | None = "RGRIP",
    elev: float = 12.0,
    azim: float = -60.0,
    ncols: int | None = None,
) -> Any:
    """Key frames of each motion overlaid in one 3D panel per motion.

    Parameters
    ----------
    motions : sequence of Motion
    links : sequence of (str, str)
    frames_per_motion : int, default 5
        Evenly spaced frames drawn (first and last included), light to dark.
    titles : sequence of str, optional
        One per motion (default: the motion names).
    path : path-like, optional
        Save the figure there (PNG, 110 dpi).
    trace : str or None, default "RGRIP"
        A marker whose whole path is drawn as a dotted line.
    elev, azim : float
        View angles in degrees.
    ncols : int, optional
        Panels per row (default: up to 4).

    Returns
    -------
    matplotlib.figure.Figure

    Examples
    --------
    One panel per motion, five key frames each:

    >>> import numpy as np
    >>> from motionreg import Motion
    >>> t = np.linspace(0.0, 1.0, 11)
    >>> hand = np.stack([0.6 * t, 0.0 * t, 1.0 + 0.1 * np.sin(np.pi * t)], axis=-1)
    >>> arm = Motion(np.stack([np.zeros((11, 3)) + [0.0, 0.0, 1.0], hand], axis=1), ["S", "W"],
    ...              rate=10.0, name="reach")
    >>> import matplotlib.pyplot as plt
    >>> from motionreg.viz.sticks import contact_sheet
    >>> fig = contact_sheet([arm, arm.replace(name="again")], [("S", "W")], trace="W")
    >>> [ax.get_title() for ax in fig.axes]
    ['reach', 'again']
    >>> plt.close(fig)
    """
    plt = _pyplot()
    n = len(motions)
    if n == 0:
        raise ShapeError("contact_sheet needs at least one motion")
    if titles is not None and len(titles) != n:
        raise ShapeError(f"got {len(titles)} titles for {n} motions")
    cols = ncols or min(4, n)
    rows = int(np.ceil(n / cols))
    fig = plt.figure(figsize=(3.2 * cols, 3.4 * rows))
    allpos = np.concatenate([m.positions.reshape(-1, 3) for m in motions])
    lo, hi = np.nanmin(allpos, axis=0), np.nanmax(allpos, axis=0)
    half = 0.5 * float(np.max(hi - lo))
    mid = 0.5 * (lo + hi)
    cmap = plt.get_cmap("viridis")
    for k, m in enumerate(motions):
        ax = fig.add_subplot(rows, cols, k + 1, projection="3d")
        frames = np.unique(np.linspace(0, m.n_frames - 1, frames_per_motion).round().astype(int))
        for j, f in enumerate(frames):
            shade = cmap(0.85 * (1.0 - j / max(len(frames) - 1, 1)))
            draw_stick_figure(ax, m.positions[f], m.markers, links, color=shade,
                              linewidth=1.2, marker_size=3.0)
        if trace is not None and trace in m:
            p = m.marker(trace)
            ax.plot(p[:, 0], p[:, 1], p[:, 2], ":", color="C3", linewidth=1.2)
        ax.set_xlim(mid[0] - half, mid[0] + half)
        ax.set_ylim(mid[1] - half, mid[1] + half)
        ax.set_zlim(max(0.0, mid[2] - half), max(0.0, mid[2] - half) + 2 * half)
        ax.set_box_aspect((1, 1, 1))
        ax.view_init(elev=elev, azim=azim)
        ax.set_xlabel("x")
        ax.set_ylabel("y")
        ax.tick_params(labelsize=6)
        ax.set_title(titles[k] if titles is not None else (m.name or f"motion {k}"), fontsize=8)
    fig.tight_layout()
    if path is not None:
        fig.savefig(os.fspath(path), dpi=110)
    return fig


def radial_deviation(positions: ArrayLike) -> NDArray[np.float64]:
    """Distance of a path from the straight line through its first and last points.

    Parameters
    ----------
    positions : array_like, shape (n_frames, 3)
        Metres; NaN frames give NaN.

    Returns
    -------
    ndarray, shape (n_frames,)
        Metres; 0 at both ends.

    Examples
    --------
    >>> import numpy as np
    >>> from motionreg.viz.sticks import radial_deviation
    >>> radial_deviation([[0.0, 0.0, 0.0], [0.5, 0.2, 0.0], [1.0, 0.0, 0.0]]).tolist()
    [0.0, 0.2, 0.0]
    """
    p = np.asarray(positions, dtype=np.float64)
    if p.ndim != 2 or p.shape[1] != 3:
        raise ShapeError(f"Expected positions with shape (n_frames, 3), got shape {p.shape}")
    s, e = p[0], p[-1]
    axis = e - s
    length = float(np.linalg.norm(axis))
    if length == 0.0:
        return np.asarray(np.linalg.norm(p - s, axis=1))
    u = axis / length
    d = p - s
    return np.asarray(np.linalg.norm(d - np.outer(d @ u, u), axis=1))


def plot_curves(
    curves: Sequence[ArrayLike],
    *,
    times: Sequence[ArrayLike] | None = None,
    ax: Any = None,
    labels: Sequence[str] | None = None,
    xlabel: str = "normalised time",
    ylabel: str = "",
    title: str | None = None,
    **style: Any,
) -> Any:
    """Plot curves against normalised time (each curve's own samples on [0, 1]).

    Parameters
    ----------
    curves : sequence of array_like, each shape (n_i,)
    times : sequence of array_like, optional
        Abscissae per curve (default ``linspace(0, 1, n_i)``).
    ax : matplotlib axes, optional
    labels : sequence of str, optional

    Returns
    -------
    ax

    Examples
    --------
    >>> import matplotlib.pyplot as plt
    >>> import numpy as np
    >>> from motionreg.viz.sticks import plot_curves
    >>> ax = plot_curves([np.sin(np.linspace(0, np.pi, 20)), np.zeros(50)], labels=["a", "b"])
    >>> len(ax.lines), ax.lines[0].get_xdata()[[0, -1]].tolist(), ax.get_xlabel()
    (2, [0.0, 1.0], 'normalised time')
    >>> plt.close(ax.figure)
    """
    plt = _pyplot()
    if ax is None:
        _, ax = plt.subplots(figsize=(6, 4))
    for i, c in enumerate(curves):
        y = np.asarray(c, dtype=np.float64)
        x = np.linspace(0.0, 1.0, y.size) if times is None else np.asarray(times[i], float)
        ax.plot(x, y, label=None if labels is None else labels[i], **style)
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    if title:
        ax.set_title(title)
    if labels is not None:
        ax.legend(fontsize=6, ncol=2)
    return ax


def plot_radial_deviation(
    motions: Sequence[Motion],
    marker: str = "RGRIP",
    *,
    ax: Any = None,
    path: str | os.PathLike[str] | None = None,
    title: str | None = None,
    **style: Any,
) -> Any:
    """The paper's Figure 1: radial deviation of ``marker`` from its start-end line.

    Parameters
    ----------
    motions : sequence of Motion
    marker : str, default "RGRIP"
    ax : matplotlib axes, optional
    path : path-like, optional
        Save the figure there.

    Returns
    -------
    ax

    Examples
    --------
    >>> import numpy as np
    >>> from motionreg import Motion
    >>> t = np.linspace(0.0, 1.0, 11)
    >>> hand = np.stack([0.6 * t, 0.0 * t, 1.0 + 0.1 * np.sin(np.pi * t)], axis=-1)
    >>> arm = Motion(np.stack([np.zeros((11, 3)) + [0.0, 0.0, 1.0], hand], axis=1), ["S", "W"],
    ...              rate=10.0, name="reach")
    >>> import matplotlib.pyplot as plt
    >>> from motionreg.viz.sticks import plot_radial_deviation
    >>> ax = plot_radial_deviation([arm], marker="W")
    >>> line = ax.lines[0].get_ydata()
    >>> round(float(line[0]), 6), round(float(line.max()), 3)
    (0.0, 10.0)
    >>> plt.close(ax.figure)
    """
    plt = _pyplot()
    if ax is None:
        _, ax = plt.subplots(figsize=(6, 4))
    curves = [100.0 * radial_deviation(m.marker(marker)) for m in motions]
    style.setdefault("color", "k")
    style.setdefault("linewidth", 0.8)
    plot_curves(curves, ax=ax, ylabel=f"radial deviation of {marker} (cm)", title=title,
                **style)
    if path is not None:
        ax.figure.tight_layout()
        ax.figure.savefig(os.fspath(path), dpi=110)
    return ax

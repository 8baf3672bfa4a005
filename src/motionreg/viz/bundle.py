"""A bundle of sampled motions in the viewer: the spread of a population around its mean.

:func:`write_sample_viewer` shows the samples of one row of
:meth:`motionreg.model.MotionModel.sample` as faint stick figures overlaid,
with the mean prediction (optional) drawn opaque on top.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from ..errors import ShapeError
from ..model.sampling import Samples
from ..motion import Motion
from .viewer import write_viewer

__all__ = ["write_sample_viewer"]


def write_sample_viewer(samples: Samples, path: str | os.PathLike[str], *, row: int = 0,
                        mean: NDArray[np.float64] | None = None,
                        links: Sequence[tuple[str, str]] | None = None,
                        max_samples: int = 40, color: str = "rgba(31, 119, 180, 0.28)",
                        title: str = "motionreg: sampled motions") -> Path:
    """Write the viewer (HTML) of up to ``max_samples`` samples of row ``row``.

    Parameters
    ----------
    samples : Samples
        From :meth:`~motionreg.model.MotionModel.sample`.
    path : path-like
        The HTML file (written atomically).
    row : int, default 0
    mean : ndarray, shape (n_frames, n_markers, 3), optional
        The mean prediction of the row, drawn opaque red.
    links : sequence of (str, str), optional
        Marker pairs to join (e.g. ``body.links``).
    max_samples : int, default 40
    color : str
        CSS colour of the samples (translucent by default).
    title : str

    Returns
    -------
    Path

    Examples
    --------
    >>> import tempfile
    >>> pos = np.random.default_rng(0).normal(size=(1, 3, 4, 2, 3))
    >>> s = Samples(pos, np.ones((1, 3)), np.zeros((1, 3), np.int64), ["A", "B"], 1.0)
    >>> folder = tempfile.TemporaryDirectory()
    >>> page = write_sample_viewer(s, Path(folder.name) / "bundle.html", links=[("A", "B")],
    ...                            mean=pos[0].mean(axis=0))
    >>> text = page.read_text()
    >>> text.count('"label":"sample'), '"label":"mean"' in text
    (3, True)
    >>> folder.cleanup()
    """
    if not 0 <= row < samples.n_rows:
        raise ShapeError(f"row {row} is out of range for {samples.n_rows} sampled row(s)")
    k = min(samples.n, max(1, int(max_samples)))
    motions = []
    for j in range(k):
        t = np.linspace(0.0, float(samples.durations[row, j]), samples.n_frames)
        motions.append(Motion(samples.positions[row, j], samples.markers, times=t,
                              name=f"sample {j + 1}"))
    colors = [color] * k
    if mean is not None:
        m = np.asarray(mean, dtype=np.float64)
        if m.shape != samples.positions.shape[2:]:
            raise ShapeError(f"mean must have shape {samples.positions.shape[2:]} (frames, "
                             f"markers, 3), got {m.shape}")
        t = np.linspace(0.0, float(np.median(samples.durations[row])), samples.n_frames)
        motions.append(Motion(m, samples.markers, times=t, name="mean"))
        colors.append("#d62728")
    return write_viewer(motions, path, links=links, colors=colors, title=title)

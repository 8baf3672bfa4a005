"""What a user sees in a figure file: a decodable image with drawn content."""

from __future__ import annotations

from pathlib import Path

import numpy as np


def assert_figure(path: Path, *, min_size: tuple[int, int] = (200, 150),
                  min_ink: float = 0.01, min_colours: int = 3) -> np.ndarray:
    """Decode the PNG at ``path`` and check it is a drawn figure, not an empty canvas.

    Returns the RGB pixels, shape (height, width, 3), uint8. ``min_ink`` is the least
    fraction of pixels that differ from the most common (background) colour;
    ``min_colours`` the least number of distinct colours drawn.
    """
    from PIL import Image

    data = path.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n", f"{path} is not a PNG"
    with Image.open(path) as im:
        im.load()
        img = np.asarray(im.convert("RGB"))
    h, w = img.shape[:2]
    assert w >= min_size[0] and h >= min_size[1], (path, img.shape)
    flat = img.reshape(-1, 3)
    colours, counts = np.unique(flat, axis=0, return_counts=True)
    background = colours[np.argmax(counts)]
    ink = float(np.mean(np.any(flat != background, axis=1)))
    assert ink >= min_ink, f"{path}: only {ink:.4f} of the pixels are drawn"
    assert len(colours) >= min_colours, f"{path}: {len(colours)} colours"
    return img

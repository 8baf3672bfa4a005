"""Progress display for long work (fitting, cross-validation, loading, generation).

One helper, :func:`track`, used everywhere: it shows a rich progress bar on
stderr when ``enabled`` and stderr is a terminal (or ``force`` is set), and
otherwise simply iterates.
"""

from __future__ import annotations

import sys
from collections.abc import Iterable, Iterator
from typing import TypeVar

T = TypeVar("T")

__all__ = ["track"]


def track(
    items: Iterable[T],
    description: str,
    *,
    total: int | None = None,
    enabled: bool = True,
    force: bool = False,
) -> Iterator[T]:
    """Iterate over ``items`` with a progress bar on stderr.

    Parameters
    ----------
    items : iterable
    description : str
        Shown left of the bar (e.g. ``"Loading trials"``).
    total : int, optional
        Number of items, if ``items`` has no ``len``.
    enabled : bool, default True
        False: no display at all.
    force : bool, default False
        Show the bar even when stderr is not a terminal.
    """
    if not enabled or not (force or sys.stderr.isatty()):
        yield from items
        return
    from rich.console import Console
    from rich.progress import track as rich_track

    yield from rich_track(
        items, description=description, total=total,
        console=Console(stderr=True, force_terminal=True if force else None),
        transient=True,
    )

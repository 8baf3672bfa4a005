"""Memory estimates: refuse a request that cannot fit before allocating it."""

from __future__ import annotations

import os

from .errors import ResourceError

__all__ = ["SMALL_REQUEST", "available_memory", "check_memory"]

#: Requests below this many bytes are not checked (a MemoryError there is still
#: turned into one line by the command).
SMALL_REQUEST = 64 * 2**20


def available_memory() -> int | None:
    """Bytes of memory available to allocate now (MemAvailable on Linux), or None."""
    try:
        with open("/proc/meminfo", encoding="ascii") as fh:
            for line in fh:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    try:
        return int(os.sysconf("SC_AVPHYS_PAGES")) * int(os.sysconf("SC_PAGE_SIZE"))
    except (ValueError, OSError, AttributeError):
        return None


def _size(n: float) -> str:
    for unit in ("B", "KiB", "MiB", "GiB", "TiB", "PiB"):
        if abs(n) < 1024 or unit == "PiB":
            return f"{n:.1f} {unit}" if unit != "B" else f"{int(n)} B"
        n /= 1024
    return f"{n:.1f} PiB"  # pragma: no cover


def check_memory(n_bytes: float, what: str, advice: str) -> None:
    """Raise :class:`ResourceError` when ``n_bytes`` exceed the memory available.

    Parameters
    ----------
    n_bytes : float
        Estimated peak allocation of the request.
    what : str
        The request, e.g. ``"predicting 700000 rows of 50 frames"``.
    advice : str
        What to do instead.

    Requests under :data:`SMALL_REQUEST` bytes pass unchecked.
    """
    if n_bytes < SMALL_REQUEST:
        return  # reading /proc/meminfo costs ~50 us: not on every small prediction
    avail = available_memory()
    if avail is not None and n_bytes > 0.9 * avail:
        raise ResourceError(f"{what} needs about {_size(n_bytes)} of memory, more than the "
                            f"{_size(avail)} available; {advice}")

"""motionreg._resources: the memory estimate that refuses requests before allocating."""

from __future__ import annotations

import builtins
import os
from typing import Any

import pytest

from motionreg import _resources
from motionreg.errors import ResourceError


def test_available_memory_is_meminfo(monkeypatch: pytest.MonkeyPatch) -> None:
    """MemAvailable of /proc/meminfo, in bytes (read here independently)."""
    with open("/proc/meminfo", encoding="ascii") as fh:
        kib = next(int(ln.split()[1]) for ln in fh if ln.startswith("MemAvailable:"))
    got = _resources.available_memory()
    assert got is not None and abs(got - kib * 1024) < 0.2 * kib * 1024  # memory moves


def _no_meminfo(monkeypatch: pytest.MonkeyPatch) -> None:
    real = builtins.open

    def fake(path: Any, *a: Any, **k: Any) -> Any:
        if str(path) == "/proc/meminfo":
            raise OSError("no /proc here")
        return real(path, *a, **k)

    monkeypatch.setattr(builtins, "open", fake)


def test_without_meminfo_the_page_count_is_used(monkeypatch: pytest.MonkeyPatch) -> None:
    _no_meminfo(monkeypatch)
    pages = {"SC_AVPHYS_PAGES": 1000, "SC_PAGE_SIZE": 4096}
    monkeypatch.setattr(os, "sysconf", lambda name: pages[name])
    assert _resources.available_memory() == 4096 * 1000
    with pytest.raises(ResourceError, match=r"needs about 100\.0 MiB .* than the 3\.9 MiB"):
        _resources.check_memory(100 * 2**20, "a test request", "ask for less")
    pages["SC_AVPHYS_PAGES"] = 30_000  # 117 MiB available
    _resources.check_memory(100 * 2**20, "a test request", "ask for less")  # under 90%


def test_small_requests_are_not_checked(monkeypatch: pytest.MonkeyPatch) -> None:
    """Reading /proc/meminfo costs about 50 us, a sixth of a one-lift prediction."""
    def fail() -> int:
        raise AssertionError("read for a small request")

    monkeypatch.setattr(_resources, "available_memory", fail)
    _resources.check_memory(_resources.SMALL_REQUEST - 1, "a small request", "-")
    with pytest.raises(AssertionError):
        _resources.check_memory(_resources.SMALL_REQUEST, "a large request", "-")


def test_without_any_estimate_nothing_is_refused(monkeypatch: pytest.MonkeyPatch) -> None:
    _no_meminfo(monkeypatch)

    def no_sysconf(name: str) -> int:
        raise ValueError(name)

    monkeypatch.setattr(os, "sysconf", no_sysconf)
    assert _resources.available_memory() is None
    _resources.check_memory(1e30, "a huge request", "ask for less")


@pytest.mark.parametrize(("n", "text"), [(512, "512 B"), (2048, "2.0 KiB"),
                                         (3 * 2**30, "3.0 GiB"), (2**60, "1024.0 PiB")])
def test_sizes_read_as_people_write_them(n: float, text: str) -> None:
    assert _resources._size(n) == text

"""motionreg.backend: the backend as an argument or a per-thread context, and "auto"."""

from __future__ import annotations

import threading
from typing import Any

import numpy as np
import pytest

from motionreg import backend, kernels, trajectory
from motionreg.backend import COMPILE_WORTH, current, resolve, use_backend
from motionreg.errors import SpecError
from motionreg.stretchpivot import Chain

CHAIN = Chain(["A", "B", "C", "D"])
LENGTHS = np.array([1.0, 1.0, 1.0])
Q = np.array([0.5, 0.0, 1.0, 0.0, 0.0, 1.0, 0.0])
P, D = np.zeros(3), np.array([2.0, 0.0, 0.0])


def test_use_backend_is_restored_and_nests() -> None:
    assert current() == "auto"
    with use_backend("numpy"):
        assert current() == "numpy"
        with use_backend("numba"):
            assert current() == "numba"
        assert current() == "numpy"
    assert current() == "auto"
    with pytest.raises(RuntimeError, match="inside"), use_backend("numpy"):
        raise RuntimeError("inside")
    assert current() == "auto"  # restored on an exception too


def test_use_backend_is_per_thread() -> None:
    """A thread's context does not leak into another thread running at the same time."""
    inside = threading.Event()
    release = threading.Event()
    seen: dict[str, str] = {}

    def worker() -> None:
        with use_backend("numpy"):
            seen["worker"] = current()
            inside.set()
            release.wait(10)
        seen["worker after"] = current()

    t = threading.Thread(target=worker)
    with use_backend("numba"):
        t.start()
        assert inside.wait(10)
        seen["main"] = current()
        release.set()
        t.join(10)
    assert seen == {"worker": "numpy", "main": "numba", "worker after": "auto"}
    # a new thread starts at the default, whatever the starting thread's context
    with use_backend("numpy"):
        t2 = threading.Thread(target=lambda: seen.__setitem__("new", current()))
        t2.start()
        t2.join(10)
    assert seen["new"] == "auto"


@pytest.mark.parametrize("bad", ["fortran", "NUMPY", "", "cuda"])
def test_unknown_backend_names_the_valid_ones(bad: str) -> None:
    for call in (lambda: use_backend(bad).__enter__(),  # type: ignore[arg-type]
                 lambda: resolve(bad, module="chain", function="decode_chain"),
                 lambda: CHAIN.decode(Q, P, D, LENGTHS, backend=bad),  # type: ignore[arg-type]
                 lambda: trajectory.decode(np.ones((4, 3)), P, D, backend=bad)):  # type: ignore[arg-type]
        with pytest.raises(SpecError) as err:
            call()
        msg = str(err.value)
        assert repr(bad) in msg
        assert all(name in msg for name in ("'auto'", "'numpy'", "'numba'"))
    assert current() == "auto"


def _nothing_compiled(monkeypatch: pytest.MonkeyPatch) -> list[str]:
    """Numba importable, nothing compiled in this process or cached on disk; load() spied."""
    loads: list[str] = []
    fake = object()

    def load() -> Any:
        loads.append("load")
        return fake

    monkeypatch.setattr(kernels, "importable", lambda: True)
    monkeypatch.setattr(kernels, "loaded", lambda: None)
    monkeypatch.setattr(kernels, "ready", lambda module, function: False)
    monkeypatch.setattr(kernels, "cached", lambda module, function: False)
    monkeypatch.setattr(kernels, "load", load)
    return loads


def test_auto_runs_small_requests_on_numpy_when_nothing_is_compiled(
        monkeypatch: pytest.MonkeyPatch) -> None:
    loads = _nothing_compiled(monkeypatch)
    for frames in (0, 1, 50, COMPILE_WORTH - 1):
        assert resolve("auto", module="program", function="predict_rows", frames=frames) is None
        assert resolve(None, module="chain", function="decode_chain", frames=frames) is None
    assert not loads  # nothing imported numba
    assert resolve("numpy", module="chain", function="decode_chain",
                   frames=10 * COMPILE_WORTH) is None
    # a large request compiles (it pays); a cached or compiled kernel is used at any size
    k = resolve("auto", module="program", function="predict_rows", frames=COMPILE_WORTH)
    assert k is not None and loads == ["load"]
    monkeypatch.setattr(kernels, "cached", lambda module, function: function == "decode_rows")
    assert resolve("auto", module="program", function="decode_rows", frames=1) is not None
    assert resolve("auto", module="program", function="predict_rows", frames=1) is None
    monkeypatch.setattr(kernels, "ready", lambda module, function: module == "path")
    assert resolve("auto", module="path", function="decode_paths", frames=1) is not None
    assert resolve("numba", module="chain", function="decode_chain", frames=1) is not None


def test_auto_is_numpy_without_numba_and_numba_is_refused(
        monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(kernels, "importable", lambda: False)
    monkeypatch.setattr(kernels, "load", lambda: None)
    monkeypatch.setattr(kernels, "error", lambda: "ImportError: No module named 'numba'")
    for frames in (1, 10 * COMPILE_WORTH):
        assert resolve("auto", module="chain", function="decode_chain", frames=frames) is None
    ref = CHAIN.decode(Q, P, D, LENGTHS, backend="numpy")
    np.testing.assert_array_equal(CHAIN.decode(Q, P, D, LENGTHS), ref)
    with pytest.raises(SpecError, match=r"numba cannot be used.*No module named 'numba'"):
        CHAIN.decode(Q, P, D, LENGTHS, backend="numba")


def test_the_context_chooses_the_decoder(monkeypatch: pytest.MonkeyPatch) -> None:
    """Inside use_backend("numpy") no kernel runs; an explicit argument beats the context."""
    calls: list[tuple[str, str]] = []

    def spy(module: str, function: str, *args: Any) -> Any:
        calls.append((module, function))
        raise RuntimeError("kernel called")

    monkeypatch.setattr(kernels, "run", spy)
    monkeypatch.setattr(kernels, "load", lambda: object())
    ref = CHAIN.decode(Q, P, D, LENGTHS, backend="numpy")
    with use_backend("numpy"):
        np.testing.assert_array_equal(CHAIN.decode(Q, P, D, LENGTHS), ref)
        trajectory.decode(np.ones((4, 3)), P, D)
        with pytest.raises(RuntimeError, match="kernel called"):
            CHAIN.decode(Q, P, D, LENGTHS, backend="numba")
    assert calls == [("chain", "decode_chain")]
    with use_backend("numba"):
        with pytest.raises(RuntimeError, match="kernel called"):
            trajectory.decode(np.ones((4, 3)), P, D)
        np.testing.assert_array_equal(CHAIN.decode(Q, P, D, LENGTHS, backend="numpy"), ref)
    assert calls == [("chain", "decode_chain"), ("path", "decode_paths")]
    assert backend.current() == "auto"

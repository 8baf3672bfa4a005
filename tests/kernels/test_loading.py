"""motionreg.kernels: numba imported only when needed, the disk cache looked up, and a
compilation announced on one line of stderr with the time it took."""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import pytest

from motionreg import kernels

#: The announcement: one line, the module, and the time in seconds.
ANNOUNCED = re.compile(r"^motionreg: compiling the (\w+) decoder with numba .* "
                       r"(done|failed) in (\d+\.\d) s\n$")


def test_import_motionreg_does_not_import_numba() -> None:
    code = ("import sys, motionreg, motionreg.stretchpivot, motionreg.model, "
            "motionreg.trajectory, motionreg.kernels, motionreg.backend;"
            "print('numba' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True)
    assert out.stdout.strip() == "False"


def test_cached_looks_for_the_index_file(monkeypatch: pytest.MonkeyPatch,
                                         tmp_path: Path) -> None:
    monkeypatch.setenv("NUMBA_CACHE_DIR", str(tmp_path))
    monkeypatch.setattr(kernels, "_on_disk", {})
    assert not kernels.cached("program", "predict_rows")
    index = tmp_path / "sub" / "program.predict_rows-373.py311.nbi"
    index.parent.mkdir()
    index.write_bytes(b"")
    assert not kernels.cached("program", "predict_rows")  # asked once per process
    monkeypatch.setattr(kernels, "_on_disk", {})
    assert kernels.cached("program", "predict_rows")
    assert not kernels.cached("program", "decode_rows")  # another kernel's index
    assert not kernels.cached("chain", "predict_rows")


class _Fake:
    """A stand-in for a numba dispatcher: no signatures until called."""

    def __init__(self, fail: bool = False) -> None:
        self.signatures: list[Any] = []
        self.calls = 0
        self.fail = fail

    def __call__(self, x: int) -> int:
        self.calls += 1
        if self.fail:
            raise ValueError("bad kernel")
        self.signatures.append("int64")
        return 2 * x


def _fake_kernels(monkeypatch: pytest.MonkeyPatch, fn: _Fake, *, on_disk: bool) -> None:
    fake = SimpleNamespace(path=SimpleNamespace(decode_paths=fn))
    monkeypatch.setattr(kernels, "load", lambda: fake)
    monkeypatch.setattr(kernels, "cached", lambda module, function: on_disk)
    monkeypatch.setattr(kernels, "_ready", set())


def test_run_announces_a_compilation_once(monkeypatch: pytest.MonkeyPatch,
                                          capsys: pytest.CaptureFixture[str]) -> None:
    """Nothing compiled and nothing cached: one line on stderr, with the time; the next
    call is silent, and so is a kernel numba's disk cache holds."""
    fn = _Fake()
    _fake_kernels(monkeypatch, fn, on_disk=False)
    assert not kernels.ready("path", "decode_paths")
    assert kernels.run("path", "decode_paths", 21) == 42
    err = capsys.readouterr()
    assert err.out == ""
    m = ANNOUNCED.match(err.err)
    assert m is not None, err.err
    assert m[1] == "path" and m[2] == "done" and float(m[3]) >= 0.0
    assert err.err.count("\n") == 1
    assert kernels.ready("path", "decode_paths")
    assert kernels.run("path", "decode_paths", 1) == 2
    assert capsys.readouterr().err == ""
    assert fn.calls == 2
    # in numba's disk cache: loading it is quick, nothing said
    _fake_kernels(monkeypatch, _Fake(), on_disk=True)
    assert kernels.run("path", "decode_paths", 3) == 6
    assert capsys.readouterr().err == ""


def test_run_ends_the_line_when_compilation_fails(monkeypatch: pytest.MonkeyPatch,
                                                  capsys: pytest.CaptureFixture[str]) -> None:
    _fake_kernels(monkeypatch, _Fake(fail=True), on_disk=False)
    with pytest.raises(ValueError, match="bad kernel"):
        kernels.run("path", "decode_paths", 1)
    m = ANNOUNCED.match(capsys.readouterr().err)
    assert m is not None and m[2] == "failed"
    assert not kernels.ready("path", "decode_paths")


def test_a_real_first_compilation_is_announced(tmp_path: Path) -> None:
    """A fresh process with an empty numba cache compiles the path kernel and says so on
    one line; a second process finds it in the cache and says nothing."""
    pytest.importorskip("numba")
    code = ("import numpy as np; from motionreg import trajectory;"
            "c = np.zeros((4, 5)); c[0] = 1.0; c[2] = 1.0;"
            "print(trajectory.decode(c, [0, 0, 0], [1, 0, 0], backend='numba')[2, 0])")
    env = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path)}
    runs = [subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                           check=True, env=env) for _ in range(2)]
    assert runs[0].stdout.strip() == runs[1].stdout.strip() == "0.5"
    m = ANNOUNCED.match(runs[0].stderr)
    assert m is not None, runs[0].stderr
    assert m[1] == "path" and m[2] == "done"
    assert runs[1].stderr == ""

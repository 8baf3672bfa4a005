"""The progress helper: silent when off or not a terminal, a bar on stderr when forced."""

from __future__ import annotations

import pytest

from motionreg._progress import track


def test_disabled_or_not_a_terminal_only_iterates(capsys: pytest.CaptureFixture[str]) -> None:
    assert list(track(range(5), "work", enabled=False)) == [0, 1, 2, 3, 4]
    assert list(track(iter("abc"), "work")) == ["a", "b", "c"]  # stderr is captured: no tty
    out = capsys.readouterr()
    assert out.out == "" and out.err == ""


def test_forced_bar_yields_everything_and_draws_on_stderr(
        capsys: pytest.CaptureFixture[str]) -> None:
    got = list(track((i * i for i in range(4)), "Squaring", total=4, force=True))
    assert got == [0, 1, 4, 9]
    out = capsys.readouterr()
    assert out.out == ""  # never on stdout, which may carry a command's result (--json)
    assert "Squaring" in out.err

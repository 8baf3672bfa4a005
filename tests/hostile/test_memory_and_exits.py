# ruff: noqa: F811  (pytest fixtures imported from hostile_helpers and used as arguments)
"""Issue 13, items 7 and 8: requests that cannot fit are refused before allocating, and
every user error exits 2 with one line."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from hostile_helpers import lift_model, one_error_line, run, unchanged  # noqa: F401

import motionreg._resources as resources
from motionreg.errors import ResourceError
from motionreg.model import MotionModel

POINT = ["--set", "stature_m=1.6", "--set", "phase=to_shelf", "--set", "box_width_m=0.3",
         "--anchor", "0", "0", "0", "--start", "0.25", "0.3", "0.9",
         "--target", "0.2", "0.5", "1.4"]


def test_a_billion_frames_is_refused_with_the_estimate(lift_model: Path, tmp_path: Path
                                                       ) -> None:
    with unchanged(tmp_path):
        code, err = run("predict", str(lift_model), *POINT, "--frames", "1000000000",
                        "-o", str(tmp_path / "p.trc"))
    line = one_error_line(err)
    assert code == 2 and "TiB" in line and "fewer" in line


def test_big_batch_on_a_small_machine(lift_model: Path, monkeypatch: pytest.MonkeyPatch
                                      ) -> None:
    """700k rows on a 1 GiB machine: refused before the 1.9 GB output is allocated."""
    model = MotionModel.load(lift_model)
    monkeypatch.setattr(resources, "available_memory", lambda: 2**30)
    n = 700_000
    table = pd.DataFrame({"stature_m": np.full(n, 1.6), "phase": "to_shelf",
                          "box_width_m": 0.3, "anchor_x": 0.0, "anchor_y": 0.0,
                          "anchor_z": 0.0, "start_x": 0.25, "start_y": 0.3, "start_z": 0.9,
                          "target_x": 0.2, "target_y": 0.5, "target_z": 1.4})
    with pytest.raises(ResourceError, match=r"700000 row\(s\).*GiB.*smaller batches"):
        model.predict_positions(table)


def test_memory_error_is_one_line(lift_model: Path, tmp_path: Path,
                                  monkeypatch: pytest.MonkeyPatch) -> None:
    def boom(*a: object, **k: object) -> None:
        raise MemoryError("Unable to allocate 3 GiB")

    monkeypatch.setattr(MotionModel, "predict_positions", boom)
    code, err = run("predict", str(lift_model), *POINT, "-o", str(tmp_path / "p.trc"))
    assert code == 2 and "allocate" in one_error_line(err)


def test_user_errors_exit_2_with_one_line_and_no_traceback(tmp_path: Path) -> None:
    """Through the installed entry point: bad input of several kinds."""
    (tmp_path / "bad.model").write_bytes(b"\x93NUMPY garbage")
    (tmp_path / "x.trc").write_text("not a trc\n")
    cases = [["predict", str(tmp_path / "bad.model"), *POINT, "-o", str(tmp_path / "o.trc")],
             ["convert", str(tmp_path / "x.trc"), str(tmp_path / "y.csv")],
             ["convert", str(tmp_path / "missing.trc"), str(tmp_path / "y.csv")],
             ["view", str(tmp_path / "x.trc"), "-o", str(tmp_path / "x.trc")],
             ["synth", str(tmp_path / "no" / "where"), "--subjects", "1", "--targets", "1"]]
    for argv in cases:
        res = subprocess.run([sys.executable, "-m", "motionreg", *argv], capture_output=True,
                             text=True, timeout=120)
        assert res.returncode == 2, (argv, res.stderr)
        one_error_line(res.stderr)

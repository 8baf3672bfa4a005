"""Helpers of the hostile-input tests (issue 13): a small synthetic dataset and a model
fitted on it (fixtures ``lift_dir``, ``lift_model``; import them), the command run
in-process, and proofs that no file changed. (No conftest.py here: a second module
named conftest would shadow tests/conftest.py for ``from conftest import``.)"""

from __future__ import annotations

import atexit
import contextlib
import functools
import hashlib
import io
import shutil
import tempfile
from collections.abc import Iterator
from pathlib import Path

import pytest

from motionreg.cli import main


@functools.lru_cache(maxsize=1)
def _made() -> tuple[Path, Path]:
    """Made once per test session, shared by every module (a folder removed at exit)."""
    from motionreg.datasets import load_dataset
    from motionreg.model import MotionModel
    from motionreg.preprocess import fill_gaps_dataset
    from motionreg.synth import write_box_lifts

    root = Path(tempfile.mkdtemp(prefix="motionreg-hostile-"))
    atexit.register(shutil.rmtree, root, True)
    data = write_box_lifts(root / "lifts", n_subjects=4, n_targets=4, seed=3, progress=False)
    ds, _ = fill_gaps_dataset(load_dataset(data, progress=False), max_gap=0.25)
    model = MotionModel("box-lift-23", shrinkage=0.0, hand_curves="polar").fit(ds,
                                                                             progress=False)
    (root / "model").mkdir()
    return Path(data), model.save(root / "model" / "lifts.model")


@pytest.fixture(scope="session")
def lift_dir() -> Path:
    """A synthetic box-lift dataset folder (4 subjects x 4 shelves, csv motions); do not
    modify it (copy it first)."""
    return _made()[0]


@pytest.fixture(scope="session")
def lift_model() -> Path:
    """A model fitted on ``lift_dir`` (the paper's estimator, quick)."""
    return _made()[1]



def run(*argv: str) -> tuple[int, str]:
    """Run ``motionreg ARGV`` in-process: (exit code, stderr)."""
    err = io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        code = main(["-q", *argv])
    return code, err.getvalue()


def snapshot(*roots: Path) -> dict[str, tuple[str, int, int]]:
    """Content hash, size and mode of every file under ``roots`` (files or folders)."""
    out: dict[str, tuple[str, int, int]] = {}
    for root in roots:
        files = [root] if root.is_file() else sorted(p for p in root.rglob("*") if p.is_file())
        for f in files:
            st = f.stat()
            out[str(f)] = (hashlib.sha256(f.read_bytes()).hexdigest(), st.st_size, st.st_mode)
        if root.is_dir():
            out[f"{root}/<listing>"] = ("\n".join(sorted(str(p) for p in root.rglob("*"))),
                                        0, 0)
    return out


@contextlib.contextmanager
def unchanged(*roots: Path) -> Iterator[None]:
    """Assert that the block leaves every file under ``roots`` exactly as it was."""
    before = snapshot(*roots)
    yield
    assert snapshot(*roots) == before


def one_error_line(stderr: str) -> str:
    """The single ``motionreg ...: error: ...`` line of a user error (no traceback)."""
    lines = [ln for ln in stderr.splitlines() if ln.strip()]
    errors = [ln for ln in lines if ": error: " in ln]
    assert len(errors) == 1, stderr
    assert "Traceback" not in stderr, stderr
    return errors[0]

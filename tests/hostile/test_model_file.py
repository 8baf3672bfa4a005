# ruff: noqa: F811  (pytest fixtures imported from hostile_helpers and used as arguments)
"""Issue 13, item 1: a model file never runs code, and every broken file is a
ModelFileError naming the file (exit 2 on the command line)."""

from __future__ import annotations

import json
import zipfile
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from hostile_helpers import lift_model, one_error_line, run, unchanged  # noqa: F401

from motionreg.errors import ModelFileError
from motionreg.model import MotionModel

POINT = ["--set", "stature_m=1.6", "--set", "phase=to_shelf", "--set", "box_width_m=0.3",
         "--anchor", "0", "0", "0", "--start", "0.25", "0.3", "0.9",
         "--target", "0.2", "0.5", "1.4"]


def _members(path: Path) -> dict[str, np.ndarray]:
    with np.load(path, allow_pickle=False) as z:
        return {k: z[k] for k in z.files}


def _header(path: Path) -> dict[str, Any]:
    return json.loads(_members(path)["__header__"].tobytes())


def _write(path: Path, header: Any = None, raw_header: bytes | None = None,
           src: Path | None = None, **extra: np.ndarray) -> Path:
    arrays = _members(src) if src is not None else {}
    text = raw_header if raw_header is not None else json.dumps(header).encode()
    arrays["__header__"] = np.frombuffer(text, np.uint8)
    arrays.update(extra)
    with open(path, "wb") as fh:
        np.savez(fh, **arrays)
    return path


def _refused(path: Path, tmp_path: Path, match: str) -> None:
    """Refused by the library (ModelFileError naming the file) and by the command (exit 2,
    one line), leaving every file as it was."""
    with pytest.raises(ModelFileError, match=match) as info:
        MotionModel.load(path)
    assert str(path) in str(info.value)
    out = tmp_path / "out.trc"
    with unchanged(tmp_path):
        code, err = run("predict", str(path), *POINT, "-o", str(out))
    assert code == 2
    assert str(path) in one_error_line(err)
    assert not out.exists()


def test_formula_in_header_never_runs(lift_model: Path, tmp_path: Path) -> None:
    """A tampered formula (formulaic's {python} block) reached eval in `plot mean`."""
    marker = tmp_path / "PWNED"
    evil = f"stature_m + {{__import__('os').system('touch {marker}') * 0}}"
    header = _header(lift_model)
    header["options"]["formula"] = evil
    for g in header["groups"].values():
        for e in g["submodels"]:
            e["reg"]["params"]["formula"] = evil
            e["reg"]["design"]["formula"] = evil
    path = _write(tmp_path / "evil.model", header, src=lift_model)
    with pytest.raises(ModelFileError, match="formula"):
        MotionModel.load(path)
    with unchanged(tmp_path):
        code, err = run("plot", "mean", str(path), *POINT, "-o", str(tmp_path / "m.png"))
    assert code == 2 and "formula" in one_error_line(err)
    assert not marker.exists()


def test_factor_expression_in_design_never_runs(lift_model: Path, tmp_path: Path) -> None:
    header = _header(lift_model)
    header["length_design"]["factors"][0]["expr"] = "np.load(stature_m)"
    header["length_design"]["terms"][1][0]["factors"][0][0] = "np.load(stature_m)"
    _refused(_write(tmp_path / "f.model", header, src=lift_model), tmp_path, "np.load")


@pytest.mark.parametrize("version", [True, "2", 2.0, None, 99])
def test_version_must_be_an_integer_this_release_reads(lift_model: Path, tmp_path: Path,
                                                       version: Any) -> None:
    header = _header(lift_model)
    header["version"] = version
    _refused(_write(tmp_path / "v.model", header, src=lift_model), tmp_path, "version")


def test_flipped_byte_is_a_model_file_error(lift_model: Path, tmp_path: Path) -> None:
    """Today: a zlib.error traceback."""
    raw = bytearray(lift_model.read_bytes())
    with zipfile.ZipFile(lift_model) as z:
        info = max(z.infolist(), key=lambda i: i.compress_size)
    raw[info.header_offset + 200 + info.compress_size // 2] ^= 0xFF
    path = tmp_path / "flipped.model"
    path.write_bytes(bytes(raw))
    _refused(path, tmp_path, "corrupt|cannot be")


@pytest.mark.parametrize("header", [[1, 2, 3], "motionreg-model", 7, None])
def test_header_that_is_not_an_object(lift_model: Path, tmp_path: Path, header: Any) -> None:
    """Today: AttributeError ('list' object has no attribute 'get')."""
    _refused(_write(tmp_path / "h.model", header, src=lift_model), tmp_path, "JSON object")


def test_deeply_nested_header(lift_model: Path, tmp_path: Path) -> None:
    """Today: RecursionError."""
    raw = b"[" * 100_000 + b"]" * 100_000
    _refused(_write(tmp_path / "deep.model", raw_header=raw, src=lift_model), tmp_path,
             "nested")


def test_npy_renamed_model(tmp_path: Path) -> None:
    path = tmp_path / "array.model"
    with open(path, "wb") as fh:
        np.save(fh, np.arange(10.0))
    _refused(path, tmp_path, r"\.npy")


def test_c3d_renamed_model(tmp_path: Path) -> None:
    from motionreg import Motion, write_motion

    c3d = tmp_path / "trial.c3d"
    write_motion(Motion(np.zeros((3, 1, 3)), ["A"], rate=10.0), c3d)
    path = tmp_path / "trial.model"
    path.write_bytes(c3d.read_bytes())
    _refused(path, tmp_path, "C3D")


def test_member_is_size_checked_before_inflating(tmp_path: Path) -> None:
    """A small file whose member inflates 1000-fold is refused before inflating."""
    path = tmp_path / "bomb.model"
    with zipfile.ZipFile(path, "w", zipfile.ZIP_DEFLATED) as z:
        z.writestr("__header__.npy", b"")
        with z.open("big.npy", "w", force_zip64=True) as fh:
            block = bytes(2**20)
            for _ in range(200):
                fh.write(block)
    assert path.stat().st_size < 2**20
    _refused(path, tmp_path, "inflate")


@pytest.mark.parametrize("where, value", [
    (("body", "markers", 0), "LBALL\n"),
    (("body", "name"), "../../etc"),
    (("groups",), {"to_shelf\u2028": {}}),
    (("options", "robust"), "__import__"),
    (("options", "n_basis"), True),
    (("n_motions",), "140"),
    (("options", "extra"), 1),
])
def test_every_string_and_field_is_checked(lift_model: Path, tmp_path: Path,
                                           where: tuple[Any, ...], value: Any) -> None:
    header = _header(lift_model)
    node = header
    for k in where[:-1]:
        node = node[k]
    node[where[-1]] = value
    _refused(_write(tmp_path / "s.model", header, src=lift_model), tmp_path, ".")


def test_checked_model_still_loads_and_predicts(lift_model: Path, tmp_path: Path) -> None:
    """The regression guard: a file written by save() reads and predicts through the CLI."""
    code, err = run("predict", str(lift_model), *POINT, "-o", str(tmp_path / "ok.trc"))
    assert code == 0, err
    assert (tmp_path / "ok.trc").exists()

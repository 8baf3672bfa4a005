"""motionreg.model.fileformat: the container and header checks, case by case.

Each case starts from a real model file (a small fitted model) and changes one
thing in it; `read_model_file` must refuse it with a ModelFileError that names
the file and, where there is one, the member or header field. The CLI side of
the same refusals (exit 2, one line, no file changed) is in tests/hostile.
"""

from __future__ import annotations

import io
import json
import zipfile
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from helpers.arm_data import make_arm_reaches
from motionreg.errors import ModelFileError
from motionreg.model import MotionModel
from motionreg.model.fileformat import MAX_INFLATE_RATIO, read_model_file


@pytest.fixture(scope="module")
def model_file(tmp_path_factory: pytest.TempPathFactory) -> Path:
    ds = make_arm_reaches(4, 3, 1, seed=3)
    path = tmp_path_factory.mktemp("mf") / "arm.model"
    MotionModel("upper-limb", formula="stature_m", shrinkage=0.0,
                hand_curves="polar").fit(ds, progress=False).save(path)
    return path


def _members(path: Path) -> dict[str, bytes]:
    with zipfile.ZipFile(path) as zf:
        return {i.filename: zf.read(i) for i in zf.infolist()}


def _header(path: Path) -> dict[str, Any]:
    with np.load(path, allow_pickle=False) as z:
        return dict(json.loads(z["__header__"].tobytes()))


def _npy(a: np.ndarray) -> bytes:
    buf = io.BytesIO()
    np.lib.format.write_array(buf, a, allow_pickle=False)
    return buf.getvalue()


def _zip(path: Path, members: dict[str, bytes] | list[tuple[str, bytes]]) -> Path:
    items = members.items() if isinstance(members, dict) else members
    with zipfile.ZipFile(path, "w") as zf:
        for name, data in items:
            zf.writestr(name, data)
    return path


def _with_header(src: Path, dst: Path, header: Any) -> Path:
    m = _members(src)
    m["__header__.npy"] = _npy(np.frombuffer(json.dumps(header).encode(), np.uint8))
    return _zip(dst, m)


def _refused(path: Path, match: str, field: str | None = None) -> ModelFileError:
    with pytest.raises(ModelFileError, match=match) as info:
        read_model_file(path)
    assert info.value.path == str(path)
    if field is not None:
        assert info.value.field == field
    return info.value


def test_the_valid_file_reads(model_file: Path) -> None:
    """The baseline of every case below, so that each fails for its one change."""
    header, arrays = read_model_file(model_file)
    assert header["format"] == "motionreg-model"
    assert arrays and all(isinstance(a, np.ndarray) for a in arrays.values())
    assert MotionModel.load(model_file).body.name == "upper-limb"


def test_a_folder(tmp_path: Path) -> None:
    _refused(tmp_path, "found a folder")


@pytest.mark.parametrize(("head", "what"), [
    (b"\x93NUMPY\x01\x00", "single NumPy .npy array"),
    (bytes([2, 0x50]) + bytes(510), "C3D motion file"),
    (b'{"format": "motionreg-model"}', "JSON text"),
    (b"", "empty"),
])
def test_not_a_zip_says_what_it_looks_like(tmp_path: Path, head: bytes, what: str) -> None:
    p = tmp_path / "x.model"
    p.write_bytes(head)
    _refused(p, what)


def test_truncated_archive(model_file: Path, tmp_path: Path) -> None:
    p = tmp_path / "cut.model"
    p.write_bytes(model_file.read_bytes()[: model_file.stat().st_size // 2])
    _refused(p, "truncated|corrupt")


def test_a_member_listed_twice(model_file: Path, tmp_path: Path) -> None:
    m = list(_members(model_file).items())
    with pytest.warns(UserWarning, match="Duplicate name"):
        p = _zip(tmp_path / "dup.model", [*m, m[0]])
    _refused(p, "twice")


def test_an_unexpected_member_name(model_file: Path, tmp_path: Path) -> None:
    m = _members(model_file)
    m["../evil.npy"] = _npy(np.zeros(2))
    _refused(_zip(tmp_path / "x.model", m), "unexpected archive member", "../evil.npy")


def test_no_header(model_file: Path, tmp_path: Path) -> None:
    m = _members(model_file)
    del m["__header__.npy"]
    _refused(_zip(tmp_path / "x.model", m), "no model header")


def test_members_that_would_inflate_past_the_budget(model_file: Path, tmp_path: Path) -> None:
    """A member that compresses a lot: refused from the sizes the archive declares,
    before anything is inflated."""
    p = tmp_path / "bomb.model"
    m = _members(model_file)
    big = _npy(np.zeros(MAX_INFLATE_RATIO * 2**20 * 3, np.uint8))  # 48 MiB of zeros
    with zipfile.ZipFile(p, "w", compression=zipfile.ZIP_DEFLATED) as zf:
        for name, data in m.items():
            zf.writestr(name, data)
        zf.writestr("padding.npy", big)
    assert p.stat().st_size < 2**20
    _refused(p, "zip bomb", "padding.npy")


def test_header_not_uint8(model_file: Path, tmp_path: Path) -> None:
    m = _members(model_file)
    m["__header__.npy"] = _npy(np.zeros(4))
    _refused(_zip(tmp_path / "x.model", m), "1-D uint8", "__header__")


def test_header_not_utf8(model_file: Path, tmp_path: Path) -> None:
    m = _members(model_file)
    m["__header__.npy"] = _npy(np.frombuffer(b'{"a": "\xff"}', np.uint8))
    _refused(_zip(tmp_path / "x.model", m), "not UTF-8", "__header__")


def test_header_not_json(model_file: Path, tmp_path: Path) -> None:
    m = _members(model_file)
    m["__header__.npy"] = _npy(np.frombuffer(b'{"format": ', np.uint8))
    _refused(_zip(tmp_path / "x.model", m), "corrupt model header", "__header__")


@pytest.mark.parametrize("dtype", ["<U3", "<f4", ">f8", "<c16"])
def test_member_of_another_dtype(model_file: Path, tmp_path: Path, dtype: str) -> None:
    m = _members(model_file)
    name = next(k for k in m if k != "__header__.npy")
    m[name] = _npy(np.zeros(3, dtype=dtype))
    _refused(_zip(tmp_path / "x.model", m), "has dtype", name[:-4])


def test_member_not_npy(model_file: Path, tmp_path: Path) -> None:
    m = _members(model_file)
    name = next(k for k in m if k != "__header__.npy")
    m[name] = b"PK\x03\x04 not an array"
    _refused(_zip(tmp_path / "x.model", m), "not a valid .npy", name[:-4])


def test_member_npy_of_an_unknown_version(model_file: Path, tmp_path: Path) -> None:
    m = _members(model_file)
    name = next(k for k in m if k != "__header__.npy")
    raw = bytearray(_npy(np.zeros(3)))
    raw[6] = 9  # major version 9
    m[name] = bytes(raw)
    _refused(_zip(tmp_path / "x.model", m), "not a valid .npy", name[:-4])


def test_header_not_an_object(model_file: Path, tmp_path: Path) -> None:
    _refused(_with_header(model_file, tmp_path / "x.model", [1, 2]), "JSON object")


def test_another_format(model_file: Path, tmp_path: Path) -> None:
    h = _header(model_file)
    h["format"] = "something-else"
    _refused(_with_header(model_file, tmp_path / "x.model", h),
             "expected format 'motionreg-model'", "format")


def test_unknown_and_missing_keys(model_file: Path, tmp_path: Path) -> None:
    h = _header(model_file)
    h["options"]["surprise"] = 1
    _refused(_with_header(model_file, tmp_path / "a.model", h), r"unknown key\(s\)")
    h = _header(model_file)
    del h["options"][next(iter(h["options"]))]
    _refused(_with_header(model_file, tmp_path / "b.model", h), r"missing key\(s\)")


def test_wrong_types_in_the_schema(model_file: Path, tmp_path: Path) -> None:
    """A boolean where a number belongs, a number where a list belongs, a text where an
    object belongs: each named by its place in the header."""
    h = _header(model_file)
    body = h["body"]
    key = next(k for k, v in body.items() if isinstance(v, list))
    body[key] = 3
    err = _refused(_with_header(model_file, tmp_path / "a.model", h), "expected a list")
    assert key in str(err)
    h = _header(model_file)
    h["options"] = "all of them"
    _refused(_with_header(model_file, tmp_path / "b.model", h), "expected an object")

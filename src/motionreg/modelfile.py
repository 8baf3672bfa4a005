"""Reading and checking saved model files (the container and the header schema).

A model file (``docs/model-format.md``) is a zip of ``.npy`` members: the JSON
header ``__header__`` and float arrays. Everything in it is untrusted input.
:func:`read_model_file` opens the container without ever unpickling or
evaluating anything, refuses what does not look like a model before inflating
it (other file types, members that would inflate beyond a bound, unexpected
member names or dtypes), and :func:`check_header` checks the decoded header
against the schema below: exact types (``true`` or ``"2"`` are not the integer
2), required and allowed keys, and a strict grammar for every string (names,
formulas, levels). Only then does :meth:`motionreg.model.MotionModel.load`
build objects from it. Every failure is a :class:`~motionreg.errors.ModelFileError`
naming the file and the field.

These functions know the container and the header's shape, not the model:
the model package may be reorganised around them.
"""

from __future__ import annotations

import io as _io
import json
import math
import os
import re
import zipfile
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .errors import ModelFileError, PredictorError

__all__ = [
    "MAX_HEADER_BYTES",
    "MAX_INFLATE_RATIO",
    "MEMBER_NAME",
    "NAME",
    "check_header",
    "check_name",
    "read_model_file",
]

#: Largest JSON header accepted (bytes).
MAX_HEADER_BYTES = 64 * 2**20
#: Members may inflate to at most this many times the file size (plus 32 MiB) in total.
MAX_INFLATE_RATIO = 16
_INFLATE_SLACK = 32 * 2**20
_MAX_MEMBERS = 100_000
_MAX_DEPTH = 32
#: Names (markers, curves, columns, groups): a word character, then word characters,
#: ``. : + -`` and inner spaces; at most 128 characters.
NAME = re.compile(r"\w(?:[\w.:+\- ]{0,126}[\w.:+\-])?")
#: Member names of the archive: ``__header__`` and ``g0_1_coef``-like names, with ``.npy``.
MEMBER_NAME = re.compile(r"(?:__header__|[A-Za-z][A-Za-z0-9_]{0,127})\.npy")
_PREFIX = re.compile(r"g\d{1,6}_\d{1,6}_")
_HEX64 = re.compile(r"[0-9a-f]{64}")
_DTYPES = {np.dtype("<f8"), np.dtype("<i8"), np.dtype("|u1"), np.dtype("|b1")}

Checker = Callable[[Any, str], None]


class _Fail(Exception):
    """A schema violation: (field, message); turned into ModelFileError with the path."""

    def __init__(self, where: str, message: str) -> None:
        super().__init__(message)
        self.where = where
        self.message = message


# ------------------------------------------------------------------ container
def _sniff(head: bytes) -> str | None:
    """What a non-zip file looks like, for the error message."""
    if head.startswith(b"\x93NUMPY"):
        return "a single NumPy .npy array, not a model archive"
    if len(head) >= 2 and head[1] == 0x50 and head[0] >= 2:
        return "a C3D motion file, not a model archive"
    if head[:1] in (b"{", b"["):
        return "JSON text, not a model archive"
    return None


def read_model_file(path: str | os.PathLike[str]
                    ) -> tuple[dict[str, Any], dict[str, NDArray[Any]]]:
    """The checked header and the arrays of a model file.

    Parameters
    ----------
    path : path-like

    Returns
    -------
    header : dict
        The JSON header, checked by :func:`check_header`.
    arrays : dict of str to ndarray
        The other members (float64, int64, uint8 or bool arrays), not yet
        compared with their checksums.

    Raises
    ------
    FileNotFoundError
        No such file.
    ModelFileError
        Anything else: not a zip archive (naming what it looks like), a
        truncated or corrupt archive, a member that would inflate beyond
        ``MAX_INFLATE_RATIO`` times the file size, an unexpected member name
        or dtype, an undecodable or deeply nested header, a header that
        breaks the schema.
    """
    p = Path(path)
    if p.is_dir():
        raise ModelFileError("expected a model file, found a folder", path=p)
    size = p.stat().st_size
    with open(p, "rb") as fh:
        head = fh.read(8)
    if not head.startswith(b"PK\x03\x04"):
        what = _sniff(head)
        raise ModelFileError(f"not a motionreg model file: {what or 'not a zip archive'}"
                             + ("" if size else " (the file is empty)"), path=p)
    try:
        zf = zipfile.ZipFile(p)
    except (zipfile.BadZipFile, OSError, ValueError, EOFError) as exc:
        raise ModelFileError(f"not a readable model file ({exc}); it may be truncated",
                             path=p) from None
    with zf:
        infos = zf.infolist()
        if len(infos) > _MAX_MEMBERS:
            raise ModelFileError(f"expected at most {_MAX_MEMBERS} members, found {len(infos)}",
                                 path=p)
        names = [i.filename for i in infos]
        if len(set(names)) != len(names):
            raise ModelFileError("the archive lists a member twice; the file was altered",
                                 path=p)
        budget = MAX_INFLATE_RATIO * size + _INFLATE_SLACK
        total = 0
        for info in infos:
            if not MEMBER_NAME.fullmatch(info.filename):
                raise ModelFileError(f"unexpected archive member {info.filename[:80]!r}",
                                     path=p, field=info.filename[:80])
            total += info.file_size
            if total > budget:
                raise ModelFileError(
                    f"the members would inflate to more than {budget / 2**20:.0f} MiB "
                    f"({MAX_INFLATE_RATIO} times the {size / 2**20:.1f} MiB file); refusing "
                    "to inflate what looks like a zip bomb", path=p, field=info.filename)
        if "__header__.npy" not in names:
            raise ModelFileError("no model header; not a motionreg model file", path=p)
        arrays: dict[str, NDArray[Any]] = {}
        for info in infos:
            name = info.filename[:-4]
            if name == "__header__" and info.file_size > MAX_HEADER_BYTES + 256:
                raise ModelFileError(f"the header member holds {info.file_size} bytes, more "
                                     f"than the {MAX_HEADER_BYTES} accepted", path=p,
                                     field="__header__")
            try:
                with zf.open(info) as fh:
                    raw = fh.read(info.file_size + 1)
            except (zipfile.BadZipFile, OSError, ValueError, EOFError, NotImplementedError,
                    RuntimeError) as exc:
                raise ModelFileError(f"archive member {name!r} cannot be read ({exc}); the "
                                     "file is corrupt or truncated", path=p,
                                     field=name) from None
            except Exception as exc:  # zlib.error and other decoder errors
                raise ModelFileError(f"archive member {name!r} cannot be inflated "
                                     f"({type(exc).__name__}: {exc}); the file is corrupt",
                                     path=p, field=name) from None
            if len(raw) != info.file_size:
                raise ModelFileError(f"archive member {name!r} holds {len(raw)} bytes, its "
                                     f"entry says {info.file_size}", path=p, field=name)
            arrays[name] = _npy(raw, name, p)
    header_arr = arrays.pop("__header__")
    if header_arr.dtype != np.uint8 or header_arr.ndim != 1:
        raise ModelFileError(f"expected the header as a 1-D uint8 array, found "
                             f"{header_arr.dtype} of shape {header_arr.shape}", path=p,
                             field="__header__")
    header = _decode_header(header_arr.tobytes(), p)
    check_header(header, p)
    return header, arrays


def _npy(raw: bytes, name: str, path: Path) -> NDArray[Any]:
    """One ``.npy`` member (no pickles, a known dtype, the size its header says)."""
    buf = _io.BytesIO(raw)
    try:
        version = np.lib.format.read_magic(buf)
        if version == (1, 0):
            shape, fortran, dtype = np.lib.format.read_array_header_1_0(buf)
        elif version == (2, 0):
            shape, fortran, dtype = np.lib.format.read_array_header_2_0(buf)
        else:
            raise ValueError(f"npy version {version}")
    except (ValueError, OSError, SyntaxError, TypeError, EOFError) as exc:
        raise ModelFileError(f"archive member {name!r} is not a valid .npy array ({exc})",
                             path=path, field=name) from None
    if dtype not in _DTYPES:
        raise ModelFileError(f"archive member {name!r} has dtype {dtype}; expected float64, "
                             "int64, uint8 or bool", path=path, field=name)
    count = math.prod(shape)
    data = raw[buf.tell():]
    if count * dtype.itemsize != len(data):
        raise ModelFileError(f"archive member {name!r} declares {shape} {dtype} values "
                             f"({count * dtype.itemsize} bytes) but holds {len(data)} bytes",
                             path=path, field=name)
    arr = np.frombuffer(data, dtype=dtype, count=count)
    arr = arr.reshape(shape[::-1]).T if fortran else arr.reshape(shape)
    return np.array(arr)  # own, writeable, C-ordered copy


def _decode_header(raw: bytes, path: Path) -> dict[str, Any]:
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ModelFileError(f"corrupt model header: not UTF-8 ({exc.reason} at byte "
                             f"{exc.start})", path=path, field="__header__") from None
    depth = deepest = 0
    in_str = esc = False
    for ch in text:  # nesting depth before json (whose recursion would overflow)
        if in_str:
            if esc:
                esc = False
            elif ch == "\\":
                esc = True
            elif ch == '"':
                in_str = False
        elif ch == '"':
            in_str = True
        elif ch in "[{":
            depth += 1
            deepest = max(deepest, depth)
            if deepest > _MAX_DEPTH:
                raise ModelFileError(f"corrupt model header: nested deeper than {_MAX_DEPTH} "
                                     "levels", path=path, field="__header__")
        elif ch in "]}":
            depth -= 1
    try:
        header = json.loads(text)
    except (json.JSONDecodeError, RecursionError, ValueError) as exc:
        raise ModelFileError(f"corrupt model header: {exc}", path=path,
                             field="__header__") from None
    if type(header) is not dict:
        raise ModelFileError(f"expected the header to be a JSON object, found "
                             f"{_kind(header)}", path=path, field="__header__")
    return header


# ------------------------------------------------------------------ schema
def _kind(v: Any) -> str:
    return {dict: "an object", list: "a list", str: "a string", bool: "a boolean",
            int: "an integer", float: "a number", type(None): "null"}.get(type(v),
                                                                          type(v).__name__)


def check_name(v: Any, where: str) -> None:
    """A name (marker, column, curve, group value): see :data:`NAME`."""
    if type(v) is not str or not NAME.fullmatch(v):
        raise _Fail(where, f"expected a name (letters, digits, '_', '.', ':', '+', '-'; at "
                           f"most 128), found {_show(v)}")


def _text(max_len: int = 1000) -> Checker:
    def check(v: Any, where: str) -> None:
        if type(v) is not str or len(v) > max_len or not v.isprintable():
            raise _Fail(where, f"expected printable text of at most {max_len} characters, "
                               f"found {_show(v)}")
    return check


def _show(v: Any) -> str:
    if type(v) is str:
        return repr(v[:60]) + ("..." if len(v) > 60 else "")
    return _kind(v)


def _int(lo: int = 0, hi: int = 2**53) -> Checker:
    def check(v: Any, where: str) -> None:
        if type(v) is not int or not lo <= v <= hi:
            raise _Fail(where, f"expected an integer in [{lo}, {hi}], found "
                               f"{v if type(v) is int else _show(v)}")
    return check


def _num(lo: float = -math.inf, hi: float = math.inf, *, positive: bool = False) -> Checker:
    def check(v: Any, where: str) -> None:
        ok = type(v) in (int, float) and math.isfinite(v) and lo <= v <= hi
        if not ok or (positive and v <= 0):
            rng = "a positive finite number" if positive else f"a finite number in [{lo}, {hi}]"
            raise _Fail(where, f"expected {rng}, found {v if ok else _show(v)}")
    return check


def _bool(v: Any, where: str) -> None:
    if type(v) is not bool:
        raise _Fail(where, f"expected true or false, found {_show(v)}")


def _one_of(*values: Any) -> Checker:
    def check(v: Any, where: str) -> None:
        if not any(type(v) is type(w) and v == w for w in values):
            raise _Fail(where, f"expected one of {list(values)}, found {_show(v)}")
    return check


def _opt(ch: Checker) -> Checker:
    def check(v: Any, where: str) -> None:
        if v is not None:
            ch(v, where)
    return check


def _either(*checks: Checker, what: str) -> Checker:
    def check(v: Any, where: str) -> None:
        for ch in checks:
            try:
                ch(v, where)
                return
            except _Fail:
                pass
        raise _Fail(where, f"expected {what}, found {_show(v)}")
    return check


def _list(ch: Checker, *, max_len: int = 100_000, length: int | None = None) -> Checker:
    def check(v: Any, where: str) -> None:
        if type(v) is not list or len(v) > max_len or (length is not None and len(v) != length):
            n = f"{length} items" if length is not None else f"at most {max_len} items"
            raise _Fail(where, f"expected a list of {n}, found "
                               f"{_kind(v) if type(v) is not list else f'{len(v)} items'}")
        for i, x in enumerate(v):
            ch(x, f"{where}[{i}]")
    return check


def _map(key: Checker, val: Checker, *, max_len: int = 100_000) -> Checker:
    def check(v: Any, where: str) -> None:
        if type(v) is not dict or len(v) > max_len:
            raise _Fail(where, f"expected an object, found {_kind(v)}")
        for k, x in v.items():
            key(k, f"{where} key")
            val(x, f"{where}.{k}")
    return check


def _obj(required: Mapping[str, Checker], optional: Mapping[str, Checker] | None = None
         ) -> Checker:
    optional = optional or {}

    def check(v: Any, where: str) -> None:
        if type(v) is not dict:
            raise _Fail(where, f"expected an object, found {_kind(v)}")
        unknown = sorted(str(k)[:40] for k in v if k not in required and k not in optional)
        if unknown:
            raise _Fail(where, f"unknown key(s) {unknown}; expected "
                               f"{sorted([*required, *optional])}")
        missing = [k for k in required if k not in v]
        if missing:
            raise _Fail(where, f"missing key(s) {missing}")
        for k, ch in {**required, **optional}.items():
            if k in v:
                ch(v[k], f"{where}.{k}" if where else k)
    return check


def _formula(v: Any, where: str) -> None:
    from .design import check_formula

    try:
        check_formula(v, what="formula")
    except PredictorError as exc:
        raise _Fail(where, str(exc)) from None


def _level(v: Any, where: str) -> None:
    """A categorical level or group value: text, a finite number or a boolean."""
    if type(v) is bool:
        return
    if type(v) in (int, float):
        _num()(v, where)
        return
    _text(256)(v, where)


_name = check_name


def _pair(v: Any, where: str) -> None:
    """A term's factor: [expression, reduced]."""
    if type(v) is not list or len(v) != 2:
        raise _Fail(where, f"expected [factor expression, true/false], found {_show(v)}")
    _formula(v[0], f"{where}[0]")
    _bool(v[1], f"{where}[1]")


_names = _list(check_name)
_vec3 = _list(_num(), length=3)
_when = _map(check_name, _list(_text(256)))
_BODY = _obj(
    {"name": _name, "markers": _names, "anchor": _name, "primary": _name},
    {"description": _text(4000), "anchor_motion": _one_of("fixed", "cartesian"),
     "group_by": _names, "up": _vec3, "forward": _vec3,
     "chain": _list(_obj({"name": _name, "markers": _names},
                         {"pivots": _names, "clamp": _bool, "when": _when})),
     "cartesian": _list(_obj({"marker": _name, "relative_to": _name}, {"when": _when})),
     "attachment": _list(_obj({"marker": _name, "to": _name},
                              {"when": _when, "length_column": _name})),
     "trajectory": _list(_obj({"marker": _name, "relative_to": _name}, {"when": _when})),
     "open_chain": _list(_obj({"name": _name, "markers": _names}, {"when": _when})),
     "predictors": _map(_name, _obj({}, {"min": _num(), "max": _num(), "unit": _text(40),
                                         "positive": _bool, "hint": _text(400)}))},
)
_DESIGN = _obj({
    "type": _one_of("Design"), "version": _one_of(1), "formula": _formula,
    "column_names": _list(_text(1000)), "variables": _names,
    "factors": _list(_obj({"expr": _formula, "kind": _one_of("numerical", "categorical",
                                                             "constant")},
                          {"levels": _opt(_list(_level)), "center": _opt(_num()),
                           "scale": _opt(_num())})),
    "terms": _list(_list(_obj({"factors": _list(_pair), "scale": _num()}))),
})
_BASIS = _obj({"type": _one_of("BSplineBasis"), "n_basis": _int(1, 10_000),
               "order": _int(1, 20), "domain": _list(_num(), length=2), "drop_ends": _bool})
_UNITS = _one_of("column", "row")
_ROBUST = _opt(_one_of("huber"))
_REG = _obj({
    "type": _one_of("FunctionalRegression"), "version": _one_of(1),
    "params": _obj({"formula": _formula, "n_basis": _int(1, 10_000), "order": _int(1, 20),
                    "drop_ends": _list(_bool), "robust": _ROBUST, "unit": _UNITS,
                    "huber_t": _num(positive=True)},
                   {"alpha": _list(_num(0.0))}),
    "design": _DESIGN, "bases": _list(_BASIS),
    "coef_slices": _list(_list(_int(0, 2**40), length=2)),
    "n_iter": _int(0, 2**40), "df_resid": _num(), "converged": _bool,
})


def _prefix(v: Any, where: str) -> None:
    if type(v) is not str or not _PREFIX.fullmatch(v):
        raise _Fail(where, f"expected a member prefix such as 'g0_1_', found {_show(v)}")


_SUBMODEL = _obj({"prefix": _prefix, "reg": _REG, "curve_names": _names,
                  "scalar_names": _names, "n_motions": _int(0), "arrays": _names})
_LOCAL = _opt(_either(
    _obj({"kind": _one_of("partition"), "column": _name, "edges": _list(_num())}),
    _obj({"kind": _one_of("kernel"), "columns": _names, "n_centres": _int(1, 100_000)},
         {"bandwidth": _opt(_num(positive=True)), "seed": _int(0, 2**63)}),
    what="null or a partition or kernel local-fit object"))
_OPTIONS = _obj(
    {"formula": _formula, "n_basis": _int(1, 10_000), "robust": _ROBUST, "unit": _UNITS,
     "local": _LOCAL, "length_formula": _formula, "eps": _num(positive=True)},
    {"max_gap": _opt(_num(0.0)),
     "shrinkage": _either(_one_of("cv", "cv-each"), _num(0.0),
                          what="'cv', 'cv-each' or a number >= 0"),
     "hand_curves": _one_of("cv", "plane", "polar")})


def _hex64(v: Any, where: str) -> None:
    if type(v) is not str or not _HEX64.fullmatch(v):
        raise _Fail(where, f"expected a SHA-256 hex digest, found {_show(v)}")


def _member(v: Any, where: str) -> None:
    if type(v) is not str or not MEMBER_NAME.fullmatch(v + ".npy") or v == "__header__":
        raise _Fail(where, f"expected an array member name, found {_show(v)}")


_HEADER = _obj(
    {"format": _one_of("motionreg-model"), "version": _int(0, 2**31), "body": _BODY,
     "options": _OPTIONS, "length_design": _DESIGN, "link_keys": _names,
     "groups": _map(_text(1000), _obj(
         {"index": _int(0, 10**6), "submodels": _list(_SUBMODEL, max_len=10_000)},
         {"bandwidth": _opt(_num(positive=True))})),
     "group_keys": _list(_list(_level)),
     "ranges": _map(_name, _list(_num(), length=2)),
     "n_motions": _int(0), "n_clipped": _int(0), "checksums": _map(_member, _hex64)},
    {"hand_curves": _map(_text(1000), _one_of("plane", "polar")),
     "shrinkage_chosen": _map(_text(1000), _map(_text(1000), _num()))},
)


def check_header(header: Any, path: str | os.PathLike[str] | None = None,
                 *, versions: tuple[int, ...] | None = None) -> None:
    """Check a decoded model header against the schema (no object is built).

    ``format`` and ``version`` are checked first, so that a file of another
    kind or of a later release is named as such.

    Parameters
    ----------
    header : object
        The decoded JSON.
    path : path-like, optional
        The file, for the error.
    versions : tuple of int, optional
        Versions accepted (default :data:`motionreg.model.READABLE_VERSIONS`).

    Raises
    ------
    ModelFileError
        The first violation, naming the field, what was expected and what was found.
    """
    if versions is None:
        from .model import READABLE_VERSIONS

        versions = READABLE_VERSIONS
    if type(header) is not dict:
        raise ModelFileError(f"expected the header to be a JSON object, found "
                             f"{_kind(header)}", path=path, field="__header__")
    fmt = header.get("format")
    if fmt != "motionreg-model":
        raise ModelFileError(f"expected format 'motionreg-model', found {_show(fmt)}",
                             path=path, field="format")
    version = header.get("version")
    if type(version) is not int or version not in versions:
        found = version if type(version) is int else _show(version)
        raise ModelFileError(f"unknown model file version {found}; this motionreg reads "
                             f"versions {list(versions)} (an integer)", path=path,
                             field="version")
    try:
        _HEADER(header, "")
    except _Fail as exc:
        raise ModelFileError(exc.message, path=path, field=exc.where) from None

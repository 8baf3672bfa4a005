"""C3D files (read and write, through ezc3d).

Reading
    The 3D points of the file become markers, named by ``POINT:LABELS``
    (then ``LABELS2``, ``LABELS3``, ... for files of more than 255 points),
    stripped of surrounding spaces and kept otherwise (a Vicon
    ``SUBJECT:LABEL`` prefix is kept). Lengths are converted from
    ``POINT:UNITS`` (``mm``, ``cm``, ``m``, ``in``) to metres; the frame rate
    is ``POINT:RATE`` (the header rate if absent). A point whose residual is
    negative (invalid or occluded) or whose coordinates are NaN becomes a NaN
    gap. Frame ``k`` is at ``(first_frame - 1 + k) / rate`` seconds, where
    ``first_frame`` is the 1-based first frame number of the header.

    ``metadata`` holds ``source``, ``format`` (``"c3d"``), ``units`` (the
    unit string of the file), ``first_frame``, ``analog_channels`` (number
    of analog channels, ``ANALOG:USED``), ``analog_rate`` (Hz, 0 without
    analogs) and ``processor`` (``"intel"``, ``"dec"`` or ``"mips"``).
    Analog data themselves are not read.

Writing
    Points in float32 (``POINT:SCALE = -1``) in the unit chosen
    (``units="mm"`` by default), ``POINT:RATE`` from the motion (or the
    ``rate`` option), labels from the marker names, NaN gaps written as
    invalid points (residual -1), no analog channels. The header's first
    frame is ``1 + round(times[0] * rate)`` so that the times survive a round
    trip.

Precision
    C3D stores float32: a position survives a round trip to within
    ``|x| * 2**-24`` (about 6e-7 m for coordinates up to 10 m), whatever the
    unit, so compare round trips with ``atol=1e-6`` metres.

Robustness
    ezc3d (1.7.2) can crash the interpreter (segmentation fault) or hang on
    some corrupt files, and it silently reads a file whose data section is
    truncated. Before handing a file to ezc3d, :func:`read` therefore checks
    the header, walks the parameter section (every entry must fit inside
    the blocks declared, with a known data type) and checks that the file
    holds the data section declared by the header; any violation raises
    :class:`~motionreg.errors.FileFormatError` naming the file.
"""

from __future__ import annotations

import math
import os
import struct
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import FileFormatError
from ..motion import Motion
from . import atomic_path, length_scale, sanitise_positions

__all__ = ["read", "write"]

_BLOCK = 512
#: Most frames a C3D file written (and read) by motionreg holds: the header's 16-bit count.
MAX_FRAMES = 65535
_PROCESSORS = {84: "intel", 85: "dec", 86: "mips"}
_TYPE_SIZES = {-1: 1, 1: 1, 2: 2, 4: 4}


@dataclass
class _Structure:
    """What :func:`_check_structure` learnt from the raw bytes."""

    processor: str
    n_points: int
    analog_per_frame: int
    first_frame: int
    last_frame: int
    scale: float
    data_start: int
    params: dict[tuple[str, str], tuple[int, tuple[int, ...], bytes]] = field(
        default_factory=dict
    )


def _float(raw: bytes, processor: str) -> float:
    if processor == "mips":
        return float(struct.unpack(">f", raw)[0])
    if processor == "dec":
        # VAX F-float: swap the 16-bit words to get an IEEE layout, divide by 4.
        return float(struct.unpack("<f", raw[2:4] + raw[0:2])[0]) / 4.0
    return float(struct.unpack("<f", raw)[0])


def _fail(path: Path, message: str, fld: str | None = None) -> FileFormatError:
    return FileFormatError(f"corrupt or truncated C3D file: {message}", path=path, field=fld)


def _check_structure(path: Path) -> _Structure:
    """Validate header, parameter section and data size before ezc3d sees the file."""
    size = os.path.getsize(path)
    if size < 2 * _BLOCK:
        raise _fail(path, f"expected at least {2 * _BLOCK} bytes (header and parameter "
                          f"blocks), found {size} bytes")
    with open(path, "rb") as fh:
        header = fh.read(_BLOCK)
        param_block = header[0]
        if header[1] != 0x50 or param_block < 2:
            raise _fail(path, f"expected the C3D key 0x50 in byte 2 and a parameter block "
                              f">= 2 in byte 1, found {header[1]:#x} and {param_block}",
                        "header")
        start = (param_block - 1) * _BLOCK
        if start + _BLOCK > size:
            raise _fail(path, f"the header puts the parameters at block {param_block} "
                              f"but the file has only {size // _BLOCK} blocks", "header")
        fh.seek(start)
        first = fh.read(4)
        n_blocks, proc_code = first[2], first[3]
        if proc_code not in _PROCESSORS:
            raise _fail(path, f"expected processor type 84, 85 or 86, found {proc_code}",
                        "parameters")
        if n_blocks < 1 or start + n_blocks * _BLOCK > size:
            raise _fail(path, f"the parameter section declares {n_blocks} blocks, the file "
                              f"holds {(size - start) // _BLOCK} after block {param_block}",
                        "parameters")
        fh.seek(start)
        section = fh.read(n_blocks * _BLOCK)
    processor = _PROCESSORS[proc_code]
    end = "<" if processor != "mips" else ">"
    (n_points, analog_per_frame, first_frame, last_frame) = struct.unpack(
        end + "4H", header[2:10]
    )
    scale = _float(header[12:16], processor)
    (data_start,) = struct.unpack(end + "H", header[16:18])
    st = _Structure(processor, n_points, analog_per_frame, first_frame, last_frame,
                    scale, data_start)
    _walk_parameters(path, section, end, st)
    _check_data_size(path, size, param_block + n_blocks, st)
    return st


def _walk_parameters(path: Path, section: bytes, end: str, st: _Structure) -> None:
    groups: dict[int, str] = {}
    pending: list[tuple[int, str, int, tuple[int, ...], bytes]] = []
    pos = 4
    n = len(section)
    while pos < n:
        if pos + 2 > n:
            raise _fail(path, f"parameter entry at byte {pos} runs past the parameter section",
                        "parameters")
        name_len = abs(struct.unpack("b", section[pos : pos + 1])[0])
        gid = struct.unpack("b", section[pos + 1 : pos + 2])[0]
        if name_len == 0:
            break
        p = pos + 2
        if p + name_len + 2 > n:
            raise _fail(path, f"parameter entry at byte {pos} runs past the parameter section",
                        "parameters")
        raw_name = section[p : p + name_len]
        if any(ch < 0x20 or ch > 0x7E for ch in raw_name):
            raise _fail(path, f"parameter entry at byte {pos} has a name with non-printable "
                              f"characters ({raw_name[:20]!r})", "parameters")
        name = raw_name.decode("ascii").strip().upper()
        p += name_len
        offset_at = p
        (offset,) = struct.unpack(end + "h", section[p : p + 2])
        p += 2
        if gid < 0:
            groups[-gid] = name
            if p + 1 > n or p + 1 + section[p] > n:
                raise _fail(path, f"group {name!r} description runs past the parameter "
                                  f"section", "parameters")
            content_end = p + 1 + section[p]
        elif gid > 0:
            if p + 2 > n:
                raise _fail(path, f"parameter {name!r} runs past the parameter section",
                            "parameters")
            dtype = struct.unpack("b", section[p : p + 1])[0]
            n_dims = section[p + 1]
            p += 2
            if dtype not in _TYPE_SIZES:
                raise _fail(path, f"parameter {name!r} has data type {dtype}, expected "
                                  f"-1, 1, 2 or 4", "parameters")
            if p + n_dims > n:
                raise _fail(path, f"parameter {name!r} dimensions run past the parameter "
                                  f"section", "parameters")
            dims = tuple(section[p : p + n_dims])
            p += n_dims
            n_bytes = _TYPE_SIZES[dtype] * math.prod(dims)
            if p + n_bytes + 1 > n or p + n_bytes + 1 + section[p + n_bytes] > n:
                raise _fail(path, f"parameter {name!r} ({n_bytes} data bytes) runs past the "
                                  f"parameter section", "parameters")
            pending.append((gid, name, dtype, dims, section[p : p + n_bytes]))
            content_end = p + n_bytes + 1 + section[p + n_bytes]
        else:
            raise _fail(path, f"parameter entry {name!r} at byte {pos} has group id 0",
                        "parameters")
        if offset == 0:
            break
        if offset < 0 or offset_at + offset < content_end:
            raise _fail(path, f"parameter entry {name!r} ends at byte {content_end} but "
                              f"the next entry is announced at byte {offset_at + offset}",
                        "parameters")
        pos = offset_at + offset
    for gid, name, dtype, dims, data in pending:
        if gid not in groups:
            raise _fail(path, f"parameter {name!r} belongs to group {gid}, which is not "
                              f"defined", "parameters")
        st.params[(groups[gid], name)] = (dtype, dims, data)
    _check_required(path, end, st)


def _n_values(st: _Structure, group: str, name: str) -> int:
    dtype, dims, _ = st.params[(group, name)]
    if dtype == -1:  # strings: the first dimension is the string length
        return math.prod(dims[1:]) if len(dims) > 1 else 1
    return math.prod(dims)


def _check_required(path: Path, end: str, st: _Structure) -> None:
    """Parameters ezc3d relies on (it crashes on some of them missing)."""
    for name in ("USED", "SCALE", "RATE"):
        if ("POINT", name) not in st.params:
            raise _fail(path, f"missing parameter POINT:{name}", f"POINT:{name}")
    used = _param_int(st, "POINT", "USED", end)
    if used is not None and used != st.n_points and used >= 0:
        raise _fail(path, f"the header declares {st.n_points} points but POINT:USED is "
                          f"{used}", "POINT:USED")
    if st.n_points > 0:
        n_labels = sum(
            _n_values(st, "POINT", k)
            for k in ["LABELS", *(f"LABELS{i}" for i in range(2, 100))]
            if ("POINT", k) in st.params
        )
        if n_labels < st.n_points:
            raise _fail(path, f"expected {st.n_points} point labels, found {n_labels}",
                        "POINT:LABELS")
    analog_used = _param_int(st, "ANALOG", "USED", end) or 0
    if st.analog_per_frame > 0 or analog_used > 0:
        for name in ("USED", "SCALE", "OFFSET", "GEN_SCALE", "RATE"):
            if ("ANALOG", name) not in st.params:
                raise _fail(path, f"the file has analog data but no ANALOG:{name}",
                            f"ANALOG:{name}")
        for name in ("SCALE", "OFFSET"):
            if _n_values(st, "ANALOG", name) < analog_used:
                raise _fail(path, f"expected {analog_used} values in ANALOG:{name}, found "
                                  f"{_n_values(st, 'ANALOG', name)}", f"ANALOG:{name}")
        if analog_used <= 0 or st.analog_per_frame % analog_used:
            raise _fail(path, f"the header declares {st.analog_per_frame} analog samples "
                              f"per frame, not a multiple of ANALOG:USED = {analog_used}",
                        "ANALOG:USED")


def _param_int(st: _Structure, group: str, name: str, end: str) -> int | None:
    entry = st.params.get((group, name))
    if entry is None or not entry[2]:
        return None
    dtype, _, data = entry
    if dtype == 2:
        return int(struct.unpack(end + "h", data[:2])[0])
    if dtype == 1:
        return int(data[0])
    if dtype == 4:
        return int(_float(data[:4], st.processor))
    return None


def _check_data_size(path: Path, size: int, first_data_block: int, st: _Structure) -> None:
    end = "<" if st.processor != "mips" else ">"
    data_start = _param_int(st, "POINT", "DATA_START", end) or st.data_start
    if data_start < first_data_block:
        raise _fail(path, f"the data section starts at block {data_start}, inside the "
                          f"header or parameter blocks (which end at block "
                          f"{first_data_block - 1})", "POINT:DATA_START")
    n_frames = st.last_frame - st.first_frame + 1
    frames_param = _param_int(st, "POINT", "FRAMES", end)
    if n_frames <= 0 and frames_param is not None:
        n_frames = frames_param if frames_param > 0 else frames_param + 65536
    if n_frames < 0:
        raise _fail(path, f"the header's last frame {st.last_frame} precedes its first "
                          f"frame {st.first_frame}", "header")
    if ("ROTATION", "RATIO") in st.params or ("ROTATION", "USED") in st.params:
        # ezc3d's rotation extension: it hangs on a negative ratio
        ratio = _param_int(st, "ROTATION", "RATIO", end) or 0
        used = _param_int(st, "ROTATION", "USED", end) or 0
        rot_start = _param_int(st, "ROTATION", "DATA_START", end) or 0
        if ratio < 0 or used < 0:
            raise _fail(path, f"expected non-negative ROTATION:RATIO and ROTATION:USED, "
                              f"found {ratio} and {used}", "ROTATION")
        if used > 0 and (rot_start < first_data_block
                         or (rot_start - 1) * _BLOCK + used * ratio * n_frames * 16 * 4 > size):
            raise _fail(path, f"the {used} rotations declared do not fit in the file "
                              f"(ROTATION:DATA_START = {rot_start}, RATIO = {ratio})",
                        "ROTATION")
    value_size = 4 if st.scale < 0 else 2
    frame_bytes = (4 * st.n_points + st.analog_per_frame) * value_size
    needed = (data_start - 1) * _BLOCK + n_frames * frame_bytes
    start_f = st.params.get(("TRIAL", "ACTUAL_START_FIELD"))
    end_f = st.params.get(("TRIAL", "ACTUAL_END_FIELD"))
    long_frames = None
    if start_f is not None and end_f is not None and start_f[0] == 2 and end_f[0] == 2 and (
            len(start_f[2]) >= 4 and len(end_f[2]) >= 4):
        s0, s1 = struct.unpack(end + "2H", start_f[2][:4])
        e0, e1 = struct.unpack(end + "2H", end_f[2][:4])
        long_frames = (e0 + 65536 * e1) - (s0 + 65536 * s1) + 1
    if (long_frames is not None and long_frames > MAX_FRAMES) or (
            n_frames == MAX_FRAMES and frame_bytes > 0 and size >= needed + frame_bytes
            and frames_param is not None and frames_param in (-1, MAX_FRAMES)):
        count = f"{long_frames} frames" if long_frames else f"more than {MAX_FRAMES} frames"
        raise FileFormatError(
            f"the file holds {count}, beyond the header's 16-bit frame count; ezc3d "
            f"{_ezc3d_version()} would read only the first {MAX_FRAMES}; refusing to read a "
            "truncated motion (convert it with a tool that writes TRC)", path=path,
            field="frames")
    if size < needed:
        raise _fail(path, f"expected {needed} bytes for {n_frames} frames of {st.n_points} "
                          f"points and {st.analog_per_frame} analog samples, found "
                          f"{size} bytes (truncated)", "data")


def _param_value(params: Any, group: str, name: str) -> Any:
    try:
        return params[group][name]["value"]
    except (KeyError, TypeError):
        return None


def _labels(params: Any, n_points: int, path: Path) -> list[str]:
    labels: list[str] = []
    key = "LABELS"
    i = 1
    while True:
        value = _param_value(params, "POINT", key)
        if value is None:
            break
        labels.extend(str(v).strip() for v in value)
        i += 1
        key = f"LABELS{i}"
    labels = labels[:n_points]
    labels += [""] * (n_points - len(labels))
    out: list[str] = []
    seen: set[str] = set()
    renamed: list[str] = []
    for j, lab in enumerate(labels):
        base = lab or f"point{j + 1}"
        name, k = base, 1
        while name in seen:
            k += 1
            name = f"{base}~{k}"
        if name != base:
            renamed.append(f"{base!r} -> {name!r}")
        seen.add(name)
        out.append(name)
    if renamed:
        warnings.warn(f"{path}: repeated point labels made unique: {', '.join(renamed)}",
                      stacklevel=3)
    return out


def read(path: Path, *, units: str | None = None, **_: Any) -> Motion:
    """Read a C3D file (see the module docstring).

    Parameters
    ----------
    path : Path
    units : str, optional
        Override the length unit of ``POINT:UNITS`` (for files that state it
        wrongly).

    Returns
    -------
    Motion
        ``positions`` shape (n_frames, n_points, 3), metres; NaN gaps.

    Raises
    ------
    FileFormatError
        A truncated or corrupt file, an unknown unit, a missing rate.
    """
    import ezc3d

    path = Path(path)
    st = _check_structure(path)
    try:
        c3d = ezc3d.c3d(os.fspath(path))
    except (RuntimeError, OSError, ValueError, IndexError, MemoryError) as exc:
        raise _fail(path, f"ezc3d could not read it ({type(exc).__name__}: {exc})") from None
    params = c3d["parameters"]
    points = np.asarray(c3d["data"]["points"], dtype=np.float64)
    if points.ndim != 3 or points.shape[0] < 3:
        raise _fail(path, f"expected points of shape (4, n_points, n_frames), found "
                          f"{points.shape}", "data")
    n_points, n_frames = points.shape[1], points.shape[2]
    unit_value = _param_value(params, "POINT", "UNITS")
    file_unit = str(unit_value[0]).strip() if unit_value is not None and len(unit_value) else ""
    unit = units or file_unit or "mm"
    if not file_unit and units is None:
        warnings.warn(f"{path}: no POINT:UNITS parameter; assuming millimetres", stacklevel=2)
    scale = length_scale(unit, path=path)
    rate_value = _param_value(params, "POINT", "RATE")
    rate = float(rate_value[0]) if rate_value is not None and len(rate_value) else 0.0
    if not (rate > 0 and math.isfinite(rate)):
        rate = float(c3d["header"]["points"]["frame_rate"])
    if not (rate > 0 and math.isfinite(rate)):
        raise FileFormatError(f"expected a positive frame rate, found {rate!r}", path=path,
                              field="POINT:RATE")
    xyz = points[:3].transpose(2, 1, 0) * scale  # (n_frames, n_points, 3)
    residuals = np.asarray(c3d["data"]["meta_points"]["residuals"], dtype=np.float64)
    if residuals.shape == (1, n_points, n_frames):
        xyz[(residuals[0].T < 0)] = np.nan
    xyz = sanitise_positions(xyz, path)
    first_frame = int(c3d["header"]["points"]["first_frame"]) + 1
    analog_used = _param_value(params, "ANALOG", "USED")
    analog_rate = _param_value(params, "ANALOG", "RATE")
    metadata = {
        "source": str(path),
        "format": "c3d",
        "units": file_unit or unit,
        "first_frame": first_frame,
        "analog_channels": int(analog_used[0]) if analog_used is not None and len(analog_used)
        else 0,
        "analog_rate": float(analog_rate[0]) if analog_rate is not None and len(analog_rate)
        else 0.0,
        "processor": st.processor,
    }
    return Motion(
        xyz,
        _labels(params, n_points, path),
        rate=rate,
        start_time=(first_frame - 1) / rate,
        metadata=metadata,
        name=path.stem,
    )


def write(
    motion: Motion, path: Path, *, units: str = "mm", rate: float | None = None, **_: Any
) -> None:
    """Write ``motion`` as a C3D file (atomically; see the module docstring).

    Parameters
    ----------
    motion : Motion
        Positions in metres, evenly spaced frames.
    path : Path
    units : str, default "mm"
        Length unit written in ``POINT:UNITS``.
    rate : float, optional
        Frame rate in Hz; default ``motion.rate``.

    Raises
    ------
    FileFormatError
        An unknown unit, or a motion without a constant frame rate.
    """
    import ezc3d

    path = Path(path)
    scale = length_scale(units, path=path)
    hz = motion.rate if rate is None else float(rate)
    if hz is None or not (hz > 0 and math.isfinite(hz)):
        raise FileFormatError(
            f"C3D needs a constant frame rate; motion {motion.name or ''!r} has uneven frame "
            f"times and no rate was given (pass rate=...)",
            path=path, field="rate",
        )
    first = round(float(motion.times[0]) * hz) if motion.n_frames else 0
    n_frames, n_points = motion.n_frames, motion.n_markers
    if n_frames > MAX_FRAMES:
        raise FileFormatError(
            f"a C3D file written by motionreg holds at most {MAX_FRAMES} frames (the header's "
            f"16-bit frame count; the extensions of the format for longer files are not read "
            f"by ezc3d {_ezc3d_version()}), the motion has {n_frames}; split it or write "
            "TRC or CSV", path=path, field="frames")
    if first + n_frames > MAX_FRAMES:
        raise FileFormatError(
            f"the motion starts at {float(motion.times[0]):g} s, frame {first + 1} at "
            f"{hz:g} Hz; with {n_frames} frames its last frame number exceeds the C3D "
            f"header's {MAX_FRAMES}; shift its times to start near 0", path=path,
            field="first_frame")
    pts = np.ones((4, n_points, n_frames), dtype=np.float64)
    pts[:3] = motion.positions.transpose(2, 1, 0) / scale
    gaps = ~np.all(np.isfinite(motion.positions), axis=2).T  # (n_points, n_frames)
    pts[:3, gaps] = 0.0
    residuals = np.zeros((1, n_points, n_frames))
    residuals[0, gaps] = -1.0
    c3d = ezc3d.c3d()
    c3d["parameters"]["POINT"]["RATE"]["value"] = [hz]
    c3d["parameters"]["POINT"]["LABELS"]["value"] = tuple(motion.markers)
    c3d["parameters"]["POINT"]["UNITS"]["value"] = [units]
    c3d["header"]["points"]["first_frame"] = max(first, 0)
    c3d["data"]["points"] = pts
    c3d["data"]["meta_points"] = {
        "residuals": residuals,
        "camera_masks": np.zeros((7, n_points, n_frames), dtype=bool),
    }
    with atomic_path(path) as tmp:
        # ezc3d appends ".c3d" to any path not ending so: write beside, then move.
        inner = tmp.with_name(tmp.name + ".c3d")
        try:
            c3d.write(os.fspath(inner))
            _verify(inner, path, pts[:3], gaps, motion.markers)
            os.replace(inner, tmp)
        finally:
            if inner.exists():
                inner.unlink()


def _ezc3d_version() -> str:
    try:
        from importlib.metadata import version

        return version("ezc3d")
    except Exception:  # pragma: no cover - metadata missing
        return "?"


def _verify(written: Path, target: Path, xyz: Any, gaps: Any, markers: Any) -> None:
    """Read back what ezc3d wrote (it reports no write failure: a full disk leaves a
    truncated file) and compare it with what was meant, before the file replaces
    ``target``. Raises WriteError."""
    import ezc3d

    from ..errors import WriteError

    try:
        st = _check_structure(written)
        back = ezc3d.c3d(os.fspath(written))
        pts = np.asarray(back["data"]["points"], dtype=np.float64)[:3]
        labels = [str(v).strip() for v in back["parameters"]["POINT"]["LABELS"]["value"]]
    except (FileFormatError, RuntimeError, OSError, ValueError, IndexError, KeyError) as exc:
        raise WriteError(f"cannot write {target}: the C3D file written is unreadable "
                         f"({exc}); disk full?; the existing file, if any, is unchanged"
                         ) from None
    want = np.where(gaps[None], 0.0, xyz).astype(np.float32).astype(np.float64)
    got = np.where(gaps[None], 0.0, pts) if pts.shape == want.shape else None
    if (st.n_points != len(markers) or got is None or labels[:len(markers)] != list(markers)
            or not np.array_equal(np.nan_to_num(got), np.nan_to_num(want))):
        raise WriteError(f"cannot write {target}: the C3D file read back differs from the "
                         f"motion (points {pts.shape} vs {want.shape}); disk full?; the "
                         "existing file, if any, is unchanged")

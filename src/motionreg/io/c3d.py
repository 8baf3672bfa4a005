"""C3D files (read and write, through ezc3d).

Reading
    The 3D points of the file become markers, named by ``POINT:LABELS``
    (then ``LABELS2``, ``LABELS3``, ... for files of more than 255 points),
    stripped of surrounding spaces and NULs and kept otherwise (a Vicon
    ``SUBJECT:LABEL`` prefix is kept; blank labels become ``point<k>``,
    repeated ones get a ``~2`` suffix, with a warning). Lengths are
    converted from ``POINT:UNITS`` (``mm``, ``cm``, ``m``, ``in``; the
    4-character ``mete`` is metres) to metres; the frame rate is
    ``POINT:RATE``, the header's rate if it is absent. A point whose
    residual word is negative (invalid or occluded) or whose coordinates
    are not finite becomes a NaN gap. Frame ``k`` is at
    ``(max(first_frame, 1) - 1 + k) / rate`` seconds, where ``first_frame``
    is the header's first frame number.

    Two reading paths give the same numbers: ezc3d for files that follow
    the format, and our own numpy parser (:mod:`motionreg.io._c3d_raw`) for
    the layouts other readers tolerate but ezc3d refuses, crashes on or
    misreads: MIPS (SGI) files, no ``POINT:SCALE`` or ``POINT:RATE``,
    parameters of undefined groups or overrunning the declared parameter
    blocks, descriptions longer than 127 bytes (ezc3d reads the length as a
    signed byte and tries to allocate >12 GB), a data start inside the declared parameter blocks, a
    ``POINT:FRAMES`` or an analog sample count that the file size
    contradicts, ... Our parser reads the header and the parameters first,
    so ezc3d never sees a file it would crash or hang on; if ezc3d fails or
    returns another shape than the file holds, our parser's points are used.
    A file that ends, exactly on a frame boundary, before the frames
    declared is read with a warning (as ezc3d and py-c3d do); a partial
    frame is a truncation error. Files without 3D points (analog-only) are
    refused.

    ``metadata`` holds ``source``, ``format`` (``"c3d"``), ``units`` (the
    unit string of the file), ``first_frame``, ``analog_channels`` (number
    of analog channels, ``ANALOG:USED``), ``analog_rate`` (Hz, 0 without
    analogs), ``analog_labels``, ``events`` (list of ``{"context",
    "label", "time"}``, time in s), ``processor`` (``"intel"``, ``"dec"``
    or ``"mips"``), ``reader`` (``"ezc3d"`` or ``"motionreg"``) and
    ``reader_notes`` (why ezc3d was not used). Analog samples themselves
    are not read; analog data without ``ANALOG:SCALE``, ``OFFSET`` or
    ``RATE`` give a warning.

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
from numpy.typing import NDArray

from ..errors import FileFormatError
from ..motion import Motion
from . import _c3d_raw, atomic_path, length_scale, sanitise_positions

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
    if size < needed:
        raise _fail(path, f"expected {needed} bytes for {n_frames} frames of {st.n_points} "
                          f"points and {st.analog_per_frame} analog samples, found "
                          f"{size} bytes (truncated)", "data")


def _unique_labels(labels: list[str], n_points: int, path: Path) -> list[str]:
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


_UNIT_ALIASES = {"mete": "m", "meter": "m", "meters": "m", "metre": "m", "metres": "m",
                 "mill": "mm", "cent": "cm", "inch": "in"}


def _unit(raw: _c3d_raw.RawC3D) -> str:
    units = raw.strings("POINT", "UNITS") or []
    text = units[0].strip() if units else ""
    return _UNIT_ALIASES.get(text.lower(), text)


def _events(raw: _c3d_raw.RawC3D) -> list[dict[str, Any]]:
    """``EVENT`` group entries (context, label, time in s), else the header's events."""
    times = raw.numbers("EVENT", "TIMES")
    labels = raw.string_list("EVENT", "LABELS")
    contexts = raw.string_list("EVENT", "CONTEXTS")
    used = raw.number("EVENT", "USED")
    out: list[dict[str, Any]] = []
    if times is not None and used:
        n = min(int(used), times.size // 2, len(labels))
        for i in range(n):
            out.append({"context": contexts[i] if i < len(contexts) else "",
                        "label": labels[i],
                        "time": float(times[2 * i] * 60.0 + times[2 * i + 1])})
    else:
        out = [{"context": "", "label": lab, "time": t} for lab, t in raw.header_events]
    return out


def _analog_info(raw: _c3d_raw.RawC3D, lay: _c3d_raw.Layout, rate: float,
                 path: Path) -> dict[str, Any]:
    used_v = raw.number("ANALOG", "USED")
    used = int(used_v) if used_v is not None and used_v > 0 else 0
    if used == 0 and lay.analog_words == 0:
        return {"analog_channels": 0, "analog_rate": 0.0, "analog_labels": []}
    a_rate = raw.number("ANALOG", "RATE")
    if not (a_rate is not None and a_rate > 0):
        a_rate = rate * lay.analog_words / used if used else 0.0
    missing = [k for k in ("SCALE", "OFFSET", "RATE") if not raw.has("ANALOG", k)]
    if missing:
        warnings.warn(
            f"{path}: the file has analog data ({used} channels) but no "
            f"{' or '.join('ANALOG:' + k for k in missing)}: the 3D points are read; the "
            f"analog channels cannot be scaled and are not usable", UserWarning, stacklevel=3)
    return {"analog_channels": used, "analog_rate": float(a_rate),
            "analog_labels": raw.string_list("ANALOG", "LABELS")[:used]}


def _read_ezc3d(path: Path, lay: _c3d_raw.Layout) -> tuple[NDArray[np.float64],
                                                          NDArray[np.bool_]] | str:
    """ezc3d's points (file units) and validity, or why they cannot be used."""
    import ezc3d

    try:
        c3d = ezc3d.c3d(os.fspath(path))
    except (RuntimeError, OSError, ValueError, IndexError, MemoryError) as exc:
        return f"ezc3d failed ({type(exc).__name__}: {exc})"
    points = np.asarray(c3d["data"]["points"], dtype=np.float64)
    expected = (4, lay.n_points, lay.n_frames)
    if points.shape != expected:
        return f"ezc3d returned points of shape {points.shape}, the file holds {expected}"
    xyz = points[:3].transpose(2, 1, 0)
    residuals = np.asarray(c3d["data"]["meta_points"]["residuals"], dtype=np.float64)
    valid = np.ones(xyz.shape[:2], dtype=bool)
    if residuals.shape == (1, lay.n_points, lay.n_frames):
        valid &= residuals[0].T >= 0
    valid &= np.all(np.isfinite(xyz), axis=2)
    return xyz, valid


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
        A truncated or corrupt file, a file without 3D points, an unknown
        unit, a missing rate; the message names the file and the problem.
    """
    path = Path(path)
    raw = _c3d_raw.parse(path)
    lay = _c3d_raw.layout(raw)
    if lay.n_points == 0:
        raise FileFormatError(
            f"the file holds no 3D points (header: 0 points, {raw.analog_per_frame} analog "
            f"samples per frame): an analog-only recording; motionreg reads marker "
            f"trajectories", path=path, field="POINT:USED")
    reasons = [*raw.deviations, *lay.notes]
    for note in lay.notes:
        if note.startswith("TRUNCATED"):
            warnings.warn(f"{path}: {note[len('TRUNCATED: '):]}; reading those",
                          UserWarning, stacklevel=2)
    if raw.processor == "mips":
        reasons.append("MIPS (SGI) number format, which ezc3d does not read")
    if not reasons:
        try:
            _check_structure(path)  # what ezc3d needs not to crash or hang
        except FileFormatError as exc:
            reasons.append(exc.message.removeprefix("corrupt or truncated C3D file: "))
    got = None if reasons else _read_ezc3d(path, lay)
    if isinstance(got, str):
        reasons.append(got)
    if got is None or isinstance(got, str):
        xyz32, valid = _c3d_raw.read_points(raw, lay)
        xyz = xyz32.astype(np.float64)
    else:
        xyz, valid = got
    file_unit = _unit(raw)
    unit = units or file_unit or "mm"
    if not file_unit and units is None:
        warnings.warn(f"{path}: no POINT:UNITS parameter; assuming millimetres", stacklevel=2)
    xyz = xyz * length_scale(unit, path=path)
    xyz[~valid] = np.nan
    xyz = sanitise_positions(xyz, path)
    rate = raw.number("POINT", "RATE")
    if not (rate is not None and rate > 0 and math.isfinite(rate)):
        rate = raw.header_rate
    if not (rate > 0 and math.isfinite(rate)):
        raise FileFormatError(f"expected a positive frame rate in POINT:RATE or the header, "
                              f"found {rate!r}", path=path, field="POINT:RATE")
    first_frame = raw.first_frame
    metadata = {
        "source": str(path),
        "format": "c3d",
        "units": file_unit or unit,
        "first_frame": first_frame,
        **_analog_info(raw, lay, rate, path),
        "events": _events(raw),
        "processor": raw.processor,
        "reader": "ezc3d" if not reasons else "motionreg",
        "reader_notes": reasons,
    }
    labels = raw.string_list("POINT", "LABELS")
    return Motion(
        xyz,
        _unique_labels(labels, lay.n_points, path),
        rate=rate,
        start_time=max(first_frame - 1, 0) / rate,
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

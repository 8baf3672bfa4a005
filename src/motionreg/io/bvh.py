"""BVH files (Biovision hierarchy; read only), joint centres by forward kinematics.

Reading
    ``HIERARCHY``: ``ROOT``/``JOINT`` blocks with ``OFFSET x y z`` and
    ``CHANNELS n ...`` (any of ``Xposition Yposition Zposition Xrotation
    Yrotation Zrotation``, in any order; the root usually has six), and
    ``End Site`` blocks with an ``OFFSET``. ``MOTION``: ``Frames: N``,
    ``Frame Time: dt`` (seconds), then one line of channel values per frame
    (positions in file units, rotations in degrees). CRLF, LF and mixed line
    endings are accepted.

    Each joint's transform relative to its parent is a translation by
    ``OFFSET`` plus its position channels, followed by the rotations in the
    order the channels are listed: ``Zrotation Yrotation Xrotation`` means
    ``R = Rz @ Ry @ Rx`` acting on column vectors of the child frame. A
    joint centre is the origin of its frame. Forward kinematics is
    vectorised over frames (a loop over joints only).

    The markers of the motion are the joints in file order (and, with
    ``end_sites=True``, each end site named ``<parent>_End``). A joint with
    zero offset from its parent (CMU ``LHipJoint``, ``RHipJoint``,
    ``LowerBack``...) has the same centre as its parent: it is kept, being a
    joint of the file, so two markers share positions.

Units
    BVH does not state its length unit: pass ``length_unit``, the metres per
    file unit (a float, or a unit name ``"cm"``, ``"mm"``, ``"in"``, ``"m"``).
    The default 1.0 means metres. The CMU database conversions need
    ``length_unit=0.05644`` (1 unit = 1/0.45 inch).

Axes
    BVH is Y-up; with ``z_up=True`` (default) positions are turned into
    motionreg's Z-up frame by the rotation of +90 degrees about X:
    ``new = (x, -z, y)``.

``metadata``: ``source``, ``format`` (``"bvh"``), ``length_unit`` (m per
file unit), ``z_up``, ``frame_time`` (s, as written), ``skip_frames``,
``parents`` (dict marker -> parent marker or None), ``offsets`` (dict
marker -> offset from the parent, metres, in the output axes) and
``channels`` (dict joint -> channel names).

The frame rate is ``1 / frame_time``, snapped to the nearest integer when
that integer reproduces the written frame time to its printed precision and
that precision is finer than 1e-4 of the frame time (``.0083333`` gives
exactly 120 Hz; ``0.0071`` gives 140.85 Hz, not 141).
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..errors import FileFormatError
from ..motion import Motion
from . import length_scale, sanitise_positions

__all__ = ["read"]

FloatArray = NDArray[np.float64]

_CHANNELS = ("Xposition", "Yposition", "Zposition", "Xrotation", "Yrotation", "Zrotation")


@dataclass
class _Joint:
    name: str
    parent: int  # -1 for a root
    offset: tuple[float, float, float]
    channels: list[str] = field(default_factory=list)
    first_channel: int = 0
    end_site: bool = False


class _Tokens:
    """Whitespace tokens of the hierarchy with their 1-based line numbers."""

    def __init__(self, lines: list[str], start: int, stop: int, path: Path) -> None:
        self.items: list[tuple[str, int]] = [
            (tok, i + 1) for i in range(start, stop) for tok in lines[i].split()
        ]
        self.pos = 0
        self.path = path
        self.last_line = stop

    def peek(self) -> str | None:
        return self.items[self.pos][0] if self.pos < len(self.items) else None

    def line(self) -> int:
        return self.items[self.pos][1] if self.pos < len(self.items) else self.last_line

    def next(self, expected: str) -> str:
        if self.pos >= len(self.items):
            raise FileFormatError(
                f"expected {expected}, found the end of the hierarchy", path=self.path,
                line=self.last_line,
            )
        tok = self.items[self.pos][0]
        self.pos += 1
        return tok

    def expect(self, word: str) -> None:
        line = self.line()
        tok = self.next(repr(word))
        if tok.upper() != word.upper():
            raise FileFormatError(f"expected {word!r}, found {tok!r}", path=self.path,
                                  line=line)

    def number(self, what: str) -> float:
        line = self.line()
        tok = self.next(what)
        try:
            return float(tok)
        except ValueError:
            raise FileFormatError(f"expected a number ({what}), found {tok!r}",
                                  path=self.path, line=line) from None


def _parse_offset(tk: _Tokens, name: str) -> tuple[float, float, float]:
    tk.expect("OFFSET")
    return (tk.number(f"{name} OFFSET x"), tk.number(f"{name} OFFSET y"),
            tk.number(f"{name} OFFSET z"))


#: Deepest joint nesting read (real skeletons are a few tens deep).
MAX_DEPTH = 200


def _parse_joint(tk: _Tokens, name: str, parent: int, joints: list[_Joint],
                 n_channels: list[int], depth: int = 0) -> None:
    if depth > MAX_DEPTH:
        raise FileFormatError(f"joints nested more than {MAX_DEPTH} deep (at {name!r}); not "
                              "a plausible skeleton", path=tk.path, line=tk.line(), field=name)
    tk.expect("{")
    offset = _parse_offset(tk, name)
    joint = _Joint(name, parent, offset, first_channel=n_channels[0])
    index = len(joints)
    joints.append(joint)
    if (tk.peek() or "").upper() == "CHANNELS":
        tk.next("CHANNELS")
        line = tk.line()
        count_tok = tk.next("a channel count")
        if not count_tok.isdigit():
            raise FileFormatError(f"expected a channel count for joint {name!r}, found "
                                  f"{count_tok!r}", path=tk.path, line=line)
        for _ in range(int(count_tok)):
            line = tk.line()
            ch = tk.next("a channel name")
            canon = next((c for c in _CHANNELS if c.lower() == ch.lower()), None)
            if canon is None:
                raise FileFormatError(
                    f"expected a channel among {', '.join(_CHANNELS)}, found {ch!r}",
                    path=tk.path, line=line, field=name,
                )
            joint.channels.append(canon)
        n_channels[0] += len(joint.channels)
    while True:
        line = tk.line()
        tok = tk.next("'JOINT', 'End Site' or '}'")
        up = tok.upper()
        if up == "}":
            return
        if up == "JOINT":
            child = tk.next("a joint name")
            _parse_joint(tk, child, index, joints, n_channels, depth + 1)
        elif up == "END":
            tk.expect("Site")
            tk.expect("{")
            off = _parse_offset(tk, f"{name} End Site")
            tk.expect("}")
            joints.append(_Joint(f"{name}_End", index, off, end_site=True,
                                 first_channel=n_channels[0]))
        else:
            raise FileFormatError(f"expected 'JOINT', 'End Site' or '}}', found {tok!r}",
                                  path=tk.path, line=line, field=name)


def _axis_rotations(axis: str, degrees: FloatArray) -> FloatArray:
    """Rotation matrices about one axis, shape (n_frames, 3, 3)."""
    a = np.deg2rad(degrees)
    c, s = np.cos(a), np.sin(a)
    one, zero = np.ones_like(a), np.zeros_like(a)
    if axis == "X":
        rows = [[one, zero, zero], [zero, c, -s], [zero, s, c]]
    elif axis == "Y":
        rows = [[c, zero, s], [zero, one, zero], [-s, zero, c]]
    else:
        rows = [[c, -s, zero], [s, c, zero], [zero, zero, one]]
    return np.stack([np.stack(r, axis=-1) for r in rows], axis=-2)


def _forward_kinematics(joints: list[_Joint], values: FloatArray) -> FloatArray:
    """Joint centres in file units, shape (n_frames, n_joints, 3)."""
    n_frames = values.shape[0]
    rot = np.empty((len(joints), n_frames, 3, 3))
    pos = np.empty((len(joints), n_frames, 3))
    for j, joint in enumerate(joints):
        local_t = np.broadcast_to(np.asarray(joint.offset, dtype=np.float64),
                                  (n_frames, 3)).copy()
        local_r = np.broadcast_to(np.eye(3), (n_frames, 3, 3)).copy()
        for k, ch in enumerate(joint.channels):
            col = values[:, joint.first_channel + k]
            if ch.endswith("position"):
                local_t[:, "XYZ".index(ch[0])] += col
            else:
                local_r = local_r @ _axis_rotations(ch[0], col)
        if joint.parent < 0:
            pos[j] = local_t
            rot[j] = local_r
        else:
            p = joint.parent
            pos[j] = pos[p] + np.einsum("fij,fj->fi", rot[p], local_t)
            rot[j] = rot[p] @ local_r
    return pos.transpose(1, 0, 2)


def _rate(frame_time_text: str, frame_time: float) -> float:
    rate = 1.0 / frame_time
    decimals = len(frame_time_text.split(".", 1)[1]) if "." in frame_time_text else 0
    nearest = round(rate)
    half_ulp = 0.5 * 10.0 ** (-decimals)  # the precision the frame time was printed to
    if nearest > 0 and "e" not in frame_time_text.lower() and half_ulp <= 1e-4 * frame_time and (
        abs(1.0 / nearest - frame_time) <= half_ulp
    ):
        return float(nearest)
    return rate


def read(
    path: Path,
    *,
    length_unit: float | str = 1.0,
    z_up: bool = True,
    end_sites: bool = False,
    skip_frames: int = 0,
    **_: Any,
) -> Motion:
    """Read a BVH file's joint centres (see the module docstring).

    Parameters
    ----------
    path : Path
    length_unit : float or str, default 1.0
        Metres per file unit, or a unit name (``"cm"``, ``"in"``, ...).
        CMU files: 0.05644.
    z_up : bool, default True
        Turn BVH's Y-up axes into Z-up: ``new = (x, -z, y)``.
    end_sites : bool, default False
        Also return the ``End Site`` points, as ``<parent>_End``.
    skip_frames : int, default 0
        Drop this many first frames (1 for the CMU T-pose frame). Times keep
        their meaning in the file: the first frame kept is at
        ``skip_frames * frame_time``.

    Returns
    -------
    Motion
        ``positions`` shape (n_frames - skip_frames, n_joints, 3), metres.

    Raises
    ------
    FileFormatError
        A malformed hierarchy or motion section (naming the line).

    Examples
    --------
    A two-joint leg in centimetres (Y up in the file, Z up in the motion). Turning the
    knee by 90 degrees in the second frame swings the foot (the end site) level with
    the knee:

    >>> import tempfile
    >>> from pathlib import Path
    >>> from motionreg.io import bvh
    >>> folder = tempfile.TemporaryDirectory()
    >>> path = Path(folder.name) / "leg.bvh"
    >>> _ = path.write_text('''HIERARCHY
    ... ROOT Hips
    ... {
    ...   OFFSET 0 0 0
    ...   CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation
    ...   JOINT Knee
    ...   {
    ...     OFFSET 0 -40 0
    ...     CHANNELS 3 Zrotation Xrotation Yrotation
    ...     End Site
    ...     {
    ...       OFFSET 0 -40 0
    ...     }
    ...   }
    ... }
    ... MOTION
    ... Frames: 2
    ... Frame Time: 0.01
    ... 0 90 0 0 0 0 0 0 0
    ... 0 90 0 0 0 0 90 0 0
    ... ''')
    >>> leg = bvh.read(path, length_unit="cm", end_sites=True)
    >>> leg.markers, leg.rate
    (('Hips', 'Knee', 'Knee_End'), 100.0)
    >>> (leg.positions.round(3) + 0.0).tolist()[0]  # standing: metres, z up
    [[0.0, 0.0, 0.9], [0.0, 0.0, 0.5], [0.0, 0.0, 0.1]]
    >>> (leg.positions.round(3) + 0.0).tolist()[1]  # knee bent 90 degrees
    [[0.0, 0.0, 0.9], [0.0, 0.0, 0.5], [0.4, 0.0, 0.5]]
    >>> folder.cleanup()
    """
    path = Path(path)
    if isinstance(length_unit, str):
        scale = length_scale(length_unit, path=path)
    else:
        scale = float(length_unit)
        if not (scale > 0 and math.isfinite(scale)):
            raise FileFormatError(f"length_unit must be a positive number of metres per "
                                  f"file unit, got {length_unit!r}", path=path,
                                  field="length_unit")
    if int(skip_frames) != skip_frames or skip_frames < 0:
        raise FileFormatError(f"skip_frames must be a non-negative integer, got "
                              f"{skip_frames!r}", path=path, field="skip_frames")
    raw = path.read_bytes().decode("utf-8-sig", errors="replace")
    lines = raw.replace("\r\n", "\n").replace("\r", "\n").split("\n")
    first = next((i for i, ln in enumerate(lines) if ln.strip()), None)
    if first is None or lines[first].strip().upper() != "HIERARCHY":
        raise FileFormatError("expected the file to start with 'HIERARCHY'", path=path,
                              line=(first or 0) + 1)
    motion_line = next((i for i in range(first + 1, len(lines))
                        if lines[i].strip().upper() == "MOTION"), None)
    if motion_line is None:
        raise FileFormatError("expected a 'MOTION' line after the hierarchy, found none",
                              path=path)
    tk = _Tokens(lines, first + 1, motion_line, path)
    joints: list[_Joint] = []
    n_channels = [0]
    while tk.peek() is not None:
        tk.expect("ROOT")
        _parse_joint(tk, tk.next("a root name"), -1, joints, n_channels)
    if not joints:
        raise FileFormatError("expected a ROOT joint in the hierarchy, found none",
                              path=path, line=motion_line)

    # MOTION header
    header: dict[str, tuple[str, int]] = {}
    i = motion_line + 1
    while i < len(lines) and len(header) < 2:
        s = lines[i].strip()
        i += 1
        if not s:
            continue
        key, sep, val = s.partition(":")
        if not sep or key.strip().lower() not in ("frames", "frame time"):
            raise FileFormatError(f"expected 'Frames: N' and 'Frame Time: dt' after MOTION, "
                                  f"found {s[:40]!r}", path=path, line=i)
        header[key.strip().lower()] = (val.strip(), i)
    if len(header) < 2:
        raise FileFormatError("expected 'Frames: N' and 'Frame Time: dt' after MOTION",
                              path=path, line=i)
    frames_text, frames_line = header["frames"]
    ft_text, ft_line = header["frame time"]
    if not frames_text.isdigit():
        raise FileFormatError(f"expected a whole number of frames, found {frames_text!r}",
                              path=path, line=frames_line, field="Frames")
    try:
        frame_time = float(ft_text)
    except ValueError:
        frame_time = float("nan")
    if not (frame_time > 0 and math.isfinite(frame_time)):
        raise FileFormatError(f"expected a positive frame time in seconds, found "
                              f"{ft_text!r}", path=path, line=ft_line, field="Frame Time")
    n_declared = int(frames_text)
    data_idx = [k for k in range(i, len(lines)) if lines[k].strip()]
    width = n_channels[0]
    rows = [lines[k].split() for k in data_idx]
    counts = np.fromiter((len(r) for r in rows), dtype=np.int64, count=len(rows))
    wrong = np.flatnonzero(counts != width)
    if wrong.size:
        k = int(wrong[0])
        raise FileFormatError(f"expected {width} channel values (the hierarchy's channel "
                              f"count), found {counts[k]}", path=path, line=data_idx[k] + 1)
    try:
        values = np.array(rows, dtype=np.float64).reshape(len(rows), width)
    except ValueError:
        for r, row in enumerate(rows):
            for c, tok in enumerate(row):
                try:
                    float(tok)
                except ValueError:
                    owner = next(j for j in joints
                                 if j.first_channel <= c < j.first_channel + len(j.channels))
                    ch = owner.channels[c - owner.first_channel]
                    raise FileFormatError(f"expected a number, found {tok!r}", path=path,
                                          line=data_idx[r] + 1,
                                          field=f"{owner.name} {ch}") from None
        raise
    if len(rows) != n_declared:
        warnings.warn(f"{path}: 'Frames: {n_declared}' (line {frames_line}) but "
                      f"{len(rows)} frame lines follow; keeping the {len(rows)} found",
                      UserWarning, stacklevel=2)
    if skip_frames >= len(rows):
        raise FileFormatError(f"skip_frames={skip_frames} leaves no frame of the "
                              f"{len(rows)} in the file", path=path, field="skip_frames")
    values = values[skip_frames:]
    keep = [j for j, jt in enumerate(joints) if end_sites or not jt.end_site]
    with np.errstate(invalid="ignore", over="ignore"):
        xyz = _forward_kinematics(joints, values)[:, keep] * scale
    xyz = sanitise_positions(np.ascontiguousarray(xyz), path, n_written=int(
        (~np.isfinite(values)).sum()))
    offsets = np.array([joints[j].offset for j in keep], dtype=np.float64) * scale
    if z_up:
        xyz = np.stack([xyz[..., 0], -xyz[..., 2], xyz[..., 1]], axis=-1)
        offsets = np.stack([offsets[:, 0], -offsets[:, 2], offsets[:, 1]], axis=-1)
    names: list[str] = []
    for j in keep:
        base = joints[j].name
        name, n = base, 1
        while name in names:
            n += 1
            name = f"{base}~{n}"
        names.append(name)
    name_of = dict(zip(keep, names, strict=True))
    metadata = {
        "source": str(path),
        "format": "bvh",
        "length_unit": scale,
        "z_up": bool(z_up),
        "frame_time": frame_time,
        "skip_frames": int(skip_frames),
        "parents": {name_of[j]: name_of.get(joints[j].parent) for j in keep},
        "offsets": {name_of[j]: offsets[k].copy() for k, j in enumerate(keep)},
        "channels": {name_of[j]: list(joints[j].channels) for j in keep
                     if not joints[j].end_site},
    }
    rate = _rate(ft_text, frame_time)
    return Motion(xyz, names, rate=rate, start_time=skip_frames / rate,
                  metadata=metadata, name=path.stem)

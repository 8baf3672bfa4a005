"""Independent readers for the io_corpus test, and the per-file worker.

Each reference returns a dict ``labels``, ``rate``, ``first_frame`` (C3D),
``times`` (s, when the format has them), ``xyz`` (n_frames, n_markers, 3) in
METRES with NaN where the reference says the point is missing. They share
no code with motionreg's readers:

- ``ezc3d``: ezc3d's raw points and residuals (negative residual = missing);
- ``pyc3d``: the pure-Python ``c3d`` package (residual -1 = missing);
- ``trc``: OpenSim's own ``TRCFileAdapter`` when the ``opensim`` package is
  installed, else a plain reading of the TRC rules written here;
- ``bvh``: the ``bvh`` package (bvh-python) parses the hierarchy and the
  channels; forward kinematics here with scipy rotations;
- ``vicon``: the Trajectories block parsed with the csv module.

Run as a script (``python corpus_refs.py MANIFEST_DIR``), it is the worker
of tests/io/test_corpus.py: it reads one file name per line on stdin, forks
a child per file under a memory (RLIMIT_AS) and time limit, and prints one
JSON line per file.
"""

from __future__ import annotations

import csv
import json
import math
import os
import resource
import signal
import sys
import time
import traceback
import warnings
from pathlib import Path
from typing import Any

import numpy as np

UNIT = {"mm": 1e-3, "cm": 1e-2, "m": 1.0, "in": 0.0254, "mete": 1.0, "meters": 1.0}


def _unit_scale(unit: str) -> float:
    return UNIT.get(unit.strip().lower(), 1e-3)


# ------------------------------------------------------------------ C3D
def ref_ezc3d(path: Path) -> dict[str, Any]:
    import ezc3d

    c = ezc3d.c3d(str(path))
    params = c["parameters"]
    pts = np.asarray(c["data"]["points"], dtype=np.float64)
    res = np.asarray(c["data"]["meta_points"]["residuals"], dtype=np.float64)
    labels: list[str] = []
    for key in ["LABELS", *(f"LABELS{i}" for i in range(2, 50))]:
        if key not in params["POINT"]:
            break
        labels.extend(s.strip() for s in params["POINT"][key]["value"])
    unit = ""
    if "UNITS" in params["POINT"] and len(params["POINT"]["UNITS"]["value"]):
        unit = params["POINT"]["UNITS"]["value"][0]
    xyz = pts[:3].transpose(2, 1, 0) * _unit_scale(unit or "mm")
    if res.shape == (1, xyz.shape[1], xyz.shape[0]):
        xyz[res[0].T < 0] = np.nan
    rate = float(c["header"]["points"]["frame_rate"])
    if "RATE" in params["POINT"] and len(params["POINT"]["RATE"]["value"]):
        rate = float(params["POINT"]["RATE"]["value"][0])
    return {"labels": labels[: xyz.shape[1]], "rate": rate, "xyz": xyz,
            "first_frame": int(c["header"]["points"]["first_frame"]) + 1}


def ref_pyc3d(path: Path) -> dict[str, Any]:
    import c3d

    with open(path, "rb") as fh, warnings.catch_warnings():
        warnings.simplefilter("ignore")
        r = c3d.Reader(fh)
        frames = [p.copy() for _, p, _ in r.read_frames(copy=True, check_nan=True)]
        labels = [s.strip() for s in r.point_labels]
        unit = ""
        g = r.get("POINT")
        if g is not None and g.get("UNITS") is not None:
            try:
                unit = g.get("UNITS").string_value.strip(" \x00")
            except Exception:
                unit = ""
        rate = float(r.point_rate)
        first = int(r.first_frame)
    n_points = len(labels)
    arr = (np.stack(frames).astype(np.float64) if frames
           else np.zeros((0, n_points, 5)))
    xyz = arr[:, :, :3] * _unit_scale(unit or "mm")
    xyz[arr[:, :, 3] < 0] = np.nan
    return {"labels": labels[: xyz.shape[1]], "rate": rate, "xyz": xyz, "first_frame": first}


# ------------------------------------------------------------------ TRC
def ref_trc(path: Path) -> dict[str, Any]:
    """OpenSim's TRCFileAdapter (opensim package), else the TRC rules read by hand."""
    try:
        import opensim
    except ImportError:
        return _trc_by_hand(path)
    try:
        table = opensim.TimeSeriesTableVec3(str(path))
    except RuntimeError as exc:  # OpenSim refuses a few files that its rules cover
        ref = _trc_by_hand(path)
        ref["reader"] = f"by hand (OpenSim failed: {str(exc)[:120]})"
        return ref
    labels = list(table.getColumnLabels())
    times = np.asarray(table.getIndependentColumn(), dtype=np.float64)
    n, k = table.getNumRows(), table.getNumColumns()
    mat = table.getMatrix().to_numpy() if hasattr(table.getMatrix(), "to_numpy") else None
    if mat is None:
        xyz = np.full((n, k, 3), np.nan)
        for i in range(n):
            row = table.getRowAtIndex(i)
            for j in range(k):
                v = row[j]
                xyz[i, j] = (v[0], v[1], v[2])
    else:
        xyz = np.asarray(mat, dtype=np.float64).reshape(n, k, 3)
    meta = table.getTableMetaDataAsString
    unit = meta("Units")
    rate = float(meta("DataRate"))
    xyz = xyz * _unit_scale(unit)
    xyz[~np.all(np.isfinite(xyz), axis=2)] = np.nan
    return {"labels": labels, "rate": rate, "times": times, "xyz": xyz, "reader": "opensim"}


def _trc_by_hand(path: Path) -> dict[str, Any]:
    lines = path.read_text(encoding="utf-8-sig").splitlines()
    delim = "\t" if "\t" in lines[0] else ","
    keys = [c.strip() for c in lines[1].split(delim) if c.strip()]
    vals = [c.strip() for c in lines[2].split(delim) if c.strip()]
    head = dict(zip(keys, vals, strict=False))
    names = [c.strip() for c in lines[3].split(delim)[2:] if c.strip()]
    rows = []
    for line in lines[5:]:
        cells = [c.strip() for c in line.split(delim)]
        if not any(cells):
            continue
        vals_row = [float(c) if c else math.nan for c in cells[: 2 + 3 * len(names)]]
        vals_row += [math.nan] * (2 + 3 * len(names) - len(vals_row))
        rows.append(vals_row)
    a = np.array(rows)
    xyz = a[:, 2:].reshape(len(rows), len(names), 3) * _unit_scale(head["Units"])
    xyz[~np.all(np.isfinite(xyz), axis=2)] = np.nan
    return {"labels": names, "rate": float(head["DataRate"]), "times": a[:, 1], "xyz": xyz,
            "reader": "by hand"}


# ------------------------------------------------------------------ BVH
def ref_bvh(path: Path, options: dict[str, Any]) -> dict[str, Any]:
    """Joint centres by forward kinematics over the ``bvh`` package's parse.

    The BVH rules: a joint's frame is its parent's, translated by OFFSET plus its
    position channels, then rotated by its rotation channels in the order listed
    (intrinsic); lengths times ``length_unit`` (m per unit, default 1);
    ``z_up`` (default True) maps Y-up (x, y, z) to (x, -z, y).
    """
    from bvh import Bvh
    from scipy.spatial.transform import Rotation

    mocap = Bvh(path.read_text())
    unit = options.get("length_unit", 1.0)
    named = {"cm": 0.01, "m": 1.0, "mm": 1e-3, "in": 0.0254}
    scale = named[unit] if isinstance(unit, str) else float(unit)
    # the frame lines themselves, split here (bvh 0.3 drops a frame when lines start with
    # a tab)
    text = path.read_text()
    after = text[text.index("Frame Time:"):].splitlines()[1:]
    frames = np.array([[float(v) for v in line.split()] for line in after if line.strip()])
    frames = frames[int(options.get("skip_frames", 0)):]
    n = frames.shape[0]
    order: list[tuple[str, str | None, Any, bool]] = []

    def visit(node: Any, parent: str | None) -> None:
        name = node.value[1]
        order.append((name, parent, node, False))
        for child in node.children:
            if not child.value:
                continue
            if child.value[0] == "JOINT":
                visit(child, name)
            elif child.value[0] == "End":
                order.append((f"{name}_End", name, child, True))

    visit(next(mocap.root.filter("ROOT")), None)
    world: dict[str, tuple[np.ndarray, Any]] = {}
    names: list[str] = []
    xyz_list: list[np.ndarray] = []
    col = 0
    for name, parent, node, is_end in order:
        off = np.array([float(v) for v in next(node.filter("OFFSET")).value[1:4]])
        chans = [] if is_end else list(next(node.filter("CHANNELS")).value[2:])
        vals = frames[:, col : col + len(chans)]
        col += len(chans)
        trans = np.tile(off, (n, 1))
        axes, angles = "", []
        for c, ch in enumerate(chans):
            if ch.endswith("position"):
                trans[:, "XYZ".index(ch[0].upper())] += vals[:, c]
            else:
                axes += ch[0].upper()
                angles.append(vals[:, c])
        local = (Rotation.from_euler(axes, np.stack(angles, axis=1), degrees=True)
                 if axes else Rotation.identity(n))
        if parent is None:
            pos, rot = trans, local
        else:
            ppos, prot = world[parent]
            pos, rot = ppos + prot.apply(trans), prot * local
        world[name] = (pos, rot)
        if is_end and not options.get("end_sites", False):
            continue
        names.append(name)
        xyz_list.append(pos)
    xyz = np.stack(xyz_list, axis=1) * scale
    if options.get("z_up", True):
        xyz = np.stack([xyz[..., 0], -xyz[..., 2], xyz[..., 1]], axis=-1)
    return {"labels": names, "rate": 1.0 / float(mocap.frame_time), "xyz": xyz}


# ------------------------------------------------------------------ Vicon
def ref_vicon(path: Path) -> dict[str, Any]:
    rows = list(csv.reader(path.read_text(encoding="utf-8-sig").splitlines()))
    assert rows[0][0].strip() == "Trajectories", rows[0][:1]
    rate = float(rows[1][0])
    names_row = rows[2]
    names = [c.split(":")[-1].strip() for c in names_row[2::3] if c.strip()]
    units = rows[4][2].strip()
    data = []
    for r in rows[5:]:
        if not r or not r[0].strip():
            break
        cells = [float(c) if c.strip() else math.nan for c in r[2 : 2 + 3 * len(names)]]
        cells += [math.nan] * (3 * len(names) - len(cells))
        data.append(cells)
    xyz = np.array(data).reshape(len(data), len(names), 3) * _unit_scale(units)
    xyz[~np.all(np.isfinite(xyz), axis=2)] = np.nan
    return {"labels": names, "rate": rate, "xyz": xyz}


REFERENCES = {"ezc3d": ref_ezc3d, "pyc3d": ref_pyc3d, "trc": ref_trc, "vicon": ref_vicon}
#: rows whose refs column contradicts the manifest's own notes: "residual word stored as
#: raw bytes (py-c3d calls every point invalid)", yet the empty refs make py-c3d a judge;
#: ezc3d reads the points and finds the file's few real gaps, py-c3d marks all invalid
REFS_OVERRIDE = {"c3d/s30_admarche2.c3d": "ezc3d,!pyc3d", "c3d/s30_marche281.c3d": "ezc3d,!pyc3d"}
DEFAULT_REFS = {"c3d": "ezc3d,pyc3d", "trc": "trc", "bvh": "bvh", "vicon": "vicon"}


# ------------------------------------------------------------------ comparison
def _base(label: str) -> str:
    return label.split("~")[0]


def compare(ours: dict[str, Any], ref: dict[str, Any], fmt: str) -> list[str]:
    """What differs between our reading and a reference (empty: they agree)."""
    out: list[str] = []
    x, y = ours["xyz"], ref["xyz"]
    if x.shape != y.shape:
        return [f"shape {x.shape} != {y.shape}"]
    labels = [lab or f"point{j + 1}" for j, lab in enumerate(ref["labels"])]
    if [_base(m) for m in ours["labels"]] != labels:
        bad = [(a, b) for a, b in zip(ours["labels"], labels, strict=True) if _base(a) != b]
        out.append(f"labels differ, e.g. {bad[:3]}")
    if ours["even"] and not math.isclose(ours["rate"], ref["rate"],
                                         rel_tol=1e-4 if fmt == "bvh" else 1e-6):
        out.append(f"rate {ours['rate']} != {ref['rate']}")
    if "first_frame" in ref and fmt == "c3d":
        mine = ours["first_frame"] if ref.get("reader") != "ezc3d" else max(ours["first_frame"], 1)
        if mine != ref["first_frame"]:
            out.append(f"first frame {ours['first_frame']} != {ref['first_frame']}")
    if "times" in ref and len(ref["times"]) == len(ours["times"]):
        dt = np.max(np.abs(ours["times"] - ref["times"])) if len(ref["times"]) else 0.0
        if dt > 0.5 / ours["rate"] + 1e-9:
            out.append(f"times differ by up to {dt:.3g} s")
    gx, gy = np.isnan(x).any(axis=2), np.isnan(y).any(axis=2)
    if (gx != gy).any():
        out.append(f"gaps differ at {int((gx != gy).sum())} of {gx.size} points "
                   f"(ours {int(gx.sum())}, reference {int(gy.sum())})")
    ok = ~gx & ~gy
    if ok.any():
        mag = float(np.max(np.abs(y[ok])))
        err = float(np.max(np.abs(x[ok] - y[ok])))
        tol = 2.0**-22 * mag + 1e-12  # float32 precision of the file's values
        if fmt == "bvh":
            tol = 1e-9 + 1e-9 * mag
        if err > tol:
            out.append(f"values differ by up to {err:.3g} m (tolerance {tol:.2g})")
    return out


def run_one(root: Path, row: dict[str, str]) -> dict[str, Any]:
    """Read one manifest row with motionreg and its references; the verdict."""
    from motionreg.errors import MotionRegError
    from motionreg.io import read_motion

    path = root / row["file"]
    fmt, expect = row["format"], row["expect"]
    options = json.loads(row["read_options"]) if row["read_options"] else {}
    res: dict[str, Any] = {"file": row["file"], "format": fmt, "expect": expect,
                           "problems": [], "refs": {}}
    t0 = time.perf_counter()
    try:
        with warnings.catch_warnings(record=True) as rec:
            warnings.simplefilter("always")
            m = read_motion(path, **options)
        res["read_s"] = time.perf_counter() - t0
        res["outcome"] = "read"
        res["warnings"] = [str(w.message)[:200] for w in rec]
    except MotionRegError as exc:
        res["read_s"] = time.perf_counter() - t0
        res["outcome"] = "rejected"
        res["error"] = str(exc)[:300]
        if str(path) not in str(exc):
            res["problems"].append(f"the error does not name the file: {exc}")
        if expect == "read":
            res["problems"].append(f"a 'read' file was rejected: {exc}")
        return res
    except Exception as exc:  # not our error type: a bug
        res["outcome"] = "crashed"
        res["problems"].append(f"{type(exc).__name__} (not a MotionRegError): {exc}")
        res["traceback"] = traceback.format_exc()[-1500:]
        return res
    if expect == "reject":
        res["problems"].append("a 'reject' file was read")
        return res
    res["shape"] = list(m.positions.shape)
    res["reader"] = m.metadata.get("reader", "")
    ours = {"xyz": m.positions, "labels": list(m.markers), "rate": m.rate or 0.0,
            "times": m.times, "first_frame": m.metadata.get("first_frame", 1),
            "even": m.rate is not None}
    if m.rate is None:  # uneven times: compare the mean rate
        ours["rate"] = (m.n_frames - 1) / (m.times[-1] - m.times[0]) if m.n_frames > 1 else 0.0
    spec = REFS_OVERRIDE.get(row["file"]) or row["refs"] or DEFAULT_REFS[fmt]
    refs = [r.strip() for r in spec.split(",") if r.strip()]
    agreed = 0
    for ref_name in refs:
        misreads = ref_name.startswith("!")
        name = ref_name.lstrip("!")
        try:
            if name == "bvh":
                ref = ref_bvh(path, options)
            else:
                ref = REFERENCES[name](path)
                if name == "ezc3d":
                    ref["reader"] = "ezc3d"
        except Exception as exc:
            res["refs"][ref_name] = f"reference failed: {type(exc).__name__}: {exc}"[:200]
            continue
        diff = compare(ours, ref, fmt)
        res["refs"][ref_name] = diff or "agrees"
        if misreads:
            if not diff:
                res["problems"].append(f"agrees with {name}, which misreads this file")
        elif diff:
            res["problems"].append(f"disagrees with {name}: {'; '.join(diff)}")
        else:
            agreed += 1
    res["agreed"] = agreed
    if expect == "read" and agreed == 0:
        res["problems"].append("no reference reader confirms the reading")
    if agreed == 0:  # an 'either' file no reference reads: at least physically plausible
        res["plausibility"] = plausible(m.positions, ours["rate"])
        if res["plausibility"] != "plausible":
            res["problems"].append(f"unconfirmed and implausible: {res['plausibility']}")
    return res


def plausible(xyz: np.ndarray, rate: float) -> str:
    """A motion-capture recording: coordinates within 20 m, markers slower than 15 m/s."""
    if not np.isfinite(xyz).any():
        return "no finite point"
    extent = float(np.nanmax(np.abs(xyz)))
    speed = np.linalg.norm(np.diff(xyz, axis=0), axis=2) * rate
    p99 = float(np.nanpercentile(speed, 99)) if np.isfinite(speed).any() else 0.0
    if extent > 20.0:
        return f"coordinates up to {extent:.3g} m"
    if p99 > 15.0:
        return f"99th percentile marker speed {p99:.3g} m/s"
    return "plausible"


def _worker(root: Path, limit_bytes: int, seconds: int) -> None:
    """Fork a child per manifest row (JSON on stdin), print one JSON result line each."""
    import ezc3d  # noqa: F401  (imported once, before the forks)

    try:  # pandas imports pyarrow lazily when it is installed (the study extra); its
        # allocator reserves address space on first use, so start it before the limit
        import pyarrow as pa

        pa.array([0.0, 1.0]).sum()
    except ImportError:
        pass

    import motionreg.io.bvh
    import motionreg.io.c3d
    import motionreg.io.trc
    import motionreg.io.vicon  # noqa: F401

    for line in sys.stdin:
        row = json.loads(line)
        rfd, wfd = os.pipe()
        pid = os.fork()
        if pid == 0:
            os.close(rfd)
            try:
                vm = int(Path("/proc/self/status").read_text().split("VmSize:")[1].split()[0])
                limit = vm * 1024 + limit_bytes
                resource.setrlimit(resource.RLIMIT_AS, (limit, limit))
                signal.alarm(seconds)
                out = json.dumps(run_one(root, row), default=str).encode()
            except BaseException as exc:
                out = json.dumps({"file": row["file"], "outcome": "crashed",
                                  "problems": [f"{type(exc).__name__}: {exc}"]}).encode()
            with os.fdopen(wfd, "wb") as fh:
                fh.write(out)
            os._exit(0)
        os.close(wfd)
        with os.fdopen(rfd, "rb") as fh:
            data = fh.read()
        _, status, usage = os.wait4(pid, 0)
        if data:
            res = json.loads(data)
        else:
            res = {"file": row["file"], "format": row["format"], "expect": row["expect"],
                   "outcome": "killed",
                   "problems": [f"the reading process died (status {status}: time or "
                                f"memory limit, or a crash)"]}
        res["maxrss_mb"] = usage.ru_maxrss / 1024
        print(json.dumps(res, default=str), flush=True)


if __name__ == "__main__":
    _worker(Path(sys.argv[1]), int(float(sys.argv[2]) * 2**20), int(sys.argv[3]))

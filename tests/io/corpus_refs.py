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
                unit = g.get("UNITS").string_value.strip()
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
    table = opensim.TimeSeriesTableVec3(str(path))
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
    """Joint positions by forward kinematics over the ``bvh`` package's parse."""
    from bvh import Bvh
    from scipy.spatial.transform import Rotation

    mocap = Bvh(path.read_text())
    unit = options.get("length_unit", "cm")
    scale = {"cm": 0.01, "m": 1.0, "mm": 1e-3, "in": 0.0254}.get(unit, None) \
        if isinstance(unit, str) else float(unit)
    frames = np.asarray(mocap.frames, dtype=np.float64)
    skip = int(options.get("skip_frames", 0))
    frames = frames[skip:]
    n = frames.shape[0]
    names: list[str] = []
    xyz_list: list[np.ndarray] = []
    col = 0
    order = []  # joints in file order (channels are in that order)

    def visit(node: Any, parent: str | None) -> None:
        kind = node.value[0] if node.value else ""
        if kind in ("ROOT", "JOINT"):
            order.append((node.value[1], parent, node))
            for child in node.filter("JOINT"):
                visit(child, node.value[1])
            for child in node.filter("End"):
                order.append((f"{node.value[1]}_end", node.value[1], child))

    for root in mocap.root.filter("ROOT"):
        visit(root, None)
    world: dict[str, tuple[np.ndarray, np.ndarray]] = {}
    for name, parent, node in order:
        off = np.array([float(v) for v in next(node.filter("OFFSET")).value[1:4]])
        chans = next(node.filter("CHANNELS")).value[2:] if list(node.filter("CHANNELS")) \
            else []
        vals = frames[:, col : col + len(chans)]
        col += len(chans)
        trans = np.tile(off, (n, 1))
        rot_axes = ""
        rot_vals = []
        for c, ch in enumerate(chans):
            if ch.endswith("position"):
                trans[:, "XYZ".index(ch[0])] = vals[:, c] + off["XYZ".index(ch[0])] * 0 \
                    if False else vals[:, c]
            elif ch.endswith("rotation"):
                rot_axes += ch[0].upper()
                rot_vals.append(vals[:, c])
        if any(ch.endswith("position") for ch in chans) and parent is not None:
            trans = trans + 0.0  # joint with position channels: the values replace the offset
        local = (Rotation.from_euler(rot_axes, np.stack(rot_vals, axis=1), degrees=True)
                 if rot_axes else Rotation.identity(n))
        if parent is None:
            pos, rot = trans, local
        else:
            ppos, prot = world[parent]
            pos, rot = ppos + prot.apply(trans), prot * local
        world[name] = (pos, rot)
        if name.endswith("_end") and not options.get("end_sites", False):
            continue
        names.append(name)
        xyz_list.append(pos)
    xyz = np.stack(xyz_list, axis=1) * scale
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

"""The dataset folder convention: ``subjects.csv``, ``trials.csv`` and motion files.

Layout::

    mydata/
      subjects.csv     subject,stature_m,age,sex,...      (one row per subject)
      trials.csv       trial,subject,file,phase,...       (one row per motion)
      motions/...      the files named in trials.csv (any supported format)

- ``subjects.csv`` must have a ``subject`` column (unique). Other columns are
  free; by convention ``stature_m`` (metres), ``age`` (years), ``sex``
  (``F``/``M``), ``weight_kg``.
- ``trials.csv`` must have ``trial`` (unique), ``subject`` (present in
  ``subjects.csv``) and ``file`` (path relative to the folder). An optional
  ``format`` column overrides the format guessed from the extension. Other
  columns (``phase``, ``task``, ``target_x``, ...) become trial predictors.
- Motion files are read with :func:`motionreg.read_motion`; lengths in
  metres after reading, whatever the file's unit.
"""

from __future__ import annotations

import io as _io
import os
from pathlib import Path
from typing import Any

import pandas as pd

from .._progress import track
from ..errors import DatasetError, FileFormatError
from ..io import FORMATS, atomic_path, read_motion, write_motion
from ..motion import Motion, MotionDataset

__all__ = ["load_dataset", "save_dataset"]


def _read_table(path: Path, required: tuple[str, ...]) -> pd.DataFrame:
    if not path.exists():
        raise DatasetError(f"missing table {path.name} (expected columns {list(required)})",
                           path=path)
    try:
        table = pd.read_csv(path, dtype={c: str for c in ("subject", "trial", "file")})
    except (pd.errors.ParserError, UnicodeDecodeError, pd.errors.EmptyDataError) as exc:
        raise DatasetError(f"cannot parse CSV table: {exc}", path=path) from None
    missing = [c for c in required if c not in table.columns]
    if missing:
        raise DatasetError(
            f"missing column(s) {missing}; expected at least {list(required)}, "
            f"found {list(table.columns)}",
            path=path,
            line=1,
        )
    return table


def load_dataset(
    path: str | os.PathLike[str], *, progress: bool = True, **read_options: Any
) -> MotionDataset:
    """Read a dataset folder (see the module docstring for the layout).

    Parameters
    ----------
    path : path-like
        The folder holding ``subjects.csv`` and ``trials.csv``.
    progress : bool, default True
        Show a progress bar while reading motion files.
    **read_options
        Passed to :func:`motionreg.read_motion` for every file.

    Raises
    ------
    DatasetError
        A missing table or column, a duplicated identifier, a trial whose
        subject is not in ``subjects.csv`` (naming the line of trials.csv).
    FileFormatError
        A motion file that cannot be read (naming the file).
    """
    root = Path(path)
    if not root.is_dir():
        raise DatasetError("expected a dataset folder", path=root)
    subjects = _read_table(root / "subjects.csv", ("subject",))
    trials = _read_table(root / "trials.csv", ("trial", "subject", "file"))
    known = set(subjects["subject"].astype(str))
    for i, s in enumerate(trials["subject"].astype(str)):
        if s not in known:
            raise DatasetError(
                f"trial {trials['trial'].iloc[i]!r} refers to subject {s!r}, "
                f"which is not in subjects.csv (subjects: {sorted(known)[:20]})",
                path=root / "trials.csv",
                line=i + 2,
                field="subject",
            )
    motions: list[Motion] = []
    fmt_col = trials["format"] if "format" in trials.columns else None
    for i in track(range(len(trials)), "Loading motions", enabled=progress):
        rel = str(trials["file"].iloc[i])
        file = root / rel
        fmt = None if fmt_col is None or pd.isna(fmt_col.iloc[i]) else str(fmt_col.iloc[i])
        if not file.exists():
            raise DatasetError(
                f"motion file {rel!r} named in trials.csv does not exist",
                path=root / "trials.csv",
                line=i + 2,
                field="file",
            )
        motion = read_motion(file, format=fmt, **read_options)
        motion.name = str(trials["trial"].iloc[i])
        motions.append(motion)
    trials = trials.drop(columns=[c for c in ("file", "format") if c in trials.columns])
    return MotionDataset(motions, trials, subjects)


def save_dataset(
    dataset: MotionDataset,
    path: str | os.PathLike[str],
    *,
    format: str = "csv",
    progress: bool = True,
    **write_options: Any,
) -> Path:
    """Write ``dataset`` as a dataset folder readable by :func:`load_dataset`.

    Motion files go to ``motions/<trial>.<ext>``; each file and each table
    is written atomically. Returns the folder path.
    """
    if format not in FORMATS or not FORMATS[format].writable:
        raise FileFormatError(
            f"cannot write motions as {format!r}; writable formats: "
            f"{sorted(n for n, f in FORMATS.items() if f.writable)}"
        )
    root = Path(path)
    (root / "motions").mkdir(parents=True, exist_ok=True)
    ext = FORMATS[format].extensions[0]
    files: list[str] = []
    for i in track(range(len(dataset)), "Writing motions", enabled=progress):
        trial = str(dataset.trials["trial"].iloc[i])
        safe = "".join(ch if ch.isalnum() or ch in "-_." else "_" for ch in trial)
        rel = f"motions/{safe}{ext}"
        write_motion(dataset.motions[i], root / rel, format=format, **write_options)
        files.append(rel)
    trials = dataset.trials.copy()
    trials["file"] = files
    if format in ("vicon", "csv"):
        trials["format"] = format
    for name, table in (("subjects.csv", dataset.subjects), ("trials.csv", trials)):
        buf = _io.StringIO()
        table.to_csv(buf, index=False)
        with atomic_path(root / name) as tmp:
            tmp.write_text(buf.getvalue(), encoding="utf-8")
    return root

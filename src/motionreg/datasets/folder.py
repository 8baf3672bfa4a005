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
import shutil
import tempfile
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from .._progress import track
from ..errors import DatasetError, FileFormatError, WriteError
from ..io import FORMATS, atomic_path, read_motion, write_motion
from ..motion import Motion, MotionDataset

__all__ = ["load_dataset", "save_dataset"]

_LAYOUT = {"subjects.csv", "trials.csv", "motions"}
#: The stamp save_dataset leaves in each folder it writes: a folder holding it may be
#: replaced by a later save_dataset (a re-run of ``motionreg synth``); any other
#: dataset folder only with ``overwrite=True``.
STAMP = ".motionreg-dataset"


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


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
    if len(table) == 0:
        raise DatasetError(f"the table has no rows (only the header {list(table.columns)})",
                           path=path, line=2)
    key = required[0]
    ids = table[key]
    if ids.isna().any():
        i = int(np.flatnonzero(ids.isna().to_numpy())[0])
        raise DatasetError(f"row {i + 1} has no {key}", path=path, line=i + 2, field=key)
    dup = ids.duplicated().to_numpy()
    if dup.any():
        i = int(np.flatnonzero(dup)[0])
        first = int(np.flatnonzero((ids == ids.iloc[i]).to_numpy())[0])
        raise DatasetError(f"{key} {ids.iloc[i]!r} is listed twice (lines {first + 2} and "
                           f"{i + 2}); each {key} must be unique", path=path, line=i + 2,
                           field=key)
    _check_columns(table, path, key, skip=("subject", "trial", "file", "format"))
    return table


def _check_columns(table: pd.DataFrame, path: Path, key: str, skip: tuple[str, ...]) -> None:
    """A column that is mostly numbers must be all numbers; subjects need every value."""
    for col in table.columns:
        if col in skip:
            continue
        values = table[col]
        if values.dtype.kind in "biuf":
            if key == "subject" and values.isna().any():
                i = int(np.flatnonzero(values.isna().to_numpy())[0])
                raise DatasetError(f"subject {table[key].iloc[i]!r} has no value in numeric "
                                   f"column {col!r} (row {i + 1})", path=path, line=i + 2,
                                   field=str(col))
            continue
        present = values.notna().to_numpy()
        num = pd.to_numeric(values, errors="coerce")
        numeric = num.notna().to_numpy()
        if numeric.sum() > 0.5 * present.sum() and (present & ~numeric).any():
            i = int(np.flatnonzero(present & ~numeric)[0])
            raise DatasetError(f"column {col!r} holds numbers but row {i + 1} ({key} "
                               f"{table[key].iloc[i]!r}) holds {values.iloc[i]!r}; expected a "
                               "number", path=path, line=i + 2, field=str(col))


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

    Examples
    --------
    A dataset written to a folder and read back: the tables and the motions survive
    (subject columns are joined onto each trial by :meth:`MotionDataset.table`):

    >>> import tempfile
    >>> from pathlib import Path
    >>> import numpy as np
    >>> import pandas as pd
    >>> from motionreg import Motion, MotionDataset
    >>> from motionreg.datasets import load_dataset, save_dataset
    >>> motions = [Motion(np.full((4, 1, 3), k / 10), ["FTP"], rate=100.0) for k in range(2)]
    >>> trials = pd.DataFrame({"trial": ["t1", "t2"], "subject": ["s1", "s2"],
    ...                        "phase": ["reach", "return"]})
    >>> subjects = pd.DataFrame({"subject": ["s1", "s2"], "stature_m": [1.62, 1.80]})
    >>> folder = tempfile.TemporaryDirectory()
    >>> path = save_dataset(MotionDataset(motions, trials, subjects), Path(folder.name) / "lifts",
    ...                     progress=False)
    >>> ds = load_dataset(path, progress=False)
    >>> len(ds), ds.table()[["trial", "phase", "stature_m"]].values.tolist()
    (2, [['t1', 'reach', 1.62], ['t2', 'return', 1.8]])
    >>> ds.motions[1].allclose(motions[1])
    True
    >>> folder.cleanup()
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
    inside = root.resolve()
    for i in track(range(len(trials)), "Loading motions", enabled=progress):
        rel = str(trials["file"].iloc[i])
        file = root / rel
        if pd.isna(trials["file"].iloc[i]) or os.path.isabs(rel) or (
                inside not in file.resolve().parents):
            raise DatasetError(
                f"motion file {rel!r} is not a path inside the dataset folder; trials.csv "
                "may only name files under the folder (relative paths, no '..')",
                path=root / "trials.csv", line=i + 2, field="file")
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


def check_dataset_target(path: str | os.PathLike[str], *, overwrite: bool = False) -> Path:
    """Check that :func:`save_dataset` may write the folder ``path`` (before long work).

    Returns
    -------
    Path
        ``path``.

    Raises
    ------
    WriteError
        As :func:`save_dataset`.

    Examples
    --------
    Checked before hours of work: a folder that is not a dataset folder written by
    motionreg is never replaced:

    >>> import tempfile
    >>> from pathlib import Path
    >>> from motionreg.datasets.folder import check_dataset_target
    >>> folder = tempfile.TemporaryDirectory()
    >>> check_dataset_target(Path(folder.name) / "new").name
    'new'
    >>> _ = (Path(folder.name) / "notes.txt").write_text("mine")
    >>> check_dataset_target(folder.name)
    Traceback (most recent call last):
        ...
    motionreg.errors.WriteError: ... holds files that are not part of a dataset folder
    (['notes.txt']); refusing to replace it; choose a new or empty folder
    >>> folder.cleanup()
    """
    root = Path(path)
    parent = root.parent
    if not parent.is_dir():
        raise WriteError(f"cannot write the dataset {root}: the folder {parent} does not exist")
    if root.exists():
        if not root.is_dir():
            raise WriteError(f"cannot write the dataset {root}: it is a file")
        names = [p.name for p in root.iterdir()]
        extra = sorted(n for n in names if n not in _LAYOUT and n != STAMP)
        if extra:
            raise WriteError(f"{root} holds files that are not part of a dataset folder "
                             f"({extra[:5]}); refusing to replace it; choose a new or empty "
                             "folder")
        if names and STAMP not in names and not overwrite:
            raise WriteError(f"{root} holds a dataset that motionreg did not write; refusing "
                             "to replace it; choose a new or empty folder, or pass "
                             "overwrite=True (motionreg synth --force)")
    return root


def save_dataset(
    dataset: MotionDataset,
    path: str | os.PathLike[str],
    *,
    format: str = "csv",
    progress: bool = True,
    overwrite: bool = False,
    **write_options: Any,
) -> Path:
    """Write ``dataset`` as a dataset folder readable by :func:`load_dataset`.

    Motion files go to ``motions/<trial>.<ext>``. All or nothing: the new
    folder is built beside ``path`` (a hidden ``.<name>.new-*`` folder) and
    swapped in only when every file is written, so an interrupted run leaves
    the old folder as it was and a finished one leaves no stale file of an
    earlier run. An existing ``path`` must hold nothing but a dataset folder's
    files (``subjects.csv``, ``trials.csv``, ``motions/``), and is replaced only
    if an earlier ``save_dataset`` wrote it (its :data:`STAMP` file) or with
    ``overwrite=True``: a dataset of real recordings is never replaced by
    accident. Returns the folder.

    Raises
    ------
    WriteError
        The parent folder is missing, ``path`` holds other files, or a dataset
        folder that motionreg did not write (without ``overwrite``).
    DatasetError
        Two trials whose names map to the same file.

    Examples
    --------
    The written folder, with the motions in the chosen format:

    >>> import tempfile
    >>> from pathlib import Path
    >>> import numpy as np
    >>> import pandas as pd
    >>> from motionreg import Motion, MotionDataset
    >>> from motionreg.datasets import save_dataset
    >>> ds = MotionDataset([Motion(np.zeros((4, 1, 3)), ["FTP"], rate=100.0)],
    ...                    pd.DataFrame({"trial": ["t1"], "subject": ["s1"]}))
    >>> folder = tempfile.TemporaryDirectory()
    >>> path = save_dataset(ds, Path(folder.name) / "lifts", format="trc", progress=False)
    >>> sorted(str(p.relative_to(path)) for p in path.rglob("*") if not p.name.startswith("."))
    ['motions', 'motions/t1.trc', 'subjects.csv', 'trials.csv']
    >>> print((path / "trials.csv").read_text().strip())
    trial,subject,file
    t1,s1,motions/t1.trc
    >>> folder.cleanup()
    """
    if format not in FORMATS or not FORMATS[format].writable:
        raise FileFormatError(
            f"cannot write motions as {format!r}; writable formats: "
            f"{sorted(n for n, f in FORMATS.items() if f.writable)}"
        )
    root = check_dataset_target(path, overwrite=overwrite)
    parent = root.parent
    ext = FORMATS[format].extensions[0]
    files: list[str] = []
    seen: dict[str, str] = {}
    for i in range(len(dataset)):
        trial = str(dataset.trials["trial"].iloc[i])
        safe = "".join(ch if ch.isalnum() or ch in "-_." else "_" for ch in trial).lstrip(".")
        if not safe or safe.lower() in seen:
            raise DatasetError(f"trials {seen.get(safe.lower(), '')!r} and {trial!r} would be "
                               f"written to the same file motions/{safe}{ext}")
        seen[safe.lower()] = trial
        files.append(f"motions/{safe}{ext}")
    # build the new folder beside the old one, then swap: all or nothing
    build = Path(tempfile.mkdtemp(prefix=f".{root.name}.new-", dir=parent))
    try:
        (build / "motions").mkdir()
        for i in track(range(len(dataset)), "Writing motions", enabled=progress):
            write_motion(dataset.motions[i], build / files[i], format=format, **write_options)
        (build / STAMP).write_text("written by motionreg.save_dataset; a later save_dataset "
                                   "may replace this folder\n", encoding="utf-8")
        trials = dataset.trials.copy()
        trials["file"] = files
        if format in ("vicon", "csv"):
            trials["format"] = format
        for name, table in (("subjects.csv", dataset.subjects), ("trials.csv", trials)):
            buf = _io.StringIO()
            table.to_csv(buf, index=False)
            with atomic_path(build / name) as tmp:
                tmp.write_text(buf.getvalue(), encoding="utf-8")
        os.chmod(build, 0o777 & ~_umask())
        if root.exists():
            old = Path(tempfile.mkdtemp(prefix=f".{root.name}.old-", dir=parent))
            os.rename(root, old / root.name)
            try:
                os.rename(build, root)
            except BaseException:
                os.rename(old / root.name, root)
                raise
            shutil.rmtree(old, ignore_errors=True)
        else:
            os.rename(build, root)
    except BaseException:
        shutil.rmtree(build, ignore_errors=True)
        raise
    return root

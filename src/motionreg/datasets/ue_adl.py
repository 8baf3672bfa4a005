"""Loader of the UE-ADL seated-reach database (Huang, SFSU 2021; MIT licence).

Layout of the folder (any number of subjects)::

    participants.csv              Participant, Age, Gender, Height (m), Weight (kg),
                                  HandednessScore, LUA, LLA, RUA, RLA (mm), ...
    ADL001/ADL001_static.csv      static calibration trial (Vicon Trajectories CSV)
    ADL001/ADL001FR1.csv          reach: task F(orward) or A(cross), hand L or R,
    ...                           repetition 1-5

Each reach becomes one :class:`~motionreg.Motion` whose markers are the
joint centres of **both** upper-limb chains, in this order::

    STRN, RSJC, REJC, RWJC, RFTP, LSJC, LEJC, LWJC, LFTP

Derivation of the joint centres (``x`` is ``L`` or ``R``)
---------------------------------------------------------
The anatomical markers (xGTH, xLEP, xMEP, xSPR, xSPU) exist only in the
static trial (they are empty in every reach). Their mean static positions
are carried into each frame of a reach by the rigid transform of a marker
cluster (Kabsch / SVD, :func:`motionreg.preprocess.carry_landmarks`; frames
where fewer than 3 of a cluster's 4 markers are seen give NaN, then filled
like any gap):

- ``STRN``: the sternum marker, as recorded.
- ``xSJC`` (shoulder), ``shoulder_centre="marker"`` (default): the
  greater-tuberosity marker xGTH carried by the shoulder cluster xSHO1-4
  (default ``shoulder_cluster="shoulder"``),
  optionally moved medially by ``shoulder_offset`` metres (default 0: no
  offset) along the static-trial line from xGTH to the other side's GTH.
  The glenohumeral centre is fixed relative to the scapula, which the
  shoulder cluster follows, whereas a point carried by the upper-arm
  cluster would turn with the humerus about that centre. On the real data
  (239 reaches) the default gives a within-motion SD of SJC-EJC of 2.3 mm
  (right) and 3.0 mm (left), median over subjects; a 3 cm medial offset
  roughly doubles it (4.8, 5.0 mm), and ``shoulder_cluster="upper_arm"``
  makes SJC-EJC exactly rigid but raises the SD of STRN-SJC from 2.2-2.9
  to 3.6-4.4 mm.
  With ``shoulder_centre="functional"`` the shoulder point is instead the
  glenohumeral centre of rotation of the upper-arm cluster relative to the
  shoulder cluster (SCoRE, Ehrig et al. 2006, J Biomech 39:2798: the point
  fixed in both clusters, least squares over every frame of the subject's
  reach files in the folder, each side on its own), expressed in the static
  trial and carried like xGTH. The ISB recommendation (Wu et al. 2005)
  asks for a glenohumeral centre estimated by regression or functionally;
  xGTH is a skin marker on the humeral head's lateral surface. On the real
  data the functional centre lies 3.3-9.9 cm (median 5.2) from xGTH, mostly
  inferior (median 3.8 cm), also posterior (2.3) and medial (1.8)
  (``python examples/ue_adl_angles.py --centres``). The within-reach SD
  of SJC-EJC falls from 2.3/3.0 mm (right/left, median over subjects) to
  0.7/0.6 mm. The centre depends on
  which reaches the folder holds, so a folder with fewer reach files gives
  slightly different centres.
- ``xEJC`` (elbow): midpoint of the epicondyles xLEP and xMEP carried by the
  **upper-arm** cluster xUAR1-4 (default ``elbow_cluster="upper_arm"``).
  The epicondyles are humeral landmarks, so the upper-arm cluster is their
  own segment; the forearm cluster turns with pronation-supination about an
  axis that misses the epicondyles, which moves the carried elbow (on the
  real data ``"forearm"`` raises the within-motion SD of SJC-EJC from
  2.3-3.0 to 4.2-6.6 mm, while making EJC-WJC exactly rigid). ``"forearm"`` and
  ``"mean"`` (average of both estimates) are available.
- ``xWJC`` (wrist): midpoint of the styloids xSPR and xSPU carried by the
  forearm cluster xLAR1-4 (the styloids are forearm landmarks).
- ``xFTP``: the fingertip marker, as recorded.

Processing of each reach
------------------------
1. Read (:mod:`motionreg.io.vicon`, metres).
2. Onset and offset from the moving hand's fingertip speed at ``threshold``
   (3 %) of its peak (:func:`motionreg.preprocess.motion_bounds`); frames
   outside are dropped and the times restart at 0 at onset (100 Hz kept).
3. Joint centres as above.
4. Heading (``heading="static"``, the default): every position of a subject
   is turned about the vertical (lab ``z``, through the lab origin) so that
   the static trial's line from the left to the right greater-tuberosity
   marker points along ``+x``: the subject faces ``+y``, the ``forward`` of
   the ``upper-limb`` body, whatever way they sat in the lab. On the real
   data eleven subjects sat within 5.2 degrees of that heading and ADL009
   at 176.2 degrees (facing lab ``-y``); in the lab frame their reaches,
   starts and targets are those of a person turned round, which the
   regression on start and target coordinates and the body's forward axis
   cannot know. ``heading="lab"`` keeps the lab frame. The angle is in each
   motion's ``metadata["heading_deg"]`` (the static line's angle from lab
   ``+x``, before turning). Turning changes no distance, speed or angle
   between segments.
5. Gaps up to ``max_gap`` seconds are filled by cubic splines; a reach with
   a longer gap (or no rest before/after its movement) is dropped, with its
   reason logged on the ``"motionreg.datasets.ue_adl"`` logger and returned
   when ``return_dropped=True``.

Tables
------
Trials: ``trial`` (e.g. ``"ADL001FR1"``), ``subject``, ``task``
(``"forward"``/``"across"``), ``hand`` (``"L"``/``"R"``), ``limb`` (the
moving arm, the same as ``hand``: :class:`~motionreg.model.MotionModel` keys
nominal segment lengths by subject and limb, so the two arms of a person keep
their own lengths), ``repetition``,
``start_x/y/z`` and ``target_x/y/z`` (the moving fingertip at onset and
offset, m), ``anchor_x/y/z`` (sternum at onset, m), ``duration_s``; ``duration_s`` and
``repetition`` are declared post hoc (:data:`POSTHOC_COLUMNS`: a model formula
naming one is refused, since neither is known before a reach).
Subjects: ``subject``, ``stature_m``, ``age``, ``sex`` (``"F"``/``"M"``),
``weight_kg``, ``handedness_score``, ``upper_arm_length_L_m``,
``forearm_length_L_m``, ``upper_arm_length_R_m``, ``forearm_length_R_m``.
"""

from __future__ import annotations

import logging
import os
import re
from collections.abc import Sequence
from pathlib import Path
from typing import Any, Literal, overload

import numpy as np
import pandas as pd

from .._progress import track
from ..errors import DatasetError, InsufficientDataError, SpecError
from ..io import vicon
from ..motion import Motion, MotionDataset
from ..preprocess import (
    DEFAULT_MAX_GAP_S,
    carry_landmarks,
    fill_gaps,
    joint_centre,
    kabsch,
    motion_bounds,
    static_reference,
)

__all__ = [
    "ARM_LINKS", "ARM_MARKERS", "JOINT_CENTRES", "POSTHOC_COLUMNS", "calibrated_static_lengths",
    "lengths_by_motion",
    "load_ue_adl", "moving_arm", "static_lengths",
]

logger = logging.getLogger("motionreg.datasets.ue_adl")

#: Marker names of every loaded motion, in order.
JOINT_CENTRES: tuple[str, ...] = (
    "STRN", "RSJC", "REJC", "RWJC", "RFTP", "LSJC", "LEJC", "LWJC", "LFTP",
)

#: Trial columns not known before a reach (formulas naming them are refused): its
#: measured duration and its place in the recording session.
POSTHOC_COLUMNS: tuple[str, ...] = ("duration_s", "repetition")

_TASKS = {"F": "forward", "A": "across"}
_PARTICIPANT_COLUMNS = {
    "Participant": "subject",
    "Height": "stature_m",
    "Age": "age",
    "Gender": "sex",
    "Weight": "weight_kg",
    "HandednessScore": "handedness_score",
}
_LENGTH_COLUMNS = {
    "LUA": "upper_arm_length_L_m",
    "LLA": "forearm_length_L_m",
    "RUA": "upper_arm_length_R_m",
    "RLA": "forearm_length_R_m",
}


def _cluster(side: str, segment: str) -> list[str]:
    return [f"{side}{segment}{i}" for i in range(1, 5)]


def _read_participants(path: Path) -> pd.DataFrame:
    file = path / "participants.csv"
    if not file.exists():
        raise DatasetError("the UE-ADL folder has no participants.csv", path=path)
    raw = pd.read_csv(file, encoding="utf-8-sig", skipinitialspace=True)
    raw.columns = [str(c).strip() for c in raw.columns]
    need = [*_PARTICIPANT_COLUMNS, *_LENGTH_COLUMNS]
    missing = [c for c in need if c not in raw.columns]
    if missing:
        raise DatasetError(
            f"participants.csv lacks columns {missing}; it has {list(raw.columns)}",
            path=file, line=1,
        )
    table = raw[list(_PARTICIPANT_COLUMNS)].rename(columns=_PARTICIPANT_COLUMNS)
    table["subject"] = table["subject"].astype(str).str.strip()
    table["sex"] = table["sex"].astype(str).str.strip().str.upper()
    bad_sex = table.loc[~table["sex"].isin(["F", "M"]), "subject"].tolist()
    if bad_sex:
        raise DatasetError(
            f"Gender must be F or M; subjects {bad_sex} have something else", path=file,
            field="Gender",
        )
    for col in ("stature_m", "age", "weight_kg", "handedness_score"):
        table[col] = pd.to_numeric(table[col], errors="raise").astype(np.float64)
    for src, dst in _LENGTH_COLUMNS.items():
        table[dst] = pd.to_numeric(raw[src], errors="raise").astype(np.float64) / 1000.0
    return table


def _subject_folders(path: Path) -> list[tuple[str, Path]]:
    out = []
    for d in sorted(p for p in path.iterdir() if p.is_dir()):
        pattern = re.compile(rf"^{re.escape(d.name)}(_static|[FA][LR][1-9][0-9]*)\.csv$")
        if any(pattern.match(f.name) for f in d.iterdir()):
            out.append((d.name, d))
    return out


def _chosen_folders(root: Path, subjects: Sequence[str] | None,
                    example: str) -> list[tuple[str, Path]]:
    """The subject folders of ``root``, only ``subjects`` when given (each must exist)."""
    folders = _subject_folders(root)
    if subjects is not None:
        wanted = [str(s) for s in subjects]
        unknown = sorted(set(wanted) - {name for name, _ in folders})
        if unknown:
            raise DatasetError(f"no subject folders for {unknown}", path=root)
        folders = [(n, d) for n, d in folders if n in wanted]
    if not folders:
        raise DatasetError(f"no subject folders (e.g. {example}) found", path=root)
    return folders


def _reach_files(subject: str, folder: Path) -> list[tuple[Path, str, str, int]]:
    pattern = re.compile(rf"^{re.escape(subject)}(?P<task>[FA])(?P<hand>[LR])(?P<rep>[1-9][0-9]*)"
                         r"\.csv$")
    found = []
    for f in folder.iterdir():
        m = pattern.match(f.name)
        if m:
            found.append((f, _TASKS[m["task"]], m["hand"], int(m["rep"])))
    order = {"forward": 0, "across": 1}
    found.sort(key=lambda x: (order[x[1]], x[2], x[3]))
    return found


def _functional_centre(static: Motion, reaches: Sequence[Motion], proximal: list[str],
                       distal: list[str]) -> np.ndarray | None:
    """Centre of rotation of ``distal`` relative to ``proximal`` in the static trial's frame.

    SCoRE (Ehrig et al. 2006): with ``x = R t_static + t`` per cluster and frame,
    solve ``R_p c_p + t_p = R_d c_d + t_d`` for ``c_p, c_d`` (metres, static-trial
    coordinates) by least squares over every frame where both clusters are seen;
    returns ``c_p``, or None with fewer than 50 such frames or a rank-deficient system.
    """
    ref_p, ref_d = static_reference(static, proximal), static_reference(static, distal)
    rows, rhs = [], []
    for m in reaches:
        rp, tp = kabsch(ref_p, m.positions[:, m.indices(proximal)])
        rd, td = kabsch(ref_d, m.positions[:, m.indices(distal)])
        ok = np.isfinite(rp).all(axis=(1, 2)) & np.isfinite(rd).all(axis=(1, 2))
        rows.append(np.concatenate([rp[ok], -rd[ok]], axis=2).reshape(-1, 6))
        rhs.append((td[ok] - tp[ok]).reshape(-1))
    a, b = np.concatenate(rows), np.concatenate(rhs)
    if len(a) < 150:
        return None
    sol, _, rank, sv = np.linalg.lstsq(a, b, rcond=None)
    if rank < 6 or sv[-1] < 1e-3 * sv[0]:
        return None
    return np.asarray(sol[:3])


class _Static:
    """Reference positions of one subject's static trial."""

    def __init__(
        self, static: Motion, shoulder_offset: float, elbow_cluster: str, shoulder_cluster: str,
        reaches: Sequence[Motion] = (),
    ) -> None:
        """``reaches`` (the subject's raw reach recordings) give a functional shoulder centre."""
        self.source = static.metadata.get("source")
        self.refs: dict[str, tuple[list[str], np.ndarray, np.ndarray]] = {}
        self.shoulder_centre: dict[str, str] = {}
        # heading: the static left-to-right GTH line's angle from lab +x, about lab z
        line = np.diff(static_reference(static, ["LGTH", "RGTH"]), axis=0)[0]
        if not np.all(np.isfinite(line)) or np.hypot(line[0], line[1]) < 0.1:
            raise DatasetError("expected the left and right greater-tuberosity markers (LGTH, "
                               "RGTH) at least 10 cm apart in the static trial, to find the "
                               f"subject's heading; found {line.round(3).tolist()} m",
                               path=self.source)
        angle = float(np.arctan2(line[1], line[0]))
        self.heading_deg = float(np.degrees(angle))
        c, s_ = np.cos(-angle), np.sin(-angle)
        #: rotation about lab z turning the shoulder line onto +x (subject faces +y)
        self.turn = np.array([[c, -s_, 0.0], [s_, c, 0.0], [0.0, 0.0, 1.0]])
        for side in "RL":
            other = "L" if side == "R" else "R"
            sho, uar, lar = (_cluster(side, s) for s in ("SHO", "UAR", "LAR"))
            gth = static_reference(static, [f"{side}GTH", f"{other}GTH"])
            medial = gth[1] - gth[0]
            centre = gth[0]
            self.shoulder_centre[side] = "marker"
            if reaches:
                found = _functional_centre(static, reaches, sho, uar)
                if found is None:
                    logger.warning("%s: too little shoulder motion for a functional %s shoulder "
                                   "centre; using the %sGTH marker", self.source, side, side)
                else:
                    centre = found
                    self.shoulder_centre[side] = "functional"
            sjc = centre + shoulder_offset * medial / np.linalg.norm(medial)
            carrier = sho if shoulder_cluster == "shoulder" else uar
            self.refs[f"{side}SJC"] = (
                carrier, static_reference(static, carrier), np.stack([sjc, sjc]),
            )
            epi = [f"{side}LEP", f"{side}MEP"]
            sty = [f"{side}SPR", f"{side}SPU"]
            if elbow_cluster in ("upper_arm", "mean"):
                self.refs[f"{side}EJC:upper_arm"] = (
                    uar, static_reference(static, uar), static_reference(static, epi),
                )
            if elbow_cluster in ("forearm", "mean"):
                self.refs[f"{side}EJC:forearm"] = (
                    lar, static_reference(static, lar), static_reference(static, epi),
                )
            self.refs[f"{side}WJC"] = (
                lar, static_reference(static, lar), static_reference(static, sty),
            )

    def carry(self, motion: Motion) -> dict[str, np.ndarray]:
        """Every landmark pair in the frames of ``motion``, each shape (n_frames, 2, 3).

        All clusters go through one vectorised Kabsch call.
        """
        keys = list(self.refs)
        idx = np.array([motion.indices(self.refs[k][0]) for k in keys])  # (n_keys, 4)
        refs = np.stack([self.refs[k][1] for k in keys])  # (n_keys, 4, 3)
        land = np.stack([self.refs[k][2] for k in keys])  # (n_keys, 2, 3)
        carried = carry_landmarks(refs, land, motion.positions[:, idx])  # (n, n_keys, 2, 3)
        return {k: carried[:, i] for i, k in enumerate(keys)}


def _joint_centres(motion: Motion, static: _Static, elbow_cluster: str) -> np.ndarray:
    """Positions of :data:`JOINT_CENTRES`, shape (n_frames, 9, 3), metres."""
    carried = static.carry(motion)
    cols = [motion.marker("STRN")]
    for side in "RL":
        cols.append(carried[f"{side}SJC"][:, 0])
        if elbow_cluster == "mean":
            epi = 0.5 * (carried[f"{side}EJC:upper_arm"] + carried[f"{side}EJC:forearm"])
        else:
            epi = carried[f"{side}EJC:{elbow_cluster}"]
        cols.append(joint_centre(epi[:, 0], epi[:, 1]))
        sty = carried[f"{side}WJC"]
        cols.append(joint_centre(sty[:, 0], sty[:, 1]))
        cols.append(motion.marker(f"{side}FTP"))
    return np.stack(cols, axis=1)


@overload
def load_ue_adl(
    path: str | os.PathLike[str],
    *,
    threshold: float = ...,
    max_gap: float = ...,
    smooth: int = ...,
    subjects: Sequence[str] | None = ...,
    elbow_cluster: Literal["upper_arm", "forearm", "mean"] = ...,
    shoulder_cluster: Literal["shoulder", "upper_arm"] = ...,
    shoulder_offset: float = ...,
    shoulder_centre: Literal["marker", "functional"] = ...,
    heading: Literal["static", "lab"] = ...,
    progress: bool = ...,
    return_dropped: Literal[False] = ...,
) -> MotionDataset: ...


@overload
def load_ue_adl(
    path: str | os.PathLike[str],
    *,
    threshold: float = ...,
    max_gap: float = ...,
    smooth: int = ...,
    subjects: Sequence[str] | None = ...,
    elbow_cluster: Literal["upper_arm", "forearm", "mean"] = ...,
    shoulder_cluster: Literal["shoulder", "upper_arm"] = ...,
    shoulder_offset: float = ...,
    shoulder_centre: Literal["marker", "functional"] = ...,
    heading: Literal["static", "lab"] = ...,
    progress: bool = ...,
    return_dropped: Literal[True],
) -> tuple[MotionDataset, list[tuple[str, str]]]: ...


def load_ue_adl(
    path: str | os.PathLike[str],
    *,
    threshold: float = 0.03,
    max_gap: float = DEFAULT_MAX_GAP_S,
    smooth: int = 5,
    subjects: Sequence[str] | None = None,
    elbow_cluster: Literal["upper_arm", "forearm", "mean"] = "upper_arm",
    shoulder_cluster: Literal["shoulder", "upper_arm"] = "shoulder",
    shoulder_offset: float = 0.0,
    shoulder_centre: Literal["marker", "functional"] = "marker",
    heading: Literal["static", "lab"] = "static",
    progress: bool = True,
    return_dropped: bool = False,
) -> MotionDataset | tuple[MotionDataset, list[tuple[str, str]]]:
    """Load the UE-ADL reaches as joint-centre motions (see the module docstring).

    Parameters
    ----------
    path : path-like
        The folder holding ``participants.csv`` and one folder per subject.
    threshold : float, default 0.03
        Onset/offset at this fraction of the peak fingertip speed.
    max_gap : float, default 0.1
        Longest gap (s) filled by a cubic spline; reaches with longer gaps
        are dropped.
    smooth : int, default 5
        Moving-average width (frames) of the fingertip path for its speed.
    subjects : sequence of str, optional
        Load only these subjects (default: every subject folder).
    elbow_cluster : {"upper_arm", "forearm", "mean"}, default "upper_arm"
        Cluster carrying the epicondyles.
    shoulder_cluster : {"shoulder", "upper_arm"}, default "shoulder"
        Cluster carrying the greater tuberosity.
    shoulder_offset : float, default 0.0
        Medial shift (m) of the shoulder centre from the greater tuberosity.
    shoulder_centre : {"marker", "functional"}, default "marker"
        The shoulder point: the xGTH marker, or the functional glenohumeral
        centre fitted on the subject's reaches (see the module docstring).
    heading : {"static", "lab"}, default "static"
        ``"static"``: each subject turned about the vertical to face ``+y``
        by the static trial's shoulder line (see the module docstring);
        ``"lab"``: positions as recorded.
    progress : bool, default True
        Show a progress bar (on a terminal).
    return_dropped : bool, default False
        Also return the list of dropped reaches as ``(trial, reason)``.

    Returns
    -------
    MotionDataset
        Motions at 100 Hz with the 9 markers of :data:`JOINT_CENTRES`,
        metres, times from 0 s at onset; trial and subject tables as in the
        module docstring. With ``return_dropped``, ``(dataset, dropped)``.

    Raises
    ------
    DatasetError
        No participants.csv, a subject folder without a static trial or
        without a row in participants.csv, or no reach at all.
    FileFormatError
        A trial file that does not follow the Vicon layout.

    Examples
    --------
    The UE-ADL recordings are not part of motionreg; where they are absent the loader
    says so:

    >>> import tempfile
    >>> from motionreg.datasets import load_ue_adl
    >>> empty = tempfile.TemporaryDirectory()
    >>> load_ue_adl(empty.name)
    Traceback (most recent call last):
        ...
    motionreg.errors.DatasetError: ...: the UE-ADL folder has no participants.csv
    >>> empty.cleanup()

    With the data (one subject: 20 reaches, about a second):

    >>> ds = load_ue_adl("ue_adl", subjects=["ADL001"], progress=False)  # doctest: +SKIP
    >>> len(ds), ds.motions[0]  # doctest: +SKIP
    (20, Motion('ADL001FL1', 119 frames x 9 markers, rate=100 Hz, 1.180 s))
    >>> ds.trials.loc[0, ["task", "hand", "duration_s"]].tolist()  # doctest: +SKIP
    ['forward', 'L', 1.18]
    """
    if shoulder_cluster not in ("shoulder", "upper_arm"):
        raise SpecError(
            f"shoulder_cluster must be 'shoulder' or 'upper_arm', got {shoulder_cluster!r}"
        )
    if shoulder_centre not in ("marker", "functional"):
        raise SpecError(
            f"shoulder_centre must be 'marker' or 'functional', got {shoulder_centre!r}"
        )
    if heading not in ("static", "lab"):
        raise SpecError(f"heading must be 'static' or 'lab', got {heading!r}")
    if elbow_cluster not in ("upper_arm", "forearm", "mean"):
        raise SpecError(
            f"elbow_cluster must be 'upper_arm', 'forearm' or 'mean', got {elbow_cluster!r}"
        )
    root = Path(path)
    if not root.is_dir():
        raise DatasetError("expected a UE-ADL folder (participants.csv + subject folders)",
                           path=root)
    participants = _read_participants(root)
    folders = _chosen_folders(root, subjects, "ADL001/ADL001FR1.csv")
    listed = set(participants["subject"])
    unlisted = [n for n, _ in folders if n not in listed]
    if unlisted:
        raise DatasetError(f"subjects {unlisted} have folders but no row in participants.csv",
                           path=root / "participants.csv")

    jobs: list[tuple[str, Path, tuple[Path, str, str, int]]] = []
    for name, folder in folders:
        static_file = folder / f"{name}_static.csv"
        if not static_file.exists():
            raise DatasetError(f"subject {name} has no static trial {static_file.name}",
                               path=folder)
        jobs.extend((name, static_file, r) for r in _reach_files(name, folder))
    if not jobs:
        raise DatasetError("no reach files ({subject}{F|A}{L|R}{n}.csv) found", path=root)

    statics: dict[str, _Static] = {}
    raws: dict[Path, Motion] = {}
    motions: list[Motion] = []
    rows: list[dict[str, Any]] = []
    dropped: list[tuple[str, str]] = []
    for name, static_file, (file, task, hand, rep) in track(
        jobs, "Loading UE-ADL reaches", enabled=progress
    ):
        if name not in statics:
            raws.clear()
            if shoulder_centre == "functional":  # every reach of the subject, read once
                raws.update((f, vicon.read(f)) for f, *_ in _reach_files(name, static_file.parent))
            statics[name] = _Static(
                vicon.read(static_file), shoulder_offset, elbow_cluster, shoulder_cluster,
                list(raws.values()),
            )
        trial = file.stem
        raw = raws[file] if file in raws else vicon.read(file)
        try:
            start, stop = motion_bounds(raw, f"{hand}FTP", threshold=threshold, smooth=smooth)
            cut = raw.slice_frames(start, stop)
            turn = statics[name].turn if heading == "static" else np.eye(3)
            centres = Motion(
                _joint_centres(cut, statics[name], elbow_cluster) @ turn.T,
                JOINT_CENTRES,
                rate=raw.rate,
                times=None if raw.rate else cut.times - cut.times[0],
                name=trial,
                metadata={
                    "source": raw.metadata["source"],
                    "static": statics[name].source,
                    "subject": name,
                    "onset_frame": start,
                    "offset_frame": stop - 1,
                    "threshold": threshold,
                    "heading_deg": statics[name].heading_deg,
                    "heading": heading,
                },
            )
            motion = fill_gaps(centres, max_gap=max_gap)
        except InsufficientDataError as exc:
            dropped.append((trial, str(exc)))
            logger.warning("dropped reach %s: %s", trial, exc)
            continue
        tip = motion.marker(f"{hand}FTP")
        strn = motion.marker("STRN")
        rows.append(
            {
                "trial": trial, "subject": name, "task": task, "hand": hand,
                "limb": hand,  # the moving arm: nominal lengths per subject and limb
                "repetition": rep,
                "start_x": tip[0, 0], "start_y": tip[0, 1], "start_z": tip[0, 2],
                "target_x": tip[-1, 0], "target_y": tip[-1, 1], "target_z": tip[-1, 2],
                "anchor_x": strn[0, 0], "anchor_y": strn[0, 1], "anchor_z": strn[0, 2],
                "duration_s": motion.duration,
            }
        )
        motions.append(motion)
    if not motions:
        raise DatasetError(
            f"every reach was dropped ({len(dropped)}); first reason: {dropped[0][1]}",
            path=root,
        )
    trials = pd.DataFrame(rows)
    used = set(trials["subject"])
    subj = participants[participants["subject"].isin(used)].reset_index(drop=True)
    dataset = MotionDataset(motions, trials, subj, posthoc=POSTHOC_COLUMNS)
    return (dataset, dropped) if return_dropped else dataset


#: Side-neutral names of the moving arm's chain (the built-in body "upper-limb").
ARM_MARKERS: tuple[str, ...] = ("STRN", "SJC", "EJC", "WJC", "FTP")


def moving_arm(dataset: MotionDataset, *, hand_column: str = "hand") -> MotionDataset:
    """Each reach's moving arm under side-neutral names, for the ``upper-limb`` body.

    A reach with ``hand == "R"`` keeps ``STRN, RSJC, REJC, RWJC, RFTP`` renamed
    ``STRN, SJC, EJC, WJC, FTP``; with ``"L"`` the left-side markers. The
    other arm is dropped. Coordinates are not mirrored: left and right reaches
    stay in their own groups (the body groups by task and hand).

    Parameters
    ----------
    dataset : MotionDataset
        As returned by :func:`load_ue_adl` (a ``hand`` trial column of "L"/"R").

    Raises
    ------
    DatasetError
        A missing hand column or a value other than "L" or "R".

    Examples
    --------
    A left-hand reach keeps its left arm under the side-neutral names of the
    ``upper-limb`` body:

    >>> import numpy as np
    >>> import pandas as pd
    >>> from motionreg import Motion, MotionDataset
    >>> from motionreg.datasets.ue_adl import JOINT_CENTRES, moving_arm
    >>> JOINT_CENTRES
    ('STRN', 'RSJC', 'REJC', 'RWJC', 'RFTP', 'LSJC', 'LEJC', 'LWJC', 'LFTP')
    >>> positions = np.arange(9.0)[None, :, None] * np.ones((3, 9, 3))   # marker k at k m
    >>> ds = MotionDataset([Motion(positions, JOINT_CENTRES, rate=100.0)],
    ...                    pd.DataFrame({"trial": ["FL1"], "subject": ["s1"], "hand": ["L"]}))
    >>> arm = moving_arm(ds).motions[0]
    >>> arm.markers, arm.positions[0, :, 0].tolist()
    (('STRN', 'SJC', 'EJC', 'WJC', 'FTP'), [0.0, 5.0, 6.0, 7.0, 8.0])
    """
    if hand_column not in dataset.trials.columns:
        raise DatasetError(f"moving_arm needs a {hand_column!r} trial column; columns are "
                           f"{list(dataset.trials.columns)}")
    motions = []
    for i, (m, hand) in enumerate(zip(dataset.motions, dataset.trials[hand_column],
                                      strict=True)):
        side = str(hand).upper()
        if side not in ("L", "R"):
            raise DatasetError(f"trial {dataset.trials['trial'].iloc[i]!r}: {hand_column} must "
                               f"be 'L' or 'R', got {hand!r}")
        names = ["STRN", f"{side}SJC", f"{side}EJC", f"{side}WJC", f"{side}FTP"]
        arm = m.select(names)
        motions.append(arm.replace(markers=list(ARM_MARKERS)))
    return MotionDataset(motions, dataset.trials, dataset.subjects,
                         posthoc=dataset.posthoc_columns)


# ------------------------------------------------------------------ static anthropometry
#: The moving arm's links (side-neutral marker names), as ``"A-B"`` keys with the names
#: sorted, the convention of the models' ``link_keys_``.
ARM_LINKS: tuple[str, ...] = ("SJC-STRN", "EJC-SJC", "EJC-WJC", "FTP-WJC")


def static_lengths(
    path: str | os.PathLike[str],
    *,
    subjects: Sequence[str] | None = None,
    shoulder_offset: float = 0.0,
) -> pd.DataFrame:
    """Each subject's arm segment lengths in their static trial, per limb (m).

    The joint centres are those of :func:`load_ue_adl` placed where they are
    in the static trial itself (the mean static positions of the landmarks,
    before any cluster carries them): ``SJC`` at the greater tuberosity
    (moved medially by ``shoulder_offset``), ``EJC`` and ``WJC`` at the
    midpoints of the epicondyles and of the styloids, ``STRN`` and ``FTP``
    as recorded. These are lengths a user can know before any reach (a
    static calibration), for the personalised protocol: prediction with
    the person's own segment lengths (``predict_positions(...,
    lengths=...)``).

    Parameters
    ----------
    path : path-like
        The UE-ADL folder.
    subjects : sequence of str, optional
        Only these subjects (default: every subject folder).
    shoulder_offset : float, default 0.0
        As :func:`load_ue_adl`.

    Returns
    -------
    DataFrame
        One row per subject and limb: ``subject``, ``limb`` (``"L"``,
        ``"R"``) and one column per link of :data:`ARM_LINKS` (m).

    Raises
    ------
    DatasetError
        No such folder, a subject without a static trial.

    Examples
    --------
    Where the recordings are absent, the loader says so:

    >>> import tempfile
    >>> from motionreg.datasets.ue_adl import static_lengths
    >>> empty = tempfile.TemporaryDirectory()
    >>> static_lengths(empty.name)
    Traceback (most recent call last):
        ...
    motionreg.errors.DatasetError: ...: no subject folders (e.g. ADL001/ADL001_static.csv) found
    >>> empty.cleanup()

    With the data:

    >>> table = static_lengths("ue_adl", subjects=["ADL001"])  # doctest: +SKIP
    >>> table.columns.tolist()  # doctest: +SKIP
    ['subject', 'limb', 'SJC-STRN', 'EJC-SJC', 'EJC-WJC', 'FTP-WJC']
    """
    root = Path(path)
    if not root.is_dir():
        raise DatasetError("expected a UE-ADL folder (participants.csv + subject folders)",
                           path=root)
    folders = _chosen_folders(root, subjects, "ADL001/ADL001_static.csv")
    rows: list[dict[str, Any]] = []
    for name, folder in folders:
        file = folder / f"{name}_static.csv"
        if not file.exists():
            raise DatasetError(f"subject {name} has no static trial {file.name}", path=folder)
        raw = vicon.read(file)
        st = _Static(raw, shoulder_offset, "upper_arm", "shoulder")
        strn = static_reference(raw, ["STRN"])[0]
        for side in "LR":
            sjc = st.refs[f"{side}SJC"][2][0]
            ejc = st.refs[f"{side}EJC:upper_arm"][2].mean(axis=0)
            wjc = st.refs[f"{side}WJC"][2].mean(axis=0)
            ftp = static_reference(raw, [f"{side}FTP"])[0]
            pts = {"STRN": strn, "SJC": sjc, "EJC": ejc, "WJC": wjc, "FTP": ftp}
            row: dict[str, Any] = {"subject": name, "limb": side}
            for key in ARM_LINKS:
                a, b = key.split("-")
                row[key] = float(np.linalg.norm(pts[a] - pts[b]))
            rows.append(row)
    return pd.DataFrame(rows)


def lengths_by_motion(
    dataset: MotionDataset, lengths: pd.DataFrame, *, limb_column: str | None = None
) -> dict[str, np.ndarray]:
    """Each motion's known segment lengths, from a per-subject (and per-limb) table.

    Parameters
    ----------
    dataset : MotionDataset
        The motions (e.g. :func:`moving_arm` of the reaches).
    lengths : DataFrame
        A ``subject`` column, optionally a ``limb`` column, and one column
        per link key (m), e.g. :func:`static_lengths`.
    limb_column : str, optional
        The trial column saying which limb moves (default: ``"limb"`` if the
        trials have it, else ``"hand"``). Ignored when ``lengths`` has no
        ``limb`` column.

    Returns
    -------
    dict of str to ndarray, shape (n_motions,)
        Link key to the length of every motion's subject (and limb); NaN
        where the table has no row for it. What
        :func:`motionreg.evaluate.cross_validate` takes as ``lengths``.

    Raises
    ------
    DatasetError
        No ``subject`` column, or no limb column in the trials when the
        table is per limb.

    Examples
    --------
    >>> import numpy as np
    >>> import pandas as pd
    >>> from motionreg import Motion, MotionDataset
    >>> from motionreg.datasets.ue_adl import lengths_by_motion
    >>> ds = MotionDataset([Motion(np.zeros((2, 1, 3)), ["FTP"], rate=100.0)] * 3,
    ...                    pd.DataFrame({"trial": ["a", "b", "c"], "subject": ["s1", "s1", "s2"],
    ...                                  "hand": ["L", "R", "R"]}))
    >>> table = pd.DataFrame({"subject": ["s1", "s1"], "limb": ["L", "R"],
    ...                       "EJC-WJC": [0.25, 0.26]})
    >>> lengths_by_motion(ds, table)["EJC-WJC"].tolist()
    [0.25, 0.26, nan]
    """
    if "subject" not in lengths.columns:
        raise DatasetError(f"the lengths table needs a 'subject' column; it has "
                           f"{list(lengths.columns)}")
    keys = [c for c in lengths.columns if c not in ("subject", "limb")]
    subj = dataset.trials["subject"].astype(str).to_numpy()
    if "limb" in lengths.columns:
        col = limb_column or ("limb" if "limb" in dataset.trials.columns else "hand")
        if col not in dataset.trials.columns:
            raise DatasetError(f"the lengths are per limb but the trials have no {col!r} "
                               f"column; columns: {list(dataset.trials.columns)}")
        limb = dataset.trials[col].astype(str).str.upper().to_numpy()
        index = {(str(s), str(lb).upper()): i for i, (s, lb) in
                 enumerate(zip(lengths["subject"], lengths["limb"], strict=True))}
        rows = [index.get((s, lb), -1) for s, lb in zip(subj, limb, strict=True)]
    else:
        index1 = {str(s): i for i, s in enumerate(lengths["subject"])}
        rows = [index1.get(s, -1) for s in subj]
    pos = np.array(rows, dtype=np.int64)
    out: dict[str, np.ndarray] = {}
    for k in keys:
        vals = lengths[k].to_numpy(dtype=np.float64)
        out[str(k)] = np.where(pos >= 0, vals[np.maximum(pos, 0)], np.nan)
    return out


def calibrated_static_lengths(
    static: pd.DataFrame, training: MotionDataset, held_out: MotionDataset
) -> dict[str, np.ndarray]:
    """Static-trial lengths of the held-out motions, calibrated on the training motions.

    The joint centres of a reach are carried by marker clusters that slide
    over the bones, so the distances the reaches show differ from the
    static trial's by a consistent amount (on UE-ADL, shoulder-elbow about
    2.4 cm longer in the reaches). The calibration adds to each link's
    static length the median, over the **training** subjects and limbs, of
    (observed nominal length in their reaches - their static length); the
    observed nominal length of a subject's limb is the median over its
    reaches of each reach's median distance. Nothing of the held-out
    motions is used but their subject's static trial.

    Parameters
    ----------
    static : DataFrame
        :func:`static_lengths` (``subject``, ``limb``, one column per link).
    training, held_out : MotionDataset
        Moving-arm reaches (:func:`moving_arm`), with a ``limb`` or ``hand``
        trial column.

    Returns
    -------
    dict of str to ndarray, shape (len(held_out),)
        As :func:`lengths_by_motion`. With :func:`functools.partial` over
        ``static``, the ``lengths`` callable of
        :func:`motionreg.evaluate.cross_validate`.

    Examples
    --------
    Training reaches 1 cm longer than their static trial: the held-out subject's
    static length gains that centimetre:

    >>> import numpy as np
    >>> import pandas as pd
    >>> from motionreg import Motion, MotionDataset
    >>> from motionreg.datasets.ue_adl import calibrated_static_lengths
    >>> def reach(length):
    ...     pos = np.zeros((3, 2, 3))
    ...     pos[:, 1, 0] = length
    ...     return Motion(pos, ["EJC", "WJC"], rate=100.0)
    >>> def reaches(subjects, lengths):
    ...     trials = pd.DataFrame({"trial": [f"t{s}" for s in subjects], "subject": subjects,
    ...                            "hand": "R"})
    ...     return MotionDataset([reach(x) for x in lengths], trials)
    >>> static = pd.DataFrame({"subject": ["a", "b", "c"], "limb": "R",
    ...                        "EJC-WJC": [0.24, 0.25, 0.26]})
    >>> out = calibrated_static_lengths(static, reaches(["a", "b"], [0.25, 0.26]),
    ...                                 reaches(["c"], [0.0]))
    >>> out["EJC-WJC"].round(6).tolist()
    [0.27]
    """
    keys = [c for c in static.columns if c not in ("subject", "limb")]
    train_static = lengths_by_motion(training, static)
    test_static = lengths_by_motion(held_out, static)
    col = "limb" if "limb" in training.trials.columns else "hand"
    unit = (training.trials["subject"].astype(str) + "|"
            + (training.trials[col].astype(str) if col in training.trials.columns else "")
            ).to_numpy()
    out: dict[str, np.ndarray] = {}
    for k in keys:
        a, b = k.split("-")
        obs = np.array([np.nanmedian(np.linalg.norm(m.marker(a) - m.marker(b), axis=-1))
                        for m in training.motions])
        diffs = []
        for u in pd.unique(unit):
            sel = unit == u
            diffs.append(np.nanmedian(obs[sel]) - np.nanmedian(train_static[k][sel]))
        d = np.asarray(diffs, dtype=np.float64)
        offset = float(np.nanmedian(d)) if np.isfinite(d).any() else 0.0
        out[k] = test_static[k] + offset
    return out

"""Exports people load: OpenSim .mot of joint angles and Y-up TRC read back by
OpenSim's own readers, and BVH whose joint centres read back through our reader and
an independent parser (the ``bvh`` package plus forward kinematics here)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from helpers.bvh_fk import fk_independent
from helpers.postures import MARKERS, as_array, posture
from motionreg import Motion
from motionreg.analysis import angles
from motionreg.errors import FileFormatError, ShapeError, SpecError
from motionreg.io import read_motion, write_motion
from motionreg.io.bvh_write import skeleton_tree, write_bvh
from motionreg.io.mot import angles_wide, write_mot

opensim = pytest.importorskip("opensim")
opensim.Logger.removeFileSink()  # no opensim.log in the working folder


def _lift(n: int = 30) -> Motion:
    s = np.linspace(0, 1, n)
    pos = np.stack([as_array(posture(trunk_flexion=70 * x, knee=40 * x, elevation=20 + 60 * x,
                                     plane=90 - 30 * x, elbow=30 + 50 * x, trunk_twist=15 * x,
                                     neck=10 * x)) for x in s])
    pos[..., 1] += 0.2 * s[:, None]  # walk forward a little: the root moves
    return Motion(pos, MARKERS, rate=50.0)


def test_mot_reads_back_in_opensim(tmp_path: Path) -> None:
    m = _lift()
    names, times, vals = angles_wide(angles(m))
    p = tmp_path / "lift.mot"
    write_mot(p, times, names, vals)
    table = opensim.TimeSeriesTable(str(p))
    assert list(table.getColumnLabels()) == names
    assert table.getNumRows() == m.n_frames
    got = np.array([[table.getDependentColumn(n)[i] for n in names]
                    for i in range(table.getNumRows())])
    np.testing.assert_allclose(got, vals, atol=1e-7)
    np.testing.assert_allclose(list(table.getIndependentColumn()), m.times, atol=1e-12)
    assert table.getTableMetaDataAsString("inDegrees") == "yes"
    sto = opensim.Storage(str(p))
    assert sto.getSize() == m.n_frames and sto.isInDegrees()


def test_mot_refusals(tmp_path: Path) -> None:
    with pytest.raises(ShapeError, match="shape"):
        write_mot(tmp_path / "a.mot", [0, 1], ["a"], [[1.0, 2.0]])
    with pytest.raises(ShapeError, match="increasing"):
        write_mot(tmp_path / "a.mot", [1, 0], ["a"], [[1.0], [2.0]])
    with pytest.raises(FileFormatError, match="column name"):
        write_mot(tmp_path / "a.mot", [0, 1], ["a\tb"], [[1.0], [2.0]])
    assert not (tmp_path / "a.mot").exists()


@pytest.mark.parametrize("axes", ["z-up", "y-up"])
def test_trc_axes_read_by_opensim(tmp_path: Path, axes: str) -> None:
    m = _lift(12)
    p = tmp_path / "lift.trc"
    write_motion(m, p, axes=axes)
    table = opensim.TimeSeriesTableVec3(str(p))
    assert table.getNumRows() == m.n_frames
    col = table.getDependentColumn("C7T1")
    got = np.array([[col[i].get(k) for k in range(3)] for i in range(m.n_frames)]) / 1000.0
    ours = m.marker("C7T1")
    want = ours if axes == "z-up" else ours[:, [1, 2, 0]]
    np.testing.assert_allclose(got, want, atol=1e-9)
    if axes == "y-up":  # Y is up: the head is higher than the pelvis on Y
        assert np.all(got[:, 1] > 1.0)
    with pytest.raises(FileFormatError, match="axes"):
        write_motion(m, tmp_path / "bad.trc", axes="x-up")


def test_bvh_round_trip_through_two_parsers(tmp_path: Path) -> None:
    m = _lift()
    p = tmp_path / "lift.bvh"
    write_bvh(m, p)
    ours = read_motion(p)
    for k, name in enumerate(MARKERS):
        np.testing.assert_allclose(ours.marker(name), m.positions[:, k], atol=1e-6)
    indep = fk_independent(p)
    for k, name in enumerate(MARKERS):
        np.testing.assert_allclose(indep[name], m.positions[:, k], atol=1e-6)
    err = max(np.abs(indep[n] - m.positions[:, k]).max() for k, n in enumerate(MARKERS))
    assert err < 1e-6
    assert ours.rate == pytest.approx(50.0)
    # centimetres: the same positions once the unit is given back
    write_bvh(m, tmp_path / "cm.bvh", length_unit="cm")
    back = read_motion(tmp_path / "cm.bvh", length_unit="cm")
    np.testing.assert_allclose(back.marker("RGRIP"), m.marker("RGRIP"), atol=1e-6)


def test_bvh_refusals(tmp_path: Path) -> None:
    m = _lift(5)
    with pytest.raises(SpecError, match="give body="):
        write_bvh(m.select(["L5S1", "C7T1"]), tmp_path / "x.bvh")
    gap = m.replace(positions=np.where(np.arange(23)[None, :, None] == 3, np.nan, m.positions))
    with pytest.raises(ShapeError, match="gaps"):
        write_bvh(gap, tmp_path / "x.bvh")
    with pytest.raises(SpecError, match="not connected"):
        skeleton_tree(["A", "B", "C"], [("A", "B")], "A")
    assert not (tmp_path / "x.bvh").exists()

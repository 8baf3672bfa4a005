"""BVH reading: forward kinematics against closed forms, real CMU files."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from conftest import shared_path
from motionreg.errors import FileFormatError
from motionreg.io import read_motion, write_motion
from motionreg.io.bvh import read as read_bvh

CMU_UNIT = 0.05644  # metres per CMU skeleton unit (1/0.45 inch)


def _bvh(frames: list[list[float]], root_channels: str = "Xposition Yposition Zposition "
         "Zrotation Yrotation Xrotation", child_channels: str = "Yrotation Xrotation",
         frame_time: str = "0.01", n_frames: int | None = None) -> str:
    """Root at OFFSET (1,2,3); child C1 at (0,0,L=2) below it; C2 with zero offset; end site."""
    n_root = len(root_channels.split())
    n_child = len(child_channels.split())
    lines = [
        "HIERARCHY",
        "ROOT Root",
        "{",
        "  OFFSET 1 2 3",
        f"  CHANNELS {n_root} {root_channels}",
        "  JOINT C1",
        "  {",
        "    OFFSET 0 0 2",
        f"    CHANNELS {n_child} {child_channels}",
        "    JOINT C2",
        "    {",
        "      OFFSET 0 0 0",
        "      CHANNELS 1 Zrotation",
        "      End Site",
        "      {",
        "        OFFSET 0.5 0 0",
        "      }",
        "    }",
        "  }",
        "}",
        "MOTION",
        f"Frames: {len(frames) if n_frames is None else n_frames}",
        f"Frame Time: {frame_time}",
    ]
    lines += [" ".join(f"{v:.12g}" for v in row) for row in frames]
    return "\n".join(lines) + "\n"


def _rx(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])


def _ry(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])


def _rz(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])


def test_closed_form_child_rotation(tmp_path: Path) -> None:
    """Child channels 'Yrotation Xrotation' with the root still: R = Ry(a) Rx(b).

    The child's end site at (0.5, 0, 0) in C2's frame and C1 -> C2 zero offset;
    C1 at root + (0,0,2). C2 = C1. End = C1 + Ry(a) Rx(b) Rz(g) (0.5, 0, 0):
    Rz(g)(0.5,0,0) = 0.5 (cos g, sin g, 0); Rx(b) gives 0.5 (cos g, sin g cos b, sin g sin b);
    Ry(a) gives 0.5 (cos g cos a + sin g sin b sin a, sin g cos b,
    -cos g sin a + sin g sin b cos a).
    """
    rng = np.random.default_rng(0)
    angles = rng.uniform(-170, 170, size=(25, 3))  # a (Y), b (X), g (Z) in degrees
    root = rng.uniform(-5, 5, size=(25, 3))
    frames = [[*root[k], 0, 0, 0, *angles[k, :2], angles[k, 2]] for k in range(25)]
    p = tmp_path / "c.bvh"
    p.write_text(_bvh(frames))
    m = read_bvh(p, z_up=False, end_sites=True)
    assert m.markers == ("Root", "C1", "C2", "C2_End")
    a, b, g = np.deg2rad(angles).T
    root_pos = root + np.array([1.0, 2.0, 3.0])
    end = np.stack([
        np.cos(g) * np.cos(a) + np.sin(g) * np.sin(b) * np.sin(a),
        np.sin(g) * np.cos(b),
        -np.cos(g) * np.sin(a) + np.sin(g) * np.sin(b) * np.cos(a),
    ], axis=1) * 0.5
    c1 = root_pos + np.array([0.0, 0.0, 2.0])
    assert np.allclose(m["Root"], root_pos, atol=1e-12)
    assert np.allclose(m["C1"], c1, atol=1e-12)
    assert np.array_equal(m["C2"], m["C1"])  # zero offset: duplicate position, kept
    assert np.allclose(m["C2_End"], c1 + end, atol=1e-12)
    assert m.rate == pytest.approx(100.0)


@pytest.mark.parametrize("order", ["Zrotation Yrotation Xrotation",
                                   "Xrotation Yrotation Zrotation",
                                   "Yrotation Zrotation Xrotation"])
def test_root_rotation_order(tmp_path: Path, order: str) -> None:
    """Root rotations compose in the listed order; C1 = root + R (0, 0, 2)."""
    rng = np.random.default_rng(1)
    ang = rng.uniform(-90, 90, size=(10, 3))
    mats = {"X": _rx, "Y": _ry, "Z": _rz}
    axes = [ch[0] for ch in order.split()]
    frames = [[0, 0, 0, *ang[k], 0, 0, 0] for k in range(10)]
    p = tmp_path / "o.bvh"
    p.write_text(_bvh(frames, root_channels="Xposition Yposition Zposition " + order))
    m = read_bvh(p, z_up=False)
    for k in range(10):
        r = np.eye(3)
        for ax, deg in zip(axes, ang[k], strict=True):
            r = r @ mats[ax](np.deg2rad(deg))
        assert np.allclose(m["C1"][k], np.array([1, 2, 3]) + r @ [0, 0, 2], atol=1e-12)
    # the order is honoured, not only accepted: composing the same angles in the reverse
    # order puts C1 elsewhere (centimetres off on these random angles)
    rev = []
    for k in range(10):
        r = np.eye(3)
        for ax, deg in reversed(list(zip(axes, ang[k], strict=True))):
            r = r @ mats[ax](np.deg2rad(deg))
        rev.append(np.array([1, 2, 3]) + r @ [0, 0, 2])
    assert np.abs(m["C1"] - np.array(rev)).max() > 0.1


def test_hand_computed_quarter_turns(tmp_path: Path) -> None:
    """Root 'Zrotation Xrotation' = (90, 90): Rz Rx (0,0,2) = Rz (0,-2,0) = (2,0,0)."""
    frames = [[0, 0, 0, 90, 90, 0, 0, 0]]
    p = tmp_path / "q.bvh"
    p.write_text(_bvh(frames, root_channels="Xposition Yposition Zposition Zrotation "
                      "Xrotation"))
    m = read_bvh(p, z_up=False)
    assert np.allclose(m["C1"][0], [1 + 2, 2, 3], atol=1e-12)
    # reversed order: Rx Rz (0,0,2) = Rx (0,0,2) = (0,-2,0)
    p.write_text(_bvh(frames, root_channels="Xposition Yposition Zposition Xrotation "
                      "Zrotation"))
    m = read_bvh(p, z_up=False)
    assert np.allclose(m["C1"][0], [1, 2 - 2, 3], atol=1e-12)


def test_z_up_units_and_line_endings(tmp_path: Path) -> None:
    rng = np.random.default_rng(2)
    frames = [list(rng.uniform(-30, 30, size=9)) for _ in range(7)]
    text = _bvh(frames, root_channels="Zrotation Xposition Yrotation Yposition Xrotation "
                "Zposition")  # positions interleaved with rotations
    lf = tmp_path / "lf.bvh"
    lf.write_text(text)
    crlf = tmp_path / "crlf.bvh"
    crlf.write_bytes(text.replace("\n", "\r\n").encode())
    mixed = tmp_path / "mixed.bvh"
    parts = text.split("\n")
    mixed.write_bytes("".join(ln + ("\r\n" if i % 3 else "\n") for i, ln in enumerate(parts))
                      .encode())
    base = read_bvh(lf, z_up=False)
    for other in (crlf, mixed):
        assert read_bvh(other, z_up=False).allclose(base, atol=0)
    zup = read_bvh(lf, z_up=True, length_unit="cm")
    y = base.positions * 0.01
    assert np.allclose(zup.positions, np.stack([y[..., 0], -y[..., 2], y[..., 1]], -1),
                       atol=1e-15)
    assert read_bvh(lf, length_unit=0.01).allclose(zup, atol=0)
    # z_up is a proper rotation: distances are preserved
    d0 = np.linalg.norm(base["C1"] - base["Root"], axis=1)
    assert np.allclose(d0, 2.0) and np.allclose(
        np.linalg.norm(zup["C1"] - zup["Root"], axis=1), 0.02)


def test_skip_frames_and_rate(tmp_path: Path) -> None:
    frames = [[k, 0, 0, 0, 0, 0, 0, 0, 0] for k in range(5)]
    p = tmp_path / "s.bvh"
    p.write_text(_bvh(frames, frame_time=".0083333"))
    m = read_bvh(p, skip_frames=2, z_up=False)
    assert m.rate == 120.0  # snapped: 1/120 printed to 7 decimals
    assert m.n_frames == 3
    assert np.allclose(m["Root"][:, 0], [3, 4, 5])
    assert np.allclose(m.times, np.arange(2, 5) / 120.0)
    p.write_text(_bvh(frames, frame_time="0.0071"))
    assert read_bvh(p).rate == pytest.approx(1 / 0.0071)  # not snapped


def test_errors(tmp_path: Path) -> None:
    frames = [[0.0] * 9, [0.0] * 9]
    p = tmp_path / "e.bvh"
    text = _bvh(frames)
    p.write_text(text.replace("MOTION", "MOTON"))
    with pytest.raises(FileFormatError, match="MOTION"):
        read_bvh(p)
    lines = text.splitlines()
    lines[-1] = "0 0 0 0 0 0 0 0"
    p.write_text("\n".join(lines))
    with pytest.raises(FileFormatError, match="expected 9 channel values") as err:
        read_bvh(p)
    assert err.value.line == len(lines)
    lines[-1] = "0 0 0 0 0 0 0 0 abc"
    p.write_text("\n".join(lines))
    with pytest.raises(FileFormatError, match="abc") as err:
        read_bvh(p)
    assert err.value.line == len(lines) and err.value.field == "C2 Zrotation"
    p.write_text(text.replace("CHANNELS 1 Zrotation", "CHANNELS 1 Wrotation"))
    with pytest.raises(FileFormatError, match="Wrotation") as err:
        read_bvh(p)
    assert err.value.line == 13
    p.write_text(_bvh(frames, n_frames=3))
    with pytest.warns(UserWarning, match="Frames: 3"):
        assert read_bvh(p).n_frames == 2
    with pytest.raises(FileFormatError, match="length_unit"):
        read_bvh(p, length_unit=-1.0)


def test_not_writable(tmp_path: Path) -> None:
    p = tmp_path / "w.bvh"
    p.write_text(_bvh([[0.0] * 9]))
    m = read_motion(p)
    with pytest.raises(FileFormatError, match="read but not written"):
        write_motion(m, tmp_path / "out.bvh")


# ----------------------------------------------------------------- real files
@pytest.mark.parametrize("trial", ["02", "06", "09", "10"])
def test_cmu_files(trial: str) -> None:
    path = shared_path("cmu_boxlift", f"115_{trial}.bvh")
    m = read_motion(path, length_unit=CMU_UNIT, skip_frames=1)
    declared = int(next(ln for ln in path.read_text().splitlines()
                        if ln.startswith("Frames:")).split(":")[1])
    assert 358 <= declared <= 401
    assert m.n_frames == declared - 1
    assert m.n_markers == 31
    assert m.rate == pytest.approx(120.0)
    parents = m.metadata["parents"]
    for child, parent in parents.items():
        if parent is None:
            continue
        d = np.linalg.norm(m[child] - m[parent], axis=1)
        assert np.ptp(d) < 1e-9, (child, parent)  # rigid links
        assert d[0] == pytest.approx(np.linalg.norm(m.metadata["offsets"][child]), abs=1e-9)
    # standing at the start: head (base of skull) about 1.5 m high, feet on the floor
    head = m["Head"][:10, 2]
    assert np.all((head > 1.35) & (head < 1.65))
    for foot in ("LeftToeBase", "RightToeBase", "LeftFoot", "RightFoot"):
        assert -0.05 < float(m[foot][:, 2].min()) < 0.15
    # zero-offset joints duplicate their parent's centre and are kept
    assert np.array_equal(m["LHipJoint"], m["Hips"])
    # end sites: one per leaf of the hierarchy
    full = read_motion(path, length_unit=CMU_UNIT, end_sites=True)
    n_end = path.read_text().count("End Site")
    assert full.n_markers == 31 + n_end
    assert full.n_frames == declared

"""Joint positions of a BVH file by an independent route: the ``bvh`` package's parser
and forward kinematics written here with scipy rotations (not motionreg's reader)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation


def fk_independent(path: Path) -> dict[str, np.ndarray]:
    """Joint positions (m, motionreg axes) from the ``bvh`` package's parse of the file
    and forward kinematics written here (scipy rotations), not our reader."""
    from bvh import Bvh

    with open(path) as fh:
        mocap = Bvh(fh.read())
    names = mocap.get_joints_names()
    n = mocap.nframes
    out: dict[str, np.ndarray] = {}
    glob: dict[str, Rotation] = {}
    for j in names:
        off = np.array(mocap.joint_offset(j), dtype=float)
        chans = mocap.joint_channels(j)
        vals = np.array(mocap.frames_joint_channels(j, chans), dtype=float)
        rot_ch = [c for c in chans if c.endswith("rotation")]
        rots = vals[:, [chans.index(c) for c in rot_ch]]
        local = Rotation.from_euler("".join(c[0] for c in rot_ch), rots, degrees=True)
        parent = mocap.joint_parent(j)
        if parent is None:
            pos_ch = [chans.index(c) for c in ("Xposition", "Yposition", "Zposition")]
            out[j] = off + vals[:, pos_ch]
            glob[j] = local
        else:
            pn = parent.name
            out[j] = out[pn] + glob[pn].apply(np.tile(off, (n, 1)))
            glob[j] = glob[pn] * local
    return {k: np.stack([v[:, 0], -v[:, 2], v[:, 1]], axis=-1) for k, v in out.items()}

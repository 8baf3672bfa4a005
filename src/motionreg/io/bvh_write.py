"""BVH files of joint-centre motions: writing (the skeleton from a body spec).

Skeleton
    The body's rigid links (:attr:`motionreg.body.BodySpec.links`) form a graph
    of the markers; a breadth-first spanning tree from ``root`` (default
    ``L5S1`` when present, else the body's anchor) gives the hierarchy.
    Every marker is a BVH joint. A marker with children holds, for each
    child, a zero-offset helper joint ``<marker>_to_<child>`` whose rotation
    points that child: so every link turns on its own, which branching
    joints (L5S1, the sternum) need, since the angles between their links
    change. The OFFSET of each marker joint is its link at frame 0 (the
    motion's first posture is the rest pose, all rotations zero there),
    with the link's mean length over the motion.

Rotations (the documented twist convention)
    Each helper joint's global rotation is the **minimal rotation** (no twist
    about the link) taking the link's frame-0 direction to its direction in
    the frame; its channels are that rotation relative to the parent's, as
    ``Zrotation Xrotation Yrotation`` in degrees (``R = Rz Rx Ry``). Marker
    joints carry zero rotations. Joint centres are therefore reproduced
    exactly when links are rigid (a predicted motion; to float precision,
    about 1e-9 m), and each link keeps its mean length otherwise. The twist
    of a segment about its own axis is not in joint centres; a mesh skinned
    on this skeleton shows no axial rotation.

Axes and units
    BVH is Y-up: the file's (X, Y, Z) are motionreg's (X, Z, -Y) (the inverse
    of the reader's ``z_up=True``). Lengths in metres by default
    (``length_unit``), read back with ``motionreg.read_motion(path)``.
"""

from __future__ import annotations

import os
from collections import deque
from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray
from scipy.spatial.transform import Rotation

from ..body import BodySpec, load_body
from ..errors import ShapeError, SpecError, UnknownMarkerError
from ..motion import Motion
from . import atomic_path, length_scale

__all__ = ["skeleton_tree", "write_bvh"]

FloatArray = NDArray[np.float64]


def skeleton_tree(markers: Sequence[str], links: Sequence[tuple[str, str]], root: str
                  ) -> dict[str, str | None]:
    """Parent of every marker in a breadth-first spanning tree of ``links`` from ``root``.

    Raises
    ------
    SpecError
        A marker that no link reaches, naming it.

    Examples
    --------
    >>> skeleton_tree(["A", "B", "C"], [("A", "B"), ("B", "C"), ("C", "A")], "A")
    {'A': None, 'B': 'A', 'C': 'A'}
    """
    if root not in markers:
        raise UnknownMarkerError(f"root {root!r} is not a marker; markers: {list(markers)}")
    adj: dict[str, list[str]] = {m: [] for m in markers}
    for a, b in links:
        if a in adj and b in adj:
            adj[a].append(b)
            adj[b].append(a)
    parent: dict[str, str | None] = {root: None}
    q = deque([root])
    while q:
        a = q.popleft()
        for b in adj[a]:
            if b not in parent:
                parent[b] = a
                q.append(b)
    lost = [m for m in markers if m not in parent]
    if lost:
        raise SpecError(f"markers {lost} are not connected to {root!r} by the body's links; "
                        "a BVH skeleton needs every marker linked")
    return {m: parent[m] for m in markers}


def _min_rotation(a: FloatArray, b: FloatArray) -> Rotation:
    """Minimal rotations taking unit vectors a (3,) to b (n, 3)."""
    a = np.broadcast_to(a, b.shape)
    axis = np.cross(a, b)
    s = np.linalg.norm(axis, axis=-1)
    c = np.sum(a * b, axis=-1)
    ang = np.arctan2(s, c)
    unit = np.zeros_like(axis)
    ok = s > 1e-12
    unit[ok] = axis[ok] / s[ok, None]
    anti = ~ok & (c < 0)
    if anti.any():  # half turn about any axis normal to a
        perp = np.cross(a[anti], [1.0, 0.0, 0.0])
        small = np.linalg.norm(perp, axis=-1) < 1e-6
        perp[small] = np.cross(a[anti][small], [0.0, 1.0, 0.0])
        unit[anti] = perp / np.linalg.norm(perp, axis=-1, keepdims=True)
    return Rotation.from_rotvec(unit * ang[:, None])


def write_bvh(motion: Motion, path: str | os.PathLike[str], *, body: BodySpec | str | None = None,
              root: str | None = None, length_unit: float | str = 1.0,
              precision: int = 10) -> None:
    """Write a joint-centre motion as BVH (see the module docstring; atomically).

    Parameters
    ----------
    motion : Motion
        Joint centres (m), no gaps.
    path : path-like
    body : BodySpec or str, optional
        The body whose links make the skeleton (default: the built-in whose
        markers the motion has, ``box-lift-23`` or ``upper-limb``).
    root : str, optional
        Root joint (default ``L5S1`` if present, else the body's anchor).
    length_unit : float or str, default 1.0
        Metres per file unit (``"cm"``: centimetres).
    precision : int, default 10
        Significant digits.

    Examples
    --------
    >>> import tempfile, pathlib
    >>> from motionreg.io import read_motion
    >>> mk = ["STRN", "SJC", "EJC", "WJC", "FTP"]
    >>> t = np.linspace(0, 1, 5)[:, None]
    >>> pos = np.zeros((5, 5, 3))
    >>> pos[:, 1] = [0.2, 0, 0]; pos[:, 2] = [0.2, 0, -0.3]
    >>> pos[:, 3] = pos[:, 2] + 0.27 * np.hstack([0 * t, np.sin(t), -np.cos(t)])
    >>> pos[:, 4] = pos[:, 3] + 0.1 * np.hstack([0 * t, np.sin(t), -np.cos(t)])
    >>> p = pathlib.Path(tempfile.mkdtemp()) / "arm.bvh"
    >>> write_bvh(Motion(pos, mk, rate=10.0), p, body="upper-limb")
    >>> back = read_motion(p).select(mk)
    >>> bool(np.abs(back.positions - pos).max() < 1e-8)
    True
    """
    if body is None:
        mk = set(motion.markers)
        body = next((b for b in ("box-lift-23", "upper-limb")
                     if set(load_body(b).markers) <= mk), None)
        if body is None:
            raise SpecError("give body= (a body spec or built-in name): no built-in body has "
                            f"the markers {list(motion.markers)}")
    spec = load_body(body) if isinstance(body, str) else body
    missing = [m for m in spec.markers if m not in motion]
    if missing:
        raise UnknownMarkerError(f"the BVH skeleton of body {spec.name!r} needs markers "
                                 f"{missing}; the motion has {list(motion.markers)}")
    pos = motion.select(list(spec.markers)).positions
    if not np.all(np.isfinite(pos)):
        raise ShapeError("the motion has gaps (NaN); fill them before writing BVH")
    markers = list(spec.markers)
    root = root or ("L5S1" if "L5S1" in markers else spec.anchor)
    parent = skeleton_tree(markers, spec.links, root)
    children: dict[str, list[str]] = {m: [] for m in markers}
    for m in markers:
        p = parent[m]
        if p is not None:
            children[p].append(m)
    idx = {m: i for i, m in enumerate(markers)}
    scale = length_scale(length_unit) if isinstance(length_unit, str) else float(length_unit)
    if not scale > 0:
        raise ShapeError(f"length_unit must be positive, got {length_unit!r}")
    # motionreg (x, y, z) -> BVH (x, z, -y)
    bvh_pos = np.stack([pos[..., 0], pos[..., 2], -pos[..., 1]], axis=-1) / scale
    n = bvh_pos.shape[0]
    glob: dict[str, Rotation] = {}   # global rotation of each helper joint
    local: dict[str, FloatArray] = {}
    offsets: dict[str, FloatArray] = {}

    def visit(m: str, parent_rot: Rotation) -> None:
        for c in children[m]:
            v = bvh_pos[:, idx[c]] - bvh_pos[:, idx[m]]
            length = np.linalg.norm(v, axis=-1)
            if np.any(length < 1e-9):
                raise ShapeError(f"link {m}-{c} has zero length in some frame")
            d0 = v[0] / length[0]
            offsets[c] = d0 * float(length.mean())
            g = _min_rotation(d0, v / length[:, None])
            helper = f"{m}_to_{c}"
            glob[helper] = g
            local[helper] = (parent_rot.inv() * g).as_euler("ZXY", degrees=True)
            visit(c, g)

    visit(root, Rotation.identity(n))
    lines = ["HIERARCHY", f"ROOT {root}", "{", "  OFFSET 0 0 0",
             "  CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation"]
    order: list[str] = [root]   # joints with channels, in file order

    def fmt(v: FloatArray) -> str:
        return " ".join(f"{x:.{precision}g}" for x in v)

    def emit(m: str, depth: int) -> None:
        ind = "  " * depth
        for c in children[m]:
            helper = f"{m}_to_{c}"
            lines.extend([f"{ind}JOINT {helper}", f"{ind}{{", f"{ind}  OFFSET 0 0 0",
                          f"{ind}  CHANNELS 3 Zrotation Xrotation Yrotation",
                          f"{ind}  JOINT {c}", f"{ind}  {{",
                          f"{ind}    OFFSET {fmt(offsets[c])}",
                          f"{ind}    CHANNELS 3 Zrotation Xrotation Yrotation"])
            order.extend([helper, c])
            if children[c]:
                emit(c, depth + 2)
            else:
                lines.extend([f"{ind}    End Site", f"{ind}    {{",
                              f"{ind}      OFFSET 0 0 0", f"{ind}    }}"])
            lines.extend([f"{ind}  }}", f"{ind}}}"])

    emit(root, 1)
    lines.append("}")
    dt = (motion.times[-1] - motion.times[0]) / (n - 1) if n > 1 else 1.0 / (motion.rate or 1.0)
    lines += ["MOTION", f"Frames: {n}", f"Frame Time: {dt:.10g}"]
    cols = [bvh_pos[:, idx[root]], np.zeros((n, 3))]
    for j in order[1:]:
        cols.append(local[j] if j in local else np.zeros((n, 3)))
    data = np.concatenate(cols, axis=1)
    body_txt = "\n".join(" ".join(f"{x:.{precision}g}" for x in row) for row in data)
    with atomic_path(path) as tmp:
        tmp.write_text("\n".join(lines) + "\n" + body_txt + "\n", encoding="utf-8")

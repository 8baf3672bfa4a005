"""What both decoders read from a fitted model: decode order, curve slots, input columns.

After a fit (or a load) :func:`build_layout` lays the fitted groups out once:
the body's decode steps of all groups in one order that respects each
group's dependencies (:func:`global_order`), a slot for every predicted curve
and scalar across the groups, per group its curves' coefficient columns by
basis, the slots the "plane" hand curves' ``r, cos, sin`` are written to, and
the input columns prediction reads (and which of them are numbers checked
against the body's bounds). The numpy reference (:mod:`.reference`) and the
compiled program (:mod:`.program`) both work on this layout.

Examples
--------
>>> from motionreg.body import load_body
>>> from motionreg.model.layout import global_order, step_id
>>> body = load_body("upper-limb")
>>> plan = body.plan({"task": "forward", "hand": "R"})
>>> [step_id(s)[0] for s in global_order({"g": plan})]
['anchor', 'primary', 'chain']
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from ..basis import BSplineBasis
from ..body import BodySpec, Step
from ..design import Design
from .encoding import XYZ
from .local import KernelLocal, Partition, SubModel

__all__ = ["Layout", "build_layout", "global_order", "step_id"]


def step_id(s: Step) -> tuple[str, str]:
    """A decode step's identity across groups: its kind and its chain or marker.

    Examples
    --------
    >>> from motionreg.body import load_body
    >>> plan = load_body("upper-limb").plan({"task": "forward", "hand": "R"})
    >>> [step_id(s) for s in plan]
    [('anchor', ''), ('primary', ''), ('chain', 'arm')]
    """
    if s.kind in ("anchor", "primary"):
        return (s.kind, "")
    spec = s.spec
    return (str(s.kind), str(getattr(spec, "name", None) or getattr(spec, "marker", "")))


def global_order(plans: Mapping[str, list[Step]]) -> list[Step]:
    """Steps of all plans in one order that respects every plan's dependencies.

    Examples
    --------
    >>> from motionreg.body import load_body
    >>> body = load_body("box-lift-23")
    >>> plans = {p: body.plan({"phase": p}) for p in ("to_shelf", "reach_back")}
    >>> order = global_order(plans)
    >>> [step_id(s)[0] for s in order][:2]
    ['anchor', 'primary']
    """
    level: dict[tuple[str, str], int] = {}
    first: dict[tuple[str, str], tuple[int, Step]] = {}
    counter = 0
    for steps in plans.values():
        for i, s in enumerate(steps):
            sid = step_id(s)
            level[sid] = max(level.get(sid, 0), i)
            if sid not in first:
                first[sid] = (counter, s)
                counter += 1
    return [first[sid][1] for sid in sorted(first, key=lambda k: (level[k], first[k][0]))]


@dataclass
class Layout:
    """A fitted model laid out for decoding (see the module docstring).

    Attributes
    ----------
    plans : dict of str to list of Step
        Each group's decode steps.
    order : list of Step
        The steps of all groups in one dependency-respecting order.
    midx : dict of str to int
        Column of every body marker in the positions.
    curve_index, scalar_index : dict of str to int
        Slot of every predicted curve and scalar (all groups).
    curve_blocks : dict of str to list
        Per group, ``(basis, coefficient columns (K_b, m_b), slots (K_b,))``.
    scalar_slots : dict of str to ndarray
        Per group, the slot of each of its scalar responses.
    plane_slots : dict of str to list of tuple
        Per group, ``(x1, x2, r, cos, sin)`` slots of its "plane" hand curves.
    shared_design : bool
        Every group has the same design (one design matrix per prediction).
    input_columns : set of str
        The prediction inputs the model reads.
    numeric_inputs : list of str
        Inputs read as numbers (finite, within the body's bounds).
    optional_inputs : set of str
        Inputs that may be NaN in a row (secondary ends, box widths).

    Examples
    --------
    >>> import warnings; warnings.simplefilter("ignore")
    >>> from motionreg.model import MotionModel
    >>> from motionreg.synth import make_box_lifts
    >>> data = make_box_lifts(3, 3, seed=0, progress=False)
    >>> model = MotionModel("box-lift-23", formula="stature_m + target_z", shrinkage=0.0,
    ...                     hand_curves="polar").fit(data, progress=False)
    >>> lay = model.layout_
    >>> sorted(lay.plans) == sorted(model.submodels_), "stature_m" in lay.input_columns
    (True, True)
    """

    plans: dict[str, list[Step]]
    order: list[Step]
    midx: dict[str, int]
    curve_index: dict[str, int]
    scalar_index: dict[str, int]
    curve_blocks: dict[str, list[tuple[BSplineBasis, NDArray[np.intp], NDArray[np.intp]]]]
    scalar_slots: dict[str, NDArray[np.intp]]
    plane_slots: dict[str, list[tuple[int, int, int, int, int]]]
    shared_design: bool
    input_columns: set[str]
    numeric_inputs: list[str]
    optional_inputs: set[str]


def build_layout(body: BodySpec, groups: list[tuple[str, ...]],
                 submodels: Mapping[str, list[SubModel]], length_design: Design,
                 local: Partition | KernelLocal | None) -> Layout:
    """Lay out a fitted model (its body, groups, sub-models, length design, local model).

    Examples
    --------
    >>> import warnings; warnings.simplefilter("ignore")
    >>> from motionreg.model import MotionModel
    >>> from motionreg.synth import make_box_lifts
    >>> data = make_box_lifts(3, 3, seed=0, progress=False)
    >>> model = MotionModel("box-lift-23", formula="stature_m + target_z", shrinkage=0.0,
    ...                     hand_curves="polar").fit(data, progress=False)
    >>> lay = build_layout(model.body_, model.groups_, model.submodels_, model.length_design_,
    ...                    None)
    >>> lay.curve_index == model.layout_.curve_index
    True
    """
    plans = {("|".join(g)): body.plan(dict(zip(body.group_by, g, strict=True)))
             for g in groups}
    curve_blocks: dict[str, list[tuple[BSplineBasis, NDArray[np.intp], NDArray[np.intp]]]] = {}
    curve_index: dict[str, int] = {}
    scalar_index: dict[str, int] = {}
    scalar_slots: dict[str, NDArray[np.intp]] = {}
    for gk, subs in submodels.items():
        reg = subs[0].reg
        by_basis: dict[BSplineBasis, list[int]] = {}
        for k, b in enumerate(reg.bases_):
            by_basis.setdefault(b, []).append(k)
        blocks = []
        for b, ks in by_basis.items():
            sel = np.array([np.arange(reg.coef_slices_[k].start, reg.coef_slices_[k].stop)
                            for k in ks], dtype=np.intp)
            slots = np.array([curve_index.setdefault(subs[0].curve_names[k], len(curve_index))
                              for k in ks], dtype=np.intp)
            blocks.append((b, sel, slots))
        curve_blocks[gk] = blocks
        scalar_slots[gk] = np.array(
            [scalar_index.setdefault(nm, len(scalar_index)) for nm in subs[0].scalar_names],
            dtype=np.intp)
    # groups with "plane" hand curves: the decoder's r, cos, sin slots, from x1, x2
    plane_slots: dict[str, list[tuple[int, int, int, int, int]]] = {}
    ci = curve_index
    for gk, subs in submodels.items():
        for m in [body.primary, *(t.marker for t in body.trajectories)]:
            if f"{m}.x1" in subs[0].curve_names:
                r, c, s_ = (ci.setdefault(f"{m}.{k}", len(ci)) for k in ("r", "cos", "sin"))
                plane_slots.setdefault(gk, []).append((ci[f"{m}.x1"], ci[f"{m}.x2"], r, c, s_))
    # every group with the same design: one design matrix per prediction chunk
    designs = {json.dumps(subs[0].reg.design_.to_dict(), sort_keys=True, default=str)
               for subs in submodels.values()}
    # the input columns prediction reads (others in a table are ignored)
    wanted = {f"{p}_{a}" for p in ("anchor", "start", "target") for a in XYZ}
    wanted |= set(body.group_by) | set(length_design.variables)
    wanted |= {f"{t.marker}_{e}_{a}" for t in body.trajectories
               for e in ("start", "target") for a in XYZ}
    wanted |= {a.length_column for a in body.attachments if a.length_column}
    for subs in submodels.values():
        wanted |= set(subs[0].reg.design_.variables)
    local_cols: set[str] = set()
    if isinstance(local, Partition):
        local_cols = {local.column}
    elif isinstance(local, KernelLocal):
        local_cols = set(local.columns)
    wanted |= local_cols
    # the inputs read as numbers (checked finite, within the body's bounds)
    numeric = {c for c in wanted if c.split("_")[-1] in XYZ and (
        c.startswith(("anchor_", "start_", "target_")) or "_start_" in c or "_target_" in c)}
    numeric |= {a.length_column for a in body.attachments if a.length_column}
    numeric |= local_cols
    for d in [length_design, *(subs[0].reg.design_ for subs in submodels.values())]:
        numeric |= set(d.numeric_variables)
    # may be NaN in a row: secondary ends (then predicted) and box widths (checked per group)
    optional: set[str] = {c for c in numeric if "_start_" in c or "_target_" in c}
    optional |= {a.length_column for a in body.attachments if a.length_column}
    return Layout(plans=plans, order=global_order(plans),
                  midx={m: j for j, m in enumerate(body.markers)}, curve_index=curve_index,
                  scalar_index=scalar_index, curve_blocks=curve_blocks,
                  scalar_slots=scalar_slots, plane_slots=plane_slots,
                  shared_design=len(designs) == 1, input_columns=wanted,
                  numeric_inputs=sorted(numeric - set(body.group_by)),
                  optional_inputs=optional)

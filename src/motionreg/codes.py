"""Integer codes and table layouts shared by the numpy decoders and the compiled kernels.

Defined once, here, in a module that does not import numba: the chain's node
table (:attr:`motionreg.stretchpivot.Chain.node_table`) and the whole-body decode
program (:class:`motionreg.model.program.Program`) are built with these values by
numpy code, and read with the same values by :mod:`motionreg.kernels` (numba
treats module-level integers as compile-time constants).

Examples
--------
>>> from motionreg import codes
>>> codes.N_NODE, codes.N_PROG
(7, 19)
>>> codes.OP_CHAIN, codes.KIND_STRETCH_PIVOT
(6, 2)
"""

from __future__ import annotations

__all__ = [
    "KIND_PIVOT",
    "KIND_STRETCH",
    "KIND_STRETCH_PIVOT",
    "NODE_DISTAL",
    "NODE_KIND",
    "NODE_MEDIAL",
    "NODE_N_STRETCH",
    "NODE_OFFSET",
    "NODE_PROXIMAL",
    "NODE_VAR_DISTAL",
    "N_NODE",
    "N_PROG",
    "OP_ANCHOR_CARTESIAN",
    "OP_ANCHOR_FIXED",
    "OP_ATTACHMENT",
    "OP_CARTESIAN",
    "OP_CHAIN",
    "OP_CODES",
    "OP_OPEN",
    "OP_PRIMARY",
    "OP_TRAJECTORY",
    "PROG_C0",
    "PROG_CHAIN",
    "PROG_CLAMP",
    "PROG_EXTRA",
    "PROG_GIVEN",
    "PROG_LEN",
    "PROG_MARKER",
    "PROG_OP",
    "PROG_REF",
    "PROG_S0",
    "PROG_STEP",
]

# ---------------------------------------------------------------- chain node table
#: Node kinds (a node places one medial marker between its proximal and distal).
KIND_PIVOT = 0  # both sides single links: only the pivot normal
KIND_STRETCH = 1  # one side a single link, the other a sub-chain: one stretch value
KIND_STRETCH_PIVOT = 2  # both sides sub-chains: two stretch values

# columns of the node table, shape (n_nodes, N_NODE), nodes in pre-order
NODE_KIND = 0
NODE_PROXIMAL = 1  # chain marker index of the node's proximal end
NODE_MEDIAL = 2  # ... of the medial it places
NODE_DISTAL = 3  # ... of its distal end
NODE_OFFSET = 4  # first parameter of the node in the chain's parameter vector
NODE_N_STRETCH = 5  # stretch values of the node (0, 1 or 2; then 3 normal components)
NODE_VAR_DISTAL = 6  # stretch node: 1 if the distal side's span varies
N_NODE = 7

# ---------------------------------------------------------------- decode program
#: Operations of the whole-body program, one per decode step (open chains: per link).
OP_ANCHOR_FIXED = 0
OP_ANCHOR_CARTESIAN = 1
OP_PRIMARY = 2
OP_TRAJECTORY = 3
OP_CARTESIAN = 4
OP_ATTACHMENT = 5
OP_CHAIN = 6
OP_OPEN = 7
#: The operation of each step kind of :meth:`motionreg.body.BodySpec.plan`.
OP_CODES = {"anchor_fixed": OP_ANCHOR_FIXED, "anchor_cartesian": OP_ANCHOR_CARTESIAN,
            "primary": OP_PRIMARY, "trajectory": OP_TRAJECTORY, "cartesian": OP_CARTESIAN,
            "attachment": OP_ATTACHMENT, "chain": OP_CHAIN, "open": OP_OPEN}

# columns of the program table, shape (n_ops, N_PROG)
PROG_OP = 0
PROG_STEP = 1  # liveness column (one per body step; an open chain has several rows)
PROG_MARKER = 2  # marker written (chain: -1)
PROG_REF = 3  # reference marker (relative_to / to / previous marker of an open link)
PROG_C0 = 4  # curve slots: PROG_C0 .. PROG_C0 + 3
PROG_S0 = 8  # scalar slots: PROG_S0 .. PROG_S0 + 5 (trajectory offsets, length)
PROG_LEN = 14  # link-length column (open link) or -1
PROG_EXTRA = 15  # column of the given attachment lengths, or -1
PROG_GIVEN = 16  # trajectory: index j of given[:, 2 j] (start), given[:, 2 j + 1] (target)
PROG_CHAIN = 17  # chain index into the chain tables
PROG_CLAMP = 18  # chain: 1 if its distal may be clamped, 0 if out of reach is an error
N_PROG = 19

"""From trajectories to answers: joint angles, back load and the lifting index.

One module per concept, all usable on recorded and predicted motions (a
:class:`~motionreg.Motion`, or a ``predict_positions`` batch of shape
(n_motions, n_frames, n_markers, 3)):

- :mod:`~motionreg.analysis.angles`: joint angles from joint centres
  (conventions in its docstring).
- :mod:`~motionreg.analysis.backload`: the static L5/S1 moment and
  compression (de Leva 1996 segments).
- :mod:`~motionreg.analysis.niosh`: the revised NIOSH lifting equation.
- :mod:`~motionreg.analysis.batch`: angles and back load of a batch in one pass.
- :mod:`~motionreg.analysis.report`: the CSV, figures and HTML report of
  ``motionreg analyze``.
"""

from __future__ import annotations

from .angles import ANGLES, angle_array, angle_names, angles
from .backload import back_load, back_load_array, default_body_mass, upper_body_segments
from .batch import analyse_batch
from .niosh import NioshDomainWarning, lifting_index, motion_lifting_index

__all__ = [
    "ANGLES",
    "NioshDomainWarning",
    "analyse_batch",
    "angle_array",
    "angle_names",
    "angles",
    "back_load",
    "back_load_array",
    "default_body_mass",
    "lifting_index",
    "motion_lifting_index",
    "upper_body_segments",
]

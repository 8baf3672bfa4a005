"""Figures, animations and the HTML viewer.

The public functions are importable from here; submodules (and matplotlib)
are imported only when one of them is first used:

- :func:`write_viewer` (:mod:`motionreg.viz.viewer`): an interactive,
  self-contained HTML stick-figure viewer;
- :func:`animate` (:mod:`motionreg.viz.animate`): stick-figure animations;
- :func:`plot_path_curves`, :func:`plot_beta`, :func:`plot_mean_band`
  (:mod:`motionreg.viz.curves`): path curves of many motions (Faraway 2003,
  Figure 1), coefficient functions and mean curves with bands;
- :func:`draw_stick_figure`, :func:`contact_sheet`, :func:`plot_curves`,
  :func:`plot_radial_deviation` (:mod:`motionreg.viz.sticks`): stick figures
  and radial-deviation plots of motions.
"""

from __future__ import annotations

import importlib
import sys
import types
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from .animate import animate
    from .bundle import write_sample_viewer
    from .curves import (
        beta_curves,
        mean_band_curves,
        path_curves,
        plot_beta,
        plot_mean_band,
        plot_path_curves,
    )
    from .sticks import contact_sheet, draw_stick_figure, plot_curves, plot_radial_deviation
    from .viewer import write_viewer

__all__ = [
    "animate",
    "beta_curves",
    "contact_sheet",
    "draw_stick_figure",
    "mean_band_curves",
    "path_curves",
    "plot_beta",
    "plot_curves",
    "plot_mean_band",
    "plot_path_curves",
    "plot_radial_deviation",
    "write_sample_viewer",
    "write_viewer",
]

_WHERE = {
    "animate": "animate",
    "beta_curves": "curves",
    "contact_sheet": "sticks",
    "draw_stick_figure": "sticks",
    "plot_curves": "sticks",
    "plot_radial_deviation": "sticks",
    "mean_band_curves": "curves",
    "path_curves": "curves",
    "plot_beta": "curves",
    "plot_mean_band": "curves",
    "plot_path_curves": "curves",
    "write_sample_viewer": "bundle",
    "write_viewer": "viewer",
}


class _Package(types.ModuleType):
    """This package: a public function keeps its name when its submodule is imported.

    ``animate`` is both a function and the submodule that defines it; importing the
    submodule (``from motionreg.viz.animate import ...``) would otherwise bind the
    module to ``motionreg.viz.animate``, and ``motionreg.viz.animate(...)`` would
    fail with "module is not callable".
    """

    def __setattr__(self, name: str, value: Any) -> None:
        if name in _WHERE and isinstance(value, types.ModuleType):
            return  # the submodule stays reachable through sys.modules
        super().__setattr__(name, value)


sys.modules[__name__].__class__ = _Package


def __getattr__(name: str) -> Any:
    module = _WHERE.get(name)
    if module is None:
        raise AttributeError(f"module 'motionreg.viz' has no attribute {name!r}")
    return getattr(importlib.import_module(f"{__name__}.{module}"), name)


def __dir__() -> list[str]:
    return sorted([*globals(), *__all__])

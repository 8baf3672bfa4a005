"""Figures, animations and the HTML viewer.

Submodules import matplotlib only when a plotting function is called.
"""

from __future__ import annotations

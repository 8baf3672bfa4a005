"""Every public class and function of motionreg has a numpydoc Examples section that runs.

The Examples themselves run as doctests in the same ``python -m pytest`` (pyproject:
``--doctest-modules``, testpaths ``motionreg``); this test makes sure none is missing, so
new code cannot drop them.
"""

from __future__ import annotations

import importlib
import inspect
import pkgutil
import re
from types import ModuleType

import pytest

import motionreg

# Modules still allowed without Examples (none: every public module is checked). A module
# may be listed here only while it is being rewritten, with the issue that rewrites it.
BEING_REWRITTEN: set[str] = set()
BEING_REWRITTEN_PACKAGES: tuple[str, ...] = ()

_SECTION = re.compile(r"^Examples\n-{8,}\n(?P<body>.*?)(?=^\S[^\n]*\n-{3,}\n|\Z)", re.M | re.S)


def _public_modules() -> list[str]:
    names = ["motionreg"]
    for info in pkgutil.walk_packages(motionreg.__path__, "motionreg."):
        if any(part.startswith("_") for part in info.name.split(".")[1:]):
            continue
        names.append(info.name)
    return sorted(names)


def _exempt(module: str) -> bool:
    return module in BEING_REWRITTEN or module.startswith(BEING_REWRITTEN_PACKAGES)


def _public_api(module: ModuleType) -> dict[str, object]:
    """The module's classes and functions: those in ``__all__`` and those defined in it."""
    found: dict[str, object] = {}
    listed = set(getattr(module, "__all__", ()))
    for name, obj in vars(module).items():
        if name.startswith("_") or not (inspect.isclass(obj) or inspect.isfunction(obj)):
            continue
        defined_here = getattr(obj, "__module__", None) == module.__name__
        if defined_here or (name in listed and obj.__module__.startswith("motionreg")):
            found[name] = obj
    return found


def _examples(obj: object) -> str | None:
    """The body of the docstring's Examples section, or None without one."""
    doc = inspect.getdoc(obj) or ""
    match = _SECTION.search(doc)
    return None if match is None else match.group("body")


def test_the_section_finder_finds_and_misses() -> None:
    """The checker itself: a section with a run example counts, others do not."""

    def good() -> None:
        """Do.

        Examples
        --------
        >>> 1 + 1
        2
        """

    def absent() -> None:
        """Do.

        Notes
        -----
        >>> 1 + 1
        2
        """

    def wrong_order() -> None:
        """Do.

        Examples
        --------
        Nothing here.

        Notes
        -----
        >>> 1 + 1
        2
        """

    body = _examples(good)
    assert body is not None and ">>> 1 + 1" in body
    assert _examples(absent) is None
    body = _examples(wrong_order)
    assert body is not None and ">>>" not in body


MODULES = _public_modules()


def test_the_public_modules_are_found() -> None:
    for name in ("motionreg.io.csv", "motionreg.viz.viewer", "motionreg.datasets.folder",
                 "motionreg.regression", "motionreg.errors"):
        assert name in MODULES
    assert not any("._" in name for name in MODULES)


@pytest.mark.parametrize("module_name", [m for m in MODULES if not _exempt(m)])
def test_every_public_class_and_function_has_examples(module_name: str) -> None:
    module = importlib.import_module(module_name)
    missing = []
    for name, obj in _public_api(module).items():
        if getattr(obj, "__module__", None) != module_name:
            continue  # re-exported: checked where it is defined
        body = _examples(obj)
        if body is None:
            missing.append(f"{name}: no Examples section")
            continue
        runs = [line for line in body.splitlines()
                if line.lstrip().startswith(">>>") and "+SKIP" not in line]
        if not runs:
            missing.append(f"{name}: an Examples section without a '>>>' line that runs")
    assert not missing, f"{module_name}: " + "; ".join(missing)


def test_the_exemptions_are_still_needed() -> None:
    """An exempt module that has all its Examples should leave the list."""
    done = []
    for module_name in BEING_REWRITTEN:
        try:
            module = importlib.import_module(module_name)
        except ImportError:
            continue
        api = {n: o for n, o in _public_api(module).items()
               if getattr(o, "__module__", None) == module_name}
        if api and all(_examples(o) is not None for o in api.values()):
            done.append(module_name)
    assert not done, f"remove from BEING_REWRITTEN, they have all their Examples: {done}"

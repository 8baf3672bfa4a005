"""motionreg.viz: every public name is importable from the package, lazily."""

from __future__ import annotations

import subprocess
import sys

import pytest

import motionreg.viz as viz


def test_public_names_resolve_to_their_modules() -> None:
    for name in viz.__all__:
        obj = getattr(viz, name)
        assert callable(obj), name
        assert obj.__module__ == f"motionreg.viz.{viz._WHERE[name]}", name
    assert set(viz.__all__) <= set(dir(viz))
    with pytest.raises(AttributeError, match="has no attribute 'plot_everything'"):
        viz.plot_everything  # noqa: B018


def test_a_function_named_like_its_module_stays_the_function() -> None:
    """``animate`` is a function and a submodule: importing the submodule first (as
    ``from motionreg.viz.animate import ...`` does) must not shadow the function."""
    code = ("import motionreg.viz.animate, motionreg.viz as v, types; "
            "print(isinstance(v.animate, types.FunctionType), v.animate.__name__)")
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=600, check=True)
    assert res.stdout.split() == ["True", "animate"]
    from motionreg.viz import animate

    assert callable(animate) and animate.__module__ == "motionreg.viz.animate"


def test_importing_the_package_does_not_import_matplotlib() -> None:
    code = ("import sys, motionreg, motionreg.viz; "
            "print('matplotlib' in sys.modules, 'motionreg.viz.curves' in sys.modules)")
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=600, check=True)
    assert res.stdout.split() == ["False", "False"]

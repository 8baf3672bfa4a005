"""Compiled (numba) decoders, one per concept, beside the numpy reference.

- :mod:`.chain`: one chain in stretch pivot coordinates (the reference is
  :meth:`motionreg.stretchpivot.Chain.decode_full`);
- :mod:`.path`: one hand path from ``v, r, cos, sin`` (reference:
  :func:`motionreg.trajectory.decode`);
- :mod:`.program`: a fitted model's whole-body decode program, and the fused
  row kernel of batch prediction (reference: :mod:`motionreg.model.reference`);
- :mod:`.analysis`: joint angles and static back load of a batch (reference:
  :mod:`motionreg.analysis.angles`, :mod:`motionreg.analysis.backload`).

This package's ``__init__`` does not import numba: :func:`load` imports the
kernel modules at the first compiled decode, and :func:`run` announces on one
line on stderr a compilation that numba's cache cannot spare (the first use
after installation, about a minute on two cores), with the time it took. Which
implementation runs is chosen by :mod:`motionreg.backend`.

Examples
--------
>>> from motionreg import kernels
>>> isinstance(kernels.importable(), bool)
True
"""

from __future__ import annotations

import importlib.util
import os
import sys
import threading
import time
from pathlib import Path
from types import ModuleType
from typing import Any, NamedTuple

import numpy as np
from numpy.typing import NDArray

__all__ = ["Kernels", "as_rows", "cached", "error", "importable", "load", "loaded", "ready",
           "run"]


class Kernels(NamedTuple):
    """The compiled kernel modules (numba imported).

    Examples
    --------
    >>> Kernels._fields
    ('chain', 'path', 'program', 'analysis')
    """

    chain: ModuleType
    path: ModuleType
    program: ModuleType
    analysis: ModuleType


_loaded: Kernels | None = None
_error: str | None = None
_on_disk: dict[tuple[str, str], bool] = {}
_ready: set[tuple[str, str]] = set()  # kernels that ran in this process
_compile_lock = threading.Lock()


def importable() -> bool:
    """Whether numba can be imported at all (without importing it).

    Examples
    --------
    >>> importable() == (load() is not None)
    True
    """
    return _error is None and importlib.util.find_spec("numba") is not None


def load() -> Kernels | None:
    """Import the kernel modules (and numba) once; None when numba cannot be used.

    Returns
    -------
    Kernels or None
        The modules; None (and :func:`error` says why) when numba is missing
        or incompatible with this numpy.

    Examples
    --------
    >>> k = load()
    >>> k is None or k.chain.__name__ == "motionreg.kernels.chain"
    True
    """
    global _loaded, _error
    if _loaded is None and _error is None:
        try:
            from . import analysis, chain, path, program
        except ImportError as exc:  # numba missing or incompatible with this numpy
            _error = f"{type(exc).__name__}: {exc}"
        else:
            _loaded = Kernels(chain, path, program, analysis)
    return _loaded


def loaded() -> Kernels | None:
    """The kernel modules if :func:`load` has imported them, else None (imports nothing).

    Examples
    --------
    >>> _ = load()
    >>> loaded() is load()  # imported once; loaded() never imports
    True
    """
    return _loaded


def error() -> str | None:
    """Why :func:`load` returned None (None if it did not).

    Examples
    --------
    >>> error() is None or isinstance(error(), str)  # why numba cannot be used, if it cannot
    True
    """
    return _error


def _cache_dirs(module: str) -> list[Path]:
    custom = os.environ.get("NUMBA_CACHE_DIR")
    if custom:
        return [Path(custom)]
    spec = importlib.util.find_spec(f"motionreg.kernels.{module}")
    if spec is None or spec.origin is None:
        return []
    return [Path(spec.origin).parent / "__pycache__"]


def cached(module: str, function: str) -> bool:
    """Whether numba's on-disk cache holds compiled code of ``module.function``.

    Parameters
    ----------
    module : {"chain", "path", "program"}
    function : str
        A kernel's name, e.g. ``"predict_rows"``.

    Returns
    -------
    bool
        An index file ``<module>.<function>-*.nbi`` exists beside the module
        (or under ``NUMBA_CACHE_DIR``).

    Examples
    --------
    >>> isinstance(cached("chain", "decode_chain"), bool)
    True
    """
    key = (module, function)
    if key not in _on_disk:  # asked once per process (a glob of the cache directory)
        pattern = f"{module}.{function}-*.nbi"
        _on_disk[key] = any(any(d.rglob(pattern)) for d in _cache_dirs(module) if d.exists())
    return _on_disk[key]


def run(module: str, function: str, *args: Any) -> Any:
    """Call a compiled kernel, announcing (one line on stderr) a compilation and its time.

    Parameters
    ----------
    module, function : str
        As for :func:`cached`.
    *args
        The kernel's arguments.

    Returns
    -------
    object
        What the kernel returns.

    Examples
    --------
    >>> import numpy as np
    >>> from motionreg.stretchpivot import Chain
    >>> ch = Chain(["P", "M", "D"])
    >>> X, bad = run("chain", "decode_chain", np.array([[0.0, 0.0, 1.0]]), np.zeros((1, 3)),
    ...              np.array([[1.0, 0.0, 0.0]]), np.array([[0.6, 0.6]]),
    ...              np.zeros(1, dtype=np.int64), ch.node_table, 3, 1e-12, 1e-11)
    >>> round(float(np.linalg.norm(X[0, 1] - X[0, 0])), 12), bool(bad[0])  # exact length
    (0.6, False)
    """
    k = load()
    if k is None:  # pragma: no cover - callers check load() first
        raise RuntimeError(f"numba cannot be used: {_error}")
    fn = getattr(getattr(k, module), function)
    key = (module, function)
    if key in _ready:  # the common case: a set lookup (numba's .signatures costs ~16 us)
        return fn(*args)
    if fn.signatures or cached(module, function):
        out = fn(*args)
    else:
        with _compile_lock:  # one thread compiles and says so; the others wait for it
            out = fn(*args) if fn.signatures else _compile_and_run(module, fn, args)
    _ready.add(key)
    return out


def ready(module: str, function: str) -> bool:
    """Whether the kernel has run in this process (so it is compiled: no wait).

    Examples
    --------
    >>> ready("program", "no_such_kernel")
    False
    """
    return (module, function) in _ready


def _compile_and_run(module: str, fn: Any, args: tuple[Any, ...]) -> Any:
    print(f"motionreg: compiling the {module} decoder with numba (about a minute on 2 cores, "
          "once after installation; cached from then on) ...", end="", file=sys.stderr,
          flush=True)
    t0 = time.perf_counter()
    ok = False
    try:
        out = fn(*args)
        ok = True
    finally:
        print(f" {'done' if ok else 'failed'} in {time.perf_counter() - t0:.1f} s",
              file=sys.stderr, flush=True)
    return out


def as_rows(x: NDArray[np.float64], lead: tuple[int, ...], n: int,
            trailing: tuple[int, ...]) -> NDArray[np.float64]:
    """``x`` broadcast to ``(*lead, *trailing)`` as a C-contiguous writable ``(n, *trailing)``.

    The flat, contiguous form the kernels take (``n = prod(lead)``).

    Examples
    --------
    >>> import numpy as np
    >>> as_rows(np.zeros(3), (2, 4), 8, (3,)).shape
    (8, 3)
    """
    if x.shape[: x.ndim - len(trailing)] != lead:
        x = np.broadcast_to(x, (*lead, *trailing))
    return np.require(x.reshape(n, *trailing), np.float64, ("C", "W"))

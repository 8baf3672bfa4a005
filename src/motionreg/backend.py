"""Which implementation decodes: the numpy reference or the compiled kernels.

Every decoding function takes ``backend=`` (``"auto"``, ``"numpy"`` or
``"numba"``); None means the backend of the current context, which
:func:`use_backend` sets for a block of code (a :class:`contextvars.ContextVar`:
per thread and per task, restored on exit; there is no module-level switch).

``"auto"`` uses the compiled kernels when they are already compiled (in this
process, or in numba's on-disk cache) or when the request is large enough that
compiling pays (:data:`COMPILE_WORTH` frames); a small request on a fresh
installation runs on the numpy reference instead of waiting about a minute
for numba. Both give the same results to rounding (about 1e-15 of the
positions).

Examples
--------
>>> from motionreg.backend import current, use_backend
>>> current()
'auto'
>>> with use_backend("numpy"):
...     current()
'numpy'
>>> current()
'auto'
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from contextvars import ContextVar
from typing import Literal, get_args

from . import kernels
from .errors import SpecError

__all__ = ["BACKENDS", "COMPILE_WORTH", "Backend", "current", "resolve", "use_backend"]

Backend = Literal["auto", "numpy", "numba"]
#: The accepted backend names.
BACKENDS: tuple[str, ...] = get_args(Backend)
#: Frames (rows x frames) from which ``"auto"`` compiles rather than decode in numpy
#: when nothing is compiled yet: the numpy reference decodes a 23-marker lift frame
#: in about 0.2 ms, so this many take about as long as the compilation (~60 s).
COMPILE_WORTH = 300_000

_current: ContextVar[str] = ContextVar("motionreg_backend", default="auto")


def check(backend: str) -> Backend:
    """``backend`` if it names a backend, else a SpecError listing them.

    Examples
    --------
    >>> check("numpy")
    'numpy'
    >>> check("cuda")
    Traceback (most recent call last):
    ...
    motionreg.errors.SpecError: backend must be one of ['auto', 'numpy', 'numba'], got 'cuda'
    """
    if backend not in BACKENDS:
        raise SpecError(f"backend must be one of {list(BACKENDS)}, got {backend!r}")
    return backend  # type: ignore[return-value]


def current() -> Backend:
    """The backend of the current context (``"auto"`` unless :func:`use_backend` set one).

    Examples
    --------
    >>> with use_backend("numba"):
    ...     current()
    'numba'
    """
    return check(_current.get())


@contextmanager
def use_backend(backend: Backend) -> Iterator[None]:
    """Decode with ``backend`` inside the ``with`` block (this thread or task only).

    Parameters
    ----------
    backend : {"auto", "numpy", "numba"}

    Examples
    --------
    >>> import numpy as np
    >>> from motionreg import trajectory
    >>> from motionreg.backend import use_backend
    >>> c = np.zeros((4, 5)); c[0] = 1.0; c[2] = 1.0
    >>> with use_backend("numpy"):
    ...     path = trajectory.decode(c, [0, 0, 0], [1, 0, 0])
    >>> path[:, 0].round(3).tolist()
    [0.0, 0.25, 0.5, 0.75, 1.0]
    """
    token = _current.set(check(backend))
    try:
        yield
    finally:
        _current.reset(token)


def resolve(backend: str | None, *, module: str, function: str,
            frames: int = 0) -> kernels.Kernels | None:
    """The compiled kernels to decode with, or None for the numpy reference.

    Parameters
    ----------
    backend : {"auto", "numpy", "numba"} or None
        None: :func:`current`.
    module, function : str
        The kernel that would run (``kernels.cached`` is asked about it).
    frames : int
        Size of the request (rows times frames), for ``"auto"``.

    Returns
    -------
    Kernels or None

    Raises
    ------
    SpecError
        An unknown backend, or ``"numba"`` where numba cannot be used.

    Examples
    --------
    >>> resolve("numpy", module="chain", function="decode_chain") is None  # the reference
    True
    >>> with use_backend("numpy"):
    ...     resolve(None, module="path", function="decode_paths", frames=10**9) is None
    True
    """
    be = current() if backend is None else check(backend)
    if be == "numpy":
        return None
    if be == "numba":
        k = kernels.load()
        if k is None:
            raise SpecError(f"backend 'numba' requested but numba cannot be used "
                            f"({kernels.error()})")
        return k
    if not kernels.importable():
        return None
    if kernels.ready(module, function) or frames >= COMPILE_WORTH or kernels.cached(
            module, function):
        return kernels.load()
    return None

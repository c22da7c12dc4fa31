"""numba's ``njit`` for the compiled kernels, with numba's target set up without ``scipy.linalg``.

Every compiled module of the package (``rk45``, ``dop853``, ``finish``) takes ``njit`` from
here instead of from numba. The reason is start-up time: the first dispatch of any jitted
function in a process (even one loaded from numba's on-disk cache) initialises numba's CPU
target, which imports ``numba.np.arraymath``; that module checks at import whether BLAS is
available by importing ``scipy.linalg.cython_blas``, i.e. all of ``scipy.linalg`` (~0.15 s of
CPU, more than a tenth of ``attitude propagate``'s whole run). The kernels here are scalar
loops that call no BLAS, so the check is answered instead by looking for the ``cython_blas``
extension file of the installed scipy, without importing it (:func:`blas_available`); numba
still runs its full check (``ensure_blas``, with its BLAS integer-width guard) whenever it
compiles a function that does use BLAS (``np.dot``, ``np.linalg``), and ``scipy.linalg`` is
imported normally by whoever needs it. If numba's internals differ from what this expects,
numba is imported unchanged (only the start-up time is affected).

``benchmarks/bench_startup.py`` measures the effect; ``tests/test_startup.py`` checks that a
kernel runs without importing ``scipy.linalg`` and that BLAS still works in numba afterwards.
"""

from __future__ import annotations

import importlib.machinery
import importlib.util
import sys
from pathlib import Path

__all__ = ["blas_available", "njit"]


def blas_available() -> bool:
    """True if the installed scipy ships ``scipy.linalg.cython_blas`` (not imported here)."""
    spec = importlib.util.find_spec("scipy")  # imports nothing of scipy's
    if spec is None or not spec.submodule_search_locations:
        return False
    for location in spec.submodule_search_locations:
        for suffix in importlib.machinery.EXTENSION_SUFFIXES:
            if (Path(location) / "linalg" / f"cython_blas{suffix}").is_file():
                return True
    return False


def _cheap_ensure_blas() -> None:
    # Stand-in for numba.np.linalg.ensure_blas while numba.np.arraymath is first imported:
    # same contract (ImportError when there is no BLAS), without importing scipy.linalg.
    if not blas_available():
        raise ImportError("scipy 0.16+ is required for linear algebra")


def _import_numba_target_modules() -> None:
    """Import ``numba.np.arraymath`` with the cheap BLAS check (once per process)."""
    if "numba.np.arraymath" in sys.modules:
        return
    try:
        # numba's own modules, patched before their first import (the point of this function)
        import numba.np.linalg as nb_linalg
    except ImportError:
        return
    original = getattr(nb_linalg, "ensure_blas", None)
    if original is None:
        return
    nb_linalg.ensure_blas = _cheap_ensure_blas
    try:
        import numba.np.arraymath as nb_arraymath  # its import-time BLAS check runs here
    finally:
        nb_linalg.ensure_blas = original
    if getattr(nb_arraymath, "ensure_blas", None) is _cheap_ensure_blas:
        nb_arraymath.ensure_blas = original  # later checks are numba's own again


_import_numba_target_modules()

from numba import njit  # noqa: E402

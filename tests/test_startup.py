"""Start-up path of the compiled kernels (propagation/core/jit.py): invariants, checked in fresh
processes so that nothing imported by other tests hides an import.

The timing itself is a benchmark (benchmarks/bench_startup.py), never a test.
"""

from __future__ import annotations

import importlib.util
import json
import subprocess
import sys

import numpy as np
import pytest
from attitude_lab.propagation.core.jit import blas_available


def _run(code: str) -> dict:
    out = subprocess.run(
        [sys.executable, "-c", code], check=True, capture_output=True, text=True, timeout=600
    )
    return json.loads(out.stdout.strip().splitlines()[-1])


def test_invariant_rk45_run_does_not_import_scipy_linalg() -> None:
    # Vincenzi sec. 3 torque-free case, shortened: the whole propagate() path (kernel dispatch,
    # finishing pass) must leave scipy.linalg unimported.
    result = _run(
        "import json, sys\n"
        "import attitude_lab.propagation as pr\n"
        "s = pr.load_scenario('seed_torque_free').replace(duration=10.0)\n"
        "traj = pr.propagate_scenario(s)\n"
        "import numba.np.arraymath as am\n"
        "print(json.dumps({'linalg': 'scipy.linalg' in sys.modules,\n"
        "                  'have_blas': bool(am._HAVE_BLAS), 'n': int(traj.t.shape[0])}))\n"
    )
    assert result["n"] == 101
    assert result["linalg"] is False
    # numba still registered its BLAS-backed functions (np.dot & co.).
    assert result["have_blas"] is True


@pytest.mark.slow  # ~3-6 s
def test_cross_numba_blas_still_works_after_lean_start() -> None:
    # After the lean start-up, a jitted np.dot (BLAS through scipy.linalg.cython_blas) must
    # compile and agree with numpy's, and scipy.linalg must import normally.
    result = _run(
        "import json\n"
        "import numpy as np\n"
        "from attitude_lab.propagation.core.jit import njit\n"
        "from attitude_lab.propagation.core import finish  # noqa: F401  (a compiled module)\n"
        "@njit\n"
        "def f(a, b):\n"
        "    return np.dot(a, b)\n"
        "a = np.arange(9.0).reshape(3, 3) + 1.0\n"
        "b = np.array([[2.0, -1.0, 0.5], [0.0, 3.0, 1.0], [1.0, 1.0, -2.0]])\n"
        "diff = float(np.max(np.abs(f(a, b) - a @ b)))\n"
        "import scipy.linalg\n"
        "from scipy.linalg import cython_blas\n"
        "print(json.dumps({'diff': diff, 'lu': float(scipy.linalg.det(b)),\n"
        "                  'capi': len(cython_blas.__pyx_capi__) > 0}))\n"
    )
    assert result["diff"] == 0.0
    b = np.array([[2.0, -1.0, 0.5], [0.0, 3.0, 1.0], [1.0, 1.0, -2.0]])
    assert abs(result["lu"] - float(np.linalg.det(b))) < 1e-12
    assert result["capi"] is True


def test_cross_blas_available_matches_scipy_import() -> None:
    # The file lookup says what importing scipy.linalg.cython_blas would say.
    assert blas_available() is (importlib.util.find_spec("scipy.linalg.cython_blas") is not None)


def test_invariant_package_import_is_light_and_dispatch_loads_no_scipy_subpackage() -> None:
    # The package facade loads the dispatcher (and with its static registry numba) on first
    # use only; the dispatcher loads every method but no scipy sub-package (the scipy imports
    # of the closed forms and rate histories happen on their first use).
    result = _run(
        "import json, sys\n"
        "import attitude_lab.propagation\n"
        "light = {'numba': 'numba' in sys.modules, 'scipy': 'scipy' in sys.modules}\n"
        "from attitude_lab.propagation import METHODS, propagate\n"
        "subs = sorted({m.split('.')[1] for m in sys.modules if m.startswith('scipy.')\n"
        "               and m.split('.')[1] in ('special', 'integrate', 'linalg', 'spatial')})\n"
        "print(json.dumps({**light, 'subs': subs, 'methods': list(METHODS),\n"
        "                  'numba_after': 'numba' in sys.modules}))\n"
    )
    assert result["numba"] is False and result["scipy"] is False
    assert result["subs"] == []
    assert result["numba_after"] is True and "rk45" in result["methods"]

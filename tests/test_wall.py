"""The package walls: ``propagation`` is pure numerics, ``sweeps`` runs it without the viewer.

``propagation`` never imports viser, trimesh, playwright or any other first-party package
(``viewer``, ``sweeps``, ``attitude``: the command line sits above all three); ``sweeps`` never
imports the viewer (its workers need only ``propagation`` and ``sweeps``). Checked twice: the
import statements of every file, and ``sys.modules`` after importing every module.
"""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
FORBIDDEN = {"viser", "trimesh", "viewer", "playwright", "attitude", "sweeps"}
#: What sweeps (imported on every Dask worker) must not import: the viewer and its libraries.
SWEEPS_FORBIDDEN = {"viser", "trimesh", "viewer", "playwright", "attitude"}


def _imported_roots(path: Path) -> set[str]:
    tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
    roots: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            roots.update(alias.name.split(".")[0] for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            roots.add(node.module.split(".")[0])
    return roots


def _static_offenders(package: str, forbidden: set[str]) -> dict[str, list[str]]:
    offenders = {
        str(p.relative_to(ROOT)): sorted(_imported_roots(p) & forbidden)
        for p in (ROOT / package).rglob("*.py")
    }
    return {k: v for k, v in offenders.items() if v}


def _runtime_offenders(package: str, forbidden: set[str]) -> str:
    """Import every module of ``package`` in a fresh interpreter; forbidden ones loaded."""
    code = (
        f"import importlib, pkgutil, sys, {package}\n"
        f"for m in pkgutil.walk_packages({package}.__path__, '{package}.'):\n"
        "    importlib.import_module(m.name)\n"
        f"bad = sorted(n for n in sys.modules if n.split('.')[0] in {sorted(forbidden)!r})\n"
        "print(','.join(bad))\n"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, check=True
    )
    return out.stdout.strip()


def test_static_no_forbidden_imports_in_propagation():
    offenders = _static_offenders("propagation", FORBIDDEN)
    assert not offenders, f"propagation/ must not import these packages: {offenders}"


def test_runtime_importing_propagation_loads_no_viewer_module():
    bad = _runtime_offenders("propagation", FORBIDDEN)
    assert bad == "", f"importing propagation pulled in: {bad}"


def test_static_no_viewer_imports_in_sweeps():
    offenders = _static_offenders("sweeps", SWEEPS_FORBIDDEN)
    assert not offenders, f"sweeps/ must not import the viewer: {offenders}"


def test_runtime_importing_sweeps_loads_no_viewer_module():
    bad = _runtime_offenders("sweeps", SWEEPS_FORBIDDEN)
    assert bad == "", f"importing sweeps pulled in: {bad}"


def test_invariant_the_static_check_sees_a_forbidden_import(tmp_path):
    # The checker itself: an import of each forbidden root, in every statement form, is found.
    src = tmp_path / "m.py"
    src.write_text(
        "import os\nimport viser\nfrom attitude.cli import main\nimport sweeps.spec as s\n"
        "def f():\n    from viewer import app\n    import trimesh\nfrom . import local\n",
        encoding="utf-8",
    )
    assert _imported_roots(src) & FORBIDDEN == {"viser", "attitude", "sweeps", "viewer", "trimesh"}

"""The package wall: ``propagation`` is pure numerics and never imports viser or trimesh."""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
FORBIDDEN = {"viser", "trimesh", "viewer", "playwright"}


def _imported_roots(path: Path) -> set[str]:
    tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
    roots: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            roots.update(alias.name.split(".")[0] for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            roots.add(node.module.split(".")[0])
    return roots


def test_static_no_forbidden_imports_in_propagation():
    offenders = {
        str(p.relative_to(ROOT)): sorted(_imported_roots(p) & FORBIDDEN)
        for p in (ROOT / "propagation").rglob("*.py")
    }
    offenders = {k: v for k, v in offenders.items() if v}
    assert not offenders, f"propagation/ must not import viewer packages: {offenders}"


def test_runtime_importing_propagation_loads_no_viewer_module():
    # Import every propagation module in a fresh interpreter and check sys.modules afterwards.
    code = (
        "import importlib, pkgutil, sys, propagation\n"
        "for m in pkgutil.walk_packages(propagation.__path__, 'propagation.'):\n"
        "    importlib.import_module(m.name)\n"
        f"bad = sorted(n for n in sys.modules if n.split('.')[0] in {sorted(FORBIDDEN)!r})\n"
        "print(','.join(bad))\n"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, check=True
    )
    assert out.stdout.strip() == "", f"importing propagation pulled in: {out.stdout.strip()}"

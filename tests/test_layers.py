"""The layers of attitude_lab: imported only downwards, never in a circle (docs/architecture.md).

Oracle: the import statements of the source tree, read with :mod:`ast` (module-level,
function-level and ``if TYPE_CHECKING:`` imports alike: a circle held together by a lazy import
is still a circle). Three rules:

* every first-party import goes to the same layer or one below it (:data:`LAYERS`);
* the module graph has no cycle (Tarjan's strongly connected components);
* the numerics import no viewer library, the sweeps no viewer, and the viewer's compute side
  (what the worker processes load) no viser;

and one habit: an import inside a function (lazy) carries a comment saying why.
The checker is tested on synthetic sources too, so a broken checker cannot pass silently.
"""

from __future__ import annotations

import ast
from collections.abc import Iterable, Mapping
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

#: Source folder of each installed package (pyproject.toml's package-dir).
FOLDERS: Mapping[str, str] = {
    "attitude_lab": "attitude_lab",
    "attitude_lab.propagation": "propagation",
    "attitude_lab.sweeps": "sweeps",
    "attitude_lab.viewer": "viewer",
}

#: Lowest first. A module belongs to the longest prefix listed; it may import its own layer and
#: the layers before it. The package ``__init__`` facades are layers of their own, above what
#: they re-export.
LAYERS: tuple[str, ...] = (
    "attitude_lab.propagation.core",
    "attitude_lab.propagation.methods",
    "attitude_lab.propagation.dispatch",
    # many bodies per call through the dispatcher's own checks (propagate_many)
    "attitude_lab.propagation.batch",
    "attitude_lab.propagation.io",
    "attitude_lab.propagation.scenarios",
    # the analyses reduce propagated scenarios (metrics.scenario_metrics); no scenario imports them
    "attitude_lab.propagation.analysis",
    "attitude_lab.propagation",
    "attitude_lab.sweeps",
    "attitude_lab.viewer.compute",
    "attitude_lab.viewer.server",
    "attitude_lab.viewer.scene",
    # The offline tools' pure parts (frames, encoders, the lesson page's private recording
    # server) need only the scene: the tab's export panel uses them. The tools that drive the
    # whole app in a headless browser (screenshot, video) are the offline layer above the app.
    "attitude_lab.viewer.offline.frames",
    "attitude_lab.viewer.offline.encode",
    "attitude_lab.viewer.offline.lesson_page",
    "attitude_lab.viewer.panels",
    "attitude_lab.viewer.tab",
    "attitude_lab.viewer.app",
    "attitude_lab.viewer.offline",
    "attitude_lab.viewer",
    "attitude_lab.cli",
    "attitude_lab",
)

#: Third-party roots a layer must never import, and why.
FORBIDDEN: Mapping[str, frozenset[str]] = {
    # The numerics: pure numpy/scipy/numba.
    "attitude_lab.propagation": frozenset({"viser", "trimesh", "playwright", "imageio", "dask"}),
    # Imported on every Dask worker: nothing of the viewer.
    "attitude_lab.sweeps": frozenset({"viser", "trimesh", "playwright", "imageio"}),
    # Loaded by the compute worker processes: no viser (tests/test_compute_pool.py checks the
    # worker's sys.modules too).
    "attitude_lab.viewer.compute": frozenset({"viser", "playwright", "websockets"}),
}

#: Packages whose ``__init__`` exists only to hold modules: no first-party import.
LEAN_PACKAGES = {
    "attitude_lab",
    "attitude_lab.viewer",
    "attitude_lab.cli",
    "attitude_lab.propagation.core",
    "attitude_lab.propagation.methods",
    "attitude_lab.propagation.analysis",
    "attitude_lab.propagation.scenarios",
    "attitude_lab.viewer.compute",
    "attitude_lab.viewer.server",
    "attitude_lab.viewer.scene",
    "attitude_lab.viewer.panels",
    "attitude_lab.viewer.tab",
    "attitude_lab.viewer.offline",
}


def source_modules(root: Path = ROOT) -> dict[str, Path]:
    """Every first-party module name -> its file."""
    out: dict[str, Path] = {}
    for package, folder in FOLDERS.items():
        base = root / folder
        for path in base.rglob("*.py"):
            if "__pycache__" in path.parts:
                continue
            rel = path.relative_to(base).with_suffix("")
            parts = [] if rel.parts == ("__init__",) else list(rel.parts)
            if parts and parts[-1] == "__init__":
                parts = parts[:-1]
            name = ".".join([package, *parts])
            # a sub-package of attitude_lab mapped to its own folder is listed under that one
            if package == "attitude_lab" and parts and f"attitude_lab.{parts[0]}" in FOLDERS:
                continue
            out[name] = path
    return out


class Import:
    """One import statement's target, where it stands and whether it is commented."""

    def __init__(self, target: str, line: int, lazy: bool, commented: bool) -> None:
        self.target, self.line, self.lazy, self.commented = target, line, lazy, commented

    def __repr__(self) -> str:
        return f"Import({self.target!r}, line={self.line}, lazy={self.lazy})"


def imports_of(source: str, module: str, is_package: bool) -> list[Import]:
    """Absolute targets of every import statement in ``source`` (relative ones resolved)."""
    tree = ast.parse(source)
    lines = source.splitlines()
    found: list[Import] = []

    said: dict[int, bool] = {}  # last line of an import statement -> it carries a comment

    def commented(node: ast.stmt) -> bool:
        # a comment on the statement's first line or the line above; one comment covers a
        # block of consecutive import statements
        here = lines[node.lineno - 1]
        above = lines[node.lineno - 2].strip() if node.lineno >= 2 else ""
        ok = "#" in here or above.startswith("#") or said.get(node.lineno - 1, False)
        said[node.end_lineno or node.lineno] = ok
        return ok

    def visit(node: ast.AST, lazy: bool) -> None:
        for child in ast.iter_child_nodes(node):
            inner = lazy or isinstance(child, ast.FunctionDef | ast.AsyncFunctionDef)
            if isinstance(child, ast.Import):
                for alias in child.names:
                    found.append(Import(alias.name, child.lineno, lazy, commented(child)))
            elif isinstance(child, ast.ImportFrom):
                base = child.module or ""
                if child.level:
                    parts = module.split(".")
                    if not is_package:
                        parts = parts[:-1]
                    parts = parts[: len(parts) - (child.level - 1)]
                    base = ".".join([*parts, base] if base else parts)
                for alias in child.names:
                    # "from pkg import sub" imports the module pkg.sub when there is one
                    target = f"{base}.{alias.name}" if alias.name != "*" else base
                    found.append(Import(target, child.lineno, lazy, commented(child)))
                    found.append(Import(base, child.lineno, lazy, commented(child)))
            else:
                visit(child, inner)

    visit(tree, False)
    return found


def resolve(target: str, modules: Iterable[str]) -> str | None:
    """The first-party module ``target`` names (longest existing prefix), else None."""
    known = set(modules)
    while target:
        if target in known:
            return target
        target = target.rpartition(".")[0]
    return None


def layer_of(module: str) -> int:
    best = -1
    best_len = -1
    for i, prefix in enumerate(LAYERS):
        if (module == prefix or module.startswith(prefix + ".")) and len(prefix) > best_len:
            best, best_len = i, len(prefix)
    # a package's own __init__ is the facade layer named after it
    return best


def graph(modules: Mapping[str, Path]) -> dict[str, dict[str, Import]]:
    """module -> {imported first-party module: the first statement importing it}."""
    edges: dict[str, dict[str, Import]] = {}
    for name, path in modules.items():
        out: dict[str, Import] = {}
        for imp in imports_of(path.read_text(encoding="utf-8"), name, path.name == "__init__.py"):
            target = resolve(imp.target, modules)
            if target is None or target == name:
                continue
            out.setdefault(target, imp)
        edges[name] = out
    return edges


def cycles(edges: Mapping[str, Iterable[str]]) -> list[list[str]]:
    """Strongly connected components with more than one module (Tarjan, iterative)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    found: list[list[str]] = []
    counter = 0
    for start in edges:
        if start in index:
            continue
        work = [(start, iter(edges.get(start, ())))]
        index[start] = low[start] = counter
        counter += 1
        stack.append(start)
        on_stack.add(start)
        while work:
            node, it = work[-1]
            advanced = False
            for nxt in it:
                if nxt not in index:
                    index[nxt] = low[nxt] = counter
                    counter += 1
                    stack.append(nxt)
                    on_stack.add(nxt)
                    work.append((nxt, iter(edges.get(nxt, ()))))
                    advanced = True
                    break
                if nxt in on_stack:
                    low[node] = min(low[node], index[nxt])
            if advanced:
                continue
            work.pop()
            if work:
                low[work[-1][0]] = min(low[work[-1][0]], low[node])
            if low[node] == index[node]:
                component = []
                while True:
                    member = stack.pop()
                    on_stack.discard(member)
                    component.append(member)
                    if member == node:
                        break
                if len(component) > 1:
                    found.append(sorted(component))
    return found


def upward_imports(edges: Mapping[str, Mapping[str, Import]]) -> list[str]:
    bad = []
    for name, targets in edges.items():
        for target, imp in targets.items():
            if layer_of(target) > layer_of(name):
                bad.append(
                    f"{name}:{imp.line} imports {target} "
                    f"({LAYERS[layer_of(name)]} may not import {LAYERS[layer_of(target)]})"
                )
    return sorted(bad)


@pytest.fixture(scope="module")
def modules() -> dict[str, Path]:
    found = source_modules()
    assert len(found) > 80, "the checker found too few modules to be looking at the tree"
    return found


@pytest.fixture(scope="module")
def edges(modules) -> dict[str, dict[str, Import]]:
    return graph(modules)


def test_invariant_every_module_has_a_layer(modules):
    assert [m for m in modules if layer_of(m) < 0] == []


def test_invariant_imports_go_only_downwards(edges):
    assert upward_imports(edges) == []


def test_invariant_no_import_circle(edges):
    assert cycles(edges) == []


def test_invariant_layers_import_none_of_their_forbidden_libraries(modules):
    bad = []
    for name, path in modules.items():
        rules = [roots for prefix, roots in FORBIDDEN.items() if name.startswith(prefix)]
        if not rules:
            continue
        src = path.read_text(encoding="utf-8")
        for imp in imports_of(src, name, path.name == "__init__.py"):
            root = imp.target.split(".")[0]
            if any(root in roots for roots in rules):
                bad.append(f"{name}:{imp.line} imports {imp.target}")
    assert sorted(set(bad)) == []


def test_invariant_holding_packages_import_nothing_first_party(edges):
    assert {m: sorted(edges[m]) for m in LEAN_PACKAGES if edges.get(m)} == {}


def test_invariant_every_lazy_import_says_why(modules):
    bad = []
    for name, path in modules.items():
        for imp in imports_of(path.read_text(encoding="utf-8"), name, path.name == "__init__.py"):
            if imp.lazy and not imp.commented:
                bad.append(f"{path.relative_to(ROOT)}:{imp.line} ({imp.target})")
    assert sorted(set(bad)) == []


def _string_imports(source: str) -> list[int]:
    """Lines that import a module named by a string: ``importlib.import_module(...)``,
    ``import_module(...)`` or ``__import__(...)`` (a registry resolved at run time)."""
    out = []
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Call):
            f = node.func
            name = f.attr if isinstance(f, ast.Attribute) else getattr(f, "id", "")
            if name in {"import_module", "__import__"}:
                out.append(node.lineno)
    return out


def test_invariant_numerics_and_sweeps_resolve_no_module_by_string(modules):
    # Registries are static (docs/architecture.md): methods, kernels and rate profiles are
    # imported by name, never looked up from "module:function" strings.
    bad = [
        f"{path.relative_to(ROOT)}:{line}"
        for name, path in modules.items()
        if name.startswith(("attitude_lab.propagation", "attitude_lab.sweeps"))
        for line in _string_imports(path.read_text(encoding="utf-8"))
    ]
    assert bad == []


# The checker itself, on synthetic sources.


def test_checker_sees_every_statement_form():
    src = (
        "import os\nfrom typing import TYPE_CHECKING\nfrom . import sibling\n"
        "from ..core import quaternion as q\n"
        "if TYPE_CHECKING:\n    from attitude_lab.viewer.tab.session import Session\n"
        "def f():\n    import viser  # lazy: why\n    import trimesh\n\n    import dask\n"
        "class C:\n    def g(self):\n        from attitude_lab.cli import main\n"
    )
    got = imports_of(src, "attitude_lab.propagation.methods.rk45", False)
    targets = {i.target for i in got}
    assert {
        "os",
        "attitude_lab.propagation.methods.sibling",
        "attitude_lab.propagation.core.quaternion",
        "attitude_lab.viewer.tab.session.Session",
        "viser",
        "attitude_lab.cli.main",
    } <= targets
    lazy = {i.target: (i.lazy, i.commented) for i in got}
    assert lazy["viser"] == (True, True)
    assert lazy["trimesh"] == (True, True)  # the block's comment covers it
    assert lazy["dask"] == (True, False)  # a blank line ends the block
    assert lazy["attitude_lab.cli.main"] == (True, False)
    assert lazy["os"] == (False, False)


def test_checker_finds_string_imports():
    src = (
        "import importlib\nfrom importlib import import_module\n"
        "m = importlib.import_module('a.b')\nn = import_module('c')\no = __import__('d')\n"
        "from importlib import resources\nresources.files('x')\n"
    )
    assert _string_imports(src) == [3, 4, 5]


def test_checker_finds_a_cycle_and_an_upward_import():
    low, high = "attitude_lab.propagation.core.a", "attitude_lab.propagation.methods.b"
    edges = {
        low: {high: Import(high, 3, True, True)},
        high: {low: Import(low, 1, False, False)},
        "attitude_lab.viewer.compute.x": {},
    }
    assert cycles({k: list(v) for k, v in edges.items()}) == [
        ["attitude_lab.propagation.core.a", "attitude_lab.propagation.methods.b"]
    ]
    assert upward_imports(edges) == [
        "attitude_lab.propagation.core.a:3 imports attitude_lab.propagation.methods.b "
        "(attitude_lab.propagation.core may not import attitude_lab.propagation.methods)"
    ]
    assert cycles({"a": ["b"], "b": ["c"], "c": []}) == []


def test_checker_layers_are_ordered_as_documented():
    assert layer_of("attitude_lab.propagation.core.quaternion") < layer_of(
        "attitude_lab.propagation.methods.rk45"
    )
    assert layer_of("attitude_lab.propagation") < layer_of("attitude_lab.sweeps.spec")
    assert layer_of("attitude_lab.sweeps.spec") < layer_of("attitude_lab.viewer.compute.pool")
    assert layer_of("attitude_lab.viewer.compute.pool") < layer_of(
        "attitude_lab.viewer.tab.session"
    )
    assert layer_of("attitude_lab.viewer.app") < layer_of("attitude_lab.cli.main")


def _loaded_after_importing_all(package: str) -> list[str]:
    """Import every module of ``package`` in a fresh interpreter; the top names then loaded."""
    import subprocess
    import sys

    code = (
        f"import importlib, pkgutil, sys, {package} as p\n"
        f"for m in pkgutil.walk_packages(p.__path__, '{package}.'):\n"
        "    importlib.import_module(m.name)\n"
        "print(' '.join(sorted(sys.modules)))\n"
    )
    done = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, timeout=300, check=True
    )
    return done.stdout.split()


@pytest.mark.subprocess
def test_runtime_the_numerics_load_no_viewer_library_and_no_upper_layer():
    loaded = _loaded_after_importing_all("attitude_lab.propagation")
    bad = [
        m
        for m in loaded
        if m.split(".")[0] in {"viser", "trimesh", "playwright", "dask", "websockets"}
        or m.startswith(("attitude_lab.viewer", "attitude_lab.sweeps", "attitude_lab.cli"))
    ]
    assert bad == []


@pytest.mark.subprocess
def test_runtime_the_sweeps_load_nothing_of_the_viewer():
    loaded = _loaded_after_importing_all("attitude_lab.sweeps")
    bad = [
        m
        for m in loaded
        if m.split(".")[0] in {"viser", "trimesh", "playwright"}
        or m.startswith(("attitude_lab.viewer", "attitude_lab.cli"))
    ]
    assert bad == []

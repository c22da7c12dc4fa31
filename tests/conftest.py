"""Fixtures shared by the test files of this folder (the browser tests add theirs in
``tests/browser/conftest.py``), and the test tiers.

Tiers (markers declared in pyproject.toml): ``browser`` (real Chromium), ``server`` (starts a
viser server, in this process or another), ``subprocess`` (starts another process: the
``attitude`` command, ``python -c``, the compute pool's or Dask's workers, ffmpeg), ``slow``
(more than a few seconds on its own, measured). ``bash scripts/test.sh --fast`` runs the tests
with none of them; ``bash scripts/test.sh`` runs them all, in parallel (pytest-xdist).

:func:`pytest_collection_modifyitems` puts the markers on automatically where a fixture or a
helper implies them (:data:`FIXTURE_MARKS`, :data:`HELPER_MARKS`: the names a test, its
fixtures and the module-level helpers they call refer to); a test file marks what that cannot
see (``slow``, mostly) itself. :func:`_guard_tiers` fails a test that starts a process without
the ``subprocess`` marker or a viser server without the ``server`` marker, so the fast tier
stays what it says.
"""

from __future__ import annotations

import functools
import os
import subprocess
import sys
import types
from collections.abc import Iterator
from typing import Any

import pytest

#: Fixtures that start what a marker names.
FIXTURE_MARKS: dict[str, tuple[str, ...]] = {
    "viewer": ("server",),  # below: a ViewerApp in this process
    "app": ("server",),  # tests/browser/conftest.py: a ViewerApp for Chromium
    "chromium": ("browser",),  # tests/browser/conftest.py
    "server": ("server",),  # tests/test_fastpose.py: a bare viser.ViserServer
    "pool": ("subprocess",),  # tests/test_compute_pool.py: the worker processes
}

#: Names whose use (in a test, its fixtures or a helper of its module) implies a marker.
HELPER_MARKS: dict[str, tuple[str, ...]] = {
    "ViewerApp": ("server",),
    "ViserServer": ("server",),
    "RawClient": ("server",),  # tests/raw_viser_client.py: a client of a running server
    "ServerProcess": ("server", "subprocess"),  # tests/server_process.py: `attitude view`
    "ComputePool": ("subprocess",),  # worker processes
    "LocalCluster": ("subprocess",),  # Dask workers
    "executable": ("subprocess",),  # sys.executable: a fresh interpreter
}


def _names(code: types.CodeType) -> set[str]:
    """Global and attribute names ``code`` and the functions nested in it refer to."""
    names = set(code.co_names)
    for const in code.co_consts:
        if isinstance(const, types.CodeType):
            names |= _names(const)
    return names


def _referenced(func: Any, module: types.ModuleType | None, seen: set[int]) -> set[str]:
    """Names ``func`` refers to, following the functions of ``module`` it calls by name."""
    code = getattr(getattr(func, "__wrapped__", func), "__code__", None)
    if code is None or id(code) in seen:
        return set()
    seen.add(id(code))
    names = _names(code)
    for name in list(names):
        helper = getattr(module, name, None) if module is not None else None
        if isinstance(helper, types.FunctionType) and helper.__module__ == module.__name__:
            names |= _referenced(helper, module, seen)
    return names


def tier_markers(item: pytest.Item) -> set[str]:
    """The tier markers ``item``'s fixtures and code imply."""
    marks: set[str] = set()
    fixturenames = getattr(item, "fixturenames", ())
    for name in fixturenames:
        marks.update(FIXTURE_MARKS.get(name, ()))
    module = getattr(item, "module", None)
    seen: set[int] = set()
    names = _referenced(getattr(item, "function", None), module, seen)
    info = getattr(item, "_fixtureinfo", None)
    for name in fixturenames:
        for fixturedef in info.name2fixturedefs.get(name, ()) if info else ():
            fmodule = sys.modules.get(getattr(fixturedef.func, "__module__", ""))
            if fmodule is not sys.modules[__name__]:  # this file's are in FIXTURE_MARKS
                names |= _referenced(fixturedef.func, fmodule, seen)
    for name in names:
        marks.update(HELPER_MARKS.get(name, ()))
    return marks


#: Fixture scopes whose instance tests share: under pytest-xdist such tests stay together.
SHARED_SCOPES = frozenset({"class", "module", "package"})


def _shares_a_fixture(item: pytest.Item) -> bool:
    info = getattr(item, "_fixtureinfo", None)
    if info is None:
        return False
    return any(defs and defs[-1].scope in SHARED_SCOPES for defs in info.name2fixturedefs.values())


def _longest_first(item: pytest.Item) -> int:
    browser = item.get_closest_marker("browser") is not None
    slow = item.get_closest_marker("slow") is not None
    return (not browser) * 2 + (not slow)


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    grouped = config.pluginmanager.hasplugin("xdist")
    for item in items:
        for mark in sorted(tier_markers(item) - {m.name for m in item.iter_markers()}):
            item.add_marker(getattr(pytest.mark, mark))
        if grouped and _shares_a_fixture(item):
            # One worker per file for tests sharing a module's server, Chromium or tab
            # (`--dist loadgroup`): a second worker would start its own and split the module.
            item.add_marker(pytest.mark.xdist_group(item.nodeid.split("::")[0]))
    if os.environ.get("PYTEST_XDIST_WORKER"):
        # Longest files first (with slow browser tests, browser, slow, the rest), so no worker
        # is left with a minutes-long module at the end: xdist hands out the first quarter of
        # the work round-robin. A stable sort of whole files: a file's tests keep their order.
        rank: dict[str, int] = {}
        for item in items:
            path = item.nodeid.split("::")[0]
            rank[path] = min(rank.get(path, 3), _longest_first(item))
        items.sort(key=lambda it: rank[it.nodeid.split("::")[0]])


def _program(args: Any, executable: Any) -> str:
    """The name of the program a ``subprocess.Popen(args, executable=...)`` call runs."""
    if executable is not None:
        return os.path.basename(os.fsdecode(executable))
    if isinstance(args, (str, bytes, os.PathLike)):
        words = os.fsdecode(args).split()
        return os.path.basename(words[0]) if words else ""
    return os.path.basename(os.fsdecode(args[0])) if args else ""


def _tier_program(name: str) -> bool:
    """A program whose start puts a test in the ``subprocess`` tier: a Python interpreter,
    the ``attitude`` command, ffmpeg. (Not the one-off probes libraries run once per process,
    e.g. ``uname -p`` for ``platform.processor()``: refusing those would make the outcome
    depend on which test runs first.)"""
    return name.startswith("python") or name == "attitude" or "ffmpeg" in name


@pytest.fixture(autouse=True)
def _guard_tiers(request: pytest.FixtureRequest, monkeypatch: pytest.MonkeyPatch) -> None:
    """A test without the ``subprocess`` marker may not start a Python interpreter, the
    ``attitude`` command or ffmpeg, one without the ``server`` marker no viser server: the
    fast tier (``-m "not subprocess and not server ..."``) would then be neither fast nor what
    it says. (A library call that starts one inside, e.g. the lesson page's recording server,
    is invisible to the names the markers are found by.) Browser tests start Chromium and
    servers by definition."""
    node = request.node
    if node.get_closest_marker("browser") is not None:
        return
    where = node.nodeid

    if node.get_closest_marker("subprocess") is None:
        popen_init = subprocess.Popen.__init__

        def guarded_popen(self: Any, args: Any, *rest: Any, **kwargs: Any) -> None:
            name = _program(args, kwargs.get("executable"))
            if _tier_program(name):
                raise AssertionError(f"{where} runs {name}: mark it @pytest.mark.subprocess")
            popen_init(self, args, *rest, **kwargs)

        monkeypatch.setattr(subprocess.Popen, "__init__", guarded_popen)
    viser = sys.modules.get("viser")  # loaded by the collection of any viewer test
    if viser is not None and node.get_closest_marker("server") is None:
        # wraps: the adapter's probes read viser's own source (inspect follows __wrapped__)
        @functools.wraps(viser.ViserServer.__init__)
        def refused_server(self: Any, *args: Any, **kwargs: Any) -> None:
            raise AssertionError(f"{where} starts a viser server: mark it @pytest.mark.server")

        monkeypatch.setattr(viser.ViserServer, "__init__", refused_server)


@pytest.fixture(scope="module")
def viewer() -> Iterator[Any]:
    """A running :class:`viewer.app.ViewerApp` on a free port, one per test module (imported
    here only when a test asks for it: most tests never load viser)."""
    from attitude_lab.viewer.app import ViewerApp

    app = ViewerApp(port=0)
    app.start()
    yield app
    app.stop()

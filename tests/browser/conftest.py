"""Fixtures for the real-browser tests: one app server and one headless Chromium per module.

Chromium missing is a test FAILURE carrying :class:`viewer.offline.browser.BrowserNotFoundError`'s
message (what is missing, how to install it), never a skip: the test command installs it.
Every test in this directory gets the ``browser`` marker.
"""

from __future__ import annotations

import sys
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import pytest
from attitude_lab.viewer.offline.browser import (
    BrowserNotFoundError,
    launch_browser,
    start_playwright,
)

HERE = Path(__file__).resolve().parent
if str(HERE) not in sys.path:  # browser_helpers is shared with benchmarks/bench_viewer.py
    sys.path.insert(0, str(HERE))

from browser_helpers import Tab, open_tab  # noqa: E402


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    for item in items:
        if Path(str(item.fspath)).resolve().is_relative_to(HERE):
            item.add_marker(pytest.mark.browser)


@pytest.fixture(scope="module")
def chromium() -> Iterator[Any]:
    """A launched headless Chromium (Playwright ``Browser``), shared by the module's tests."""
    try:
        playwright = start_playwright()
    except BrowserNotFoundError as exc:
        pytest.fail(str(exc), pytrace=False)
    try:
        try:
            browser = launch_browser(playwright)
        except BrowserNotFoundError as exc:
            pytest.fail(str(exc), pytrace=False)
        yield browser
        browser.close()
    finally:
        playwright.stop()


@pytest.fixture(scope="module")
def app() -> Iterator[Any]:
    """The app (default scenario) on a free 127.0.0.1 port: port 0, the OS picks it."""
    from attitude_lab.viewer.app import ViewerApp

    # The browser tests render whole canvases of windows up to 1600 x 1000 (the sizes looked
    # at), beyond the classroom default of DEFAULT_MAX_RENDER: the server is sized for that.
    viewer_app = ViewerApp(port=0, max_render=(1600, 1000))
    viewer_app.start()
    try:
        yield viewer_app
    finally:
        viewer_app.stop()


@pytest.fixture(scope="module")
def tab_factory(app: Any, chromium: Any) -> Iterator[Callable[[], Tab]]:
    """``tab_factory()`` opens a new tab (paused at t = 0); open tabs are closed at module end.

    Waits (a few seconds at most) for the server to drop the closed tabs' sessions, so the
    app is stopped after viser has handled the disconnects.
    """
    tabs: list[Tab] = []

    def make() -> Tab:
        tab = open_tab(app, chromium)
        tabs.append(tab)
        return tab

    yield make
    for tab in tabs:
        if not tab.page.is_closed():
            tab.page.close()
    deadline = time.monotonic() + 5.0
    while app.sessions and time.monotonic() < deadline:
        time.sleep(0.05)


@pytest.fixture(scope="module")
def tab(tab_factory: Callable[[], Tab]) -> Tab:
    """The module's main tab."""
    return tab_factory()

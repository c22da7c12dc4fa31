"""Find and launch a headless Chromium for Playwright (screenshots, browser tests, benchmarks).

``playwright install`` cannot download browsers here, so we drive a system Chromium through
Playwright's ``executable_path``. Lookup order of :func:`find_chromium`:

1. the environment variable ``ATTITUDE_CHROMIUM`` (an explicit path wins; if it is set but does
   not point to an executable file, that is an error, not a silent fallback);
2. ``/usr/bin/chromium``;
3. ``chromium``, ``chromium-browser``, ``google-chrome`` on ``PATH``.

WebGL runs on SwiftShader (software rendering), so headless frames are the real three.js render
without a GPU.
"""

from __future__ import annotations

import os
import shutil
from pathlib import Path
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from playwright.sync_api import Browser, Playwright

__all__ = [
    "CHROMIUM_ARGS",
    "ENV_VAR",
    "BrowserNotFoundError",
    "find_chromium",
    "launch_browser",
    "require_chromium",
    "start_playwright",
]

ENV_VAR = "ATTITUDE_CHROMIUM"
_DEFAULT_PATH = "/usr/bin/chromium"
_PATH_NAMES = ("chromium", "chromium-browser", "google-chrome")

# Headless software WebGL, and no background traffic (no network in tests, no update checks).
CHROMIUM_ARGS = (
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--use-angle=swiftshader",
    "--enable-unsafe-swiftshader",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--no-first-run",
)

_INSTALL_HINT = (
    "install it with `apt-get install -y chromium` (Debian/Ubuntu), "
    f"or set {ENV_VAR}=/path/to/chrome to use another Chromium or Chrome"
)


class BrowserNotFoundError(RuntimeError):
    """No usable Chromium executable, or the playwright Python package is missing."""


def _is_executable(path: str | os.PathLike[str]) -> bool:
    p = Path(path)
    return p.is_file() and os.access(p, os.X_OK)


def find_chromium() -> str | None:
    """Path of a Chromium/Chrome executable, or ``None`` if there is none.

    ``ATTITUDE_CHROMIUM`` is returned whenever it is set and names an executable file; if it is
    set to anything else this returns ``None`` (so :func:`require_chromium` can say why) rather
    than quietly using another browser.
    """
    env = os.environ.get(ENV_VAR)
    if env:
        return str(Path(env)) if _is_executable(env) else None
    if _is_executable(_DEFAULT_PATH):
        return _DEFAULT_PATH
    for name in _PATH_NAMES:
        found = shutil.which(name)
        if found:
            return found
    return None


def require_chromium() -> str:
    """Like :func:`find_chromium` but raise :class:`BrowserNotFoundError` saying what is missing."""
    path = find_chromium()
    if path is not None:
        return path
    env = os.environ.get(ENV_VAR)
    if env:
        raise BrowserNotFoundError(
            f"{ENV_VAR}={env!r} is not an executable file: point it at a Chromium or Chrome "
            "binary (ATTITUDE_CHROMIUM=/path/to/chrome), or unset it and install Chromium with "
            "`apt-get install -y chromium` (Debian/Ubuntu)"
        )
    raise BrowserNotFoundError(
        f"no Chromium found (looked for {_DEFAULT_PATH} and {', '.join(_PATH_NAMES)} on PATH); "
        f"{_INSTALL_HINT}"
    )


def _import_sync_playwright() -> Any:
    try:
        # Playwright is optional (the browser tools only): imported when one starts.
        from playwright.sync_api import sync_playwright
    except ImportError as exc:
        raise BrowserNotFoundError(
            "the playwright Python package is missing: `pip install playwright` "
            "(a system Chromium is used, so `playwright install` is not needed)"
        ) from exc
    return sync_playwright


def launch_browser(playwright: Playwright, *, extra_args: tuple[str, ...] = ()) -> Browser:
    """Launch headless Chromium from ``playwright`` (a started ``sync_playwright()`` object).

    Uses :func:`require_chromium` for the executable and :data:`CHROMIUM_ARGS` (+ ``extra_args``)
    with Playwright's ``headless=True``. Raises :class:`BrowserNotFoundError` if no executable is
    found. With Playwright's async API it returns the awaitable of ``chromium.launch`` instead.
    """
    executable = require_chromium()
    return playwright.chromium.launch(
        executable_path=executable,
        headless=True,
        args=[*CHROMIUM_ARGS, *extra_args],
    )


def start_playwright() -> Any:
    """Start Playwright's sync API (``sync_playwright().start()``), or raise
    :class:`BrowserNotFoundError` with ``pip install playwright`` if the package is missing.

    The caller must call ``.stop()`` on the returned object.
    """
    return _import_sync_playwright()().start()

"""Helpers shared by the browser tests and benchmarks/bench_viewer.py (no pytest fixtures here).

Colour classes of the momentum view (viewer/scene/views.py: ellipsoid GREEN at opacity 0.45, sphere
BLUE at 0.3, h_B path RED). Translucent blending moves the colours, so pixels are classified
by hue, after dropping the white background, greys and near-black outlines:

* "green" (energy ellipsoid): hue in [75, 195) deg. The ellipsoid seen through the sphere is
  teal (observed hue 160-185 deg, e.g. RGB (65, 127, 125)); on its own it is green (~135 deg).
* "blue" (momentum sphere): hue in [195, 265) deg (observed 210-225 deg where only the sphere
  covers the background, e.g. RGB (140, 160, 220)).
* "red" (h_B path): hue in [335, 360) or [0, 20) deg (the path under the translucent surfaces
  is a dull red, e.g. RGB (125, 70, 75), ~355 deg; bare it is RGB (220, 30, 30)).

A pixel counts only if its saturation ``(max - min) / max`` is at least 0.18 and its value
``max`` at least 40/255. The thresholds come from looking at the frames (see the report).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

import numpy as np

VIEWPORT = {"width": 1280, "height": 720}

HUE_CLASSES: dict[str, tuple[tuple[float, float], ...]] = {
    "green": ((75.0, 195.0),),
    "blue": ((195.0, 265.0),),
    "red": ((335.0, 360.0), (0.0, 20.0)),
}
MIN_SATURATION = 0.18
MIN_VALUE = 40.0 / 255.0


def rgb_of(frame: np.ndarray) -> np.ndarray:
    """``(H, W, 3)`` uint8 RGB of an RGB or RGBA frame (RGBA composited over white)."""
    from attitude_lab.viewer.offline.frames import flatten_rgba

    return flatten_rgba(np.asarray(frame))


def hue_saturation_value(rgb: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Hue [deg, 0-360), saturation and value [0-1] of ``(..., 3)`` uint8 RGB."""
    x = np.asarray(rgb, dtype=np.float64) / 255.0
    r, g, b = x[..., 0], x[..., 1], x[..., 2]
    mx = x.max(axis=-1)
    mn = x.min(axis=-1)
    chroma = mx - mn
    safe = np.where(chroma > 0, chroma, 1.0)
    hue = np.where(
        mx == r,
        ((g - b) / safe) % 6.0,
        np.where(mx == g, (b - r) / safe + 2.0, (r - g) / safe + 4.0),
    )
    hue = np.where(chroma > 0, hue * 60.0, 0.0)
    sat = np.where(mx > 0, chroma / np.where(mx > 0, mx, 1.0), 0.0)
    return hue, sat, mx


def classify(frame: np.ndarray) -> dict[str, np.ndarray]:
    """Boolean masks ``{"green", "blue", "red"}`` of an RGB(A) frame (see the module doc)."""
    hue, sat, val = hue_saturation_value(rgb_of(frame))
    coloured = (sat >= MIN_SATURATION) & (val >= MIN_VALUE)
    masks = {}
    for name, ranges in HUE_CLASSES.items():
        m = np.zeros(hue.shape, dtype=bool)
        for lo, hi in ranges:
            m |= (hue >= lo) & (hue < hi)
        masks[name] = m & coloured
    return masks


def class_counts(frame: np.ndarray) -> dict[str, int]:
    return {k: int(v.sum()) for k, v in classify(frame).items()}


def non_background_fraction(frame: np.ndarray, *, tol: int = 12) -> float:
    """Fraction of pixels differing from the white background by more than ``tol``."""
    rgb = rgb_of(frame).astype(np.int16)
    return float(np.mean(np.abs(rgb - 255).max(axis=-1) > tol))


def wait_until(predicate: Callable[[], bool], *, timeout: float = 30.0, what: str = "") -> None:
    """Poll ``predicate`` every 50 ms; ``AssertionError`` naming ``what`` after ``timeout`` s."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if predicate():
            return
        time.sleep(0.05)
    raise AssertionError(f"timed out after {timeout} s waiting for {what or predicate}")


class Tab:
    """One browser page connected to the app, with its server-side session."""

    def __init__(self, page: Any, session: Any) -> None:
        self.page = page
        self.session = session

    @property
    def client_id(self) -> int:
        return int(self.session.client.client_id)


def open_tab(app: Any, browser: Any, *, timeout: float = 90.0, viewport: dict | None = None) -> Tab:
    """Open a new page on ``app``; wait for its session, its first trajectory and its GUI.

    Playback is paused at t = 0 (``session.set_time``): viser renders on demand, so a paused
    tab leaves the (software-rendered) page idle and Playwright's actions fast.
    """
    before = frozenset(app.sessions)
    page = browser.new_page(viewport=viewport or VIEWPORT)
    # Every action on the tab waits as long as the tab took to open (Playwright's default is
    # 30 s): software WebGL on a shared 2-core machine, with the suite running in parallel.
    page.set_default_timeout(timeout * 1000.0)
    page.goto(app.url, timeout=timeout * 1000.0)
    session = app.wait_for_session(timeout=timeout, exclude=before)
    session.wait_ready(timeout=timeout)
    session.set_time(0.0)
    page.get_by_text("I1 [kg m^2]", exact=True).wait_for(timeout=timeout * 1000.0)
    return Tab(page, session)


def control_input(page: Any, label: str) -> Any:
    """The visible text/number ``<input>`` of the GUI row labelled exactly ``label``.

    For a slider that is the number box viser draws beside it; for a number or text field,
    the field itself.
    """
    exact = page.get_by_text(label, exact=True).first
    row = exact.locator("xpath=ancestor::div[.//input[not(@type='hidden')]][1]")
    return row.locator("input:not([type='hidden'])").first


def slider_thumb(page: Any, label: str) -> Any:
    """The ``role=slider`` thumb of the slider labelled exactly ``label``."""
    target = page.get_by_text(label, exact=True).first.get_attribute("for")
    return page.locator(f'[id="{target}"]').get_by_role("slider")


def type_value(page: Any, label: str, value: float | str, *, timeout: float = 60.0) -> None:
    """Type ``value`` into the input labelled ``label`` as a user would: click, type, Enter."""
    box = control_input(page, label)
    ms = timeout * 1000.0
    box.click(timeout=ms)
    box.fill(str(value), timeout=ms)
    box.press("Enter", timeout=ms)


def ready_tab(tab: Tab, *, timeout: float = 60.0) -> tuple[Any, Any]:
    """``(session, page)`` of ``tab`` once its session shows its first trajectory."""
    tab.session.wait_ready(timeout=timeout)
    return tab.session, tab.page


def download(page: Any, button_label: str, filename: str, *, timeout: float = 60.0) -> bytes:
    """Click the GUI button ``button_label`` once; return the bytes of the file ``filename``.

    One click saves the file (``save_immediately=True``): no notification link to click.
    """
    ms = timeout * 1000.0
    with page.expect_download(timeout=ms) as info:
        page.get_by_role("button", name=button_label, exact=True).click(timeout=ms)
    file = info.value
    assert file.suggested_filename == filename
    with open(file.path(), "rb") as fh:
        return fh.read()


def settled_frame(
    render: Callable[[], np.ndarray],
    counts: Callable[[np.ndarray], Any],
    *,
    rel: float,
    floor: float,
    tries: int,
) -> np.ndarray:
    """``render()`` until two frames in a row agree, at most ``tries`` more times (the browser
    applies camera, visibility and text changes asynchronously: a loaded machine can render
    one frame before they land). Two frames agree when every entry of ``counts(frame)`` (a
    mapping of pixel counts) is within ``rel`` of the larger of the two, or of ``floor``."""
    frame = render()
    for _ in range(tries):
        again = render()
        a, b = counts(frame), counts(again)
        if all(abs(a[k] - b[k]) <= rel * max(a[k], b[k], floor) for k in a):
            return again
        frame = again
    return frame

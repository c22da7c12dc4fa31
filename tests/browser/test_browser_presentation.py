"""Real-browser tests of the Presentation folder (issue 9 sec. 6): theme, presenter, trail.

Everything is toggled in the page, as a lecturer would: the folder is opened and its
checkboxes clicked. Oracles: the page as Chromium paints it (``page.screenshot`` cropped to
the 3D canvas, so the panel's own colours do not count): the canvas background's brightness,
and the hue classes of browser_helpers (green ellipsoid, blue sphere, red path). Frames are
saved for looking at them when ATTITUDE_KEEP_FRAMES names a directory.
"""

from __future__ import annotations

import io
import os

import numpy as np
from attitude_lab.viewer.panels.presentation import PRESENTATION_LABELS
from browser_helpers import class_counts, wait_until

DARK = PRESENTATION_LABELS["dark"]
TRAIL = PRESENTATION_LABELS["trail"]
PRESENTER = PRESENTATION_LABELS["presenter"]


def _keep(frame: np.ndarray, name: str) -> None:
    out = os.environ.get("ATTITUDE_KEEP_FRAMES")
    if out:
        from imageio.v3 import imwrite

        imwrite(os.path.join(out, f"presentation_{name}.png"), frame)


def _open_folder(page) -> None:
    """Expand the (collapsed) Presentation folder unless its checkboxes already show."""
    if not page.get_by_text(DARK, exact=True).first.is_visible():
        page.get_by_text("Presentation", exact=True).first.click(timeout=60_000)
    page.get_by_text(DARK, exact=True).first.wait_for(state="visible", timeout=60_000)


def _checkbox(page, label: str):
    row = page.get_by_text(label, exact=True).first.locator(
        "xpath=ancestor::div[.//input[@type='checkbox']][1]"
    )
    return row.locator("input[type='checkbox']").first


def _set_box(page, label: str, on: bool) -> None:
    _open_folder(page)
    box = _checkbox(page, label)
    if box.is_checked() != on:
        box.click(force=True, timeout=60_000)
    wait_until(lambda: box.is_checked() == on, timeout=30, what=f"{label} = {on}")


def _close_notifications(page) -> None:
    """Dismiss viser's pop-ups (e.g. "Software WebGL rendering detected"): they sit on the
    canvas's top-left corner (its pixels are orange and grey, in no hue class)."""
    buttons = page.locator("[class*='Notification-root'] button")
    for _ in range(5):
        if buttons.count() == 0:
            return
        try:
            buttons.first.click(timeout=10_000)
        except Exception:  # it closed itself meanwhile
            pass
        page.wait_for_timeout(300)


def _canvas_shot(page) -> np.ndarray:
    """The canvas region of the page as Chromium paints it, RGB ``(H, W, 3)`` uint8."""
    from imageio.v3 import imread

    r = page.evaluate(
        "() => { const r = document.querySelector('canvas').getBoundingClientRect();"
        " return [r.left, r.top, r.width, r.height]; }"
    )
    clip = {"x": max(r[0], 0.0), "y": max(r[1], 0.0), "width": r[2], "height": r[3]}
    # Software WebGL on a loaded machine: one frame can take tens of seconds.
    return imread(io.BytesIO(page.screenshot(clip=clip, timeout=180_000)))[..., :3]


def _shot_until(page, condition, *, timeout: float = 240.0) -> np.ndarray:
    """Canvas shots until ``condition(frame)`` holds (the browser applies scene changes
    asynchronously); the last frame after ``timeout`` s, for the caller's assertion."""
    import time

    deadline = time.monotonic() + timeout
    while True:
        frame = _canvas_shot(page)
        if condition(frame) or time.monotonic() > deadline:
            return frame
        page.wait_for_timeout(500)


def _red(frame: np.ndarray) -> int:
    return class_counts(frame)["red"]


def _background_level(frame: np.ndarray) -> float:
    """Median brightness (0-255) of the canvas: most of it is background."""
    return float(np.median(frame.astype(np.float64).mean(axis=-1)))


def _readable(frame: np.ndarray) -> bool:
    """The surfaces and the path are found by hue. Observed at 1280 x 720 (momentum view,
    t = 0): ~90 000 green, ~30 000 blue and ~1 300 red pixels in either theme."""
    counts = class_counts(frame)
    return counts["green"] >= 3_000 and counts["blue"] >= 3_000 and counts["red"] >= 100


def test_invariant_dark_theme_darkens_the_canvas_and_keeps_surfaces_and_path_readable(tab):
    session, page = tab.session, tab.page
    session.wait_ready(timeout=60)
    session.set_view("momentum")
    session.set_time(0.0)
    _close_notifications(page)
    light = _shot_until(page, lambda f: _background_level(f) > 200 and _readable(f))
    _keep(light, "light")
    assert _background_level(light) > 200, _background_level(light)
    assert _readable(light), class_counts(light)

    _set_box(page, DARK, True)
    try:
        dark = _shot_until(page, lambda f: _background_level(f) < 60 and _readable(f))
        _keep(dark, "dark")
        assert _background_level(dark) < 60, _background_level(dark)
        assert _readable(dark), class_counts(dark)
    finally:
        _set_box(page, DARK, False)
        again = _shot_until(page, lambda f: _background_level(f) > 200)
        session.set_view("both")
    assert _background_level(again) > 200, _background_level(again)


def test_invariant_trail_at_t0_has_fewer_red_pixels_than_the_full_path(tab):
    """At t = 0 the trail shows nothing of the path: the red pixels are those of the frame
    with the path hidden (the red h_x axis); at the end of the run it is the whole path."""
    session, page = tab.session, tab.page
    session.wait_ready(timeout=60)
    session.set_view("momentum")
    session.set_time(0.0)
    _close_notifications(page)
    full = _red(_shot_until(page, lambda f: _background_level(f) > 200 and _red(f) >= 100))
    session.set_visible("path", False)
    try:
        no_path = _red(_shot_until(page, lambda f: _red(f) <= full - 100))
    finally:
        session.set_visible("path", True)
    # Observed (1280 x 720, default scenario): ~1300 red px with the path, ~900 without.
    assert full - no_path >= 100, (full, no_path)
    gap = full - no_path
    _set_box(page, TRAIL, True)
    try:
        wait_until(lambda: not session.scene.path.visible, timeout=60, what="trail mode shown")
        start_frame = _shot_until(page, lambda f: _red(f) <= no_path + 0.25 * gap)
        _keep(start_frame, "trail_t0")
        at_start = _red(start_frame)
        assert at_start < full and at_start <= no_path + 0.25 * gap, (at_start, no_path, full)
        session.set_time(float(session.trajectory.t[-1]))
        end_frame = _shot_until(page, lambda f: _red(f) >= no_path + 0.75 * gap)
        _keep(end_frame, "trail_end")
        at_end = _red(end_frame)
        # At the end the whole path is revealed again (within the frame-to-frame noise).
        assert at_end >= no_path + 0.75 * gap, (at_start, at_end, no_path, full)
    finally:
        _set_box(page, TRAIL, False)
        session.set_time(0.0)
        session.set_view("both")


def test_invariant_presenter_mode_draws_thicker_lines(tab):
    """The path's width doubles (2.5 -> 5 px), and so do the axes' radii."""
    session, page = tab.session, tab.page
    session.wait_ready(timeout=60)
    session.set_view("momentum")
    session.set_time(0.0)
    _close_notifications(page)
    normal = _red(_shot_until(page, lambda f: _background_level(f) > 200 and _red(f) >= 100))
    _set_box(page, PRESENTER, True)
    try:
        wait_until(lambda: session.presentation.presenter, timeout=60, what="presenter shown")
        frame = _shot_until(page, lambda f: _red(f) > 1.4 * normal)
        _keep(frame, "presenter")
        assert _red(frame) > 1.4 * normal, (normal, _red(frame))
    finally:
        _set_box(page, PRESENTER, False)
        session.set_view("both")


def test_invariant_hovering_a_control_shows_its_hint(tab):
    """viser draws a control's ``hint`` as a tooltip over its input (after 0.5 s of hover):
    the page shows the text of viewer.panels.hints for the Dark theme checkbox and for the number
    box of a slider with a unit."""
    from attitude_lab.viewer.panels.gui import LABELS
    from attitude_lab.viewer.panels.hints import hint_for
    from browser_helpers import control_input

    page = tab.page
    _open_folder(page)
    for label, target in (
        (DARK, _checkbox(page, DARK)),
        (LABELS["rates"][0], control_input(page, LABELS["rates"][0])),
    ):
        hint = hint_for(label)
        assert hint
        target.hover(force=True, timeout=60_000)
        page.get_by_text(hint, exact=True).first.wait_for(state="visible", timeout=60_000)
        page.mouse.move(0, 0)

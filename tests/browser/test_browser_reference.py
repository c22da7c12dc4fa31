"""Real Chromium: the reference toggle in the panel, its ghost and its error plot (issue 9 s. 3).

Oracles: the pixels of the real WebGL frame (the ghost's cyan hue, see :func:`_ghost_pixels`),
the uPlot charts the page drew (``window.__viserTestpoints.uplots``), both driven by what a
person does in the page: ticking the ``Reference solution`` checkbox, typing an rtol.
"""

from __future__ import annotations

import math
import os

import numpy as np
from attitude_lab.viewer.compute.reference import ERROR_PLOT
from attitude_lab.viewer.panels.gui import LABELS
from attitude_lab.viewer.panels.reference import REFERENCE_LABELS
from attitude_lab.viewer.server.security import render
from browser_helpers import (
    VIEWPORT,
    hue_saturation_value,
    rgb_of,
    type_value,
    wait_until,
)

#: The ghost is a cyan (0, 200, 230) wireframe, hue ~188 deg (antialiased edges blend it
#: with the background and the body). Nothing else in the spacecraft view has that hue (the
#: wings are ~226 deg, the axes 0/120/240 deg, omega magenta, h orange).
GHOST_HUE = (172.0, 206.0)
GHOST_MIN_SATURATION = 0.3
GHOST_MIN_VALUE = 0.45

_PLOTS_JS = """() => Object.values(window.__viserTestpoints?.uplots ?? {}).map(({chart}) => ({
  title: chart.root.querySelector('.u-title')?.textContent ?? '',
  n: (chart.data?.[1] ?? []).length,
  max: Math.max(...Array.from(chart.data?.[1] ?? [-99])),
}))"""


def _ghost_pixels(frame: np.ndarray) -> int:
    hue, sat, val = hue_saturation_value(rgb_of(frame))
    lo, hi = GHOST_HUE
    mask = (hue >= lo) & (hue < hi) & (sat >= GHOST_MIN_SATURATION) & (val >= GHOST_MIN_VALUE)
    return int(mask.sum())


def _render(session) -> np.ndarray:
    w, h = VIEWPORT["width"], VIEWPORT["height"]
    return rgb_of(render(session.client, height=h, width=w, transport_format="png", timeout=60.0))


def _keep(frame: np.ndarray, name: str) -> None:
    """Save a frame for a person to look at when ATTITUDE_TEST_FRAMES names a directory."""
    where = os.environ.get("ATTITUDE_TEST_FRAMES")
    if where:
        import imageio.v3 as iio

        os.makedirs(where, exist_ok=True)
        iio.imwrite(os.path.join(where, f"reference_{name}.png"), frame)


def _error_plot(page) -> dict | None:
    for p in page.evaluate(_PLOTS_JS):
        if p["title"].startswith(ERROR_PLOT.title):
            return p
    return None


def _checkbox(page, label: str):
    row = page.get_by_text(label, exact=True).first.locator(
        "xpath=ancestor::div[.//input[@type='checkbox']][1]"
    )
    return row.locator("input[type='checkbox']").first


def test_invariant_reference_toggle_ghost_pixels_and_error_plot_react(tab_factory):
    tab = tab_factory()
    session, page = tab.session, tab.page
    session.set_view("spacecraft")
    session.set_time(40.0)
    off = _render(session)
    _keep(off, "off")
    before = _ghost_pixels(off)

    # Tick the checkbox in the page, as a student would.
    generation = session.generation
    _checkbox(page, REFERENCE_LABELS["toggle"]).check(force=True, timeout=60_000)
    wait_until(
        lambda: session.generation > generation and session.prepared.reference is not None,
        timeout=90,
        what="reference computed",
    )
    session.wait_ready(timeout=60)
    session.set_time(40.0)
    assert session._reference.ghost.visible
    on = _render(session)
    _keep(on, "on")
    after = _ghost_pixels(on)
    # Observed (1280 x 720, default scenario, t = 40 s): 0 cyan pixels without the ghost,
    # ~1 700 with it (its edges outline the bus, the wings and the dish).
    assert after >= 800 and after > 10 * max(before, 50), (before, after)

    # The error plot exists in the page and shows the default run's round-off-level error.
    wait_until(lambda: _error_plot(page) is not None, timeout=60, what="error plot drawn")
    wait_until(lambda: _error_plot(page)["n"] > 10, timeout=60, what="error plot data")
    tight = _error_plot(page)["max"]  # log10 of the largest error [rad]
    assert tight < -9.0, tight  # rk45 at its default rtol 3e-14 vs the exact solution

    # A looser rtol typed in the page: the plotted error level rises by decades.
    generation = session.generation
    type_value(page, LABELS["rtol"], "1e-6")
    wait_until(lambda: session.generation > generation, timeout=90, what="rtol recomputed")
    session.wait_ready(timeout=60)
    assert session.scenario.rtol == 1e-6

    def risen() -> bool:
        p = _error_plot(page)
        return p is not None and math.isfinite(p["max"]) and p["max"] > tight + 3.0

    wait_until(risen, timeout=60, what="plotted error level rose with rtol")

    # Off again in the page: the ghost's pixels go.
    _checkbox(page, REFERENCE_LABELS["toggle"]).uncheck(force=True, timeout=60_000)
    wait_until(lambda: not session._reference.ghost.visible, timeout=30, what="ghost hidden")
    session.wait_ready(timeout=60)
    hidden = _ghost_pixels(_render(session))
    assert hidden < 0.2 * after, (hidden, after)

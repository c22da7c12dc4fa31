"""Framing in real Chromium at the window sizes of issue 7 (1600x1000, 1280x720, 1024x768).

The GUI panel is docked on the right, so the canvas is the area it leaves free. Oracles: the
DOM (canvas and panel rectangles) and the rendered WebGL frame at the canvas' size: its
non-background pixels (anything not the white page) must lie inside the frame with a margin
(nothing cut off, so nothing under the panel) and span at least 60 % of its height.
"""

from __future__ import annotations

import numpy as np
import pytest
from attitude_lab.propagation.scenarios.scenario import load_scenario
from attitude_lab.viewer.server.security import render
from browser_helpers import open_tab, rgb_of, wait_until

SIZES = ((1600, 1000), (1280, 720), (1024, 768))

_RECTS_JS = """() => {
  const c = document.querySelector('canvas').getBoundingClientRect();
  const title = [...document.querySelectorAll('*')].find(
    (e) => e.childElementCount === 0 && e.textContent === 'Attitude Lab');
  let panel = null;
  for (let e = title; e; e = e.parentElement) {
    const r = e.getBoundingClientRect();
    if (r.height > 0.8 * window.innerHeight) { panel = r; break; }
  }
  return {canvas: [c.left, c.top, c.width, c.height],
          panel: panel ? [panel.left, panel.top, panel.width, panel.height] : null};
}"""


def _content_box(frame: np.ndarray, *, tol: int = 12) -> tuple[int, int, int, int]:
    """``(x0, x1, y0, y1)`` of the pixels differing from white by more than ``tol``."""
    mask = np.abs(rgb_of(frame).astype(np.int16) - 255).max(axis=-1) > tol
    ys, xs = np.nonzero(mask)
    assert xs.size > 0, "blank frame"
    return int(xs.min()), int(xs.max()), int(ys.min()), int(ys.max())


@pytest.fixture(scope="module", params=SIZES, ids=[f"{w}x{h}" for w, h in SIZES])
def sized_tab(request, app, chromium):
    w, h = request.param
    tab = open_tab(app, chromium, viewport={"width": w, "height": h})
    yield tab
    tab.page.close()


@pytest.mark.parametrize("view", ["both", "spacecraft", "momentum"])
def test_invariant_views_fill_the_free_area(sized_tab, view):
    """Observed: content spans 70-80 % of the canvas height (both: stacked below 16:9)."""
    session, page = sized_tab.session, sized_tab.page
    session.wait_ready(timeout=60)
    rects = page.evaluate(_RECTS_JS)
    cx, _cy, cw, ch = rects["canvas"]
    assert rects["panel"] is not None, rects
    # The canvas ends where the panel begins: the free area.
    assert cx + cw <= rects["panel"][0] + 1, rects
    assert cw < page.viewport_size["width"] - 200, rects
    session.set_view(view)
    session.set_time(100.0)
    # The session frames for the canvas' aspect, as the browser reports it.
    wait_until(
        lambda: abs(session.client.camera.aspect - cw / ch) < 0.01,
        timeout=30,
        what="camera aspect = canvas aspect",
    )
    w, h = int(cw), int(ch)
    frame = render(session.client, height=h, width=w, transport_format="png", timeout=60)
    x0, x1, y0, y1 = _content_box(frame)
    margin = 3
    assert x0 >= margin and x1 <= w - 1 - margin, (view, (x0, x1, y0, y1), (w, h))
    assert y0 >= margin and y1 <= h - 1 - margin, (view, (x0, x1, y0, y1), (w, h))
    assert (y1 - y0) >= 0.6 * h, (view, (x0, x1, y0, y1), (w, h))


def test_invariant_torque_spiral_stays_in_the_frame(sized_tab):
    """The constant-torque preset's h_B spiral (|h| grows along the run) over 1000 s: the
    momentum view is framed for it, nothing leaves the canvas at the end of the run."""
    session, page = sized_tab.session, sized_tab.page
    generation = session.generation
    session.load_scenario(load_scenario("seed_constant_torque"), preset="seed_constant_torque")
    wait_until(lambda: session.generation > generation, timeout=90, what="preset computed")
    session.wait_ready(timeout=90)
    session.set_view("momentum")
    session.set_time(float(session.trajectory.t[-1]))
    cw, ch = page.evaluate(_RECTS_JS)["canvas"][2:]
    w, h = int(cw), int(ch)
    frame = render(session.client, height=h, width=w, transport_format="png", timeout=60)
    x0, x1, y0, y1 = _content_box(frame)
    assert 3 <= x0 and x1 <= w - 4 and 3 <= y0 and y1 <= h - 4, ((x0, x1, y0, y1), (w, h))
    session.set_view("both")

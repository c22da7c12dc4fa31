"""Real-browser tests: headless Chromium (Playwright) driving the running app.

One app server and one browser for the module (conftest.py); each test opens the tabs it
needs. Oracles: what the DOM shows (labels, messages), what the browser renders (pixel hue
classes of the real WebGL frame, see browser_helpers), and the server's per-tab sessions
(generation counter, scenario, trajectory) as the browser's inputs drive them.
"""

from __future__ import annotations

import numpy as np
import pytest
from attitude_lab.viewer.panels.gui import LABELS
from attitude_lab.viewer.server.security import render
from browser_helpers import (
    VIEWPORT,
    class_counts,
    classify,
    control_input,
    non_background_fraction,
    open_tab,
    rgb_of,
    slider_thumb,
    type_value,
    wait_until,
)

# Labels the page must show once loaded (viewer.panels.gui.LABELS, the GUI's stable contract).
PAGE_LABELS = (
    *LABELS["moments"],
    *LABELS["rates"],
    LABELS["preset"],
    LABELS["method"],
    LABELS["duration"],
    LABELS["time"],
    LABELS["view"],
    LABELS["speed"],
)
I3 = LABELS["moments"][2]
OMEGA_Y = LABELS["rates"][1]


def _moments(scenario) -> np.ndarray:
    return np.sort(np.linalg.eigvalsh(np.asarray(scenario.inertia_B)))


def _render(session, *, hidden: tuple[str, ...] = ()) -> np.ndarray:
    """The browser's WebGL frame (PNG transport, lossless) with scene elements ``hidden``."""
    for key in hidden:
        session.scene.set_visible(key, False)
    try:
        # Scene changes and the render request travel in order on this client's websocket.
        w, h = VIEWPORT["width"], VIEWPORT["height"]
        return rgb_of(
            render(session.client, height=h, width=w, transport_format="png", timeout=60.0)
        )
    finally:
        for key in hidden:
            session.scene.set_visible(key, True)


# ---- the page -------------------------------------------------------------------------------


def test_invariant_page_loads_with_the_gui(tab):
    page = tab.page
    for label in PAGE_LABELS:
        loc = page.get_by_text(label, exact=True)
        assert loc.count() >= 1, f"label {label!r} not in the page"
    assert page.get_by_text(LABELS["moments"][0], exact=True).first.is_visible()
    # The status line shows the computed default scenario.
    page.get_by_text("Ready:", exact=False).first.wait_for(timeout=30_000)
    assert tab.session.trajectory is not None
    # The number box of a slider shows the session's value.
    value = float(control_input(page, I3).input_value())
    assert value == pytest.approx(tab.session.gui.moments[2].value, rel=1e-3)


# ---- what the browser renders ---------------------------------------------------------------


def test_invariant_render_shows_ellipsoid_sphere_and_path(app, chromium):
    """Momentum view of the dzhanibekov preset (a long polhode) at t = 10 s, picked in the GUI.

    Thresholds: frame 1280 x 720 = 921,600 px. Observed (see the report): green ~80,000,
    blue ~4,600 (sphere rim outside the ellipsoid), red ~2,800 of which ~2,400 are the path
    (the rest the red h_x axis). Asserted: green >= 20,000, blue >= 1,000; hiding an element
    removes most of its class (green and blue drop by > 50 %, red by >= 500 px).
    """
    tab = open_tab(app, chromium)
    try:
        session, page = tab.session, tab.page
        generation = session.generation
        control_input(page, LABELS["preset"]).click()
        page.get_by_role("option", name="dzhanibekov", exact=True).click()
        wait_until(lambda: session.generation > generation, timeout=60, what="preset computed")
        session.wait_ready(timeout=60)
        assert session.scenario.name == "dzhanibekov"
        session.set_view("momentum")
        session.set_time(10.0)

        full = _render(session)
        assert non_background_fraction(full) > 0.03, "frame is (nearly) blank"
        counts = class_counts(full)
        assert counts["green"] >= 20_000, counts
        assert counts["blue"] >= 1_000, counts
        no_ellipsoid = class_counts(_render(session, hidden=("ellipsoid",)))
        no_sphere = class_counts(_render(session, hidden=("sphere",)))
        no_path = class_counts(_render(session, hidden=("path",)))
        assert no_ellipsoid["green"] < 0.5 * counts["green"], (counts, no_ellipsoid)
        assert no_sphere["blue"] < 0.5 * counts["blue"], (counts, no_sphere)
        assert counts["red"] - no_path["red"] >= 500, (counts, no_path)

        # The page itself (Playwright's screenshot of the viewport) shows the same scene: compare
        # hue classes left of the GUI panel, where only the canvas is.
        png = page.screenshot()
        from imageio.v3 import imread

        shot = rgb_of(imread(png))
        panel = page.get_by_text(LABELS["preset"], exact=True).first.locator(
            "xpath=ancestor::div[contains(@class, 'mantine-Paper-root')][1]"
        )
        box = panel.bounding_box() if panel.count() else None
        x_max = int(box["x"]) - 2 if box else int(VIEWPORT["width"] * 0.7)
        ours = {k: int(v[:, :x_max].sum()) for k, v in classify(full).items()}
        theirs = {k: int(v[:, :x_max].sum()) for k, v in classify(shot).items()}
        for key in ("green", "blue", "red"):
            assert theirs[key] > 0, (ours, theirs)
            assert 0.5 < theirs[key] / max(ours[key], 1) < 2.0, (key, ours, theirs)
    finally:
        tab.page.close()


# ---- driving the GUI through the browser -----------------------------------------------------


def test_invariant_typing_a_moment_changes_the_trajectory(tab):
    session, page = tab.session, tab.page
    session.wait_ready(timeout=60)
    before_gen = session.generation
    before_h = np.array(session.trajectory.h_B, copy=True)
    old = _moments(session.scenario)
    new_i3 = float(np.round(session.gui.moments[2].value * 1.1, 1))
    type_value(page, I3, new_i3)
    wait_until(lambda: session.generation > before_gen, timeout=60, what="new trajectory")
    session.wait_ready(timeout=60)
    assert new_i3 in np.round(_moments(session.scenario), 1)
    assert not np.allclose(_moments(session.scenario), old)
    after_h = session.trajectory.h_B
    assert after_h.shape != before_h.shape or not np.allclose(after_h, before_h)


def test_invariant_dragging_a_rate_slider_changes_the_trajectory(tab):
    session, page = tab.session, tab.page
    session.wait_ready(timeout=60)
    before_gen = session.generation
    before_rate = float(np.degrees(session.scenario.omega0_B[1]))
    before_h = np.array(session.trajectory.h_B, copy=True)
    thumb = slider_thumb(page, OMEGA_Y)
    thumb.scroll_into_view_if_needed()
    box = thumb.bounding_box()
    x, y = box["x"] + box["width"] / 2, box["y"] + box["height"] / 2
    page.mouse.move(x, y)
    page.mouse.down()
    page.mouse.move(x - 25, y, steps=5)
    page.mouse.up()
    wait_until(lambda: session.generation > before_gen, timeout=60, what="new trajectory")
    # The browser sends intermediate values while dragging: wait for the last one to be shown.
    shown = float(thumb.get_attribute("aria-valuenow"))

    def settled() -> bool:
        session.wait_ready(timeout=60)
        return float(np.degrees(session.scenario.omega0_B[1])) == pytest.approx(shown, abs=0.02)

    wait_until(settled, timeout=60, what=f"omega_y = {shown} deg/s computed")
    after_rate = float(np.degrees(session.scenario.omega0_B[1]))
    assert after_rate < before_rate - 0.1
    # h_B(0) = I omega0 moved with the rate: a different trajectory.
    assert not np.allclose(session.trajectory.h_B[0], before_h[0])


def test_invariant_bad_inertia_is_refused_visibly_and_the_app_recovers(tab):
    session, page = tab.session, tab.page
    session.wait_ready(timeout=60)
    generation = session.generation
    trajectory = session.trajectory
    scenario = session.scenario
    i1, i2, _ = _moments(scenario)
    bad = float(np.ceil(3.0 * (i1 + i2)))  # I3 > I1 + I2: no physical body
    type_value(page, I3, bad)
    message = page.get_by_text("triangle inequality", exact=False).filter(visible=True).first
    message.wait_for(timeout=30_000)
    assert "Refused" in session.status_text
    assert page.get_by_text("Refused", exact=False).filter(visible=True).count() >= 1
    session.wait_ready(timeout=30)
    assert session.generation == generation
    assert session.trajectory is trajectory
    assert session.scenario == scenario
    # A valid value afterwards is computed as usual.
    good = float(np.round(0.5 * (i1 + i2), 1))
    type_value(page, I3, good)
    wait_until(lambda: session.generation > generation, timeout=60, what="recovery")
    session.wait_ready(timeout=60)
    assert good in np.round(_moments(session.scenario), 1)
    assert session.status_text.startswith("Ready")


def test_invariant_two_tabs_hold_independent_parameters(app, chromium, tab):
    other = open_tab(app, chromium)
    try:
        tab.session.wait_ready(timeout=60)
        a, b = tab.session, other.session
        assert a is not b and a.client.client_id != b.client.client_id
        b_scenario, b_generation = b.scenario, b.generation
        a_generation = a.generation
        new_i3 = float(np.round(a.gui.moments[2].value * 0.95, 1))
        type_value(tab.page, I3, new_i3)
        wait_until(lambda: a.generation > a_generation, timeout=60, what="tab A recomputed")
        a.wait_ready(timeout=60)
        assert new_i3 in np.round(_moments(a.scenario), 1)
        assert b.scenario == b_scenario
        assert b.generation == b_generation
        assert float(control_input(other.page, I3).input_value()) != pytest.approx(new_i3)
        # And the other way round.
        new_wy = 12.5
        type_value(other.page, OMEGA_Y, new_wy)
        wait_until(lambda: b.generation > b_generation, timeout=60, what="tab B recomputed")
        assert np.degrees(b.scenario.omega0_B[1]) == pytest.approx(new_wy, abs=1e-6)
        assert np.degrees(a.scenario.omega0_B[1]) != pytest.approx(new_wy, abs=1e-3)
    finally:
        other.page.close()


def test_invariant_closing_a_tab_frees_its_session(app, chromium):
    tab = open_tab(app, chromium)
    cid = tab.client_id
    assert cid in app.sessions
    tab.page.close()
    wait_until(lambda: cid not in app.sessions, timeout=30, what="session freed")
    assert cid not in app.sessions

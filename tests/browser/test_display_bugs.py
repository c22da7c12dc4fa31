"""Real-browser tests of the display bugs of issue 7 section 3 (and the playback/momentum-view
items of section 4): what a class sees in the page and in the rendered WebGL frame.

Oracles: the DOM (control values, status text, legend labels, the uPlot axes' drawn tick
strings), pixel hue classes of the browser's render (browser_helpers: green ellipsoid, blue
sphere, red path), physics for which surface lies inside which (minor-axis spin: the momentum
sphere inside the energy ellipsoid, Vincenzi sec. 3), and the browser's download events.
"""

from __future__ import annotations

import numpy as np
import pytest
from attitude_lab.propagation.scenarios.scenario import load_scenario, preset_text
from attitude_lab.viewer.compute.display import MAX_DEG_PER_FRAME
from attitude_lab.viewer.compute.settings import nice_ceil
from attitude_lab.viewer.panels.gui import LABELS
from attitude_lab.viewer.server.security import render as checked_render
from browser_helpers import (
    class_counts,
    control_input,
    open_tab,
    rgb_of,
    settled_frame,
    type_value,
    wait_until,
)

I3 = LABELS["moments"][2]


def _canvas_render(session, page) -> np.ndarray:
    """The WebGL frame at the canvas' size (the area the docked panel leaves free)."""
    box = page.evaluate(
        "() => { const r = document.querySelector('canvas').getBoundingClientRect();"
        " return [r.width, r.height]; }"
    )
    w, h = int(box[0]), int(box[1])

    def render() -> np.ndarray:
        return rgb_of(
            checked_render(session.client, height=h, width=w, transport_format="png", timeout=60)
        )

    return settled_frame(render, class_counts, rel=0.05, floor=200, tries=6)


def _render_hidden(session, page, key: str) -> np.ndarray:
    session.set_visible(key, False)
    try:
        return _canvas_render(session, page)
    finally:
        session.set_visible(key, True)


def _keep(frame: np.ndarray, name: str) -> None:
    """Save a frame for looking at it when ATTITUDE_KEEP_FRAMES names a directory."""
    import os

    out = os.environ.get("ATTITUDE_KEEP_FRAMES")
    if out:
        from imageio.v3 import imwrite

        imwrite(os.path.join(out, f"{name}.png"), frame)


# ---- both surfaces and the path visible in every regime -------------------------------------

REGIMES = {
    # Spin near the minor axis (I1 smallest): |h|^2 < 2 T I_i for the other axes, so the
    # momentum sphere lies inside the energy ellipsoid, touching it near +-h_x.
    "minor_axis": {"principal_moments": (800.0, 1500.0, 2000.0), "rates_deg_s": (20.0, 2.0, 2.0)},
    # Axisymmetric oblate body (I1 = I2 < I3) spinning mostly transversely: again minor axes.
    "axisymmetric_transverse": {
        "principal_moments": (1000.0, 1000.0, 1800.0),
        "rates_deg_s": (15.0, 6.0, 4.0),
    },
    # Spin near the major axis: the ellipsoid lies inside the sphere.
    "major_axis": {"principal_moments": (800.0, 1500.0, 2000.0), "rates_deg_s": (2.0, 2.0, 20.0)},
}


@pytest.mark.parametrize("regime", sorted(REGIMES))
def test_invariant_sphere_ellipsoid_and_path_visible_in_every_regime(tab, regime):
    """Momentum view in a 1280 x 720 window. With the old draw order (ellipsoid created
    first) the sphere was hidden behind the ellipsoid's depth: observed blue 766 px
    (minor axis) and 2,410 px (axisymmetric, transverse) against green ~110,000 px; with the
    inner surface drawn first the sphere shows through (see the saved frames). Asserted:
    green and blue >= 3,000 px each, and hiding each element removes >= 40 % of its class
    (the path: >= 100 red px)."""
    session, page = tab.session, tab.page
    session.wait_ready(timeout=60)
    changes = dict(REGIMES[regime], principal_axes_euler_deg=(0.0, 0.0, 0.0), duration=60.0)
    generation = session.generation
    session.apply(**changes)
    wait_until(lambda: session.generation > generation, timeout=60, what="regime computed")
    session.wait_ready(timeout=60)
    session.set_view("momentum")
    session.set_time(10.0)
    frame = _canvas_render(session, page)
    _keep(frame, f"regime_{regime}")
    full = class_counts(frame)
    assert full["green"] >= 3_000 and full["blue"] >= 3_000, (regime, full)
    no_sphere = class_counts(_render_hidden(session, page, "sphere"))
    no_ellipsoid = class_counts(_render_hidden(session, page, "ellipsoid"))
    no_path = class_counts(_render_hidden(session, page, "path"))
    assert no_sphere["blue"] < 0.6 * full["blue"], (regime, full, no_sphere)
    assert no_ellipsoid["green"] < 0.6 * full["green"], (regime, full, no_ellipsoid)
    assert full["red"] - no_path["red"] >= 100, (regime, full, no_path)
    session.set_view("both")


# ---- the inertia tensor readout -------------------------------------------------------------


def test_invariant_tensor_readout_follows_a_moment_typed_in_the_page(tab):
    session, page = tab.session, tab.page
    session.wait_ready(timeout=60)
    generation = session.generation
    new_i3 = float(np.round(session.gui.moments[2].value * 1.07, 1))
    type_value(page, I3, new_i3)
    wait_until(lambda: session.generation > generation, timeout=60, what="new trajectory")
    session.wait_ready(timeout=60)
    tensor = np.asarray(session.scenario.inertia_B)
    expected = f"{tensor[2, 2]:10.4g}".strip()
    readout = page.get_by_text("Inertia tensor [kg m^2]", exact=False).first
    # The readout is one markdown block: its text holds the new I_zz.
    block = readout.locator("xpath=ancestor::div[1]").inner_text()
    wait_until(
        lambda: expected in readout.locator("xpath=ancestor::div[1]").inner_text(),
        timeout=30,
        what=f"readout shows {expected} (was {block!r})",
    )


# ---- refused values, text in number fields, scientific notation -----------------------------


def test_invariant_refused_value_reverts_the_control_and_the_message_stays(tab):
    session, page = tab.session, tab.page
    session.wait_ready(timeout=60)
    before = float(control_input(page, I3).input_value())
    moments = np.sort(np.linalg.eigvalsh(np.asarray(session.scenario.inertia_B)))
    bad = float(np.ceil(3.0 * (moments[0] + moments[1])))
    type_value(page, I3, bad)
    page.get_by_text("triangle inequality", exact=False).filter(visible=True).first.wait_for(
        timeout=30_000
    )
    wait_until(
        lambda: float(control_input(page, I3).input_value()) == pytest.approx(before, rel=1e-3),
        timeout=30,
        what=f"I3 back to {before}",
    )
    # The notification may close; the status line keeps the message.
    page.wait_for_timeout(7_000)
    status = page.get_by_text("Refused:", exact=False).filter(visible=True)
    assert status.count() >= 1 and "triangle inequality" in status.first.inner_text()


def test_invariant_method_refused_by_the_worker_reverts_the_dropdown(tab):
    session, page = tab.session, tab.page
    session.load_scenario(load_scenario("seed_constant_torque").replace(duration=50.0))
    session.wait_ready(timeout=60)
    assert session.scenario.method != "exact"
    session.apply(method="exact")  # "exact" refuses a torque (in the worker)
    page.get_by_text("Refused", exact=False).filter(visible=True).first.wait_for(timeout=30_000)
    wait_until(
        lambda: control_input(page, LABELS["method"]).input_value() == session.scenario.method,
        timeout=30,
        what="Method back to the last valid method",
    )


def test_invariant_text_in_a_number_field_is_explained(tab):
    session, page = tab.session, tab.page
    session.wait_ready(timeout=60)
    duration = session.scenario.duration
    type_value(page, LABELS["duration"], "abc")
    page.get_by_text("is not a number", exact=False).filter(visible=True).first.wait_for(
        timeout=30_000
    )
    assert "Duration [s]" in session.status_text
    wait_until(
        lambda: control_input(page, LABELS["duration"]).input_value() != "abc",
        timeout=30,
        what="duration field reverted",
    )
    assert float(control_input(page, LABELS["duration"]).input_value()) == duration


def test_invariant_scientific_notation_reaches_the_torque(tab):
    session, page = tab.session, tab.page
    session.load_scenario(load_scenario("seed_torque_free"), preset="seed_torque_free")
    session.wait_ready(timeout=60)
    generation = session.generation
    type_value(page, LABELS["torque"][2], "1e-3")
    wait_until(lambda: session.generation > generation, timeout=60, what="torque computed")
    session.wait_ready(timeout=60)
    assert session.scenario.torque_B is not None
    assert session.scenario.torque_B[2] == 1e-3
    type_value(page, LABELS["torque"][2], "0")
    wait_until(lambda: session.scenario.torque_B is None, timeout=60, what="torque removed")


# ---- what the scenario is called ------------------------------------------------------------


def test_invariant_status_says_edited_from_the_preset_and_the_uploaded_file(tab):
    session, page = tab.session, tab.page
    session.load_scenario(load_scenario("dzhanibekov"), preset="dzhanibekov")
    session.wait_ready(timeout=60)
    generation = session.generation
    type_value(page, I3, float(np.round(session.gui.moments[2].value * 0.95, 2)))
    wait_until(lambda: session.generation > generation, timeout=60, what="edit computed")
    session.wait_ready(timeout=60)
    assert "edited from dzhanibekov" in session.status_text
    page.get_by_text("edited from dzhanibekov", exact=False).filter(visible=True).first.wait_for(
        timeout=30_000
    )
    assert control_input(page, LABELS["preset"]).input_value() == "edited from dzhanibekov"
    generation = session.generation
    text = preset_text("dzhanibekov").replace("duration = 60.0", "duration = 11.0")
    # The hidden <input type=file> of the scenario's upload button (the panel has another).
    page.get_by_role("button", name=LABELS["upload"], exact=True).locator(
        "xpath=preceding-sibling::input[@type='file']"
    ).set_input_files(
        files=[{"name": "racket.toml", "mimeType": "text/plain", "buffer": text.encode()}]
    )
    wait_until(lambda: session.generation > generation, timeout=60, what="upload computed")
    session.wait_ready(timeout=60)
    assert "racket.toml" in session.status_text and "edited" not in session.status_text
    # The server has set the dropdown; its message may still be on its way to the page.
    wait_until(
        lambda: control_input(page, LABELS["preset"]).input_value() == "racket.toml",
        timeout=30,
        what="the preset field shows the uploaded file's name",
    )


# ---- downloads, buttons, slider limits, playing state ---------------------------------------


def test_invariant_one_click_downloads_and_one_toml_button(tab):
    session, page = tab.session, tab.page
    session.wait_ready(timeout=60)
    toml_buttons = page.get_by_role("button", name="TOML", exact=False)
    assert toml_buttons.count() == 1
    with page.expect_download(timeout=30_000) as info:
        page.get_by_role("button", name=LABELS["toml"], exact=True).click()
    assert info.value.suggested_filename == f"{session.scenario.name}.toml"
    assert page.locator("a[download]").count() == 0  # no notification link to click


def test_invariant_rate_slider_limits_are_round(tab):
    session, page = tab.session, tab.page
    session.apply(rates_deg_s=(1.15, 20.053523, -1.72))  # 2 x 20.05 = 40.107046 before
    session.wait_ready(timeout=60)
    for h in session.gui.rates:
        assert h.max == nice_ceil(h.max) and h.min == -h.max, (h.min, h.max)
    assert session.gui.rates[0].max == 50.0
    label = page.get_by_text(LABELS["rates"][0], exact=True).first
    row = label.locator("xpath=ancestor::div[.//input[not(@type='hidden')]][1]")
    assert "40.107" not in row.inner_text() and "50" in row.inner_text()


def test_invariant_loading_a_preset_keeps_playing(tab):
    session, page = tab.session, tab.page
    session.wait_ready(timeout=60)
    session.set_playing(True)
    generation = session.generation
    control_input(page, LABELS["preset"]).click()
    page.get_by_role("option", name="axisymmetric_spinner", exact=True).click()
    wait_until(lambda: session.generation > generation, timeout=60, what="preset computed")
    session.wait_ready(timeout=60)
    page.wait_for_timeout(1_000)
    assert session.playing
    session.set_time(0.0)


# ---- playback aliasing ----------------------------------------------------------------------


def test_invariant_default_speed_does_not_alias_and_a_fast_speed_warns(app, chromium):
    tab = open_tab(app, chromium)
    try:
        session, page = tab.session, tab.page
        session.load_scenario(load_scenario("dzhanibekov"), preset="dzhanibekov")
        session.wait_ready(timeout=60)
        omega_max = float(np.degrees(np.max(np.linalg.norm(session.trajectory.omega_B, axis=1))))
        per_frame = session.clock.speed * omega_max / 40.0
        assert per_frame <= MAX_DEG_PER_FRAME, (session.clock.speed, omega_max)
        assert float(control_input(page, LABELS["speed"]).input_value()) == session.clock.speed
        type_value(page, LABELS["speed"], 20)
        page.get_by_text("aliases", exact=False).filter(visible=True).first.wait_for(timeout=30_000)
    finally:
        tab.page.close()


# ---- prescribed rate histories (Patera) -----------------------------------------------------


def test_invariant_momentum_view_says_it_does_not_apply_to_a_prescribed_rate(app, chromium):
    tab = open_tab(app, chromium)
    try:
        session, page = tab.session, tab.page
        session.load_scenario(load_scenario("pure_coning"), preset="pure_coning")
        session.wait_ready(timeout=60)
        session.set_view("momentum")
        session.set_time(1.0)
        frame = _canvas_render(session, page)
        _keep(frame, "prescribed")
        counts = class_counts(frame)
        # No surfaces (each is > 40,000 px when drawn): only the green and blue axis lines.
        assert counts["green"] < 2_000 and counts["blue"] < 2_000, counts
        assert session.scene.mom_note.visible
        assert "do not apply" in session.scene.mom_note.text
    finally:
        tab.page.close()


# ---- plot axes and legends ------------------------------------------------------------------

_PLOTS_JS = """() => Object.values(window.__viserTestpoints?.uplots ?? {}).map(({chart}) => {
  const axis = chart.axes[1];
  const ctx = chart.ctx;
  ctx.save();
  ctx.font = Array.isArray(axis.font) ? axis.font[0] : axis.font;
  const widths = (axis._values ?? []).map((v) => ctx.measureText(String(v)).width);
  ctx.restore();
  return {
    title: chart.root.querySelector('.u-title')?.textContent ?? '',
    values: (axis._values ?? []).map(String),
    size: axis._size,
    gap: axis.gap,
    textWidth: Math.max(0, ...widths) / (window.devicePixelRatio || 1),
    legend: [...chart.root.querySelectorAll('.u-legend .u-label')].map((e) => e.textContent),
  };
})"""


def _show_plot(page, title: str) -> None:
    label = page.get_by_text(f"Show {title}", exact=True).first
    row = label.locator("xpath=ancestor::div[.//input[@type='checkbox']][1]")
    box = row.locator("input[type='checkbox']").first
    if not box.is_checked():
        box.check(force=True)


def test_invariant_plot_axes_and_legends_read_at_any_magnitude(tab):
    """Euler angles unwrapped to -20 000 deg and a relative variation near 1e-12: every y
    tick label is a distinct number with its sign, drawn inside the axis' width; the
    conservation plot is on a log scale (ticks at powers of ten); the legends show the values
    at the playback time (numbers after "="), not "--"."""
    session, page = tab.session, tab.page
    generation = session.generation
    # Spin 20 deg/s about the major axis x for 1000 s: the first Euler angle (sequence 123)
    # unwraps to about -20 000 deg (q_BN: the frame angle runs against the body's turn).
    session.apply(
        principal_moments=(2000.0, 1500.0, 1000.0),
        principal_axes_euler_deg=(0.0, 0.0, 0.0),
        rates_deg_s=(20.0, 0.2, 0.2),
        duration=1000.0,
        step=0.5,
    )
    wait_until(lambda: session.generation > generation, timeout=60, what="spin computed")
    session.wait_ready(timeout=60)
    _show_plot(page, "Euler angles")
    session.set_time(500.0)

    def plots() -> dict[str, dict]:
        return {p["title"].split(" — ")[0]: p for p in page.evaluate(_PLOTS_JS)}

    wait_until(
        lambda: {"Euler angles", "Relative variation"} <= set(plots()),
        timeout=30,
        what="Euler and conservation plots drawn",
    )

    def drawn() -> bool:
        shown = plots()
        return all(
            shown[k]["values"] and any("=" in x for x in shown[k]["legend"])
            for k in ("Euler angles", "Relative variation")
        )

    wait_until(drawn, timeout=30, what="axes and legend values drawn")
    shown = plots()
    euler = shown["Euler angles"]
    numbers = [float(v) for v in euler["values"]]  # parses: no lost signs or separators
    assert len(set(numbers)) == len(numbers) >= 3, euler
    angles = session.trajectory.euler("123", unwrap=True)  # degrees, as plotted by default
    assert min(numbers) <= angles.min() and max(numbers) >= angles.max(), (euler, angles.min())
    assert max(abs(angles.min()), abs(angles.max())) >= 15_000  # the case is what it should be
    assert euler["size"] >= euler["textWidth"] + euler["gap"], euler
    conservation = shown["Relative variation"]
    exps = [float(v) for v in conservation["values"]]
    assert all(v > 0 for v in exps) and max(exps) <= 1e-3, conservation  # powers of ten
    assert conservation["size"] >= conservation["textWidth"] + conservation["gap"], conservation
    for plot in shown.values():
        for entry in plot["legend"][1:]:
            assert "--" not in entry, plot["legend"]
        assert any("=" in x for x in plot["legend"]), plot["legend"]
    phi_label = next(x for x in euler["legend"] if x.startswith("φ"))
    phi_500 = float(phi_label.split("=")[1])
    phi_true = float(np.interp(500.0, session.trajectory.t, angles[:, 0]))
    assert phi_500 == pytest.approx(phi_true, rel=2e-3, abs=0.5)

"""Real-browser tests of the Physics and Conventions readouts (issue 9 secs. 2 and 5).

Oracles: what the page shows (the readouts' text in the DOM, the uPlot charts' series and data
as the browser holds them) against independent computations:
``propagation.methods.exact.flip_period``
for the predicted flip period (cross-implementation with the period measured from the rk45
samples), scipy's ``Rotation`` for the Euler angles of the pose shown, and the Euler angles
the user typed for the gimbal-lock warning.
"""

from __future__ import annotations

import os
import re

import numpy as np
import pytest
from attitude_lab.propagation.methods.exact import flip_period
from attitude_lab.viewer.panels.gui import LABELS
from browser_helpers import control_input, type_value, wait_until
from scipy.spatial.transform import Rotation

NUM = r"([-+]?\d+(?:\.\d*)?(?:e[-+]?\d+)?)"

_CHARTS_JS = """() => Object.values(window.__viserTestpoints?.uplots ?? {}).map(({chart}) => ({
  title: chart.root.querySelector('.u-title')?.textContent ?? '',
  labels: chart.series.map((s) => String(s.label ?? '')),
  data: chart.data.map((col) => Array.from(col ?? [])),
}))"""


def _text(page, needle: str) -> str:
    """Text of the visible element containing ``needle`` ('' if none yet)."""
    loc = page.get_by_text(needle, exact=False).filter(visible=True)
    return loc.first.inner_text() if loc.count() else ""


def _number(text: str, label: str) -> float:
    m = re.search(re.escape(label) + r"\s*" + NUM, text)
    assert m is not None, f"{label!r} not in {text!r}"
    return float(m.group(1))


def _choose(page, label: str, option: str) -> None:
    control_input(page, label).click()
    page.get_by_role("option", name=option, exact=True).click()


def _keep(page, name: str) -> None:
    """Save a page screenshot when ATTITUDE_KEEP_FRAMES names a directory (for looking)."""
    out = os.environ.get("ATTITUDE_KEEP_FRAMES")
    if out:
        page.screenshot(path=os.path.join(out, f"{name}.png"))


def _load_preset(tab, name: str) -> None:
    session, page = tab.session, tab.page
    generation = session.generation
    _choose(page, LABELS["preset"], name)
    wait_until(lambda: session.generation > generation, timeout=90, what=f"{name} computed")
    session.wait_ready(timeout=90)
    assert session.scenario.name == name


def test_cross_implementation_dzhanibekov_flip_periods_in_the_page(tab):
    """The dzhanibekov preset, loaded through the panel: the Physics readout shows the flip
    period predicted by exact.flip_period and the one measured from the rk45 samples, equal to
    1e-6 relative; the omega_B plot in the browser carries a marker at each predicted flip."""
    _load_preset(tab, "dzhanibekov")
    session, page = tab.session, tab.page
    s = session.scenario
    predicted = flip_period(s.inertia_B, s.omega0_B)

    def shown() -> bool:
        return "flip period measured:" in _text(page, "flip period measured:")

    wait_until(shown, timeout=60, what="flip periods in the Physics readout")
    pred = _number(_text(page, "flip period predicted:"), "flip period predicted:")
    meas = _number(_text(page, "flip period measured:"), "flip period measured:")
    assert pred == pytest.approx(predicted, rel=1e-6)
    assert abs(meas / predicted - 1.0) < 1e-6
    assert "tumbling" in _text(page, "tumbling")
    readout = page.get_by_text("flip period measured:", exact=False).first
    readout.scroll_into_view_if_needed()
    _keep(page, "readouts_physics")

    def omega_chart() -> dict | None:
        for chart in page.evaluate(_CHARTS_JS):
            if chart["title"].startswith("Body rates") and "predicted flips" in chart["labels"]:
                return chart
        return None

    wait_until(lambda: omega_chart() is not None, timeout=60, what="flip markers on omega_B")
    chart = omega_chart()
    k = chart["labels"].index("predicted flips")
    x, marker = np.array(chart["data"][0]), np.array(chart["data"][k])
    spikes = np.sort(x[marker == 1.0])
    expected = session.prepared.readouts.flip_times
    assert spikes.size == expected.size == 5
    # independent: consecutive markers are one predicted flip period apart
    np.testing.assert_allclose(np.diff(spikes), predicted, rtol=1e-9)


def _conventions(page) -> str:
    """The whole Conventions readout (one markdown: its values belong to one pose)."""
    item = page.get_by_text("round trip q → DCM → Euler → q", exact=False).filter(visible=True)
    if not item.count():
        return ""
    return item.first.locator("xpath=ancestor::ul[1]").inner_text()


def test_invariant_euler_sequence_change_updates_the_conventions_readout(tab):
    """Scrubbed to t = 10 s and another Euler sequence chosen in the panel: the Conventions
    readout names the sequence and shows the Euler angles of the quaternion it shows, equal
    to scipy's intrinsic angles of that quaternion."""
    session, page = tab.session, tab.page
    type_value(page, LABELS["time"], 10)
    wait_until(lambda: abs(session.clock.t - 10.0) < 0.02, timeout=60, what="scrubbed to 10 s")
    for seq in ("313", "231"):
        _choose(page, LABELS["euler_sequence"], seq)
        wait_until(
            lambda s=seq: f"Euler {s} [deg]" in _conventions(page),
            timeout=60,
            what=f"Euler {seq} in the Conventions readout",
        )
        session.wait_ready(timeout=60)
        text = _conventions(page)
        q_text = re.search(r"q_BN \(xyzw\) = \[([^\]]*)\]", text).group(1)
        q = np.array([float(v) for v in q_text.split(",")])
        angles = [_number(text, f"{a} =") for a in ("a1", "a2", "a3")]
        ref = Rotation.from_quat(q).as_euler(seq.translate(str.maketrans("123", "XYZ")), True)
        np.testing.assert_allclose(angles, ref, atol=2e-3)
        assert np.max(np.abs(angles)) > 1.0  # a non-trivial pose, not the identity at t = 0
    page.get_by_text(
        "round trip q → DCM → Euler → q", exact=False
    ).first.scroll_into_view_if_needed()
    _keep(page, "readouts_conventions")


def _check_gimbal_band(page) -> None:
    """The Euler plot, shown through its checkbox, carries the gimbal-lock band: 1 at t = 0
    (2 deg from lock, inside the 10 deg threshold), and 0 at the samples where the plotted
    middle angle is farther than 10 deg from +-90."""
    label = page.get_by_text("Show Euler angles", exact=True).first
    box = label.locator("xpath=ancestor::div[.//input[@type='checkbox']][1]").locator(
        "input[type='checkbox']"
    )
    if not box.first.is_checked():
        box.first.check(force=True)

    def chart() -> dict | None:
        for c in page.evaluate(_CHARTS_JS):
            if c["title"].startswith("Euler angles") and any(
                lbl.startswith("near gimbal lock") for lbl in c["labels"]
            ):
                return c
        return None

    wait_until(lambda: chart() is not None, timeout=60, what="gimbal band on the Euler plot")
    c = chart()
    k = next(i for i, lbl in enumerate(c["labels"]) if lbl.startswith("near gimbal lock"))
    band, theta = np.array(c["data"][k]), np.array(c["data"][2])
    assert band[0] == 1.0
    far = 90.0 - np.abs(theta) > 10.0 + 1e-6
    assert far.any() and np.all(band[far] == 0.0)


def test_invariant_near_gimbal_lock_attitude_shows_the_warning(tab):
    """An initial attitude typed in the panel 2 deg from 321's lock (a2 = 88 deg): at t = 0 the
    Conventions readout warns in words; moved away (a2 = 40 deg) the warning goes."""
    session, page = tab.session, tab.page
    if session.gui.euler_sequence.value != "321":
        _choose(page, LABELS["euler_sequence"], "321")
        wait_until(
            lambda: "Euler 321 [deg]" in _text(page, "Euler 321 [deg]"),
            timeout=60,
            what="sequence 321",
        )
    session.wait_ready(timeout=60)
    for a2, words in ((88.0, "Near gimbal lock"), (40.0, "far from lock")):
        generation = session.generation
        type_value(page, LABELS["euler"][1], a2)
        wait_until(
            lambda g=generation: session.generation > g, timeout=60, what=f"a2 = {a2} computed"
        )
        session.wait_ready(timeout=60)
        session.set_time(0.0)
        wait_until(lambda w=words: w in _conventions(page), timeout=60, what=words)
        text = _conventions(page)
        assert "Euler 321 [deg]" in text and "t = 0.00 s" in _text(page, "Conventions at t")
        distance = _number(text, "° is")
        assert distance == pytest.approx(90.0 - a2, abs=1e-3)
        if a2 == 88.0:
            assert "⚠️" in text
            _check_gimbal_band(page)
            page.get_by_text("round trip q → DCM", exact=False).first.scroll_into_view_if_needed()
            _keep(page, "readouts_gimbal")

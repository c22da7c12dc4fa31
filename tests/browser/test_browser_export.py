"""Real-browser tests of the Export and Scenario buttons and of the progress indicator.

The session sends files with ``client.send_file_download(..., save_immediately=True)``: one
click on the GUI button saves the file; the tests click it inside ``page.expect_download()``
and read the file Chromium saved. Uploads go through
the upload button's hidden ``<input type=file>`` (the file chooser it opens, or
``set_input_files`` on it).

Oracles: the server's session (``session.trajectory``, ``session.scenario``, generation) for
what a file must contain; physics for the CSV rows (``h = I omega``, ``T = omega . I omega / 2``,
unit quaternions); the PNG format (magic bytes, decoded size, pixel variance); what the DOM
shows (refusal message, progress bar, status line).
"""

from __future__ import annotations

import csv
import io

import numpy as np
import pytest
from attitude_lab.propagation.scenarios.scenario import (
    load_scenario,
    load_scenario_text,
    preset_text,
)
from attitude_lab.viewer.panels.gui import LABELS
from browser_helpers import (
    VIEWPORT,
    control_input,
    download,
    non_background_fraction,
    ready_tab,
    wait_until,
)
from imageio.v3 import imread

CSV_HEADER = "t,qx,qy,qz,qw,wx,wy,wz,phi_deg,theta_deg,psi_deg,hx,hy,hz,T".split(",")
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def _panel_progress_bars(page):
    """Progress bars of the GUI panel (not those of the file-transfer notifications)."""
    # The bar's root (full width): its role=progressbar section is 0 px wide at value 0,
    # which Playwright counts as hidden.
    return page.locator(
        "xpath=//*[contains(@class, 'mantine-Progress-root')]"
        "[not(ancestor::*[contains(@class, 'mantine-Notification')])]"
    )


# ---- downloads ------------------------------------------------------------------------------


def test_invariant_csv_download_holds_the_sessions_trajectory(tab):
    session, page = ready_tab(tab)
    traj, scenario = session.trajectory, session.scenario
    data = download(page, LABELS["csv"], f"{scenario.name}_trajectory.csv")
    rows = list(csv.reader(io.StringIO(data.decode("utf-8"))))
    assert rows[0] == CSV_HEADER
    table = np.array(rows[1:], dtype=float)
    assert table.shape == (len(traj), len(CSV_HEADER))
    col = {name: table[:, i] for i, name in enumerate(CSV_HEADER)}

    # Rows equal the session's trajectory (repr floats: exact round trip).
    seq, unwrap = session.gui.euler_sequence.value, bool(session.gui.unwrap.value)
    euler = traj.euler(seq, degrees=True, unwrap=unwrap)
    expected = np.column_stack([traj.t, traj.q, traj.omega_B, euler, traj.h_B, traj.T])
    np.testing.assert_array_equal(table, expected)

    # Physics of the rows themselves, with the scenario's inertia (Vincenzi sec. 3: h_B = I omega_B,
    # T = omega . I omega / 2, |q| = 1).
    inertia = np.asarray(scenario.inertia_B)
    q = table[:, 1:5]
    omega = table[:, 5:8]
    h = table[:, 11:14]
    h_ref = omega @ inertia.T
    scale = float(np.max(np.linalg.norm(h_ref, axis=-1)))
    np.testing.assert_allclose(h, h_ref, rtol=0.0, atol=1e-12 * scale)
    t_ref = 0.5 * np.einsum("ni,ni->n", omega, h_ref)
    np.testing.assert_allclose(col["T"], t_ref, rtol=1e-12, atol=0.0)
    np.testing.assert_allclose(np.linalg.norm(q, axis=-1), 1.0, atol=1e-9)
    np.testing.assert_allclose(col["t"], scenario.time_grid(), rtol=0.0, atol=1e-12)


def test_invariant_toml_download_reloads_to_the_sessions_scenario(tab):
    session, page = ready_tab(tab)
    scenario = session.scenario
    data = download(page, LABELS["toml"], f"{scenario.name}.toml")
    loaded = load_scenario_text(data.decode("utf-8"), source="download.toml")
    assert loaded == scenario
    # Field by field too, so a failure names the field.
    for name in ("name", "method", "duration", "step", "rtol", "atol", "options"):
        assert getattr(loaded, name) == getattr(scenario, name), name
    for name in ("inertia_B", "q0", "omega0_B"):
        np.testing.assert_array_equal(getattr(loaded, name), getattr(scenario, name), err_msg=name)
    assert (loaded.torque_B is None) == (scenario.torque_B is None)


def test_invariant_screenshot_download_is_a_non_blank_png(tab):
    session, page = ready_tab(tab)
    data = download(page, LABELS["screenshot"], f"{session.scenario.name}.png", timeout=90.0)
    assert data[:8] == PNG_MAGIC
    assert len(data) > 10_000, len(data)  # 1280 x 720 of a rendered scene, not an empty frame
    image = imread(data, extension=".png")
    assert image.shape[:2] == (VIEWPORT["height"], VIEWPORT["width"]), image.shape
    assert image.shape[2] in (3, 4)
    rgb = image[..., :3].astype(float)
    assert float(rgb.std()) > 5.0, "screenshot is (nearly) uniform"
    assert non_background_fraction(image) > 0.01, "screenshot is (nearly) blank"


# ---- upload ---------------------------------------------------------------------------------


def test_invariant_uploading_a_scenario_file_replaces_the_scenario(tab):
    session, page = ready_tab(tab)
    original = preset_text("dzhanibekov")
    text = original.replace("duration = 60.0", "duration = 12.5")
    assert text != original
    expected = load_scenario_text(text, source="racket.toml")
    assert session.scenario != expected
    generation = session.generation
    # As a user does: the button opens the file chooser of its hidden input.
    with page.expect_file_chooser(timeout=30_000) as chooser:
        page.get_by_role("button", name=LABELS["upload"], exact=True).click()
    chooser.value.set_files(
        files=[{"name": "racket.toml", "mimeType": "text/plain", "buffer": text.encode()}]
    )
    wait_until(lambda: session.generation > generation, timeout=60, what="uploaded scenario")
    session.wait_ready(timeout=60)
    assert session.scenario == expected
    assert session.scenario.duration == 12.5
    assert session.trajectory.t[-1] == pytest.approx(12.5)
    # The page receives the controls' new values asynchronously: wait for them to land.
    wait_until(
        lambda: float(control_input(page, LABELS["duration"]).input_value()) == 12.5,
        timeout=30,
        what="duration 12.5 shown in the page",
    )
    assert float(control_input(page, LABELS["duration"]).input_value()) == pytest.approx(12.5)


def test_invariant_uploading_an_invalid_file_is_refused_visibly(tab):
    session, page = ready_tab(tab)
    scenario, generation, trajectory = session.scenario, session.generation, session.trajectory
    text = preset_text("dzhanibekov").replace(
        "principal_moments = [1.0, 2.0, 3.0]", "principal_moments = [1.0, 2.0, 5.0]"
    )
    assert "[1.0, 2.0, 5.0]" in text  # I3 > I1 + I2: no physical body
    # The hidden <input type=file> of the scenario's upload button (the panel has another, for
    # sweep results), set directly.
    file_input = page.get_by_role("button", name=LABELS["upload"], exact=True).locator(
        "xpath=preceding-sibling::input[@type='file']"
    )
    assert file_input.count() == 1
    file_input.set_input_files(
        files=[{"name": "bad.toml", "mimeType": "text/plain", "buffer": text.encode()}]
    )
    message = page.get_by_text("cannot load bad.toml", exact=False).filter(visible=True).first
    message.wait_for(timeout=30_000)
    assert page.get_by_text("triangle inequality", exact=False).filter(visible=True).count() >= 1
    assert "Refused" in session.status_text and "triangle inequality" in session.status_text
    session.wait_ready(timeout=30)
    assert session.generation == generation
    assert session.trajectory is trajectory
    assert session.scenario == scenario


# ---- a long propagation ---------------------------------------------------------------------


def test_invariant_long_propagation_shows_progress_and_newest_settings_win(tab, monkeypatch):
    import functools

    import attitude_lab.viewer.tab.changes as changes_module

    # A compute of several seconds, beyond the server's CPU budget (tested on its own in
    # tests/test_fairness.py): lift the budget for this tab so the bar stays up long enough.
    monkeypatch.setattr(
        changes_module,
        "admit_compute",
        functools.partial(changes_module.admit_compute, budget_s=float("inf")),
    )
    session, page = ready_tab(tab)
    # The dzhanibekov body spins at 2 rad/s: scipy's pure-Python RK45 takes many small steps.
    session.load_scenario(load_scenario("dzhanibekov"), preset="dzhanibekov")
    session.wait_ready(timeout=60)
    generation = session.generation
    dropped = session.dropped_results
    bars = _panel_progress_bars(page)
    assert bars.count() == 0
    # Over 60 s: seconds of compute with scipy's pure-Python RK45, >> the 150 ms before the
    # bar shows.
    session.apply(method="scipy-rk45", duration=60.0)
    bars.first.wait_for(state="visible", timeout=30_000)
    page.get_by_text("Computing…", exact=True).filter(visible=True).first.wait_for(timeout=30_000)
    # While it computes, the app takes a newer change and the page shows it in the controls.
    session.apply(method="rk45", duration=9.0)
    wait_until(
        lambda: float(control_input(page, LABELS["duration"]).input_value()) == 9.0,
        timeout=30,
        what="duration 9 shown in the page",
    )
    session.wait_ready(timeout=120)
    assert session.generation == generation + 1  # the stale scipy run was never shown
    assert session.dropped_results == dropped + 1
    assert session.scenario.method == "rk45" and session.scenario.duration == 9.0
    assert session.trajectory.t[-1] == pytest.approx(9.0)
    assert session.status_text.startswith("Ready")
    page.get_by_text("Ready:", exact=False).filter(visible=True).first.wait_for(timeout=30_000)
    wait_until(lambda: bars.count() == 0, timeout=30, what="progress bar hidden")

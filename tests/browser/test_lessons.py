"""The Lesson panel and the dissipation field, driven through the page in real Chromium.

Oracle: ``invariant``: what the page shows is the loaded preset's own ``[lesson]``
(propagation/presets/lesson_explorer1.toml, read independently with ``load_scenario``, its
placeholders filled by ``filled_lesson`` for the scenario and run on screen); a value
typed into the dissipation field becomes the scenario's ``dissipation`` and a new trajectory
(``h_N`` fixed, ``T`` falling); a refused value is reverted in the page with the reason shown;
the log-scale slider sets the same value, shown exactly in the field.
"""

from __future__ import annotations

import pytest
from attitude_lab.propagation.analysis.lesson_values import filled_lesson
from attitude_lab.propagation.methods.dissipation import DissipatedTrajectory
from attitude_lab.propagation.scenarios.scenario import load_scenario
from attitude_lab.viewer.compute.settings import format_number
from attitude_lab.viewer.panels.gui import LABELS
from attitude_lab.viewer.panels.lessons import LESSON_LABELS, SLIDER_OFF, dissipation_to_slider
from browser_helpers import control_input, slider_thumb, type_value, wait_until

MS = 60_000


def _first_line(markdown: str) -> str:
    """A plain-text phrase of a lesson's markdown (its first line, bold markers dropped)."""
    return markdown.strip().splitlines()[0].replace("**", "").split(",")[0]


def _pick_preset(tab, name: str) -> None:
    session, page = tab.session, tab.page
    generation = session.generation
    control_input(page, LABELS["preset"]).click(timeout=MS)
    page.get_by_role("option", name=name, exact=True).click(timeout=MS)
    wait_until(lambda: session.generation > generation, timeout=90, what=f"{name} computed")
    session.wait_ready(timeout=90)


def test_invariant_lesson_preset_shows_its_lesson_in_the_page(tab):
    session, page = tab.session, tab.page
    template = load_scenario("lesson_explorer1").lesson
    assert template is not None
    _pick_preset(tab, "lesson_explorer1")
    assert session.scenario.name == "lesson_explorer1"
    # The page shows the lesson with its numbers filled from the scenario and its run.
    lesson = filled_lesson(session.scenario, session.trajectory)
    assert lesson.text != template.text
    page.get_by_text(lesson.title, exact=True).wait_for(state="visible", timeout=MS)
    page.get_by_text(_first_line(lesson.text), exact=False).first.wait_for(
        state="visible", timeout=MS
    )
    # The answer is behind the button until it is clicked.
    answer_phrase = _first_line(lesson.answer)
    answer = page.get_by_text(answer_phrase, exact=False)
    assert answer.count() == 0 or not answer.first.is_visible()
    page.get_by_role("button", name=LESSON_LABELS["show_answer"]).click(timeout=MS)
    answer.first.wait_for(state="visible", timeout=MS)
    page.get_by_role("button", name=LESSON_LABELS["hide_answer"]).click(timeout=MS)
    answer.first.wait_for(state="hidden", timeout=MS)


def test_invariant_dissipation_field_recomputes_and_refusal_reverts(tab):
    session, page = tab.session, tab.page
    if session.scenario.name != "lesson_explorer1" or session.scenario.dissipation != 0.00425:
        _pick_preset(tab, "lesson_explorer1")
    label = LESSON_LABELS["dissipation"]
    page.get_by_text(LESSON_LABELS["dissipation_folder"], exact=True).first.click(timeout=MS)
    field = control_input(page, label)
    field.wait_for(state="visible", timeout=MS)
    wait_until(lambda: field.input_value() == "0.00425", timeout=30, what="field shows lambda")

    generation = session.generation
    type_value(page, label, "0.002")
    wait_until(lambda: session.generation > generation, timeout=90, what="recompute")
    session.wait_ready(timeout=90)
    assert session.scenario.dissipation == 0.002
    traj = session.trajectory
    assert isinstance(traj, DissipatedTrajectory) and traj.dissipation == 0.002
    assert traj.diagnostics["h_N_drift"] < 1e-9 and traj.T[-1] < traj.T[0]
    page.get_by_text("Edited from lesson_explorer1", exact=False).first.wait_for(
        state="visible", timeout=MS
    )

    generation = session.generation
    type_value(page, label, "-1")
    page.get_by_text("dissipation.rate: must be >= 0", exact=False).first.wait_for(
        state="visible", timeout=MS
    )
    wait_until(lambda: field.input_value() == "0.002", timeout=30, what="field reverted")
    assert session.scenario.dissipation == 0.002 and session.generation == generation


def test_invariant_dissipation_slider_sets_lambda_and_the_field_shows_it(tab):
    """The log-scale slider, driven through the page: its number box typed to -2 (log10 of
    lambda) gives lambda = 0.01, which the exact-value field shows and the session runs
    (dissipative trajectory); the thumb's Home key (leftmost position) is lambda = 0, the
    rigid body."""
    session, page = tab.session, tab.page
    if session.scenario.name != "lesson_explorer1" or session.scenario.dissipation != 0.00425:
        _pick_preset(tab, "lesson_explorer1")
    folder = LESSON_LABELS["dissipation_folder"]
    slider_label, field_label = LESSON_LABELS["dissipation_slider"], LESSON_LABELS["dissipation"]
    if not page.get_by_text(slider_label, exact=True).first.is_visible():
        page.get_by_text(folder, exact=True).first.click(timeout=MS)
    page.get_by_text(slider_label, exact=True).first.wait_for(state="visible", timeout=MS)
    field = control_input(page, field_label)
    wait_until(
        lambda: field.input_value() == format_number(session.scenario.dissipation),
        timeout=30,
        what="field shows lambda",
    )
    thumb = slider_thumb(page, slider_label)
    expected = dissipation_to_slider(session.scenario.dissipation)
    wait_until(
        lambda: float(thumb.get_attribute("aria-valuenow")) == pytest.approx(expected),
        timeout=30,
        what="slider at the scenario's lambda",
    )

    generation = session.generation
    type_value(page, slider_label, "-2")
    wait_until(lambda: session.scenario.dissipation == 0.01, timeout=90, what="lambda = 0.01")
    wait_until(lambda: session.generation > generation, timeout=90, what="recompute")
    session.wait_ready(timeout=90)
    wait_until(lambda: field.input_value() == "0.01", timeout=30, what="field shows 0.01")
    traj = session.trajectory
    assert isinstance(traj, DissipatedTrajectory) and traj.dissipation == 0.01
    assert traj.T[-1] < traj.T[0]

    generation = session.generation
    thumb.focus(timeout=MS)
    thumb.press("Home", timeout=MS)
    wait_until(lambda: session.scenario.dissipation == 0.0, timeout=90, what="lambda = 0")
    wait_until(lambda: session.generation > generation, timeout=90, what="rigid recompute")
    session.wait_ready(timeout=90)
    wait_until(lambda: field.input_value() == "0", timeout=30, what="field shows 0")
    assert float(thumb.get_attribute("aria-valuenow")) == pytest.approx(SLIDER_OFF)
    assert not isinstance(session.trajectory, DissipatedTrajectory)

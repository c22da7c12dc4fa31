"""The Lesson panel and the dissipation controls on an in-process fake client
(viewer.panels.lessons).

Oracles: ``invariant`` (the panel shows the loaded scenario's own ``[lesson]``; an edit of the
field is the scenario's ``dissipation`` after the recompute; a refused value leaves the last
valid state and says why). The real-browser version is ``tests/browser/test_lessons.py``.
"""

from __future__ import annotations

import numpy as np
import pytest
import trimesh
from attitude_lab.propagation.analysis.lesson_values import filled_lesson
from attitude_lab.propagation.methods.dissipation import DissipatedTrajectory
from attitude_lab.propagation.scenarios.lessons import PENDING
from attitude_lab.propagation.scenarios.scenario import (
    load_scenario,
    load_scenario_text,
    propagate_scenario,
)
from attitude_lab.viewer.panels.gui import LABELS
from attitude_lab.viewer.panels.lessons import (
    LESSON_LABELS,
    SLIDER_OFF,
    LessonController,
    LessonPanel,
    dissipation_to_slider,
    lesson_markdown,
    slider_to_dissipation,
)
from attitude_lab.viewer.scene.views import SpacecraftModel
from attitude_lab.viewer.tab.session import Session
from fake_viser_client import FakeClient, wait_shown


@pytest.fixture
def session():
    box = trimesh.creation.box(extents=(1.2, 1.0, 1.4))
    client = FakeClient()
    name = "lesson_minor_axis"
    sess = Session(client, load_scenario(name), model=SpacecraftModel(b"", box, "box"), preset=name)
    wait_shown(sess)
    yield sess, client.gui.by_label, sess.gui.extra["lessons"]
    sess.close()


def test_invariant_panel_shows_the_preset_lesson_and_hides_the_answer(session):
    sess, gui, panel = session
    lesson = filled_lesson(sess.scenario)
    assert panel.heading.content == f"### {lesson.title}"
    assert panel.text.content == lesson.text and lesson.question in panel.question.content
    assert lesson.answer in panel.answer.content and not panel.answer.visible
    gui[LESSON_LABELS["show_answer"]].user_sets(None)  # a click
    assert panel.answer.visible and panel.answer_button.label == LESSON_LABELS["hide_answer"]
    # Another preset: its own lesson, answer hidden again.
    gui[LABELS["preset"]].user_sets("lesson_explorer1")
    wait_shown(sess)
    explorer = filled_lesson(sess.scenario, sess.trajectory)
    assert panel.text.content == explorer.text and not panel.answer.visible
    assert gui[LESSON_LABELS["dissipation"]].value == "0.00425"
    # A preset without a lesson says so, with no answer button.
    gui[LABELS["preset"]].user_sets("seed_torque_free")
    wait_shown(sess)
    assert "no lesson" in panel.text.content and not panel.answer_button.visible


def test_invariant_dissipation_field_recomputes_and_marks_the_lesson_edited(session):
    sess, gui, panel = session
    gen = sess.generation
    gui[LABELS["method"]].user_sets("dop853")
    wait_shown(sess)
    gui[LESSON_LABELS["dissipation"]].user_sets("5e-3")
    wait_shown(sess)
    assert sess.generation >= gen + 2, sess.status_text
    assert sess.scenario.dissipation == 5e-3 and isinstance(sess.trajectory, DissipatedTrajectory)
    assert sess.trajectory.T[-1] < sess.trajectory.T[0]  # it dissipates now
    assert "Edited from lesson_minor_axis" in panel.heading.content
    assert "edited from lesson_minor_axis" in sess.status_text
    # The TOML download writes the key (and the lesson) back; it loads to the same scenario.
    gui[LABELS["toml"]].user_sets(None)  # a click
    name, data = sess.client.downloads[-1]
    assert name.endswith(".toml")
    back = load_scenario_text(data.decode("utf-8"))
    assert (
        back.dissipation == 5e-3 and back.lesson == sess.scenario.lesson and back == sess.scenario
    )


@pytest.mark.parametrize(
    ("text", "why"),
    [("-1", "dissipation.rate: must be >= 0"), ("abc", "is not a number"), ("inf", "finite")],
)
def test_invariant_refused_dissipation_reverts_and_says_why(session, text, why):
    sess, gui, _ = session
    field = gui[LESSON_LABELS["dissipation"]]
    gen = sess.generation
    field.user_sets(text)
    wait_shown(sess)
    assert sess.status_text.startswith("Refused:") and why in sess.status_text
    assert field.value == "0" and sess.scenario.dissipation == 0.0 and sess.generation == gen


def test_invariant_dissipation_with_a_rigid_only_method_is_refused(session):
    sess, gui, _ = session
    gui[LABELS["method"]].user_sets("exact")
    wait_shown(sess)
    gui[LESSON_LABELS["dissipation"]].user_sets("0.01")
    wait_shown(sess)
    assert "method 'exact' describes a rigid body" in sess.status_text
    assert gui[LESSON_LABELS["dissipation"]].value == "0" and sess.scenario.method == "exact"


def test_invariant_lesson_markdown_without_and_with_edits():
    s = load_scenario("lesson_prolate")
    parts = lesson_markdown(s, origin="lesson_prolate", edited=False)
    assert parts["heading"] == f"### {s.lesson.title}" and "Edited" not in parts["heading"]
    edited = lesson_markdown(s, origin="lesson_prolate", edited=True)
    assert "Edited from lesson_prolate" in edited["heading"]
    none = lesson_markdown(
        load_scenario("seed_torque_free"), origin="seed_torque_free", edited=False
    )
    assert none["answer"] == "" and "no lesson" in none["text"]


# --------------------------------------------------------------------------------------------
# The log-scale dissipation slider
# --------------------------------------------------------------------------------------------


def test_invariant_slider_positions_and_lambda_map_both_ways():
    """Every position of the slider is a tenth of a decade from 1e-4 to 0.1, plus 0 at the
    leftmost; a position's lambda maps back to that position; lambda grows with position."""
    positions = [SLIDER_OFF, *np.round(np.arange(-4.0, -0.95, 0.1), 1)]
    values = [slider_to_dissipation(x) for x in positions]
    assert values[0] == 0.0 and values[1] == 1e-4 and values[-1] == 0.1
    assert slider_to_dissipation(-2.0) == 0.01 and slider_to_dissipation(-2.3) == 0.005
    assert all(b > a for a, b in zip(values, values[1:], strict=False))
    assert [dissipation_to_slider(v) for v in values] == [float(x) for x in positions]
    # The exact value need not be a position: the nearest one is shown (the field is exact).
    assert dissipation_to_slider(0.00425) == -2.4 and dissipation_to_slider(7.0) == -1.0
    assert dissipation_to_slider(1e-9) == -4.0 and slider_to_dissipation(float("nan")) == 0.0


def test_invariant_slider_recomputes_shows_the_exact_value_and_reverts_a_refusal(session):
    sess, gui, _ = session
    slider = gui[LESSON_LABELS["dissipation_slider"]]
    field = gui[LESSON_LABELS["dissipation"]]
    assert slider.value == SLIDER_OFF and field.value == "0"
    gui[LABELS["method"]].user_sets("dop853")
    wait_shown(sess)
    gen = sess.generation
    slider.user_sets(-2.0)
    wait_shown(sess)
    assert sess.generation > gen and sess.scenario.dissipation == 0.01
    assert field.value == "0.01" and isinstance(sess.trajectory, DissipatedTrajectory)
    assert sess.trajectory.T[-1] < sess.trajectory.T[0]
    # The field's exact value moves the slider to the nearest position.
    field.user_sets("0.00425")
    wait_shown(sess)
    assert sess.scenario.dissipation == 0.00425 and slider.value == -2.4
    # Leftmost: the rigid body.
    slider.user_sets(SLIDER_OFF)
    wait_shown(sess)
    assert sess.scenario.dissipation == 0.0 and field.value == "0"
    assert not isinstance(sess.trajectory, DissipatedTrajectory)
    # A rigid-only method refuses the slider's value; both controls go back.
    gui[LABELS["method"]].user_sets("exact")
    wait_shown(sess)
    gen = sess.generation
    slider.user_sets(-1.5)
    wait_shown(sess)
    assert "method 'exact' describes a rigid body" in sess.status_text
    assert slider.value == SLIDER_OFF and field.value == "0" and sess.generation == gen


def test_invariant_panel_numbers_are_the_scenario_s_own_and_the_run_s(session):
    """The panel shows the filled lesson: the minor-axis rate period of the closed form
    (26.66 s, not the 13.3 s once typed), and once the Explorer 1 run is in, its separatrix
    crossing (where |h|^2/(2T) of the run reaches I2), with no placeholder or pending mark left.
    An edit shows the edited scenario's own numbers."""
    sess, gui, panel = session
    gui[LESSON_LABELS["show_answer"]].user_sets(None)
    assert "26.66 s" in panel.answer.content and "{" not in panel.answer.content
    gui[LABELS["preset"]].user_sets("lesson_explorer1")
    wait_shown(sess)
    traj = sess.trajectory
    D = traj.h_norm**2 / (2.0 * traj.T)
    i = int(np.flatnonzero(D >= 14.0)[0])
    crossing = traj.t[i - 1] + (traj.t[i] - traj.t[i - 1]) * (14.0 - D[i - 1]) / (D[i] - D[i - 1])
    assert f"separatrix at t = {crossing:.1f} s" in panel.text.content
    assert PENDING not in panel.text.content + panel.answer.content
    gui[LABELS["preset"]].user_sets("lesson_major_axis")
    wait_shown(sess)
    gui[LESSON_LABELS["show_answer"]].user_sets(None)
    assert "17.77 s" in panel.answer.content


class _Element:
    """A stand-in for one viser handle: what the controller sets on it."""

    def __init__(self) -> None:
        self.content, self.visible, self.label, self.value = "", True, "", None


def test_invariant_run_numbers_fill_in_without_hiding_a_shown_answer():
    """The lesson is shown before its run (run quantities pending), the answer is opened, then
    the run arrives: the answer now carries the run's T_end (0.5 w.I w at the last sample),
    and stays open. Another lesson hides it again."""
    panel = LessonPanel(*(_Element() for _ in range(5)))
    ctl = LessonController(panel, record=lambda changes: None, refuse=lambda message: None)
    s = load_scenario("lesson_explorer1")
    ctl.show(s, origin="lesson_explorer1", edited=False)
    assert PENDING in panel.answer.content and not panel.answer.visible
    ctl.toggle_answer(True)
    traj = propagate_scenario(s)
    ctl.show(s, origin="lesson_explorer1", edited=False, trajectory=traj)
    w = traj.rigid_omega_B[-1]
    t_end = 0.5 * float(w @ np.asarray(s.inertia_B) @ w)
    assert f"T ends at {t_end:.3f} J" in panel.answer.content and panel.answer.visible
    ctl.show(load_scenario("lesson_oblate"), origin="lesson_oblate", edited=False)
    assert not panel.answer.visible

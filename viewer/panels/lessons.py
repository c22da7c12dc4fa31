"""The Lesson panel and the dissipation control of one browser tab.

* ``Dissipation`` folder: ``lambda`` [1/(N m s)] of the scenario's ``[dissipation] rate``
  (:mod:`propagation.methods.dissipation`; 0 = rigid body), twice: a slider on a log scale
  (``log10 lambda`` from -4 to -1 in tenths of a decade, the leftmost position -4.1 meaning
  0; :func:`slider_to_dissipation`), since useful values span decades, and a text field with
  the exact value (scientific notation such as ``2e-3`` works; viser's number boxes drop the
  ``e``). An edit of either is recorded like every scenario control (the session validates
  it into a new scenario and recomputes); a refused value is reverted and the status line
  says why.
* ``Lesson`` folder: the current scenario's ``[lesson]`` (:mod:`propagation.scenarios.lessons`): its
  title, what to look at, the question, and the answer behind a "Show answer" button. It is
  replaced when a preset or file loads, and says "edited from <preset>" once the scenario was
  edited (the lesson's words were written for the preset's values). Its numbers are
  placeholders filled from the scenario on screen and, once computed, its run
  (:func:`propagation.analysis.lesson_values.filled_lesson`); an answer already shown stays
  shown when the run's numbers fill in.

:func:`add_lesson_panel` and :func:`add_dissipation_panel` only lay the controls out (called
from :func:`viewer.panels.gui.build_gui`); :class:`LessonController` (created by the session) wires
them and shows a scenario in them. Callbacks only record a change or toggle the answer's
visibility (a panel element, not the scene).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from attitude_lab.propagation.analysis.lesson_values import filled_lesson
from attitude_lab.propagation.scenarios.scenario import Scenario
from attitude_lab.viewer.compute.settings import format_number, parse_number
from attitude_lab.viewer.compute.text import Markdown, md, sanitize_markdown

__all__ = [
    "LESSON_LABELS",
    "LessonController",
    "LessonPanel",
    "add_dissipation_panel",
    "add_lesson_panel",
    "dissipation_to_slider",
    "lesson_markdown",
    "slider_to_dissipation",
]

#: Stable labels (the browser tests' contract).
LESSON_LABELS = {
    "folder": "Lesson",
    "dissipation_folder": "Dissipation",
    "dissipation": "Dissipation λ [1/(N m s)]",
    "dissipation_slider": "Dissipation log₁₀ λ",
    "show_answer": "Show answer",
    "hide_answer": "Hide answer",
}

_NO_LESSON = (
    "*This scenario has no lesson.* The `lesson_*` presets each carry one: what to look at, "
    "a question and its answer."
)

_DISSIPATION_NOTE = (
    "Internal energy dissipation of a quasi-rigid body: h_N stays fixed while T decays "
    "(dT/dt = −λ |h × I⁻¹h|²) until the spin is about the major axis. 0 = rigid body; "
    "λ > 0 needs method dop853, rk45 or scipy-rk45 and no torque."
)


#: The log-scale slider: log10 lambda from -4 (1e-4) to -1 (0.1) by tenths of a decade; one
#: tenth below, the leftmost position, is lambda = 0 (the rigid body).
SLIDER_LOG_MIN, SLIDER_LOG_MAX, SLIDER_LOG_STEP = -4.0, -1.0, 0.1
SLIDER_OFF = round(SLIDER_LOG_MIN - SLIDER_LOG_STEP, 1)


def slider_to_dissipation(position: float) -> float:
    """``lambda`` [1/(N m s)] of a slider ``position`` (``log10 lambda``): 0 at the leftmost
    position (<= :data:`SLIDER_OFF` + half a step), else ``10**position`` to 2 significant
    digits (``-2.3 -> 0.005``), clamped to the slider's range."""
    x = float(position)
    if not x > SLIDER_OFF + 0.5 * SLIDER_LOG_STEP:  # also NaN
        return 0.0
    x = min(max(x, SLIDER_LOG_MIN), SLIDER_LOG_MAX)
    return float(f"{10.0**x:.2g}")


def dissipation_to_slider(dissipation: float) -> float:
    """The slider position (``log10 lambda`` to a tenth, clamped to the range) nearest to
    ``dissipation`` [1/(N m s)]; :data:`SLIDER_OFF` for 0 (or anything not > 0)."""
    lam = float(dissipation)
    if not lam > 0.0:
        return SLIDER_OFF
    x = round(math.log10(lam) / SLIDER_LOG_STEP) * SLIDER_LOG_STEP if math.isfinite(lam) else 0.0
    return round(min(max(x, SLIDER_LOG_MIN), SLIDER_LOG_MAX), 1)


_SLIDER_HINT = (
    "λ on a log scale: log10 of λ in 1/(N m s), from -4 (λ = 1e-4) to -1 (λ = 0.1) in tenths "
    "of a decade; the leftmost position (-4.1) is λ = 0, the rigid body. The exact value is "
    "the field below (type any value >= 0 there)"
)


@dataclass
class LessonPanel:
    """Handles of the Lesson folder (``heading``, ``text``, ``question``, ``answer`` markdown,
    ``answer_button``) and of the Dissipation folder (``dissipation`` text field, ``note``,
    ``dissipation_slider`` log-scale slider). The last three are ``None`` until
    :func:`add_dissipation_panel` has run."""

    heading: Any
    text: Any
    question: Any
    answer_button: Any
    answer: Any
    dissipation: Any = None
    note: Any = None
    dissipation_slider: Any = None


def add_lesson_panel(gui: Any) -> LessonPanel:
    """The ``Lesson`` folder on ``gui`` (a client's ``GuiApi``); filled by the controller."""
    with gui.add_folder(LESSON_LABELS["folder"]):
        heading = gui.add_markdown("")
        text = gui.add_markdown(_NO_LESSON)
        question = gui.add_markdown("")
        answer_button = gui.add_button(
            LESSON_LABELS["show_answer"],
            icon="bulb",
            visible=False,
            hint="Show or hide the answer to the lesson's question",
        )
        answer = gui.add_markdown("", visible=False)
    return LessonPanel(heading, text, question, answer_button, answer)


def add_dissipation_panel(gui: Any, panel: LessonPanel) -> LessonPanel:
    """The ``Dissipation`` folder on ``gui``; its handles are stored in ``panel`` (returned)."""
    with gui.add_folder(LESSON_LABELS["dissipation_folder"], expand_by_default=False):
        panel.dissipation_slider = gui.add_slider(
            LESSON_LABELS["dissipation_slider"],
            min=SLIDER_OFF,
            max=SLIDER_LOG_MAX,
            step=SLIDER_LOG_STEP,
            initial_value=SLIDER_OFF,
            hint=_SLIDER_HINT,
        )
        panel.dissipation = gui.add_text(
            LESSON_LABELS["dissipation"],
            "0",
            hint=(
                "λ of [dissipation] rate, in 1/(N m s) = s/(kg m^2): internal energy "
                "dissipation (h_N fixed, T decays to a major-axis spin). 0 = rigid body; "
                "must be a finite number >= 0"
            ),
        )
        panel.note = gui.add_markdown(_DISSIPATION_NOTE)
    return panel


def lesson_markdown(
    scenario: Scenario, *, origin: str, edited: bool, trajectory: Any | None = None
) -> dict[str, Markdown]:
    """The markdown of each part of the Lesson folder for ``scenario``.

    Keys ``heading``, ``text``, ``question``, ``answer`` (empty strings when the scenario has
    no lesson but ``text``, which then says so). ``origin`` is what the scenario was loaded
    as (a preset or a file's name); ``edited`` adds the "edited from" context. The lesson's
    placeholders are filled from ``scenario`` and, for the run quantities, ``trajectory`` (its
    run; ``None`` while it is computed) by
    :func:`propagation.analysis.lesson_values.filled_lesson`: plain text, escaped where it is
    shown.

    The lesson comes from a file (an upload, a results map's run): its title and ``origin``
    are shown as literal text, its text, question and answer keep their markdown formatting
    but no HTML, link or image (:func:`viewer.compute.text.sanitize_markdown`).
    """
    lesson = filled_lesson(scenario, trajectory)
    if lesson is None:
        return {k: Markdown(_NO_LESSON if k == "text" else "") for k in _PARTS}
    heading = md("### {title}", title=lesson.title or origin)
    if edited:
        heading = md(
            "{heading}\n\n*Edited from {origin}: the numbers below are this scenario's own, but "
            "the words were written for the preset's values; reload the preset to see what it "
            "describes.*",
            heading=heading,
            origin=origin,
        )
    return {
        "heading": heading,
        "text": sanitize_markdown(lesson.text),
        "question": md("**Question.** {q}", q=sanitize_markdown(lesson.question)),
        "answer": md("**Answer.** {a}", a=sanitize_markdown(lesson.answer)),
    }


_PARTS = ("heading", "text", "question", "answer")


class LessonController:
    """Wires a :class:`LessonPanel` and shows a scenario in it (one per session).

    ``record(changes)`` records scenario changes (the session's ``_record``: it validates,
    refuses and reverts, or queues a compute); ``refuse(message)`` shows a refusal (for text
    that is not a number at all, which never reaches ``record``).
    """

    def __init__(
        self,
        panel: LessonPanel | None,
        *,
        record: Callable[[dict[str, Any]], object],
        refuse: Callable[[str], None],
    ) -> None:
        self.panel = panel
        self._record = record
        self._refuse = refuse
        self._shown: dict[str, str] = {}
        self._dissipation_text = "0"
        self._dissipation_value = 0.0
        self.answer_shown = False
        self._lesson: object = None  # the lesson (template) shown

    def wire(self) -> None:
        """Attach the callbacks (user changes only: programmatic sets have no client)."""
        p = self.panel
        if p is None:
            return
        if p.dissipation is not None:
            p.dissipation.on_update(self._on_dissipation)
        if p.dissipation_slider is not None:
            p.dissipation_slider.on_update(self._on_dissipation_slider)
        p.answer_button.on_click(lambda _event: self.toggle_answer())

    def _on_dissipation(self, event: Any) -> None:
        if getattr(event, "client", None) is None or self.panel is None:
            return
        field = self.panel.dissipation
        label = LESSON_LABELS["dissipation"]
        try:
            value = parse_number(field.value, label)
        except ValueError as exc:
            self._refuse(str(exc))
            field.value = self._dissipation_text  # back to the last valid value
            return
        self._record({"dissipation": value})

    def _on_dissipation_slider(self, event: Any) -> None:
        if getattr(event, "client", None) is None or self.panel is None:
            return
        value = slider_to_dissipation(self.panel.dissipation_slider.value)
        if value == self._dissipation_value:
            return  # e.g. dragged within the position the scenario's own value rounds to
        self._record({"dissipation": value})

    def toggle_answer(self, shown: bool | None = None) -> None:
        """Show or hide the answer (``None``: the other way round)."""
        p = self.panel
        if p is None:
            return
        self.answer_shown = (not self.answer_shown) if shown is None else bool(shown)
        p.answer.visible = self.answer_shown
        p.answer_button.label = LESSON_LABELS["hide_answer" if self.answer_shown else "show_answer"]

    def show(
        self, scenario: Scenario, *, origin: str, edited: bool, trajectory: Any | None = None
    ) -> None:
        """Show ``scenario``'s lesson and dissipation (only the parts that changed are sent).

        ``trajectory``: the run of ``scenario`` once computed (fills the lesson's run
        quantities). A new lesson starts with its answer hidden.
        """
        p = self.panel
        if p is None:
            return
        if p.dissipation is not None:
            text = format_number(float(scenario.dissipation))
            self._dissipation_text = text
            self._dissipation_value = float(scenario.dissipation)
            if p.dissipation.value != text:
                p.dissipation.value = text
        if p.dissipation_slider is not None:
            position = dissipation_to_slider(float(scenario.dissipation))
            if p.dissipation_slider.value != position:
                p.dissipation_slider.value = position
        parts = lesson_markdown(scenario, origin=origin, edited=edited, trajectory=trajectory)
        # A new lesson hides its answer; its numbers filling in (the run arrived) do not.
        if scenario.lesson != self._lesson or not parts["answer"]:
            self.toggle_answer(False)
        self._lesson = scenario.lesson
        for key in ("heading", "text", "question", "answer"):
            if self._shown.get(key) != parts[key]:
                getattr(p, key).content = parts[key]
                self._shown[key] = parts[key]
        p.answer_button.visible = bool(parts["answer"])

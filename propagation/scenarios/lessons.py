"""A scenario's lesson: what to look at, a question and its answer (the ``[lesson]`` table).

Every lesson preset in ``propagation/scenarios/presets/`` carries one, and the viewer's ``Lesson``
panel shows it (the answer behind a "Show answer" button). It lives in the scenario file itself,
so a lecturer's own scenario can carry a lesson too and the TOML download keeps it::

    [lesson]
    title = "Explorer 1: the major-axis rule"   # optional, one line
    text = \"\"\"Markdown: what to look at ...\"\"\"   # required
    question = "Markdown: the question ..."      # required
    answer = \"\"\"Markdown: the answer ...\"\"\"     # required

Every value is a non-empty string of at most :data:`MAX_LESSON_CHARS` characters (the title:
one line of at most :data:`MAX_TITLE_CHARS`); problems are reported with their key
(``lesson.answer: required ...``). The text is shown as markdown and never executed.

**Numbers are computed, not typed.** A lesson states a number through a placeholder
``{name}`` or ``{name:SPEC}`` (``SPEC`` one of ``.Nf``, ``.Ng``, ``.Ne``, optionally with a
leading ``+``; ``N`` a digit; default ``.4g``), filled by :func:`fill_lesson` from the
scenario's own values (closed forms of :mod:`propagation.methods.exact` and
:mod:`propagation.analysis.stability`) or, for the quantities marked *run*, from the propagated
trajectory. :data:`QUANTITIES` is the closed set of names, each with its unit and definition
(docs/scenarios.md lists them); :mod:`propagation.analysis.lesson_values` computes them (it
sits above the scenarios, whose loader only needs the names) and fills a lesson with
:func:`fill_lesson`. ``{{`` and ``}}`` are literal braces. An unknown name, a format
outside that grammar or an unbalanced brace is refused when the file is loaded, naming the
lesson field. A value that is not defined for the scenario (a flip period of an axisymmetric
body) is shown as ``n/a``; a run quantity before the run is shown as ``…``. The filled lesson
is an ordinary string (it is escaped where it is shown, like any text from a file).

Symbols: ``λ`` is used for one thing only, the dissipation coefficient of ``[dissipation] rate``
[1/(N m s)]; the linearised growth rate is ``σ`` and the body-frame precession rate ``Ω``.
"""

from __future__ import annotations

import math
import re
import string
from collections.abc import Mapping
from dataclasses import dataclass, replace
from typing import Any

__all__ = [
    "LESSON_KEYS",
    "MAX_LESSON_CHARS",
    "MAX_TITLE_CHARS",
    "NOT_DEFINED",
    "PENDING",
    "QUANTITIES",
    "SETTLED_DEG",
    "Lesson",
    "LessonQuantity",
    "check_lesson",
    "fill_lesson",
    "has_placeholders",
    "placeholders",
]

#: Keys of the ``[lesson]`` table; all but ``title`` are required.
LESSON_KEYS = ("title", "text", "question", "answer")
#: Longest ``text``, ``question`` or ``answer`` accepted [characters] (a page of markdown).
MAX_LESSON_CHARS = 8000
#: Longest ``title`` accepted [characters].
MAX_TITLE_CHARS = 120
#: Shown for a quantity that is not defined for the scenario (not finite).
NOT_DEFINED = "n/a"
#: Shown for a run quantity while the run is being computed.
PENDING = "…"
#: The format specs a placeholder may carry (``.1f``, ``+.2f``, ``.3g``, ``.2e``).
_SPEC = re.compile(r"\+?\.\d[fge]")
_DEFAULT_SPEC = ".4g"
#: The angle [deg] within which h_B counts as settled on the major axis (settled_time_s).
SETTLED_DEG = 1.0


@dataclass(frozen=True)
class Lesson:
    """A validated lesson: ``title`` (may be empty), ``text``, ``question``, ``answer``
    (markdown strings, possibly with placeholders: :func:`fill_lesson` fills them)."""

    text: str
    question: str
    answer: str
    title: str = ""

    def to_table(self) -> dict[str, str]:
        """The ``[lesson]`` table of this lesson (``title`` only when given)."""
        table = {"title": self.title} if self.title else {}
        table.update(text=self.text, question=self.question, answer=self.answer)
        return table


# ------------------------------------------------------------------------------------------
# The quantities a lesson may state
# ------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class LessonQuantity:
    """One placeholder: its ``unit``, its ``definition`` and whether it comes from the
    propagated trajectory (``run``) rather than from the scenario's values at t = 0."""

    unit: str
    definition: str
    run: bool = False


#: The closed set of placeholders (name -> :class:`LessonQuantity`), computed by
#: :func:`propagation.analysis.lesson_values.lesson_values`. Principal moments are sorted
#: ``I1 <= I2 <= I3`` (``propagation.core.dynamics.principal_axes``); "t = 0" values are the
#: scenario's own initial rates (under dissipation the rigid rate I^-1 h of the momentum the
#: run starts from, :func:`propagation.methods.dissipation.momentum_for_rate`); ``h`` is the
#: angular momentum, ``T`` the kinetic energy; the axisymmetric quantities use ``I_s`` (the
#: symmetry axis's moment), ``I_t`` (the transverse one) and ``w_s >= 0`` (the spin about the
#: symmetry axis, the axis oriented along it).
QUANTITIES: dict[str, LessonQuantity] = {
    "I1_kgm2": LessonQuantity("kg m^2", "smallest principal moment I1"),
    "I2_kgm2": LessonQuantity("kg m^2", "intermediate principal moment I2"),
    "I3_kgm2": LessonQuantity("kg m^2", "largest principal moment I3"),
    "inertia_ratio": LessonQuantity("1", "I3 / I1"),
    "spin_rate_rad_s": LessonQuantity(
        "rad/s",
        "|omega(0) . e|, omega(0) the file's initial rates, e the principal axis nearest to it",
    ),
    "nudge_rad_s": LessonQuantity(
        "rad/s", "|omega(0)| perpendicular to that principal axis (the perturbation)"
    ),
    "omega0_norm_rad_s": LessonQuantity("rad/s", "|omega(0)|"),
    "rate_period_s": LessonQuantity(
        "s",
        "period of omega_B(t) (propagation.methods.exact.omega_period: 4 K(m) / lambda_J of the "
        "Jacobi solution, 2 pi I_t / |(I_s - I_t) w_s| for an axisymmetric body)",
    ),
    "flip_period_s": LessonQuantity(
        "s",
        "time between successive sign changes of the intermediate-axis rate, half the rate period"
        " (propagation.methods.exact.flip_period)",
    ),
    "first_flip_s": LessonQuantity(
        "s",
        "first predicted sign change of the intermediate-axis rate after t = 0 "
        "(propagation.analysis.stability.predicted_flip_times, closed form)",
    ),
    "growth_rate_per_s": LessonQuantity(
        "1/s",
        "sigma = |w2| sqrt((I2 - I1)(I3 - I2) / (I1 I3)): growth rate of a small perturbation of "
        "a spin about the intermediate axis (linearised Euler equations)",
    ),
    "effective_inertia_kgm2": LessonQuantity("kg m^2", "D = |h|^2 / (2 T) at t = 0"),
    "separatrix_distance": LessonQuantity(
        "1",
        "s = (D - I2) / (I3 - I2) for D >= I2, (D - I2) / (I2 - I1) below "
        "(propagation.analysis.stability)",
    ),
    "nutation_angle_deg": LessonQuantity(
        "deg",
        "angle between h(0) and the principal axis circled (the symmetry axis of an axisymmetric "
        "body; propagation.analysis.stability)",
    ),
    "omega_axis_angle_deg": LessonQuantity(
        "deg", "angle between omega(0) and that same axis: the body cone's half-angle"
    ),
    "omega_h_angle_deg": LessonQuantity(
        "deg", "angle between omega(0) and h(0): the space cone's half-angle"
    ),
    "body_precession_rate_rad_s": LessonQuantity(
        "rad/s",
        "Omega = w_s (I_s - I_t) / I_t of an axisymmetric body: the rate at which omega turns "
        "about the symmetry axis seen in the body frame; > 0 in the same sense as the spin w_s",
    ),
    "space_precession_rate_rad_s": LessonQuantity(
        "rad/s",
        "|h| / I_t of an axisymmetric body: the rate at which the symmetry axis turns about the "
        "fixed h_N (Euler angle rate psi_dot, always in the sense of h)",
    ),
    "relative_spin_rate_rad_s": LessonQuantity(
        "rad/s",
        "phi_dot = w_s (I_t - I_s) / I_t = -Omega of an axisymmetric body: the body's turn about "
        "its symmetry axis relative to the plane of h_N and that axis; > 0 in the sense of the "
        "precession psi_dot (direct), < 0 against it (retrograde)",
    ),
    "T0_J": LessonQuantity("J", "kinetic energy T at t = 0"),
    "h_Nms": LessonQuantity("N m s", "|h| at t = 0"),
    "T_major_J": LessonQuantity(
        "J", "|h|^2 / (2 I3): the least kinetic energy at this |h| (a spin about the major axis)"
    ),
    "dissipation_lambda": LessonQuantity("1/(N m s)", "lambda of [dissipation] rate"),
    "duration_s": LessonQuantity("s", "the run's duration"),
    "step_rate_Hz": LessonQuantity("Hz", "1 / step, the output (and fixed-step) rate"),
    "torque_x_Nm": LessonQuantity("N m", "body x component of [torque] body"),
    "torque_y_Nm": LessonQuantity("N m", "body y component of [torque] body"),
    "torque_z_Nm": LessonQuantity("N m", "body z component of [torque] body"),
    "cone_half_angle_deg": LessonQuantity("deg", "epsilon_deg of a [kinematics] coning profile"),
    "separatrix_crossing_s": LessonQuantity(
        "s",
        "first time of the run at which D = |h|^2 / (2 T) crosses I2 (linear interpolation "
        "between samples)",
        run=True,
    ),
    "settled_time_s": LessonQuantity(
        "s", "time of the run after which h_B stays within 1 deg of the major axis", run=True
    ),
    "T_end_J": LessonQuantity("J", "kinetic energy T at the end of the run", run=True),
}


# ------------------------------------------------------------------------------------------
# Templates: parsing at load, filling when shown
# ------------------------------------------------------------------------------------------


def placeholders(template: str) -> list[tuple[str, str]]:
    """The ``(name, spec)`` pairs of ``template`` in order (``spec`` ``""``: the default).

    ``ValueError`` with the rule for an unknown name, a format outside the grammar (module
    docstring), a conversion (``!r``) or an unbalanced brace.
    """
    out: list[tuple[str, str]] = []
    try:
        parsed = list(string.Formatter().parse(template))
    except ValueError as exc:
        raise ValueError(
            f"{exc} (a placeholder is {{name}} or {{name:.1f}}; write {{{{ and }}}} for a "
            "literal brace)"
        ) from None
    for _literal, name, spec, conversion in parsed:
        if name is None:
            continue
        shown = (
            "{"
            + name
            + (f"!{conversion}" if conversion else "")
            + (f":{spec}" if spec else "")
            + "}"
        )
        if name not in QUANTITIES:
            raise ValueError(
                f"unknown placeholder {shown}; known: {', '.join(QUANTITIES)} "
                "(docs/scenarios.md defines each)"
            )
        if conversion:
            raise ValueError(f"placeholder {shown}: no conversion (!{conversion}) allowed")
        if spec and not _SPEC.fullmatch(spec):
            raise ValueError(
                f"placeholder {shown}: format must be .Nf, .Ng or .Ne with N a digit "
                "(optionally +.Nf), e.g. {rate_period_s:.1f}"
            )
        out.append((name, spec or ""))
    return out


def _fill(template: str, values: Mapping[str, float], pending: bool) -> str:
    parts: list[str] = []
    for literal, name, spec, _conversion in string.Formatter().parse(template):
        parts.append(literal)
        if name is None:
            continue
        x = float(values[name])
        if math.isfinite(x):
            parts.append(format(x, spec or _DEFAULT_SPEC))
        else:
            parts.append(PENDING if (pending and QUANTITIES[name].run) else NOT_DEFINED)
    return "".join(parts)


def has_placeholders(lesson: Lesson) -> bool:
    """Whether any part of ``lesson`` has a placeholder (or an escaped brace)."""
    text = lesson.title + lesson.text + lesson.question + lesson.answer
    return "{" in text or "}" in text


def fill_lesson(lesson: Lesson, values: Mapping[str, float], *, pending: bool = False) -> Lesson:
    """``lesson`` with every placeholder replaced by its value in ``values`` (name -> number,
    every name of :data:`QUANTITIES`; a non-finite one shows :data:`NOT_DEFINED`, or
    :data:`PENDING` for a run quantity when ``pending``: the run is not there yet). Plain
    strings: no markup is added. The lesson must have passed :func:`check_lesson`."""
    if not has_placeholders(lesson):
        return lesson
    return replace(
        lesson,
        title=_fill(lesson.title, values, pending),
        text=_fill(lesson.text, values, pending),
        question=_fill(lesson.question, values, pending),
        answer=_fill(lesson.answer, values, pending),
    )


def check_lesson(value: Any, problems: list[str], *, key: str = "lesson") -> Lesson | None:
    """``value`` (a ``[lesson]`` table or a :class:`Lesson`) as a :class:`Lesson`, or ``None``
    with a problem naming the key appended to ``problems`` for each rule broken (placeholders
    included: :func:`placeholders`)."""
    if isinstance(value, Lesson):
        value = {"title": value.title, **value.to_table()}
    if not isinstance(value, Mapping):
        problems.append(
            f"{key}: must be a table ([{key}] with text, question and answer), "
            f"got {type(value).__name__}"
        )
        return None
    n_before = len(problems)
    for k in value:
        if k not in LESSON_KEYS:
            problems.append(f"{key}.{k}: unknown key; allowed: {', '.join(LESSON_KEYS)}")
    out: dict[str, str] = {}
    for k in LESSON_KEYS:
        if k not in value:
            if k != "title":
                problems.append(f"{key}.{k}: required (a markdown string)")
            continue
        v = value[k]
        limit = MAX_TITLE_CHARS if k == "title" else MAX_LESSON_CHARS
        if not isinstance(v, str):
            problems.append(f"{key}.{k}: must be a string, got {type(v).__name__} {v!r:.60}")
        elif not v.strip() and k != "title":
            problems.append(f"{key}.{k}: must not be empty")
        elif len(v) > limit:
            problems.append(f"{key}.{k}: at most {limit} characters, got {len(v)}")
        elif k == "title" and "\n" in v:
            problems.append(f"{key}.title: must be one line")
        else:
            try:
                placeholders(v)
            except ValueError as exc:
                problems.append(f"{key}.{k}: {exc}")
                continue
            out[k] = v.strip()
    if len(problems) > n_before:
        return None
    return Lesson(
        text=out["text"], question=out["question"], answer=out["answer"], title=out.get("title", "")
    )

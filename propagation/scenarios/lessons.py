"""A scenario's lesson: what to look at, a question and its answer (the ``[lesson]`` table).

Every lesson preset in ``propagation/scenarios/presets/`` carries one, and the viewer's ``Lesson``
panel
shows it (the answer behind a "Show answer" button). It lives in the scenario file itself, so a
lecturer's own scenario can carry a lesson too and the TOML download keeps it::

    [lesson]
    title = "Explorer 1: the major-axis rule"   # optional, one line
    text = \"\"\"Markdown: what to look at ...\"\"\"   # required
    question = "Markdown: the question ..."      # required
    answer = \"\"\"Markdown: the answer ...\"\"\"     # required

Every value is a non-empty string of at most :data:`MAX_LESSON_CHARS` characters (the title:
one line of at most :data:`MAX_TITLE_CHARS`); problems are reported with their key
(``lesson.answer: required ...``). The text is shown as markdown and never executed.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

__all__ = ["LESSON_KEYS", "MAX_LESSON_CHARS", "MAX_TITLE_CHARS", "Lesson", "check_lesson"]

#: Keys of the ``[lesson]`` table; all but ``title`` are required.
LESSON_KEYS = ("title", "text", "question", "answer")
#: Longest ``text``, ``question`` or ``answer`` accepted [characters] (a page of markdown).
MAX_LESSON_CHARS = 8000
#: Longest ``title`` accepted [characters].
MAX_TITLE_CHARS = 120


@dataclass(frozen=True)
class Lesson:
    """A validated lesson: ``title`` (may be empty), ``text``, ``question``, ``answer``
    (markdown strings)."""

    text: str
    question: str
    answer: str
    title: str = ""

    def to_table(self) -> dict[str, str]:
        """The ``[lesson]`` table of this lesson (``title`` only when given)."""
        table = {"title": self.title} if self.title else {}
        table.update(text=self.text, question=self.question, answer=self.answer)
        return table


def check_lesson(value: Any, problems: list[str], *, key: str = "lesson") -> Lesson | None:
    """``value`` (a ``[lesson]`` table or a :class:`Lesson`) as a :class:`Lesson`, or ``None``
    with a problem naming the key appended to ``problems`` for each rule broken."""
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
            out[k] = v.strip()
    if len(problems) > n_before:
        return None
    return Lesson(
        text=out["text"], question=out["question"], answer=out["answer"], title=out.get("title", "")
    )

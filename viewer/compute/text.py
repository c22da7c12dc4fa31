"""Texts from files and clients on the page: the one rule, and the escapes that apply it.

viser's markdown element (``gui.add_markdown`` and a handle's ``.content``) renders raw HTML
without sanitising it (viser 1.1.1 ``client/src/Markdown.tsx``: react-markdown with a raw-HTML
pass), and the server reads every ``![..](path)`` image of a markdown text from its own disk
(``viser._gui_handles._parse_markdown``). So any text that comes from a file or a client (a
scenario's name and lesson, a file's name, a results file's column names and run ids, a value
typed into a field and quoted in a refusal, the lecturer's scenario label) must never reach a
markdown sink as it is:

* our own markdown templates are trusted and keep their formatting; every untrusted value
  interpolated into one is escaped with :func:`escape_markdown` (it shows as literal text:
  no HTML, no link, no image, no emphasis). :func:`md` does both: ``md("**{name}**", name=x)``.
* a lesson's text, question and answer are markdown written by whoever wrote the file:
  :func:`sanitize_markdown` keeps the formatting a lesson needs (emphasis, code, lists,
  headings, tables) and makes raw HTML, entities, links and images literal text.
* both return :class:`Markdown`, the type of text that is safe to show as markdown; :func:`md`
  passes a :class:`Markdown` value through unescaped (a sanitised lesson inside a template).

The other viser texts (labels, hints, button texts, dropdown options, notifications, scene
labels, plot titles) are rendered by viser's client as React text nodes, never as HTML; they
get the value as it is (escaping would show the backslashes).

A page written to disk escapes with :func:`escape_html` (``html.escape`` with quotes) and
embeds data in a ``<script>`` with :func:`script_json` (``</``, ``<!--`` and U+2028/U+2029
escaped). A future notebook ``_repr_html_`` uses the same two.

No viser here: the panels, the session and the offline pages all import this module.
"""

from __future__ import annotations

import html
import json
import re
import string
import unicodedata
from collections.abc import Mapping, Sequence
from typing import Any

__all__ = [
    "Markdown",
    "escape_html",
    "escape_markdown",
    "md",
    "plain_text",
    "sanitize_markdown",
    "script_json",
]

#: Invisible separator that stops a markdown construct without changing what is shown.
_ZWSP = "\u200b"

#: Characters that reorder or hide text (bidi overrides and isolates): a file called
#: ``"evil\u202etxt.toml"`` must not show as something else.
_BIDI = frozenset("\u202a\u202b\u202c\u202d\u202e\u2066\u2067\u2068\u2069\u200e\u200f")

#: Characters that are markup wherever they stand in a line (CommonMark sec. 2.4 lets a
#: backslash escape them): the escape itself, code, emphasis, strikethrough (GFM), link and
#: image brackets, table cells (GFM). ``&`` and ``<`` become entities instead; ``>`` opens
#: nothing without a ``<`` before it but a blockquote at a line's start.
_MD_INLINE = frozenset("\\`*_~[]|")
#: A line starting with one of these (or with digits and ``.`` or ``)``) is a heading, a list
#: item, a blockquote or a setext underline; an escaped value can only start a line at its own
#: start.
_MD_LINE_START = re.compile(
    r"^ *(?:(?P<digits>\d{1,9})[.)](?=\s|$)|(?:#{1,6}|[-+])(?=\s|$)|>|=+\s*$|-+\s*$)"
)
_ENTITIES = {"&": "&amp;", "<": "&lt;"}


class Markdown(str):
    """A text that is safe to show as markdown: a trusted template with its values escaped
    (:func:`md`), an escaped value (:func:`escape_markdown`) or a sanitised lesson
    (:func:`sanitize_markdown`)."""

    __slots__ = ()


def plain_text(value: object, *, newlines: bool = False) -> str:
    """``value`` as display text: control and bidi-override characters removed, line and
    paragraph separators made spaces (kept as ``\\n`` when ``newlines``)."""
    text = str(value)
    out: list[str] = []
    for ch in text.replace("\r\n", "\n"):
        if ch in _BIDI:
            continue
        if ch in "\n\r\u2028\u2029\x85\t\v\f":
            out.append("\n" if newlines and ch in "\n\r\u2029" else " ")
            continue
        if unicodedata.category(ch) == "Cc":
            continue
        out.append(ch)
    return "".join(out)


def escape_markdown(value: object) -> Markdown:
    """``value`` as literal inline text inside markdown: nothing in it is markup.

    ``&`` and ``<`` become entities (no raw HTML, autolink or comment, and an entity in the
    value stays literal: ``&lt;`` shows as ``&lt;``); the inline markup characters
    (backslash, backtick, ``*``, ``_`` but inside a word, ``~``, brackets, ``|``) and a
    leading heading, list or blockquote marker are backslash-escaped (no code, emphasis,
    link, image, table cell, heading or list); line breaks become spaces (no new block);
    a zero-width space stops GFM's autolink literals (``https://``, ``www.``). Ordinary
    punctuation (``.,:;-()``) is left as it is, so a plain title reads the same in the
    markdown as on screen. A :class:`Markdown` value is returned unchanged.
    """
    if isinstance(value, Markdown):
        return value
    text = plain_text(value)
    m = _MD_LINE_START.match(text)
    marker = -1  # index of the character to escape so that no line-start marker is left
    if m is not None:
        # The "." / ")" after a number's digits (a backslash before a digit is no escape),
        # else the marker's first character.
        marker = m.end("digits") if m.group("digits") else len(m.group()) - len(m.group().lstrip())
    out: list[str] = []
    for i, ch in enumerate(text):
        if ch in _ENTITIES:
            out.append(_ENTITIES[ch])
        elif (
            ch == "_" and 0 < i < len(text) - 1 and text[i - 1].isalnum() and text[i + 1].isalnum()
        ):
            out.append(ch)  # inside a word "_" never opens or closes emphasis (CommonMark 6.2)
        elif ch in _MD_INLINE or i == marker:
            out.append("\\" + ch)
        else:
            out.append(ch)
    # GFM's autolink literals ("https://...", "www....") would make a value a clickable link:
    # a zero-width space after the scheme's ":" or the "www" stops them (nothing visible).
    return Markdown(_AUTOLINK.sub(lambda m: m.group() + _ZWSP, "".join(out)))


_AUTOLINK = re.compile(r"(?i)(?<=[a-z]):(?=//)|\bwww(?=\.)")


class _Formatter(string.Formatter):
    def format_field(self, value: Any, format_spec: str) -> str:
        if isinstance(value, Markdown) and not format_spec:
            return value
        return escape_markdown(format(value, format_spec))

    def get_value(self, key: int | str, args: Sequence[Any], kwargs: Mapping[str, Any]) -> Any:
        if isinstance(key, int):
            raise TypeError("md() takes named values only")
        return kwargs[key]

    def get_field(self, field_name: str, args: Sequence[Any], kwargs: Mapping[str, Any]) -> Any:
        # Only plain names: "{x.attr}" or "{x[0]}" would reach into the value's attributes.
        if not field_name.isidentifier():
            raise ValueError(f"md(): field {{{field_name}}} must be a plain name")
        return self.get_value(field_name, args, kwargs), field_name


_FORMATTER = _Formatter()


def md(template: str, /, **values: Any) -> Markdown:
    """Our markdown ``template`` (trusted, a literal in the code) with each ``{name}`` or
    ``{name:spec}`` field replaced by ``values[name]`` formatted and escaped
    (:func:`escape_markdown`); a :class:`Markdown` value without a spec goes in as it is.
    ``{{`` and ``}}`` are literal braces, as in ``str.format``."""
    return Markdown(_FORMATTER.vformat(template, (), values))


#: A run of backticks or tildes opening a fenced code block (CommonMark sec. 4.5).
_FENCE = re.compile(r"^ {0,3}(`{3,}|~{3,})")


def sanitize_markdown(text: object) -> Markdown:
    """A lesson's markdown from a file: its formatting kept, nothing in it HTML or a link.

    Kept: paragraphs, emphasis, code spans and blocks, lists, headings, tables, line breaks.
    Made literal: raw HTML (every ``<`` becomes ``&lt;``, or inside code ``<`` followed by a
    zero-width space, which no HTML tag, comment or autolink can start with), entities
    (``&`` likewise), links, images and link definitions (``[`` and ``]`` backslash-escaped,
    inside code ``](`` and ``]:`` split by a zero-width space). The code-aware part only
    decides how a character is shown: outside and inside code alike, no ``<`` is left that
    can open a tag, so a text the markdown parser splits differently is still inert.
    ``>`` is left as it is (it opens nothing without a ``<``; a leading one is a blockquote).
    """
    if isinstance(text, Markdown):
        return text
    src = plain_text(text, newlines=True)
    out: list[str] = []
    fence: str | None = None
    for line in src.split("\n"):
        m = _FENCE.match(line)
        if fence is not None:
            out.append(_inert_code(line))
            if m and m.group(1)[0] == fence[0] and len(m.group(1)) >= len(fence):
                fence = None
            continue
        if m:
            fence = m.group(1)
            out.append(_inert_code(line))
            continue
        out.append(_sanitize_inline(line))
    return Markdown("\n".join(out))


def _inert_code(text: str) -> str:
    """Text inside code, shown as it is, with nothing in it able to open HTML or a link."""
    text = text.replace("<", "<" + _ZWSP).replace("&", "&" + _ZWSP)
    return text.replace("](", "]" + _ZWSP + "(").replace("]:", "]" + _ZWSP + ":")


def _sanitize_inline(line: str) -> str:
    out: list[str] = []
    i, n = 0, len(line)
    while i < n:
        ch = line[i]
        if ch == "\\" and i + 1 < n and line[i + 1] in string.punctuation:
            nxt = line[i + 1]
            # An escaped character is literal already; "<" and "&" become entities anyway.
            out.append(_ENTITIES.get(nxt, "\\" + nxt))
            i += 2
            continue
        if ch == "`":
            j = i
            while j < n and line[j] == "`":
                j += 1
            run = line[i:j]
            end = line.find(run, j)
            while end != -1 and end + len(run) < n and line[end + len(run)] == "`":
                k = end
                while k < n and line[k] == "`":
                    k += 1
                end = line.find(run, k)
            if end == -1:
                out.append("\\`" * len(run))  # no closing run: literal backticks
                i = j
                continue
            out.append(run + _inert_code(line[j:end]) + run)
            i = end + len(run)
            continue
        if ch in _ENTITIES:
            out.append(_ENTITIES[ch])
        elif ch in "[]":
            out.append("\\" + ch)
        else:
            out.append(ch)
        i += 1
    return "".join(out)


def escape_html(value: object) -> str:
    """``value`` as HTML text or a quoted attribute value (``html.escape``, quotes too)."""
    return html.escape(plain_text(value), quote=True)


def script_json(value: object) -> str:
    """``value`` as JSON that is safe inside an HTML ``<script>`` element: ``<``, ``>``,
    ``&`` and U+2028/U+2029 as ``\\u`` escapes, so no ``</script>`` or ``<!--`` can end or
    change the element and the text is valid JavaScript in every engine."""
    text = json.dumps(value, ensure_ascii=False, allow_nan=False)
    for ch, esc in (
        ("<", "\\u003c"),
        (">", "\\u003e"),
        ("&", "\\u0026"),
        ("\u2028", "\\u2028"),
        ("\u2029", "\\u2029"),
    ):
        text = text.replace(ch, esc)
    return text

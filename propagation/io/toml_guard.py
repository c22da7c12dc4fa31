"""The one TOML reader of the project: the text is screened before Python's parser sees it.

``tomllib`` is quadratic in the depth of a dotted key: ``a.a.a...a = 1`` nested 20 000 levels
deep (a 40 KB file) costs it seconds and gigabytes, a 160 KB file exhausts the machine. Scenario
files (command line, panel uploads, results-map clicks) and sweep files are written by anyone,
so :func:`loads` first scans the text with a small lexer (strings, comments, keys, brackets, as
the TOML 1.0 grammar defines them: a dot or bracket inside a string or comment is not
structure) and refuses, at the first rule broken, in time linear in the text and constant
memory:

* a text longer than :data:`MAX_CHARS` (the panel's upload cap is 1 MB);
* a table header (``[a.b.c]``, ``[[a.b]]``) of more than :data:`MAX_DEPTH` keys;
* a key whose full path (table header, enclosing inline tables, its own dotted parts) is
  longer than :data:`MAX_DEPTH`;
* arrays and inline tables nested more than :data:`MAX_DEPTH` deep;
* more than :data:`MAX_KEYS` keys and table headers.

The screen does not validate the TOML: text it cannot lex is left to ``tomllib``, which stops
at the same first error (everything before it has been screened).
"""

from __future__ import annotations

import os
import re
import stat
import tomllib
from pathlib import Path
from typing import Any

__all__ = [
    "MAX_CHARS",
    "MAX_DEPTH",
    "MAX_KEYS",
    "TomlRefused",
    "loads",
    "read_text",
    "screen",
]

#: Characters of one TOML text (a shipped preset has about 3 000).
MAX_CHARS = 1 << 20
#: Keys of one path, parts of one table header, arrays and inline tables inside each other
#: (a shipped scenario or sweep file uses 3).
MAX_DEPTH = 16
#: Keys and table headers of one text (a shipped file has about 30). Well above the 20 000
#: unknown keys that a scenario file reports as (bounded) problems by key; tomllib is linear here.
MAX_KEYS = 50_000


class TomlRefused(ValueError):
    """A TOML text refused before parsing: ``rule`` (what was exceeded), ``line`` (1-based)."""

    def __init__(self, what: str, rule: str, line: int | None) -> None:
        self.what, self.rule, self.line = what, rule, line
        where = f" (line {line})" if line is not None else ""
        super().__init__(f"{what}: {rule}{where}")


# TOML 1.0 tokens. A basic string's escape is a backslash and any one character (the screen
# needs the string's end, not its value); a multi-line string may end in up to two extra quotes.
_WS = re.compile(r"[ \t]*")
_WS_NL = re.compile(r"(?:[ \t\r\n]|#[^\n]*)*")  # inside arrays: newlines and comments too
_BARE_KEY = re.compile(r"[A-Za-z0-9_-]+")
_BASIC = re.compile(r'"(?:[^"\\\n]|\\.)*"')
_LITERAL = re.compile(r"'[^'\n]*'")
_ML_BASIC = re.compile(r'"""(?:[^"\\]|\\[\s\S]|"(?!""))*""""{0,2}')
_ML_LITERAL = re.compile(r"'''[\s\S]*?''''{0,2}")
_SCALAR = re.compile(r"[^ \t\r\n,\[\]{}#\"'=]+")  # numbers, booleans, dates, inf/nan
_TIME_AFTER_DATE = re.compile(r" [0-9][^ \t\r\n,\[\]{}#\"'=]*")  # "1979-05-27 07:32:00"
# A run of plain scalars in an array ("1, 2.5, true,"): one match instead of three per value.
_SCALAR_RUN = re.compile(r"(?:[^ \t\r\n,\[\]{}#\"'=]+[ \t\r\n]*,[ \t\r\n]*)+")
_LINE_END = re.compile(r"[ \t]*(?:#[^\n]*)?(?:\r?\n|$)")


class _Stop(Exception):
    """The text is not TOML here: stop screening, ``tomllib`` reports the error."""


class _Screen:
    def __init__(self, text: str, what: str) -> None:
        self.text, self.what = text, what
        self.keys = 0

    def refuse(self, rule: str, pos: int) -> TomlRefused:
        return TomlRefused(self.what, rule, self.text.count("\n", 0, pos) + 1)

    def count_key(self, pos: int) -> None:
        self.keys += 1
        if self.keys > MAX_KEYS:
            raise self.refuse(f"more than {MAX_KEYS} keys", pos)

    def key(self, pos: int, base: int, header: bool) -> tuple[int, int]:
        """Lex a (dotted) key at ``pos``: (position after it, its number of parts)."""
        text, parts = self.text, 0
        while True:
            pos = _WS.match(text, pos).end()  # type: ignore[union-attr]
            m = _BARE_KEY.match(text, pos) or _BASIC.match(text, pos) or _LITERAL.match(text, pos)
            if m is None:
                raise _Stop
            parts += 1
            if header and parts > MAX_DEPTH:
                raise self.refuse(f"table header nested deeper than {MAX_DEPTH} levels", pos)
            if base + parts > MAX_DEPTH:
                raise self.refuse(f"keys nested deeper than {MAX_DEPTH} levels", pos)
            pos = _WS.match(text, m.end()).end()  # type: ignore[union-attr]
            if not text.startswith(".", pos):
                return pos, parts
            pos += 1

    def value(self, pos: int, base: int, nest: int) -> int:
        """Lex one value at ``pos`` (inside ``nest`` arrays/inline tables): position after it."""
        text = self.text
        c = text[pos : pos + 1]
        if c in ('"', "'"):
            multi = text.startswith(c * 3, pos)
            pattern = {'"': (_BASIC, _ML_BASIC), "'": (_LITERAL, _ML_LITERAL)}[c][multi]
            m = pattern.match(text, pos)
            if m is None:
                raise _Stop
            return m.end()
        if c in ("[", "{"):
            if nest + 1 > MAX_DEPTH:
                raise self.refuse(
                    f"arrays or inline tables nested deeper than {MAX_DEPTH} levels", pos
                )
            if c == "[":
                return self.array(pos + 1, base, nest + 1)
            return self.inline(pos + 1, base, nest + 1)
        m = _SCALAR.match(text, pos)
        if m is None:
            raise _Stop
        t = _TIME_AFTER_DATE.match(text, m.end())
        return t.end() if t is not None else m.end()

    def array(self, pos: int, base: int, nest: int) -> int:
        text = self.text
        while True:
            pos = _WS_NL.match(text, pos).end()  # type: ignore[union-attr]
            if text.startswith("]", pos):
                return pos + 1
            run = _SCALAR_RUN.match(text, pos)
            if run is not None:
                pos = run.end()
                continue
            pos = self.value(pos, base, nest)
            pos = _WS_NL.match(text, pos).end()  # type: ignore[union-attr]
            if text.startswith(",", pos):
                pos += 1
            elif text.startswith("]", pos):
                return pos + 1
            else:
                raise _Stop

    def inline(self, pos: int, base: int, nest: int) -> int:
        text = self.text
        pos = _WS.match(text, pos).end()  # type: ignore[union-attr]
        if text.startswith("}", pos):
            return pos + 1
        while True:
            self.count_key(pos)
            pos, parts = self.key(pos, base, header=False)
            if not text.startswith("=", pos):
                raise _Stop
            pos = _WS.match(text, pos + 1).end()  # type: ignore[union-attr]
            pos = self.value(pos, base + parts, nest)
            pos = _WS.match(text, pos).end()  # type: ignore[union-attr]
            if text.startswith(",", pos):
                pos += 1
            elif text.startswith("}", pos):
                return pos + 1
            else:
                raise _Stop

    def document(self) -> None:
        text, pos, table = self.text, 0, 0
        while True:
            pos = _WS_NL.match(text, pos).end()  # type: ignore[union-attr]
            if pos >= len(text):
                return
            self.count_key(pos)
            if text.startswith("[", pos):
                double = text.startswith("[[", pos)
                pos, table = self.key(pos + (2 if double else 1), 0, header=True)
                closing = "]]" if double else "]"
                if not text.startswith(closing, pos):
                    raise _Stop
                pos += len(closing)
            else:
                pos, parts = self.key(pos, table, header=False)
                if not text.startswith("=", pos):
                    raise _Stop
                pos = _WS.match(text, pos + 1).end()  # type: ignore[union-attr]
                pos = self.value(pos, table + parts, 0)
            end = _LINE_END.match(text, pos)
            if end is None:
                raise _Stop
            pos = end.end()


def screen(text: str, *, what: str = "TOML file") -> None:
    """Refuse ``text`` (:class:`TomlRefused`, naming ``what``, the rule and the line) if it
    breaks a rule of this module; else return, whether or not it is valid TOML."""
    if len(text) > MAX_CHARS:
        raise TomlRefused(what, f"larger than {MAX_CHARS} characters", None)
    try:
        _Screen(text, what).document()
    except _Stop:
        pass


def loads(text: str, *, what: str = "TOML file") -> dict[str, Any]:
    """:func:`screen` ``text``, then parse it with ``tomllib`` (``tomllib.TOMLDecodeError`` for
    invalid TOML, :class:`TomlRefused` for a text refused by the screen)."""
    screen(text, what=what)
    try:
        return tomllib.loads(text)
    except RecursionError:  # the screen bounds nesting far below; kept for a smaller stack
        raise TomlRefused(what, "nested too deeply for the parser", None) from None


def read_text(path: str | os.PathLike[str], *, what: str = "TOML file") -> str:
    """The UTF-8 text of ``path``, read with a bound.

    Before anything is read, ``path`` must be a regular file (a directory, a FIFO, a device such
    as ``/dev/zero`` or a socket is refused: a FIFO would block the open, a device never ends)
    of at most ``4 * MAX_CHARS`` bytes (UTF-8 takes up to 4 bytes a character); then at most
    :data:`MAX_CHARS` characters' worth is read. :class:`TomlRefused` for each of these;
    ``OSError`` / ``UnicodeDecodeError`` as ``Path.read_text`` (a missing file, no permission).
    """
    p = Path(path)
    _check_regular(os.stat(p), what)
    # O_NONBLOCK: a FIFO swapped in after the stat cannot block the open; checked again below
    fd = os.open(p, os.O_RDONLY | getattr(os, "O_NONBLOCK", 0))
    with open(fd, encoding="utf-8", newline=None) as f:
        _check_regular(os.fstat(fd), what)
        text = f.read(MAX_CHARS + 1)
    if len(text) > MAX_CHARS:
        raise TomlRefused(what, f"larger than {MAX_CHARS} characters", None)
    return text


def _check_regular(st: os.stat_result, what: str) -> None:
    """:class:`TomlRefused` unless ``st`` is a regular file of at most ``4 * MAX_CHARS`` bytes."""
    if stat.S_ISDIR(st.st_mode):
        raise TomlRefused(what, "is a directory, not a file", None)
    if not stat.S_ISREG(st.st_mode):
        kind = (
            "a FIFO"
            if stat.S_ISFIFO(st.st_mode)
            else "a device"
            if stat.S_ISCHR(st.st_mode) or stat.S_ISBLK(st.st_mode)
            else "a socket"
            if stat.S_ISSOCK(st.st_mode)
            else "not a regular file"
        )
        raise TomlRefused(what, f"is {kind}, not a regular file; give a .toml file", None)
    if st.st_size > 4 * MAX_CHARS:
        raise TomlRefused(
            what, f"{st.st_size} bytes, larger than {MAX_CHARS} characters (not read)", None
        )

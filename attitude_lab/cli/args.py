"""Argument handling shared by the ``attitude`` command line and its sweep subcommands.

:mod:`cli.main` and :mod:`cli.sweep` report every user error the same way: one line
``attitude: error: ...`` on stderr and exit status 2 (argparse's own status for bad
arguments). The pieces live here because both packages import ``propagation`` while neither
may import the other where it matters: ``sweeps`` never imports ``attitude`` (its Dask
workers need only ``propagation`` and ``sweeps``), and ``attitude propagate`` never imports
``sweeps`` (nor Dask). The module imports only the standard library; it is no part of the
numerics.
"""

from __future__ import annotations

import argparse
import math
import os
import sys
from collections.abc import Callable, Sequence
from pathlib import Path

__all__ = [
    "EXIT_USAGE",
    "MAX_NUMBER_CHARS",
    "CommandParser",
    "bounded_int",
    "number",
    "parse_or_status",
    "positive_float",
    "positive_int",
    "usage_error",
    "whole_number",
]

#: Exit status of every user error (argparse's own status for bad arguments).
EXIT_USAGE = 2


class CommandParser(argparse.ArgumentParser):
    """argparse with the command's one-line error format (``attitude: error: ...``, exit 2)."""

    def error(self, message: str) -> None:  # type: ignore[override]
        print(f"attitude: error: {message} (see '{self.prog} --help')", file=sys.stderr)
        raise SystemExit(EXIT_USAGE)


#: Longest number accepted on the command line: a longer one is a typo or an attack on
#: ``int()`` (its cost grows with the digits).
MAX_NUMBER_CHARS = 40


def _ascii_number(text: str, what: str) -> str:
    """``text`` stripped, if it is a number written in ASCII without ``_`` separators.

    Python's ``float()`` and ``int()`` also read full-width or Arabic-Indic digits and
    ``1_000``: a number that looks different from what was meant is refused instead.
    """
    t = text.strip()
    if len(t) > MAX_NUMBER_CHARS:
        raise argparse.ArgumentTypeError(
            f"not {what}: {len(t)} characters (at most {MAX_NUMBER_CHARS})"
        )
    if not t.isascii() or "_" in t:
        raise argparse.ArgumentTypeError(
            f"not {what}: {text!r} (write it with the ASCII digits 0-9, without '_')"
        )
    return t


def number(text: str) -> float:
    """argparse type: a number in ASCII digits (``inf``/``nan`` are left to the command,
    whose message names the rule they break)."""
    try:
        return float(_ascii_number(text, "a number"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None


def whole_number(text: str) -> int:
    """argparse type: a whole number in ASCII digits."""
    try:
        return int(_ascii_number(text, "a whole number"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a whole number: {text!r}") from None


def positive_float(text: str) -> float:
    """argparse type: a finite number > 0, in ASCII digits."""
    x = number(text)
    if not math.isfinite(x) or x <= 0.0:
        raise argparse.ArgumentTypeError(f"must be a positive finite number, got {text}")
    return x


def positive_int(text: str) -> int:
    """argparse type: a whole number >= 1, in ASCII digits."""
    n = whole_number(text)
    if n < 1:
        raise argparse.ArgumentTypeError(f"must be a positive whole number, got {n}")
    return n


def bounded_int(high: int) -> Callable[[str], int]:
    """argparse type: a whole number in ``[1, high]``, in ASCII digits."""

    def parse(text: str) -> int:
        n = positive_int(text)
        if n > high:
            raise argparse.ArgumentTypeError(f"must be at most {high}, got {text.strip()}")
        return n

    return parse


def parse_or_status(
    parser: argparse.ArgumentParser, argv: Sequence[str] | None
) -> argparse.Namespace | int:
    """``parser.parse_args(argv)``, or the exit status where argparse stopped: 0 after
    ``--help``, :data:`EXIT_USAGE` after a usage error (already printed)."""
    try:
        return parser.parse_args(argv)
    except SystemExit as exc:
        return exc.code if isinstance(exc.code, int) else EXIT_USAGE


def usage_error(message: str) -> int:
    """Print ``attitude: error: message`` on stderr; return :data:`EXIT_USAGE`."""
    print(f"attitude: error: {message}", file=sys.stderr)
    return EXIT_USAGE


def dangling_symlink(path_text: str, option: str) -> str | None:
    """The refusal of an output ``path_text`` that is a symlink to nothing, else None.

    Writing through such a link would create a file wherever it points (another directory,
    another user's name), which the command line never named; a link to an existing file is
    written through (its target replaced atomically).
    """
    path = Path(path_text)
    if path.is_symlink() and not path.exists():
        return (
            f"{option} {path_text}: is a symlink to {os.readlink(path)}, which does not exist; "
            "remove the link or name a file"
        )
    return None

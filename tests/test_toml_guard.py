"""The TOML screen (propagation.io.toml_guard): bombs refused before tomllib, valid files pass.

Oracles: ``tomllib`` itself (a valid text within the limits parses, through the screen, to the
very document tomllib gives), the cost tomllib pays for a deep key (issue 19: a 20 000-level
dotted key costs it seconds and gigabytes, so a refusal within a fraction of that proves the
screen ran first), and the project's sources (an AST scan: no other module calls tomllib).
"""

from __future__ import annotations

import ast
import datetime as dt
import time
import tomllib
import tracemalloc
from pathlib import Path

import numpy as np
import pytest
import tomli_w
from attitude_lab.propagation.io import toml_guard
from attitude_lab.propagation.scenarios.scenario import (
    ScenarioError,
    load_scenario,
    load_scenario_text,
)
from attitude_lab.sweeps.spec import SweepError, load_sweep, load_sweep_text
from bounds import SCREEN_REFUSED_S

ROOT = Path(__file__).resolve().parents[1]
DEPTH = toml_guard.MAX_DEPTH

BOMBS = {
    "dotted key": ".".join(["a"] * 20_000) + " = 1\n",
    "table header": "[" + ".".join(["a"] * 20_000) + "]\n",
    "array table header": "[[" + ".".join(["a"] * 20_000) + "]]\n",
    "nested arrays": "a = " + "[" * 20_000 + "]" * 20_000 + "\n",
    "nested inline tables": "a = " + "{b = " * 20_000 + "1" + "}" * 20_000 + "\n",
    "dotted key in an inline table": "a = {" + "b." * 20_000 + "c = 1}\n",
    # the bomb hides behind text that looks like structure but is string or comment
    "after tricky strings": "s = \"]]} \\\" [[\" # not a comment\nt = '''\n[x]\n'''\n"
    + "# [[a.a.a\n"
    + ".".join(["a"] * 20_000)
    + " = 1\n",
}


@pytest.mark.parametrize("kind", list(BOMBS))
@pytest.mark.parametrize("reader", ["scenario", "sweep"])
def test_invalid_bomb_refused_in_bounded_time_and_memory(kind, reader):
    text = BOMBS[kind]
    load, error = (
        (load_scenario_text, ScenarioError)
        if reader == "scenario"
        else (load_sweep_text, SweepError)
    )
    tracemalloc.start()
    t0 = time.perf_counter()
    try:
        with pytest.raises(error) as info:
            load(text, source="bomb.toml")
        elapsed = time.perf_counter() - t0
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    # Bounds: tomllib took 6.4 s and a 1.6 GB traced peak on the dotted bomb (issue 19); the
    # screen refuses at the 17th level. SCREEN_REFUSED_S (generous, for a loaded machine under
    # tracemalloc) and 5 MB (the text is 40-80 KB) would both fail if tomllib had parsed the key.
    assert elapsed < SCREEN_REFUSED_S, f"{kind}: refused after {elapsed:.2f} s"
    assert peak < 5_000_000, f"{kind}: traced peak {peak / 1e6:.1f} MB"
    message = str(info.value)
    assert f"{reader} file: " in message
    assert f"nested deeper than {DEPTH} levels" in message
    assert "(line " in message


@pytest.mark.parametrize(
    ("text", "rule"),
    [
        (".".join(["a"] * (DEPTH + 1)) + " = 1\n", f"keys nested deeper than {DEPTH} levels"),
        (
            "[" + ".".join(["a"] * (DEPTH + 1)) + "]\n",
            f"table header nested deeper than {DEPTH} levels",
        ),
        (
            "[" + ".".join(["a"] * 10) + "]\n" + ".".join(["b"] * 7) + " = 1\n",
            f"keys nested deeper than {DEPTH} levels",  # the table's 10 + the key's 7
        ),
        (
            "a = " + "[" * (DEPTH + 1) + "]" * (DEPTH + 1) + "\n",
            f"arrays or inline tables nested deeper than {DEPTH} levels",
        ),
        (
            "a = [" + "{b = [" * 8 + "]}" * 8 + "]\n",  # 17 brackets, keys only 9 deep
            f"arrays or inline tables nested deeper than {DEPTH} levels",
        ),
        (
            "".join(f"k{i} = {i}\n" for i in range(toml_guard.MAX_KEYS + 1)),
            f"more than {toml_guard.MAX_KEYS} keys",
        ),
        ("#" * (toml_guard.MAX_CHARS + 1), f"larger than {toml_guard.MAX_CHARS} characters"),
    ],
    ids=["dotted", "header", "header+key", "arrays", "inline tables", "key count", "size"],
)
def test_invalid_each_rule_is_named(text, rule):
    with pytest.raises(toml_guard.TomlRefused) as info:
        toml_guard.screen(text, what="scenario file")
    assert info.value.rule == rule
    assert str(info.value).startswith(f"scenario file: {rule}")
    with pytest.raises(ScenarioError, match=rule):
        load_scenario_text(text)


def test_invalid_refused_line_is_the_offending_one():
    text = "name = 'x'\n\n# a comment with a.b.c\n" + ".".join(["a"] * 40) + " = 1\n"
    with pytest.raises(toml_guard.TomlRefused) as info:
        toml_guard.screen(text)
    assert info.value.line == 4


TRICKY = (
    '''# comment with [[brackets]] {braces} a.a.a.a.a.a.a.a.a.a.a.a.a.a.a.a.a.a = 1 and "quotes'
title = "dots. . . [in] {a} string # not a comment \\" still the string ]]"
path = 'C:\\dir\\a.b.c.d.e.f.g.h.i.j.k.l.m.n.o.p.q.r' # literal string, no escapes
"a.b.c.d.e.f.g.h.i.j.k.l.m.n.o.p.q.r.s.t" = 1  # one quoted key, not twenty
'x.y.z'.w = 2
ml = """
[[not.a.table]]
a.a.a.a.a.a.a.a.a.a.a.a.a.a.a.a.a.a.a = "\\"""
{ [ ] } \\
  continued"""
ml2 = """quote at the end"""""
lit = \'\'\'
[also.not.a.table] # nor a comment
\'\'\'
when = 1979-05-27 07:32:00Z
day = 1979-05-27
floats = [inf, -inf, nan, +1.5e-3, 0x1F, 1_000]
multi = [
  1, # a comment [ {
  "two, ]",
  [3, [4]],
  {a = "}", b.c = [5]},
]

[table."with.dots".inside]
k = {x = {y = {z = 1}}}

[[arrays.of]]
a = 1
[[arrays.of]]
a = 2
'''
    + "deep = "
    + "[" * DEPTH
    + "]" * DEPTH
    + "\n"
    + "["  # a header at the limit, with no key below it
    + ".".join(["d"] * DEPTH)
    + "]\n"
)


def test_invariant_tricky_valid_text_parses_as_tomllib_does():
    # repr: nan != nan
    assert repr(toml_guard.loads(TRICKY)) == repr(tomllib.loads(TRICKY))


def test_invariant_limits_themselves_pass():
    at_limit = (
        ".".join(["a"] * DEPTH)
        + " = 1\n"
        + "[t]\n"
        + ".".join(["b"] * (DEPTH - 1))
        + " = 2\n"
        + "c = "
        + "[" * DEPTH
        + "]" * DEPTH
        + "\n"
    )
    assert toml_guard.loads(at_limit) == tomllib.loads(at_limit)


def test_invariant_invalid_toml_is_left_to_tomllib():
    with pytest.raises(ScenarioError, match="toml: not valid TOML"):
        load_scenario_text('a = "unterminated\n')


SHIPPED = sorted((ROOT / "propagation/scenarios/presets").glob("*.toml")) + sorted(
    (ROOT / "examples/sweeps").glob("*.toml")
)


@pytest.mark.parametrize("path", SHIPPED, ids=lambda p: p.name)
def test_invariant_shipped_files_pass_the_screen(path):
    text = path.read_text(encoding="utf-8")
    assert toml_guard.loads(text) == tomllib.loads(text)


def test_invariant_shipped_files_load():
    for path in SHIPPED:
        if path.parent.name == "presets":
            load_scenario(path)
        else:
            load_sweep(path)


def test_invalid_endless_file_is_not_read_whole(tmp_path):
    if not Path("/dev/zero").exists():
        pytest.skip("no /dev/zero")
    t0 = time.perf_counter()
    # a device is refused before anything is read (issue 19); a read of it would never end
    with pytest.raises(ScenarioError, match="is a device, not a regular file"):
        load_scenario("/dev/zero")
    with pytest.raises(SweepError, match="is a device, not a regular file"):
        load_sweep("/dev/zero")
    assert time.perf_counter() - t0 < 5.0


def test_invariant_only_the_guard_calls_tomllib():
    """Every TOML reader goes through toml_guard: no other module calls tomllib.load(s)."""
    offenders = []
    for folder in ("propagation", "sweeps", "viewer", "attitude_lab"):
        for path in (ROOT / folder).rglob("*.py"):
            if path == ROOT / "propagation/io/toml_guard.py":
                continue
            for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
                if (
                    isinstance(node, ast.Attribute)
                    and node.attr in ("load", "loads")
                    and isinstance(node.value, ast.Name)
                    and node.value.id == "tomllib"
                ) or (
                    isinstance(node, ast.ImportFrom)
                    and node.module == "tomllib"
                    and any(a.name in ("load", "loads") for a in node.names)
                ):
                    offenders.append(f"{path.relative_to(ROOT)}:{node.lineno}")
    assert offenders == []


def _random_value(rng, depth: int):
    alphabet = "ab.[]{}#=,'\"\\\n\t é1 -_"
    kind = rng.integers(0, 7 if depth < 4 else 4)
    if kind == 0:
        return "".join(rng.choice(list(alphabet), size=rng.integers(0, 12)))
    if kind == 1:
        return float(rng.normal()) if rng.random() < 0.5 else int(rng.integers(-1e6, 1e6))
    if kind == 2:
        return bool(rng.random() < 0.5)
    if kind == 3:
        return dt.datetime(1979, 5, 27, 7, 32, int(rng.integers(0, 60)))
    if kind in (4, 5):
        return [_random_value(rng, depth + 1) for _ in range(rng.integers(0, 4))]
    return _random_table(rng, depth + 1)


def _random_table(rng, depth: int) -> dict:
    keys = ["a", "b.c", "[x]", "'q'", '"d"', "é", "k#1", "1", "a b", ""]
    return {str(rng.choice(keys)) + str(i): _random_value(rng, depth) for i in range(4)}


def test_cross_tomllib_random_documents_pass_and_parse_alike():
    """Oracle: tomllib on documents written by tomli_w (quoted keys, strings full of dots,
    brackets, quotes, escapes and newlines, nested tables and arrays within the limits)."""
    rng = np.random.default_rng(19)
    for _ in range(300):
        doc = _random_table(rng, 0)
        text = tomli_w.dumps(doc, multiline_strings=bool(rng.random() < 0.5))
        assert repr(toml_guard.loads(text)) == repr(tomllib.loads(text)), text

"""Texts from files and clients never become HTML, links or images on the page
(``viewer.compute.text``; issue 19, item 3).

Oracles: ``published``: the payloads of the OWASP XSS Filter Evasion Cheat Sheet and of the
issue's report (:data:`oracles.XSS_PAYLOADS`), judged by markdown-it-py, a CommonMark parser
independent of the app (:func:`oracles.markdown_problems`: no raw HTML, link or image; the
text shown is the value itself, :func:`oracles.markdown_shown_text`); ``html.parser`` and
``json`` for the HTML and script escapes. ``invariant``: every markdown block of a tab, after
a scenario file, a scenario's lesson, a results file's column names and an upload's file name
carry the payloads, passes the same judge, while our own formatting (bold, code, lists,
tables) still renders. A scan of the viewer's code: no markdown sink is handed a string built
by interpolation outside :func:`viewer.compute.text.md`. The real-browser version is
``tests/browser/test_browser_xss.py``.
"""

from __future__ import annotations

import ast
import asyncio
import base64
import html
import io
import json
import random
import re
from html.parser import HTMLParser
from pathlib import Path
from types import SimpleNamespace

import pyarrow as pa
import pyarrow.parquet as pq
import pytest
import trimesh
from attitude_lab.propagation.scenarios.scenario import (
    load_scenario,
    load_scenario_text,
    preset_text,
)
from attitude_lab.viewer.compute.text import (
    Markdown,
    escape_html,
    escape_markdown,
    md,
    sanitize_markdown,
    script_json,
)
from attitude_lab.viewer.panels import results_map as rm
from attitude_lab.viewer.panels.gui import LABELS
from attitude_lab.viewer.panels.lessons import LESSON_LABELS
from attitude_lab.viewer.scene.views import SpacecraftModel
from attitude_lab.viewer.tab.session import Session
from fake_viser_client import FakeClient, wait_shown
from markdown_it import MarkdownIt
from oracles import XSS_PAYLOADS, markdown_problems, markdown_shown_text
from raw_viser_client import RawClient

ROOT = Path(__file__).resolve().parents[1]


# ---- the escapes -----------------------------------------------------------------------------


@pytest.mark.parametrize("payload", XSS_PAYLOADS)
def test_published_payload_escaped_as_a_value_shows_as_literal_text(payload):
    out = escape_markdown(payload)
    assert markdown_problems(out) == [], out
    assert markdown_shown_text(out) == payload  # literal, entities included
    # Inside our own bold template, and at the start of a line of it, too.
    for template in ("**{v}**", "{v}", "### {v}", "| a | {v} |\n|---|---|\n| 1 | 2 |"):
        text = md(template, v=payload)
        assert markdown_problems(text) == [], text


@pytest.mark.parametrize("payload", XSS_PAYLOADS)
def test_published_payload_in_a_lesson_renders_no_html_link_or_image(payload):
    for text in (payload, f"Intro **bold**\n\n{payload}\n\n- item `{payload}`", f"`{payload}`"):
        out = sanitize_markdown(text)
        assert markdown_problems(out) == [], (text, out)


#: Pieces of markdown and HTML syntax that random texts are made of.
_SOUP = (
    *"<>&[]()!`\\*_|#=-:/~\"'",
    *("``", "```", "~~~", "\n", "\n\n", "    ", "> ", "- ", "1. ", "a", "img", "script"),
    *("javascript:", "http://x", "www.x", "lt;", "#60;", "<!--", "-->", "]:", "](", "!["),
    *("<a href=x>", "<img src=x onerror=1>", "<iframe srcdoc=", "\t", "\u2028"),
)


def test_invariant_random_markdown_soup_never_renders_html_link_or_image():
    rng = random.Random(19)
    for _ in range(1500):
        text = "".join(rng.choice(_SOUP) for _ in range(rng.randint(1, 25)))
        lesson, value = sanitize_markdown(text), escape_markdown(text)
        # No "<" that can open a tag, whatever a parser makes of the rest.
        assert "<" not in value and not re.search("<(?!\u200b)", lesson), (text, lesson)
        for out in (lesson, value, md("**{v}** | {v}", v=text)):
            assert markdown_problems(out) == [], (text, out)


def test_invariant_escaped_table_cell_stays_one_cell():
    table = md("| name | value |\n|---|---|\n| {n} | 1 |", n="a | b | c")
    rows = [t for t in MarkdownIt("commonmark").enable("table").parse(table) if t.type == "td_open"]
    assert len(rows) == 2  # the value's "|" did not make new cells


def test_invariant_sanitised_lesson_keeps_its_formatting_and_shows_code_as_written():
    text = (
        "The body spins about **z** (I1 < I2 < I3), _slowly_.\n\n"
        "- one `x<y && [a](b)`\n- two\n\n| a | b |\n|---|---|\n| 1 | 2 |\n\n"
        "```\n<b>kept as code</b>\n```\n"
    )
    rendered = (
        MarkdownIt("commonmark", {"html": True}).enable("table").render(sanitize_markdown(text))
    )
    for tag in ("<strong>z</strong>", "<em>slowly</em>", "<li>", "<table>", "<pre><code>"):
        assert tag in rendered, rendered
    shown = html.unescape(rendered).replace("\u200b", "")
    assert "x<y && [a](b)" in shown and "<b>kept as code</b>" in shown
    assert "(I1 < I2 < I3)" in shown


def test_invariant_md_escapes_values_not_the_template():
    out = md("**{name}** at {t:.2f} s{rest}", name="<b>x</b>", t=1.234, rest=Markdown(" *ok*"))
    assert out == "**&lt;b>x&lt;/b>** at 1.23 s *ok*"
    assert isinstance(out, Markdown) and markdown_problems(out) == []
    with pytest.raises(ValueError, match="plain name"):
        md("{v.__class__}", v="x")  # no reaching into a value's attributes
    with pytest.raises(TypeError):
        md("{0}", "x")


def test_invariant_escaped_url_is_no_gfm_autolink_literal_but_reads_the_same():
    # GFM spec sec. 6.9: an autolink literal needs "www." or "http(s)://" in one piece.
    for url in ("https://evil.example/x", "see www.evil.example", "HTTP://X.example"):
        out = escape_markdown(url)
        assert "://" not in out and "www." not in out.lower()
        assert markdown_shown_text(out).replace("\u200b", "") == url


def test_invariant_control_and_bidi_characters_are_not_shown():
    out = escape_markdown("evil\u202etxt.toml\x00\n# heading")
    assert "\u202e" not in out and "\x00" not in out and "\n" not in out
    assert markdown_shown_text(out) == "eviltxt.toml # heading"


@pytest.mark.parametrize("payload", XSS_PAYLOADS)
def test_published_payload_escaped_for_html_is_text_in_an_element_and_an_attribute(payload):
    seen: list[tuple[str, object]] = []

    class Page(HTMLParser):
        def handle_starttag(self, tag, attrs):
            seen.append((tag, attrs))

        def handle_data(self, data):
            seen.append(("text", data))

    Page(convert_charrefs=True).feed(
        f'<title>{escape_html(payload)}</title><p title="{escape_html(payload)}">x</p>'
    )
    assert seen == [
        ("title", []),
        ("text", payload),
        ("p", [("title", payload)]),
        ("text", "x"),
    ]


def test_published_script_json_cannot_end_or_change_the_script_element():
    value = {"name": "</script><script>window.__xss=1</script><!--", "sep": "a\u2028b\u2029c"}
    out = script_json(value)
    for bad in ("</", "<!--", "<", "\u2028", "\u2029"):
        assert bad not in out
    assert json.loads(out) == value


# ---- the sinks, on an in-process tab ---------------------------------------------------------


def _payload_scenario() -> str:
    """The seed scenario with a payload in its name and every part of its lesson."""
    p = XSS_PAYLOADS

    def literal(text: str) -> str:  # braces are placeholder syntax in a lesson: doubled
        return json.dumps(text.replace("{", "{{").replace("}", "}}"))

    lesson = (
        "\n[lesson]\n"
        f"title = {literal(p[2])}\n"
        f"text = {literal(' '.join(p[:6]) + chr(10) * 2 + '![x](/etc/hostname.png)')}\n"
        f"question = {literal(' '.join(p[6:12]))}\n"
        f"answer = {literal(' '.join(p[12:]))}\n"
    )
    body = preset_text("seed_torque_free").replace("duration = ", "duration = 20.0 # ", 1)
    body = body.replace('name = "seed_torque_free"', f"name = {json.dumps(p[1])}", 1)
    return body + lesson


def _all_markdown_problems(client: FakeClient) -> list[tuple[str, list[str]]]:
    return [
        (str(h.content), problems)
        for h in client.gui.markdown
        if (problems := markdown_problems(str(h.content)))
    ]


@pytest.fixture
def tab():
    client = FakeClient()
    scn = load_scenario("seed_torque_free").replace(duration=20.0)
    s = Session(client, scn, model=SpacecraftModel(b"", trimesh.creation.box(), "box"))
    wait_shown(s)
    yield s, client
    s.close()


def _upload(handle, name: str, content: bytes) -> None:
    event = SimpleNamespace(
        client=object(), target=SimpleNamespace(value=SimpleNamespace(name=name, content=content))
    )
    for cb in handle.callbacks:
        cb(event)


def test_invariant_scenario_file_with_payloads_shows_no_html_in_any_markdown(tab):
    s, client = tab
    text = _payload_scenario()
    loaded = load_scenario_text(text)
    assert loaded.name == XSS_PAYLOADS[1] and loaded.lesson is not None
    name = XSS_PAYLOADS[0] + ".toml"
    generation = s.generation
    _upload(client.gui.by_label[LABELS["upload"]], name, text.encode())
    wait_shown(s)
    assert s.generation > generation and s.scenario.lesson is not None, s.status_text
    panel = s.gui.extra["lessons"]
    assert XSS_PAYLOADS[2] in markdown_shown_text(panel.heading.content)  # literal title
    assert _all_markdown_problems(client) == []
    # An edit marks the lesson "edited from <file name>" and the status says the name.
    client.gui.by_label[LABELS["duration"]].user_sets("21")
    wait_shown(s)
    assert "Edited from" in panel.heading.content, panel.heading.content
    assert _all_markdown_problems(client) == []


def test_invariant_refused_upload_quoting_payloads_shows_no_html(tab):
    s, client = tab
    for name, body in (
        (XSS_PAYLOADS[2] + ".toml", b"name = 1\n"),  # refused, the name quoted
        ("bad.toml", f"[initial]\nrates = {json.dumps(XSS_PAYLOADS[1])}\n".encode()),
    ):
        _upload(client.gui.by_label[LABELS["upload"]], name, body)
        assert "Refused" in s.status_text, s.status_text
        assert _all_markdown_problems(client) == [], s.status_text
    # A typed value quoted in the refusal.
    client.gui.by_label[LESSON_LABELS["dissipation"]].user_sets(XSS_PAYLOADS[3])
    assert XSS_PAYLOADS[3] in s.status_text
    assert _all_markdown_problems(client) == []


def _parquet(columns: dict) -> bytes:
    buf = io.BytesIO()
    pq.write_table(pa.table(columns), buf)
    return buf.getvalue()


def test_invariant_results_file_with_payload_columns_and_name_shows_no_html(tab):
    s, client = tab
    p = XSS_PAYLOADS
    data = _parquet(
        {
            "run": [0, 1, 2],
            "batch": [0, 0, 0],
            p[1]: [1.0, 2.0, 3.0],
            p[2]: [0.5, 0.6, 0.7],
            "status": ["ok", "ok", "ok"],
            p[9]: [0.1, 0.2, 0.3],
        }
    )
    upload = client.gui.by_label[rm.RESULTS_LABELS["upload"]]
    _upload(upload, p[4] + ".parquet", data)
    s.tick(0.0)  # the loop draws the map and writes its readout
    info = s.results_map.handles["info"].content
    assert "3 runs" in info and p[1] in markdown_shown_text(info), info
    assert _all_markdown_problems(client) == []
    # A refused results file quotes its column names.
    _upload(upload, p[3] + ".parquet", _parquet({"run": [0], p[0]: [1.0]}))
    assert "Refused" in s.status_text and p[0] in s.status_text
    assert _all_markdown_problems(client) == []


# ---- the rule in the code --------------------------------------------------------------------

#: Calls that build a markdown text by the rule (viewer.compute.text); ``Markdown(...)``, the
#: cast for a text that is safe already, is not one: what it is given is scanned too.
_BUILDERS = frozenset({"md", "escape_markdown", "sanitize_markdown"})


def _interpolations(node: ast.AST) -> list[ast.AST]:
    """f-strings, ``%``, ``+`` and ``.format`` in ``node`` outside a builder call."""
    found: list[ast.AST] = []
    stack = [node]
    while stack:
        n = stack.pop()
        if isinstance(n, ast.Call):
            f = n.func
            name = (
                f.id if isinstance(f, ast.Name) else f.attr if isinstance(f, ast.Attribute) else ""
            )
            if name in _BUILDERS:
                continue
            if name == "format":
                found.append(n)
        if isinstance(n, ast.JoinedStr) or (
            isinstance(n, ast.BinOp) and isinstance(n.op, ast.Add | ast.Mod)
        ):
            found.append(n)
            continue
        stack.extend(ast.iter_child_nodes(n))
    return found


def markdown_sink_violations(source: str, filename: str) -> list[str]:
    """``add_markdown(x)``, ``add_markdown(content=x)`` and ``<handle>.content = x`` whose
    ``x`` is built by interpolation outside :func:`viewer.compute.text.md` and its kin."""
    out: list[str] = []
    for node in ast.walk(ast.parse(source, filename)):
        values: list[ast.AST] = []
        if isinstance(node, ast.Call) and getattr(node.func, "attr", "") == "add_markdown":
            values += node.args[:1] + [k.value for k in node.keywords if k.arg == "content"]
        elif isinstance(node, ast.Assign) and any(
            isinstance(t, ast.Attribute) and t.attr == "content" for t in node.targets
        ):
            values.append(node.value)
        for value in values:
            out += [f"{filename}:{n.lineno}" for n in _interpolations(value)]
    return out


def test_invariant_no_markdown_sink_takes_an_interpolated_string():
    bad: list[str] = []
    for path in sorted((ROOT / "viewer").rglob("*.py")):
        bad += markdown_sink_violations(path.read_text(encoding="utf-8"), str(path))
    assert bad == [], "build markdown with viewer.compute.text.md(): " + ", ".join(bad)


def test_invariant_sink_scan_catches_what_it_is_for():
    # The checker on synthetic sources, so a broken checker cannot pass silently.
    caught = (
        'h.content = f"**{name}**"',
        'gui.add_markdown("a " + name)',
        'gui.add_markdown(content="%s" % name)',
        'x = h.content = "{}".format(name)',
        'h.content = (f"a {b}" if c else "")',
        'h.content = Markdown(f"**{name}**")',
    )
    kept = (
        'h.content = md("**{n}**", n=name)',
        'gui.add_markdown("constant")',
        "h.content = text",
        'h.content = md("{a}{b}", a=x, b=Markdown(rows))',
    )
    for src in caught:
        assert markdown_sink_violations(src, "<t>"), src
    for src in kept:
        assert not markdown_sink_violations(src, "<t>"), src


# ---- the sinks, through a real viser server and a raw protocol client ------------------------


def test_invariant_server_sends_no_html_and_reads_no_image_for_a_payload_upload(viewer, tmp_path):
    # A real image on the server's disk: viser's markdown handle would read it into the page
    # (a data: URI) if a lesson's "![..](path)" reached it.
    png = tmp_path / "secret.png"
    png.write_bytes(
        base64.b64decode(
            "iVBORw0KGgoAAAANSUhEUgAAAAEAAAABCAYAAAAfFcSJAAAADUlEQVR42mP8z8BQDwAEhQGAhKmMIQAAAAB"
            "JRU5ErkJggg=="
        )
    )
    text = _payload_scenario().replace("/etc/hostname.png", str(png))
    name = XSS_PAYLOADS[2] + ".toml"

    async def go() -> list[tuple[str, list[str]]]:
        client = await RawClient(viewer.url).connect()
        try:
            await client.wait_ready(timeout=60.0)
            await client.upload(LABELS["upload"], name, text.encode())
            await client.wait_for(
                lambda: "Ready" in client.status and "toml" in client.status,
                timeout=60,
                what="the upload shown",
            )
            await client.wait_for(
                lambda: any("Question" in _content(client, u) for u in client.markdown),
                timeout=30,
                what="the lesson shown",
            )
            texts = [_content(client, u) for u in client.markdown]
        finally:
            await client.close()
        assert not any("data:image" in t for t in texts), "the server read an image from disk"
        return [(t, p) for t in texts if (p := markdown_problems(t))]

    assert asyncio.run(asyncio.wait_for(go(), 180.0)) == []


def _content(client: RawClient, uid: str) -> str:
    props = client.props[uid]
    return str(props.get("_markdown", props.get("content", "")))

"""Stored cross-site scripting, in real Chromium (issue 19, item 3): a scenario file whose
name, file name and lesson carry script payloads runs no script in the app's page, nor in its
exported lesson page opened from ``file://``, and shows the payloads as literal text.

Oracle: ``published``: the payloads of the issue's report (an ``<iframe srcdoc>`` holding a
``<script>``, which ran in the app's origin) and of the OWASP XSS Filter Evasion Cheat Sheet
(``<img onerror>``, ``<svg onload>``), each setting ``window.__xss`` to a number naming the
sink it came through; the judge is the browser itself: ``window.__xss`` stays undefined, the
document holds no ``iframe``, ``svg`` from the text, nor an ``img`` with ``src=x``, and the
payload's text is on screen (in the lesson page: its title, since viser draws the caption
in WebGL). The in-process and raw-client versions are ``tests/test_text_escape.py``.
"""

from __future__ import annotations

import json
import time
from typing import Any

from attitude_lab.propagation.scenarios.scenario import load_scenario_text, preset_text
from attitude_lab.viewer.offline.lesson_page import export_lesson_page
from attitude_lab.viewer.panels.gui import LABELS
from browser_helpers import wait_until

MS = 60_000

#: One payload per sink; the number it sets names the sink.
#: The file name has no "/" (the name shown is the part after the last one) and does not start
#: with "<" (viewer.compute.settings.file_label would show the scenario's name instead).
FILE_NAME = 'case<img src=x onerror="window.__xss=1">.toml'
NAME = '<img src=x onerror="window.__xss=2">'
TITLE = '<iframe srcdoc="<script>parent.__xss=3</script>"></iframe>'
TEXT = (
    '<iframe srcdoc="<script>parent.__xss=4</script>"></iframe>\n\n'
    '<img src=x onerror="window.__xss=5"> and <svg onload="window.__xss=6"></svg>'
)
QUESTION = "[click](javascript:window.__xss=7) **still bold**"
ANSWER = "<script>window.__xss=8</script>"


def _scenario_text() -> str:
    body = preset_text("seed_torque_free").replace("duration = ", "duration = 20.0 # ", 1)
    body = body.replace('name = "seed_torque_free"', f"name = {json.dumps(NAME)}", 1)
    lesson = {"title": TITLE, "text": TEXT, "question": QUESTION, "answer": ANSWER}
    return body + "\n[lesson]\n" + "".join(f"{k} = {json.dumps(v)}\n" for k, v in lesson.items())


def _no_script_ran(page: Any) -> dict[str, Any]:
    """What a payload would have left in ``page``: ``window.__xss`` and the elements."""
    return page.evaluate(
        """() => ({
            xss: window.__xss === undefined ? null : window.__xss,
            iframes: document.querySelectorAll('iframe').length,
            img_x: document.querySelectorAll('img[src="x"]').length,
            svg_onload: document.querySelectorAll('svg[onload]').length,
            scripts_in_body: [...document.body.querySelectorAll('script')]
                .filter(s => s.textContent.includes('__xss')).length,
        })"""
    )


CLEAN = {"xss": None, "iframes": 0, "img_x": 0, "svg_onload": 0, "scripts_in_body": 0}


def test_published_payload_scenario_runs_no_script_in_the_app_or_its_lesson_page(
    tab, chromium, tmp_path
):
    session, page = tab.session, tab.page
    text = _scenario_text()
    scenario = load_scenario_text(text, source=FILE_NAME)
    assert scenario.name == NAME and scenario.lesson is not None
    generation = session.generation
    upload = {"name": FILE_NAME, "mimeType": "text/plain", "buffer": text.encode()}
    page.get_by_role("button", name=LABELS["upload"], exact=True).locator(
        "xpath=preceding-sibling::input[@type='file']"
    ).set_input_files(files=[upload])
    wait_until(lambda: session.generation > generation, timeout=90, what="the upload computed")
    session.wait_ready(timeout=90)
    assert session.scenario.lesson == scenario.lesson
    # The payloads are on screen as text: the lesson's title and text, and the status line
    # (it names the file).
    for shown in (TITLE, "parent.__xss=4", 'onerror="window.__xss=5"', f"Ready: {FILE_NAME}"):
        page.get_by_text(shown, exact=False).filter(visible=True).first.wait_for(timeout=MS)
    page.get_by_text("still bold", exact=True).first.wait_for(timeout=MS)  # our **bold** kept
    time.sleep(1.0)  # an iframe's or an image's handler would have run by now
    assert _no_script_ran(page) == CLEAN

    # The same scenario's exported lesson page, opened from file:// (no network).
    out = export_lesson_page(scenario, out=tmp_path / "lesson.html", fps=5.0, playback_s=2.0)
    context = chromium.new_context(offline=True)
    try:
        lesson_page = context.new_page()
        lesson_page.goto(out.path.resolve().as_uri(), timeout=MS)
        # viser's client has started (its caption labels are drawn in WebGL, not the DOM).
        lesson_page.locator("canvas").first.wait_for(timeout=MS)
        assert lesson_page.title() == f"{NAME}: Attitude Lab lesson"
        time.sleep(1.0)
        assert _no_script_ran(lesson_page) == CLEAN
    finally:
        context.close()

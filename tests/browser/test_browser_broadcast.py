"""The lecturer's broadcast in real Chromium against a real ``attitude view --lecturer`` process.

One server for the module (tests/server_process.py), its lecturer link read from its stdout.
A lecturer tab (opened from the link) and two student tabs. Oracles: what the pages show (the
controls each tab has, the follow readout, refusal messages) and what they render: a
follower's canvas is the lecturer's canvas (same scenario, time and view), and after
detaching a student's canvas is its own canvas from before it followed (its own session back).
"""

from __future__ import annotations

import asyncio
import concurrent.futures
import io
import sys
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from attitude_lab.viewer.panels.gui import LABELS as GUI_LABELS
from attitude_lab.viewer.server.broadcast import LABELS
from browser_helpers import type_value, wait_until

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from raw_viser_client import RawClient  # noqa: E402
from server_process import ServerProcess  # noqa: E402

#: The longest module of the suite (three software-rendered tabs): 5-20 min.
pytestmark = pytest.mark.slow
MS = 180_000  # Playwright waits [ms]: generous, the machine is shared
#: The tabs' size: the test compares canvases between tabs, not a picture's detail, and a
#: software-rendered frame costs its pixel count (56 % of the suite's 1280 x 720 here); still
#: wider than viser's mobile layout (below 576 px), so the panel docks as in a classroom.
VIEWPORT = {"width": 960, "height": 540}
#: The canvas area compared between tabs: left of the docked panel (about 340 px wide), below
#: the corner where Chromium's "software WebGL" notice may float (a DOM overlay, not the scene).
CLIP = {"x": 0, "y": 170, "width": 600, "height": 360}


@pytest.fixture(scope="module")
def server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[tuple[ServerProcess, str]]:
    # stdout is a pipe: the link goes to a file of the test's own (docs/cli.md, where the
    # lecturer link goes).
    link_file = tmp_path_factory.mktemp("lecturer") / "link"
    srv = ServerProcess("--lecturer", "--lecturer-link-file", str(link_file))
    try:
        line = srv.proc.stdout.readline() if srv.proc.stdout else ""
        assert line.startswith(
            f"Lecturer link (claims the lecturer role once) written to {link_file}"
        )
        link = link_file.read_text().strip()
        assert link.startswith(f"{srv.url}/lecturer/")
        yield srv, link
    finally:
        if srv.proc.poll() is None:
            status, out, err, _ = srv.stop()
            token = link.rsplit("/", 1)[1]
            # The token was written once (the link file, read above) and printed nowhere.
            assert token not in line + out and token not in err, (out, err)
            assert status == 0, err


def _open(chromium: Any, url: str) -> Any:
    page = chromium.new_page(viewport=VIEWPORT)
    page.goto(url, timeout=MS)
    page.get_by_text("Ready:", exact=False).first.wait_for(timeout=MS)
    _pause_at(page, 0.0)  # paused pages render on demand: less load on the shared machine
    return page


def _checkbox(page: Any, label: str) -> Any:
    target = page.get_by_text(label, exact=True).first.get_attribute("for", timeout=MS)
    return page.locator(f'[id="{target}"]')


def _pause_at(page: Any, t: float) -> None:
    """Pause (the Pause button, as a user does), then type time ``t`` [s] and see it shown.

    While playing, the server refreshes the time box 10 times a second, over typed text.
    """
    pause = page.get_by_role("button", name=GUI_LABELS["pause"], exact=True)
    if pause.count():
        pause.first.click(timeout=MS)
        page.get_by_role("button", name=GUI_LABELS["play"], exact=True).first.wait_for(timeout=MS)
    type_value(page, GUI_LABELS["time"], t, timeout=MS / 1000.0)
    page.get_by_text(f"t = {t:.2f} s", exact=False).first.wait_for(timeout=MS)


def _canvas(page: Any) -> np.ndarray:
    import imageio.v3 as iio

    return iio.imread(io.BytesIO(page.screenshot(clip=CLIP)))[..., :3].astype(np.int16)


def _diff(a: np.ndarray, b: np.ndarray) -> float:
    """Fraction of pixels whose colour differs by more than 40 in some channel."""
    return float(np.mean(np.abs(a - b).max(axis=-1) > 40))


def _settled_canvas(page: Any, *, timeout: float = 60.0) -> np.ndarray:
    """The canvas once three shots 0.5 s apart agree (the scene finished updating: a
    software-rendered frame can take longer than 0.5 s, so two equal shots may straddle an
    update still on its way)."""
    last = _canvas(page)
    deadline = time.monotonic() + timeout
    agreed = 0
    while True:
        page.wait_for_timeout(500)
        now = _canvas(page)
        agreed = agreed + 1 if _diff(now, last) < 0.002 else 0
        if agreed >= 2:
            return now
        last = now
        if time.monotonic() > deadline:
            return now


@pytest.fixture(scope="module")
def tabs(server: tuple[ServerProcess, str], chromium: Any) -> Iterator[dict[str, Any]]:
    srv, link = server
    lecturer = _open(chromium, link)
    lecturer.get_by_text("You are the lecturer", exact=False).first.wait_for(timeout=MS)
    students = [_open(chromium, srv.url) for _ in range(2)]
    yield {"lecturer": lecturer, "students": students, "url": srv.url, "link": link}
    for page in (lecturer, *students):
        page.close()


@pytest.mark.timeout(1800)  # three software-rendered pages on a shared 2-core machine
def test_invariant_students_follow_the_lecturer_and_detach_to_their_own(tabs):
    lecturer, students = tabs["lecturer"], tabs["students"]
    for page in students:
        assert page.get_by_text(LABELS["broadcast"], exact=True).count() == 0
        _pause_at(page, 30.0)
    own = [_settled_canvas(page) for page in students]
    _pause_at(lecturer, 20.0)

    # The Follow toggle appears only once the lecturer broadcasts.
    assert not students[0].get_by_text(LABELS["follow"], exact=True).first.is_visible()
    _checkbox(lecturer, LABELS["broadcast"]).check(force=True, timeout=MS)
    for page in students:
        page.get_by_text(LABELS["follow"], exact=True).first.wait_for(state="visible", timeout=MS)
        _checkbox(page, LABELS["follow"]).check(force=True, timeout=MS)
        page.get_by_text("Following the lecturer", exact=False).first.wait_for(timeout=MS)
        page.get_by_text("t = 20.00 s, view both", exact=False).first.wait_for(timeout=MS)

    # A scenario change on the lecturer reaches the students' pages.
    lecturer.get_by_text(GUI_LABELS["preset"], exact=True).first.wait_for(timeout=MS)
    box = lecturer.get_by_text(GUI_LABELS["preset"], exact=True).first.locator(
        "xpath=ancestor::div[.//input[not(@type='hidden')]][1]"
    )
    box.locator("input:not([type='hidden'])").first.click(timeout=MS)
    lecturer.get_by_role("option", name="dzhanibekov", exact=True).click(timeout=MS)
    lecturer.get_by_text("Ready: dzhanibekov", exact=False).first.wait_for(timeout=MS)
    for page in students:
        page.get_by_text("Following the lecturer: dzhanibekov", exact=False).first.wait_for(
            timeout=MS
        )

    # A time change too; then the followers' scene is the lecturer's.
    _pause_at(lecturer, 7.5)
    for page in students:
        page.get_by_text("dzhanibekov, t = 7.50 s", exact=False).first.wait_for(timeout=MS)
    lect = _settled_canvas(lecturer)
    followed = [_settled_canvas(page) for page in students]
    for i, shot in enumerate(followed):
        same, other = _diff(shot, lect), _diff(own[i], lect)
        assert other > 0.01, f"own and lecturer canvases should differ ({other})"
        # The scene labels are drawn a frame after the objects they follow, so a shot can
        # differ by up to ~3 % of its pixels from the same scene; a tab that did not follow
        # differs as much as its own canvas does (same ~ other).
        assert same < 0.5 * other, (i, same, other)

    # Student 0 detaches: its own scenario and time are back; student 1 still follows.
    _checkbox(students[0], LABELS["follow"]).uncheck(force=True, timeout=MS)
    wait_until(
        lambda: students[0].get_by_text("Following the lecturer", exact=False).count() == 0,
        timeout=60,
        what="student 0 detached",
    )
    students[0].get_by_text("t = 30.00 s", exact=False).first.wait_for(timeout=MS)
    preset = (
        students[0]
        .get_by_text(GUI_LABELS["preset"], exact=True)
        .first.locator("xpath=ancestor::div[.//input[not(@type='hidden')]][1]")
    )
    assert preset.locator("input:not([type='hidden'])").first.input_value() == "seed_torque_free"
    back = _settled_canvas(students[0])
    assert _diff(back, own[0]) < 0.5 * _diff(back, lect), (_diff(back, own[0]), _diff(back, lect))
    assert students[1].get_by_text("Following the lecturer", exact=False).count() >= 1
    students[1].get_by_text("dzhanibekov, t = 7.50 s", exact=False).first.wait_for(timeout=MS)


@pytest.mark.timeout(1800)  # the module's tabs may be opened for this test
def test_invariant_tab_without_the_token_cannot_broadcast(tabs, chromium):
    """A raw client without the token sends the lecturer's Broadcast message: nothing changes.

    (The id of the lecturer's checkbox is in the lecturer's page; suppose it leaked.)
    """
    lecturer, students, url = tabs["lecturer"], tabs["students"], tabs["url"]
    _checkbox(lecturer, LABELS["broadcast"]).check(force=True, timeout=MS)
    page = students[1]
    if page.get_by_text("Following the lecturer", exact=False).count() == 0:
        page.get_by_text(LABELS["follow"], exact=True).first.wait_for(state="visible", timeout=MS)
        _checkbox(page, LABELS["follow"]).check(force=True, timeout=MS)
    page.get_by_text("Following the lecturer", exact=False).first.wait_for(timeout=MS)
    uuid = lecturer.get_by_text(LABELS["broadcast"], exact=True).first.get_attribute("for")

    async def attack() -> list[str]:
        raw = await RawClient(url).connect()
        try:
            await raw.wait_ready(timeout=90)
            labels = list(raw.uuid_of)
            await raw.send({"type": "GuiUpdateMessage", "uuid": uuid, "updates": {"value": False}})
            await asyncio.sleep(2.0)
        finally:
            await raw.close()
        return labels

    # Playwright's sync API runs an event loop in this thread: the raw client gets its own.
    with concurrent.futures.ThreadPoolExecutor(1) as pool:
        labels = pool.submit(asyncio.run, attack()).result(timeout=600)
    assert LABELS["broadcast"] not in labels  # no such control outside the lecturer's tab
    assert _checkbox(lecturer, LABELS["broadcast"]).is_checked()
    page.get_by_text("Following the lecturer", exact=False).first.wait_for(timeout=MS)
    assert page.get_by_text(LABELS["follow"], exact=True).first.is_visible()
    # Nor does a fresh page without the token get the control.
    plain = _open(chromium, url)
    try:
        assert plain.get_by_text(LABELS["broadcast"], exact=True).count() == 0
    finally:
        plain.close()


@pytest.mark.timeout(1800)  # the module's tabs may be opened for this test
def test_invariant_forged_and_replayed_links_are_refused(tabs, chromium):
    url, link = tabs["url"], tabs["link"]
    token = link.rsplit("/", 1)[1]
    forged = token[:-4] + ("AAAA" if not token.endswith("AAAA") else "BBBB")
    for target, reason in ((f"{url}/lecturer/{forged}", "not valid"), (link, "already used")):
        page = _open(chromium, target)
        try:
            page.get_by_text("Lecturer link refused", exact=False).first.wait_for(timeout=MS)
            page.get_by_text(reason, exact=False).first.wait_for(timeout=MS)
            assert page.get_by_text(LABELS["broadcast"], exact=True).count() == 0
        finally:
            page.close()
    # The lecturer is still the lecturer.
    assert _checkbox(tabs["lecturer"], LABELS["broadcast"]).count() == 1

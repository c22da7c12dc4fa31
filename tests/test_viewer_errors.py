"""Every bad-input case of tests/test_errors.py, through the viewer: a visible message, no crash.

Oracle: the exact message the library reports for the case (tests/test_errors.py checks it
through the API and the CLI); here a raw websocket client uploads the same file to a running
server and the tab's status line must show that message, after which the tab still takes a
valid change (the app keeps running).
"""

from __future__ import annotations

import asyncio

import pytest
from attitude_lab.propagation.scenarios.scenario import preset_text
from attitude_lab.viewer.panels.gui import LABELS
from raw_viser_client import RawClient
from test_errors import SCENARIO_CASES


def run(coro):
    return asyncio.run(asyncio.wait_for(coro, 180.0))


@pytest.mark.parametrize("case", list(SCENARIO_CASES))
def test_invariant_upload_of_a_bad_file_shows_the_librarys_message(viewer, case):
    text, expected = SCENARIO_CASES[case]

    async def go() -> None:
        client = await RawClient(viewer.url).connect()
        await client.wait_ready(timeout=60.0)
        name = "case.toml"
        await client.upload(LABELS["upload"], name, text.encode())
        await client.wait_for(lambda: name in client.status, timeout=60, what="the refusal")
        # The message as the page shows it (the status line is markdown, its text escaped).
        assert expected in client.status_shown, client.status
        # Still serving: a valid file loads afterwards.
        await client.upload(LABELS["upload"], "good.toml", preset_text("seed_torque_free").encode())
        await client.wait_for(
            lambda: client.status.startswith("Ready"), timeout=60, what="the valid file"
        )
        await client.close()

    run(go())


# Values typed in the panel: the same rules, named by the control's label.
GUI_CASES = {
    "atol 1e-300": (LABELS["atol"], "1e-300", ">= 1e-100"),
    "torque 1e300": (LABELS["torque"][0], "1e300", "too large"),
    "duration 1e308": (LABELS["duration"], "1e308", "1e308"),
    "step 5e-324": (LABELS["step"], "5e-324", "1e308"),
    "text for a number": (LABELS["duration"], "ten", "number"),
    # issue 19: float() reads these as 100 and 1000; what the box shows is not what was meant
    "full-width digits": (LABELS["duration"], "１００", "not a number in ASCII digits 0-9"),
    "1_000": (LABELS["duration"], "1_000", "not a number in ASCII digits 0-9"),
    "rtol 1e10": (LABELS["rtol"], "1e10", "must be in [1e-100, 0.1]"),
    # a raw client can send any value for a slider; the browser keeps it within the ends
    "rate slider beyond its end": (LABELS["rates"][0], 1e6, "above the control's maximum"),
    "speed below its end": (LABELS["speed"], -5.0, "below the control's minimum 0.1"),
}


@pytest.mark.parametrize("case", list(GUI_CASES))
def test_invariant_bad_value_typed_in_the_panel_is_refused_visibly(viewer, case):
    label, value, rule = GUI_CASES[case]

    async def go() -> None:
        client = await RawClient(viewer.url).connect()
        await client.wait_ready(timeout=60.0)
        before = client.status
        await client.set(label, value)
        await client.wait_for(
            lambda: client.status != before and "Ready" not in client.status,
            timeout=60,
            what="the refusal",
        )
        assert rule in client.status_shown, client.status
        await client.close()

    run(go())


def test_invariant_slider_value_beyond_its_end_never_reaches_the_session(viewer):
    async def go() -> None:
        before_ids = set(viewer.sessions)
        client = await RawClient(viewer.url).connect()
        await client.wait_ready(timeout=60.0)
        session = next(s for cid, s in viewer.sessions.items() if cid not in before_ids)
        omega = session.scenario.omega0_B.copy()
        before = client.status
        await client.set(LABELS["rates"][1], 1e6)
        await client.wait_for(lambda: client.status != before, timeout=60, what="the refusal")
        assert "above the control's maximum" in client.status, client.status
        assert float(session.gui.rates[1].value) <= float(session.gui.rates[1].max)
        assert (session.scenario.omega0_B == omega).all()  # nothing propagated with it
        await client.close()

    run(go())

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
        assert rule in client.status, client.status
        await client.close()

    run(go())

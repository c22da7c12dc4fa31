"""Every input control of the panel has a tooltip (issue 9 sec. 6): viewer/panels/hints.py.

Given at creation through viser's public ``hint=`` argument (issue 18 sec. 1).

Oracle: what a browser tab receives. A raw websocket client (tests/raw_viser_client.py)
connects to a real app and records the GUI messages; every control whose props carry a
``hint`` field (viser's inputs: slider, number, text, dropdown, checkbox, button, upload,
vectors, colours, button groups) must arrive with a non-empty hint. A failure names the
controls still without one: add their labels to ``viewer.panels.hints.HINTS``.
"""

from __future__ import annotations

import asyncio
import re
import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent))

from attitude_lab.viewer.panels.hints import HINTS, hint_for, register_hints  # noqa: E402
from fake_viser_client import FakeGui  # noqa: E402
from raw_viser_client import RawClient  # noqa: E402


@pytest.fixture(scope="module")
def received() -> dict[str, dict]:
    """uuid -> props of every GUI element a freshly connected tab was sent."""
    from attitude_lab.viewer.app import ViewerApp

    app = ViewerApp(port=0)
    app.start()

    async def go() -> dict[str, dict]:
        client = await RawClient(app.url).connect()
        try:
            await client.wait_ready(timeout=120.0)
            await asyncio.sleep(0.5)  # controls a session adds after its first result
            return {uid: dict(props) for uid, props in client.props.items()}
        finally:
            await client.close()

    try:
        return asyncio.run(asyncio.wait_for(go(), 180.0))
    finally:
        app.stop()


def test_invariant_every_input_control_has_a_hint(received):
    controls = {uid: p for uid, p in received.items() if "hint" in p and "label" in p}
    assert len(controls) >= 40, f"expected the whole panel, got {len(controls)} controls"
    missing = sorted(str(p["label"]) for p in controls.values() if not p.get("hint"))
    assert not missing, (
        f"{len(missing)} control(s) without a tooltip; add them to viewer.panels.hints.HINTS: "
        + "; ".join(repr(m) for m in missing)
    )


def test_invariant_a_hint_names_the_unit_of_its_label(received):
    """A label with a unit in brackets ("ωx [deg/s]") has a hint saying the same unit."""
    wrong = []
    for p in received.values():
        label, hint = p.get("label"), p.get("hint")
        if not isinstance(label, str) or not hint:
            continue
        m = re.search(r"\[([^\]]+)\]", label)
        if m and m.group(1) not in hint:
            wrong.append(f"{label!r}: {hint!r}")
    assert not wrong, "hints without their label's unit: " + "; ".join(wrong)


def test_invariant_register_hints_refuses_an_empty_hint_naming_the_label():
    with pytest.raises(ValueError, match="'New control'.*non-empty"):
        register_hints({"New control": "  "})
    assert "New control" not in HINTS


def test_invariant_every_control_gets_its_hint_when_it_is_created():
    """The tooltip is viser's public ``hint=`` argument of ``gui.add_*``, given at creation
    (no props walked afterwards): every input control the panel adds on a recording GUI was
    passed a non-empty ``hint``, the table's for its label."""
    from attitude_lab.viewer.panels.gui import build_gui

    gui = FakeGui()
    build_gui(gui, presets=["torque_free"], methods=["rk45"], preset=None, uplot=lambda g, s: None)
    inputs = {label: h for label, h in gui.by_label.items() if h.kind != "uplot"}
    assert len(inputs) >= 40, f"expected the whole panel, got {len(inputs)} controls"
    missing = sorted(label for label, h in inputs.items() if not getattr(h, "hint", None))
    assert not missing, "controls created without hint=: " + "; ".join(map(repr, missing))
    for label, h in inputs.items():
        table = hint_for(label)
        if table is not None:  # the lessons' and broadcast's hints live beside their labels
            assert h.hint == table, label
    # The play button's two labels share one hint.
    assert hint_for("Pause") == hint_for("Play")
    assert hint_for("Not a known control") is None

"""viewer.server.broadcast: the lecturer's token (claim, forgery, replay), the broadcast's
permissions,
and a follower's state (follow, detach: its own session back).

Oracles: invariants (a token claims the role once; only the lecturer changes what followers
see; a follower shows the lecturer's pose, computed from the lecturer's trajectory, and after
detaching its own, from its own trajectory) and, for the poses, a cross-check against
``viewer.compute.playback.state_at`` on the trajectory they must come from.
"""

from __future__ import annotations

import asyncio
import dataclasses
import logging
import re
import sys
from pathlib import Path

import numpy as np
import pytest
import trimesh
from attitude_lab.propagation.scenarios.scenario import load_scenario
from attitude_lab.viewer.compute.frames import quat_xyzw_to_wxyz
from attitude_lab.viewer.compute.playback import state_at
from attitude_lab.viewer.scene.views import SpacecraftModel
from attitude_lab.viewer.server import broadcast as bc
from attitude_lab.viewer.server.broadcast import (
    LABELS,
    BroadcastFrame,
    BroadcastHub,
    BroadcastRefused,
    presented_token,
)
from attitude_lab.viewer.tab.session import Session
from fake_viser_client import FakeClient, wait_shown

sys.path.insert(0, str(Path(__file__).resolve().parent))
from raw_viser_client import RawClient, http_status  # noqa: E402

BASE = "http://127.0.0.1:8080"


def token_of(link: str) -> str:
    return link.rsplit("/", 1)[1]


# ---- token checks --------------------------------------------------------------------------


def test_invariant_link_holds_a_fresh_random_token():
    a, b = BroadcastHub(), BroadcastHub()
    link = a.link(BASE)
    assert link is not None and link.startswith(BASE + "/lecturer/")
    token = token_of(link)
    assert re.fullmatch(r"[A-Za-z0-9_-]{32}", token)  # token_urlsafe(24)
    assert token != token_of(b.link(BASE) or "")
    with pytest.raises(ValueError, match="token_bytes must be an integer >= 16"):
        BroadcastHub(token_bytes=8)


def test_invariant_presented_token_parsing():
    assert presented_token("/") is None
    assert presented_token(None) is None
    assert presented_token("/lecturer/abc_-9") == "abc_-9"
    assert presented_token("/lecturer/abc/") == "abc"
    assert presented_token("/lecturer/a/b") == ""  # under /lecturer/ but not one token
    assert presented_token("/lecturer/" + "x" * 500) == ""


def test_invariant_claim_once_then_replay_refused(caplog):
    hub = BroadcastHub()
    token = token_of(hub.link(BASE) or "")
    assert hub.claim(7, token) is None
    assert hub.lecturer == 7
    assert hub.link(BASE) is None  # spent: nothing left to claim
    with caplog.at_level(logging.WARNING, logger="attitude_lab.viewer.server.broadcast"):
        why = hub.claim(8, token)
    assert why is not None and "already used" in why
    assert hub.lecturer == 7
    assert token not in why and all(token not in r.getMessage() for r in caplog.records)


def test_invariant_forged_token_refused_with_one_rate_limited_log_line(caplog):
    hub = BroadcastHub()
    token = token_of(hub.link(BASE) or "")
    forged = token[:-1] + ("A" if token[-1] != "A" else "B")  # one character off
    with caplog.at_level(logging.WARNING, logger="attitude_lab.viewer.server.broadcast"):
        reasons = [hub.claim(10 + i, forged) for i in range(50)]
        hub.claim(99, "")
        hub.claim(98, "x" * 10_000)
    assert all(r is not None and "not valid" in r for r in reasons)
    assert hub.lecturer is None and hub.refused == 52
    lines = [r for r in caplog.records if r.name == "attitude_lab.viewer.server.broadcast"]
    assert len(lines) == 1, [r.getMessage() for r in lines]
    assert token not in lines[0].getMessage() and forged not in lines[0].getMessage()
    assert hub.claim(5, token) is None  # the real one still works


def test_invariant_tokens_compared_in_constant_time(monkeypatch):
    calls = []
    real = bc.hmac.compare_digest

    def spy(a, b):
        calls.append((a, b))
        return real(a, b)

    monkeypatch.setattr(bc.hmac, "compare_digest", spy)
    hub = BroadcastHub()
    hub.claim(1, "wrong")
    assert calls, "the token must be compared with hmac.compare_digest"


def test_invariant_lecturer_leaving_issues_a_new_link_old_stays_refused():
    announced = []
    hub = BroadcastHub(announce=lambda: announced.append(True))
    old = token_of(hub.link(BASE) or "")
    assert hub.claim(1, old) is None
    hub.set_broadcast(1, True)
    hub.release(2)  # not the lecturer: nothing changes
    assert hub.lecturer == 1 and hub.broadcasting and not announced
    hub.release(1)
    assert hub.lecturer is None and not hub.broadcasting and announced == [True]
    new = token_of(hub.link(BASE) or "")
    assert new != old
    assert "already used" in (hub.claim(3, old) or "")
    assert hub.claim(4, new) is None


# ---- only the lecturer changes what followers see ----------------------------------------


def test_invariant_only_the_lecturer_broadcasts_or_publishes():
    hub = BroadcastHub()
    with pytest.raises(BroadcastRefused, match="only the lecturer"):
        hub.set_broadcast(1, True)  # nobody claimed yet
    assert hub.claim(1, token_of(hub.link(BASE) or "")) is None
    with pytest.raises(BroadcastRefused, match="only the lecturer"):
        hub.set_broadcast(2, True)
    assert not hub.broadcasting
    frame = BroadcastFrame(
        prepared=None,  # type: ignore[arg-type]
        t=1.0,
        q=(0.0, 0.0, 0.0, 1.0),
        omega_B=(0.0, 0.0, 0.0),
        h_B=(0.0, 0.0, 1.0),
        view="both",
        camera_frame="inertial",
        label="x",
    )
    hub.set_broadcast(1, True)
    assert hub.publish(1, frame) and hub.frame() is frame
    other = dataclasses.replace(frame, t=2.0)
    assert not hub.publish(2, other)
    assert hub.frame() is frame
    hub.set_broadcast(1, False)
    assert hub.frame() is None  # no broadcast: followers have nothing to show


# ---- follow and detach: Sessions on in-process fake clients ------------------------------


@pytest.fixture
def pair():
    seed = load_scenario("seed_torque_free").replace(duration=20.0)
    model = SpacecraftModel(b"", trimesh.creation.box(extents=(1.2, 1.0, 1.4)), "box")
    hub = BroadcastHub()
    token = token_of(hub.link(BASE) or "")
    c1, c2 = FakeClient(), FakeClient()
    c1.client_id, c2.client_id = 1, 2
    lecturer = Session(c1, seed, model=model, broadcast=hub, lecturer_token=token)
    student = Session(c2, seed, model=model, broadcast=hub)
    wait_shown(lecturer)
    wait_shown(student)
    yield hub, lecturer, student, c1.gui.by_label, c2.gui.by_label
    lecturer.close()
    student.close()


def _pose(session):
    return tuple(session.scene.body.wxyz)


def _expected_pose(traj, t):
    q, _, _ = state_at(traj.t, traj.q, traj.omega_B, traj.h_B, t)
    return tuple(quat_xyzw_to_wxyz(np.asarray(q)))


def _broadcast_and_follow(pair) -> None:
    """The lecturer starts broadcasting, the student follows (both through their toggles)."""
    _hub, lecturer, student, lgui, sgui = pair
    lgui[LABELS["broadcast"]].user_sets(True)
    lecturer.tick(0.0)
    student.tick(0.0)
    sgui[LABELS["follow"]].user_sets(True)
    student.tick(0.0)
    assert student.broadcast_link.following


def test_invariant_follow_shows_the_lecturer_and_detach_restores_own(pair):
    hub, lecturer, student, lgui, sgui = pair
    assert hub.lecturer == 1
    assert LABELS["broadcast"] in lgui and LABELS["follow"] not in lgui
    assert LABELS["follow"] in sgui and LABELS["broadcast"] not in sgui
    follow = sgui[LABELS["follow"]]

    # The student's own session: other rates, paused at 3 s.
    student.apply(rates_deg_s=(5.0, 1.0, -2.0))
    wait_shown(student)
    student.set_time(3.0)
    own_traj, own_generation = student.trajectory, student.generation
    own_pose = _pose(student)
    np.testing.assert_allclose(own_pose, _expected_pose(own_traj, 3.0), atol=1e-12)

    lecturer.load_scenario(
        load_scenario("dzhanibekov").replace(duration=20.0), preset="dzhanibekov"
    )
    wait_shown(lecturer)
    lecturer.set_time(7.0)
    student.tick(0.0)
    assert follow.visible is False  # no broadcast yet: no toggle

    lgui[LABELS["broadcast"]].user_sets(True)
    assert hub.broadcasting
    lecturer.tick(0.0)
    student.tick(0.0)
    assert follow.visible is True
    follow.user_sets(True)
    student.tick(0.0)
    assert student.broadcast_link.following and hub.followers == 1
    lect_traj = lecturer.trajectory
    np.testing.assert_allclose(_pose(student), _expected_pose(lect_traj, 7.0), atol=1e-12)
    assert student.broadcast_link._shown is lecturer.prepared  # the lecturer's, not a copy

    # A time change on the lecturer reaches the follower on its next tick.
    lecturer.set_time(12.5)
    student.tick(0.0)
    np.testing.assert_allclose(_pose(student), _expected_pose(lect_traj, 12.5), atol=1e-12)

    # The student edits its own scenario meanwhile: computed, held, not shown.
    student.apply(rates_deg_s=(6.0, 1.0, -2.0))
    student._runner.wait_idle(30.0)
    student.tick(0.0)
    np.testing.assert_allclose(_pose(student), _expected_pose(lect_traj, 12.5), atol=1e-12)
    assert student.trajectory is own_traj and student.generation == own_generation
    assert student.clock.t == pytest.approx(3.0)

    # Detach: the student's own session, with the result computed while following.
    follow.user_sets(False)
    wait_shown(student)
    assert not student.broadcast_link.following and hub.followers == 0
    assert student.trajectory is not own_traj and student.trajectory is not lect_traj
    np.testing.assert_allclose(np.degrees(student.scenario.omega0_B), (6.0, 1.0, -2.0))
    assert student.clock.t == pytest.approx(3.0)
    np.testing.assert_allclose(_pose(student), _expected_pose(student.trajectory, 3.0), atol=1e-12)
    assert sgui[LABELS_RATES[0]].value == pytest.approx(6.0)


LABELS_RATES = ("ωx [deg/s]", "ωy [deg/s]", "ωz [deg/s]")


def test_invariant_broadcast_end_detaches_followers(pair):
    hub, lecturer, student, lgui, sgui = pair
    student.set_time(2.0)
    lecturer.set_time(9.0)
    _broadcast_and_follow(pair)
    lgui[LABELS["broadcast"]].user_sets(False)
    student.tick(0.0)
    assert not student.broadcast_link.following
    assert sgui[LABELS["follow"]].visible is False and sgui[LABELS["follow"]].value is False
    np.testing.assert_allclose(_pose(student), _expected_pose(student.trajectory, 2.0), atol=1e-12)


def test_invariant_lecturer_tab_closing_ends_broadcast(pair):
    hub, lecturer, student, lgui, sgui = pair
    _broadcast_and_follow(pair)
    lecturer.close()
    student.tick(0.0)
    assert not student.broadcast_link.following and hub.lecturer is None
    assert hub.link(BASE) is not None  # a new lecturer link


# ---- the real server: the link's path, forged and replayed links, a forged message -------


def _markdown_texts(client: RawClient) -> list[str]:
    out = []
    for uid in client.markdown:
        props = client.props.get(uid, {})
        out.append(str(props.get("_markdown", props.get("content", ""))))
    return out


@pytest.mark.slow  # ~3-6 s
def test_invariant_server_lecturer_link_forgery_replay_and_foreign_messages(caplog):
    from attitude_lab.viewer.app import ViewerApp

    app = ViewerApp(port=0, lecturer=True)
    app.start()
    link = app.lecturer_link
    assert link is not None
    token = token_of(link)
    host = {"Host": f"127.0.0.1:{app.port}"}

    async def scenario() -> None:
        # The link's path serves viser's page (any token: the claim is on the websocket).
        assert http_status("127.0.0.1", app.port, host, path=f"/lecturer/{token}") == 200
        assert http_status("127.0.0.1", app.port, host, path="/lecturer/a/b") == 404
        lect = await RawClient(link).connect()
        student = await RawClient(app.url).connect()
        await lect.wait_ready(timeout=60)
        await student.wait_ready(timeout=60)
        assert app.broadcast is not None and app.broadcast.lecturer is not None
        lecturer_id = app.broadcast.lecturer
        assert "Broadcast" in lect.uuid_of and "Broadcast" not in student.uuid_of
        # A tab without the token sends the lecturer's Broadcast message: refused.
        await student.send(
            {
                "type": "GuiUpdateMessage",
                "uuid": lect.uuid_of["Broadcast"],
                "updates": {"value": True},
            }
        )
        await asyncio.sleep(1.0)
        assert not app.broadcast.broadcasting
        follow = student.uuid_of["Follow lecturer"]
        assert not student.props[follow].get("visible", True)
        # The lecturer can.
        await lect.set("Broadcast", True)
        await student.wait_for(
            lambda: bool(student.props[follow].get("visible")), what="Follow toggle shown"
        )
        # The same link again (a replay) and a forged one: refused, each told why.
        replay = await RawClient(link).connect()
        forged = await RawClient(f"{app.url}/lecturer/{token[::-1]}").connect()
        await replay.wait_for(
            lambda: any("already used" in m for m in _markdown_texts(replay)), what="replay"
        )
        await forged.wait_for(
            lambda: any("not valid" in m for m in _markdown_texts(forged)), what="forgery"
        )
        assert "Broadcast" not in replay.uuid_of and "Broadcast" not in forged.uuid_of
        assert app.broadcast.lecturer == lecturer_id
        for c in (lect, student, replay, forged):
            await c.close()

    try:
        with caplog.at_level(logging.INFO):
            asyncio.run(scenario())
    finally:
        app.stop()
    assert all(token not in r.getMessage() for r in caplog.records)


def test_invariant_cli_lecturer_flag_reaches_serve(monkeypatch, capsys):
    import types

    from attitude_lab.cli.main import main

    calls = []
    fake = types.ModuleType("attitude_lab.viewer.app")
    fake.PortInUseError = OSError  # type: ignore[attr-defined]
    fake.serve = lambda scenario, **kwargs: calls.append(kwargs)  # type: ignore[attr-defined]
    monkeypatch.setitem(sys.modules, "attitude_lab.viewer.app", fake)
    assert main(["view", "--lecturer", "--port", "9001"]) == 0
    assert main(["view", "--port", "9002"]) == 0
    capsys.readouterr()
    assert calls[0]["lecturer"] is True and calls[0]["port"] == 9001
    assert "lecturer" not in calls[1]  # without the flag: no lecturer mode

"""viewer.server.fastpose against viser's own public setters (the oracle), on a real viser server.

Each fast write must leave the handle in the state the public setter leaves it in and queue
a message equal, field by field, to the one the public setter queues; and it must really
take the fast path with the installed viser (else the classroom loses its speed-up silently).
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import viser
from attitude_lab.viewer.server import fastpose


@pytest.fixture(scope="module")
def server():
    srv = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    yield srv
    srv.stop()


def _capture(api, monkeypatch) -> list:
    sent: list = []
    original = api._queue_scene_message

    def record(message) -> None:
        sent.append(message)
        original(message)

    monkeypatch.setattr(api, "_queue_scene_message", record)
    return sent


def _fields(message) -> dict:
    out = {}
    for f in dataclasses.fields(message):
        value = getattr(message, f.name)
        if isinstance(value, dict):
            value = {k: np.asarray(v).tolist() for k, v in value.items()}
        elif isinstance(value, np.ndarray):
            value = value.tolist()
        out[f.name] = value
    return out


def _pair(server, kind: str, k: int):
    scene = server.scene
    if kind == "frame":
        return [scene.add_frame(f"/fast/{kind}{k}_{i}", show_axes=False) for i in (0, 1)]
    return [
        scene.add_arrows(f"/fast/{kind}{k}_{i}", np.zeros((1, 2, 3), np.float32), (255, 0, 0))
        for i in (0, 1)
    ]


def test_cross_wxyz_and_position_match_the_public_setters(server, monkeypatch):
    public, fast = _pair(server, "frame", 0)
    sent = _capture(server.scene, monkeypatch)
    wxyz = (0.5, 0.5, -0.5, 0.5)
    public.wxyz = wxyz
    fastpose.set_wxyz(fast, wxyz)
    pos = (1.0, -2.0, 0.25)
    public.position = pos
    fastpose.set_position(fast, pos)
    assert len(sent) == 4
    for a, b in ((sent[0], sent[1]), (sent[2], sent[3])):
        assert type(a) is type(b)
        fa, fb = _fields(a), _fields(b)
        assert fa.pop("name") == public.name and fb.pop("name") == fast.name
        assert fa == fb
    np.testing.assert_array_equal(fast.wxyz, public.wxyz)
    np.testing.assert_array_equal(fast.position, public.position)


def test_cross_line_points_match_the_public_setter(server, monkeypatch):
    public, fast = _pair(server, "arrows", 1)
    sent = _capture(server.scene, monkeypatch)
    pts = np.array([[[0.0, 0.0, 0.0], [0.1, -0.2, 0.3]]], np.float32)
    public.points = pts.copy()
    fastpose.set_prop(fast, "points", pts.copy())
    assert len(sent) == 2
    fa, fb = _fields(sent[0]), _fields(sent[1])
    assert fa.pop("name") == public.name and fb.pop("name") == fast.name
    assert fa == fb
    np.testing.assert_array_equal(fast.points, public.points)
    assert fast.points.dtype == public.points.dtype


def test_invariant_the_fast_path_is_taken_with_this_viser(server, monkeypatch):
    (node,) = [server.scene.add_frame("/fast/probe", show_axes=False)]

    def refuse(self, name, value):  # the public setter must not be reached
        raise AssertionError(f"public setter used for {name}")

    monkeypatch.setattr(type(node), "__setattr__", refuse)
    fastpose.set_wxyz(node, (0.0, 1.0, 0.0, 0.0))
    fastpose.set_position(node, (0.0, 0.0, 1.0))
    np.testing.assert_array_equal(node.wxyz, [0.0, 1.0, 0.0, 0.0])
    np.testing.assert_array_equal(node.position, [0.0, 0.0, 1.0])


def test_invariant_a_removed_handle_is_left_alone(server, monkeypatch):
    node = server.scene.add_frame("/fast/gone", show_axes=False)
    node.remove()
    sent = _capture(server.scene, monkeypatch)
    fastpose.set_wxyz(node, (1.0, 0.0, 0.0, 0.0))
    fastpose.set_position(node, (1.0, 0.0, 0.0))
    assert sent == []


def test_invariant_falls_back_to_the_public_setter_without_viser_internals():
    class Plain:
        wxyz = position = points = None

    h = Plain()
    fastpose.set_wxyz(h, (1.0, 0.0, 0.0, 0.0))
    fastpose.set_position(h, (1.0, 2.0, 3.0))
    fastpose.set_prop(h, "points", np.zeros((1, 2, 3), np.float32))
    assert h.wxyz == (1.0, 0.0, 0.0, 0.0) and h.position == (1.0, 2.0, 3.0)
    assert h.points.shape == (1, 2, 3)


def test_cross_plot_data_and_series_match_the_public_setters(server, monkeypatch):
    # The per-second plot refresh of viewer.tab.session: data from with_cursor, series styles.
    from attitude_lab.viewer.compute.plots import PLOTS, with_cursor
    from attitude_lab.viewer.panels.plots import add_plot, plot_series_styles

    spec = PLOTS[0]
    public, fast = add_plot(server.gui, spec), add_plot(server.gui, spec)
    sent: list = []
    original = server.gui._websock_interface.queue_message

    def record(message) -> None:
        sent.append(message)
        original(message)

    monkeypatch.setattr(server.gui._websock_interface, "queue_message", record)
    x = np.linspace(0.0, 10.0, 50)
    data = with_cursor(x, [np.sin(x), np.cos(x), x], 3.3)
    series = plot_series_styles(("a = 1", "b = 2", "c = 3"), "now: t = 3.30 s", width=2.0)
    public.series = series
    fastpose.set_prop(fast, "series", series)
    public.data = data
    fastpose.set_prop(fast, "data", tuple(a.copy() for a in data))
    assert [type(m).__name__ for m in sent] == ["GuiUpdateMessage"] * 4
    for a, b in ((sent[0], sent[1]), (sent[2], sent[3])):
        ua, ub = a.updates, b.updates
        assert ua.keys() == ub.keys()
        for key in ua:
            va, vb = ua[key], ub[key]
            if key == "data":
                assert [v.dtype for v in va] == [v.dtype for v in vb]
                for u, w in zip(va, vb, strict=True):
                    np.testing.assert_array_equal(u, w)
            else:
                assert va == vb
    assert fast.series == public.series
    for u, w in zip(fast.data, public.data, strict=True):
        np.testing.assert_array_equal(u, w)


def test_invariant_a_closed_tab_is_not_ticked(viewer):
    """A tab whose websocket closed, before the app's disconnect callback closes its session,
    gets no pose writes (viser warned "Queued a SetOrientationMessage on a closed
    connection" for each such write); while open it does."""
    import asyncio
    import time
    import warnings

    from raw_viser_client import RawClient

    async def go() -> None:
        client = await RawClient(viewer.url).connect()
        await client.wait_ready(timeout=60.0)
        session = next(iter(viewer.sessions.values()))
        assert not fastpose.connection_closed(session.client)
        session.set_playing(True)
        await _until_sent(session)
        before = session.pose_updates
        session.tick(time.perf_counter() + 0.5)
        assert session.pose_updates > before  # an open tab is posed
        buffer = session.client._websock_connection.get_message_buffer()
        buffer.done = True  # as viser marks it when the socket closes
        try:
            assert fastpose.connection_closed(session.client)
            with warnings.catch_warnings():
                warnings.simplefilter("error")  # a write to the closed buffer would raise
                before = session.pose_updates
                session.tick(time.perf_counter() + 1.0)
            assert session.pose_updates == before
        finally:
            buffer.done = False
        await client.close()

    asyncio.run(go())


async def _until_sent(session, timeout: float = 10.0) -> None:
    """Wait until viser's event loop has taken every message queued for the tab."""
    import asyncio
    import time

    deadline = time.monotonic() + timeout
    while fastpose.frame_pending(session.client):
        assert time.monotonic() < deadline, "the tab's messages were never taken"
        await asyncio.sleep(0.005)


def test_invariant_a_tab_is_not_posed_while_its_last_frame_is_unsent(viewer):
    """While a tab's buffer holds a message the event loop has not taken, the loop skips
    the tab's frame (counted in ``held_frames``) instead of queueing one more; the clock
    runs on, and the frames resume once the buffer is drained. Viser's own cursor is the
    oracle of "taken": an open ``atomic()`` block keeps the event loop from taking anything."""
    import asyncio
    import time

    from raw_viser_client import RawClient

    async def go() -> None:
        client = await RawClient(viewer.url).connect()
        await client.wait_ready(timeout=60.0)
        session = next(iter(viewer.sessions.values()))
        session.set_playing(True)
        await _until_sent(session)
        assert not fastpose.frame_pending(session.client)
        buffer = session.client._websock_connection.get_message_buffer()
        buffer.atomic_start()  # the event loop takes nothing until atomic_end
        try:
            session.gui.status.content = f"held {time.perf_counter()}"  # one unsent message
            assert fastpose.frame_pending(session.client)
            poses, held, t0 = session.pose_updates, session.held_frames, session.clock.t
            await asyncio.sleep(0.3)  # about 12 loop rounds
            assert session.pose_updates == poses
            assert session.held_frames > held
            assert session.clock.t > t0  # playback time still advances
        finally:
            buffer.atomic_end()
        await _until_sent(session)
        poses = client.poses
        await asyncio.sleep(0.3)
        assert client.poses > poses  # frames reach the page again
        await client.close()

    asyncio.run(go())


def test_invariant_frame_pending_is_false_without_viser_internals():
    class Bare:
        client_id = 0

    assert fastpose.frame_pending(Bare()) is False

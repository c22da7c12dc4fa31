"""Issue 19.4 and 19.6, and the malformed-frame log: what one tab, one address, one message may
cost the server (viewer/server/ratelimit.py, security.ws_max_bytes), probed with raw clients.

Oracles: the limits themselves (invariants): the documented rate, burst and disconnect time,
the tab cap, the websocket max_size just above the largest legitimate message; and, across
implementations, an incompressible PNG encoded by another library (imageio) for the render
reply bound.
"""

from __future__ import annotations

import asyncio
import io
import time

import imageio.v3 as iio
import msgspec
import numpy as np
import pytest
import websockets
from attitude_lab.viewer.app import ViewerApp
from attitude_lab.viewer.panels.gui import LABELS
from attitude_lab.viewer.server import ratelimit
from attitude_lab.viewer.server.security import (
    DEFAULT_MAX_RENDER,
    RENDER_SIZE_TOLERANCE,
    UPLOAD_PART_BYTES,
    RenderRefused,
    render,
    render_reply_bytes,
    ws_max_bytes,
)
from bounds import FLOOD_CLOSED_S, FLOOD_OTHER_TAB_POSES_PER_S
from raw_viser_client import RawClient, http_status, upgrade_headers
from server_process import ServerProcess

SPEED = LABELS["speed"]
#: Resident memory the server may gain while refusing oversized messages [MiB]: far below the
#: 40 MB message refused (viser's own cap, 50 MiB, buffered it whole), above the noise of a
#: server that also animates two tabs.
OVERSIZE_RSS_GROWTH_MB = 25.0

pytestmark = pytest.mark.slow


def run(coro):
    return asyncio.run(asyncio.wait_for(coro, 240.0))


def _value_update(uuid: str, value: float) -> bytes:
    return msgspec.msgpack.encode(
        {"type": "GuiUpdateMessage", "uuid": uuid, "updates": {"value": value}}
    )


async def _flood(client: RawClient, uuid: str, *, rate: float, seconds: float) -> int:
    """Send value updates of control ``uuid`` at ``rate`` per second for ``seconds`` (or until
    the server closes the connection); the number sent."""
    sent = 0
    start = time.perf_counter()
    try:
        while (now := time.perf_counter()) - start < seconds and not client.closed.is_set():
            due = int((now - start) * rate)
            while sent < due:
                await client.ws.send(_value_update(uuid, 1.0 + (sent % 5) * 0.25))
                sent += 1
            await asyncio.sleep(0.002)
    except websockets.ConnectionClosed:
        pass
    return sent


def test_invariant_a_flooding_tab_keeps_other_tabs_animated_and_is_closed():
    """One tab sends 5 000 value updates/s: another tab keeps its poses; the flooder is closed
    (1008) once it has been over its budget for FLOOD_DISCONNECT_S, with one log line; then
    Ctrl-C stops the server cleanly (status 0, no watchdog, no leaked semaphore)."""
    server = ServerProcess()
    try:

        async def go() -> tuple[float, float | None, int, str]:
            watcher = await RawClient(server.url).connect()
            await watcher.wait_ready(timeout=120.0)
            flooder = await RawClient(server.url).connect()
            await flooder.wait_ready(timeout=120.0)
            uid = flooder.uuid_of[SPEED]
            poses0, t0 = watcher.poses, time.perf_counter()
            task = asyncio.create_task(_flood(flooder, uid, rate=5000.0, seconds=FLOOD_CLOSED_S))
            await flooder.closed.wait()
            closed_after = time.perf_counter() - t0
            sent = await task
            rate = (watcher.poses - poses0) / closed_after
            reason = f"{flooder.ws.close_code} {flooder.ws.close_reason}"
            assert not watcher.closed.is_set()
            await watcher.close()
            return rate, closed_after, sent, reason

        rate, closed_after, sent, reason = run(go())
    finally:
        status, _, err, _ = server.stop(timeout=60.0)
    # Issue 19 (low): after a flood, Ctrl-C hit the shutdown watchdog with a leaked semaphore.
    assert status == 0, err[-2000:]
    assert "took longer than" not in err and "leaked semaphore" not in err, err[-2000:]
    assert closed_after < FLOOD_CLOSED_S, f"the flooder was not closed ({sent} messages sent)"
    assert closed_after >= ratelimit.FLOOD_DISCONNECT_S
    assert reason.startswith("1008 too many messages"), reason
    assert rate >= FLOOD_OTHER_TAB_POSES_PER_S, f"{rate:.1f} poses/s while {sent} were sent"
    lines = [line for line in err.splitlines() if "closed a connection from" in line]
    assert len(lines) == 1, err[-2000:]
    assert "Traceback" not in err


def test_invariant_coalesced_value_updates_end_at_the_last_value(viewer):
    """A burst of 3 000 value updates of one slider: the tab's control ends at the last value
    sent, and its callback runs for far fewer of them (the pending ones are coalesced)."""

    async def go() -> tuple[int, float, int]:
        before = set(viewer.sessions)
        client = await RawClient(viewer.url).connect()
        await client.wait_ready(timeout=60.0)
        session = next(s for cid, s in viewer.sessions.items() if cid not in before)
        handle = session.gui.speed
        calls = [0]
        handle.on_update(lambda _event: calls.__setitem__(0, calls[0] + 1))
        uid = client.uuid_of[SPEED]
        count = 3000
        for i in range(count):
            await client.ws.send(_value_update(uid, 1.0 + (i % 7) * 0.25))
        last = 2.0
        await client.ws.send(_value_update(uid, last))
        deadline = time.monotonic() + 30.0
        while handle.value != last and time.monotonic() < deadline:
            await asyncio.sleep(0.05)
        await asyncio.sleep(1.0)  # anything still pending would arrive meanwhile
        value = float(handle.value)
        await client.close()
        return calls[0], value, count + 1

    calls, value, sent = run(go())
    assert value == 2.0
    # at most the burst, plus the sustained rate for the seconds the burst took to arrive
    assert calls < sent / 2, f"{calls} callbacks for {sent} updates"


def test_invariant_tabs_per_address_are_capped_and_the_refusal_says_why():
    """``max_tabs_per_address=2``: a third tab's page and websocket get 429 with the reason;
    once a tab closes, a new one connects."""
    app = ViewerApp(port=0, max_tabs_per_address=2, compute_processes=False)
    app.start()
    try:
        host = f"127.0.0.1:{app.port}"

        async def go() -> tuple[int, int, int, str]:
            a = await RawClient(app.url).connect()
            b = await RawClient(app.url).connect()
            await a.wait_ready(timeout=60.0)
            await b.wait_ready(timeout=60.0)
            upgrade = http_status("127.0.0.1", app.port, upgrade_headers(host, None))
            page = http_status("127.0.0.1", app.port, {"Host": host})
            with pytest.raises(websockets.InvalidStatus) as refused:
                await RawClient(app.url).connect(timeout=10.0)
            body = refused.value.response.body.decode()
            await a.close()
            deadline = time.monotonic() + 10.0
            while app.tab_cap.open_tabs("127.0.0.1") > 1 and time.monotonic() < deadline:
                await asyncio.sleep(0.05)
            c = await RawClient(app.url).connect()
            await c.wait_ready(timeout=60.0)
            after = http_status("127.0.0.1", app.port, {"Host": host})
            await b.close()
            await c.close()
            return upgrade, page, after, body

        upgrade, page, after, body = run(go())
    finally:
        app.stop()
    assert (upgrade, page) == (429, 429)
    assert "2 tabs open" in body and "--max-tabs-per-address" in body
    assert after == 429  # the third tab took the freed place


def test_invariant_the_tab_cap_is_a_whole_number():
    for bad in (0, -1, 1.5, True, "3"):
        with pytest.raises(ValueError, match="--max-tabs-per-address"):
            ratelimit.TabCap(bad)  # type: ignore[arg-type]


def test_invariant_a_message_over_max_size_closes_the_connection_unbuffered():
    """A message one byte over the websocket max_size (and one of 40 MB, which viser's own cap
    let through) closes the connection with 1009 before the server buffers it."""
    server = ServerProcess()
    limit = ws_max_bytes()
    try:

        async def oversized(size: int) -> int | None:
            client = await RawClient(server.url).connect()
            await client.wait_ready(timeout=120.0)
            part = msgspec.msgpack.encode(
                {
                    "type": "FileTransferPart",
                    "source_component_uuid": client.uuid_of[LABELS["upload"]],
                    "transfer_uuid": "no-such-transfer",
                    "part_index": 0,
                    "content": b"",
                }
            )
            assert part.endswith(b"\xc4\x00")  # content: msgpack bin of 0 bytes, last
            head = part[:-2]
            n = size - len(head) - 5
            frame = head + b"\xc6" + n.to_bytes(4, "big") + b"\0" * n
            assert len(frame) == size
            sending = asyncio.create_task(client.ws.send(frame))
            await asyncio.wait_for(client.closed.wait(), 30.0)  # the server closed it
            await asyncio.gather(sending, return_exceptions=True)
            return client.ws.close_code

        async def go() -> list[int | None]:
            return [await oversized(limit + 1), await oversized(40_000_000)]

        rss0 = server.rss_mb()
        codes = run(go())
        growth = server.rss_mb() - rss0
    finally:
        _, _, err, _ = server.stop()
    assert codes == [1009, 1009]
    assert "Traceback" not in err
    assert growth < OVERSIZE_RSS_GROWTH_MB, f"{growth:.0f} MiB"


def test_invariant_malformed_frames_log_one_line_without_traceback():
    """300 malformed frames (not msgpack, a text frame) on two connections: dropped, the
    connections stay open, one log line per address and 10 s, no traceback."""
    server = ServerProcess()
    try:

        async def go() -> bool:
            clients = [await RawClient(server.url).connect() for _ in range(2)]
            await clients[0].wait_ready(timeout=120.0)
            for client in clients:
                for i in range(150):
                    await client.ws.send(b"\xc1garbage" if i % 10 else "text frame")
                    await asyncio.sleep(0.002)
            await asyncio.sleep(0.5)
            still_open = not any(c.closed.is_set() for c in clients)
            for client in clients:
                await client.close()
            return still_open

        still_open = run(go())
    finally:
        _, _, err, _ = server.stop()
    assert still_open
    lines = [line for line in err.splitlines() if "malformed frame" in line]
    assert len(lines) == 1, err[-3000:]
    assert "Traceback" not in err


def test_cross_the_size_cap_admits_an_incompressible_png_render():
    """The largest render reply allowed (the render check's tolerance over the default
    screenshot size), as noise that no PNG encoder can compress, fits under the bound and the
    websocket max_size; the max_size is far below viser's 50 MiB."""
    width, height = DEFAULT_MAX_RENDER
    w, h = round(width * RENDER_SIZE_TOLERANCE), round(height * RENDER_SIZE_TOLERANCE)
    noise = np.random.default_rng(19).integers(0, 256, size=(h, w, 4), dtype=np.uint8)
    buf = io.BytesIO()
    iio.imwrite(buf, noise, extension=".png")
    size = len(buf.getvalue())
    assert size <= render_reply_bytes(width, height) < ws_max_bytes()
    assert ws_max_bytes() > UPLOAD_PART_BYTES
    assert ws_max_bytes() < 50 * 2**20 / 4


def test_invariant_a_render_larger_than_the_cap_is_sized_for_is_refused_before_asking(viewer):
    """The websocket max_size is sized for the app's largest render: a larger one is refused
    with the reason before the tab is asked (its reply could be cut off by the cap)."""

    async def go() -> None:
        before = set(viewer.sessions)
        client = await RawClient(viewer.url).connect()
        await client.wait_ready(timeout=60.0)
        session = next(s for cid, s in viewer.sessions.items() if cid not in before)
        width, height = viewer.max_render
        with pytest.raises(RenderRefused, match=r"larger than this server's largest"):
            await asyncio.to_thread(
                render, session.client, height=height, width=width + 1, timeout=5.0
            )
        await client.close()

    run(go())

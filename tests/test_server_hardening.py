"""Issue 12 (1, 2, 4) and 7.1's refusals, probed with raw websocket clients (no browser).

Oracles: the rules themselves (invariants): a value outside the offered options never loads
anything; foreign Origin/Host get 403; a refused value is logged once; a message lists at most
20 problems; over-budget changes leave the last valid state.
"""

from __future__ import annotations

import ast
import asyncio
import errno
import io
import logging
import os
import socket
import struct
import threading
import time
import zlib
from collections.abc import Callable
from pathlib import Path

import imageio.v3 as iio
import numpy as np
import pytest
import trimesh
import websockets
from attitude_lab.propagation.scenarios.scenario import load_scenario
from attitude_lab.viewer import app as app_module
from attitude_lab.viewer.app import PortInUseError, PortPermissionError, ViewerApp, check_port_free
from attitude_lab.viewer.compute.budget import (
    COMPUTE_BUDGET_S,
    BudgetExceeded,
    MemoryLedger,
    admit_compute,
)
from attitude_lab.viewer.panels.gui import LABELS
from attitude_lab.viewer.scene.views import SpacecraftModel
from attitude_lab.viewer.server.security import (
    UPLOAD_MAX_BYTES,
    OriginPolicy,
    RenderRefused,
    bounded_problems,
    image_size,
)
from attitude_lab.viewer.tab.session import Session
from fake_viser_client import FakeClient
from raw_viser_client import RawClient, http_status, upgrade_headers

SPEED = LABELS["speed"]
PRESET = LABELS["preset"]
UPLOAD = LABELS["upload"]


def run(coro):
    return asyncio.run(asyncio.wait_for(coro, 120.0))


async def _ready_client(app: ViewerApp, **kwargs) -> tuple[RawClient, Session]:
    before = set(app.sessions)
    client = await RawClient(app.url, **kwargs).connect()
    await client.wait_ready(timeout=60.0)
    session = next(s for cid, s in app.sessions.items() if cid not in before)
    return client, session


def _warnings(caplog, text: str) -> list[str]:
    return [r.getMessage() for r in caplog.records if text in r.getMessage()]


# ---- 12.2: Origin and Host -------------------------------------------------------------------


def test_invariant_foreign_origin_refused_403(viewer):
    own = f"127.0.0.1:{viewer.port}"
    assert (
        http_status("127.0.0.1", viewer.port, upgrade_headers(own, "http://evil.example.com"))
        == 403
    )
    assert http_status("127.0.0.1", viewer.port, upgrade_headers(own, "null")) == 403
    # Same host, another port (another local web app) is another origin.
    assert http_status("127.0.0.1", viewer.port, upgrade_headers(own, "http://127.0.0.1:1")) == 403

    async def connect_foreign() -> None:
        await RawClient(viewer.url, origin="http://evil.example.com").connect(timeout=10.0)

    with pytest.raises(websockets.InvalidStatus) as info:
        run(connect_foreign())
    assert info.value.response.status_code == 403


def test_invariant_foreign_host_refused_403(viewer):
    port = viewer.port
    # DNS rebinding: a foreign name resolving to 127.0.0.1, page and websocket on that name.
    assert http_status("127.0.0.1", port, {"Host": f"attacker.example:{port}"}) == 403
    rebound = upgrade_headers(f"attacker.example:{port}", f"http://attacker.example:{port}")
    assert http_status("127.0.0.1", port, rebound) == 403
    assert http_status("127.0.0.1", port, {}) == 403  # no Host at all
    assert http_status("127.0.0.1", port, {"Host": f"127.0.0.1:{port + 1}"}) == 403


def test_invariant_own_address_and_loopback_aliases_accepted(viewer):
    port = viewer.port
    for name in ("127.0.0.1", "localhost", "[::1]"):
        assert http_status("127.0.0.1", port, {"Host": f"{name}:{port}"}) == 200, name
    own = f"localhost:{port}"
    assert http_status("127.0.0.1", port, upgrade_headers(own, f"http://{own}")) == 101
    assert http_status("127.0.0.1", port, upgrade_headers(own, None)) == 101  # no Origin


def test_invariant_missing_origin_gets_a_session(viewer):
    async def go() -> None:
        client, _session = await _ready_client(viewer)  # RawClient sends no Origin by default
        await client.close()

    run(go())


def test_invariant_refusal_is_one_log_line(viewer, caplog):
    caplog.set_level(logging.INFO)
    port = viewer.port
    for _ in range(5):
        assert http_status("127.0.0.1", port, {"Host": f"flood.example:{port}"}) == 403
    assert len(_warnings(caplog, "flood.example")) == 1  # rate-limited


def test_invariant_origin_policy_rules():
    p = OriginPolicy("127.0.0.1", 8080, ("https://lab.example.org",))
    assert p.host_problem("lab.example.org") is None  # a proxy named with --allow-origin
    assert p.origin_problem("https://lab.example.org", "lab.example.org") is None
    assert p.origin_problem("https://lab.example.org.evil.com", "127.0.0.1:8080") is not None
    assert p.origin_problem(None, "127.0.0.1:8080") is None  # non-browser client
    wide = OriginPolicy("0.0.0.0", 8080)
    assert wide.host_problem("192.168.1.20:8080") is None  # an IP literal cannot be rebound
    assert wide.host_problem("evil.example:8080") is not None
    # A page on another machine's address is not this server's page.
    assert wide.origin_problem("http://192.168.1.99:8080", "192.168.1.20:8080") is not None
    with pytest.raises(ValueError, match="--allow-origin"):
        OriginPolicy("127.0.0.1", 8080, ("lab.example.org/path",))


# ---- 12.1: presets are names from the list, never paths ---------------------------------------


def test_invariant_preset_outside_options_never_loads(viewer, caplog, tmp_path):
    caplog.set_level(logging.INFO)
    valid_file = tmp_path / "stolen.toml"
    valid_file.write_text(load_scenario("dzhanibekov").to_toml())

    async def go() -> None:
        client, session = await _ready_client(viewer)
        before = session.scenario
        for value in (str(valid_file), "/etc/passwd", "../../etc/hosts", "/dev/zero"):
            for _ in range(3):
                await client.set(PRESET, value)
            await client.wait_for(lambda v=value: repr(v)[:30] in client.status, what=value)
            assert "not one of the offered options" in client.status
        await asyncio.sleep(0.3)
        assert session.scenario is before and session.scenario.source == before.source
        assert "passwd" not in session.scenario.source
        await client.close()

    run(go())
    lines = _warnings(caplog, "refused a value for 'Preset'")
    assert len(lines) == 1  # 12 refusals, one log line (the rest counted)


def test_invariant_session_never_opens_a_chosen_path(tmp_path):
    # Below the message guard: the session loads only names it offered. A FIFO would block
    # the callback thread forever if anything opened it.
    fifo = tmp_path / "fifo.toml"
    os.mkfifo(fifo)
    client = FakeClient()
    session = Session(
        client,
        load_scenario("seed_torque_free"),
        model=SpacecraftModel(b"", trimesh.creation.box(), "box"),
    )
    handle = client.gui.by_label[PRESET]
    handle.value = str(fifo)
    worker = threading.Thread(target=session._on_preset, daemon=True)
    worker.start()
    worker.join(5.0)
    alive = worker.is_alive()
    session.close()
    if alive:  # unblock it before failing
        with open(fifo, "wb"):
            pass
    assert not alive


def test_invariant_only_values_change(viewer):
    async def go() -> None:
        client, session = await _ready_client(viewer)
        options = tuple(session.gui.preset.options)
        await client.set(PRESET, ["/etc/passwd"], key="options")
        await client.wait_for(lambda: "only a control's value" in client.status, what="refusal")
        assert tuple(session.gui.preset.options) == options
        await client.close()

    run(go())


# ---- 12.4: bounded messages, a bad value refused once -----------------------------------------


def test_invariant_nan_speed_refused_once_never_reaches_loop(viewer, caplog):
    caplog.set_level(logging.INFO)

    async def go() -> None:
        client, session = await _ready_client(viewer)
        speed = session.clock.speed
        for _ in range(40):
            await client.set(SPEED, float("nan"))
        await client.wait_for(lambda: "not a finite number" in client.status, what="refusal")
        poses = client.poses
        await asyncio.sleep(0.5)
        assert session.clock.speed == speed and np.isfinite(session.gui.speed.value)
        assert client.poses > poses  # the loop keeps animating this tab
        await client.close()

    run(go())
    assert len(_warnings(caplog, "refused a value for 'Speed")) == 1
    assert not [r for r in caplog.records if r.levelno >= logging.ERROR]


def test_invariant_refusal_lists_at_most_20_problems():
    out = bounded_problems([f"unknown key k{i}" for i in range(842)])
    assert len(out) == 21 and out[-1] == "... and 822 more problems"
    assert bounded_problems(["a", "b"]) == ["a", "b"]


def test_invariant_upload_with_many_unknown_keys_bounded(viewer):
    base = load_scenario("seed_torque_free").to_toml()
    junk = "".join(f"junk_{i} = 1\n" for i in range(20000))
    text = junk + base
    assert len(text) < UPLOAD_MAX_BYTES

    async def go() -> None:
        client, _session = await _ready_client(viewer)
        await client.upload(UPLOAD, "junk.toml", text.encode())
        await client.wait_for(lambda: "junk.toml" in client.status, timeout=60, what="refusal")
        assert "more problem" in client.status
        assert len(client.status) < 6000
        await client.close()

    run(go())


def test_invariant_upload_size_capped_before_buffering(viewer):
    async def go() -> None:
        client, session = await _ready_client(viewer)
        await client.upload(UPLOAD, "big.toml", b"x" * (UPLOAD_MAX_BYTES + 1))
        await client.wait_for(lambda: "at most 1000000 bytes" in client.status, what="cap")
        # A client that declares a small file and sends a big one is cut off too.
        await client.upload(UPLOAD, "liar.toml", b"y" * (3 * UPLOAD_MAX_BYTES), declared_size=10)
        await client.wait_for(lambda: "add up to more" in client.status, what="liar")
        assert not session.client.gui._current_file_upload_states  # nothing kept buffered
        # A small valid file loads.
        good = load_scenario("dzhanibekov").to_toml().encode()
        await client.upload(UPLOAD, "mine.toml", good)
        await client.wait_for(lambda: "Ready: mine.toml" in client.status, what="upload")
        await client.close()

    run(go())


# ---- 7.1: work budget -------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("label", "value", "advice"),
    [
        # a typed duration: a slider beyond its end is refused before any budget (issue 19)
        (LABELS["duration"], "1.9e5", "shorten the duration"),
        (LABELS["torque"][0], "1e12", "lower the rates or the torque"),
    ],
)
def test_invariant_over_budget_refused_last_state_kept(viewer, label, value, advice):
    async def go() -> None:
        client, session = await _ready_client(viewer)
        before, generation = session.scenario, session.generation
        await client.set(label, value)
        await client.wait_for(lambda: "Refused" in client.status, what="refusal")
        assert advice in client.status and f"limit of {COMPUTE_BUDGET_S:g} s" in client.status
        await asyncio.sleep(0.3)
        assert session.scenario is before and session.generation == generation
        await client.close()

    run(go())


def test_invariant_budget_rules():
    s = load_scenario("seed_torque_free")
    admit_compute(s)  # the default case is well within budget
    with pytest.raises(BudgetExceeded, match="output samples"):
        admit_compute(s.replace(step=s.duration / 1e6))
    ledger = MemoryLedger(server_budget=100, tab_budget=80)
    ledger.reserve(1, "held", 60)
    with pytest.raises(BudgetExceeded, match="memory budget"):
        ledger.reserve(2, "compute", 50)
    with pytest.raises(BudgetExceeded, match="per tab"):
        ledger.reserve(2, "compute", 90)
    ledger.drop(1)
    ledger.reserve(2, "compute", 50)
    assert ledger.total == 50


# ---- 12.5: port 80 as non-root ----------------------------------------------------------------


def test_invariant_privileged_port_reported_as_permission(monkeypatch):
    class Denied(socket.socket):
        def bind(self, address):
            raise PermissionError(errno.EACCES, "Permission denied")

    monkeypatch.setattr(app_module.socket, "socket", Denied)
    with pytest.raises(PortPermissionError, match="permission denied for port 80") as info:
        check_port_free("127.0.0.1", 80)
    assert "in use" not in str(info.value) and not isinstance(info.value, PortInUseError)


def test_invariant_busy_port_still_reported_as_in_use():
    with socket.socket() as busy:
        busy.bind(("127.0.0.1", 0))
        busy.listen()
        with pytest.raises(PortInUseError, match="already in use"):
            check_port_free("127.0.0.1", busy.getsockname()[1])


# ---- 19.7: a client cannot open viser's public share tunnel ----------------------------------


def test_invariant_share_request_refused_without_share_option(viewer, capfd, caplog, monkeypatch):
    """Oracle: viser's own share path, which prints "Share URL requested!", creates the
    tunnel (``ViserServer._share_tunnel``) and resolves viser's share host."""
    looked_up: list[str] = []
    real_getaddrinfo = socket.getaddrinfo

    def spy(host, *args, **kwargs):
        looked_up.append(str(host))
        return real_getaddrinfo(host, *args, **kwargs)

    monkeypatch.setattr(socket, "getaddrinfo", spy)
    caplog.set_level(logging.WARNING)

    async def go() -> None:
        client, session = await _ready_client(viewer)
        await client.send({"type": "ShareUrlRequest"})
        await client.send({"type": "ShareUrlDisconnect"})
        await client.send({"type": "ShareUrlRequest"})
        # The tab keeps working: a value sent after them applies, the animation goes on.
        await client.set(SPEED, 2.0)
        await client.wait_for(lambda: session.clock.speed == 2.0, what="speed applied")
        poses = client.poses
        await asyncio.sleep(1.0)  # viser's thread pool would have run the request by now
        assert client.poses > poses
        assert not client.closed.is_set()
        await client.close()

    run(go())
    out, err = capfd.readouterr()
    assert "Share URL requested" not in out + err
    assert viewer.server._share_tunnel is None
    assert not [h for h in looked_up if "viser.studio" in h]
    assert len(_warnings(caplog, "refused ShareUrlRequest: sharing is off")) == 1  # rate-limited


def test_invariant_share_option_opens_the_tunnel_through_viser(monkeypatch):
    """With ``share=True`` (``attitude view --share``) the server asks viser's public
    ``request_share_url`` at start, and a client's request reaches it (here recorded, not
    sent to the internet)."""
    import viser

    calls: list[str] = []
    monkeypatch.setattr(
        viser.ViserServer, "request_share_url", lambda self, verbose=True: calls.append("x")
    )
    app = ViewerApp(port=0, share=True, compute_processes=False)
    app.start()
    try:

        async def go() -> None:
            client, _session = await _ready_client(app)
            before = len(calls)
            await client.send({"type": "ShareUrlRequest"})
            await client.wait_for(lambda: len(calls) > before, what="share request passed on")
            await client.close()

        run(go())
        assert len(calls) >= 2  # the operator's at start, the client's
    finally:
        app.stop()


# ---- 19.5: a forged render reply is refused before it is decoded -----------------------------


def _png_chunk(kind: bytes, data: bytes) -> bytes:
    return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data))


def _forged_png(width: int, height: int, *, animated: bool = False) -> bytes:
    """A PNG header declaring ``width`` x ``height`` RGBA pixels, with only 4 rows of data."""
    ihdr = struct.pack(">IIBBBBB", width, height, 8, 6, 0, 0, 0)
    actl = _png_chunk(b"acTL", struct.pack(">II", 10_000, 0)) if animated else b""
    idat = zlib.compress(b"\0" * (4 * width + 1) * 4)
    return (
        b"\x89PNG\r\n\x1a\n"
        + _png_chunk(b"IHDR", ihdr)
        + actl
        + _png_chunk(b"IDAT", idat)
        + _png_chunk(b"IEND", b"")
    )


def _encoded(fmt: str, width: int, height: int) -> bytes:
    from PIL import Image

    buf = io.BytesIO()
    Image.new("RGB", (width, height), (30, 60, 90)).save(buf, format=fmt)
    return buf.getvalue()


def test_cross_pillow_image_size_read_from_the_header():
    """Oracle: Pillow writes the images; the header reader finds the size Pillow wrote."""
    for fmt in ("PNG", "JPEG"):
        for size in ((1280, 720), (1, 1), (65_535 if fmt == "PNG" else 4000, 3)):
            assert image_size(_encoded(fmt, *size)) == size, (fmt, size)
    assert image_size(_forged_png(13_000, 13_000)) == (13_000, 13_000)
    assert image_size(_forged_png(640, 480, animated=True)) is None  # every frame decoded
    assert image_size(_encoded("GIF", 10, 10)) is None
    assert image_size(b"") is None and image_size(b"\xff\xd8\xff") is None
    mpo = _encoded("JPEG", 8, 8)
    mpo = mpo[:2] + b"\xff\xe2\x00\x08MPF\x00\x00\x00" + mpo[2:]
    assert image_size(mpo) is None  # multi-picture JPEG


def _answer_renders(client: RawClient, payload: Callable[[dict], bytes]) -> list[dict]:
    """Make the raw client answer each render request with ``payload(request)``."""
    asked: list[dict] = []
    loop = asyncio.get_running_loop()

    def on_message(m: dict) -> None:
        if m.get("type") == "GetRenderRequestMessage":
            asked.append(m)
            reply = {
                "type": "GetRenderResponseMessage",
                "payload": payload(m),
                "render_uuid": m["render_uuid"],
            }
            loop.create_task(client.send(reply))

    client.on_message = on_message
    return asked


def test_invariant_forged_render_reply_refused_before_decoding(viewer, caplog):
    caplog.set_level(logging.WARNING)
    decoded: list[int] = []
    real_imread = iio.imread

    def spy(*args, **kwargs):  # viser decodes replies with imageio.v3.imread
        decoded.append(1)
        return real_imread(*args, **kwargs)

    async def go() -> None:
        client, session = await _ready_client(viewer)
        asked = _answer_renders(client, lambda _m: _forged_png(13_000, 13_000))
        t0 = time.perf_counter()
        with pytest.raises(RenderRefused, match=r"declares 13000 x 13000 pixels; 1280 x 720"):
            await asyncio.to_thread(session.screenshot_png, 720, 1280)
        # Bound: refused from 100 header bytes, not after decoding 676 MB of RGBA (which takes
        # seconds); 5 s is generous for a loaded machine and still far below a decode's cost.
        assert time.perf_counter() - t0 < 5.0
        assert asked and (asked[0]["width"], asked[0]["height"]) == (1280, 720)
        assert decoded == []
        # An honest reply of the size asked is decoded, and the tab keeps working.
        _answer_renders(client, lambda m: _encoded("PNG", m["width"], m["height"]))
        png = await asyncio.to_thread(session.screenshot_png, 720, 1280)
        assert image_size(png) == (1280, 720) and decoded
        assert not client.closed.is_set()
        await client.close()

    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(iio, "imread", spy)
        run(go())
    assert _warnings(caplog, "refused a render reply: the image declares 13000 x 13000")


def test_invariant_only_the_checked_render_asks_viser_for_a_render():
    """Oracle: the sources (AST). A direct ``get_render`` would be refused by the tab's guard
    (no render asked); every caller goes through ``security.render``."""
    root = Path(__file__).resolve().parents[1]
    calls = []
    for folder in ("viewer", "attitude_lab"):
        for path in (root / folder).rglob("*.py"):
            for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
                if isinstance(node, ast.Attribute) and node.attr == "get_render":
                    calls.append(str(path.relative_to(root)))
    assert calls == ["viewer/server/security.py", "viewer/server/security.py"]


# ---- 19.1: a TOML bomb uploaded through the panel --------------------------------------------


def test_invariant_uploaded_toml_bomb_refused_quickly(viewer):
    """Oracle: tomllib's cost (6 s and 1.6 GB traced for this 40 KB file, issue 19.1): the
    refusal that names the rule comes before the parser could have finished."""
    bomb = (".".join(["a"] * 20_000) + " = 1\n").encode()

    async def go() -> None:
        client, session = await _ready_client(viewer)
        scenario = session.scenario
        t0 = time.perf_counter()
        await client.upload(UPLOAD, "bomb.toml", bomb)
        await client.wait_for(
            lambda: "keys nested deeper than 16 levels (line 1)" in client.status,
            timeout=30,
            what="refusal",
        )
        # 3 s: generous for a loaded machine (a websocket round trip and a 0.1 ms screen);
        # tomllib alone needs 6 s on this file.
        assert time.perf_counter() - t0 < 3.0
        assert session.scenario is scenario  # the last valid state stays
        await client.close()

    run(go())

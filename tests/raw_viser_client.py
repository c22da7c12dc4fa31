"""A raw websocket client speaking viser's protocol (no browser), for server tests and benchmarks.

What a viser page does, reduced to what the tests need:

* connect to ``ws://HOST:PORT`` with the subprotocol ``viser-v<version>`` (the server closes
  a connection of another version), optionally with an ``Origin`` header;
* send one ``ViewerCameraMessage`` (viser registers a client, and the app builds its session,
  only after the first camera report);
* decode the server's frames: ``[u64 msgpack size][u64 compressed size][zstd msgpack][binary
  buffers]``, the msgpack holding ``{"messages": [...]}``, each a dict with a ``"type"``;
* keep the GUI controls it was sent (``Gui*Message`` with ``uuid`` and ``props.label``) and
  their updates, count ``SetOrientationMessage`` s of the body node (pose updates), collect
  file downloads;
* send ``GuiUpdateMessage {uuid, updates: {"value": ...}}`` as the page does when a person
  changes a control (buttons send ``True``), and uploads as ``FileTransferStartUpload`` plus
  ``FileTransferPart`` s.

Also :func:`http_status`: one raw HTTP request with exactly the headers given (a foreign
``Host``, a websocket upgrade with or without ``Origin``), returning the status code.
"""

from __future__ import annotations

import asyncio
import base64
import os
import re
import socket
import time
import uuid as uuidlib
from collections.abc import Callable
from typing import Any

import msgspec
import viser
import websockets
import websockets.asyncio.client
import zstandard

BODY_NODE = "/sc/body"
#: The momentum path: re-sent with every new trajectory (a new frame of the scene).
PATH_NODE = "/mom/body/path"
CHUNK = 512 * 1024  # upload part size, as the viser page uses


def http_status(
    host: str, port: int, headers: dict[str, str], *, path: str = "/", timeout: float = 10.0
) -> int:
    """Send ``GET path`` with exactly ``headers`` (no Host unless given); the status code."""
    lines = [f"GET {path} HTTP/1.1", *(f"{k}: {v}" for k, v in headers.items()), "", ""]
    with socket.create_connection((host, port), timeout=timeout) as sock:
        sock.sendall("\r\n".join(lines).encode("latin-1"))
        data = b""
        while b"\r\n" not in data:
            chunk = sock.recv(4096)
            if not chunk:
                break
            data += chunk
    status_line = data.split(b"\r\n", 1)[0].decode("latin-1")
    parts = status_line.split(" ")
    if len(parts) < 2 or not parts[1].isdigit():
        raise ConnectionError(f"no HTTP status line in {data[:200]!r}")
    return int(parts[1])


def upgrade_headers(host_header: str, origin: str | None) -> dict[str, str]:
    """The headers of a websocket opening handshake to viser."""
    headers = {
        "Host": host_header,
        "Upgrade": "websocket",
        "Connection": "Upgrade",
        "Sec-WebSocket-Key": base64.b64encode(os.urandom(16)).decode(),
        "Sec-WebSocket-Version": "13",
        "Sec-WebSocket-Protocol": f"viser-v{viser.__version__}",
    }
    if origin is not None:
        headers["Origin"] = origin
    return headers


def shown_text(markdown: str) -> str:
    """The characters a markdown text shows for an escaped value: CommonMark's backslash
    escapes (spec sec. 2.4, any ASCII punctuation) and the entities ``&lt; &gt; &amp; &quot;``
    (sec. 2.5) decoded; markup such as ``**`` is left in place."""
    names = {"lt": "<", "gt": ">", "amp": "&", "quot": '"'}
    out: list[str] = []
    pos = 0
    for m in re.finditer(r"\\[!-/:-@\[-`{-~]|&(?:lt|gt|amp|quot);", markdown):
        out.append(markdown[pos : m.start()])
        tok = m.group(0)
        out.append(tok[1] if tok[0] == "\\" else names[tok[1:-1]])
        pos = m.end()
    out.append(markdown[pos:])
    return "".join(out)


def decode_frame(raw: bytes, dctx: Any) -> list[dict[str, Any]]:
    """The messages of one server frame (binary buffers are left as placeholders)."""
    size = int.from_bytes(raw[0:8], "little")
    csize = int.from_bytes(raw[8:16], "little")
    inner = dctx.decompress(raw[16 : 16 + csize], max_output_size=size)
    return list(msgspec.msgpack.decode(inner)["messages"])


class RawClient:
    """One viser client over a raw websocket (asyncio). See the module docstring."""

    def __init__(
        self, url: str, *, origin: str | None = None, local_host: str | None = None
    ) -> None:
        self.url = url.replace("http://", "ws://")
        self.origin = origin
        # local_host: the client's own address, e.g. "127.0.0.2" (another loopback address:
        # another client address for the server's per-address limits)
        self.local_host = local_host
        self.ws: Any = None
        self.uuid_of: dict[str, str] = {}  # control label -> uuid
        self.kind_of: dict[str, str] = {}  # uuid -> message type ("GuiSliderMessage", ...)
        self.props: dict[str, dict[str, Any]] = {}  # uuid -> latest props / value
        self.markdown: list[str] = []  # uuids of markdown blocks, in creation order
        self.poses = 0
        self.path_updates = 0  # messages that (re)draw the momentum path: new trajectories
        self.pose_times: list[float] = []
        self.downloads: dict[str, dict[str, Any]] = {}
        self.notifications: list[dict[str, Any]] = []
        self.frames = 0
        self.closed = asyncio.Event()
        self._reader: asyncio.Task | None = None
        self._dctx = zstandard.ZstdDecompressor()
        self.on_message: Callable[[dict[str, Any]], None] | None = None

    async def connect(self, *, timeout: float = 30.0) -> RawClient:
        self.ws = await asyncio.wait_for(
            websockets.asyncio.client.connect(
                self.url,
                subprotocols=[websockets.Subprotocol(f"viser-v{viser.__version__}")],
                origin=websockets.Origin(self.origin) if self.origin else None,
                max_size=None,
                compression=None,
                open_timeout=timeout,
                close_timeout=1.0,
                **({"local_addr": (self.local_host, 0)} if self.local_host else {}),
            ),
            timeout,
        )
        await self.send(
            {
                "type": "ViewerCameraMessage",
                "wxyz": [1.0, 0.0, 0.0, 0.0],
                "position": [3.0, 3.0, 3.0],
                "fov": 1.0,
                "near": 0.01,
                "far": 1000.0,
                "image_height": 720,
                "image_width": 1280,
                "look_at": [0.0, 0.0, 0.0],
                "up_direction": [0.0, 0.0, 1.0],
            }
        )
        self._reader = asyncio.create_task(self._read())
        return self

    async def send(self, message: dict[str, Any]) -> None:
        await self.ws.send(msgspec.msgpack.encode(message))

    async def _read(self) -> None:
        try:
            async for raw in self.ws:
                if isinstance(raw, bytes):
                    self.frames += 1
                    for m in decode_frame(raw, self._dctx):
                        self._handle(m)
        except websockets.ConnectionClosed:
            pass
        finally:
            self.closed.set()

    def _handle(self, m: dict[str, Any]) -> None:
        kind = m.get("type", "")
        if m.get("name") == PATH_NODE:
            self.path_updates += 1
        if kind == "SetOrientationMessage" and m.get("name") == BODY_NODE:
            self.poses += 1
            self.pose_times.append(time.perf_counter())
        elif kind == "GuiUpdateMessage":
            self.props.setdefault(m["uuid"], {}).update(m.get("updates", {}))
        elif kind.startswith("Gui") and "uuid" in m and isinstance(m.get("props"), dict):
            uid = m["uuid"]
            self.kind_of[uid] = kind
            state = dict(m["props"])
            if "value" in m:
                state["value"] = m["value"]
            self.props[uid] = state
            label = state.get("label")
            if isinstance(label, str):
                self.uuid_of.setdefault(label, uid)
            if kind == "GuiMarkdownMessage":
                self.markdown.append(uid)
        elif kind == "FileTransferStartDownload":
            self.downloads[m["transfer_uuid"]] = {"name": m["filename"], "parts": {}, **m}
        elif kind == "FileTransferPart" and m.get("transfer_uuid") in self.downloads:
            self.downloads[m["transfer_uuid"]]["parts"][m["part_index"]] = m["content"]
        elif kind == "NotificationMessage":
            self.notifications.append(m)
        if self.on_message is not None:
            self.on_message(m)

    # ---- what a person does --------------------------------------------------------------

    def value(self, label: str) -> Any:
        return self.props[self.uuid_of[label]].get("value")

    async def set(self, label: str, value: Any, *, key: str = "value") -> None:
        """Change control ``label`` to ``value`` (as the page sends it)."""
        await self.send(
            {"type": "GuiUpdateMessage", "uuid": self.uuid_of[label], "updates": {key: value}}
        )

    async def click(self, label: str) -> None:
        await self.set(label, True)

    async def upload(
        self,
        label: str,
        name: str,
        content: bytes,
        *,
        declared_size: int | None = None,
        part_count: int | None = None,
    ) -> str:
        """Upload ``content`` through upload button ``label`` (sizes may lie, for tests)."""
        tid = uuidlib.uuid4().hex
        parts = [content[i : i + CHUNK] for i in range(0, len(content), CHUNK)]
        await self.send(
            {
                "type": "FileTransferStartUpload",
                "source_component_uuid": self.uuid_of[label],
                "transfer_uuid": tid,
                "filename": name,
                "mime_type": "text/plain",
                "part_count": len(parts) if part_count is None else part_count,
                "size_bytes": len(content) if declared_size is None else declared_size,
            }
        )
        for i, part in enumerate(parts):
            await self.send(
                {
                    "type": "FileTransferPart",
                    "source_component_uuid": self.uuid_of[label],
                    "transfer_uuid": tid,
                    "part_index": i,
                    "content": part,
                }
            )
        return tid

    # ---- what the page shows ---------------------------------------------------------------

    @property
    def status(self) -> str:
        """The status line: the panel's first markdown block."""
        if not self.markdown:
            return ""
        props = self.props[self.markdown[0]]
        return str(props.get("_markdown", props.get("content", "")))

    @property
    def status_shown(self) -> str:
        """The status line as the page shows its text (:func:`shown_text`)."""
        return shown_text(self.status)

    def download(self, suffix: str) -> bytes | None:
        """The content of the newest complete download whose name ends with ``suffix``."""
        for d in reversed(list(self.downloads.values())):
            if d["name"].endswith(suffix) and len(d["parts"]) == d["part_count"]:
                return b"".join(d["parts"][i] for i in range(d["part_count"]))
        return None

    async def wait_for(
        self, predicate: Callable[[], bool], *, timeout: float = 30.0, what: str = "condition"
    ) -> None:
        deadline = time.monotonic() + timeout
        while not predicate():
            if time.monotonic() > deadline:
                raise TimeoutError(f"{what} not met within {timeout} s (status {self.status!r})")
            if self.closed.is_set() and not predicate():
                raise ConnectionError(f"connection closed before {what}")
            await asyncio.sleep(0.02)

    async def wait_ready(self, *, timeout: float = 30.0) -> None:
        """Until the status line says "Ready" (the first trajectory is shown)."""
        await self.wait_for(lambda: "Ready" in self.status, timeout=timeout, what="Ready")

    async def close(self) -> None:
        if self.ws is not None:
            await self.ws.close()
        if self._reader is not None:
            await asyncio.gather(self._reader, return_exceptions=True)

"""What the viewer accepts from the network: Host/Origin checks, client message guards, caps.

**Host and Origin** (:class:`OriginPolicy`). Any web page the user visits can open a
websocket to ``127.0.0.1``; DNS rebinding reaches a local server by a foreign name. So:

* every HTTP request (the page, its assets, the websocket upgrade) must carry a ``Host`` that
  names this server: ``host:port`` as bound, and when bound to loopback the aliases
  ``localhost``, ``127.0.0.1`` and ``[::1]``; when bound to all interfaces (``0.0.0.0``) also
  this machine's host names and any IP literal (an IP literal cannot be rebound). Hosts of
  ``--allow-origin`` entries are accepted too (e.g. a reverse proxy's name).
* a websocket is accepted only when its ``Origin`` is the page's own address (``http://`` or
  ``https://`` plus exactly the ``Host`` it connects to, which passed the check above) or one of
  ``--allow-origin``. ``Origin: null`` (sandboxed frames, ``file://`` pages) is refused.
* a missing ``Origin`` is **accepted**: browsers always send one on websocket handshakes, so
  only non-browser clients (scripts, the test clients) omit it, and those could forge any
  header anyway; the Host check still applies to them.

Refusals are HTTP 403 with a one-line reason and one (rate-limited) log line. A request that
passes may still be refused by the app's ``admit`` check with HTTP 429 (the tabs per client
address, :mod:`viewer.server.ratelimit`). The websocket message size is capped just above the
largest legitimate client message (:func:`ws_max_bytes`: a render reply or an upload part;
5.9 MB for the app's default renders). The checks hook
the ``process_request`` of the websockets server viser starts (:func:`guarded_websockets`),
wrapping viser's own handler, which still serves the files.

Every viser internal these checks need is reached through :mod:`viewer.server.viser_compat`,
which checks them when the server starts: if one is missing the server does not start (fail
closed), rather than serving unguarded.

**Client messages** (:func:`guard_client_messages`): a tab's GUI updates are checked before
viser applies them: only a control's ``value`` may change; a dropdown's value must be one of
the options the server offered; numbers must be finite; checkboxes booleans; texts at most
:data:`MAX_TEXT_CHARS`; an upload is refused before any byte is buffered when it declares more
than :data:`UPLOAD_MAX_BYTES` (1 MB), and dropped if its parts add up to more. A refused value
never reaches a callback (so never the session or the animation loop); it is logged once per
control and client (rate-limited) and reported to the tab.

**Server messages** (:func:`guard_server_messages`): viser opens a public share tunnel (a URL
on viser's share host, reachable from the internet) for any client that sends
``ShareUrlRequest``. A lecturer's server must not expose itself because a student asked: the
request (and ``ShareUrlDisconnect``) is refused unless the operator started the server with
sharing on (``attitude view --share``).

**Render replies** (:func:`render`): the server asks a tab's browser for a frame
(``client.get_render``) and the browser answers with a PNG or JPEG. A forged reply declaring
13 000 x 13 000 pixels would decode to gigabytes behind the export budget's back, so the size
its header declares (:func:`image_size`) is checked before viser decodes it: at most
:data:`RENDER_SIZE_TOLERANCE` times the size asked per side, one still image (no animated PNG,
no multi-picture JPEG), else :class:`RenderRefused`.

**Messages**: :func:`bounded_problems` keeps a refusal to the first :data:`MAX_PROBLEMS`
problems plus "... and N more".
"""

from __future__ import annotations

import contextlib
import http
import inspect
import ipaddress
import logging
import math
import socket
import threading
import time
import weakref
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass, field
from typing import Any
from urllib.parse import urlsplit

import viser
from attitude_lab.viewer.server.viser_compat import (
    WS_MAX_BYTES,
    ServeRecord,
    forget_upload,
    guard_render_replies,
    gui_input_handle,
    wrap_client_handlers,
    wrap_server_handlers,
    wrapped_serve,
)

__all__ = [
    "MAX_MESSAGE_CHARS",
    "MAX_PROBLEMS",
    "MAX_TEXT_CHARS",
    "DEFAULT_MAX_RENDER",
    "UPLOAD_PART_BYTES",
    "UPLOAD_MAX_BYTES",
    "OriginPolicy",
    "RateLimitedLog",
    "bounded_problems",
    "check_gui_value",
    "guard_client_messages",
    "guard_server_messages",
    "image_size",
    "render",
    "render_reply_bytes",
    "ws_max_bytes",
    "RenderRefused",
    "guarded_websockets",
    "normalize_origin",
]

log = logging.getLogger(__name__)

#: A render reply may be this much larger than the size asked, per side: a fractional device
#: pixel ratio's rounding. viser's own page answers with exactly the size asked (it draws the
#: canvas into a buffer of that size); 1.25 per side is 1.56 times the pixels, within what a
#: screenshot and a video frame are priced at.
RENDER_SIZE_TOLERANCE = 1.25

#: Largest scenario file a tab may upload [bytes] (1 MB; checked before it is buffered).
UPLOAD_MAX_BYTES = 1_000_000
#: Uploads one tab may have in flight at once.
MAX_UPLOADS_IN_FLIGHT = 2
#: Problems listed in one refusal message (the rest are counted).
MAX_PROBLEMS = 20
#: Characters of one refusal message shown or logged.
MAX_MESSAGE_CHARS = 2000
#: Characters a text control may hold (tolerances, file names: far less).
MAX_TEXT_CHARS = 1000
#: Seconds between two log lines of the same kind (the rest are counted).
LOG_INTERVAL_S = 10.0
#: Seconds a refused websocket connection waits for the client's close frame (viser's default,
#: 10 s, would hold a shutdown with an unresponsive client).
CLOSE_TIMEOUT_S = 1.0

_LOOPBACK_NAMES = frozenset({"localhost", "127.0.0.1", "::1"})
_WILDCARD_HOSTS = frozenset({"", "0.0.0.0", "::"})


# --------------------------------------------------------------------------------------------
# Bounded messages and logs
# --------------------------------------------------------------------------------------------


def bounded_problems(problems: Iterable[Any], *, limit: int = MAX_PROBLEMS) -> list[str]:
    """The first ``limit`` problems as strings, plus "... and N more problems" if there are more.

    Each problem is cut to :data:`MAX_MESSAGE_CHARS` characters.
    """
    out: list[str] = []
    extra = 0
    for p in problems:
        if len(out) < limit:
            text = str(p)
            out.append(text if len(text) <= MAX_MESSAGE_CHARS else text[:MAX_MESSAGE_CHARS] + "…")
        else:
            extra += 1
    if extra:
        out.append(f"... and {extra} more problem{'s' if extra != 1 else ''}")
    return out


class RateLimitedLog:
    """Log one line per ``key`` at most every ``interval_s`` seconds; count the rest.

    The next line of that key says how many were suppressed. Thread-safe.
    """

    def __init__(self, logger: logging.Logger, *, interval_s: float = LOG_INTERVAL_S) -> None:
        self._logger = logger
        self._interval = float(interval_s)
        self._state: dict[Any, tuple[float, int]] = {}
        self._lock = threading.Lock()

    def log(self, level: int, key: Any, message: str) -> bool:
        """Log ``message`` unless ``key`` was logged within ``interval_s``; True if logged."""
        now = time.monotonic()
        with self._lock:
            last, suppressed = self._state.get(key, (-math.inf, 0))
            if now - last < self._interval:
                self._state[key] = (last, suppressed + 1)
                return False
            self._state[key] = (now, 0)
            if len(self._state) > 10_000:  # never grows without bound under a flood of keys
                self._state = {key: (now, 0)}
        if len(message) > MAX_MESSAGE_CHARS:
            message = message[:MAX_MESSAGE_CHARS] + "…"
        if suppressed:
            message += f" ({suppressed} similar suppressed in the last {self._interval:g} s)"
        self._logger.log(level, "%s", message)
        return True


# --------------------------------------------------------------------------------------------
# Host and Origin
# --------------------------------------------------------------------------------------------


def _split_host(netloc: str) -> tuple[str, int | None] | None:
    """``"name:port"``, ``"[v6]:port"`` or ``"name"`` as (lower-case name, port or None).

    None if malformed.
    """
    netloc = netloc.strip().lower()
    if not netloc or any(c in netloc for c in "/@ \t\\?#"):
        return None
    if netloc.startswith("["):
        end = netloc.find("]")
        if end < 0:
            return None
        name, rest = netloc[1:end], netloc[end + 1 :]
        if rest and not rest.startswith(":"):
            return None
        port_text = rest[1:] if rest else ""
    elif netloc.count(":") == 1:
        name, port_text = netloc.split(":")
    elif ":" in netloc:  # a bare IPv6 literal without brackets is not a valid Host
        return None
    else:
        name, port_text = netloc, ""
    if not name:
        return None
    if port_text:
        if not port_text.isdigit() or not 0 < int(port_text) < 65536:
            return None
        return name, int(port_text)
    return name, None


def _is_ip(name: str) -> bool:
    try:
        ipaddress.ip_address(name)
    except ValueError:
        return False
    return True


def _is_loopback(host: str) -> bool:
    if host.lower() == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def normalize_origin(origin: str) -> str:
    """``scheme://host[:port]`` in lower case with the scheme's default port dropped.

    ``ValueError`` naming the rule if ``origin`` is not of that form (used for
    ``--allow-origin``).
    """
    parts = urlsplit(origin.strip())
    if parts.scheme not in ("http", "https") or not parts.netloc:
        raise ValueError(
            f"--allow-origin: {origin!r} must be an origin such as http://lab.example.org:8080"
        )
    if parts.path not in ("", "/") or parts.query or parts.fragment or "@" in parts.netloc:
        raise ValueError(f"--allow-origin: {origin!r} must be scheme://host[:port], no path")
    split = _split_host(parts.netloc)
    if split is None:
        raise ValueError(f"--allow-origin: {origin!r} has no valid host[:port]")
    name, port = split
    default = 80 if parts.scheme == "http" else 443
    shown = f"[{name}]" if ":" in name else name
    return f"{parts.scheme}://{shown}" + ("" if port in (None, default) else f":{port}")


@dataclass(frozen=True)
class OriginPolicy:
    """Which ``Host`` and ``Origin`` headers this server accepts (see the module docstring)."""

    host: str
    port: int
    allow_origins: tuple[str, ...] = ()
    _names: frozenset[str] = field(default=frozenset(), compare=False, repr=False)

    def __post_init__(self) -> None:
        origins = tuple(normalize_origin(o) for o in self.allow_origins)
        object.__setattr__(self, "allow_origins", origins)
        object.__setattr__(self, "_names", frozenset(self._server_names()))

    @property
    def wildcard(self) -> bool:
        return self.host.strip().lower() in _WILDCARD_HOSTS

    def _server_names(self) -> set[str]:
        bound = self.host.strip().lower().strip("[]")
        names = {bound} if bound not in _WILDCARD_HOSTS else set()
        if self.wildcard or _is_loopback(bound):
            names |= _LOOPBACK_NAMES
        if not _is_loopback(bound):  # reachable from the network: this machine's names
            with contextlib.suppress(OSError):
                hostname = socket.gethostname().lower()
                names |= {hostname, f"{hostname}.local", socket.getfqdn().lower()}
        return {n for n in names if n}

    def _allowed_names(self) -> set[str]:
        """Host names of the ``--allow-origin`` entries (any port: a proxy may rewrite it)."""
        out = set()
        for origin in self.allow_origins:
            split = _split_host(urlsplit(origin).netloc)
            if split is not None:
                out.add(split[0])
        return out

    def host_problem(self, host_header: str | None) -> str | None:
        """Why ``host_header`` does not name this server, or None if it does."""
        if not host_header:
            return "no Host header"
        split = _split_host(host_header)
        if split is None:
            return f"malformed Host {host_header[:100]!r}"
        name, port = split
        if name in self._allowed_names():
            return None
        if (80 if port is None else port) != self.port:
            return f"Host {host_header[:100]!r} names another port (this server: {self.port})"
        if name in self._names:
            return None
        if self.wildcard and _is_ip(name):
            return None
        return f"Host {host_header[:100]!r} does not name this server"

    def origin_problem(self, origin: str | None, host_header: str | None) -> str | None:
        """Why a websocket with ``Origin: origin`` to ``Host: host_header`` is refused, or None.

        ``origin`` None (header absent) is accepted: only non-browser clients omit it.
        """
        if origin is None:
            return None
        text = origin.strip()
        try:
            normal = normalize_origin(text)
        except ValueError:
            return f"Origin {text[:100]!r} is not a web page of this server"
        if normal in self.allow_origins:
            return None
        # Same origin: the page came from this very host:port over plain http (this server
        # speaks no TLS; an https front end is named with --allow-origin).
        parts = urlsplit(normal)
        own = _split_host(host_header or "")
        theirs = _split_host(parts.netloc)
        if parts.scheme == "http" and own is not None and theirs is not None:
            if (theirs[0], theirs[1] or 80) == (own[0], own[1] or 80):
                return None
        return f"Origin {text[:100]!r} is not a page of this server (allow it with --allow-origin)"

    def request_problem(self, headers: Any) -> str | None:
        """The reason to refuse a request with these headers (a websockets ``Headers``), or None."""
        host = headers.get("Host")
        problem = self.host_problem(host)
        if problem is not None:
            return problem
        if str(headers.get("Upgrade", "")).lower() == "websocket":
            return self.origin_problem(headers.get("Origin"), host)
        return None


_refusal_log = RateLimitedLog(log)


PolicySource = OriginPolicy | Callable[[], OriginPolicy | None]


#: ``admit(connection, request)``: why a request that passed the Host/Origin check is refused
#: with 429 (e.g. viewer.server.ratelimit.TabCap.admit), or None.
Admit = Callable[[Any, Any], str | None]


def _guard_process_request(
    policy: PolicySource, inner: Callable[..., Any] | None, admit: Admit | None = None
) -> Callable[..., Any]:
    """A websockets ``process_request`` that applies ``policy``, then ``admit``, before
    ``inner`` (viser's).

    ``policy`` may be a callable returning the current policy (None: refuse everything, e.g.
    while the bound port is not known yet).
    """

    def refuse(connection: Any, request: Any) -> Any:
        with contextlib.suppress(AttributeError):
            connection.close_timeout = CLOSE_TIMEOUT_S
        current = policy if isinstance(policy, OriginPolicy) else policy()
        if current is None:
            problem: str | None = "the server is starting"
        else:
            problem = current.request_problem(request.headers)
        peer = getattr(connection, "remote_address", None)
        peer_text = peer[0] if isinstance(peer, tuple) and peer else "?"
        if problem is None and admit is not None:
            try:
                problem = admit(connection, request)
            except Exception:  # a check that cannot decide refuses (fail closed)
                log.debug("request admission failed", exc_info=True)
                problem = "the server could not check this request"
            if problem is not None:
                _refusal_log.log(
                    logging.WARNING,
                    ("429", peer_text),
                    f"refused {request.path[:100]!r} from {peer_text} with 429: {problem}",
                )
                return connection.respond(
                    http.HTTPStatus.TOO_MANY_REQUESTS, f"Too Many Requests: {problem}\n"
                )
        if problem is None:
            return None
        _refusal_log.log(
            logging.WARNING,
            ("403", problem),
            f"refused {request.path[:100]!r} from {peer_text} with 403: {problem}",
        )
        return connection.respond(http.HTTPStatus.FORBIDDEN, f"Forbidden: {problem}\n")

    if inner is not None and inspect.iscoroutinefunction(inner):

        async def guarded_async(connection: Any, request: Any) -> Any:
            response = refuse(connection, request)
            return response if response is not None else await inner(connection, request)

        return guarded_async

    def guarded(connection: Any, request: Any) -> Any:
        response = refuse(connection, request)
        if response is not None or inner is None:
            return response
        return inner(connection, request)

    return guarded


@contextlib.contextmanager
def guarded_websockets(
    policy: PolicySource, *, max_size: int = WS_MAX_BYTES, admit: Admit | None = None
) -> Iterator[ServeRecord]:
    """While active, websockets servers started in this process apply ``policy``.

    Wrap the construction of a ``viser.ViserServer`` in it: viser starts its websockets server
    (from its own thread) before the constructor returns, and its ``process_request`` is
    wrapped by :func:`_guard_process_request` (``admit``: a further check, refused with 429);
    the websocket message size is capped at ``max_size`` [bytes] (the app passes
    :func:`ws_max_bytes`; at most :data:`viewer.server.viser_compat.WS_MAX_BYTES`, viser's
    own). The hook is viser_compat's :func:`~viewer.server.viser_compat.wrapped_serve`; the
    record it yields tells :func:`~viewer.server.viser_compat.check_server` whether the
    guard really ran.
    """
    with wrapped_serve(
        lambda inner: _guard_process_request(policy, inner, admit),
        max_size=min(int(max_size), WS_MAX_BYTES),
    ) as record:
        yield record


# --------------------------------------------------------------------------------------------
# The largest message a tab may send
# --------------------------------------------------------------------------------------------

#: Size of one upload part viser's page sends [bytes] (``chunkSize`` in its
#: client/src/components/UploadButton.tsx; tests/raw_viser_client.py sends the same).
UPLOAD_PART_BYTES = 512 * 1024
#: Everything of one client message besides its payload [bytes]: msgpack framing, the type
#: name, uuids and a file name (a generous bound).
MESSAGE_OVERHEAD_BYTES = 64 * 1024
#: The largest render the app asks a tab for in a classroom: the screenshot export, width x
#: height [px] (the video export asks 640 x 360; ``attitude screenshot`` and ``attitude
#: video`` start their own server for the size they render).
DEFAULT_MAX_RENDER = (1280, 720)


def render_reply_bytes(width: int, height: int) -> int:
    """The largest render reply [bytes] that :func:`render` accepts for ``width`` x ``height``:
    a PNG of the largest size the render check accepts (:data:`RENDER_SIZE_TOLERANCE` per
    side), RGBA, that did not compress at all (stored deflate blocks: one filter byte per row,
    5 bytes per 64 KiB block, 12 bytes per IDAT chunk of >= 8 KiB: < 0.2 %, bounded here by
    1 %). A JPEG of the same size is smaller (3 channels at viser's quality 80)."""
    w = math.ceil(int(width) * RENDER_SIZE_TOLERANCE)
    h = math.ceil(int(height) * RENDER_SIZE_TOLERANCE)
    return math.ceil(h * (1 + 4 * w) * 1.01) + 4096


def ws_max_bytes(max_render: tuple[int, int] = DEFAULT_MAX_RENDER) -> int:
    """The websocket ``max_size`` [bytes] of a server whose largest render is ``max_render``
    (width, height): just above its largest legitimate client message, a render reply
    (:func:`render_reply_bytes`) or an upload part (:data:`UPLOAD_PART_BYTES`), and never
    above viser's own :data:`~viewer.server.viser_compat.WS_MAX_BYTES` (a render above about
    3 600 x 3 600 px that did not compress could exceed that, as before). A larger frame
    closes the connection (websocket code 1009) before it is buffered."""
    largest = max(render_reply_bytes(*max_render), UPLOAD_PART_BYTES)
    return min(largest + MESSAGE_OVERHEAD_BYTES, WS_MAX_BYTES)


# --------------------------------------------------------------------------------------------
# Client messages
# --------------------------------------------------------------------------------------------


def _finite_number(v: Any) -> bool:
    return isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)


def _show(v: Any) -> str:
    text = repr(v)
    return text if len(text) <= 60 else text[:60] + "…"


def check_gui_value(handle: Any, updates: Any) -> str | None:
    """Why a client's ``updates`` of ``handle`` (a viser GUI handle) are refused, or None."""
    if not isinstance(updates, dict) or set(updates) != {"value"}:
        keys = sorted(map(str, updates)) if isinstance(updates, dict) else updates
        return f"only a control's value can be changed, not {_show(keys)}"
    value = updates["value"]
    if isinstance(handle, viser.GuiButtonHandle):
        return None
    if isinstance(handle, viser.GuiUploadButtonHandle):
        return "a file can only be sent as an upload"
    if isinstance(handle, viser.GuiDropdownHandle | viser.GuiButtonGroupHandle):
        options = tuple(handle.options)
        if not isinstance(value, str) or value not in options:
            return f"{_show(value)} is not one of the offered options"
        return None
    if isinstance(handle, viser.GuiCheckboxHandle):
        return None if isinstance(value, bool) else f"{_show(value)} is not true or false"
    if isinstance(handle, viser.GuiTextHandle):
        if not isinstance(value, str):
            return f"{_show(value)} is not text"
        if len(value) > MAX_TEXT_CHARS:
            return f"the text is longer than {MAX_TEXT_CHARS} characters"
        return None
    current = handle.value
    if isinstance(current, tuple):
        if not isinstance(value, list | tuple) or len(value) != len(current):
            return f"{_show(value)} is not {len(current)} numbers"
        if not all(_finite_number(v) for v in value):
            return f"{_show(value)} is not {len(current)} finite numbers"
        return None
    if isinstance(current, int | float) and not isinstance(current, bool):
        if not _finite_number(value):
            return f"{_show(value)} is not a finite number"
        return _range_problem(handle, value)
    if type(value) is not type(current):
        return f"{_show(value)} is not a {type(current).__name__}"
    return None


def _range_problem(handle: Any, value: float) -> str | None:
    """Why ``value`` is outside the range a slider or number box offers, or None.

    The browser keeps a slider within its ends, a raw client need not: the handlers would
    otherwise propagate with, say, a speed of 1e9 or a rate far beyond the slider's end.
    """
    lo, hi = getattr(handle, "min", None), getattr(handle, "max", None)
    if isinstance(lo, int | float) and _finite_number(lo) and value < lo:
        return f"{_show(value)} is below the control's minimum {lo:g}"
    if isinstance(hi, int | float) and _finite_number(hi) and value > hi:
        return f"{_show(value)} is above the control's maximum {hi:g}"
    return None


def _label(handle: Any) -> str:
    return str(getattr(handle, "label", None) or type(handle).__name__)[:80]


class _ClientGuard:
    """The checks of one client's messages (installed by :func:`guard_client_messages`)."""

    def __init__(
        self,
        client: Any,
        on_refused: Callable[[str, str], None],
        upload_max_bytes: int,
        max_render: tuple[int, int] | None = None,
    ) -> None:
        self.client = client
        self.max_render = max_render
        self.client_id = client.client_id
        self.on_refused = on_refused
        self.upload_max_bytes = int(upload_max_bytes)
        self.uploads: dict[str, int] = {}  # transfer uuid -> bytes received so far
        self.declared: dict[str, int] = {}
        self.log = RateLimitedLog(log)
        self.refused = 0
        # renders asked and not yet answered: (height, width, reasons of refused replies)
        self.renders: list[tuple[int, int, list[str]]] = []
        self._render_lock = threading.Lock()

    def refuse(self, what: str, reason: str) -> None:
        self.refused += 1
        self.log.log(
            logging.WARNING,
            what,
            f"client {self.client_id}: refused {what}: {reason}",
        )
        try:
            self.on_refused(what, reason)
        except Exception:
            log.debug("refusal report failed", exc_info=True)

    def gui_problem(self, message: Any) -> str | None:
        handle = gui_input_handle(self.client, message.uuid)
        if handle is None:
            return None  # unknown to this tab's GUI: viser ignores it
        problem = check_gui_value(handle, message.updates)
        if problem is not None:
            self.refuse(f"a value for {_label(handle)!r}", problem)
        return problem

    def upload_start_problem(self, message: Any) -> str | None:
        size = message.size_bytes
        problem = None
        if not isinstance(size, int) or size < 0:
            problem = "the upload does not declare its size"
        elif size > self.upload_max_bytes:
            problem = (
                f"the file is {size} bytes; at most {self.upload_max_bytes} bytes "
                f"({self.upload_max_bytes / 1e6:g} MB) can be uploaded"
            )
        elif not isinstance(message.part_count, int) or not 0 <= message.part_count <= size + 1:
            problem = "the upload's part count does not match its size"
        elif len(self.uploads) >= MAX_UPLOADS_IN_FLIGHT:
            problem = f"at most {MAX_UPLOADS_IN_FLIGHT} uploads at a time"
        if problem is not None:
            self.refuse("an upload", problem)
            return problem
        self.uploads[message.transfer_uuid] = 0
        self.declared[message.transfer_uuid] = size
        if message.part_count == 0:
            self._done(message.transfer_uuid)
        return None

    def upload_part_problem(self, message: Any) -> str | None:
        uid = message.transfer_uuid
        if uid not in self.uploads:
            return "unknown transfer"  # refused at its start (or finished): drop silently
        got = self.uploads[uid] + len(message.content)
        if got > min(self.declared[uid], self.upload_max_bytes):
            self._done(uid)
            # Forget what viser buffered of it (its state is otherwise kept until disconnect).
            forget_upload(self.client, uid)
            self.refuse("an upload", f"the parts add up to more than {self.upload_max_bytes} bytes")
            return "too large"
        self.uploads[uid] = got
        if got >= self.declared[uid]:
            self._done(uid)
        return None

    @contextlib.contextmanager
    def expecting_render(self, height: int, width: int) -> Iterator[list[str]]:
        """While active, a render reply of about ``height`` x ``width`` pixels is accepted;
        the list yielded receives the reason of a refused reply."""
        refused: list[str] = []
        ticket = (int(height), int(width), refused)
        with self._render_lock:
            self.renders.append(ticket)
        try:
            yield refused
        finally:
            with self._render_lock:  # by identity: two renders of one size are two tickets
                self.renders = [t for t in self.renders if t is not ticket]

    def render_reply_problem(self, payload: bytes) -> str | None:
        """Why a render reply is refused before it is decoded (None: decode it)."""
        with self._render_lock:
            asked = list(self.renders)
        size = image_size(payload)
        problem: str | None
        if not asked:
            problem = "no render was asked"
        elif size is None:
            problem = "the reply is not a single still PNG or JPEG image"
        else:
            w, h = size
            fits = [
                (aw, ah)
                for ah, aw, _ in asked
                if 0 < w <= aw * RENDER_SIZE_TOLERANCE and 0 < h <= ah * RENDER_SIZE_TOLERANCE
            ]
            problem = (
                None
                if fits
                else f"the image declares {w} x {h} pixels; {asked[0][1]} x {asked[0][0]} "
                "were asked"
            )
        if problem is not None:
            self.log.log(
                logging.WARNING,
                "render reply",
                f"client {self.client_id}: refused a render reply: {problem}",
            )
            for _h, _w, refused in asked:
                refused.append(problem)
        return problem

    def _done(self, uid: str) -> None:
        self.uploads.pop(uid, None)
        self.declared.pop(uid, None)


def guard_client_messages(
    client: Any,
    *,
    on_refused: Callable[[str, str], None],
    upload_max_bytes: int = UPLOAD_MAX_BYTES,
    max_render: tuple[int, int] | None = None,
) -> _ClientGuard:
    """Check one tab's incoming GUI and upload messages before viser's handlers see them.

    ``client`` is a viser ``ClientHandle``; ``on_refused(what, reason)`` is told of every
    refusal (e.g. to show it in the tab); ``max_render`` (width, height) [px] is the largest
    render the server's websocket ``max_size`` was sized for (:func:`ws_max_bytes`):
    :func:`render` refuses to ask for a larger one. The checks are put in front of viser's
    handlers by
    :func:`viewer.server.viser_compat.wrap_client_handlers`, which raises
    ``ViserCompatError`` (and the tab gets no session) rather than leave them unguarded.
    """
    guard = _ClientGuard(client, on_refused, upload_max_bytes, max_render)
    wrap_client_handlers(
        client,
        {
            "gui_update": guard.gui_problem,
            "upload_start": guard.upload_start_problem,
            "upload_part": guard.upload_part_problem,
        },
    )
    guard_render_replies(client, guard.render_reply_problem)
    _GUARDS[id(client)] = guard
    return guard


#: The guard of each guarded tab, by ``id(client)`` (a guard holds its client, so the id is
#: not reused while the entry lives; it goes with the guard).
_GUARDS: weakref.WeakValueDictionary[int, _ClientGuard] = weakref.WeakValueDictionary()


class RenderRefused(RuntimeError):
    """A tab's render reply refused before decoding (:func:`render`); the message says why."""


def render(client: Any, *, height: int, width: int, **kwargs: Any) -> Any:
    """``client.get_render(height=, width=, **kwargs)`` with the reply's declared size checked
    before it is decoded (:class:`RenderRefused`; viser's ``RuntimeError`` / ``TimeoutError``
    as before). A client without a guard (one not served by the app, a test double) is asked
    as is: only the app's tabs have a connection to forge replies on."""
    guard = _GUARDS.get(id(client))
    if guard is None or guard.client is not client:
        return client.get_render(height=height, width=width, **kwargs)
    limit = guard.max_render
    # The reply's size is what the websocket cap bounds: a portrait 700 x 768 fits where the
    # landscape 1280 x 720 does.
    if limit is not None and render_reply_bytes(width, height) > render_reply_bytes(*limit):
        raise RenderRefused(
            f"a render of {width} x {height} px is larger than this server's largest, "
            f"{limit[0]} x {limit[1]} (its websocket message cap is sized for that: "
            "ViewerApp(max_render=...))"
        )
    with guard.expecting_render(height, width) as refused:
        try:
            return client.get_render(height=height, width=width, **kwargs)
        except RuntimeError:
            if refused:
                raise RenderRefused(f"the browser's render was refused: {refused[0]}") from None
            raise


_PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
# JPEG start-of-frame markers (the frame header holding the size): C0-CF but DHT, JPG, DAC.
_JPEG_SOF = frozenset(range(0xC0, 0xD0)) - {0xC4, 0xC8, 0xCC}


def image_size(data: bytes) -> tuple[int, int] | None:
    """``(width, height)`` declared by a PNG's IHDR chunk or a JPEG's frame header, read
    without decoding (a few header bytes and chunk lengths); None for anything else, for an
    animated PNG (``acTL``, every frame would be decoded) and a multi-picture JPEG (``MPF``)."""
    view = memoryview(data)
    if bytes(view[:8]) == _PNG_SIGNATURE:
        if len(view) < 24 or bytes(view[12:16]) != b"IHDR":
            return None
        size = (int.from_bytes(view[16:20], "big"), int.from_bytes(view[20:24], "big"))
        pos = 8
        while pos + 8 <= len(view):  # the chunks before the image data: no animation control
            kind = bytes(view[pos + 4 : pos + 8])
            if kind == b"acTL":
                return None
            if kind == b"IDAT":
                return size
            pos += 12 + int.from_bytes(view[pos : pos + 4], "big")
        return None
    if bytes(view[:2]) != b"\xff\xd8":
        return None
    pos = 2
    while pos + 4 <= len(view):
        if view[pos] != 0xFF:
            return None
        marker = view[pos + 1]
        if marker == 0xFF:  # fill byte
            pos += 1
            continue
        if marker == 0x01 or 0xD0 <= marker <= 0xD8:  # markers without a length
            pos += 2
            continue
        if marker == 0xDA:  # image data before any frame header
            return None
        length = int.from_bytes(view[pos + 2 : pos + 4], "big")
        if marker == 0xE2 and bytes(view[pos + 4 : pos + 8]) == b"MPF\x00":
            return None
        if marker in _JPEG_SOF:
            if pos + 9 > len(view):
                return None
            height = int.from_bytes(view[pos + 5 : pos + 7], "big")
            width = int.from_bytes(view[pos + 7 : pos + 9], "big")
            return width, height
        pos += 2 + length
    return None


#: What a refused share request is logged with (once per client and minute).
SHARE_REFUSED = "sharing is off on this server (the operator can start it with --share)"


def guard_server_messages(server: Any, *, share: bool = False) -> None:
    """Refuse the share-tunnel messages of every client unless ``share`` (the operator's
    ``--share``). ``server`` is the ``viser.ViserServer``; installed through
    :func:`viewer.server.viser_compat.wrap_server_handlers` (``ViserCompatError`` if it cannot
    be, and the caller stops the server)."""
    limited = RateLimitedLog(log)

    def share_problem(client_id: Any, message: Any) -> str | None:
        if share:
            return None
        limited.log(
            logging.WARNING,
            ("share", client_id),
            f"client {client_id}: refused {type(message).__name__}: {SHARE_REFUSED}",
        )
        return SHARE_REFUSED

    wrap_server_handlers(
        server, {"share_request": share_problem, "share_disconnect": share_problem}
    )

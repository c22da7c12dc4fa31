"""What one tab, and one client address, may cost the server: messages per second and tabs.

One tab flooding control changes stalled a class (issue 19.4: 4 000 messages/s for 20 s took
the other tabs from 40 to 1 pose/s, with a backlog of ~70 s: each message was deserialised,
dispatched as two event-loop tasks and, for a control, queued as a callback on viser's thread
pool). So every frame a tab sends passes :func:`gate` first, before viser deserialises or
dispatches it (the hook is viser_compat's ``install_message_gate``; without it the server does
not start):

* **coalescing**: a control's value updates (viser's ``GuiUpdateMessage`` of one uuid) that
  are still pending are replaced by the newest: the control ends at the last value sent, and a
  burst of them costs one callback;
* **rate**: messages are handed to viser's handlers from a token bucket of
  :data:`RATE_PER_S` per second and a burst of :data:`BURST`; the ones waiting for a token
  are pending (at most :data:`MAX_PENDING`, more are dropped; a control's values share one
  slot, as above). viser's page sends far less: it throttles a control's updates to one per
  50 ms and the camera and scene clicks to one per 20 ms (``useThrottledMessageSender`` in
  its client), at most ~140 messages/s with every gesture at once;
* **reading**: frames are read at most :data:`READ_RATE_PER_S` per second (burst
  :data:`READ_BURST`); beyond that the connection is not read until a token is back, so the
  sender blocks on TCP's flow control and the frames waiting cost the server nothing;
* **disconnect**: a connection that stays over its budget (read-throttled or dropping) for
  :data:`FLOOD_DISCONNECT_S` seconds (no pause of :data:`FLOOD_PAUSE_S`) is closed
  (websocket code 1008, with the reason) and one line is logged (rate-limited);
* **malformed frames** (not viser's msgpack, a text frame) are dropped with one log line per
  client address every :data:`~viewer.server.security.LOG_INTERVAL_S` seconds, counting the
  rest; no traceback. They count against the budget like any other frame.

**Tabs per client address** (:class:`TabCap`): at most ``--max-tabs-per-address`` websockets
(default :data:`MAX_TABS_PER_ADDRESS`) from one IP address at once, loopback included (a class
may share one NAT address, so the default leaves room for a few tabs each). One more tab's
websocket upgrade is refused with HTTP 429 and the reason in the body, and so is its page
(``GET /``): the browser then shows that one line of text instead of the app. A tab whose page
loaded before the others filled the cap keeps retrying (viser's page reconnects) and connects
once a tab closes.

The largest message a tab may send is capped by the websocket ``max_size`` (see
:func:`viewer.server.security.ws_max_bytes`).
"""

from __future__ import annotations

import asyncio
import collections
import logging
import threading
import time
import weakref
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from attitude_lab.viewer.server.security import LOG_INTERVAL_S, RateLimitedLog
from attitude_lab.viewer.server.viser_compat import coalesce_key, install_message_gate

__all__ = [
    "BURST",
    "FLOOD_DISCONNECT_S",
    "FLOOD_PAUSE_S",
    "MAX_PENDING",
    "MAX_TABS_PER_ADDRESS",
    "RATE_PER_S",
    "READ_BURST",
    "READ_RATE_PER_S",
    "ConnectionLimits",
    "TabCap",
    "TokenBucket",
    "gate",
    "install",
]

log = logging.getLogger(__name__)

#: Messages per second one connection may have handled, sustained (viser's page: ~140 at most,
#: a slider drag 20, module docstring).
RATE_PER_S = 200.0
#: Messages one connection may send at once above the sustained rate (a page's start, a fast
#: sequence of clicks).
BURST = 400
#: Seconds a connection may stay over its budget before it is closed.
FLOOD_DISCONNECT_S = 5.0
#: Frames per second read from one connection, and the burst above it: beyond it the
#: connection is not read until a token is back (TCP backpressure: the sender blocks, the
#: server spends nothing on the frames waiting), so a flood costs at most this many reads.
READ_RATE_PER_S = 1000.0
READ_BURST = 2000
#: A pause this long [s] without a message over the budget ends an episode of flooding.
FLOOD_PAUSE_S = 1.0
#: Messages of one connection waiting for a token (distinct controls' values included); more
#: are dropped.
MAX_PENDING = 256
#: Default of ``--max-tabs-per-address``: websockets open at once from one IP address.
MAX_TABS_PER_ADDRESS = 32
#: The websocket close code of a flooder (RFC 6455 7.4.1: policy violation).
CLOSE_POLICY = 1008


@dataclass(frozen=True)
class ConnectionLimits:
    """The budget of one connection (the module docstring says what each one does)."""

    rate_per_s: float = RATE_PER_S
    burst: int = BURST
    read_rate_per_s: float = READ_RATE_PER_S
    read_burst: int = READ_BURST
    flood_disconnect_s: float = FLOOD_DISCONNECT_S
    max_pending: int = MAX_PENDING

    def __post_init__(self) -> None:
        if (
            not self.rate_per_s > 0
            or not self.read_rate_per_s > 0
            or min(self.burst, self.read_burst, self.max_pending) < 1
        ):
            raise ValueError("a connection's rate, burst and pending size must be positive")


class TokenBucket:
    """``rate`` tokens per second up to ``burst``; :meth:`take` spends one if there is one."""

    def __init__(self, rate: float, burst: int, now: float) -> None:
        self.rate = float(rate)
        self.burst = float(burst)
        self.tokens = float(burst)
        self.stamp = now

    def _refill(self, now: float) -> None:
        self.tokens = min(self.burst, self.tokens + (now - self.stamp) * self.rate)
        self.stamp = now

    def take(self, now: float) -> bool:
        self._refill(now)
        if self.tokens >= 1.0:
            self.tokens -= 1.0
            return True
        return False

    def wait_s(self, now: float) -> float:
        """Seconds until a token is there (0 if one is)."""
        self._refill(now)
        return 0.0 if self.tokens >= 1.0 else (1.0 - self.tokens) / self.rate


# The limits of each connection, set when its upgrade was admitted (TabCap.admit); a
# connection not seen there (a viser server started without the app's guard) gets the defaults.
_limits: weakref.WeakKeyDictionary[Any, ConnectionLimits] = weakref.WeakKeyDictionary()
_limits_lock = threading.Lock()
_flood_log = RateLimitedLog(log)
_malformed_log = RateLimitedLog(log, interval_s=LOG_INTERVAL_S)


def _peer(connection: Any) -> str:
    address = getattr(connection, "remote_address", None)
    return str(address[0]) if isinstance(address, tuple) and address else "?"


def _limits_of(connection: Any) -> ConnectionLimits:
    with _limits_lock:
        try:
            return _limits.get(connection) or ConnectionLimits()
        except TypeError:  # not weak-referenceable: the defaults
            return ConnectionLimits()


class _Pending:
    """The messages of one connection waiting for a token, in arrival order; a control's
    value updates share one slot (the newest wins)."""

    def __init__(self, limit: int) -> None:
        self.limit = limit
        self.items: collections.OrderedDict[Any, Any] = collections.OrderedDict()
        self.seq = 0
        self.ready = asyncio.Event()

    def put(self, message: Any, key: Any) -> bool:
        """Queue ``message`` (under ``key`` if coalescable); False if dropped (full)."""
        if key is None:
            self.seq += 1
            key = self.seq
        if key not in self.items and len(self.items) >= self.limit:
            return False
        self.items[key] = message  # an existing key keeps its place with the newest value
        self.ready.set()
        return True


async def _dispatch_loop(
    pending: _Pending, bucket: TokenBucket, dispatch: Callable[[Any], None], peer: str
) -> None:
    while True:
        if not pending.items:
            pending.ready.clear()
            await pending.ready.wait()
            continue
        wait = bucket.wait_s(time.monotonic())
        if wait > 0.0:
            await asyncio.sleep(wait)
            continue
        bucket.take(time.monotonic())
        _key, message = pending.items.popitem(last=False)
        try:
            dispatch(message)
        except Exception:  # viser's dispatch only schedules tasks; never end the loop
            log.debug("dispatch from %s failed", peer, exc_info=True)
        await asyncio.sleep(0)  # the handlers' tasks run before the next message


async def gate(
    connection: Any,
    receive: Callable[[], Any],
    deserialize: Callable[[bytes], Any],
    dispatch: Callable[[Any], None],
) -> None:
    """The consumer of one connection's frames (module docstring); returns after it closed
    a flooding connection, and raises what ``receive`` raises when the client goes."""
    limits = _limits_of(connection)
    peer = _peer(connection)
    now = time.monotonic()
    reads = TokenBucket(limits.read_rate_per_s, limits.read_burst, now)
    pending = _Pending(limits.max_pending)
    dispatcher = asyncio.create_task(
        _dispatch_loop(pending, TokenBucket(limits.rate_per_s, limits.burst, now), dispatch, peer)
    )
    flood_since: float | None = None
    last_over = -float("inf")
    received = received_since = dropped = 0
    try:
        while True:
            raw = await receive()
            received += 1
            now = time.monotonic()
            over = not reads.take(now)
            if over:  # reading faster than the read budget: wait for a token (backpressure)
                await asyncio.sleep(reads.wait_s(now))
                reads.take(time.monotonic())
            try:
                if not isinstance(raw, bytes):
                    raise TypeError("a text frame")
                message = deserialize(raw)
            except Exception as exc:  # a malformed frame: dropped, one line per address
                _malformed_log.log(
                    logging.WARNING,
                    ("malformed", peer),
                    f"dropped a malformed frame from {peer} ({len(raw)} bytes): "
                    f"{type(exc).__name__}: {str(exc)[:120]}",
                )
                message = None
            if message is not None and not pending.put(message, coalesce_key(message)):
                dropped += 1  # more pending than the dispatch budget lets through
                over = True
            if not over:
                continue
            if flood_since is None or now - last_over > FLOOD_PAUSE_S:
                flood_since, received_since = now, received
            last_over = now
            if now - flood_since >= limits.flood_disconnect_s:
                reason = (
                    f"over {limits.rate_per_s:g} messages/s (read at most "
                    f"{limits.read_rate_per_s:g}/s) for {limits.flood_disconnect_s:g} s"
                )
                _flood_log.log(
                    logging.WARNING,
                    ("flood", peer),
                    f"closed a connection from {peer}: {reason} "
                    f"({received - received_since + 1} messages read in "
                    f"{now - flood_since:.1f} s, {dropped} dropped)",
                )
                await connection.close(CLOSE_POLICY, f"too many messages: {reason}")
                return
    finally:
        dispatcher.cancel()


def install() -> None:
    """Route every viser connection's frames through :func:`gate` (ViewerApp.start).

    ``ViserCompatError`` if viser's consumer is not as declared (fail closed)."""
    install_message_gate(gate)


# --------------------------------------------------------------------------------------------
# Tabs per client address
# --------------------------------------------------------------------------------------------

_PAGE_PATHS = frozenset({"/", "/index.html"})


class TabCap:
    """At most ``limit`` open websockets per client IP address (module docstring).

    :meth:`admit` is a check of the HTTP guard (``viewer.server.security``): it sees every
    request before viser; a websocket upgrade it admits is counted until its connection is
    closed (the websockets connection's public ``state``), so concurrent upgrades cannot pass
    together. It also gives the admitted connection its :class:`ConnectionLimits`.
    """

    def __init__(
        self, limit: int = MAX_TABS_PER_ADDRESS, limits: ConnectionLimits | None = None
    ) -> None:
        if isinstance(limit, bool) or not isinstance(limit, int) or limit < 1:
            raise ValueError(f"--max-tabs-per-address must be a whole number >= 1; got {limit!r}")
        self.limit = limit
        self.limits = limits if limits is not None else ConnectionLimits()
        self._open: dict[str, list[weakref.ref[Any]]] = {}
        self._lock = threading.Lock()

    def _live(self, address: str) -> list[weakref.ref[Any]]:
        alive = []
        for ref in self._open.get(address, []):
            conn = ref()
            if conn is not None and getattr(getattr(conn, "state", None), "name", "") != "CLOSED":
                alive.append(ref)
        if alive:
            self._open[address] = alive
        else:
            self._open.pop(address, None)
        return alive

    def open_tabs(self, address: str) -> int:
        with self._lock:
            return len(self._live(address))

    def refusal(self) -> str:
        return (
            f"this address already has {self.limit} tabs open on this server, the most it "
            "allows (attitude view --max-tabs-per-address); close one and reload"
        )

    def admit(self, connection: Any, request: Any) -> str | None:
        """Why this request is refused (HTTP 429), or None. Counts an admitted upgrade."""
        address = _peer(connection)
        upgrade = str(request.headers.get("Upgrade", "")).lower() == "websocket"
        page = request.path.partition("?")[0] in _PAGE_PATHS
        if not upgrade and not page:
            return None
        with self._lock:
            if len(self._live(address)) >= self.limit:
                return self.refusal()
            if upgrade:
                if len(self._open) > 10_000:  # many addresses: forget the closed ones
                    for other in list(self._open):
                        self._live(other)
                self._open.setdefault(address, []).append(weakref.ref(connection))
        if upgrade:
            with _limits_lock:
                _limits[connection] = self.limits
        return None

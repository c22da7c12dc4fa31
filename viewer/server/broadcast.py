"""The lecturer's broadcast: one tab shows its scenario, playback time and view to followers.

**Who is the lecturer.** ``attitude view --lecturer`` creates a :class:`BroadcastHub`, which
draws a random token (:func:`secrets.token_urlsafe`) and the server prints, once, on its own
terminal, the lecturer link ``http://HOST:PORT/lecturer/<token>``. The token is never logged,
never sent to any tab and never part of a page. viser's page opens its websocket at the
page's own path (the query is dropped, the path kept), so a tab opened from that link
connects to ``ws://HOST:PORT/lecturer/<token>``; the app reads that path from the connection
(:func:`presented_token`) and the tab presents the token once, when its session is built
(:meth:`BroadcastHub.claim`, compared with :func:`hmac.compare_digest`).

**One-time.** A link claims the lecturer role once: the token is spent by the claim. The same
link opened again (another tab, a reload, the page reconnecting) is refused as a replay; a
token that was never issued is refused as forged (a message in the tab and one rate-limited
log line, without the token). When the lecturer's tab closes, the role is free again and the
hub draws a new token: the server prints a new lecturer link on its terminal (restarting the
server does the same).

**What followers get.** Only the lecturer's tab has the ``Broadcast`` toggle (other tabs have
no such control, and the hub refuses a broadcast change or a published frame from any other
tab). While it is on, every other tab shows a ``Follow lecturer`` toggle. A follower's loop
tick poses its scene from the lecturer's newest :class:`BroadcastFrame`: the lecturer's
:class:`~viewer.compute.display.Prepared` (its geometry sent once per trajectory to each follower)
and the pose the lecturer's own tick already interpolated, so followers cost no propagation
and no interpolation. The follower's own session stays as it was: its controls, scenario,
clock and any result computed meanwhile are shown again when it detaches (or when the
broadcast ends).

Each tab's side (its panel, follow state and display) is
:class:`viewer.tab.broadcast_link.BroadcastLink`; callbacks only record requests and the app's
loop (``Session.tick``) writes to the scene.
"""

from __future__ import annotations

import contextlib
import dataclasses
import hashlib
import hmac
import logging
import re
import secrets
import threading
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

from attitude_lab.viewer.server import viser_compat
from attitude_lab.viewer.server.security import RateLimitedLog

if TYPE_CHECKING:
    from attitude_lab.viewer.compute.display import Prepared

__all__ = [
    "HINTS",
    "LABELS",
    "LECTURER_PATH",
    "TOKEN_BYTES",
    "BroadcastFrame",
    "BroadcastHub",
    "BroadcastRefused",
    "presented_token",
    "serve_lecturer_pages",
]

log = logging.getLogger(__name__)

#: URL path prefix of the lecturer link: ``/lecturer/<token>``.
LECTURER_PATH = "/lecturer/"
#: Random bytes in a lecturer token (``secrets.token_urlsafe``: 32 URL-safe characters).
TOKEN_BYTES = 24
#: Longest token text examined [characters]; a longer one is refused without hashing it.
MAX_TOKEN_CHARS = 200
#: Follower readout refresh interval [s].
READOUT_INTERVAL_S = 0.1

#: Labels of the broadcast controls (the browser tests find them by these texts).
LABELS = {
    "folder": "Lecturer broadcast",
    "broadcast": "Broadcast",
    "follow": "Follow lecturer",
}

#: Tooltips of the broadcast controls (viser ``hint``), by label (merged into
#: viewer.panels.hints).
HINTS = {
    LABELS["broadcast"]: "Lecturer: followers' tabs show this tab's scenario and playback time.",
    LABELS["follow"]: "Show the lecturer's scenario and playback; off: work on your own.",
}

_TOKEN_PATH = re.compile(r"^/lecturer/([A-Za-z0-9_-]{1,200})/?$")


class BroadcastRefused(PermissionError):
    """A tab that is not the lecturer tried to broadcast or to change what followers see."""


@dataclass(frozen=True)
class BroadcastFrame:
    """What followers show: the lecturer's trajectory and its pose at the lecturer's time.

    ``q`` is ``q_BN = [x, y, z, w]`` (4,), ``omega_B`` [rad/s] (3,), ``h_B`` [N m s] (3,),
    interpolated by the lecturer's tick at simulation time ``t`` [s].
    """

    prepared: Prepared
    t: float
    q: Sequence[float]
    omega_B: Sequence[float]
    h_B: Sequence[float]
    view: str
    camera_frame: str
    label: str


def presented_token(path: str | None) -> str | None:
    """The token of a lecturer-link path ``/lecturer/<token>``; None for any other path.

    A path under ``/lecturer/`` that is not one token of URL-safe characters presents ""
    (refused as forged).
    """
    if not isinstance(path, str) or not path.startswith(LECTURER_PATH):
        return None
    match = _TOKEN_PATH.match(path.partition("?")[0])
    return match.group(1) if match else ""


def connection_path(server: Any, client_id: int) -> str | None:
    """The websocket request path of viser client ``client_id`` (None if unknown).

    viser keeps its connections in a private dict, read by
    :func:`viewer.server.viser_compat.connection_path`; a viser without it presents no token
    (the lecturer link then does nothing, and the adapter says so once in the log).
    """
    return viser_compat.connection_path(server, client_id)


def _digest(token: str) -> bytes:
    return hashlib.sha256(token.encode("utf-8", "surrogatepass")).digest()


class BroadcastHub:
    """The lecturer role and the broadcast, one per app (thread-safe).

    ``announce()`` is called (from the thread that freed the role) when a new lecturer link
    is available after the lecturer's tab closed; :meth:`link` gives it.
    """

    def __init__(
        self,
        *,
        announce: Callable[[], None] | None = None,
        token_bytes: int = TOKEN_BYTES,
    ) -> None:
        if not isinstance(token_bytes, int) or token_bytes < 16:
            raise ValueError(f"token_bytes must be an integer >= 16; got {token_bytes!r}")
        self._token_bytes = token_bytes
        self._announce = announce
        self._lock = threading.Lock()
        self._token: str | None = secrets.token_urlsafe(token_bytes)
        self._spent: list[bytes] = []  # digests of claimed tokens (replays are recognised)
        self._log = RateLimitedLog(log)
        self.lecturer: int | None = None
        self._broadcasting = False
        self._frame: BroadcastFrame | None = None
        self._followers: set[int] = set()
        self.refused = 0  # claims and changes refused (forged, replayed, not the lecturer)

    # ---- the lecturer role ---------------------------------------------------------------

    def link(self, base_url: str) -> str | None:
        """The current lecturer link on ``base_url`` (``http://HOST:PORT``); None once claimed."""
        with self._lock:
            token = self._token
        return None if token is None else f"{base_url.rstrip('/')}{LECTURER_PATH}{token}"

    def claim(self, tab: int, presented: str) -> str | None:
        """Tab ``tab`` presents a lecturer token: None if it is now the lecturer, else why not.

        The reason is shown to that tab; it never contains the token.
        """
        text = presented if isinstance(presented, str) else ""
        with self._lock:
            token = self._token
            if (
                token is not None
                and len(text) <= MAX_TOKEN_CHARS
                and hmac.compare_digest(text.encode("utf-8", "surrogatepass"), token.encode())
            ):
                self._token = None
                self._spent.append(_digest(token))
                self.lecturer = tab
                return None
            replayed = len(text) <= MAX_TOKEN_CHARS and any(
                hmac.compare_digest(_digest(text), spent) for spent in self._spent
            )
            self.refused += 1
        if replayed:
            self._log.log(
                logging.WARNING,
                "replayed",
                f"client {tab}: refused a lecturer link that was already used",
            )
            return (
                "this lecturer link was already used (it claims the lecturer role once); "
                "close the lecturer's tab and the server prints a new link, or restart it"
            )
        self._log.log(
            logging.WARNING, "forged", f"client {tab}: refused a lecturer link with a wrong token"
        )
        return "this lecturer link is not valid (wrong token); ask for the link the server printed"

    def release(self, tab: int) -> None:
        """Tab ``tab`` closed: if it was the lecturer, end the broadcast and issue a new link."""
        announce = False
        with self._lock:
            self._followers.discard(tab)
            if tab == self.lecturer:
                self.lecturer = None
                self._broadcasting = False
                self._frame = None
                self._token = secrets.token_urlsafe(self._token_bytes)
                announce = True
        if announce and self._announce is not None:
            try:
                self._announce()
            except Exception:
                log.debug("announcing the new lecturer link failed", exc_info=True)

    # ---- the broadcast -------------------------------------------------------------------

    @property
    def broadcasting(self) -> bool:
        return self._broadcasting

    def set_broadcast(self, tab: int, on: bool) -> None:
        """Start or stop the broadcast; :class:`BroadcastRefused` unless ``tab`` is the lecturer."""
        with self._lock:
            if tab != self.lecturer or self.lecturer is None:
                self.refused += 1
                refused = True
            else:
                self._broadcasting = bool(on)
                refused = False
        if refused:
            self._log.log(
                logging.WARNING, "not lecturer", f"client {tab}: refused a broadcast change"
            )
            raise BroadcastRefused("only the lecturer's tab can broadcast")

    def publish(self, tab: int, frame: BroadcastFrame) -> bool:
        """The lecturer's newest frame (from its tick); ignored (False) from any other tab."""
        if tab != self.lecturer:
            return False
        self._frame = frame  # one reference assignment: readers see the old or the new frame
        return True

    def frame(self) -> BroadcastFrame | None:
        """What followers show now; None while no broadcast is on (or nothing computed yet)."""
        return self._frame if self._broadcasting else None

    def set_following(self, tab: int, on: bool) -> None:
        with self._lock:
            if on:
                self._followers.add(tab)
            else:
                self._followers.discard(tab)

    @property
    def followers(self) -> int:
        return len(self._followers)


@contextlib.contextmanager
def serve_lecturer_pages() -> Iterator[None]:
    """While active, websockets servers started here serve viser's page at ``/lecturer/*``.

    Enter it *before* :func:`viewer.server.security.guarded_websockets`: this wrapper then runs
    first and hands the Host/Origin guard and viser's handler the path ``/``, so the token
    is never in their log lines (the connection keeps the real path for
    :func:`connection_path`). viser's page is one self-contained file, so serving it at
    another path needs nothing else. The hook is
    :func:`viewer.server.viser_compat.wrapped_serve`.
    """

    def rewrite(inner: Callable[..., Any] | None) -> Callable[..., Any]:
        async def process_request(connection: Any, request: Any) -> Any:
            if presented_token(getattr(request, "path", None)):  # one token: viser's page
                request = dataclasses.replace(request, path="/")
            if inner is None:
                return None
            result = inner(connection, request)
            if hasattr(result, "__await__"):
                result = await result
            return result

        return process_request

    with viser_compat.wrapped_serve(rewrite):
        yield

"""Attitude Lab's browser app: a viser server where every browser tab is its own session.

Programmatic API (used by ``attitude view``, viewer/screenshot.py, the browser tests and
benchmarks/bench_viewer.py; these names are stable)::

    class ViewerApp:
        def __init__(self, scenario: Scenario | None = None, *, host="127.0.0.1", port=8080)
        def start(self) -> None      # non-blocking: server + loop thread running
        def stop(self) -> None
        url: str                     # "http://127.0.0.1:PORT"
        port: int
        sessions: dict[int, Session] # client id -> session (a snapshot copy)
        def wait_for_session(self, timeout=30.0, *, exclude=frozenset()) -> Session

    class Session:                   # viewer/session.py
        client                       # viser ClientHandle of the tab
        scenario                     # current valid Scenario (what is on screen)
        trajectory                   # its Trajectory, or None before the first result
        def set_time(self, t) -> None      # pause playback and show simulation time t [s]
        def set_view(self, view) -> None   # "spacecraft" | "momentum" | "both"
        def set_camera_frame(self, frame) -> None  # "inertial" | "body" | "momentum"
        def apply(self, **changes) -> None # same path as a GUI callback, keys in
                                           # session.APPLY_KEYS, e.g. principal_moments=(...),
                                           # rates_deg_s=(...), method="exact"
        def wait_ready(self, timeout=30.0) -> None  # newest settings computed, scene shown
        def screenshot_png(self, height=720, width=1280) -> bytes
        generation: int              # +1 each time a new trajectory is shown
        last_update_latency_s: float # change recorded -> scene update sent [s]
        pose_updates: int            # animation frames sent so far
        gui                          # viewer.gui.GuiHandles (labels in viewer.gui.LABELS)
        status_text: str             # current message, e.g. the refusal of bad input

    serve(scenario=None, *, host="127.0.0.1", port=8080) -> None
        # prints "Attitude Lab running at http://HOST:PORT" and blocks until Ctrl-C

The server binds 127.0.0.1 unless told otherwise. A busy port raises :class:`PortInUseError`
before viser starts (viser itself would silently move to the next free port).

Threads: viser's event loop and callback pool; a small shared pool that propagates
(:class:`viewer.worker.LatestOnlyRunner`, newest settings only); and one loop thread that
ticks every session at :data:`FRAME_RATE_HZ` (pose updates inside ``client.atomic()``).
"""

from __future__ import annotations

import errno
import logging
import socket
import sys
import threading
import time
import warnings
from concurrent.futures import ThreadPoolExecutor
from typing import Any

from propagation.scenarios import DEFAULT_PRESET, Scenario, load_scenario

from .scene import SpacecraftModel, load_spacecraft_model
from .session import Session

__all__ = ["FRAME_RATE_HZ", "PortInUseError", "Session", "ViewerApp", "serve"]

log = logging.getLogger(__name__)

#: Animation rate of the loop thread (pose updates per second to each tab).
FRAME_RATE_HZ = 40.0
#: Threads propagating for all tabs (the machine has 2 cores).
COMPUTE_WORKERS = 2


class PortInUseError(OSError):
    """The requested TCP port is already in use on that host."""

    def __init__(self, host: str, port: int) -> None:
        super().__init__(
            errno.EADDRINUSE,
            f"port {port} on {host} is already in use; stop the other server or choose "
            f"another port (e.g. --port {port + 1})",
        )
        self.host = host
        self.port = port

    def __str__(self) -> str:
        return str(self.strerror)


def check_port_free(host: str, port: int) -> None:
    """Raise :class:`PortInUseError` if a server already listens on ``(host, port)``.

    Binds a probe socket with ``SO_REUSEADDR`` (as asyncio's server does), so a port that is
    only in TIME_WAIT counts as free. Port 0 (any free port) is always fine.
    """
    if port == 0:
        return
    family = socket.AF_INET6 if ":" in host else socket.AF_INET
    with socket.socket(family, socket.SOCK_STREAM) as probe:
        probe.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            probe.bind((host, port))
        except OSError as exc:
            if exc.errno in (errno.EADDRINUSE, errno.EACCES):
                raise PortInUseError(host, port) from exc
            raise


class ViewerApp:
    """The app: a viser server, one :class:`~viewer.session.Session` per tab, a loop thread."""

    def __init__(
        self, scenario: Scenario | None = None, *, host: str = "127.0.0.1", port: int = 8080
    ) -> None:
        self.scenario: Scenario = (
            scenario if scenario is not None else load_scenario(DEFAULT_PRESET)
        )
        self._preset = (
            self.scenario.source.removeprefix("preset:")
            if self.scenario.source.startswith("preset:")
            else None
        )
        self.host = host
        self.port = int(port)
        self._server: Any = None
        self._sessions: dict[int, Session] = {}
        self._lock = threading.Lock()
        self._changed = threading.Condition(self._lock)
        self._stop = threading.Event()
        self._loop_thread: threading.Thread | None = None
        self._executor: ThreadPoolExecutor | None = None
        self._model: SpacecraftModel | None = None

    @property
    def url(self) -> str:
        return f"http://{self.host}:{self.port}"

    @property
    def server(self) -> Any:
        """The ``viser.ViserServer`` (None before :meth:`start`)."""
        return self._server

    @property
    def sessions(self) -> dict[int, Session]:
        """Snapshot ``{client_id: Session}`` of the open tabs."""
        with self._lock:
            return dict(self._sessions)

    def start(self) -> None:
        """Start the server and the loop thread; returns at once. ``PortInUseError`` if busy."""
        import viser

        if self._server is not None:
            return
        check_port_free(self.host, self.port)
        self._model = load_spacecraft_model()
        self._executor = ThreadPoolExecutor(COMPUTE_WORKERS, thread_name_prefix="propagate")
        server = viser.ViserServer(
            host=self.host, port=self.port, label="Attitude Lab", verbose=False
        )
        bound = int(server.get_port())
        if self.port != 0 and bound != self.port:  # lost a race for the port: viser moved on
            server.stop()
            raise PortInUseError(self.host, self.port)
        self.port = bound
        self._server = server
        server.scene.set_up_direction("+z")
        server.on_client_connect(self._on_connect)
        server.on_client_disconnect(self._on_disconnect)
        # A tab that closes between two frames makes viser warn once per queued pose update;
        # the session is closed right after by on_client_disconnect, so that is noise.
        warnings.filterwarnings(
            "ignore", message=r"Queued a \w+ on a closed connection", category=UserWarning
        )
        self._stop.clear()
        self._loop_thread = threading.Thread(target=self._loop, name="viewer-loop", daemon=True)
        self._loop_thread.start()

    def stop(self) -> None:
        """Stop the loop, close every session and stop the server."""
        self._stop.set()
        if self._loop_thread is not None:
            self._loop_thread.join(timeout=5.0)
            self._loop_thread = None
        with self._lock:
            sessions = list(self._sessions.values())
            self._sessions.clear()
        for s in sessions:
            s.close()
        if self._server is not None:
            self._server.stop()
            self._server = None
        if self._executor is not None:
            self._executor.shutdown(wait=False, cancel_futures=True)
            self._executor = None

    def wait_for_session(
        self, timeout: float = 30.0, *, exclude: set[int] | frozenset[int] = frozenset()
    ) -> Session:
        """The first session whose client id is not in ``exclude``; ``TimeoutError`` if none."""
        deadline = time.monotonic() + timeout
        with self._changed:
            while True:
                for cid, session in self._sessions.items():
                    if cid not in exclude:
                        return session
                remaining = deadline - time.monotonic()
                if remaining <= 0.0:
                    raise TimeoutError(f"no new browser session within {timeout} s")
                self._changed.wait(remaining)

    # ---- viser callbacks -------------------------------------------------------------------

    def _on_connect(self, client: Any) -> None:
        assert self._model is not None
        try:
            session = Session(
                client,
                self.scenario,
                model=self._model,
                executor=self._executor,
                preset=self._preset,
            )
        except Exception:
            log.exception("could not build the session of client %s", client.client_id)
            raise
        with self._changed:
            self._sessions[client.client_id] = session
            self._changed.notify_all()

    def _on_disconnect(self, client: Any) -> None:
        with self._changed:
            session = self._sessions.pop(client.client_id, None)
            self._changed.notify_all()
        if session is not None:
            session.close()

    # ---- the loop ------------------------------------------------------------------------

    def _loop(self) -> None:
        period = 1.0 / FRAME_RATE_HZ
        next_time = time.perf_counter()
        while not self._stop.is_set():
            now = time.perf_counter()
            for session in self.sessions.values():
                try:
                    session.tick(now)
                except Exception:  # one broken tab must not stop the others
                    log.exception("tick failed for client %s", session.client.client_id)
            next_time += period
            delay = next_time - time.perf_counter()
            if delay < -period:  # fell behind (e.g. many tabs): don't try to catch up
                next_time = time.perf_counter()
                delay = 0.0
            if delay > 0:
                self._stop.wait(delay)


def serve(scenario: Scenario | None = None, *, host: str = "127.0.0.1", port: int = 8080) -> None:
    """Run the app until Ctrl-C: prints ``Attitude Lab running at http://HOST:PORT``."""
    app = ViewerApp(scenario, host=host, port=port)
    app.start()
    print(f"Attitude Lab running at {app.url}", flush=True)
    try:
        while True:
            time.sleep(3600)
    except KeyboardInterrupt:
        print("Stopping Attitude Lab", file=sys.stderr)
    finally:
        app.stop()

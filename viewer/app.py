"""Attitude Lab's browser app: a viser server where every browser tab is its own session.

Programmatic API (used by ``attitude view``, viewer/offline/screenshot.py, the browser tests and
benchmarks/bench_viewer.py; these names are stable)::

    class ViewerApp:
        def __init__(self, scenario: Scenario | None = None, *, host="127.0.0.1", port=8080,
                     allow_origins=(), memory_budget=budget.SERVER_MEMORY_BUDGET,
                     lecturer=False, on_lecturer_link=None,  # viewer/server/broadcast.py
                     compute_processes=True,  # computes in worker processes (compute_pool)
                     share=False,  # viser's public share tunnel (--share); off: refused
                     max_tabs_per_address=32,  # viewer/server/ratelimit.py (429 beyond)
                     max_render=(1280, 720))  # largest render asked: sets websocket max_size
        def start(self) -> None      # non-blocking: server + loop thread running
        def stop(self) -> None
        url: str                     # "http://127.0.0.1:PORT"
        port: int
        sessions: dict[int, Session] # client id -> session (a snapshot copy)
        def wait_for_session(self, timeout=30.0, *, exclude=frozenset()) -> Session

    class Session:                   # viewer/tab/session.py
        client                       # viser ClientHandle of the tab
        scenario                     # current valid Scenario (what is on screen)
        trajectory                   # its Trajectory, or None before the first result
        def set_time(self, t) -> None      # pause playback and show simulation time t [s]
        def set_view(self, view) -> None   # "spacecraft" | "momentum" | "both"
        def set_camera_frame(self, frame) -> None  # "inertial" | "body" | "momentum"
        def apply(self, **changes) -> None # same path as a GUI callback, keys in
                                           # settings.APPLY_KEYS, e.g. principal_moments=(...),
                                           # rates_deg_s=(...), method="exact"
        def wait_ready(self, timeout=30.0) -> None  # newest settings computed, scene shown
        def screenshot_png(self, height=720, width=1280) -> bytes
        generation: int              # +1 each time a new trajectory is shown
        last_update_latency_s: float # change recorded -> scene update sent [s]
        pose_updates: int            # animation frames sent so far
        gui                          # viewer.panels.gui.GuiHandles (labels in
        viewer.panels.gui.LABELS)
        status_text: str             # current message, e.g. the refusal of bad input

    serve(scenario=None, *, host="127.0.0.1", port=8080, allow_origins=(), lecturer=False,
          share=False, max_tabs_per_address=32) -> None
        # prints "Attitude Lab running at http://HOST:PORT" and blocks until Ctrl-C or SIGTERM

The server binds 127.0.0.1 unless told otherwise. A busy port raises :class:`PortInUseError`,
a privileged one (below 1024 without the rights) :class:`PortPermissionError`, both before
viser starts (viser itself would silently move to the next free port).

Safety for a shared classroom server (details in :mod:`viewer.server.security` and
:mod:`viewer.compute.budget`): HTTP requests need a ``Host`` naming this server and websockets an
``Origin`` of its own pages (or ``allow_origins``), else 403; every client message is checked
against what the server offered before viser applies it; uploads are capped at 1 MB; every
compute and export is priced (CPU and memory, per tab and server-wide) and refused over budget.

Threads: viser's event loop and callback pool; per tab, at most one compute thread
(:class:`viewer.compute.worker.LatestOnlyRunner`: newest settings only, a superseded compute is
cancelled) and one export thread (:class:`viewer.compute.worker.SingleJob`); one loop thread that
ticks every session at :data:`FRAME_RATE_HZ` (pose updates inside ``client.atomic()``).
Processes: the compute threads hand the work to :class:`viewer.compute.pool.ComputePool`
(two light workers, up to three heavy ones in the idle scheduling class, forked warm from a
fork server), so the computes never hold this process's GIL; they stop with the app, and die
with it if it is killed.

Shutdown (:func:`serve`): SIGINT or SIGTERM prints "Stopping Attitude Lab", cancels every
compute and export, closes the connections (waiting at most 1 s for each client's close
frame) and returns; a watchdog ends the process with status 0 if anything still holds it after
:data:`SHUTDOWN_GRACE_S`.
"""

from __future__ import annotations

import contextlib
import errno
import gc
import logging
import os
import signal
import socket
import sys
import threading
import time
import warnings
from collections.abc import Callable, Iterable
from typing import Any

import viser
from attitude_lab.propagation.scenarios.scenario import DEFAULT_PRESET, Scenario, load_scenario
from attitude_lab.viewer.compute import budget
from attitude_lab.viewer.compute.allocator import configure_allocator, release_free_memory
from attitude_lab.viewer.compute.pool import ComputePool
from attitude_lab.viewer.scene.lighting import configure_lighting
from attitude_lab.viewer.scene.views import SpacecraftModel, load_spacecraft_model
from attitude_lab.viewer.server import loopsafe, ratelimit, viser_compat
from attitude_lab.viewer.server.broadcast import (
    BroadcastHub,
    connection_path,
    presented_token,
    serve_lecturer_pages,
)
from attitude_lab.viewer.server.lecturer_link import LinkFileError, LinkSink
from attitude_lab.viewer.server.security import (
    DEFAULT_MAX_RENDER,
    OriginPolicy,
    guard_client_messages,
    guard_server_messages,
    guarded_websockets,
    ws_max_bytes,
)
from attitude_lab.viewer.tab.session import Session

__all__ = [
    "FRAME_RATE_HZ",
    "LinkFileError",
    "PortInUseError",
    "PortPermissionError",
    "PortUnavailableError",
    "Session",
    "ViewerApp",
    "serve",
]

log = logging.getLogger(__name__)

#: Animation rate of the loop thread (pose updates per second to each tab).
FRAME_RATE_HZ = 40.0
#: GIL switch interval of a serving process [s] (CPython's default is 0.005).
SWITCH_INTERVAL_S = 0.001
#: Seconds after SIGINT/SIGTERM by which the process is gone, whatever still runs.
SHUTDOWN_GRACE_S = 2.5
#: Seconds :meth:`ViewerApp.stop` waits for cancelled computes and exports to return.
CANCEL_WAIT_S = 0.5


class PortUnavailableError(OSError):
    """The requested TCP port cannot be served on that host (see the subclasses)."""

    def __init__(self, code: int, message: str, host: str, port: int) -> None:
        super().__init__(code, message)
        self.host = host
        self.port = port

    def __str__(self) -> str:
        return str(self.strerror)


class PortInUseError(PortUnavailableError):
    """The requested TCP port is already in use on that host."""

    def __init__(self, host: str, port: int) -> None:
        super().__init__(
            errno.EADDRINUSE,
            f"port {port} on {host} is already in use; stop the other server or choose "
            f"another port (e.g. --port {port + 1})",
            host,
            port,
        )


class PortPermissionError(PortUnavailableError):
    """The requested TCP port needs privileges this process lacks (ports below 1024)."""

    def __init__(self, host: str, port: int) -> None:
        super().__init__(
            errno.EACCES,
            f"permission denied for port {port} on {host}: ports below 1024 need administrator "
            "rights; choose a port of 1024 or above (e.g. --port 8080)",
            host,
            port,
        )


def check_port_free(host: str, port: int) -> None:
    """Raise :class:`PortInUseError` if a server already listens on ``(host, port)``.

    :class:`PortPermissionError` if binding it needs privileges (EACCES: a port below 1024
    for a normal user). Binds a probe socket with ``SO_REUSEADDR`` (as asyncio's server does),
    so a port that is only in TIME_WAIT counts as free. Port 0 (any free port) is always fine.
    """
    if port == 0:
        return
    family = socket.AF_INET6 if ":" in host else socket.AF_INET
    with socket.socket(family, socket.SOCK_STREAM) as probe:
        probe.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            probe.bind((host, port))
        except OSError as exc:
            if exc.errno == errno.EADDRINUSE:
                raise PortInUseError(host, port) from exc
            if exc.errno in (errno.EACCES, errno.EPERM):
                raise PortPermissionError(host, port) from exc
            raise


class ViewerApp:
    """The app: a viser server, one :class:`~viewer.tab.session.Session` per tab, a loop thread."""

    def __init__(
        self,
        scenario: Scenario | None = None,
        *,
        host: str = "127.0.0.1",
        port: int = 8080,
        allow_origins: Iterable[str] = (),
        memory_budget: int = budget.SERVER_MEMORY_BUDGET,
        lecturer: bool = False,
        on_lecturer_link: Callable[[str], None] | None = None,
        compute_processes: bool = True,
        share: bool = False,
        max_tabs_per_address: int = ratelimit.MAX_TABS_PER_ADDRESS,
        max_render: tuple[int, int] = DEFAULT_MAX_RENDER,
    ) -> None:
        # max_tabs_per_address: websockets open at once from one client address (loopback
        # too), one more is refused with 429 (viewer.server.ratelimit.TabCap).
        self.tab_cap = ratelimit.TabCap(max_tabs_per_address)
        # max_render: the largest render (width, height) [px] the app asks a tab for; the
        # websocket max_size is just above its largest possible reply (security.ws_max_bytes).
        self.max_render = (int(max_render[0]), int(max_render[1]))
        self.max_message_bytes = ws_max_bytes(self.max_render)
        # share: the operator's --share: viser's public share tunnel is opened at start and
        # clients may ask for its URL; off, every client's ShareUrlRequest is refused
        # (viewer.server.security.guard_server_messages).
        self.share = share
        # compute_processes: the tabs' computes run in worker processes (viewer.compute.pool),
        # off this process's GIL; False computes on the tabs' threads (a one-shot screenshot).
        self.compute_processes = compute_processes
        self._pool: ComputePool | None = None
        # lecturer: the lecturer's broadcast (viewer.server.broadcast); on_lecturer_link(url) is
        # told
        # of each new lecturer link after the lecturer's tab closed (serve prints it).
        self.broadcast = BroadcastHub(announce=self._new_lecturer_link) if lecturer else None
        self.on_lecturer_link = on_lecturer_link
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
        self.allow_origins = tuple(allow_origins)
        OriginPolicy(host, self.port or 1, self.allow_origins)  # refuse a bad origin now
        self._policy: OriginPolicy | None = None
        self.ledger = budget.MemoryLedger(server_budget=memory_budget)
        self._server: Any = None
        self._sessions: dict[int, Session] = {}
        self._lock = threading.Lock()
        self._changed = threading.Condition(self._lock)
        self._stop = threading.Event()
        self._loop_thread: threading.Thread | None = None
        self._model: SpacecraftModel | None = None
        self._trim_lock = threading.Lock()  # one memory trim at a time (_trim_after)
        self._trim_queued = False

    @property
    def url(self) -> str:
        return f"http://{self.host}:{self.port}"

    @property
    def lecturer_link(self) -> str | None:
        """The unclaimed lecturer link (``--lecturer``), None once claimed or without it."""
        return self.broadcast.link(self.url) if self.broadcast is not None else None

    def _new_lecturer_link(self) -> None:
        link = self.lecturer_link
        if link is not None and self.on_lecturer_link is not None and not self._stop.is_set():
            self.on_lecturer_link(link)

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
        if self._server is not None:
            return
        check_port_free(self.host, self.port)
        configure_allocator()
        # Threads share the GIL here (the loop, viser's event loop, result delivery, and the
        # computes themselves without a pool), and numpy releases and retakes it constantly: a
        # shorter switch interval keeps a thread that gives it up from waiting 5 ms (CPython's
        # default) to get it back.
        sys.setswitchinterval(SWITCH_INTERVAL_S)
        # Every viser internal the app relies on: a missing security hook stops here.
        viser_compat.check()
        loopsafe.install()  # viser's buffers are written from this app's threads
        ratelimit.install()  # every frame a tab sends passes the rate limit first
        self._model = load_spacecraft_model()
        # Until the port is bound and viser_compat.check_server passed, every request is
        # refused (policy None).
        self._policy = None
        pages = serve_lecturer_pages() if self.broadcast else contextlib.nullcontext()
        with (
            pages,
            guarded_websockets(
                lambda: self._policy, max_size=self.max_message_bytes, admit=self.tab_cap.admit
            ) as serve_record,
        ):
            server = viser.ViserServer(
                host=self.host, port=self.port, label="Attitude Lab", verbose=False
            )
        try:
            viser_compat.check_server(server, serve_record)
        except viser_compat.ViserCompatError:
            server.stop()
            raise
        bound = int(server.get_port())
        if self.port != 0 and bound != self.port:  # lost a race for the port: viser moved on
            server.stop()
            raise PortInUseError(self.host, self.port)
        self.port = bound
        try:
            guard_server_messages(server, share=self.share)
        except viser_compat.ViserCompatError:
            server.stop()
            raise
        self._policy = OriginPolicy(self.host, bound, self.allow_origins)
        self._server = server
        if self.share:
            # viser's public API; blocks until the tunnel is up (viser prints the URL).
            threading.Thread(target=server.request_share_url, name="share-url", daemon=True).start()
        server.scene.set_up_direction("+z")
        configure_lighting(server.scene)  # before any page loads (viewer.scene.lighting)
        server.on_client_connect(self._on_connect)
        server.on_client_disconnect(self._on_disconnect)
        # A tab that closes between two frames makes viser warn once per queued pose update;
        # the session is closed right after by on_client_disconnect, so that is noise.
        warnings.filterwarnings(
            "ignore", message=r"Queued a \w+ on a closed connection", category=UserWarning
        )
        if self.compute_processes and self._pool is None:
            self._pool = ComputePool()
            # The workers start (warm, from the fork server) while the first tab connects.
            threading.Thread(target=self._pool.warm, name="compute-warm", daemon=True).start()
        self._stop.clear()
        self._loop_thread = threading.Thread(target=self._loop, name="viewer-loop", daemon=True)
        self._loop_thread.start()

    def stop(self) -> None:
        """Stop the loop, cancel every compute and export, close the sessions, stop the server.

        Returns within about 2 s even with computes running and clients connected (each
        client gets at most 1 s to answer the close frame).
        """
        self._stop.set()
        with self._lock:
            sessions = list(self._sessions.values())
            self._sessions.clear()
        for s in sessions:
            s.close()  # cancels its compute and export (tokens set)
        if self._loop_thread is not None:
            self._loop_thread.join(timeout=1.0)
            self._loop_thread = None
        if self._server is not None:
            self._server.stop()
            self._server = None
        deadline = time.monotonic() + CANCEL_WAIT_S
        for s in sessions:  # cancelled kernels return within ~0.1 s; don't exit under them
            s.wait_stopped(max(0.0, deadline - time.monotonic()))
        if self._pool is not None:
            self._pool.close()  # the workers exit once their cancelled computes return
            self._pool = None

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
        if self._stop.is_set():
            return
        holder: list[Session] = []

        def on_refused(what: str, reason: str) -> None:
            if holder:
                holder[0].refuse_input(f"{what}: {reason}")

        # Before the session builds its controls: no message reaches them unchecked.
        guard_client_messages(client, on_refused=on_refused, max_render=self.max_render)
        token = (
            presented_token(connection_path(self._server, client.client_id))
            if self.broadcast is not None
            else None
        )
        try:
            session = Session(
                client,
                self.scenario,
                model=self._model,
                preset=self._preset,
                ledger=self.ledger,
                broadcast=self.broadcast,
                lecturer_token=token,
                pool=self._pool,
            )
        except Exception:
            log.exception("could not build the session of client %s", client.client_id)
            raise
        holder.append(session)
        with self._changed:
            if self._stop.is_set():  # stopping meanwhile: don't keep it
                session.close()
                return
            self._sessions[client.client_id] = session
            self._changed.notify_all()

    def _on_disconnect(self, client: Any) -> None:
        with self._changed:
            session = self._sessions.pop(client.client_id, None)
            self._changed.notify_all()
        if session is not None:
            session.close()
            # Its trajectory is freed once the compute/export threads let go of it.
            threading.Thread(
                target=self._trim_after, args=(session,), name="trim", daemon=True
            ).start()

    def _trim_after(self, session: Session) -> None:
        """Free a closed tab's memory once its threads let go of it.

        The session's parts refer to each other, so its trajectory goes only with a cyclic
        collection; the computes run in worker processes, so this process allocates too little
        for Python's collector to run a full collection soon (a closed tab's largest case stayed
        resident: tests/test_memory.py). Trims coalesce: one queued trim covers every tab
        closed before it starts.
        """
        session.wait_stopped(5.0)
        with self._lock:
            if self._trim_queued:
                return
            self._trim_queued = True
        with self._trim_lock:
            with self._lock:
                self._trim_queued = False
            gc.collect()
            release_free_memory()

    # ---- the loop ------------------------------------------------------------------------

    def _loop(self) -> None:
        period = 1.0 / FRAME_RATE_HZ
        next_time = time.perf_counter()
        stats_since, rounds, busy = next_time, 0, 0.0  # loop figures, logged at DEBUG
        held_before = 0
        while not self._stop.is_set():
            now = time.perf_counter()
            sessions = self.sessions
            with loopsafe.one_wakeup():  # one event-loop wake-up per round, not one per tab
                for session in sessions.values():
                    try:
                        session.tick(now)
                    except Exception:  # one broken tab must not stop the others
                        log.exception("tick failed for client %s", session.client.client_id)
            end = time.perf_counter()
            rounds, busy = rounds + 1, busy + (end - now)
            if end - stats_since >= 10.0:
                held = sum(s.held_frames for s in sessions.values())
                log.debug(
                    "loop: %d tabs, %.1f rounds/s, %.2f ms per round, %.0f frames/s held",
                    len(sessions),
                    rounds / (end - stats_since),
                    busy / rounds * 1e3,
                    max(0, held - held_before) / (end - stats_since),  # tabs may have left
                )
                held_before = held
                stats_since, rounds, busy = end, 0, 0.0
            next_time += period
            delay = next_time - time.perf_counter()
            if delay < -period:  # fell behind (e.g. many tabs): don't try to catch up
                next_time = time.perf_counter()
                delay = 0.0
            if delay > 0:
                self._stop.wait(delay)


def _configure_logging() -> None:
    """INFO and above of the viewer's loggers to stderr, unless the caller configured logging."""
    if logging.getLogger().handlers:
        return
    viewer_log = logging.getLogger("attitude_lab.viewer")
    if not viewer_log.handlers:
        handler = logging.StreamHandler(sys.stderr)
        handler.setFormatter(logging.Formatter("attitude view: %(levelname)s: %(message)s"))
        viewer_log.addHandler(handler)
        # ATTITUDE_LOG_LEVEL=DEBUG shows the loop's figures (benchmarks); INFO by default.
        level = os.environ.get("ATTITUDE_LOG_LEVEL", "INFO").upper()
        viewer_log.setLevel(level if level in logging.getLevelNamesMapping() else logging.INFO)


class _Stop(BaseException):
    """Raised in the main thread by the SIGTERM handler (like KeyboardInterrupt for SIGINT)."""


def _watchdog(grace_s: float) -> None:
    """End the process with status 0 if a clean shutdown is still not done after ``grace_s``."""

    def run() -> None:
        time.sleep(grace_s)
        log.warning("shutdown took longer than %.1f s; exiting now", grace_s)
        with contextlib.suppress(Exception):
            sys.stdout.flush()
            sys.stderr.flush()
        os._exit(0)

    threading.Thread(target=run, name="shutdown-watchdog", daemon=True).start()


def serve(
    scenario: Scenario | None = None,
    *,
    host: str = "127.0.0.1",
    port: int = 8080,
    allow_origins: Iterable[str] = (),
    lecturer: bool = False,
    share: bool = False,
    max_tabs_per_address: int = ratelimit.MAX_TABS_PER_ADDRESS,
    lecturer_link_file: str | None = None,
) -> None:
    """Run the app until Ctrl-C or SIGTERM: prints ``Attitude Lab running at http://HOST:PORT``.

    ``lecturer``: then prints the one-time lecturer link (:mod:`viewer.server.broadcast`) on the
    next
    line, and a new one whenever the lecturer's tab closes; it is printed nowhere else. When
    stdout is not a terminal, or with ``lecturer_link_file`` (``--lecturer-link-file``), the
    link goes to a file only the user can read and the line says where
    (:mod:`viewer.server.lecturer_link`; ``"-"`` prints it anyway).
    ``share``: opens viser's public share tunnel (a URL reachable from the internet, printed
    by viser); without it no client can ask for one.

    On SIGINT or SIGTERM it prints "Stopping Attitude Lab", stops every compute and export and
    returns normally (further signals are ignored meanwhile); the whole shutdown is bounded by
    :data:`SHUTDOWN_GRACE_S`. ``allow_origins``: extra page origins allowed to open a websocket
    (see :mod:`viewer.server.security`).
    """
    _configure_logging()
    app = ViewerApp(
        scenario,
        host=host,
        port=port,
        allow_origins=allow_origins,
        lecturer=lecturer,
        share=share,
        max_tabs_per_address=max_tabs_per_address,
        on_lecturer_link=lambda link: sinks[0].publish(link, new=True) if sinks else None,
    )
    sinks: list[LinkSink] = []  # where the links go: chosen once the port is bound
    stopping = threading.Event()

    def on_signal(signum: int, _frame: Any) -> None:
        if stopping.is_set():
            return  # a second Ctrl-C while stopping: the watchdog bounds the wait anyway
        stopping.set()
        raise KeyboardInterrupt if signum == signal.SIGINT else _Stop()

    main = threading.current_thread() is threading.main_thread()
    previous = {}
    if main:
        for sig in (signal.SIGINT, signal.SIGTERM):
            previous[sig] = signal.signal(sig, on_signal)
    try:
        try:
            app.start()
            if lecturer:
                sinks.append(LinkSink(lecturer_link_file, port=app.port))
            print(f"Attitude Lab running at {app.url}", flush=True)
            if app.lecturer_link is not None and sinks:
                sinks[0].publish(app.lecturer_link)
            while True:
                time.sleep(3600)
        except (KeyboardInterrupt, _Stop):
            stopping.set()
            _watchdog(SHUTDOWN_GRACE_S)
            print("Stopping Attitude Lab", file=sys.stderr, flush=True)
        finally:
            stopping.set()
            for sink in sinks:  # first: the link is dead once stopping, even if cut short
                sink.close()
            app.stop()
    except (KeyboardInterrupt, _Stop):  # a signal landed inside stop(): it is done enough
        pass
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)

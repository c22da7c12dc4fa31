"""The one boundary to the internals of viser, websockets and asyncio (docs/viser.md).

Everything the viewer does with a private attribute of viser (or of the websockets server viser
starts, or of ``asyncio.Event``) is here and nowhere else; ``tests/test_viser_compat.py``
checks that with an AST scan. Each internal is declared in :data:`INTERNALS` (name, which hook
relies on it, what for, and its :class:`Kind`) with a probe against the installed packages, and
:func:`check` runs every probe when the server starts (``ViewerApp.start``):

* a missing **security** internal (the client message guard, the message gate that
  rate-limits every connection, the HTTP Host/Origin check and the websocket ``max_size`` cap,
  the upload cap) raises :class:`ViserCompatError`, which names the
  viser and websockets versions and the internal: the server does not start rather than serve
  unguarded (fail closed);
* a missing **performance** internal (fast pose writes, the one-wake-up batching, the loop-safe
  event, the frame backlog) or **feature** internal (the lecturer link) turns its hook off, with
  exactly one warning per hook and process; the callers then use viser's public API.

After the server is built, :func:`check_server` confirms on the live objects what the static
probes could only read from the classes (the websockets ``serve`` hook really ran, the
registries are dicts); until it has passed, the app's Host/Origin policy refuses every request.

Tested with viser 1.1.x and websockets 16.1.x (pinned in pyproject.toml). Each function below
says which internal it uses; docs/viser.md lists what should go upstream instead.
"""

from __future__ import annotations

import asyncio
import contextlib
import dataclasses
import enum
import functools
import importlib
import importlib.metadata
import inspect
import logging
import threading
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

__all__ = [
    "HOOKS",
    "INTERNALS",
    "WS_MAX_BYTES",
    "Internal",
    "Kind",
    "LoopSafeEvent",
    "ServeRecord",
    "ViserCompatError",
    "check",
    "check_server",
    "coalesce_key",
    "connection_closed",
    "connection_path",
    "enabled",
    "forget_upload",
    "frame_pending",
    "gui_input_handle",
    "guard_render_replies",
    "install_loopsafe",
    "install_message_gate",
    "message_gate_installed",
    "missing",
    "one_wakeup",
    "set_position",
    "set_prop",
    "set_wxyz",
    "versions",
    "wrap_client_handlers",
    "wrap_server_handlers",
    "wrapped_serve",
]

log = logging.getLogger(__name__)

#: Largest websocket message a client may ever send [bytes]: viser 1.1's own 50 MiB (a rendered
#: frame for ``client.get_render`` comes back in one message; the app passes a smaller cap,
#: viewer.server.security.ws_max_bytes), enforced even if viser stops passing it
#: (websockets' default would then be 1 MiB and renders would fail; an unbounded size would
#: let one client exhaust the server's memory).
WS_MAX_BYTES = 50 * 1024 * 1024


class Kind(enum.Enum):
    """What happens when an internal is missing (module docstring)."""

    SECURITY = "security"  # the server refuses to start
    PERFORMANCE = "performance"  # one warning, viser's public API instead
    FEATURE = "feature"  # one warning, the feature is off (it then refuses, never opens)


class ViserCompatError(RuntimeError):
    """A security hook of the adapter is missing from the installed viser/websockets."""


@dataclass(frozen=True)
class Internal:
    """One private attribute (or private module) the adapter relies on.

    ``hook`` names the behaviour that needs it (:data:`HOOKS`), ``where`` the modules whose
    behaviour it carries, ``probe`` returns True when the installed packages still have it,
    ``attrs`` are the names the code uses and ``module`` the one source file that uses them.
    """

    name: str
    hook: str
    kind: Kind
    where: str
    why: str
    probe: Callable[[], bool] = dataclasses.field(compare=False, repr=False)
    #: The attribute (or private module) names used: only :data:`module` may touch them
    #: (``tests/test_viser_compat.py`` scans the sources).
    attrs: tuple[str, ...] = ()
    module: str = "viewer/server/viser_compat.py"


# --------------------------------------------------------------------------------------------
# Probes: read the installed packages without starting anything
# --------------------------------------------------------------------------------------------


def _module(name: str) -> Any:
    try:
        return importlib.import_module(name)
    except ImportError:
        return None


def _attr(module: str, *path: str) -> Any:
    obj = _module(module)
    for part in path:
        obj = getattr(obj, part, None)
    return obj


def _source(obj: Any) -> str:
    try:
        return inspect.getsource(obj)
    except (OSError, TypeError):
        return ""


def _assigns(module: str, cls: str, attr: str) -> bool:
    """``cls.__init__`` (in ``module``) assigns ``self.<attr>``."""
    init = getattr(_attr(module, cls), "__init__", None)
    return f"self.{attr} =" in _source(init) or f"self.{attr}:" in _source(init)


def _reads(module: str, qualname: str, text: str) -> bool:
    """The source of ``qualname`` in ``module`` contains ``text`` (viser still uses it)."""
    return text in _source(_attr(module, *qualname.split(".")))


def _fields(module: str, cls: str, *names: str) -> bool:
    fields = getattr(_attr(module, cls), "__dataclass_fields__", None)
    return isinstance(fields, dict) and all(n in fields for n in names)


def _has(module: str, cls: str, *names: str) -> bool:
    obj = _attr(module, cls)
    return obj is not None and all(hasattr(obj, n) for n in names)


def _params(fn: Any) -> tuple[str, ...]:
    try:
        return tuple(inspect.signature(fn).parameters)
    except (TypeError, ValueError):
        return ()


def _serve_takes(*params: str) -> bool:
    serve = _attr("websockets.asyncio.server", "serve")
    if not isinstance(serve, type):
        return False
    try:
        signature = inspect.signature(serve)
    except (TypeError, ValueError):
        return False
    return all(p in signature.parameters for p in params)


def _event_internals() -> bool:
    event = asyncio.Event()
    return all(hasattr(event, n) for n in ("_value", "_waiters", "_loop"))


def _pool_queue_reader() -> bool:
    import multiprocessing.queues  # here: only this probe needs it

    return "self._reader" in _source(multiprocessing.queues.Queue.__init__) and (
        "_result_queue" in _source(_attr("concurrent.futures.process", "ProcessPoolExecutor"))
    )


_INFRA = "viser.infra._infra"
_BUFFER = "viser.infra._async_message_buffer"
_VISER = "viser._viser"
_GUI = "viser._gui_api"
_MSGS = "viser._messages"
_SCENE = "viser._scene_handles"
_PROPS = "viser._assignable_props_api"

_S, _P, _F = Kind.SECURITY, Kind.PERFORMANCE, Kind.FEATURE
_SEC = "viewer/server/security.py"
_POSE = "viewer/server/fastpose.py (viewer/scene/views.py, viewer/tab/session.py)"
_LOOP = "viewer/server/loopsafe.py (viewer/app.py)"

#: Every internal the viewer relies on (docs/viser.md explains each one).
INTERNALS: tuple[Internal, ...] = (
    # ---- security: the server does not start without them ----------------------------------
    Internal(
        "websockets.asyncio.server.serve (class, process_request=, max_size=)",
        "http_guard",
        _S,
        f"{_SEC} guarded_websockets",
        "Host/Origin check of every HTTP request and websocket upgrade, and the max_size cap: "
        "viser offers no request hook, so the serve class viser calls is wrapped while the "
        "server is built",
        lambda: _serve_takes("process_request", "max_size"),
        attrs=(),
    ),
    Internal(
        "viser.infra._infra.WebsockServer._start: websockets.asyncio.server.serve(...)",
        "http_guard",
        _S,
        f"{_SEC} guarded_websockets",
        "viser must look serve up on the websockets module at start, or the wrapper is never "
        "used (check_server confirms it ran)",
        lambda: "websockets.asyncio.server.serve(" in _source(_module(_INFRA)),
        attrs=(),
    ),
    Internal(
        "viser.ClientHandle._websock_connection",
        "message_guard",
        _S,
        f"{_SEC} guard_client_messages",
        "the tab's connection, whose incoming handlers the guard wraps",
        lambda: _assigns(_VISER, "ClientHandle", "_websock_connection"),
        attrs=("_websock_connection",),
    ),
    Internal(
        "viser.infra.WebsockMessageHandler._incoming_handlers",
        "message_guard",
        _S,
        f"{_SEC} guard_client_messages",
        "viser dispatches client messages through this dict; the guard's checks run first "
        "(viser has no message-validation hook)",
        lambda: (
            _assigns(_INFRA, "WebsockMessageHandler", "_incoming_handlers")
            and _reads(
                _INFRA, "WebsockMessageHandler._handle_incoming_message", "self._incoming_handlers"
            )
        ),
        attrs=("_incoming_handlers",),
    ),
    Internal(
        "viser._messages.GuiUpdateMessage (uuid, updates)",
        "message_guard",
        _S,
        f"{_SEC} guard_client_messages",
        "the message type of a control's new value, checked before any callback",
        lambda: _fields(_MSGS, "GuiUpdateMessage", "uuid", "updates"),
        attrs=("_messages", "GuiUpdateMessage"),
    ),
    Internal(
        "viser._gui_api.GuiApi._gui_input_handle_from_uuid",
        "message_guard",
        _S,
        f"{_SEC} _ClientGuard.gui_problem",
        "the control a GuiUpdateMessage names (its type and options decide what is valid)",
        lambda: _assigns(_GUI, "GuiApi", "_gui_input_handle_from_uuid"),
        attrs=("_gui_input_handle_from_uuid",),
    ),
    Internal(
        "viser._messages.FileTransferStartUpload (transfer_uuid, size_bytes, part_count)",
        "upload_cap",
        _S,
        f"{_SEC} _ClientGuard.upload_start_problem",
        "an upload declares its size here; refused above 1 MB before a byte is buffered",
        lambda: _fields(
            _MSGS, "FileTransferStartUpload", "transfer_uuid", "size_bytes", "part_count"
        ),
        attrs=("FileTransferStartUpload",),
    ),
    Internal(
        "viser._messages.FileTransferPart (transfer_uuid, content)",
        "upload_cap",
        _S,
        f"{_SEC} _ClientGuard.upload_part_problem",
        "the parts are counted so an upload cannot exceed what it declared",
        lambda: _fields(_MSGS, "FileTransferPart", "transfer_uuid", "content"),
        attrs=("FileTransferPart",),
    ),
    Internal(
        "viser._gui_api.GuiApi._current_file_upload_states",
        "upload_cap",
        _S,
        f"{_SEC} _ClientGuard.upload_part_problem",
        "what viser buffered of a refused upload is dropped (else kept until disconnect)",
        lambda: _assigns(_GUI, "GuiApi", "_current_file_upload_states"),
        attrs=("_current_file_upload_states",),
    ),
    Internal(
        "viser.ViserServer._websock_server._incoming_handlers[ShareUrlRequest, ShareUrlDisconnect]",
        "share_guard",
        _S,
        f"{_SEC} guard_server_messages",
        "viser opens a public share tunnel for any client that sends ShareUrlRequest (its "
        "server-level handler); refused unless the operator started with --share",
        lambda: (
            _assigns(_VISER, "ViserServer", "_websock_server")
            and _assigns(_INFRA, "WebsockMessageHandler", "_incoming_handlers")
            and _has(_MSGS, "ShareUrlRequest")
            and _has(_MSGS, "ShareUrlDisconnect")
            and "ShareUrlRequest" in _source(_attr(_VISER, "ViserServer", "__init__"))
        ),
        attrs=("ShareUrlRequest", "ShareUrlDisconnect"),
    ),
    Internal(
        "viser.infra._infra._message_consumer(websocket, handle_message, message_class), "
        "looked up by WebsockServer._background_worker's ws_handler for each connection",
        "message_gate",
        _S,
        "viewer/server/ratelimit.py gate (installed by install_message_gate)",
        "every frame a tab sends passes the per-connection rate limit, the coalescing of "
        "control values and the malformed-frame check before viser deserialises or "
        "dispatches it (viser has no hook between the socket and its handlers)",
        lambda: (
            _params(_attr(_INFRA, "_message_consumer"))
            == ("websocket", "handle_message", "message_class")
            and _reads(
                _INFRA,
                "WebsockServer._background_worker",
                "_message_consumer(connection, handle_incoming, message_class)",
            )
        ),
        attrs=("_message_consumer",),
    ),
    Internal(
        "viser._messages.GuiUpdateMessage (uuid, updates), coalesced by the gate",
        "message_gate",
        _S,
        "viewer/server/ratelimit.py gate (coalesce_key)",
        "a control's pending value updates are coalesced to the newest before dispatch",
        lambda: _fields(_MSGS, "GuiUpdateMessage", "uuid", "updates"),
        attrs=("_messages", "GuiUpdateMessage"),
    ),
    Internal(
        "viser._messages.GetRenderResponseMessage (payload, render_uuid); ClientHandle."
        "get_render registers its handler after the guard's and treats an empty payload as "
        "a failed capture",
        "message_guard",
        _S,
        f"{_SEC} _ClientGuard.render_reply_problem",
        "a render reply's declared image size is checked before viser decodes it; a refused "
        "reply's payload is emptied (viser's own failure sentinel), so it is never decoded",
        lambda: (
            _fields(_MSGS, "GetRenderResponseMessage", "payload", "render_uuid")
            and _reads(_VISER, "ClientHandle.get_render", "register_handler(")
            and _reads(_VISER, "ClientHandle.get_render", "len(payload) == 0")
            and _reads(_INFRA, "WebsockMessageHandler.register_handler", ".append(")
        ),
        attrs=("GetRenderResponseMessage",),
    ),
    # ---- performance: one warning, then viser's public API ---------------------------------
    Internal(
        "viser.infra._async_message_buffer.AsyncMessageBuffer (message_event)",
        "loopsafe_event",
        _P,
        f"{_LOOP} install",
        "buffers get an Event whose set() may run in any thread (asyncio.Event.set is not "
        "thread-safe: 'deque mutated during iteration' under classroom load)",
        lambda: _fields(_BUFFER, "AsyncMessageBuffer", "message_event"),
        attrs=("AsyncMessageBuffer", "message_event", "_async_message_buffer"),
    ),
    Internal(
        "asyncio.Event._value, asyncio.Event._waiters, asyncio.Event._loop",
        "loopsafe_event",
        _P,
        f"{_LOOP} LoopSafeEvent",
        "LoopSafeEvent raises the flag without waking waiters from another thread",
        _event_internals,
        attrs=("_waiters",),
    ),
    Internal(
        "AsyncMessageBuffer.atomic_end, atomic_counter, buffer_lock, event_loop",
        "one_wakeup",
        _P,
        f"{_LOOP} one_wakeup",
        "the animation loop wakes viser's event loop once per round, not once per tab",
        lambda: (
            _has(_BUFFER, "AsyncMessageBuffer", "atomic_end")
            and _fields(
                _BUFFER, "AsyncMessageBuffer", "atomic_counter", "buffer_lock", "event_loop"
            )
        ),
        attrs=("atomic_end", "atomic_counter", "buffer_lock"),
    ),
    Internal(
        "viser.ClientHandle._websock_connection.get_message_buffer().done",
        "connection_state",
        _P,
        f"{_POSE} connection_closed",
        "a tab whose socket closed is not written to before its disconnect callback ran",
        lambda: (
            _assigns(_VISER, "ClientHandle", "_websock_connection")
            and _has(_INFRA, "WebsockClientConnection", "get_message_buffer")
            and _fields(_BUFFER, "AsyncMessageBuffer", "done")
        ),
        attrs=("get_message_buffer",),
    ),
    Internal(
        "AsyncMessageBuffer.generator_cursors, AsyncMessageBuffer.message_counter",
        "frame_backlog",
        _P,
        f"{_POSE} frame_pending",
        "a tab's frame is skipped while its previous one is still unsent",
        lambda: _fields(_BUFFER, "AsyncMessageBuffer", "generator_cursors", "message_counter"),
        attrs=("generator_cursors", "message_counter"),
    ),
    Internal(
        "SceneNodeHandle._impl (wxyz, position, removed, name, api), "
        "SceneApi._queue_scene_message, _messages.SetOrientationMessage/SetPositionMessage",
        "fast_pose",
        _P,
        f"{_POSE} set_wxyz, set_position",
        "per-frame poses skip the public setter's casts, comparisons and copies",
        lambda: (
            _fields(_SCENE, "_SceneNodeHandleState", "wxyz", "position", "removed", "name")
            and _has("viser._scene_api", "SceneApi", "_queue_scene_message")
            and _has(_MSGS, "SetOrientationMessage")
            and _has(_MSGS, "SetPositionMessage")
        ),
        attrs=("_impl", "_queue_scene_message", "SetOrientationMessage", "SetPositionMessage"),
    ),
    Internal(
        "AssignablePropsBase._impl.props, _queue_update, _prop_hints, _on_prop_assigned",
        "fast_props",
        _P,
        f"{_POSE} set_prop",
        "per-frame line points and per-second plot data are sent as computed",
        lambda: (
            _has(_PROPS, "AssignablePropsBase", "_prop_hints", "_on_prop_assigned")
            and _has(_SCENE, "SceneNodeHandle", "_queue_update")
        ),
        attrs=("_impl", "_queue_update", "_prop_hints", "_on_prop_assigned"),
    ),
    Internal(
        "concurrent.futures.ProcessPoolExecutor._call_queue/_result_queue._reader",
        "pool_pipes",
        _P,
        "viewer/compute/executor_compat.py pipe_readers, for compute/pool.py _widen_pipes (not "
        "routed here: the compute layer is below the server layer; declared and probed here)",
        "the result pipe is enlarged to 1 MiB (a result crosses it in 3 reads, not dozens)",
        _pool_queue_reader,
        attrs=("_call_queue", "_result_queue", "_reader"),
        module="viewer/compute/executor_compat.py",
    ),
    Internal(
        "concurrent.futures.ProcessPoolExecutor._executor_manager_thread",
        "pool_join",
        _P,
        "viewer/compute/executor_compat.py manager_thread, for compute/pool.py _Lane.close "
        "(not routed here, as above)",
        "the closed pool's manager thread is joined (CPython gh-125451 at exit)",
        lambda: (
            "self._executor_manager_thread"
            in _source(_attr("concurrent.futures.process", "ProcessPoolExecutor"))
        ),
        attrs=("_executor_manager_thread",),
        module="viewer/compute/executor_compat.py",
    ),
    # ---- feature: one warning, the feature is off ------------------------------------------
    Internal(
        "viser.ViserServer._websock_server._live_connections[client_id].request.path",
        "lecturer_link",
        _F,
        "viewer/server/broadcast.py connection_path",
        "the lecturer's one-time token is the path of the tab's websocket request",
        lambda: (
            _assigns(_VISER, "ViserServer", "_websock_server")
            and _assigns(_INFRA, "WebsockServer", "_live_connections")
        ),
        attrs=("_websock_server", "_live_connections"),
    ),
)

#: Hook -> what the viewer does without it (the one warning says this).
HOOKS: Mapping[str, str] = {
    "http_guard": "refuses to start",
    "message_guard": "refuses to start",
    "upload_cap": "refuses to start",
    "share_guard": "refuses to start",
    "message_gate": "refuses to start",
    "loopsafe_event": "keeps viser's asyncio.Event (a rare 'deque mutated' error under load)",
    "one_wakeup": "wakes viser's event loop once per tab and frame",
    "connection_state": "writes to a closing tab until its disconnect callback runs",
    "frame_backlog": "queues every frame even while the previous one is unsent",
    "fast_pose": "writes poses through viser's public setters",
    "fast_props": "writes line points and plot data through viser's public setters",
    "pool_pipes": "keeps the default 64 KiB result pipe (compute/pool.py falls back on its own)",
    "pool_join": "does not join the closed pool's manager thread (compute/pool.py skips it)",
    "lecturer_link": "cannot read the lecturer link's token: the lecturer role stays unclaimed",
}

_disabled: set[str] = set()
_warned: set[str] = set()
_state_lock = threading.Lock()


def versions() -> str:
    """``"viser X, websockets Y"`` as installed."""
    out = []
    for dist in ("viser", "websockets"):
        try:
            out.append(f"{dist} {importlib.metadata.version(dist)}")
        except importlib.metadata.PackageNotFoundError:
            out.append(f"{dist} (not installed)")
    return ", ".join(out)


def missing(kind: Kind | None = None) -> list[Internal]:
    """The declared internals whose probe fails with the installed packages."""
    out = []
    for internal in INTERNALS:
        if kind is not None and internal.kind is not kind:
            continue
        try:
            present = bool(internal.probe())
        except Exception:  # a probe that cannot even look: the internal is not as declared
            present = False
        if not present:
            out.append(internal)
    return out


def enabled(hook: str) -> bool:
    """Whether ``hook`` (a key of :data:`HOOKS`) may use its internals."""
    return hook not in _disabled


def _refuse(what: Sequence[str]) -> ViserCompatError:
    return ViserCompatError(
        f"refusing to start the viewer: {versions()} lacks what its security relies on: "
        + "; ".join(what)
        + ". Install the tested versions (pyproject.toml: viser>=1.1.1,<1.2) or update "
        "viewer/server/viser_compat.py (docs/viser.md)."
    )


def _disable(hook: str, internals: Sequence[str]) -> None:
    with _state_lock:
        _disabled.add(hook)
        first = hook not in _warned
        _warned.add(hook)
    if first:
        log.warning(
            "%s: %s is missing (%s); the viewer %s",
            versions(),
            "; ".join(internals),
            hook,
            HOOKS.get(hook, "goes without it"),
        )


def check() -> None:
    """Probe every declared internal (module docstring).

    ``ViserCompatError`` naming the versions and the internals if a security one is missing;
    a missing performance or feature internal disables its hook with one warning.
    """
    gone = missing()
    security = [f"{i.name} ({i.hook}, used by {i.where})" for i in gone if i.kind is Kind.SECURITY]
    if security:
        raise _refuse(security)
    by_hook: dict[str, list[str]] = {}
    for internal in gone:
        by_hook.setdefault(internal.hook, []).append(internal.name)
    for hook, names in by_hook.items():
        _disable(hook, names)


@dataclass
class ServeRecord:
    """What :func:`wrapped_serve` saw: how many websockets servers it wrapped."""

    wrapped: int = 0


def check_server(server: Any, serve: ServeRecord) -> None:
    """Confirm on the built ``viser.ViserServer`` what :func:`check` read from the classes.

    ``ViserCompatError`` if the websockets serve hook never ran (viser started its server
    another way, so no request was checked) or a security registry is not where it was
    declared; the caller stops the server then.
    """
    problems = []
    if serve.wrapped < 1:
        problems.append("websockets.asyncio.server.serve was not called through the guard")
    if not isinstance(getattr(server.gui, "_gui_input_handle_from_uuid", None), dict):
        problems.append("GuiApi._gui_input_handle_from_uuid on the server's GuiApi")
    if not isinstance(getattr(server.gui, "_current_file_upload_states", None), dict):
        problems.append("GuiApi._current_file_upload_states on the server's GuiApi")
    if not message_gate_installed():
        problems.append("viser.infra._infra._message_consumer is not the message gate")
    if problems:
        raise _refuse(problems)
    live = getattr(getattr(server, "_websock_server", None), "_live_connections", None)
    if not isinstance(live, dict):
        _disable("lecturer_link", ["ViserServer._websock_server._live_connections"])


# --------------------------------------------------------------------------------------------
# http_guard: the websockets server viser starts (security)
# --------------------------------------------------------------------------------------------

_serve_lock = threading.RLock()  # reentrant: the lecturer pages' wrapper nests the guard's


@contextlib.contextmanager
def wrapped_serve(
    wrap: Callable[[Callable[..., Any] | None], Callable[..., Any]],
    *,
    max_size: int | None = None,
) -> Iterator[ServeRecord]:
    """While active, websockets servers started in this process use ``wrap(process_request)``.

    Internal: ``websockets.asyncio.server.serve``, which viser 1.1 calls from its own thread
    before ``ViserServer`` returns; it is replaced by a subclass for the duration, serialised by
    a lock. ``wrap`` gets viser's ``process_request`` (the file server, or None) and returns
    the one to use. ``max_size`` [bytes] caps the websocket message size (viser's value or
    this, whichever is smaller; this if viser passes none). The record counts the servers
    wrapped (:func:`check_server`).
    """
    import websockets.asyncio.server as ws_server  # here: loaded with viser's server only

    record = ServeRecord()
    original = ws_server.serve

    class WrappedServe(original):  # type: ignore[valid-type, misc]
        def __init__(self, *args: Any, process_request: Any = None, **kwargs: Any) -> None:
            if max_size is not None:
                given = kwargs.get("max_size")
                kwargs["max_size"] = max_size if given is None else min(int(given), max_size)
            record.wrapped += 1
            super().__init__(*args, process_request=wrap(process_request), **kwargs)

    with _serve_lock:
        # setattr: a module attribute that is a class (mypy refuses plain assignment).
        setattr(ws_server, "serve", WrappedServe)  # noqa: B010
        try:
            yield record
        finally:
            setattr(ws_server, "serve", original)  # noqa: B010


def connection_path(server: Any, client_id: int) -> str | None:
    """The websocket request path of viser client ``client_id`` (None if unknown).

    Internal: ``ViserServer._websock_server._live_connections`` (hook ``lecturer_link``).
    """
    if not enabled("lecturer_link"):
        return None
    live = getattr(getattr(server, "_websock_server", None), "_live_connections", None)
    if not isinstance(live, dict):
        _disable("lecturer_link", ["ViserServer._websock_server._live_connections"])
        return None
    path = getattr(getattr(live.get(client_id), "request", None), "path", None)
    return path if isinstance(path, str) else None


# --------------------------------------------------------------------------------------------
# message_guard, upload_cap: a tab's incoming messages (security)
# --------------------------------------------------------------------------------------------

#: The client messages the guard checks, by the name the checks are given under.
GUARDED_MESSAGES = {
    "gui_update": "GuiUpdateMessage",
    "upload_start": "FileTransferStartUpload",
    "upload_part": "FileTransferPart",
}


def wrap_client_handlers(
    client: Any,
    checks: Mapping[str, Callable[[Any], str | None]],
) -> None:
    """Run ``checks[kind](message)`` before viser's own handlers of the tab's messages.

    ``checks`` is keyed by :data:`GUARDED_MESSAGES`; a check returns None to let the message
    through, else a reason (the message is dropped). A check that raises drops it too.
    Internals: ``ClientHandle._websock_connection._incoming_handlers`` and ``viser._messages``.
    ``ViserCompatError`` (fail closed: the caller builds no session for this tab) if they are
    missing or viser registered no handler of a guarded kind (it would then handle it
    elsewhere, unchecked).
    """
    msgs = _module(_MSGS)
    conn = getattr(client, "_websock_connection", None)
    handlers = getattr(conn, "_incoming_handlers", None)
    if msgs is None or not isinstance(handlers, dict):
        raise _refuse(["ClientHandle._websock_connection._incoming_handlers on a live tab"])
    for kind, check_fn in checks.items():
        cls = getattr(msgs, GUARDED_MESSAGES[kind], None)
        originals = list(handlers.get(cls, [])) if cls is not None else []
        if not originals:
            raise _refuse([f"viser's handler of {GUARDED_MESSAGES[kind]} on a live tab"])
        handlers[cls] = [_guarded_handler(check_fn, originals)]


#: The messages viser handles on the server (not the tab's connection), guarded the same way.
GUARDED_SERVER_MESSAGES = {
    "share_request": "ShareUrlRequest",
    "share_disconnect": "ShareUrlDisconnect",
}


def wrap_server_handlers(
    server: Any,
    checks: Mapping[str, Callable[[Any, Any], str | None]],
) -> None:
    """Run ``checks[kind](client_id, message)`` before viser's server-level handlers.

    ``checks`` is keyed by :data:`GUARDED_SERVER_MESSAGES`; None lets the message through, a
    reason drops it. viser dispatches every client message to the server's handlers as well as
    the tab's; the share-tunnel requests are handled there. Internals:
    ``ViserServer._websock_server._incoming_handlers`` and ``viser._messages``.
    ``ViserCompatError`` (fail closed: the caller stops the server) if they are missing or
    viser registered no handler of a guarded kind there (it would handle it elsewhere).
    """
    msgs = _module(_MSGS)
    handlers = getattr(getattr(server, "_websock_server", None), "_incoming_handlers", None)
    if msgs is None or not isinstance(handlers, dict):
        raise _refuse(["ViserServer._websock_server._incoming_handlers"])
    for kind, check_fn in checks.items():
        cls = getattr(msgs, GUARDED_SERVER_MESSAGES[kind], None)
        originals = list(handlers.get(cls, [])) if cls is not None else []
        if not originals:
            raise _refuse([f"viser's server handler of {GUARDED_SERVER_MESSAGES[kind]}"])
        handlers[cls] = [_guarded_server_handler(check_fn, originals)]


def _guarded_server_handler(
    check_fn: Callable[[Any, Any], str | None], originals: list[Callable[..., Any]]
) -> Callable[..., Any]:
    async def handler(client_id: Any, message: Any) -> None:
        try:
            problem = check_fn(client_id, message)
        except Exception:  # refuse rather than pass on unchecked
            log.debug("message check failed", exc_info=True)
            return
        if problem is not None:
            return
        for cb in originals:
            result = cb(client_id, message)
            if inspect.isawaitable(result):
                await result

    return handler


def _guarded_handler(
    check_fn: Callable[[Any], str | None], originals: list[Callable[..., Any]]
) -> Callable[..., Any]:
    async def handler(client_id: Any, message: Any) -> None:
        try:
            problem = check_fn(message)
        except Exception:  # a malformed message: refuse it rather than crash the handler
            log.debug("message check failed", exc_info=True)
            return
        if problem is not None:
            return
        for cb in originals:
            result = cb(client_id, message)
            if inspect.isawaitable(result):
                await result

    return handler


def guard_render_replies(client: Any, check: Callable[[bytes], str | None]) -> None:
    """Run ``check(payload)`` on each of the tab's render replies before viser decodes it.

    viser's ``get_render`` registers its reply handler on the tab's connection when it asks
    (after this one, and handlers run in order); a reply ``check`` refuses has its payload
    emptied, which ``get_render`` reports as a failed capture (``RuntimeError``) without
    decoding. Internals: ``_incoming_handlers``, ``GetRenderResponseMessage``.
    ``ViserCompatError`` if they are missing (fail closed: the tab gets no session).
    """
    msgs = _module(_MSGS)
    conn = getattr(client, "_websock_connection", None)
    handlers = getattr(conn, "_incoming_handlers", None)
    cls = getattr(msgs, "GetRenderResponseMessage", None)
    if cls is None or not isinstance(handlers, dict):
        raise _refuse(["GetRenderResponseMessage and the tab's _incoming_handlers"])

    def first(client_id: Any, message: Any) -> None:
        try:
            problem = check(message.payload)
        except Exception:  # a malformed reply: refused rather than decoded
            log.debug("render reply check failed", exc_info=True)
            problem = "unreadable"
        if problem is not None:
            message.payload = b""

    handlers.setdefault(cls, []).insert(0, first)


def gui_input_handle(client: Any, uuid: Any) -> Any:
    """The tab's input control with this uuid (None if the tab has none).

    Internal: ``GuiApi._gui_input_handle_from_uuid``. ``ViserCompatError`` if the registry is
    gone (fail closed: the message is then refused, never passed on unchecked).
    """
    registry = getattr(client.gui, "_gui_input_handle_from_uuid", None)
    if not isinstance(registry, dict):
        raise _refuse(["GuiApi._gui_input_handle_from_uuid on a live tab"])
    return registry.get(uuid)


def forget_upload(client: Any, transfer_uuid: Any) -> None:
    """Drop what viser buffered of upload ``transfer_uuid`` (``_current_file_upload_states``)."""
    states = getattr(client.gui, "_current_file_upload_states", None)
    if not isinstance(states, dict):
        raise _refuse(["GuiApi._current_file_upload_states on a live tab"])
    states.pop(transfer_uuid, None)


# --------------------------------------------------------------------------------------------
# message_gate: every frame a tab sends, before viser deserialises it (security)
# --------------------------------------------------------------------------------------------

#: ``gate(connection, receive, deserialize, dispatch)``: awaits ``receive()`` for each frame,
#: ``deserialize(raw)`` makes viser's message of it and ``dispatch(message)`` hands it to viser's
#: handlers; the gate returns once it closed the connection (viewer/server/ratelimit.py).
Gate = Callable[[Any, Callable[[], Any], Callable[[bytes], Any], Callable[[Any], None]], Any]

_gate: list[Gate] = []  # the installed gate (one per process: viser's consumer is global)


def install_message_gate(gate: Gate) -> None:
    """Route the incoming frames of every viser connection opened from now on through ``gate``.

    Internal: ``viser.infra._infra._message_consumer``, which viser's connection handler looks
    up for each connection; it is replaced by one that runs ``gate``. Idempotent (a second
    call replaces the gate). ``ViserCompatError`` if the consumer is not as declared (fail
    closed: the server does not start).
    """
    infra = _module(_INFRA)
    original = getattr(infra, "_message_consumer", None)
    if original is None or not (
        getattr(original, "_attitude_lab_gate", False)
        or _params(original) == ("websocket", "handle_message", "message_class")
    ):
        raise _refuse(["viser.infra._infra._message_consumer(websocket, handle_message, ...)"])
    _gate[:] = [gate]
    if getattr(original, "_attitude_lab_gate", False):
        return

    async def _gated_consumer(websocket: Any, handle_message: Any, message_class: Any) -> None:
        await _gate[0](websocket, websocket.recv, message_class.deserialize, handle_message)
        # The gate closed the connection: recv raises ConnectionClosed, which ends viser's
        # handler as a client's own close does (its teardown and disconnect callbacks run).
        await websocket.recv()

    _gated_consumer._attitude_lab_gate = True  # type: ignore[attr-defined]
    infra._message_consumer = _gated_consumer


def message_gate_installed() -> bool:
    """Whether viser's consumer is the gate's (``check_server`` refuses a server without)."""
    consumer = getattr(_module(_INFRA), "_message_consumer", None)
    return bool(getattr(consumer, "_attitude_lab_gate", False)) and bool(_gate)


def coalesce_key(message: Any) -> tuple[Any, ...] | None:
    """The key under which pending messages like ``message`` are coalesced to the newest, or
    None: a control's value update (``GuiUpdateMessage``) by its uuid and the fields it sets;
    nothing else (an upload's parts, a click on the scene are each needed).
    Internal: ``viser._messages.GuiUpdateMessage``."""
    cls = getattr(_module(_MSGS), "GuiUpdateMessage", None)
    if cls is None or type(message) is not cls:
        return None
    updates = message.updates
    fields = tuple(sorted(map(str, updates))) if isinstance(updates, dict) else ()
    return ("value", str(message.uuid), fields)


# --------------------------------------------------------------------------------------------
# loopsafe_event, one_wakeup: viser's message buffers written from our threads (performance)
# --------------------------------------------------------------------------------------------


class LoopSafeEvent(asyncio.Event):
    """An ``asyncio.Event`` whose ``set()`` may be called from any thread.

    From another thread it only raises the flag (what viser's direct call is for: reading it at
    once in synchronous code); the waiters are woken by the ``call_soon_threadsafe`` call that
    viser makes after it, in the event-loop thread. In the event-loop thread it wakes the
    waiters even when the flag was already raised, so that wake-up is never lost.
    Internals: ``asyncio.Event._value``, ``_waiters``, ``_loop``.
    """

    def set(self) -> None:
        try:
            running = asyncio.get_running_loop()
        except RuntimeError:
            running = None
        bound = getattr(self, "_loop", None)
        self._value = True
        if running is None or (bound is not None and running is not bound):
            return  # another thread: the event loop's own set() wakes the waiters
        for fut in self._waiters:
            if not fut.done():
                fut.set_result(True)


def install_loopsafe() -> bool:
    """Give viser's message buffers created from now on a :class:`LoopSafeEvent`, and let
    :func:`one_wakeup` defer their ``atomic_end`` wake-ups. Idempotent.

    Internal: ``viser.infra._async_message_buffer.AsyncMessageBuffer`` (``__init__`` and
    ``atomic_end`` wrapped). Returns whether the loop-safe event is installed."""
    if not enabled("loopsafe_event") and not enabled("one_wakeup"):
        return False
    buffer_cls = _attr(_BUFFER, "AsyncMessageBuffer")
    if buffer_cls is None:
        return False
    if getattr(buffer_cls, "_attitude_lab_loopsafe", False):
        return enabled("loopsafe_event")
    if enabled("loopsafe_event"):
        original = buffer_cls.__init__

        @functools.wraps(original)
        def __init__(self: Any, *args: Any, **kwargs: Any) -> None:
            original(self, *args, **kwargs)
            if type(self.message_event) is asyncio.Event and not self.message_event.is_set():
                self.message_event = LoopSafeEvent()

        buffer_cls.__init__ = __init__
    if enabled("one_wakeup"):
        buffer_cls.atomic_end = _deferring_atomic_end(buffer_cls.atomic_end)
    buffer_cls._attitude_lab_loopsafe = True
    return enabled("loopsafe_event")


# The buffers whose wake-up is deferred, per thread: only the thread inside one_wakeup()
# defers; every other thread's atomic blocks wake the loop as viser does.
_pending = threading.local()


def _deferring_atomic_end(original: Any) -> Any:
    @functools.wraps(original)
    def atomic_end(self: Any) -> None:
        pending = getattr(_pending, "buffers", None)
        if pending is None:
            original(self)
            return
        with self.buffer_lock:
            self.atomic_counter -= 1
            closed = self.atomic_counter == 0
        if closed:
            pending[id(self)] = self

    return atomic_end


def _wake(buffers: tuple[Any, ...]) -> None:
    """In the event-loop thread: what viser's ``atomic_end`` schedules, for many buffers."""
    for buffer in buffers:
        buffer.message_event.set()


@contextlib.contextmanager
def one_wakeup() -> Iterator[None]:
    """Defer the event-loop wake-ups of the ``atomic()`` blocks this thread closes inside the
    block to one ``call_soon_threadsafe`` per event loop at its end (viewer/server/loopsafe.py).

    Nesting is allowed (the outermost block wakes). Messages are never lost: a buffer whose
    block closed is woken at the end even if the block raised. Without the ``one_wakeup`` hook
    this does nothing (viser wakes per block). Internals: ``AsyncMessageBuffer.event_loop``,
    ``message_event``."""
    if getattr(_pending, "buffers", None) is not None or not enabled("one_wakeup"):
        yield
        return
    pending: dict[int, Any] = {}
    _pending.buffers = pending
    try:
        yield
    finally:
        _pending.buffers = None
        by_loop: dict[int, tuple[Any, list[Any]]] = {}
        for buffer in pending.values():
            by_loop.setdefault(id(buffer.event_loop), (buffer.event_loop, []))[1].append(buffer)
        for loop, buffers in by_loop.values():
            with contextlib.suppress(RuntimeError):  # a closed loop: nothing left to wake
                loop.call_soon_threadsafe(_wake, tuple(buffers))


# --------------------------------------------------------------------------------------------
# connection_state, frame_backlog: the tab's message buffer (performance)
# --------------------------------------------------------------------------------------------


def connection_closed(client: Any) -> bool:
    """True once the tab's message buffer is done (its socket closed). False without the hook.

    Internal: ``ClientHandle._websock_connection.get_message_buffer().done``."""
    if not enabled("connection_state"):
        return False
    try:
        return bool(client._websock_connection.get_message_buffer().done)
    except AttributeError:
        return False


def frame_pending(client: Any) -> bool:
    """True while the tab's buffer holds a message its websocket has not taken yet.

    False without the hook (nothing is then held back). Internals:
    ``AsyncMessageBuffer.generator_cursors``, ``message_counter``."""
    if not enabled("frame_backlog"):
        return False
    try:
        buffer = client._websock_connection.get_message_buffer()
        cursor = buffer.generator_cursors.get(client.client_id)
        counter = buffer.message_counter
    except AttributeError:
        return False
    return cursor is not None and counter - 1 > cursor


# --------------------------------------------------------------------------------------------
# fast_pose, fast_props: per-frame scene writes (performance)
# --------------------------------------------------------------------------------------------


def _pose_impl(handle: Any) -> Any:
    if not enabled("fast_pose"):
        return None
    impl = getattr(handle, "_impl", None)
    if impl is None or not hasattr(impl, "api"):
        return None
    return impl


def _message(name: str) -> Any:
    return getattr(_module(_MSGS), name)


def set_wxyz(handle: Any, wxyz: Sequence[float]) -> None:
    """``handle.wxyz = wxyz`` (4,) without the public setter's work (viewer/server/fastpose.py).

    Internals: ``handle._impl``, ``SceneApi._queue_scene_message``, ``SetOrientationMessage``."""
    impl = _pose_impl(handle)
    if impl is None:
        handle.wxyz = tuple(wxyz)
        return
    if impl.removed:
        return
    value = (float(wxyz[0]), float(wxyz[1]), float(wxyz[2]), float(wxyz[3]))
    if impl.wxyz.tolist() == list(value):
        return  # unchanged (e.g. a forced redraw while paused): nothing to send
    impl.wxyz[:] = value
    impl.api._queue_scene_message(_message("SetOrientationMessage")(impl.name, value))


def set_position(handle: Any, position: Sequence[float]) -> None:
    """``handle.position = position`` (3,) [scene m]; skipped when exactly unchanged.

    Internals: as :func:`set_wxyz`, with ``SetPositionMessage``."""
    impl = _pose_impl(handle)
    if impl is None:
        handle.position = tuple(position)
        return
    if impl.removed:
        return
    value = (float(position[0]), float(position[1]), float(position[2]))
    if impl.position.tolist() == list(value):
        return
    impl.position[:] = value
    impl.api._queue_scene_message(_message("SetPositionMessage")(impl.name, value))


def set_prop(handle: Any, name: str, value: Any) -> None:
    """``handle.<name> = value`` sent as it is (viewer/server/fastpose.py says when).

    Internals: ``handle._impl.props``, ``_queue_update``, ``_prop_hints``,
    ``_on_prop_assigned``."""
    if not enabled("fast_props"):
        setattr(handle, name, value)
        return
    impl: Any = getattr(handle, "_impl", None)
    props = getattr(impl, "props", None)
    queue = getattr(handle, "_queue_update", None)
    try:
        hints = handle._prop_hints
    except AttributeError:
        hints = None
    current = getattr(props, name, None) if hints is not None and name in hints else None
    plain = not isinstance(getattr(type(handle), name, None), property)
    if current is None or queue is None or not plain:
        setattr(handle, name, value)
        return
    if isinstance(value, np.ndarray):
        if not isinstance(current, np.ndarray) or current.dtype != value.dtype:
            setattr(handle, name, value)  # the public setter casts the dtype
            return
        if impl.removed:
            return
        if current.shape == value.shape:
            current[:] = value
        else:
            setattr(props, name, value.copy())
    else:
        if impl.removed:
            return
        setattr(props, name, value)
    queue(name, value)
    handle._on_prop_assigned(name)

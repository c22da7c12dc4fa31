"""The one boundary to viser's internals (issue 18 sec. 1): viewer/server/viser_compat.py.

Oracles: the installed viser and websockets packages (every internal the adapter declares is
there, named in the failure when it is not); the fail-closed rule (a missing security hook
stops ``ViewerApp.start`` with the versions and the internal in the message, and nothing is
served); the fallback rule (a missing performance hook warns exactly once and a tab still gets
its poses, through viser's public setters); and the sources themselves (an AST scan: no library
module but the adapter touches the declared internals or any other private attribute of an
object that is not ours).
"""

from __future__ import annotations

import ast
import asyncio
import contextlib
import dataclasses
import importlib.metadata
import logging
import re
import socket
import sys
from pathlib import Path
from types import SimpleNamespace

import pytest
from attitude_lab.viewer.app import ViewerApp
from attitude_lab.viewer.server import security, viser_compat
from attitude_lab.viewer.server.viser_compat import INTERNALS, Kind, ViserCompatError

sys.path.insert(0, str(Path(__file__).resolve().parent))

from raw_viser_client import RawClient  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
ADAPTER = "viewer/server/viser_compat.py"
#: Library sources (the installed packages' folders).
SOURCES = ("viewer", "attitude_lab", "sweeps", "propagation")
#: Private attributes of the standard library that are documented API.
DOCUMENTED_PRIVATE = frozenset({"_exit", "_asdict", "_replace", "_fields", "_make"})

VERSIONS = (
    f"viser {importlib.metadata.version('viser')}",
    f"websockets {importlib.metadata.version('websockets')}",
)


@pytest.fixture
def fresh_hooks(monkeypatch):
    """The adapter's hook state as in a fresh process (restored afterwards)."""
    monkeypatch.setattr(viser_compat, "_disabled", set())
    monkeypatch.setattr(viser_compat, "_warned", set())


def _without(monkeypatch, predicate) -> list[viser_compat.Internal]:
    """Make the adapter see the internals matching ``predicate`` as gone."""
    gone = [i for i in INTERNALS if predicate(i)]
    assert gone, "the simulation must remove at least one declared internal"
    patched = tuple(
        dataclasses.replace(i, probe=lambda: False) if predicate(i) else i for i in INTERNALS
    )
    monkeypatch.setattr(viser_compat, "INTERNALS", patched)
    return gone


def _port_serves(port: int) -> bool:
    with contextlib.suppress(OSError), socket.create_connection(("127.0.0.1", port), 1.0):
        return True
    return False


# ---- every declared internal is in the installed packages ------------------------------------


@pytest.mark.parametrize("internal", INTERNALS, ids=[i.name for i in INTERNALS])
def test_cross_every_declared_internal_is_in_the_installed_packages(internal):
    assert internal.probe(), (
        f"{', '.join(VERSIONS)}: {internal.name} is gone ({internal.kind.value} hook "
        f"{internal.hook!r}, used by {internal.where}); update viewer/server/viser_compat.py"
    )


def test_invariant_the_probes_can_fail():
    """The probes read the packages: names that are not there are reported missing."""
    assert not viser_compat._assigns("viser._gui_api", "GuiApi", "_no_such_registry")
    assert not viser_compat._fields("viser._messages", "GuiUpdateMessage", "no_such_field")
    assert not viser_compat._has("viser._scene_api", "SceneApi", "_no_such_method")
    assert not viser_compat._serve_takes("no_such_parameter")
    assert not viser_compat._reads("viser.infra._infra", "WebsockMessageHandler", "no such text")


def test_invariant_every_hook_is_declared_with_its_fallback():
    kinds: dict[str, set[Kind]] = {}
    for internal in INTERNALS:
        assert internal.hook in viser_compat.HOOKS, internal.name
        assert internal.why and internal.where, internal.name
        kinds.setdefault(internal.hook, set()).add(internal.kind)
    assert all(len(k) == 1 for k in kinds.values()), f"a hook with two kinds: {kinds}"
    security_hooks = {h for h, k in kinds.items() if Kind.SECURITY in k}
    assert security_hooks == {
        "http_guard",
        "message_guard",
        "upload_cap",
        "share_guard",
        "message_gate",
    }


def test_cross_the_live_server_has_what_the_probes_read(fresh_hooks):
    """The static probes agree with a running server and a connected tab."""
    app = ViewerApp(port=0)
    app.start()
    try:
        server = app.server
        assert isinstance(server._websock_server._live_connections, dict)
        assert isinstance(server.gui._gui_input_handle_from_uuid, dict)

        async def go() -> None:
            client = await RawClient(app.url).connect()
            await client.wait_ready(timeout=120.0)
            session = next(iter(app.sessions.values()))
            handlers = session.client._websock_connection._incoming_handlers
            from viser import _messages as msgs

            for cls in (msgs.GuiUpdateMessage, msgs.FileTransferStartUpload, msgs.FileTransferPart):
                assert [h.__qualname__ for h in handlers[cls]] == [
                    "_guarded_handler.<locals>.handler"
                ], cls.__name__
            buffer = session.client._websock_connection.get_message_buffer()
            assert isinstance(buffer.generator_cursors, dict)
            assert isinstance(buffer.message_event, viser_compat.LoopSafeEvent)
            await client.close()

        asyncio.run(asyncio.wait_for(go(), 180.0))
    finally:
        app.stop()


# ---- a missing security hook stops the server (fail closed) ----------------------------------


@pytest.mark.parametrize("hook", ["message_guard", "http_guard", "upload_cap", "message_gate"])
def test_invariant_a_missing_security_hook_stops_the_start_naming_the_versions(
    monkeypatch, fresh_hooks, hook
):
    gone = _without(monkeypatch, lambda i: i.hook == hook)
    app = ViewerApp(port=0)
    with pytest.raises(ViserCompatError) as info:
        app.start()
    message = str(info.value)
    for version in VERSIONS:
        assert version in message
    for internal in gone:
        assert internal.name in message
    assert app.server is None


def test_invariant_a_guard_that_never_ran_stops_the_built_server(monkeypatch, fresh_hooks):
    """viser starting its websockets server some other way (the serve hook never called):
    the server that was built is stopped, its port freed, and start raises."""

    @contextlib.contextmanager
    def unused_hook(wrap, *, max_size=None):
        yield viser_compat.ServeRecord()  # nothing patched: viser serves unguarded

    monkeypatch.setattr(security, "wrapped_serve", unused_hook)
    port = _free_port()
    app = ViewerApp(port=port)
    with pytest.raises(ViserCompatError, match=r"serve was not called through the guard"):
        app.start()
    assert app.server is None
    assert not _port_serves(port)


def test_invariant_a_consumer_of_another_shape_refuses_the_message_gate(monkeypatch):
    """viser's frame consumer changed (another signature) or was never replaced by the gate:
    the gate refuses to install and a built server is refused (fail closed)."""
    import viser.infra._infra as infra

    async def other(websocket, handle):  # a consumer the gate cannot stand in for
        return None

    monkeypatch.setattr(infra, "_message_consumer", other)
    with pytest.raises(ViserCompatError, match="_message_consumer"):
        viser_compat.install_message_gate(lambda *args: None)
    assert not viser_compat.message_gate_installed()
    server = SimpleNamespace(
        gui=SimpleNamespace(_gui_input_handle_from_uuid={}, _current_file_upload_states={})
    )
    with pytest.raises(ViserCompatError, match="not the message gate"):
        viser_compat.check_server(server, viser_compat.ServeRecord(wrapped=1))


def test_invariant_a_tab_without_the_message_registry_is_refused():
    """On a live tab whose connection hides its handlers, no check is silently skipped."""
    tab = SimpleNamespace(gui=SimpleNamespace(), client_id=1)
    with pytest.raises(ViserCompatError, match="_incoming_handlers"):
        security.guard_client_messages(tab, on_refused=lambda what, why: None)
    with pytest.raises(ViserCompatError, match="_gui_input_handle_from_uuid"):
        viser_compat.gui_input_handle(tab, "uuid")


def test_invariant_a_check_that_raises_drops_the_message():
    seen = []

    def check(message):
        raise ViserCompatError("registry gone")

    handler = viser_compat._guarded_handler(check, [lambda cid, m: seen.append(m)])
    asyncio.run(handler(1, object()))
    assert seen == []
    passed = viser_compat._guarded_handler(lambda m: None, [lambda cid, m: seen.append(m)])
    asyncio.run(passed(1, "ok"))
    assert seen == ["ok"]


def test_invariant_websocket_message_size_is_capped():
    """The guard caps ``max_size`` whatever viser passes (none: websockets would use 1 MiB)."""
    import websockets.asyncio.server as ws_server

    seen = []
    original = ws_server.serve

    class Recording(original):  # what viser would construct, without binding a socket
        def __init__(self, *args, **kwargs):
            seen.append(kwargs["max_size"])

    ws_server.serve = Recording
    try:
        with security.guarded_websockets(lambda: None) as record:
            ws_server.serve(None, "127.0.0.1", 0, max_size=None)
            ws_server.serve(None, "127.0.0.1", 0, max_size=10**12)
            ws_server.serve(None, "127.0.0.1", 0, max_size=1000)
    finally:
        ws_server.serve = original
    assert seen == [viser_compat.WS_MAX_BYTES, viser_compat.WS_MAX_BYTES, 1000]
    assert record.wrapped == 3


# ---- a missing performance hook: one warning, viser's public API ------------------------------


def test_invariant_a_missing_performance_hook_warns_once_and_poses_still_arrive(
    monkeypatch, fresh_hooks, caplog
):
    caplog.set_level(logging.WARNING, logger=viser_compat.__name__)
    _without(monkeypatch, lambda i: i.hook in ("fast_pose", "frame_backlog"))
    calls = {"public": 0}
    import viser

    public = viser.SceneNodeHandle.wxyz.fset

    def counting(self, value):
        calls["public"] += 1
        public(self, value)

    monkeypatch.setattr(viser.SceneNodeHandle, "wxyz", viser.SceneNodeHandle.wxyz.setter(counting))
    app = ViewerApp(port=0)
    app.start()
    try:
        viser_compat.check()  # a second check (e.g. a second app) warns no more

        async def go() -> int:
            client = await RawClient(app.url).connect()
            await client.wait_ready(timeout=120.0)
            before = client.poses
            await client.wait_for(lambda: client.poses > before + 5, what="poses", timeout=60.0)
            await client.close()
            return client.poses

        assert asyncio.run(asyncio.wait_for(go(), 180.0)) > 5
    finally:
        app.stop()
    assert calls["public"] > 0, "poses were not written through the public setter"
    warnings = [r.getMessage() for r in caplog.records if r.levelno == logging.WARNING]
    assert len([w for w in warnings if "fast_pose" in w]) == 1, warnings
    assert len([w for w in warnings if "frame_backlog" in w]) == 1, warnings
    assert all(VERSIONS[0] in w for w in warnings)


# ---- no library module but the adapter touches the internals ---------------------------------


def _library_files() -> list[Path]:
    return sorted(p for folder in SOURCES for p in (ROOT / folder).rglob("*.py"))


def _defined_private_names(trees: dict[str, ast.AST]) -> set[str]:
    """Private names our own code defines: attributes it assigns, functions, classes, fields."""
    names: set[str] = set()
    for tree in trees.values():
        for node in ast.walk(tree):
            if isinstance(node, ast.Attribute) and isinstance(node.ctx, ast.Store):
                names.add(node.attr)
            elif isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef | ast.ClassDef):
                names.add(node.name)
            elif isinstance(node, ast.AnnAssign) and isinstance(node.target, ast.Name):
                names.add(node.target.id)
            elif isinstance(node, ast.Name) and isinstance(node.ctx, ast.Store):
                names.add(node.id)
    return {n for n in names if n.startswith("_")}


def internal_uses(
    trees: dict[str, ast.AST], declared: dict[str, set[str]], ours: set[str]
) -> list[str]:
    """Where a module touches a declared internal (outside the modules allowed for it), a
    private module of viser or websockets, or a private attribute our code never defines."""
    problems = []
    for path, tree in trees.items():
        if path == ADAPTER:
            continue
        for node in ast.walk(tree):
            where = f"{path}:{getattr(node, 'lineno', '?')}"
            names: list[str] = []
            if isinstance(node, ast.Attribute):
                names.append(node.attr)
                private = node.attr.startswith("_") and not node.attr.startswith("__")
                own_base = isinstance(node.value, ast.Name) and node.value.id in ("self", "cls")
                if (
                    private
                    and not own_base
                    and node.attr not in ours
                    and node.attr not in DOCUMENTED_PRIVATE
                    and path not in declared.get(node.attr, set())
                ):
                    problems.append(f"{where}: private attribute .{node.attr} of a foreign object")
            elif isinstance(node, ast.Constant) and isinstance(node.value, str):
                names.append(node.value)
            elif isinstance(node, ast.ImportFrom | ast.Import):
                modules = ([node.module or ""] if isinstance(node, ast.ImportFrom) else []) + [
                    a.name for a in node.names if isinstance(node, ast.Import)
                ]
                if isinstance(node, ast.ImportFrom) and node.module in ("viser", "websockets"):
                    modules += [f"{node.module}.{a.name}" for a in node.names]
                for module in modules:
                    top = module.split(".")[0]
                    if top == "websockets" or (
                        top == "viser" and re.search(r"\.(_\w+|infra)\b", module)
                    ):
                        problems.append(f"{where}: imports {module}")
            for name in names:
                if name in declared and path not in declared[name]:
                    problems.append(f"{where}: uses {name} (declared in {ADAPTER})")
    return problems


def _declared() -> dict[str, set[str]]:
    out: dict[str, set[str]] = {}
    for internal in INTERNALS:
        for attr in internal.attrs:
            out.setdefault(attr, set()).add(internal.module)
    return out


def test_invariant_only_the_adapter_touches_viser_internals():
    trees = {
        str(p.relative_to(ROOT)): ast.parse(p.read_text(encoding="utf-8")) for p in _library_files()
    }
    assert ADAPTER in trees
    ours = _defined_private_names({k: v for k, v in trees.items() if k != ADAPTER})
    declared = _declared()
    ours -= set(declared)  # a declared internal is foreign even if we also use the name
    problems = internal_uses(trees, declared, ours)
    assert not problems, "viser/websockets internals outside the adapter:\n" + "\n".join(problems)


def test_invariant_the_scan_finds_internals_in_synthetic_sources():
    """The checker is not vacuous: each kind of use is reported."""
    source = """
import websockets.asyncio.server as ws
from viser import _messages
from viser.infra._async_message_buffer import AsyncMessageBuffer
handlers = client._websock_connection._incoming_handlers
cursor = getattr(buffer, "generator_cursors")
other = thing._something_viser_keeps
mine = self._mine
"""
    trees = {"viewer/server/sample.py": ast.parse(source)}
    problems = internal_uses(trees, _declared(), set())
    text = "\n".join(problems)
    for expected in (
        "imports websockets.asyncio.server",
        "imports viser._messages",
        "imports viser.infra._async_message_buffer",
        "uses _websock_connection",
        "uses _incoming_handlers",
        "uses generator_cursors",
        "private attribute ._something_viser_keeps",
    ):
        assert expected in text, expected
    assert "_mine" not in text


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])

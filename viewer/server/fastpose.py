"""Per-frame scene writes without viser's generic setter work: the classroom's hot path.

Every tab sends a few poses per frame (40 frames/s, 30 tabs: over a thousand writes a
second on one thread). viser's public setters are made for arbitrary input: each write
casts the value, compares it with the stored one (``np.allclose`` / ``np.array_equal``),
copies it twice and only then queues the message. The per-frame callers here already send
only what changed (``viewer.scene.views.SceneHandles`` keeps the last value sent), pass plain
floats or a fresh array, and own the handles, so these functions store the value in the
handle's state and queue the very message the public setter would queue
(``SetOrientationMessage``, ``SetPositionMessage``, ``SceneNodeUpdateMessage``, and
``GuiUpdateMessage`` for the plots' per-second ``data`` and ``series``).

They use viser's handle internals (``handle._impl``, ``_queue_update``), checked against
the public setters by ``tests/test_fastpose.py`` for the installed viser. If those internals
are missing (another viser version), each function falls back to the public setter, so the
scene stays right and only the speed-up is lost. A removed handle is left alone, where the
public setter would raise: a tab closing between two frames is not an error.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

__all__ = ["connection_closed", "frame_pending", "set_position", "set_prop", "set_wxyz"]

try:  # the message classes the public pose setters queue (viser 1.1)
    from viser import _messages as _viser_messages
except ImportError:  # pragma: no cover - another viser layout: public setters only
    _viser_messages = None  # type: ignore[assignment]
SetOrientationMessage: Any = getattr(_viser_messages, "SetOrientationMessage", None)
SetPositionMessage: Any = getattr(_viser_messages, "SetPositionMessage", None)


def _pose_impl(handle: Any) -> Any:
    impl = getattr(handle, "_impl", None)
    if impl is None or SetOrientationMessage is None or not hasattr(impl, "api"):
        return None
    return impl


def connection_closed(client: Any) -> bool:
    """True once the tab's websocket is closed (its message buffer done), before the app's
    disconnect callback has closed the session: writes then would only make viser warn.
    False where viser keeps no such buffer."""
    try:
        return bool(client._websock_connection.get_message_buffer().done)
    except AttributeError:
        return False


def frame_pending(client: Any) -> bool:
    """True while the tab's message buffer holds a message its websocket has not taken yet
    (the last frame still waits for viser's event loop, or for a slow connection).

    The animation loop then skips the tab's frame instead of queueing one that would only
    replace the unsent one: under load the event-loop thread, not the loop, limits the
    frames sent, and every frame computed beyond that was work taken from it. False where
    viser keeps no such cursor (nothing is then held back)."""
    try:
        buffer = client._websock_connection.get_message_buffer()
        cursor = buffer.generator_cursors.get(client.client_id)
        counter = buffer.message_counter
    except AttributeError:
        return False
    return cursor is not None and counter - 1 > cursor


def set_wxyz(handle: Any, wxyz: Sequence[float]) -> None:
    """``handle.wxyz = wxyz`` for viser's ``(w, x, y, z)`` unit quaternion (4,) of floats.

    Skipped when it equals the stored value exactly (viser's setter skips values within
    ``np.allclose``; the per-frame callers only send changed values anyway)."""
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
    impl.api._queue_scene_message(SetOrientationMessage(impl.name, value))


def set_position(handle: Any, position: Sequence[float]) -> None:
    """``handle.position = position`` (3,) [scene m]; skipped when exactly unchanged."""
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
    impl.api._queue_scene_message(SetPositionMessage(impl.name, value))


def set_prop(handle: Any, name: str, value: Any) -> None:
    """``handle.<name> = value`` for a property of a scene node or GUI handle, sent as it is.

    For per-frame or per-second values the caller computes afresh (line ``points``, a plot's
    ``data`` and ``series``): ``value`` must already have the types and dtypes the public
    setter would cast it to (``tests/test_fastpose.py`` compares the messages), is queued as
    it is and must not be changed afterwards. An array of the stored shape is written into
    the stored array in place, as the public setter does. Sent without comparison."""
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

"""A thread-safe wake-up for viser's message buffers (a crash seen under classroom load).

viser's ``AsyncMessageBuffer.push`` runs in whatever thread writes to the scene (here the
app's loop thread and the tabs' worker threads) and calls ``asyncio.Event.set()`` on the
buffer's ``message_event`` directly, besides scheduling the same call on the event loop
with ``call_soon_threadsafe``. ``asyncio.Event.set`` is not thread-safe: it iterates the
event's waiters while the event-loop thread may be adding or removing one, which raised
``RuntimeError: deque mutated during iteration`` inside a tab's tick once in a 70 s run of
``benchmarks/bench_classroom.py`` (30 tabs and 3 abusive ones; the tab skipped a frame and
the server logged an ERROR).

:func:`install` makes every buffer created afterwards use :class:`LoopSafeEvent`: called
from another thread, its ``set()`` only raises the flag (what viser's direct call is for:
reading it at once in synchronous code), and the waiters are woken by the
``call_soon_threadsafe`` call that viser makes after it, in the event-loop thread. Called
in the event-loop thread it wakes the waiters even when the flag was already raised, so
that wake-up is never lost. :func:`install` is idempotent and leaves viser unchanged if its
buffer class is not where this viser version keeps it.

:func:`one_wakeup` is the second half: viser wakes the event loop once per closed
``atomic()`` block, with ``call_soon_threadsafe``, a socket write that also hands the GIL to
the event-loop thread. The animation loop closes one such block per tab and frame (30 tabs
at 40 frames/s: 1 200 wake-ups a second, about a tenth of the loop's time in a profile).
Inside ``with one_wakeup():`` the buffers whose block closed are collected instead, and one
``call_soon_threadsafe`` at the end of the block wakes them all.
"""

from __future__ import annotations

import asyncio
import contextlib
import functools
import logging
import threading
from collections.abc import Iterator
from typing import Any

__all__ = ["LoopSafeEvent", "install", "one_wakeup"]

log = logging.getLogger(__name__)


class LoopSafeEvent(asyncio.Event):
    """An ``asyncio.Event`` whose ``set()`` may be called from any thread (module docstring)."""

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


def install() -> bool:
    """Give viser's message buffers created from now on a :class:`LoopSafeEvent`.

    Returns whether viser's buffer class was found (it is with viser 1.1)."""
    try:
        from viser.infra._async_message_buffer import AsyncMessageBuffer
    except ImportError:  # pragma: no cover - another viser layout
        log.debug("viser's AsyncMessageBuffer not found; its events are left as they are")
        return False
    if getattr(AsyncMessageBuffer, "_attitude_lab_loopsafe", False):
        return True
    original = AsyncMessageBuffer.__init__

    @functools.wraps(original)
    def __init__(self: Any, *args: Any, **kwargs: Any) -> None:
        original(self, *args, **kwargs)
        if type(self.message_event) is asyncio.Event and not self.message_event.is_set():
            self.message_event = LoopSafeEvent()

    AsyncMessageBuffer.__init__ = __init__  # type: ignore[method-assign]
    fields = getattr(AsyncMessageBuffer, "__dataclass_fields__", {})
    if hasattr(AsyncMessageBuffer, "atomic_end") and all(
        n in fields for n in ("atomic_counter", "buffer_lock", "event_loop")
    ):  # what _deferring_atomic_end relies on; checked once, not per frame
        AsyncMessageBuffer.atomic_end = _deferring_atomic_end(AsyncMessageBuffer.atomic_end)  # type: ignore[method-assign]
    AsyncMessageBuffer._attitude_lab_loopsafe = True  # type: ignore[attr-defined]
    return True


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
    """Defer the event-loop wake-ups of the ``atomic()`` blocks this thread closes inside
    the block to one ``call_soon_threadsafe`` per event loop at its end (module docstring).

    Nesting is allowed (the outermost block wakes). Messages are never lost: a buffer whose
    block closed is woken at the end even if the block raised."""
    if getattr(_pending, "buffers", None) is not None:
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

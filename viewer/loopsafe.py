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
"""

from __future__ import annotations

import asyncio
import functools
import logging
from typing import Any

__all__ = ["LoopSafeEvent", "install"]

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
    AsyncMessageBuffer._attitude_lab_loopsafe = True  # type: ignore[attr-defined]
    return True

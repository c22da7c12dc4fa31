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
from another thread, its ``set()`` only raises the flag, and the waiters are woken by the
``call_soon_threadsafe`` call that viser makes after it, in the event-loop thread.

:func:`one_wakeup` is the second half: viser wakes the event loop once per closed
``atomic()`` block, with ``call_soon_threadsafe``, a socket write that also hands the GIL to
the event-loop thread. The animation loop closes one such block per tab and frame (30 tabs
at 40 frames/s: 1 200 wake-ups a second, about a tenth of the loop's time in a profile).
Inside ``with one_wakeup():`` the buffers whose block closed are collected instead, and one
``call_soon_threadsafe`` at the end of the block wakes them all.

Both patch viser's buffer class, a viser internal: the code is in
:mod:`viewer.server.viser_compat` (hooks ``loopsafe_event`` and ``one_wakeup``), which checks
it when the server starts. Without them viser's own behaviour is kept, with one warning.
"""

from __future__ import annotations

from attitude_lab.viewer.server.viser_compat import LoopSafeEvent, one_wakeup
from attitude_lab.viewer.server.viser_compat import install_loopsafe as install

__all__ = ["LoopSafeEvent", "install", "one_wakeup"]

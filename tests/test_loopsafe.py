"""viewer.loopsafe: viser's buffer wake-up made thread-safe (invariants of asyncio's contract).

The oracle is asyncio's own rule: an event's waiters may only be touched in its loop's
thread. A ``set()`` from another thread must leave them alone (only the flag is raised),
and the loop's ``set()`` (what viser schedules with ``call_soon_threadsafe``) must wake
them even though the flag is already up.
"""

from __future__ import annotations

import asyncio
import threading

import viser

from viewer import loopsafe


def _loop_thread() -> tuple[asyncio.AbstractEventLoop, threading.Thread]:
    loop = asyncio.new_event_loop()
    thread = threading.Thread(target=loop.run_forever, daemon=True)
    thread.start()
    return loop, thread


def test_invariant_set_from_another_thread_only_raises_the_flag_and_the_loop_wakes():
    loop, thread = _loop_thread()
    try:
        event = loopsafe.LoopSafeEvent()
        woke = threading.Event()

        async def waiter() -> None:
            await event.wait()
            woke.set()

        asyncio.run_coroutine_threadsafe(waiter(), loop)
        deadline = threading.Event()
        while not event._waiters and not deadline.wait(0.01):
            pass
        assert len(event._waiters) == 1
        (fut,) = tuple(event._waiters)
        event.set()  # this thread is not the loop's
        assert event.is_set()
        assert not fut.done()  # the waiter was not touched from here
        loop.call_soon_threadsafe(event.set)  # what viser does next
        assert woke.wait(5.0)
    finally:
        loop.call_soon_threadsafe(loop.stop)
        thread.join(5.0)
        loop.close()


def test_invariant_set_in_the_loop_thread_wakes_like_asyncio_event():
    async def main() -> bool:
        event = loopsafe.LoopSafeEvent()
        task = asyncio.ensure_future(event.wait())
        await asyncio.sleep(0)
        event.set()
        return await asyncio.wait_for(task, 5.0)

    assert asyncio.run(main()) is True


def test_invariant_install_gives_viser_buffers_the_safe_event():
    assert loopsafe.install() is True
    assert loopsafe.install() is True  # idempotent
    server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    try:
        buffer = server._websock_server._broadcast_buffer
        assert isinstance(buffer.message_event, loopsafe.LoopSafeEvent)
        before = buffer.message_counter
        server.scene.add_frame("/probe")  # a push from this (non-loop) thread
        assert buffer.message_counter > before
    finally:
        server.stop()

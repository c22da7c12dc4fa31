"""viewer.server.loopsafe: viser's buffer wake-up made thread-safe (invariants of asyncio's
contract).

The oracle is asyncio's own rule: an event's waiters may only be touched in its loop's
thread. A ``set()`` from another thread must leave them alone (only the flag is raised),
and the loop's ``set()`` (what viser schedules with ``call_soon_threadsafe``) must wake
them even though the flag is already up.
"""

from __future__ import annotations

import asyncio
import threading

import viser
from attitude_lab.viewer.server import loopsafe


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


def test_invariant_one_wakeup_wakes_every_closed_block_with_one_loop_call():
    """Inside ``one_wakeup()`` closing an ``atomic()`` block schedules nothing; at its end
    one ``call_soon_threadsafe`` per loop wakes every buffer whose block closed (viser's own
    ``atomic_end`` schedules one per block), so no message is left unannounced."""
    from viser.infra._async_message_buffer import AsyncMessageBuffer

    assert loopsafe.install() is True
    loop, thread = _loop_thread()
    calls: list = []
    original = loop.call_soon_threadsafe

    def counting(callback, *args):
        calls.append(callback)
        return original(callback, *args)

    loop.call_soon_threadsafe = counting  # type: ignore[method-assign]
    try:
        buffers = [AsyncMessageBuffer(loop, persistent_messages=False) for _ in range(5)]
        woke = [threading.Event() for _ in buffers]

        async def waiter(buffer, flag) -> None:
            await buffer.message_event.wait()
            flag.set()

        for buffer in buffers:
            buffer.message_event.clear()
        for buffer, flag in zip(buffers, woke, strict=True):
            asyncio.run_coroutine_threadsafe(waiter(buffer, flag), loop)
        pause = threading.Event()
        while not all(b.message_event._waiters for b in buffers) and not pause.wait(0.01):
            pass
        calls.clear()
        with loopsafe.one_wakeup():
            for buffer in buffers:
                buffer.atomic_start()
                buffer.atomic_end()
            assert calls == []  # deferred
            assert not any(flag.is_set() for flag in woke)
        assert len(calls) == 1
        assert all(flag.wait(5.0) for flag in woke)
        assert all(b.atomic_counter == 0 for b in buffers)
        # Outside the block (or in another thread) viser's own behaviour: one call per block.
        calls.clear()
        buffers[0].atomic_start()
        buffers[0].atomic_end()
        assert len(calls) == 1
        # A nested block still defers to the outermost one, and an error inside still wakes.
        calls.clear()
        try:
            with loopsafe.one_wakeup():
                with loopsafe.one_wakeup():
                    buffers[1].atomic_start()
                    buffers[1].atomic_end()
                assert calls == []
                raise RuntimeError("a tab's tick failed")
        except RuntimeError:
            pass
        assert len(calls) == 1
    finally:
        loop.call_soon_threadsafe = original  # type: ignore[method-assign]
        loop.call_soon_threadsafe(loop.stop)
        thread.join(5.0)
        loop.close()

"""Latest-only background computation: the newest request wins, a superseded one is cancelled.

GUI callbacks never compute: they call :meth:`LatestOnlyRunner.submit` with the settings they
recorded. Each runner (one per browser tab) computes on a thread of its own, one job at a time,
so one tab's computes never wait behind another's. In the app that thread hands the work to a
worker process and waits (:mod:`viewer.compute.pool`: off the server's GIL); without a pool it
computes itself (the compiled kernels release the GIL). When a newer request arrives while a job
runs, that job's cancel token is set (``cancelled=True`` runners pass it to ``compute``: the
propagation stops within ~0.1 s); a result whose request is no longer the newest is dropped.
Only a result whose request is still the newest reaches ``on_result``.

``niceness(settings)`` (optional) lowers the OS priority of the thread computing those
settings (Linux: per-thread nice value), so that heavy computes yield the CPU to light ones
and to the animation loop. A thread can raise its nice value but not lower it again, hence a
fresh thread per job (cheap next to any propagation).

:class:`SingleJob` is the export counterpart: at most one job at a time, repeated starts merged
while one runs, cancelled on :meth:`SingleJob.close`.
"""

from __future__ import annotations

import logging
import os
import threading
import time
from collections.abc import Callable
from concurrent.futures import Executor
from dataclasses import dataclass
from typing import Any, Generic, TypeVar

__all__ = [
    "CancelEvent",
    "ComputeOutcome",
    "LatestOnlyRunner",
    "SingleJob",
    "lower_thread_priority",
]

log = logging.getLogger(__name__)

S = TypeVar("S")
R = TypeVar("R")


def lower_thread_priority(niceness: int) -> bool:
    """Raise the calling thread's nice value by ``niceness`` (> 0); False where unsupported.

    Linux keeps a nice value per thread (``setpriority(PRIO_PROCESS, tid)``); elsewhere this
    would renice the whole process, so it is skipped there.
    """
    if niceness <= 0 or not hasattr(os, "setpriority") or not os.uname().sysname == "Linux":
        return False
    try:
        tid = threading.get_native_id()
        os.setpriority(os.PRIO_PROCESS, tid, os.getpriority(os.PRIO_PROCESS, tid) + niceness)
    except OSError:
        return False
    return True


class CancelEvent(threading.Event):
    """A cancel token (``threading.Event``) that also calls back when it is set.

    :class:`viewer.compute.pool.ComputePool` registers a wake-up with
    :meth:`add_callback`, so the thread waiting for a worker process sleeps until the worker
    answers or the token is set, instead of polling the token (30 tabs' waiting threads
    polling would take the server's GIL hundreds of times a second).
    """

    def __init__(self) -> None:
        super().__init__()
        self._callbacks: list[Callable[[], None]] = []
        self._callbacks_lock = threading.Lock()

    def add_callback(self, fn: Callable[[], None]) -> None:
        """Call ``fn()`` when the token is set (at once if it already is)."""
        with self._callbacks_lock:
            if not self.is_set():
                self._callbacks.append(fn)
                return
        fn()

    def set(self) -> None:
        super().set()
        with self._callbacks_lock:
            callbacks, self._callbacks = self._callbacks, []
        for fn in callbacks:
            fn()


@dataclass(frozen=True)
class ComputeOutcome(Generic[S, R]):
    """What ``on_result`` receives: the request it answers and either a result or an error.

    ``seq`` numbers requests per runner (1, 2, ...); ``requested_at`` is the
    :func:`time.perf_counter` time of the ``submit``; ``compute_s`` the compute's wall time.
    """

    seq: int
    settings: S
    result: R | None
    error: BaseException | None
    requested_at: float
    compute_s: float


class LatestOnlyRunner(Generic[S, R]):
    """Run ``compute(settings)`` in the background, only ever for the newest settings.

    ``on_result(outcome)`` is called from the worker thread with the outcome of the newest
    request (a success or the exception ``compute`` raised); outcomes of requests superseded
    while they computed are dropped and counted in :attr:`dropped` (of which :attr:`cancelled`
    ended early because their token was set). ``on_start(seq)`` (optional) is called when a
    compute begins. With ``cancellable=True`` the call is ``compute(settings, cancel)``, where
    ``cancel`` is a :class:`threading.Event` set as soon as the request is superseded or the
    runner closed. Without ``executor`` each job runs on a fresh daemon thread of this runner
    (never more than one at a time); with one, jobs are submitted to it. Thread-safe.
    """

    def __init__(
        self,
        compute: Callable[..., R],
        on_result: Callable[[ComputeOutcome[S, R]], None],
        *,
        executor: Executor | None = None,
        on_start: Callable[[int], None] | None = None,
        cancellable: bool = False,
        niceness: Callable[[S], int] | None = None,
        name: str = "compute",
    ) -> None:
        self._compute = compute
        self._on_result = on_result
        self._on_start = on_start
        self._executor = executor
        self._cancellable = cancellable
        self._niceness = niceness
        self._name = name
        self._lock = threading.Lock()
        self._idle = threading.Condition(self._lock)
        self._pending: tuple[int, S, float] | None = None
        self._cancel: threading.Event | None = None  # token of the running job
        self._running = False
        self._closed = False
        self._seq = 0
        self._done_seq = 0
        self.dropped = 0
        self.cancelled = 0
        self.computed = 0
        self._in_compute = 0
        self.max_concurrent = 0  # most computes of this runner ever running at once (1)

    @property
    def latest_seq(self) -> int:
        """Number of the newest request submitted so far (0 before the first)."""
        with self._lock:
            return self._seq

    @property
    def busy(self) -> bool:
        """True while a compute runs or is pending."""
        with self._lock:
            return self._running

    def submit(self, settings: S) -> int:
        """Record ``settings`` as the newest request and make sure a worker will compute it.

        A running compute is told to stop (its token is set). Returns the request's sequence
        number. Never blocks on a compute.
        """
        with self._lock:
            if self._closed:
                return self._seq
            self._seq += 1
            self._pending = (self._seq, settings, time.perf_counter())
            if self._cancel is not None:
                self._cancel.set()  # superseded: stop it rather than let it finish unseen
            start = not self._running
            if start:
                self._running = True
            seq = self._seq
        if start:
            self._spawn()
        return seq

    def close(self) -> None:
        """Refuse new requests, forget a pending one and cancel the running one."""
        with self._lock:
            self._closed = True
            self._pending = None
            if self._cancel is not None:
                self._cancel.set()
            self._idle.notify_all()

    def wait_idle(self, timeout: float | None = None) -> bool:
        """Block until no compute is running or pending; False on timeout."""
        deadline = None if timeout is None else time.monotonic() + timeout
        with self._lock:
            while self._running:
                remaining = None if deadline is None else deadline - time.monotonic()
                if remaining is not None and remaining <= 0.0:
                    return False
                self._idle.wait(remaining)
            return True

    def _spawn(self) -> None:
        if self._executor is None:
            threading.Thread(target=self._run_one, name=self._name, daemon=True).start()
        else:
            self._executor.submit(self._run_one)

    def _run_one(self) -> None:
        """Compute the pending request, deliver or drop it, hand over to a fresh thread."""
        with self._lock:
            if self._pending is None or self._closed:
                self._running = False
                self._idle.notify_all()
                return
            seq, settings, requested_at = self._pending
            self._pending = None
            cancel = self._cancel = CancelEvent()
            self._in_compute += 1
            self.max_concurrent = max(self.max_concurrent, self._in_compute)
        if self._niceness is not None and self._executor is None:
            try:
                lower_thread_priority(int(self._niceness(settings)))
            except Exception:  # a priority is a nicety: never lose the compute over it
                log.debug("could not lower the compute thread's priority", exc_info=True)
        if self._on_start is not None:
            self._on_start(seq)
        start = time.perf_counter()
        result: Any = None
        error: BaseException | None = None
        try:
            if self._cancellable:
                result = self._compute(settings, cancel)
            else:
                result = self._compute(settings)
        except Exception as exc:  # reported to on_result, never lost in the pool
            error = exc
        elapsed = time.perf_counter() - start
        with self._lock:
            self._in_compute -= 1
            self._cancel = None
            stale = self._pending is not None or self._closed or cancel.is_set()
            if stale:
                self.dropped += 1
                if error is not None:
                    self.cancelled += 1
            else:
                self.computed += 1
                self._done_seq = seq
            again = self._pending is not None and not self._closed
        if not stale:
            try:
                self._on_result(ComputeOutcome(seq, settings, result, error, requested_at, elapsed))
            except Exception:
                log.exception("on_result failed")
        del result, error  # a dropped trajectory must not live on in this frame
        if again:
            self._spawn()  # the next job gets a fresh thread (and its own priority)
            return
        with self._lock:
            if self._pending is not None and not self._closed:  # arrived just now
                again = True
            else:
                self._running = False
                self._idle.notify_all()
        if again:
            self._spawn()


class SingleJob:
    """At most one background job at a time (an export); starts while one runs are merged.

    ``start(job)`` runs ``job(cancel)`` on a daemon thread and returns True, or returns False
    without doing anything when a job is already running (a repeated click). :meth:`close`
    sets the running job's token and refuses new jobs; :meth:`wait_idle` waits for it.
    """

    def __init__(self, *, name: str = "export") -> None:
        self._name = name
        self._lock = threading.Lock()
        self._idle = threading.Condition(self._lock)
        self._cancel: threading.Event | None = None
        self._closed = False
        self.merged = 0

    @property
    def busy(self) -> bool:
        with self._lock:
            return self._cancel is not None

    def start(self, job: Callable[[threading.Event], None]) -> bool:
        with self._lock:
            if self._closed:
                return False
            if self._cancel is not None:
                self.merged += 1
                return False
            cancel = self._cancel = threading.Event()
        threading.Thread(target=self._run, args=(job, cancel), name=self._name, daemon=True).start()
        return True

    def _run(self, job: Callable[[threading.Event], None], cancel: threading.Event) -> None:
        try:
            job(cancel)
        except Exception:
            log.exception("%s failed", self._name)
        finally:
            with self._lock:
                self._cancel = None
                self._idle.notify_all()

    def close(self) -> None:
        with self._lock:
            self._closed = True
            if self._cancel is not None:
                self._cancel.set()

    def wait_idle(self, timeout: float | None = None) -> bool:
        deadline = None if timeout is None else time.monotonic() + timeout
        with self._lock:
            while self._cancel is not None:
                remaining = None if deadline is None else deadline - time.monotonic()
                if remaining is not None and remaining <= 0.0:
                    return False
                self._idle.wait(remaining)
            return True

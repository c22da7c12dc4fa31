"""Latest-only background computation: the newest request wins, stale results are dropped.

GUI callbacks never compute: they call :meth:`LatestOnlyRunner.submit` with the settings they
recorded. One job per runner is in flight at a time on a shared executor (so 30 browser tabs
share a few worker threads instead of 30 busy ones). When a compute finishes and a newer
request has arrived meanwhile, its result is discarded and the newest settings are computed
next; only a result whose request is still the newest reaches ``on_result``.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from concurrent.futures import Executor
from dataclasses import dataclass
from typing import Any, Generic, TypeVar

__all__ = ["ComputeOutcome", "LatestOnlyRunner"]

S = TypeVar("S")
R = TypeVar("R")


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
    while they computed are dropped and counted in :attr:`dropped`. ``on_start(seq)`` (optional)
    is called when a compute begins. Thread-safe.
    """

    def __init__(
        self,
        compute: Callable[[S], R],
        on_result: Callable[[ComputeOutcome[S, R]], None],
        *,
        executor: Executor | None = None,
        on_start: Callable[[int], None] | None = None,
    ) -> None:
        self._compute = compute
        self._on_result = on_result
        self._on_start = on_start
        self._executor = executor
        self._lock = threading.Lock()
        self._idle = threading.Condition(self._lock)
        self._pending: tuple[int, S, float] | None = None
        self._running = False
        self._closed = False
        self._seq = 0
        self._done_seq = 0
        self.dropped = 0
        self.computed = 0

    @property
    def latest_seq(self) -> int:
        """Number of the newest request submitted so far (0 before the first)."""
        with self._lock:
            return self._seq

    def submit(self, settings: S) -> int:
        """Record ``settings`` as the newest request and make sure a worker will compute it.

        Returns the request's sequence number. Never blocks on a compute.
        """
        with self._lock:
            if self._closed:
                return self._seq
            self._seq += 1
            self._pending = (self._seq, settings, time.perf_counter())
            start = not self._running
            if start:
                self._running = True
            seq = self._seq
        if start:
            if self._executor is None:
                threading.Thread(target=self._drain, daemon=True).start()
            else:
                self._executor.submit(self._drain)
        return seq

    def close(self) -> None:
        """Refuse new requests and forget a pending one (a running compute finishes, unseen)."""
        with self._lock:
            self._closed = True
            self._pending = None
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

    def _drain(self) -> None:
        while True:
            with self._lock:
                if self._pending is None or self._closed:
                    self._running = False
                    self._idle.notify_all()
                    return
                seq, settings, requested_at = self._pending
                self._pending = None
            if self._on_start is not None:
                self._on_start(seq)
            start = time.perf_counter()
            result: Any = None
            error: BaseException | None = None
            try:
                result = self._compute(settings)
            except Exception as exc:  # reported to on_result, never lost in the pool
                error = exc
            elapsed = time.perf_counter() - start
            with self._lock:
                stale = self._pending is not None or self._closed
                if stale:
                    self.dropped += 1
                else:
                    self.computed += 1
                    self._done_seq = seq
            if not stale:
                self._on_result(ComputeOutcome(seq, settings, result, error, requested_at, elapsed))

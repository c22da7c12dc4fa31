"""Computes in worker processes, so that a class's computes never wait for the server's GIL.

A tab's compute (propagation, display data, reference) is a pure function of its request
(:func:`compute_prepared`). In one process it shares the GIL with the animation loop and
viser's event loop, so under a class of playing tabs its wall time grows to a multiple of its
CPU time and the change -> new frame tail grows with it (``benchmarks/bench_classroom.py``;
figures in docs/benchmarks.md). :class:`ComputePool` runs the same function in
worker processes instead, each with a GIL of its own:

* **two lanes**: light computes (estimated below :data:`viewer.compute.budget.LIGHT_COMPUTE_S`) go
to
  :data:`LIGHT_WORKERS` processes at normal priority; heavy ones to up to
  :data:`HEAVY_WORKERS` processes niced by :data:`viewer.compute.budget.HEAVY_NICENESS` and, on
  Linux, in the idle scheduling class (``SCHED_IDLE``: CPU time nothing else wants), so the
  heaviest allowed computes of a few tabs never delay a light one (nor the animation);
* **cancellation**: each running request owns a byte of a shared-memory array; the waiting
  thread (the tab's compute thread) sets it as soon as the tab's cancel token is set,
  and the worker's kernels check it between chunks (the propagation stops within ~0.1 s);
* **warm workers**: processes are forked from a fork server that has imported and run the
  compiled kernels once (``viewer.compute.preload``), so a new worker starts warm;
* **stopping**: :meth:`ComputePool.close` never waits for a worker being started (the first
  ones wait for the fork server's preload, seconds on a loaded machine): a Ctrl-C in the
  server's first seconds stops it at once (``viewer.compute.preload`` keeps the late worker
  quiet);
* **failures**: a worker that dies (killed, out of memory) is reported as a
  :class:`ComputeProcessError` for its own request only. ``concurrent.futures`` fails every
  request of the lane's pool when one of its workers dies (``BrokenProcessPool``) and stops
  the others: the lane gets a fresh pool and each request that was not on the dead worker
  (queued, or on a worker alive when the pool broke) is submitted again, once. Each worker
  writes its pid into the request's slot as it takes it, so the pool knows which one was
  lost. A server that dies takes its workers with it (each watches the server's pid).

Results (a :class:`~viewer.compute.display.Prepared`, 1-10 MB for the presets) come back pickled.
The waiting thread holds no GIL while it waits, so the tab's other machinery is unchanged:
:class:`~viewer.compute.worker.LatestOnlyRunner` still keeps at most one compute per tab.
"""

from __future__ import annotations

import concurrent.futures as cf
import contextlib
import dataclasses
import logging
import multiprocessing as mp
import os
import select
import signal
import threading
import time
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol, TypeVar

try:
    import fcntl
except ImportError:  # pragma: no cover - not on Linux
    fcntl = None  # type: ignore[assignment]

from attitude_lab.propagation.core.limits import (
    CancelToken,
    PropagationCancelled,
    WorkEstimate,
    check_cancel,
)
from attitude_lab.propagation.core.processes import process_gone
from attitude_lab.propagation.scenarios.scenario import Scenario
from attitude_lab.viewer.compute.allocator import configure_allocator, release_free_memory
from attitude_lab.viewer.compute.budget import HEAVY_NICENESS
from attitude_lab.viewer.compute.display import Prepared, prepare_display
from attitude_lab.viewer.compute.executor_compat import manager_thread, pipe_readers
from attitude_lab.viewer.compute.reference import compute_reference, start_reference

__all__ = [
    "HEAVY_WORKERS",
    "LIGHT_WORKERS",
    "PIPE_BYTES",
    "POLL_S",
    "ComputePool",
    "ComputeProcessError",
    "ComputeRequest",
    "PoolJob",
    "compute_prepared",
]

log = logging.getLogger(__name__)

#: Worker processes for light computes (normal priority). Two keep one free while the other
#: computes; a light compute takes tens of milliseconds.
LIGHT_WORKERS = 2
#: Most worker processes for heavy computes (niced, idle class); a fourth heavy tab waits for one.
HEAVY_WORKERS = 3
#: Longest a cancel waits to reach the worker when its token offers no callback [s] (the
#: waiting thread's poll interval; a :class:`viewer.compute.worker.CancelEvent` reaches it at once).
POLL_S = 0.01
#: Longest :meth:`ComputePool.close` waits for its workers to end [s].
CLOSE_WAIT_S = 0.5
#: Delay from a job's end to the worker's ``malloc_trim`` [s]: its answer is sent first.
TRIM_DELAY_S = 0.05
#: Buffer asked for the pipes a result or a job crosses [bytes] (capped by the system).
PIPE_BYTES = 4 * 2**20
#: Cancel slots in shared memory: one per request in flight (at most two per tab: a compute
#: and an export).
SLOTS = 4096

T_co = TypeVar("T_co", covariant=True)
R = TypeVar("R")


class PoolJob(Protocol[T_co]):
    """What :meth:`ComputePool.run` runs: a picklable callable ``job(cancel) -> result``."""

    def __call__(self, cancel: CancelToken | None = None) -> T_co: ...


@dataclass(frozen=True)
class ComputeRequest:
    """Everything one compute needs (pickled to a worker process).

    ``euler_sequence`` and ``unwrap``: the Euler plot's choice; ``poinsot``: also build the
    Poinsot view's data; ``reference``: also compute the reference solution
    (:mod:`viewer.compute.reference`); ``estimate``: the scenario's work estimate, computed
    once where the change was admitted (:class:`viewer.compute.budget.AdmittedChange`).
    """

    scenario: Scenario
    euler_sequence: str = "123"
    unwrap: bool = True
    poinsot: bool = False
    reference: bool = False
    estimate: WorkEstimate | None = None

    def __call__(self, cancel: CancelToken | None = None) -> Prepared:
        return compute_prepared(self, cancel)


def compute_prepared(request: ComputeRequest, cancel: CancelToken | None = None) -> Prepared:
    """The tab's compute: :func:`~viewer.compute.display.prepare_display` plus the reference.

    The reference (when asked for) propagates on a thread of its own beside the display
    preparation. A set ``cancel`` raises :class:`~propagation.core.limits.PropagationCancelled`.
    """
    s, est = request.scenario, request.estimate
    pending = start_reference(s, cancel=cancel, estimate=est) if request.reference else None
    try:
        p = prepare_display(
            s,
            euler_sequence=request.euler_sequence,
            unwrap=request.unwrap,
            cancel=cancel,
            poinsot=request.poinsot,
            estimate=est,
        )
        if not request.reference:
            return p
        # method_s: the method's whole propagation, as the reference's own figure is.
        ref = compute_reference(
            s, p.trajectory, pending=pending, cancel=cancel, estimate=est, method_s=p.compute_s
        )
    except BaseException:
        if pending is not None:
            pending.abort()
        raise
    return dataclasses.replace(p, reference=ref)


class ComputeProcessError(RuntimeError):
    """A worker process ended before answering (killed, out of memory)."""


class _Resubmit(Exception):  # noqa: N818 - a signal between two methods, never raised out
    """The request's pool broke while its own worker was alive: submit it again."""


def _lost() -> ComputeProcessError:
    return ComputeProcessError(
        "the compute process stopped unexpectedly (out of memory or killed); "
        "change a value to try again"
    )


# ---- worker side ---------------------------------------------------------------------------
# A worker process holds the shared cancel flags it was started with: process state, set once
# by the pool's initializer (never in the server process).
_worker_flags: Any = None
_worker_started: Any = None
_worker_pids: Any = None
_worker_trim: threading.Event | None = None


class _SharedFlag:
    """Cancel token of one request inside a worker: its byte of the shared array."""

    def __init__(self, flags: Any, slot: int) -> None:
        self._flags = flags
        self._slot = slot

    def is_set(self) -> bool:
        return bool(self._flags[self._slot])


def _exit_with(server_pid: int) -> None:
    """End this worker as soon as the server process is gone (killed, crashed).

    A worker holds both ends of its task queue, so it would never see the server go and would
    keep the server's stdout/stderr pipes open for ever. Linux: a pidfd becomes readable when
    the process exits (zombie or reaped); elsewhere the pid is polled.
    """
    try:
        fd = os.pidfd_open(server_pid)
    except (AttributeError, OSError):
        fd = None
    if fd is not None:
        select.select([fd], [], [])
    else:
        while True:
            time.sleep(1.0)
            try:
                os.kill(server_pid, 0)
            except ProcessLookupError:
                break
            except PermissionError:
                continue
    os._exit(0)


def _init_worker(flags: Any, started: Any, pids: Any, niceness: int, server_pid: int) -> None:
    global _worker_flags, _worker_started, _worker_pids, _worker_trim
    _worker_flags, _worker_started, _worker_pids = flags, started, pids
    threading.Thread(target=_exit_with, args=(server_pid,), name="exit-with", daemon=True).start()
    # Ctrl-C in a terminal reaches the whole process group: the server stops its workers.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    if niceness > 0 and hasattr(os, "nice"):
        with contextlib.suppress(OSError):
            os.nice(niceness)
        if hasattr(os, "sched_setscheduler"):
            # SCHED_IDLE: the heavy lane runs only on CPU time nothing else wants, so the
            # animation and the light computes never share a core with it (nice alone still
            # gives it ~10 % of a busy core).
            with contextlib.suppress(OSError):
                os.sched_setscheduler(0, os.SCHED_IDLE, os.sched_param(0))
    configure_allocator()
    _worker_trim = threading.Event()
    trim = threading.Thread(target=_trim_after_jobs, args=(_worker_trim,), daemon=True)
    trim.start()


def _trim_after_jobs(wanted: threading.Event) -> None:
    """Give a finished job's freed memory back to the OS, once its answer is on its way
    (``malloc_trim`` takes a few ms: done in the job's thread it delayed every result)."""
    while True:
        wanted.wait()
        time.sleep(TRIM_DELAY_S)
        wanted.clear()
        release_free_memory()


def _run_in_worker(job: PoolJob[Any], slot: int) -> Any:
    token = _SharedFlag(_worker_flags, slot)
    _worker_pids[slot] = os.getpid()  # before started: the server reads it once started is set
    _worker_started[slot] = 1  # before the check: a cancel not seen here was seen in the server
    try:
        check_cancel(token)
        return job(token)
    finally:
        if _worker_trim is not None:
            _worker_trim.set()  # a heavy compute's arrays go back to the OS, just after


# ---- server side ---------------------------------------------------------------------------


def _widen_pipes(pool: cf.ProcessPoolExecutor) -> None:
    """Give the pool's request and result pipes :data:`PIPE_BYTES` of buffer (Linux).

    A result (about 3 MB for the default scenario) crosses a 64 KiB pipe in dozens of reads,
    and after each the server's reading thread has to win the GIL back from the animation
    loop and viser's event loop; with a 1 MiB pipe it takes three. Best effort: an
    unprivileged process may not exceed ``/proc/sys/fs/pipe-max-size`` (1 MiB by default),
    and another platform keeps its pipes as they are.
    """
    set_size = getattr(fcntl, "F_SETPIPE_SZ", 1031) if fcntl is not None else None
    if set_size is None:
        return
    try:
        limit = int(Path("/proc/sys/fs/pipe-max-size").read_text())
    except (OSError, ValueError):
        limit = 2**20
    size = min(PIPE_BYTES, limit)
    for reader in pipe_readers(pool):
        with contextlib.suppress(OSError, ValueError, AttributeError):
            fcntl.fcntl(reader.fileno(), set_size, size)


class _Lane:
    """One process pool (light or heavy), rebuilt when a worker dies.

    ``generation`` counts the pools: every request of a broken pool reports the break, and
    only the first report of a generation renews the lane (a later one would throw away the
    fresh pool and the requests already submitted to it again).
    """

    def __init__(self, workers: int, niceness: int, flags: tuple[Any, Any, Any], ctx: Any) -> None:
        self._workers = workers
        self._niceness = niceness
        self._flags = flags
        self._ctx = ctx
        self._lock = threading.Lock()
        self._closed = False
        self._manager: threading.Thread | None = None
        self._closer: threading.Thread | None = None
        self._generation = 0
        self._pool = self._new_pool()

    def _new_pool(self) -> cf.ProcessPoolExecutor:
        pool = cf.ProcessPoolExecutor(
            self._workers,
            mp_context=self._ctx,
            initializer=_init_worker,
            initargs=(*self._flags, self._niceness, os.getpid()),
        )
        _widen_pipes(pool)
        return pool

    def submit(self, job: PoolJob[Any], slot: int) -> tuple[cf.Future[Any], int]:
        """Submit ``job``; the future and the generation of the pool that runs it."""
        with self._lock:
            if self._closed:
                raise PropagationCancelled("the server is stopping")
            try:
                fut = self._pool.submit(_run_in_worker, job, slot)
            except BrokenProcessPool:
                self._renew()
                fut = self._pool.submit(_run_in_worker, job, slot)
            if self._closed:  # close() came while this submit started a worker
                self._pool.shutdown(wait=False, cancel_futures=True)
            return fut, self._generation

    def broken(self, generation: int) -> None:
        """A worker of pool ``generation`` died: the lane gets a fresh pool, once per break."""
        with self._lock:
            if not self._closed and generation == self._generation:
                self._renew()

    def _renew(self) -> None:  # lock held
        self._pool.shutdown(wait=False, cancel_futures=True)
        self._generation += 1
        self._pool = self._new_pool()

    def flush(self) -> None:
        """Queue a no-op, so the lane's queue feeder thread lets go of the job it sent last.

        ``multiprocessing``'s feeder keeps the last pickled job alive until the next one is
        sent: after a CSV export, a whole pickled trajectory (about 70 MiB for the largest
        allowed run) would stay resident in the server for ever.
        """
        with self._lock:
            if not self._closed:
                with contextlib.suppress(BrokenProcessPool, RuntimeError):
                    self._pool.submit(os.getpid)

    def warm(self) -> None:
        """Start every worker now (each first job would otherwise wait for its process).

        Outside the lane's lock: the first worker waits for the fork server to start and
        preload the kernels (seconds on a loaded machine), and a Ctrl-C meanwhile must not
        wait for it (:meth:`close`).
        """
        futures = []
        for _ in range(self._workers):
            with self._lock:
                if self._closed:
                    break
                pool = self._pool
            try:
                futures.append(pool.submit(os.getpid))
            except (BrokenProcessPool, RuntimeError):  # closed or renewed meanwhile
                break
        cf.wait(futures, timeout=60.0)

    def close(self) -> None:
        """Stop the lane without waiting for a worker being started (see :meth:`join`).

        ``concurrent.futures`` starts a worker inside ``submit`` holding the lock that
        ``shutdown`` needs, and the first one waits for the fork server: so the shutdown runs
        on a thread of its own, and the lane's lock is waited for only briefly.
        """
        self._closed = True  # seen by a submit or warm that holds the lock now
        locked = self._lock.acquire(timeout=CLOSE_WAIT_S / 2)
        try:
            pool = self._pool
            # shutdown() forgets the manager thread: kept for join().
            self._manager = manager_thread(pool)
        finally:
            if locked:
                self._lock.release()
        self._closer = threading.Thread(
            target=pool.shutdown,
            kwargs={"wait": False, "cancel_futures": True},
            name="compute-lane-close",
            daemon=True,
        )
        self._closer.start()

    def join(self, timeout: float) -> None:
        """Wait up to ``timeout`` s for the closed pool's manager thread to end.

        Python 3.11's exit handler wakes a still-running manager thread through a pipe that
        thread may be closing at that moment ("Exception ignored ... Bad file descriptor" on
        stderr; CPython gh-125451). The thread ends once its cancelled workers have returned,
        well within a second; at exit Python would wait for it anyway.
        """
        deadline = time.monotonic() + timeout
        if self._closer is not None:
            self._closer.join(timeout)
        if self._manager is not None:
            self._manager.join(max(0.0, deadline - time.monotonic()))


class ComputePool:
    """Worker processes for the tabs' computes (see the module docstring).

    ``light_workers`` / ``heavy_workers``: processes per lane; ``heavy_niceness``: the heavy
    lane's nice value (Linux; ignored where unsupported). :meth:`run` is called from a tab's
    compute thread and blocks (without the GIL) until the worker answers. Thread-safe.
    """

    def __init__(
        self,
        *,
        light_workers: int = LIGHT_WORKERS,
        heavy_workers: int = HEAVY_WORKERS,
        heavy_niceness: int = HEAVY_NICENESS,
    ) -> None:
        if light_workers < 1 or heavy_workers < 1:
            raise ValueError("light_workers and heavy_workers must be at least 1")
        ctx = mp.get_context(
            "forkserver" if "forkserver" in mp.get_all_start_methods() else "spawn"
        )
        if ctx.get_start_method() == "forkserver":
            ctx.set_forkserver_preload(["attitude_lab.viewer.compute.preload"])
        self._flags = ctx.RawArray("b", SLOTS)  # set: cancel this slot's request
        self._started = ctx.RawArray("b", SLOTS)  # set by the worker that takes the request
        self._pids = ctx.RawArray("i", SLOTS)  # that worker's pid
        self._free = list(range(SLOTS - 1, -1, -1))
        self._lock = threading.Lock()
        self._lanes = {
            "light": _Lane(light_workers, 0, (self._flags, self._started, self._pids), ctx),
            "heavy": _Lane(
                heavy_workers, heavy_niceness, (self._flags, self._started, self._pids), ctx
            ),
        }

    def warm(self) -> None:
        """Start the light lane's processes now (the heavy lane starts on demand)."""
        self._lanes["light"].warm()

    def run(self, job: PoolJob[R], cancel: CancelToken | None = None, *, heavy: bool = False) -> R:
        """Run ``job`` (a :class:`ComputeRequest`, a :class:`viewer.compute.export.CsvExport`)
        in a worker of the light or heavy lane and return its result.

        A set ``cancel`` reaches the worker at once when it is a
        :class:`viewer.compute.worker.CancelEvent` (it calls back), else within :data:`POLL_S`; the
        call then waits for the worker to stop (so a tab never has two computes running) and
        raises
        :class:`~propagation.core.limits.PropagationCancelled`. Errors the compute raised are
        re-raised here; a worker that died raises :class:`ComputeProcessError` in the request
        it had taken, and the lane's other requests are submitted again, once (module
        docstring).
        """
        check_cancel(cancel)
        lane = self._lanes["heavy" if heavy else "light"]
        try:
            return self._run_once(lane, job, cancel)
        except _Resubmit as first:
            # Its pool broke under it, but its own worker was alive (or it had not started):
            # once more on the lane's fresh pool, from the start.
            check_cancel(cancel)
            log.info("a compute worker died; a request of another worker is submitted again")
            try:
                return self._run_once(lane, job, cancel)
            except _Resubmit as again:
                raise _lost() from again.__cause__ or first.__cause__

    def _run_once(self, lane: _Lane, job: PoolJob[R], cancel: CancelToken | None) -> R:
        """One submission of :meth:`run`; raises :class:`_Resubmit` when the lane's pool broke
        while the request's own worker was alive (or before any worker took it)."""
        slot = self._take_slot()
        self._flags[slot] = self._started[slot] = 0
        self._pids[slot] = 0
        try:
            fut, generation = lane.submit(job, slot)
        except BaseException:
            self._give_slot(slot)
            raise
        # Whose worker died is decided as the break is reported, before the slot is reused:
        # concurrent.futures fails the requests first and only then stops the live workers.
        own_worker_lost: list[bool] = []
        fut.add_done_callback(lambda f: own_worker_lost.append(self._worker_lost(f, slot)))
        # The slot is reused only once its worker is done with it.
        fut.add_done_callback(lambda _f: self._give_slot(slot))
        if getattr(job, "large_arguments", False):
            fut.add_done_callback(lambda _f: lane.flush())
        # Sleep until the worker answers or the token is set: woken by callbacks when the
        # token offers them (worker.CancelEvent), else polling it every POLL_S.
        wake = threading.Event()
        fut.add_done_callback(lambda _f: wake.set())
        add_callback = getattr(cancel, "add_callback", None)
        if add_callback is not None:
            add_callback(wake.set)
            wake.wait()
        else:
            while not wake.wait(POLL_S) and not (cancel is not None and cancel.is_set()):
                pass
        if not fut.done():  # the token was set
            self._flags[slot] = 1
            # Still queued (in the executor, or handed to a busy worker's queue): it will
            # never compute, so the tab need not wait for the lane. A started one is waited
            # for (it stops within ~0.1 s): never two computes of a tab at once.
            if fut.cancel() or not self._started[slot]:
                raise PropagationCancelled("superseded before it started")
            cf.wait([fut])
        if fut.cancelled():
            raise PropagationCancelled("superseded before it started")
        try:
            return fut.result()
        except BrokenProcessPool as exc:
            lane.broken(generation)
            if any(own_worker_lost):
                raise _lost() from exc
            if cancel is not None and cancel.is_set():
                raise PropagationCancelled("superseded while its lane restarted") from exc
            raise _Resubmit from exc

    def _worker_lost(self, fut: cf.Future[Any], slot: int) -> bool:
        """``fut`` failed because the worker that had taken it died (not merely its pool)."""
        if fut.cancelled() or not isinstance(fut.exception(), BrokenProcessPool):
            return False
        return bool(self._started[slot]) and process_gone(self._pids[slot])

    def close(self, *, wait_s: float = CLOSE_WAIT_S) -> None:
        """Cancel every running compute and stop the workers; returns once they have ended,
        or after ``wait_s`` seconds (their cancelled kernels return within ~0.1 s)."""
        for i in range(SLOTS):
            self._flags[i] = 1
        for lane in self._lanes.values():
            lane.close()
        deadline = time.monotonic() + wait_s
        for lane in self._lanes.values():
            lane.join(max(0.0, deadline - time.monotonic()))

    def _take_slot(self) -> int:
        with self._lock:
            if not self._free:
                raise RuntimeError(f"more than {SLOTS} computes at once; try again shortly")
            return self._free.pop()

    def _give_slot(self, slot: int) -> None:
        with self._lock:
            self._free.append(slot)

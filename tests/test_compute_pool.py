"""viewer.compute.pool: the tabs' computes in worker processes (issue 7.1, the latency tail).

Oracles: the same compute on the calling thread (cross-implementation: identical arrays); the
process table (/proc: which worker runs, at which nice value and scheduling class); the
pipes' buffer sizes (fcntl); the issue's bounds (a cancel
reaches the kernel within 100 ms, asserted with margin: tests/bounds.py; a light compute is
not delayed by heavy ones).
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
import worker_probe
from attitude_lab.propagation.core.limits import PropagationCancelled
from attitude_lab.propagation.methods.base import MethodNotApplicable
from attitude_lab.propagation.scenarios.scenario import load_scenario
from attitude_lab.viewer.compute.budget import COMPUTE_BUDGET_S, HEAVY_NICENESS
from attitude_lab.viewer.compute.export import AemExport, CsvExport, aem_bytes, csv_bytes
from attitude_lab.viewer.compute.pool import (
    PIPE_BYTES,
    ComputePool,
    ComputeProcessError,
    ComputeRequest,
    compute_prepared,
)
from attitude_lab.viewer.compute.worker import CancelEvent
from bounds import CANCEL_S, HEAVY_CANCEL_S
from server_process import descendants, heaviest_rate_scale


@pytest.fixture(scope="module")
def pool():
    p = ComputePool(light_workers=1, heavy_workers=3)
    p.warm()
    yield p
    p.close()


@pytest.fixture(scope="module")
def heavy():
    """Five times the heaviest change the viewer allows: seconds of work if never cancelled."""
    seed = load_scenario("seed_torque_free")
    scale = 5.0 * heaviest_rate_scale(seed, COMPUTE_BUDGET_S)
    return seed.replace(omega0_B=np.asarray(seed.omega0_B) * scale)


def _running_workers() -> dict[int, int]:
    """pid -> nice value of this process's descendants that are on a CPU now."""
    out = {}
    for pid in descendants(os.getpid()):
        try:
            fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if fields[0] == "R":
            out[pid] = int(fields[16])
    return out


def _wait_running(nice: int, timeout: float = 20.0) -> int:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        for pid, n in _running_workers().items():
            if n == nice:
                return pid
        time.sleep(0.01)
    raise AssertionError(f"no worker at nice {nice} running within {timeout} s")


class _Background:
    """``pool.run(request, cancel, heavy=...)`` on a thread; ``outcome`` its result or error."""

    def __init__(
        self, pool: ComputePool, request: object, *, heavy: bool, token: type = threading.Event
    ) -> None:
        self.cancel = token()
        self.outcome: object = None
        self.ended = float("nan")
        self._thread = threading.Thread(target=self._run, args=(pool, request, heavy))
        self._thread.start()

    def _run(self, pool: ComputePool, request: ComputeRequest, heavy: bool) -> None:
        try:
            self.outcome = pool.run(request, self.cancel, heavy=heavy)
        except BaseException as exc:
            self.outcome = exc
        self.ended = time.perf_counter()

    def join(self, timeout: float = 60.0) -> object:
        self._thread.join(timeout)
        assert not self._thread.is_alive(), "pool.run did not return"
        return self.outcome


def test_cross_implementation_worker_result_equals_in_thread_compute(pool):
    request = ComputeRequest(
        load_scenario("lesson_constant_torque"), euler_sequence="321", poinsot=True, reference=True
    )
    here = compute_prepared(request)
    there = pool.run(request)
    for name in ("t", "q", "omega_B", "h_B"):
        np.testing.assert_array_equal(
            getattr(there.trajectory, name), getattr(here.trajectory, name)
        )
    np.testing.assert_array_equal(there.plot_x, here.plot_x)
    assert there.plot_ys.keys() == here.plot_ys.keys()
    for key, ys in here.plot_ys.items():
        for a, b in zip(there.plot_ys[key], ys, strict=True):
            np.testing.assert_array_equal(a, b)
    assert there.reference is not None and here.reference is not None
    np.testing.assert_array_equal(there.reference.error, here.reference.error)
    assert there.poinsot is not None and there.euler_sequence == "321"


def test_invariant_errors_cross_the_process_boundary(pool):
    request = ComputeRequest(load_scenario("seed_constant_torque").replace(method="exact"))
    with pytest.raises(MethodNotApplicable) as here:
        compute_prepared(request)
    with pytest.raises(MethodNotApplicable) as there:
        pool.run(request)
    assert str(there.value) == str(here.value)


@pytest.mark.parametrize("token", [threading.Event, CancelEvent], ids=["polled", "callback"])
def test_invariant_cancel_reaches_the_worker_and_stops_it(pool, heavy, token):
    job = _Background(pool, ComputeRequest(heavy), heavy=True, token=token)
    _wait_running(HEAVY_NICENESS)  # the heavy lane's niced worker is computing it
    time.sleep(0.2)
    t0 = time.perf_counter()
    job.cancel.set()
    assert isinstance(job.join(), PropagationCancelled)
    assert job.ended - t0 < HEAVY_CANCEL_S  # issue 7.1: 100 ms, in a niced lane (tests/bounds.py)
    # The worker is free again: the next compute of the lane runs at once.
    assert pool.run(ComputeRequest(load_scenario("seed_torque_free")), heavy=True) is not None


def test_invariant_light_compute_not_delayed_by_heavy_ones(pool, heavy):
    light = ComputeRequest(load_scenario("seed_torque_free"))
    t0 = time.perf_counter()
    pool.run(light)
    alone = time.perf_counter() - t0
    jobs = [_Background(pool, ComputeRequest(heavy), heavy=True) for _ in range(3)]
    try:
        pid = _wait_running(HEAVY_NICENESS)
        # Linux's idle class: the heavy lane only gets CPU time nothing else wants.
        assert os.sched_getscheduler(pid) == os.SCHED_IDLE
        assert os.sched_getscheduler(os.getpid()) == os.SCHED_OTHER  # the server is not
        time.sleep(0.3)
        assert all(j.outcome is None for j in jobs)  # the heavy computes still run
        t0 = time.perf_counter()
        pool.run(light)
        loaded = time.perf_counter() - t0
    finally:
        for j in jobs:
            j.cancel.set()
        for j in jobs:
            assert isinstance(j.join(), PropagationCancelled)
    # The light lane is a process of its own at normal priority: the three niced heavy
    # computes on two cores cost it little (in one process they shared its GIL). Fairness is
    # the requirement: relative to the same compute alone, with a 1 s floor for a loaded machine.
    assert loaded < max(1.0, 10 * alone), (alone, loaded)


def _announced_pid(path: Path, timeout: float = 60.0) -> int:
    """The pid a :class:`worker_probe.AnnounceThenRun` request wrote once its worker took it
    (a worker killed before would not fail it: the request is submitted again)."""
    deadline = time.monotonic() + timeout
    while not (path.exists() and path.read_text()):
        assert time.monotonic() < deadline, f"no worker took the request within {timeout} s"
        time.sleep(0.01)
    return int(path.read_text())


def test_invariant_a_killed_worker_is_reported_and_replaced(pool, heavy, tmp_path):
    announce, release = tmp_path / "pid", tmp_path / "release"
    release.touch()
    request = worker_probe.AnnounceThenRun(ComputeRequest(heavy), str(announce), str(release))
    job = _Background(pool, request, heavy=True)
    pid = _announced_pid(announce)
    os.kill(pid, signal.SIGKILL)
    outcome = job.join()
    assert isinstance(outcome, ComputeProcessError), outcome
    assert "stopped unexpectedly" in str(outcome)
    # The lane has a fresh pool: the next heavy-lane compute succeeds.
    p = pool.run(ComputeRequest(load_scenario("seed_torque_free")), heavy=True)
    assert len(p.trajectory) > 1


def test_invariant_a_killed_worker_fails_only_its_own_request(tmp_path):
    """Three requests on the three workers of a lane; one worker is killed (SIGKILL) while all
    three hold theirs. Oracles: the process table (which pid held which request, written by
    the request itself), and the same compute on the calling thread (the two others return
    exactly its arrays, although concurrent.futures failed the whole pool)."""
    # Niceness 0: the mechanism is the lane's, whatever its priority, and an idle-class lane
    # could wait for minutes on a loaded machine.
    three = ComputePool(light_workers=1, heavy_workers=3, heavy_niceness=0)
    request = ComputeRequest(load_scenario("seed_torque_free").replace(duration=20.0))
    release = tmp_path / "release"
    announce = [tmp_path / f"pid{i}" for i in range(3)]
    try:
        jobs = [
            _Background(
                three, worker_probe.AnnounceThenRun(request, str(a), str(release)), heavy=True
            )
            for a in announce
        ]
        pids = [_announced_pid(a) for a in announce]
        assert len(set(pids)) == 3, pids  # one request per worker
        os.kill(pids[1], signal.SIGKILL)
        # The pool notices the death (its manager thread watches the workers' sentinels)
        # before the others may go on: 0.2 s was too short under CI's load.
        time.sleep(2.0)
        release.touch()
        outcomes = [j.join(120.0) for j in jobs]
        assert isinstance(outcomes[1], ComputeProcessError), outcomes[1]
        assert "stopped unexpectedly" in str(outcomes[1])
        here = compute_prepared(request)
        for got in (outcomes[0], outcomes[2]):
            assert not isinstance(got, BaseException), got
            for name in ("t", "q", "omega_B", "h_B"):
                np.testing.assert_array_equal(
                    getattr(got.trajectory, name), getattr(here.trajectory, name)
                )
        # Resubmitted on a fresh pool of the lane: new workers, the killed one not among them
        # (request 0 announced again from its new worker).
        assert int(announce[0].read_text()) not in pids
        # The lane was renewed once: its fresh pool still computes.
        assert len(three.run(request, heavy=True).trajectory) > 1
    finally:
        release.touch()
        three.close()


def test_invariant_queued_compute_cancelled_before_it_starts(heavy):
    one = ComputePool(light_workers=1, heavy_workers=1)
    try:
        first = _Background(one, ComputeRequest(heavy), heavy=True)
        _wait_running(HEAVY_NICENESS)
        queued = _Background(one, ComputeRequest(heavy), heavy=True)
        time.sleep(0.1)
        t0 = time.perf_counter()
        queued.cancel.set()
        # It does not wait for the lane's one worker, which is still on the first.
        assert isinstance(queued.join(5.0), PropagationCancelled)
        assert queued.ended - t0 < CANCEL_S and first.outcome is None  # the cancel's bound
        first.cancel.set()
        assert isinstance(first.join(), PropagationCancelled)
    finally:
        one.close()


def test_invariant_closed_pool_refuses_and_cancels(heavy):
    one = ComputePool(light_workers=1, heavy_workers=1)
    job = _Background(one, ComputeRequest(heavy), heavy=True)
    _wait_running(HEAVY_NICENESS)
    t0 = time.perf_counter()
    one.close()
    assert isinstance(job.join(), PropagationCancelled)
    assert job.ended - t0 < HEAVY_CANCEL_S  # close() cancels: the niced lane's cancel bound
    # close() waited for the lanes' manager threads, so Python's exit handler finds none
    # left to wake through a closing pipe (CPython gh-125451).
    managers = [lane._manager for lane in one._lanes.values() if lane._manager is not None]
    assert one._lanes["heavy"]._manager in managers  # it ran the job
    assert not any(m.is_alive() for m in managers)
    with pytest.raises(PropagationCancelled, match="stopping"):
        one.run(ComputeRequest(load_scenario("seed_torque_free")))


def test_cross_implementation_csv_export_in_a_worker_equals_in_thread(pool):
    traj = compute_prepared(ComputeRequest(load_scenario("lesson_constant_torque"))).trajectory
    here = csv_bytes(traj, sequence="313", unwrap=True)
    for heavy in (False, True):
        assert pool.run(CsvExport(traj, sequence="313", unwrap=True), heavy=heavy) == here


def test_cross_implementation_aem_export_in_a_worker_equals_in_thread(pool):
    scenario = load_scenario("lesson_constant_torque")
    traj = compute_prepared(ComputeRequest(scenario)).trajectory

    def body(aem: bytes) -> list[bytes]:  # CREATION_DATE is the clock's: the rest must match
        return [line for line in aem.splitlines() if not line.startswith(b"CREATION_DATE")]

    there = pool.run(AemExport(scenario, traj), heavy=True)
    assert body(there) == body(aem_bytes(scenario, traj))
    assert len(body(there)) == len(there.splitlines()) - 1


def test_invariant_aem_refusal_crosses_the_process_boundary(pool):
    scenario = load_scenario("seed_torque_free")
    traj = compute_prepared(ComputeRequest(scenario)).trajectory
    bad = scenario.replace(name="x" * 5000)  # longer than an AEM OBJECT_NAME may be
    with pytest.raises(ValueError) as here:
        aem_bytes(bad, traj)
    with pytest.raises(ValueError) as there:
        pool.run(AemExport(bad, traj))
    assert str(there.value) == str(here.value)


def test_invariant_big_csv_export_cancelled_in_the_worker(pool):
    seed = load_scenario("seed_torque_free")
    big = compute_prepared(ComputeRequest(seed.replace(step=seed.duration / 200_000))).trajectory
    job = _Background(pool, CsvExport(big), heavy=True)  # seconds of pure Python
    _wait_running(HEAVY_NICENESS)
    time.sleep(0.2)
    t0 = time.perf_counter()
    job.cancel.set()
    assert isinstance(job.join(), PropagationCancelled)
    assert job.ended - t0 < HEAVY_CANCEL_S  # the cancel's bound, in the export too


def test_invariant_cancel_event_calls_back_once_whenever_registered():
    calls: list[str] = []
    token = CancelEvent()
    token.add_callback(lambda: calls.append("before"))
    assert calls == []
    token.set()
    token.add_callback(lambda: calls.append("after"))  # already set: called at once
    token.set()  # a second set calls nothing again
    assert calls == ["before", "after"] and token.is_set()


def test_invariant_pipes_widened(pool):
    """The lanes' request and result pipes hold a whole default result in a few reads."""
    import fcntl

    want = min(PIPE_BYTES, int(Path("/proc/sys/fs/pipe-max-size").read_text()))
    for lane in pool._lanes.values():
        for queue in (lane._pool._result_queue, lane._pool._call_queue):
            assert fcntl.fcntl(queue._reader.fileno(), 1032) >= want  # F_GETPIPE_SZ


#: Libraries a compute worker must never load (tests/test_layers.py's FORBIDDEN rule, at run time).
_SERVER_ONLY = {"viser", "playwright", "websockets"}


def test_invariant_a_compute_worker_loads_no_viser(pool):
    # Oracle: the worker process's own sys.modules, after the fork server's warm compute and
    # a real compute of this test (the same worker: the light lane has one).
    request = ComputeRequest(load_scenario("seed_torque_free").replace(duration=5.0), poinsot=True)
    assert len(pool.run(request).trajectory) > 1
    loaded = pool.run(worker_probe.loaded_modules)
    assert "attitude_lab.viewer.compute.display" in loaded  # it is a real compute worker
    assert sorted({m.split(".")[0] for m in loaded} & _SERVER_ONLY) == []


@pytest.mark.subprocess
def test_invariant_importing_the_pool_loads_no_viser():
    code = (
        "import sys, attitude_lab.viewer.compute.pool, attitude_lab.viewer.compute.preload\n"
        "print(' '.join(sorted({m.split('.')[0] for m in sys.modules})))\n"
    )
    done = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, timeout=300, check=True
    )
    assert sorted(set(done.stdout.split()) & _SERVER_ONLY) == []

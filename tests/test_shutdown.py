"""Issue 7.2: SIGINT or SIGTERM with a tab connected and a compute running: a clean exit.

A real ``attitude view`` process and a raw websocket client (tests/raw_viser_client.py). The
3 s bound is the issue's functional requirement (asserted with margin: tests/bounds.py).
"""

from __future__ import annotations

import asyncio
import signal
import time
from pathlib import Path

import numpy as np
import pytest
from attitude_lab.propagation.scenarios.scenario import load_scenario
from attitude_lab.viewer.compute.budget import COMPUTE_BUDGET_S
from attitude_lab.viewer.panels.gui import LABELS
from bounds import SHUTDOWN_S
from raw_viser_client import RawClient
from server_process import ServerProcess, heaviest_rate_scale, port_is_free


@pytest.mark.slow  # ~5-10 s each
@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_invariant_signal_exits_cleanly_while_computing(sig):
    server = ServerProcess()
    workers: list[int] = []
    try:
        scale = heaviest_rate_scale(load_scenario("seed_torque_free"), COMPUTE_BUDGET_S)

        async def connect_and_load() -> RawClient:
            client = await RawClient(server.url).connect()
            await client.wait_ready(timeout=90.0)
            seed = load_scenario("seed_torque_free")
            heavy = seed.replace(omega0_B=np.asarray(seed.omega0_B) * scale)  # the heaviest allowed
            # uploaded: a rate slider refuses a value beyond its end (issue 19)
            await client.upload(LABELS["upload"], "heavy.toml", heavy.to_toml().encode())
            await client.wait_for(lambda: "Computing" in client.status, what="a running compute")
            return client

        async def scenario() -> tuple[int, str, str, float]:
            client = await connect_and_load()
            workers.extend(server.worker_pids())
            loop = asyncio.get_running_loop()
            result = await loop.run_in_executor(None, server.stop, sig)
            await client.close()
            return result

        status, out, err, seconds = asyncio.run(scenario())
    finally:
        server.kill()
    assert status == 0, err
    assert seconds < SHUTDOWN_S, (seconds, err)  # issue 7.2: 3 s (tests/bounds.py)
    assert "Stopping Attitude Lab" in err
    assert "Traceback" not in err and "Traceback" not in out, err
    assert port_is_free(server.port)
    assert workers, "the computes run in worker processes"
    assert _all_gone(workers, SHUTDOWN_S), [p for p in workers if _alive(p)]


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"


def _all_gone(pids: list[int], timeout: float) -> bool:
    deadline = time.monotonic() + timeout
    while any(_alive(p) for p in pids):
        if time.monotonic() > deadline:
            return False
        time.sleep(0.05)
    return True


@pytest.mark.slow  # ~5-10 s
def test_invariant_killed_server_takes_its_compute_workers_with_it():
    """A server killed outright (SIGKILL, the OOM killer) leaves no worker process behind,
    and so no process holding its output pipes open."""
    server = ServerProcess()
    try:

        async def open_tab() -> None:
            client = await RawClient(server.url).connect()
            await client.wait_ready(timeout=90.0)
            await client.close()

        asyncio.run(open_tab())
        workers = server.worker_pids()
        assert len(workers) >= 2  # the fork server and at least one warm worker
        server.proc.kill()
        server.proc.wait(timeout=10.0)
        assert _all_gone(workers, 5.0), [p for p in workers if _alive(p)]
    finally:
        server.kill()


@pytest.mark.slow  # five server starts: ~30-90 s
def test_invariant_idle_ctrl_c_stops_cleanly_without_the_watchdog():
    """Ctrl-C of an idle server, also in its first seconds (the compute workers and their fork
    server still starting). Oracles: the exit status and what the process printed: the
    watchdog's line ("shutdown took longer than") means the clean stop did not finish in
    time; "leaked semaphore" that the exit skipped multiprocessing's clean-up (the
    watchdog's ``os._exit``); a traceback that a worker started after its server had gone."""
    for delay in (0.0, 0.3, 1.0, 2.0, 4.0):
        server = ServerProcess()
        try:
            time.sleep(delay)
            server.proc.send_signal(signal.SIGINT)
            status = server.proc.wait(timeout=30)
            # The pipes close when the last child lets go (a fork server still preloading).
            out, err = server.proc.communicate(timeout=120)
        finally:
            server.kill()
        assert status == 0, (delay, err)
        assert "Stopping Attitude Lab" in err, (delay, err)
        assert "took longer than" not in err, (delay, err)
        assert "leaked semaphore" not in err, (delay, err)
        assert "Traceback" not in err + out, (delay, err)

"""Issue 7.1 (viewer side): one compute per tab, superseded/abandoned computes cancelled,
a new tab ready while other tabs run the heaviest allowed computes.

Time bounds are the issue's functional ones with margin (cancel: 100 ms; new tab: 2 s; the
margins in tests/bounds.py); the measured figures are printed by benchmarks/bench_bounds.py
(new tab) and bench_limits.py (cancel).
"""

from __future__ import annotations

import asyncio
import threading
import time

import numpy as np
import pytest
from attitude_lab.propagation.core.limits import PropagationCancelled
from attitude_lab.propagation.scenarios.scenario import load_scenario
from attitude_lab.viewer.app import ViewerApp
from attitude_lab.viewer.compute.budget import COMPUTE_BUDGET_S
from attitude_lab.viewer.compute.display import prepare_display
from attitude_lab.viewer.compute.worker import LatestOnlyRunner
from attitude_lab.viewer.panels.gui import LABELS
from bounds import CANCEL_S, NEW_TAB_READY_S
from raw_viser_client import RawClient
from server_process import heaviest_rate_scale


@pytest.fixture(scope="module")
def heavy():
    seed = load_scenario("seed_torque_free")
    prepare_display(seed)  # compile the kernels outside the timed parts
    return seed.replace(
        omega0_B=np.asarray(seed.omega0_B) * heaviest_rate_scale(seed, COMPUTE_BUDGET_S)
    )


def test_invariant_superseded_compute_is_cancelled(heavy):
    ended: dict[str, float] = {}
    started = threading.Event()

    def compute(s, cancel):
        if s is heavy:
            started.set()
        try:
            return prepare_display(s, cancel=cancel)
        except PropagationCancelled:
            ended["heavy"] = time.perf_counter()
            raise

    results = []
    runner = LatestOnlyRunner(compute, results.append, cancellable=True)
    runner.submit(heavy)
    assert started.wait(10.0)
    time.sleep(0.2)
    t0 = time.perf_counter()
    runner.submit(load_scenario("seed_torque_free"))
    assert runner.wait_idle(30.0)
    assert "heavy" in ended and ended["heavy"] - t0 < CANCEL_S  # issue 7.1: 100 ms
    assert runner.cancelled == 1 and len(results) == 1 and results[0].error is None


@pytest.mark.slow  # ~4 s
def test_invariant_new_tab_ready_while_others_compute_heaviest(heavy):
    app = ViewerApp(port=0)
    app.start()
    rates = np.degrees(heavy.omega0_B)

    async def go() -> float:
        hogs = [await RawClient(app.url).connect() for _ in range(2)]
        for h in hogs:
            await h.wait_ready(timeout=60.0)
            # loaded from a file: the rate sliders' ends then reach the heaviest rates (a value
            # beyond a slider's end is refused, issue 19)
            await h.upload(LABELS["upload"], "heavy.toml", heavy.to_toml().encode())

        async def hammer(client: RawClient, stop: asyncio.Event) -> None:
            k = 0
            while not stop.is_set():  # the heaviest allowed change, again and again
                k += 1
                await client.set(LABELS["rates"][0], float(rates[0]) * (1 + 1e-6 * k))
                await client.set(LABELS["rates"][1], float(rates[1]))
                await asyncio.sleep(0.1)

        stop = asyncio.Event()
        tasks = [asyncio.create_task(hammer(h, stop)) for h in hogs]
        await asyncio.sleep(1.0)
        assert all("Computing" in h.status for h in hogs), [h.status for h in hogs] + [
            t.exception() for t in tasks if t.done()
        ]
        t0 = time.perf_counter()
        newcomer = await RawClient(app.url).connect()
        await newcomer.wait_ready(timeout=30.0)
        ready_s = time.perf_counter() - t0
        sessions.extend(app.sessions.values())
        stop.set()
        await asyncio.gather(*tasks)
        for c in (*hogs, newcomer):
            await c.close()
        return ready_s

    sessions = []
    try:
        ready_s = asyncio.run(asyncio.wait_for(go(), 120.0))
    finally:
        app.stop()
    assert ready_s < NEW_TAB_READY_S, ready_s  # issue 7.1: ready within 2 s (tests/bounds.py)
    assert len(sessions) == 3
    assert all(s._runner.max_concurrent == 1 for s in sessions)  # one compute per tab
    assert all(s.wait_stopped(1.0) for s in sessions)  # closed tabs: computes cancelled

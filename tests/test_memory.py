"""Issue 12.3: memory comes back after tabs close; exports are merged and bounded.

A real ``attitude view`` process, a raw websocket client, RSS from /proc. Cycle: open a tab,
load the largest case the per-tab budget allows, export its CSV, close; five times. The
oracle is the issue's rule: RSS within 10 % of the baseline, the idle server once every code
path has run once (one ordinary tab and one largest-case tab opened, exported and closed:
imports, compiled kernels and the allocator's pools in place). That one-time warm-up cost is
bounded too: at most 1.5x the idle server after one ordinary tab.
"""

from __future__ import annotations

import asyncio
import sys
import time

import pytest
from attitude_lab.propagation.scenarios.scenario import DEFAULT_PRESET, load_scenario
from attitude_lab.viewer.compute.budget import max_samples
from attitude_lab.viewer.panels.gui import LABELS
from raw_viser_client import RawClient
from server_process import ServerProcess

pytestmark = [
    pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc"),
    pytest.mark.slow,  # minutes: seven tabs of the largest case, each exported
]

CYCLES = 5


async def _cycle(url: str, step: float | None) -> int:
    """One tab: open, optionally set the output step, export the CSV, close; the CSV size."""
    client = await RawClient(url).connect()
    await client.wait_ready(timeout=120.0)
    if step is not None:
        await client.set(LABELS["step"], f"{step:.12g}")
        await client.wait_for(lambda: "Ready: edited" in client.status, timeout=120.0)
    for _ in range(3):  # repeated clicks: merged into the one export
        await client.click(LABELS["csv"])
    await client.wait_for(lambda: client.download(".csv") is not None, timeout=120.0)
    await asyncio.sleep(1.0)
    size = len(client.download(".csv") or b"")
    csv_downloads = [d for d in client.downloads.values() if d["name"].endswith(".csv")]
    assert len(csv_downloads) == 1  # three clicks, one export
    await client.close()
    return size


def _settle(server: ServerProcess, limit_mb: float, timeout: float = 20.0) -> float:
    """RSS once it is below ``limit_mb`` (the server frees a closed tab in the background)."""
    deadline = time.monotonic() + timeout
    rss = server.rss_mb()
    while rss > limit_mb and time.monotonic() < deadline:
        time.sleep(0.25)
        rss = server.rss_mb()
    return rss


def test_invariant_memory_back_to_baseline_after_tabs_close():
    duration = load_scenario(DEFAULT_PRESET).duration
    step = duration / (max_samples() - 3)  # the largest case the per-tab budget allows
    server = ServerProcess()
    try:
        fresh = server.rss_mb()
        asyncio.run(_cycle(server.url, None))
        time.sleep(2.0)
        ordinary = server.rss_mb()
        asyncio.run(_cycle(server.url, step))  # warm-up: the large case's paths, once
        time.sleep(2.0)
        baseline = _settle(server, 1.5 * ordinary)
        figures = []
        for _ in range(CYCLES):
            size = asyncio.run(_cycle(server.url, step))
            peak = server.rss_mb()
            figures.append((size, peak, _settle(server, 1.10 * baseline)))
    finally:
        server.kill()
    print(
        f"RSS fresh {fresh:.0f} MiB, after an ordinary tab {ordinary:.0f} MiB, baseline "
        f"(after a largest-case tab) {baseline:.0f} MiB"
    )
    for size, peak, after in figures:
        print(f"  CSV {size / 1e6:.1f} MB, RSS at close {peak:.0f} MiB, after {after:.0f} MiB")
    assert all(size > 10e6 for size, _, _ in figures)  # the big case really was exported
    assert baseline <= 1.5 * ordinary, (ordinary, baseline)
    assert all(after <= 1.10 * baseline for _, _, after in figures), (baseline, figures)

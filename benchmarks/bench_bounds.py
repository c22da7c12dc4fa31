"""The figures behind two of tests/bounds.py's requirement bounds: printed, never asserted.

Run: ``.venv/bin/python benchmarks/bench_bounds.py [--repeat 3]``. A real ``attitude view``
process (tests/server_process.py) and raw websocket clients (tests/raw_viser_client.py):

* new tab ready (issue 7.1: within 2 s): two tabs change their rates to the heaviest compute
  the budget allows again and again (95 % of ``COMPUTE_BUDGET_S``); the seconds from a third
  tab's connect to its first trajectory shown;
* shutdown (issue 7.2: within 3 s): SIGINT, then SIGTERM, sent while a tab's heaviest compute
  runs; the seconds until the server process is gone.

(The cancel latencies are printed by bench_limits.py, bench_slewing.py and, per tab, by
bench_classroom.py.)
"""

from __future__ import annotations

import asyncio
import signal
import statistics

import numpy as np
from _common import repeat_parser  # the checkout first on sys.path
from attitude_lab.propagation.scenarios.scenario import load_scenario
from attitude_lab.viewer.compute.budget import COMPUTE_BUDGET_S
from attitude_lab.viewer.panels.gui import LABELS
from raw_viser_client import RawClient
from server_process import ServerProcess, heaviest_rate_scale


def _heaviest_rates() -> np.ndarray:
    seed = load_scenario("seed_torque_free")
    return np.degrees(seed.omega0_B) * heaviest_rate_scale(seed, COMPUTE_BUDGET_S)


async def _load(client: RawClient, rates: np.ndarray, k: int = 0) -> None:
    await client.set(LABELS["rates"][0], float(rates[0]) * (1 + 1e-6 * k))
    await client.set(LABELS["rates"][1], float(rates[1]))


async def new_tab_ready_s(url: str, rates: np.ndarray) -> float:
    """Seconds until a new tab is ready while two others run the heaviest computes."""
    loop = asyncio.get_running_loop()
    hogs = [await RawClient(url).connect() for _ in range(2)]
    for h in hogs:
        await h.wait_ready(timeout=120.0)
    stop = asyncio.Event()

    async def hammer(client: RawClient) -> None:
        k = 0
        while not stop.is_set():
            k += 1
            await _load(client, rates, k)
            await asyncio.sleep(0.1)

    tasks = [asyncio.create_task(hammer(h)) for h in hogs]
    await asyncio.sleep(1.0)
    t0 = loop.time()
    newcomer = await RawClient(url).connect()
    await newcomer.wait_ready(timeout=60.0)
    ready = loop.time() - t0
    stop.set()
    await asyncio.gather(*tasks)
    for c in (*hogs, newcomer):
        await c.close()
    return ready


def shutdown_s(sig: int, rates: np.ndarray) -> float:
    """Seconds from ``sig`` to the server gone, with a tab's heaviest compute running."""
    server = ServerProcess()
    try:

        async def computing() -> RawClient:
            client = await RawClient(server.url).connect()
            await client.wait_ready(timeout=120.0)
            await _load(client, rates)
            await client.wait_for(lambda: "Computing" in client.status, what="a running compute")
            return client

        async def go() -> float:
            client = await computing()
            status, _out, err, seconds = await asyncio.get_running_loop().run_in_executor(
                None, server.stop, sig
            )
            await client.close()
            if status != 0:
                raise RuntimeError(f"exit status {status}: {err[-500:]}")
            return seconds

        return asyncio.run(go())
    finally:
        server.kill()


def main() -> None:
    args = repeat_parser(__doc__, default=3).parse_args()
    rates = _heaviest_rates()
    server = ServerProcess()
    try:
        ready = [asyncio.run(new_tab_ready_s(server.url, rates)) for _ in range(args.repeat)]
    finally:
        server.kill()
    print(
        f"new tab ready while two tabs compute the heaviest: median {statistics.median(ready):.2f}"
        f" s, max {max(ready):.2f} s over {len(ready)} (requirement 2 s)"
    )
    for sig in (signal.SIGINT, signal.SIGTERM):
        times = [shutdown_s(sig, rates) for _ in range(args.repeat)]
        print(
            f"shutdown on {sig.name} while computing: median {statistics.median(times):.2f} s,"
            f" max {max(times):.2f} s over {len(times)} (requirement 3 s)"
        )


if __name__ == "__main__":
    main()

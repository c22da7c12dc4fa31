"""Classroom load (issue 7.1): 30 normal raw clients + 3 abusive ones on one ``attitude view``.

Run: ``.venv/bin/python benchmarks/bench_classroom.py [--seconds 60] [--clients 30]
[--abusers 3]``. The server is a real ``attitude view`` process; the clients are raw
websocket clients (tests/raw_viser_client.py) in this process, on one asyncio loop.

* normal clients: playing; every ``--change-every`` seconds each changes a rate slightly (a
  light compute) and times change -> new trajectory shown (its momentum path arrives;
  the status line alone can repeat); pose updates/s counted from the
  ``SetOrientationMessage`` s it receives;
* abusive clients: send the heaviest change the budget allows (estimated at 95 % of
  ``viewer.compute.budget.COMPUTE_BUDGET_S``) 10 times a second, each superseding the last;
* server: RSS every 5 s (flat = within 10 % of the value after warm-up, the first 20 % of the
  run), and every line of its log above INFO.

Baseline, same run: one normal client alone for ``--baseline-seconds`` before the others
connect. Printed: per-client pose rate (min, median) and its ratio to the baseline, latency
(median, p95, max) and its ratio, RSS series, log lines above INFO.
"""

from __future__ import annotations

import argparse
import asyncio
import os
import re
import statistics
import threading
import time

import numpy as np
from _common import print_load, print_loud_lines  # the checkout first on sys.path
from attitude_lab.propagation.scenarios.scenario import DEFAULT_PRESET, load_scenario
from attitude_lab.viewer.compute.budget import COMPUTE_BUDGET_S
from attitude_lab.viewer.panels.gui import LABELS
from raw_viser_client import RawClient
from server_process import ServerProcess, heaviest_rate_scale

RATE = LABELS["rates"]


async def change_latency(client: RawClient, k: int, *, timeout: float = 10.0) -> float:
    """Change rate z a little; seconds until the scene shows the new trajectory.

    The new trajectory's frame is its momentum path arriving (the status line is no signal on
    its own: two runs can read the same, and viser does not re-send an unchanged text).
    """
    before = client.path_updates
    t0 = time.perf_counter()
    await client.set(RATE[2], -1.7 + 0.01 * (k % 50))
    while client.path_updates == before:
        if time.perf_counter() - t0 > timeout:
            return float("inf")
        await asyncio.sleep(0.002)
    return time.perf_counter() - t0


async def normal(client: RawClient, stop: asyncio.Event, every: float, out: list) -> None:
    k = 0
    await asyncio.sleep(every * np.random.default_rng(id(client) % 2**32).random())
    while not stop.is_set():
        k += 1
        out.append(await change_latency(client, k))
        try:
            await asyncio.wait_for(stop.wait(), every)
        except TimeoutError:
            pass


async def abusive(client: RawClient, stop: asyncio.Event, rates: np.ndarray) -> None:
    k = 0
    while not stop.is_set():
        k += 1  # a slightly different heavy change each time: never a no-op
        await client.set(RATE[0], float(rates[0]) * (1 + 1e-6 * (k % 2)))
        await client.set(RATE[1], float(rates[1]))
        await asyncio.sleep(0.1)


def pose_rates(clients: list[RawClient], t0: float, t1: float) -> list[float]:
    return [sum(t0 <= t < t1 for t in c.pose_times) / (t1 - t0) for c in clients]


async def run(args: argparse.Namespace, server: ServerProcess) -> dict:
    seed = load_scenario(DEFAULT_PRESET)
    heavy = np.degrees(seed.omega0_B) * heaviest_rate_scale(seed, COMPUTE_BUDGET_S)
    # Baseline: one client alone.
    solo = await RawClient(server.url).connect()
    await solo.wait_ready(timeout=120.0)
    await asyncio.sleep(1.0)
    t0 = time.perf_counter()
    base_lat = [await change_latency(solo, k) for k in range(5)]
    await asyncio.sleep(max(0.0, args.baseline_seconds - (time.perf_counter() - t0)))
    base_rate = pose_rates([solo], t0, time.perf_counter())[0]
    # The class.
    clients = [solo]
    for _ in range(args.clients - 1):
        clients.append(await RawClient(server.url).connect())
    abusers = [await RawClient(server.url).connect() for _ in range(args.abusers)]
    for c in clients + abusers:
        await c.wait_ready(timeout=120.0)
    for c in clients + abusers:
        c.pose_times.clear()
    stop = asyncio.Event()
    latencies: list[float] = []
    rss: list[tuple[float, float]] = []
    start = time.perf_counter()
    cpu0, own0, wcpu0 = server.cpu_s(), time.process_time(), server.workers_cpu_s()
    tasks = [asyncio.create_task(abusive(c, stop, heavy)) for c in abusers]
    tasks += [asyncio.create_task(normal(c, stop, args.change_every, latencies)) for c in clients]
    while time.perf_counter() - start < args.seconds:
        rss.append((time.perf_counter() - start, server.rss_mb(), server.workers_rss_mb()))
        await asyncio.sleep(5.0)
    end = time.perf_counter()
    cpu1, own1, wcpu1 = server.cpu_s(), time.process_time(), server.workers_cpu_s()
    poses = sum(len(c.pose_times) for c in clients + abusers)
    stop.set()
    await asyncio.gather(*tasks)
    rates = pose_rates(clients, start + 2.0, end)
    for c in clients + abusers:
        await c.close()
    return {
        "base_rate": base_rate,
        "base_lat": statistics.median(base_lat),
        "rates": rates,
        "lat": latencies,
        "rss": rss,
        "seconds": end - start,
        "server_cpu_s": cpu1 - cpu0,
        "workers_cpu_s": wcpu1 - wcpu0,
        "workers": len(server.worker_pids()),
        "own_cpu_s": own1 - own0,
        "poses": poses,
    }


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=60.0, help="load duration (default 60)")
    ap.add_argument("--clients", type=int, default=30)
    ap.add_argument("--abusers", type=int, default=3)
    ap.add_argument("--change-every", type=float, default=5.0, help="s between a client's edits")
    ap.add_argument("--baseline-seconds", type=float, default=5.0)
    ap.add_argument(
        "--loop-figures",
        action="store_true",
        help="run the server at DEBUG and print its animation loop's rounds/s and ms per round",
    )
    args = ap.parse_args()
    print_load()
    if args.loop_figures:
        os.environ["ATTITUDE_LOG_LEVEL"] = "DEBUG"  # the server inherits it
    # every client is on this machine's one address: room for all of them under the tab cap
    # (viewer/server/ratelimit.py; the default, 32, is below 30 clients + 3 abusers + 1)
    server = ServerProcess("--max-tabs-per-address", str(max(32, args.clients + args.abusers + 2)))
    log_lines: list[str] = []

    def drain() -> None:
        assert server.proc.stderr is not None
        for line in server.proc.stderr:
            log_lines.append(line.rstrip())

    threading.Thread(target=drain, daemon=True).start()
    try:
        r = asyncio.run(run(args, server))
    finally:
        server.stop()
    lat = np.array(r["lat"])
    rates = np.array(r["rates"])
    print(f"{args.clients} clients + {args.abusers} abusive, {r['seconds']:.0f} s of load")
    print(
        f"pose updates/s per normal client: min {rates.min():.1f}, median "
        f"{np.median(rates):.1f} (target >= 25); baseline alone {r['base_rate']:.1f}; "
        f"ratio min/baseline {rates.min() / r['base_rate']:.2f}"
    )
    print(
        f"change -> new trajectory shown: median {np.median(lat) * 1e3:.0f} ms, p95 "
        f"{np.percentile(lat, 95) * 1e3:.0f} ms, max {lat.max() * 1e3:.0f} ms over {lat.size} "
        f"changes (target <= 250 ms); baseline alone {r['base_lat'] * 1e3:.0f} ms; ratio "
        f"median/baseline {np.median(lat) / r['base_lat']:.2f}"
    )
    print(
        f"server process CPU {r['server_cpu_s']:.1f} s in {r['seconds']:.0f} s "
        f"({r['server_cpu_s'] / r['seconds']:.2f} cores), "
        f"{r['server_cpu_s'] / max(r['poses'], 1) * 1e6:.0f} us per pose update sent "
        f"({r['poses']} to all clients; computes included); this benchmark's clients "
        f"{r['own_cpu_s'] / r['seconds']:.2f} cores"
    )
    print(
        f"compute worker processes: {r['workers']} (fork server included), CPU "
        f"{r['workers_cpu_s']:.1f} s ({r['workers_cpu_s'] / r['seconds']:.2f} cores)"
    )
    series = r["rss"]
    for name, k in (("server", 1), ("compute workers together", 2)):
        warm = [row[k] for row in series if row[0] >= 0.2 * r["seconds"]] or [series[-1][k]]
        print(
            f"{name} RSS [MiB] every 5 s: "
            + ", ".join(f"{row[k]:.0f}" for row in series)
            + f"; after warm-up {min(warm):.0f}..{max(warm):.0f} "
            f"({(max(warm) / max(warm[0], 1e-9) - 1) * 100:+.1f} % of the first value after "
            "warm-up)"
        )
    if args.loop_figures:
        loop = np.array(
            [
                [float(x) for x in re.findall(r"([0-9.]+) (?:tabs|rounds|ms|frames)", ln)]
                for ln in log_lines
                if "loop: " in ln
            ]
        ).reshape(-1, 4)  # tabs, rounds/s, ms per round, frames held/s; every 10 s
        full = loop[loop[:, 0] == loop[:, 0].max()] if len(loop) else loop
        if len(full):
            print(
                f"animation loop with {full[0, 0]:.0f} tabs ({len(full)} windows of 10 s): "
                f"{np.median(full[:, 1]):.1f} rounds/s median (min {full[:, 1].min():.1f}), "
                f"{np.median(full[:, 2]):.1f} ms per round median (max {full[:, 2].max():.1f}), "
                f"{np.median(full[:, 3]):.0f} frames/s held back median (a tab's last frame "
                "still unsent)"
            )
        parts = [
            [float(x) for x in re.findall(r"([0-9.]+) ms", ln.split("change shown: ", 1)[1])]
            for ln in log_lines
            if "change shown: " in ln
        ]
        if parts:
            a = np.array(parts)  # waited, computed, method, shown [ms]
            print(
                "server side of the changes shown (median / p95 ms): "
                + ", ".join(
                    f"{name} {np.median(a[:, i]):.0f} / {np.percentile(a[:, i], 95):.0f}"
                    for i, name in enumerate(("waited", "computed", "method", "shown"))
                )
                + f" ({len(a)} changes, abusive tabs included)"
            )
    print_loud_lines(log_lines, context=60)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

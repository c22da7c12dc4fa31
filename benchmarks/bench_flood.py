"""Other tabs' pose rate while one tab floods the server with control changes (issue 19.4).

Run: ``.venv/bin/python benchmarks/bench_flood.py [--seconds 15] [--watchers 3] [--rate 5000]
[--control speed|rate|camera]``.

One ``attitude view`` process (tests/server_process.py); ``--watchers`` raw viser clients
(tests/raw_viser_client.py) count the poses they receive. First a same-run baseline without a
flood, then one flooding tab, in a process of its own, sends ``--rate`` value updates of one
slider per second; when the server closes it (viewer/server/ratelimit.py) it reconnects at once
and goes on, as a persistent attacker would. Printed: poses/s per watcher in both phases and
their ratio, the issue's bar (>= 25 poses/s during the flood), the messages sent and the
flooding connections closed, the time to the page's status line in each phase, the server's
CPU, a new tab's time to ready right after the flood, and the load average. Then ``--tabs``
tabs opened at once from 127.0.0.1 (issue 19.4: 200 of them made a new tab wait 89 s): how many
the tab cap admitted, and a new tab's time to ready from another loopback address.
"""

from __future__ import annotations

import argparse
import asyncio
import multiprocessing
import time

from _common import print_load
from attitude_lab.viewer.panels.gui import LABELS
from raw_viser_client import RawClient, http_status
from server_process import ServerProcess

#: The issue's bar: other tabs keep at least this many poses/s during the flood (of 40).
BAR_POSES_PER_S = 25.0


#: The controls a flood may change: the speed factor (a cheap callback), ωx (each new value
#: is a new compute) or the camera.
CONTROLS = {"speed": LABELS["speed"], "rate": LABELS["rates"][0], "camera": "camera"}
#: ``--control camera``: the flood is of camera reports (ViewerCameraMessage), each its own.
CAMERA = "camera"
CAMERA_MESSAGE = {
    "type": "ViewerCameraMessage",
    "wxyz": [1.0, 0.0, 0.0, 0.0],
    "position": [3.0, 3.0, 3.0],
    "fov": 1.0,
    "near": 0.01,
    "far": 1000.0,
    "image_height": 720,
    "image_width": 1280,
    "look_at": [0.0, 0.0, 0.0],
    "up_direction": [0.0, 0.0, 1.0],
}


async def _flood(
    url: str, label: str, rate: float, seconds: float, out: multiprocessing.Queue
) -> None:
    import msgspec

    sent = closed = 0
    end = time.perf_counter() + seconds
    while time.perf_counter() < end:
        client = await RawClient(url).connect()
        await client.wait_ready(timeout=120.0)
        uid = client.uuid_of.get(label, "")
        start, n = time.perf_counter(), 0
        try:
            while (now := time.perf_counter()) < end and not client.closed.is_set():
                due = int((now - start) * rate)
                while n < due:
                    value = 1.0 + (n % 5) * 0.25
                    if label == CAMERA:  # a message of its own each time (not coalesced)
                        message = {**CAMERA_MESSAGE, "fov": 0.5 + 0.1 * (n % 5)}
                    else:
                        message = {
                            "type": "GuiUpdateMessage",
                            "uuid": uid,
                            "updates": {"value": value},
                        }
                    await client.ws.send(msgspec.msgpack.encode(message))
                    n += 1
                await asyncio.sleep(0.002)
        except Exception:  # noqa: BLE001 - the server closed the connection mid-send
            pass
        sent += n
        if client.closed.is_set():
            closed += 1
        else:
            await client.close()
    out.put((sent, closed))


def _flood_process(
    url: str, label: str, rate: float, seconds: float, out: multiprocessing.Queue
) -> None:
    asyncio.run(_flood(url, label, rate, seconds, out))


async def _watch(url: str, watchers: int, seconds: float, rate: float, label: str) -> None:
    clients = [await RawClient(url).connect() for _ in range(watchers)]
    for c in clients:
        await c.wait_ready(timeout=120.0)
    await asyncio.sleep(2.0)  # the first trajectories are shown

    host, port = url.removeprefix("http://").split(":")

    def page_s() -> float:  # the app's page (GET /): its status line
        t0 = time.perf_counter()
        http_status(host, int(port), {"Host": f"{host}:{port}"})
        return time.perf_counter() - t0

    pages: list[float] = []

    async def phase() -> list[float]:
        before = [c.poses for c in clients]
        t0 = time.perf_counter()
        await asyncio.sleep(seconds / 2)
        pages.append(await asyncio.get_running_loop().run_in_executor(None, page_s))
        await asyncio.sleep(max(0.0, seconds - (time.perf_counter() - t0)))
        dt = time.perf_counter() - t0
        return [(c.poses - b) / dt for c, b in zip(clients, before, strict=True)]

    base = await phase()
    spawn = multiprocessing.get_context("spawn")  # a fresh interpreter, no inherited loop
    queue: multiprocessing.Queue = spawn.Queue()
    flooder = spawn.Process(
        target=_flood_process, args=(url, label, rate, seconds + 3.0, queue), daemon=True
    )
    flooder.start()
    await asyncio.sleep(3.0)  # the flooder connects and starts
    flood = await phase()
    sent, closed = await asyncio.get_running_loop().run_in_executor(None, queue.get)
    flooder.join(timeout=10.0)
    t0 = time.perf_counter()
    newcomer = await RawClient(url).connect()
    await newcomer.wait_ready(timeout=120.0)
    ready_s = time.perf_counter() - t0
    low = min(flood)
    print(f"watchers: {watchers}; phases of {seconds:g} s; the flood changes {label!r}")
    print(f"baseline (no flood): {', '.join(f'{r:.1f}' for r in base)} poses/s")
    print(
        f"flood ({rate:g} msgs/s): {', '.join(f'{r:.1f}' for r in flood)} poses/s; "
        f"lowest {low:.1f} / base {min(base):.1f} = ratio {low / max(min(base), 1e-9):.2f}; "
        f"bar {BAR_POSES_PER_S:g} poses/s: {'met' if low >= BAR_POSES_PER_S else 'NOT met'}"
    )
    print(f"flooder: {sent} messages sent, {closed} connections closed by the server")
    print(
        f"the page (GET /) mid-phase: {pages[1]:.3f} s during the flood / {pages[0]:.3f} s "
        f"without = ratio {pages[1] / max(pages[0], 1e-9):.1f}"
    )
    print(f"a new tab right after the flood: ready in {ready_s:.2f} s")
    for c in [*clients, newcomer]:
        await c.close()


async def _many_tabs(url: str, tabs: int) -> None:
    """``tabs`` tabs opened at once from 127.0.0.1, then a new tab from 127.0.0.2 (another
    client address): how many were admitted and how long the newcomer took to be ready."""
    import websockets

    t0 = time.perf_counter()
    results = await asyncio.gather(
        *(RawClient(url).connect(timeout=60.0) for _ in range(tabs)), return_exceptions=True
    )
    opened = [r for r in results if isinstance(r, RawClient)]
    refused = [r for r in results if isinstance(r, websockets.InvalidStatus)]
    statuses = sorted({r.response.status_code for r in refused})
    spent = time.perf_counter() - t0
    t1 = time.perf_counter()
    newcomer = await RawClient(url, local_host="127.0.0.2").connect()
    await newcomer.wait_ready(timeout=300.0)
    ready_s = time.perf_counter() - t1
    print(
        f"{tabs} tabs at once from one address: {len(opened)} admitted, {len(refused)} "
        f"refused (HTTP {statuses}), {tabs - len(opened) - len(refused)} failed otherwise, "
        f"in {spent:.1f} s; a new tab from another address ready in {ready_s:.2f} s"
    )
    for c in [*opened, newcomer]:
        await c.close()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=15.0, help="length of each phase [s]")
    parser.add_argument("--watchers", type=int, default=3, help="tabs that count their poses")
    parser.add_argument("--rate", type=float, default=5000.0, help="flood messages per second")
    parser.add_argument(
        "--tabs", type=int, default=200, help="tabs opened at once from one address (0: skip)"
    )
    parser.add_argument(
        "--control", choices=sorted(CONTROLS), default="speed", help="the control flooded"
    )
    args = parser.parse_args()
    print_load()
    server = ServerProcess()
    try:
        cpu0 = server.cpu_s()
        t0 = time.perf_counter()
        asyncio.run(
            _watch(server.url, args.watchers, args.seconds, args.rate, CONTROLS[args.control])
        )
        cpu = server.cpu_s() - cpu0
        print(f"server CPU: {cpu:.1f} s in {time.perf_counter() - t0:.1f} s of wall time")
        if args.tabs > 0:
            asyncio.run(_many_tabs(server.url, args.tabs))
    finally:
        server.stop()
    print_load("at end")


if __name__ == "__main__":
    main()

"""Lecturer broadcast load (issue 10.4): 30 followers of one lecturer on one ``attitude view``.

Run: ``.venv/bin/python benchmarks/bench_broadcast.py [--seconds 30] [--clients 30]``. The
server is a real ``attitude view --lecturer`` process; the lecturer and the students are raw
websocket clients (tests/raw_viser_client.py) in this process, on one asyncio loop.

Two phases of ``--seconds`` each, on the same server with the same 31 tabs connected:

* baseline, no broadcast: every student plays its own session (its own trajectory, its own
  clock), as in a class without the broadcast;
* broadcast: the lecturer (the tab opened from the lecturer link) plays and broadcasts, every
  student follows it: their scenes are posed from the lecturer's frames.

Printed: pose updates/s per student (min, median; target >= 25) in each phase and the ratio
broadcast / baseline; the server's CPU use (user + system seconds per wall second, from
``/proc``) in each phase and its ratio; how many trajectories were sent to the followers
(one each: the lecturer's); log lines above INFO.
"""

from __future__ import annotations

import argparse
import asyncio
import os
import threading
import time
from pathlib import Path

import numpy as np
from _common import print_load, print_loud_lines  # the checkout first on sys.path
from attitude_lab.viewer.panels.gui import LABELS as GUI_LABELS
from attitude_lab.viewer.server.broadcast import LABELS
from raw_viser_client import RawClient
from server_process import ServerProcess


def cpu_seconds(pid: int) -> float:
    """User + system CPU seconds of process ``pid`` so far (Linux /proc)."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def pose_rates(clients: list[RawClient], t0: float, t1: float) -> np.ndarray:
    return np.array([sum(t0 <= t < t1 for t in c.pose_times) / (t1 - t0) for c in clients])


async def measure(
    server: ServerProcess, clients: list[RawClient], seconds: float
) -> tuple[np.ndarray, float]:
    """(pose updates/s of each client, server CPU seconds per second) over ``seconds``."""
    await asyncio.sleep(2.0)  # settle after the switch
    t0, c0 = time.perf_counter(), cpu_seconds(server.pid)
    await asyncio.sleep(seconds)
    t1, c1 = time.perf_counter(), cpu_seconds(server.pid)
    return pose_rates(clients, t0, t1), (c1 - c0) / (t1 - t0)


async def run(args: argparse.Namespace, server: ServerProcess, link: str) -> dict:
    lecturer = await RawClient(link).connect()
    await lecturer.wait_ready(timeout=180.0)
    if LABELS["broadcast"] not in lecturer.uuid_of:
        raise RuntimeError("the lecturer link did not make the lecturer")
    # Another scenario than the students' own, so following sends them a new trajectory.
    before = lecturer.path_updates
    await lecturer.set(GUI_LABELS["preset"], "dzhanibekov")
    await lecturer.wait_for(lambda: lecturer.path_updates > before, what="lecturer's preset")
    students = []
    for _ in range(args.clients):
        students.append(await RawClient(server.url).connect())
    for c in students:
        await c.wait_ready(timeout=180.0)
    base_rates, base_cpu = await measure(server, students, args.seconds)
    paths_before = [c.path_updates for c in students]
    await lecturer.set(LABELS["broadcast"], True)
    follow = LABELS["follow"]
    for c in students:
        uid = c.uuid_of[follow]
        await c.wait_for(lambda c=c, uid=uid: bool(c.props[uid].get("visible")), what="toggle")
        await c.set(follow, True)
    rates, cpu = await measure(server, students, args.seconds)
    sent = [c.path_updates - b for c, b in zip(students, paths_before, strict=True)]
    for c in (lecturer, *students):
        await c.close()
    return {"base": base_rates, "base_cpu": base_cpu, "rates": rates, "cpu": cpu, "sent": sent}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=30.0, help="length of each phase (30)")
    ap.add_argument("--clients", type=int, default=30, help="students (default 30)")
    args = ap.parse_args()
    print_load()
    # stdout is a pipe: `-` asks for the link there anyway (docs/cli.md).
    server = ServerProcess("--lecturer", "--lecturer-link-file", "-")
    assert server.proc.stdout is not None
    line = server.proc.stdout.readline()
    if not line.startswith("Lecturer link"):
        server.stop()
        raise RuntimeError(f"no lecturer link printed: {line!r}")
    link = line.strip().rsplit(" ", 1)[1]
    log_lines: list[str] = []

    def drain() -> None:
        assert server.proc.stderr is not None
        for text in server.proc.stderr:
            log_lines.append(text.rstrip())

    threading.Thread(target=drain, daemon=True).start()
    try:
        r = asyncio.run(run(args, server, link))
    finally:
        server.stop()
    base, rates = r["base"], r["rates"]
    load = ", ".join(f"{x:.1f}" for x in os.getloadavg())
    print(
        f"{args.clients} students + 1 lecturer, two phases of {args.seconds:.0f} s "
        f"(load average {load} on {os.cpu_count()} cores at the end)"
    )
    print(
        f"pose updates/s per student, own sessions (no broadcast): min {base.min():.1f}, "
        f"median {np.median(base):.1f}"
    )
    print(
        f"pose updates/s per student, following the lecturer: min {rates.min():.1f}, median "
        f"{np.median(rates):.1f} (target >= 25); ratio to own sessions: min "
        f"{rates.min() / base.min():.2f}, median {np.median(rates) / np.median(base):.2f}"
    )
    print(
        f"server CPU [s per s]: own sessions {r['base_cpu']:.2f}, broadcast {r['cpu']:.2f} "
        f"(ratio {r['cpu'] / r['base_cpu']:.2f})"
    )
    print(
        f"trajectories sent to each follower after following: {sorted(set(r['sent']))} "
        "(1: the lecturer's, no propagation of its own)"
    )
    print_loud_lines(log_lines)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

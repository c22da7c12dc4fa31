"""A real ``attitude view`` process for shutdown, memory and load tests (and benchmarks)."""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
from attitude_lab.propagation.scenarios.scenario import Scenario, estimate_scenario_work

ROOT = Path(__file__).resolve().parents[1]


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def port_is_free(port: int) -> bool:
    with socket.socket() as s:
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            s.bind(("127.0.0.1", port))
        except OSError:
            return False
        return True


def _stat(pid: int) -> list[str]:
    # Fields after the command name (which may hold spaces): state is [0], ppid [1].
    return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()


def _cpu_s(pid: int) -> float:
    try:
        fields = _stat(pid)
    except OSError:  # ended meanwhile
        return 0.0
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def _rss_mb(pid: int) -> float:
    try:
        text = Path(f"/proc/{pid}/status").read_text()
    except OSError:
        return 0.0
    for line in text.splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024.0
    return 0.0


def descendants(pid: int) -> list[int]:
    """Every live process below ``pid`` (Linux /proc)."""
    children: dict[int, list[int]] = {}
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                children.setdefault(int(_stat(int(entry.name))[1]), []).append(int(entry.name))
            except (OSError, IndexError, ValueError):
                continue
    found, todo = [], [pid]
    while todo:
        for child in children.get(todo.pop(), []):
            found.append(child)
            todo.append(child)
    return found


class ServerProcess:
    """``python -m attitude_lab view --port PORT`` in its own process; stdout/stderr captured."""

    def __init__(
        self,
        *args: str,
        port: int | None = None,
        timeout: float = 90.0,
        env: dict[str, str] | None = None,
    ) -> None:
        self.port = free_port() if port is None else port
        self.url = f"http://127.0.0.1:{self.port}"
        env = {**os.environ, "PYTHONUNBUFFERED": "1", **(env or {})}
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "attitude_lab", "view", "--port", str(self.port), *args],
            cwd=ROOT,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
            env=env,
        )
        deadline = time.monotonic() + timeout
        while True:
            line = self.proc.stdout.readline() if self.proc.stdout else ""
            if "Attitude Lab running at" in line:
                break
            if self.proc.poll() is not None or time.monotonic() > deadline:
                out, err = self.proc.communicate(timeout=10)
                raise RuntimeError(f"server did not start: {line}{out}{err}")

    @property
    def pid(self) -> int:
        return self.proc.pid

    def rss_mb(self) -> float:
        """Resident memory of the server process [MiB] (Linux /proc)."""
        return _rss_mb(self.pid)

    def cpu_s(self) -> float:
        """CPU time the server process has used so far [s], all threads (Linux /proc)."""
        return _cpu_s(self.pid)

    def worker_pids(self) -> list[int]:
        """The server's descendant processes (its compute workers and their fork server)."""
        return descendants(self.pid)

    def workers_cpu_s(self) -> float:
        """CPU time the live descendant processes have used so far [s]."""
        return sum(_cpu_s(p) for p in self.worker_pids())

    def workers_rss_mb(self) -> float:
        """Resident memory of the descendant processes together [MiB] (shared pages counted
        once per process, so an upper bound)."""
        return sum(_rss_mb(p) for p in self.worker_pids())

    def stop(self, sig: int = signal.SIGINT, timeout: float = 10.0) -> tuple[int, str, str, float]:
        """Send ``sig``; (status, stdout, stderr, seconds until the process was gone)."""
        start = time.perf_counter()
        self.proc.send_signal(sig)
        try:
            out, err = self.proc.communicate(timeout=timeout)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            out, err = self.proc.communicate()
            return -9, out, err, float("inf")
        return self.proc.returncode, out, err, time.perf_counter() - start

    def kill(self) -> None:
        if self.proc.poll() is None:
            self.proc.kill()
            self.proc.communicate()


def heaviest_rate_scale(scenario: Scenario, budget_s: float, *, fraction: float = 0.95) -> float:
    """Factor on ``omega0_B`` that makes the estimated work ``fraction * budget_s`` (bisection)."""
    w0 = np.asarray(scenario.omega0_B, dtype=float)
    lo, hi = 1.0, 1e9
    for _ in range(80):
        mid = (lo * hi) ** 0.5
        est = estimate_scenario_work(scenario.replace(omega0_B=w0 * mid))
        lo, hi = (mid, hi) if est.seconds < fraction * budget_s else (lo, mid)
    return lo

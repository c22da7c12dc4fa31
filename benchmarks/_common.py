"""What the benchmark scripts share: the checkout on ``sys.path``, best-of timing, ``--repeat``.

Each script is run from a checkout as ``.venv/bin/python benchmarks/bench_x.py``, so this
folder is on ``sys.path`` and ``from _common import ...`` finds this module. Importing it puts
the checkout's root (the packages, even without an install), ``tests`` (the shared oracles and
the raw viser client) and ``tests/browser`` (the Playwright helpers) first on ``sys.path``, so
a script's later imports find them; it is therefore each script's first import from here.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
for _folder in (ROOT / "tests" / "browser", ROOT / "tests", ROOT):
    if str(_folder) not in sys.path:  # run as a script from a checkout
        sys.path.insert(0, str(_folder))


def print_load(when: str = "at start") -> None:
    """Print the load average of the machine (1, 5, 15 min) and its core count.

    These scripts run on shared machines: every figure is printed with its ratio to a baseline
    of the same run, and this line says how busy the machine was while they were taken.
    """
    one, five, fifteen = os.getloadavg()
    print(
        f"load average {when} (1/5/15 min): {one:.2f} {five:.2f} {fifteen:.2f} "
        f"on {os.cpu_count()} cores"
    )


def best_of(fn: Callable[[], Any], repeat: int) -> tuple[float, Any]:
    """Best wall time [s] of ``repeat`` calls of ``fn``, and the last call's result."""
    best, out = float("inf"), None
    for _ in range(repeat):
        start = time.perf_counter()
        out = fn()
        best = min(best, time.perf_counter() - start)
    return best, out


def repeat_parser(doc: str | None, *, default: int = 7) -> argparse.ArgumentParser:
    """A parser described by the first line of ``doc`` with ``--repeat N`` (calls per figure,
    the best taken); add more options before parsing."""
    parser = argparse.ArgumentParser(description=(doc or "").splitlines()[0])
    parser.add_argument("--repeat", type=int, default=default, help="calls per figure (best taken)")
    return parser


def wait_until(predicate: Callable[[], Any], timeout: float = 60.0) -> float:
    """Poll ``predicate()`` every 1 ms until it is true; return the ``perf_counter`` time it
    became true (``TimeoutError`` after ``timeout`` seconds)."""
    deadline = time.perf_counter() + timeout
    while not predicate():
        if time.perf_counter() > deadline:
            raise TimeoutError("benchmark condition not reached")
        time.sleep(0.001)
    return time.perf_counter()


def print_loud_lines(log_lines: Sequence[str], *, context: int = 0) -> None:
    """Print how many server log lines are above INFO, the first 10 of them and, with
    ``context``, that many lines of the log from the first one (a traceback says where)."""
    loud = [
        line
        for line in log_lines
        if any(w in line for w in ("WARNING", "ERROR", "CRITICAL", "Traceback"))
    ]
    print(f"server log lines above INFO: {len(loud)}")
    for line in loud[:10]:
        print("   ", line)
    if loud and context:
        first = list(log_lines).index(loud[0])
        print("\n".join("    | " + line for line in log_lines[first : first + context]))

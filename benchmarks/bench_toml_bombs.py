"""Time and traced peak memory to refuse the TOML bombs of issue 19.1, before and after the screen.

Run: ``.venv/bin/python benchmarks/bench_toml_bombs.py [--skip-tomllib]``.

For each bomb (a dotted key, a table header, nested arrays and inline tables, 5 000 to 20 000
levels deep) it prints what Python's ``tomllib`` alone costs (the reader before the screen;
``--skip-tomllib`` leaves that out, it takes seconds and over a gigabyte at 20 000 levels) and
what :func:`~propagation.scenarios.scenario.load_scenario_text` costs now that
:mod:`propagation.io.toml_guard` screens the text first. Peaks are ``tracemalloc``'s (Python
allocations; the process's resident size grows further).
"""

from __future__ import annotations

import sys
import time
import tomllib
import tracemalloc
from collections.abc import Callable
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:  # run as a script from a checkout
    sys.path.insert(0, str(ROOT))

from attitude_lab.propagation.scenarios.scenario import (  # noqa: E402
    ScenarioError,
    load_scenario_text,
)


def bombs(depth: int) -> dict[str, str]:
    """The bomb texts of ``depth`` levels, by name."""
    key = ".".join(["a"] * depth)
    return {
        "dotted key": key + " = 1\n",
        "table header": "[" + key + "]\n",
        "nested arrays": "a = " + "[" * depth + "]" * depth + "\n",
        "nested inline tables": "a = " + "{b = " * depth + "1" + "}" * depth + "\n",
    }


def measure(read: Callable[[str], object], text: str) -> tuple[float, float, str]:
    """(seconds, traced peak [MB], how it ended) of ``read(text)``."""
    tracemalloc.start()
    t0 = time.perf_counter()
    try:
        read(text)
        ended = "parsed"
    except (ScenarioError, tomllib.TOMLDecodeError, RecursionError) as exc:
        ended = type(exc).__name__
    elapsed = time.perf_counter() - t0
    peak = tracemalloc.get_traced_memory()[1] / 1e6
    tracemalloc.stop()
    return elapsed, peak, ended


def main() -> None:
    skip = "--skip-tomllib" in sys.argv
    print(f"{'bomb':22s} {'levels':>6s} {'KB':>5s}  {'tomllib alone':>24s}  {'screened':>22s}")
    for depth in (5_000, 10_000, 20_000):
        for name, text in bombs(depth).items():
            before = "skipped"
            if not skip:
                s, mb, ended = measure(tomllib.loads, text)
                before = f"{s:6.2f} s {mb:7.1f} MB {ended[:8]}"
            s, mb, _ = measure(load_scenario_text, text)
            after = f"{s * 1e3:7.2f} ms {mb:6.2f} MB"
            print(f"{name:22s} {depth:6d} {len(text) / 1e3:5.0f}  {before:>24s}  {after:>22s}")


if __name__ == "__main__":
    main()

"""Cancel latency of every method, and the seconds per million rk45 steps behind max_steps.

Run: ``.venv/bin/python benchmarks/bench_limits.py``.

For each method a heavy compute runs in a worker thread; after 0.5 s the cancel token is set
and the time until :class:`~propagation.core.limits.PropagationCancelled` reaches the worker is
printed (issue 7 asks for < 100 ms). Then the compiled rk45 kernel's cost per million steps
(a 1e3 rad/s spin, limit lifted), which justifies documenting ``DEFAULT_MAX_STEPS`` (20
million) as "about 4 s on a laptop"; printed with its ratio to a same-process baseline, the
numpy ``solve_ivp`` RK45 reference on the seed case.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
for _path in (ROOT, ROOT / "tests"):  # run as a script from a checkout; the shared cases
    if str(_path) not in sys.path:
        sys.path.insert(0, str(_path))

from _common import print_load  # noqa: E402  (this folder: the load line)
from attitude_lab.propagation import propagate  # noqa: E402
from attitude_lab.propagation.core.limits import DEFAULT_MAX_STEPS, PropagationCancelled  # noqa: E402
from cancel_cases import (  # noqa: E402  (tests/cancel_cases.py: the computes of the test)
    INERTIA,
    OMEGA0,
    CancellableCall,
    cancel_during,
    heavy_calls,
)


def cancel_latency(call: CancellableCall, delay: float = 0.5) -> float | str:
    """Seconds from setting the token to the compute ending, or how else it ended."""
    run = cancel_during(call, delay=delay, join_timeout=600.0)
    if not isinstance(run.error, PropagationCancelled) or run.latency_s is None:
        return "finished before the cancel" if run.error is None else repr(run.error)
    return run.latency_s


def main() -> None:
    print_load()
    propagate(inertia_B=INERTIA, omega0_B=OMEGA0, duration=1.0, step=0.1)  # kernel load
    print("cancel latency (token set 0.5 s into the compute; issue 7: < 100 ms)")
    for name, call in heavy_calls().items():
        lat = min((cancel_latency(call) for _ in range(3)), key=lambda x: (isinstance(x, str), x))
        shown = f"{lat * 1e3:7.1f} ms" if isinstance(lat, float) else lat
        print(f"  {name:24s} {shown}")

    # Seconds per million steps of the compiled kernel (best of 3).
    best = np.inf
    steps = 0
    for _ in range(3):
        tr = propagate(inertia_B=INERTIA, omega0_B=[0, 1e3, 0], duration=50.0, step=1.0,
                       max_steps=10**9)  # fmt: skip
        best = min(best, tr.diagnostics["wall_time_s"])
        steps = tr.diagnostics["n_steps"]
    per_million = best / steps * 1e6
    # Baseline in the same process: scipy's RK45 with the numpy RHS on the seed case, 100 s.
    tr = propagate(inertia_B=INERTIA, omega0_B=OMEGA0, duration=100.0, step=0.1,
                   method="scipy-rk45")  # fmt: skip
    base = tr.diagnostics["wall_time_s"] / tr.diagnostics["n_steps"] * 1e6
    print(f"rk45 kernel: {per_million:.3f} s per million steps ({steps} steps in {best:.3f} s)")
    print(f"  scipy-rk45 baseline: {base:.1f} s per million steps (x{base / per_million:.0f})")
    print(
        f"  DEFAULT_MAX_STEPS = {DEFAULT_MAX_STEPS} -> about "
        f"{DEFAULT_MAX_STEPS / 1e6 * per_million:.1f} s on this machine"
    )


if __name__ == "__main__":
    main()

"""Heavy computes of every method, and a cancel set from another thread while one runs.

Shared by tests/test_limits.py (the latency bound the issue demands, asserted with margin) and
benchmarks/bench_limits.py (the latency figures it prints), so both measure the same computes.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from dataclasses import dataclass

from attitude_lab.propagation import propagate
from attitude_lab.propagation.methods.base import time_grid
from attitude_lab.propagation.scenarios.rate_profiles import ConingProfile, propagate_prescribed
from oracles import SEED_INERTIA, SEED_OMEGA0

# Vincenzi sec. 3's torque-free spacecraft (tests/oracles.py).
INERTIA = SEED_INERTIA
OMEGA0 = SEED_OMEGA0

CancellableCall = Callable[[threading.Event], object]


def heavy_calls() -> dict[str, CancellableCall]:
    """One compute per method, each running for seconds (work limits lifted); ``call(token)``
    runs it with ``cancel=token``."""
    fast = dict(inertia_B=INERTIA, q0=[0, 0, 0, 1], max_steps=10**12)
    profile = ConingProfile(epsilon=0.3, w=(50.0, 0.0, 0.0, 0.0))
    return {
        "rk45": lambda c: propagate(
            omega0_B=[0.0, 1e3, 0.0], duration=1000.0, step=1.0, cancel=c, **fast
        ),
        "scipy-rk45": lambda c: propagate(
            omega0_B=OMEGA0, duration=1000.0, step=1.0, method="scipy-rk45", cancel=c, **fast
        ),
        "rk45-callable": lambda c: propagate(
            omega0_B=OMEGA0,
            torque_B=lambda t, q, w: [0.0, 0.5, 0.0],
            duration=1000.0,
            step=1.0,
            cancel=c,
            **fast,
        ),  # fmt: skip
        "exact": lambda c: propagate(
            omega0_B=OMEGA0, duration=1.9e5, step=0.1, method="exact", cancel=c, **fast
        ),
        "standard": lambda c: propagate(
            omega0_B=OMEGA0,
            duration=2000.0,
            step=1.0,
            method="standard",
            options={"frequency_hz": 1e5},
            cancel=c,
            **fast,
        ),  # fmt: skip
        "prescribed": lambda c: propagate_prescribed(
            profile,
            t=time_grid(duration=1000.0, step=1.0),
            inertia_B=[1, 1, 1],
            method="rk45",
            max_steps=10**9,
            cancel=c,
        ),  # fmt: skip
    }


@dataclass
class CancelRun:
    """How one :func:`cancel_during` run went."""

    alive_when_set: bool  # the compute was still running when the token was set
    finished: bool  # the worker thread ended within the join timeout
    result: object | None  # what the call returned (None if it raised)
    error: BaseException | None  # what it raised
    latency_s: float | None  # token set -> the worker ended [s] (None if it did not end)


def cancel_during(call: CancellableCall, *, delay: float, join_timeout: float = 5.0) -> CancelRun:
    """Run ``call(token)`` in a worker thread, set ``token`` after ``delay`` s, wait for it."""
    token = threading.Event()
    outcome: dict[str, object] = {}

    def worker() -> None:
        try:
            outcome["result"] = call(token)
        except BaseException as exc:  # noqa: BLE001 - recorded for the caller
            outcome["error"] = exc
        outcome["end"] = time.perf_counter()

    thread = threading.Thread(target=worker, daemon=True)
    thread.start()
    time.sleep(delay)
    alive = thread.is_alive()
    set_at = time.perf_counter()
    token.set()
    thread.join(join_timeout)
    finished = not thread.is_alive()
    end = outcome.get("end")
    error = outcome.get("error")
    return CancelRun(
        alive_when_set=alive,
        finished=finished,
        result=outcome.get("result"),
        error=error if isinstance(error, BaseException) else None,
        latency_s=float(end) - set_at if isinstance(end, float) else None,
    )

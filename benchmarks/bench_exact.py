"""Speed and accuracy of method ``"exact"`` (closed-form torque-free motion), with baselines.

Run: ``.venv/bin/python benchmarks/bench_exact.py [--quick] [--state-rhs]`` (about 30 s; ``--quick``
uses 100 s scenarios).

Scenarios, 1000 s sampled every 0.1 s (10001 samples):

* ``seed``: Vincenzi sec. 3 torque-free case (full inertia tensor with products of inertia,
  ``omega0_B = [0.02, 0.35, -0.03]``, Vincenzi's ``q0``);
* ``near-separatrix``: ``diag(1, 2, 3)`` in the major-axis family with ``1 - m = 1e-6`` (a
  Dzhanibekov flip every 57 s). DOP853 loses ~1/sqrt(1-m) = 1e3 of accuracy at each pass by the
  intermediate axis, so here the "error vs DOP853" column is mostly DOP853's own error (a 32-digit
  Taylor integration agreed with the closed form to 1e-13 rad over the whole 1000 s).

Baselines, in this process: ``scipy.integrate.solve_ivp(method="DOP853", rtol=1e-13,
atol=1e-15, t_eval=t)`` on the 7-state ODE, with a scalar-arithmetic transcription of
``propagation.core.dynamics.state_rhs`` (``--state-rhs``: ``state_rhs`` itself, ~6x slower); and
method ``"rk45"`` through ``propagation.propagate`` at its default tolerances (``n/a`` if that
method is not in this build), after a warm-up call that absorbs its JIT compilation. Timings are
wall-clock; ``exact`` is the best of repeated calls (~1 s of repeats), the baselines run once.
The vectorised cost of ``exact`` per output sample is also timed on 1e4 and 1e6 samples.
"""

from __future__ import annotations

import argparse
import math
import time

import numpy as np
from _common import print_load  # first: puts the checkout and tests/ on sys.path
from attitude_lab.propagation import propagate
from attitude_lab.propagation.core.dynamics import (
    angular_momentum_B,
    fast_state_rhs,
    kinetic_energy,
    state_rhs,
)
from attitude_lab.propagation.core.quaternion import (
    quat_normalize,
    quat_rotate,
    rotation_angle_between,
)
from attitude_lab.propagation.methods.exact import classify_motion, torque_free_state
from oracles import SEED_INERTIA, SEED_OMEGA0, dop853_reference
from oracles import SEED_Q0 as _SEED_Q0_PRINTED

SEED_Q0 = quat_normalize(_SEED_Q0_PRINTED)


def near_separatrix_omega(one_minus_m: float) -> np.ndarray:
    """Rates for diag(1, 2, 3), major-axis family, with Landau & Lifshitz's ``1 - k^2`` given."""
    w1, w2 = 0.3, 0.4
    return np.array(
        [w1, w2, math.sqrt((w1**2 + one_minus_m * w2**2) / (3.0 * (1.0 - one_minus_m)))]
    )


def dop853(t, q0, omega0, inertia, use_state_rhs: bool):
    fun, args = (state_rhs, (inertia,)) if use_state_rhs else (fast_state_rhs(inertia), ())
    start = time.perf_counter()
    q, w, _ = dop853_reference(t, q0, omega0, fun, args=args)
    return q, w, time.perf_counter() - start


def best_time(fn, budget_s: float = 1.0, max_runs: int = 50):
    best = math.inf
    spent = 0.0
    runs = 0
    result = None
    while runs < max_runs and (runs == 0 or spent < budget_s):
        start = time.perf_counter()
        result = fn()
        dt = time.perf_counter() - start
        best = min(best, dt)
        spent += dt
        runs += 1
    return best, result


def rk45_run(t, q0, omega0, inertia):
    """Method "rk45" through the dispatcher (warmed up first: the JIT outside the timing)."""
    propagate(inertia_B=inertia, omega0_B=omega0, q0=q0, t=t[:2], method="rk45")
    start = time.perf_counter()
    traj = propagate(inertia_B=inertia, omega0_B=omega0, q0=q0, t=t, method="rk45")
    return traj.q, traj.omega_B, time.perf_counter() - start


def conservation(q, w, inertia):
    energy = kinetic_energy(w, inertia)
    h_b = angular_momentum_B(w, inertia)
    h_n = quat_rotate(q, h_b)
    h0 = float(np.linalg.norm(h_b[0]))
    return (
        float(np.ptp(energy) / energy[0]),
        float(np.ptp(np.linalg.norm(h_b, axis=1)) / h0),
        float(np.abs(h_n - h_n[0]).max() / h0),
    )


def fmt_ratio(num: float | None, den: float | None) -> str:
    if num is None or den is None or den == 0.0:
        return "n/a"
    return f"{num / den:9.3g}"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="100 s scenarios instead of 1000 s")
    parser.add_argument("--state-rhs", action="store_true", help="DOP853 on dynamics.state_rhs")
    opts = parser.parse_args(argv)
    print_load()
    duration = 100.0 if opts.quick else 1000.0
    t = np.linspace(0.0, duration, int(round(duration / 0.1)) + 1)
    scenarios = [
        ("seed", SEED_INERTIA, SEED_OMEGA0),
        ("near-separatrix", np.diag([1.0, 2.0, 3.0]), near_separatrix_omega(1e-6)),
    ]
    baseline = "DOP853(state_rhs)" if opts.state_rhs else "DOP853(scalar rhs)"
    print(
        f"exact vs {baseline} rtol 1e-13 atol 1e-15 and rk45 (defaults); "
        f"{duration:g} s, {t.size} samples"
    )
    header = (
        f"{'scenario':16s} {'method':18s} {'wall ms':>9s} {'us/sample':>9s} {'x DOP853':>9s} "
        f"{'x rk45':>9s} {'att err rad':>11s} {'omega err':>9s} {'dT/T':>8s} {'d|h|/|h|':>8s} "
        f"{'dh_N/|h|':>8s}"
    )
    print(header)
    print("-" * len(header))
    for name, inertia, omega0 in scenarios:
        info = classify_motion(inertia, omega0)
        wall_ex, (q_ex, w_ex) = best_time(lambda: torque_free_state(t, SEED_Q0, omega0, inertia))  # noqa: B023
        q_ref, w_ref, wall_ref = dop853(t, SEED_Q0, omega0, inertia, opts.state_rhs)
        rk = rk45_run(t, SEED_Q0, omega0, inertia)
        wall_rk = rk[2]
        rows = [("exact", q_ex, w_ex, wall_ex), (baseline, q_ref, w_ref, wall_ref)]
        rows.append(("rk45", rk[0], rk[1], rk[2]))
        w_scale = float(np.linalg.norm(omega0))
        for method, q, w, wall in rows:
            att = "-" if method == baseline else f"{rotation_angle_between(q, q_ref).max():11.2e}"
            werr = "-" if method == baseline else f"{np.abs(w - w_ref).max() / w_scale:9.2e}"
            d_t, d_h, d_hn = conservation(q, w, inertia)
            print(
                f"{name:16s} {method:18s} {wall * 1e3:9.2f} {wall / t.size * 1e6:9.3f} "
                f"{fmt_ratio(wall, wall_ref)} {fmt_ratio(wall, wall_rk)} {att:>11s} {werr:>9s} "
                f"{d_t:8.1e} {d_h:8.1e} {d_hn:8.1e}"
            )
        print(
            f"{'':16s} regime {info['regime']}, 1-m = {info['one_minus_m']:.3g}, "
            f"flip period {info['flip_period_s']:.6g} s"
        )
    print()
    print("exact, vectorised cost per output sample (seed / near-separatrix):")
    for n in (10_000, 1_000_000):
        tt = np.linspace(0.0, 1000.0, n)
        costs = []
        for _, inertia, omega0 in scenarios:
            wall, _ = best_time(
                lambda: torque_free_state(tt, SEED_Q0, omega0, inertia),  # noqa: B023
                budget_s=1.5,
                max_runs=5 if n > 100_000 else 50,
            )
            costs.append(wall / n * 1e6)
        print(f"  {n:>9d} samples: {costs[0]:.3f} / {costs[1]:.3f} us per sample")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

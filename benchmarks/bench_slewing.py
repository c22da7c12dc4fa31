"""Method ``"slewing"`` with Richardson error control, against ``"rk45"``, and rk45's defaults.

Run: ``.venv/bin/python benchmarks/bench_slewing.py [--quick]`` (about 30 s; ``--quick`` takes
fewer repeats and skips the cancellation figure).

Part 1, issue 8 sec. 5: triaxial torque-free bodies over 200 s sampled every 1 s, and the
``seed_torque_free`` preset (Vincenzi sec. 3) over 1000 s every 0.1 s. For each: best-of-N wall
time through ``propagate`` and the largest attitude error against ``"exact"`` of

* ``slewing`` at its defaults (Richardson error control, rtol 1e-12), with the sub-intervals it
  used (total; min/max per output interval, from its notes);
* ``slewing`` with the old fixed 8 sub-intervals per output interval;
* ``rk45`` at its defaults (the baseline of the time ratio) and at the old rtol = atol = 1e-12.

Part 2, issue 8 sec. 4: the cost of rk45's new defaults (rtol 3e-14, atol 3e-15) against the
old (rtol = atol = 1e-12) on ``seed_torque_free``: steps and the time ratio, same process.

Part 3: how long ``slewing`` takes to stop once its cancel token is set (target 0.1 s), in the
rate history and in the recipe.
"""

from __future__ import annotations

import argparse
import threading
import time

import numpy as np
from _common import best_of, print_load  # the checkout first on sys.path
from attitude_lab.propagation import propagate
from attitude_lab.propagation.core.limits import PropagationCancelled
from attitude_lab.propagation.core.quaternion import quat_normalize, rotation_angle_between
from attitude_lab.propagation.methods import slewing as sl
from attitude_lab.propagation.methods.exact import torque_free_state
from oracles import SEED_INERTIA, SEED_OMEGA0, SEED_Q0

SEED = {
    "inertia_B": SEED_INERTIA,
    "omega0_B": SEED_OMEGA0,
    "q0": quat_normalize(SEED_Q0),
    "duration": 1000.0,
    "step": 0.1,
}
Q0 = quat_normalize([0.1, 0.2, 0.3, 0.9])
CASES = {
    "diag(10,20,30) w=[0.3,0.2,0.4]": {
        "inertia_B": np.diag([10.0, 20.0, 30.0]),
        "omega0_B": np.array([0.3, 0.2, 0.4]),
    },
    "diag(10,20,30) w=[1,0.3,-0.5]": {
        "inertia_B": np.diag([10.0, 20.0, 30.0]),
        "omega0_B": np.array([1.0, 0.3, -0.5]),
    },
    "diag(2,3,4) w=[0.6,1,0.4]": {
        "inertia_B": np.diag([2.0, 3.0, 4.0]),
        "omega0_B": np.array([0.6, 1.0, 0.4]),
    },
}
RUNS = [
    ("slewing (default, Richardson)", "slewing", {}),
    ("slewing (fixed 8 per sample)", "slewing", {"options": {"substeps_per_sample": 8}}),
    ("rk45 (default 3e-14/3e-15)", "rk45", {}),
    ("rk45 (old 1e-12/1e-12)", "rk45", {"rtol": 1e-12, "atol": 1e-12}),
]


def part1(repeats: int) -> None:
    print("## slewing vs rk45: best wall time through propagate, attitude error vs exact")
    print(f"{'case':34s} {'run':32s} {'ms':>9s} {'x rk45':>8s} {'error rad':>10s}  sub-intervals")
    scenarios = {name: {**c, "q0": Q0, "duration": 200.0, "step": 1.0} for name, c in CASES.items()}
    scenarios["seed_torque_free (1000 s, 0.1 s)"] = SEED
    for name, kw in scenarios.items():
        ref = propagate(method="exact", **kw)
        rows = []
        for label, method, extra in RUNS:
            secs, traj = best_of(
                lambda m=method, e=extra, k=kw: propagate(method=m, **k, **e), repeats
            )
            err = float(np.max(rotation_angle_between(traj.q, ref.q)))
            d = traj.diagnostics
            subs = ""
            if method == "slewing":
                subs = (
                    f"{d['n_subintervals']} total, {d['subintervals_per_sample_min']}-"
                    f"{d['subintervals_per_sample_max']} per sample"
                )
            rows.append((label, secs, err, subs))
        base = next(r[1] for r in rows if r[0].startswith("rk45 (default"))
        for label, secs, err, subs in rows:
            ratio = secs / base
            print(f"{name:34s} {label:32s} {secs * 1e3:9.2f} {ratio:8.2f} {err:10.2e}  {subs}")
    print()


def part2(repeats: int) -> None:
    print("## rk45 defaults on seed_torque_free (Vincenzi sec. 3): new vs old")
    propagate(method="rk45", **SEED)  # warm-up (JIT cache load)
    rows = {}
    for label, tol in (("old 1e-12/1e-12", (1e-12, 1e-12)), ("new default", (None, None))):
        secs, traj = best_of(
            lambda r=tol: propagate(method="rk45", rtol=r[0], atol=r[1], **SEED), repeats
        )
        d = traj.diagnostics
        rows[label] = (secs, d)
        print(
            f"{label:16s} rtol {d['rtol']:.0e} atol {d['atol']:.0e}: {d['n_steps']:6d} steps, "
            f"{secs * 1e3:7.2f} ms, T var {d['percent_variation_T']:.2e} % "
            f"(Vincenzi 1.72e-8 %: {1.72e-8 / d['percent_variation_T']:.0f}x), |h| var "
            f"{d['percent_variation_h']:.2e} % "
            f"(6.74e-9 %: {6.74e-9 / d['percent_variation_h']:.0f}x)"
        )
    (s_old, d_old), (s_new, d_new) = rows["old 1e-12/1e-12"], rows["new default"]
    print(
        f"new/old: steps {d_new['n_steps'] / d_old['n_steps']:.2f}x, "
        f"time through propagate {s_new / s_old:.2f}x"
    )
    print()


def _cancel_latency(fn, delay: float) -> float:
    token = threading.Event()
    timer = threading.Timer(delay, token.set)
    timer.start()
    start = time.perf_counter()
    try:
        fn(token)
    except PropagationCancelled:
        pass
    else:
        raise RuntimeError("the run finished before it was cancelled")
    finally:
        timer.join()
    return time.perf_counter() - start - delay


def part3() -> None:
    print("## slewing: time from cancel.set() to PropagationCancelled (target 0.1 s)")
    kw = {"inertia_B": np.diag([10.0, 20.0, 30.0]), "omega0_B": np.array([1.0, 0.3, -0.5])}
    hist = [
        _cancel_latency(
            lambda c: propagate(
                method="slewing", q0=Q0, duration=20000.0, step=1.0, cancel=c, **kw
            ),
            d,
        )
        for d in (0.05, 0.3, 0.7)
    ]
    t = np.arange(0.0, 20001.0, 1.0)

    def omega_fn(times):
        return torque_free_state(times, Q0, kw["omega0_B"], kw["inertia_B"])[1]

    recipe = [
        _cancel_latency(
            lambda c: sl._adaptive_recipe(
                omega_fn, t, Q0, rtol=1e-12, atol=1e-12, max_subintervals=10**9, cancel=c
            ),
            d,
        )
        for d in (0.05, 0.3, 0.7)
    ]
    print(f"in the rate history: max {max(hist) * 1e3:.1f} ms over {len(hist)} runs")
    print(f"in the recipe:       max {max(recipe) * 1e3:.1f} ms over {len(recipe)} runs")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="fewer repeats, no cancel figure")
    args = parser.parse_args()
    print_load()
    repeats = 2 if args.quick else 5
    part1(repeats)
    part2(repeats * 2)
    if not args.quick:
        part3()


if __name__ == "__main__":
    main()

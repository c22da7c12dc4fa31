"""Cost of a dissipation change in the viewer: the lesson_explorer1 preset end to end.

Run: ``.venv/bin/python benchmarks/bench_dissipation.py [--repeat N]`` (~15 s).

The dissipative model runs through the compiled kernels of the rigid body
(``propagation.methods.rk_driver.model_rhs``). Times, each the best of ``--repeat`` calls in this
process, on ``lesson_explorer1`` (400 s, 4001 samples, lambda = 0.00425):

* ``propagate_scenario`` with the compiled ``dop853`` and ``rk45`` (default tolerances,
  rtol 3e-14, atol 3e-15), against the same-process baseline ``solve_ivp(DOP853)`` on the
  same equations (``propagation.methods.dissipation.state_rhs``), same initial state, output times
  and
  tolerances; and against the path the viewer took before (scipy DOP853 at rtol 1e-11,
  atol 1e-12);
* ``viewer.compute.display.prepare_display`` on the dissipative scenario (what one edit of the
  Dissipation control costs the tab's worker) against the same scenario with
  ``dissipation = 0`` (the rigid body, the same kernel);
* the work estimate the viewer prices the change with (``estimate_scenario_work``) next to
  the measured time and steps.
"""

from __future__ import annotations

import numpy as np
from _common import best_of, print_load, repeat_parser  # the checkout first on sys.path
from attitude_lab.propagation.core.quaternion import rotation_angle_between
from attitude_lab.propagation.methods.dissipation import momentum_for_rate, state_rhs
from attitude_lab.propagation.scenarios.scenario import (
    estimate_scenario_work,
    load_scenario,
    propagate_scenario,
)
from attitude_lab.viewer.compute.display import prepare_display


def main() -> None:
    args = repeat_parser(__doc__, default=3).parse_args()
    print_load()
    n = max(1, args.repeat)
    from scipy.integrate import solve_ivp

    diss = load_scenario("lesson_explorer1")
    rigid = diss.replace(dissipation=0.0)
    for s in (diss, diss.replace(method="rk45"), rigid):
        propagate_scenario(s)  # warm-up: numba's compilation / cache load
    prepare_display(rigid)

    t_dop, traj = best_of(lambda: propagate_scenario(diss), n)
    t_rk45, traj45 = best_of(lambda: propagate_scenario(diss.replace(method="rk45")), n)
    t_rigid, _ = best_of(lambda: propagate_scenario(rigid), n)
    rtol, atol = traj.diagnostics["rtol"], traj.diagnostics["atol"]

    problem = diss.to_problem()
    lam = float(diss.dissipation)
    h0 = momentum_for_rate(problem.omega0_B, problem.inertia_B, lam)
    y0 = np.concatenate([problem.q0, np.linalg.solve(problem.inertia_B, h0)])
    span = (float(problem.t[0]), float(problem.t[-1]))
    fun = state_rhs(problem.inertia_B, lam)

    def scipy_run(r: float, a: float):
        return solve_ivp(fun, span, y0, method="DOP853", t_eval=problem.t, rtol=r, atol=a)

    t_scipy, sol = best_of(lambda: scipy_run(rtol, atol), n)
    t_old, sol_old = best_of(lambda: scipy_run(1e-11, 1e-12), n)
    q_scipy = sol.y[:4].T / np.linalg.norm(sol.y[:4].T, axis=-1, keepdims=True)
    gap = float(np.max(rotation_angle_between(q_scipy, traj.q)))

    p_rigid, _ = best_of(lambda: prepare_display(rigid), n)
    p_diss, _ = best_of(lambda: prepare_display(diss), n)
    est = estimate_scenario_work(diss)
    steps = traj.diagnostics["n_steps"]

    print(f"lesson_explorer1: {len(traj)} samples, lambda = {lam:g} 1/(N m s)")
    print(f"{'what':62s} {'best ms':>9s} {'x scipy':>8s}")
    rows = [
        (f"solve_ivp(DOP853), rtol {rtol:g}, atol {atol:g} ({sol.nfev} fev)", t_scipy),
        (f"solve_ivp(DOP853), rtol 1e-11, atol 1e-12 (before; {sol_old.nfev} fev)", t_old),
        (f"propagate_scenario dop853 kernel ({steps} steps)", t_dop),
        (f"propagate_scenario rk45 kernel ({traj45.diagnostics['n_steps']} steps)", t_rk45),
        ("propagate_scenario rigid (dissipation = 0), dop853 kernel", t_rigid),
    ]
    for label, value in rows:
        print(f"{label:62s} {value * 1e3:9.2f} {value / t_scipy:8.4f}")
    print(
        f"compiled dop853 vs solve_ivp(DOP853) at the same tolerances: x{t_scipy / t_dop:.0f} "
        f"faster (attitudes {gap:.1e} rad apart); vs the former viewer path: "
        f"x{t_old / t_dop:.0f}; dissipative / rigid kernel run: x{t_dop / t_rigid:.2f}"
    )
    print(
        f"prepare_display: rigid {p_rigid * 1e3:.2f} ms, dissipative {p_diss * 1e3:.2f} ms "
        f"(x{p_diss / p_rigid:.2f})"
    )
    print(
        f"estimate: {est.steps:.0f} steps (measured {steps}, x{est.steps / steps:.2f}), "
        f"{est.seconds * 1e3:.1f} ms (measured {t_dop * 1e3:.1f} ms, x{est.seconds / t_dop:.1f})"
    )


if __name__ == "__main__":
    main()

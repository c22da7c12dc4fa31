"""Cost of the teaching geometry per change: Poinsot's construction and the stability readout.

Run: ``.venv/bin/python benchmarks/bench_teaching.py [--repeat N]`` (a few seconds).

On the default scenario (``propagation.scenarios.scenario.load_scenario("seed_torque_free")``: 1000
s
sampled every 0.1 s, 10001 samples, method ``rk45``) and on the ``dzhanibekov`` preset, it
times what a GUI change triggers after the propagation: ``poinsot_geometry(traj)`` and
``stability_readout(traj)`` (with the measured flips), each as the best of ``--repeat`` calls,
and prints each with its ratio to the propagation itself (``propagate_scenario``, best of the
same number of calls, after a warm-up call that absorbs numba's compilation), all in this
process. Also the dissipative model (DOP853 in Python) on a 300 s Explorer 1 run, against the
same scenario's ``rk45`` propagation, for scale.
"""

from __future__ import annotations

import numpy as np
from _common import best_of, print_load, repeat_parser  # the checkout first on sys.path
from attitude_lab.propagation import propagate, propagate_scenario
from attitude_lab.propagation.analysis.poinsot import poinsot_geometry
from attitude_lab.propagation.analysis.stability import stability_readout
from attitude_lab.propagation.scenarios.scenario import load_scenario


def main() -> None:
    args = repeat_parser(__doc__).parse_args()
    print_load()
    repeat = max(1, args.repeat)

    print(f"{'scenario':26s} {'step':24s} {'best ms':>9s} {'x propagation':>14s}")
    for name in ("seed_torque_free", "dzhanibekov"):
        scenario = load_scenario(name)
        propagate_scenario(scenario)  # warm-up (JIT, caches)
        t_prop, traj = best_of(lambda s=scenario: propagate_scenario(s), repeat)
        t_geom, _ = best_of(lambda tr=traj: poinsot_geometry(tr), repeat)
        t_stab, readout = best_of(lambda tr=traj: stability_readout(tr), repeat)
        t_both = t_geom + t_stab
        label = f"{name} ({len(traj)})"
        for step, seconds in (
            ("propagate (rk45)", t_prop),
            ("poinsot_geometry", t_geom),
            ("stability_readout", t_stab),
            ("geometry + readout", t_both),
        ):
            print(f"{label:26s} {step:24s} {seconds * 1e3:9.2f} {seconds / t_prop:14.2f}")
        m = readout.measured
        print(
            f"{'':26s} flips: predicted {readout.predicted_flip_period_s:.9g} s, measured "
            f"{m.period_s:.9g} s ({m.status}, {m.n_crossings} crossings)"
        )

    scenario = load_scenario("seed_torque_free")
    t_prop, _ = best_of(lambda: propagate_scenario(scenario), repeat)
    inertia = np.diag([10.0, 12.0, 15.0])
    w0 = np.array([2.0, 0.01, 0.01])
    h = float(np.linalg.norm(inertia @ w0))
    lam = 0.05 / (h * h * (1 / 10 - 1 / 15))
    t_diss, run = best_of(
        lambda: propagate(
            inertia_B=inertia,
            omega0_B=w0,
            dissipation=lam,
            duration=300.0,
            step=0.1,
            method="dop853",
        ),
        max(1, repeat // 3),
    )
    print(
        f"{'explorer1 (3001)':26s} {'propagate(dissipation=)':24s} {t_diss * 1e3:9.2f} "
        f"{t_diss / t_prop:14.2f}  (vs the default scenario's rk45 run; "
        f"{run.diagnostics['n_fev']} evaluations)"
    )


if __name__ == "__main__":
    main()

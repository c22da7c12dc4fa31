"""Cost of the Poinsot view per change and per frame, against the propagation of the same change.

Run: ``.venv/bin/python benchmarks/bench_poinsot_view.py [--repeat N]`` (a few seconds).

Every GUI change of a tab runs ``viewer.compute.display.prepare_display`` in the tab's worker
thread;
in a tab showing the Poinsot view that also builds the view's data
(``viewer.scene.poinsot_view.prepare_poinsot``: the construction of
``propagation.analysis.poinsot`` from at
most 2000 samples, scaled for the scene); other tabs build it only when the view is picked.
On the default scenario (``seed_torque_free``: 1000 s every 0.1 s, 10001 samples, ``rk45``)
and the ``dzhanibekov`` and ``axisymmetric_spinner`` presets it prints, each the best of
``--repeat`` calls after a warm-up call (numba's compilation): the propagation
(``propagate_scenario``), ``prepare_poinsot`` and its ratio to the propagation, the whole
``prepare_display`` without the Poinsot data (a tab showing another view: the default path)
and with it (a tab showing the Poinsot view), and their ratio; and the per-frame pose
(``poinsot_pose``, plain floats) in microseconds against the app's 25 ms frame interval
(40 Hz). All in this process.
"""

from __future__ import annotations

from _common import best_of, print_load, repeat_parser  # the checkout first on sys.path
from attitude_lab.propagation.scenarios.scenario import load_scenario, propagate_scenario
from attitude_lab.viewer.compute.display import prepare_display
from attitude_lab.viewer.compute.poinsot import poinsot_pose, prepare_poinsot

FRAME_S = 1.0 / 40.0


def main() -> None:
    args = repeat_parser(__doc__).parse_args()
    print_load()
    repeat = max(1, args.repeat)
    print(
        f"{'scenario':30s} {'propagate ms':>12s} {'poinsot ms':>10s} {'x prop':>7s} "
        f"{'display ms':>10s} {'+poinsot':>8s} {'ratio':>6s} {'pose us':>8s} {'x frame':>8s}"
    )
    for name in ("seed_torque_free", "dzhanibekov", "axisymmetric_spinner"):
        scenario = load_scenario(name)
        prepare_display(scenario)  # warm-up (JIT, caches)
        t_prop, traj = best_of(lambda s=scenario: propagate_scenario(s), repeat)
        t_poin, disp = best_of(lambda tr=traj: prepare_poinsot(tr), repeat)
        t_off, _ = best_of(lambda s=scenario: prepare_display(s, poinsot=False), repeat)
        t_on, _ = best_of(lambda s=scenario: prepare_display(s, poinsot=True), repeat)
        q, h = traj.q[len(traj) // 2].tolist(), traj.h_B[len(traj) // 2].tolist()
        n_pose = 2000
        t_pose, _ = best_of(
            lambda d=disp, q=q, h=h, n=n_pose: [poinsot_pose(d, q, h) for _ in range(n)], repeat
        )
        per_pose = t_pose / n_pose
        print(
            f"{name + f' ({len(traj)})':30s} {t_prop * 1e3:12.2f} {t_poin * 1e3:10.2f} "
            f"{t_poin / t_prop:7.3f} {t_off * 1e3:10.2f} {t_on * 1e3:8.2f} {t_on / t_off:6.2f} "
            f"{per_pose * 1e6:8.2f} {per_pose / FRAME_S:8.1e}"
        )


if __name__ == "__main__":
    main()

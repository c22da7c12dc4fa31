"""Cost of the Physics and Conventions readouts (viewer.compute.readouts), per change, per update.

Run: ``.venv/bin/python benchmarks/bench_readouts.py [--repeat N]`` (a few seconds).

On the default scenario (``seed_torque_free``: 10001 samples, ``rk45``) and the ``dzhanibekov``
preset (6001 samples), all in this process, each figure the best of ``--repeat`` calls:

* per change (worker thread): ``compute_physics(traj)`` against the whole
  ``prepare_display(scenario)`` it is part of (propagation, geometry, plot series, readouts);
* per readout update (loop thread, at most every 0.25 s while playing): ``physics_markdown``
  plus ``conventions_markdown`` at one playback time, against one plot refresh the loop already
  does (``with_cursor`` on the omega_B series);
* per plot refresh: the extra series (flip markers on omega_B, the gimbal band on the Euler
  plot, the latter once per trajectory and sequence) against the same ``with_cursor``.
"""

from __future__ import annotations

import numpy as np
from _common import best_of, print_load, repeat_parser  # the checkout first on sys.path
from attitude_lab.propagation.scenarios.scenario import load_scenario
from attitude_lab.viewer.compute.display import prepare_display
from attitude_lab.viewer.compute.plots import with_cursor
from attitude_lab.viewer.compute.readouts import (
    compute_physics,
    conventions_markdown,
    flip_marker_series,
    gimbal_zone_series,
    physics_markdown,
)


def main() -> None:
    args = repeat_parser(__doc__).parse_args()
    print_load()
    repeat = max(1, args.repeat)
    print(f"{'scenario':24s} {'step':34s} {'best ms':>9s} {'ratio':>8s}  baseline")
    for name in ("seed_torque_free", "dzhanibekov"):
        bench(name, repeat)


def bench(name: str, repeat: int) -> None:
    """Print the figures of preset ``name``."""
    scenario = load_scenario(name)
    p = prepare_display(scenario)  # warm-up (JIT, caches)
    traj = p.trajectory
    t_prep, _ = best_of(lambda s=scenario: prepare_display(s), repeat)
    t_phys, _ = best_of(lambda tr=traj: compute_physics(tr), repeat)
    t_mid = 0.5 * float(traj.t[-1])
    q = traj.q[len(traj) // 2]
    x, ys = p.plot_x, p.plot_ys["omega"]
    t_cursor, _ = best_of(lambda: with_cursor(x, ys, t_mid), repeat * 10)
    t_text, _ = best_of(
        lambda: (physics_markdown(p.readouts, t_mid), conventions_markdown(q, "321", t_mid)),
        repeat * 10,
    )
    flips = p.readouts.flip_times
    t_flips, _ = best_of(lambda: flip_marker_series(x, ys, flips), repeat * 10)
    idx = np.searchsorted(traj.t, x)
    t_band, _ = best_of(lambda: gimbal_zone_series(traj.q[idx], "321"), repeat)
    label = f"{name} ({len(traj)})"
    for step, seconds, base, base_name in (
        ("compute_physics (per change)", t_phys, t_prep, "prepare_display"),
        ("readout text (per update)", t_text, t_cursor, "with_cursor"),
        ("flip markers (per refresh)", t_flips, t_cursor, "with_cursor"),
        ("gimbal band (per trajectory)", t_band, t_cursor, "with_cursor"),
    ):
        print(
            f"{label:24s} {step:34s} {seconds * 1e3:9.3f} {seconds / base:8.2f}  "
            f"{base_name} {base * 1e3:.3f} ms"
        )


if __name__ == "__main__":
    main()

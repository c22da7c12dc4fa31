"""Cost of a dissipation change in the viewer: the lesson_explorer1 preset end to end.

Run: ``.venv/bin/python benchmarks/bench_dissipation.py [--repeat N]`` (~10 s).

Times, each as the best of ``--repeat`` calls in this process: ``propagate_scenario`` on the
``lesson_explorer1`` preset (400 s, 4001 samples, lambda = 0.00425, scipy DOP853 on the
dissipative equations) and ``viewer.display.prepare_display`` on it (what one edit of the
Dissipation field costs the tab's worker), each against the same-process baseline of the same
scenario with ``dissipation = 0`` (the compiled ``dop853`` kernel on the rigid body, after a
warm-up call). Also the work estimate the viewer prices the change with
(``estimate_scenario_work``) next to the measured time and steps, and the cost the routing adds
to the rigid default scenario (``propagate_scenario`` with and without the ``dissipation``
key's check, i.e. ``run_problem`` against the method's ``run`` called directly).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:  # run as a script from a checkout
    sys.path.insert(0, str(ROOT))

from propagation.scenarios import (  # noqa: E402
    estimate_scenario_work,
    load_scenario,
    propagate_scenario,
)
from viewer.display import prepare_display  # noqa: E402


def best_of(fn, repeat: int) -> tuple[float, object]:
    """Best wall time [s] of ``repeat`` calls, and the last result."""
    best, out = float("inf"), None
    for _ in range(repeat):
        start = time.perf_counter()
        out = fn()
        best = min(best, time.perf_counter() - start)
    return best, out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=3)
    args = parser.parse_args()
    n = max(1, args.repeat)

    diss = load_scenario("lesson_explorer1")
    rigid = diss.replace(dissipation=0.0)
    propagate_scenario(rigid)  # warm-up: numba's compilation / cache load
    prepare_display(rigid)

    t_rigid, _ = best_of(lambda: propagate_scenario(rigid), n)
    t_diss, traj = best_of(lambda: propagate_scenario(diss), n)
    p_rigid, _ = best_of(lambda: prepare_display(rigid), n)
    p_diss, _ = best_of(lambda: prepare_display(diss), n)
    est = estimate_scenario_work(diss)
    steps = traj.diagnostics["n_steps"]  # type: ignore[attr-defined]

    print(f"lesson_explorer1: {len(traj)} samples, lambda = {diss.dissipation:g} 1/(N m s)")  # type: ignore[arg-type]
    print(f"{'what':44s} {'best ms':>9s} {'x rigid':>8s}")
    print(f"{'propagate_scenario, rigid (dop853 kernel)':44s} {t_rigid * 1e3:9.2f} {1.0:8.2f}")
    print(f"{'propagate_scenario, dissipative (scipy)':44s} {t_diss * 1e3:9.2f} "
          f"{t_diss / t_rigid:8.1f}")  # fmt: skip
    print(f"{'prepare_display, rigid':44s} {p_rigid * 1e3:9.2f} {1.0:8.2f}")
    print(f"{'prepare_display, dissipative':44s} {p_diss * 1e3:9.2f} {p_diss / p_rigid:8.1f}")
    print(
        f"estimate: {est.steps:.0f} steps (measured {steps}, x{est.steps / steps:.2f}), "
        f"{est.seconds * 1e3:.0f} ms (measured {t_diss * 1e3:.0f} ms, "
        f"x{est.seconds / t_diss:.2f})"
    )

    default = load_scenario("seed_torque_free")
    from propagation.propagate import resolve_method

    run = resolve_method(default.method)
    problem = default.to_problem()
    propagate_scenario(default)
    t_full, _ = best_of(lambda: propagate_scenario(default), max(n, 5))
    t_bare, _ = best_of(lambda: run(problem), max(n, 5))
    print(
        f"seed_torque_free: propagate_scenario {t_full * 1e3:.2f} ms, the method's run alone "
        f"{t_bare * 1e3:.2f} ms (x{t_full / t_bare:.2f}: validation, finishing, routing)"
    )


if __name__ == "__main__":
    main()

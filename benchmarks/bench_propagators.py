"""Speed and accuracy of the propagation methods on Vincenzi's scenarios, in one table.

Run: ``.venv/bin/python benchmarks/bench_propagators.py [--quick] [--json out.json]``.

Scenarios (1000 s sampled every 0.1 s; ``--quick``: 100 s):

* ``torque-free``: Vincenzi sec. 3 (full inertia tensor, dominant y rate, Vincenzi's q0);
* ``const-torque``: the same with ``torque_B = [0, 0.5, 0.05] N m`` (section 4);
* ``axisymmetric``: a symmetric body (I_T = 1200, I_S = 1500 kg m^2 about body z), where the
  textbook closed form gives the exact attitude, so each method's attitude error is measured;
* ``callable-100s``: ``const-torque`` with the torque given as a Python callable
  ``torque(t, q, omega_B)`` (the slow path of ``"rk45"``), always 100 s to keep the run short.

Every method in :data:`METHODS` (``propagation.METHODS`` order) is tried through
``propagation.propagate``; a method not in this build or not applicable to a scenario prints
``n/a``. Timings are wall-clock, in this process, after a warm-up call on a 2-sample problem
(which absorbs JIT compilation or the numba cache load): best and median of repeated calls
(repeats stop after ~2 s, so a slow method runs once). The baseline of the ratio column
is ``"scipy-rk45"``, i.e. ``scipy.integrate.solve_ivp(method="RK45", t_eval=t)`` with the
straightforward numpy right-hand side ``propagation.core.dynamics.state_rhs`` at the same rtol/atol.
``"method ms"`` is the method's own run time (``diagnostics["wall_time_s"]``), ``"total ms"``
adds the dispatcher's normalisation and diagnostics. The numba compile time of ``"rk45"`` is
measured in fresh interpreters with an empty, private cache (``NUMBA_CACHE_DIR``), then again
with that cache filled, so the project's own cache is not touched.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np
from scipy.spatial.transform import Rotation

ROOT = Path(__file__).resolve().parents[1]
for _folder in (ROOT / "tests", ROOT):  # run as a script from a checkout (tests: the oracles)
    if str(_folder) not in sys.path:
        sys.path.insert(0, str(_folder))

from _common import print_load  # noqa: E402  (this folder: the load line)
from attitude_lab.propagation import (  # noqa: E402
    METHODS,
    MethodNotApplicable,
    propagate,  # noqa: E402
)
from attitude_lab.propagation.core.quaternion import rotation_angle_between  # noqa: E402
from attitude_lab.propagation.io import atomic_write  # noqa: E402
from oracles import SEED_INERTIA, SEED_OMEGA0, SEED_Q0  # noqa: E402

BASELINE = "scipy-rk45"
#: Methods whose tolerances are set explicitly (all others run at their own defaults).
TOLERANCE_METHODS = {"rk45", "dop853", "scipy-rk45"}

SEED_TORQUE = [0.0, 0.5, 0.05]
AXI_IT, AXI_IS = 1200.0, 1500.0
AXI_OMEGA0 = [0.05, -0.03, 0.35]


def axisymmetric_exact(t: np.ndarray, q0: np.ndarray, omega0_B: np.ndarray) -> np.ndarray:
    """Exact ``q_BN(t)`` (N, 4) of the torque-free body diag(I_T, I_T, I_S) (textbook form).

    Precession about the fixed ``h_N`` at ``|h| / I_T`` composed with a body spin about z at
    ``-lam``, ``lam = (I_S - I_T) / I_T * omega_z``: ``q = q_prec ⊗ q0 ⊗ q_spin`` (scalar last,
    active; scipy's ``a * b`` applies b first). The same form is checked against DOP853 in
    tests/test_rk45.py.
    """
    r0 = Rotation.from_quat(q0)
    h_n = r0.apply(np.array([AXI_IT, AXI_IT, AXI_IS]) * omega0_B)
    h = np.linalg.norm(h_n)
    lam = (AXI_IS - AXI_IT) / AXI_IT * omega0_B[2]
    prec = Rotation.from_rotvec(np.outer(t * h / AXI_IT, h_n / h))
    spin = Rotation.from_rotvec(np.outer(-lam * t, [0.0, 0.0, 1.0]))
    return (prec * r0 * spin).as_quat()


def _seed_torque(t: float, q: np.ndarray, omega_B: np.ndarray) -> np.ndarray:
    return np.asarray(SEED_TORQUE)


def scenarios(duration: float, step: float) -> dict[str, dict[str, Any]]:
    """Keyword sets for :func:`propagation.propagate`, by scenario name."""
    base = {"omega0_B": SEED_OMEGA0, "q0": SEED_Q0, "duration": duration, "step": step}
    return {
        "torque-free": {"inertia_B": SEED_INERTIA, **base},
        "const-torque": {"inertia_B": SEED_INERTIA, "torque_B": SEED_TORQUE, **base},
        "axisymmetric": {
            "inertia_B": [AXI_IT, AXI_IT, AXI_IS],
            **base,
            "omega0_B": AXI_OMEGA0,
        },
        "callable-100s": {
            "inertia_B": SEED_INERTIA,
            "torque_B": _seed_torque,
            **base,
            "duration": min(duration, 100.0),
        },
    }


#: What each scenario's attitude error is measured against (independent where physics allows).
REFERENCES = {
    "torque-free": "exact (Jacobi elliptic closed form)",
    "axisymmetric": "textbook axisymmetric closed form written in this script",
    "const-torque": "rk45 at rtol 3e-14, atol 1e-16 (no closed form exists)",
    "callable-100s": "rk45 at rtol 3e-14, atol 1e-16 (no closed form exists)",
}


def reference_attitude(scen: str, kwargs: dict[str, Any], t: np.ndarray) -> tuple[np.ndarray, str]:
    """The reference q_BN (N, 4) at ``t`` for ``scen`` and its description (see REFERENCES)."""
    if scen == "axisymmetric":
        q0 = np.asarray(SEED_Q0) / np.linalg.norm(SEED_Q0)
        return axisymmetric_exact(t, q0, np.asarray(AXI_OMEGA0)), REFERENCES[scen]
    if scen == "torque-free":
        return propagate(method="exact", **kwargs).q, REFERENCES[scen]
    ref = propagate(method="rk45", rtol=3e-14, atol=1e-16, **kwargs)
    return ref.q, REFERENCES[scen]


def _run(kwargs: dict[str, Any], method: str, opts: dict[str, float]) -> tuple[Any, float]:
    start = time.perf_counter()
    traj = propagate(method=method, **kwargs, **opts)
    return traj, time.perf_counter() - start


def time_method(
    kwargs: dict[str, Any], method: str, tol: dict[str, float], repeats: int, budget_s: float
) -> dict[str, Any]:
    """Time ``method``: warm-up on a 2-sample problem (JIT), then up to ``repeats`` full runs.

    Repeats stop once ``budget_s`` is spent, so a slow baseline runs once.
    """
    opts = tol if method in TOLERANCE_METHODS else {}
    tiny = dict(kwargs, duration=2.0 * kwargs["step"])
    try:
        _run(tiny, method, opts)  # compile / load the numba cache outside the timings
        traj, total = _run(kwargs, method, opts)
    except MethodNotApplicable as exc:
        return {"status": "n/a", "reason": str(exc)}
    except Exception as exc:  # another developer's method failing must not stop the table
        return {"status": "error", "reason": f"{type(exc).__name__}: {exc}"}
    totals = [total]
    walls = [float(traj.diagnostics["wall_time_s"])]
    while len(totals) < repeats and sum(totals) < budget_s:
        traj, total = _run(kwargs, method, opts)
        totals.append(total)
        walls.append(float(traj.diagnostics["wall_time_s"]))
    d = traj.diagnostics
    return {
        "status": "ok",
        "traj": traj,
        "best_ms": min(walls) * 1e3,
        "median_ms": statistics.median(walls) * 1e3,
        "total_best_ms": min(totals) * 1e3,
        "runs": len(walls),
        "n_steps": int(d.get("n_steps", 0)),
        "n_fev": int(d.get("n_fev", 0)),
        "pv_T": float(d["percent_variation_T"]),
        "pv_h": float(d["percent_variation_h"]),
        "h_N_drift": float(d["h_N_drift"]),
        "norm_err": float(d["max_quat_norm_error"]),
    }


_COMPILE_SNIPPET = """
import time
import numpy as np
t0 = time.perf_counter()
from attitude_lab.propagation.methods.base import Problem, time_grid
from attitude_lab.propagation.methods import rk45
t1 = time.perf_counter()
p = Problem(time_grid(duration=1.0, step=0.5), np.array([0.0, 0.0, 0.0, 1.0]),
            np.array([0.1, 0.2, 0.3]), np.diag([1.0, 2.0, 2.5]))
rk45.run(p)
t2 = time.perf_counter()
print(t1 - t0, t2 - t1)
"""


def compile_times() -> dict[str, float]:
    """First-call time of ``rk45.run`` in fresh interpreters: empty cache, then filled cache."""
    out: dict[str, float] = {}
    with tempfile.TemporaryDirectory(prefix="rk45-numba-cache-") as cache:
        env = dict(os.environ, NUMBA_CACHE_DIR=cache)
        for label in ("cold", "cached"):
            res = subprocess.run(
                [sys.executable, "-c", _COMPILE_SNIPPET],
                capture_output=True,
                text=True,
                env=env,
                cwd=ROOT,
                check=True,
            )
            imp, call = (float(x) for x in res.stdout.split())
            out[f"import_s_{label}"] = imp
            out[f"first_call_s_{label}"] = call
    return out


def _fmt(x: float | None, spec: str) -> str:
    return "-" if x is None else format(x, spec)


def print_table(rows: list[dict[str, Any]]) -> None:
    head = (
        f"{'scenario':<13} {'method':<11} {'runs':>4} {'best ms':>9} {'median ms':>9} "
        f"{'total ms':>9} {'x scipy':>8} {'steps':>7} {'fev':>7} {'pv T %':>9} {'pv |h| %':>9} "
        f"{'h_N drift':>9} {'|q|-1':>8} {'att err rad':>11} {'t/rk45':>7} {'us/smp':>7}"
    )
    print(head)
    print("-" * len(head))
    for r in rows:
        if r["status"] != "ok":
            print(f"{r['scenario']:<13} {r['method']:<11} {r['status']:>4}  {r['reason']}")
            continue
        print(
            f"{r['scenario']:<13} {r['method']:<11} {r['runs']:>4d} {r['best_ms']:>9.2f} "
            f"{r['median_ms']:>9.2f} {r['total_best_ms']:>9.2f} {_fmt(r['speedup'], '>8.0f')} "
            f"{r['n_steps']:>7d} {r['n_fev']:>7d} {r['pv_T']:>9.2e} {r['pv_h']:>9.2e} "
            f"{r['h_N_drift']:>9.1e} {r['norm_err']:>8.0e} {_fmt(r['att_err'], '>11.2e')} "
            f"{_fmt(r['x_rk45'], '>7.2f')} {_fmt(r['us_per_sample'], '>7.2f')}"
        )


def peers(duration: float, tol: dict[str, float], repeats: int) -> None:
    """rk45 and dop853 against scipy's solve_ivp RK45/DOP853/LSODA and numbalsoda, same run.

    Torque-free seed case (Vincenzi sec. 3), the same rtol/atol for every solver, samples every
    0.1 s; attitude error against ``"exact"``. scipy's solvers get the lean numpy right-hand
    side :func:`propagation.core.dynamics.fast_state_rhs` (scipy steps in Python whatever the RHS);
    numbalsoda gets the same equations as a numba ``cfunc`` (skipped with a message when the
    package is not installed).
    """
    from attitude_lab.propagation.core.dynamics import fast_state_rhs
    from scipy.integrate import solve_ivp

    kwargs = scenarios(duration, 0.1)["torque-free"]
    inertia = np.asarray(SEED_INERTIA)
    q0 = np.asarray(SEED_Q0) / np.linalg.norm(SEED_Q0)
    y0 = np.concatenate([q0, SEED_OMEGA0])
    exact = propagate(method="exact", **kwargs)
    t = exact.t
    rows: list[tuple[str, float, float, str]] = []

    def best(fn: Any, n: int) -> tuple[float, Any]:
        out, wall = None, np.inf
        for _ in range(n):
            start = time.perf_counter()
            out = fn()
            wall = min(wall, time.perf_counter() - start)
        return wall, out

    for method in ("rk45", "dop853"):
        propagate(method=method, **kwargs, **tol)  # warm-up (numba cache)
        wall, traj = best(lambda m=method: propagate(method=m, **kwargs, **tol), repeats)
        err = float(np.max(rotation_angle_between(traj.q, exact.q)))
        rows.append((f"propagate({method!r})", wall, err, f"{traj.diagnostics['n_steps']} steps"))
    fun = fast_state_rhs(inertia, None)
    for name in ("RK45", "DOP853", "LSODA"):
        opts = dict(method=name, t_eval=t, **tol)
        if name == "LSODA":
            opts["atol"] = max(tol["atol"], 1e-14)  # LSODA refuses a tighter atol * rtol mix
        wall, sol = best(lambda o=opts: solve_ivp(fun, (t[0], t[-1]), y0, **o), 1)
        q = sol.y[:4].T / np.linalg.norm(sol.y[:4].T, axis=1, keepdims=True)
        err = float(np.max(rotation_angle_between(q, exact.q)))
        rows.append((f"solve_ivp {name}", wall, err, f"{sol.nfev} fev"))
    try:
        import numbalsoda  # noqa: F401
    except ImportError:
        print("# numbalsoda not installed: its DOP853/LSODA rows are skipped")
    else:
        rows.extend(_numbalsoda_rows(inertia, y0, t, exact.q, tol, repeats, best))
    base = rows[0][1]
    print(
        f"\n# peers: torque-free seed case, {duration:g} s, {t.shape[0]} samples, rtol "
        f"{tol['rtol']:g}, atol {tol['atol']:g}; time ratio to propagate('rk45') in this run"
    )
    print(f"{'solver':<22} {'ms':>10} {'x rk45':>8} {'att err [rad]':>14}  work")
    for name, wall, err, work in rows:
        print(f"{name:<22} {wall * 1e3:10.2f} {wall / base:8.2f} {err:14.2e}  {work}")


def _numbalsoda_rows(inertia, y0, t, q_exact, tol, repeats, best):  # pragma: no cover - optional
    import numbalsoda
    from numba import cfunc

    inv = np.linalg.inv(inertia)
    j = inertia.ravel().copy()
    ji = inv.ravel().copy()

    @cfunc(numbalsoda.lsoda_sig)
    def rhs(_t, y, dy, _p):  # the 7-state equations of propagation.methods.rk45.rigid_rhs
        qx, qy, qz, qw, wx, wy, wz = y[0], y[1], y[2], y[3], y[4], y[5], y[6]
        dy[0] = 0.5 * (qw * wx + qy * wz - qz * wy)
        dy[1] = 0.5 * (qw * wy + qz * wx - qx * wz)
        dy[2] = 0.5 * (qw * wz + qx * wy - qy * wx)
        dy[3] = -0.5 * (qx * wx + qy * wy + qz * wz)
        hx = j[0] * wx + j[1] * wy + j[2] * wz
        hy = j[3] * wx + j[4] * wy + j[5] * wz
        hz = j[6] * wx + j[7] * wy + j[8] * wz
        rx, ry, rz = -(wy * hz - wz * hy), -(wz * hx - wx * hz), -(wx * hy - wy * hx)
        dy[4] = ji[0] * rx + ji[1] * ry + ji[2] * rz
        dy[5] = ji[3] * rx + ji[4] * ry + ji[5] * rz
        dy[6] = ji[6] * rx + ji[7] * ry + ji[8] * rz

    rows = []
    for name, solver in (("dop853", numbalsoda.dop853), ("lsoda", numbalsoda.lsoda)):
        call = lambda s=solver: s(rhs.address, y0, t, rtol=tol["rtol"], atol=tol["atol"])  # noqa: E731
        call()
        wall, (usol, ok) = best(call, repeats)
        q = usol[:, :4] / np.linalg.norm(usol[:, :4], axis=1, keepdims=True)
        err = float(np.max(rotation_angle_between(q, q_exact)))
        rows.append((f"numbalsoda {name}", wall, err, "ok" if ok else "FAILED"))
    return rows


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="100 s runs, fewer repeats")
    parser.add_argument("--repeats", type=int, default=None, help="timed repeats per method")
    parser.add_argument(
        "--methods", default=",".join(METHODS), help="comma-separated methods (default: all)"
    )
    parser.add_argument("--rtol", type=float, default=None, help="rtol (default: rk45's)")
    parser.add_argument("--atol", type=float, default=None, help="atol (default: rk45's)")
    parser.add_argument("--no-compile", action="store_true", help="skip the JIT compile timing")
    parser.add_argument("--json", type=Path, default=None, help="also write results as JSON")
    parser.add_argument("--peers-only", action="store_true", help="only the peer comparison")
    args = parser.parse_args(argv)
    print_load()

    from attitude_lab.propagation.methods.rk45 import DEFAULT_ATOL, DEFAULT_RTOL

    duration = 100.0 if args.quick else 1000.0
    repeats = args.repeats if args.repeats is not None else (3 if args.quick else 7)
    tol = {
        "rtol": args.rtol if args.rtol is not None else DEFAULT_RTOL,
        "atol": args.atol if args.atol is not None else DEFAULT_ATOL,
    }
    if args.peers_only:
        peers(duration, tol, repeats)
        return 0
    methods = [m.strip() for m in args.methods.split(",") if m.strip()]
    unknown = [m for m in methods if m not in METHODS]
    if unknown:
        parser.error(f"unknown method(s) {unknown}; choose from {list(METHODS)}")
    if BASELINE not in methods:
        methods.append(BASELINE)

    print(
        f"# {duration:g} s every 0.1 s, rtol={tol['rtol']:g} atol={tol['atol']:g} "
        f"(rk45/scipy-rk45), python {sys.version.split()[0]}, "
        f"OPENBLAS_CORETYPE={os.environ.get('OPENBLAS_CORETYPE', '-')}"
    )
    compile_info: dict[str, float] = {}
    if not args.no_compile and "rk45" in methods:
        compile_info = compile_times()
        print(
            "# rk45 first call in a fresh interpreter: "
            f"{compile_info['first_call_s_cold']:.2f} s with an empty numba cache (compile), "
            f"{compile_info['first_call_s_cached']:.3f} s with the cache filled "
            f"(import of propagation.methods.rk45: {compile_info['import_s_cached']:.2f} s)"
        )

    rows: list[dict[str, Any]] = []
    for scen, kwargs in scenarios(duration, 0.1).items():
        results = {m: time_method(kwargs, m, tol, repeats, budget_s=2.0) for m in methods}
        base = results[BASELINE]
        fast = results.get("rk45", {"status": "n/a"})
        t = np.asarray(next(r["traj"].t for r in results.values() if r["status"] == "ok"))
        q_ref, ref_name = reference_attitude(scen, kwargs, t)
        for m in methods:
            r = dict(results[m], scenario=scen, method=m)
            if r["status"] == "ok":
                r["speedup"] = base["best_ms"] / r["best_ms"] if base["status"] == "ok" else None
                r["x_rk45"] = r["best_ms"] / fast["best_ms"] if fast["status"] == "ok" else None
                r["us_per_sample"] = r["best_ms"] * 1e3 / t.shape[0]
                traj = r.pop("traj")
                r["att_err"] = float(np.max(rotation_angle_between(traj.q, q_ref)))
                r["reference"] = ref_name
            rows.append(r)
    print_table(rows)
    print(
        "# x scipy = best ms of scipy-rk45 (solve_ivp RK45, numpy RHS) / best ms of the method; "
        "t/rk45 = best ms of the method / best ms of rk45 (both in this run); us/smp = best "
        "microseconds per output sample; pv = Vincenzi's percent variation (Vincenzi: T 1.72e-8 %, "
        "|h| 6.74e-9 %); att err = max attitude error [rad] vs the reference: "
        + "; ".join(f"{k}: {v}" for k, v in REFERENCES.items())
    )

    peers(duration, tol, repeats)

    if args.json is not None:
        payload = {
            "duration_s": duration,
            "step_s": 0.1,
            "tolerances": tol,
            "compile": compile_info,
            "rows": rows,
        }
        atomic_write(args.json, lambda fh: json.dump(payload, fh, indent=2))
        print(f"# wrote {args.json}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

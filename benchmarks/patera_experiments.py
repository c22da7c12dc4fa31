"""Patera's numerical experiments (Sections 6 and 7): Figs. 5 and 6, and timings.

Run: ``.venv/bin/python benchmarks/patera_experiments.py [--outdir DIR] [--quick] [--verify]``.

* Section 6, Table 1 (Fig. 5): an axis at angle Theta slewing about a fixed rate axis, rate
  ``omega = w0 + w1 t`` (eq. 73). Exact slewing transformation eq. 77 (the slewing method)
  against the product of increments eq. 76 of the normal rate ``omega_N`` (eq. 72), read in
  Section 2's inertial-to-body reference (``propagation.methods.slewing``, "Frames and signs").
* Section 7, Table 2 (Fig. 6): the axisymmetric vehicle with time-varying rate magnitude
  (eq. 79), 40 s: the analytic eq. 37 against the standard product of increments,
  eqs. 81-82.

For each case and integration frequency (default 1e3, 1e4, 1e5 Hz; ``--quick``: 1e3, 1e4) the
difference is measured as the rotation angle between the two attitudes
(``rotation_angle_between``, the magnitude of the Euler rotation vector of the difference, as
the paper does) at ``--samples`` output times, plotted on a log axis in the manner of the
paper's figures (one panel per case, one curve per frequency) and tabulated (final error per
case and frequency, text and JSON). The standard method samples the rate at the start of each
step; the table adds the step-midpoint variant at the lowest frequency for comparison.

Checks printed (not asserted): eq. 77's two forms and eqs. 37/38/Pivot agree to round-off;
``--verify`` also integrates every Table 2 case over the full 40 s with scipy's DOP853 at
rtol 1e-13 (about half a minute) and prints the analytic result's distance from it.

Timing: the slewing closed form per output sample against the compiled ``"rk45"`` method (its
default tolerances) on the torque-free axisymmetric body of Table 2 case 1 (40 s, 4001
samples, 2400 rad of rotation), measured in this process (best of 3 after a warm-up), with the
ratio. (``"scipy-rk45"`` is left out: at rtol 1e-12 it needs minutes for this problem.)

Every file is written atomically (``propagation.io``). Runs in well under a minute on 2 cores.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
from _common import ROOT, print_load  # the checkout first on sys.path
from attitude_lab.propagation import propagate
from attitude_lab.propagation.core.quaternion import rotation_angle_between
from attitude_lab.propagation.io import atomic_path, atomic_write
from attitude_lab.propagation.methods.slewing import BODY_TO_INERTIAL, INERTIAL_TO_BODY
from attitude_lab.propagation.methods.standard import increment_product
from attitude_lab.propagation.scenarios import rate_profiles as rp
from oracles import patera_table2_rhs
from scipy.integrate import solve_ivp


def _table1(freqs: list[float], samples: int) -> list[dict[str, Any]]:
    rows = []
    for case in sorted(rp.PATERA_TABLE1):
        duration, prof = rp.table1_profile(case)
        t = np.linspace(0.0, duration, samples + 1)
        exact = prof.exact_quaternion(t, form="77c")
        forms = float(np.max(rotation_angle_between(exact, prof.exact_quaternion(t, form="77b"))))
        row: dict[str, Any] = {"case": case, "params": rp.PATERA_TABLE1[case], "t": t}
        row["eq77_forms_max_diff_rad"] = forms
        row["errors"], row["seconds"] = {}, {}
        for f in freqs:
            start = time.perf_counter()
            q = increment_product(prof.omega_N, t=t, frequency_hz=f, reference=INERTIAL_TO_BODY)
            row["seconds"][f] = time.perf_counter() - start
            row["errors"][f] = rotation_angle_between(q, exact)
        q = increment_product(
            prof.omega_N, t=t, frequency_hz=freqs[0], reference=INERTIAL_TO_BODY, sample="midpoint"
        )
        row["midpoint_final_error_rad"] = float(rotation_angle_between(q, exact)[-1])
        rows.append(row)
    return rows


def _table2(freqs: list[float], samples: int) -> list[dict[str, Any]]:
    rows = []
    for case in sorted(rp.PATERA_TABLE2):
        prof = rp.table2_profile(case)
        t = np.linspace(0.0, rp.TABLE2_DURATION, samples + 1)
        exact = prof.exact_quaternion(t, form="37")
        forms = max(
            float(np.max(rotation_angle_between(exact, prof.exact_quaternion(t, form=form))))
            for form in ("38", "pivot", "47")
        )
        row: dict[str, Any] = {"case": case, "params": rp.PATERA_TABLE2[case], "t": t}
        row["eq37_38_pivot_max_diff_rad"] = forms
        row["errors"], row["seconds"] = {}, {}
        for f in freqs:
            start = time.perf_counter()
            q = increment_product(prof.omega_B, t=t, frequency_hz=f, reference=BODY_TO_INERTIAL)
            row["seconds"][f] = time.perf_counter() - start
            row["errors"][f] = rotation_angle_between(q, exact)
        q = increment_product(prof.omega_B, t=t, frequency_hz=freqs[0], sample="midpoint")
        row["midpoint_final_error_rad"] = float(rotation_angle_between(q, exact)[-1])
        rows.append(row)
    return rows


def _verify_table2(samples: int) -> dict[int, float]:
    """Full-length DOP853 (rtol 1e-13) check of the analytic eq. 37 for every Table 2 case."""
    out = {}
    for case in sorted(rp.PATERA_TABLE2):
        theta, w0, w1, w2, w3, i_t, i_s = rp.PATERA_TABLE2[case]
        rhs = patera_table2_rhs(math.radians(theta), (w0, w1, w2, w3), i_t, i_s)
        t = np.linspace(0.0, rp.TABLE2_DURATION, samples + 1)
        sol = solve_ivp(
            rhs,
            (0.0, t[-1]),
            [0.0, 0.0, 0.0, 1.0],
            method="DOP853",
            rtol=1e-13,
            atol=1e-14,
            t_eval=t,
        )
        exact = rp.table2_profile(case).exact_quaternion(t)
        out[case] = float(np.max(rotation_angle_between(exact, sol.y.T)))
    return out


def _timings() -> dict[str, Any]:
    """Slewing closed form vs rk45 per output sample (Table 2 case 1 as a torque-free body)."""
    prof = rp.table2_profile(1)
    inertia = np.diag([prof.I_T, prof.I_T, prof.I_S])
    omega0 = prof.omega_B(0.0)[0]
    t = np.linspace(0.0, rp.TABLE2_DURATION, 4001)
    reference = prof.exact_quaternion(t)
    out: dict[str, Any] = {"problem": "Table 2 case 1 torque-free, 40 s, 4001 samples"}
    for method in ("slewing", "rk45"):
        try:
            propagate(inertia_B=inertia, omega0_B=omega0, t=t[:11], method=method)  # warm-up
            best, traj = math.inf, None
            for _ in range(3):
                traj = propagate(inertia_B=inertia, omega0_B=omega0, t=t, method=method)
                best = min(best, traj.diagnostics["wall_time_s"])
        except ValueError as exc:  # method not in this build
            out[method] = {"error": str(exc)}
            continue
        out[method] = {
            "seconds": best,
            "us_per_sample": best / t.shape[0] * 1e6,
            "max_error_rad": float(np.max(rotation_angle_between(traj.q, reference))),
            "n_steps": traj.diagnostics["n_steps"],
        }
    base = out.get("rk45", {}).get("seconds")
    for method in ("slewing", "rk45"):
        if base and "seconds" in out[method]:
            out[method]["ratio_to_rk45"] = out[method]["seconds"] / base
    return out


def _plot(rows: list[dict[str, Any]], freqs: list[float], path: Path, title: str, label) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(2, 3, figsize=(13, 7.5), constrained_layout=True)
    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for ax, row in zip(axes.flat, rows, strict=False):
        t = row["t"]
        for i, f in enumerate(freqs):
            err = np.maximum(row["errors"][f][1:], 1e-17)
            ax.semilogy(t[1:], err, color=colors[i % len(colors)], label=f"{f:g} Hz")
        ax.set_title(label(row), fontsize=10)
        ax.set_xlabel("time [s]")
        ax.set_ylabel("difference, rotation angle [rad]")
        ax.grid(True, which="both", alpha=0.3)
        ax.set_ylim(bottom=max(1e-16, ax.get_ylim()[0]))
    legend_ax = axes.flat[len(rows)]
    legend_ax.axis("off")
    handles, labels = axes.flat[0].get_legend_handles_labels()
    legend_ax.legend(handles, labels, title="integration frequency", loc="center")
    fig.suptitle(title, fontsize=12)
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png", dpi=100)
    plt.close(fig)


def _text_table(t1, t2, freqs, timings, verify) -> str:
    lines = ["Patera: final difference [rad] between the slewing method and the"]
    lines.append("standard product of increments (rates sampled at step start), per frequency.")
    head = "case  " + "".join(f"{f:>12g} Hz" for f in freqs) + "   midpoint@" + f"{freqs[0]:g}"
    for name, rows, key in (
        ("Table 1 (Fig. 5, eq. 77 vs eq. 76)", t1, "eq77_forms_max_diff_rad"),
        ("Table 2 (Fig. 6, eq. 37 vs eqs. 81-82, 40 s)", t2, "eq37_38_pivot_max_diff_rad"),
    ):
        lines += ["", name, head]
        for row in rows:
            cells = "".join(f"{row['errors'][f][-1]:>15.3e}" for f in freqs)
            lines.append(f"{row['case']:>4}  {cells}   {row['midpoint_final_error_rad']:.3e}")
        worst = max(row[key] for row in rows)
        lines.append(f"  closed forms agree to {worst:.2e} rad (round-off), all cases")
        secs = sum(sum(row["seconds"].values()) for row in rows)
        n_inc = sum(float(row["t"][-1]) * sum(freqs) for row in rows)
        lines.append(
            f"  standard method: {n_inc:.3g} increments in {secs:.1f} s "
            f"({secs / n_inc * 1e9:.0f} ns/increment)"
        )
    if verify:
        lines += ["", "Table 2, eq. 37 vs DOP853 rtol 1e-13 over 40 s (max over time) [rad]:"]
        lines += [f"{case:>4}  {err:.3e}" for case, err in verify.items()]
    lines += ["", f"Timing per output sample ({timings['problem']}):"]
    for method in ("slewing", "rk45"):
        m = timings.get(method, {})
        if "seconds" not in m:
            lines.append(f"  {method:<11} n/a ({m.get('error', 'not run')})")
            continue
        ratio = m.get("ratio_to_rk45")
        ratio_s = f", {ratio:.3g} x rk45" if ratio is not None else ""
        lines.append(
            f"  {method:<11} {m['us_per_sample']:9.3f} us/sample{ratio_s}, "
            f"max error {m['max_error_rad']:.2e} rad"
        )
    return "\n".join(lines) + "\n"


def _jsonable(rows: list[dict[str, Any]], freqs: list[float]) -> list[dict[str, Any]]:
    out = []
    for row in rows:
        item = {k: v for k, v in row.items() if k not in ("t", "errors", "seconds")}
        item["params"] = list(row["params"])
        item["final_error_rad"] = {f"{f:g}": float(row["errors"][f][-1]) for f in freqs}
        item["max_error_rad"] = {f"{f:g}": float(np.max(row["errors"][f])) for f in freqs}
        item["seconds"] = {f"{f:g}": row["seconds"][f] for f in freqs}
        out.append(item)
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--outdir", type=Path, default=ROOT / "benchmarks" / "out")
    parser.add_argument("--frequencies", type=float, nargs="+", default=None)
    parser.add_argument("--samples", type=int, default=400, help="output times per case")
    parser.add_argument("--quick", action="store_true", help="frequencies 1e3 and 1e4 only")
    parser.add_argument("--verify", action="store_true", help="DOP853 check of Table 2, 40 s")
    args = parser.parse_args(argv)
    print_load()
    freqs = args.frequencies or ([1e3, 1e4] if args.quick else [1e3, 1e4, 1e5])
    freqs = sorted(freqs)
    args.outdir.mkdir(parents=True, exist_ok=True)
    start = time.perf_counter()
    t1 = _table1(freqs, args.samples)
    t2 = _table2(freqs, args.samples)
    verify = _verify_table2(args.samples) if args.verify else None
    timings = _timings()
    fig5 = args.outdir / "patera_fig5_table1.png"
    fig6 = args.outdir / "patera_fig6_table2.png"
    _plot(
        t1,
        freqs,
        fig5,
        "Fig. 5 (Table 1): slewing transformation eq. 77 vs product of increments eq. 76",
        lambda r: "Case {}: T {:g} s, Theta {:g} deg, w0 {:g}, w1 {:g}".format(
            r["case"], *r["params"]
        ),
    )
    _plot(
        t2,
        freqs,
        fig6,
        "Fig. 6 (Table 2): axisymmetric vehicle, analytic eq. 37 vs standard eqs. 81-82",
        lambda r: "Case {}: theta {:g}, w {:g}+{:g}t+{:g}sin({:g}t), I_T {:g}, I_S {:g}".format(
            r["case"], *r["params"]
        ),
    )
    text = _text_table(t1, t2, freqs, timings, verify)
    total = time.perf_counter() - start
    text += f"\nPNG: {fig5}\n     {fig6}\ntotal run time {total:.1f} s\n"
    report = {
        "frequencies_hz": freqs,
        "samples": args.samples,
        "sampling": "rates at the start of each step (midpoint variant at the lowest frequency)",
        "table1": _jsonable(t1, freqs),
        "table2": _jsonable(t2, freqs),
        "table2_dop853_verify_rad": verify,
        "timings": timings,
        "png": [str(fig5), str(fig6)],
        "total_seconds": total,
    }
    atomic_write(args.outdir / "patera_experiments.txt", lambda fh: fh.write(text))
    atomic_write(
        args.outdir / "patera_experiments.json", lambda fh: json.dump(report, fh, indent=2)
    )
    sys.stdout.write(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

"""How close ``propagate(method="rk45")`` runs to a plain C Dormand-Prince 5(4), same run.

Run: ``.venv/bin/python benchmarks/bench_c_limit.py [--repeats N]``.

The C reference (``benchmarks/c/dopri5_rigid.c``) implements the same algorithm as the numba
kernel (scipy's RK45 step control, initial step and quartic dense output) for the same 7-state
problem. It is built with the system C compiler (``cc``/``gcc``/``clang``) into temporary
shared libraries and called through ``ctypes`` in this process, so the ratios below compare
like with like on a shared, noisy machine. Two builds:

* ``-O3 -march=native``: the reference of the ratios, the fastest code this CPU runs; where
  the CPU has fused multiply-add (``__FMA__`` defined by the compiler), the compiler contracts
  ``a * b + c`` into FMA instructions, which numba's LLVM does not do by default;
* ``-O3 -march=native -ffp-contract=off``: the same without that contraction, to show how much
  of the gap is FMA (printed beside the first, with the ratio to it).

The output says whether the native build uses FMA. Without a compiler the C rows are skipped
with a message.

Case: Vincenzi's torque-free case (full inertia tensor, 1000 s, 10 001 samples,
rtol = atol = 1e-12). Printed: best-of-N wall times of the C kernel, the numba kernel alone
and the whole ``propagate`` call, their ratios to C, the step counts (which must agree) and
the largest state difference. Then the per-sample cost of ``propagate`` at 1e4, 1e5 and 1e6
samples (same duration, finer output), and the peak traced memory at 1e6 samples against the
arrays the trajectory holds.
"""

from __future__ import annotations

import argparse
import ctypes
import shutil
import subprocess
import sys
import tempfile
import time
import tracemalloc
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
for _folder in (ROOT / "tests", ROOT):  # run as a script from a checkout (tests: the oracles)
    if str(_folder) not in sys.path:
        sys.path.insert(0, str(_folder))

from _common import print_load  # noqa: E402  (this folder: the load line)
from attitude_lab.propagation import propagate  # noqa: E402
from attitude_lab.propagation.methods import rk45 as rk45_module  # noqa: E402
from oracles import SEED_INERTIA, SEED_OMEGA0, SEED_Q0  # noqa: E402

INERTIA, OMEGA0 = SEED_INERTIA, SEED_OMEGA0  # Vincenzi sec. 3 (tests/oracles.py)
Q0 = SEED_Q0 / np.linalg.norm(SEED_Q0)
TOL = 1e-12
DURATION = 1000.0


def best_of(fn, repeats: int) -> float:
    """Smallest wall time of ``repeats`` calls [s] (the least disturbed one on a busy box)."""
    best = np.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


#: The C builds compared: name -> extra compiler flags. The first is the ratios' reference.
C_BUILDS: dict[str, list[str]] = {
    "-O3 -march=native": ["-O3", "-march=native"],
    "-O3 -march=native -ffp-contract=off": ["-O3", "-march=native", "-ffp-contract=off"],
}


def c_compiler() -> str | None:
    return shutil.which("cc") or shutil.which("gcc") or shutil.which("clang")


def native_fma(cc: str) -> bool:
    """Whether ``-march=native`` enables fused multiply-add on this CPU (``__FMA__`` defined)."""
    res = subprocess.run(
        [cc, "-march=native", "-dM", "-E", "-x", "c", "-"],
        input="",
        capture_output=True,
        text=True,
        check=False,
    )
    return "__FMA__" in res.stdout


def build_c(tmp: Path, cc: str, name: str, flags: list[str]) -> ctypes.CDLL | None:
    lib = tmp / f"libdopri5_rigid_{len(list(tmp.iterdir()))}.so"
    src = ROOT / "benchmarks" / "c" / "dopri5_rigid.c"
    cmd = [cc, *flags, "-shared", "-fPIC", "-o", str(lib), str(src), "-lm"]
    res = subprocess.run(cmd, capture_output=True, text=True, check=False)
    if res.returncode != 0:
        print(f"C build {name!r} skipped: {' '.join(cmd)} failed:\n{res.stderr}")
        return None
    dll = ctypes.CDLL(str(lib))
    dbl = ctypes.POINTER(ctypes.c_double)
    dll.dopri5_rigid.restype = ctypes.c_int
    dll.dopri5_rigid.argtypes = [
        dbl,
        ctypes.c_long,
        dbl,
        dbl,
        dbl,
        dbl,
        ctypes.c_double,
        ctypes.c_double,
        dbl,
        ctypes.POINTER(ctypes.c_long),
    ]
    return dll


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=30)
    args = parser.parse_args()
    print_load()

    t = np.linspace(0.0, DURATION, 10_001)
    y0 = np.concatenate([Q0, OMEGA0])
    inv = np.ascontiguousarray(np.linalg.inv(INERTIA))
    torque = np.zeros(3)

    def run_propagate(t_grid: np.ndarray = t):
        return propagate(
            inertia_B=INERTIA, omega0_B=OMEGA0, q0=Q0, t=t_grid, method="rk45", rtol=TOL, atol=TOL
        )

    traj = run_propagate()  # warm-up: numba cache load / compile
    q_nb = np.empty((t.shape[0], 4))
    w_nb = np.empty((t.shape[0], 3))
    big = np.iinfo(np.int64).max

    def run_numba_kernel() -> tuple:
        # The kernel as propagate() calls it (writing into the trajectory's q and omega
        # arrays), in one uninterrupted chunk.
        y, y_new, f, k, q_dense, fstate, istate = rk45_module._kernel_state(y0)
        status = rk45_module._dopri45_chunk(
            t, INERTIA, inv, torque, 0.0, TOL, TOL, np.inf, 0.0,
            y, y_new, f, k, q_dense, fstate, istate, big, big, q_nb, w_nb,
        )  # fmt: skip
        return status, int(istate[0])

    counters_nb = run_numba_kernel()
    out_nb = np.concatenate([q_nb, w_nb], axis=1)
    t_kernel = best_of(run_numba_kernel, args.repeats)
    t_prop = best_of(run_propagate, args.repeats)
    print(f"case: torque-free, {DURATION:.0f} s, {t.shape[0]} samples, rtol = atol = {TOL:g}")
    print(f"numba kernel alone  : {t_kernel * 1e3:8.3f} ms, {counters_nb[1]} steps")
    print(
        f"propagate('rk45')   : {t_prop * 1e3:8.3f} ms, {traj.diagnostics['n_steps']} steps "
        f"(post-processing {(t_prop - t_kernel) * 1e3:.3f} ms)"
    )

    cc = c_compiler()
    if cc is None:
        print("C reference skipped: no C compiler (cc, gcc or clang) on PATH")
    else:
        fma = native_fma(cc)
        print(
            f"C compiler: {cc}; -march=native on this CPU "
            + (
                "has FMA (__FMA__ defined): the native build may fuse a * b + c"
                if fma
                else "has no FMA (__FMA__ not defined): both builds compute alike"
            )
        )
        t_cs: dict[str, float] = {}
        with tempfile.TemporaryDirectory() as tmp:
            for name, flags in C_BUILDS.items():
                dll = build_c(Path(tmp), cc, name, flags)
                if dll is None:
                    continue
                out_c = np.empty((t.shape[0], 7))
                counters = (ctypes.c_long * 3)()
                dbl = ctypes.POINTER(ctypes.c_double)
                args_c = (
                    t.ctypes.data_as(dbl),
                    t.shape[0],
                    y0.ctypes.data_as(dbl),
                    np.ascontiguousarray(INERTIA).ctypes.data_as(dbl),
                    inv.ctypes.data_as(dbl),
                    torque.ctypes.data_as(dbl),
                    TOL,
                    TOL,
                    out_c.ctypes.data_as(dbl),
                    counters,
                )

                def run_c(dll=dll, args_c=args_c) -> int:
                    return dll.dopri5_rigid(*args_c)

                status = run_c()
                t_c = best_of(run_c, args.repeats)
                t_cs[name] = t_c
                diff = float(np.max(np.abs(out_c - out_nb)))
                print(
                    f"C kernel ({name}): {t_c * 1e3:8.3f} ms, {counters[0]} steps, status "
                    f"{status}, {t_c / counters[0] * 1e9:.0f} ns/step, "
                    f"max |C - numba| state difference {diff:.2e}"
                )
        if t_cs:
            ref_name = next(iter(C_BUILDS))
            for name, t_c in t_cs.items():
                tag = "reference" if name == ref_name else "without FMA contraction"
                print(
                    f"ratio numba kernel / C ({name}, {tag}): {t_kernel / t_c:6.2f}x"
                    + ("   (target <= 1.15x)" if name == ref_name else "")
                )
                print(
                    f"ratio propagate / C    ({name}, {tag}): {t_prop / t_c:6.2f}x"
                    + ("   (target <= 1.3x)" if name == ref_name else "")
                )
            if len(t_cs) == 2:
                a, b = (t_cs[n] for n in C_BUILDS)
                print(f"ratio C without / with FMA contraction: {b / a:6.2f}x")

    print("\nper-sample cost of propagate('rk45') (1000 s, finer output):")
    per_sample = {}
    for n in (10_001, 100_001, 1_000_001):
        grid = np.linspace(0.0, DURATION, n)
        reps = max(3, args.repeats // (n // 10_001))
        wall = best_of(lambda grid=grid: run_propagate(grid), reps)
        per_sample[n] = wall / n
        print(
            f"  {n:>9d} samples: {wall * 1e3:9.2f} ms, {wall / n * 1e9:7.1f} ns/sample, "
            f"ratio to 1e4: {per_sample[n] / per_sample[10_001]:.2f}x (target <= 1.2x at 1e6)"
        )

    grid = np.linspace(0.0, DURATION, 1_000_001)
    tracemalloc.start()
    big = run_propagate(grid)
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    held = sum(getattr(big, name).nbytes for name in ("t", "q", "omega_B") if hasattr(big, name))
    print(
        f"\npeak traced memory at 1e6 samples: {peak / 2**20:.1f} MiB; arrays t, q, omega_B "
        f"held: {held / 2**20:.1f} MiB; ratio {peak / held:.2f}x (target <= 1.5x)"
    )


if __name__ == "__main__":
    main()

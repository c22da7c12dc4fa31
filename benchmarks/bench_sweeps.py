"""Throughput, per-task overhead and client memory of ``sweeps`` (issues 11, 22), in one run.

Run: ``.venv/bin/python benchmarks/bench_sweeps.py [--runs 200] [--memory-runs 10000]``
(about 2 minutes on 2 cores; ``--quick`` uses 60 runs and a 2000-run memory sweep).

0. The seed dispersion example (``examples/sweeps/seed_dispersion.toml``, default metrics; 500
   runs, 60 with ``--quick``): runs per second per core (CPU time of this process, and wall
   time) of a serial loop of propagate() + metrics (``scenario_metrics`` per run) and of one
   ``run_batch`` call (the batch kernel ``propagate_problems`` and the fused
   ``array_metrics``), with their ratio; the propagation alone, ``propagate()`` per body
   against ``propagate_problems`` (one and ``cores`` threads); the CPU cost per run of the
   propagation, the reference and each metric group; the same plan through local Dask
   clusters of 1 and ``cores`` worker threads (default batch size), and the overhead of the
   one-worker cluster over ``run_batch``. ``--only-dispersion`` stops after it.
1. Throughput in runs per second per core for the seed scenario (Vincenzi sec. 3 torque-free
   case, 1000 s at 0.1 s, ``rk45``), each run reduced to every metric of
   ``propagation.analysis.metrics`` (so each run also evaluates the closed-form reference for the
   attitude error): serial in this process (``sweeps.runner.run_batch`` on all runs, one
   core), a local cluster of worker threads (one process, one thread per core) and a local
   cluster of worker processes (one per core), with the ratio of each to serial. The cluster
   is started (and each worker warmed with one run, which absorbs numba's cache load) before timing;
   its start-up is printed separately, and the median wall time of one run measured inside
   the workers (it grows when the cores are shared: compare it with the serial one).
2. Overhead per task: a stream of do-nothing tasks through the same cluster, seconds per task
   per worker, and its ratio to one seed run and to a default-size batch.
3. Client memory of a 10 000-run sweep: the client's resident set size (RSS, ``psutil``,
   which ``distributed`` depends on) sampled after each partition; with a short run per
   sample (the ``dzhanibekov`` body for 2 s, only the cheap metrics) so the sweep takes a
   minute. Printed: RSS after 10 %, 50 % and 100 % of the runs, the growth per 1000 runs
   between 10 % and 100 %, and the size of the results table read back; then the same sweep
   again in this process with Dask's default message logs (1000 sent messages per comm
   instead of ``sweeps.runner.MESSAGE_LOG_LENGTH``: each holds a batch's task, which is what
   the client's growth was) and the ratio of the two growths.
"""

from __future__ import annotations

import argparse
import os
import shutil
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:  # run as a script from a checkout
    sys.path.insert(0, str(ROOT))

import attitude_lab.propagation.analysis.metrics as metrics_module  # noqa: E402
import numpy as np  # noqa: E402
import psutil  # noqa: E402
from _common import print_load  # noqa: E402  (this folder: the load line)
from attitude_lab.propagation.analysis.fused_metrics import array_metrics  # noqa: E402
from attitude_lab.propagation.analysis.metrics import (  # noqa: E402
    reference_trajectory,
    scenario_metrics,
)
from attitude_lab.propagation.batch import propagate_problems  # noqa: E402
from attitude_lab.propagation.scenarios.scenario import propagate_scenario  # noqa: E402
from attitude_lab.sweeps.runner import local_cluster, read_results, run_batch, run_sweep  # noqa: E402
from attitude_lab.sweeps.spec import apply_parameters, build_plan, load_sweep_text  # noqa: E402

SEED_SWEEP = """
base = "seed_torque_free"
[sweep]
samples = {n}
seed = 1
batch_size = {batch}
[vary.rate_y]
normal = {{std = 0.005}}
"""

MEMORY_SWEEP = """
base = "dzhanibekov"
[sweep]
samples = {n}
seed = 2
metrics = ["family", "omega_final_rad_s", "T_rel_error", "n_steps"]
[vary.duration]
values = [2.0]
[vary.rate_x]
normal = {{mean = 0.01, std = 0.002}}
"""


def _noop(x: int) -> int:
    return x


def _cores() -> int:
    return max(1, len(os.sched_getaffinity(0)))


def _clock() -> tuple[float, float]:
    return time.process_time(), time.perf_counter()


def _since(c: tuple[float, float]) -> tuple[float, float]:
    """(CPU seconds of this process, wall seconds) since ``c``."""
    return time.process_time() - c[0], time.perf_counter() - c[1]


def dispersion(n: int) -> None:
    """The seed dispersion example (examples/sweeps/seed_dispersion.toml, ``n`` runs, default
    metrics): a serial loop of propagate() + metrics (``scenario_metrics`` per run, the per-run
    path) against one ``run_batch`` call (the batch kernel and the fused metrics), the cost of
    each part of a run, and the same runs through local Dask clusters of 1 and ``cores``
    worker threads (batches of the sweep's default size)."""
    from dask.distributed import Client

    text = (ROOT / "examples/sweeps/seed_dispersion.toml").read_text(encoding="utf-8")
    text = text.replace("samples = 500", f"samples = {n}")
    spec = load_sweep_text(text, base_dir=ROOT / "examples/sweeps")
    plan = build_plan(spec)
    base, metrics = spec.base, spec.metrics
    rows = [r for b in range(plan.n_batches) for r in plan.batch(b)]
    run_batch(base, rows[:2], metrics, 0)  # numba cache load, imports
    scenario_metrics(apply_parameters(base, rows[0][2]), names=metrics)
    cores = _cores()
    print(f"seed dispersion (examples/sweeps), {n} runs, default metrics (all), {cores} cores")

    c = _clock()
    for _, _, params in rows:
        scenario_metrics(apply_parameters(base, params), names=metrics)
    loop_cpu, loop_wall = _since(c)
    # The same loop with the per-run reference of before issue 22 (rk45 at rtol = atol = 1e-13).
    saved = (metrics_module.REFERENCE_METHOD, metrics_module.REFERENCE_ATOL)
    metrics_module.REFERENCE_METHOD = "rk45"
    metrics_module.REFERENCE_ATOL = metrics_module.REFERENCE_RTOL
    try:
        c = _clock()
        for _, _, params in rows:
            scenario_metrics(apply_parameters(base, params), names=metrics)
        old_cpu, old_wall = _since(c)
    finally:
        metrics_module.REFERENCE_METHOD, metrics_module.REFERENCE_ATOL = saved
    c = _clock()
    cols = run_batch(base, rows, metrics, 0)
    batch_cpu, batch_wall = _since(c)
    assert all(st == "ok" for st in cols["status"]), cols["status"]
    print(
        f"  serial loop propagate()+metrics  {n / loop_cpu:6.1f} runs/s per core (CPU)  "
        f"{n / loop_wall:6.1f} runs/s wall   1.00x"
    )
    print(
        f"  the same, rk45 reference (before) {n / old_cpu:6.1f} runs/s per core (CPU)  "
        f"{n / old_wall:6.1f} runs/s wall   {loop_cpu / old_cpu:.2f}x"
    )
    print(
        f"  run_batch (batch kernel, fused)  {n / batch_cpu:6.1f} runs/s per core (CPU)  "
        f"{n / batch_wall:6.1f} runs/s wall   {loop_cpu / batch_cpu:.2f}x (CPU), "
        f"{loop_wall / batch_wall:.2f}x (wall); {old_cpu / batch_cpu:.2f}x (CPU) the loop "
        "with the rk45 reference"
    )

    # The propagation alone: propagate() per body against one batch call (no metrics).
    scenarios = [apply_parameters(base, p) for _, _, p in rows]
    problems = [sc.to_problem() for sc in scenarios]
    c = _clock()
    for sc in scenarios:
        propagate_scenario(sc)
    one_cpu, one_wall = _since(c)
    c = _clock()
    propagate_problems(problems, rtol=base.rtol, atol=base.atol, keep_samples=False)
    many_cpu, many_wall = _since(c)
    c = _clock()
    propagate_problems(problems, rtol=base.rtol, atol=base.atol, keep_samples=False, workers=cores)
    threads_wall = _since(c)[1]
    print(
        f"  propagation only: propagate() per body {n / one_cpu:6.1f} bodies/s per core (CPU); "
        f"propagate_problems {n / many_cpu:6.1f} ({one_cpu / many_cpu:.2f}x); wall-time "
        f"speed-up of {cores} threads: {one_wall / threads_wall:.2f}x over propagate() per "
        f"body, {many_wall / threads_wall:.2f}x over one thread"
    )

    # What a run costs, part by part (CPU per run).
    c = _clock()
    result = propagate_problems(problems, rtol=base.rtol, atol=base.atol, keep_samples=True)
    prop = _since(c)[0] / n
    c = _clock()
    refs = [reference_trajectory(sc).q for sc in scenarios]
    ref = _since(c)[0] / n
    assert result.q is not None and result.omega_B is not None
    parts = [("propagation (propagate_problems, rk45)", prop), ("reference (dop853/exact)", ref)]

    def metric_cost(names: list[str]) -> float:
        c = _clock()
        for i, sc in enumerate(scenarios):
            array_metrics(
                result.t, result.q[i], result.omega_B[i], result.inertia_B[i],
                torque_B=sc.torque_B, names=names, reference_q=refs[i],
            )  # fmt: skip
        return _since(c)[0] / n

    parts.append(("all default metrics (array_metrics)", metric_cost(list(metrics))))
    groups = {
        "family, separatrix distance (ends)": ["family", "separatrix_distance"],
        "flip period predicted (exact.flip_period)": ["flip_period_predicted_s"],
        "flip period measured, flip count": ["flip_period_measured_s", "flip_count"],
        "nutation, conservation, attitude errors (one pass)": [
            "nutation_max_deg",
            "T_rel_error",
            "attitude_error_max_deg",
        ],  # fmt: skip
        "final rate, wall time, steps": ["omega_final_rad_s", "n_steps"],
    }
    for label, names in groups.items():
        parts.append((f"  {label}", metric_cost(names)))
    total = batch_cpu / n
    print(f"  cost per run (CPU), of {total * 1e3:.2f} ms per run in run_batch:")
    for label, sec in parts:
        print(f"    {label:52s} {sec * 1e3:7.3f} ms  {sec / total * 100:5.1f} %")

    # Dask: the same plan through local clusters of 1 and `cores` worker threads.
    walls: dict[int, float] = {}
    for workers in sorted({1, cores}):
        cluster = local_cluster("threads", workers)
        client = Client(cluster, set_as_default=False)
        client.run(run_batch, base, rows[:1], metrics, 0)
        tmp = Path(tempfile.mkdtemp(prefix="bench-sweeps-disp-"))
        try:
            c = _clock()
            run_sweep(plan, tmp / "r.parquet", scheduler=cluster.scheduler_address)
            walls[workers] = _since(c)[1]
        finally:
            client.close()
            cluster.close()
            shutil.rmtree(tmp, ignore_errors=True)
    one = walls[1]
    print(
        f"  Dask, 1 worker thread: {n / one:6.1f} runs/s wall; overhead "
        f"{(one / batch_wall - 1) * 100:+.0f} % of run_batch's wall time "
        f"(batches of {plan.batch_size})"
    )
    if cores > 1:
        print(
            f"  Dask, {cores} worker threads: {n / walls[cores] / cores:6.1f} runs/s/core wall; "
            f"{one / walls[cores]:.2f}x one worker; {loop_wall / walls[cores]:.2f}x the serial "
            "loop"
        )
    print_load("after the dispersion")


def throughput(n: int, batch: int) -> None:
    from dask.distributed import Client

    plan = build_plan(load_sweep_text(SEED_SWEEP.format(n=n, batch=batch)))
    cores = _cores()
    rows = [r for b in range(plan.n_batches) for r in plan.batch(b)]
    run_batch(plan.spec.base, rows[:1], plan.spec.metrics, 0)  # JIT / cache warm-up
    t0 = time.perf_counter()
    cols = run_batch(plan.spec.base, rows, plan.spec.metrics, 0)
    serial = n / (time.perf_counter() - t0)
    serial_run = float(np.median(cols["run_time_s"]))
    print(f"seed scenario, 1000 s, all metrics; {n} runs, batches of {batch}, {cores} cores")
    print(
        f"  serial in-process      {serial:7.2f} runs/s/core   1.00x   (median run "
        f"{serial_run * 1e3:.1f} ms)"
    )
    per_task: dict[str, float] = {}
    for mode in ("threads", "processes"):
        t0 = time.perf_counter()
        cluster = local_cluster(mode)
        client = Client(cluster, set_as_default=False)
        # Every worker runs one batch first (numba's cache load, imports) before timing.
        client.run(run_batch, plan.spec.base, rows[:1], plan.spec.metrics, 0)
        startup = time.perf_counter() - t0
        tmp = Path(tempfile.mkdtemp(prefix="bench-sweeps-"))
        try:
            t0 = time.perf_counter()
            run_sweep(plan, tmp / "r.parquet", scheduler=cluster.scheduler_address)
            rate = n / (time.perf_counter() - t0) / cores
            inside = read_results(tmp / "r.parquet").column("run_time_s").to_numpy()
            # Overhead per task: do-nothing tasks streamed through the same cluster.
            m = 400
            t0 = time.perf_counter()
            client.gather(client.map(_noop, range(m), pure=False))
            per_task[mode] = (time.perf_counter() - t0) * cores / m
        finally:
            client.close()
            cluster.close()
            shutil.rmtree(tmp, ignore_errors=True)
        print(
            f"  local cluster {mode:9s}{rate:7.2f} runs/s/core   {rate / serial:4.2f}x   "
            f"(start-up and warm-up {startup:.1f} s; median run inside a worker "
            f"{np.median(inside) * 1e3:.1f} ms)"
        )
    run_s = 1.0 / serial
    for mode, s in per_task.items():
        print(
            f"  overhead per task ({mode}): {s * 1e3:.2f} ms per worker = {s / run_s:.3f} of one "
            f"run ({run_s * 1e3:.1f} ms), {s / (run_s * batch):.4f} of a {batch}-run batch"
        )


def memory(n: int, *, log_length: int | None = None) -> float:
    """One memory sweep of ``n`` runs; ``log_length`` overrides the sweep's Dask message log
    length (``None``: ``sweeps.runner.MESSAGE_LOG_LENGTH``). Returns the growth [MiB per
    1000 runs]."""
    import attitude_lab.sweeps.runner as runner

    saved = runner.MESSAGE_LOG_LENGTH
    if log_length is not None:
        runner.MESSAGE_LOG_LENGTH = log_length
    try:
        return _memory(n, runner.MESSAGE_LOG_LENGTH)
    finally:
        runner.MESSAGE_LOG_LENGTH = saved


def _memory(n: int, log_length: int) -> float:
    plan = build_plan(load_sweep_text(MEMORY_SWEEP.format(n=n)))
    proc = psutil.Process()
    samples: list[tuple[int, float]] = []

    def progress(done: int, total: int) -> None:
        samples.append((done, proc.memory_info().rss / 2**20))

    tmp = Path(tempfile.mkdtemp(prefix="bench-sweeps-mem-"))
    try:
        t0 = time.perf_counter()
        run_sweep(plan, tmp / "r.parquet", mode="processes", progress=progress)
        elapsed = time.perf_counter() - t0
        table = read_results(tmp / "r.parquet")
    finally:
        shutil.rmtree(tmp, ignore_errors=True)

    def at(frac: float) -> tuple[int, float]:
        return min(samples, key=lambda s: abs(s[0] - frac * n))

    (d10, r10), (d50, r50), (d100, r100) = at(0.1), at(0.5), at(1.0)
    growth = (r100 - r10) / max(1, d100 - d10) * 1000
    print(
        f"client memory, {n}-run sweep (dzhanibekov 2 s per run, 4 metrics, batches of "
        f"{plan.batch_size}, local processes, Dask message logs of {log_length}, "
        f"{elapsed:.0f} s):"
    )
    print(f"  RSS {r10:.1f} MiB at {d10} runs, {r50:.1f} at {d50}, {r100:.1f} at {d100}")
    print(
        f"  growth {growth:.2f} MiB per 1000 runs between 10 % and 100 %; results table "
        f"{table.nbytes / 2**20:.2f} MiB ({table.num_rows} rows)"
    )
    return growth


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--runs", type=int, default=200)
    ap.add_argument("--batch", type=int, default=10)
    ap.add_argument("--memory-runs", type=int, default=10_000)
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--skip-memory", action="store_true")
    ap.add_argument("--dispersion-runs", type=int, default=500)
    ap.add_argument("--only-dispersion", action="store_true")
    args = ap.parse_args()
    print_load()
    if args.quick:
        args.runs, args.memory_runs, args.dispersion_runs = 60, 2000, 60
    import logging

    logging.getLogger("distributed").setLevel(logging.ERROR)
    dispersion(args.dispersion_runs)
    if args.only_dispersion:
        return
    throughput(args.runs, args.batch)
    if not args.skip_memory:
        ours = memory(args.memory_runs)
        dask_default = memory(args.memory_runs, log_length=1000)  # second: a warmed process
        print(
            f"  growth with the sweep's message logs / with Dask's default: "
            f"{ours / dask_default if dask_default > 0 else float('nan'):.2f}"
        )


if __name__ == "__main__":
    main()

"""Run a sweep plan on dask.distributed and write one Parquet row per run, resumably.

Layout of the output (``--out results.parquet`` is a *directory*, a Parquet dataset that
``pyarrow.parquet.read_table`` and pandas read whole)::

    results.parquet/_sweep.json          the plan's digest, run count and batch size
    results.parquet/part-000000.parquet  batch 0: one row per run (parameters and metrics)
    results.parquet/part-000001.parquet  ...

Each task is one batch of runs (:meth:`sweeps.spec.SweepPlan.batch`); a worker propagates
each run and reduces it with :func:`propagation.analysis.metrics.scenario_metrics`, and returns only
those numbers. The client writes the batch's partition atomically (a temporary ``.part``
file renamed into place) as soon as the task finishes, so an interrupted sweep leaves only
whole partitions; re-running skips every partition already written whose run ids match the
plan. A partition is named by its batch, so a task that dask re-runs (its worker died) can
only ever produce that batch's file once: every run appears exactly once.

Client memory: at most ``2 x worker threads`` tasks are in flight; finished futures are
released once written, so the client holds the plan and a window of results, never the
finished results (benchmarks/bench_sweeps.py measures a 10 000-run sweep; docs/benchmarks.md).

With no scheduler address a local cluster sized to the machine is started: by default
:data:`DEFAULT_MODE` (threads, one per core); ``--scheduler ADDRESS`` submits to a running
cluster (``dask scheduler`` / ``dask worker ADDRESS``; each worker needs this package
installed).
"""

from __future__ import annotations

import json
import logging
import math
import os
import time
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
from attitude_lab.propagation.analysis.fused_metrics import array_metrics
from attitude_lab.propagation.analysis.metrics import (
    METRIC_COLUMNS,
    reference_trajectory,
    scenario_metrics,
)
from attitude_lab.propagation.batch import (
    BATCH_METHODS,
    STATUS_OK,
    BodyRun,
    propagate_problems,
)
from attitude_lab.propagation.core.atomic import atomic_path
from attitude_lab.propagation.scenarios.scenario import Scenario, ScenarioError
from attitude_lab.sweeps.spec import SweepPlan, apply_parameters

__all__ = [
    "DEFAULT_MODE",
    "MANIFEST",
    "PERCENTILES",
    "SCENARIO_COLUMN",
    "SweepConnectError",
    "SweepOutputError",
    "SweepResult",
    "SweepRunError",
    "local_cluster",
    "output_schema",
    "read_results",
    "run_batch",
    "run_sweep",
    "summary_table",
]

#: Local cluster kind when none is asked for: one process with a thread per core. The numba
#: kernel releases the GIL and the metrics around it partly do, so threads share the cores
#: without the start-up and memory of a process per core; worker processes start far slower
#: and contend for shared cores. benchmarks/bench_sweeps.py measures both against a serial
#: run (figures in docs/benchmarks.md); where processes win, or to isolate a run that crashes,
#: use ``--processes``.
DEFAULT_MODE = "threads"
MANIFEST = "_sweep.json"
#: Column holding each run's whole scenario as TOML text (results written before it have none).
SCENARIO_COLUMN = "scenario_toml"
_PART = "part-{:06d}.parquet"
#: Sent messages each Dask comm opened by :func:`run_sweep` keeps for debugging (Dask's
#: ``distributed.admin.low-level-log-length``, default 1000). Each batch's task message holds
#: a copy of the base scenario and the batch's parameters, and the in-process scheduler of a
#: local cluster kept the last 1000 per worker (the client's own comm kept its submissions
#: too), so the client grew with every batch it sent, until ~1000 batches per worker.
#: 10 bounds that to a few batches' worth (benchmarks/bench_sweeps.py measures the growth
#: with either length; figures in docs/benchmarks.md).
MESSAGE_LOG_LENGTH = 10


class SweepOutputError(ValueError):
    """The ``--out`` location cannot take this sweep (a file, or another sweep's results)."""


class SweepConnectError(ConnectionError):
    """The Dask scheduler could not be reached."""


class SweepRunError(RuntimeError):
    """The sweep stopped before its end (a batch kept killing workers, a lost scheduler)."""


@dataclass(frozen=True)
class SweepResult:
    """What :func:`run_sweep` did: ``n_runs`` in the plan, ``n_batches``, ``skipped`` batches
    already written, ``written`` now, ``failed_runs`` (rows whose status is not ``ok``),
    ``elapsed_s`` and the ``mode`` of the cluster used (``"processes"``, ``"threads"``,
    ``"scheduler ADDRESS"`` or ``"none"`` when nothing was left to run)."""

    out: Path
    n_runs: int
    n_batches: int
    skipped: int
    written: int
    failed_runs: int
    elapsed_s: float
    mode: str


# --------------------------------------------------------------------------------------------
# The task (runs on a worker)
# --------------------------------------------------------------------------------------------


def run_batch(
    base: Scenario,
    rows: list[tuple[int, str, dict[str, Any]]],
    metrics: tuple[str, ...],
    batch: int,
) -> dict[str, list]:
    """Run one batch; returns column lists (``run``, ``run_id``, ``batch``, parameters,
    ``status``, metrics, ``run_time_s``, ``scenario_toml``), one entry per run.

    ``scenario_toml`` is the run's whole scenario (:meth:`Scenario.to_toml`, which
    :func:`~propagation.scenarios.scenario.load_scenario_text` reads back to an equal one), so a row
    reopens its run without the sweep file (the app's results map); null when the parameters
    make no valid scenario.

    The runs a compiled kernel can do together (:func:`_batchable`: ``rk45``/``dop853``, no
    prescribed rates, rigid, no method options) go through
    :func:`propagation.batch.propagate_problems` in groups of equal method, tolerances and
    times, each reduced by :func:`propagation.analysis.fused_metrics.array_metrics` without a
    Trajectory: the same numbers as :func:`~propagation.analysis.metrics.scenario_metrics`
    (tests/test_sweeps_run.py). The others run one by one through ``scenario_metrics``.

    A run that cannot be done (an invalid parameter combination, a work limit, a method that
    cannot do the scenario) gets ``status = "error: ..."`` and null metrics; the batch goes on.
    """
    names = list(rows[0][2]) if rows else []
    cols: dict[str, list] = {"run": [], "run_id": [], "batch": []}
    cols.update({n: [] for n in names})
    cols["status"] = []
    cols.update({m: [] for m in (*metrics, "run_time_s")})
    cols[SCENARIO_COLUMN] = []
    results: list[tuple[str, dict[str, Any]]] = [("", {})] * len(rows)
    scenarios: list[Scenario | None] = [None] * len(rows)
    groups: dict[tuple[Any, ...], list[int]] = {}
    build_s = [0.0] * len(rows)
    texts: list[str | None] = [None] * len(rows)
    for k, (_index, _run_id, params) in enumerate(rows):
        start = time.perf_counter()
        try:
            scenario = apply_parameters(base, params)
            texts[k] = scenario.to_toml()
        except (ScenarioError, ValueError, ArithmeticError) as exc:
            elapsed = {"run_time_s": time.perf_counter() - start}
            results[k] = ("error: " + " ".join(str(exc).split()), elapsed)
            continue
        scenarios[k] = scenario
        build_s[k] = time.perf_counter() - start
        if _batchable(scenario):
            key = (scenario.method, scenario.rtol, scenario.atol, scenario.duration, scenario.step)
            groups.setdefault(key, []).append(k)
        else:
            results[k] = _one_run(scenario, metrics, start)
    for (method, rtol, atol, _duration, _step), members in groups.items():
        for k, result in zip(
            members,
            _batch_runs([scenarios[k] for k in members], metrics, method, rtol, atol),
            strict=True,
        ):
            status, values = result
            values["run_time_s"] = values.get("run_time_s", 0.0) + build_s[k]
            results[k] = (status, values)
    for k, (index, run_id, params) in enumerate(rows):
        cols["run"].append(int(index))
        cols["run_id"].append(run_id)
        cols["batch"].append(int(batch))
        for n in names:
            cols[n].append(params[n])
        status, values = results[k]
        cols["status"].append(status)
        for m in (*metrics, "run_time_s"):
            cols[m].append(values.get(m))
        cols[SCENARIO_COLUMN].append(texts[k])
    return cols


def _one_run(scenario: Scenario, metrics: tuple[str, ...], start: float) -> tuple[str, dict]:
    """``(status, values)`` of one run through :func:`scenario_metrics` (the per-run path)."""
    try:
        return "ok", scenario_metrics(scenario, names=metrics)
    except (ScenarioError, ValueError, ArithmeticError) as exc:
        return "error: " + " ".join(str(exc).split()), {"run_time_s": time.perf_counter() - start}


def _batchable(scenario: Scenario) -> bool:
    """True when the scenario's run is :func:`propagate_problems`' (a compiled kernel on
    Euler's equations with a constant or no torque, rigid, without method options)."""
    return (
        scenario.method in BATCH_METHODS
        and scenario.kinematics is None
        and float(scenario.dissipation) == 0.0
        and not scenario.options
    )


def _batch_runs(
    scenarios: list[Any],
    metrics: tuple[str, ...],
    method: str,
    rtol: float | None,
    atol: float | None,
) -> list[tuple[str, dict[str, Any]]]:
    """``(status, values)`` per scenario, through one :func:`propagate_problems` call."""
    wanted = set(metrics)
    attitude = bool(wanted & {"attitude_error_max_deg", "attitude_error_final_deg"})

    def reduce(body: BodyRun) -> dict[str, Any]:
        start = time.perf_counter()
        ref_q = None
        if attitude:
            try:
                ref_q = reference_trajectory(scenarios[body.index]).q
            except ValueError:
                ref_q = None  # no reference for this scenario: the error columns stay nan
        values = array_metrics(
            body.t,
            body.q,
            body.omega_B,
            body.inertia_B,
            torque_B=body.torque_B,
            names=metrics,
            reference_q=ref_q,
            diagnostics={"wall_time_s": body.wall_time_s, "n_steps": body.n_steps},
        )
        values["run_time_s"] = body.wall_time_s + (time.perf_counter() - start)
        return values

    batch = propagate_problems(
        [s.to_problem() for s in scenarios],
        method=method,
        rtol=rtol,
        atol=atol,
        keep_samples=False,
        reducer=reduce,
    )
    out: list[tuple[str, dict[str, Any]]] = []
    for i in range(len(scenarios)):
        reduced = batch.reduced[i]
        if batch.status[i] == STATUS_OK and reduced is not None:
            out.append(("ok", dict(reduced)))
        else:
            out.append(("error: " + batch.messages[i], {"run_time_s": 0.0}))
    return out


# --------------------------------------------------------------------------------------------
# Output directory
# --------------------------------------------------------------------------------------------


def output_schema(plan: SweepPlan) -> pa.Schema:
    """The Arrow schema of every partition of ``plan``."""
    kinds = {"str": pa.string(), "int": pa.int64(), "float": pa.float64()}
    fields = [
        pa.field("run", pa.int64()),
        pa.field("run_id", pa.string()),
        pa.field("batch", pa.int64()),
    ]
    for name, values in plan.columns.items():
        fields.append(pa.field(name, pa.string() if values.dtype == object else pa.float64()))
    fields.append(pa.field("status", pa.string()))
    fields.extend(pa.field(m, kinds[METRIC_COLUMNS[m][0]]) for m in plan.spec.metrics)
    fields.append(pa.field("run_time_s", pa.float64()))
    fields.append(pa.field(SCENARIO_COLUMN, pa.string()))
    return pa.schema(fields)


def _manifest(plan: SweepPlan) -> dict[str, Any]:
    return {
        "format": "attitude-lab sweep results",
        "name": plan.spec.name,
        "digest": plan.spec.digest,
        "n_runs": plan.n_runs,
        "batch_size": plan.batch_size,
        "n_batches": plan.n_batches,
        "parameters": list(plan.columns),
        "metrics": list(plan.spec.metrics),
        "source": plan.spec.source,
    }


def _prepare_output(out: Path, plan: SweepPlan) -> None:
    """Create ``out`` with its manifest, or check that it holds this very sweep."""
    if out.exists() and not out.is_dir():
        raise SweepOutputError(f"--out: {out} exists and is a file; the results are a directory")
    manifest = out / MANIFEST
    if manifest.is_file():
        try:
            old = json.loads(manifest.read_text(encoding="utf-8"))
        except (OSError, ValueError) as exc:
            raise SweepOutputError(f"--out: cannot read {manifest}: {exc}") from None
        if old.get("digest") != plan.spec.digest or old.get("batch_size") != plan.batch_size:
            raise SweepOutputError(
                f"--out: {out} holds the results of another sweep ({old.get('name')!r}, "
                f"{old.get('n_runs')} runs); its plan differs from this file's: choose a new "
                "--out, or delete that directory to start over"
            )
        return
    if out.is_dir() and any(p for p in out.iterdir() if not p.name.startswith(".")):
        raise SweepOutputError(
            f"--out: {out} is a non-empty directory without a {MANIFEST}: not a sweep output"
        )
    if not out.parent.is_dir():
        raise SweepOutputError(f"--out: the directory {out.parent} does not exist")
    out.mkdir(exist_ok=True)
    with atomic_path(manifest) as tmp:
        tmp.write_text(json.dumps(_manifest(plan), indent=2) + "\n", encoding="utf-8")


def _batch_done(out: Path, plan: SweepPlan, b: int) -> bool:
    """True when batch ``b``'s partition exists and holds exactly the plan's runs."""
    path = out / _PART.format(b)
    if not path.is_file():
        return False
    try:
        ids = pq.read_table(path, columns=["run_id"]).column("run_id").to_pylist()
    except (OSError, pa.ArrowException):
        return False  # unreadable: run it again (the write replaces it atomically)
    return ids == [plan.run_id(i) for i in plan.batch_range(b)]


def _write_partition(out: Path, b: int, cols: Mapping[str, list], schema: pa.Schema) -> int:
    table = pa.Table.from_pydict({f.name: cols[f.name] for f in schema}, schema=schema)
    with atomic_path(out / _PART.format(b)) as tmp:
        pq.write_table(table, tmp)
    return sum(1 for s in cols["status"] if s != "ok")


def read_results(path: str | os.PathLike[str]) -> pa.Table:
    """The results table of a sweep output directory (or a single Parquet file)."""
    return pq.read_table(os.fspath(path))


# --------------------------------------------------------------------------------------------
# Clusters
# --------------------------------------------------------------------------------------------


def local_cluster(mode: str = DEFAULT_MODE, workers: int | None = None) -> Any:
    """A local ``dask.distributed.LocalCluster``: ``mode`` ``"processes"`` (``workers``
    single-threaded worker processes) or ``"threads"`` (one in-process worker with
    ``workers`` threads); ``workers`` defaults to the cores available to this process."""
    from dask.distributed import LocalCluster  # Dask: optional and heavy, only to run a sweep

    n = int(workers) if workers else _cores()
    common = {"dashboard_address": None, "silence_logs": logging.ERROR}
    if mode == "processes":
        return LocalCluster(n_workers=n, threads_per_worker=1, processes=True, **common)
    if mode == "threads":
        return LocalCluster(n_workers=1, threads_per_worker=n, processes=False, **common)
    raise ValueError(f"mode must be 'processes' or 'threads', got {mode!r}")


def _cores() -> int:
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # not on Linux
        return max(1, os.cpu_count() or 1)


def _connect(address: str, timeout: float) -> Any:
    from dask.distributed import Client  # Dask: optional and heavy, only to run a sweep

    try:
        return Client(address, timeout=f"{timeout}s", set_as_default=False)
    except Exception as exc:  # OSError, TimeoutError, ValueError (a malformed address)
        reason = " ".join(str(exc).split()) or type(exc).__name__
        raise SweepConnectError(
            f"--scheduler: cannot reach the Dask scheduler at {address} within {timeout:g} s "
            f"({reason}); start one with `dask scheduler` and workers with "
            f"`dask worker {address}`, or omit --scheduler to run on this machine"
        ) from None


# --------------------------------------------------------------------------------------------
# The sweep
# --------------------------------------------------------------------------------------------


def run_sweep(
    plan: SweepPlan,
    out: str | os.PathLike[str],
    *,
    scheduler: str | None = None,
    workers: int | None = None,
    mode: str | None = None,
    connect_timeout: float = 10.0,
    progress: Callable[[int, int], None] | None = None,
) -> SweepResult:
    """Run every batch of ``plan`` not yet in ``out`` and write its partition.

    ``scheduler``: a Dask scheduler address (``tcp://host:8786``); ``None`` starts a local
    cluster (``mode`` ``"processes"``/``"threads"``, default :data:`DEFAULT_MODE`, ``workers``
    default the cores available). ``connect_timeout`` [s] bounds reaching the scheduler.
    ``progress(done_runs, total_runs)`` is called on the client after each partition (and once
    at the start with the runs already written). Raises :class:`SweepOutputError`,
    :class:`SweepConnectError` or :class:`SweepRunError` (written partitions are kept: running
    again resumes).
    """
    # Dask: optional and heavy, only to run a sweep (the spec and results need none of it)
    import dask
    from dask.distributed import Client, KilledWorker, as_completed  # Dask, as above

    start = time.perf_counter()
    out_path = Path(out)
    _prepare_output(out_path, plan)
    todo = [b for b in range(plan.n_batches) if not _batch_done(out_path, plan, b)]
    skipped = plan.n_batches - len(todo)
    done_runs = plan.n_runs - sum(len(plan.batch_range(b)) for b in todo)
    if progress is not None:
        progress(done_runs, plan.n_runs)
    if not todo:
        return SweepResult(out_path, plan.n_runs, plan.n_batches, skipped, 0, 0, 0.0, "none")
    schema = output_schema(plan)
    cluster = None
    # Comms read the log length when they open: the client's, the local scheduler's streams to
    # its workers (a worker that a nanny restarts later gets Dask's default).
    with dask.config.set({"distributed.admin.low-level-log-length": MESSAGE_LOG_LENGTH}):
        if scheduler:
            client = _connect(scheduler, connect_timeout)
            used = f"scheduler {scheduler}"
        else:
            used = mode or DEFAULT_MODE
            cluster = local_cluster(used, workers)
            client = Client(cluster, set_as_default=False)
    written = failed = 0
    try:
        threads = sum(client.nthreads().values()) or 1
        window = max(4, 2 * threads)
        pending = iter(todo)
        batch_of: dict[str, int] = {}
        ac = as_completed(loop=client.loop)
        prefix = f"attitude-sweep-{plan.spec.digest[:12]}"

        def submit() -> None:
            b = next(pending, None)
            if b is None:
                return
            fut = client.submit(
                run_batch,
                plan.spec.base,
                plan.batch(b),
                plan.spec.metrics,
                b,
                key=f"{prefix}-{b:06d}",
                pure=False,
            )
            batch_of[fut.key] = b
            ac.add(fut)

        for _ in range(window):
            submit()
        for fut in ac:
            b = batch_of.pop(fut.key)
            try:
                cols = fut.result()
            except KilledWorker:
                r = plan.batch_range(b)
                raise SweepRunError(
                    f"batch {b} (runs {r.start}-{r.stop - 1}) was running on workers that died "
                    "each time dask retried it (a run that crashes a worker or exhausts its "
                    f"memory?); {skipped + written} of {plan.n_batches} partitions are written "
                    "and running the same command again resumes"
                ) from None
            except (OSError, TimeoutError) as exc:
                raise SweepRunError(
                    f"lost the Dask scheduler ({' '.join(str(exc).split())}); "
                    f"{skipped + written} of {plan.n_batches} partitions are written and "
                    "running the same command again resumes"
                ) from None
            failed += _write_partition(out_path, b, cols, schema)
            written += 1
            done_runs += len(plan.batch_range(b))
            fut.release()
            del fut, cols
            if progress is not None:
                progress(done_runs, plan.n_runs)
            submit()
    finally:
        client.close()
        if cluster is not None:
            cluster.close()
    return SweepResult(
        out_path,
        plan.n_runs,
        plan.n_batches,
        skipped,
        written,
        failed,
        time.perf_counter() - start,
        used,
    )


# --------------------------------------------------------------------------------------------
# Summary
# --------------------------------------------------------------------------------------------

PERCENTILES = (0, 5, 25, 50, 75, 95, 100)


def _fmt(x: float) -> str:
    if math.isnan(x):
        return "nan"
    if math.isinf(x):
        return "inf" if x > 0 else "-inf"
    return f"{x:.4g}"


def summary_table(table: pa.Table, columns: Iterable[str] | None = None) -> str:
    """Percentiles (:data:`PERCENTILES`) of each numeric column of a results table, counts of
    each string value (``family``, ``status``), as aligned text.

    Percentiles are taken over the finite values of the runs that succeeded; ``n`` is their
    number, and ``inf`` values (e.g. no flip period) are counted separately.
    """
    names = list(columns) if columns is not None else list(table.column_names)
    ok = np.array([s == "ok" for s in table.column("status").to_pylist()], dtype=bool)
    head = ["column", "n", "inf", *(f"p{p}" for p in PERCENTILES)]
    rows = [head]
    cats: list[str] = []
    for name in names:
        if name in ("run", "run_id", "batch", SCENARIO_COLUMN) or name not in table.column_names:
            continue
        col = table.column(name)
        if pa.types.is_string(col.type):
            values = col.to_pylist()
            counts: dict[str, int] = {}
            for v in values:
                key = "null" if v is None else (v if not v.startswith("error") else "error")
                counts[key] = counts.get(key, 0) + 1
            cats.append(f"{name}: " + ", ".join(f"{k} {n}" for k, n in sorted(counts.items())))
            continue
        x = np.array([np.nan if v is None else v for v in col.to_pylist()], dtype=float)
        if x.shape[0] == ok.shape[0]:
            x = x[ok]
        finite = x[np.isfinite(x)]
        n_inf = int(np.count_nonzero(np.isinf(x)))
        pcts = (
            np.percentile(finite, PERCENTILES) if finite.size else np.full(len(PERCENTILES), np.nan)
        )
        rows.append([name, str(finite.size), str(n_inf), *(_fmt(float(v)) for v in pcts)])
    widths = [max(len(r[k]) for r in rows) for k in range(len(head))]
    lines = [
        "  ".join(
            [r[0].ljust(widths[0]), *(c.rjust(w) for c, w in zip(r[1:], widths[1:], strict=True))]
        )
        for r in rows
    ]
    lines.insert(1, "  ".join("-" * w for w in widths))
    return "\n".join(lines + cats)

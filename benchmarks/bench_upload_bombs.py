"""Time and peak memory to refuse the upload bombs of issue 19 (results files, 19.2; scenario
files, 19.1), each against a real file's load.

Run: ``.venv/bin/python benchmarks/bench_upload_bombs.py [--repeat N] [--old]``.

Each bomb is built here with pyarrow, small on disk (dictionary pages), and handed to
:func:`~viewer.panels.results_map.parse_results` as an upload would be: 20 000 rows of a
repeated 40 KB text in ``scenario_toml`` or ``status`` (800 MB once decoded), the same text in a
column the map does not use, 1 500 numeric columns, a zstd file. The baseline, measured in the
same run, is the load of a legitimate 500-run results file (rows of a real ``attitude sweep``
batch). Peaks are Python's (``tracemalloc``) plus pyarrow's (a proxy memory pool); the process's
resident size can grow further. ``--old`` also measures the reader before the fix (the whole
table decoded, every column as Python values): seconds and gigabytes per bomb.

The scenario-file bombs (issue 19.1) go through ``load_scenario_text``, the path an upload, the
CLI and a results map's click take: a key 20 000 levels deep (``a.a.a...a = 1``, 40 KB),
arrays and inline tables 10 000 deep, 60 000 keys. Their baseline is the load of the seed
preset's text; their peak is Python's (``tracemalloc``).
"""

from __future__ import annotations

import io
import time
import tracemalloc
from collections.abc import Callable

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
from _common import print_load, repeat_parser
from attitude_lab.propagation.scenarios.scenario import load_scenario_text, preset_text
from attitude_lab.sweeps.runner import output_schema, run_batch
from attitude_lab.sweeps.spec import build_plan, load_sweep_text
from attitude_lab.viewer.panels.results_map import parse_results

ROWS = 20_000
TEXT = "x" * 40_000
SWEEP = """
name = "bench"
base = "dzhanibekov"
[sweep]
batch_size = 10
metrics = ["flip_period_predicted_s", "nutation_max_deg", "T_rel_error"]
[vary.rate_y]
linspace = [1.5, 2.5, 5]
[vary.I2]
values = [2.0, 2.4]
[vary.duration]
values = [10.0]
"""


def _bytes(table: pa.Table, **kw: object) -> bytes:
    buf = io.BytesIO()
    pq.write_table(table, buf, store_schema=False, **kw)
    return buf.getvalue()


def _repeated(text: str, n: int = ROWS) -> pa.Array:
    return pa.DictionaryArray.from_arrays(pa.array(np.zeros(n, np.int32)), pa.array([text]))


def _base(n: int = ROWS) -> dict[str, pa.Array]:
    return {
        "run": pa.array(np.arange(n)),
        "status": pa.array(["ok"] * n),
        "x": pa.array(np.arange(n) % 100 / 100.0),
        "y": pa.array(np.arange(n) // 100 / 200.0),
    }


def legitimate(n: int = 500) -> bytes:
    """A results file of ``n`` runs: the rows of one real sweep batch, repeated, numbered."""
    plan = build_plan(load_sweep_text(SWEEP))
    cols = run_batch(plan.spec.base, plan.batch(0), plan.spec.metrics, 0)
    schema = output_schema(plan)
    table = pa.Table.from_pydict({f.name: cols[f.name] for f in schema}, schema=schema)
    table = pa.concat_tables([table] * (n // table.num_rows + 1)).slice(0, n)
    table = table.set_column(0, "run", pa.array(np.arange(n), type=schema.field("run").type))
    return _bytes(table)


def bombs() -> dict[str, bytes]:
    wide = {f"m{i}": pa.array(np.full(ROWS, float(i))) for i in range(1_500)}
    return {
        "40 KB text x 20 000 in scenario_toml": _bytes(
            pa.table({**_base(), "scenario_toml": _repeated(TEXT)})
        ),
        "40 KB text x 20 000 in status": _bytes(pa.table({**_base(), "status": _repeated(TEXT)})),
        "40 KB text x 20 000, unused column": _bytes(
            pa.table({**_base(), "label": _repeated(TEXT)})
        ),
        "1 500 numeric columns": _bytes(pa.table({**_base(), **wide})),
        "zstd, 20 000 rows": _bytes(pa.table(_base()), compression="zstd"),
    }


def toml_bombs() -> dict[str, str]:
    """Scenario files of issue 19.1: each small, each costly to a parser without the screen."""
    seed = preset_text("seed_torque_free")
    return {
        "key 20 000 levels deep (a.a...a = 1)": seed + "\n" + ".".join(["a"] * 20_000) + " = 1\n",
        "arrays 10 000 deep": seed + "\nx = " + "[" * 10_000 + "]" * 10_000 + "\n",
        "inline tables 10 000 deep": seed + "\nx = " + "{a = " * 10_000 + "1" + "}" * 10_000 + "\n",
        "60 000 keys": seed + "\n[extra]\n" + "".join(f"k{i} = {i}\n" for i in range(60_000)),
    }


def toml_ended(text: str) -> str:
    try:
        load_scenario_text(text, source="bomb.toml")
    except ValueError as exc:
        return "refused: " + str(exc).splitlines()[0][:60]
    return "loaded"


def toml_section(repeat: int) -> None:
    """The scenario-file bombs against the seed preset's load (time and Python's peak)."""
    seed = preset_text("seed_torque_free")
    rows = [("seed preset (baseline)", seed), *toml_bombs().items()]
    base = 0.0
    print(f"{'scenario file':38s} {'KB':>5s} {'ms':>8s} {'x base':>7s} {'MiB':>7s}  ended")
    for name, text in rows:
        best = float("inf")
        for _ in range(repeat):
            t0 = time.perf_counter()
            ended = toml_ended(text)
            best = min(best, time.perf_counter() - t0)
        tracemalloc.start()
        try:
            toml_ended(text)
            peak = tracemalloc.get_traced_memory()[1] / 2**20
        finally:
            tracemalloc.stop()
        base = base or best
        print(
            f"{name:38s} {len(text) / 1e3:5.0f} {best * 1e3:8.1f} {best / base:7.1f} "
            f"{peak:7.1f}  {ended}"
        )


def old_reader(data: bytes) -> object:
    """The reader before issue 19.2: the whole table decoded, every column as Python values."""
    table = pq.ParquetFile(pa.BufferReader(data)).read()
    return [table.column(n).to_pylist() for n in table.column_names]


def _ended(read: Callable[[bytes], object], data: bytes) -> str:
    try:
        read(data)
    except ValueError as exc:
        return "refused: " + str(exc)[:60]
    return "loaded"


def seconds(read: Callable[[bytes], object], data: bytes, repeat: int) -> float:
    """Best wall time [s] of ``read(data)`` (untraced: tracemalloc slows allocations)."""
    best = float("inf")
    for _ in range(repeat):
        t0 = time.perf_counter()
        _ended(read, data)
        best = min(best, time.perf_counter() - t0)
    return best


def peak_mib(read: Callable[[bytes], object], data: bytes) -> tuple[float, str]:
    """(peak MiB of Python + pyarrow, how it ended) of one ``read(data)``."""
    pool = pa.proxy_memory_pool(pa.default_memory_pool())
    old = pa.default_memory_pool()
    pa.set_memory_pool(pool)
    tracemalloc.start()
    try:
        ended = _ended(read, data)
        peak = tracemalloc.get_traced_memory()[1] + pool.max_memory()
    finally:
        tracemalloc.stop()
        pa.set_memory_pool(old)
    return peak / 2**20, ended


def main() -> None:
    parser = repeat_parser(__doc__, default=3)
    parser.add_argument("--old", action="store_true", help="also time the reader before the fix")
    args = parser.parse_args()
    print_load()
    base_data = legitimate()
    parse_results(base_data)  # warm: pyarrow's lazy import and first compute calls
    base = seconds(parse_results, base_data, args.repeat)
    base_mb, ended = peak_mib(parse_results, base_data)
    print(
        f"baseline: a legitimate 500-run results file ({len(base_data) / 1e3:.0f} KB) "
        f"{ended} in {base * 1e3:.1f} ms, peak {base_mb:.1f} MiB"
    )
    print(f"{'bomb':38s} {'KB':>5s} {'ms':>8s} {'x base':>7s} {'MiB':>7s}  ended")
    for name, data in bombs().items():
        s = seconds(parse_results, data, args.repeat)
        mb, ended = peak_mib(parse_results, data)
        print(
            f"{name:38s} {len(data) / 1e3:5.0f} {s * 1e3:8.1f} {s / base:7.1f} {mb:7.1f}  {ended}"
        )
        if args.old:
            s = seconds(old_reader, data, 1)
            mb, _ended_old = peak_mib(old_reader, data)
            print(f"{'  (before the fix)':38s} {'':5s} {s * 1e3:8.0f} {s / base:7.0f} {mb:7.0f}")
    print()
    toml_section(args.repeat)
    print_load("at end")


if __name__ == "__main__":
    main()

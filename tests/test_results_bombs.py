"""Results files as an attacker or a careless student sends them (issue 19, item 2).

Oracles: invariants of the upload path. A results file is refused, or read, within a bound
on memory (Python's allocations, traced, plus pyarrow's, through a proxy memory pool) and
time that does not depend on what the file's own size fields claim; only the columns the map
uses are decoded; every malformed file ends in a message in the tab's status line (never an
exception out of the upload callback); a loaded table counts against the memory budget and is
freed with the tab.
"""

from __future__ import annotations

import gc
import io
import logging
import time
import tracemalloc
import weakref
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from types import SimpleNamespace

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
import trimesh
from attitude_lab.propagation.scenarios.scenario import load_scenario
from attitude_lab.viewer.compute.budget import MemoryLedger
from attitude_lab.viewer.panels import results_map as rm
from attitude_lab.viewer.panels.results_map import MAX_COLUMNS, MAX_TABLE_BYTES, parse_results
from attitude_lab.viewer.scene.views import SpacecraftModel
from attitude_lab.viewer.tab.session import Session
from bounds import RESULTS_BOMB_REFUSED_S
from fake_viser_client import FakeClient, wait_shown

ROWS = 20_000
TINY_SWEEP = """
name = "tiny"
base = "dzhanibekov"
[sweep]
batch_size = 4
metrics = ["flip_period_predicted_s", "T_rel_error"]
[vary.rate_y]
linspace = [1.5, 2.5, 2]
[vary.I2]
values = [2.0, 2.4]
[vary.duration]
values = [10.0]
"""
TEXT = "x" * 40_000  # the repeated 40 KB string
#: Peak bytes refusing a bomb may take (Python + pyarrow): the rows are counted before any
#: becomes a value, so far below the decoded-bytes limit (the old reader took ~2 GB).
PEAK_BOUND = MAX_TABLE_BYTES // 4


def _bytes(table: pa.Table, **kw) -> bytes:
    """``table`` as Parquet; its text columns typed as text, as `attitude sweep` writes them
    (no stored arrow schema: the dictionaries built here are an encoding on disk only)."""
    buf = io.BytesIO()
    pq.write_table(table, buf, store_schema=False, **kw)
    return buf.getvalue()


def _repeated(text: str, n: int = ROWS) -> pa.Array:
    """``text`` on ``n`` rows as a dictionary (one copy in memory, small on disk)."""
    return pa.DictionaryArray.from_arrays(pa.array(np.zeros(n, np.int32)), pa.array([text]))


def _base(n: int = ROWS) -> dict[str, pa.Array]:
    return {
        "run": pa.array(np.arange(n)),
        "status": pa.array(["ok"] * n),
        "x": pa.array(np.arange(n) % 100 / 100.0),  # a 100 x 200 grid: few distinct values
        "y": pa.array(np.arange(n) // 100 / 200.0),
    }


@contextmanager
def _peak() -> Iterator[Callable[[], int]]:
    """Peak bytes allocated inside the block: Python's (tracemalloc) plus pyarrow's."""
    pool = pa.proxy_memory_pool(pa.default_memory_pool())
    old = pa.default_memory_pool()
    pa.set_memory_pool(pool)
    tracemalloc.start()
    result = [0]
    try:
        yield lambda: result[0]
    finally:
        result[0] = tracemalloc.get_traced_memory()[1] + pool.max_memory()
        tracemalloc.stop()
        pa.set_memory_pool(old)


def _timed_parse(data: bytes) -> tuple[float, int, str]:
    """(seconds, peak bytes, the refusal or "loaded") of :func:`parse_results` on ``data``."""
    with _peak() as peak:
        t0 = time.perf_counter()
        try:
            parse_results(data, source="bomb.parquet")
            ended = "loaded"
        except ValueError as exc:
            ended = str(exc)
        elapsed = time.perf_counter() - t0
    return elapsed, peak(), ended


@pytest.mark.parametrize("column", ["scenario_toml", "status"])
def test_invariant_repeated_text_bomb_is_refused_in_bounded_memory_and_time(column):
    data = _bytes(pa.table({**_base(), column: _repeated(TEXT)}))
    assert len(data) < 200_000  # small on disk, 800 MB once decoded
    elapsed, peak, ended = _timed_parse(data)
    assert f"decodes to more than {MAX_TABLE_BYTES // 2**20} MiB" in ended
    assert peak < PEAK_BOUND, f"{peak / 2**20:.0f} MiB"
    assert elapsed < RESULTS_BOMB_REFUSED_S


def test_invariant_a_text_column_the_map_does_not_use_is_never_decoded():
    data = _bytes(pa.table({**_base(), "label": _repeated(TEXT)}))
    elapsed, peak, ended = _timed_parse(data)
    assert ended == "loaded"
    assert peak < 16 * 2**20, f"{peak / 2**20:.0f} MiB"  # the numeric columns: ~0.5 MB
    assert elapsed < RESULTS_BOMB_REFUSED_S


def test_invariant_a_file_of_1500_numeric_columns_is_refused_by_the_column_cap():
    cols = {f"m{i}": pa.array(np.full(ROWS, float(i))) for i in range(1_500)}
    data = _bytes(pa.table({**_base(), **cols}))
    elapsed, _peak_bytes, ended = _timed_parse(data)
    assert ended == f"the file has 1504 columns; a results file may have at most {MAX_COLUMNS}"
    assert elapsed < RESULTS_BOMB_REFUSED_S


def test_invariant_a_codec_of_unbounded_ratio_is_refused_by_name():
    data = _bytes(pa.table(_base(100)), compression="zstd")
    with pytest.raises(ValueError, match="column 'run' is compressed with ZSTD; the map reads"):
        parse_results(data)
    # The same table as snappy (pyarrow's default, what `attitude sweep` writes) loads.
    assert parse_results(_bytes(pa.table(_base(100)))).n_rows == 100


@pytest.fixture(scope="module")
def tiny_results() -> bytes:
    """A real results file: one batch of a tiny sweep, written by the sweep's own task."""
    from attitude_lab.sweeps.runner import output_schema, run_batch
    from attitude_lab.sweeps.spec import build_plan, load_sweep_text

    plan = build_plan(load_sweep_text(TINY_SWEEP))
    cols = run_batch(plan.spec.base, plan.batch(0), plan.spec.metrics, 0)
    schema = output_schema(plan)
    table = pa.Table.from_pydict({f.name: cols[f.name] for f in schema}, schema=schema)
    buf = io.BytesIO()
    pq.write_table(table, buf)
    return buf.getvalue()


def _session(ledger: MemoryLedger | None = None) -> tuple[FakeClient, Session]:
    client = FakeClient()
    scn = load_scenario("seed_torque_free").replace(duration=20.0)
    s = Session(
        client, scn, model=SpacecraftModel(b"", trimesh.creation.box(), "box"), ledger=ledger
    )
    wait_shown(s)
    return client, s


def _upload(client: FakeClient, name: str, content: bytes) -> None:
    event = SimpleNamespace(
        client=object(), target=SimpleNamespace(value=SimpleNamespace(name=name, content=content))
    )
    for cb in client.gui.by_label[rm.RESULTS_LABELS["upload"]].callbacks:
        cb(event)


def _malformed() -> dict[str, tuple[bytes, str]]:
    """Name -> (file bytes, what the tab's refusal says)."""
    good = _bytes(pa.table(_base(50)))
    null_run = pa.table({**_base(50), "run": pa.array([0, None] + list(range(2, 50)))})
    twice = pa.Table.from_arrays(
        [pa.array(np.arange(50)), pa.array(np.arange(50)), pa.array(["ok"] * 50),
         pa.array(np.ones(50))],
        names=["run", "run", "status", "x"],
    )  # fmt: skip
    return {
        "null_run.parquet": (_bytes(null_run), "column 'run' has 1 null value(s)"),
        "twice.parquet": (_bytes(twice), "column 'run' appears more than once"),
        "truncated.parquet": (good[: len(good) // 2], "not a Parquet file ("),
        "truncated_body.parquet": (good[:8] + good[len(good) // 2 :], "not a Parquet file ("),
        "text.parquet": (b"run,status\n0,ok\n", "not a Parquet file ("),
        "empty.parquet": (_bytes(pa.table(_base(0))), "the file has no rows"),
    }


def test_invariant_every_malformed_results_file_ends_in_a_message_in_the_tab(caplog):
    client, s = _session()
    try:
        for name, (data, says) in _malformed().items():
            with caplog.at_level(logging.WARNING):
                _upload(client, name, data)
            assert f"cannot load {name}: {says}" in s.status_text
            assert s.results_map.table is None
        assert not [r for r in caplog.records if r.exc_info]  # no traceback logged
    finally:
        s.close()


def test_invariant_an_all_nan_axis_draws_an_empty_map_and_says_why():
    client, s = _session()
    try:
        nan = pa.table({**_base(50), "x": pa.array(np.full(50, np.nan))})
        _upload(client, "nan.parquet", _bytes(nan))
        s.tick(0.0)  # the loop draws the map
        assert s.results_map.points is not None and len(s.results_map.points.rows) == 0
        assert "no run of nan.parquet can be drawn" in s.status_text
    finally:
        s.close()


def test_invariant_a_loaded_table_counts_against_the_budget_and_goes_with_the_tab():
    ledger = MemoryLedger()
    client, s = _session(ledger)
    tab = client.client_id
    before = ledger.tab_total(tab)
    _upload(client, "runs.parquet", _bytes(pa.table(_base(5_000))))
    table = s.results_map.table
    assert table is not None and table.n_rows == 5_000
    # The table's bytes: at least its numeric values (x, y: 8 bytes a row each).
    assert ledger.tab_total(tab) - before == table.nbytes >= 2 * 8 * 5_000
    # A second file replaces the first in the account.
    _upload(client, "runs2.parquet", _bytes(pa.table(_base(1_000))))
    assert ledger.tab_total(tab) - before == s.results_map.table.nbytes
    gone = weakref.ref(s.results_map.table)
    del table
    s.close()
    gc.collect()
    assert gone() is None
    assert ledger.tab_total(tab) == 0 and ledger.total == 0


def test_invariant_a_table_over_the_server_budget_is_refused_naming_the_budget():
    ledger = MemoryLedger(server_budget=64 * 2**20)
    client, s = _session(ledger)
    try:
        ledger.reserve(999, "held", 64 * 2**20 - ledger.total - 10_000)  # other tabs' memory
        _upload(client, "runs.parquet", _bytes(pa.table(_base(5_000))))
        assert "cannot load runs.parquet: the server's memory budget (64 MiB" in s.status_text
        assert "load a smaller results file" in s.status_text
        assert s.results_map.table is None
    finally:
        s.close()


def test_cross_footer_codecs_read_in_python_agree_with_pyarrow():
    # Oracle: pyarrow's own metadata accessor, on valid files (on corrupt ones it can abort).
    from attitude_lab.viewer.compute.parquet_footer import chunk_codecs

    for codec in ("snappy", "zstd", "gzip", "none", "lz4", "brotli"):
        data = _bytes(pa.table(_base(300)), compression=codec, row_group_size=100)
        meta = pq.ParquetFile(pa.BufferReader(data)).metadata
        expected = [
            {meta.row_group(i).column(j).path_in_schema: meta.row_group(i).column(j).compression
             for j in range(meta.num_columns)}
            for i in range(meta.num_row_groups)
        ]  # fmt: skip
        # pyarrow names parquet.thrift's LZ4_RAW (what it writes for "lz4") "LZ4".
        got = [{k: v.replace("LZ4_RAW", "LZ4") for k, v in rg.items()} for rg in chunk_codecs(data)]
        assert got == expected, codec


def test_invariant_corrupt_results_files_end_in_a_value_error(tiny_results):
    """Seeded byte flips and cuts of a real results file, many in its footer: each one is
    read or refused with a ValueError (a pyarrow metadata accessor aborted the process on
    some; an abort here kills the test run)."""
    import random

    rng = random.Random(19)
    footer = int.from_bytes(tiny_results[-8:-4], "little") + 8
    for _ in range(600):
        b = bytearray(tiny_results)
        for _ in range(rng.choice([1, 2, 4, 16])):
            lo = len(b) - footer if rng.random() < 0.7 else 0
            b[rng.randrange(lo, len(b) - 4)] = rng.randrange(256)
        if rng.random() < 0.1:
            b = b[: rng.randrange(len(b))]
        try:
            parse_results(bytes(b))
        except ValueError:
            pass


def test_invariant_a_results_bomb_uploaded_to_a_server_is_refused_and_the_tab_lets_go(viewer):
    """End to end: a raw viser client uploads the 800 MB-decoded bomb through the Sweep results
    folder of a running server, then a real file, then goes away."""
    import asyncio

    from raw_viser_client import RawClient

    bomb = _bytes(pa.table({**_base(), "scenario_toml": _repeated(TEXT)}))
    good = _bytes(pa.table(_base(2_000)))
    label = rm.RESULTS_LABELS["upload"]

    async def go() -> None:
        before = set(viewer.sessions)
        client = await RawClient(viewer.url).connect()
        await client.wait_ready(timeout=60.0)
        session = next(s for cid, s in viewer.sessions.items() if cid not in before)
        t0 = time.perf_counter()
        await client.upload(label, "bomb.parquet", bomb)
        await client.wait_for(
            lambda: "cannot load bomb.parquet: the table decodes to more than" in client.status,
            timeout=30,
            what="refusal",
        )
        assert time.perf_counter() - t0 < RESULTS_BOMB_REFUSED_S
        assert session.results_map.table is None
        await client.upload(label, "runs.parquet", good)
        await client.wait_for(lambda: session.results_map.table is not None, what="load")
        gone = weakref.ref(session.results_map.table)
        await client.close()
        deadline = time.monotonic() + 30.0
        while not session.closed and time.monotonic() < deadline:  # the server sees it go
            await asyncio.sleep(0.05)
        assert session.closed
        gc.collect()
        assert gone() is None

    asyncio.run(asyncio.wait_for(go(), 120.0))

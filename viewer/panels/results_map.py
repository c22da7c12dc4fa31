"""The panel's ``Sweep results`` folder: load a sweep's results and open a run from its map.

A results file is one Parquet file of ``attitude sweep`` (a partition ``part-NNNNNN.parquet``
of the results directory, or the whole table written as one file). It is parsed from the
uploaded bytes (:func:`parse_results`; never a path the client chose), at most
:data:`~viewer.server.security.UPLOAD_MAX_BYTES` as a scenario upload, its columns checked with a
message naming what is missing. The file is untrusted: its footer is checked first (columns,
row groups, names, types, codecs), then only the columns the map uses are decoded, in batches
whose decoded bytes are counted against :data:`MAX_TABLE_BYTES` before any row becomes a
Python value; the loaded table counts against the tab's memory budget and goes with the tab.
Three dropdowns choose the map's x, y and colour columns (the numeric parameters and metrics);
``Show map`` turns the camera to the map: one disc per run that succeeded, on a plane of the
scene facing the camera, far from the two views.

The discs are one batched mesh (``scene.add_batched_meshes_simple``), whose clicks viser
reports with the clicked instance's index (checked in Chromium: plotly figures in the panel
report no clicks in viser 1.1.1, and plotly is not a dependency). Clicking a disc opens that
run as the tab's scenario: each row carries the run's whole scenario as TOML text (column
``scenario_toml``, :data:`sweeps.runner.SCENARIO_COLUMN`), read back with
:func:`~propagation.scenarios.scenario.load_scenario_text`; results written before that column
existed
still draw, and a click on them says why it cannot open the run. The camera then goes back
to the views; when the map is shown again a red ring marks the run opened last. ``Map colour
scale`` colours linearly or by log10 (:data:`COLOR_SCALES`; log refused for values <= 0).

While the map is shown, the session frames the map again when the canvas aspect changes (a
resize), as it does the views (:meth:`CameraFraming.reframe_if_resized
<viewer.tab.framing.CameraFraming.reframe_if_resized>`); the views asked for put the map away.

Callbacks only record requests; :meth:`ResultsMap.tick` (from the session's loop tick) draws
the map and moves the camera.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from attitude_lab.propagation.scenarios.scenario import Scenario, ScenarioError, load_scenario_text
from attitude_lab.viewer.compute.parquet_footer import FooterError, chunk_codecs
from attitude_lab.viewer.compute.text import Markdown, md
from attitude_lab.viewer.panels.tab_port import TabPort
from attitude_lab.viewer.scene.views import camera_basis
from attitude_lab.viewer.server.security import UPLOAD_MAX_BYTES, bounded_problems
from numpy.typing import NDArray

__all__ = [
    "COLOR_SCALES",
    "MAP_CENTER",
    "MAX_COLUMNS",
    "MAX_ROWS",
    "MAX_ROW_GROUPS",
    "MAX_TABLE_BYTES",
    "MAX_TEXT_BYTES",
    "READ_CODECS",
    "REQUIRED_COLUMNS",
    "RESULTS_LABELS",
    "SCENARIO_COLUMN",
    "MapPoints",
    "ResultsMap",
    "ResultsTable",
    "add_results_panel",
    "map_basis",
    "map_camera",
    "map_points",
    "parse_results",
    "scenario_of_row",
]

log = logging.getLogger(__name__)

#: Stable labels of the folder's controls (the browser tests' contract).
RESULTS_LABELS = {
    "folder": "Sweep results",
    "upload": "Load results (Parquet)",
    "x": "Map x",
    "y": "Map y",
    "color": "Map colour",
    "scale": "Map colour scale",
    "show": "Show map",
}
#: Colour scales of the map: linear in the value, or in its log10 (metrics spanning decades,
#: e.g. an attitude error from 1e-12 to 1e-3 rad; positive values only).
COLOR_SCALES = ("linear", "log")
#: Column of a run's whole scenario as TOML (the same name as :mod:`sweeps.runner` writes;
#: the viewer does not import the sweeps package, which needs Dask).
SCENARIO_COLUMN = "scenario_toml"
#: Columns every results file has (``attitude sweep`` writes them first and after the
#: parameters).
REQUIRED_COLUMNS = ("run", "status")
#: Most rows a results file may have (each is a disc of the map; 20 000 draw in one batch).
MAX_ROWS = 20_000
#: Most bytes the columns the map reads may take once decoded, counted batch by batch while
#: reading (a 1 MB file can expand a thousandfold: a text repeated on every row).
MAX_TABLE_BYTES = 64 * 2**20
#: Most columns a results file may have (a sweep writes a handful of parameters and metrics;
#: every numeric column is offered on the map's axes).
MAX_COLUMNS = 256
#: Most row groups (``attitude sweep`` writes one per partition file).
MAX_ROW_GROUPS = 256
#: Longest text of one cell [bytes] (a run's scenario TOML is a few KB).
MAX_TEXT_BYTES = 64 * 2**10
#: Characters of a run's status kept (a failed run's error message, shown on a click).
MAX_STATUS_CHARS = 300
#: Rows decoded at a time (the decoded bytes are counted after each batch).
BATCH_ROWS = 512
#: Codecs of the columns the map reads: their decompression ratio is bounded (snappy's ~22).
READ_CODECS = ("SNAPPY", "UNCOMPRESSED")
#: Bytes counted per text cell on top of its characters (a Python str's header).
_STR_OVERHEAD = 56
#: Bytes per row a loaded table holds besides its columns' values (the run's int, tuple slots).
_ROW_OVERHEAD = 64
#: Where the map lies [scene m]: behind the views' camera (never in their frame) and far to
#: its right, so the views are outside the map camera's frame for any canvas up to ~10:1
#: (their labels are drawn without depth test: the map's background would not hide them).
#: The map camera looks the same way as the views' camera, so the map is lit as they are.
MAP_DISTANCE = 200.0
MAP_OFFSET = 2000.0
MAP_CENTER = camera_basis()[0] * MAP_DISTANCE + camera_basis()[1] * MAP_OFFSET
#: Side of the map's square plot area [scene m] and a disc's radius as a fraction of it.
MAP_SIZE = 10.0
DISC_FRACTION = 0.018
_GREY = (170, 170, 170)
#: The ring around the run opened last: red, which viridis never reaches.
_RING_COLOR = (220, 30, 30)
# Viridis at 0, 0.25, 0.5, 0.75, 1 (matplotlib's table): a perceptual, colour-blind safe scale.
_VIRIDIS = np.array(
    [[68, 1, 84], [59, 82, 139], [33, 145, 140], [94, 201, 98], [253, 231, 37]], dtype=float
)
_NOT_AXES = ("run", "batch")


# --------------------------------------------------------------------------------------------
# The table (pure)
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class ResultsTable:
    """A parsed results file.

    numeric : column name -> ``(n,)`` float values (NaN for nulls), in the file's order;
    parameters : the numeric columns between ``batch`` and ``status`` (the swept values);
    metrics : the other numeric columns; status : ``(n,)`` strings; run : ``(n,)`` run numbers;
    scenarios : ``(n,)`` TOML texts (None for a failed run), or None when the file has no
    :data:`SCENARIO_COLUMN`; source : the upload's name; nbytes : what the table holds
    [bytes] (counted against the tab's memory budget while it is loaded).
    """

    numeric: dict[str, NDArray[np.float64]]
    parameters: tuple[str, ...]
    metrics: tuple[str, ...]
    status: tuple[str, ...]
    run: tuple[int, ...]
    scenarios: tuple[str | None, ...] | None
    source: str
    nbytes: int = 0

    @property
    def n_rows(self) -> int:
        return len(self.status)

    @property
    def axes(self) -> tuple[str, ...]:
        """Columns a map axis or colour can show: parameters first, then metrics."""
        return (*self.parameters, *self.metrics)


def parse_results(
    data: bytes,
    *,
    source: str = "the upload",
    max_bytes: int = UPLOAD_MAX_BYTES,
    max_rows: int = MAX_ROWS,
    max_decoded: int = MAX_TABLE_BYTES,
) -> ResultsTable:
    """Parse the bytes of a results Parquet file (``attitude sweep``'s columns).

    The schema is checked first (the footer only), then only the columns the map uses are
    decoded (``run``, ``status``, the numeric columns, :data:`SCENARIO_COLUMN`), a batch of
    :data:`BATCH_ROWS` rows at a time, their decoded bytes summed against ``max_decoded``: the
    file's own size fields are never trusted. Other columns (e.g. ``family``) are never read.

    Raises ``ValueError`` with a message naming the rule for: more than ``max_bytes`` bytes,
    bytes that are not (or not a whole) Parquet file, more than :data:`MAX_COLUMNS` columns or
    :data:`MAX_ROW_GROUPS` row groups, a column name twice, a missing required column
    (:data:`REQUIRED_COLUMNS`), a ``run`` column that is not integers or has a null, a column
    read compressed other than :data:`READ_CODECS`, no rows or more than ``max_rows``, a text
    longer than :data:`MAX_TEXT_BYTES`, more than ``max_decoded`` bytes decoded, no numeric
    column.
    """
    # pyarrow is optional (the sweeps' extra) and heavy: imported when a table is uploaded.
    import pyarrow as pa

    if len(data) > max_bytes:
        raise ValueError(
            f"the file is {len(data)} bytes; at most {max_bytes} bytes "
            f"({max_bytes / 1e6:g} MB) can be uploaded"
        )
    try:
        return _read_results(data, source=source, max_rows=max_rows, max_decoded=max_decoded)
    except UnicodeDecodeError as exc:
        raise ValueError(f"a text of the file is not UTF-8 ({exc.reason})") from None
    except (pa.ArrowException, OSError, EOFError, FooterError) as exc:
        first = (str(exc).strip().splitlines() or [type(exc).__name__])[0]
        raise ValueError(f"not a Parquet file ({first[:200]}), or not a whole one") from None


def _is_text(t: Any) -> bool:
    """A string column's arrow type (also as a dictionary of strings)."""
    import pyarrow as pa  # optional and heavy, see parse_results

    if pa.types.is_dictionary(t):
        t = t.value_type
    return bool(pa.types.is_string(t) or pa.types.is_large_string(t))


def _read_results(data: bytes, *, source: str, max_rows: int, max_decoded: int) -> ResultsTable:
    """:func:`parse_results` after the size check (pyarrow's own errors pass through)."""
    import pyarrow as pa  # optional and heavy, see parse_results
    import pyarrow.compute as pc  # (with pyarrow above)
    import pyarrow.parquet as pq  # (with pyarrow above)

    meta = pq.ParquetFile(pa.BufferReader(data)).metadata  # the footer only
    if meta.num_columns > MAX_COLUMNS:
        raise ValueError(
            f"the file has {meta.num_columns} columns; a results file may have at most "
            f"{MAX_COLUMNS}"
        )
    if meta.num_row_groups > MAX_ROW_GROUPS:
        raise ValueError(
            f"the file has {meta.num_row_groups} row groups; at most {MAX_ROW_GROUPS} "
            "(write it again as one table)"
        )
    if meta.num_rows > max_rows:  # a first refusal; the rows are counted again while reading
        raise ValueError(
            f"the file has {meta.num_rows} rows; the map shows at most {max_rows} runs"
        )
    if meta.num_rows <= 0:
        raise ValueError("the file has no rows (no run to draw)")
    schema = meta.schema.to_arrow_schema()
    names = list(schema.names)
    twice = sorted({n for n in names if names.count(n) > 1})
    if twice:
        raise ValueError(
            f"column {', '.join(map(repr, twice[:5]))} appears more than once; each column "
            "of a results file has its own name"
        )
    missing = [c for c in REQUIRED_COLUMNS if c not in names]
    if missing:
        raise ValueError(
            f"no column {', '.join(map(repr, missing))} (columns: {', '.join(names[:20])}); "
            "a results file of `attitude sweep` has run, run_id, batch, the parameters, "
            "status and the metrics"
        )
    types = {f.name: f.type for f in schema}
    if not pa.types.is_integer(types["run"]):
        raise ValueError(f"column 'run' must hold integers; got {types['run']}")
    if not _is_text(types["status"]):
        raise ValueError(f"column 'status' must hold text; got {types['status']}")
    numeric = [
        n for n in names
        if n not in _NOT_AXES and (pa.types.is_integer(types[n]) or pa.types.is_floating(types[n]))
    ]  # fmt: skip
    if not numeric:
        raise ValueError("no numeric column (parameter or metric) to draw a map of")
    texts = ["status"]
    if SCENARIO_COLUMN in names:
        t = types[SCENARIO_COLUMN]
        if not _is_text(t):
            raise ValueError(f"column {SCENARIO_COLUMN!r} must hold TOML text; got {t}")
        texts.append(SCENARIO_COLUMN)
    wanted = ["run", *texts, *numeric]
    # The codec is the one size field the reader acts on (page headers carry none): with
    # snappy a page decompresses to at most ~22 times its bytes, so a page of a 1 MB file
    # cannot decode to gigabytes before a batch is counted.
    # (Read from the footer in Python: pyarrow's accessor for it aborts the process on some
    # malformed footers.)
    for codecs in chunk_codecs(data):
        for name in wanted:
            codec = codecs.get(name)
            if codec is None:
                raise ValueError(f"the file's footer has no data for column {name!r} (corrupt)")
            if codec not in READ_CODECS:
                raise ValueError(
                    f"column {name!r} is compressed with {codec}; the map reads "
                    f"{' or '.join(c.lower() for c in READ_CODECS)} columns (pyarrow's "
                    "default, what `attitude sweep` writes)"
                )
    # Text columns are read as dictionaries: a text repeated on every row is decoded once,
    # and its length is counted per row before any row's text is made.
    pf = pq.ParquetFile(pa.BufferReader(data), read_dictionary=texts)
    # First pass: count, decoding only the run numbers and the texts' dictionaries, so a bomb
    # is refused before any of its rows becomes a Python value. A numeric value is 8 bytes
    # whatever the file says.
    decoded = 0
    rows = 0
    counted = ["run", *texts]
    for batch in pf.iter_batches(batch_size=BATCH_ROWS, columns=counted, use_threads=False):
        rows += batch.num_rows
        if rows > max_rows:
            raise ValueError(
                f"the file has more than {max_rows} rows; the map shows at most {max_rows} runs"
            )
        run = batch.column("run")
        if run.null_count:
            raise ValueError(
                f"column 'run' has {run.null_count} null value(s) (by row {rows}); every "
                "row of a results file has its run number"
            )
        decoded += 8 * (1 + len(numeric)) * batch.num_rows
        for name in texts:
            col = batch.column(name)
            lens = (
                pc.binary_length(col.dictionary).take(col.indices)
                if pa.types.is_dictionary(col.type)
                else pc.binary_length(col)
            )
            longest = pc.max(lens).as_py() or 0
            if longest > MAX_TEXT_BYTES:
                raise ValueError(
                    f"column {name!r} has a text of {longest} bytes (by row {rows}); at most "
                    f"{MAX_TEXT_BYTES} bytes each"
                )
            decoded += (pc.sum(lens).as_py() or 0) + _STR_OVERHEAD * batch.num_rows
        if decoded > max_decoded:
            raise ValueError(
                f"the table decodes to more than {max_decoded / 2**20:.0f} MiB (the limit for "
                f"a results file) by row {rows} of {meta.num_rows}; the map needs only the "
                "run, status, numeric and scenario_toml columns, their texts short"
            )
    # Second pass: the same bytes, now known to fit, as the map's values.
    run_parts: list[NDArray[np.int64]] = []
    num_parts: dict[str, list[NDArray[np.float64]]] = {n: [] for n in numeric}
    text_parts: dict[str, list[str | None]] = {n: [] for n in texts}
    for batch in pf.iter_batches(batch_size=BATCH_ROWS, columns=wanted, use_threads=False):
        run_parts.append(batch.column("run").to_numpy(zero_copy_only=False).astype(np.int64))
        for name in numeric:
            col = pc.cast(batch.column(name), pa.float64(), safe=False)
            num_parts[name].append(col.to_numpy(zero_copy_only=False).astype(float, copy=False))
        for name in texts:
            col = batch.column(name)
            if pa.types.is_dictionary(col.type):
                col = col.dictionary.take(col.indices)
            text_parts[name].extend(col.to_pylist())
    if sum(len(r) for r in run_parts) != rows:  # a corrupt column chunk
        raise ValueError("the file's columns do not have the same number of rows")
    if rows == 0:
        raise ValueError("the file has no rows (no run to draw)")
    i_status = names.index("status")
    i_batch = names.index("batch") if "batch" in names else names.index("run")
    parameters = tuple(n for n in numeric if i_batch < names.index(n) < i_status)
    metrics = tuple(n for n in numeric if n not in parameters)
    scenarios: tuple[str | None, ...] | None = None
    if SCENARIO_COLUMN in texts:
        scenarios = tuple(text_parts[SCENARIO_COLUMN])
    return ResultsTable(
        numeric={n: np.concatenate(num_parts[n]) for n in numeric},
        parameters=parameters,
        metrics=metrics,
        status=tuple("" if s is None else s[:MAX_STATUS_CHARS] for s in text_parts["status"]),
        run=tuple(int(r) for r in np.concatenate(run_parts)),
        scenarios=scenarios,
        source=source,
        nbytes=decoded + rows * _ROW_OVERHEAD,
    )


def scenario_of_row(table: ResultsTable, row: int) -> Scenario:
    """The scenario run ``row`` of ``table`` ran (its :data:`SCENARIO_COLUMN` TOML).

    ``ValueError`` naming the row when the file has no scenario column (written before it
    existed: re-run the sweep), the run failed, or its TOML does not load.
    """
    if not 0 <= row < table.n_rows:
        raise ValueError(f"row {row} is outside the table (0 .. {table.n_rows - 1})")
    run = table.run[row]
    if table.scenarios is None:
        raise ValueError(
            f"{table.source} has no {SCENARIO_COLUMN!r} column (written by an older "
            "`attitude sweep`): its runs cannot be opened; run the sweep again to get it"
        )
    text = table.scenarios[row]
    if text is None:
        raise ValueError(f"run {run} has no scenario (status: {table.status[row]})")
    try:
        return load_scenario_text(text, source=f"{table.source} run {run}")
    except ScenarioError as exc:
        raise ValueError(f"run {run}: " + "; ".join(bounded_problems(exc.problems))) from None


@dataclass(frozen=True)
class MapPoints:
    """The discs of a map: ``rows`` (k,) table rows, ``positions`` (k, 3) [scene m],
    ``colors`` (k, 3) uint8, the finite ranges ``x_range``, ``y_range``, ``c_range`` (of the
    values, also on a log scale), ``skipped`` (rows not drawn: failed runs or non-finite x/y)
    and ``color_scale`` (one of :data:`COLOR_SCALES`)."""

    rows: NDArray[np.int64]
    positions: NDArray[np.float64]
    colors: NDArray[np.uint8]
    x_range: tuple[float, float]
    y_range: tuple[float, float]
    c_range: tuple[float, float]
    skipped: int
    color_scale: str = "linear"


def map_basis() -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """``(normal, right, up)`` unit vectors (3,) of the map plane: ``normal`` points from the
    map to its camera, which looks the way the views' camera does
    (:func:`viewer.scene.views.camera_basis`); x runs along ``right``, y along ``up``."""
    return camera_basis()


def _viridis(u: NDArray[np.float64]) -> NDArray[np.uint8]:
    """``(k, 3)`` colours of ``u`` in [0, 1] (NaN: grey)."""
    out = np.empty((u.shape[0], 3), dtype=np.uint8)
    ok = np.isfinite(u)
    x = np.clip(u[ok], 0.0, 1.0) * (len(_VIRIDIS) - 1)
    i = np.minimum(x.astype(int), len(_VIRIDIS) - 2)
    f = (x - i)[:, None]
    out[ok] = np.rint(_VIRIDIS[i] * (1 - f) + _VIRIDIS[i + 1] * f).astype(np.uint8)
    out[~ok] = _GREY
    return out


def _span(v: NDArray[np.float64]) -> tuple[float, float]:
    f = v[np.isfinite(v)]
    return (float(f.min()), float(f.max())) if f.size else (math.nan, math.nan)


def _unit(v: NDArray[np.float64], lo: float, hi: float) -> NDArray[np.float64]:
    """``v`` mapped to [0, 1] over ``lo .. hi`` (a single value: 0.5)."""
    return np.full_like(v, 0.5) if not hi > lo else (v - lo) / (hi - lo)


def map_points(
    table: ResultsTable, x: str, y: str, color: str, *, color_scale: str = "linear"
) -> MapPoints:
    """Discs of the runs that succeeded with finite ``x`` and ``y``, on the map plane.

    The plane (:func:`map_basis`): x along its right, y along its up, centred on
    :data:`MAP_CENTER`, :data:`MAP_SIZE` wide. Colours: viridis over the finite range of
    ``color`` (non-finite, e.g. no flip period: grey), linear in the value or, with
    ``color_scale="log"``, in its log10 (equal ratios, equal colour steps). ``ValueError``
    naming the column for one the table does not have as a number, an unknown scale, or a
    log scale over a column with a value <= 0 among the drawn runs.
    """
    if color_scale not in COLOR_SCALES:
        raise ValueError(
            f"map colour scale must be one of {', '.join(COLOR_SCALES)}; got {color_scale!r}"
        )
    for what, name in (("x", x), ("y", y), ("colour", color)):
        if name not in table.numeric:
            raise ValueError(
                f"map {what}: {name!r} is not a numeric column of the results; "
                f"choose one of {', '.join(table.axes)}"
            )
    xs, ys, cs = table.numeric[x], table.numeric[y], table.numeric[color]
    ok = np.array([s == "ok" for s in table.status]) & np.isfinite(xs) & np.isfinite(ys)
    rows = np.flatnonzero(ok)
    xr, yr, cr = _span(xs[ok]), _span(ys[ok]), _span(np.where(np.isinf(cs), np.nan, cs)[ok])
    _normal, right, up = map_basis()
    u = _unit(xs[rows], *xr) - 0.5
    v = _unit(ys[rows], *yr) - 0.5
    positions = MAP_CENTER + MAP_SIZE * (u[:, None] * right + v[:, None] * up)
    c = np.where(np.isinf(cs[rows]), np.nan, cs[rows])
    if color_scale == "log":
        bad = c[np.isfinite(c) & (c <= 0.0)]
        if bad.size:
            raise ValueError(
                f"map colour scale log: {color!r} has {bad.size} value(s) <= 0 (smallest "
                f"{_fmt(float(bad.min()))}) among the runs drawn; a log scale needs positive "
                "values: choose linear"
            )
        with np.errstate(invalid="ignore", divide="ignore"):
            lc = np.log10(c)
        lo, hi = (math.log10(v) if math.isfinite(v) else math.nan for v in cr)
        colors = _viridis(np.where(np.isfinite(lc), _unit(lc, lo, hi), np.nan))
    else:
        colors = _viridis(np.where(np.isfinite(c), _unit(c, *cr), np.nan))
    return MapPoints(
        rows=rows.astype(np.int64),
        positions=positions,
        colors=colors,
        x_range=xr,
        y_range=yr,
        c_range=cr,
        skipped=table.n_rows - rows.size,
        color_scale=color_scale,
    )


def map_camera(
    *, aspect: float, fov_deg: float = 75.0
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Camera ``(position, look_at)`` (3,) [scene m] showing the whole map (with its labels)
    square on in a canvas of ``aspect`` (width / height) and vertical field of view
    ``fov_deg``."""
    half = 0.5 * MAP_SIZE * 1.35  # the plot area plus its labels
    tan = math.tan(math.radians(fov_deg) / 2.0)
    dist = max(half / tan, half / (tan * max(aspect, 1e-3)))
    normal = map_basis()[0]
    return MAP_CENTER + normal * dist, MAP_CENTER.copy()


def _disc(radius: float, n: int = 16) -> tuple[NDArray[np.float32], NDArray[np.int32]]:
    """A flat disc in the map plane, ``(n + 1, 3)`` vertices and ``(n, 3)`` faces."""
    _normal, right, up = map_basis()
    a = np.linspace(0.0, 2.0 * math.pi, n, endpoint=False)
    rim = radius * (np.cos(a)[:, None] * right + np.sin(a)[:, None] * up)
    verts = np.vstack([np.zeros(3), rim]).astype(np.float32)
    faces = np.array([[0, 1 + k, 1 + (k + 1) % n] for k in range(n)], dtype=np.int32)
    return verts, faces


def _ring(inner: float, outer: float, n: int = 32) -> tuple[NDArray[np.float32], NDArray[np.int32]]:
    """A flat ring (annulus) in the map plane, ``(2 n, 3)`` vertices and ``(2 n, 3)`` faces."""
    _normal, right, up = map_basis()
    a = np.linspace(0.0, 2.0 * math.pi, n, endpoint=False)
    rim = np.cos(a)[:, None] * right + np.sin(a)[:, None] * up
    verts = np.vstack([inner * rim, outer * rim]).astype(np.float32)
    k = np.arange(n)
    k1 = (k + 1) % n
    faces = np.vstack([np.stack([k, n + k, n + k1], 1), np.stack([k, n + k1, k1], 1)])
    return verts, faces.astype(np.int32)


def _fmt(x: float) -> str:
    return "-" if not math.isfinite(x) else f"{x:.4g}"


# --------------------------------------------------------------------------------------------
# The panel and its controller
# --------------------------------------------------------------------------------------------


#: Tooltips of the sweep-results controls (viser ``hint``), by label (merged into
#: viewer.panels.hints).
RESULTS_HINTS: dict[str, str] = {
    RESULTS_LABELS["upload"]: (
        "Load one results Parquet file of `attitude sweep` (a part-NNNNNN.parquet of the "
        "results directory, or the table as one file; at most 1 MB)."
    ),
    RESULTS_LABELS["x"]: "Column along the map's horizontal axis (a swept parameter or a metric).",
    RESULTS_LABELS["y"]: "Column along the map's vertical axis (a swept parameter or a metric).",
    RESULTS_LABELS["color"]: (
        "Column coloured on the map (viridis, purple low, yellow high; grey: no value, e.g. no "
        "flip period)."
    ),
    RESULTS_LABELS["scale"]: (
        "Colour scale: linear in the value, or log (equal ratios, equal colour steps) for a "
        "metric spanning decades; log needs positive values."
    ),
    RESULTS_LABELS["show"]: (
        "Turn the camera to the map; click a point to open that run as the scenario. Untick to "
        "go back to the views."
    ),
}


def add_results_panel(gui: Any) -> dict[str, Any]:
    """Add the ``Sweep results`` folder (closed by default); returns its handles: ``upload``,
    ``x``, ``y``, ``color``, ``scale``, ``show``, ``info``."""
    L, H = RESULTS_LABELS, RESULTS_HINTS
    with gui.add_folder(RESULTS_LABELS["folder"], expand_by_default=False):
        handles = {
            "upload": gui.add_upload_button(
                L["upload"], icon="upload", mime_type=".parquet", hint=H[L["upload"]]
            ),
            "x": gui.add_dropdown(L["x"], ("-",), initial_value="-", hint=H[L["x"]]),
            "y": gui.add_dropdown(L["y"], ("-",), initial_value="-", hint=H[L["y"]]),
            "color": gui.add_dropdown(L["color"], ("-",), initial_value="-", hint=H[L["color"]]),
            "scale": gui.add_dropdown(
                L["scale"], COLOR_SCALES, initial_value=COLOR_SCALES[0], hint=H[L["scale"]]
            ),
            "show": gui.add_checkbox(L["show"], False, hint=H[L["show"]]),
            "info": gui.add_markdown("No results loaded."),
        }
    return handles


class ResultsMap:
    """One tab's results map (created by its :class:`~viewer.tab.session.Session`).

    Callbacks record requests (a new table, new axes, show or hide, a clicked run);
    :meth:`tick`, called by the session's loop tick with its lock held, draws the map and moves
    the camera.
    """

    def __init__(self, session: TabPort) -> None:
        self._session = session
        self.handles: dict[str, Any] = session.gui.extra.get("results_map", {})
        self.table: ResultsTable | None = None
        self.points: MapPoints | None = None
        self.opened: list[int] = []  # runs opened from the map, newest last
        self._nodes: list[Any] = []
        self._want_draw = False
        self._want_camera: str | None = None  # "map" or "views"
        self.clicks = 0  # clicks the browser reported on the discs (diagnostics)
        self._opened_row: int | None = None  # the table row opened last (its disc is ringed)
        self._ring: Any = None  # the ring's scene node (one per drawn map)
        h = self.handles
        if not h:
            return
        h["upload"].on_upload(self._on_upload)
        for key in ("x", "y", "color", "scale"):
            if key in h:
                h[key].on_update(self._user(self._on_axes))
        h["show"].on_update(self._user(self._on_show))

    @staticmethod
    def _user(fn: Any) -> Any:
        def cb(event: Any) -> None:
            if event.client is not None:  # not our own programmatic set
                fn()

        return cb

    # ---- callbacks (record only) -----------------------------------------------------------

    def _on_upload(self, event: Any) -> None:
        f = event.target.value
        shown = str(f.name or "the upload")[:100]
        try:
            table = parse_results(bytes(f.content), source=shown)
            self.load(table)
        except ValueError as exc:  # also BudgetExceeded
            self._session.refuse_input(f"cannot load {shown}: {exc}")
        except Exception as exc:  # a file pyarrow chokes on otherwise: a message, no traceback
            log.info("results file %s not read: %s: %s", shown, type(exc).__name__, exc)
            self._session.refuse_input(
                f"cannot load {shown}: not a results file this map can read ({type(exc).__name__})"
            )

    def load(self, table: ResultsTable) -> None:
        """Show ``table``'s map (the default axes: the first two parameters, the first metric).

        The table's bytes are counted against the tab's memory budget (the ledger's ``results``
        slot, replacing the table loaded before): :class:`~viewer.compute.budget.BudgetExceeded`
        if they do not fit, the map on screen staying as it was.
        """
        s = self._session
        axes = table.axes
        params, metrics = table.parameters, table.metrics
        x = params[0] if params else axes[0]
        y = params[1] if len(params) > 1 else (metrics[0] if metrics and metrics[0] != x else x)
        c = next((m for m in metrics if m not in (x, y)), metrics[0] if metrics else x)
        with s.lock:  # held while counting, so a closing tab never keeps a table it let go
            s.hold_results(table.nbytes, what=f"the results file {table.source}")
            self.table = table
            self._opened_row = None
            h = self.handles
            for key, value in (("x", x), ("y", y), ("color", c)):
                h[key].options = axes
                h[key].value = value
            h["show"].value = True
            self._want_draw = True
            self._want_camera = "map"

    def close(self) -> None:
        """The tab closed: let go of the table and the map (their budget goes with the tab)."""
        self.table = None
        self.points = None
        self._nodes = []
        self._ring = None
        self._want_draw = False

    def _on_axes(self) -> None:
        with self._session.lock:
            if self.table is not None:
                self._want_draw = True

    def _on_show(self) -> None:
        with self._session.lock:
            shown = bool(self.handles["show"].value) and self.table is not None
            self._want_camera = "map" if shown else "views"

    def _on_click(self, event: Any) -> None:
        index = event.instance_index
        self.clicks += 1
        pts = self.points
        if pts is None or not isinstance(index, int) or not 0 <= index < len(pts.rows):
            return  # a stale click on an old map, or a forged index
        self.open_row(int(pts.rows[index]))

    def open_row(self, row: int) -> None:
        """Open table row ``row``'s run as the tab's scenario (refused with a message)."""
        s = self._session
        table = self.table
        if table is None:
            return
        try:
            scenario = scenario_of_row(table, row)
            with s.lock:
                admitted = s.admit(scenario)
        except ValueError as exc:
            s.refuse_input(f"cannot open the run: {exc}")
            return
        s.load_scenario(scenario, admitted=admitted)
        with s.lock:
            self.opened.append(table.run[row])
            self._opened_row = row
            self.handles["show"].value = False
            self._want_camera = "views"
            self.handles["info"].content = self._info(md("Opened run {run}.", run=table.run[row]))

    # ---- the loop's tick (lock held) -------------------------------------------------------

    def tick(self) -> None:
        """Draw the map and move the camera as requested (from the session's loop tick)."""
        if self._want_draw:
            self._want_draw = False
            self._draw()
        want, self._want_camera = self._want_camera, None
        if want == "map":
            self._set_visible(True)
            if not self._look_at_map():
                self._want_camera = "map"  # the browser has not reported its camera yet
        elif want == "views":
            self._set_visible(False)
            self._session.framing.set_camera(self._session.view)

    def frame_map(self) -> None:
        """Frame the map again for the canvas (the session saw its aspect change)."""
        if not self._look_at_map():
            self._want_camera = "map"

    def put_away(self) -> None:
        """The session frames the views (a view or camera frame chosen, a lecturer followed,
        a run opened): hide the map and clear ``Show map``."""
        self.handles["show"].value = False
        self._set_visible(False)

    def _info(self, lead: Markdown | None = None) -> Markdown:
        """The map's readout: the file's name, column names and run ids escaped (they come
        from the uploaded file)."""
        t, p = self.table, self.points
        if t is None or p is None:
            return Markdown("No results loaded.")
        x, y, c = (self.handles[k].value for k in ("x", "y", "color"))
        k = self._ringed()
        ringed = None if k is None else int(p.rows[k])
        text = md(
            "{lead} **{source}**: {n} runs, {shown} on the map ({skipped} failed or not "
            "finite). x {x} {x0} .. {x1}; y {y} {y0} .. {y1}; colour {c}{log} {c0} (purple) "
            ".. {c1} (yellow), grey: none. Click a point to open its run.",
            lead=lead if lead is not None else Markdown(),
            source=t.source,
            n=t.n_rows,
            shown=len(p.rows),
            skipped=p.skipped,
            x=x,
            x0=_fmt(p.x_range[0]),
            x1=_fmt(p.x_range[1]),
            y=y,
            y0=_fmt(p.y_range[0]),
            y1=_fmt(p.y_range[1]),
            c=c,
            log=" (log scale)" if p.color_scale == "log" else "",
            c0=_fmt(p.c_range[0]),
            c1=_fmt(p.c_range[1]),
        )
        if ringed is not None:
            text = md(
                "{text} The red ring marks run {run}, opened last.", text=text, run=t.run[ringed]
            )
        return Markdown(text.strip())

    def _clear(self) -> None:
        for node in self._nodes:
            try:
                node.remove()
            except Exception:  # an already removed node (tab closing)
                log.debug("removing a map node failed", exc_info=True)
        self._nodes = []
        if self._ring is not None:
            try:
                self._ring.remove()
            except Exception:  # an already removed node (tab closing)
                log.debug("removing the map's ring failed", exc_info=True)
            self._ring = None

    def _draw(self) -> None:
        table = self.table
        if table is None:
            return
        h = self.handles
        scale = str(h["scale"].value) if "scale" in h else "linear"
        try:
            pts = map_points(table, h["x"].value, h["y"].value, h["color"].value, color_scale=scale)
        except ValueError as exc:
            self._session.refuse_input(str(exc))
            if scale != "linear":  # the refused scale is not left on screen: linear, next tick
                h["scale"].value = "linear"
                self._want_draw = True
            return
        self._clear()
        self.points = pts
        if not len(pts.rows):  # e.g. an all-NaN column: the empty map is drawn, and says why
            self._session.refuse_input(
                f"no run of {table.source} can be drawn: none succeeded with a finite "
                f"{h['x'].value} and {h['y'].value}; choose other columns for the map's axes"
            )
        scene = self._session.client.scene
        normal, right, up = map_basis()
        half = 0.5 * MAP_SIZE * 1.08
        corners = [MAP_CENTER + half * (sx * right + sy * up) - 0.05 * normal
                   for sx, sy in ((-1, -1), (1, -1), (1, 1), (-1, 1))]  # fmt: skip
        self._nodes.append(
            scene.add_mesh_simple(
                "/results_map/background",
                np.array(corners, dtype=np.float32),
                np.array([[0, 1, 2], [0, 2, 3]], dtype=np.int32),
                color=(245, 245, 245),
                side="double",
                cast_shadow=False,
                receive_shadow=False,
            )
        )
        if len(pts.rows):
            verts, faces = _disc(DISC_FRACTION * MAP_SIZE)
            discs = scene.add_batched_meshes_simple(
                "/results_map/points",
                verts,
                faces,
                batched_wxyzs=np.tile([1.0, 0.0, 0.0, 0.0], (len(pts.rows), 1)),
                batched_positions=pts.positions.astype(np.float32),
                batched_colors=pts.colors,
                lod="off",
                side="double",
                material="toon3",
                cast_shadow=False,
                receive_shadow=False,
            )
            discs.on_click(self._on_click)
            self._nodes.append(discs)
            verts, faces = _ring(1.35 * DISC_FRACTION * MAP_SIZE, 1.9 * DISC_FRACTION * MAP_SIZE)
            self._ring = scene.add_mesh_simple(
                "/results_map/opened",
                verts,
                faces,
                color=_RING_COLOR,
                side="double",
                cast_shadow=False,
                receive_shadow=False,
                visible=False,
            )
        x, y, c = h["x"].value, h["y"].value, h["color"].value
        edge = 0.5 * MAP_SIZE * 1.12
        labels = (
            ("title", f"{y} vs {x}; colour {c}", up * (edge + 0.4), "bottom-center"),
            ("x_name", x, -up * (edge + 0.4), "top-center"),
            ("x_min", _fmt(pts.x_range[0]), -up * edge - right * half, "top-left"),
            ("x_max", _fmt(pts.x_range[1]), -up * edge + right * half, "top-right"),
            ("y_name", y, -right * (edge + 0.3), "center-right"),
            ("y_min", _fmt(pts.y_range[0]), -right * edge - up * half, "bottom-right"),
            ("y_max", _fmt(pts.y_range[1]), -right * edge + up * half, "top-right"),
        )
        for key, text, offset, anchor in labels:
            self._nodes.append(
                scene.add_label(
                    f"/results_map/{key}", str(text), position=MAP_CENTER + offset, anchor=anchor
                )
            )
        self._set_visible(bool(h["show"].value))
        h["info"].content = self._info()

    def _ringed(self) -> int | None:
        """Index of the opened run's disc on the drawn map, or None (none opened, not drawn)."""
        pts, row = self.points, self._opened_row
        if pts is None or row is None:
            return None
        hit = np.flatnonzero(pts.rows == row)
        return int(hit[0]) if hit.size else None

    def _set_visible(self, shown: bool) -> None:
        for node in self._nodes:
            node.visible = shown
        if self._ring is not None:
            k = self._ringed()
            if k is not None and self.points is not None:
                # Just in front of the disc (towards the camera), so it is drawn over its rim.
                self._ring.position = self.points.positions[k] + 0.02 * map_basis()[0]
            self._ring.visible = shown and k is not None

    def _look_at_map(self) -> bool:
        """Turn the camera to the map, framed for the canvas; False if the browser has not
        reported its camera yet."""
        try:
            cam = self._session.client.camera
            fov_deg, aspect = float(np.degrees(cam.fov)), float(cam.aspect)
        except (AssertionError, ValueError, AttributeError):  # camera not reported yet
            return False
        position, look_at = map_camera(aspect=aspect, fov_deg=fov_deg)
        try:
            cam.up_direction = (0.0, 0.0, 1.0)
            cam.position = position
            cam.look_at = look_at
        except (AssertionError, ValueError):
            log.debug("camera not ready", exc_info=True)
            return False
        self._session.framing.framed_map(aspect)
        return True

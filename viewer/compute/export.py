"""Exports built off the GUI path: chunked, cancellable, the same bytes as the library writes.

The export jobs a tab hands to the compute pool (:class:`CsvExport`, :class:`AemExport`): their
text is formatted in pure Python, seconds for the largest runs, which would hold the server's
GIL; they run in a worker process of :class:`viewer.compute.pool.ComputePool`.

:func:`csv_bytes` produces exactly ``Trajectory.to_csv_text(...).encode()`` (header row, then
``repr`` of every value, ``\\r\\n`` line ends as :mod:`csv` writes them) but a few thousand rows
at a time, checking a cancel token between chunks, so a tab that closes stops its export within
one chunk; a chunk is formatted with one ``str.join`` rather than through :mod:`csv` value by
value.
"""

from __future__ import annotations

import csv
import io
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from attitude_lab.propagation.core.limits import CancelToken, check_cancel
from attitude_lab.propagation.core.trajectory import Trajectory
from attitude_lab.propagation.io.aem import write_run_aem
from attitude_lab.propagation.scenarios.scenario import Scenario

__all__ = [
    "CHUNK_ROWS",
    "LIGHT_EXPORT_SAMPLES",
    "AemExport",
    "CsvExport",
    "aem_bytes",
    "csv_bytes",
]

#: CSV exports of more samples than this go to the heavy lane (an export's cost grows with
#: its samples; ``benchmarks/bench_exports.py`` times one, figures in docs/benchmarks.md).
LIGHT_EXPORT_SAMPLES = 10_000
#: Rows formatted between two checks of the cancel token: a few ms of CPU, so that a heavy
#: lane's export (run at a raised niceness, so slow under load) still sees a cancel soon.
CHUNK_ROWS = 512


def csv_bytes(
    traj: Trajectory,
    *,
    sequence: str = "123",
    unwrap: bool = False,
    cancel: CancelToken | None = None,
    chunk_rows: int = CHUNK_ROWS,
) -> bytes:
    """The trajectory CSV of :meth:`Trajectory.to_csv_text` as UTF-8 bytes, built in chunks.

    ``cancel``: a token with ``is_set()``; once set, raises
    :class:`~propagation.core.limits.PropagationCancelled` at the next chunk.
    """
    if chunk_rows < 1:
        raise ValueError(f"chunk_rows must be >= 1; got {chunk_rows}")
    cols = traj.columns(sequence, unwrap=unwrap)
    head = io.StringIO()
    csv.writer(head).writerow(cols.keys())
    table: Any = np.column_stack(list(cols.values()))
    del cols
    out = io.BytesIO()
    out.write(head.getvalue().encode())
    n = table.shape[0]
    for start in range(0, n, chunk_rows):
        check_cancel(cancel)
        rows = table[start : start + chunk_rows].tolist()  # Python floats: repr as csv does
        text = "".join(",".join(map(repr, row)) + "\r\n" for row in rows)
        out.write(text.encode())
    check_cancel(cancel)
    return out.getvalue()


def aem_bytes(
    scenario: Scenario,
    trajectory: Trajectory,
    *,
    ref_frame_a: str = "EME2000",
    cancel: CancelToken | None = None,
) -> bytes:
    """The trajectory as a CCSDS AEM (KVN, ADM 2.0), the bytes ``attitude propagate --out
    run.aem`` writes for it: ``q_BN`` (N, 4) unchanged as ``Q1 Q2 Q3 QC``, time 0 at the
    scenario's epoch, ``OBJECT_NAME`` its name in upper case (docs/conventions.md, "CCSDS AEM").

    ``cancel``: checked every :data:`propagation.io.aem.CANCEL_EVERY` samples
    (:class:`~propagation.core.limits.PropagationCancelled`). A name or epoch the AEM cannot carry
    raises ``ValueError`` naming it.
    """
    with tempfile.TemporaryDirectory(prefix="attitude-aem-") as tmp:
        path = Path(tmp) / "run.aem"
        write_run_aem(path, scenario, trajectory, ref_frame_a=ref_frame_a, cancel=cancel)
        return path.read_bytes()


@dataclass(frozen=True)
class CsvExport:
    """A trajectory's CSV export (:func:`csv_bytes`) as a pool job: its text is built in pure
    Python, seconds for the largest runs, which would hold the server's GIL."""

    trajectory: Trajectory
    sequence: str = "123"
    unwrap: bool = False
    #: Its arguments are a whole trajectory: see :meth:`viewer.compute.pool._Lane.flush`.
    large_arguments = True

    @property
    def heavy(self) -> bool:
        """Runs in the pool's heavy lane (more than :data:`LIGHT_EXPORT_SAMPLES` samples)."""
        return len(self.trajectory) > LIGHT_EXPORT_SAMPLES

    def __call__(self, cancel: CancelToken | None = None) -> bytes:
        return csv_bytes(self.trajectory, sequence=self.sequence, unwrap=self.unwrap, cancel=cancel)


@dataclass(frozen=True)
class AemExport:
    """A run's CCSDS AEM file (:func:`aem_bytes`) as a pool job: its text is formatted in pure
    Python too."""

    scenario: Scenario
    trajectory: Trajectory
    large_arguments = True  # see CsvExport

    @property
    def heavy(self) -> bool:
        """Runs in the pool's heavy lane (as :attr:`CsvExport.heavy`)."""
        return len(self.trajectory) > LIGHT_EXPORT_SAMPLES

    def __call__(self, cancel: CancelToken | None = None) -> bytes:
        return aem_bytes(self.scenario, self.trajectory, cancel=cancel)

"""Exports built off the GUI path: chunked, cancellable, the same bytes as the library writes.

:func:`csv_bytes` produces exactly ``Trajectory.to_csv_text(...).encode()`` (header row, then
``repr`` of every value, ``\\r\\n`` line ends as :mod:`csv` writes them) but a few thousand rows
at a time, checking a cancel token between chunks, so a tab that closes stops its export within
one chunk; a chunk is formatted with one ``str.join`` rather than through :mod:`csv` value by
value.
"""

from __future__ import annotations

import csv
import io
from typing import Any

import numpy as np
from attitude_lab.propagation.core.limits import CancelToken, check_cancel
from attitude_lab.propagation.core.trajectory import Trajectory

__all__ = ["CHUNK_ROWS", "csv_bytes"]

#: Rows formatted between two checks of the cancel token.
CHUNK_ROWS = 4096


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

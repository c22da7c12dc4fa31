"""Helpers of the tests that run the ``attitude`` command in-process."""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np

from attitude_lab.cli.main import main


def run_cli(argv, capsys) -> tuple[int, str, str]:
    """``attitude ARGV`` in this process: ``(status, stdout, stderr)`` (``argv`` items as text)."""
    rc = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return rc, out, err


def read_csv(path: Path) -> tuple[list[str], np.ndarray]:
    """The header and the rows (as floats) of a CSV the command wrote."""
    with open(path, newline="", encoding="utf-8") as fh:
        rows = list(csv.reader(fh))
    return rows[0], np.array(rows[1:], dtype=float)

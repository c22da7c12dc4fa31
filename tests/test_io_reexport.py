"""``propagation.io`` re-exports the CCSDS AEM reader and writer and the atomic writes
(``propagation.core.atomic``, which ``propagation.io.aem`` and the trajectory import directly, so
no import order is circular)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import attitude_lab.propagation.core.atomic as atomic
import attitude_lab.propagation.io as io
import attitude_lab.propagation.io.aem as aem
import pytest

ROOT = Path(__file__).resolve().parents[1]


def test_invariant_io_names_are_the_aem_objects():
    assert io.read_aem is aem.read_aem and io.write_aem is aem.write_aem
    assert io.atomic_write is atomic.atomic_write and io.atomic_path is atomic.atomic_path
    assert io.AemError is aem.AemError and issubclass(io.AemError, ValueError)
    assert {"read_aem", "write_aem", "AemError"} <= set(io.__all__) <= set(dir(io))
    with pytest.raises(AttributeError, match="has no attribute 'no_such_name'"):
        io.no_such_name  # noqa: B018


@pytest.mark.parametrize(
    "first",
    [
        "import attitude_lab.propagation.io.aem",
        "from attitude_lab.propagation.io import read_aem",
        "import attitude_lab.propagation",
    ],
)
def test_invariant_no_circular_import_whichever_module_comes_first(first):
    code = (
        f"{first}\n"
        "from attitude_lab.propagation.io import AemError, read_aem, write_aem\n"
        "import attitude_lab.propagation.io.aem as aem\n"
        "assert read_aem is aem.read_aem and write_aem is aem.write_aem\n"
        "print(read_aem.__module__, AemError.__module__)\n"
    )
    done = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, timeout=120
    )
    assert done.returncode == 0, done.stderr
    assert done.stdout.split() == [
        "attitude_lab.propagation.io.aem",
        "attitude_lab.propagation.io.aem",
    ]

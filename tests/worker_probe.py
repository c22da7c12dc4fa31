"""A pool job that reports what a compute worker process has imported (tests/test_compute_pool.py).

Module-level, so it pickles by reference; it imports nothing itself, so the worker's
``sys.modules`` is what the compute side and the pool loaded.
"""

from __future__ import annotations

import sys


def loaded_modules(cancel: object = None) -> list[str]:
    """The names in this process's ``sys.modules`` (``cancel``: the pool's token, unused)."""
    return sorted(sys.modules)

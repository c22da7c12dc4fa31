"""A pool job that reports what a compute worker process has imported (tests/test_compute_pool.py).

Module-level, so it pickles by reference; it imports nothing itself, so the worker's
``sys.modules`` is what the compute side and the pool loaded.
"""

from __future__ import annotations

import sys


def loaded_modules(cancel: object = None) -> list[str]:
    """The names in this process's ``sys.modules`` (``cancel``: the pool's token, unused)."""
    return sorted(sys.modules)


class AnnounceThenRun:
    """A pool job that writes its worker's pid to ``announce`` and waits for ``release`` to
    exist before it runs ``job`` (so a test knows which worker holds it, and that it is still
    running when a worker is killed). Module-level: pickles by reference."""

    def __init__(self, job: object, announce: str, release: str) -> None:
        self.job = job
        self.announce = announce
        self.release = release

    def __call__(self, cancel: object = None) -> object:
        import os  # here: the probe's imports stay out of loaded_modules' answer
        import time

        with open(self.announce, "w") as fh:
            fh.write(str(os.getpid()))
        deadline = time.monotonic() + 120.0
        while not os.path.exists(self.release) and time.monotonic() < deadline:
            time.sleep(0.01)
        return self.job(cancel)  # type: ignore[operator]

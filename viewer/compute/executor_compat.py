"""The compute side's one adapter to private internals of ``concurrent.futures``.

:class:`concurrent.futures.ProcessPoolExecutor` keeps its pipes and its manager thread
private; the pool reaches two of them, only here (the compute layer is below
``viewer/server/viser_compat.py``, which declares both as ``Internal`` s, probes them at
start and names this module as their one user). Each function degrades to "not available"
when an internal is missing, and the pool then does without (module docstring of
:mod:`viewer.compute.pool`).
"""

from __future__ import annotations

import concurrent.futures as cf
import threading
from typing import Any

__all__ = ["manager_thread", "pipe_readers"]


def pipe_readers(pool: cf.ProcessPoolExecutor) -> list[Any]:
    """The reading ends (``multiprocessing`` connections) of the pool's request and result
    pipes; empty when the executor keeps them elsewhere.

    Internal: ``ProcessPoolExecutor._call_queue/_result_queue._reader`` (hook ``pool_pipes``).
    """
    readers = []
    for queue_name in ("_result_queue", "_call_queue"):
        reader = getattr(getattr(pool, queue_name, None), "_reader", None)
        if reader is not None:
            readers.append(reader)
    return readers


def manager_thread(pool: cf.ProcessPoolExecutor) -> threading.Thread | None:
    """The pool's manager thread (``shutdown()`` forgets it), None when there is none.

    Internal: ``ProcessPoolExecutor._executor_manager_thread`` (hook ``pool_join``).
    """
    thread = getattr(pool, "_executor_manager_thread", None)
    return thread if isinstance(thread, threading.Thread) else None

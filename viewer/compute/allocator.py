"""The C allocator of a serving or computing process: freed trajectories go back to the OS.

Used by the server (:mod:`viewer.app`) and by every compute worker process
(:mod:`viewer.compute.pool`); glibc only, a no-op elsewhere.
"""

from __future__ import annotations

import contextlib
import ctypes
import ctypes.util
import sys
from typing import Any

__all__ = ["configure_allocator", "release_free_memory"]

#: glibc ``mallopt`` parameters (malloc.h): M_MMAP_THRESHOLD, M_ARENA_MAX.
_M_MMAP_THRESHOLD, _M_ARENA_MAX = -3, -8


def _libc() -> Any:
    libc_name = ctypes.util.find_library("c")
    if not libc_name or not sys.platform.startswith("linux"):
        return None
    try:
        return ctypes.CDLL(libc_name)
    except OSError:
        return None


def configure_allocator() -> None:
    """Make freed trajectories go back to the OS (glibc; a no-op elsewhere).

    Two glibc defaults keep a server's memory at its peak after big tabs close: the mmap
    threshold grows after the first large free (so later large arrays land on the heap, which
    is rarely trimmed), and every compute thread may get its own arena. Fixing the threshold at
    256 KiB (numpy arrays of trajectories are always mmapped and unmapped on free) and using
    at most 2 arenas brings the resident memory back to its baseline (tests/test_memory.py).
    """
    libc = _libc()
    if libc is None:
        return
    with contextlib.suppress(AttributeError):
        libc.mallopt(_M_MMAP_THRESHOLD, 256 * 1024)
        libc.mallopt(_M_ARENA_MAX, 2)


def release_free_memory() -> None:
    """Give freed heap memory back to the OS (glibc ``malloc_trim``; a no-op elsewhere).

    Large trajectories are freed when a tab closes, but glibc keeps freed heap pages mapped
    (and raises its mmap threshold after the first big free), so without this the server's
    resident memory would stay at its peak.
    """
    libc = _libc()
    if libc is not None:
        with contextlib.suppress(AttributeError):
            libc.malloc_trim(0)

"""Whether a process still runs, by pid: used to tell a dead writer's or worker's leftovers
from a live one's (:mod:`propagation.core.atomic`'s ``.part`` files, the compute pool's lost
jobs)."""

from __future__ import annotations

import os
from pathlib import Path

__all__ = ["process_gone"]


def process_gone(pid: int) -> bool:
    """True when no process ``pid`` runs any more (none exists, or it is a zombie).

    A process of another user exists (``kill`` is refused): it is not gone. A zombie has ended
    and only waits for its parent to collect its status (Linux ``/proc``; elsewhere a zombie
    counts as running).
    """
    if pid <= 0:
        return False
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return True
    except OSError:
        return False  # exists (another user's) or cannot tell
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except (OSError, IndexError):
        return False
    return state in ("Z", "X")

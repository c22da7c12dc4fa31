"""How a tab says no: a refusal in the status line, a pop-up at most once a second, one log line.

A flood of bad values (a slider dragged through an unphysical range, a script) must not flood
the page or the server's log: the status line always shows the newest refusal, the pop-up and
the log line are rate-limited.
"""

from __future__ import annotations

import logging
import math
import time
from typing import Any

from attitude_lab.viewer.compute.text import md
from attitude_lab.viewer.server.security import RateLimitedLog, bounded_problems

__all__ = ["MAX_REFUSAL_CHARS", "NOTICE_INTERVAL_S", "Refusals"]

log = logging.getLogger(__name__)

#: Longest refusal shown in the status line and the pop-up [characters].
MAX_REFUSAL_CHARS = 2000
#: Pop-ups for refusals at most this often [s] (the status line always shows the newest).
NOTICE_INTERVAL_S = 1.0


class Refusals:
    """The refusals of one tab (``client``, its status markdown ``status``, ``tab`` its id)."""

    def __init__(self, client: Any, status: Any, tab: int) -> None:
        self._client, self._status, self._tab = client, status, tab
        self._log = RateLimitedLog(log)
        self._last_notice = -math.inf

    def show(self, message: str | list[str]) -> str:
        """Show a refusal (at most ~20 problems listed); returns the status line's text."""
        if not isinstance(message, str):
            message = "; ".join(bounded_problems(message))
        elif len(message) > MAX_REFUSAL_CHARS:
            message = message[:MAX_REFUSAL_CHARS] + "…"
        text = f"Refused: {message}. The last valid state stays on screen."
        self._status.content = md("⚠️ **{text}**", text=text)
        self._log.log(logging.INFO, "refused", f"client {self._tab}: refused: {message}")
        now = time.monotonic()
        if now - self._last_notice < NOTICE_INTERVAL_S:
            return text  # a flood of bad values: the status line says it, one pop-up is enough
        self._last_notice = now
        try:
            self._client.add_notification(
                "Input refused", message, color="red", auto_close_seconds=6.0
            )
        except Exception:  # a closing tab must not break the callback
            log.debug("notification failed", exc_info=True)
        return text

"""Work limits and cancellation, shared by every propagation method.

Every method bounds its work (a step or evaluation budget) and raises
:class:`WorkLimitExceeded` with a message naming the limit and what to change. Every method
accepts ``cancel``: any object with ``is_set() -> bool`` (e.g. :class:`threading.Event`);
a method checks it often enough to stop within about 0.1 s of it being set and then raises
:class:`PropagationCancelled`.
"""

from __future__ import annotations

from typing import Protocol

__all__ = [
    "CancelToken",
    "PropagationCancelled",
    "WorkLimitExceeded",
    "check_cancel",
]


class CancelToken(Protocol):
    """Anything with ``is_set()``; :class:`threading.Event` is the usual one."""

    def is_set(self) -> bool: ...


class WorkLimitExceeded(ValueError):
    """A propagation would exceed (or exceeded) its work limit; the message says which."""


class PropagationCancelled(Exception):
    """The caller's cancel token was set while a propagation ran."""


def check_cancel(cancel: CancelToken | None) -> None:
    """Raise :class:`PropagationCancelled` if ``cancel`` is set (``None``: never)."""
    if cancel is not None and cancel.is_set():
        raise PropagationCancelled("propagation cancelled")

"""Imported by the compute processes' fork server (:mod:`viewer.compute.pool`) only.

It imports the compute modules and runs one small compute of the default scenario, with the
reference and the Poinsot data, so the compiled kernels are loaded once in the fork server and
every worker forked from it starts warm. A failure here only costs the workers that warm-up.

It also makes a worker that starts after its server has stopped end quietly: a Ctrl-C in the
server's first seconds (while this module still runs) leaves a worker that the fork server
forks only afterwards, and that worker finds its server's queues gone (their semaphores
unlinked at the server's exit); the fork server would print that ``FileNotFoundError`` to the
terminal the server shared with it. Workers inherit this process's ``sys.excepthook``.
"""

from __future__ import annotations

import logging
import os
import sys
import time
from types import TracebackType

from attitude_lab.propagation.core.processes import process_gone
from attitude_lab.propagation.scenarios.scenario import DEFAULT_PRESET, load_scenario
from attitude_lab.viewer.compute.pool import ComputeRequest, compute_prepared

#: Longest a worker whose server's queues are gone waits for the server to end [s].
GONE_WAIT_S = 10.0
#: The server: the fork server's parent (this module runs in the fork server). 1 when the
#: server had already ended as the fork server started (its orphans go to init).
_SERVER_PID = os.getppid()
_report = sys.excepthook


def _server_gone() -> bool:
    return _SERVER_PID <= 1 or process_gone(_SERVER_PID)


def _quiet_once_the_server_is_gone(
    kind: type[BaseException], exc: BaseException, tb: TracebackType | None
) -> None:
    if issubclass(kind, FileNotFoundError):
        # The server's queues are gone: it is exiting (their semaphores are unlinked by its
        # exit handlers, just before it ends).
        deadline = time.monotonic() + GONE_WAIT_S
        while not _server_gone() and time.monotonic() < deadline:
            time.sleep(0.05)
    if _server_gone():
        return  # a worker forked after its server stopped: nobody is left to serve
    _report(kind, exc, tb)


def _warm_up() -> None:
    try:
        scenario = load_scenario(DEFAULT_PRESET)
        compute_prepared(ComputeRequest(scenario, poinsot=True, reference=True))
    except Exception:  # never take the fork server down over a warm-up
        logging.getLogger(__name__).debug("compute warm-up failed", exc_info=True)


sys.excepthook = _quiet_once_the_server_is_gone
_warm_up()

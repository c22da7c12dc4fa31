"""A tab's compute requests and their answers: what is asked of the compute, what is shown.

:class:`TabCompute` holds the tab's :class:`~viewer.compute.worker.LatestOnlyRunner`, which
computes only the newest :class:`~viewer.compute.budget.AdmittedChange`, on the tab's compute
thread with :func:`run_compute` (in a worker process of the app's pool when there is one) and
superseded ones cancelled; it delivers the answer under the tab's lock: the result to the
scene (the shown trajectory replaces the old one in the server's memory account), or the
refusal :func:`error_message` says.
"""

from __future__ import annotations

import contextlib
import logging
import time
from typing import Any, Protocol

from attitude_lab.propagation.core.limits import CancelToken, PropagationCancelled
from attitude_lab.propagation.methods.base import MethodNotApplicable
from attitude_lab.viewer.compute.budget import (
    HELD_BYTES_PER_SAMPLE,
    AdmittedChange,
    BudgetExceeded,
    MemoryLedger,
)
from attitude_lab.viewer.compute.display import Prepared
from attitude_lab.viewer.compute.pool import ComputePool, ComputeRequest, compute_prepared
from attitude_lab.viewer.compute.worker import ComputeOutcome, LatestOnlyRunner
from attitude_lab.viewer.panels.tab_port import TabPort

__all__ = ["TabCompute", "error_message", "run_compute"]

log = logging.getLogger(__name__)


def run_compute(
    change: AdmittedChange,
    cancel: CancelToken,
    *,
    pool: ComputePool | None,
    euler_sequence: str,
    unwrap: bool,
    poinsot: bool,
    reference: bool,
) -> Prepared:
    """The display data of ``change`` (the tab's compute thread).

    ``poinsot``: the tab shows the Poinsot view (else its data is built when it is picked);
    ``reference``: also the reference solution. The change's one work estimate goes with the
    request (the reference's pricing, the propagation) and picks the pool's lane.
    """
    request = ComputeRequest(
        change.scenario,
        euler_sequence=euler_sequence,
        unwrap=unwrap,
        poinsot=poinsot,
        reference=reference,
        estimate=change.estimate,
    )
    if pool is None:
        return compute_prepared(request, cancel)
    # This thread waits without the GIL; the worker process computes.
    return pool.run(request, cancel, heavy=change.niceness > 0)


def error_message(err: BaseException, method: str) -> str:
    """What the status line says of a compute that raised ``err`` (unexpected ones logged)."""
    if isinstance(err, MethodNotApplicable):
        return f"method '{method}' cannot run this scenario: {err}"
    if isinstance(err, ValueError):
        return str(err)
    log.error("propagation failed", exc_info=err)
    return f"propagation failed ({type(err).__name__}: {err})"


class ComputingTab(TabPort, Protocol):
    """What the compute's delivery sets on its tab, beyond :class:`TabPort`."""

    last_update_latency_s: float

    @property
    def ready(self) -> Any: ...

    def revert_to_shown(self) -> None: ...


class TabCompute:
    """The compute of one tab (see the module docstring).

    ``reference``: the tab's reference controller (whether to compute the reference);
    ``ledger`` / ``tab_id``: the server's memory account; ``pool``: the app's worker
    processes, or None to compute on the tab's compute thread.
    """

    def __init__(
        self,
        tab: ComputingTab,
        *,
        reference: Any,
        ledger: MemoryLedger,
        tab_id: int,
        pool: ComputePool | None,
    ) -> None:
        self._tab, self._reference = tab, reference
        self._ledger, self._tab_id, self._pool = ledger, tab_id, pool
        self.shown_seq = 0  # newest request whose outcome (result or error) is on screen
        self.started: float | None = None  # perf_counter() when the computes began
        self.runner: LatestOnlyRunner[AdmittedChange, Prepared] = LatestOnlyRunner(
            self._compute,
            self._on_result,
            on_start=self._on_start,
            cancellable=True,
            niceness=lambda change: change.niceness,
            name=f"compute-{tab_id}",
        )

    def _compute(self, change: AdmittedChange, cancel: CancelToken) -> Prepared:
        g = self._tab.gui
        return run_compute(
            change,
            cancel,
            pool=self._pool,
            euler_sequence=g.euler_sequence.value,
            unwrap=bool(g.unwrap.value),
            poinsot=self._tab.view == "poinsot",  # else built when the view is picked
            reference=self._reference.enabled,
        )

    def _on_start(self, seq: int) -> None:
        # From the first of a chain of superseding computes until a result is shown: changes
        # every 0.1 s would otherwise restart the clock and never show "Computing…".
        if self.started is None:
            self.started = time.perf_counter()

    def _on_result(self, outcome: ComputeOutcome[AdmittedChange, Prepared]) -> None:
        tab = self._tab
        with tab.ready:
            self.started = None
            if tab.closed:
                return
            try:
                if isinstance(outcome.error, PropagationCancelled):
                    pass  # superseded at the last moment: the newer request follows
                elif outcome.error is not None:
                    self._ledger.release(self._tab_id, "compute")
                    tab.gui.progress.visible = False
                    tab.refuse_input(error_message(outcome.error, outcome.settings.scenario.method))
                    if outcome.seq >= self.runner.latest_seq and tab.trajectory is not None:
                        tab.revert_to_shown()  # nothing newer is queued
                else:
                    self._show(outcome)
            except Exception:  # never leave wait_ready hanging on a display error
                log.exception("display update failed")
            finally:
                self.shown_seq = max(self.shown_seq, outcome.seq)
                tab.ready.notify_all()

    def _show(self, outcome: ComputeOutcome[AdmittedChange, Prepared]) -> None:
        result = outcome.result
        assert result is not None
        # The shown trajectory replaces the old one in the server's account.
        self._ledger.release(self._tab_id, "compute")
        with contextlib.suppress(BudgetExceeded):
            n = len(result.trajectory)
            self._ledger.reserve(self._tab_id, "held", n * HELD_BYTES_PER_SAMPLE)
        delivered = time.perf_counter()
        self._tab.show_prepared(result)
        shown = time.perf_counter()
        self._tab.last_update_latency_s = shown - outcome.requested_at
        # Where a change's latency goes (benchmarks/bench_classroom.py reads it).
        log.debug(
            "change shown: waited %.1f ms, computed %.1f ms (method %.1f ms), shown in %.1f ms",
            (delivered - outcome.requested_at - outcome.compute_s) * 1e3,
            outcome.compute_s * 1e3,
            result.compute_s * 1e3,
            (shown - delivered) * 1e3,
        )

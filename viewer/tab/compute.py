"""A tab's compute requests and their answers: what is asked of the compute, what a failure says.

The session's :class:`~viewer.compute.worker.LatestOnlyRunner` computes the newest
:class:`~viewer.compute.budget.AdmittedChange` on the tab's compute thread with
:func:`run_compute` (in a worker process of the app's pool when there is one) and shows the
answer; a failed compute is shown as :func:`error_message` says.
"""

from __future__ import annotations

import logging

from attitude_lab.propagation.core.limits import CancelToken
from attitude_lab.propagation.dispatch import MethodNotApplicable
from attitude_lab.viewer.compute.budget import AdmittedChange
from attitude_lab.viewer.compute.display import Prepared
from attitude_lab.viewer.compute.pool import ComputePool, ComputeRequest, compute_prepared

__all__ = ["error_message", "run_compute"]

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

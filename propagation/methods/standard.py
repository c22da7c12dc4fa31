"""Patera's comparison method ``"standard"``: a product of incremental Euler-vector rotations.

Patera eqs. 75-76 (Section 6) and 81-82 (Section 7): the rate vector is held fixed over each
step ``dt = 1 / frequency_hz``, each step is the rotation ``R(ΔΘ_i, ΔΘ_i)`` by the Euler vector
``ΔΘ_i = omega_i dt``, and the attitude is the product ``U = Π_i R(ΔΘ_i, ΔΘ_i)``. It ignores
the turning of ``omega`` within a step, which is the coning error Patera's slewing method
removes; it exists here to show that error (``benchmarks/patera_experiments.py``, Figs. 5-6).

Sampling and order of accuracy
------------------------------
``sample="start"`` (default; the paper holds the rate "constant over the time step" and the
natural reading for a stream of rate samples is the value at the start of each step) uses
``omega_i = omega(t_i)``; ``sample="midpoint"`` uses ``omega(t_i + dt/2)``.

* The midpoint product is the exponential midpoint rule: local error ``O(dt^3)`` (the
  neglected commutator ``(1/24)[omega, omega_dot] dt^3``, the coning term), global error
  ``O(dt^2) T``: **second order**.
* The start-sampled product on ``omega(t)`` is *identical* to the midpoint product on the
  shifted history ``omega(t - dt/2)``. The shift changes the attitude at ``T`` by the bounded
  rotation vector ``(dt/2) (w(0) - w(T))`` to first order, ``w = R(q) omega_B`` the rate in
  inertial components. So the global error is that **first-order** term (it vanishes only when
  ``w(T) = w(0)``) plus the second-order secular coning drift. The tests measure
  both slopes (``tests/test_standard.py``), and the first-order term against this formula.

Frames (:mod:`propagation.core.patera_frames`; derived in :mod:`propagation.methods.slewing`,
"Frames and
signs"): with body rates
(eqs. 81-82, ``reference="body_to_inertial"``) ``q(T) = q(0) ⊗ Π_i exp(omega_i dt)``, i.e.
``quat_from_rotvec(omega_i dt)`` multiplied in time order. Eq. 76 of Section 6 references
inertial to body (``reference="inertial_to_body"``): each factor is
``quat_from_rotvec(-ΔΘ_i)``; that product converges to eq. 77.

Step size on an arbitrary output grid: each output interval ``[t_k, t_k+1]`` is split into
``n_k = ceil((t_k+1 - t_k) frequency_hz)`` equal steps, so a whole number of increments lands
on every output time (``dt`` is ``1/frequency_hz`` exactly when the output step is a multiple
of it, as in all of the paper's experiments).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

import numpy as np
from attitude_lab.propagation.core.limits import (
    CancelToken,
    Cost,
    WorkInputs,
    check_cancel,
    check_max_steps,
    float_option,
    product,
    resolve_max_steps,
)
from attitude_lab.propagation.core.patera_frames import (
    BODY_TO_INERTIAL,
    check_reference,
    paper_rotation,
)
from attitude_lab.propagation.core.quaternion import (
    quat_cumprod,
    quat_multiply,
    quat_normalize,
    quat_reduce,
)
from attitude_lab.propagation.methods.base import MethodResult, Problem
from attitude_lab.propagation.methods.rate_history import (
    RATE_RTOL,
    SECONDS_PER_STEP,
    history_steps,
    rate_history,
)
from numpy.typing import ArrayLike, NDArray

__all__ = [
    "DEFAULT_FREQUENCY_HZ",
    "MAX_INCREMENTS",
    "increment_product",
    "increments_per_interval",
    "run",
]

#: Default integration frequency [Hz] of the increments (the lowest of the paper-style sweeps).
DEFAULT_FREQUENCY_HZ = 1000.0
#: Largest total number of increments accepted (about a minute of work on one core).
MAX_INCREMENTS = 200_000_000
#: Increments evaluated per vectorised batch (memory: ~100 bytes each); also the interval
#: between cancel checks (~50 ms of work).
_CHUNK = 1 << 17
_SAMPLES = {"start": 0.0, "midpoint": 0.5}


def _check_frequency(frequency_hz: Any) -> float:
    try:
        f = float(frequency_hz)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"frequency_hz must be a positive number; got {frequency_hz!r}") from exc
    if not np.isfinite(f) or f <= 0.0:
        raise ValueError(f"frequency_hz must be a positive number of Hz; got {frequency_hz!r}")
    return f


def increments_per_interval(
    t: ArrayLike, frequency_hz: float, *, max_steps: int | None = None
) -> NDArray[np.int64]:
    """Number of increments ``n_k`` ``(N-1,)`` in each output interval: ``ceil(span * f)``.

    A relative slack of 1e-12 keeps ``span * f`` that is an integer up to round-off from
    gaining an extra step. Raises ``ValueError`` beyond :data:`MAX_INCREMENTS` in total, and
    :class:`~propagation.core.limits.WorkLimitExceeded` beyond ``max_steps`` (``None``: no limit
    other than :data:`MAX_INCREMENTS`).
    """
    f = _check_frequency(frequency_hz)
    span = np.diff(np.asarray(t, dtype=float))
    with np.errstate(over="ignore", invalid="ignore"):
        n_float = np.maximum(1.0, np.ceil(span * f * (1.0 - 1e-12)))
        total_float = float(np.sum(n_float))
    if max_steps is not None:
        check_max_steps(
            "standard",
            f"increments at {f:g} Hz over {float(span.sum()):g} s",
            total_float,
            max_steps,
        )
    if not total_float <= MAX_INCREMENTS:
        raise ValueError(
            f"frequency_hz = {f:g} over {float(span.sum()):g} s gives {total_float:.6g} "
            f"increments; at most {MAX_INCREMENTS} are allowed (lower frequency_hz or shorten "
            "the run)"
        )
    return n_float.astype(np.int64)


def increment_product(
    omega_fn: Callable[[NDArray[np.float64]], ArrayLike],
    *,
    t: ArrayLike,
    q0: ArrayLike | None = None,
    frequency_hz: float = DEFAULT_FREQUENCY_HZ,
    sample: str = "start",
    reference: str = BODY_TO_INERTIAL,
    max_steps: int | None = None,
    cancel: CancelToken | None = None,
) -> NDArray[np.float64]:
    """The standard method's attitude ``(N, 4)`` at the output times ``t`` ``(N,)``.

    ``max_steps`` bounds the total increments (``None``: only :data:`MAX_INCREMENTS`);
    ``cancel`` is checked between batches of ~131 000 increments.

    ``omega_fn(times (M,)) -> (M, 3)`` gives the rates [rad/s] (vectorised); ``q0`` (4,) the
    attitude at ``t[0]`` (identity if omitted). Each output interval is split as in
    :func:`increments_per_interval`; each increment is ``R(ΔΘ_i, ΔΘ_i)`` with
    ``ΔΘ_i = omega(t_i + s dt) dt`` (``s = 0`` for ``sample="start"``, ``0.5`` for
    ``"midpoint"``), read in ``reference``
    (:data:`~propagation.core.patera_frames.BODY_TO_INERTIAL` for
    body rates, eqs. 81-82; :data:`~propagation.core.patera_frames.INERTIAL_TO_BODY` for eq. 76).
    The
    increments of an interval are multiplied by a vectorised pairwise reduction, and the
    interval products by a prefix scan, in time order.
    """
    grid = np.asarray(t, dtype=float)
    if grid.ndim != 1 or grid.shape[0] < 1 or not np.all(np.isfinite(grid)):
        raise ValueError("t must be a 1-D array of finite output times")
    if grid.shape[0] > 1 and np.any(np.diff(grid) <= 0.0):
        raise ValueError("t must be strictly increasing")
    if sample not in _SAMPLES:
        raise ValueError(f"sample must be one of {sorted(_SAMPLES)}; got {sample!r}")
    check_reference(reference)
    q_init = np.array([0.0, 0.0, 0.0, 1.0]) if q0 is None else quat_normalize(q0, name="q0")
    if grid.shape[0] == 1:
        return q_init[None, :].copy()
    n = increments_per_interval(grid, frequency_hz, max_steps=max_steps)
    offset = _SAMPLES[sample]
    span = np.diff(grid)
    blocks = np.empty((n.shape[0], 4))

    def reduce_rows(rows: NDArray[np.int64], count: int, first: int) -> NDArray[np.float64]:
        # Product of increments first .. first+count-1 of the output intervals ``rows``.
        check_cancel(cancel)
        dt = span[rows] / n[rows]
        steps = np.arange(first, first + count) + offset
        times = grid[rows][:, None] + dt[:, None] * steps[None, :]
        omega = np.asarray(omega_fn(times.ravel()), dtype=float).reshape(rows.shape[0], count, 3)
        dq = paper_rotation(omega * dt[:, None, None], reference=reference)
        return quat_reduce(dq)

    for n_value in np.unique(n):
        rows_all = np.flatnonzero(n == n_value)
        n_value = int(n_value)
        if n_value <= _CHUNK:
            per = max(1, _CHUNK // n_value)
            for start in range(0, rows_all.shape[0], per):
                rows = rows_all[start : start + per]
                blocks[rows] = reduce_rows(rows, n_value, 0)
        else:
            # One long interval at a time, in pieces multiplied in order.
            for row in rows_all:
                acc = np.array([0.0, 0.0, 0.0, 1.0])
                for first in range(0, n_value, _CHUNK):
                    count = min(_CHUNK, n_value - first)
                    acc = quat_multiply(acc, reduce_rows(np.array([row]), count, first)[0])
                blocks[row] = acc
    q = np.empty((grid.shape[0], 4))
    q[0] = q_init
    q[1:] = quat_multiply(q_init, quat_cumprod(blocks))
    return q


def run(
    problem: Problem,
    *,
    frequency_hz: float = DEFAULT_FREQUENCY_HZ,
    sample: str = "start",
    rtol: float = RATE_RTOL,
    atol: float | None = None,
    max_steps: int | None = None,
    cancel: CancelToken | None = None,
) -> MethodResult:
    """Method ``"standard"`` for :func:`propagation.dispatch.propagate` (Patera eqs. 81-82).

    The rate history ``omega_B(t)`` is integrated from Euler's equations with DOP853 at
    ``rtol`` (default 1e-12) and ``atol`` (:func:`propagation.methods.rate_history.rate_history`);
    the
    attitude is the product of Euler-vector increments at ``frequency_hz`` (default 1000 Hz),
    rates sampled at the start of each step (``sample="start"``, first order) or at its middle
    (``"midpoint"``, second order). See the module docstring for the derivation.

    ``max_steps`` bounds the increments (``None``:
    :data:`~propagation.core.limits.DEFAULT_MAX_STEPS`, 20 million, about 10 s) and is checked
    before any work; ``cancel`` is checked between batches of increments (and passed to the
    rate history, :func:`~propagation.methods.rate_history.rate_history`).
    """
    f = _check_frequency(frequency_hz)
    if sample not in _SAMPLES:
        raise ValueError(f"sample must be one of {sorted(_SAMPLES)}; got {sample!r}")
    limit = resolve_max_steps(max_steps)
    n_inc = int(increments_per_interval(problem.t, f, max_steps=limit).sum())
    check_cancel(cancel)
    start = time.perf_counter()
    omega_fn, hist = rate_history(problem, rtol=rtol, atol=atol, max_steps=max_steps, cancel=cancel)
    history_s = time.perf_counter() - start
    check_cancel(cancel)
    q = increment_product(
        omega_fn,
        t=problem.t,
        q0=problem.q0,
        frequency_hz=f,
        sample=sample,
        max_steps=limit,
        cancel=cancel,
    )
    return MethodResult(
        q=q,
        omega_B=omega_fn(problem.t),
        n_steps=n_inc,
        n_fev=hist["n_fev"],
        notes=[
            f"standard: product of {n_inc} Euler-vector increments at {f:g} Hz, rates sampled "
            f"at the {'start' if sample == 'start' else 'middle'} of each step "
            "(Patera eqs. 81-82)",
            hist["note"],
        ],
        extra={"frequency_hz": f, "sample": sample, "rate_history_time_s": history_s},
    )


#: CPU seconds per Euler-vector increment (bench_limits.py).
SECONDS_PER_INCREMENT = 0.5e-6


def increments_cost(inputs: WorkInputs, *, history: bool = True) -> Cost:
    """Cost of the increment product: ``duration * frequency_hz`` increments (plus one per
    sample), and with ``history`` the DOP853 rate history's steps (the rates of a problem;
    a prescribed history has its rates in closed form)."""
    freq = float_option(inputs.options, "frequency_hz", DEFAULT_FREQUENCY_HZ)
    increments = product(inputs.duration, freq) + inputs.n_float
    hist = history_steps(inputs) if history else 0.0
    seconds = increments * SECONDS_PER_INCREMENT + hist * SECONDS_PER_STEP
    detail = (
        f"standard: ~{increments:.3g} increments at {freq:g} Hz and ~{hist:.3g} DOP853 "
        f"rate-history steps{inputs.torque_note}"
    )
    return Cost(increments, seconds, detail)


def cost(inputs: WorkInputs) -> Cost:
    """Cost model of ``"standard"`` (:func:`increments_cost` with the rate history)."""
    return increments_cost(inputs, history=True)

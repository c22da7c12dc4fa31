"""The body-rate history ``omega_B(t)`` of a problem, integrated once and evaluated anywhere.

Both of Patera's methods need the rates at arbitrary times: the slewing recipe of Section 7
(:mod:`propagation.methods.slewing`) at its sub-interval nodes and the standard method
(:mod:`propagation.methods.standard`) at its increments. :func:`rate_history` integrates Euler's
equations (Vincenzi sec. 1, written once in :mod:`propagation.core.dynamics`) with scipy's DOP853
and returns a vectorised dense-output function of time. Conventions: docs/conventions.md
(SI units, body components, ``q_BN = [x, y, z, w]``).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import numpy as np
from attitude_lab.propagation.core.dynamics import euler_rhs_function, fast_state_rhs
from attitude_lab.propagation.core.limits import (
    DEFAULT_MAX_STEPS_PYTHON,
    MAX_RTOL,
    CancelToken,
    WorkInputs,
    WorkLimitExceeded,
    check_cancel,
    guarded_rhs,
    limit_message,
    resolve_max_steps,
    rk_steps,
    tolerance,
)
from attitude_lab.propagation.methods.base import Problem
from numpy.typing import NDArray

__all__ = [
    "RATE_RTOL",
    "RTOL_MIN",
    "SECONDS_PER_STEP",
    "STEP_CONSTANT",
    "default_atol",
    "dense_rates",
    "history_steps",
    "rate_history",
]

#: Default tolerances of the DOP853 rate history (Euler's equations).
RATE_RTOL = 1e-12
#: Smallest rtol scipy's integrators honour (100 machine epsilons; they clip below it).
RTOL_MIN = 100.0 * np.finfo(float).eps


def rate_history(
    problem: Problem,
    *,
    rtol: float = RATE_RTOL,
    atol: float | None = None,
    max_steps: int | None = None,
    cancel: CancelToken | None = None,
) -> tuple[Callable[[NDArray[np.float64]], NDArray[np.float64]], dict[str, Any]]:
    """The body-rate history ``omega_B(t)`` of ``problem`` as a vectorised function.

    Integrates Euler's equations (Vincenzi sec. 1) from ``t[0]`` to ``t[-1]`` with scipy's
    DOP853 at ``rtol`` (default 1e-12) and ``atol`` (default ``rtol * max(|omega0|, 1e-12)``
    rad/s) with dense output. Torque-free or constant torque: the 3-state ``omega`` equations;
    a callable ``torque(t, q, omega)`` needs the attitude, so the 7-state ``[q, omega]`` is
    integrated and only its ``omega`` is used. The solver is stepped here (the loop of
    ``solve_ivp``, same steps and dense output) so that ``cancel`` is checked before every step
    and at most ``max_steps`` steps are taken (``None``:
    :data:`~propagation.core.limits.DEFAULT_MAX_STEPS_PYTHON`; more raises
    :class:`~propagation.core.limits.WorkLimitExceeded`). Returns ``(omega_fn, info)`` with
    ``omega_fn(times (M,)) -> (M, 3)`` and ``info = {"n_steps", "n_fev", "note", "rtol", "atol"}``
    (the tolerances used, ``atol`` defaulted).
    """
    rtol = _as_number(rtol, "rtol")
    if not np.isfinite(rtol) or rtol < RTOL_MIN:
        # scipy would warn and silently clip a smaller rtol; refuse it, as "rk45" does.
        raise ValueError(f"rtol must be a finite number >= {RTOL_MIN:.3g} (100 eps); got {rtol}")
    if rtol > MAX_RTOL:
        raise ValueError(f"rtol must be in [{RTOL_MIN:.3g} (100 eps), {MAX_RTOL:g}]; got {rtol}")
    w0 = np.asarray(problem.omega0_B, dtype=float)
    atol = default_atol(rtol, w0) if atol is None else _as_number(atol, "atol")
    if not np.isfinite(atol) or atol <= 0.0:
        raise ValueError(f"atol must be a positive number; got {atol}")
    limit = resolve_max_steps(max_steps, default=DEFAULT_MAX_STEPS_PYTHON)
    inertia = problem.inertia_B
    t0, t1 = float(problem.t[0]), float(problem.t[-1])
    torque = problem.torque_B
    if callable(torque):
        fun = fast_state_rhs(inertia, torque)
        x0 = np.concatenate([problem.q0, w0])
        cols = slice(4, 7)
        note = "rate history: DOP853 on the 7-state [q, omega] (the torque depends on the state)"
    else:
        m = None if torque is None else np.asarray(torque, dtype=float)
        fun = euler_rhs_function(inertia, m)
        x0 = w0
        cols = slice(0, 3)
        note = "rate history: DOP853 on Euler's equations"
    check_cancel(cancel)
    # scipy.integrate imports scipy.linalg: loaded by the rate-history methods only, so that
    # an rk45 run leaves both unimported (start-up, tests/test_startup.py)
    from scipy.integrate import DOP853

    # the loop below checks between steps; inside one step only the RHS can stop scipy
    rhs = guarded_rhs(
        fun,
        method="slewing rate history (DOP853)",
        max_steps=limit,
        stages=12,
        t_end=t1,
        cancel=cancel,
        state="[q, omega_B]" if callable(torque) else "omega_B",
    )
    solver = DOP853(rhs, t0, x0, t1, rtol=rtol, atol=atol)
    times = [t0]
    interpolants: list[Any] = []
    while solver.status == "running":
        if len(interpolants) >= limit:
            raise WorkLimitExceeded(
                limit_message(
                    "slewing rate history (DOP853)",
                    limit,
                    f"{len(interpolants)} steps reached at t = {solver.t:.6g} s of {t1:.6g} s",
                )
            )
        check_cancel(cancel)
        message = solver.step()
        if solver.status == "failed":
            raise ValueError(f"the rate history could not be integrated: {message}")
        times.append(solver.t)
        interpolants.append(solver.dense_output())
    omega_fn = dense_rates(np.array(times), interpolants, cols)

    info = {
        "n_steps": len(interpolants),
        "n_fev": int(solver.nfev),
        "note": note,
        "rtol": rtol,
        "atol": atol,
    }
    return omega_fn, info


def _as_number(value: Any, name: str) -> float:
    """``float(value)``, or a ``ValueError`` naming the option."""
    try:
        return float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a number; got {value!r}") from None


def dense_rates(
    times: NDArray[np.float64], interpolants: list[Any], cols: slice
) -> Callable[[NDArray[np.float64]], NDArray[np.float64]]:
    """Vectorised ``omega_fn(t (M,)) -> (M, 3)`` over DOP853's step interpolants.

    The same polynomial, with the same operations in the same order, as scipy's
    ``OdeSolution`` of these interpolants (tested equal), but evaluated for all times at once
    instead of one Python call per step: the recipe asks for millions of rates. Times outside
    ``[times[0], times[-1]]`` are clipped to it.
    """
    t0, t1 = float(times[0]), float(times[-1])
    t_old = np.array([d.t_old for d in interpolants])
    h = np.array([d.h for d in interpolants])
    y_old = np.array([d.y_old[cols] for d in interpolants])  # (S, 3)
    coef = np.array([np.asarray(d.F)[:, cols] for d in interpolants])  # (S, 7, 3)
    n_seg = t_old.shape[0]

    def omega_fn(t: NDArray[np.float64]) -> NDArray[np.float64]:
        tt = np.clip(np.asarray(t, dtype=float), t0, t1)
        # OdeSolution's segment choice: searchsorted(side="left") - 1, clipped.
        seg = np.clip(np.searchsorted(times, tt, side="left") - 1, 0, n_seg - 1)
        x = ((tt - t_old[seg]) / h[seg])[:, None]
        c = coef[seg]
        y = np.zeros((tt.shape[0], 3))
        for i in range(c.shape[1]):  # scipy's Dop853DenseOutput: reversed F, x and 1 - x
            y += c[:, c.shape[1] - 1 - i]
            if i % 2 == 0:
                y *= x
            else:
                y *= 1 - x
        return y + y_old[seg]

    return omega_fn


def default_atol(rtol: float, omega0: NDArray[np.float64]) -> float:
    """Default ``atol`` [rad/s] of the rate history: ``rtol * max(|omega0|, 1e-12)``."""
    return rtol * max(float(np.linalg.norm(omega0)), 1e-12)


#: Fitted constant of the DOP853 step law ``steps ~ C angle / tol^(1/8)`` of the rate history
#: (:func:`propagation.core.limits.rk_steps`): 0.15 on torque-free runs, made conservative.
STEP_CONSTANT = 0.25
#: CPU seconds per DOP853 step of scipy stepping in Python (bench_limits.py).
SECONDS_PER_STEP = 300e-6


def history_steps(inputs: WorkInputs) -> float:
    """Estimated DOP853 steps of :func:`rate_history` (part of the cost of ``slewing`` and
    ``standard``): rtol ``RATE_RTOL`` and atol ~ rtol by default, or the options' tolerances."""
    opts = inputs.options
    tol = tolerance(
        opts.get("rtol", inputs.rtol), opts.get("atol", inputs.atol), (RATE_RTOL, RATE_RTOL)
    )
    return rk_steps(inputs.angle, inputs.duration, tol, 8, STEP_CONSTANT, math.inf)

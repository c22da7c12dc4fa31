"""The driver shared by the compiled Runge-Kutta methods ``"rk45"`` and ``"dop853"``.

Both methods integrate the 7-state ``x = [q_BN (4), omega_B (3)]`` of Vincenzi sec. 1 with a
compiled embedded Runge-Kutta pair and scipy's step control; they differ only in their
tableau, error estimate and dense output. The same kernels run the dissipative quasi-rigid
body of :mod:`propagation.methods.dissipation` (``dissipation = lambda > 0``): the state is then
``[q_BN, w]`` with ``w = I^-1 h_B`` the rigid rate, and every right-hand-side call is
:func:`rigid_rhs` at ``lambda = 0`` (the rigid body's operations, unchanged) and
:func:`dissipative_rhs` otherwise (:func:`model_rhs` is that choice as a function).
Everything else lives here, once:

* the compiled pieces both kernels call: the right-hand sides :func:`rigid_rhs`,
  :func:`dissipative_rhs` and :func:`model_rhs`, scipy's
  initial step selection :func:`select_initial_step`, the start of a run
  (:func:`begin_integration`), the step-size clipping and controller of scipy's Runge-Kutta
  base class (:func:`clip_step`, :func:`next_step`, :func:`control_step`), and the resumable
  kernel state (:func:`load_state`, :func:`store_state`);
* the Python driver :func:`run_chunked`: option checks, the work limit ``max_steps``, the
  kernel called in chunks with a ``cancel`` check between them, the status codes turned into
  :class:`~propagation.core.limits.WorkLimitExceeded` or a ``ValueError``, and the
  :class:`~propagation.methods.base.MethodResult`;
* the path for a callable torque, which cannot run inside numba: scipy's own ``RK45`` or
  ``DOP853`` (the algorithm the kernel copies) behind a step counter that enforces the same
  limits (:func:`solve_scipy`, :func:`run_callable`).

Kernel state between chunks: ``fstate = [t, h_abs, t_new, h]`` and ``istate = [n_steps,
n_rejected, n_fev, i_out, phase]``; phase 0: not started, 1: between steps, 2: a step is
done and its dense output is being written (``y`` still the old state). A sequence of chunk
calls performs exactly the floating-point operations of one uninterrupted run
(tests/test_limits.py).
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
from attitude_lab.propagation.core.dynamics import fast_state_rhs
from attitude_lab.propagation.core.jit import njit
from attitude_lab.propagation.core.limits import (
    DEFAULT_MAX_STEPS_PYTHON,
    MAX_RTOL,
    CancelToken,
    WorkLimitExceeded,
    check_cancel,
    guarded_rhs,
    limit_message,
    resolve_max_steps,
)
from attitude_lab.propagation.methods.base import MethodResult, Problem
from numpy.typing import NDArray

__all__ = [
    "CompiledKernel",
    "begin_integration",
    "check_first_step",
    "check_tolerances",
    "clip_step",
    "control_step",
    "dissipative_rhs",
    "initial_state",
    "kernel_arrays",
    "kernel_state",
    "load_state",
    "model_rhs",
    "next_step",
    "rigid_rhs",
    "rms_norm",
    "run_callable",
    "run_chunked",
    "scipy_result",
    "select_initial_step",
    "solve_scipy",
    "store_state",
]

# scipy refuses rtol below 100 machine epsilons (it warns and clips); we refuse it outright.
RTOL_MIN = 100.0 * np.finfo(float).eps

# Step-size controller constants of scipy.integrate._ivp.rk (shared by RK45 and DOP853).
SAFETY = 0.9
MIN_FACTOR = 0.2
MAX_FACTOR = 10.0

# Kernel state layout (module docstring) and status codes.
F_T, F_H_ABS, F_T_NEW, F_H = 0, 1, 2, 3
I_STEPS, I_REJECTED, I_FEV, I_OUT, I_PHASE = 0, 1, 2, 3, 4
STATUS_OK = 0  # the run reached the last output time
STATUS_TOO_SMALL_STEP = 1  # the step fell below the spacing of floating-point times
STATUS_MORE = 2  # the chunk's work is done, call again
STATUS_LIMIT = 3  # max_steps reached


# --------------------------------------------------------------------------------------------
# Compiled pieces shared by the kernels
# --------------------------------------------------------------------------------------------


@njit(cache=True, nogil=True)
def rigid_rhs(y, inertia, inv_inertia, torque, out):  # pragma: no cover - compiled
    """x_dot of Vincenzi sec. 1 into ``out`` (7,): q_dot = 1/2 q ⊗ [w, 0], Euler's equations."""
    # The compiled kernel keeps its own scalar copy of the equations (numba cannot call the
    # numpy forms); the reference is propagation.core.dynamics (quat_rate_components,
    # euler_rate_components), and tests/test_dynamics.py::
    # test_cross_compiled_rhs_equals_dynamics checks that the two agree.
    qx, qy, qz, qw = y[0], y[1], y[2], y[3]
    wx, wy, wz = y[4], y[5], y[6]
    out[0] = 0.5 * (qw * wx + qy * wz - qz * wy)
    out[1] = 0.5 * (qw * wy + qz * wx - qx * wz)
    out[2] = 0.5 * (qw * wz + qx * wy - qy * wx)
    out[3] = -0.5 * (qx * wx + qy * wy + qz * wz)
    hx = inertia[0, 0] * wx + inertia[0, 1] * wy + inertia[0, 2] * wz
    hy = inertia[1, 0] * wx + inertia[1, 1] * wy + inertia[1, 2] * wz
    hz = inertia[2, 0] * wx + inertia[2, 1] * wy + inertia[2, 2] * wz
    rx = torque[0] - (wy * hz - wz * hy)
    ry = torque[1] - (wz * hx - wx * hz)
    rz = torque[2] - (wx * hy - wy * hx)
    out[4] = inv_inertia[0, 0] * rx + inv_inertia[0, 1] * ry + inv_inertia[0, 2] * rz
    out[5] = inv_inertia[1, 0] * rx + inv_inertia[1, 1] * ry + inv_inertia[1, 2] * rz
    out[6] = inv_inertia[2, 0] * rx + inv_inertia[2, 1] * ry + inv_inertia[2, 2] * rz


@njit(cache=True, nogil=True)
def dissipative_rhs(y, inertia, inv_inertia, torque, lam, out):  # pragma: no cover - compiled
    """x_dot into ``out`` (7,) of the quasi-rigid body of :mod:`propagation.methods.dissipation`.

    The state is ``[q_BN, w]`` with ``w = I^-1 h_B`` the rigid rate; the frame turns at
    ``omega = w + lam h x w`` (``h = I w``)::

        q_dot = 1/2 q ⊗ [omega, 0],    w_dot = I^-1 (M - omega x h)

    (``h_dot = h x omega`` torque-free, so ``h_N = R(q) h`` stays fixed). At ``lam = 0`` this
    is the rigid body, but the kernels then call :func:`rigid_rhs` itself (:func:`model_rhs`).
    """
    qx, qy, qz, qw = y[0], y[1], y[2], y[3]
    wx, wy, wz = y[4], y[5], y[6]
    hx = inertia[0, 0] * wx + inertia[0, 1] * wy + inertia[0, 2] * wz
    hy = inertia[1, 0] * wx + inertia[1, 1] * wy + inertia[1, 2] * wz
    hz = inertia[2, 0] * wx + inertia[2, 1] * wy + inertia[2, 2] * wz
    ox = wx + lam * (hy * wz - hz * wy)
    oy = wy + lam * (hz * wx - hx * wz)
    oz = wz + lam * (hx * wy - hy * wx)
    out[0] = 0.5 * (qw * ox + qy * oz - qz * oy)
    out[1] = 0.5 * (qw * oy + qz * ox - qx * oz)
    out[2] = 0.5 * (qw * oz + qx * oy - qy * ox)
    out[3] = -0.5 * (qx * ox + qy * oy + qz * oz)
    rx = torque[0] - (oy * hz - oz * hy)
    ry = torque[1] - (oz * hx - ox * hz)
    rz = torque[2] - (ox * hy - oy * hx)
    out[4] = inv_inertia[0, 0] * rx + inv_inertia[0, 1] * ry + inv_inertia[0, 2] * rz
    out[5] = inv_inertia[1, 0] * rx + inv_inertia[1, 1] * ry + inv_inertia[1, 2] * rz
    out[6] = inv_inertia[2, 0] * rx + inv_inertia[2, 1] * ry + inv_inertia[2, 2] * rz


@njit(cache=True, nogil=True)
def model_rhs(y, inertia, inv_inertia, torque, lam, out):  # pragma: no cover - compiled
    """x_dot into ``out`` (7,): :func:`rigid_rhs` at ``lam == 0`` (the same operations, so a
    rigid run is bit-identical to one without this switch), else :func:`dissipative_rhs`.

    The kernels' stage loops make this choice at each call site themselves (a call through
    this function costs the rigid kernel ~2x: numba then no longer inlines the rigid one).
    """
    if lam == 0.0:
        rigid_rhs(y, inertia, inv_inertia, torque, out)
    else:
        dissipative_rhs(y, inertia, inv_inertia, torque, lam, out)


@njit(cache=True, nogil=True)
def rms_norm(x):  # pragma: no cover - compiled
    s = 0.0
    for i in range(x.shape[0]):
        s += x[i] * x[i]
    return math.sqrt(s) / math.sqrt(x.shape[0])


@njit(cache=True, nogil=True)
def select_initial_step(
    t0, y0, f0, t_bound, max_step, rtol, atol, inertia, inv_inertia, torque, lam, order
):  # pragma: no cover - compiled
    """scipy.integrate._ivp.common.select_initial_step for an error estimator of ``order``
    (``lam``: the dissipation of :func:`model_rhs`)."""
    n = y0.shape[0]
    interval = abs(t_bound - t0)
    tmp = np.empty(n)
    for i in range(n):
        tmp[i] = y0[i] / (atol + abs(y0[i]) * rtol)
    d0 = rms_norm(tmp)
    for i in range(n):
        tmp[i] = f0[i] / (atol + abs(y0[i]) * rtol)
    d1 = rms_norm(tmp)
    if d0 < 1e-5 or d1 < 1e-5:
        h0 = 1e-6
    else:
        h0 = 0.01 * d0 / d1
    h0 = min(h0, interval)
    y1 = np.empty(n)
    for i in range(n):
        y1[i] = y0[i] + h0 * f0[i]
    f1 = np.empty(n)
    model_rhs(y1, inertia, inv_inertia, torque, lam, f1)
    for i in range(n):
        tmp[i] = (f1[i] - f0[i]) / (atol + abs(y0[i]) * rtol)
    d2 = rms_norm(tmp) / h0
    if d1 <= 1e-15 and d2 <= 1e-15:
        h1 = max(1e-6, h0 * 1e-3)
    else:
        h1 = (0.01 / max(d1, d2)) ** (1.0 / (order + 1))
    return min(100.0 * h0, h1, interval, max_step)


@njit(cache=True, nogil=True)
def begin_integration(
    t_eval,
    y,
    f,
    fstate,
    istate,
    first_step,
    max_step,
    rtol,
    atol,
    inertia,
    inv_inertia,
    torque,
    lam,
    order,
):  # pragma: no cover - compiled
    """Phase 0 -> 1 (once per run): ``f = x_dot(y)`` (:func:`model_rhs`) and the first step.

    ``first_step > 0`` is used as given, else scipy's selection for an error estimator of
    ``order`` (4 for RK45, 7 for DOP853). A no-op after the first chunk.
    """
    if istate[I_PHASE] != 0:
        return
    fstate[F_T] = t_eval[0]
    model_rhs(y, inertia, inv_inertia, torque, lam, f)
    istate[I_FEV] = 1
    if first_step > 0.0:
        fstate[F_H_ABS] = first_step
    else:
        t_bound = t_eval[t_eval.shape[0] - 1]
        fstate[F_H_ABS] = select_initial_step(
            fstate[F_T],
            y,
            f,
            t_bound,
            max_step,
            rtol,
            atol,
            inertia,
            inv_inertia,
            torque,
            lam,
            order,
        )
        istate[I_FEV] += 1
    istate[I_PHASE] = 1


@njit(cache=True, nogil=True)
def load_state(fstate, istate):  # pragma: no cover - compiled
    """The kernel's loop variables ``(t, h_abs, t_new, h, n_steps, n_rejected, n_fev, i_out,
    phase)`` from ``fstate`` (4,) and ``istate`` (5,)."""
    return (
        fstate[F_T], fstate[F_H_ABS], fstate[F_T_NEW], fstate[F_H],
        istate[I_STEPS], istate[I_REJECTED], istate[I_FEV], istate[I_OUT], istate[I_PHASE],
    )  # fmt: skip


@njit(cache=True, nogil=True)
def store_state(
    fstate, istate, t, h_abs, t_new, h, n_steps, n_rejected, n_fev, i_out, phase
):  # pragma: no cover - compiled
    """Write the kernel's loop variables back into ``fstate`` (4,) and ``istate`` (5,)."""
    fstate[F_T] = t
    fstate[F_H_ABS] = h_abs
    fstate[F_T_NEW] = t_new
    fstate[F_H] = h
    istate[I_STEPS] = n_steps
    istate[I_REJECTED] = n_rejected
    istate[I_FEV] = n_fev
    istate[I_OUT] = i_out
    istate[I_PHASE] = phase


@njit(cache=True, nogil=True)
def clip_step(t, h_abs, max_step):  # pragma: no cover - compiled
    """``(h_abs, min_step)``: the step clipped to ``[min_step, max_step]`` before an attempt,
    ``min_step = 10 ulp(t)`` (scipy's ``RungeKutta._step_impl``)."""
    min_step = 10.0 * abs(np.nextafter(t, np.inf) - t)
    if h_abs > max_step:
        h_abs = max_step
    elif h_abs < min_step:
        h_abs = min_step
    return h_abs, min_step


@njit(cache=True, nogil=True)
def next_step(t, h_abs, t_bound):  # pragma: no cover - compiled
    """``(t_new, h, h_abs)`` of the next attempt from ``t``, not past ``t_bound``."""
    t_new = t + h_abs
    if t_new - t_bound > 0.0:
        t_new = t_bound
    h = t_new - t
    return t_new, h, abs(h)


@njit(cache=True, nogil=True)
def control_step(error_norm, h_abs, rejected, exponent):  # pragma: no cover - compiled
    """scipy's step controller: ``(new h_abs, accepted)`` after an attempt with ``error_norm``.

    Accepted (``error_norm < 1``): grow by ``min(10, 0.9 error_norm**exponent)``, at most 1
    right after a rejection. Rejected: shrink by ``max(0.2, 0.9 error_norm**exponent)``, or by
    0.2 for a NaN/inf norm (an overflowed state; scipy's ``max(0.2, nan)`` is 0.2).
    ``exponent`` is ``-1 / (error estimator order + 1)``.
    """
    if error_norm < 1.0:
        if error_norm == 0.0:
            factor = MAX_FACTOR
        else:
            factor = min(MAX_FACTOR, SAFETY * error_norm**exponent)
        if rejected:
            factor = min(1.0, factor)
        return h_abs * factor, True
    if math.isfinite(error_norm):
        return h_abs * max(MIN_FACTOR, SAFETY * error_norm**exponent), False
    return h_abs * MIN_FACTOR, False


# --------------------------------------------------------------------------------------------
# Python side: checks and the chunked driver
# --------------------------------------------------------------------------------------------


def _as_float(value: Any, name: str) -> float:
    """``float(value)``, or a ``ValueError`` naming the option (a string, None, a list...)."""
    try:
        return float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a number; got {value!r}") from None


def check_tolerances(rtol: float, atol: float, max_step: float) -> tuple[float, float, float]:
    """``(rtol, atol, max_step)`` as floats, or a ``ValueError`` naming the one that is bad."""
    rtol = _as_float(rtol, "rtol")
    atol = _as_float(atol, "atol")
    max_step = _as_float(max_step, "max_step")
    if not np.isfinite(rtol) or rtol < RTOL_MIN:
        raise ValueError(f"rtol must be a finite number >= {RTOL_MIN:.3g} (100 eps); got {rtol}")
    if rtol > MAX_RTOL:
        raise ValueError(f"rtol must be in [{RTOL_MIN:.3g} (100 eps), {MAX_RTOL:g}]; got {rtol}")
    if not np.isfinite(atol) or atol <= 0.0:
        raise ValueError(f"atol must be a positive finite number; got {atol}")
    if np.isnan(max_step) or max_step <= 0.0:
        raise ValueError(f"max_step must be a positive number of seconds (or inf); got {max_step}")
    return rtol, atol, max_step


def initial_state(problem: Problem) -> NDArray[np.float64]:
    """The 7-state ``[q_BN, omega_B]`` (7,) at ``problem.t[0]``."""
    return np.ascontiguousarray(np.concatenate([problem.q0, problem.omega0_B]), dtype=np.float64)


def check_first_step(first_step: float | None, t: NDArray[np.float64]) -> float:
    """``first_step`` [s] checked against the span of ``t`` (N,); 0.0 for ``None`` (automatic)."""
    if first_step is None:
        return 0.0
    span = float(t[-1] - t[0])
    h0 = _as_float(first_step, "first_step")
    if not np.isfinite(h0) or h0 <= 0.0 or h0 > span:
        raise ValueError(
            f"first_step must be a positive number of seconds no larger than the time span "
            f"({span} s); got {first_step}"
        )
    return h0


def kernel_arrays(
    problem: Problem,
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """``(inertia (3, 3), inverse inertia (3, 3), torque (3,), y0 (7,))`` for a compiled kernel.

    The torque must be ``None`` or a constant vector (a callable cannot enter the kernel).
    """
    inertia = np.ascontiguousarray(problem.inertia_B, dtype=np.float64)
    inv_inertia = np.ascontiguousarray(np.linalg.inv(inertia))
    torque = np.zeros(3) if problem.torque_B is None else problem.torque_B
    torque = np.ascontiguousarray(torque, dtype=np.float64)
    return inertia, inv_inertia, torque, initial_state(problem)


@dataclass(frozen=True)
class CompiledKernel:
    """A compiled method as :func:`run_chunked` drives it.

    name : the method's name in messages (``"rk45"``).
    chunk : the njit kernel ``chunk(t, inertia, inv_inertia, torque, lam, rtol, atol,
        max_step, first_step, y, y_new, f, k, dense, fstate, istate, max_work, max_steps,
        q_out, w_out)`` returning a status code (``lam``: the dissipation of
        :func:`model_rhs`, 0.0 for the rigid body).
    n_stages : rows of the stage array ``k`` (n_stages, 7).
    dense_shape : shape of the dense-output coefficients ``dense``.
    scipy_method : scipy's class of the same algorithm (``"RK45"``, ``"DOP853"``), which runs
        a callable torque.
    note : the note of a compiled run.
    """

    name: str
    chunk: Callable[..., int]
    n_stages: int
    dense_shape: tuple[int, int]
    scipy_method: str
    note: str


def kernel_state(y0: NDArray[np.float64], n_stages: int, dense_shape: tuple[int, int]) -> tuple:
    """Fresh ``(y, y_new, f, k, dense, fstate, istate)`` for a chunk kernel (``y`` = copy of
    ``y0`` (7,); ``k`` (n_stages, 7); ``dense`` of ``dense_shape``)."""
    n = y0.shape[0]
    return (
        np.array(y0, dtype=np.float64),
        np.empty(n),
        np.empty(n),
        np.empty((n_stages, n)),
        np.empty(dense_shape),
        np.zeros(4),
        np.zeros(5, dtype=np.int64),
    )


def run_chunked(
    kernel: CompiledKernel,
    problem: Problem,
    *,
    rtol: float,
    atol: float,
    max_step: float,
    first_step: float | None,
    max_steps: int | None,
    cancel: CancelToken | None,
    chunk_work: int,
    dissipation: float = 0.0,
) -> MethodResult:
    """Run ``kernel`` on ``problem`` in chunks of ``chunk_work`` work units (one per step
    attempt, one per output sample), checking ``cancel`` between chunks.

    Options as in :func:`propagation.methods.rk45.run`. ``max_steps`` (attempted steps) defaults to
    :data:`~propagation.core.limits.DEFAULT_MAX_STEPS` in the kernel and to
    :data:`~propagation.core.limits.DEFAULT_MAX_STEPS_PYTHON` for a callable torque, which runs
    scipy's ``kernel.scipy_method`` instead (:func:`run_callable`). ``dissipation`` (``lambda``
    [1/(N m s)], finite; default 0.0, the rigid body) selects the dissipative model of
    :func:`model_rhs`: ``problem.omega0_B`` and the returned ``omega_B`` are then the rigid
    rate ``w = I^-1 h_B`` (:func:`propagation.methods.dissipation.run_dissipative` converts).
    """
    rtol, atol, max_step = check_tolerances(rtol, atol, max_step)
    lam = _as_float(dissipation, "dissipation")
    if not math.isfinite(lam):
        raise ValueError(f"dissipation must be a finite number [1/(N m s)]; got {dissipation!r}")
    t = np.ascontiguousarray(problem.t, dtype=np.float64)
    h0 = check_first_step(first_step, t)
    check_cancel(cancel)
    if callable(problem.torque_B):
        if lam != 0.0:
            raise ValueError(
                "dissipation: a callable torque cannot run in the compiled kernel, and the "
                "dissipative model is torque-free; remove one of them"
            )
        return run_callable(
            problem,
            scipy_method=kernel.scipy_method,
            method_name=f"{kernel.name} (callable torque)",
            rtol=rtol,
            atol=atol,
            max_step=max_step,
            first_step=h0 or None,
            max_steps=resolve_max_steps(max_steps, default=DEFAULT_MAX_STEPS_PYTHON),
            cancel=cancel,
        )
    limit = resolve_max_steps(max_steps)
    inertia, inv_inertia, torque, y0 = kernel_arrays(problem)
    q_out = np.empty((t.shape[0], 4))
    w_out = np.empty((t.shape[0], 3))
    y, y_new, f, k, dense, fstate, istate = kernel_state(y0, kernel.n_stages, kernel.dense_shape)
    while True:
        status = kernel.chunk(
            t, inertia, inv_inertia, torque, lam, rtol, atol, max_step, h0,
            y, y_new, f, k, dense, fstate, istate, chunk_work, limit, q_out, w_out,
        )  # fmt: skip
        if status != STATUS_MORE:
            break
        check_cancel(cancel)
    n_steps, n_rejected, n_fev = (int(istate[i]) for i in (I_STEPS, I_REJECTED, I_FEV))
    if status == STATUS_LIMIT:
        raise WorkLimitExceeded(
            limit_message(
                kernel.name,
                limit,
                f"{n_steps + n_rejected} steps reached at t = {fstate[F_T]:.6g} s of {t[-1]:.6g} s",
            )
        )
    if status != STATUS_OK:
        raise ValueError(
            f"{kernel.name} failed after {n_steps} steps: the required step size fell below "
            "the spacing of floating-point times (the motion diverged, or rtol/atol are too "
            "tight)"
        )
    return MethodResult(
        q=q_out,
        omega_B=w_out,
        n_steps=n_steps,
        n_fev=n_fev,
        notes=[kernel.note],
        extra={"rtol": rtol, "atol": atol, "n_rejected": n_rejected, "backend": "numba"},
    )


if TYPE_CHECKING:

    class _OdeSolverBase:
        """What the step counter uses of scipy's ``OdeSolver`` (scipy ships no type hints)."""

        t: float
        t_bound: float
        nfev: int

        def __init__(self, *args: Any, **kwargs: Any) -> None: ...

        def _step_impl(self) -> tuple[bool, str | None]: ...

else:
    _OdeSolverBase = object


@dataclass
class _ScipyRun:
    """One :func:`solve_scipy` run's limits, and the solver scipy builds for it."""

    method_name: str
    max_steps: int
    cancel: CancelToken | None
    solver: _CountingSteps | None = None


class _CountingSteps(_OdeSolverBase):
    """Mixin in front of scipy's ``RK45`` or ``DOP853`` that counts accepted and rejected steps.

    Between steps it checks the run's cancel token and step limit, so a Python-stepped run is
    bounded and interruptible. ``solve_ivp`` passes the ``run`` option on to the constructor.
    """

    fev_per_step = 6  # right-hand-side evaluations per attempted step (dense output apart)

    def __init__(self, *args: Any, run: _ScipyRun, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self.run = run
        self.n_accepted = 0
        self.n_attempted = 0
        run.solver = self

    def _step_impl(self) -> tuple[bool, str | None]:
        run = self.run
        check_cancel(run.cancel)
        if self.n_attempted >= run.max_steps:
            raise WorkLimitExceeded(
                limit_message(
                    run.method_name,
                    run.max_steps,
                    f"{self.n_attempted} steps reached at t = {self.t:.6g} s of "
                    f"{self.t_bound:.6g} s",
                )
            )
        nfev = self.nfev
        success, message = super()._step_impl()
        self.n_attempted += (self.nfev - nfev) // self.fev_per_step
        if success:
            self.n_accepted += 1
        return success, message


@functools.cache
def _counting_solver(scipy_method: str = "RK45") -> type[_CountingSteps]:
    """scipy's ``RK45`` or ``DOP853``, unchanged, behind the :class:`_CountingSteps` mixin.

    Built on first use: only the scipy paths need ``scipy.integrate``.
    """
    # scipy.integrate (and with it scipy.linalg): only the scipy paths, not a kernel run
    from scipy import integrate

    if scipy_method == "RK45":

        class _CountingRK45(_CountingSteps, integrate.RK45):
            fev_per_step = 6

        return _CountingRK45
    if scipy_method == "DOP853":

        class _CountingDOP853(_CountingSteps, integrate.DOP853):
            fev_per_step = 12

        return _CountingDOP853
    raise ValueError(f"scipy_method must be 'RK45' or 'DOP853'; got {scipy_method!r}")


def solve_scipy(
    problem: Problem,
    fun: Any,
    *,
    rtol: float,
    atol: float,
    max_step: float,
    first_step: float | None = None,
    max_steps: int = DEFAULT_MAX_STEPS_PYTHON,
    cancel: CancelToken | None = None,
    method_name: str = "scipy-rk45",
    scipy_method: str = "RK45",
) -> tuple[Any, _CountingSteps]:
    """``solve_ivp(fun, method=scipy_method, t_eval=problem.t)`` with counting and limits.

    Returns ``(solution, solver)``; the solver has ``n_accepted`` and ``n_attempted``.
    ``ValueError`` when scipy reports a failure.
    """
    # scipy.integrate (and with it scipy.linalg): only the scipy paths, not a kernel run
    from scipy.integrate import solve_ivp

    t = problem.t
    run = _ScipyRun(method_name=method_name, max_steps=max_steps, cancel=cancel)
    options: dict[str, Any] = {"rtol": rtol, "atol": atol, "max_step": max_step}
    if first_step:
        options["first_step"] = first_step
    stages = _counting_solver(scipy_method).fev_per_step
    # the step counter below runs between steps; inside one step only the RHS can stop scipy
    rhs = guarded_rhs(
        fun,
        method=method_name,
        max_steps=max_steps,
        stages=stages,
        t_end=float(t[-1]),
        cancel=cancel,
    )
    sol = solve_ivp(
        rhs,
        (float(t[0]), float(t[-1])),
        initial_state(problem),
        method=_counting_solver(scipy_method),
        t_eval=t,
        run=run,
        **options,
    )
    if sol.status != 0:
        raise ValueError(f"scipy {scipy_method} failed: {sol.message}")
    if run.solver is None:  # solve_ivp always builds the solver before stepping
        raise RuntimeError(f"scipy {scipy_method} built no solver")
    return sol, run.solver


def scipy_result(
    sol: Any, solver: _CountingSteps, *, note: str, rtol: float, atol: float, backend: str
) -> MethodResult:
    """The :class:`~propagation.methods.base.MethodResult` of a :func:`solve_scipy` run."""
    return MethodResult(
        q=sol.y[:4].T.copy(),
        omega_B=sol.y[4:].T.copy(),
        n_steps=solver.n_accepted,
        n_fev=int(sol.nfev),
        notes=[note],
        extra={
            "rtol": rtol,
            "atol": atol,
            "n_rejected": solver.n_attempted - solver.n_accepted,
            "backend": backend,
        },
    )


def run_callable(
    problem: Problem,
    *,
    scipy_method: str,
    method_name: str,
    rtol: float,
    atol: float,
    max_step: float,
    first_step: float | None,
    max_steps: int,
    cancel: CancelToken | None,
) -> MethodResult:
    """Callable torque: scipy's ``scipy_method`` (the kernel's algorithm) stepping in Python
    with the lean numpy right-hand side :func:`propagation.core.dynamics.fast_state_rhs`."""
    sol, solver = solve_scipy(
        problem,
        fast_state_rhs(problem.inertia_B, problem.torque_B),
        rtol=rtol,
        atol=atol,
        max_step=max_step,
        first_step=first_step,
        max_steps=max_steps,
        cancel=cancel,
        method_name=method_name,
        scipy_method=scipy_method,
    )
    note = (
        f"callable torque: scipy {scipy_method} (the kernel's algorithm) stepping in Python "
        "with a lean numpy right-hand side (dynamics.fast_state_rhs); not compiled"
    )
    return scipy_result(sol, solver, note=note, rtol=rtol, atol=atol, backend="scipy-python")

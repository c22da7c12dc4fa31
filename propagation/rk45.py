"""Methods ``"rk45"`` (compiled Dormand-Prince 5(4)) and ``"scipy-rk45"`` (scipy reference).

Both integrate the 7-state ``x = [q_BN (4), omega_B (3)]`` of Vincenzi sec. 1:

* Euler's equations ("Rotational dynamics"), full 3x3 inertia allowed:
  ``omega_dot = I^-1 (M - omega x (I omega))``;
* quaternion kinematics ("Quaternion kinematics"): ``q_dot = 1/2 L(q) [omega_B, 0]``,
  i.e. ``v_dot = 1/2 (w omega + v x omega)``, ``w_dot = -1/2 v . omega``;

with the explicit Runge-Kutta method RK45 chosen by Vincenzi ("Numerical integration in
Python"). Quaternions are scalar last, Hamilton product (docs/conventions.md).

``"rk45"`` is a numba (``@njit(cache=True)``) re-implementation of scipy's ``RK45`` class: the
same Dormand-Prince tableau, the same error norm (RMS of ``err / (atol + rtol max(|y|,
|y_new|))``), the same controller (safety 0.9, factors clipped to [0.2, 10], no growth right
after a rejection), the same initial step selection (Hairer, Norsett & Wanner, II.4), and the
same 4th-order dense output (Shampine's ``P`` matrix, scipy's ``RkDenseOutput``) used to
sample the problem's times inside the kernel. It therefore takes the same steps as
``solve_ivp(method="RK45")`` and agrees with ``"scipy-rk45"`` to rounding error (see
tests/test_rk45.py). The quaternion is not renormalised inside the integrator: its norm drift
is the integrator's own error and is reported by the dispatcher as ``max_quat_norm_error``.

Default tolerances ``rtol = 3e-14`` (:data:`DEFAULT_RTOL`) and ``atol = 3e-15``
(:data:`DEFAULT_ATOL`). Why: every torque-free body over 1000 s must beat Vincenzi's
conservation figures (sec. 3: 1.72e-8 % for ``T``, 6.74e-9 % for ``|h|``) by at least 10x and
stay within 1e-8 rad of ``"exact"``. The error of Dormand-Prince here is a steady drift of
``T`` and ``|h|``, linear in the tolerance and in time, and it depends on the body: at the old
``rtol = atol = 1e-12`` Vincenzi's torque-free case beat the figures ~90x but random triaxial
bodies down to 0.1x (worst: slender bodies, ``I1 << I2 ~ I3``, at 0.1-1 rad/s; up to 1.5e-8
rad of attitude error). Two changes fix it: ``rtol`` 33x tighter (close to the 100 eps
floor), and ``atol = rtol / 10``, so that a rate component of 0.01-1 rad/s is controlled
relatively, like a quaternion component (with ``atol = rtol`` a rate of 0.2 rad/s is held to
only ``6 rtol`` of itself). On the 200 random bodies of ``tests/test_tolerance_family.py``
(triangle inequality, random attitudes and axes, 0.01-1 rad/s, 1000 s) the worst case beats
the figures 18x (``|h|``; ``T`` 45x) with at most 7.2e-10 rad of attitude error; on the same
family ``rtol = atol = 3e-14`` gives only 4.7x, ``rtol = 1e-13, atol = 1e-15`` 9.2x,
``rtol = 5e-14, atol = 5e-16`` 18.3x at more steps. The percent variations are computed
from the dense-output samples by :func:`propagation.finish.finish_trajectory` (the one
finishing pass of every method), so they include interpolation error.
Preset ``seed_torque_free`` (Vincenzi sec. 3; 1000 s, 0.1 s output):

=========================  ==========  ==========  ==========  ==========  ===============
figure                     Vincenzi    1e-10       1e-11       1e-12       3e-14, 3e-15
                                                                           (default)
=========================  ==========  ==========  ==========  ==========  ===============
percent variation ``T``    1.72e-8 %   1.96e-8 %   1.95e-9 %   1.94e-10 %  3.5e-12 %
percent variation ``|h|``  6.74e-9 %   7.32e-9 %   7.30e-10 %  7.25e-11 %  1.6e-12 %
``h_N`` drift (relative)   --          1.6e-10     1.5e-11     1.5e-12     3.5e-14
max ``| |q| - 1 |``        --          1.2e-8      1.2e-9      1.2e-10     9.8e-13
accepted steps             --          3 734       5 923       9 391       25 010
=========================  ==========  ==========  ==========  ==========  ===============

(Columns 1e-10 to 1e-12 with ``rtol = atol``; no rejected steps; ``n_fev = 2 + 6 * steps``.
At the defaults the two percent variations are near the round-off level of 25 000 steps:
changing ``q0`` in its last bits moves them by up to 2x.) The tighter default costs 2.66x the
steps of 1e-12 on ``seed_torque_free``; through ``propagate``, whose post-processing does not
change, 1.6-2.1x the time on the shared 2-core machine (benchmarks/bench_slewing.py prints
both ratios).
On an axisymmetric body the attitude error against the closed-form solution
over 1000 s was 4e-12 rad (symmetry axis along body z) and 3e-11 rad (tilted symmetry axis)
at 1e-12, 1.5e-9 and 1.8e-9 rad at 1e-10 (tests/test_rk45.py).

Speed (2-core shared machine, benchmarks/bench_propagators.py, 1000 s with 10 001 samples,
after the first call): 3.2 ms torque-free, 4.2 ms constant torque (9 391 / 13 616 steps), versus
8.2 s / 11.2 s for ``solve_ivp(method="RK45")`` with the numpy right-hand side
:func:`~propagation.dynamics.state_rhs` at the same tolerances and the same steps: about 2 600x.
The dispatcher's normalisation and diagnostics add ~2.5 ms. The first call in a fresh
environment compiles the kernel (about 2.2 s); the machine code is cached in
``propagation/__pycache__`` (numba ``cache=True``, works with the editable install), so the
first call of a later process takes about 0.2 s (cache load).

Torque: ``None`` or a constant body vector runs in the compiled kernel. A callable
``torque(t, q, omega_B)`` cannot run inside numba, so ``"rk45"`` then falls back to scipy's
``RK45`` (the very algorithm the kernel copies, so the result is the same method) through
``solve_ivp`` with a lean numpy right-hand side that uses the precomputed inverse inertia;
that path is not compiled (measured: 100 s of Vincenzi's constant-torque case, 983 steps, in
155 ms against 825 ms for ``"scipy-rk45"`` and 0.4 ms for the compiled constant-torque kernel;
same steps as the kernel), and says so in ``MethodResult.notes``.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
from numba import njit
from numpy.typing import NDArray

from .dynamics import fast_state_rhs, state_rhs
from .limits import (
    DEFAULT_MAX_STEPS_PYTHON,
    CancelToken,
    WorkLimitExceeded,
    check_cancel,
    limit_message,
    resolve_max_steps,
)
from .propagate import MethodResult, Problem

__all__ = [
    "DEFAULT_ATOL",
    "DEFAULT_RTOL",
    "check_first_step",
    "check_tolerances",
    "initial_state",
    "kernel_arrays",
    "rigid_rhs",
    "rms_norm",
    "run",
    "run_scipy",
    "select_initial_step",
    "solve_scipy",
]

#: Default relative tolerance of ``"rk45"`` and ``"scipy-rk45"`` (module docstring: why).
DEFAULT_RTOL = 3e-14
#: Default absolute tolerance: ``rtol / 10``, so rates of 0.01-1 rad/s are controlled
#: relatively, like the O(1) quaternion components (module docstring: why).
DEFAULT_ATOL = 3e-15

# scipy refuses rtol below 100 machine epsilons (it warns and clips); we refuse it outright.
_RTOL_MIN = 100.0 * np.finfo(float).eps

# Step-size controller constants of scipy.integrate._ivp.rk.
_SAFETY = 0.9
_MIN_FACTOR = 0.2
_MAX_FACTOR = 10.0
_ERROR_EXPONENT = -1.0 / 5.0  # -1 / (error estimator order 4 + 1)

# Dormand-Prince 5(4) tableau (Dormand & Prince 1980), as in scipy's RK45.
_C = np.array([0.0, 1 / 5, 3 / 10, 4 / 5, 8 / 9, 1.0])
_A = np.array(
    [
        [0.0, 0.0, 0.0, 0.0, 0.0],
        [1 / 5, 0.0, 0.0, 0.0, 0.0],
        [3 / 40, 9 / 40, 0.0, 0.0, 0.0],
        [44 / 45, -56 / 15, 32 / 9, 0.0, 0.0],
        [19372 / 6561, -25360 / 2187, 64448 / 6561, -212 / 729, 0.0],
        [9017 / 3168, -355 / 33, 46732 / 5247, 49 / 176, -5103 / 18656],
    ]
)
_B = np.array([35 / 384, 0.0, 500 / 1113, 125 / 192, -2187 / 6784, 11 / 84])
_E = np.array([-71 / 57600, 0.0, 71 / 16695, -71 / 1920, 17253 / 339200, -22 / 525, 1 / 40])
# Dense output: Shampine (1986) quartic with the optimum c6, scipy's RK45.P (7 stages x 4).
_P = np.array(
    [
        [1.0, -8048581381 / 2820520608, 8663915743 / 2820520608, -12715105075 / 11282082432],
        [0.0, 0.0, 0.0, 0.0],
        [
            0.0,
            131558114200 / 32700410799,
            -68118460800 / 10900136933,
            87487479700 / 32700410799,
        ],
        [
            0.0,
            -1754552775 / 470086768,
            14199869525 / 1410260304,
            -10690763975 / 1880347072,
        ],
        [
            0.0,
            127303824393 / 49829197408,
            -318862633887 / 49829197408,
            701980252875 / 199316789632,
        ],
        [0.0, -282668133 / 205662961, 2019193451 / 616988883, -1453857185 / 822651844],
        [0.0, 40617522 / 29380423, -110615467 / 29380423, 69997945 / 29380423],
    ]
)
for _arr in (_C, _A, _B, _E, _P):
    _arr.flags.writeable = False  # constants, frozen into the compiled kernel
del _arr

# Kernel status codes.
_OK = 0
_TOO_SMALL_STEP = 1


# --------------------------------------------------------------------------------------------
# Compiled kernel
# --------------------------------------------------------------------------------------------


@njit(cache=True, nogil=True)
def rigid_rhs(y, inertia, inv_inertia, torque, out):  # pragma: no cover - compiled
    """x_dot of Vincenzi sec. 1 into ``out`` (7,): q_dot = 1/2 q ⊗ [w, 0], Euler's equations."""
    # The compiled kernel keeps its own scalar copy of the equations (numba cannot call the
    # numpy forms); the reference is propagation.dynamics (quat_rate_components,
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
def rms_norm(x):  # pragma: no cover - compiled
    s = 0.0
    for i in range(x.shape[0]):
        s += x[i] * x[i]
    return math.sqrt(s) / math.sqrt(x.shape[0])


@njit(cache=True, nogil=True)
def select_initial_step(
    t0, y0, f0, t_bound, max_step, rtol, atol, inertia, inv_inertia, torque, order
):  # pragma: no cover - compiled
    """scipy.integrate._ivp.common.select_initial_step for an error estimator of ``order``."""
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
    rigid_rhs(y1, inertia, inv_inertia, torque, f1)
    for i in range(n):
        tmp[i] = (f1[i] - f0[i]) / (atol + abs(y0[i]) * rtol)
    d2 = rms_norm(tmp) / h0
    if d1 <= 1e-15 and d2 <= 1e-15:
        h1 = max(1e-6, h0 * 1e-3)
    else:
        h1 = (0.01 / max(d1, d2)) ** (1.0 / (order + 1))
    return min(100.0 * h0, h1, interval, max_step)


# Persistent kernel state between chunks: fstate = [t, h_abs, t_new, h];
# istate = [n_steps, n_rejected, n_fev, i_out, phase]. Phase 0: not started; 1: between
# steps; 2: a step is done and its dense output is being written (y still the old state).
_F_T, _F_H_ABS, _F_T_NEW, _F_H = 0, 1, 2, 3
_I_STEPS, _I_REJECTED, _I_FEV, _I_OUT, _I_PHASE = 0, 1, 2, 3, 4
_MORE = 2  # status: the chunk's work is done, call again
_LIMIT = 3  # status: max_steps reached
# Work units (one per step attempt, one per dense-output sample) per kernel call: ~10-30 ms,
# so a cancel token checked between calls stops the run well within 0.1 s.
_CHUNK_WORK = 65_536


@njit(cache=True, nogil=True)
def _dopri45_chunk(
    t_eval,
    inertia,
    inv_inertia,
    torque,
    rtol,
    atol,
    max_step,
    first_step,
    y,
    y_new,
    f,
    k,
    q_dense,
    fstate,
    istate,
    max_work,
    max_steps,
    q_out,
    w_out,
):  # pragma: no cover - compiled
    """Advance the integration by at most ``max_work`` work units, resumably.

    A transcription of scipy's ``RK45._step_impl`` + ``RkDenseOutput`` + ``solve_ivp``'s
    ``t_eval`` loop, cut into chunks: all state lives in the arrays ``y`` (7,), ``y_new``
    (7,), ``f`` (7,), ``k`` (7, 7), ``q_dense`` (7, 4), ``fstate`` (4,), ``istate`` (5,), so a
    sequence of calls performs exactly the floating-point operations of one uninterrupted
    run. ``first_step <= 0`` selects the initial step automatically. Attempted steps
    (accepted + rejected) beyond ``max_steps`` stop with ``_LIMIT``. The samples go straight
    into the trajectory's arrays ``q_out`` (N, 4) and ``w_out`` (N, 3) (no (N, 7) buffer and
    copies). Returns a status code.
    """
    n = 7  # the 7-state problem (y is (7,)): a constant trip count lets LLVM unroll
    n_out = t_eval.shape[0]
    t_bound = t_eval[n_out - 1]
    y_stage = np.empty(n)
    err = np.empty(n)
    work = 0

    if istate[_I_PHASE] == 0:
        fstate[_F_T] = t_eval[0]
        rigid_rhs(y, inertia, inv_inertia, torque, f)
        istate[_I_FEV] = 1
        if first_step > 0.0:
            fstate[_F_H_ABS] = first_step
        else:
            fstate[_F_H_ABS] = select_initial_step(
                fstate[_F_T], y, f, t_bound, max_step, rtol, atol, inertia, inv_inertia, torque, 4
            )
            istate[_I_FEV] += 1
        istate[_I_PHASE] = 1

    t = fstate[_F_T]
    h_abs = fstate[_F_H_ABS]
    t_new = fstate[_F_T_NEW]
    h = fstate[_F_H]
    n_steps = istate[_I_STEPS]
    n_rejected = istate[_I_REJECTED]
    n_fev = istate[_I_FEV]
    i_out = istate[_I_OUT]
    phase = istate[_I_PHASE]
    status = _MORE
    while True:
        if phase == 2:
            # Dense output on [t, t_new] for every pending sample <= t_new (solve_ivp's
            # searchsorted(side="right")): y = y_old + h Q p(x), Q = K^T P, p = [x, .., x^4].
            while i_out < n_out and t_eval[i_out] <= t_new and work < max_work:
                x = (t_eval[i_out] - t) / h
                p1 = x
                p2 = p1 * x
                p3 = p2 * x
                p4 = p3 * x
                for j in range(4):
                    q_out[i_out, j] = (
                        h
                        * (
                            q_dense[j, 0] * p1
                            + q_dense[j, 1] * p2
                            + q_dense[j, 2] * p3
                            + q_dense[j, 3] * p4
                        )
                        + y[j]
                    )
                for j in range(4, 7):
                    w_out[i_out, j - 4] = (
                        h
                        * (
                            q_dense[j, 0] * p1
                            + q_dense[j, 1] * p2
                            + q_dense[j, 2] * p3
                            + q_dense[j, 3] * p4
                        )
                        + y[j]
                    )
                i_out += 1
                work += 1
            if i_out < n_out and t_eval[i_out] <= t_new:
                break  # chunk used up inside the dense output; resume there
            t = t_new
            for j in range(n):
                y[j] = y_new[j]
                f[j] = k[6, j]
            phase = 1
            if t - t_bound >= 0.0:
                status = _OK
                break
        if work >= max_work:
            break
        if n_steps + n_rejected >= max_steps:
            status = _LIMIT
            break

        min_step = 10.0 * abs(np.nextafter(t, np.inf) - t)
        if h_abs > max_step:
            h_abs = max_step
        elif h_abs < min_step:
            h_abs = min_step

        accepted = False
        rejected = False
        too_small = False
        while not accepted:
            # "not >=" also stops a NaN step (overflowed state), which would loop for ever.
            if not h_abs >= min_step:
                too_small = True
                break
            if n_steps + n_rejected >= max_steps:
                break
            h = h_abs
            t_new = t + h
            if t_new - t_bound > 0.0:
                t_new = t_bound
            h = t_new - t
            h_abs = abs(h)

            # Runge-Kutta stages (scipy's rk_step: dy = (K[:s]^T a[:s]) h).
            for j in range(n):
                k[0, j] = f[j]
            for s in range(1, 6):
                for j in range(n):
                    acc = 0.0
                    for m in range(s):
                        acc += k[m, j] * _A[s, m]
                    y_stage[j] = y[j] + acc * h
                rigid_rhs(y_stage, inertia, inv_inertia, torque, k[s])
            for j in range(n):
                acc = 0.0
                for m in range(6):
                    acc += k[m, j] * _B[m]
                y_new[j] = y[j] + h * acc
            rigid_rhs(y_new, inertia, inv_inertia, torque, k[6])
            n_fev += 6
            work += 1

            # Error estimate (K^T E) h scaled by atol + rtol max(|y|, |y_new|), RMS norm.
            for j in range(n):
                acc = 0.0
                for m in range(7):
                    acc += k[m, j] * _E[m]
                scale = atol + max(abs(y[j]), abs(y_new[j])) * rtol
                err[j] = acc * h / scale
            error_norm = rms_norm(err)

            if error_norm < 1.0:
                if error_norm == 0.0:
                    factor = _MAX_FACTOR
                else:
                    factor = min(_MAX_FACTOR, _SAFETY * error_norm**_ERROR_EXPONENT)
                if rejected:
                    factor = min(1.0, factor)
                h_abs *= factor
                accepted = True
            else:
                if math.isfinite(error_norm):
                    h_abs *= max(_MIN_FACTOR, _SAFETY * error_norm**_ERROR_EXPONENT)
                else:  # NaN/inf state: shrink as scipy does (max(0.2, nan) is 0.2 there)
                    h_abs *= _MIN_FACTOR
                rejected = True
                n_rejected += 1
        if too_small:
            status = _TOO_SMALL_STEP
            break
        if not accepted:
            status = _LIMIT
            break
        n_steps += 1

        if i_out < n_out and t_eval[i_out] <= t_new:
            for j in range(n):
                for c in range(4):
                    acc = 0.0
                    for m in range(7):
                        acc += k[m, j] * _P[m, c]
                    q_dense[j, c] = acc
        phase = 2

    fstate[_F_T] = t
    fstate[_F_H_ABS] = h_abs
    fstate[_F_T_NEW] = t_new
    fstate[_F_H] = h
    istate[_I_STEPS] = n_steps
    istate[_I_REJECTED] = n_rejected
    istate[_I_FEV] = n_fev
    istate[_I_OUT] = i_out
    istate[_I_PHASE] = phase
    return status


def _kernel_state(y0):
    """Fresh state arrays for :func:`_dopri45_chunk` (``y`` starts as a copy of ``y0``)."""
    n = y0.shape[0]
    return (
        np.array(y0, dtype=np.float64),
        np.empty(n),
        np.empty(n),
        np.empty((7, n)),
        np.empty((n, 4)),
        np.zeros(4),
        np.zeros(5, dtype=np.int64),
    )


@njit(cache=True, nogil=True)
def _dopri45(
    t_eval, y0, inertia, inv_inertia, torque, rtol, atol, max_step, first_step, out
):  # pragma: no cover - compiled
    """Uninterrupted run of :func:`_dopri45_chunk`, no step limit (kept for benchmarks).

    Returns ``(status, n_steps, n_rejected, n_fev)``.
    """
    n = y0.shape[0]
    y = y0.copy()
    fstate = np.zeros(4)
    istate = np.zeros(5, dtype=np.int64)
    status = _dopri45_chunk(
        t_eval,
        inertia,
        inv_inertia,
        torque,
        rtol,
        atol,
        max_step,
        first_step,
        y,
        np.empty(n),
        np.empty(n),
        np.empty((7, n)),
        np.empty((n, 4)),
        fstate,
        istate,
        np.iinfo(np.int64).max,
        np.iinfo(np.int64).max,
        out[:, :4],
        out[:, 4:],
    )
    return status, istate[_I_STEPS], istate[_I_REJECTED], istate[_I_FEV]


# --------------------------------------------------------------------------------------------
# Python side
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
    if not np.isfinite(rtol) or rtol < _RTOL_MIN:
        raise ValueError(f"rtol must be a finite number >= {_RTOL_MIN:.3g} (100 eps); got {rtol}")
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


def run(
    problem: Problem,
    *,
    rtol: float = DEFAULT_RTOL,
    atol: float = DEFAULT_ATOL,
    max_step: float = np.inf,
    first_step: float | None = None,
    max_steps: int | None = None,
    cancel: CancelToken | None = None,
) -> MethodResult:
    """Method ``"rk45"``: compiled Dormand-Prince 5(4) with scipy's step control (module doc).

    Parameters
    ----------
    problem : the validated :class:`~propagation.propagate.Problem`; samples at ``problem.t``.
    rtol : relative tolerance, ``>= 100 eps`` (default :data:`DEFAULT_RTOL` = 3e-14).
    atol : absolute tolerance, ``> 0`` (default :data:`DEFAULT_ATOL` = 3e-15).
    max_step : largest step [s], ``> 0`` (default ``inf``: the controller alone decides).
    first_step : initial step [s] in ``(0, t[-1] - t[0]]``; ``None`` selects it as scipy does.
    max_steps : work limit on attempted (accepted + rejected) steps; ``None``:
        :data:`~propagation.limits.DEFAULT_MAX_STEPS` (20 million, about 4 s on a laptop) in
        the kernel, :data:`~propagation.limits.DEFAULT_MAX_STEPS_PYTHON` for a callable torque.
        Exceeding it raises :class:`~propagation.limits.WorkLimitExceeded`.
    cancel : token with ``is_set()``, checked between kernel chunks of ~65 000 work units
        (~10-30 ms); raises :class:`~propagation.limits.PropagationCancelled`.

    Returns
    -------
    MethodResult with raw (not renormalised) ``q`` (N, 4), ``omega_B`` (N, 3), accepted steps
    ``n_steps``, right-hand-side evaluations ``n_fev`` and ``extra["n_rejected"]``.
    """
    rtol, atol, max_step = check_tolerances(rtol, atol, max_step)
    t = np.ascontiguousarray(problem.t, dtype=np.float64)
    h0 = check_first_step(first_step, t)
    check_cancel(cancel)
    if callable(problem.torque_B):
        limit = resolve_max_steps(max_steps, default=DEFAULT_MAX_STEPS_PYTHON)
        return _run_callable(
            problem,
            rtol=rtol,
            atol=atol,
            max_step=max_step,
            first_step=h0,
            max_steps=limit,
            cancel=cancel,
        )
    limit = resolve_max_steps(max_steps)

    inertia, inv_inertia, torque, y0 = kernel_arrays(problem)
    q_out = np.empty((t.shape[0], 4))
    w_out = np.empty((t.shape[0], 3))
    y, y_new, f, k, q_dense, fstate, istate = _kernel_state(y0)
    while True:
        status = _dopri45_chunk(
            t, inertia, inv_inertia, torque, rtol, atol, max_step, h0,
            y, y_new, f, k, q_dense, fstate, istate, _CHUNK_WORK, limit, q_out, w_out,
        )  # fmt: skip
        if status != _MORE:
            break
        check_cancel(cancel)
    n_steps, n_rejected, n_fev = (int(istate[i]) for i in (_I_STEPS, _I_REJECTED, _I_FEV))
    if status == _LIMIT:
        raise WorkLimitExceeded(
            limit_message(
                "rk45",
                limit,
                f"{n_steps + n_rejected} steps reached at t = {fstate[_F_T]:.6g} s of "
                f"{t[-1]:.6g} s",
            )
        )
    if status != _OK:
        raise ValueError(
            f"rk45 failed after {n_steps} steps: the required step size fell below the spacing "
            "of floating-point times (the motion diverged, or rtol/atol are too tight)"
        )
    return MethodResult(
        q=q_out,
        omega_B=w_out,
        n_steps=int(n_steps),
        n_fev=int(n_fev),
        notes=["compiled Dormand-Prince 5(4) kernel (numba), scipy RK45 step control"],
        extra={"rtol": rtol, "atol": atol, "n_rejected": int(n_rejected), "backend": "numba"},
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

    Built on first use: ``scipy.integrate`` costs ~0.3 s to import and only the scipy paths
    need it.
    """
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
    from scipy.integrate import solve_ivp

    t = problem.t
    run = _ScipyRun(method_name=method_name, max_steps=max_steps, cancel=cancel)
    options: dict[str, Any] = {"rtol": rtol, "atol": atol, "max_step": max_step}
    if first_step:
        options["first_step"] = first_step
    sol = solve_ivp(
        fun,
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


def _run_callable(
    problem: Problem,
    *,
    rtol: float,
    atol: float,
    max_step: float,
    first_step: float,
    max_steps: int,
    cancel: CancelToken | None,
) -> MethodResult:
    """Callable torque: scipy's RK45 (same algorithm as the kernel) with a lean numpy RHS."""
    fun = fast_state_rhs(problem.inertia_B, problem.torque_B)

    sol, solver = solve_scipy(
        problem,
        fun,
        rtol=rtol,
        atol=atol,
        max_step=max_step,
        first_step=first_step or None,
        max_steps=max_steps,
        cancel=cancel,
        method_name="rk45 (callable torque)",
    )
    return MethodResult(
        q=sol.y[:4].T.copy(),
        omega_B=sol.y[4:].T.copy(),
        n_steps=solver.n_accepted,
        n_fev=int(sol.nfev),
        notes=[
            "callable torque: scipy RK45 (the kernel's algorithm) stepping in Python with a "
            "lean numpy right-hand side (dynamics.fast_state_rhs); not compiled"
        ],
        extra={
            "rtol": rtol,
            "atol": atol,
            "n_rejected": solver.n_attempted - solver.n_accepted,
            "backend": "scipy-python",
        },
    )


def run_scipy(
    problem: Problem,
    *,
    rtol: float = DEFAULT_RTOL,
    atol: float = DEFAULT_ATOL,
    max_step: float = np.inf,
    max_steps: int | None = None,
    cancel: CancelToken | None = None,
) -> MethodResult:
    """Method ``"scipy-rk45"``: ``solve_ivp(method="RK45", t_eval=problem.t)``, reference RHS.

    The right-hand side is :func:`propagation.dynamics.state_rhs` (straightforward numpy);
    constant and callable torques are both supported. ``rtol``, ``atol``, ``max_step`` as in
    :func:`run` (same defaults). The solver is scipy's ``RK45`` class itself, subclassed only to
    count accepted steps for ``n_steps`` and to check, before each step, ``cancel`` and
    ``max_steps`` (attempted steps; ``None``:
    :data:`~propagation.limits.DEFAULT_MAX_STEPS_PYTHON`, about a minute at scipy's pace).
    """
    rtol, atol, max_step = check_tolerances(rtol, atol, max_step)
    limit = resolve_max_steps(max_steps, default=DEFAULT_MAX_STEPS_PYTHON)
    check_cancel(cancel)
    inertia = np.asarray(problem.inertia_B, dtype=float)
    torque = problem.torque_B

    def fun(t: float, x: NDArray[np.float64]) -> NDArray[np.float64]:
        return state_rhs(t, x, inertia, torque)

    sol, solver = solve_scipy(
        problem, fun, rtol=rtol, atol=atol, max_step=max_step, max_steps=limit, cancel=cancel
    )
    return MethodResult(
        q=sol.y[:4].T.copy(),
        omega_B=sol.y[4:].T.copy(),
        n_steps=solver.n_accepted,
        n_fev=int(sol.nfev),
        notes=["scipy.integrate.solve_ivp(method='RK45') with the numpy reference RHS"],
        extra={
            "rtol": rtol,
            "atol": atol,
            "n_rejected": solver.n_attempted - solver.n_accepted,
            "backend": "scipy",
        },
    )

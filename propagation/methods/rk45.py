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
from the dense-output samples by :func:`propagation.core.finish.finish_trajectory` (the one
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
steps of 1e-12 on ``seed_torque_free`` (the time it costs: see docs/benchmarks.md,
``benchmarks/bench_slewing.py``).
On an axisymmetric body the attitude error against the closed-form solution
over 1000 s was 4e-12 rad (symmetry axis along body z) and 3e-11 rad (tilted symmetry axis)
at 1e-12, 1.5e-9 and 1.8e-9 rad at 1e-10 (tests/test_rk45.py).

Speed: the compiled kernel takes the same steps as ``solve_ivp(method="RK45")`` with the numpy
right-hand side :func:`~propagation.core.dynamics.state_rhs`, thousands of times faster (figures:
docs/benchmarks.md, ``benchmarks/bench_propagators.py``). The first call in a fresh
environment compiles the kernel; the machine code is cached in ``propagation/__pycache__``
(numba ``cache=True``, works with the editable install), so a later process only loads it.

Torque: ``None`` or a constant body vector runs in the compiled kernel. A callable
``torque(t, q, omega_B)`` cannot run inside numba, so ``"rk45"`` then falls back to scipy's
``RK45`` (the very algorithm the kernel copies, so the result is the same method) through
``solve_ivp`` with a lean numpy right-hand side that uses the precomputed inverse inertia;
that path is not compiled (same steps as the kernel, slower: docs/benchmarks.md), and says so in
``MethodResult.notes``.
"""

from __future__ import annotations

import numpy as np
from attitude_lab.propagation.core.dynamics import state_rhs
from attitude_lab.propagation.core.jit import njit
from attitude_lab.propagation.core.limits import (
    DEFAULT_MAX_STEPS,
    DEFAULT_MAX_STEPS_PYTHON,
    CancelToken,
    Cost,
    WorkInputs,
    check_cancel,
    resolve_max_steps,
    rk_steps,
    tolerance,
)
from attitude_lab.propagation.methods.base import MethodResult, Problem
from attitude_lab.propagation.methods.rk_driver import (
    I_FEV,
    I_REJECTED,
    I_STEPS,
    STATUS_LIMIT,
    STATUS_MORE,
    STATUS_OK,
    STATUS_TOO_SMALL_STEP,
    CompiledKernel,
    begin_integration,
    check_first_step,
    check_tolerances,
    clip_step,
    control_step,
    dissipative_rhs,
    initial_state,
    kernel_arrays,
    kernel_state,
    load_state,
    next_step,
    rigid_rhs,
    rms_norm,
    run_chunked,
    scipy_result,
    select_initial_step,
    solve_scipy,
    store_state,
)
from numpy.typing import NDArray

__all__ = [
    "CHUNK_WORK",
    "DEFAULT_ATOL",
    "DEFAULT_RTOL",
    "KERNEL",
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

# The controller's exponent (its constants are in propagation.methods.rk_driver).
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

# --------------------------------------------------------------------------------------------
# Compiled kernel (its shared pieces: propagation.methods.rk_driver)
# --------------------------------------------------------------------------------------------

# Work units (one per step attempt, one per dense-output sample) per kernel call: ~10-30 ms,
# so a cancel token checked between calls stops the run well within 0.1 s.
CHUNK_WORK = 65_536
# Stage array k (7, 7) and dense-output coefficients q_dense (7, 4) of the kernel state.
_STATE_SHAPES = (7, (7, 4))


@njit(cache=True, nogil=True)
def _dopri45_chunk(
    t_eval,
    inertia,
    inv_inertia,
    torque,
    lam,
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
    run. ``lam`` is the dissipation of :func:`propagation.methods.rk_driver.model_rhs` (0.0: the
    rigid
    body). ``first_step <= 0`` selects the initial step automatically. Attempted steps
    (accepted + rejected) beyond ``max_steps`` stop with ``STATUS_LIMIT``. The samples go
    straight into the trajectory's arrays ``q_out`` (N, 4) and ``w_out`` (N, 3) (no (N, 7)
    buffer and copies). Returns a status code (``propagation.methods.rk_driver``).
    """
    n = 7  # the 7-state problem (y is (7,)): a constant trip count lets LLVM unroll
    n_out = t_eval.shape[0]
    t_bound = t_eval[n_out - 1]
    y_stage = np.empty(n)
    err = np.empty(n)
    work = 0

    begin_integration(
        t_eval, y, f, fstate, istate, first_step, max_step, rtol, atol, inertia, inv_inertia,
        torque, lam, 4,
    )  # fmt: skip
    t, h_abs, t_new, h, n_steps, n_rejected, n_fev, i_out, phase = load_state(fstate, istate)
    status = STATUS_MORE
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
                status = STATUS_OK
                break
        if work >= max_work:
            break
        if n_steps + n_rejected >= max_steps:
            status = STATUS_LIMIT
            break

        h_abs, min_step = clip_step(t, h_abs, max_step)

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
            t_new, h, h_abs = next_step(t, h_abs, t_bound)

            # Runge-Kutta stages (scipy's rk_step: dy = (K[:s]^T a[:s]) h).
            for j in range(n):
                k[0, j] = f[j]
            for s in range(1, 6):
                for j in range(n):
                    acc = 0.0
                    for m in range(s):
                        acc += k[m, j] * _A[s, m]
                    y_stage[j] = y[j] + acc * h
                if lam == 0.0:  # the rigid body: exactly rigid_rhs (model_rhs)
                    rigid_rhs(y_stage, inertia, inv_inertia, torque, k[s])
                else:
                    dissipative_rhs(y_stage, inertia, inv_inertia, torque, lam, k[s])
            for j in range(n):
                acc = 0.0
                for m in range(6):
                    acc += k[m, j] * _B[m]
                y_new[j] = y[j] + h * acc
            if lam == 0.0:
                rigid_rhs(y_new, inertia, inv_inertia, torque, k[6])
            else:
                dissipative_rhs(y_new, inertia, inv_inertia, torque, lam, k[6])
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

            h_abs, accepted = control_step(error_norm, h_abs, rejected, _ERROR_EXPONENT)
            if not accepted:
                rejected = True
                n_rejected += 1
        if too_small:
            status = STATUS_TOO_SMALL_STEP
            break
        if not accepted:
            status = STATUS_LIMIT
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

    store_state(fstate, istate, t, h_abs, t_new, h, n_steps, n_rejected, n_fev, i_out, phase)
    return status


def _kernel_state(y0):
    """Fresh state arrays for :func:`_dopri45_chunk` (``y`` starts as a copy of ``y0``)."""
    return kernel_state(y0, *_STATE_SHAPES)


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
        0.0,  # the rigid body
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
    return status, istate[I_STEPS], istate[I_REJECTED], istate[I_FEV]


KERNEL = CompiledKernel(
    name="rk45",
    chunk=_dopri45_chunk,
    n_stages=_STATE_SHAPES[0],
    dense_shape=_STATE_SHAPES[1],
    scipy_method="RK45",
    note="compiled Dormand-Prince 5(4) kernel (numba), scipy RK45 step control",
)


# --------------------------------------------------------------------------------------------
# Python side
# --------------------------------------------------------------------------------------------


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
    problem : the validated :class:`~propagation.methods.base.Problem`; samples at ``problem.t``.
    rtol : relative tolerance, ``>= 100 eps`` (default :data:`DEFAULT_RTOL` = 3e-14).
    atol : absolute tolerance, ``> 0`` (default :data:`DEFAULT_ATOL` = 3e-15).
    max_step : largest step [s], ``> 0`` (default ``inf``: the controller alone decides).
    first_step : initial step [s] in ``(0, t[-1] - t[0]]``; ``None`` selects it as scipy does.
    max_steps : work limit on attempted (accepted + rejected) steps; ``None``:
        :data:`~propagation.core.limits.DEFAULT_MAX_STEPS` (20 million) in
        the kernel, :data:`~propagation.core.limits.DEFAULT_MAX_STEPS_PYTHON` for a callable torque.
        Exceeding it raises :class:`~propagation.core.limits.WorkLimitExceeded`.
    cancel : token with ``is_set()``, checked between kernel chunks of ~65 000 work units;
        raises :class:`~propagation.core.limits.PropagationCancelled`.

    Returns
    -------
    MethodResult with raw (not renormalised) ``q`` (N, 4), ``omega_B`` (N, 3), accepted steps
    ``n_steps``, right-hand-side evaluations ``n_fev`` and ``extra["n_rejected"]``.
    """
    return run_chunked(
        KERNEL,
        problem,
        rtol=rtol,
        atol=atol,
        max_step=max_step,
        first_step=first_step,
        max_steps=max_steps,
        cancel=cancel,
        chunk_work=CHUNK_WORK,  # read at call time (tests shrink it to resume everywhere)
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

    The right-hand side is :func:`propagation.core.dynamics.state_rhs` (straightforward numpy);
    constant and callable torques are both supported. ``rtol``, ``atol``, ``max_step`` as in
    :func:`run` (same defaults). The solver is scipy's ``RK45`` class itself, subclassed only to
    count accepted steps for ``n_steps`` and to check, before each step, ``cancel`` and
    ``max_steps`` (attempted steps; ``None``:
    :data:`~propagation.core.limits.DEFAULT_MAX_STEPS_PYTHON`).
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
    note = "scipy.integrate.solve_ivp(method='RK45') with the numpy reference RHS"
    return scipy_result(sol, solver, note=note, rtol=rtol, atol=atol, backend="scipy")


# --------------------------------------------------------------------------------------------
# Cost model (the registry's entries of "rk45", "scipy-rk45" and "dop853")
# --------------------------------------------------------------------------------------------

#: Fitted constant of the Dormand-Prince 5(4) step law ``steps ~ C angle / tol^(1/5)``
#: (:func:`propagation.core.limits.rk_steps`; tol = rtol + atol, the error scale of a
#: unit-quaternion component): 0.12 on torque-free runs, made conservative. The estimate is
#: 0.9x-6x the actual steps on the presets and on wild inputs (tests/test_limits.py).
STEP_CONSTANT = 0.14
#: CPU seconds per attempted step (bench_limits.py): the compiled kernel, scipy's RK45 with
#: the numpy reference RHS, and the compiled method's scipy fallback for a callable torque.
_SECONDS_PER_STEP = {"kernel": 0.2e-6, "scipy": 800e-6, "callable": 160e-6}
#: CPU seconds per output sample: dense output and the dispatcher's diagnostics.
SECONDS_PER_SAMPLE = 0.3e-6
#: CPU seconds per step of scipy's RK45 stepping in Python (also the prescribed kinematics).
SCIPY_SECONDS_PER_STEP = _SECONDS_PER_STEP["scipy"]


def dormand_prince_cost(inputs: WorkInputs, *, method: str, compiled: bool) -> Cost:
    """Cost of a Dormand-Prince run: ``compiled`` for the kernel methods (``rk45``; ``dop853``
    is priced alike: the 5th-order law over-counts its 8th-order steps 10-20x on the presets,
    so it bounds them), which fall back to scipy for a callable torque."""
    tol = tolerance(inputs.rtol, inputs.atol, (DEFAULT_RTOL, DEFAULT_ATOL))
    steps = rk_steps(inputs.angle, inputs.duration, tol, 5, STEP_CONSTANT, inputs.max_step)
    kind = "scipy" if not compiled else ("callable" if inputs.callable_torque else "kernel")
    seconds = steps * _SECONDS_PER_STEP[kind] + inputs.n_float * SECONDS_PER_SAMPLE
    budget = DEFAULT_MAX_STEPS if kind == "kernel" else DEFAULT_MAX_STEPS_PYTHON
    detail = (
        f"{method}: ~{steps:.3g} Dormand-Prince steps for {inputs.angle:.3g} rad at tol "
        f"{tol:.3g} (rate at the end {inputs.rate_end:.3g} rad/s){inputs.torque_note}"
    )
    return Cost(steps, seconds, detail, budget)


def cost(inputs: WorkInputs) -> Cost:
    """Cost model of ``"rk45"`` (:func:`dormand_prince_cost`)."""
    return dormand_prince_cost(inputs, method="rk45", compiled=True)


def cost_scipy(inputs: WorkInputs) -> Cost:
    """Cost model of ``"scipy-rk45"`` (:func:`dormand_prince_cost`, stepping in Python)."""
    return dormand_prince_cost(inputs, method="scipy-rk45", compiled=False)

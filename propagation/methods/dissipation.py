"""Internal energy dissipation of a quasi-rigid body: the major-axis rule (issue 9, section 4).

Conventions (docs/conventions.md): ``q = q_BN = [x, y, z, w]`` scalar last, Hamilton product,
``R(q)`` maps body to inertial components; ``h_B`` body components [N m s]; SI units.

Model
-----
Attitude ``q_BN`` and momentum ``h_B`` (integrated as ``[q_BN, w]``, below); with
``w = I^-1 h_B`` (the rate a rigid body with this momentum would have) and a dissipation
constant ``lambda >= 0``::

    omega   = w + lambda h_B x w            body-frame rate [rad/s]
    h_B_dot = h_B x omega                   (Euler's equations, torque-free, for the momentum)
    q_dot   = 1/2 q ⊗ [omega, 0]            (Vincenzi sec. 1 kinematics)

*Assumptions.* A quasi-rigid body: B is the frame of the body's mean shape, ``I`` its
constant inertia; an internal damper (fuel slosh, flexing antennas: Explorer 1's whips) carries
no angular momentum of its own and no external torque acts, so the inertial momentum
``h_N = R(q) h_B`` is fixed. Its only effect is the small rate ``lambda h_B x w`` of the frame
relative to the rigid rate, perpendicular to ``h_B``; energy is ``T = 1/2 h_B . w`` (the rigid
energy of the momentum, what the damper drains). ``lambda = 0`` is the rigid body exactly.

*Units.* ``lambda h x w`` is a rate, so ``lambda`` is in ``rad/s / (N m s * rad/s)
= 1 / (N m s) = s / (kg m^2)``. The tilt of ``h_B`` towards the major axis proceeds at
``lambda |h|^2 (1/I_k - 1/I3)`` [1/s] near it (below), so ``1 / (lambda |h|^2)`` is the
time scale of the relaxation.

*Invariants.* ``d(R h_B)/dt = R (omega x h_B + h_B_dot) = R (omega x h_B + h_B x omega) = 0``
exactly, for any ``lambda``: the kinematics turn the frame at the same ``omega`` that moves
``h_B``. Also ``d|h_B|^2/dt = 2 h_B . (h_B x omega) = 0``. For the energy, with
``dT/dt = w . h_B_dot`` (``I`` symmetric)::

    dT/dt = w . (h x w) + lambda w . (h x (h x w))
          = 0 + lambda w . (h (h . w) - w |h|^2)
          = -lambda (|h|^2 |w|^2 - (h . w)^2) = -lambda |h x w|^2,

so ``dT/dt <= 0`` if and only if ``lambda >= 0`` (equality where ``h x w = 0``: a spin about
a principal axis); a negative ``lambda`` would pump energy in and is refused. The dissipative
part of ``h_B_dot`` is ``-lambda |h|^2 w_perp`` (``w_perp`` the part of ``w`` perpendicular to
``h``), the steepest descent of ``T`` on the momentum sphere (``grad_h T = w``): ``h_B``
leaves any polhode towards lower energy, crosses the separatrix and ends at the energy minimum
``T = |h|^2 / (2 I3)`` on the sphere, a spin about the major axis (Explorer 1, 1958: spun about
its long minor axis, it went into a flat spin within one orbit).

Integration: the compiled kernels of the rigid body (:mod:`propagation.methods.rk_driver`, methods
``rk45`` and ``dop853``) integrate the 7-state ``[q_BN, w]`` with ``w = I^-1 h_B`` the rigid
rate; :func:`propagation.methods.rk_driver.model_rhs` turns ``q`` at ``omega = w + lambda (I w) x
w``
and moves ``w`` by ``w_dot = I^-1 ((I w) x omega)`` (the equations above, divided by ``I``).
At ``lambda = 0`` that right-hand side is the rigid body's, operation for operation, so one
path runs both. Steps, dense output, ``max_steps`` and ``cancel`` are the kernels' (chunks of
work, a cancel check between them); ``rtol``/``atol`` default to the methods' own
(:data:`propagation.methods.rk45.DEFAULT_RTOL`, :data:`~propagation.methods.rk45.DEFAULT_ATOL`).
``scipy-rk45`` runs scipy's ``RK45`` on the same equations (:func:`state_rhs`), stepping in
Python, as it does for the rigid body.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from functools import cached_property
from typing import Any

import numpy as np
from attitude_lab.propagation.core.derived import derived_series
from attitude_lab.propagation.core.dynamics import (
    matrix3,
    momentum_rate_components,
    quat_rate_components,
)
from attitude_lab.propagation.core.finish import finish_trajectory
from attitude_lab.propagation.core.limits import (
    DEFAULT_MAX_STEPS,
    DEFAULT_MAX_STEPS_PYTHON,
    CancelToken,
    WorkEstimate,
    check_cancel,
    resolve_max_steps,
)
from attitude_lab.propagation.core.trajectory import Trajectory
from attitude_lab.propagation.methods import dop853, rk45
from attitude_lab.propagation.methods.base import MethodNotApplicable, MethodResult, Problem
from attitude_lab.propagation.methods.rk45 import DEFAULT_ATOL, DEFAULT_RTOL
from attitude_lab.propagation.methods.rk_driver import (
    CompiledKernel,
    check_tolerances,
    run_chunked,
    scipy_result,
    solve_scipy,
)
from numpy.typing import ArrayLike, NDArray

__all__ = [
    "DISSIPATIVE_METHODS",
    "DissipatedTrajectory",
    "dissipation_problems",
    "dissipation_value_problem",
    "dissipative_rate",
    "estimate_dissipative_work",
    "momentum_for_rate",
    "run_dissipative",
    "state_rhs",
]

#: Methods of :data:`propagation.methods.registry.METHODS` that run the dissipative model, and
#: how.
#: The closed forms (``exact``, ``slewing``) and Patera's increment product (``standard``)
#: describe a rigid body and refuse ``dissipation > 0``.
DISSIPATIVE_METHODS: dict[str, str] = {
    "dop853": "compiled DOP853 kernel (numba)",
    "rk45": "compiled Dormand-Prince 5(4) kernel (numba)",
    "scipy-rk45": "scipy RK45 stepping in Python (uncompiled)",
}


def _kernels() -> dict[str, tuple[CompiledKernel, int]]:
    """Each compiled method's kernel and chunk of work, read at call time (tests shrink the
    chunks to resume everywhere)."""
    return {
        "dop853": (dop853.KERNEL, dop853.CHUNK_WORK),
        "rk45": (rk45.KERNEL, rk45.CHUNK_WORK),
    }


def dissipative_rate(
    h_B: ArrayLike, inertia_B: ArrayLike, dissipation: float
) -> NDArray[np.float64]:
    """Body rate ``omega = I^-1 h + lambda h x (I^-1 h)`` [rad/s], ``(..., 3) -> (..., 3)``.

    ``h_B`` [N m s]; ``inertia_B (3, 3)``; ``dissipation`` = ``lambda`` [1/(N m s)].
    """
    h = np.asarray(h_B, dtype=float)
    w = np.linalg.solve(np.asarray(inertia_B, dtype=float), h[..., None])[..., 0]
    return w + float(dissipation) * np.cross(h, w)


# --------------------------------------------------------------------------------------------
# The dissipative model behind the public entry points (propagate(dissipation=...), scenarios)
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class DissipatedTrajectory(Trajectory):
    """A :class:`~propagation.core.trajectory.Trajectory` of the dissipative model (module
    docstring).

    What :func:`propagation.dispatch.propagate` returns for ``dissipation > 0``, so the CLI,
    the exports and the viewer read it like any run. ``omega_B`` (N, 3) is the frame's rate
    ``omega`` [rad/s] (what turns ``q``); ``rigid_omega_B`` (N, 3) the integrated rigid rate
    ``w = I^-1 h_B`` [rad/s] whose ``T`` and ``h`` are the run's (what the Poinsot and
    stability readouts use); ``h_B = I w`` (N, 3) [N m s] is the run's momentum, not
    ``I omega_B``; ``T = 1/2 w . h_B`` (N,) [J]. ``dissipation`` is ``lambda`` [1/(N m s)].
    """

    rigid_omega_B: NDArray[np.float64] = field(default_factory=lambda: np.empty((0, 3)))
    dissipation: float = 0.0

    def __post_init__(self) -> None:
        super().__post_init__()
        if np.shape(self.rigid_omega_B) != (len(self), 3):
            raise ValueError(
                f"rigid_omega_B must be an ({len(self)}, 3) array of the rigid rate I^-1 h_B "
                f"[rad/s]; got shape {np.shape(self.rigid_omega_B)}"
            )

    @cached_property
    def _derived(self) -> tuple[NDArray[np.float64], ...]:
        # h_B = I w, h_N = R(q) h_B, |h|, T = 1/2 w . h_B: the run's, from the rigid rate.
        return derived_series(self.q, self.rigid_omega_B, self.inertia_B)


def dissipation_value_problem(dissipation: Any) -> str | None:
    """The rule ``dissipation`` (``lambda`` [1/(N m s)]) breaks as a value, or ``None``:
    a finite number (not a boolean) ``>= 0`` (``dT/dt = -lambda |h x w|^2 <= 0``)."""
    if isinstance(dissipation, bool | np.bool_) or not isinstance(
        dissipation, int | float | np.integer | np.floating
    ):
        return f"must be a number [1/(N m s)], got {type(dissipation).__name__} {dissipation!r}"
    lam = float(dissipation)
    if not math.isfinite(lam):
        return f"must be finite, got {dissipation!r}"
    if lam < 0.0:
        return (
            f"must be >= 0 [1/(N m s)] (dT/dt = -lambda |h x w|^2 must not pump energy in), "
            f"got {dissipation!r}"
        )
    return None


def dissipation_problems(
    dissipation: float,
    *,
    method: str,
    torque_given: bool = False,
    prescribed: bool = False,
    options: Mapping[str, Any] | None = None,
) -> list[str]:
    """Why ``dissipation`` cannot run as asked: ``[]`` when it can.

    ``dissipation`` : ``lambda`` [1/(N m s)]; rules: a finite number ``>= 0`` (``dT/dt =
    -lambda |h x w|^2 <= 0``); when ``> 0`` also a method of :data:`DISSIPATIVE_METHODS`, no
    torque (the model keeps ``h_N`` fixed), no prescribed rates, no method options (the
    dissipative integration takes none). Each message states the rule; callers prefix the key.
    """
    bad_value = dissipation_value_problem(dissipation)
    if bad_value is not None:
        return [bad_value]
    if float(dissipation) == 0.0:
        return []
    out = []
    if method not in DISSIPATIVE_METHODS:
        out.append(
            f"method {method!r} describes a rigid body and cannot model dissipation; choose one "
            f"of {', '.join(DISSIPATIVE_METHODS)} or set the dissipation to 0"
        )
    if torque_given:
        out.append(
            "the dissipative model is torque-free (h_N stays fixed); remove the torque or set "
            "the dissipation to 0"
        )
    if prescribed:
        out.append(
            "prescribed rates ([kinematics]) are not integrated from the dynamics, so there is "
            "nothing to dissipate; remove one of them"
        )
    if options:
        out.append(
            f"method options ({', '.join(sorted(options))}) are not used by the dissipative "
            "integration; remove them or set the dissipation to 0"
        )
    return out


def state_rhs(
    inertia_B: ArrayLike, dissipation: float
) -> Callable[[float, NDArray[np.float64]], NDArray[np.float64]]:
    """``f(t, x) -> x_dot (7,)`` of the state ``x = [q_BN (4), w (3)]``, ``w = I^-1 h_B``.

    The equations of :func:`propagation.methods.rk_driver.model_rhs` in numpy (for scipy's
    ``solve_ivp``, method ``scipy-rk45``): ``omega = w + lambda (I w) x w``, ``q_dot =
    1/2 q ⊗ [omega, 0]``, ``w_dot = I^-1 ((I w) x omega)``. ``inertia_B`` (3, 3) [kg m^2],
    ``dissipation`` ``lambda`` [1/(N m s)]; torque-free.
    """
    inertia = np.asarray(inertia_B, dtype=float)
    (a, b, c), (d, e, f), (g, hh, i) = matrix3(inertia)
    (ia, ib, ic), (id_, ie, if_), (ig, ih, ii) = matrix3(np.linalg.inv(inertia))
    lam = float(dissipation)

    def rhs(t: float, x: NDArray[np.float64]) -> NDArray[np.float64]:
        qx, qy, qz, qw, w1, w2, w3 = x.tolist()
        h1 = a * w1 + b * w2 + c * w3
        h2 = d * w1 + e * w2 + f * w3
        h3 = g * w1 + hh * w2 + i * w3
        omega = (
            w1 + lam * (h2 * w3 - h3 * w2),
            w2 + lam * (h3 * w1 - h1 * w3),
            w3 + lam * (h1 * w2 - h2 * w1),
        )
        # Torque-free Euler's equations for h (dynamics' form), then w_dot = I^-1 h_dot.
        r1, r2, r3 = momentum_rate_components(omega, (h1, h2, h3))
        return np.array(
            [
                *quat_rate_components((qx, qy, qz, qw), omega),
                ia * r1 + ib * r2 + ic * r3,
                id_ * r1 + ie * r2 + if_ * r3,
                ig * r1 + ih * r2 + ii * r3,
            ]
        )

    return rhs


def _run_scipy(
    problem: Problem,
    lam: float,
    *,
    rtol: float,
    atol: float,
    max_steps: int | None,
    cancel: CancelToken | None,
) -> MethodResult:
    """``scipy-rk45`` on the dissipative equations: scipy's RK45 behind the step counter of
    :func:`propagation.methods.rk_driver.solve_scipy` (same limits as the rigid ``scipy-rk45``)."""
    rtol, atol, max_step = check_tolerances(rtol, atol, np.inf)
    sol, solver = solve_scipy(
        problem,
        state_rhs(problem.inertia_B, lam),
        rtol=rtol,
        atol=atol,
        max_step=max_step,
        max_steps=resolve_max_steps(max_steps, default=DEFAULT_MAX_STEPS_PYTHON),
        cancel=cancel,
        method_name="scipy-rk45 (dissipative model)",
    )
    note = "scipy.integrate.solve_ivp(method='RK45') on the dissipative equations (numpy RHS)"
    return scipy_result(sol, solver, note=note, rtol=rtol, atol=atol, backend="scipy")


def run_dissipative(
    problem: Problem,
    *,
    dissipation: float,
    method: str = "dop853",
    rtol: float | None = None,
    atol: float | None = None,
    max_steps: int | None = None,
    cancel: CancelToken | None = None,
) -> DissipatedTrajectory:
    """Run the dissipative model on a torque-free ``problem`` with ``method``'s integrator.

    The one integration entry point of the model (:func:`propagation.dispatch.propagate`
    with ``dissipation=`` calls it). ``method`` a key of :data:`DISSIPATIVE_METHODS`:
    ``rk45``/``dop853`` run the compiled kernels (module docstring), ``scipy-rk45`` scipy's
    RK45. ``rtol``/``atol`` ``None``: the methods' defaults (3e-14, 3e-15). ``max_steps``
    (attempted steps; ``None``: :data:`~propagation.core.limits.DEFAULT_MAX_STEPS`, or
    :data:`~propagation.core.limits.DEFAULT_MAX_STEPS_PYTHON` for ``scipy-rk45``) and ``cancel``
    as for the rigid body: :class:`~propagation.core.limits.WorkLimitExceeded`,
    :class:`~propagation.core.limits.PropagationCancelled`. ``dissipation = 0`` runs the rigid
    body through the same path (what :func:`propagate` does without this function).

    ``problem.omega0_B`` is the body's rate at ``t[0]`` (what the trajectory's
    ``omega_B[0]`` shows): the initial momentum ``h_B0`` is the solution of
    ``omega0 = I^-1 h + lambda h x I^-1 h`` (:func:`momentum_for_rate`). Raises
    :class:`~propagation.methods.base.MethodNotApplicable` naming the rule broken
    (:func:`dissipation_problems`).
    """
    problems = dissipation_problems(
        dissipation, method=method, torque_given=not problem.torque_free
    )
    if problems:
        raise MethodNotApplicable("dissipation: " + "; ".join(problems))
    if method not in DISSIPATIVE_METHODS:  # lambda = 0 passes the checks with any method
        raise MethodNotApplicable(
            f"dissipation: method {method!r} does not run the dissipative model; choose one "
            f"of {', '.join(DISSIPATIVE_METHODS)}"
        )
    lam = float(dissipation)
    rtol = DEFAULT_RTOL if rtol is None else rtol
    atol = DEFAULT_ATOL if atol is None else atol
    check_cancel(cancel)
    inertia = problem.inertia_B
    # The integrated state is the rigid rate of h_B0 (omega0 itself at lambda = 0, unrounded).
    w0 = problem.omega0_B
    if lam != 0.0:
        h0 = momentum_for_rate(problem.omega0_B, inertia, lam)
        w0 = np.asarray(np.linalg.solve(inertia, h0), dtype=np.float64)
    rigid = Problem(problem.t, problem.q0, w0, inertia, None)
    started = time.perf_counter()
    kernels = _kernels()
    if method in kernels:
        kernel, chunk_work = kernels[method]
        result = run_chunked(
            kernel,
            rigid,
            rtol=rtol,
            atol=atol,
            max_step=np.inf,
            first_step=None,
            max_steps=max_steps,
            cancel=cancel,
            chunk_work=chunk_work,
            dissipation=lam,
        )
    else:
        result = _run_scipy(rigid, lam, rtol=rtol, atol=atol, max_steps=max_steps, cancel=cancel)
    wall = time.perf_counter() - started
    check_cancel(cancel)
    extra = {
        "n_steps": int(result.n_steps),
        "n_fev": int(result.n_fev),
        "wall_time_s": wall,
        "method": method,
        "dissipation": lam,
        "notes": [
            f"dissipative quasi-rigid body, lambda = {lam:g} 1/(N m s): "
            f"{DISSIPATIVE_METHODS[method]} at rtol {result.extra['rtol']:g}, atol "
            f"{result.extra['atol']:g}; T falls by design, h_N stays fixed",
            *result.notes,
        ],
        **result.extra,
    }
    # The finishing pass of every method, on the rigid rate: its T, |h| and h_N drift are the
    # model's (h = I w), and it normalises q in place.
    base = finish_trajectory(
        t=problem.t,
        q_raw=result.q,
        omega_B=result.omega_B,
        inertia_B=inertia,
        q_ref=problem.q0,
        method=method,
        extra=extra,
        copy=False,
    )
    w = base.omega_B
    frame_rate = w if lam == 0.0 else w + lam * np.cross(w @ inertia.T, w)
    return DissipatedTrajectory(
        t=base.t,
        q=base.q,
        omega_B=frame_rate,
        inertia_B=inertia,
        method=method,
        diagnostics=base.diagnostics,
        torque_B=None,
        rigid_omega_B=w,
        dissipation=lam,
    )


def momentum_for_rate(
    omega_B: ArrayLike, inertia_B: ArrayLike, dissipation: float
) -> NDArray[np.float64]:
    """The momentum ``h_B`` (3,) [N m s] whose body rate :func:`dissipative_rate` is ``omega_B``.

    ``omega_B`` (3,) [rad/s], ``inertia_B`` (3, 3) [kg m^2], ``dissipation`` ``lambda``
    [1/(N m s)]. Newton's method on ``F(h) = I^-1 h + lambda h x I^-1 h - omega`` from the rigid
    guess ``h = I omega`` (exact for ``lambda = 0`` or a principal-axis spin, where
    ``h x I^-1 h = 0``), to rounding. ``ValueError`` when it does not converge (``lambda |h|``
    far above 1, where the dissipative term would dominate the rate).
    """
    inertia = np.asarray(inertia_B, dtype=float)
    inv = np.linalg.inv(inertia)
    omega = np.asarray(omega_B, dtype=float)
    lam = float(dissipation)
    h = inertia @ omega
    scale = max(float(np.linalg.norm(omega)), 1e-300)

    def skew(v: NDArray[np.float64]) -> NDArray[np.float64]:
        return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])

    for _ in range(50):
        w = inv @ h
        residual = w + lam * np.cross(h, w) - omega
        if float(np.linalg.norm(residual)) <= 4.0 * np.finfo(float).eps * scale:
            return h
        jac = inv + lam * (skew(h) @ inv - skew(w))
        h = h - np.linalg.solve(jac, residual)
    w = inv @ h
    if float(np.linalg.norm(w + lam * np.cross(h, w) - omega)) <= 1e-12 * scale:
        return h
    raise ValueError(
        f"dissipation: no angular momentum gives the initial rate {omega.tolist()} rad/s at "
        f"lambda = {lam:g} 1/(N m s) (lambda |h| = {lam * float(np.linalg.norm(h)):.3g} is far "
        "above 1); lower the dissipation or the rates"
    )


# Work model of the dissipative integration: accepted steps = c * angle / tol^(1/p), fitted
# with scipy on 45 runs of 3 bodies (0.3-6 rad/s, tol 1e-8..1e-13; c 0.09-0.11 DOP853, 0.11-0.13
# RK45); the compiled kernels take the same steps. The seconds per step are the figures of
# benchmarks/bench_dissipation.py (docs/benchmarks.md) made conservative (about 1.5-2x).
_WORK_C = {"dop853": 0.12, "rk45": 0.14, "scipy-rk45": 0.14}
_WORK_ORDER = {"dop853": 8, "rk45": 5, "scipy-rk45": 5}
_WORK_S_PER_STEP = {"dop853": 6e-6, "rk45": 1.2e-6, "scipy-rk45": 90e-6}
#: Per output sample: the kernels' dense output and finishing pass; solve_ivp's in Python.
_WORK_S_PER_SAMPLE = {"dop853": 0.5e-6, "rk45": 0.5e-6, "scipy-rk45": 5e-6}


def estimate_dissipative_work(
    *,
    omega0_B: ArrayLike,
    duration: float,
    step: float,
    method: str = "dop853",
    rtol: float | None = None,
    atol: float | None = None,
) -> WorkEstimate:
    """Predicted work of :func:`run_dissipative` (pure, microseconds; never raises).

    ``omega0_B`` (3,) [rad/s], ``duration``, ``step`` [s], ``method`` a key of
    :data:`DISSIPATIVE_METHODS` (another name is priced as ``dop853``), tolerances ``None``
    for the methods' defaults. Model (fitted, see the constants): ``steps = 1.5 (c |omega0|
    duration / (rtol + atol)^(1/p) + 20)``. The rate only falls as the spin settles on the
    major axis, so ``|omega0|`` bounds it.
    """
    key = method if method in _WORK_C else "dop853"
    with np.errstate(all="ignore"):
        w = float(np.linalg.norm(np.asarray(omega0_B, dtype=float)))
        duration, step = float(duration), float(step)
        tol = (DEFAULT_RTOL if rtol is None else float(rtol)) + (
            DEFAULT_ATOL if atol is None else float(atol)
        )
        angle = w * duration
        steps = 1.5 * (_WORK_C[key] * angle / tol ** (1.0 / _WORK_ORDER[key]) + 20.0)
        n = duration / step + 2.0 if step > 0.0 else math.inf
        seconds = steps * _WORK_S_PER_STEP[key] + n * _WORK_S_PER_SAMPLE[key]
    steps = math.inf if math.isnan(steps) else steps
    seconds = math.inf if math.isnan(seconds) else seconds
    samples = int(min(n, 2**62)) if math.isfinite(n) else 2**62
    budget = DEFAULT_MAX_STEPS_PYTHON if key == "scipy-rk45" else DEFAULT_MAX_STEPS
    detail = (
        f"{method} (dissipative model): ~{steps:.3g} steps of the {DISSIPATIVE_METHODS[key]} "
        f"for {angle:.3g} rad at tol {tol:.3g}; about {seconds:.3g} s; default max_steps "
        f"{budget}"
    )
    return WorkEstimate(
        steps=float(steps),
        samples=samples,
        seconds=float(seconds),
        detail=detail,
        default_max_steps=budget,
    )

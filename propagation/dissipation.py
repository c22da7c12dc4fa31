"""Internal energy dissipation of a quasi-rigid body: the major-axis rule (issue 9, section 4).

Conventions (docs/conventions.md): ``q = q_BN = [x, y, z, w]`` scalar last, Hamilton product,
``R(q)`` maps body to inertial components; ``h_B`` body components [N m s]; SI units.

Model
-----
State ``[q_BN (4), h_B (3)]``; with ``w = I^-1 h_B`` (the rate a rigid body with this momentum
would have) and a dissipation constant ``lambda >= 0``::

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

Integration: ``scipy.integrate.solve_ivp`` with ``DOP853`` at explicit ``rtol``/``atol``; the
step budget ``max_steps`` (:mod:`propagation.limits`) is enforced on right-hand-side
evaluations (``EVALS_PER_STEP`` per step; solve_ivp does not expose its step count) and
``cancel`` is polled every ``_POLL`` evaluations.
"""

from __future__ import annotations

import math
import time
from collections.abc import Mapping
from dataclasses import dataclass, field
from functools import cached_property
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .dynamics import (
    matrix3,
    momentum_rate_components,
    quat_rate_components,
    validate_inertia,
    validate_vector,
)
from .limits import (
    DEFAULT_MAX_STEPS_PYTHON,
    CancelToken,
    WorkEstimate,
    WorkLimitExceeded,
    check_cancel,
    resolve_max_steps,
)
from .quaternion import quat_continuous, quat_normalize, quat_rotate
from .trajectory import Trajectory

if TYPE_CHECKING:
    from .propagate import Problem

__all__ = [
    "DEFAULT_ATOL",
    "DEFAULT_RTOL",
    "DISSIPATIVE_METHODS",
    "EVALS_PER_STEP",
    "DissipatedTrajectory",
    "DissipativeTrajectory",
    "dissipation_problems",
    "dissipation_value_problem",
    "dissipative_rate",
    "estimate_dissipative_work",
    "momentum_for_rate",
    "propagate_dissipative",
    "run_dissipative",
]

#: Default tolerances of the DOP853 integration (relative; absolute in q and h_B units).
DEFAULT_RTOL = 1e-11
DEFAULT_ATOL = 1e-12
#: Right-hand-side evaluations per DOP853 step: 12 (its 12 stages, first same as last); a step
#: holding output times costs 3 more (dense output), a rejected one 11. The budget charges 12,
#: so a run never takes more than ``max_steps`` steps (it may stop from ~0.8 ``max_steps`` on).
EVALS_PER_STEP = 12
#: The same for scipy's RK45 (6 stages, first same as last).
_EVALS_PER_STEP = {"DOP853": EVALS_PER_STEP, "RK45": 6}
#: Methods of :data:`propagation.propagate.METHODS` that run the dissipative model, and the
#: scipy integrator each uses for it (uncompiled: the compiled kernels integrate the rigid
#: body only). The closed forms (``exact``, ``slewing``) and Patera's increment product
#: (``standard``) describe a rigid body and refuse ``dissipation > 0``.
DISSIPATIVE_METHODS: dict[str, str] = {"dop853": "DOP853", "rk45": "RK45", "scipy-rk45": "RK45"}
#: Evaluations between two looks at the cancel token (~10 us each: ~10 ms).
_POLL = 1000
#: Largest number of output samples accepted.
_MAX_SAMPLES = 2_000_000


def dissipative_rate(
    h_B: ArrayLike, inertia_B: ArrayLike, dissipation: float
) -> NDArray[np.float64]:
    """Body rate ``omega = I^-1 h + lambda h x (I^-1 h)`` [rad/s], ``(..., 3) -> (..., 3)``.

    ``h_B`` [N m s]; ``inertia_B (3, 3)``; ``dissipation`` = ``lambda`` [1/(N m s)].
    """
    h = np.asarray(h_B, dtype=float)
    w = np.linalg.solve(np.asarray(inertia_B, dtype=float), h[..., None])[..., 0]
    return w + float(dissipation) * np.cross(h, w)


@dataclass(frozen=True, eq=False)
class DissipativeTrajectory:
    """A run of the dissipative model (module docstring), ``N`` samples.

    t : (N,) [s]; q : (N, 4) unit, sign-continuous ``q_BN``; omega_B : (N, 3) body-frame rate
    ``omega`` [rad/s]; h_B : (N, 3) [N m s]; h_N : (N, 3) ``R(q) h_B``; T : (N,) energy
    ``1/2 h . I^-1 h`` [J]; inertia_B : (3, 3); dissipation : ``lambda`` [1/(N m s)];
    diagnostics : ``n_fev`` (right-hand-side evaluations), ``max_quat_norm_error``, ``h_N_drift``
    (``max |h_N - h_N[0]| / |h_N[0]|``), ``rtol``, ``atol``, ``wall_time_s``.

    Not a :class:`~propagation.trajectory.Trajectory`: that class derives ``h_B = I omega_B``,
    which is wrong here by the ``lambda`` term (``omega != I^-1 h``).
    """

    t: NDArray[np.float64]
    q: NDArray[np.float64]
    omega_B: NDArray[np.float64]
    h_B: NDArray[np.float64]
    h_N: NDArray[np.float64]
    T: NDArray[np.float64]
    inertia_B: NDArray[np.float64]
    dissipation: float
    diagnostics: dict[str, Any] = field(default_factory=dict)

    def __len__(self) -> int:
        return int(self.t.shape[0])

    @property
    def rigid_omega_B(self) -> NDArray[np.float64]:
        """(N, 3) the rigid rate ``I^-1 h_B`` [rad/s]: the rate whose ``T`` and ``h`` are the
        run's (``omega_B`` differs from it by the dissipative term)."""
        return np.linalg.solve(np.asarray(self.inertia_B, float), np.asarray(self.h_B).T).T


def _grid(t: ArrayLike | None, duration: float | None, step: float | None) -> NDArray:
    """Output times ``(N,)``: ``t`` itself, or ``0, step, ...`` ending exactly at ``duration``."""
    if t is not None:
        if duration is not None or step is not None:
            raise ValueError("give either t or duration and step, not both")
        grid = np.asarray(t, dtype=float)
        if grid.ndim != 1 or grid.shape[0] < 2:
            raise ValueError("t must be a 1-D array of at least two output times")
        if not np.all(np.isfinite(grid)) or np.any(np.diff(grid) <= 0.0):
            raise ValueError("t must be finite and strictly increasing")
    else:
        if duration is None or step is None:
            raise ValueError("give the output times t, or both duration and step")
        duration, step = float(duration), float(step)
        if not (math.isfinite(duration) and duration > 0.0):
            raise ValueError(f"duration must be a positive number of seconds; got {duration}")
        if not (math.isfinite(step) and 0.0 < step <= duration):
            raise ValueError(f"step must be a positive number of seconds <= duration; got {step}")
        n = int(math.floor(duration / step * (1.0 + 1e-12)))
        if n + 2 > _MAX_SAMPLES:
            raise ValueError(f"duration/step gives {n + 1} samples; at most {_MAX_SAMPLES}")
        grid = step * np.arange(n + 1, dtype=float)
        if duration - n * step > 1e-9 * max(step, 1.0):
            grid = np.append(grid, duration)
        else:
            grid[-1] = duration
    if grid.shape[0] > _MAX_SAMPLES:
        raise ValueError(f"t has {grid.shape[0]} samples; at most {_MAX_SAMPLES} are allowed")
    return grid


def _tolerance(value: Any, name: str) -> float:
    v = float(value)
    if not (math.isfinite(v) and 0.0 < v < 1.0):
        raise ValueError(f"{name} must be a number in (0, 1); got {value!r}")
    return v


def propagate_dissipative(
    *,
    inertia_B: ArrayLike,
    omega0_B: ArrayLike,
    q0: ArrayLike = (0.0, 0.0, 0.0, 1.0),
    dissipation: float,
    t: ArrayLike | None = None,
    duration: float | None = None,
    step: float | None = None,
    rtol: float = DEFAULT_RTOL,
    atol: float = DEFAULT_ATOL,
    max_steps: int | None = None,
    cancel: CancelToken | None = None,
    integrator: str = "DOP853",
) -> DissipativeTrajectory:
    """Integrate the dissipative quasi-rigid body (module docstring) with DOP853 (or RK45).

    Parameters
    ----------
    inertia_B : (3, 3) [kg m^2] or (3,) principal moments; physical.
    omega0_B : (3,) [rad/s], read as the rigid rate ``I^-1 h_B0`` (so ``h_B0 = I omega0_B``,
        the same momentum, ``h_N`` and ``T0`` as the rigid run from the same inputs).
    q0 : (4,) ``q_BN`` at ``t[0]``, scalar last (normalised here).
    dissipation : ``lambda >= 0`` [1/(N m s)]; 0 is the rigid body.
    t, duration, step : output times (``t`` (N,) strictly increasing, or ``0..duration`` by
        ``step``, the last sample exactly at ``duration``).
    rtol, atol : DOP853 tolerances, each in (0, 1) (defaults :data:`DEFAULT_RTOL`,
        :data:`DEFAULT_ATOL`; ``atol`` applies to ``q`` and to ``h_B`` [N m s] alike).
    max_steps : step budget (``None``: :data:`~propagation.limits.DEFAULT_MAX_STEPS_PYTHON`);
        exceeding it raises :class:`~propagation.limits.WorkLimitExceeded`.
    cancel : token with ``is_set()``; once set the run stops with
        :class:`~propagation.limits.PropagationCancelled`.
    integrator : scipy's ``"DOP853"`` (default) or ``"RK45"``.
    """
    started = time.perf_counter()
    inertia = validate_inertia(inertia_B, name="inertia_B")
    omega0 = validate_vector(omega0_B, name="omega0_B")
    q_init = quat_normalize(validate_vector(q0, name="q0", size=4), name="q0")
    lam = float(dissipation)
    if not math.isfinite(lam) or lam < 0.0:
        raise ValueError(
            f"dissipation must be a finite number >= 0 [1/(N m s)] (dT/dt = -lambda |h x w|^2 "
            f"<= 0 needs lambda >= 0); got {dissipation!r}"
        )
    rtol = _tolerance(rtol, "rtol")
    atol = _tolerance(atol, "atol")
    if integrator not in _EVALS_PER_STEP:
        raise ValueError(
            f"integrator must be one of {', '.join(_EVALS_PER_STEP)}; got {integrator!r}"
        )
    budget = resolve_max_steps(max_steps, default=DEFAULT_MAX_STEPS_PYTHON)
    grid = _grid(t, duration, step)
    check_cancel(cancel)

    (a, b, c), (d, e, f), (g, hh, i) = matrix3(np.linalg.inv(inertia))
    max_fev = _EVALS_PER_STEP[integrator] * budget
    n_fev = 0

    t_end = float(grid[-1])

    def rhs(t_now: float, x: NDArray[np.float64]) -> NDArray[np.float64]:
        nonlocal n_fev
        n_fev += 1
        if n_fev % _POLL == 0:
            check_cancel(cancel)
        if n_fev > max_fev:
            # Worded like propagation.limits' messages (kept local: that module is in flux).
            raise WorkLimitExceeded(
                f"dissipation: work limit exceeded: max_steps = {budget} ({budget} {integrator} "
                f"steps reached at t = {t_now:.6g} s of {t_end:.6g} s); shorten the duration, "
                "lower the rates or the dissipation, loosen rtol/atol, or raise max_steps"
            )
        qx, qy, qz, qw, h1, h2, h3 = x.tolist()
        w1 = a * h1 + b * h2 + c * h3
        w2 = d * h1 + e * h2 + f * h3
        w3 = g * h1 + hh * h2 + i * h3
        w = (
            w1 + lam * (h2 * w3 - h3 * w2),
            w2 + lam * (h3 * w1 - h1 * w3),
            w3 + lam * (h1 * w2 - h2 * w1),
        )
        # Kinematics and torque-free Euler's equations h_dot = -omega x h (dynamics' forms).
        return np.array(
            [
                *quat_rate_components((qx, qy, qz, qw), w),
                *momentum_rate_components(w, (h1, h2, h3)),
            ]
        )

    from scipy.integrate import solve_ivp  # ~0.1 s to import: only when a run needs it

    y0 = np.concatenate([q_init, inertia @ omega0])
    sol = solve_ivp(
        rhs,
        (float(grid[0]), float(grid[-1])),
        y0,
        method=integrator,
        t_eval=grid,
        rtol=rtol,
        atol=atol,
    )
    if sol.status != 0:
        raise RuntimeError(f"dissipation: {integrator} failed: {sol.message}")
    q_raw = sol.y[:4].T
    h_B = sol.y[4:].T.copy()
    q_unit = quat_continuous(q_raw / np.linalg.norm(q_raw, axis=-1, keepdims=True))
    omega = dissipative_rate(h_B, inertia, lam)
    T = 0.5 * np.sum(h_B * np.linalg.solve(inertia, h_B.T).T, axis=-1)
    h_N = quat_rotate(q_unit, h_B)
    h0 = float(np.linalg.norm(h_N[0]))
    drift = float(np.max(np.linalg.norm(h_N - h_N[0], axis=-1)) / h0) if h0 > 0.0 else 0.0
    diagnostics = {
        "n_fev": int(sol.nfev),
        "max_quat_norm_error": float(np.max(np.abs(np.linalg.norm(q_raw, axis=-1) - 1.0))),
        "h_N_drift": drift,
        "rtol": rtol,
        "atol": atol,
        "wall_time_s": time.perf_counter() - started,
    }
    return DissipativeTrajectory(
        t=grid,
        q=q_unit,
        omega_B=omega,
        h_B=h_B,
        h_N=h_N,
        T=T,
        inertia_B=inertia,
        dissipation=lam,
        diagnostics=diagnostics,
    )


# --------------------------------------------------------------------------------------------
# The dissipative model behind the public entry points (propagate(dissipation=...), scenarios)
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class DissipatedTrajectory(Trajectory):
    """A :class:`~propagation.trajectory.Trajectory` of the dissipative model (module docstring).

    What :func:`propagation.propagate.propagate` returns for ``dissipation > 0``, so the CLI,
    the exports and the viewer read it like any run. ``omega_B`` (N, 3) is the frame's rate
    ``omega`` [rad/s] (what turns ``q``); ``h_B`` (N, 3) [N m s] is the integrated momentum
    (``stored_h_B``), not ``I omega_B``; ``T`` (N,) is ``1/2 h_B . I^-1 h_B`` [J];
    ``rigid_omega_B`` (N, 3) the rigid rate ``I^-1 h_B`` whose ``T`` and ``h`` are the run's
    (what the Poinsot and stability readouts use). ``dissipation`` is ``lambda`` [1/(N m s)].
    """

    stored_h_B: NDArray[np.float64] | None = None
    dissipation: float = 0.0

    @cached_property
    def _derived(self) -> tuple[NDArray[np.float64], ...]:
        h_B = np.asarray(self.stored_h_B, dtype=float)
        h_N = quat_rotate(self.q, h_B)
        h_norm = np.linalg.norm(h_B, axis=-1)
        T = 0.5 * np.sum(h_B * self.rigid_omega_B, axis=-1)
        return h_B, h_N, h_norm, T

    @cached_property
    def rigid_omega_B(self) -> NDArray[np.float64]:
        """(N, 3) the rigid rate ``I^-1 h_B`` [rad/s] (``omega_B`` minus the dissipative term)."""
        inertia = np.asarray(self.inertia_B, float)
        return np.linalg.solve(inertia, np.asarray(self.stored_h_B, float).T).T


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

    ``method`` a key of :data:`DISSIPATIVE_METHODS`; ``rtol``/``atol`` ``None``: this module's
    :data:`DEFAULT_RTOL`/:data:`DEFAULT_ATOL` (the compiled kernels' 3e-14 would be slow in
    Python). ``problem.omega0_B`` is the body's rate at ``t[0]`` (what the trajectory's
    ``omega_B[0]`` shows): the initial momentum ``h_B0`` is the solution of
    ``omega0 = I^-1 h + lambda h x I^-1 h`` (:func:`momentum_for_rate`). Raises
    :class:`~propagation.propagate.MethodNotApplicable` naming the rule broken
    (:func:`dissipation_problems`).
    """
    from .propagate import MethodNotApplicable

    problems = dissipation_problems(
        dissipation, method=method, torque_given=not problem.torque_free
    )
    if problems:
        raise MethodNotApplicable("dissipation: " + "; ".join(problems))
    integrator = DISSIPATIVE_METHODS[method]
    h0 = momentum_for_rate(problem.omega0_B, problem.inertia_B, float(dissipation))
    run = propagate_dissipative(
        inertia_B=problem.inertia_B,
        omega0_B=np.linalg.solve(problem.inertia_B, h0),  # the rigid rate of h_B0
        q0=problem.q0,
        dissipation=float(dissipation),
        t=problem.t,
        rtol=DEFAULT_RTOL if rtol is None else rtol,
        atol=DEFAULT_ATOL if atol is None else atol,
        max_steps=max_steps,
        cancel=cancel,
        integrator=integrator,
    )
    T = run.T
    h = np.linalg.norm(run.h_B, axis=-1)
    diag = dict(run.diagnostics)
    diag.update(
        {
            "percent_variation_T": _percent_variation(T),
            "percent_variation_h": _percent_variation(h),
            "n_samples": len(run),
            "n_steps": int(diag["n_fev"]) // _EVALS_PER_STEP[integrator],
            "method": method,
            "dissipation": run.dissipation,
            "notes": [
                f"dissipative quasi-rigid body, lambda = {run.dissipation:g} 1/(N m s): "
                f"scipy {integrator} (uncompiled) at rtol {diag['rtol']:g}, atol "
                f"{diag['atol']:g}; T falls by design, h_N stays fixed"
            ],
        }
    )
    return DissipatedTrajectory(
        t=run.t,
        q=run.q,
        omega_B=run.omega_B,
        inertia_B=run.inertia_B,
        method=method,
        diagnostics=diag,
        torque_B=None,
        stored_h_B=run.h_B,
        dissipation=run.dissipation,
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


def _percent_variation(x: NDArray[np.float64]) -> float:
    """Vincenzi sec. 3: ``(max - min) / max * 100``."""
    hi = float(np.max(x))
    return 0.0 if hi == 0.0 else (hi - float(np.min(x))) / hi * 100.0


# Work model of the dissipative integration (fitted on 45 runs of 3 bodies, 0.3-6 rad/s,
# tol 1e-8..1e-13: accepted steps = c * angle / tol^(1/p) with c 0.09-0.11 (DOP853) and
# 0.11-0.13 (RK45), ~100 us (DOP853) and ~60 us (RK45) per step on the 2-core machine).
# The constants below are those figures made conservative (about 1.5-2x).
_WORK_C = {"DOP853": 0.12, "RK45": 0.14}
_WORK_ORDER = {"DOP853": 8, "RK45": 5}
_WORK_S_PER_STEP = {"DOP853": 150e-6, "RK45": 90e-6}
_WORK_S_PER_SAMPLE = 5e-6  # solve_ivp's dense output at each output time, in Python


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
    :data:`DISSIPATIVE_METHODS`, tolerances ``None`` for this module's defaults. Model (fitted,
    see the constants): ``steps = 1.5 (c |omega0| duration / (rtol + atol)^(1/p) + 20)``. The
    rate only falls as the spin settles on the major axis, so ``|omega0|`` bounds it.
    """
    integrator = DISSIPATIVE_METHODS.get(method, "DOP853")
    with np.errstate(all="ignore"):
        w = float(np.linalg.norm(np.asarray(omega0_B, dtype=float)))
        duration, step = float(duration), float(step)
        tol = (DEFAULT_RTOL if rtol is None else float(rtol)) + (
            DEFAULT_ATOL if atol is None else float(atol)
        )
        angle = w * duration
        order = _WORK_ORDER[integrator]
        steps = 1.5 * (_WORK_C[integrator] * angle / tol ** (1.0 / order) + 20.0)
        n = duration / step + 2.0 if step > 0.0 else math.inf
        seconds = steps * _WORK_S_PER_STEP[integrator] + n * _WORK_S_PER_SAMPLE
    steps = math.inf if math.isnan(steps) else steps
    seconds = math.inf if math.isnan(seconds) else seconds
    samples = int(min(n, 2**62)) if math.isfinite(n) else 2**62
    detail = (
        f"{method} (dissipative model): ~{steps:.3g} scipy {integrator} steps for {angle:.3g} "
        f"rad at tol {tol:.3g}; about {seconds:.3g} s; default max_steps "
        f"{DEFAULT_MAX_STEPS_PYTHON}"
    )
    return WorkEstimate(steps=float(steps), samples=samples, seconds=float(seconds), detail=detail)

"""The keyword-form propagator and the contract every propagation method implements.

:func:`propagate` validates its inputs, builds a :class:`Problem`, hands it to the chosen
method's ``run`` function, and wraps the :class:`MethodResult` into a
:class:`~propagation.core.trajectory.Trajectory` with Vincenzi's diagnostics.

Method contract (one module per method)::

    def run(problem: Problem, *, <method keywords with documented defaults>,
            max_steps: int | None = None, cancel: CancelToken | None = None) -> MethodResult

``max_steps`` is the method's work limit (``None``: its default, :mod:`propagation.core.limits`);
exceeding it raises :class:`~propagation.core.limits.WorkLimitExceeded`. ``cancel`` is checked at
least every ~0.1 s; once set the method raises
:class:`~propagation.core.limits.PropagationCancelled`.
Neither returns partial output.

``MethodResult.q`` is the method's raw quaternion output (its deviation from unit norm is
reported as ``max_quat_norm_error``); normalisation and sign continuity happen here, once.
A method that cannot represent a problem raises :class:`MethodNotApplicable` with a message
that says why.
"""

from __future__ import annotations

import importlib
import inspect
import math
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from attitude_lab.propagation.core.dynamics import TorqueFunction, validate_inertia, validate_vector
from attitude_lab.propagation.core.limits import CancelToken, check_cancel, resolve_max_steps
from attitude_lab.propagation.core.quaternion import quat_normalize
from attitude_lab.propagation.core.trajectory import Trajectory
from numpy.typing import ArrayLike, NDArray

__all__ = [
    "MAX_MAGNITUDE",
    "METHODS",
    "MAX_SAMPLES",
    "MIN_TOLERANCE",
    "MethodNotApplicable",
    "MethodResult",
    "Problem",
    "initial_quaternion",
    "keyword_options",
    "magnitude_problems",
    "method_options",
    "propagate",
    "resolve_method",
    "run_problem",
    "time_grid",
]

#: name -> "module:function" of each method's ``run``; imported on first use.
METHODS: Mapping[str, str] = {
    "rk45": "attitude_lab.propagation.methods.rk45:run",
    "dop853": "attitude_lab.propagation.methods.dop853:run",
    "scipy-rk45": "attitude_lab.propagation.methods.rk45:run_scipy",
    "slewing": "attitude_lab.propagation.methods.slewing:run",
    "standard": "attitude_lab.propagation.methods.standard:run",
    "exact": "attitude_lab.propagation.methods.exact:run",
}

#: Largest number of output samples accepted (a guard against a mistyped step in a GUI).
MAX_SAMPLES = 2_000_000


class MethodNotApplicable(ValueError):
    """The chosen method cannot represent this problem (e.g. ``"exact"`` with a torque)."""


@dataclass(frozen=True, eq=False)
class Problem:
    """A validated initial-value problem for the attitude state ``[q_BN, omega_B]``.

    t : (N,) output times [s], strictly increasing; the initial state is at ``t[0]``.
    q0 : (4,) unit ``q_BN`` at ``t[0]``, scalar last.
    omega0_B : (3,) body rates at ``t[0]`` [rad/s].
    inertia_B : (3, 3) symmetric positive-definite inertia [kg m^2].
    torque_B : ``None`` (torque-free), a constant body vector (3,) [N m], or a
        :data:`~propagation.core.dynamics.TorqueFunction` ``torque(t, q, omega_B) -> (3,)``.
    """

    t: NDArray[np.float64]
    q0: NDArray[np.float64]
    omega0_B: NDArray[np.float64]
    inertia_B: NDArray[np.float64]
    torque_B: NDArray[np.float64] | TorqueFunction | None = None

    @property
    def torque_free(self) -> bool:
        """True when no torque acts (``None`` or an all-zero constant vector)."""
        if self.torque_B is None:
            return True
        if callable(self.torque_B):
            return False
        return not np.any(self.torque_B)


@dataclass(eq=False)
class MethodResult:
    """What a method's ``run`` returns: raw samples at ``problem.t`` and its counters.

    q : (N, 4) raw quaternions (not necessarily unit norm or sign-continuous).
    omega_B : (N, 3) body rates [rad/s].
    n_steps : accepted integration steps (or closed-form evaluations / sub-intervals).
    n_fev : right-hand-side evaluations (0 for closed forms).
    notes : human-readable remarks, e.g. "triaxial body: sub-interval recipe, 4000 intervals".
    extra : further method-specific diagnostics (numbers or strings).
    """

    q: NDArray[np.float64]
    omega_B: NDArray[np.float64]
    n_steps: int = 0
    n_fev: int = 0
    notes: list[str] = field(default_factory=list)
    extra: dict[str, Any] = field(default_factory=dict)


def time_grid(
    *,
    t: ArrayLike | None = None,
    duration: float | None = None,
    step: float | None = None,
    t0: float = 0.0,
) -> NDArray[np.float64]:
    """Output times ``(N,)``: either ``t`` itself or ``t0, t0+step, ...`` up to ``t0+duration``.

    With ``duration`` and ``step`` the last sample is exactly ``t0 + duration`` (appended if
    ``duration`` is not a multiple of ``step``). ``ValueError`` names the rule broken: times
    finite and strictly increasing with at least two samples; ``duration > 0``; ``step > 0`` and
    ``step <= duration``; at most :data:`MAX_SAMPLES` samples.
    """
    if t is not None:
        if duration is not None or step is not None:
            raise ValueError("give either t or duration and step, not both")
        grid = np.asarray(t, dtype=float)
        if grid.ndim != 1 or grid.shape[0] < 2:
            raise ValueError("t must be a 1-D array of at least two output times")
        if not np.all(np.isfinite(grid)):
            raise ValueError("t must be finite")
        if np.any(np.diff(grid) <= 0.0):
            raise ValueError("t must be strictly increasing")
        if grid.shape[0] > MAX_SAMPLES:
            raise ValueError(f"t has {grid.shape[0]} samples; at most {MAX_SAMPLES} are allowed")
        return grid
    if duration is None or step is None:
        raise ValueError("give the output times t, or both duration and step")
    for name, value in (("duration", duration), ("step", step)):
        if isinstance(value, bool) or not isinstance(value, int | float | np.integer | np.floating):
            raise ValueError(f"{name} must be a number of seconds; got {value!r}")
    duration = float(duration)
    step = float(step)
    if not np.isfinite(duration) or duration <= 0.0:
        raise ValueError(f"duration must be a positive number of seconds; got {duration}")
    if not np.isfinite(step) or step <= 0.0:
        raise ValueError(f"step must be a positive number of seconds; got {step}")
    if step > duration:
        raise ValueError(f"step ({step} s) must not exceed duration ({duration} s)")
    ratio = duration / step  # may be inf (1e308 / 1e-3, or a step of 5e-324): no int() yet
    if not ratio * (1.0 + 1e-12) + 2.0 <= MAX_SAMPLES:
        shown = f"{math.floor(ratio) + 1}" if ratio < 1e15 else f"more than {ratio:.3g}"
        if math.isinf(ratio):
            shown = f"more than 1e308 (duration {duration:g} s / step {step:g} s)"
        raise ValueError(
            f"duration/step gives {shown} samples; at most {MAX_SAMPLES} are allowed "
            "(increase step or shorten duration)"
        )
    n = int(np.floor(ratio * (1.0 + 1e-12)))
    if n + 2 > MAX_SAMPLES:
        raise ValueError(
            f"duration/step gives {n + 1} samples; at most {MAX_SAMPLES} are allowed "
            "(increase step or shorten duration)"
        )
    grid = t0 + step * np.arange(n + 1, dtype=float)
    if duration - n * step > 1e-9 * max(step, 1.0):
        grid = np.append(grid, t0 + duration)
    else:
        grid[-1] = t0 + duration
    return grid


def initial_quaternion(
    *,
    q0: ArrayLike | None = None,
    dcm0: ArrayLike | None = None,
    euler0: ArrayLike | None = None,
    euler_sequence: str = "123",
    euler_degrees: bool = True,
    sensor_to_body: ArrayLike | None = None,
) -> NDArray[np.float64]:
    """The initial ``q_BN`` (4,) from exactly one of a quaternion, a DCM or Euler angles.

    ``q0`` is ``[x, y, z, w]``; ``dcm0`` an inertial-to-frame DCM; ``euler0`` angles of
    ``euler_sequence`` (degrees unless ``euler_degrees=False``). If ``sensor_to_body`` (the DCM
    ``C_sensor->body`` of Vincenzi sec. 3, mapping sensor components to body components) is
    given, the attitude given is that of the sensor frame S, and the body attitude is
    ``dcm_BN = C_sensor->body @ dcm_SN``. With none of the three, the identity attitude.
    """
    from attitude_lab.propagation.core.conversions import (
        dcm_to_quat,
        euler_to_dcm,
        quat_to_dcm,
        validate_dcm,
    )

    given = [name for name, v in (("q0", q0), ("dcm0", dcm0), ("euler0", euler0)) if v is not None]
    if len(given) > 1:
        raise ValueError(f"give one initial attitude, not several: {', '.join(given)}")
    if q0 is not None:
        q_raw = validate_vector(q0, name="q0", size=4)
        big = float(np.max(np.abs(q_raw)))
        if big > MAX_MAGNITUDE:
            raise ValueError(
                f"q0 components are too large (largest {big:.3g}): their norm overflows a "
                "float; give a unit quaternion [x, y, z, w]"
            )
        q = quat_normalize(q_raw, name="q0")
    elif dcm0 is not None:
        q = dcm_to_quat(validate_dcm(dcm0, name="dcm0"))
    elif euler0 is not None:
        angles = validate_vector(euler0, name="euler0")
        q = dcm_to_quat(euler_to_dcm(angles, sequence=euler_sequence, degrees=euler_degrees))
    else:
        q = np.array([0.0, 0.0, 0.0, 1.0])
    if sensor_to_body is not None:
        c_bs = validate_dcm(sensor_to_body, name="sensor_to_body")
        q = dcm_to_quat(c_bs @ quat_to_dcm(q))
    return q


#: Largest magnitude of a quaternion component, and of the angular momentum |I omega| [N m s]
#: (initially, and at the end under a constant torque): squares of larger numbers overflow a
#: float, and the integrators' and closed forms' arithmetic with them.
MAX_MAGNITUDE = 1e150


def magnitude_problems(
    inertia_B: NDArray[np.float64],
    omega0_B: NDArray[np.float64],
    torque_B: Any,
    duration: float,
) -> list[tuple[str, str]]:
    """``(field, message)`` pairs for rates or torques too large for float arithmetic.

    inertia_B (3, 3) [kg m^2], omega0_B (3,) [rad/s], torque_B ``None``, (3,) [N m] or a
    callable (not checked), duration [s]. Rule: the angular momentum ``|I omega|`` must stay
    below :data:`MAX_MAGNITUDE` (1e150 N m s) initially and, under a constant torque, at the
    end (``|omega0| + |M| / I_min * duration``); beyond it ``|h|^2`` and ``2 T`` overflow.
    Field names are ``"omega0_B"`` and ``"torque_B"``.
    """
    out: list[tuple[str, str]] = []
    with np.errstate(over="ignore", invalid="ignore"):
        moments = np.linalg.eigvalsh(inertia_B)
        i_min, i_max = float(moments[0]), float(moments[-1])
        w = float(np.max(np.abs(omega0_B))) * math.sqrt(3.0)
        if w * i_max > MAX_MAGNITUDE:
            out.append(
                (
                    "omega0_B",
                    f"rates of up to {float(np.max(np.abs(omega0_B))):.3g} rad/s are too large: "
                    f"the angular momentum |I omega| would be ~{w * i_max:.3g} N m s, above "
                    f"{MAX_MAGNITUDE:.0e} (its square overflows a float)",
                )
            )
        elif torque_B is not None and not callable(torque_B):
            m = float(np.max(np.abs(torque_B))) * math.sqrt(3.0)
            w_end = w + m / i_min * float(duration)
            if w_end * i_max > MAX_MAGNITUDE:
                out.append(
                    (
                        "torque_B",
                        f"a torque of {float(np.max(np.abs(torque_B))):.3g} N m over "
                        f"{float(duration):.6g} s is too large: it would spin the body up to "
                        f"~{w_end:.3g} rad/s, an angular momentum above {MAX_MAGNITUDE:.0e} "
                        "N m s (its square overflows a float)",
                    )
                )
    return out


def _normalise_torque(torque_B: Any) -> NDArray[np.float64] | TorqueFunction | None:
    if torque_B is None or callable(torque_B):
        return torque_B
    m = validate_vector(torque_B, name="torque_B")
    return None if not np.any(m) else m


def resolve_method(method: str) -> Callable[..., MethodResult]:
    """The ``run`` function of ``method`` (a key of :data:`METHODS`), imported on first use.

    ``ValueError`` naming the methods for an unknown one, or saying it is not in this build.
    """
    if method not in METHODS:
        raise ValueError(f"unknown method '{method}'; choose one of: {', '.join(METHODS)}")
    module_name, func_name = METHODS[method].split(":")
    try:
        module = importlib.import_module(module_name)
    except ModuleNotFoundError as exc:
        if exc.name == module_name:
            raise ValueError(f"method '{method}' is not available in this build") from exc
        raise
    return getattr(module, func_name)


def propagate(
    *,
    inertia_B: ArrayLike,
    omega0_B: ArrayLike,
    q0: ArrayLike | None = None,
    dcm0: ArrayLike | None = None,
    euler0: ArrayLike | None = None,
    euler_sequence: str = "123",
    euler_degrees: bool = True,
    sensor_to_body: ArrayLike | None = None,
    torque_B: ArrayLike | TorqueFunction | None = None,
    t: ArrayLike | None = None,
    duration: float | None = None,
    step: float | None = None,
    method: str = "rk45",
    rtol: float | None = None,
    atol: float | None = None,
    options: Mapping[str, Any] | None = None,
    max_steps: int | None = None,
    cancel: CancelToken | None = None,
    dissipation: float = 0.0,
) -> Trajectory:
    """Propagate a rigid body's attitude and rates (Vincenzi secs. 1 and 3).

    Parameters
    ----------
    inertia_B : (3, 3) inertia tensor [kg m^2] in body axes (products of inertia allowed), or
        (3,) principal moments; must be physical
        (:func:`~propagation.core.dynamics.validate_inertia`).
    omega0_B : (3,) initial body rates [rad/s].
    q0, dcm0, euler0 : the initial attitude, one of them (see :func:`initial_quaternion`).
    euler_sequence, euler_degrees : how ``euler0`` is to be read (docs/conventions.md).
    sensor_to_body : optional (3, 3) ``C_sensor->body``; the given attitude is then the sensor's.
    torque_B : ``None``, a constant (3,) body torque [N m], or ``torque(t, q, omega_B) -> (3,)``.
    t, duration, step : output times, see :func:`time_grid`.
    method : one of :data:`METHODS`: ``"rk45"`` (compiled Dormand-Prince 5(4)), ``"scipy-rk45"``
        (reference, scipy's ``solve_ivp``), ``"slewing"`` (Patera), ``"standard"`` (Patera's
        comparison method), ``"exact"`` (torque-free closed form).
    rtol, atol : integrator tolerances; ``None`` uses the method's documented defaults.
    options : further method keywords (see each method's ``run``).
    max_steps : the work limit (integrator steps, increments or evaluations); ``None`` uses
        the method's default (:data:`propagation.core.limits.DEFAULT_MAX_STEPS`, about 4 s of
        ``rk45`` on a laptop; :data:`~propagation.core.limits.DEFAULT_MAX_STEPS_PYTHON` where scipy
        steps in Python). Exceeding it raises :class:`~propagation.core.limits.WorkLimitExceeded`
        (a ``ValueError``); :func:`propagation.core.limits.estimate_work` predicts it beforehand.
    cancel : optional token with ``is_set()`` (e.g. :class:`threading.Event`); once set, the
        propagation stops within about 0.1 s with
        :class:`~propagation.core.limits.PropagationCancelled`.
    dissipation : ``lambda >= 0`` [1/(N m s)], internal energy dissipation of a quasi-rigid
        body (:mod:`propagation.methods.dissipation`: ``h_N`` fixed, ``T`` decays to a major-axis
        spin). ``0`` (default) is the rigid body, run by ``method`` unchanged. ``> 0`` needs a
        method of :data:`propagation.methods.dissipation.DISSIPATIVE_METHODS` (``dop853``, ``rk45``:
        the same compiled kernels; ``scipy-rk45``: scipy's RK45 on the same equations), no
        torque and no ``options``; anything else raises :class:`MethodNotApplicable` naming
        the method and the rule. ``omega0_B`` stays the body rate at ``t[0]`` (the initial
        momentum solves ``omega0 = I^-1 h + lambda h x I^-1 h``).

    Returns
    -------
    Trajectory with unit, sign-continuous ``q`` and Vincenzi's diagnostics (for
    ``dissipation > 0`` a :class:`~propagation.methods.dissipation.DissipatedTrajectory`). A
    cancelled
    or limited propagation raises and returns nothing partial.
    """
    inertia = validate_inertia(inertia_B, name="inertia_B")
    omega0 = validate_vector(omega0_B, name="omega0_B")
    q_init = initial_quaternion(
        q0=q0,
        dcm0=dcm0,
        euler0=euler0,
        euler_sequence=euler_sequence,
        euler_degrees=euler_degrees,
        sensor_to_body=sensor_to_body,
    )
    grid = time_grid(t=t, duration=duration, step=step)
    torque = _normalise_torque(torque_B)
    for name, message in magnitude_problems(inertia, omega0, torque, grid[-1] - grid[0]):
        raise ValueError(f"{name}: {message}")
    problem = Problem(grid, q_init, omega0, inertia, torque)
    return run_problem(
        problem,
        method=method,
        rtol=rtol,
        atol=atol,
        options=options,
        max_steps=max_steps,
        cancel=cancel,
        dissipation=dissipation,
    )


#: Smallest rtol/atol accepted by :func:`run_problem` (scaled errors of 1/atol squared must fit
#: in a float).
MIN_TOLERANCE = 1e-100

#: :func:`run_problem` refuses before starting when the work estimate exceeds the step limit by
#: this factor (the estimate over-estimates at most ~30x, so such a run could never finish).
_PREFLIGHT_FACTOR = 50.0


def _preflight(
    problem: Problem, method: str, kwargs: Mapping[str, Any], max_steps: int | None
) -> None:
    """Refuse at once a Dormand-Prince run whose estimated work is hopelessly over its limit."""
    if method not in ("rk45", "scipy-rk45"):
        return
    from attitude_lab.propagation.core.limits import (
        DEFAULT_MAX_STEPS,
        DEFAULT_MAX_STEPS_PYTHON,
        WorkLimitExceeded,
        estimate_work,
        limit_message,
    )

    python = method == "scipy-rk45" or callable(problem.torque_B)
    default = DEFAULT_MAX_STEPS_PYTHON if python else DEFAULT_MAX_STEPS
    limit = resolve_max_steps(max_steps, default=default)
    n = problem.t.shape[0]
    span = float(problem.t[-1] - problem.t[0])
    try:
        est = estimate_work(
            inertia_B=problem.inertia_B,
            omega0_B=problem.omega0_B,
            torque_B=problem.torque_B,
            duration=span,
            step=span / max(n - 1, 1),
            method=method,
            rtol=kwargs.get("rtol"),
            atol=kwargs.get("atol"),
            options={k: v for k, v in kwargs.items() if k == "max_step"},
        )
    except (TypeError, ValueError):
        return  # a bad option: the method itself says what is wrong
    if est.steps > _PREFLIGHT_FACTOR * limit:
        raise WorkLimitExceeded(
            limit_message(method, limit, f"estimated ~{est.steps:.2g} steps before starting")
        )


def _accepts(func: Callable[..., Any], name: str) -> bool:
    """True when ``func`` takes keyword ``name`` (explicitly or through ``**kwargs``)."""
    try:
        params = inspect.signature(func).parameters
    except (TypeError, ValueError):
        return False
    return name in params or any(p.kind is inspect.Parameter.VAR_KEYWORD for p in params.values())


#: Keywords every method takes from the caller, never from ``options``.
_CONTROL_KEYWORDS = ("max_steps", "cancel")


def keyword_options(func: Callable[..., Any]) -> frozenset[str] | None:
    """The option names a method function takes: its keyword-only parameters.

    The one place method options are known, by reflection on the ``run`` signature (also for
    the prescribed-rate methods of :mod:`propagation.scenarios.rate_profiles`). ``max_steps`` and
    ``cancel`` are not options (they are given as keywords of their own) and are left out.
    ``None`` when ``func`` takes ``**kwargs`` (any option) or has no readable signature.
    """
    try:
        params = inspect.signature(func).parameters.values()
    except (TypeError, ValueError):
        return None
    if any(p.kind is inspect.Parameter.VAR_KEYWORD for p in params):
        return None
    return frozenset(
        p.name
        for p in params
        if p.kind is inspect.Parameter.KEYWORD_ONLY and p.name not in _CONTROL_KEYWORDS
    )


def method_options(method: str) -> frozenset[str] | None:
    """:func:`keyword_options` of ``method``'s ``run`` (a key of :data:`METHODS`).

    ``ValueError`` for an unknown or unavailable method.
    """
    return keyword_options(resolve_method(method))


def run_problem(
    problem: Problem,
    *,
    method: str = "rk45",
    rtol: float | None = None,
    atol: float | None = None,
    options: Mapping[str, Any] | None = None,
    max_steps: int | None = None,
    cancel: CancelToken | None = None,
    dissipation: float = 0.0,
) -> Trajectory:
    """Run ``method`` on an already validated :class:`Problem` and build the :class:`Trajectory`.

    ``max_steps``, ``cancel`` and ``dissipation`` as in :func:`propagate` (the first two are
    passed to the method's ``run``).
    """
    if method not in METHODS:
        resolve_method(method)  # the unknown-method message, before the dissipation rules
    from attitude_lab.propagation.methods.dissipation import dissipation_value_problem

    bad_value = dissipation_value_problem(dissipation)
    if bad_value is not None:
        raise ValueError(f"dissipation: {bad_value}")
    if float(dissipation) != 0.0:  # 0 is the rigid body: the method itself runs it
        from attitude_lab.propagation.methods.dissipation import (
            dissipation_problems,
            run_dissipative,
        )

        problems = dissipation_problems(
            dissipation,
            method=method,
            torque_given=not problem.torque_free,
            options=options,
        )
        if problems:
            raise MethodNotApplicable("dissipation: " + "; ".join(problems))
        if max_steps is not None:
            resolve_max_steps(max_steps)
        return run_dissipative(
            problem,
            dissipation=dissipation,
            method=method,
            rtol=rtol,
            atol=atol,
            max_steps=max_steps,
            cancel=cancel,
        )
    kwargs: dict[str, Any] = dict(options or {})
    for name in ("max_steps", "cancel"):
        if name in kwargs:
            raise ValueError(f"options.{name}: give {name} as a keyword, not in options")
    if max_steps is not None:
        resolve_max_steps(max_steps)  # validate here, whatever the method's default is
    for name in ("rtol", "atol"):
        value = kwargs.get(name) if name in kwargs else (rtol if name == "rtol" else atol)
        if isinstance(value, int | float) and 0.0 < value < MIN_TOLERANCE:
            raise ValueError(
                f"{name} must be at least {MIN_TOLERANCE:g} (a smaller tolerance overflows the "
                f"integrators' error norms); got {value:g}"
            )
    check_cancel(cancel)
    _preflight(problem, method, kwargs, max_steps)
    for name, value in (("rtol", rtol), ("atol", atol)):
        if value is not None:
            value = float(value)
            if not np.isfinite(value) or value <= 0.0:
                raise ValueError(f"{name} must be a positive number; got {value}")
            kwargs[name] = value
    run = resolve_method(method)
    for name, value in (("max_steps", max_steps), ("cancel", cancel)):
        if value is not None and _accepts(run, name):
            kwargs[name] = value
    start = time.perf_counter()
    try:
        result = run(problem, **kwargs)
    except TypeError as exc:
        # An option the method does not take: say so plainly instead of a Python signature error.
        if "unexpected keyword argument" in str(exc):
            raise ValueError(f"method '{method}' does not accept that option: {exc}") from exc
        raise
    wall = time.perf_counter() - start
    check_cancel(cancel)  # also for a method that could not be interrupted
    from attitude_lab.propagation.core.finish import (
        finish_trajectory,  # numba: loaded with the first propagation only
    )

    extra = {
        "n_steps": int(result.n_steps),
        "n_fev": int(result.n_fev),
        "wall_time_s": wall,
        "method": method,
        "notes": list(result.notes),
        **result.extra,
    }
    # The method hands its arrays over (contract above): normalised in place, not copied.
    return finish_trajectory(
        t=problem.t,
        q_raw=result.q,
        omega_B=result.omega_B,
        inertia_B=problem.inertia_B,
        q_ref=problem.q0,
        method=method,
        extra=extra,
        torque_B=problem.torque_B,
        copy=False,
    )

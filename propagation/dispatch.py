"""The dispatcher: the keyword-form propagator, input validation and the work estimate.

:func:`propagate` validates its inputs, builds a :class:`~propagation.methods.base.Problem`,
hands it to the chosen method's ``run`` function (:data:`METHODS`, the static registry
:mod:`propagation.methods.registry`), and wraps the
:class:`~propagation.methods.base.MethodResult` into a
:class:`~propagation.core.trajectory.Trajectory` with Vincenzi's diagnostics (normalisation and
sign continuity happen here, once). The contract a method implements is
:mod:`propagation.methods.base`; :func:`estimate_work` prices a run with the method's cost
model before it starts.
"""

from __future__ import annotations

import inspect
import math
import numbers
import time
from collections.abc import Callable, Mapping
from typing import Any

import numpy as np
from attitude_lab.propagation.core.conversions import (
    dcm_to_quat,
    euler_to_dcm,
    quat_to_dcm,
    validate_dcm,
)
from attitude_lab.propagation.core.dynamics import (
    NotRealNumbersError,
    TorqueFunction,
    validate_inertia,
    validate_vector,
)
from attitude_lab.propagation.core.finish import finish_trajectory
from attitude_lab.propagation.core.limits import (
    MAX_RTOL,
    CancelToken,
    WorkEstimate,
    WorkLimitExceeded,
    check_cancel,
    finish_estimate,
    limit_message,
    resolve_max_steps,
    work_inputs,
)
from attitude_lab.propagation.core.quaternion import UNIT_NORM_TOL, quat_normalize
from attitude_lab.propagation.core.trajectory import Trajectory
from attitude_lab.propagation.methods.base import (
    Method,
    MethodNotApplicable,
    MethodResult,
    Problem,
    time_grid,
)
from attitude_lab.propagation.methods.dissipation import (
    dissipation_problems,
    dissipation_value_problem,
    run_dissipative,
)
from attitude_lab.propagation.methods.registry import METHODS, get_method
from numpy.typing import ArrayLike, NDArray

__all__ = [
    "MAX_MAGNITUDE",
    "MIN_TOLERANCE",
    "initial_quaternion",
    "keyword_options",
    "estimate_work",
    "magnitude_problems",
    "method_options",
    "preflight",
    "propagate",
    "resolve_method",
    "run_problem",
]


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

    ``q0`` is ``[x, y, z, w]``, of unit norm within ``UNIT_NORM_TOL`` (1e-2; then
    normalised; farther off a ``ValueError``); ``dcm0`` an inertial-to-frame DCM; ``euler0``
    angles of ``euler_sequence`` (degrees unless ``euler_degrees=False``). If
    ``sensor_to_body`` (the DCM ``C_sensor->body`` of Vincenzi sec. 3, mapping sensor
    components to body components) is given, the attitude given is that of the sensor frame
    S, and the body attitude is ``dcm_BN = C_sensor->body @ dcm_SN``. With none of the three,
    the identity attitude.
    """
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
        norm = float(np.linalg.norm(q_raw))
        if norm > 1e-12 and abs(norm - 1.0) > UNIT_NORM_TOL:  # zero: quat_normalize says so
            raise ValueError(
                f"q0 must be a unit quaternion [x, y, z, w] (scalar last), norm 1 within "
                f"{UNIT_NORM_TOL:g} (then it is normalised); got norm {norm:.6g}"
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
    """The ``run`` function of ``method`` (a key of :data:`METHODS`).

    ``ValueError`` naming the methods for an unknown one.
    """
    return get_method(method).run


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
    estimate: WorkEstimate | None = None,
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
        the method's default (:data:`propagation.core.limits.DEFAULT_MAX_STEPS`;
        :data:`~propagation.core.limits.DEFAULT_MAX_STEPS_PYTHON` where scipy steps in Python).
        Exceeding it raises :class:`~propagation.core.limits.WorkLimitExceeded` (a
        ``ValueError``); :func:`estimate_work` predicts it beforehand.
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
    estimate : the :func:`estimate_work` of this very run, when the caller has it already
        (e.g. to show it before starting): used for the refusal before starting instead of
        being computed again. ``None``: computed here when the method needs it.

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
        estimate=estimate,
    )


#: Smallest rtol/atol accepted by :func:`run_problem` (scaled errors of 1/atol squared must fit
#: in a float).
MIN_TOLERANCE = 1e-100

#: :func:`run_problem` refuses before starting when the work estimate exceeds the step limit by
#: this factor (the estimate over-estimates at most ~30x, so such a run could never finish).
_PREFLIGHT_FACTOR = 50.0


def estimate_work(
    *,
    inertia_B: Any,
    omega0_B: Any,
    duration: float,
    step: float,
    torque_B: Any = None,
    method: str = "rk45",
    rtol: float | None = None,
    atol: float | None = None,
    options: Mapping[str, Any] | None = None,
) -> WorkEstimate:
    """Predict a propagation's work without running it (pure, microseconds).

    inertia_B : (3, 3) tensor or (3,) principal moments [kg m^2]; omega0_B : (3,) [rad/s];
    duration, step : [s]; torque_B : ``None``, a constant (3,) [N m] or a callable (its
    magnitude is unknown here and is not included; ``detail`` says so); method, rtol, atol,
    options : as for :func:`propagate`.

    Model: the method's cost model (its entry in :data:`METHODS`) on the inputs of
    :func:`propagation.core.limits.work_inputs`. The integrators' steps follow the local-error
    law of an order-``p`` pair, ``steps ~ C * angle / tol^(1/p)`` (p = 5 for
    ``rk45``/``scipy-rk45``/``dop853``, 8 for the DOP853 rate histories), where ``angle =
    duration * (|omega0| + |M| / I_min * duration)`` uses the rate at the end (a torque grows
    the rates) and ``tol = rtol + atol``; ``exact`` evaluates one closed form per sample;
    ``standard`` takes ``duration * frequency_hz`` increments; ``slewing`` one closed form per
    sample (axisymmetric, torque-free) or its sub-interval recipe on a DOP853 rate history.
    The constants are fitted on real runs and made conservative (``tests/test_limits.py``
    checks the estimate against the actual step count on the presets and on wild inputs).
    ``steps`` is what the method compares with its ``max_steps``. Absurd inputs give ``inf``,
    never an exception; an unknown method raises ``ValueError``.
    """
    if method not in METHODS:
        raise ValueError(f"estimate_work: unknown method {method!r}")
    inputs = work_inputs(
        inertia_B=inertia_B,
        omega0_B=omega0_B,
        duration=duration,
        step=step,
        torque_B=torque_B,
        rtol=rtol,
        atol=atol,
        options=options,
    )
    return finish_estimate(inputs, METHODS[method].cost(inputs))


def preflight(
    problem: Problem,
    entry: Method,
    kwargs: Mapping[str, Any],
    max_steps: int | None,
    estimate: WorkEstimate | None,
) -> None:
    """Refuse at once a run whose estimated work is hopelessly over its limit (methods whose
    entry asks for it) with :class:`WorkLimitExceeded`; ``estimate``, when given, is the
    caller's and is not recomputed (:func:`propagation.batch.propagate_many` calls it per body).
    ``kwargs`` are the method's keywords as it will get them (options and tolerances)."""
    if not entry.preflight:
        return
    if estimate is None:
        n = problem.t.shape[0]
        span = float(problem.t[-1] - problem.t[0])
        try:
            estimate = estimate_work(
                inertia_B=problem.inertia_B,
                omega0_B=problem.omega0_B,
                torque_B=problem.torque_B,
                duration=span,
                step=span / max(n - 1, 1),
                method=entry.name,
                rtol=kwargs.get("rtol"),
                atol=kwargs.get("atol"),
                options={k: v for k, v in kwargs.items() if k == "max_step"},
            )
        except (TypeError, ValueError):
            return  # a bad option: the method itself says what is wrong
    limit = resolve_max_steps(max_steps, default=estimate.default_max_steps)
    if estimate.steps > _PREFLIGHT_FACTOR * limit:
        raise WorkLimitExceeded(
            limit_message(
                entry.name, limit, f"estimated ~{estimate.steps:.2g} steps before starting"
            )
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

    ``ValueError`` for an unknown method.
    """
    return keyword_options(resolve_method(method))


def _is_real(value: Any) -> bool:
    return isinstance(value, numbers.Real) and not isinstance(value, bool | np.bool_)


def _check_call_arguments(
    rtol: Any, atol: Any, options: Mapping[str, Any] | None, cancel: Any
) -> None:
    """:class:`NotRealNumbersError` (a ``TypeError`` and a ``ValueError``) naming the
    argument: a tolerance that is not a real number (``"1e-6"`` or ``1j`` would be read as
    another number or fail as an obscure work limit), options that are not a mapping, a cancel
    token without ``is_set()``."""
    if options is not None and not isinstance(options, Mapping):
        raise NotRealNumbersError(
            f"options must be a dict of method options; got {type(options).__name__}"
        )
    for name, value in (
        ("rtol", rtol),
        ("atol", atol),
        ("options.rtol", (options or {}).get("rtol")),
        ("options.atol", (options or {}).get("atol")),
    ):
        if value is not None and not _is_real(value):
            raise NotRealNumbersError(f"{name} must be a real number; got {value!r}")
    if cancel is not None and not callable(getattr(cancel, "is_set", None)):
        raise NotRealNumbersError(
            f"cancel must have an is_set() method (e.g. a threading.Event); got "
            f"{type(cancel).__name__}"
        )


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
    estimate: WorkEstimate | None = None,
) -> Trajectory:
    """Run ``method`` on an already validated :class:`Problem` and build the :class:`Trajectory`.

    ``max_steps``, ``cancel``, ``dissipation`` and ``estimate`` as in :func:`propagate` (the
    first two are passed to the method's ``run``).
    """
    entry = get_method(method)  # the unknown-method message, before the dissipation rules
    _check_call_arguments(rtol, atol, options, cancel)
    bad_value = dissipation_value_problem(dissipation)
    if bad_value is not None:
        raise ValueError(f"dissipation: {bad_value}")
    if float(dissipation) != 0.0:  # 0 is the rigid body: the method itself runs it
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
        if name == "rtol" and isinstance(value, int | float) and value > MAX_RTOL:
            raise ValueError(
                f"rtol must be in [{MIN_TOLERANCE:g}, {MAX_RTOL:g}] (a relative error per step; "
                f"beyond {MAX_RTOL:g} the step control controls nothing); got {value:g}"
            )
    check_cancel(cancel)
    for name, value in (("rtol", rtol), ("atol", atol)):
        if value is not None:
            value = float(value)
            if not np.isfinite(value) or value <= 0.0:
                raise ValueError(f"{name} must be a positive number; got {value}")
            kwargs[name] = value
    # after the tolerances are merged: the estimate prices the run at the tolerances it gets
    preflight(problem, entry, kwargs, max_steps, estimate)
    run = entry.run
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

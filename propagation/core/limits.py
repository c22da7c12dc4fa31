"""Work limits, cancellation and the generic machinery of the work estimate.

Every method bounds its work (a step or evaluation budget) and raises
:class:`WorkLimitExceeded` with a message naming the limit and what to change. Every method
accepts ``cancel``: any object with ``is_set() -> bool`` (e.g. :class:`threading.Event`);
a method checks it often enough to stop within about 0.1 s of it being set and then raises
:class:`PropagationCancelled`.

Budgets (``max_steps``; ``None`` means the default below):

* :data:`DEFAULT_MAX_STEPS` (20 million) for the compiled kernels (``rk45``, ``dop853``) and
  the vectorised closed forms and products (``exact`` counts output samples, ``standard`` its
  increments);
* :data:`DEFAULT_MAX_STEPS_PYTHON` (200 000) where scipy steps in Python (``scipy-rk45``, a
  callable torque, the rate histories of ``slewing``/``standard``, prescribed kinematics).

What these budgets cost in seconds on a given machine: see docs/benchmarks.md
(``benchmarks/bench_limits.py``).

The work estimate predicts the work from the inputs, without integrating, so that a caller
(the viewer, the CLI) can refuse a request before starting it. This module holds what every
method's cost model shares (:class:`WorkInputs`, :class:`Cost`, :func:`rk_steps`); each
method's own model lives in its entry of :mod:`propagation.methods.registry`, and
:func:`propagation.dispatch.estimate_work` puts the two together.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any, NamedTuple, Protocol

import numpy as np
from numpy.typing import NDArray

__all__ = [
    "DEFAULT_MAX_STEPS",
    "DEFAULT_MAX_STEPS_PYTHON",
    "MAX_RTOL",
    "MAX_STEPS_LIMIT",
    "CancelToken",
    "Cost",
    "PropagationCancelled",
    "WorkEstimate",
    "WorkInputs",
    "WorkLimitExceeded",
    "check_cancel",
    "check_max_steps",
    "finish_estimate",
    "float_option",
    "guarded_rhs",
    "limit_message",
    "product",
    "resolve_max_steps",
    "rk_steps",
    "tolerance",
    "work_inputs",
]

#: Default step budget of compiled / vectorised methods.
DEFAULT_MAX_STEPS = 20_000_000
#: Default step budget where scipy steps in Python.
DEFAULT_MAX_STEPS_PYTHON = 200_000
#: The largest ``max_steps`` accepted: a trillion steps is weeks of compute for the fastest
#: kernel, and the compiled kernels count in 64-bit integers.
MAX_STEPS_LIMIT = 10**12

#: Largest rtol accepted: beyond a tenth the error control no longer controls anything (a step
#: is accepted whatever it does), and a diverging run then ends in an obscure step-size failure.
MAX_RTOL = 0.1

#: What the user can change, quoted in every :class:`WorkLimitExceeded` message.
ADVICE = "shorten the duration, lower the rates or torque, loosen rtol/atol, or raise max_steps"


class CancelToken(Protocol):
    """Anything with ``is_set()``; :class:`threading.Event` is the usual one."""

    def is_set(self) -> bool: ...


class WorkLimitExceeded(ValueError):
    """A propagation would exceed (or exceeded) its work limit; the message says which."""


class PropagationCancelled(Exception):
    """The caller's cancel token was set while a propagation ran."""


def check_cancel(cancel: CancelToken | None) -> None:
    """Raise :class:`PropagationCancelled` if ``cancel`` is set (``None``: never)."""
    if cancel is not None and cancel.is_set():
        raise PropagationCancelled("propagation cancelled")


def resolve_max_steps(max_steps: Any, *, default: int = DEFAULT_MAX_STEPS) -> int:
    """``max_steps`` as an ``int`` in ``[1, MAX_STEPS_LIMIT]`` (``None``: ``default``);
    ``ValueError`` otherwise."""
    if max_steps is None:
        return int(default)
    if isinstance(max_steps, np.integer):  # a numpy count is as good as an int
        max_steps = int(max_steps)
    if isinstance(max_steps, bool) or not isinstance(max_steps, int | float):
        raise ValueError(f"max_steps must be a positive whole number or None; got {max_steps!r}")
    if isinstance(max_steps, float) and not (math.isfinite(max_steps) and max_steps.is_integer()):
        raise ValueError(f"max_steps must be a positive whole number or None; got {max_steps!r}")
    if max_steps < 1:
        raise ValueError(f"max_steps must be a positive whole number or None; got {max_steps!r}")
    if max_steps > MAX_STEPS_LIMIT:
        raise ValueError(f"max_steps must be at most {MAX_STEPS_LIMIT:.0e}; got {max_steps:.3g}")
    return int(max_steps)


def limit_message(method: str, max_steps: int, reached: str) -> str:
    """The :class:`WorkLimitExceeded` message: the limit, what was reached, what to change.

    E.g. ``"rk45: work limit exceeded: max_steps = 1000 (1000 steps reached at t = 0.2 s of
    1000 s); shorten the duration, lower the rates or torque, loosen rtol/atol, or raise
    max_steps"``.
    """
    return f"{method}: work limit exceeded: max_steps = {max_steps} ({reached}); {ADVICE}"


def check_max_steps(method: str, what: str, value: float, max_steps: int) -> None:
    """Raise :class:`WorkLimitExceeded` if ``value > max_steps``: "(``value`` ``what``)"."""
    if not value <= max_steps:  # also catches NaN
        whole = math.isfinite(value) and abs(value) < 1e15
        shown = f"{int(value)}" if whole else f"{value:.3g}"
        raise WorkLimitExceeded(limit_message(method, max_steps, f"{shown} {what}"))


def guarded_rhs(
    fun: Callable[[float, NDArray[np.float64]], NDArray[np.float64]],
    *,
    method: str,
    max_steps: int,
    stages: int,
    t_end: float,
    cancel: CancelToken | None,
    state: str = "[q, omega_B]",
) -> Callable[[float, NDArray[np.float64]], NDArray[np.float64]]:
    """``fun`` for a scipy solver, bounded and checked at every evaluation.

    scipy's step-rejection loop runs inside one ``step()``: a NaN derivative gives a NaN error
    norm, the step size becomes NaN, no comparison with the minimum step ever fails, and the
    loop never returns to a step counter. So the right-hand side itself checks ``cancel``
    (:class:`PropagationCancelled`), counts evaluations against ``max_steps * (stages + 4)``
    (the stages of a step, the dense output and the initial-step guess;
    :class:`WorkLimitExceeded`) and refuses a non-finite derivative at once with a
    ``ValueError`` naming the state and the time.
    """
    max_fev = max_steps * (stages + 4) + 8
    count = 0

    def rhs(t: float, x: NDArray[np.float64]) -> NDArray[np.float64]:
        nonlocal count
        count += 1
        if count > max_fev:
            raise WorkLimitExceeded(
                limit_message(
                    method,
                    max_steps,
                    f"{count} right-hand-side evaluations (about {count // stages} steps) "
                    f"reached at t = {float(t):.6g} s of {t_end:.6g} s",
                )
            )
        if cancel is not None and cancel.is_set():
            raise PropagationCancelled("propagation cancelled")
        dx = fun(t, x)
        # math.isfinite on Python floats: a fraction of np.isfinite's cost on 7 numbers
        if not all(map(math.isfinite, np.asarray(dx).ravel().tolist())):
            raise ValueError(
                f"{method}: the derivative of {state} is not finite at t = {float(t):.6g} s "
                f"(largest state component {float(np.max(np.abs(x))):.3g}): the rates or the "
                "torque overflow; check omega0_B, torque_B and the inertia"
            )
        return dx

    return rhs


# --------------------------------------------------------------------------------------------
# Work estimate: what every cost model shares
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class WorkEstimate:
    """Predicted work of one propagation (see :func:`propagation.dispatch.estimate_work`).

    steps : integrator steps (or increments / evaluations) the method will take; may be
        ``inf`` for absurd inputs. Comparable with ``max_steps``.
    samples : output samples (saturates at ``sys.maxsize``).
    seconds : rough CPU seconds (the cost models' constants, ``benchmarks/bench_limits.py``).
    detail : one line saying how the figure was obtained.
    default_max_steps : the method's default work limit for this run (what ``max_steps=None``
        means: :data:`DEFAULT_MAX_STEPS` or :data:`DEFAULT_MAX_STEPS_PYTHON`).
    """

    steps: float
    samples: int
    seconds: float
    detail: str
    default_max_steps: int = DEFAULT_MAX_STEPS


class Cost(NamedTuple):
    """What a method's cost model returns; :func:`finish_estimate` makes it a WorkEstimate."""

    steps: float
    seconds: float
    detail: str
    default_max_steps: int = DEFAULT_MAX_STEPS


@dataclass(frozen=True)
class WorkInputs:
    """The inputs of a work estimate, reduced to what the cost models use (:func:`work_inputs`).

    moments : ascending principal moments [kg m^2]; rate0 : ``|omega0|`` [rad/s];
    torque : ``|M|`` [N m] of a constant torque (0: none, a callable or prescribed rates);
    callable_torque : a callable torque (its magnitude is unknown here); duration, step [s];
    n_float : output samples as a float (may be ``inf``); samples : the same, saturated;
    rate_end : the rate at the end, ``|omega0| + |M| / I_min * duration`` [rad/s];
    angle : ``duration * rate_end`` [rad]; max_step : the ``max_step`` option [s] (``inf``);
    rtol, atol, options : as given; torque_note : the remark for a callable torque.
    """

    moments: tuple[float, float, float]
    rate0: float
    torque: float
    callable_torque: bool
    duration: float
    step: float
    n_float: float
    samples: int
    rate_end: float
    angle: float
    max_step: float
    rtol: Any
    atol: Any
    options: Mapping[str, Any]
    torque_note: str


# The integrators' step counts follow the local-error law of an order-p embedded pair,
# steps ~ C * angle / tol^(1/p); _SAFETY and the rate at the end (not the mean) make the
# figure an over-estimate, _FLOOR_STEPS covers the start-up (tests/test_limits.py).
_FLOOR_STEPS = 20.0
_SAFETY = 1.5
_MAX_INT = 2**62


def _norm(v: Any, name: str) -> float:
    """Euclidean norm of a small numeric vector, as a float that may be ``inf``; never raises
    OverflowError (squares of 1e200 overflow to inf, which is what the estimate should say)."""
    try:
        comps = [abs(float(x)) for x in v]
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a vector of numbers; got {v!r}") from None
    if any(math.isnan(c) for c in comps):
        return math.inf
    big = max(comps, default=0.0)
    if big == 0.0 or math.isinf(big):
        return big
    return big * math.sqrt(sum((c / big) ** 2 for c in comps))


def _moments(inertia_B: Any) -> tuple[float, float, float]:
    """Ascending principal moments [kg m^2] of a (3,) or (3, 3) inertia (not validated)."""
    arr = np.asarray(inertia_B, dtype=float)
    if arr.shape == (3, 3) and np.all(np.isfinite(arr)):
        i1, i2, i3 = sorted(float(x) for x in np.linalg.eigvalsh(0.5 * (arr + arr.T)))
        return i1, i2, i3
    if arr.shape == (3,):
        i1, i2, i3 = sorted(float(x) for x in arr)
        return i1, i2, i3
    raise ValueError("inertia_B must be (3,) principal moments or a finite (3, 3) tensor")


def product(*xs: float) -> float:
    """Product of non-negative floats with inf * 0 = 0 (no work) and never an exception."""
    if any(x == 0.0 for x in xs):
        return 0.0
    out = 1.0
    for x in xs:
        out *= x
    return out


def rk_steps(angle: float, span: float, tol: float, order: int, c: float, max_step: float) -> float:
    """Attempted steps of an order-``order`` embedded RK pair over ``span`` seconds turning
    through ``angle`` radians at tolerance ``tol`` (plus a floor for the start-up); ``c`` is
    the pair's fitted constant."""
    steps = _SAFETY * (product(angle, c / tol ** (1.0 / order)) + _FLOOR_STEPS)
    if max_step < math.inf:
        steps = max(steps, span / max_step)
    return steps


def tolerance(rtol: Any, atol: Any, default: tuple[float, float]) -> float:
    """``rtol + atol`` (``None``: the ``default`` pair), or ``nan`` for an unusable value (the
    method itself refuses it, with the message)."""
    try:
        r = default[0] if rtol is None else float(rtol)
        a = default[1] if atol is None else float(atol)
    except (TypeError, ValueError):
        return math.nan
    tol = r + a
    return tol if tol > 0.0 and math.isfinite(tol) else math.nan


def float_option(opts: Mapping[str, Any], key: str, default: float) -> float:
    """``opts[key]`` as a float (``default`` when absent), ``nan`` when it is not a number."""
    try:
        return float(opts.get(key, default))
    except (TypeError, ValueError):
        return math.nan


def work_inputs(
    *,
    inertia_B: Any,
    omega0_B: Any,
    duration: float,
    step: float,
    torque_B: Any = None,
    rtol: float | None = None,
    atol: float | None = None,
    options: Mapping[str, Any] | None = None,
    prescribed: bool = False,
) -> WorkInputs:
    """:class:`WorkInputs` of a propagation; never raises for absurd numbers (``inf``).

    inertia_B : (3, 3) tensor or (3,) principal moments [kg m^2]; omega0_B : (3,) [rad/s]
    (for prescribed rates the history's largest); duration, step [s]; torque_B ``None``, a
    constant (3,) [N m] or a callable (not included); ``prescribed``: a prescribed rate
    history, whose torque is not a cause of the rates.
    """
    opts = dict(options or {})
    duration = float(duration)
    step = float(step)
    n_float = duration / step + 2.0 if step > 0.0 else math.inf
    if math.isnan(n_float):
        n_float = math.inf
    w0 = _norm(omega0_B, "omega0_B")
    callable_torque = callable(torque_B)
    m = 0.0 if torque_B is None or callable_torque or prescribed else _norm(torque_B, "torque_B")
    moments = _moments(inertia_B)
    spin_up = 0.0 if m == 0.0 else (m / moments[0] if moments[0] > 0.0 else math.inf)
    rate_end = w0 + product(spin_up, duration)
    return WorkInputs(
        moments=moments,
        rate0=w0,
        torque=m,
        callable_torque=callable_torque,
        duration=duration,
        step=step,
        n_float=n_float,
        samples=int(min(n_float, _MAX_INT)),
        rate_end=rate_end,
        angle=product(duration, rate_end),
        max_step=float_option(opts, "max_step", math.inf),
        rtol=rtol,
        atol=atol,
        options=opts,
        torque_note="; callable torque: its spin-up is not included" if callable_torque else "",
    )


def finish_estimate(inputs: WorkInputs, cost: Cost) -> WorkEstimate:
    """The :class:`WorkEstimate` of a cost model's answer (``nan`` becomes ``inf``)."""
    steps = math.inf if math.isnan(cost.steps) else cost.steps
    seconds = math.inf if math.isnan(cost.seconds) else cost.seconds
    detail = f"{cost.detail}; about {seconds:.3g} s; default max_steps {cost.default_max_steps}"
    return WorkEstimate(
        steps=float(steps),
        samples=inputs.samples,
        seconds=float(seconds),
        detail=detail,
        default_max_steps=int(cost.default_max_steps),
    )

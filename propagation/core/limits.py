"""Work limits and cancellation, shared by every propagation method.

Every method bounds its work (a step or evaluation budget) and raises
:class:`WorkLimitExceeded` with a message naming the limit and what to change. Every method
accepts ``cancel``: any object with ``is_set() -> bool`` (e.g. :class:`threading.Event`);
a method checks it often enough to stop within about 0.1 s of it being set and then raises
:class:`PropagationCancelled`.

Budgets (``max_steps``; ``None`` means the default below):

* :data:`DEFAULT_MAX_STEPS` (20 million) for the compiled kernels (``rk45``) and the
  vectorised closed forms and products (``exact`` counts output samples, ``standard`` its
  increments): about 4 s on a laptop for ``rk45`` (``benchmarks/bench_limits.py`` measures the
  seconds per million steps).
* :data:`DEFAULT_MAX_STEPS_PYTHON` (200 000) where scipy steps in Python (``scipy-rk45``, a
  callable torque, the rate histories of ``slewing``/``standard``, prescribed kinematics):
  about 30-60 s at scipy's pace.

:func:`estimate_work` predicts the work from the inputs, without integrating, so that a caller
(the viewer, the CLI) can refuse a request before starting it.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, Protocol

__all__ = [
    "DEFAULT_MAX_STEPS",
    "DEFAULT_MAX_STEPS_PYTHON",
    "CancelToken",
    "PropagationCancelled",
    "WorkEstimate",
    "WorkLimitExceeded",
    "check_cancel",
    "check_max_steps",
    "estimate_work",
    "limit_message",
    "resolve_max_steps",
]

#: Default step budget of compiled / vectorised methods (about 4 s of ``rk45`` on a laptop).
DEFAULT_MAX_STEPS = 20_000_000
#: Default step budget where scipy steps in Python (about 30-60 s at scipy's pace).
DEFAULT_MAX_STEPS_PYTHON = 200_000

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
    """``max_steps`` as a positive ``int`` (``None``: ``default``); ``ValueError`` otherwise."""
    if max_steps is None:
        return int(default)
    if isinstance(max_steps, bool) or not isinstance(max_steps, int | float):
        raise ValueError(f"max_steps must be a positive whole number or None; got {max_steps!r}")
    if isinstance(max_steps, float) and not (math.isfinite(max_steps) and max_steps.is_integer()):
        raise ValueError(f"max_steps must be a positive whole number or None; got {max_steps!r}")
    if max_steps < 1:
        raise ValueError(f"max_steps must be a positive whole number or None; got {max_steps!r}")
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


# --------------------------------------------------------------------------------------------
# Work estimate
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class WorkEstimate:
    """Predicted work of one propagation (see :func:`estimate_work`).

    steps : integrator steps (or increments / evaluations) the method will take; may be
        ``inf`` for absurd inputs. Comparable with ``max_steps``.
    samples : output samples (saturates at ``sys.maxsize``).
    seconds : rough CPU seconds on a laptop (``benchmarks/bench_limits.py``).
    detail : one line saying how the figure was obtained.
    """

    steps: float
    samples: int
    seconds: float
    detail: str


# Cost model, fitted on real runs (benchmarks/bench_limits.py prints the measured figures).
# rk45 steps ~ _C_RK45 * angle / tol^(1/5) (5th-order local error), tol = rtol + atol (the
# error scale of a unit-quaternion component); DOP853 alike with the 8th root. Fitted constant
# on torque-free runs: 0.12 (rk45), 0.15 (DOP853 rate histories); _SAFETY and the rate at the
# end (not the mean) make the figure an over-estimate: 0.9x-6x the actual steps on the presets
# and on wild inputs (tests/test_limits.py).
_C_RK45 = 0.14
_C_DOP853 = 0.25
_FLOOR_STEPS = 20.0
_SAFETY = 1.5
# Seconds per unit of work on a laptop (2-core CI machine; bench_limits.py).
_S_PER_STEP = {"rk45": 0.2e-6, "scipy-rk45": 800e-6, "rk45-callable": 160e-6}
_S_PER_DOP853_STEP = 300e-6
_S_PER_SAMPLE = {
    "rk45": 0.3e-6,  # dense output + the dispatcher's diagnostics
    "exact": 0.6e-6,
    "closed-form": 0.5e-6,  # slewing's axisymmetric / prescribed closed forms
    "slewing": 35e-6,  # Section 7 recipe, 8 sub-intervals per sample
}
_S_PER_INCREMENT = 0.5e-6
_AXISYM_RTOL = 1e-12  # slewing's default test for two equal principal moments
_MAX_INT = 2**62


def _rk45_tol() -> tuple[float, float]:
    # The method's own defaults, imported on first use (keeps this module light).
    from attitude_lab.propagation.methods import rk45

    return rk45.DEFAULT_RTOL, rk45.DEFAULT_ATOL


def _rate_tol() -> tuple[float, float]:
    # Rate histories of slewing / standard (DOP853): rtol RATE_RTOL, atol ~ rtol * |omega0|.
    from attitude_lab.propagation.methods.slewing import RATE_RTOL

    return RATE_RTOL, RATE_RTOL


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


def _moments(inertia_B: Any) -> list[float]:
    """Ascending principal moments [kg m^2] of a (3,) or (3, 3) inertia (not validated)."""
    import numpy as np

    arr = np.asarray(inertia_B, dtype=float)
    if arr.shape == (3, 3) and np.all(np.isfinite(arr)):
        return sorted(float(x) for x in np.linalg.eigvalsh(0.5 * (arr + arr.T)))
    if arr.shape == (3,):
        return sorted(float(x) for x in arr)
    raise ValueError("inertia_B must be (3,) principal moments or a finite (3, 3) tensor")


def _axisymmetric(moments: list[float]) -> bool:
    i1, i2, i3 = moments
    return abs(i2 - i1) <= _AXISYM_RTOL * abs(i3) or abs(i3 - i2) <= _AXISYM_RTOL * abs(i3)


def _mul(*xs: float) -> float:
    """Product of non-negative floats with inf * 0 = 0 (no work) and never an exception."""
    if any(x == 0.0 for x in xs):
        return 0.0
    out = 1.0
    for x in xs:
        out *= x
    return out


def _rk_steps(
    angle: float, span: float, tol: float, order: int, c: float, max_step: float
) -> float:
    """Attempted steps of an order-``order`` embedded RK pair over ``span`` seconds turning
    through ``angle`` radians at tolerance ``tol`` (plus a floor for the start-up)."""
    steps = _SAFETY * (_mul(angle, c / tol ** (1.0 / order)) + _FLOOR_STEPS)
    if max_step < math.inf:
        steps = max(steps, span / max_step)
    return steps


def _tol(rtol: Any, atol: Any, default: tuple[float, float]) -> float:
    try:
        r = default[0] if rtol is None else float(rtol)
        a = default[1] if atol is None else float(atol)
    except (TypeError, ValueError):
        return math.nan  # the method itself refuses it, with the message
    tol = r + a
    return tol if tol > 0.0 and math.isfinite(tol) else math.nan


def _option(opts: Mapping[str, Any], key: str, default: float) -> float:
    try:
        return float(opts.get(key, default))
    except (TypeError, ValueError):
        return math.nan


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
    prescribed: bool = False,
) -> WorkEstimate:
    """Predict a propagation's work without running it (pure, microseconds).

    inertia_B : (3, 3) tensor or (3,) principal moments [kg m^2]; omega0_B : (3,) [rad/s];
    duration, step : [s]; torque_B : ``None``, a constant (3,) [N m] or a callable (its
    magnitude is unknown here and is not included; ``detail`` says so); method, rtol, atol,
    options : as for :func:`propagation.dispatch.propagate`. ``prescribed=True``: a prescribed
    rate history (``[kinematics]``), whose largest rate is ``omega0_B``, with the methods of
    ``propagation.scenarios.rate_profiles.propagate_prescribed``.

    Model: the integrators' steps follow the local-error law of an order-``p`` pair, ``steps ~
    C * angle / tol^(1/p)`` (p = 5 for ``rk45``/``scipy-rk45``, 8 for the DOP853 rate
    histories), where ``angle = duration * (|omega0| + |M| / I_min * duration)`` uses the rate
    at the end (a torque grows the rates) and ``tol = rtol + atol``; ``exact`` evaluates one
    closed form per sample; ``standard`` takes ``duration * frequency_hz`` increments;
    ``slewing`` one closed form per sample (axisymmetric, torque-free) or its sub-interval
    recipe on a DOP853 rate history. The constants are fitted on real runs and made
    conservative (``tests/test_limits.py`` checks the estimate against the actual step count
    on the presets and on wild inputs). ``steps`` is what the method compares with its
    ``max_steps``. Absurd inputs give ``inf``, never an exception.
    """
    opts = dict(options or {})
    duration = float(duration)
    step = float(step)
    n_float = duration / step + 2.0 if step > 0.0 else math.inf
    if math.isnan(n_float):
        n_float = math.inf
    samples = int(min(n_float, _MAX_INT))
    w0 = _norm(omega0_B, "omega0_B")
    callable_torque = callable(torque_B)
    m = 0.0 if torque_B is None or callable_torque or prescribed else _norm(torque_B, "torque_B")
    moments = _moments(inertia_B)
    spin_up = 0.0 if m == 0.0 else (m / moments[0] if moments[0] > 0.0 else math.inf)
    rate_end = w0 + _mul(spin_up, duration)
    angle = _mul(duration, rate_end)
    max_step = _option(opts, "max_step", math.inf)
    torque_note = "; callable torque: its spin-up is not included" if callable_torque else ""
    budget = DEFAULT_MAX_STEPS

    if method in ("rk45", "scipy-rk45") and prescribed:
        # As rate_profiles.propagate_prescribed: RK45 for both names, DOP853 only when asked.
        integrator = str(opts.get("integrator", "RK45"))
        order, c = (8, _C_DOP853) if integrator == "DOP853" else (5, _C_RK45)
        strict = integrator == "DOP853" or method == "rk45"
        default = (1e-12, 1e-12) if strict else (1e-10, 1e-12)
        tol = _tol(opts.get("rtol", rtol), opts.get("atol", atol), default)
        steps = _rk_steps(angle, duration, tol, order, c, max_step)
        per = _S_PER_DOP853_STEP if order == 8 else _S_PER_STEP["scipy-rk45"]
        seconds = steps * per + n_float * _S_PER_SAMPLE["rk45"]
        budget = DEFAULT_MAX_STEPS_PYTHON
        detail = (
            f"{method} (prescribed rates): ~{steps:.3g} {integrator} steps for {angle:.3g} rad "
            f"at tol {tol:.3g}"
        )
    elif method in ("rk45", "scipy-rk45", "dop853"):
        # dop853 is priced as rk45 (same compiled driver and defaults): the 5th-order law
        # over-counts its 8th-order steps 10-20x (measured on the presets), so it bounds them.
        tol = _tol(rtol, atol, _rk45_tol())
        steps = _rk_steps(angle, duration, tol, 5, _C_RK45, max_step)
        kind = "rk45-callable" if method != "scipy-rk45" and callable_torque else method
        kind = "rk45" if kind == "dop853" else kind
        seconds = steps * _S_PER_STEP[kind] + n_float * _S_PER_SAMPLE["rk45"]
        if kind != "rk45":
            budget = DEFAULT_MAX_STEPS_PYTHON
        detail = (
            f"{method}: ~{steps:.3g} Dormand-Prince steps for {angle:.3g} rad at tol {tol:.3g} "
            f"(rate at the end {rate_end:.3g} rad/s){torque_note}"
        )
    elif method == "exact" or (method == "slewing" and prescribed):
        steps = n_float
        seconds = n_float * _S_PER_SAMPLE["exact" if method == "exact" else "closed-form"]
        detail = f"{method}: {samples} closed-form evaluations (one per sample)"
    elif method == "standard":
        freq = _option(opts, "frequency_hz", 1000.0)
        increments = _mul(duration, freq) + n_float
        hist = 0.0
        if not prescribed:
            tol = _tol(opts.get("rtol", rtol), opts.get("atol", atol), _rate_tol())
            hist = _rk_steps(angle, duration, tol, 8, _C_DOP853, math.inf)
        steps = increments
        seconds = increments * _S_PER_INCREMENT + hist * _S_PER_DOP853_STEP
        detail = (
            f"standard: ~{increments:.3g} increments at {freq:g} Hz and ~{hist:.3g} DOP853 "
            f"rate-history steps{torque_note}"
        )
    elif method == "slewing":
        if m == 0.0 and not callable_torque and _axisymmetric(moments):
            steps = n_float
            seconds = n_float * _S_PER_SAMPLE["closed-form"]
            detail = f"slewing: axisymmetric torque-free closed form, {samples} evaluations"
        else:
            substeps = _option(opts, "substeps_per_sample", 8.0)
            tol = _tol(opts.get("rtol", rtol), opts.get("atol", atol), _rate_tol())
            hist = _rk_steps(angle, duration, tol, 8, _C_DOP853, math.inf)
            steps = _mul(n_float, substeps) + hist
            seconds = _mul(n_float, substeps / 8.0) * _S_PER_SAMPLE["slewing"] + (
                hist * _S_PER_DOP853_STEP
            )
            detail = (
                f"slewing: {samples} samples x {substeps:g} sub-intervals and ~{hist:.3g} "
                f"DOP853 rate-history steps{torque_note}"
            )
    else:
        raise ValueError(f"estimate_work: unknown method {method!r}")
    if math.isnan(steps):
        steps = math.inf
    if math.isnan(seconds):
        seconds = math.inf
    detail += f"; about {seconds:.3g} s; default max_steps {budget}"
    return WorkEstimate(steps=float(steps), samples=samples, seconds=float(seconds), detail=detail)

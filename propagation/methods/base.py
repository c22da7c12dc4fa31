"""The contract between the dispatcher and the propagation methods.

Every method module imports this one (never :mod:`propagation.dispatch`, which imports the
methods through :mod:`propagation.methods.registry`). A method is described by one
:class:`Method` entry: its name, its ``run`` function and its cost model. ``run`` follows::

    def run(problem: Problem, *, <method keywords with documented defaults>,
            max_steps: int | None = None, cancel: CancelToken | None = None) -> MethodResult

``max_steps`` is the method's work limit (``None``: its default, :mod:`propagation.core.limits`);
exceeding it raises :class:`~propagation.core.limits.WorkLimitExceeded`. ``cancel`` is checked at
least every ~0.1 s; once set the method raises
:class:`~propagation.core.limits.PropagationCancelled`. Neither returns partial output.

``MethodResult.q`` is the method's raw quaternion output (its deviation from unit norm is
reported as ``max_quat_norm_error``); the dispatcher normalises it and makes its sign
continuous, once. A method that cannot represent a problem raises :class:`MethodNotApplicable`
with a message that says why.

The cost model, ``cost(inputs: WorkInputs) -> Cost``, predicts the work from the inputs without
integrating (:func:`propagation.dispatch.estimate_work` finishes it into a
:class:`~propagation.core.limits.WorkEstimate`).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from attitude_lab.propagation.core.dynamics import TorqueFunction
from attitude_lab.propagation.core.limits import Cost, WorkInputs
from numpy.typing import ArrayLike, NDArray

__all__ = [
    "MAX_SAMPLES",
    "Method",
    "MethodNotApplicable",
    "MethodResult",
    "Problem",
    "time_grid",
]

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


@dataclass(frozen=True)
class Method:
    """One propagation method, as the registry lists it and the dispatcher runs it.

    name : the key users pass as ``method=`` (``"rk45"``, ...).
    run : the method's ``run(problem, *, ...) -> MethodResult`` (contract above).
    cost : its cost model ``cost(inputs) -> Cost`` (steps, seconds, default ``max_steps``).
    summary : one line saying what the method is, for help texts.
    preflight : ``True`` when the dispatcher refuses at once a run whose estimated work is
        hopelessly over the step limit (the Dormand-Prince integrators, whose cost the
        estimate bounds well); the other methods check their own limits as they go.
    """

    name: str
    run: Callable[..., MethodResult]
    cost: Callable[[WorkInputs], Cost]
    summary: str
    preflight: bool = False

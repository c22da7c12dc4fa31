"""The numbers a lesson states, computed from its scenario and run (issue 20 sec. 1).

:data:`propagation.scenarios.lessons.QUANTITIES` names and defines the placeholders a
``[lesson]`` may use (the scenario loader refuses any other); this module computes them:
:func:`lesson_values` from the scenario's own values (closed forms of
:mod:`propagation.methods.exact` and :mod:`propagation.analysis.stability`) and, for the run
quantities, from the propagated trajectory; :func:`filled_lesson` fills a scenario's lesson.
Conventions (docs/conventions.md): SI units, body rates [rad/s], principal moments sorted
``I1 <= I2 <= I3`` with the axes of :func:`propagation.core.dynamics.principal_axes`.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable
from functools import cached_property
from typing import Any

import numpy as np
from attitude_lab.propagation.analysis.stability import (
    effective_inertia,
    predicted_flip_times,
    stability_readout,
)
from attitude_lab.propagation.core.dynamics import principal_axes
from attitude_lab.propagation.methods.dissipation import momentum_for_rate
from attitude_lab.propagation.methods.exact import flip_period, omega_period
from attitude_lab.propagation.scenarios.lessons import (
    QUANTITIES,
    SETTLED_DEG,
    Lesson,
    fill_lesson,
    has_placeholders,
    placeholders,
)
from numpy.typing import NDArray

__all__ = ["COMPUTE", "filled_lesson", "lesson_values"]


class _Values:
    """What the quantities are computed from: the scenario (t = 0) and, when given, its run."""

    def __init__(self, scenario: Any, trajectory: Any | None) -> None:
        self.inertia = np.asarray(scenario.inertia_B, dtype=float)
        self.omega0 = np.asarray(scenario.omega0_B, dtype=float)
        self.rates_P = principal_axes(self.inertia)[1].T @ self.omega0  # the file's rates
        lam = float(scenario.dissipation)
        if lam > 0.0:
            # The file's rates are the dissipative frame rate; T and h belong to the rigid
            # rate I^-1 h of the momentum that gives it (what the run starts from).
            h0 = momentum_for_rate(self.omega0, self.inertia, lam)
            self.omega0 = np.linalg.solve(self.inertia, h0)
        self.scenario = scenario
        self.trajectory = trajectory
        self.moments, self.axes = principal_axes(self.inertia)
        self.w_P = self.axes.T @ self.omega0  # principal-frame components
        self.h_P = self.moments * self.w_P

    @cached_property
    def readout(self) -> Any:
        return stability_readout(omega_B=self.omega0, inertia_B=self.inertia)

    @cached_property
    def spin_axis(self) -> int:
        """The principal axis nearest to omega(0) (the file's rates)."""
        return int(np.argmax(np.abs(self.rates_P)))

    @cached_property
    def symmetry(self) -> tuple[float, float, float] | None:
        """``(I_s, I_t, w_s)`` of an axisymmetric body (``w_s >= 0``: the symmetry axis
        oriented along the spin), else ``None``."""
        body = self.readout.body
        if body not in ("oblate", "prolate"):
            return None
        k = 2 if body == "oblate" else 0
        i_s = float(self.moments[k])
        i_t = 0.5 * (float(np.sum(self.moments)) - i_s)
        return i_s, i_t, abs(float(self.w_P[k]))

    def reference_axis(self) -> NDArray[np.float64]:
        """The principal axis (principal frame) the nutation angle is measured from."""
        e = np.zeros(3)
        e[int(self.readout.nutation_axis[0])] = 1.0
        return e

    def run_D(self) -> tuple[NDArray[np.float64], NDArray[np.float64]] | None:
        """``t`` and ``D = |h|^2 / (2 T)`` of the run (``None`` before the run)."""
        tr = self.trajectory
        if tr is None:
            return None
        w = getattr(tr, "rigid_omega_B", tr.omega_B)
        _, _, D = effective_inertia(np.asarray(w), np.asarray(tr.inertia_B))
        return np.asarray(tr.t, dtype=float), np.asarray(D, dtype=float)


def _angle(a: NDArray[np.float64], b: NDArray[np.float64]) -> float:
    """Angle [deg] between two vectors (atan2 of the cross and dot products: exact near 0)."""
    return math.degrees(math.atan2(float(np.linalg.norm(np.cross(a, b))), float(a @ b)))


def _line_angle(a: NDArray[np.float64], axis: NDArray[np.float64]) -> float:
    """Angle [deg] between ``a`` and the line of ``axis`` (the acute one)."""
    return math.degrees(math.atan2(float(np.linalg.norm(np.cross(a, axis))), abs(float(a @ axis))))


def _symmetric(f: Callable[[float, float, float, _Values], float]) -> Callable[[_Values], float]:
    def value(v: _Values) -> float:
        sym = v.symmetry
        return math.nan if sym is None else f(*sym, v)

    return value


def _growth_rate(v: _Values) -> float:
    i1, i2, i3 = (float(x) for x in v.moments)
    if not i1 < i2 < i3:
        return math.nan
    return abs(float(v.w_P[1])) * math.sqrt((i2 - i1) * (i3 - i2) / (i1 * i3))


def _nudge(v: _Values) -> float:
    w = v.rates_P.copy()
    w[v.spin_axis] = 0.0
    return float(np.linalg.norm(w))


def _first_flip(v: _Values) -> float:
    times = predicted_flip_times(v.inertia, v.omega0, 0.0, float(v.scenario.duration))
    later = times[times > 0.0]
    return float(later[0]) if later.size else math.nan


def _separatrix_crossing(v: _Values) -> float:
    run = v.run_D()
    if run is None:
        return math.nan
    t, D = run
    d = D - float(v.moments[1])
    k = np.flatnonzero(np.sign(d[1:]) != np.sign(d[:-1]))
    if k.size == 0:
        return math.nan
    i = int(k[0])  # linear interpolation of D between the two samples around the crossing
    return float(t[i] + (t[i + 1] - t[i]) * d[i] / (d[i] - d[i + 1]))


def _settled_time(v: _Values) -> float:
    tr = v.trajectory
    if tr is None:
        return math.nan
    h_P = np.asarray(tr.h_B) @ v.axes
    ang = np.degrees(np.arctan2(np.hypot(h_P[:, 0], h_P[:, 1]), np.abs(h_P[:, 2])))
    outside = np.flatnonzero(ang >= SETTLED_DEG)
    if outside.size == 0:
        return float(tr.t[0])
    if outside[-1] == ang.size - 1:
        return math.nan  # not settled by the end of the run
    return float(tr.t[outside[-1] + 1])


def _run_end(attr: str) -> Callable[[_Values], float]:
    def value(v: _Values) -> float:
        tr = v.trajectory
        return math.nan if tr is None else float(np.asarray(getattr(tr, attr))[-1])

    return value


def _torque(v: _Values, k: int) -> float:
    torque = v.scenario.torque_B
    return 0.0 if torque is None else float(torque[k])


#: How each quantity of :data:`propagation.scenarios.lessons.QUANTITIES` is computed (the
#: definitions are there; tests/test_lesson_numbers.py checks every one against an independent
#: computation).
COMPUTE: dict[str, Callable[[_Values], float]] = {
    "I1_kgm2": lambda v: float(v.moments[0]),
    "I2_kgm2": lambda v: float(v.moments[1]),
    "I3_kgm2": lambda v: float(v.moments[2]),
    "inertia_ratio": lambda v: float(v.moments[2] / v.moments[0]),
    "spin_rate_rad_s": lambda v: abs(float(v.rates_P[v.spin_axis])),
    "nudge_rad_s": _nudge,
    "omega0_norm_rad_s": lambda v: float(np.linalg.norm(v.rates_P)),
    "rate_period_s": lambda v: omega_period(v.inertia, v.omega0),
    "flip_period_s": lambda v: flip_period(v.inertia, v.omega0),
    "first_flip_s": _first_flip,
    "growth_rate_per_s": _growth_rate,
    "effective_inertia_kgm2": lambda v: float(v.readout.D[0]),
    "separatrix_distance": lambda v: float(v.readout.separatrix_distance[0]),
    "nutation_angle_deg": lambda v: math.degrees(float(v.readout.nutation[0])),
    "omega_axis_angle_deg": lambda v: _line_angle(v.w_P, v.reference_axis()),
    "omega_h_angle_deg": lambda v: _angle(v.w_P, v.h_P),
    "body_precession_rate_rad_s": _symmetric(lambda i_s, i_t, w_s, v: w_s * (i_s - i_t) / i_t),
    "space_precession_rate_rad_s": _symmetric(
        lambda i_s, i_t, w_s, v: float(np.linalg.norm(v.h_P)) / i_t
    ),
    "relative_spin_rate_rad_s": _symmetric(lambda i_s, i_t, w_s, v: w_s * (i_t - i_s) / i_t),
    "T0_J": lambda v: float(v.readout.T[0]),
    "h_Nms": lambda v: float(v.readout.h_norm[0]),
    "T_major_J": lambda v: float(v.readout.h_norm[0]) ** 2 / (2.0 * float(v.moments[2])),
    "dissipation_lambda": lambda v: float(v.scenario.dissipation),
    "duration_s": lambda v: float(v.scenario.duration),
    "step_rate_Hz": lambda v: 1.0 / float(v.scenario.step),
    "torque_x_Nm": lambda v: _torque(v, 0),
    "torque_y_Nm": lambda v: _torque(v, 1),
    "torque_z_Nm": lambda v: _torque(v, 2),
    "cone_half_angle_deg": lambda v: float(
        (v.scenario.kinematics or {}).get("epsilon_deg", math.nan)
    ),
    "separatrix_crossing_s": _separatrix_crossing,
    "settled_time_s": _settled_time,
    "T_end_J": _run_end("T"),
}
if set(COMPUTE) != set(QUANTITIES):  # a static registry: both lists name the same quantities
    raise ImportError("lesson_values.COMPUTE and lessons.QUANTITIES name different quantities")


def lesson_values(
    scenario: Any, trajectory: Any | None = None, *, names: Iterable[str] | None = None
) -> dict[str, float]:
    """Every quantity of :data:`~propagation.scenarios.lessons.QUANTITIES` for ``scenario``
    (and its ``trajectory``, for the run quantities: ``nan`` without one), or only those in
    ``names`` (``KeyError`` for an unknown one); ``nan`` where a quantity is not defined for
    the scenario (a body at rest, a flip period of an axisymmetric body)."""
    wanted = list(COMPUTE) if names is None else list(dict.fromkeys(names))
    computes = {name: COMPUTE[name] for name in wanted}
    try:
        v = _Values(scenario, trajectory)
    except (ValueError, np.linalg.LinAlgError):  # no state to compute from: nothing defined
        return dict.fromkeys(computes, math.nan)
    out: dict[str, float] = {}
    for name, compute in computes.items():
        try:
            out[name] = float(compute(v))
        except (ValueError, ZeroDivisionError, FloatingPointError, np.linalg.LinAlgError):
            out[name] = math.nan
    return out


def filled_lesson(scenario: Any, trajectory: Any | None = None) -> Lesson | None:
    """``scenario``'s lesson with its placeholders filled
    (:func:`propagation.scenarios.lessons.fill_lesson`) from ``scenario`` and its run
    ``trajectory`` (``None``: the run quantities show as pending); ``None`` without a lesson.
    Only the quantities the lesson uses are computed."""
    lesson = scenario.lesson
    if lesson is None or not has_placeholders(lesson):
        return lesson
    parts = (lesson.title, lesson.text, lesson.question, lesson.answer)
    names = [name for part in parts for name, _spec in placeholders(part)]
    values = lesson_values(scenario, trajectory, names=names)
    return fill_lesson(lesson, values, pending=trajectory is None)

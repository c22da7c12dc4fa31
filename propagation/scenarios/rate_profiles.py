"""Prescribed body-rate histories of Patera's experiments, with exact attitudes.

A profile is a frozen dataclass giving ``omega_B(t)`` ``(N,) -> (N, 3)`` [rad/s] in closed form,
the closed-form integrals ``lambda = ∫|omega| dt``, ``Omega = ∫ alpha dt`` and
``Delta = ∫ psi dt`` of the slewing method, and the exact attitude
``exact_quaternion(t, q0) -> (N, 4)`` (``q_BN`` scalar last, ``q(t0) = q0``) from
:mod:`propagation.methods.slewing`. All the magnitudes follow the law of eqs. 79-80 (Table 2)::

    m(t) = w0 + w1 t + w2 sin(w3 t),   ∫_0^t m = w0 t + w1 t^2 / 2 + (w2 / w3) (1 - cos(w3 t))

(with ``w3 = 0`` the sine term is absent). Times are absolute: ``t = 0`` is the profile's
epoch, and an output grid may start later (``q0`` is then the attitude at ``t[0]``).

* :class:`ConingProfile` (Section 5, eqs. 49-53): pure coning of half-angle ``epsilon``
  with slew rate ``alpha(t) = m(t)``.
* :class:`AxisymmetricProfile` (Section 4 / Table 2, eqs. 27, 30, 79-80): the rate vector at
  the fixed angle ``theta`` to a symmetry axis, magnitude ``omega(t) = m(t)``, slewing about the
  axis at ``alpha = omega cos(theta) (I_S/I_T - 1)``. With ``w1 = w2 = 0`` and a body of these
  moments this is the torque-free motion.
* :class:`FixedAxisSlewProfile` (Section 6 / Table 1, eqs. 71-77): an axis at angle ``theta``
  slewing about a fixed rate axis.

:func:`profile_from_mapping` builds a profile from a scenario's ``[kinematics]`` table, and
:func:`propagate_prescribed` propagates it with any method into a
:class:`~propagation.core.trajectory.Trajectory`.
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from functools import cached_property
from types import MappingProxyType
from typing import Any

import numpy as np
from attitude_lab.propagation.core.dynamics import euler_torque, quat_rate, validate_inertia
from attitude_lab.propagation.core.finish import finish_trajectory
from attitude_lab.propagation.core.limits import (
    DEFAULT_MAX_STEPS_PYTHON,
    CancelToken,
    Cost,
    WorkEstimate,
    WorkInputs,
    WorkLimitExceeded,
    check_cancel,
    check_max_steps,
    finish_estimate,
    limit_message,
    resolve_max_steps,
    rk_steps,
    tolerance,
    work_inputs,
)
from attitude_lab.propagation.core.quaternion import quat_conjugate, quat_multiply, quat_normalize
from attitude_lab.propagation.core.trajectory import Trajectory
from attitude_lab.propagation.dispatch import keyword_options
from attitude_lab.propagation.methods import exact, rate_history, rk45, slewing, standard
from attitude_lab.propagation.methods.base import time_grid
from attitude_lab.propagation.methods.rate_history import RTOL_MIN
from attitude_lab.propagation.methods.registry import METHODS
from attitude_lab.propagation.methods.slewing import (
    AXISYM_RTOL,
    axisymmetric_transformation,
    coning_transformation,
    detect_axisymmetry,
    fixed_axis_slewing,
    to_frame,
)
from attitude_lab.propagation.methods.standard import DEFAULT_FREQUENCY_HZ, increment_product
from numpy.typing import ArrayLike, NDArray

__all__ = [
    "PATERA_TABLE1",
    "PATERA_TABLE2",
    "PRESCRIBED_METHODS",
    "TABLE2_DURATION",
    "PROFILES",
    "PrescribedMethod",
    "AxisymmetricProfile",
    "ConingProfile",
    "FixedAxisSlewProfile",
    "estimate_prescribed_work",
    "profile_from_mapping",
    "propagate_prescribed",
    "table1_profile",
    "table2_profile",
]

#: Patera's Table 1 (Section 6): case -> (time s, Theta deg, w0 rad/s, w1 rad/s^2).
PATERA_TABLE1: Mapping[int, tuple[float, float, float, float]] = MappingProxyType(
    {
        1: (100.0, 60.0, 300.0, 0.0),
        2: (100.0, 60.0, 300.0, 1.0),
        3: (80.0, 50.0, 200.0, 1.0),
        4: (60.0, 30.0, 400.0, 2.0),
        5: (40.0, 20.0, 500.0, 3.0),
    }
)
#: Patera's Table 2 (Section 7), 40 s each: case -> (theta deg, w0 rad/s, w1 rad/s^2,
#: w2 rad/s, w3 rad/s, I_T kg m^2, I_S kg m^2). (The stray "4.0 4.5" of the printed header row
#: is ignored.)
PATERA_TABLE2: Mapping[int, tuple[float, ...]] = MappingProxyType(
    {
        1: (30.0, 60.0, 0.0, 0.0, 25.0, 10.0, 15.0),
        2: (30.0, 60.0, 0.0, 0.0, 25.0, 10.0, 5.0),
        3: (60.0, 45.0, 2.0, 1.0, 25.0, 20.0, 10.0),
        4: (75.0, 75.0, 2.0, 2.0, 80.0, 10.0, 30.0),
        5: (50.0, 25.0, 4.0, 0.5, 60.0, 30.0, 10.0),
    }
)
#: Duration of every Table 2 case [s] (Section 7).
TABLE2_DURATION = 40.0

#: Profile names accepted by :func:`profile_from_mapping` (``profile = "..."``).
PROFILES = ("coning", "patera_axisymmetric")
#: Default integrator and tolerances of the integrated kinematics (``"rk45"`` and
#: ``"scipy-rk45"`` under a prescribed history): both are Dormand-Prince 5(4) (scipy's RK45),
#: ``"rk45"`` at its own defaults rtol = atol = 1e-12, ``"scipy-rk45"`` at scipy's 1e-10, 1e-12.
_DEFAULT_TOL = {"rk45": (1e-12, 1e-12), "scipy-rk45": (1e-10, 1e-12)}
_DOP853_TOL = (1e-12, 1e-12)
_INTEGRATOR_NAMES = ("RK45", "DOP853")

_IDENTITY = np.array([0.0, 0.0, 0.0, 1.0])


# --------------------------------------------------------------------------------------------
# The magnitude law m(t) = w0 + w1 t + w2 sin(w3 t) (eqs. 73, 79) and its integral (74, 80)
# --------------------------------------------------------------------------------------------


def _check_w(w: Any, *, name: str) -> tuple[float, float, float, float]:
    try:
        arr = np.asarray(w, dtype=float)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name}: must be a list of numbers [w0, w1, w2, w3]") from exc
    if arr.ndim != 1 or not 1 <= arr.shape[0] <= 4:
        raise ValueError(f"{name}: must be a list of 1 to 4 numbers [w0, w1, w2, w3]")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name}: must be finite numbers; got {arr.tolist()}")
    full = np.zeros(4)
    full[: arr.shape[0]] = arr
    return tuple(float(x) for x in full)  # type: ignore[return-value]


def _magnitude(w: tuple[float, ...], t: NDArray) -> NDArray[np.float64]:
    """Eq. 79: ``w0 + w1 t + w2 sin(w3 t)``."""
    return w[0] + w[1] * t + w[2] * np.sin(w[3] * t)


def _magnitude_rate(w: tuple[float, ...], t: NDArray) -> NDArray[np.float64]:
    """Time derivative of eq. 79: ``w1 + w2 w3 cos(w3 t)``."""
    return w[1] + w[2] * w[3] * np.cos(w[3] * t) + 0.0 * t


def _magnitude_integral(w: tuple[float, ...], t: NDArray) -> NDArray[np.float64]:
    """Eq. 80: ``w0 t + w1 t^2/2 + (w2/w3)(1 - cos(w3 t))``, written ``2 sin^2(w3 t/2)/w3``."""
    osc = 0.0 if w[3] == 0.0 else w[2] * 2.0 * np.sin(0.5 * w[3] * t) ** 2 / w[3]
    return w[0] * t + 0.5 * w[1] * t * t + osc


def _times(t: ArrayLike) -> NDArray[np.float64]:
    arr = np.asarray(t, dtype=float)
    if arr.ndim > 1:
        raise ValueError(f"t must be a scalar or a 1-D array of times; got shape {arr.shape}")
    return np.atleast_1d(arr)


def _relative(u_all: NDArray, q0: ArrayLike | None) -> NDArray[np.float64]:
    """``q0 ⊗ U(t0)^-1 ⊗ U(t)`` from the transformations ``U(t)`` from the epoch, ``(N, 4)``."""
    q_init = _IDENTITY if q0 is None else quat_normalize(q0, name="q0")
    return quat_multiply(quat_multiply(q_init, quat_conjugate(u_all[0])), u_all)


def _check_angle(value: Any, *, name: str) -> float:
    """An angle in (0, pi) [rad], ``ValueError`` naming ``name`` otherwise."""
    if isinstance(value, bool) or not isinstance(value, int | float | np.integer | np.floating):
        raise ValueError(f"{name}: must be a number of radians in (0, pi)")
    x = float(value)
    if not math.isfinite(x) or not 0.0 < x < math.pi:
        raise ValueError(f"{name}: must be in (0, pi) rad; got {x!r}")
    return x


def _check_angle_and_w(profile: Any, angle: str) -> None:
    """Validate a profile's angle field ``angle`` and its ``w`` in place (frozen dataclass)."""
    object.__setattr__(profile, angle, _check_angle(getattr(profile, angle), name=angle))
    object.__setattr__(profile, "w", _check_w(profile.w, name="w"))


def _law_text(w: tuple[float, ...]) -> str:
    """Eq. 79's law with its coefficients, for :meth:`describe`."""
    w0, w1, w2, w3 = w
    return f"{w0:g} + {w1:g} t + {w2:g} sin({w3:g} t) rad/s"


#: ``direction(phase) -> (v, dv/dphase)``, each ``(N, 3)``: a profile's rate direction.
_Direction = Callable[[NDArray[np.float64]], tuple[NDArray[np.float64], NDArray[np.float64]]]


def _law_rates(
    w: tuple[float, ...],
    t: ArrayLike,
    direction: _Direction,
    *,
    kappa: float = 1.0,
    derivative: bool = False,
) -> NDArray[np.float64]:
    """``m(t) v(phase)`` ``(N, 3)``, or with ``derivative`` its time derivative
    ``m'(t) v + kappa m(t)^2 dv/dphase``, where ``m`` is eq. 79's law and
    ``phase = kappa ∫_0^t m`` (eq. 80): the form every profile's rates share."""
    tt = _times(t)
    m = _magnitude(w, tt)
    v, dv = direction(kappa * _magnitude_integral(w, tt))
    if not derivative:
        return m[:, None] * v
    return _magnitude_rate(w, tt)[:, None] * v + (kappa * m * m)[:, None] * dv


# --------------------------------------------------------------------------------------------
# Profiles
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class ConingProfile:
    """Pure coning (Section 5): ``omega = alpha [sin e cos phi, -sin e sin phi, 1 - cos e]``.

    epsilon : cone half-angle [rad], in (0, pi) (eq. 49).
    w : ``(w0, w1, w2, w3)`` of the slew-rate magnitude ``alpha(t) = w0 + w1 t + w2 sin(w3 t)``
        [rad/s, rad/s^2, rad/s, rad/s]; the slew-rate vector is ``[0, 0, -alpha]`` (eq. 50)
        and ``phi = Omega = ∫ alpha dt``. ``|omega| = 2 alpha sin(e/2)`` (eq. 51).
    """

    epsilon: float
    w: tuple[float, float, float, float]

    name = "coning"

    def __post_init__(self) -> None:
        _check_angle_and_w(self, "epsilon")

    def describe(self) -> str:
        """One line for notes and labels."""
        return (
            f"pure coning (Patera sec. 5), epsilon {math.degrees(self.epsilon):g} deg, "
            f"alpha(t) = {_law_text(self.w)}"
        )

    def slew_rate(self, t: ArrayLike) -> NDArray[np.float64]:
        """``alpha(t)`` ``(N,)`` [rad/s] (eqs. 50, 79)."""
        return _magnitude(self.w, _times(t))

    def Omega(self, t: ArrayLike) -> NDArray[np.float64]:
        """``Omega = phi = ∫_0^t alpha`` ``(N,)`` [rad] (eqs. 19, 80)."""
        return _magnitude_integral(self.w, _times(t))

    def Delta(self, t: ArrayLike) -> NDArray[np.float64]:
        """``Delta = ∫ psi dt = Omega`` (``psi = alpha``, eqs. 54-55) ``(N,)`` [rad]."""
        return self.Omega(t)

    def lam(self, t: ArrayLike) -> NDArray[np.float64]:
        """``lambda = ∫ |omega| dt = 2 sin(epsilon/2) Omega`` (eq. 51) ``(N,)`` [rad]."""
        return 2.0 * math.sin(0.5 * self.epsilon) * self.Omega(t)

    def _direction(self, phi: NDArray[np.float64]) -> tuple[NDArray, NDArray]:
        # Eq. 49 over alpha, and its derivative in phi.
        se, ce = math.sin(self.epsilon), math.cos(self.epsilon)
        c, s = np.cos(phi), np.sin(phi)
        v = np.stack([se * c, -se * s, np.full_like(phi, 1.0 - ce)], axis=-1)
        return v, np.stack([-se * s, -se * c, np.zeros_like(phi)], axis=-1)

    def omega_B(self, t: ArrayLike) -> NDArray[np.float64]:
        """Body rates ``(N, 3)`` [rad/s], eq. 49."""
        return _law_rates(self.w, t, self._direction)

    def omega_dot_B(self, t: ArrayLike) -> NDArray[np.float64]:
        """``d omega_B / dt`` ``(N, 3)`` [rad/s^2] (derivative of eq. 49)."""
        return _law_rates(self.w, t, self._direction, derivative=True)

    def alpha_B(self, t: ArrayLike) -> NDArray[np.float64]:
        """Slew-rate vector ``[0, 0, -alpha]`` ``(N, 3)`` [rad/s] (eq. 50)."""
        a = self.slew_rate(t)
        return np.stack([np.zeros_like(a), np.zeros_like(a), -a], axis=-1)

    def transformation(self, t: ArrayLike, *, form: str = "58") -> NDArray[np.float64]:
        """``U(t)`` from the epoch ``(N, 4)``: eq. 58 (or 59, 61, 63), ``q(t) = q(0) ⊗ U``."""
        return coning_transformation(self.epsilon, self.Delta(t), form=form)

    def exact_quaternion(
        self, t: ArrayLike, q0: ArrayLike | None = None, *, form: str = "58"
    ) -> NDArray[np.float64]:
        """Exact ``q_BN(t)`` ``(N, 4)`` with ``q(t[0]) = q0`` (identity if omitted)."""
        return _relative(self.transformation(t, form=form), q0)


@dataclass(frozen=True)
class AxisymmetricProfile:
    """Table 2's rate history (Section 4, eqs. 27, 30, 79-80), in body axes.

    theta : angle [rad] in (0, pi) between ``omega`` and the symmetry axis.
    w : ``(w0, w1, w2, w3)``: ``omega(t) = w0 + w1 t + w2 sin(w3 t)`` [rad/s] (eq. 79).
    I_T, I_S : transverse and spin moments [kg m^2] > 0; they set the slew ratio
        ``kappa = alpha/omega = cos(theta) (I_S/I_T - 1)`` (eq. 30). Both ``None``: not known
        yet; :meth:`with_inertia` (called by :func:`propagate_prescribed`) takes them from the
        body.
    axis_B : (3,) symmetry axis ``k`` in body components (default body ``z``).

    The paper's frame F has ``e3 = k`` and ``e1`` the body axis least aligned with ``k``
    (projected; ``x`` for ``k = z``), ``e2 = e3 x e1``; in it
    ``omega_F = omega(t) [sin(theta) cos(Omega), sin(theta) sin(Omega), cos(theta)]`` with
    ``Omega = kappa lambda`` (eq. 34), so ``omega(0)`` lies in the e1-e3 plane.
    """

    theta: float
    w: tuple[float, float, float, float]
    I_T: float | None = None
    I_S: float | None = None
    axis_B: tuple[float, float, float] = (0.0, 0.0, 1.0)

    name = "patera_axisymmetric"

    def __post_init__(self) -> None:
        _check_angle_and_w(self, "theta")
        if (self.I_T is None) != (self.I_S is None):
            raise ValueError("I_T, I_S: give both moments or neither")
        for key in ("I_T", "I_S"):
            value = getattr(self, key)
            if value is None:
                continue
            if isinstance(value, bool) or not isinstance(
                value, int | float | np.integer | np.floating
            ):
                raise ValueError(f"{key}: must be a positive number of kg m^2")
            if not math.isfinite(float(value)) or float(value) <= 0.0:
                raise ValueError(f"{key}: must be a positive number of kg m^2; got {value!r}")
            object.__setattr__(self, key, float(value))
        axis = np.asarray(self.axis_B, dtype=float)
        if axis.shape != (3,) or not np.all(np.isfinite(axis)) or not np.any(axis):
            raise ValueError(f"axis_B: must be a non-zero vector of 3 numbers; got {self.axis_B!r}")
        object.__setattr__(self, "axis_B", tuple(float(x) for x in axis / np.linalg.norm(axis)))

    @property
    def complete(self) -> bool:
        """True when ``I_T`` and ``I_S`` are known."""
        return self.I_T is not None

    def describe(self) -> str:
        """One line for notes and labels."""
        moments = (
            f"I_T {self.I_T:g}, I_S {self.I_S:g} kg m^2" if self.complete else "I_T, I_S of body"
        )
        return (
            f"axisymmetric (Patera sec. 4, Table 2), theta {math.degrees(self.theta):g} deg, "
            f"omega(t) = {_law_text(self.w)}, {moments}"
        )

    def with_inertia(
        self, inertia: ArrayLike, *, axisym_rtol: float = AXISYM_RTOL
    ) -> AxisymmetricProfile:
        """This profile with ``I_T``, ``I_S`` and ``axis_B`` from a body (if not already set).

        ``inertia`` is a (3, 3) tensor or (3,) moments about body x, y, z. The body must be
        axisymmetric within ``axisym_rtol``
        (:func:`propagation.methods.slewing.detect_axisymmetry`);
        the symmetry axis is signed so that its largest component is positive.
        """
        if self.complete:
            return self
        arr = np.asarray(inertia, dtype=float)
        tensor = np.diag(arr) if arr.shape == (3,) else arr
        sym = detect_axisymmetry(tensor, rtol=axisym_rtol)
        if sym is None:
            moments = np.linalg.eigvalsh(tensor)
            raise ValueError(
                "I_T, I_S: not given and the body is not axisymmetric (principal moments "
                f"{np.array2string(moments, precision=6)} kg m^2); give I_T and I_S"
            )
        i_t, i_s, k = sym
        k = k if k[int(np.argmax(np.abs(k)))] > 0 else -k
        return dataclasses.replace(self, I_T=i_t, I_S=i_s, axis_B=tuple(k))

    def _need(self) -> tuple[float, float]:
        if not self.complete:
            raise ValueError(
                "I_T, I_S: unknown for this profile; call with_inertia(body inertia) first"
            )
        return float(self.I_T), float(self.I_S)  # type: ignore[arg-type]

    @cached_property
    def frame_B(self) -> NDArray[np.float64]:
        """``M_BF`` (3, 3): columns ``e1, e2, e3 = k`` of the paper's frame in body components."""
        k = np.asarray(self.axis_B)
        trial = np.eye(3)[int(np.argmin(np.abs(k)))]
        e1 = trial - np.dot(trial, k) * k
        e1 /= np.linalg.norm(e1)
        return np.column_stack([e1, np.cross(k, e1), k])

    @cached_property
    def kappa(self) -> float:
        """``alpha / omega = cos(theta) (I_S/I_T - 1)`` (eq. 30)."""
        i_t, i_s = self._need()
        return math.cos(self.theta) * (i_s / i_t - 1.0)

    @cached_property
    def epsilon(self) -> float:
        """Angle between ``J`` (the axis ``b``) and the symmetry axis, eq. 28 (atan2 form)."""
        i_t, i_s = self._need()
        return math.atan2(i_t * math.sin(self.theta), i_s * math.cos(self.theta))

    def lam(self, t: ArrayLike) -> NDArray[np.float64]:
        """``lambda = ∫ omega dt`` ``(N,)`` [rad] (eq. 80)."""
        return _magnitude_integral(self.w, _times(t))

    def Omega(self, t: ArrayLike) -> NDArray[np.float64]:
        """``Omega = kappa lambda`` (eq. 34) ``(N,)`` [rad]; also the azimuth ``phi`` of omega."""
        return self.kappa * self.lam(t)

    def Delta(self, t: ArrayLike) -> NDArray[np.float64]:
        """``Delta = lambda sqrt(sin^2 theta + (I_S/I_T)^2 cos^2 theta)`` (eq. 36) ``(N,)``."""
        i_t, i_s = self._need()
        r = i_s / i_t
        return self.lam(t) * math.sqrt(math.sin(self.theta) ** 2 + (r * math.cos(self.theta)) ** 2)

    def _direction(self, om: NDArray[np.float64]) -> tuple[NDArray, NDArray]:
        # Eq. 27 in frame F over omega(t), and its derivative in Omega.
        st, ct = math.sin(self.theta), math.cos(self.theta)
        c, s = np.cos(om), np.sin(om)
        v = np.stack([st * c, st * s, np.full_like(om, ct)], axis=-1)
        return v, np.stack([-st * s, st * c, np.zeros_like(om)], axis=-1)

    def omega_B(self, t: ArrayLike) -> NDArray[np.float64]:
        """Body rates ``(N, 3)`` [rad/s] (eqs. 27, 79)."""
        return to_frame(self.frame_B, _law_rates(self.w, t, self._direction, kappa=self.kappa))

    def omega_dot_B(self, t: ArrayLike) -> NDArray[np.float64]:
        """``d omega_B / dt`` ``(N, 3)`` [rad/s^2]."""
        out = _law_rates(self.w, t, self._direction, kappa=self.kappa, derivative=True)
        return to_frame(self.frame_B, out)

    def alpha_B(self, t: ArrayLike) -> NDArray[np.float64]:
        """Slew-rate vector ``kappa omega(t) k`` ``(N, 3)`` [rad/s] (eq. 31)."""
        mag = _magnitude(self.w, _times(t))
        return (self.kappa * mag)[:, None] * np.asarray(self.axis_B)[None, :]

    def transformation(self, t: ArrayLike, *, form: str = "37") -> NDArray[np.float64]:
        """``U(t)`` from the epoch ``(N, 4)`` in body components: eq. 37 (or 38, pivot, 47)."""
        i_t, i_s = self._need()
        u_f = axisymmetric_transformation(self.lam(t), self.theta, i_t, i_s, form=form)
        # R(M n, a) = M R(n, a) M^T: rotate the vector part into body components.
        return np.concatenate([to_frame(self.frame_B, u_f[:, :3]), u_f[:, 3:]], axis=-1)

    def exact_quaternion(
        self, t: ArrayLike, q0: ArrayLike | None = None, *, form: str = "37"
    ) -> NDArray[np.float64]:
        """Exact ``q_BN(t)`` ``(N, 4)`` with ``q(t[0]) = q0`` (identity if omitted)."""
        return _relative(self.transformation(t, form=form), q0)


@dataclass(frozen=True)
class FixedAxisSlewProfile:
    """Section 6 / Table 1: an axis ``A`` at angle ``theta`` slewing about the fixed rate axis z.

    theta : [rad] in (0, pi); w : ``(w0, w1, w2, w3)`` of ``omega(t)`` (eq. 73 is
    ``w0 + w1 t``; eq. 79's law is accepted too); ``phi = ∫ omega dt`` (eq. 74).
    ``A(t) = [sin(theta) cos(phi), sin(theta) sin(phi), cos(theta)]``; the rate normal to the
    axis is ``omega_N = omega z - (A · omega z) A`` (eq. 72). The exact slewing transformation
    is eq. 77 (= eq. 8/9 of Section 2, :func:`propagation.methods.slewing.fixed_axis_slewing`).
    ``omega_B = -omega_N`` are the body rates for which eq. 77, read in the body-to-inertial
    reference of Sections 3-7, is the attitude (the increments of eq. 76 read inertial to body
    with ``+omega_N`` are exactly these body-rate increments).
    """

    theta: float
    w: tuple[float, float, float, float]

    name = "fixed_axis_slew"

    def __post_init__(self) -> None:
        _check_angle_and_w(self, "theta")

    def describe(self) -> str:
        """One line for notes and labels."""
        return (
            f"fixed-axis slewing (Patera sec. 6, Table 1), theta {math.degrees(self.theta):g} "
            f"deg, omega(t) = {_law_text(self.w)}"
        )

    def phi(self, t: ArrayLike) -> NDArray[np.float64]:
        """``phi = ∫ omega dt`` ``(N,)`` [rad] (eq. 74)."""
        return _magnitude_integral(self.w, _times(t))

    def omega_N(self, t: ArrayLike) -> NDArray[np.float64]:
        """Eq. 72: the rate normal to the axis ``(N, 3)`` [rad/s] (Section 2's components)."""
        tt = _times(t)
        w = _magnitude(self.w, tt)
        p = _magnitude_integral(self.w, tt)
        st, ct = math.sin(self.theta), math.cos(self.theta)
        return np.stack([-w * ct * st * np.cos(p), -w * ct * st * np.sin(p), w * st * st], axis=-1)

    def omega_B(self, t: ArrayLike) -> NDArray[np.float64]:
        """``-omega_N`` ``(N, 3)`` (see the class docstring)."""
        return -self.omega_N(t)

    def _direction(self, p: NDArray[np.float64]) -> tuple[NDArray, NDArray]:
        # Eq. 72 over omega(t), and its derivative in phi.
        st, ct = math.sin(self.theta), math.cos(self.theta)
        c, s = np.cos(p), np.sin(p)
        v = np.stack([-ct * st * c, -ct * st * s, np.full_like(p, st * st)], axis=-1)
        return v, np.stack([ct * st * s, -ct * st * c, np.zeros_like(p)], axis=-1)

    def omega_dot_B(self, t: ArrayLike) -> NDArray[np.float64]:
        """``d omega_B / dt`` ``(N, 3)`` [rad/s^2]."""
        return -_law_rates(self.w, t, self._direction, derivative=True)

    def transformation(self, t: ArrayLike, *, form: str = "77c") -> NDArray[np.float64]:
        """Eq. 77 ``(N, 4)``: ``"77c"``: ``R(k, -phi) R[c, phi cos(theta)]``, ``"77b"``:
        ``R[b, phi cos(theta)] R(k, -phi)`` (eqs. 8 and 9 with ``A = b``, ``z = k``)."""
        if form not in ("77b", "77c"):
            raise ValueError(f"form must be '77b' or '77c'; got {form!r}")
        b = np.array([math.sin(self.theta), 0.0, math.cos(self.theta)])
        return fixed_axis_slewing(
            b, np.array([0.0, 0.0, 1.0]), self.phi(t), form="8" if form == "77c" else "9"
        )

    def exact_quaternion(
        self, t: ArrayLike, q0: ArrayLike | None = None, *, form: str = "77c"
    ) -> NDArray[np.float64]:
        """Exact ``q(t)`` ``(N, 4)`` for the body rates :meth:`omega_B`, ``q(t[0]) = q0``."""
        return _relative(self.transformation(t, form=form), q0)


def table1_profile(case: int) -> tuple[float, FixedAxisSlewProfile]:
    """``(duration s, profile)`` of Table 1's ``case`` (1-5), Section 6."""
    if case not in PATERA_TABLE1:
        raise ValueError(f"case: Table 1 has cases 1-5; got {case!r}")
    duration, theta, w0, w1 = PATERA_TABLE1[case]
    return duration, FixedAxisSlewProfile(theta=math.radians(theta), w=(w0, w1, 0.0, 0.0))


def table2_profile(case: int) -> AxisymmetricProfile:
    """The :class:`AxisymmetricProfile` of Table 2's ``case`` (1-5), Section 7 (40 s)."""
    if case not in PATERA_TABLE2:
        raise ValueError(f"case: Table 2 has cases 1-5; got {case!r}")
    theta, w0, w1, w2, w3, i_t, i_s = PATERA_TABLE2[case]
    return AxisymmetricProfile(theta=math.radians(theta), w=(w0, w1, w2, w3), I_T=i_t, I_S=i_s)


# --------------------------------------------------------------------------------------------
# TOML mapping -> profile
# --------------------------------------------------------------------------------------------

_KEYS = {
    "coning": ("profile", "epsilon_deg", "w"),
    "patera_axisymmetric": ("profile", "theta_deg", "w", "I_T", "I_S"),
}


def _number(mapping: Mapping[str, Any], key: str, where: str) -> float:
    value = mapping[key]
    if isinstance(value, bool) or not isinstance(value, int | float | np.integer | np.floating):
        raise ValueError(f"{where}.{key}: must be a number; got {value!r}")
    x = float(value)
    if not math.isfinite(x):
        raise ValueError(f"{where}.{key}: must be finite; got {value!r}")
    return x


def _degrees_open(mapping: Mapping[str, Any], key: str, where: str) -> float:
    if key not in mapping:
        raise ValueError(f"{where}.{key}: required (degrees, in (0, 180))")
    x = _number(mapping, key, where)
    if not 0.0 < x < 180.0:
        raise ValueError(f"{where}.{key}: must be in (0, 180); got {x:g}")
    return math.radians(x)


def _w_list(mapping: Mapping[str, Any], where: str) -> tuple[float, float, float, float]:
    if "w" not in mapping:
        raise ValueError(f"{where}.w: required, [w0, w1, w2, w3] of w0 + w1 t + w2 sin(w3 t)")
    value = mapping["w"]
    if not isinstance(value, list | tuple) or any(
        isinstance(x, bool) or not isinstance(x, int | float | np.integer | np.floating)
        for x in value
    ):
        raise ValueError(f"{where}.w: must be a list of 1 to 4 numbers [w0, w1, w2, w3]")
    return _check_w(list(value), name=f"{where}.w")


def profile_from_mapping(
    mapping: Mapping[str, Any],
    *,
    where: str = "kinematics",
    principal_moments: ArrayLike | None = None,
) -> ConingProfile | AxisymmetricProfile:
    """A profile from a scenario's ``[kinematics]`` table.

    * ``profile = "coning"``: ``epsilon_deg`` (in (0, 180)), ``w = [w0, w1, w2, w3]`` of the slew
      rate ``alpha(t)`` (rad/s, rad/s^2, rad/s, rad/s) -> :class:`ConingProfile`;
    * ``profile = "patera_axisymmetric"``: ``theta_deg`` (in (0, 180)), ``w = [...]`` of
      ``omega(t)``, optional ``I_T`` and ``I_S`` [kg m^2] (both or neither)
      -> :class:`AxisymmetricProfile`. Without them the moments come from
      ``principal_moments`` (3,) (moments about body x, y, z; two must be equal, the unique
      one is ``I_S`` and its body axis the symmetry axis) or, if that is ``None`` too, from
      the body at :func:`propagate_prescribed` time.

    ``w`` may list fewer than 4 numbers (the rest are 0). Every problem is a ``ValueError``
    whose message starts with ``"<where>.<key>: "``; unknown keys are refused.
    """
    if not isinstance(mapping, Mapping):
        raise ValueError(f"{where}: must be a table with a 'profile' key")
    if "profile" not in mapping:
        raise ValueError(f"{where}.profile: required; one of {', '.join(PROFILES)}")
    kind = mapping["profile"]
    if kind not in _KEYS:
        raise ValueError(f"{where}.profile: must be one of {', '.join(PROFILES)}; got {kind!r}")
    unknown = sorted(set(mapping) - set(_KEYS[kind]))
    if unknown:
        raise ValueError(
            f"{where}.{unknown[0]}: unknown key for profile '{kind}' "
            f"(accepted: {', '.join(_KEYS[kind])})"
        )
    w = _w_list(mapping, where)
    if kind == "coning":
        return ConingProfile(epsilon=_degrees_open(mapping, "epsilon_deg", where), w=w)
    theta = _degrees_open(mapping, "theta_deg", where)
    given = [k for k in ("I_T", "I_S") if k in mapping]
    if len(given) == 1:
        missing = "I_S" if given[0] == "I_T" else "I_T"
        raise ValueError(f"{where}.{missing}: required together with {where}.{given[0]}")
    if given:
        moments = {}
        for key in ("I_T", "I_S"):
            x = _number(mapping, key, where)
            if x <= 0.0:
                raise ValueError(f"{where}.{key}: must be a positive number of kg m^2; got {x:g}")
            moments[key] = x
        return AxisymmetricProfile(theta=theta, w=w, I_T=moments["I_T"], I_S=moments["I_S"])
    profile = AxisymmetricProfile(theta=theta, w=w)
    if principal_moments is None:
        return profile
    pm = np.asarray(principal_moments, dtype=float)
    if pm.shape != (3,) or not np.all(np.isfinite(pm)) or np.any(pm <= 0.0):
        raise ValueError(f"{where}.I_T: principal_moments must be 3 positive numbers")
    try:
        return profile.with_inertia(pm)
    except ValueError as exc:
        raise ValueError(
            f"{where}.I_T: required (with {where}.I_S): the body's principal moments "
            f"{pm.tolist()} kg m^2 are not axisymmetric"
        ) from exc


# --------------------------------------------------------------------------------------------
# Propagation of a prescribed history into a Trajectory
# --------------------------------------------------------------------------------------------


def _integrate_kinematics(
    profile: Any,
    t: NDArray,
    q0: NDArray,
    *,
    integrator: str,
    rtol: float,
    atol: float,
    max_step: float,
    method: str = "rk45",
    max_steps: int = DEFAULT_MAX_STEPS_PYTHON,
    cancel: CancelToken | None = None,
) -> tuple[NDArray[np.float64], int, int]:
    """``q_dot = 1/2 q ⊗ [omega(t), 0]`` by scipy ``solve_ivp`` at ``t_eval = t``.

    The right-hand side checks ``cancel`` at every call and counts the evaluations: beyond
    ``max_steps`` steps (evaluations / stages per step) it raises ``WorkLimitExceeded``.
    """
    stages = 12 if integrator == "DOP853" else 6
    max_fev = max_steps * stages
    counter = [0]

    def rhs(tt: float, q: NDArray[np.float64]) -> NDArray[np.float64]:
        counter[0] += 1
        if counter[0] > max_fev:
            raise WorkLimitExceeded(
                limit_message(
                    method,
                    max_steps,
                    f"{counter[0] // stages} {integrator} kinematics steps reached at "
                    f"t = {tt:.6g} s of {float(t[-1]):.6g} s",
                )
            )
        check_cancel(cancel)
        return quat_rate(q, profile.omega_B(tt)[0])

    # scipy.integrate imports scipy.linalg: loaded by the integrated kinematics only, so that
    # loading a scenario for an rk45 run leaves both unimported (start-up, tests/test_startup.py)
    from scipy.integrate import solve_ivp

    sol = solve_ivp(
        rhs,
        (float(t[0]), float(t[-1])),
        q0,
        method=integrator,
        t_eval=t,
        rtol=rtol,
        atol=atol,
        max_step=max_step,
    )
    if not sol.success:
        raise ValueError(f"kinematics integration failed: {sol.message}")
    return sol.y.T, int(sol.t.shape[0]), int(sol.nfev)


#: Samples per cancel check of the closed forms.
_CLOSED_FORM_CHUNK = 65_536


def _closed_form_chunked(
    profile: Any,
    grid: NDArray[np.float64],
    q_init: NDArray[np.float64],
    kwargs: dict[str, Any],
    cancel: CancelToken | None,
) -> NDArray[np.float64]:
    """``profile.exact_quaternion(grid, q_init)`` in chunks, checking ``cancel`` between them.

    ``exact_quaternion`` is ``q0 ⊗ U(t0)^-1 ⊗ U(t)``; ``U(t0)`` is taken once from the first
    time, so the chunks compose exactly as one pass.
    """
    if grid.shape[0] <= _CLOSED_FORM_CHUNK:
        return profile.exact_quaternion(grid, q_init, **kwargs)
    u0 = profile.transformation(grid[:1], **kwargs)[0]
    lead = quat_multiply(q_init, quat_conjugate(u0))
    q = np.empty((grid.shape[0], 4))
    for start in range(0, grid.shape[0], _CLOSED_FORM_CHUNK):
        check_cancel(cancel)
        sl = slice(start, start + _CLOSED_FORM_CHUNK)
        q[sl] = quat_multiply(lead, profile.transformation(grid[sl], **kwargs))
    return q


def _positive_option(options: Mapping[str, Any], key: str, default: float) -> float:
    value = options.get(key, default)
    try:
        x = float(value)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"options.{key}: must be a positive number; got {value!r}") from exc
    if math.isnan(x) or x <= 0.0 or (math.isinf(x) and key != "max_step"):
        raise ValueError(f"options.{key}: must be a positive number; got {value!r}")
    if key == "rtol" and x < RTOL_MIN:  # scipy would warn and silently clip it
        raise ValueError(f"options.rtol: must be >= {RTOL_MIN:.3g} (100 eps); got {value!r}")
    return x


# One function per prescribed-rate method: ``(profile, grid, q_init, *, method, max_steps,
# cancel, <options>) -> (q_raw, n_steps, n_fev, note)``; its keyword-only options are the
# method's options (PRESCRIBED_METHODS, by reflection).


def _prescribed_closed_form(
    profile: Any,
    grid: NDArray[np.float64],
    q_init: NDArray[np.float64],
    *,
    method: str,
    max_steps: int | None,
    cancel: CancelToken | None,
    form: str | None = None,
    rtol: float | None = None,
    atol: float | None = None,
) -> tuple[NDArray[np.float64], int, int, str]:
    """``"slewing"`` / ``"exact"``: the profile's closed form (``rtol``/``atol`` unused)."""
    kwargs = {} if form is None else {"form": form}
    n = grid.shape[0]
    check_max_steps(
        method, "closed-form evaluations (one per sample)", n, resolve_max_steps(max_steps)
    )
    q = _closed_form_chunked(profile, grid, q_init, kwargs, cancel)
    return q, n, 0, f"{method}: closed form of the slewing method, exact to round-off"


def _prescribed_standard(
    profile: Any,
    grid: NDArray[np.float64],
    q_init: NDArray[np.float64],
    *,
    method: str,
    max_steps: int | None,
    cancel: CancelToken | None,
    frequency_hz: float = DEFAULT_FREQUENCY_HZ,
    sample: str = "start",
    rtol: float | None = None,
    atol: float | None = None,
) -> tuple[NDArray[np.float64], int, int, str]:
    """``"standard"``: Euler-vector increments on the profile's rates (``rtol``/``atol`` unused)."""
    f = _positive_option({"frequency_hz": frequency_hz}, "frequency_hz", DEFAULT_FREQUENCY_HZ)
    q = increment_product(
        profile.omega_B,
        t=grid,
        q0=q_init,
        frequency_hz=f,
        sample=sample,
        max_steps=resolve_max_steps(max_steps),
        cancel=cancel,
    )
    note = (
        f"standard: Euler-vector increments at {f:g} Hz, rates at the {sample} of each "
        "step (Patera eqs. 81-82)"
    )
    return q, grid.shape[0], 0, note


def _prescribed_integrated(
    profile: Any,
    grid: NDArray[np.float64],
    q_init: NDArray[np.float64],
    *,
    method: str,
    max_steps: int | None,
    cancel: CancelToken | None,
    rtol: float | None = None,
    atol: float | None = None,
    integrator: str = "RK45",
    max_step: float = math.inf,
) -> tuple[NDArray[np.float64], int, int, str]:
    """``"rk45"`` / ``"scipy-rk45"``: ``q_dot = 1/2 q ⊗ omega(t)`` by scipy's ``solve_ivp``.

    Both are Dormand-Prince 5(4) (scipy's ``RK45``); ``integrator="DOP853"`` asks for scipy's
    8(5,3) pair explicitly (rtol = atol = 1e-12 by default).
    """
    if integrator not in _INTEGRATOR_NAMES:
        raise ValueError(
            f"options.integrator: must be {' or '.join(map(repr, _INTEGRATOR_NAMES))}; "
            f"got {integrator!r}"
        )
    rtol_d, atol_d = _DOP853_TOL if integrator == "DOP853" else _DEFAULT_TOL[method]
    opts = {"rtol": rtol_d if rtol is None else rtol, "atol": atol_d if atol is None else atol}
    rtol_v = _positive_option(opts, "rtol", rtol_d)
    atol_v = _positive_option(opts, "atol", atol_d)
    max_step_v = _positive_option({"max_step": max_step}, "max_step", math.inf)
    q, n_steps, n_fev = _integrate_kinematics(
        profile,
        grid,
        q_init,
        integrator=integrator,
        rtol=rtol_v,
        atol=atol_v,
        max_step=max_step_v,
        method=method,
        max_steps=resolve_max_steps(max_steps, default=DEFAULT_MAX_STEPS_PYTHON),
        cancel=cancel,
    )
    note = (
        f"{method}: q_dot = 1/2 q ⊗ omega(t) integrated by scipy {integrator} at "
        f"rtol {rtol_v:g}, atol {atol_v:g}"
    )
    return q, n_steps, n_fev, note


# Cost models of the prescribed-rate methods (the work estimate): the constants are the
# methods' own (their modules), the counts those of the runners above.


def _closed_form_cost(inputs: WorkInputs, *, method: str) -> Cost:
    per = exact.SECONDS_PER_SAMPLE if method == "exact" else slewing.CLOSED_FORM_SECONDS_PER_SAMPLE
    detail = f"{method}: {inputs.samples} closed-form evaluations (one per sample)"
    return Cost(inputs.n_float, inputs.n_float * per, detail)


def _standard_cost(inputs: WorkInputs, *, method: str) -> Cost:
    return standard.increments_cost(inputs, history=False)  # the rates are the profile's


def _integrated_cost(inputs: WorkInputs, *, method: str) -> Cost:
    opts = inputs.options
    integrator = str(opts.get("integrator", "RK45"))
    dop853 = integrator == "DOP853"
    order, c = (8, rate_history.STEP_CONSTANT) if dop853 else (5, rk45.STEP_CONSTANT)
    default = _DOP853_TOL if dop853 else _DEFAULT_TOL[method]
    tol = tolerance(opts.get("rtol", inputs.rtol), opts.get("atol", inputs.atol), default)
    steps = rk_steps(inputs.angle, inputs.duration, tol, order, c, inputs.max_step)
    per = rate_history.SECONDS_PER_STEP if dop853 else rk45.SCIPY_SECONDS_PER_STEP
    seconds = steps * per + inputs.n_float * rk45.SECONDS_PER_SAMPLE
    detail = (
        f"{method} (prescribed rates): ~{steps:.3g} {integrator} steps for {inputs.angle:.3g} "
        f"rad at tol {tol:.3g}"
    )
    return Cost(steps, seconds, detail, DEFAULT_MAX_STEPS_PYTHON)


@dataclass(frozen=True)
class PrescribedMethod:
    """One method under a prescribed rate history: its runner (signature above; its
    keyword-only parameters are the method's options) and its cost model."""

    name: str
    run: Callable[..., tuple[NDArray[np.float64], int, int, str]]
    cost: Callable[..., Cost]


_PRESCRIBED: Mapping[str, PrescribedMethod] = MappingProxyType(
    {
        m.name: m
        for m in (
            PrescribedMethod("slewing", _prescribed_closed_form, _closed_form_cost),
            PrescribedMethod("exact", _prescribed_closed_form, _closed_form_cost),
            PrescribedMethod("standard", _prescribed_standard, _standard_cost),
            PrescribedMethod("rk45", _prescribed_integrated, _integrated_cost),
            PrescribedMethod("scipy-rk45", _prescribed_integrated, _integrated_cost),
        )
    }
)


def _runner_options(name: str) -> frozenset[str]:
    options = keyword_options(_PRESCRIBED[name].run)
    assert options is not None  # the runners above take no **kwargs
    return options - {"method"}


#: Methods of :func:`propagate_prescribed` and the options each accepts, read from the
#: signatures of the functions that run them (:func:`propagation.dispatch.keyword_options`).
PRESCRIBED_METHODS: Mapping[str, frozenset[str]] = MappingProxyType(
    {name: _runner_options(name) for name in _PRESCRIBED}
)


def estimate_prescribed_work(
    *,
    inertia_B: Any,
    omega0_B: Any,
    duration: float,
    step: float,
    method: str = "slewing",
    rtol: float | None = None,
    atol: float | None = None,
    options: Mapping[str, Any] | None = None,
) -> WorkEstimate:
    """Predicted work of :func:`propagate_prescribed` (pure; absurd inputs give ``inf``).

    ``omega0_B`` (3,) [rad/s] is the history's largest rate (the rate of the whole run);
    the rest as for :func:`propagation.dispatch.estimate_work`. The closed forms evaluate once
    per sample, ``"standard"`` takes its increments, ``"rk45"``/``"scipy-rk45"`` the
    Dormand-Prince (or, with ``integrator="DOP853"``, DOP853) steps of the kinematics at their
    defaults (:func:`propagate_prescribed`). A method that cannot follow a prescribed history
    is priced as for the dynamics (the run itself refuses it).
    """
    inputs = work_inputs(
        inertia_B=inertia_B,
        omega0_B=omega0_B,
        duration=duration,
        step=step,
        rtol=rtol,
        atol=atol,
        options=options,
        prescribed=True,
    )
    if method in _PRESCRIBED:
        return finish_estimate(inputs, _PRESCRIBED[method].cost(inputs, method=method))
    if method not in METHODS:
        raise ValueError(f"estimate_work: unknown method {method!r}")
    return finish_estimate(inputs, METHODS[method].cost(inputs))


def propagate_prescribed(
    profile: ConingProfile | AxisymmetricProfile | FixedAxisSlewProfile,
    *,
    t: ArrayLike,
    q0: ArrayLike | None = None,
    inertia_B: ArrayLike,
    method: str = "slewing",
    options: Mapping[str, Any] | None = None,
    max_steps: int | None = None,
    cancel: CancelToken | None = None,
) -> Trajectory:
    """Attitude under a prescribed rate history, as a
    :class:`~propagation.core.trajectory.Trajectory`.

    t : (N,) output times [s] (absolute: the profile's epoch is ``t = 0``); q0 : (4,)
    ``q_BN`` at ``t[0]`` (identity if omitted); inertia_B : the body's (3, 3) tensor or (3,)
    moments, used for the momentum/energy series and, for an :class:`AxisymmetricProfile`
    without ``I_T``/``I_S``, for those moments.

    Methods (``options`` keys in brackets):

    * ``"slewing"`` and ``"exact"``: the slewing closed form (eqs. 37 / 58 / 77), exact to
      round-off [``form``];
    * ``"standard"``: product of Euler-vector increments, eqs. 81-82 [``frequency_hz``
      (default 1000), ``sample`` ("start" or "midpoint")];
    * ``"rk45"`` and ``"scipy-rk45"``: ``q_dot = 1/2 q ⊗ omega(t)`` by scipy's RK45
      (Dormand-Prince 5(4), the family the names say), ``"rk45"`` at its own defaults
      rtol = atol = 1e-12, ``"scipy-rk45"`` at rtol 1e-10, atol 1e-12 [``rtol``, ``atol``,
      ``integrator`` ("RK45", default, or "DOP853" to ask for scipy's 8(5,3) pair explicitly,
      rtol = atol = 1e-12 by default), ``max_step`` s]. (The compiled ``rk45`` kernel
      integrates Euler's equations, which a prescribed history does not use.)

    ``max_steps``: work limit (closed forms: samples, ``None`` = 20 million; ``"standard"``:
    increments, 20 million; integrators: steps, ``None`` = 200 000, see
    :mod:`propagation.core.limits`), raising ``WorkLimitExceeded``. ``cancel``: a token with
    ``is_set()``, checked between chunks (closed forms: 65 536 samples; ``"standard"``: its
    batches; integrators: every right-hand-side call); raises ``PropagationCancelled``.

    ``rtol``/``atol`` are accepted and ignored by the closed forms and ``"standard"``.
    ``omega_B`` is the profile's; ``torque_B`` is the torque ``I omega_dot + omega x I omega``
    that would realise it. The conservation figures in ``diagnostics`` are meaningful only if
    the profile is a torque-free motion of this body; a note says so.
    """
    if method not in PRESCRIBED_METHODS:
        raise ValueError(
            f"unknown method '{method}' for a prescribed rate history; choose one of: "
            f"{', '.join(PRESCRIBED_METHODS)}"
        )
    opts = dict(options or {})
    unknown = sorted(set(opts) - PRESCRIBED_METHODS[method])
    if unknown:
        raise ValueError(
            f"options.{unknown[0]}: not an option of method '{method}' for a prescribed rate "
            f"history (accepted: {', '.join(sorted(PRESCRIBED_METHODS[method]))})"
        )
    grid = time_grid(t=t)
    q_init = _IDENTITY.copy() if q0 is None else quat_normalize(q0, name="q0")
    inertia = validate_inertia(inertia_B, name="inertia_B")
    if isinstance(profile, AxisymmetricProfile):
        profile = profile.with_inertia(inertia)
    if not hasattr(profile, "omega_B") or not hasattr(profile, "exact_quaternion"):
        raise ValueError("profile must be a ConingProfile, AxisymmetricProfile or similar")
    notes = [
        f"prescribed rate history: {profile.describe()}",
        "conservation figures (T, |h|, h_N drift) are not meaningful unless the profile is a "
        "torque-free motion of this body; torque_B is the torque that would realise the rates",
    ]
    check_cancel(cancel)
    start = time.perf_counter()
    runner = _PRESCRIBED[method].run
    q_raw, n_steps, n_fev, note = runner(
        profile, grid, q_init, method=method, max_steps=max_steps, cancel=cancel, **opts
    )
    notes.append(note)
    wall = time.perf_counter() - start
    check_cancel(cancel)
    omega = profile.omega_B(grid)
    torque = euler_torque(omega, profile.omega_dot_B(grid), inertia)
    extra = {
        "n_steps": int(n_steps),
        "n_fev": int(n_fev),
        "wall_time_s": wall,
        "method": method,
        "notes": notes,
        "prescribed_profile": profile.name,
    }
    return finish_trajectory(
        t=grid,
        q_raw=q_raw,
        omega_B=omega,
        inertia_B=inertia,
        q_ref=q_init,
        method=method,
        extra=extra,
        torque_B=torque,
    )

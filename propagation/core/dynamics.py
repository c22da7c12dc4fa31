"""Rigid-body dynamics: Euler's equations, quaternion kinematics and the conserved quantities.

Vincenzi sec. 1 ("Rotational dynamics", "Quaternion kinematics"); conventions in
docs/conventions.md ("Rigid body"). Everything is in SI units and in body components unless a
``_N`` suffix says inertial. Quaternions are ``q_BN = [x, y, z, w]`` (scalar last).

Shapes: ``inertia_B`` is ``(3, 3)``; states broadcast over leading dimensions, ``omega_B``
``(..., 3)``, ``q`` ``(..., 4)``.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
from attitude_lab.propagation.core.quaternion import quat_conjugate, quat_rotate
from numpy.typing import ArrayLike, NDArray

__all__ = [
    "TorqueFunction",
    "TorqueFunctionError",
    "call_torque",
    "angular_momentum_B",
    "angular_momentum_N",
    "euler_rate_components",
    "euler_rhs",
    "euler_rhs_function",
    "euler_torque",
    "fast_state_rhs",
    "inertial_torque",
    "kinetic_energy",
    "matrix3",
    "momentum_rate_components",
    "percent_variation",
    "principal_axes",
    "quat_rate",
    "quat_rate_components",
    "state_rhs",
    "MAX_INERTIA",
    "NotRealNumbersError",
    "MIN_INERTIA",
    "real_array",
    "validate_inertia",
    "validate_vector",
]

#: A torque model: ``torque(t, q_BN (4,), omega_B (3,)) -> torque_B (3,)`` [N m].
TorqueFunction = Callable[[float, NDArray[np.float64], NDArray[np.float64]], ArrayLike]


class TorqueFunctionError(ValueError):
    """A user torque callable raised, or returned something other than 3 finite numbers.

    The message says so and at which time; the callable's own exception is ``__cause__``.
    """


#: Largest principal moment [kg m^2] accepted: the eigen-decomposition squares the entries, so
#: larger tensors overflow a float (the angular momentum is bounded the same way, 1e150 N m s).
MAX_INERTIA = 1e150
#: Smallest largest entry [kg m^2]: below it the squares underflow and I^-1 overflows.
MIN_INERTIA = 1e-150


class NotRealNumbersError(TypeError, ValueError):
    """A value that is not plainly real numbers (complex, boolean, text): a ``TypeError``, and a
    ``ValueError`` too, so that every caller that reports bad input values reports it."""


def real_array(v: Any, *, name: str, what: str) -> NDArray[np.float64]:
    """``v`` as a float array; :class:`NotRealNumbersError` naming ``name`` for complex,
    boolean or text values.

    ``np.asarray(v, dtype=float)`` alone drops an imaginary part with only a warning and reads
    ``"1.5"`` as 1.5; a value that is not plainly a real number is refused instead.
    """
    raw = v if isinstance(v, np.ndarray) else np.asarray(v, dtype=object)
    if raw.dtype.kind == "O":
        found = {_kind_of(x) for x in raw.reshape(-1)} - {""}
    else:
        found = {_kind_of(raw.dtype.type(0))} - {""}
    if found:
        raise NotRealNumbersError(
            f"{name} must be real numbers ({what}); got {', '.join(sorted(found))}"
        )
    try:
        return np.asarray(raw, dtype=float)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name} must be {what}") from exc


def _kind_of(x: Any) -> str:
    """What is wrong with one value as a real number: "complex values", "booleans", "text"."""
    if isinstance(x, bool | np.bool_):
        return "booleans"
    if isinstance(x, complex | np.complexfloating):
        return "complex values"
    if isinstance(x, str | bytes | np.str_ | np.bytes_):
        return "text"
    return ""


def call_torque(
    torque: TorqueFunction, t: float, q: NDArray[np.float64], omega_B: NDArray[np.float64]
) -> NDArray[np.float64]:
    """``torque(t, q, omega_B)`` as a (3,) float array; :class:`TorqueFunctionError` if it
    raises (the original exception chained as the cause) or returns a wrong shape."""
    try:
        out = torque(t, q, omega_B)
    except Exception as exc:  # any error of user code: name it and keep it as the cause
        raise TorqueFunctionError(
            f"the torque callable raised at t = {float(t):.6g} s: {type(exc).__name__}: {exc}"
        ) from exc
    try:
        m = real_array(out, name="torque_B", what="3 numbers, N m, body frame")
    except (TypeError, ValueError) as exc:
        raise TorqueFunctionError(
            f"the torque callable returned {type(out).__name__} at t = {float(t):.6g} s: {exc}"
        ) from exc
    if m.shape != (3,):
        raise TorqueFunctionError(
            f"the torque callable returned shape {m.shape} at t = {float(t):.6g} s; "
            "it must return 3 numbers (N m, body frame)"
        )
    if not np.isfinite(m).all():
        # refused at once: a NaN torque would trap scipy's step-rejection loop
        raise TorqueFunctionError(
            f"torque_B: the torque callable returned {m.tolist()} at t = {float(t):.6g} s; "
            "it must return 3 finite numbers (N m, body frame)"
        )
    return m


def validate_vector(v: ArrayLike, *, name: str, size: int = 3) -> NDArray[np.float64]:
    """Return ``v`` as a finite float vector ``(size,)``; ``ValueError`` naming ``name``."""
    arr = real_array(v, name=name, what=f"a list of {size} numbers")
    if arr.shape != (size,):
        raise ValueError(f"{name} must have {size} components; got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be finite; got {arr.tolist()}")
    return arr


def validate_inertia(
    inertia: ArrayLike, *, name: str = "inertia_B", rtol: float = 1e-9
) -> NDArray[np.float64]:
    """Check and return a physical inertia tensor ``(3, 3)`` [kg m^2] about the centre of mass.

    Accepts a full symmetric 3x3 tensor (products of inertia allowed) or, for convenience, the
    three principal moments ``(3,)`` (returned as a diagonal tensor). Rules, each with its own
    ``ValueError`` naming ``name``: finite numbers; symmetric within ``rtol`` of its scale;
    positive definite; principal moments obey the triangle inequalities ``I1 + I2 >= I3`` (and
    cyclic), allowing ``rtol`` relative slack so a flat plate (``I1 + I2 = I3``) is accepted.
    """
    arr = real_array(inertia, name=name, what="a 3x3 matrix or 3 principal moments of numbers")
    if arr.shape == (3,):
        arr = np.diag(arr)
    if arr.shape != (3, 3):
        raise ValueError(f"{name} must be a 3x3 matrix or 3 principal moments; got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be finite")
    scale = float(np.max(np.abs(arr)))
    if scale == 0.0:
        raise ValueError(f"{name} is zero; moments of inertia must be positive")
    if scale > MAX_INERTIA:
        raise ValueError(
            f"{name} entries up to {scale:.3g} kg m^2 are too large: at most {MAX_INERTIA:g} "
            "(their squares overflow a float)"
        )
    if scale < MIN_INERTIA:
        raise ValueError(
            f"{name} entries up to {scale:.3g} kg m^2 are too small: the largest must be at "
            f"least {MIN_INERTIA:g} (their squares underflow a float)"
        )
    asym = float(np.max(np.abs(arr - arr.T)))
    if asym > rtol * scale:
        raise ValueError(
            f"{name} must be symmetric (I12 = I21, ...); largest asymmetry is {asym:.3g} kg m^2"
        )
    arr = 0.5 * (arr + arr.T)
    moments = np.linalg.eigvalsh(arr)
    if moments[0] <= 0.0:
        raise ValueError(
            f"{name} must be positive definite; its principal moments are "
            f"{np.array2string(moments, precision=6)} kg m^2"
        )
    i1, i2, i3 = moments  # ascending, so I1 + I2 >= I3 is the only binding inequality
    if i1 + i2 < i3 * (1.0 - rtol):
        raise ValueError(
            f"{name} violates the triangle inequality I1 + I2 >= I3 of a physical body: "
            f"principal moments {i1:.6g} + {i2:.6g} < {i3:.6g} kg m^2"
        )
    return arr


def principal_axes(inertia_B: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Principal moments ``(3,)`` ascending and axes ``(3, 3)`` of a symmetric inertia tensor.

    ``axes[:, k]`` is the k-th principal axis in body components and ``axes`` is a proper
    rotation (det +1), so ``inertia_B = axes @ diag(moments) @ axes.T`` and principal-frame
    components are ``v_P = axes.T @ v_B``.
    """
    moments, axes = np.linalg.eigh(np.asarray(inertia_B, dtype=float))
    if np.linalg.det(axes) < 0.0:
        axes = axes.copy()
        axes[:, 2] = -axes[:, 2]
    return moments, axes


#: A number or an array of numbers: the component functions below take either (Python floats
#: for one state inside a solver's right-hand side, arrays for many states at once).
Component = Any
#: A 3x3 matrix as nested tuples of Python floats, ``((m11, m12, m13), (m21, ...), ...)``.
Matrix3 = tuple[tuple[float, float, float], tuple[float, float, float], tuple[float, float, float]]


def momentum_rate_components(
    w: tuple[Component, Component, Component],
    h: tuple[Component, Component, Component],
    m: tuple[Component, Component, Component] = (0.0, 0.0, 0.0),
) -> tuple[Component, Component, Component]:
    """Euler's equations in momentum form, ``h_dot_B = M - omega x h`` (Vincenzi sec. 1).

    Components of ``omega_B`` [rad/s], ``h_B`` [N m s] and ``M`` [N m], each a float or an
    array (all broadcasting). This is the project's one numpy/Python writing of Euler's
    equations: :func:`euler_rate_components` and every right-hand side built on it use it.
    """
    p, q, r = w
    h1, h2, h3 = h
    m1, m2, m3 = m
    return m1 - (q * h3 - r * h2), m2 - (r * h1 - p * h3), m3 - (p * h2 - q * h1)


def euler_rate_components(
    w: tuple[Component, Component, Component],
    inertia: Matrix3,
    inertia_inv: Matrix3,
    m: tuple[Component, Component, Component] = (0.0, 0.0, 0.0),
) -> tuple[Component, Component, Component]:
    """Euler's equations ``omega_dot = I^-1 (M - omega x I omega)`` on components.

    ``w`` the body rates [rad/s] and ``m`` the torque [N m], each component a float or an
    array (broadcasting); ``inertia``/``inertia_inv`` ``I`` and ``I^-1`` as nested tuples of
    floats (:func:`matrix3`). Floats in, floats out: a solver's right-hand side for one state
    pays no array overhead; arrays in, arrays out: many states at once.
    """
    p, q, r = w
    (j11, j12, j13), (j21, j22, j23), (j31, j32, j33) = inertia
    h = (j11 * p + j12 * q + j13 * r, j21 * p + j22 * q + j23 * r, j31 * p + j32 * q + j33 * r)
    r1, r2, r3 = momentum_rate_components(w, h, m)
    (a, b, c), (d, e, f), (g, k, i) = inertia_inv
    return a * r1 + b * r2 + c * r3, d * r1 + e * r2 + f * r3, g * r1 + k * r2 + i * r3


def quat_rate_components(
    qv: tuple[Component, Component, Component, Component],
    w: tuple[Component, Component, Component],
) -> tuple[Component, Component, Component, Component]:
    """Quaternion kinematics ``q_dot = 1/2 q ⊗ [omega_B, 0]`` on components (Vincenzi sec. 1).

    ``qv = (x, y, z, w)`` of ``q_BN`` (scalar last), ``w`` the body rates [rad/s]; floats or
    broadcasting arrays, as :func:`euler_rate_components`.
    """
    qx, qy, qz, qw = qv
    p, q, r = w
    return (
        0.5 * (qw * p + qy * r - qz * q),
        0.5 * (qw * q + qz * p - qx * r),
        0.5 * (qw * r + qx * q - qy * p),
        -0.5 * (qx * p + qy * q + qz * r),
    )


def matrix3(matrix: ArrayLike) -> Matrix3:
    """A ``(3, 3)`` array as nested tuples of Python floats (for the component functions)."""
    rows = np.asarray(matrix, dtype=float).tolist()
    return tuple(tuple(row) for row in rows)  # type: ignore[return-value]


def _torque_components(torque_B: ArrayLike) -> tuple[Component, Component, Component]:
    m = np.asarray(torque_B, dtype=float)
    if m.ndim == 0:
        return float(m), float(m), float(m)
    return m[..., 0], m[..., 1], m[..., 2]


def euler_rhs(
    omega_B: ArrayLike, inertia_B: ArrayLike, torque_B: ArrayLike = 0.0
) -> NDArray[np.float64]:
    """Euler's equations ``omega_dot = I^-1 (M - omega x (I omega))``, ``(..., 3)`` [rad/s^2].

    Vincenzi sec. 1 "Rotational dynamics"; ``inertia_B`` ``(3, 3)`` may be a full tensor;
    ``torque_B`` a scalar, ``(3,)`` or ``(..., 3)`` [N m] broadcasting with ``omega_B``
    (:func:`euler_rate_components`).
    """
    omega = np.asarray(omega_B, dtype=float)
    inertia = np.asarray(inertia_B, dtype=float)
    out = euler_rate_components(
        (omega[..., 0], omega[..., 1], omega[..., 2]),
        matrix3(inertia),
        matrix3(np.linalg.inv(inertia)),
        _torque_components(torque_B),
    )
    return np.stack(np.broadcast_arrays(*out), axis=-1)


def euler_torque(
    omega_B: ArrayLike, omega_dot_B: ArrayLike, inertia_B: ArrayLike
) -> NDArray[np.float64]:
    """The torque ``M = I omega_dot + omega x I omega`` [N m], ``(..., 3)``, that realises a
    rate history (Euler's equations solved for ``M``; the inverse of :func:`euler_rhs`)."""
    omega = np.asarray(omega_B, dtype=float)
    inertia = np.asarray(inertia_B, dtype=float)
    h = omega @ inertia.T
    w = (omega[..., 0], omega[..., 1], omega[..., 2])
    gyro = momentum_rate_components(w, (h[..., 0], h[..., 1], h[..., 2]))  # -omega x h
    return np.asarray(omega_dot_B, dtype=float) @ inertia.T - np.stack(gyro, axis=-1)


def quat_rate(q: ArrayLike, omega_B: ArrayLike) -> NDArray[np.float64]:
    """Quaternion kinematics ``q_dot = 1/2 q ⊗ [omega_B, 0] = 1/2 L(q) [omega_B, 0]``, ``(..., 4)``.

    Vincenzi sec. 1 "Quaternion kinematics" (:func:`quat_rate_components`).
    """
    qa = np.asarray(q, dtype=float)
    omega = np.asarray(omega_B, dtype=float)
    out = quat_rate_components(
        (qa[..., 0], qa[..., 1], qa[..., 2], qa[..., 3]),
        (omega[..., 0], omega[..., 1], omega[..., 2]),
    )
    return np.stack(np.broadcast_arrays(*out), axis=-1)


def state_rhs(
    t: float,
    x: NDArray[np.float64],
    inertia_B: NDArray[np.float64],
    torque: TorqueFunction | NDArray[np.float64] | None = None,
) -> NDArray[np.float64]:
    """Right-hand side of the 7-state ``x = [q (4), omega_B (3)]`` (Vincenzi sec. 1).

    ``torque`` is ``None`` (torque-free), a constant body vector ``(3,)`` or a
    :data:`TorqueFunction`. This straightforward numpy form is the reference right-hand side of
    the ``"scipy-rk45"`` method and of the benchmark baseline.
    """
    q = x[:4]
    omega = x[4:]
    if torque is None:
        m: Any = 0.0
    elif callable(torque):
        m = call_torque(torque, t, q, omega)
    else:
        m = torque
    return np.concatenate([quat_rate(q, omega), euler_rhs(omega, inertia_B, m)])


def _constant_torque(torque_B: TorqueFunction | ArrayLike | None) -> tuple[float, float, float]:
    if torque_B is None or callable(torque_B):
        return 0.0, 0.0, 0.0
    m = validate_vector(torque_B, name="torque_B")
    return float(m[0]), float(m[1]), float(m[2])


def euler_rhs_function(
    inertia_B: ArrayLike, torque_B: ArrayLike | None = None
) -> Callable[[float, NDArray[np.float64]], NDArray[np.float64]]:
    """``f(t, omega_B (3,)) -> omega_dot (3,)``: :func:`euler_rhs` for one state, for solvers.

    ``torque_B`` ``None`` or a constant ``(3,)`` body torque [N m]. ``I`` and ``I^-1`` are
    formed once and the state is unpacked to floats (:func:`euler_rate_components`): many
    times less overhead per call than the broadcasting form, which dominates a
    tight-tolerance ``solve_ivp``.
    """
    inertia = np.asarray(inertia_B, dtype=float)
    j, j_inv = matrix3(inertia), matrix3(np.linalg.inv(inertia))
    m = _constant_torque(torque_B)

    def rhs(t: float, w: NDArray[np.float64]) -> NDArray[np.float64]:
        p, q, r = w.tolist()
        return np.array(euler_rate_components((p, q, r), j, j_inv, m))

    return rhs


def fast_state_rhs(
    inertia_B: ArrayLike, torque_B: TorqueFunction | ArrayLike | None = None
) -> Callable[[float, NDArray[np.float64]], NDArray[np.float64]]:
    """``f(t, x)`` equal to :func:`state_rhs` for one 7-state ``x = [q (4), omega_B (3)]``.

    The same equations (Vincenzi sec. 1, :func:`quat_rate_components` and
    :func:`euler_rate_components`) on Python floats with ``I^-1`` computed once: several times
    less overhead per call than the broadcasting form, which dominates a tight-tolerance
    ``solve_ivp``. ``torque_B`` as in :func:`state_rhs`.
    """
    inertia = np.asarray(inertia_B, dtype=float)
    j, j_inv = matrix3(inertia), matrix3(np.linalg.inv(inertia))
    torque_fn = torque_B if callable(torque_B) else None
    m_const = _constant_torque(torque_B)

    def rhs(t: float, x: NDArray[np.float64]) -> NDArray[np.float64]:
        qx, qy, qz, qw, p, q, r = x.tolist()
        if torque_fn is None:
            m = m_const
        else:
            m1, m2, m3 = call_torque(torque_fn, t, x[:4], x[4:]).tolist()
            m = (m1, m2, m3)
        w = (p, q, r)
        return np.array(
            [*quat_rate_components((qx, qy, qz, qw), w), *euler_rate_components(w, j, j_inv, m)]
        )

    return rhs


def inertial_torque(torque_N: ArrayLike) -> TorqueFunction:
    """A torque fixed in the inertial frame, as a :data:`TorqueFunction` returning body components.

    ``torque_B = C(q) torque_N = R(q)^T torque_N`` with ``q = q_BN``.
    """
    m_N = validate_vector(torque_N, name="torque_N")

    def torque(t: float, q: NDArray[np.float64], omega_B: NDArray[np.float64]) -> NDArray:
        return quat_rotate(quat_conjugate(q), m_N)

    return torque


def angular_momentum_B(omega_B: ArrayLike, inertia_B: ArrayLike) -> NDArray[np.float64]:
    """Body-frame angular momentum ``h_B = I omega_B`` [N m s], ``(..., 3)``."""
    return np.asarray(omega_B, dtype=float) @ np.asarray(inertia_B, dtype=float).T


def angular_momentum_N(q: ArrayLike, omega_B: ArrayLike, inertia_B: ArrayLike) -> NDArray:
    """Inertial angular momentum ``h_N = R(q) I omega_B`` [N m s], ``(..., 3)``."""
    return quat_rotate(q, angular_momentum_B(omega_B, inertia_B))


def kinetic_energy(omega_B: ArrayLike, inertia_B: ArrayLike) -> NDArray[np.float64]:
    """Rotational kinetic energy ``T = 1/2 omega^T I omega`` [J], ``(...)``."""
    omega = np.asarray(omega_B, dtype=float)
    return 0.5 * np.sum(omega * angular_momentum_B(omega, inertia_B), axis=-1)


def percent_variation(x: ArrayLike) -> float:
    """Vincenzi's conservation figure ``(max x - min x) / max x * 100`` [%] of a series ``(N,)``."""
    arr = np.asarray(x, dtype=float)
    top = float(np.max(arr))
    if top == 0.0:
        return 0.0
    return float((top - np.min(arr)) / top * 100.0)
